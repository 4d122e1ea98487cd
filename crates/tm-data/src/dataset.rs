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
use tm_geom::shard::Shard;
use tm_geom::{Mesh, Point};

use crate::body::BodyModel;
use crate::pose::{HandPose, PoseFamily, PoseParams};
use crate::procedural::ProceduralBody;
use crate::region::Region;
use crate::shape::{Build, ShapeParams};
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

/// The body distribution of a set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Bodies {
    /// The first generator: adults of moderate build ([`ShapeParams::random_adult`]) in the
    /// SURREAL-like mixture ([`crate::pose::MIXTURE`]), rest hands.
    Classic,
    /// Real-population builds ([`ShapeParams::random_adult_wide`]) in the scan-pose mixture
    /// ([`crate::pose::WIDE_MIXTURE`]) with hand poses.
    #[default]
    Wide,
}

/// How one body is drawn: distribution, build, pose families, hands and root yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw<'a> {
    /// The distribution.
    pub bodies: Bodies,
    /// Weight range ([`Bodies::Wide`] only).
    pub build: Build,
    /// Pose families to draw from; `None` = the distribution's own mixture.
    pub poses: Option<&'a [(PoseFamily, f64)]>,
    /// Both hands in this pose; `None` = drawn ([`Bodies::Wide`] only).
    pub hands: Option<HandPose>,
    /// Root yaw bound (radians, uniform in ±max_yaw).
    pub max_yaw: f64,
}

impl Draw<'static> {
    /// The distribution's defaults with a yaw bound.
    pub fn new(bodies: Bodies, max_yaw: f64) -> Draw<'static> {
        Draw { bodies, build: Build::Any, poses: None, hands: None, max_yaw }
    }
}

/// A source of bodies on one fixed topology.
pub trait BodyGenerator: Sync {
    /// Short name for metadata.
    fn name(&self) -> &'static str;
    /// Triangles of the topology.
    fn faces(&self) -> &[[u32; 3]];
    /// Vertices that may be sampled as points.
    fn sample_ids(&self) -> Vec<u32>;
    /// The body part of every vertex, `[n_vertices]`.
    fn regions(&self) -> Vec<Region>;
    /// The body of identity `identity` in pose `pose` (pose 0 = rest; identity 0 = the default
    /// body), drawn as `draw` says.
    ///
    /// # Errors
    /// Generator-specific (missing assets).
    fn body(&self, identity: u64, pose: u64, draw: &Draw) -> Result<Sample, DataError>;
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
    fn regions(&self) -> Vec<Region> {
        BodyModel::regions(self)
    }
    fn body(&self, identity: u64, pose: u64, draw: &Draw) -> Result<Sample, DataError> {
        let mut id_rng = ChaCha8Rng::seed_from_u64(identity);
        let shape = match (identity, draw.bodies) {
            (0, _) => ShapeParams::default(),
            (_, Bodies::Classic) => ShapeParams::random_adult(&mut id_rng),
            (_, Bodies::Wide) => ShapeParams::random_adult_wide(draw.build, &mut id_rng),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(pose ^ 0x5e_ed0f_9053);
        let pose_params = match (pose, draw.bodies, draw.poses) {
            (0, ..) => PoseParams::sample(PoseFamily::Rest, 0.0, &mut rng),
            (_, Bodies::Classic, None) => PoseParams::sample_mixture(draw.max_yaw, &mut rng),
            (_, Bodies::Classic, Some(m)) => PoseParams::sample_from(m, draw.max_yaw, Some(HandPose::Rest), &mut rng),
            (_, Bodies::Wide, None) => PoseParams::sample_wide(draw.max_yaw, draw.hands, &mut rng),
            (_, Bodies::Wide, Some(m)) => PoseParams::sample_from(m, draw.max_yaw, draw.hands, &mut rng),
        };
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
    fn regions(&self) -> Vec<Region> {
        ProceduralBody::regions(self)
    }
    fn body(&self, identity: u64, pose: u64, _draw: &Draw) -> Result<Sample, DataError> {
        let shape = ProceduralBody::random_shape(identity);
        let vertices = self.generate(&shape, pose);
        Ok(Sample { vertices, params: serde_json::json!({ "identity": identity, "pose": pose, "shape": shape }) })
    }
}

impl BodyGenerator for crate::quadruped::Quadruped {
    fn name(&self) -> &'static str {
        "quadruped"
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn sample_ids(&self) -> Vec<u32> {
        (0..self.len() as u32).collect()
    }
    fn regions(&self) -> Vec<Region> {
        crate::quadruped::Quadruped::regions(self)
    }
    /// The body distribution and pose families of `draw` are the humans'; only its yaw bound
    /// applies.
    fn body(&self, identity: u64, pose: u64, draw: &Draw) -> Result<Sample, DataError> {
        use crate::quadruped::{QuadrupedPose, QuadrupedShape};
        let shape = if identity == 0 { QuadrupedShape::default() } else { QuadrupedShape::random(identity) };
        let pose_params = if pose == 0 { QuadrupedPose::rest() } else { QuadrupedPose::random(pose, draw.max_yaw) };
        let vertices = self.generate(&shape, &pose_params);
        Ok(Sample {
            vertices,
            params: serde_json::json!({ "identity": identity, "pose": pose, "shape": shape, "pose_params": pose_params }),
        })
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
    /// Body distribution.
    pub bodies: Bodies,
    /// Over-sample small parts in the pool ([`Region::pool_weight`]); plain FPS otherwise.
    pub weighted_pool: bool,
    /// Multipliers of pose families' weights in the distribution's mixture (unlisted: 1;
    /// empty = the mixture as it is, [`PoseWeights::mixture`]).
    pub pose_weights: PoseWeights,
    /// Run seed.
    pub seed: u64,
}

/// Multipliers of pose families' weights in a body distribution's mixture: `[(family, ×w)]`,
/// unlisted families keep their weight. Over-weights the poses a model should see more often
/// (e.g. contact poses) without leaving the distribution.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct PoseWeights(pub Vec<(PoseFamily, f64)>);

impl PoseWeights {
    /// The mixture of `bodies` with these multipliers; `None` when there are none (the
    /// distribution's own mixture, drawn exactly as before).
    ///
    /// # Errors
    /// A negative or non-finite multiplier, a family the distribution never draws, or one that
    /// leaves no weight at all.
    pub fn mixture(&self, bodies: Bodies) -> Result<Option<Vec<(PoseFamily, f64)>>, DataError> {
        if self.0.is_empty() {
            return Ok(None);
        }
        let base: &[(PoseFamily, f64)] = match bodies {
            Bodies::Classic => &crate::pose::MIXTURE,
            Bodies::Wide => &crate::pose::WIDE_MIXTURE,
        };
        let mut mixture = base.to_vec();
        for &(family, w) in &self.0 {
            if !w.is_finite() || w < 0.0 {
                return Err(DataError::Invalid(format!("pose weight {}={w}: a multiplier must be finite and ≥ 0", family.name())));
            }
            let Some(entry) = mixture.iter_mut().find(|m| m.0 == family) else {
                return Err(DataError::Invalid(format!("pose family `{}` is not in the {bodies:?} distribution's mixture", family.name())));
            };
            entry.1 *= w;
        }
        if mixture.iter().map(|m| m.1).sum::<f64>() <= 0.0 {
            return Err(DataError::Invalid("the pose weights leave every family at weight 0".into()));
        }
        Ok(Some(mixture))
    }
}

impl Default for TrainOptions {
    /// 1 000 wide-distribution bodies, a weighted pool of 2 000 points, yaw ±π, seed 0.
    fn default() -> Self {
        TrainOptions {
            count: 1000,
            pool: 2000,
            max_yaw: std::f64::consts::PI,
            bodies: Bodies::Wide,
            weighted_pool: true,
            pose_weights: PoseWeights::default(),
            seed: 0,
        }
    }
}

#[derive(Serialize)]
struct TrainMeta<'a> {
    kind: &'a str,
    generator: &'a str,
    bodies: Bodies,
    count: usize,
    pool: usize,
    weighted_pool: bool,
    /// Multipliers of the mixture's family weights (absent when none).
    #[serde(skip_serializing_if = "<[_]>::is_empty")]
    pose_weights: &'a [(PoseFamily, f64)],
    seed: u64,
    max_yaw: f64,
    /// Points of the pool per region.
    pool_regions: std::collections::BTreeMap<&'static str, usize>,
    ids: Vec<u32>,
}

/// The pool: `pool` sampling vertices, farthest-point sampled on the default body, small parts
/// weighted by [`Region::pool_weight`] when `weighted`.
fn pool_ids(generator: &dyn BodyGenerator, pool: usize, weighted: bool) -> Result<(Vec<u32>, Sample), DataError> {
    let reference = generator.body(0, 0, &Draw::new(Bodies::Classic, 0.0))?;
    let candidates = generator.sample_ids();
    let pts: Vec<Point> = candidates.iter().map(|&i| reference.vertices[i as usize]).collect();
    let regions = generator.regions();
    let weights: Vec<f32> = candidates.iter().map(|&i| regions[i as usize].pool_weight()).collect();
    let chosen = tm_geom::sampling::weighted_farthest_point_sampling(&pts, weighted.then_some(&weights[..]), pool, 0);
    Ok((chosen.into_iter().map(|k| candidates[k]).collect(), reference))
}

/// Writes a training set into `out` (created; files written atomically). Returns the pool size.
///
/// # Errors
/// Generator failures or unwritable output.
pub fn generate_train(
    generator: &dyn BodyGenerator,
    out: &Path,
    opts: &TrainOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<usize, DataError> {
    if opts.count == 0 {
        return Err(DataError::Invalid("--count must be at least 1".into()));
    }
    let mixture = opts.pose_weights.mixture(opts.bodies)?;
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let (ids, reference) = pool_ids(generator, opts.pool, opts.weighted_pool)?;
    let pool = ids.len();
    let draw = Draw { poses: mixture.as_deref(), ..Draw::new(opts.bodies, opts.max_yaw) };
    let regions = generator.regions();
    let mut pool_regions = std::collections::BTreeMap::new();
    for &i in &ids {
        *pool_regions.entry(regions[i as usize].name()).or_insert(0) += 1;
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let bodies: Vec<(Vec<f32>, String)> = (0..opts.count)
        .into_par_iter()
        .map(|i| {
            let s = generator.body(item_seed(opts.seed, 2 * i as u64), item_seed(opts.seed, 2 * i as u64 + 1), &draw)?;
            let flat: Vec<f32> = ids.iter().flat_map(|&v| s.vertices[v as usize]).collect();
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n.is_multiple_of(100) || n == opts.count {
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
    let meta = TrainMeta {
        kind: "train",
        generator: generator.name(),
        bodies: opts.bodies,
        count: opts.count,
        pool,
        weighted_pool: opts.weighted_pool,
        pose_weights: &opts.pose_weights.0,
        seed: opts.seed,
        max_yaw: opts.max_yaw,
        pool_regions: pool_regions.clone(),
        ids,
    };
    write_atomic(&out.join("meta.json"), serde_json::to_string_pretty(&meta).expect("meta").as_bytes())?;
    let template = Mesh { points: reference.vertices, faces: generator.faces().to_vec(), ..Default::default() };
    write_atomic(&out.join("template.ply"), &encode_shape(&template, Format::Ply, &out.join("template.ply"))?)?;
    let (shapes, poses) = match opts.bodies {
        Bodies::Classic => ("random adults of moderate build (macro ranges of the first generator, random local targets)", "SURREAL-like mixture (walk 0.3, arms up 0.2, sit 0.15, bend 0.15, random 0.2), rest hands"),
        Bodies::Wide => ("adults over the range of real populations (very slim to obese, frail to very muscular, 1.40–2.0 m)", "scan-pose mixture (SURREAL-like families plus A/T poses, raised arms, hands on hips / at the face / crossed / behind the back, tree pose, kneeling, squats, lunges, raised legs, twists) with flat, spread, relaxed or closed hands"),
    };
    let per_region: Vec<String> = pool_regions.iter().map(|(r, n)| format!("{r} {n}")).collect();
    let weights = match &mixture {
        None => String::new(),
        Some(m) => {
            let total: f64 = m.iter().map(|e| e.1).sum();
            let listed: Vec<String> = opts.pose_weights.0.iter().map(|(f, w)| format!("{} ×{w}", f.name())).collect();
            let share: f64 = m.iter().filter(|e| opts.pose_weights.0.iter().any(|w| w.0 == e.0)).map(|e| e.1).sum::<f64>() / total;
            format!(" Family weights multiplied: {}; those families draw {:.0} % of the bodies.", listed.join(", "), 100.0 * share)
        }
    };
    let readme = format!(
        "# Training set\n\nGenerated by `transmatch data generate --kind train` with the `{}` body generator.\n\n\
         - {} bodies, seed {}; identity and pose of body i come from seeds derived from (seed, i).\n\
         - Shapes: {shapes}.\n\
         - Poses: {poses}; root yaw within ±{:.2} rad.{weights}\n\
         - `points.npy` `[{}, {}, 3]` f32, metres, Y up, +Z front: each body at the same {} vertex IDs \
         (`meta.json` `ids`, farthest-point sampled on the default body{}, cavities excluded; per region: {}).\n\
           A trainer samples its training points per pair from this pool.\n\
         - `params.jsonl`: per-body parameters. `template.ply`: the default body with faces.\n",
        generator.name(),
        opts.count,
        opts.seed,
        opts.max_yaw,
        opts.count,
        pool,
        pool,
        if opts.weighted_pool { ", hands, feet, head and forearms over-sampled" } else { "" },
        per_region.join(", ")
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
    /// Body distribution.
    pub bodies: Bodies,
    /// Which pairs: any two bodies, or A and B from the two sides of a contrast.
    pub scenario: Scenario,
    /// Each shape (A and B) turned by its own uniformly random 3D rotation, as a scan in a file
    /// whose axes are arbitrary.
    pub any_rotation: bool,
    /// Full-resolution meshes remeshed to about this many vertices, A and B each on its own
    /// ([`remesh`]), so the two are meshed differently; `None` keeps the generator's mesh.
    pub vertices: Option<usize>,
    /// Run seed.
    pub seed: u64,
}

/// A pair set that contrasts two kinds of body: A from one side, B from the other (either way
/// round, at random). `Mixed` pairs any two bodies of the distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// Any two bodies.
    #[default]
    Mixed,
    /// A heavy body against a very slim one (different identities, any poses).
    HeavySlim,
    /// Arms held out (A- to T-pose) against arms down (rest or walking).
    ArmsOut,
    /// Arms raised (bent beside the head or straight overhead) against any scan pose.
    ArmsRaised,
    /// Open hands (spread fingers) against closed or relaxed ones.
    OpenHands,
    /// Hands touching the body (on the hips, at the face, arms crossed, behind the back)
    /// against any scan pose.
    Contact,
    /// Bodies off their feet (kneeling on one or both knees, sitting, crouching, bending down,
    /// and lying on the back, the front or a side) against any scan pose.
    OffFeet,
}

const ARMS_OUT: [(PoseFamily, f64); 1] = [(PoseFamily::ArmsOut, 1.0)];
const ARMS_DOWN: [(PoseFamily, f64); 2] = [(PoseFamily::Rest, 0.3), (PoseFamily::Walk, 0.7)];
const ARMS_RAISED: [(PoseFamily, f64); 1] = [(PoseFamily::ArmsRaised, 1.0)];
/// The off-feet side: the families whose bodies stay as drawn, then [`LYING`]'s, laid down.
const OFF_FEET: [(PoseFamily, f64); 7] = [
    (PoseFamily::Kneel, 1.0),
    (PoseFamily::Crouch, 1.0),
    (PoseFamily::Sit, 1.0),
    (PoseFamily::Bend, 0.5),
    (PoseFamily::Rest, 0.5),
    (PoseFamily::Random, 1.0),
    (PoseFamily::LegRaised, 1.0),
];
/// Families of [`OFF_FEET`] whose bodies are laid down (on the back, the front or a side).
const LYING: [PoseFamily; 3] = [PoseFamily::Rest, PoseFamily::Random, PoseFamily::LegRaised];
const CONTACT: [(PoseFamily, f64); 4] =
    [(PoseFamily::HandsOnHips, 1.0), (PoseFamily::HandsToFace, 1.0), (PoseFamily::CrossedArms, 1.0), (PoseFamily::BehindBack, 1.0)];

impl Scenario {
    /// Every scenario.
    pub const ALL: [Scenario; 7] = [
        Scenario::Mixed,
        Scenario::HeavySlim,
        Scenario::ArmsOut,
        Scenario::ArmsRaised,
        Scenario::OpenHands,
        Scenario::Contact,
        Scenario::OffFeet,
    ];

    /// The draw of a body on `side` (0 or 1) of the contrast.
    fn draw(self, side: usize, base: Draw<'static>) -> Draw<'static> {
        match (self, side) {
            (Scenario::Mixed, _) => base,
            (Scenario::HeavySlim, 0) => Draw { build: Build::Heavy, ..base },
            (Scenario::HeavySlim, _) => Draw { build: Build::Slim, ..base },
            (Scenario::ArmsOut, 0) => Draw { poses: Some(&ARMS_OUT), ..base },
            (Scenario::ArmsOut, _) => Draw { poses: Some(&ARMS_DOWN), ..base },
            (Scenario::ArmsRaised, 0) => Draw { poses: Some(&ARMS_RAISED), ..base },
            (Scenario::ArmsRaised, _) => base,
            (Scenario::OpenHands, 0) => Draw { hands: Some(HandPose::Spread), ..base },
            (Scenario::OpenHands, _) => Draw { hands: Some(HandPose::Fist), ..base },
            (Scenario::Contact, 0) => Draw { poses: Some(&CONTACT), ..base },
            (Scenario::Contact, _) => base,
            (Scenario::OffFeet, 0) => Draw { poses: Some(&OFF_FEET), ..base },
            (Scenario::OffFeet, _) => base,
        }
    }

    /// Which side body `i` of the pool (identity `i / poses`, pose `i % poses`) is on: by
    /// identity for builds, by pose otherwise; always 0 for `Mixed`.
    fn side(self, i: usize, poses: usize) -> usize {
        match self {
            Scenario::Mixed => 0,
            Scenario::HeavySlim => (i / poses) % 2,
            _ => (i % poses) % 2,
        }
    }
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
        tm_geom::mesh::triangle_area(&a, &b, &c)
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

/// Writes a pair set into `out` in the authors' layout: all of it, or the pairs of one `shard`
/// (the shards of a set write into the same folder, each its own pairs; together they are the
/// unsharded set, file for file). Returns the number of pairs written.
///
/// # Errors
/// Bad options, a folder that holds a different set, generator failures or unwritable output.
pub fn generate_pairs(
    generator: &dyn BodyGenerator,
    out: &Path,
    opts: &PairOptions,
    shard: Shard,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<usize, DataError> {
    check_pair_options(opts)?;
    let readme = pair_readme(generator.name(), opts);
    if std::fs::read(out.join("README.md")).is_ok_and(|old| old != readme.as_bytes()) {
        return Err(DataError::Invalid(format!(
            "{} holds a pair set made with other options (its README.md differs); give each set its own folder",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let draws = PairDraws::new(opts);
    let base_draw = Draw::new(opts.bodies, opts.max_yaw);
    let layout = PairLayout::new(generator, &base_draw)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mine: Vec<(usize, (usize, usize, u64))> = draws.pairs.iter().copied().enumerate().filter(|(k, _)| shard.takes(*k)).collect();
    mine.par_iter().try_for_each(|&(k, (ia, ib, pair_seed))| -> Result<(), DataError> {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed);
        let body = |i: usize| {
            generator.body(draws.identity(i, opts), draws.pose(i), &opts.scenario.draw(opts.scenario.side(i, opts.poses), base_draw))
        };
        let (mut sa, mut sb) = (body(ia)?, body(ib)?);
        for (s, i) in [(&mut sa, ia), (&mut sb, ib)] {
            if opts.scenario == Scenario::OffFeet && opts.scenario.side(i, opts.poses) == 0 {
                lay_down(s, item_seed(draws.pose(i), 0x11e));
            }
        }
        if opts.any_rotation {
            for s in [&mut sa, &mut sb] {
                let turn = tm_geom::rigid::random_rotation(&mut rng);
                s.vertices.iter_mut().for_each(|p| *p = tm_geom::rigid::apply(&turn, p));
                record(s, "rotation", serde_json::json!(turn));
            }
        }
        let dir = out.join(format!("{k:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
        let mut pair = match (opts.points, opts.vertices) {
            (None, Some(n)) => layout.remeshed(&sa, &sb, &dir, n, &mut rng)?,
            (None, None) if !opts.resample => layout.full_resolution(&sa, &sb, &dir, opts, &mut rng)?,
            _ => layout.sampled(&sa, &sb, &dir, opts, &mut rng)?,
        };
        pair.label_files(&layout.regions, &sa, &sb, ia, ib);
        for (name, bytes) in pair.files {
            write_atomic(&dir.join(name), &bytes)?;
        }
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(n);
        Ok(())
    })?;
    write_atomic(&out.join("README.md"), readme.as_bytes())?;
    Ok(mine.len())
}

/// Adds `key: value` to a body's parameters (its `pair.json` entry).
fn record(s: &mut Sample, key: &str, value: serde_json::Value) {
    if let Some(map) = s.params.as_object_mut() {
        map.insert(key.to_string(), value);
    }
}

/// Lays a body of a [`LYING`] family down on its back, its front or a side (a quarter turn about
/// the left–right or the front–back axis; the output frame is y up, +z front), recorded in its
/// parameters as `"lying"`. Other bodies stay as drawn.
fn lay_down(s: &mut Sample, seed: u64) {
    let family = s.params.get("pose_params").and_then(|p| p.get("family")).and_then(|f| f.as_str()).and_then(PoseFamily::from_name);
    if !family.is_some_and(|f| LYING.contains(&f)) {
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let name = LYING_SIDES[rng.random_range(0..LYING_SIDES.len())];
    let turn = lying_turn(name).expect("a lying side");
    s.vertices.iter_mut().for_each(|p| *p = tm_geom::rigid::apply(&turn, p));
    record(s, "lying", serde_json::json!(name));
}

/// The sides a laid-down body lies on, as recorded under `"lying"`.
pub const LYING_SIDES: [&str; 4] = ["back", "front", "left side", "right side"];

/// The quarter turn (about the left–right or the front–back axis; y up, +z front) that lays a
/// standing body on `side` (one of [`LYING_SIDES`]; `None` for any other name).
pub fn lying_turn(side: &str) -> Option<tm_geom::rigid::Mat3> {
    let quarter = std::f32::consts::FRAC_PI_2;
    Some(match side {
        "back" => tm_geom::linalg::rx(-quarter),
        "front" => tm_geom::linalg::rx(quarter),
        "left side" => tm_geom::linalg::rz(quarter),
        "right side" => tm_geom::linalg::rz(-quarter),
        _ => return None,
    })
}

/// A random order of `n` items: `perm` (`perm[new] = old`) and its inverse (`inv[old] = new`).
fn shuffled(n: usize, rng: &mut ChaCha8Rng) -> (Vec<u32>, Vec<u32>) {
    let mut perm: Vec<u32> = (0..n as u32).collect();
    perm.shuffle(rng);
    let mut inv = vec![0u32; n];
    for (new, &old) in perm.iter().enumerate() {
        inv[old as usize] = new as u32;
    }
    (perm, inv)
}

/// A mesh (`points` `[n, 3]`, `faces`) simplified to about `vertices` vertices by quadric edge
/// collapse (meshoptimizer), the shape kept as closely as the count allows: the generator's
/// vertices it keeps (ascending, `[k]`) and its triangles over them (indices into that list).
pub fn remesh(points: &[Point], faces: &[[u32; 3]], vertices: usize) -> (Vec<u32>, Vec<[u32; 3]>) {
    let indices: Vec<u32> = faces.iter().flatten().copied().collect();
    // A closed surface has about twice as many triangles as vertices.
    let target = (2 * vertices * 3).min(indices.len());
    let kept = meshopt::simplify_decoder(&indices, points, target, 1.0, meshopt::SimplifyOptions::None, None);
    let mut keep: Vec<u32> = kept.clone();
    keep.sort_unstable();
    keep.dedup();
    let mut index = vec![u32::MAX; points.len()];
    for (new, &old) in keep.iter().enumerate() {
        index[old as usize] = new as u32;
    }
    let faces = kept.chunks_exact(3).map(|t| [index[t[0] as usize], index[t[1] as usize], index[t[2] as usize]]).collect();
    (keep, faces)
}

/// Refuses pair-set options that cannot make a set.
fn check_pair_options(opts: &PairOptions) -> Result<(), DataError> {
    if opts.count == 0 || opts.identities == 0 || opts.poses == 0 {
        return Err(DataError::Invalid("--count, identities and poses must be at least 1".into()));
    }
    if opts.identities * opts.poses < 2 {
        return Err(DataError::Invalid("a pair set needs at least two bodies".into()));
    }
    if let Some(p) = opts.points {
        if p < 16 {
            return Err(DataError::Invalid(format!("--points {p}: at least 16 points per cloud")));
        }
    }
    if let Some(v) = opts.vertices {
        if opts.points.is_some() || opts.resample || opts.noise > 0.0 || opts.outliers > 0.0 || opts.partial {
            return Err(DataError::Invalid(
                "--vertices remeshes full-resolution meshes: use it with --points 0 and without --resample, --noise, --outliers or --partial".into(),
            ));
        }
        if v < 100 {
            return Err(DataError::Invalid(format!("--vertices {v}: at least 100 vertices per mesh")));
        }
    }
    let contrast = opts.scenario != Scenario::Mixed;
    if contrast && (opts.identities < 2 && opts.scenario == Scenario::HeavySlim || opts.poses < 2 && opts.scenario != Scenario::HeavySlim) {
        return Err(DataError::Invalid(format!("scenario {:?} needs at least 2 identities and 2 poses per identity", opts.scenario)));
    }
    Ok(())
}

/// The random choices of a pair set, all from its seed: identity and pose seeds of the
/// `identities × poses` bodies, and the ordered pairs `(body A, body B, pair seed)`.
struct PairDraws {
    id_seeds: Vec<u64>,
    pose_seeds: Vec<u64>,
    pairs: Vec<(usize, usize, u64)>,
}

impl PairDraws {
    fn new(opts: &PairOptions) -> PairDraws {
        let n_bodies = opts.identities * opts.poses;
        let mut rng = ChaCha8Rng::seed_from_u64(item_seed(opts.seed, 0xface));
        let id_seeds: Vec<u64> = (0..opts.identities).map(|i| item_seed(opts.seed ^ 0x1d, i as u64)).collect();
        let pose_seeds: Vec<u64> = (0..n_bodies).map(|i| item_seed(opts.seed ^ 0x905e, i as u64)).collect();
        let contrast = opts.scenario != Scenario::Mixed;
        let mut pairs = Vec::with_capacity(opts.count);
        while pairs.len() < opts.count {
            let a = rng.random_range(0..n_bodies);
            let b = rng.random_range(0..n_bodies);
            let sides_ok = !contrast || opts.scenario.side(a, opts.poses) != opts.scenario.side(b, opts.poses);
            if a != b && sides_ok {
                pairs.push((a, b, rng.random::<u64>()));
            }
        }
        PairDraws { id_seeds, pose_seeds, pairs }
    }

    fn identity(&self, body: usize, opts: &PairOptions) -> u64 {
        self.id_seeds[body / opts.poses]
    }

    fn pose(&self, body: usize) -> u64 {
        self.pose_seeds[body]
    }
}

/// What every pair of a set shares: the topology, the reference body the ground truth is
/// measured on, the vertices points may be sampled from, their regions.
struct PairLayout<'a> {
    faces: &'a [[u32; 3]],
    regions: Vec<Region>,
    reference: Vec<Point>,
    sample_ids: Vec<u32>,
    /// `allowed[v]`: vertex v may carry a sampled point, `[n_vertices]`.
    allowed: Vec<bool>,
    n_vertices: usize,
}

/// One pair's files in the making, with A's points, the ground truth and A's vertices
/// (`NO_VERTEX` for outliers, for the regions).
struct PairFiles {
    files: Vec<(&'static str, Vec<u8>)>,
    gt: Vec<i64>,
    a_vertex: Vec<u32>,
}

impl PairFiles {
    /// Adds the ground truth, A's regions and the bodies' parameters.
    fn label_files(&mut self, regions: &[Region], sa: &Sample, sb: &Sample, ia: usize, ib: usize) {
        let mut text = String::with_capacity(self.gt.len() * 6);
        for g in &self.gt {
            let _ = writeln!(text, "{g}");
        }
        self.files.push(("gt_matching_A_to_B.txt", text.into_bytes()));
        let mut region_text = String::with_capacity(self.a_vertex.len() * 6);
        for &v in &self.a_vertex {
            let _ = writeln!(region_text, "{}", if v == NO_VERTEX { "-" } else { regions[v as usize].name() });
        }
        self.files.push(("A_region.txt", region_text.into_bytes()));
        let meta = serde_json::json!({ "A": sa.params, "B": sb.params, "body_a": ia, "body_b": ib });
        self.files.push(("pair.json", serde_json::to_vec_pretty(&meta).expect("json")));
    }
}

impl<'a> PairLayout<'a> {
    fn new(generator: &'a dyn BodyGenerator, base_draw: &Draw) -> Result<PairLayout<'a>, DataError> {
        let reference = generator.body(0, 0, base_draw)?.vertices;
        let sample_ids = generator.sample_ids();
        let n_vertices = reference.len();
        let mut allowed = vec![false; n_vertices];
        for &i in &sample_ids {
            allowed[i as usize] = true;
        }
        Ok(PairLayout { faces: generator.faces(), regions: generator.regions(), reference, sample_ids, allowed, n_vertices })
    }

    /// Full-resolution meshes: B's vertices shuffled so that the matching is not the identity.
    fn full_resolution(
        &self,
        sa: &Sample,
        sb: &Sample,
        dir: &Path,
        opts: &PairOptions,
        rng: &mut ChaCha8Rng,
    ) -> Result<PairFiles, DataError> {
        let mut files: Vec<(&'static str, Vec<u8>)> = Vec::new();
        let (mut a_pts, mut b_pts, mut gt, mut a_vertex): (Vec<Point>, Vec<Point>, Vec<i64>, Vec<u32>);
        let (perm, inv) = shuffled(self.n_vertices, rng);
        a_pts = sa.vertices.clone();
        b_pts = perm.iter().map(|&o| sb.vertices[o as usize]).collect();
        let b_faces: Vec<[u32; 3]> = self.faces.iter().map(|f| f.map(|v| inv[v as usize])).collect();
        gt = (0..self.n_vertices).map(|v| inv[v] as i64).collect();
        a_vertex = (0..self.n_vertices as u32).collect();
        files.push(("A.off", off_bytes(&a_pts, self.faces, &dir.join("A.off"))?));
        if opts.noise > 0.0 || opts.outliers > 0.0 || opts.partial {
            perturb(&mut a_pts, &mut b_pts, &mut gt, &mut a_vertex, opts, rng);
            files[0] =
                ("A.off", off_bytes(&a_pts, if opts.partial || opts.outliers > 0.0 { &[] } else { self.faces }, &dir.join("A.off"))?);
        }
        files.push(("B.off", off_bytes(&b_pts, if opts.outliers > 0.0 { &[] } else { &b_faces }, &dir.join("B.off"))?));
        if opts.outliers > 0.0 {
            files.push((
                "B_full.off",
                off_bytes(&perm.iter().map(|&o| sb.vertices[o as usize]).collect::<Vec<_>>(), &b_faces, &dir.join("B_full.off"))?,
            ));
            files.push((
                "B_vertex.txt",
                (0..b_pts.len()).map(|i| format!("{}\n", i.min(self.n_vertices - 1))).collect::<String>().into_bytes(),
            ));
        }
        Ok(PairFiles { files, gt, a_vertex })
    }

    /// Meshes remeshed to about [`PairOptions::vertices`] vertices, A and B each on its own (so
    /// their meshings differ), B's vertices shuffled. Ground truth: A's vertex (a vertex of the
    /// generator's mesh) → the same vertex of B where B kept it, else the B vertex nearest to it.
    fn remeshed(&self, sa: &Sample, sb: &Sample, dir: &Path, vertices: usize, rng: &mut ChaCha8Rng) -> Result<PairFiles, DataError> {
        let (a_keep, a_faces) = remesh(&sa.vertices, self.faces, vertices);
        let (b_keep, b_faces) = remesh(&sb.vertices, self.faces, vertices);
        let (perm, inv) = shuffled(b_keep.len(), rng);
        let a_pts: Vec<Point> = a_keep.iter().map(|&v| sa.vertices[v as usize]).collect();
        let b_pts: Vec<Point> = perm.iter().map(|&o| sb.vertices[b_keep[o as usize] as usize]).collect();
        let b_faces: Vec<[u32; 3]> = b_faces.iter().map(|f| f.map(|v| inv[v as usize])).collect();
        // Each generator vertex's place in B, where B kept it.
        let mut b_of_vertex = vec![u32::MAX; self.n_vertices];
        for (&v, &new) in b_keep.iter().zip(&inv) {
            b_of_vertex[v as usize] = new;
        }
        let in_b = tm_geom::spatial::PointIndex::new(&b_pts);
        let gt: Vec<i64> = a_keep
            .iter()
            .map(|&v| match b_of_vertex[v as usize] {
                u32::MAX => in_b.nearest(&sb.vertices[v as usize]).0 as i64,
                j => j as i64,
            })
            .collect();
        let files =
            vec![("A.off", off_bytes(&a_pts, &a_faces, &dir.join("A.off"))?), ("B.off", off_bytes(&b_pts, &b_faces, &dir.join("B.off"))?)];
        Ok(PairFiles { files, gt, a_vertex: a_keep })
    }

    /// Point clouds: farthest-point samples of the vertices, or (`resample`) different surface
    /// samplings and densities for A and B; ground truth by nearest vertex on the reference body.
    fn sampled(&self, sa: &Sample, sb: &Sample, dir: &Path, opts: &PairOptions, rng: &mut ChaCha8Rng) -> Result<PairFiles, DataError> {
        let mut files: Vec<(&'static str, Vec<u8>)> = Vec::new();
        let (mut a_pts, mut b_pts, mut gt, mut a_vertex): (Vec<Point>, Vec<Point>, Vec<i64>, Vec<u32>);
        let target = opts.points.unwrap_or(self.n_vertices / 2);
        let (da, db) = if opts.resample {
            // Different densities and different surface points for A and B.
            let na = rng.random_range(target * 7 / 10..=target * 13 / 10).max(16);
            let nb = rng.random_range(target * 7 / 10..=target * 13 / 10).max(16);
            (
                surface_points(&sa.vertices, self.faces, &self.allowed, na, rng),
                surface_points(&sb.vertices, self.faces, &self.allowed, nb, rng),
            )
        } else {
            let fps = |s: &Sample, rng: &mut ChaCha8Rng| {
                let pts: Vec<Point> = self.sample_ids.iter().map(|&i| s.vertices[i as usize]).collect();
                let chosen = tm_geom::sampling::farthest_point_sampling(&pts, target, rng.random_range(0..pts.len()));
                let vertex: Vec<u32> = chosen.iter().map(|&c| self.sample_ids[c]).collect();
                Drawn { points: vertex.iter().map(|&v| s.vertices[v as usize]).collect(), vertex }
            };
            (fps(sa, rng), fps(sb, rng))
        };
        // Ground truth by nearest vertex on the reference body: A's vertex → B's point.
        let b_on_ref: Vec<Point> = db.vertex.iter().map(|&v| self.reference[v as usize]).collect();
        let b_index = tm_geom::spatial::PointIndex::new(&b_on_ref);
        gt = da.vertex.iter().map(|&v| b_index.nearest(&self.reference[v as usize]).0 as i64).collect();
        a_pts = da.points;
        a_vertex = da.vertex;
        b_pts = db.points;
        let b_vertex = db.vertex;
        perturb(&mut a_pts, &mut b_pts, &mut gt, &mut a_vertex, opts, rng);
        files.push(("A.off", off_bytes(&a_pts, &[], &dir.join("A.off"))?));
        files.push(("B.off", off_bytes(&b_pts, &[], &dir.join("B.off"))?));
        files.push(("B_full.off", off_bytes(&sb.vertices, self.faces, &dir.join("B_full.off"))?));
        let mut bv = String::with_capacity(b_pts.len() * 6);
        // Outliers appended to B have no surface vertex: map them to their nearest.
        let full_index = (b_pts.len() > b_vertex.len()).then(|| tm_geom::spatial::PointIndex::new(&sb.vertices));
        for (i, q) in b_pts.iter().enumerate() {
            let v = b_vertex.get(i).copied().unwrap_or_else(|| full_index.as_ref().expect("built for outliers").nearest(q).0 as u32);
            let _ = writeln!(bv, "{v}");
        }
        files.push(("B_vertex.txt", bv.into_bytes()));
        Ok(PairFiles { files, gt, a_vertex })
    }
}

/// The vertex of an outlier point (none).
const NO_VERTEX: u32 = u32::MAX;

/// Noise, outliers and the partial cut, applied to both clouds, keeping `gt` and `a_vertex`
/// (A's per-point labels) consistent.
fn perturb(a: &mut Vec<Point>, b: &mut Vec<Point>, gt: &mut Vec<i64>, a_vertex: &mut Vec<u32>, opts: &PairOptions, rng: &mut ChaCha8Rng) {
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
        *a_vertex = kept.iter().map(|&i| a_vertex[i]).collect();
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
                a_vertex.extend(std::iter::repeat_n(NO_VERTEX, chosen.len()));
            }
        }
    }
}

fn pair_readme(generator: &str, o: &PairOptions) -> String {
    let res = match (o.points, o.vertices) {
        (None, Some(v)) => format!(
            "meshes remeshed to about {v} vertices, A and B each on its own (their meshings differ; B's vertices shuffled); ground truth: A's vertex → the same body vertex on B where B kept it, else the nearest B vertex"
        ),
        (None, None) if o.resample => "surface resampling at about half the vertex count".to_string(),
        (None, None) => "full-resolution meshes (B's vertices shuffled; ground truth is the vertex permutation)".to_string(),
        (Some(n), _) if o.resample => format!("about {n} random surface points per cloud (A and B at different densities, 70–130 %)"),
        (Some(n), _) => format!("{n} points per cloud, farthest-point sampled from the vertices (random start, different for A and B)"),
    };
    format!(
        "# Pair set\n\nGenerated by `transmatch data generate --kind pairs` with the `{generator}` body generator, seed {}.\n\n\
         - {} ordered pairs (A ≠ B) drawn from {} identities × {} poses (SURREAL-like pose mixture, root yaw within ±{:.2} rad).\n\
         - Sampling: {res}.\n\
         - Noise σ = {} m; outliers: {} of each cloud appended uniformly in the enlarged bounding box (A's get ground truth −1); partial: {}.\n\
         - Layout: `NNN/A.off`, `NNN/B.off`, `NNN/gt_matching_A_to_B.txt` (row i: index in B of the point matching A's point i, −1 = none).\n\
           Ground truth of subsampled or resampled clouds: A's point → its nearest body vertex → the B point whose vertex is nearest on the default body.\n\
           `B_full.off` + `B_vertex.txt` (each B point's vertex) let geodesics be measured on B's full surface.\n\
         - `A_region.txt`: the body part of each A point (head, torso, upper-arms, forearms, hands, legs, feet; `-` for outliers).\n\
         - Bodies: {:?}; scenario: {:?}.\n\
         - `pair.json`: both bodies' parameters. Units: metres, Y up, +Z front.\n{}",
        o.seed, o.count, o.identities, o.poses, o.max_yaw, o.noise, o.outliers, if o.partial { "A cut by a random plane, 55–80 % kept" } else { "no" }, o.bodies, o.scenario,
        if o.any_rotation { "- Each shape turned by its own uniformly random 3D rotation (in `pair.json`: `rotation`, row-major): up is no longer Y.\n" } else { "" }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lying_families_are_laid_down_and_others_stay() {
        let body = |family: &str| Sample {
            vertices: vec![[0.0, 1.0, 0.0], [0.0, 0.0, 0.2]],
            params: serde_json::json!({ "pose_params": { "family": family } }),
        };
        let mut rest = body("rest");
        lay_down(&mut rest, 3);
        let lying = rest.params["lying"].as_str().unwrap().to_string();
        // The head (up along y) now lies flat: along z (back or front) or x (a side).
        assert!(rest.vertices[0][1].abs() < 1e-6, "{lying}: {:?}", rest.vertices[0]);
        let mut kneel = body("kneel");
        lay_down(&mut kneel, 3);
        assert_eq!(kneel.vertices[0], [0.0, 1.0, 0.0]);
        assert!(kneel.params.get("lying").is_none());
        let sides: std::collections::BTreeSet<String> = (0..40)
            .map(|seed| {
                let mut b = body("random");
                lay_down(&mut b, seed);
                b.params["lying"].as_str().unwrap().to_string()
            })
            .collect();
        assert_eq!(sides.len(), 4, "{sides:?}");
    }

    #[test]
    fn pose_weights_scale_the_mixture_and_reject_bad_multipliers() {
        assert_eq!(PoseWeights::default().mixture(Bodies::Wide).unwrap(), None);
        let m = PoseWeights(vec![(PoseFamily::CrossedArms, 3.0), (PoseFamily::Tree, 0.0)]).mixture(Bodies::Wide).unwrap().unwrap();
        assert_eq!(m.len(), crate::pose::WIDE_MIXTURE.len());
        for (&(f, w), &(g, base)) in m.iter().zip(&crate::pose::WIDE_MIXTURE) {
            assert_eq!(f, g);
            let expect = match f {
                PoseFamily::CrossedArms => 3.0 * base,
                PoseFamily::Tree => 0.0,
                _ => base,
            };
            assert_eq!(w, expect, "{f:?}");
        }
        let err = |w: PoseWeights, bodies| w.mixture(bodies).unwrap_err().to_string();
        assert!(err(PoseWeights(vec![(PoseFamily::Walk, -1.0)]), Bodies::Wide).contains("walk=-1"));
        assert!(err(PoseWeights(vec![(PoseFamily::Walk, f64::NAN)]), Bodies::Wide).contains("finite"));
        assert!(err(PoseWeights(vec![(PoseFamily::Tree, 2.0)]), Bodies::Classic).contains("`tree` is not in the Classic"));
        let zero = crate::pose::MIXTURE.iter().map(|m| (m.0, 0.0)).collect();
        assert!(err(PoseWeights(zero), Bodies::Classic).contains("weight 0"));
    }
}
