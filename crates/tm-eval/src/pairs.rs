//! Pair sets in the authors' layout (docs/method.md): `<set>/<NNN>/A.off`, `B.off`,
//! `gt_matching_A_to_B.txt`, and, when B is a subsampled cloud, `B_full.off` + `B_vertex.txt`
//! so geodesics are measured on B's full surface. Geodesic tables are cached next to each pair.
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use sha2::{Digest, Sha256};
use tm_geom::geodesic::Graph;
use tm_geom::io::{read_shape, write_atomic};
use tm_geom::{IoError, Mesh};

/// Largest B for which the whole `[n_B, n_B]` table is computed and cached; larger shapes get
/// per-query Dijkstra.
pub const MAX_TABLE_POINTS: usize = 4096;
/// Neighbours of the k-NN graph used when B has no surface at all.
pub const KNN_FALLBACK: usize = 8;
const CACHE_FILE: &str = "geodesics_B.cache";

/// Errors of pair-set loading and evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading a shape failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A file of the set is malformed.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// One evaluation pair.
pub struct Pair {
    /// Directory name (`NNN`).
    pub name: String,
    /// The pair directory.
    pub dir: PathBuf,
    /// Shape A (the one every point of which gets an index in B).
    pub a: Mesh,
    /// Shape B.
    pub b: Mesh,
    /// Row i: index in B matching A's point i; `None` where A's point has no counterpart.
    pub gt: Vec<Option<usize>>,
    /// B's full surface and each B point's vertex on it, when given.
    pub b_surface: Option<(Mesh, Vec<usize>)>,
    /// The body region of each of A's points (`A_region.txt`: one name a line, `-` for none),
    /// when the set labels them.
    pub regions: Option<Vec<String>>,
}

/// The pair directories of a set, sorted by name.
///
/// # Errors
/// An unreadable directory or one without any pair.
pub fn list_pairs(set: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let entries = std::fs::read_dir(set).map_err(|e| IoError::Io { path: set.to_path_buf(), cause: e })?;
    let has = |p: &Path, stem: &str| ["off", "ply", "obj"].iter().any(|e| p.join(format!("{stem}.{e}")).is_file());
    let mut dirs = Vec::new();
    for p in entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()) {
        if has(&p, "A") {
            dirs.push(p);
        } else if has(&p, "B") || p.join("gt_matching_A_to_B.txt").is_file() {
            // Half a pair is an error, not a pair to skip without a word.
            return Err(EvalError::Invalid { path: p, reason: "a pair directory without A (A.off, A.ply or A.obj)".into() });
        }
    }
    // Numeric order of names (`1000` after `999`, not before `101`).
    alphanumeric_sort::sort_path_slice(&mut dirs);
    if dirs.is_empty() {
        return Err(EvalError::Invalid {
            path: set.to_path_buf(),
            reason: "no pair directories (NNN/A.off, B.off, gt_matching_A_to_B.txt)".into(),
        });
    }
    Ok(dirs)
}

fn read_indices(path: &Path, bound: usize, allow_negative: bool) -> Result<Vec<Option<usize>>, EvalError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.to_path_buf(), cause: e })?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let bad = |reason: String| EvalError::Invalid { path: path.to_path_buf(), reason: format!("line {}: {reason}", k + 1) };
        // Integers only: `nan`, `-0.5` or `1.7` are errors, not silently index 0 or 1.
        let v: i64 = t.split_whitespace().next().unwrap_or("").parse::<i64>().map_err(|_| {
            let shown: String = t.chars().take(40).collect();
            bad(format!("`{shown}` is not an integer index"))
        })?;
        if v < 0 {
            if !allow_negative {
                return Err(bad(format!("negative index {v}")));
            }
            out.push(None);
        } else if v as usize >= bound {
            return Err(bad(format!("index {v} out of range ({bound} points)")));
        } else {
            out.push(Some(v as usize));
        }
    }
    Ok(out)
}

/// Region labels of A's points, if the file exists: one short name per line.
fn read_regions(path: &Path, n: usize) -> Result<Option<Vec<String>>, EvalError> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.to_path_buf(), cause: e })?;
    let labels: Vec<String> = tm_geom::io::region_labels(&text).into_iter().map(str::to_string).collect();
    if labels.len() != n {
        return Err(EvalError::Invalid { path: path.to_path_buf(), reason: format!("{} labels, but A has {n} points", labels.len()) });
    }
    if let Some((k, bad)) =
        labels.iter().enumerate().find(|(_, l)| l.len() > 32 || !l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
    {
        let shown: String = bad.chars().take(32).collect();
        return Err(EvalError::Invalid { path: path.to_path_buf(), reason: format!("line {}: `{shown}` is not a region name", k + 1) });
    }
    Ok(Some(labels))
}

impl Pair {
    /// Loads one pair directory and checks its files against each other.
    ///
    /// # Errors
    /// Missing files, unreadable shapes, ground truth of the wrong length or out of range.
    pub fn load(dir: &Path) -> Result<Pair, EvalError> {
        let pick = |stem: &str| {
            ["off", "ply", "obj"]
                .iter()
                .map(|e| dir.join(format!("{stem}.{e}")))
                .find(|p| p.is_file())
                .unwrap_or_else(|| dir.join(format!("{stem}.off")))
        };
        Pair::from_files(&pick("A"), &pick("B"), &dir.join("gt_matching_A_to_B.txt"))
    }

    /// A pair from explicit files; `B_full.off` and `B_vertex.txt` beside B are used when present.
    ///
    /// # Errors
    /// As [`Pair::load`].
    pub fn from_files(a_path: &Path, b_path: &Path, gt_path: &Path) -> Result<Pair, EvalError> {
        let dir = b_path.parent().unwrap_or(Path::new("."));
        let a = read_shape(a_path)?;
        let b = read_shape(b_path)?;
        let gt = read_indices(gt_path, b.len(), true)?;
        if gt.len() != a.len() {
            return Err(EvalError::Invalid {
                path: gt_path.to_path_buf(),
                reason: format!("{} rows, but A has {} points", gt.len(), a.len()),
            });
        }
        if gt.iter().all(Option::is_none) {
            return Err(EvalError::Invalid {
                path: gt_path.to_path_buf(),
                reason: "no point of A has a counterpart (every row is negative): nothing to score".into(),
            });
        }
        let full = ["B_full.off", "B_full.ply"].iter().map(|f| dir.join(f)).find(|p| p.is_file()).unwrap_or_else(|| dir.join("B_full.off"));
        let b_surface = if full.is_file() {
            // Relative to B's origin, so that its positions and B's compare.
            let mesh = read_shape(&full)?.rebased(b.origin);
            let vpath = dir.join("B_vertex.txt");
            let v: Vec<usize> = read_indices(&vpath, mesh.len(), false)?.into_iter().flatten().collect();
            if v.len() != b.len() {
                return Err(EvalError::Invalid { path: vpath, reason: format!("{} rows, but B has {} points", v.len(), b.len()) });
            }
            Some((mesh, v))
        } else {
            None
        };
        let regions = read_regions(&a_path.with_file_name("A_region.txt"), a.len())?;
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        Ok(Pair { name, dir: dir.to_path_buf(), a, b, gt, b_surface, regions })
    }

    /// The graph geodesics are measured on and each B point's node in it.
    fn graph(&self) -> Result<(Graph, Vec<usize>), EvalError> {
        let bad = |e: tm_geom::GeomError| EvalError::Invalid { path: self.dir.clone(), reason: format!("B's surface: {e}") };
        Ok(match &self.b_surface {
            Some((mesh, v)) => (Graph::from_mesh(mesh).map_err(bad)?, v.clone()),
            None if !self.b.faces.is_empty() => (Graph::from_mesh(&self.b).map_err(bad)?, (0..self.b.len()).collect()),
            None => (Graph::knn(&self.b.points, KNN_FALLBACK).map_err(bad)?, (0..self.b.len()).collect()),
        })
    }

    fn cache_key(&self) -> String {
        let mut h = Sha256::new();
        let mesh = self.b_surface.as_ref().map(|s| &s.0).unwrap_or(&self.b);
        for p in &mesh.points {
            for c in p {
                h.update(c.to_le_bytes());
            }
        }
        for f in &mesh.faces {
            for c in f {
                h.update(c.to_le_bytes());
            }
        }
        if let Some((_, v)) = &self.b_surface {
            for &i in v {
                h.update((i as u64).to_le_bytes());
            }
        }
        h.update((self.b.len() as u64).to_le_bytes());
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Normalised geodesic distances between B's points.
pub enum PairGeodesics {
    /// The whole `[n_B, n_B]` table, divided by the diameter.
    Table {
        /// Number of B points.
        n: usize,
        /// Row-major distances.
        d: Vec<f32>,
    },
    /// Per-query Dijkstra on a large surface.
    Graph {
        /// The graph.
        graph: Graph,
        /// Node of each B point.
        node: Vec<usize>,
        /// Largest geodesic distance (double-sweep estimate).
        diameter: f32,
    },
}

impl PairGeodesics {
    /// Computes (or reads from `geodesics_B.cache` beside the pair) the geodesics of B.
    /// The cache holds u16-quantised distances and the SHA-256 of B's geometry, so it is
    /// recomputed whenever B changes.
    ///
    /// # Errors
    /// A B surface whose graph cannot be built.
    pub fn for_pair(pair: &Pair, use_cache: bool) -> Result<PairGeodesics, EvalError> {
        let n = pair.b.len();
        let (graph, node) = pair.graph()?;
        if n > MAX_TABLE_POINTS {
            // Double sweep from a few starts: a tight lower bound of the diameter on bodies.
            let mut start = node[0];
            let mut diameter = 0f32;
            for _ in 0..4 {
                let d = graph.dijkstra(start);
                let (far, &dist) =
                    d.iter().enumerate().filter(|(_, x)| x.is_finite()).max_by(|a, b| a.1.total_cmp(b.1)).expect("source reaches itself");
                diameter = diameter.max(dist);
                start = far;
            }
            return Ok(PairGeodesics::Graph { graph, node, diameter: diameter.max(f32::MIN_POSITIVE) });
        }
        let key = pair.cache_key();
        let cache = pair.dir.join(CACHE_FILE);
        if use_cache {
            if let Ok(bytes) = std::fs::read(&cache) {
                if bytes.len() == 64 + 2 * n * n && bytes[..64] == *key.as_bytes() {
                    let d = bytes[64..].chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f32 / 65535.0).collect();
                    return Ok(PairGeodesics::Table { n, d });
                }
            }
        }
        let mut d = vec![0f32; n * n];
        let n_nodes = graph.len();
        d.par_chunks_mut(n).zip(node.par_iter()).for_each(|(row, &s)| {
            let all = graph.dijkstra(s);
            debug_assert_eq!(all.len(), n_nodes);
            for (j, &t) in node.iter().enumerate() {
                row[j] = all[t];
            }
        });
        let diameter = d.iter().copied().filter(|x| x.is_finite()).fold(0.0f32, f32::max).max(f32::MIN_POSITIVE);
        // Unreachable pairs (a disconnected k-NN graph) count as the diameter. Stored in 16 bits
        // (1.5e-5 of the diameter) and used as stored, so that a run scores the same with or
        // without the cache.
        let quantised: Vec<u16> =
            d.iter().map(|&x| ((if x.is_finite() { x / diameter } else { 1.0 }).clamp(0.0, 1.0) * 65535.0).round() as u16).collect();
        let d: Vec<f32> = quantised.iter().map(|&q| q as f32 / 65535.0).collect();
        if use_cache {
            let mut bytes = Vec::with_capacity(64 + 2 * n * n);
            bytes.extend_from_slice(key.as_bytes());
            for &q in &quantised {
                bytes.extend_from_slice(&q.to_le_bytes());
            }
            // A read-only set still evaluates; the cache is an optimisation.
            let _ = write_atomic(&cache, &bytes);
        }
        Ok(PairGeodesics::Table { n, d })
    }

    /// Per-point errors of a map A → B: `geo(pred_i, gt_i)`, `None` rows (no ground truth) skipped.
    ///
    /// # Errors
    /// A map of the wrong length or with an index outside B.
    pub fn errors(&self, pair: &Pair, predicted: &[usize]) -> Result<Vec<f32>, EvalError> {
        if predicted.len() != pair.gt.len() {
            return Err(EvalError::Invalid {
                path: pair.dir.clone(),
                reason: format!("map has {} rows, A has {} points", predicted.len(), pair.gt.len()),
            });
        }
        if let Some(&bad) = predicted.iter().find(|&&p| p >= pair.b.len()) {
            return Err(EvalError::Invalid {
                path: pair.dir.clone(),
                reason: format!("map index {bad} outside B ({} points)", pair.b.len()),
            });
        }
        let rows: Vec<(usize, usize)> = predicted.iter().zip(&pair.gt).filter_map(|(&p, g)| g.map(|g| (p, g))).collect();
        Ok(match self {
            PairGeodesics::Table { n, d } => rows.iter().map(|&(p, g)| d[g * n + p]).collect(),
            PairGeodesics::Graph { graph, node, diameter } => {
                // One Dijkstra per distinct ground-truth point, stopped once its predicted points
                // are reached (a good map's errors are a small ball of the surface).
                let mut by_gt: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
                for (k, &(_, g)) in rows.iter().enumerate() {
                    by_gt.entry(g).or_default().push(k);
                }
                let groups: Vec<(usize, Vec<usize>)> = by_gt.into_iter().collect();
                let parts: Vec<Vec<(usize, f32)>> = groups
                    .par_iter()
                    .map(|(g, ks)| {
                        let targets: Vec<usize> = ks.iter().map(|&k| node[rows[k].0]).collect();
                        let dist = graph.dijkstra_to(node[*g], &targets);
                        ks.iter().zip(dist).map(|(&k, d)| (k, (d / diameter).min(1.0))).collect()
                    })
                    .collect();
                let mut out = vec![0f32; rows.len()];
                for (k, e) in parts.into_iter().flatten() {
                    out[k] = e;
                }
                out
            }
        })
    }
}
