//! Training sets and evaluation pair sets from any [`BodyGenerator`].
//!
//! Training set (`--kind train`), one directory:
//! - `points.npy`: `[N, P, 3]` f32, body `i`'s vertices at the shared vertex IDs of `ids.json`
//!   (point `k` of every body is the same vertex: all bodies correspond by index). P is the
//!   *pool*: a trainer samples its `--points` per pair from it, so training sees many samplings.
//! - `params.jsonl`: one line per body (seeds, shape and pose parameters).
//! - `meta.json`, `template.ply` (the reference body with faces), `README.md`.
//!
//! Pair set (`--kind pairs`), the authors' layout: `<set>/<NNN>/A.off`, `B.off`,
//! `gt_matching_A_to_B.txt` (row i: index in B matching point i of A; −1 where A's point has no
//! counterpart, e.g. an outlier), plus `B_full.off` and `B_vertex.txt` (each B point's vertex on
//! B's full mesh) when B is a subsampled cloud, so geodesics are measured on B's surface.
use std::fmt::Write as _;
use std::path::Path;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use tm_geom::io::{encode_shape, write_atomic, Format};
use tm_geom::{Mesh, Point};

use crate::body::BodyModel;
use crate::pose::PoseParams;
use crate::procedural::ProceduralBody;
use crate::shape::ShapeParams;
use crate::DataError;

/// Default root yaw bound for evaluation pairs (radians): bodies roughly face the camera, as in FAUST.
pub const PAIR_MAX_YAW: f64 = 0.4;

/// One generated body: vertices on the generator's topology (metres, Y up) and its parameters.
pub struct Sample {
    /// `[n_vertices, 3]`.
    pub vertices: Vec<Point>,
    /// Shape and pose parameters, for the sidecar.
    pub params: serde_json::Value,
}

/// A source of bodies on one fixed topology.
pub trait BodyGenerator: Sync {
    /// Short name for metadata.
    fn name(&self) -> &'static str;
    /// Triangles of the topology.
    fn faces(&self) -> &[[u32; 3]];
    /// Vertices that may be sampled as points.
    fn sample_ids(&self) -> Vec<u32>;
    /// The body of identity `identity` in pose `pose` (pose 0 = rest); `max_yaw` bounds the root yaw.
    ///
    /// # Errors
    /// Generator-specific (missing assets).
    fn body(&self, identity: u64, pose: u64, max_yaw: f64) -> Result<Sample, DataError>;
}

impl BodyGenerator for BodyModel {
    fn name(&self) -> &'static str {
        "makehuman"
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn sample_ids(&self) -> Vec<u32> {
        self.sample_ids.clone()
    }
    fn body(&self, identity: u64, pose: u64, max_yaw: f64) -> Result<Sample, DataError> {
        let shape = if identity == 0 { ShapeParams::default() } else { ShapeParams::random_adult(&mut ChaCha8Rng::seed_from_u64(identity)) };
        let mut rng = ChaCha8Rng::seed_from_u64(pose ^ 0x5eed_0f_9053);
        let pose_params = if pose == 0 { PoseParams::sample(crate::pose::PoseFamily::Rest, 0.0, &mut rng) } else { PoseParams::sample_mixture(max_yaw, &mut rng) };
        let body = self.generate(&shape, &pose_params.angles(self))?;
        let params = serde_json::json!({ "identity": identity, "pose": pose, "shape": shape, "pose_params": pose_params });
        Ok(Sample { vertices: body.vertices, params })
    }
}

impl BodyGenerator for ProceduralBody {
    fn name(&self) -> &'static str {
        "procedural"
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn sample_ids(&self) -> Vec<u32> {
        (0..self.len() as u32).collect()
    }
    fn body(&self, identity: u64, pose: u64, _max_yaw: f64) -> Result<Sample, DataError> {
        let shape = ProceduralBody::random_shape(identity);
        let vertices = self.generate(&shape, pose);
        Ok(Sample { vertices, params: serde_json::json!({ "identity": identity, "pose": pose, "shape": shape }) })
    }
}

/// Mixes a run seed and an index into a per-item seed (SplitMix64), never 0.
pub fn item_seed(seed: u64, index: u64) -> u64 {
    tm_geom::sampling::mix_seed(seed, index).max(1)
}

/// Options of a training set.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Number of bodies.
    pub count: usize,
    /// Shared vertex IDs stored per body (the pool the trainer samples from).
    pub pool: usize,
    /// Root yaw bound (radians); the trainer adds its own rotation augmentation.
    pub max_yaw: f64,
    /// Run seed.
    pub seed: u64,
}

#[derive(Serialize)]
struct TrainMeta<'a> {
    kind: &'a str,
    generator: &'a str,
    count: usize,
    pool: usize,
    seed: u64,
    max_yaw: f64,
    ids: Vec<u32>,
}

fn pool_ids(generator: &dyn BodyGenerator, pool: usize) -> Result<(Vec<u32>, Sample), DataError> {
    let reference = generator.body(0, 0, 0.0)?;
    let candidates = generator.sample_ids();
    let pts: Vec<Point> = candidates.iter().map(|&i| reference.vertices[i as usize]).collect();
    let chosen = tm_geom::sampling::farthest_point_sampling(&pts, pool, 0);
    Ok((chosen.into_iter().map(|k| candidates[k]).collect(), reference))
}

/// Writes a training set into `out` (created; files written atomically). Returns the pool size.
///
/// # Errors
/// Generator failures or unwritable output.
pub fn generate_train(generator: &dyn BodyGenerator, out: &Path, opts: &TrainOptions, progress: &(dyn Fn(usize) + Sync)) -> Result<usize, DataError> {
    if opts.count == 0 {
        return Err(DataError::Invalid("--count must be at least 1".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let (ids, reference) = pool_ids(generator, opts.pool)?;
    let pool = ids.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let bodies: Vec<(Vec<f32>, String)> = (0..opts.count)
        .into_par_iter()
        .map(|i| {
            let s = generator.body(item_seed(opts.seed, 2 * i as u64), item_seed(opts.seed, 2 * i as u64 + 1), opts.max_yaw)?;
            let flat: Vec<f32> = ids.iter().flat_map(|&v| s.vertices[v as usize]).collect();
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n % 100 == 0 || n == opts.count {
                progress(n);
            }
            Ok((flat, s.params.to_string()))
        })
        .collect::<Result<_, DataError>>()?;
    let mut values = Vec::with_capacity(opts.count * pool * 3);
    let mut params = String::new();
    for (flat, p) in &bodies {
        values.extend_from_slice(flat);
        params.push_str(p);
        params.push('\n');
    }
    drop(bodies);
    write_atomic(&out.join("points.npy"), &tm_geom::io::npy::encode_f32(&values, &[opts.count, pool, 3]))?;
    write_atomic(&out.join("params.jsonl"), params.as_bytes())?;
    let meta = TrainMeta { kind: "train", generator: generator.name(), count: opts.count, pool, seed: opts.seed, max_yaw: opts.max_yaw, ids };
    write_atomic(&out.join("meta.json"), serde_json::to_string_pretty(&meta).expect("meta").as_bytes())?;
    let template = Mesh { points: reference.vertices, faces: generator.faces().to_vec(), ..Default::default() };
    write_atomic(&out.join("template.ply"), &encode_shape(&template, Format::Ply, &out.join("template.ply"))?)?;
    let readme = format!(
        "# Training set\n\nGenerated by `transmatch data generate --kind train` with the `{}` body generator.\n\n\
         - {} bodies, seed {}; identity and pose of body i come from seeds derived from (seed, i).\n\
         - Shapes: random adults (body-model-assets.md §4.2 recommended ranges, random local targets).\n\
         - Poses: SURREAL-like mixture (walk 0.3, arms up 0.2, sit 0.15, bend 0.15, random 0.2), root yaw within ±{:.2} rad.\n\
         - `points.npy` `[{}, {}, 3]` f32, metres, Y up, +Z front: each body at the same {} vertex IDs \
         (`meta.json` `ids`, farthest-point sampled on the default body, cavities excluded).\n\
           A trainer samples its training points per pair from this pool.\n\
         - `params.jsonl`: per-body parameters. `template.ply`: the default body with faces.\n",
        generator.name(), opts.count, opts.seed, opts.max_yaw, opts.count, pool, pool
    );
    write_atomic(&out.join("README.md"), readme.as_bytes())?;
    Ok(pool)
}

/// Variant of a pair set.
#[derive(Debug, Clone, Default)]
pub struct PairOptions {
    /// Number of ordered pairs.
    pub count: usize,
    /// Distinct identities and poses per identity in the body pool (FAUST: 10 × 10).
    pub identities: usize,
    /// Poses per identity.
    pub poses: usize,
    /// Points per cloud; `None` = full-resolution meshes.
    pub points: Option<usize>,
    /// Gaussian noise σ (metres) added to both clouds.
    pub noise: f32,
    /// Fraction of each cloud replaced by outliers.
    pub outliers: f32,
    /// A and B sampled at different densities and different surface points (not vertices).
    pub resample: bool,
    /// One side of A cut away by a random plane.
    pub partial: bool,
    /// Root yaw bound (radians).
    pub max_yaw: f64,
    /// Run seed.
    pub seed: u64,
}

/// A cloud drawn from a body: positions, and for each point the topology vertex nearest to it.
struct Drawn {
    points: Vec<Point>,
    vertex: Vec<u32>,
}

/// Random points on the surface (area-uniform), each with its nearest triangle corner.
fn surface_points(vertices: &[Point], faces: &[[u32; 3]], allowed: &[bool], n: usize, rng: &mut impl Rng) -> Drawn {
    let tri_area = |f: &[u32; 3]| {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let x = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
    };
    let usable: Vec<&[u32; 3]> = faces.iter().filter(|f| f.iter().all(|&i| allowed[i as usize])).collect();
    let mut cdf = Vec::with_capacity(usable.len());
    let mut acc = 0.0f64;
    for f in &usable {
        acc += tri_area(f) as f64;
        cdf.push(acc);
    }
    let mut points = Vec::with_capacity(n);
    let mut vertex = Vec::with_capacity(n);
    for _ in 0..n {
        let r = rng.random_range(0.0..acc);
        let f = usable[cdf.partition_point(|&c| c < r).min(usable.len() - 1)];
        let (mut s, mut t): (f32, f32) = (rng.random(), rng.random());
        if s + t > 1.0 {
            (s, t) = (1.0 - s, 1.0 - t);
        }
        let w = [1.0 - s - t, s, t];
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        points.push([0, 1, 2].map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k]));
        let best = (0..3).max_by(|&i, &j| w[i].total_cmp(&w[j])).expect("three corners");
        vertex.push(f[best]);
    }
    Drawn { points, vertex }
}

fn off_bytes(points: &[Point], faces: &[[u32; 3]], path: &Path) -> Result<Vec<u8>, DataError> {
    let mesh = Mesh { points: points.to_vec(), faces: faces.to_vec(), ..Default::default() };
    Ok(encode_shape(&mesh, Format::Off, path)?)
}

/// Writes a pair set into `out` in the authors' layout. Returns the number of pairs.
///
/// # Errors
/// Bad options, generator failures or unwritable output.
pub fn generate_pairs(generator: &dyn BodyGenerator, out: &Path, opts: &PairOptions, progress: &(dyn Fn(usize) + Sync)) -> Result<usize, DataError> {
    if opts.count == 0 || opts.identities == 0 || opts.poses == 0 {
        return Err(DataError::Invalid("--count, identities and poses must be at least 1".into()));
    }
    let n_bodies = opts.identities * opts.poses;
    if n_bodies < 2 {
        return Err(DataError::Invalid("a pair set needs at least two bodies".into()));
    }
    if let Some(p) = opts.points {
        if p < 16 {
            return Err(DataError::Invalid(format!("--points {p}: at least 16 points per cloud")));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let mut rng = ChaCha8Rng::seed_from_u64(item_seed(opts.seed, 0xface));
    let id_seeds: Vec<u64> = (0..opts.identities).map(|i| item_seed(opts.seed ^ 0x1d, i as u64)).collect();
    let pose_seeds: Vec<u64> = (0..n_bodies).map(|i| item_seed(opts.seed ^ 0x905e, i as u64)).collect();
    let mut pairs = Vec::with_capacity(opts.count);
    while pairs.len() < opts.count {
        let a = rng.random_range(0..n_bodies);
        let b = rng.random_range(0..n_bodies);
        if a != b {
            pairs.push((a, b, rng.random::<u64>()));
        }
    }
    let faces = generator.faces();
    let reference = generator.body(0, 0, 0.0)?.vertices;
    let sample_ids = generator.sample_ids();
    let n_vertices = reference.len();
    let mut allowed = vec![false; n_vertices];
    for &i in &sample_ids {
        allowed[i as usize] = true;
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    pairs.par_iter().enumerate().try_for_each(|(k, &(ia, ib, pair_seed))| -> Result<(), DataError> {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed);
        let body = |i: usize| generator.body(id_seeds[i / opts.poses], pose_seeds[i], opts.max_yaw);
        let (sa, sb) = (body(ia)?, body(ib)?);
        let dir = out.join(format!("{k:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
        let mut files: Vec<(&str, Vec<u8>)> = Vec::new();
        let (mut a_pts, mut b_pts, mut gt): (Vec<Point>, Vec<Point>, Vec<i64>);
        match opts.points {
            None if !opts.resample => {
                // Full resolution: B's vertices shuffled so the matching is not the identity.
                let mut perm: Vec<u32> = (0..n_vertices as u32).collect();
                perm.shuffle(&mut rng);
                let mut inv = vec![0u32; n_vertices];
                for (new, &old) in perm.iter().enumerate() {
                    inv[old as usize] = new as u32;
                }
                a_pts = sa.vertices.clone();
                b_pts = perm.iter().map(|&o| sb.vertices[o as usize]).collect();
                let b_faces: Vec<[u32; 3]> = faces.iter().map(|f| f.map(|v| inv[v as usize])).collect();
                gt = (0..n_vertices).map(|v| inv[v] as i64).collect();
                files.push(("A.off", off_bytes(&a_pts, faces, &dir.join("A.off"))?));
                if opts.noise > 0.0 || opts.outliers > 0.0 || opts.partial {
                    perturb(&mut a_pts, &mut b_pts, &mut gt, opts, &mut rng);
                    files[0] = ("A.off", off_bytes(&a_pts, if opts.partial || opts.outliers > 0.0 { &[] } else { faces }, &dir.join("A.off"))?);
                }
                files.push(("B.off", off_bytes(&b_pts, if opts.outliers > 0.0 { &[] } else { &b_faces }, &dir.join("B.off"))?));
                if opts.outliers > 0.0 {
                    files.push(("B_full.off", off_bytes(&perm.iter().map(|&o| sb.vertices[o as usize]).collect::<Vec<_>>(), &b_faces, &dir.join("B_full.off"))?));
                    files.push(("B_vertex.txt", (0..b_pts.len()).map(|i| format!("{}\n", i.min(n_vertices - 1))).collect::<String>().into_bytes()));
                }
            }
            _ => {
                let target = opts.points.unwrap_or(n_vertices / 2);
                let (da, db) = if opts.resample {
                    // Different densities and different surface points for A and B.
                    let na = rng.random_range(target * 7 / 10..=target * 13 / 10).max(16);
                    let nb = rng.random_range(target * 7 / 10..=target * 13 / 10).max(16);
                    (surface_points(&sa.vertices, faces, &allowed, na, &mut rng), surface_points(&sb.vertices, faces, &allowed, nb, &mut rng))
                } else {
                    let fps = |s: &Sample, rng: &mut ChaCha8Rng| {
                        let pts: Vec<Point> = sample_ids.iter().map(|&i| s.vertices[i as usize]).collect();
                        let chosen = tm_geom::sampling::farthest_point_sampling(&pts, target, rng.random_range(0..pts.len()));
                        let vertex: Vec<u32> = chosen.iter().map(|&c| sample_ids[c]).collect();
                        Drawn { points: vertex.iter().map(|&v| s.vertices[v as usize]).collect(), vertex }
                    };
                    (fps(&sa, &mut rng), fps(&sb, &mut rng))
                };
                // Ground truth by nearest vertex on the reference body: A's vertex → B's point.
                let b_on_ref: Vec<Point> = db.vertex.iter().map(|&v| reference[v as usize]).collect();
                let b_index = tm_geom::spatial::PointIndex::new(&b_on_ref);
                gt = da.vertex.iter().map(|&v| b_index.nearest(&reference[v as usize]).0 as i64).collect();
                a_pts = da.points;
                b_pts = db.points;
                let b_vertex = db.vertex;
                perturb(&mut a_pts, &mut b_pts, &mut gt, opts, &mut rng);
                files.push(("A.off", off_bytes(&a_pts, &[], &dir.join("A.off"))?));
                files.push(("B.off", off_bytes(&b_pts, &[], &dir.join("B.off"))?));
                files.push(("B_full.off", off_bytes(&sb.vertices, faces, &dir.join("B_full.off"))?));
                let mut bv = String::with_capacity(b_pts.len() * 6);
                // Outliers appended to B have no surface vertex: map them to their nearest.
                let full_index = (b_pts.len() > b_vertex.len()).then(|| tm_geom::spatial::PointIndex::new(&sb.vertices));
                for i in 0..b_pts.len() {
                    let v = b_vertex.get(i).copied().unwrap_or_else(|| full_index.as_ref().expect("built for outliers").nearest(&b_pts[i]).0 as u32);
                    let _ = writeln!(bv, "{v}");
                }
                files.push(("B_vertex.txt", bv.into_bytes()));
            }
        }
        let mut text = String::with_capacity(gt.len() * 6);
        for g in &gt {
            let _ = writeln!(text, "{g}");
        }
        files.push(("gt_matching_A_to_B.txt", text.into_bytes()));
        let meta = serde_json::json!({ "A": sa.params, "B": sb.params, "body_a": ia, "body_b": ib });
        files.push(("pair.json", serde_json::to_vec_pretty(&meta).expect("json")));
        for (name, bytes) in files {
            write_atomic(&dir.join(name), &bytes)?;
        }
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(n);
        Ok(())
    })?;
    write_atomic(&out.join("README.md"), pair_readme(generator.name(), opts).as_bytes())?;
    Ok(pairs.len())
}

/// Noise, outliers and the partial cut, applied to both clouds, keeping `gt` consistent.
fn perturb(a: &mut Vec<Point>, b: &mut Vec<Point>, gt: &mut Vec<i64>, opts: &PairOptions, rng: &mut ChaCha8Rng) {
    if opts.partial {
        // Cut A by a random plane through a point near its centre, keeping 55–80 % of it.
        let theta = rng.random_range(0.0..std::f32::consts::TAU);
        let normal = [theta.cos(), rng.random_range(-0.5..0.5), theta.sin()];
        let mut proj: Vec<f32> = a.iter().map(|p| normal[0] * p[0] + normal[1] * p[1] + normal[2] * p[2]).collect();
        proj.sort_by(f32::total_cmp);
        let keep_frac = rng.random_range(0.55..0.8);
        let offset = proj[((proj.len() as f32 * keep_frac) as usize).min(proj.len() - 1)];
        let kept = tm_geom::augment::planar_cut(a, normal, offset);
        *a = kept.iter().map(|&i| a[i]).collect();
        *gt = kept.iter().map(|&i| gt[i]).collect();
    }
    if opts.noise > 0.0 {
        tm_geom::augment::gaussian_noise(a, opts.noise, rng);
        tm_geom::augment::gaussian_noise(b, opts.noise, rng);
    }
    if opts.outliers > 0.0 {
        // Outliers are appended (A's get gt −1), so every surface point keeps its ground truth.
        for (cloud, is_a) in [(&mut *a, true), (&mut *b, false)] {
            let n_out = (cloud.len() as f32 * opts.outliers).round() as usize;
            let mut extra = cloud.clone();
            let chosen = tm_geom::augment::outliers(&mut extra, n_out as f32 / cloud.len().max(1) as f32, rng);
            cloud.extend(chosen.iter().map(|&i| extra[i]));
            if is_a {
                gt.extend(std::iter::repeat_n(-1, chosen.len()));
            }
        }
    }
}

fn pair_readme(generator: &str, o: &PairOptions) -> String {
    let res = match o.points {
        None if o.resample => "surface resampling at about half the vertex count".to_string(),
        None => "full-resolution meshes (B's vertices shuffled; ground truth is the vertex permutation)".to_string(),
        Some(n) if o.resample => format!("about {n} random surface points per cloud (A and B at different densities, 70–130 %)"),
        Some(n) => format!("{n} points per cloud, farthest-point sampled from the vertices (random start, different for A and B)"),
    };
    format!(
        "# Pair set\n\nGenerated by `transmatch data generate --kind pairs` with the `{generator}` body generator, seed {}.\n\n\
         - {} ordered pairs (A ≠ B) drawn from {} identities × {} poses (SURREAL-like pose mixture, root yaw within ±{:.2} rad).\n\
         - Sampling: {res}.\n\
         - Noise σ = {} m; outliers: {} of each cloud appended uniformly in the enlarged bounding box (A's get ground truth −1); partial: {}.\n\
         - Layout: `NNN/A.off`, `NNN/B.off`, `NNN/gt_matching_A_to_B.txt` (row i: index in B of the point matching A's point i, −1 = none).\n\
           Ground truth of subsampled or resampled clouds: A's point → its nearest body vertex → the B point whose vertex is nearest on the default body.\n\
           `B_full.off` + `B_vertex.txt` (each B point's vertex) let geodesics be measured on B's full surface.\n\
         - `pair.json`: both bodies' parameters. Units: metres, Y up, +Z front.\n",
        o.seed, o.count, o.identities, o.poses, o.max_yaw, o.noise, o.outliers, if o.partial { "A cut by a random plane, 55–80 % kept" } else { "no" }
    )
}
