//! Training shapes and batch preparation. Batches are a pure function of (seed, step), so a
//! resumed run sees exactly the batches an uninterrupted one would; a background thread
//! prepares the next batch while the current step runs.
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::{rotate_all, rotation, Axis};
use tm_geom::sampling::mix_seed;
use tm_geom::Point;

use crate::TrainError;

/// The shapes a run trains on.
pub enum Shapes {
    /// A generated set: `points.npy` `[N, P, 3]` f32, memory-mapped; all shapes correspond by index.
    Generated {
        /// The mapping.
        map: memmap2::Mmap,
        /// Byte offset of the data.
        offset: usize,
        /// N.
        count: usize,
        /// P.
        pool: usize,
    },
    /// A folder of user shapes (any supported format); `corresponding` when all have the same
    /// number of points and either the same faces (meshes of one template, such as fitted
    /// registrations) or the folder holds a [`CORRESPONDENCE_MARKER`] file: then index i is
    /// taken to be the same surface point in every shape.
    Folder {
        /// The clouds.
        clouds: Vec<Vec<Point>>,
        /// Whether index correspondence can be assumed.
        corresponding: bool,
        /// Whether all shapes have the same number of points.
        same_count: bool,
    },
}

/// A file whose presence in a folder of shapes with one point count says that point i is the
/// same surface point in every shape (for clouds, or meshes whose faces differ).
pub const CORRESPONDENCE_MARKER: &str = "CORRESPONDING";

/// Reads the header of a training set's NPY file: little-endian f32, C order, `(shape, data offset)`.
fn npy_header(bytes: &[u8], path: &Path) -> Result<(Vec<usize>, usize), TrainError> {
    let h = tm_geom::io::npy::header(bytes, path)?;
    let bad = |r: &str| TrainError::Data(format!("{}: {r}", path.display()));
    if h.is_f64 || h.big_endian {
        return Err(bad("dtype must be little-endian float32 ('<f4')"));
    }
    if h.fortran {
        return Err(bad("Fortran order is not supported for training sets"));
    }
    Ok((h.shape, h.data_offset))
}

impl Shapes {
    /// Opens a generated set (a directory with `points.npy`) or loads a folder of shapes.
    ///
    /// # Errors
    /// Missing or malformed data, fewer than 2 shapes, non-finite coordinates.
    pub fn open(path: &Path) -> Result<Shapes, TrainError> {
        let npy = path.join("points.npy");
        if npy.is_file() {
            let file = std::fs::File::open(&npy).map_err(|e| TrainError::io(&npy, e))?;
            // SAFETY: the file is opened read-only and not modified while training reads it.
            let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| TrainError::io(&npy, e))?;
            let (shape, offset) = npy_header(&map, &npy)?;
            let [count, pool, three] = shape[..] else {
                return Err(TrainError::Data(format!("{}: shape {shape:?} is not [N, P, 3]", npy.display())));
            };
            if three != 3 || count < 2 || pool < 16 {
                return Err(TrainError::Data(format!("{}: shape {shape:?}: need [N ≥ 2, P ≥ 16, 3]", npy.display())));
            }
            if map.len() < offset + count * pool * 12 {
                return Err(TrainError::Data(format!("{}: truncated: header says {count}×{pool}×3 floats", npy.display())));
            }
            if offset % 4 != 0 {
                return Err(TrainError::Data(format!("{}: data not 4-byte aligned", npy.display())));
            }
            let shapes = Shapes::Generated { map, offset, count, pool };
            // Every shape is checked once here, so a batch never meets a bad one.
            if let Some((i, e)) = (0..count).into_par_iter().find_map_first(|i| check_shape(&shapes.points(i)).err().map(|e| (i, e))) {
                return Err(TrainError::Data(format!("{}: shape {i} {e}", npy.display())));
            }
            return Ok(shapes);
        }
        if !path.is_dir() {
            return Err(TrainError::Data(format!("{}: not a training set (points.npy) nor a folder of shapes", path.display())));
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| TrainError::io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| tm_geom::io::Format::from_path(p).is_ok())
            .collect();
        files.sort();
        let meshes: Vec<tm_geom::Mesh> = files
            .par_iter()
            .map(|f| {
                let m = tm_geom::io::read_shape(f)?;
                check_shape(&m.points).map_err(|e| TrainError::Data(format!("{}: {e}", f.display())))?;
                Ok(m)
            })
            .collect::<Result<_, TrainError>>()?;
        if meshes.len() < 2 {
            return Err(TrainError::Data(format!("{}: needs at least 2 shapes, found {}", path.display(), meshes.len())));
        }
        let same_count = meshes.iter().all(|m| m.len() == meshes[0].len());
        let same_faces = !meshes[0].faces.is_empty() && meshes.iter().all(|m| m.faces == meshes[0].faces);
        let corresponding = same_count && (same_faces || path.join(CORRESPONDENCE_MARKER).exists());
        Ok(Shapes::Folder { clouds: meshes.into_iter().map(|m| m.points).collect(), corresponding, same_count })
    }

    /// Number of shapes.
    pub fn len(&self) -> usize {
        match self {
            Shapes::Generated { count, .. } => *count,
            Shapes::Folder { clouds, .. } => clouds.len(),
        }
    }

    /// True when there are no shapes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether point i of every shape is the same surface point.
    pub fn corresponding(&self) -> bool {
        match self {
            Shapes::Generated { .. } => true,
            Shapes::Folder { corresponding, .. } => *corresponding,
        }
    }

    /// Why point i cannot be taken as the same surface point in every shape, if it cannot.
    pub fn correspondence_problem(&self) -> Option<String> {
        match self {
            Shapes::Folder { corresponding: false, same_count: false, .. } => Some("the shapes have different point counts".into()),
            Shapes::Folder { corresponding: false, .. } => Some(format!(
                "the shapes share a point count but not their faces, so nothing says point i is one surface point in all of them (put an empty file named {CORRESPONDENCE_MARKER} in the folder if it is)"
            )),
            _ => None,
        }
    }

    /// Points of shape `i` (`[n_i, 3]`).
    pub fn points(&self, i: usize) -> Vec<Point> {
        match self {
            Shapes::Generated { map, offset, pool, .. } => {
                let start = offset + i * pool * 12;
                map[start..start + pool * 12]
                    .chunks_exact(12)
                    .map(|c| [0, 1, 2].map(|k| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]])))
                    .collect()
            }
            Shapes::Folder { clouds, .. } => clouds[i].clone(),
        }
    }
}

/// One prepared (target, source) pair in the model frame of the target.
#[derive(Debug, Clone)]
pub struct PreparedPair {
    /// Target points `[n, 3]`.
    pub target: Vec<Point>,
    /// Target areas `[n]`.
    pub target_areas: Vec<f32>,
    /// Source points `[n, 3]`.
    pub source: Vec<Point>,
    /// Source areas `[n]`.
    pub source_areas: Vec<f32>,
    /// Where each source point belongs on the target (supervised loss), `[n, 3]`; `None` without correspondence.
    pub truth: Option<Vec<Point>>,
}

/// Normalises a pair the way the pipeline does at inference: the target's area-weighted centre
/// and body-height scale; the source with the target's scale and its own centre.
pub fn normalise_pair(target: &[Point], source: &[Point], truth: Option<&[Point]>) -> Result<PreparedPair, tm_geom::GeomError> {
    let (tf, target_areas) = Frame::fit_with_areas(target, Axis::Y, ScaleMode::Height(MODEL_HEIGHT))?;
    let (sf, source_areas) = Frame::fit_with_areas(source, Axis::Y, ScaleMode::Fixed(tf.scale))?;
    Ok(PreparedPair {
        target: tf.to_model(target),
        target_areas,
        source: sf.to_model(source),
        source_areas,
        truth: truth.map(|t| tf.to_model(t)),
    })
}

/// Draws of a pair before a batch gives up on shapes that cannot be normalised.
const MAX_DRAWS: usize = 64;

/// Where the pairs of a batch come from: one or more sources, each with the shapes a pair may
/// be drawn from (training or held-out ids) and its share of the pairs. Both shapes of a pair
/// come from one source, so sources need not correspond with each other.
pub struct Mixture<'a> {
    parts: Vec<(&'a Shapes, &'a [usize])>,
    /// Cumulative shares, the last one 1.
    cumulative: Vec<f64>,
}

impl<'a> Mixture<'a> {
    /// One source.
    pub fn single(shapes: &'a Shapes, ids: &'a [usize]) -> Mixture<'a> {
        Mixture { parts: vec![(shapes, ids)], cumulative: vec![1.0] }
    }

    /// Sources with their shares (normalised to add up to 1); those without ids or share are
    /// left out. `None` when none is left.
    pub fn new(parts: impl IntoIterator<Item = (&'a Shapes, &'a [usize], f64)>) -> Option<Mixture<'a>> {
        let parts: Vec<_> = parts.into_iter().filter(|(_, ids, w)| !ids.is_empty() && *w > 0.0).collect();
        let total: f64 = parts.iter().map(|p| p.2).sum();
        let mut acc = 0.0;
        let cumulative: Vec<f64> = parts
            .iter()
            .map(|p| {
                acc += p.2 / total;
                acc
            })
            .collect();
        let mut m = Mixture { parts: parts.into_iter().map(|(s, ids, _)| (s, ids)).collect(), cumulative };
        *m.cumulative.last_mut()? = 1.0;
        Some(m)
    }

    /// Draws a source; a single source takes nothing from `rng` (so a one-source run draws the
    /// batches it drew before mixtures existed).
    fn pick(&self, rng: &mut impl Rng) -> usize {
        if self.parts.len() == 1 {
            return 0;
        }
        let u: f64 = rng.random();
        self.cumulative.iter().position(|&c| u < c).unwrap_or(self.parts.len() - 1)
    }
}

/// Draws and prepares the pairs of one batch: pairs `k` of step `step` use their own RNG, so
/// the batch does not depend on anything but `(seed, step)`.
///
/// # Errors
/// When [`MAX_DRAWS`] draws in a row give shapes that cannot be normalised (zero height,
/// non-finite points); [`Shapes::open`] refuses such sets, so this only guards other callers.
pub fn make_batch(
    mixture: &Mixture,
    n_pairs: usize,
    points: usize,
    rotation_deg: f32,
    seed: u64,
    step: usize,
) -> Result<Vec<PreparedPair>, TrainError> {
    let max_angle = rotation_deg.clamp(0.0, 180.0).to_radians();
    (0..n_pairs)
        .into_par_iter()
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(seed, (step as u64) << 8 | k as u64));
            let mut last = (0, 0, 0);
            for _ in 0..MAX_DRAWS {
                let source = mixture.pick(&mut rng);
                let (shapes, train_ids) = mixture.parts[source];
                let t = train_ids[rng.random_range(0..train_ids.len())];
                let mut s = train_ids[rng.random_range(0..train_ids.len())];
                if s == t && train_ids.len() > 1 {
                    s = train_ids[(train_ids.iter().position(|&x| x == t).unwrap_or(0) + 1) % train_ids.len()];
                }
                last = (source, t, s);
                let (tp, sp) = (shapes.points(t), shapes.points(s));
                let ids_t = tm_geom::sampling::random_subset(tp.len(), points, &mut rng);
                let ids_s = tm_geom::sampling::random_subset(sp.len(), points, &mut rng);
                let mut target: Vec<Point> = ids_t.iter().map(|&i| tp[i]).collect();
                let mut source: Vec<Point> = ids_s.iter().map(|&i| sp[i]).collect();
                let mut truth: Option<Vec<Point>> = shapes.corresponding().then(|| ids_s.iter().map(|&i| tp[i]).collect());
                if max_angle > 0.0 {
                    let rt = rotation(Axis::Y, rng.random_range(-max_angle..max_angle));
                    let rs = rotation(Axis::Y, rng.random_range(-max_angle..max_angle));
                    rotate_all(&mut target, &rt);
                    rotate_all(&mut source, &rs);
                    if let Some(t) = truth.as_mut() {
                        rotate_all(t, &rt);
                    }
                }
                // A degenerate shape (zero height) is skipped: draw again.
                if let Ok(p) = normalise_pair(&target, &source, truth.as_deref()) {
                    return Ok(p);
                }
            }
            let (source, t, s) = last;
            let of = if mixture.parts.len() > 1 { format!(" of source {source}") } else { String::new() };
            Err(TrainError::Data(format!("{MAX_DRAWS} draws in a row gave shapes that cannot be normalised (last: shapes {t} and {s}{of}); check the data for degenerate shapes")))
        })
        .collect()
}

/// Checks that a shape can be trained on: finite coordinates and a positive height (Y extent).
fn check_shape(points: &[Point]) -> Result<(), String> {
    tm_geom::mesh::check_finite(points).map_err(|e| e.to_string())?;
    if !(tm_geom::frame::extent(points, 1) > 0.0) {
        return Err("has zero height along the up (Y) axis".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_set(dir: &Path, values: &[f32], count: usize, pool: usize) {
        std::fs::write(dir.join("points.npy"), tm_geom::io::npy::encode_f32(values, &[count, pool, 3])).unwrap();
    }

    #[test]
    fn sets_with_nan_or_flat_shapes_are_refused_at_open() {
        let dir = tempfile::tempdir().unwrap();
        let (count, pool) = (3, 32);
        let mut values: Vec<f32> = (0..count * pool * 3).map(|i| (i % 97) as f32 * 0.01).collect();
        write_set(dir.path(), &values, count, pool);
        let shapes = Shapes::open(dir.path()).unwrap();
        assert!(make_batch(&Mixture::single(&shapes, &[0, 1, 2]), 2, 16, 0.0, 1, 0).is_ok());
        values[pool * 3 + 4] = f32::NAN;
        write_set(dir.path(), &values, count, pool);
        let e = Shapes::open(dir.path()).err().expect("NaN refused").to_string();
        assert!(e.contains("shape 1") && e.contains("points.npy"), "{e}");
        // Every shape flat in Y: refused instead of redrawn for ever.
        let flat: Vec<f32> = (0..count * pool * 3).map(|i| if i % 3 == 1 { 0.5 } else { (i % 89) as f32 * 0.01 }).collect();
        write_set(dir.path(), &flat, count, pool);
        let e = Shapes::open(dir.path()).err().expect("flat refused").to_string();
        assert!(e.contains("zero height"), "{e}");
    }

    #[test]
    fn a_folder_is_in_correspondence_only_when_something_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let sphere = tm_geom::fixtures::icosphere(2);
        let cloud = |k: f32| tm_geom::Mesh::from_points(sphere.points.iter().map(|p| p.map(|c| c * k)).collect());
        for (i, k) in [1.0, 1.3].iter().enumerate() {
            tm_geom::io::write_shape(&dir.path().join(format!("s{i}.xyz")), &cloud(*k)).unwrap();
        }
        // Unrelated scans that happen to share a point count: no correspondence, said why.
        let why = Shapes::open(dir.path()).unwrap().correspondence_problem().expect("not in correspondence");
        assert!(why.contains("share a point count") && why.contains(CORRESPONDENCE_MARKER), "{why}");
        std::fs::write(dir.path().join(CORRESPONDENCE_MARKER), b"").unwrap();
        assert!(Shapes::open(dir.path()).unwrap().corresponding());
        // Meshes of one template (the same faces) need no marker.
        let meshes = tempfile::tempdir().unwrap();
        for (i, k) in [1.0, 1.3].iter().enumerate() {
            let m = tm_geom::Mesh { faces: sphere.faces.clone(), ..cloud(*k) };
            tm_geom::io::write_shape(&meshes.path().join(format!("s{i}.ply")), &m).unwrap();
        }
        assert!(Shapes::open(meshes.path()).unwrap().corresponding());
    }

    #[test]
    fn a_mixture_draws_each_pair_from_one_source_at_its_share() {
        let (dir_a, dir_b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        // Source a: flat shapes (z = 0), 32 points; source b: solid ones, 48 points.
        let cloud = |count: usize, pool: usize, flat: bool| -> Vec<f32> {
            (0..count * pool * 3).map(|i| if flat && i % 3 == 2 { 0.0 } else { ((i * 37 + i / 3) % 101) as f32 * 0.01 }).collect()
        };
        write_set(dir_a.path(), &cloud(4, 32, true), 4, 32);
        write_set(dir_b.path(), &cloud(5, 48, false), 5, 48);
        let (a, b) = (Shapes::open(dir_a.path()).unwrap(), Shapes::open(dir_b.path()).unwrap());
        let (ids_a, ids_b): (Vec<usize>, Vec<usize>) = ((0..4).collect(), (0..5).collect());
        let mix = Mixture::new([(&a, &ids_a[..], 0.3), (&b, &ids_b[..], 0.7)]).unwrap();
        let flat = |p: &[Point]| p.iter().all(|q| q[2].abs() < 1e-6);
        let mut from_a = 0;
        for step in 0..50 {
            for pair in make_batch(&mix, 4, 16, 0.0, 3, step).unwrap() {
                assert_eq!(flat(&pair.target), flat(&pair.source), "step {step}: a pair mixes the sources");
                from_a += usize::from(flat(&pair.target));
            }
        }
        // 200 pairs at 0.3: 60 expected, σ ≈ 6.5.
        assert!((35..=85).contains(&from_a), "{from_a} of 200 pairs from the 0.3 source");
        // Deterministic in (seed, step), and a source without ids is never drawn.
        let again = make_batch(&mix, 4, 16, 0.0, 3, 7).unwrap();
        assert_eq!(again[1].target, make_batch(&mix, 4, 16, 0.0, 3, 7).unwrap()[1].target);
        let only_b = Mixture::new([(&a, &[][..], 0.5), (&b, &ids_b[..], 0.5)]).unwrap();
        assert!(make_batch(&only_b, 8, 16, 0.0, 3, 0).unwrap().iter().all(|p| !flat(&p.target)));
        assert!(Mixture::new([(&a, &[][..], 1.0)]).is_none());
    }
}
