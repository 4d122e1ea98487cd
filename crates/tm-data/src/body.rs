//! The MakeHuman body model (docs/body-model.md §3–§7): base mesh, shape targets mixed by the
//! macro formula, a skeleton regressed from the shaped mesh, and linear blend skinning onto the
//! 12 272-vertex `notoes` topology. All rig maths in `f64`, in Blender's frame B.
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use rayon::prelude::*;
use serde::Deserialize;

use crate::region::Region;
use crate::shape::ShapeParams;
use crate::DataError;
use tm_geom::linalg;

/// A 3-vector of the rig maths.
type V3 = linalg::Vec3<f64>;
/// A 3×3 matrix of the rig maths.
type M3 = linalg::Mat3<f64>;

/// Vertices of the MakeHuman base mesh (hm08).
pub const BASE_VERTICES: usize = 19_158;
/// Base vertices `0..BODY_VERTICES` form the closed `body` group.
pub const BODY_VERTICES: usize = 13_380;
/// Vertices of the output topology `notoes.obj`.
pub const OUTPUT_VERTICES: usize = 12_272;
/// Triangles of the output topology after splitting every quad once.
pub const OUTPUT_TRIANGLES: usize = 24_540;

/// One sparse shape target: `V += w · offsets` on the listed base vertices (frame N, dm).
#[derive(Debug, Clone, Default)]
pub struct Target {
    /// Base-mesh vertex indices.
    pub indices: Vec<u32>,
    /// Offsets, one per index.
    pub offsets: Vec<[f32; 3]>,
}

/// A skeleton bone: parent, roll and the two vertex regressors (means of base vertices).
#[derive(Debug, Clone)]
pub struct Bone {
    /// Bone name (`upperarm01.L`, …).
    pub name: String,
    /// Parent index in [`BodyModel::bones`] (parents come first); `None` for the root.
    pub parent: Option<usize>,
    /// Blender roll, radians.
    pub roll: f64,
    /// Base vertices whose mean is the head.
    pub head: Vec<u32>,
    /// Base vertices whose mean is the tail.
    pub tail: Vec<u32>,
}

/// Per-bone local rotations (Blender "XYZ" Euler, radians, relative to the rest A-pose) and a
/// global root rotation; see [`crate::pose`].
#[derive(Debug, Clone)]
pub struct PoseAngles {
    /// One Euler triple per bone of [`BodyModel::bones`].
    pub euler: Vec<V3>,
    /// Global rotation of the root, frame B.
    pub root: M3,
}

/// A shaped and posed body on the output topology, frame O (Y up, +Z front, metres).
#[derive(Debug, Clone)]
pub struct Body {
    /// `[OUTPUT_VERTICES, 3]`.
    pub vertices: Vec<[f32; 3]>,
}

/// Everything loaded from the assets, ready to generate bodies.
pub struct BodyModel {
    base: Vec<V3>,
    /// `notoes` vertex i is base vertex `output_map[i]`.
    pub output_map: Vec<u32>,
    /// Triangulated `notoes` faces, `[OUTPUT_TRIANGLES, 3]`.
    pub faces: Vec<[u32; 3]>,
    /// Output vertices outside the eye sockets and the mouth: the ones to sample points from.
    pub sample_ids: Vec<u32>,
    /// Output-vertex mirror (left ↔ right), if the table mapped every output vertex.
    pub mirror: Option<Vec<u32>>,
    targets: HashMap<String, Target>,
    /// Bones, parents first.
    pub bones: Vec<Bone>,
    bone_index: HashMap<String, usize>,
    /// Skinning of output vertices: CSR offsets `[OUTPUT_VERTICES + 1]` into `skin`.
    skin_offsets: Vec<u32>,
    skin: Vec<(u16, f64)>,
}

#[derive(Deserialize)]
struct RigEnd {
    strategy: String,
    cube_name: Option<String>,
    vertex_index: Option<u32>,
    vertex_indices: Option<Vec<u32>>,
}

#[derive(Deserialize)]
struct RigBone {
    parent: String,
    roll: f64,
    head: RigEnd,
    tail: RigEnd,
}

#[derive(Deserialize)]
struct Weights {
    weights: HashMap<String, Vec<(u32, f64)>>,
}

#[derive(Deserialize)]
struct Cavities {
    vertex_indices: Vec<u32>,
}

fn read(dir: &Path, rel: &str) -> Result<Vec<u8>, DataError> {
    let path = dir.join(rel);
    std::fs::read(&path).map_err(|e| DataError::io(&path, e))
}

fn bad(dir: &Path, rel: &str, reason: impl Into<String>) -> DataError {
    DataError::Asset { path: dir.join(rel), reason: reason.into() }
}

/// Vertex sets of the `joint-*` groups of `base.obj`, by group name.
type JointCubes = HashMap<String, Vec<u32>>;

/// The parsed `base.obj`: vertices (frame N, dm) and the vertex sets of the `joint-*` groups.
fn parse_base(dir: &Path, rel: &str) -> Result<(Vec<V3>, JointCubes), DataError> {
    let text = String::from_utf8(read(dir, rel)?).map_err(|_| bad(dir, rel, "not UTF-8"))?;
    let mut verts = Vec::with_capacity(BASE_VERTICES);
    let mut groups: HashMap<String, Vec<u32>> = HashMap::new();
    let mut group = String::new();
    for (lineno, line) in text.lines().enumerate() {
        let mut it = line.split_ascii_whitespace();
        match it.next() {
            Some("v") => {
                let mut v = [0.0; 3];
                for c in v.iter_mut() {
                    *c = it.next().and_then(|s| s.parse().ok()).ok_or_else(|| bad(dir, rel, format!("line {}: bad vertex", lineno + 1)))?;
                }
                verts.push(v);
            }
            Some("g") => group = it.next().unwrap_or("").to_string(),
            Some("f") if group.starts_with("joint-") => {
                let set = groups.entry(group.clone()).or_default();
                for tok in it {
                    let idx: u32 = tok
                        .split('/')
                        .next()
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| bad(dir, rel, format!("line {}: bad face", lineno + 1)))?;
                    if !set.contains(&(idx - 1)) {
                        set.push(idx - 1);
                    }
                }
            }
            _ => {}
        }
    }
    if verts.len() != BASE_VERTICES {
        return Err(bad(dir, rel, format!("{} vertices, expected {BASE_VERTICES}", verts.len())));
    }
    Ok((verts, groups))
}

/// `notoes.obj`: vertices (frame N, metres) and polygons (0-based).
fn parse_notoes(dir: &Path, rel: &str) -> Result<(Vec<V3>, Vec<Vec<u32>>), DataError> {
    let text = String::from_utf8(read(dir, rel)?).map_err(|_| bad(dir, rel, "not UTF-8"))?;
    let mut verts = Vec::with_capacity(OUTPUT_VERTICES);
    let mut polys = Vec::new();
    for line in text.lines() {
        let mut it = line.split_ascii_whitespace();
        match it.next() {
            Some("v") => {
                let v: Vec<f64> = it.filter_map(|s| s.parse().ok()).collect();
                if v.len() < 3 {
                    return Err(bad(dir, rel, "bad vertex line"));
                }
                verts.push([v[0], v[1], v[2]]);
            }
            Some("f") => {
                let p: Vec<u32> = it.filter_map(|s| s.split('/').next()?.parse::<u32>().ok()).map(|i| i - 1).collect();
                polys.push(p);
            }
            _ => {}
        }
    }
    if verts.len() != OUTPUT_VERTICES {
        return Err(bad(dir, rel, format!("{} vertices, expected {OUTPUT_VERTICES}", verts.len())));
    }
    Ok((verts, polys))
}

/// Parses one gzip text target `idx dx dy dz` per line.
fn parse_target(bytes: &[u8], path: &Path) -> Result<Target, DataError> {
    let mut text = String::new();
    flate2::read::GzDecoder::new(bytes)
        .read_to_string(&mut text)
        .map_err(|e| DataError::Asset { path: path.to_path_buf(), reason: format!("gzip: {e}") })?;
    let mut t = Target::default();
    for (lineno, line) in text.lines().enumerate() {
        let mut it = line.split_ascii_whitespace();
        let Some(first) = it.next() else { continue };
        let err = || DataError::Asset { path: path.to_path_buf(), reason: format!("line {}: bad target entry", lineno + 1) };
        let idx: u32 = first.parse().map_err(|_| err())?;
        if idx as usize >= BASE_VERTICES {
            return Err(err());
        }
        let mut o = [0f32; 3];
        for c in o.iter_mut() {
            *c = it.next().and_then(|s| s.parse().ok()).ok_or_else(err)?;
        }
        t.indices.push(idx);
        t.offsets.push(o);
    }
    Ok(t)
}

/// `N → B`: `(x, y, z) ↦ 0.1·(x, −z, y)` (dm, Y-up → m, Z-up).
fn n_to_b(v: &V3) -> V3 {
    [0.1 * v[0], -0.1 * v[2], 0.1 * v[1]]
}

/// `B → O`: `(x, y, z) ↦ (x, z, −y)`.
fn b_to_o(v: &V3) -> [f32; 3] {
    [v[0] as f32, v[2] as f32, -v[1] as f32]
}

/// `notoes` vertex i → its `base` twin (4-decimal dm against 6-decimal m), `[OUTPUT_VERTICES]`.
fn output_map(dir: &Path, base: &[V3], notoes: &[V3]) -> Result<Vec<u32>, DataError> {
    let key = |v: &V3, s: f64| [(v[0] * s).round() as i64, (v[1] * s).round() as i64, (v[2] * s).round() as i64];
    let lookup: HashMap<[i64; 3], u32> = base[..BODY_VERTICES].iter().enumerate().map(|(j, v)| (key(v, 1e4), j as u32)).collect();
    let output_map: Vec<u32> = notoes
        .iter()
        .enumerate()
        .map(|(i, v)| {
            lookup.get(&key(v, 1e5)).copied().ok_or_else(|| bad(dir, "data/topology/notoes.obj", format!("vertex {i} has no base twin")))
        })
        .collect::<Result<_, _>>()?;
    Ok(output_map)
}

/// The `notoes` polygons as triangles, each quad split along its shorter diagonal on the rest
/// mesh, `[OUTPUT_TRIANGLES, 3]`.
fn triangulate(dir: &Path, notoes: &[V3], polys: &[Vec<u32>]) -> Result<Vec<[u32; 3]>, DataError> {
    let mut faces = Vec::with_capacity(OUTPUT_TRIANGLES);
    let d2 = |a: u32, b: u32| {
        linalg::dot(&linalg::sub(&notoes[a as usize], &notoes[b as usize]), &linalg::sub(&notoes[a as usize], &notoes[b as usize]))
    };
    for p in polys {
        if p.iter().any(|&i| i as usize >= OUTPUT_VERTICES) {
            return Err(bad(dir, "data/topology/notoes.obj", "face index out of range"));
        }
        match p.as_slice() {
            [a, b, c] => faces.push([*a, *b, *c]),
            [a, b, c, d] => {
                if d2(*a, *c) < d2(*b, *d) {
                    faces.push([*a, *b, *c]);
                    faces.push([*c, *d, *a]);
                } else {
                    faces.push([*a, *b, *d]);
                    faces.push([*d, *b, *c]);
                }
            }
            _ => return Err(bad(dir, "data/topology/notoes.obj", "face is not a triangle or a quad")),
        }
    }
    Ok(faces)
}

/// Output vertices whose base twin is not in a cavity (eye sockets, mouth): the ones points
/// are sampled from.
fn sample_ids(dir: &Path, output_map: &[u32]) -> Result<Vec<u32>, DataError> {
    let cav: Cavities = serde_json::from_slice(&read(dir, crate::assets::CAVITIES_JSON)?)
        .map_err(|e| bad(dir, crate::assets::CAVITIES_JSON, e.to_string()))?;
    let mut in_cavity = vec![false; BASE_VERTICES];
    for &v in &cav.vertex_indices {
        if let Some(f) = in_cavity.get_mut(v as usize) {
            *f = true;
        }
    }
    let sample_ids: Vec<u32> = (0..OUTPUT_VERTICES as u32).filter(|&i| !in_cavity[output_map[i as usize] as usize]).collect();
    Ok(sample_ids)
}

/// The left ↔ right mirror of the output vertices, when the table maps every one.
fn mirror(dir: &Path, output_map: &[u32]) -> Result<Option<Vec<u32>>, DataError> {
    let text = String::from_utf8_lossy(&read(dir, "data/mpfb2/mesh_metadata/hm08.mirror")?).into_owned();
    let mut base_mirror = vec![u32::MAX; BASE_VERTICES];
    for line in text.lines() {
        let f: Vec<&str> = line.split_ascii_whitespace().collect();
        if let [i, j, ..] = f.as_slice() {
            if let (Ok(i), Ok(j)) = (i.parse::<usize>(), j.parse::<u32>()) {
                if i < BASE_VERTICES {
                    base_mirror[i] = j;
                }
            }
        }
    }
    let inverse: HashMap<u32, u32> = output_map.iter().enumerate().map(|(i, &b)| (b, i as u32)).collect();
    let mirror = output_map.iter().map(|&b| inverse.get(&base_mirror[b as usize]).copied()).collect::<Option<Vec<u32>>>();
    Ok(mirror)
}

/// Every macro target and the local groups, parsed in parallel.
fn load_targets(dir: &Path) -> Result<HashMap<String, Target>, DataError> {
    let targets_dir = dir.join("data/mpfb2/targets");
    let mut files = Vec::new();
    collect_targets(&targets_dir, &targets_dir, &mut files)?;
    let targets: HashMap<String, Target> = files
        .par_iter()
        .map(|(name, path)| {
            let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
            Ok((name.clone(), parse_target(&bytes, path)?))
        })
        .collect::<Result<_, DataError>>()?;
    Ok(targets)
}

/// The skeleton, parents first (depth-first from `root`), with each bone's index by name.
fn load_skeleton(dir: &Path, cubes: &JointCubes) -> Result<(Vec<Bone>, HashMap<String, usize>), DataError> {
    let rig_rel = "data/mpfb2/rigs/standard/rig.default.json";
    let rig: HashMap<String, RigBone> = serde_json::from_slice(&read(dir, rig_rel)?).map_err(|e| bad(dir, rig_rel, e.to_string()))?;
    let regressor = |end: &RigEnd| -> Result<Vec<u32>, DataError> {
        let ids = match end.strategy.as_str() {
            "CUBE" => end.cube_name.as_ref().and_then(|c| cubes.get(c)).cloned(),
            "VERTEX" => end.vertex_index.map(|v| vec![v]),
            "MEAN" => end.vertex_indices.clone(),
            _ => None,
        };
        match ids {
            Some(ids) if !ids.is_empty() && ids.iter().all(|&v| (v as usize) < BASE_VERTICES) => Ok(ids),
            _ => Err(bad(dir, rig_rel, format!("unusable joint regressor ({})", end.strategy))),
        }
    };
    let mut children: HashMap<&str, Vec<&str>> = HashMap::new();
    for (name, b) in &rig {
        children.entry(b.parent.as_str()).or_default().push(name.as_str());
    }
    for c in children.values_mut() {
        c.sort_unstable();
    }
    let mut bones = Vec::with_capacity(rig.len());
    let mut bone_index = HashMap::new();
    let mut stack: Vec<(&str, Option<usize>)> = children.get("").into_iter().flatten().map(|&r| (r, None)).collect();
    while let Some((name, parent)) = stack.pop() {
        let b = &rig[name];
        let idx = bones.len();
        bones.push(Bone { name: name.to_string(), parent, roll: b.roll, head: regressor(&b.head)?, tail: regressor(&b.tail)? });
        bone_index.insert(name.to_string(), idx);
        for &c in children.get(name).into_iter().flatten().rev() {
            stack.push((c, Some(idx)));
        }
    }
    if bones.len() != rig.len() || bones.first().map(|b| b.name.as_str()) != Some("root") {
        return Err(bad(dir, rig_rel, "the bones do not form one tree rooted at `root`"));
    }
    Ok((bones, bone_index))
}

/// `(bone, weight)` skinning entries.
type Skin = Vec<(u16, f64)>;

/// Skinning weights of the output vertices, renormalised: CSR offsets `[OUTPUT_VERTICES + 1]`
/// into `(bone, weight)` entries.
fn load_skinning(dir: &Path, bone_index: &HashMap<String, usize>, output_map: &[u32]) -> Result<(Vec<u32>, Skin), DataError> {
    let w_rel = "data/mpfb2/rigs/standard/weights.default.json";
    let weights: Weights = serde_json::from_slice(&read(dir, w_rel)?).map_err(|e| bad(dir, w_rel, e.to_string()))?;
    let mut per_base: Vec<Vec<(u16, f64)>> = vec![Vec::new(); BASE_VERTICES];
    for (bone, list) in &weights.weights {
        let Some(&b) = bone_index.get(bone) else { return Err(bad(dir, w_rel, format!("unknown bone {bone}"))) };
        for &(v, w) in list {
            if (v as usize) < BASE_VERTICES && w > 0.0 {
                per_base[v as usize].push((b as u16, w));
            }
        }
    }
    let mut skin_offsets = vec![0u32];
    let mut skin = Vec::new();
    for (i, &b) in output_map.iter().enumerate() {
        let list = &per_base[b as usize];
        let total: f64 = list.iter().map(|x| x.1).sum();
        if total <= 0.0 {
            return Err(bad(dir, w_rel, format!("output vertex {i} has no skinning weight")));
        }
        skin.extend(list.iter().map(|&(bone, w)| (bone, w / total)));
        skin_offsets.push(skin.len() as u32);
    }
    Ok((skin_offsets, skin))
}

impl BodyModel {
    /// Loads the model from a verified asset directory (see [`crate::assets`]).
    ///
    /// # Errors
    /// Missing or unverified assets, or a file that does not parse as the spec says.
    pub fn load(dir: &Path) -> Result<BodyModel, DataError> {
        crate::assets::verify(dir)?;
        let (base, cubes) = parse_base(dir, "data/mpfb2/3dobjs/base.obj")?;
        let (notoes, polys) = parse_notoes(dir, "data/topology/notoes.obj")?;
        let output_map = output_map(dir, &base, &notoes)?;
        let faces = triangulate(dir, &notoes, &polys)?;
        let sample_ids = sample_ids(dir, &output_map)?;
        let mirror = mirror(dir, &output_map)?;
        let targets = load_targets(dir)?;
        let (bones, bone_index) = load_skeleton(dir, &cubes)?;
        let (skin_offsets, skin) = load_skinning(dir, &bone_index, &output_map)?;
        Ok(BodyModel { base, output_map, faces, sample_ids, mirror, targets, bones, bone_index, skin_offsets, skin })
    }

    /// The body part of every output vertex: the region of its dominant skinning bone,
    /// `[OUTPUT_VERTICES]`.
    pub fn regions(&self) -> Vec<Region> {
        self.skin_offsets
            .windows(2)
            .map(|w| {
                let list = &self.skin[w[0] as usize..w[1] as usize];
                let (bone, _) = list.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).expect("every vertex is skinned");
                Region::of_bone(&self.bones[bone as usize].name)
            })
            .collect()
    }

    /// Index of a bone by name.
    pub fn bone(&self, name: &str) -> Option<usize> {
        self.bone_index.get(name).copied()
    }

    /// Whether a target (path below `targets/`, without `.target.gz`) was loaded.
    pub fn has_target(&self, name: &str) -> bool {
        self.targets.contains_key(name)
    }

    /// The rest shape of all base vertices in frame B (metres), for the given shape.
    ///
    /// # Errors
    /// A target named by the shape that was not loaded.
    pub fn rest_vertices(&self, shape: &ShapeParams) -> Result<Vec<V3>, DataError> {
        let mut v = self.base.clone();
        for (name, w) in shape.target_weights() {
            let t = self.targets.get(&name).ok_or_else(|| DataError::Invalid(format!("shape target `{name}` is not in the assets")))?;
            for (&i, o) in t.indices.iter().zip(&t.offsets) {
                let p = &mut v[i as usize];
                p[0] += w * o[0] as f64;
                p[1] += w * o[1] as f64;
                p[2] += w * o[2] as f64;
            }
        }
        Ok(v.iter().map(n_to_b).collect())
    }

    /// Bone heads and rest frames `R_b` (§5.3) for rest vertices in frame B.
    pub fn rest_frames(&self, rest: &[V3]) -> (Vec<V3>, Vec<M3>) {
        let mean = |ids: &[u32]| {
            let mut s = [0.0; 3];
            for &i in ids {
                s = linalg::add(&s, &rest[i as usize]);
            }
            let n = ids.len() as f64;
            [s[0] / n, s[1] / n, s[2] / n]
        };
        let mut heads = Vec::with_capacity(self.bones.len());
        let mut frames = Vec::with_capacity(self.bones.len());
        for (i, b) in self.bones.iter().enumerate() {
            let h = mean(&b.head);
            let t = mean(&b.tail);
            heads.push(h);
            if i == 0 {
                frames.push(linalg::identity());
                continue;
            }
            let d = linalg::sub(&t, &h);
            let len = linalg::norm(&d);
            let y = if len > 0.0 { [d[0] / len, d[1] / len, d[2] / len] } else { [0.0, 1.0, 0.0] };
            let up = [0.0, 1.0, 0.0];
            let c = linalg::cross(&up, &y);
            let s = linalg::norm(&c);
            let a = if s < 1e-9 {
                if linalg::dot(&up, &y) > 0.0 {
                    linalg::identity()
                } else {
                    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
                }
            } else {
                linalg::axis_angle(&[c[0] / s, c[1] / s, c[2] / s], s.atan2(linalg::dot(&up, &y)))
            };
            frames.push(linalg::mul(&a, &linalg::ry(b.roll)));
        }
        (heads, frames)
    }

    /// Shapes and poses a body (§7) and returns the output vertices in frame O, metres.
    ///
    /// # Errors
    /// A shape target missing from the assets, or a pose with the wrong number of bones.
    pub fn generate(&self, shape: &ShapeParams, pose: &PoseAngles) -> Result<Body, DataError> {
        if pose.euler.len() != self.bones.len() {
            return Err(DataError::Invalid(format!("pose has {} bones, the rig {}", pose.euler.len(), self.bones.len())));
        }
        let rest = self.rest_vertices(shape)?;
        let (heads, frames) = self.rest_frames(&rest);
        // Forward kinematics, parents first.
        let n = self.bones.len();
        let mut wr = vec![linalg::identity(); n];
        let mut wt = vec![[0.0; 3]; n];
        for (c, b) in self.bones.iter().enumerate() {
            let d = linalg::euler_xyz(&pose.euler[c]);
            match b.parent {
                None => {
                    wr[c] = linalg::mul(&pose.root, &d);
                    wt[c] = heads[c];
                }
                Some(p) => {
                    let rpt = linalg::transpose(&frames[p]);
                    wr[c] = linalg::mul(&linalg::mul(&wr[p], &linalg::mul(&rpt, &frames[c])), &d);
                    wt[c] = linalg::add(&linalg::apply(&linalg::mul(&wr[p], &rpt), &linalg::sub(&heads[c], &heads[p])), &wt[p]);
                }
            }
        }
        // Skinning matrices S_b = W_b P_b⁻¹.
        let sr: Vec<M3> = (0..n).map(|b| linalg::mul(&wr[b], &linalg::transpose(&frames[b]))).collect();
        let st: Vec<V3> = (0..n).map(|b| linalg::sub(&wt[b], &linalg::apply(&sr[b], &heads[b]))).collect();
        let vertices = (0..OUTPUT_VERTICES)
            .map(|i| {
                let v = &rest[self.output_map[i] as usize];
                let mut out = [0.0; 3];
                for &(b, w) in &self.skin[self.skin_offsets[i] as usize..self.skin_offsets[i + 1] as usize] {
                    let p = linalg::add(&linalg::apply(&sr[b as usize], v), &st[b as usize]);
                    out = [out[0] + w * p[0], out[1] + w * p[1], out[2] + w * p[2]];
                }
                b_to_o(&out)
            })
            .collect();
        Ok(Body { vertices })
    }
}

fn collect_targets(root: &Path, dir: &Path, out: &mut Vec<(String, std::path::PathBuf)>) -> Result<(), DataError> {
    for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let path = entry.map_err(|e| DataError::io(dir, e))?.path();
        if path.is_dir() {
            collect_targets(root, &path, out)?;
        } else if let Some(name) = path.to_str().and_then(|p| p.strip_suffix(".target.gz")) {
            let rel = Path::new(name).strip_prefix(root).expect("below root").to_string_lossy().replace('\\', "/");
            out.push((rel, path.clone()));
        }
    }
    out.sort();
    Ok(())
}
