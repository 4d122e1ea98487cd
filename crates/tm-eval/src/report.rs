//! Evaluation of a method over a pair set: per-pair metrics (mean geodesic error, its
//! area-weighted and per-region variants, Chamfer, Max / Mean EU), their aggregate, and the
//! report files (`pairs.json`, `metrics.json`, `errors.txt`, `summary.md`, `maps/`,
//! `registered/`). The CLI's `eval` and `demo` and the trainer's validation call this module.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use tm_geom::chamfer::chamfer_distance;
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::io::write_atomic;
use tm_geom::rigid::Axis;
use tm_geom::shard::Shard;
use tm_geom::{IoError, Mesh, Point};

use tm_spectral::ZoomOutOptions;

use crate::baselines;
use crate::cpd::CpdOptions;
use crate::pairs::{list_pairs, EvalError, Pair, PairGeodesics};

/// Per-pair metrics (one row of `pairs.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairMetrics {
    /// Pair directory name.
    pub pair: String,
    /// Mean geodesic error over A's points with a counterpart (method.md).
    pub mean_geodesic_error: f32,
    /// The same mean, each point weighted by the surface area it stands for (so a densely
    /// meshed part counts by its area, not its vertex count).
    #[serde(default)]
    pub area_weighted_geodesic_error: f32,
    /// Mean geodesic error per body region of A (`A_region.txt`), when the set labels them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions: BTreeMap<String, f32>,
    /// Per region of A, the fractions of its points matched onto each *other* region of B (B's
    /// regions are those of the A points whose truth they are): a limb registered onto the wrong
    /// part shows here, next to [`Self::regions_in_place`].
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions_misplaced: BTreeMap<String, BTreeMap<String, f32>>,
    /// Per region, the mean geodesic error of its points matched within that region.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions_in_place: BTreeMap<String, f32>,
    /// Chamfer between registered A and B.
    pub chamfer: f32,
    /// Max Euclidean distance between registered A and B[gt].
    pub max_eu: f32,
    /// Mean Euclidean distance between registered A and B[gt].
    pub mean_eu: f32,
    /// Method time for the pair, seconds.
    pub seconds: f64,
    /// Points of A with a counterpart: this pair's run of lines in `errors.txt`.
    #[serde(default)]
    pub points: usize,
    /// The orientations A and B were registered in (transmatch with an orientation search).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<PairOrientation>,
    /// The fraction of A's points on whose match the two registrations agree
    /// ([`tm_pipeline::MatchResult::agreed`]; transmatch only): a confidence that needs no
    /// ground truth. Below [`DOUBTFUL_CONFIDENCE`] the pair is flagged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f32>,
}

/// Pairs whose [`PairMetrics::confidence`] is below this are flagged as doubtful in the summary.
pub const DOUBTFUL_CONFIDENCE: f32 = 0.1;

/// The orientations a pair's shapes were registered in (`pairs.json`, `match --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairOrientation {
    /// The search: `facing` or `any`.
    pub search: String,
    /// A's turn about the model's up axis, degrees (`tm_pipeline::Oriented::yaw_deg`).
    pub a_yaw_deg: f32,
    /// B's turn, degrees.
    pub b_yaw_deg: f32,
    /// The direction in A's own axes found to be up.
    pub a_up: [f32; 3],
    /// The direction in B's own axes found to be up.
    pub b_up: [f32; 3],
    /// How much better A's kept orientation scored than the best one more than 60° from it
    /// (`tm_pipeline::Oriented::margin`; about 1: doubtful).
    pub a_margin: f32,
    /// The same for B.
    pub b_margin: f32,
}

impl PairOrientation {
    /// The record of a search's choices for A and B (`None` without a search).
    pub fn of(search: tm_pipeline::Orientation, up: Axis, a: &tm_pipeline::Oriented, b: &tm_pipeline::Oriented) -> Option<PairOrientation> {
        if search == tm_pipeline::Orientation::AsGiven || a.hypotheses == 0 {
            return None;
        }
        let round = |v: f32| (v * 1000.0).round() / 1000.0;
        Some(PairOrientation {
            search: search.name().to_string(),
            a_yaw_deg: round(a.yaw_deg(up)),
            b_yaw_deg: round(b.yaw_deg(up)),
            a_up: a.up_direction().map(round),
            b_up: b.up_direction().map(round),
            a_margin: round(a.margin()),
            b_margin: round(b.margin()),
        })
    }
}

/// The aggregate (`metrics.json`, `--json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Aggregate {
    /// Method name.
    pub method: String,
    /// Pairs evaluated.
    pub pairs: usize,
    /// Mean over pairs of the per-pair mean geodesic error.
    pub mean_geodesic_error: f32,
    /// Mean over pairs of the area-weighted per-pair error.
    #[serde(default)]
    pub area_weighted_geodesic_error: f32,
    /// Per region, the mean over the pairs that have that region of its per-pair error.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions: BTreeMap<String, f32>,
    /// Per region, the mean over the pairs that have it of [`PairMetrics::regions_misplaced`]
    /// (a pair without a destination counts 0 for it).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions_misplaced: BTreeMap<String, BTreeMap<String, f32>>,
    /// Per region, the mean over the pairs that have it of [`PairMetrics::regions_in_place`].
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub regions_in_place: BTreeMap<String, f32>,
    /// Mean Chamfer.
    pub chamfer: f32,
    /// Mean of per-pair Max EU.
    pub max_eu: f32,
    /// Mean of per-pair Mean EU.
    pub mean_eu: f32,
    /// Mean method time per pair.
    pub seconds_per_pair: f64,
    /// Refinement steps (transmatch).
    pub refine_steps: usize,
    /// Eigenfunctions of the ZoomOut refinement of each map (none: the method's map as is).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zoomout: Option<usize>,
    /// Geodesic landmarks of the ZoomOut refinement (`ZoomOutOptions::landmarks`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zoomout_landmarks: Option<usize>,
    /// How the network's map was read from its two registrations (`consistent`,
    /// `best-direction`; transmatch only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matching: Option<String>,
    /// The set evaluated, as given.
    pub set: String,
    /// Evaluation time excluding the method (geodesics, metrics, files), seconds.
    pub overhead_seconds: f64,
    /// Pairs whose [`PairMetrics::confidence`] is below [`DOUBTFUL_CONFIDENCE`]: the ones to
    /// look at.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub doubtful: Vec<String>,
    /// The pairs of the set this run covers: the set's pairs up to `--limit`, before sharding.
    #[serde(default)]
    pub set_pairs: Option<usize>,
    /// `--limit`, if one was given.
    #[serde(default)]
    pub limit: Option<usize>,
    /// The shard this report holds (`I/N`; none: the whole set).
    #[serde(default)]
    pub shard: Option<String>,
    /// What makes two reports one run beyond the method and set (the model's weights by their
    /// fingerprint, normalisation, orientation, refinement settings): shards must agree on it.
    #[serde(default)]
    pub settings: BTreeMap<String, String>,
}

/// Which method an evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodKind {
    /// The network (with optional refinement).
    TransMatch,
    /// Non-rigid coherent point drift.
    Cpd,
    /// Nearest neighbour after normalisation.
    Nn,
    /// 3D-CODED: template deformation by a PointNet encoder and an MLP decoder (Groueix et
    /// al., ECCV 2018), matching A → template → B.
    #[serde(rename = "3dcoded")]
    ThreeDCoded,
    /// LinInv: a learned basis and descriptors, the linear map between two shapes' bases
    /// (Marin et al., NeurIPS 2020).
    #[serde(rename = "lininv")]
    LinInv,
    /// DiffNet: DiffusionNet features and a regularised functional map (Donati et al., CVPR
    /// 2020; Sharp et al., ToG 2022).
    #[serde(rename = "diffnet")]
    DiffNet,
}

impl MethodKind {
    /// The name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            MethodKind::TransMatch => "transmatch",
            MethodKind::Cpd => "cpd",
            MethodKind::Nn => "nn",
            MethodKind::ThreeDCoded => "3dcoded",
            MethodKind::LinInv => "lininv",
            MethodKind::DiffNet => "diffnet",
        }
    }
}

/// A learned method built outside this crate (the competitors' networks): maps A → B and
/// registers A onto B, like [`Method::run`].
pub trait PairMatcher {
    /// A → B and A registered onto B (`up`: the shapes' vertical axis).
    ///
    /// # Errors
    /// The method's own failures (degenerate shapes, …), as a sentence.
    fn match_pair(&self, a: &[Point], b: &[Point], up: Axis) -> Result<MethodOutput, String>;

    /// The same on meshes (faces empty for clouds); methods that use the surface override it.
    ///
    /// # Errors
    /// As [`PairMatcher::match_pair`].
    fn match_meshes(&self, a: &Mesh, b: &Mesh, up: Axis) -> Result<MethodOutput, String> {
        self.match_pair(&a.points, &b.points, up)
    }
}

/// A method that maps A → B and registers A onto B.
pub enum Method {
    /// The network.
    TransMatch(Box<tm_pipeline::Registrar>),
    /// Non-rigid CPD.
    Cpd(CpdOptions),
    /// Nearest neighbour after normalisation.
    Nn,
    /// A learned competitor of the given kind.
    Learned(MethodKind, Box<dyn PairMatcher>),
}

/// What a method gives for one pair.
pub struct MethodOutput {
    /// Row i: the B point matched to A's point i.
    pub a_to_b: Vec<usize>,
    /// A registered onto B, `[n_A, 3]`.
    pub registered: Vec<Point>,
    /// How far TransMatching's two registrations disagree on each match (`[n_A]`,
    /// [`tm_pipeline::MatchResult::disagreement`]); ZoomOut moves only the disagreeing points.
    pub disagreement: Option<Vec<f32>>,
    /// The orientations the network registered A and B in (transmatch with a search).
    pub orientation: Option<PairOrientation>,
}

impl MethodOutput {
    /// The fraction of A's points whose match both registrations agree on
    /// ([`PairMetrics::confidence`]).
    pub fn confidence(&self) -> Option<f32> {
        let d = self.disagreement.as_deref()?;
        let agreed = tm_pipeline::registrar::agreed(d).iter().filter(|&&a| a).count();
        Some(agreed as f32 / d.len().max(1) as f32)
    }
}

impl Method {
    /// Its kind.
    pub fn kind(&self) -> MethodKind {
        match self {
            Method::TransMatch(_) => MethodKind::TransMatch,
            Method::Cpd(_) => MethodKind::Cpd,
            Method::Nn => MethodKind::Nn,
            Method::Learned(kind, _) => *kind,
        }
    }

    /// How the network reads its map ([`tm_pipeline::Matching::name`]); `None` for other methods.
    pub fn matching(&self) -> Option<&'static str> {
        match self {
            Method::TransMatch(r) => Some(r.options().matching.name()),
            _ => None,
        }
    }

    /// Runs the method on one pair (`up`: the shapes' vertical axis).
    ///
    /// # Errors
    /// The method's own failures (degenerate shapes, …), as a sentence.
    pub fn run(&self, a_mesh: &Mesh, b_mesh: &Mesh, up: Axis) -> Result<MethodOutput, String> {
        let (a, b) = (&a_mesh.points[..], &b_mesh.points[..]);
        Ok(match self {
            Method::TransMatch(r) => {
                let m = r.match_meshes(a_mesh, b_mesh, false).map_err(|e| e.to_string())?;
                let registered = match m.a_on_b {
                    Some(p) => p,
                    None => r.register(a, b).map_err(|e| e.to_string())?.registered,
                };
                let o = r.options();
                let orientation = PairOrientation::of(o.orientation, o.up, &m.orientation.0, &m.orientation.1);
                MethodOutput { a_to_b: m.a_to_b, registered, disagreement: m.disagreement, orientation }
            }
            Method::Cpd(o) => {
                let r = baselines::cpd(a, b, up, o).map_err(|e| e.to_string())?;
                MethodOutput { a_to_b: r.a_to_b, registered: r.registered, disagreement: None, orientation: None }
            }
            Method::Nn => {
                let r = baselines::nearest_neighbour(a, b, up).map_err(|e| e.to_string())?;
                MethodOutput { a_to_b: r.a_to_b, registered: r.registered, disagreement: None, orientation: None }
            }
            Method::Learned(_, m) => m.match_meshes(a_mesh, b_mesh, up)?,
        })
    }
}

/// Relative surface area of each of A's points, `[n_A]`: one third of the incident triangles'
/// areas on a mesh, the point-cloud estimate of the network's frame otherwise.
pub fn point_areas(pair: &Pair) -> Vec<f32> {
    let a = &pair.a;
    if !a.faces.is_empty() {
        let mut w = vec![0f32; a.len()];
        for f in &a.faces {
            let [p, q, r] = f.map(|i| a.points[i as usize]);
            let area = tm_geom::mesh::triangle_area(&p, &q, &r) / 3.0;
            for &i in f {
                w[i as usize] += area;
            }
        }
        return w;
    }
    Frame::fit_with_areas(&a.points, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).map(|(_, w)| w).unwrap_or_else(|_| vec![1.0; a.len()])
}

/// Metrics of one pair from a map and a registration (shared with `match --gt`). Returns the
/// metrics and the per-point geodesic errors of the rows with ground truth.
///
/// # Errors
/// A map of the wrong length or with an index outside B.
pub fn pair_metrics(
    pair: &Pair,
    geo: &PairGeodesics,
    map: &[usize],
    registered: &[Point],
    seconds: f64,
) -> Result<(PairMetrics, Vec<f32>), EvalError> {
    let errors = geo.errors(pair, map)?;
    let rows: Vec<(usize, usize)> = pair.gt.iter().enumerate().filter_map(|(i, g)| g.map(|g| (i, g))).collect();
    let d: Vec<f32> = rows.iter().map(|&(i, g)| tm_geom::mesh::dist_sq(&registered[i], &pair.b.points[g]).sqrt()).collect();
    let areas = point_areas(pair);
    let (mut num, mut den) = (0f64, 0f64);
    for (&(i, _), &e) in rows.iter().zip(&errors) {
        num += (areas[i] * e) as f64;
        den += areas[i] as f64;
    }
    let mut per_region: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    // Per region of A: how many of its points landed in each region of B; error sums in place.
    let mut landed: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut in_place: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    if let Some(labels) = &pair.regions {
        // B's region of each B point that is some A point's truth.
        let mut b_region: Vec<Option<&str>> = vec![None; pair.b.len()];
        for &(i, g) in &rows {
            b_region[g] = Some(labels[i].as_str());
        }
        for (&(i, _), &e) in rows.iter().zip(&errors) {
            let entry = per_region.entry(labels[i].clone()).or_default();
            entry.0 += e as f64;
            entry.1 += 1;
            // Points matched where no truth lies (sparse sets) have no region: not counted.
            let Some(to) = map.get(i).and_then(|&j| b_region.get(j).copied().flatten()) else { continue };
            *landed.entry(labels[i].clone()).or_default().entry(to.to_string()).or_default() += 1;
            if to == labels[i] {
                let entry = in_place.entry(to.to_string()).or_default();
                entry.0 += e as f64;
                entry.1 += 1;
            }
        }
    }
    let regions_misplaced = landed
        .into_iter()
        .map(|(from, to)| {
            let total: usize = to.values().sum();
            let other = to.into_iter().filter(|(r, _)| *r != from).map(|(r, c)| (r, c as f32 / total as f32)).collect();
            (from, other)
        })
        .collect();
    let m = PairMetrics {
        pair: pair.name.clone(),
        mean_geodesic_error: crate::mean(&errors),
        area_weighted_geodesic_error: if den > 0.0 { (num / den) as f32 } else { crate::mean(&errors) },
        regions: per_region.into_iter().map(|(r, (s, n))| (r, (s / n as f64) as f32)).collect(),
        regions_misplaced,
        regions_in_place: in_place.into_iter().map(|(r, (s, n))| (r, (s / n as f64) as f32)).collect(),
        chamfer: chamfer_distance(registered, &pair.b.points),
        max_eu: d.iter().copied().fold(0.0, f32::max),
        mean_eu: crate::mean(&d),
        seconds,
        points: errors.len(),
        orientation: None,
        confidence: None,
    };
    Ok((m, errors))
}

/// One evaluated pair, handed to the caller's per-pair hook (pictures, progress).
pub struct PairOutcome<'a> {
    /// The pair.
    pub pair: &'a Pair,
    /// The method's map A → B.
    pub map: &'a [usize],
    /// A registered onto B (in the pair's coordinates, without B's origin), `[n_A]`.
    pub registered: &'a [Point],
    /// Per-point geodesic errors of the rows with ground truth.
    pub errors: &'a [f32],
    /// Its metrics.
    pub metrics: &'a PairMetrics,
}

/// A finished evaluation.
pub struct Evaluation {
    /// One row per pair.
    pub rows: Vec<PairMetrics>,
    /// Every point's geodesic error, all pairs (the cumulative curve).
    pub errors: Vec<f32>,
    /// The aggregate.
    pub aggregate: Aggregate,
}

/// Options of [`evaluate`].
pub struct EvalOptions<'a> {
    /// The set, as the user named it (reported as given).
    pub set: &'a Path,
    /// Evaluate the first `limit` pairs only.
    pub limit: Option<usize>,
    /// The shapes' vertical axis.
    pub up: Axis,
    /// Refinement steps the method runs (reported).
    pub refine_steps: usize,
    /// Refine each map with ZoomOut (on the pair's meshes, or clouds) before it is scored.
    pub zoomout: Option<ZoomOutOptions>,
    /// Report directory: maps and registrations are written there per pair; `None` writes nothing.
    pub output: Option<&'a Path>,
    /// The pairs of the (limited) set this process evaluates ([`merge`] joins the shards).
    pub shard: Shard,
}

fn io(path: &Path, cause: std::io::Error) -> EvalError {
    EvalError::Io(IoError::Io { path: path.to_path_buf(), cause })
}

/// Runs `method` over the pairs of a set, calling `on_pair` after each.
///
/// # Errors
/// An unreadable set or pair, a method failure (naming the pair), unwritable output.
pub fn evaluate(
    method: &Method,
    opts: &EvalOptions,
    on_pair: &mut dyn FnMut(&PairOutcome) -> Result<(), EvalError>,
) -> Result<Evaluation, EvalError> {
    let mut dirs: Vec<PathBuf> = list_pairs(opts.set)?;
    if let Some(l) = opts.limit {
        if l == 0 {
            return Err(EvalError::Invalid { path: opts.set.to_path_buf(), reason: "--limit 0 evaluates nothing: give at least 1".into() });
        }
        dirs.truncate(l);
    }
    let set_pairs = dirs.len();
    let dirs: Vec<PathBuf> = dirs.into_iter().enumerate().filter(|(i, _)| opts.shard.takes(*i)).map(|(_, d)| d).collect();
    if dirs.is_empty() {
        return Err(EvalError::Invalid { path: opts.set.to_path_buf(), reason: format!("shard {} has no pairs", opts.shard) });
    }
    if let Some(out) = opts.output {
        for sub in ["maps", "registered"] {
            std::fs::create_dir_all(out.join(sub)).map_err(|e| io(&out.join(sub), e))?;
        }
    }
    let started = Instant::now();
    let mut method_time = 0.0;
    let mut rows = Vec::new();
    let mut all_errors = Vec::new();
    for dir in &dirs {
        let pair = Pair::load(dir)?;
        let geo = PairGeodesics::for_pair(&pair, true)?;
        let (out, metrics, errors) = evaluate_pair(method, &pair, &geo, opts.up, opts.zoomout.as_ref())?;
        method_time += metrics.seconds;
        if let Some(report) = opts.output {
            let map_text: String = out.a_to_b.iter().map(|i| format!("{i}\n")).collect();
            let map_path = report.join("maps").join(format!("{}.txt", pair.name));
            write_atomic(&map_path, map_text.as_bytes())?;
            let reg_path = report.join("registered").join(format!("{}.npy", pair.name));
            // In B's coordinates (relative to its origin, if it has one).
            let registered = tm_geom::mesh::Mesh { origin: pair.b.origin, ..tm_geom::mesh::Mesh::from_points(out.registered.clone()) };
            tm_geom::io::write_shape(&reg_path, &registered)?;
        }
        on_pair(&PairOutcome { pair: &pair, map: &out.a_to_b, registered: &out.registered, errors: &errors, metrics: &metrics })?;
        all_errors.extend(errors);
        rows.push(metrics);
    }
    let mut aggregate =
        aggregate(method.kind().name(), method.matching(), &rows, opts, method_time, started.elapsed().as_secs_f64() - method_time);
    aggregate.set_pairs = Some(set_pairs);
    Ok(Evaluation { rows, errors: all_errors, aggregate })
}

/// Runs `method` on one pair: its output, metrics and per-point geodesic errors.
///
/// # Errors
/// A method failure (naming the pair's folder) or a malformed map.
pub fn evaluate_pair(
    method: &Method,
    pair: &Pair,
    geo: &PairGeodesics,
    up: Axis,
    zoomout: Option<&ZoomOutOptions>,
) -> Result<(MethodOutput, PairMetrics, Vec<f32>), EvalError> {
    let t0 = Instant::now();
    let (out, spectral) = tm_spectral::SpectralPair::beside(&pair.a, &pair.b, zoomout, || method.run(&pair.a, &pair.b, up));
    let mut out = out.map_err(|reason| EvalError::Invalid { path: pair.dir.clone(), reason })?;
    if let (Some(z), Some(spectral)) = (zoomout, spectral) {
        let agreed = out.disagreement.as_deref().map(tm_pipeline::registrar::agreed);
        let failed = |e| EvalError::Invalid { path: pair.dir.clone(), reason: format!("ZoomOut: {e}") };
        out.a_to_b = spectral.map_err(failed)?.refine(&out.a_to_b, agreed.as_deref(), z).map_err(failed)?;
    }
    let seconds = t0.elapsed().as_secs_f64();
    let (mut metrics, errors) = pair_metrics(pair, geo, &out.a_to_b, &out.registered, seconds)?;
    metrics.orientation = out.orientation.clone();
    metrics.confidence = out.confidence();
    Ok((out, metrics, errors))
}

/// A pair with its geodesics, loaded once and evaluated many times (a validation set).
pub struct LoadedPair {
    /// The pair.
    pub pair: Pair,
    /// Its geodesics.
    pub geo: PairGeodesics,
}

/// Loads the first `limit` pairs of a set with their geodesics.
///
/// # Errors
/// An unreadable set or pair.
pub fn load_pairs(set: &Path, limit: usize) -> Result<Vec<LoadedPair>, EvalError> {
    list_pairs(set)?
        .iter()
        .take(limit)
        .map(|d| {
            let pair = Pair::load(d)?;
            let geo = PairGeodesics::for_pair(&pair, true)?;
            Ok(LoadedPair { pair, geo })
        })
        .collect()
}

/// The aggregate of `method` over loaded pairs, writing nothing (the trainer's validation: the
/// same metrics as `eval` on the same pairs).
///
/// # Errors
/// A method failure, naming the pair.
pub fn evaluate_loaded(method: &Method, set: &Path, pairs: &[LoadedPair], up: Axis) -> Result<Aggregate, EvalError> {
    let started = Instant::now();
    let mut rows = Vec::with_capacity(pairs.len());
    for p in pairs {
        rows.push(evaluate_pair(method, &p.pair, &p.geo, up, None)?.1);
    }
    let method_time: f64 = rows.iter().map(|r| r.seconds).sum();
    let opts = EvalOptions { set, limit: None, up, refine_steps: 0, zoomout: None, output: None, shard: Shard::ALL };
    Ok(aggregate(method.kind().name(), method.matching(), &rows, &opts, method_time, started.elapsed().as_secs_f64() - method_time))
}

/// The aggregate of per-pair rows.
fn aggregate(method: &str, matching: Option<&str>, rows: &[PairMetrics], opts: &EvalOptions, method_time: f64, overhead: f64) -> Aggregate {
    let n = rows.len().max(1) as f32;
    let avg = |f: fn(&PairMetrics) -> f32| rows.iter().map(f).sum::<f32>() / n;
    let mut regions: BTreeMap<String, (f32, usize)> = BTreeMap::new();
    let mut in_place: BTreeMap<String, (f32, usize)> = BTreeMap::new();
    let mut misplaced: BTreeMap<String, BTreeMap<String, f32>> = BTreeMap::new();
    for r in rows {
        for (name, &e) in &r.regions {
            let entry = regions.entry(name.clone()).or_default();
            entry.0 += e;
            entry.1 += 1;
        }
        for (name, &e) in &r.regions_in_place {
            let entry = in_place.entry(name.clone()).or_default();
            entry.0 += e;
            entry.1 += 1;
        }
        for (from, to) in &r.regions_misplaced {
            let sums = misplaced.entry(from.clone()).or_default();
            for (dest, &f) in to {
                *sums.entry(dest.clone()).or_default() += f;
            }
        }
    }
    // Fractions summed over the pairs, divided by the pairs that have the region.
    for (from, sums) in misplaced.iter_mut() {
        let pairs = regions.get(from).map_or(1, |r| r.1) as f32;
        sums.values_mut().for_each(|f| *f /= pairs);
    }
    Aggregate {
        method: method.to_string(),
        pairs: rows.len(),
        mean_geodesic_error: avg(|r| r.mean_geodesic_error),
        area_weighted_geodesic_error: avg(|r| r.area_weighted_geodesic_error),
        regions: regions.into_iter().map(|(k, (s, c))| (k, s / c as f32)).collect(),
        regions_misplaced: misplaced,
        regions_in_place: in_place.into_iter().map(|(k, (s, c))| (k, s / c as f32)).collect(),
        chamfer: avg(|r| r.chamfer),
        max_eu: avg(|r| r.max_eu),
        mean_eu: avg(|r| r.mean_eu),
        seconds_per_pair: method_time / rows.len().max(1) as f64,
        refine_steps: opts.refine_steps,
        zoomout: opts.zoomout.map(|z| z.k_end),
        zoomout_landmarks: opts.zoomout.map(|z| z.landmarks),
        matching: matching.map(String::from),
        set: opts.set.display().to_string(),
        overhead_seconds: overhead,
        doubtful: rows.iter().filter(|r| r.confidence.is_some_and(|c| c < DOUBTFUL_CONFIDENCE)).map(|r| r.pair.clone()).collect(),
        set_pairs: None,
        limit: opts.limit,
        shard: (opts.shard != Shard::ALL).then(|| opts.shard.to_string()),
        settings: BTreeMap::new(),
    }
}

/// Region names in report order (the body's order from head to feet), then any others.
fn ordered_regions(names: impl Iterator<Item = String>) -> Vec<String> {
    const ORDER: [&str; 7] = ["head", "torso", "upper-arms", "forearms", "hands", "legs", "feet"];
    let mut all: Vec<String> = names.collect();
    all.sort_by_key(|n| (ORDER.iter().position(|o| o == n).unwrap_or(ORDER.len()), n.clone()));
    all.dedup();
    all
}

/// `12.3 % (torso 9.1 %, forearms 2.0 %, …)`: the total share matched onto other regions and the
/// destinations of at least 0.5 %, largest first.
pub fn misplaced_text(to: Option<&BTreeMap<String, f32>>) -> String {
    let Some(to) = to else { return "—".to_string() };
    let mut parts: Vec<(&String, f32)> = to.iter().map(|(r, &f)| (r, f)).filter(|(_, f)| *f >= 0.005).collect();
    parts.sort_by(|x, y| y.1.total_cmp(&x.1));
    let total = to.values().fold(0.0f32, |a, &f| a + f);
    let named: Vec<String> = parts.iter().map(|(r, f)| format!("{r} {:.1} %", f * 100.0)).collect();
    if named.is_empty() {
        format!("{:.1} %", total * 100.0)
    } else {
        format!("{:.1} % ({})", total * 100.0, named.join(", "))
    }
}

/// Whether two reports' `set` fields name one set: the same folder once resolved (a relative
/// path, `./`, a trailing slash or a link name it as well as the absolute path), or, where it
/// cannot be resolved from here, the same path with `.` and trailing slashes dropped.
pub fn same_set(a: &str, b: &str) -> bool {
    let resolve = |s: &str| {
        std::fs::canonicalize(s)
            .unwrap_or_else(|_| Path::new(s).components().filter(|c| !matches!(c, std::path::Component::CurDir)).collect())
    };
    a == b || resolve(a) == resolve(b)
}

/// The Markdown summary of an evaluation (`summary.md`).
pub fn summary_markdown(e: &Evaluation) -> String {
    let a = &e.aggregate;
    let mut md = format!(
        "# Evaluation: {}\n\nSet `{}`, {} pairs, refinement {} steps{}{}.\n\n| metric | value |\n|---|---|\n| mean geodesic error | {:.4} |\n| area-weighted mean geodesic error | {:.4} |\n| Chamfer | {:.4} |\n| Max EU | {:.4} |\n| Mean EU | {:.4} |\n| seconds per pair | {:.3} |\n\n![curve](curve.png)\n\n",
        a.method,
        a.set,
        a.pairs,
        a.refine_steps,
        a.matching.as_deref().map_or(String::new(), |m| format!(", {m} matching")),
        a.zoomout.map_or(String::new(), |k| format!(", ZoomOut to {k} eigenfunctions ({} geodesic landmarks)", a.zoomout_landmarks.unwrap_or(0))),
        a.mean_geodesic_error, a.area_weighted_geodesic_error, a.chamfer, a.max_eu, a.mean_eu, a.seconds_per_pair
    );
    let regions = ordered_regions(a.regions.keys().cloned());
    if !regions.is_empty() {
        md.push_str(
            "Mean geodesic error per region of A (mean over the pairs that have it); of its points matched within the region; \
             and the share matched onto other regions of B:\n\n| region | error | matched in place | matched elsewhere |\n|---|---|---|---|\n",
        );
        for r in &regions {
            let in_place = a.regions_in_place.get(r).map_or("—".to_string(), |e| format!("{e:.4}"));
            md.push_str(&format!("| {r} | {:.4} | {in_place} | {} |\n", a.regions[r], misplaced_text(a.regions_misplaced.get(r))));
        }
        md.push('\n');
    }
    md.push_str("| pair | geodesic | area-weighted | Chamfer | Max EU | Mean EU | s |");
    for r in &regions {
        md.push_str(&format!(" {r} |"));
    }
    md.push_str(&format!("\n|---|---|---|---|---|---|---|{}\n", "---|".repeat(regions.len())));
    for r in &e.rows {
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2} |",
            r.pair, r.mean_geodesic_error, r.area_weighted_geodesic_error, r.chamfer, r.max_eu, r.mean_eu, r.seconds
        ));
        for g in &regions {
            md.push_str(&r.regions.get(g).map_or(" — |".to_string(), |v| format!(" {v:.4} |")));
        }
        md.push('\n');
    }
    if !a.doubtful.is_empty() {
        md.push_str(&format!(
            "\n**Doubtful pairs** (the two registrations agree on fewer than {:.0} % of the matches; look at these first): {}\n",
            DOUBTFUL_CONFIDENCE * 100.0,
            a.doubtful.join(", ")
        ));
    }
    md
}

/// Writes `pairs.json`, `errors.txt`, `metrics.json` and `summary.md` into `dir` (each
/// atomically).
///
/// # Errors
/// Unwritable files.
pub fn write_report(dir: &Path, e: &Evaluation) -> Result<(), EvalError> {
    std::fs::create_dir_all(dir).map_err(|err| io(dir, err))?;
    write_atomic(&dir.join("pairs.json"), pretty(&e.rows).as_bytes())?;
    let errs_text: String = e.errors.iter().map(|x| format!("{x}\n")).collect();
    write_atomic(&dir.join("errors.txt"), errs_text.as_bytes())?;
    write_atomic(&dir.join("metrics.json"), pretty(&e.aggregate).as_bytes())?;
    write_atomic(&dir.join("summary.md"), summary_markdown(e).as_bytes())?;
    Ok(())
}

/// Joins the reports of the shards of one run (`eval --shard I/N`) into the report of the whole
/// run: the pairs in numeric order of their names, their errors in the same order, the aggregate
/// recomputed from the rows (method time: the rows' own; evaluation overhead: the shards' sum).
///
/// # Errors
/// An unreadable report, reports of different runs (method, set, refinement, ZoomOut), a pair
/// present in two reports, or an `errors.txt` that does not match its rows.
pub fn merge(reports: &[&Path]) -> Result<Evaluation, EvalError> {
    let read = |path: PathBuf| std::fs::read_to_string(&path).map_err(|e| io(&path, e));
    let bad = |path: &Path, reason: String| EvalError::Invalid { path: path.to_path_buf(), reason };
    let mut first: Option<Aggregate> = None;
    let mut overhead = 0.0;
    let mut rows: Vec<(PairMetrics, Vec<f32>)> = Vec::new();
    let mut shards: Vec<(&Path, Option<String>)> = Vec::new();
    for &dir in reports {
        let agg: Aggregate =
            serde_json::from_str(&read(dir.join("metrics.json"))?).map_err(|e| bad(&dir.join("metrics.json"), e.to_string()))?;
        let pairs: Vec<PairMetrics> =
            serde_json::from_str(&read(dir.join("pairs.json"))?).map_err(|e| bad(&dir.join("pairs.json"), e.to_string()))?;
        let errors_path = dir.join("errors.txt");
        let errors: Vec<f32> = read(errors_path.clone())?
            .lines()
            .map(|l| l.trim().parse::<f32>().map_err(|_| bad(&errors_path, format!("{l:?} is not a number"))))
            .collect::<Result<_, _>>()?;
        if pairs.iter().map(|r| r.points).sum::<usize>() != errors.len() {
            return Err(bad(
                &errors_path,
                format!("{} errors for rows that count {}", errors.len(), pairs.iter().map(|r| r.points).sum::<usize>()),
            ));
        }
        if let Some(f) = &first {
            let same = f.method == agg.method
                && same_set(&f.set, &agg.set)
                && f.refine_steps == agg.refine_steps
                && f.zoomout == agg.zoomout
                && f.matching == agg.matching;
            if !same {
                return Err(bad(
                    dir,
                    format!("not the same run as {} (method, set, refinement, ZoomOut and matching must agree)", reports[0].display()),
                ));
            }
            if let Some((key, was, is)) = settings_difference(&f.settings, &agg.settings) {
                return Err(bad(dir, format!("not the same run as {}: its {key} is {is}, there {was}", reports[0].display())));
            }
            if f.limit != agg.limit || f.set_pairs != agg.set_pairs {
                return Err(bad(
                    dir,
                    format!(
                        "not the same run as {}: it covers {} pairs of the set (limit {:?}), that one {} (limit {:?})",
                        reports[0].display(),
                        agg.set_pairs.map_or("?".into(), |n| n.to_string()),
                        agg.limit,
                        f.set_pairs.map_or("?".into(), |n| n.to_string()),
                        f.limit
                    ),
                ));
            }
        }
        shards.push((dir, agg.shard.clone()));
        overhead += agg.overhead_seconds;
        first.get_or_insert(agg);
        let mut at = 0;
        for row in pairs {
            let run = errors[at..at + row.points].to_vec();
            at += row.points;
            rows.push((row, run));
        }
    }
    let Some(first) = first else { return Err(EvalError::Invalid { path: PathBuf::from("."), reason: "no reports to merge".into() }) };
    if first.set_pairs.is_some() {
        check_complete(&shards, first.set_pairs, rows.len())?;
    }
    rows.sort_by(|a, b| alphanumeric_sort::compare_str(&a.0.pair, &b.0.pair));
    if let Some(w) = rows.windows(2).find(|w| w[0].0.pair == w[1].0.pair) {
        return Err(EvalError::Invalid {
            path: PathBuf::from(&first.set),
            reason: format!("pair {} is in two of the reports", w[0].0.pair),
        });
    }
    let errors: Vec<f32> = rows.iter().flat_map(|r| r.1.iter().copied()).collect();
    let rows: Vec<PairMetrics> = rows.into_iter().map(|r| r.0).collect();
    let method_time: f64 = rows.iter().map(|r| r.seconds).sum();
    let set = PathBuf::from(&first.set);
    let zoomout = first.zoomout.map(ZoomOutOptions::up_to);
    let opts =
        EvalOptions { set: &set, limit: None, up: Axis::Y, refine_steps: first.refine_steps, zoomout, output: None, shard: Shard::ALL };
    let mut aggregate = aggregate(&first.method, first.matching.as_deref(), &rows, &opts, method_time, overhead);
    (aggregate.set_pairs, aggregate.limit, aggregate.settings) = (first.set_pairs, first.limit, first.settings.clone());
    Ok(Evaluation { rows, errors, aggregate })
}

/// The first setting two runs disagree on: `(key, first's value, second's value)`.
fn settings_difference(a: &BTreeMap<String, String>, b: &BTreeMap<String, String>) -> Option<(String, String, String)> {
    let none = || "(not recorded)".to_string();
    a.keys()
        .chain(b.keys())
        .find(|k| a.get(*k) != b.get(*k))
        .map(|k| (k.clone(), a.get(k).cloned().unwrap_or_else(none), b.get(k).cloned().unwrap_or_else(none)))
}

/// Refuses shards that do not make one whole run: shards of different splits, a shard given
/// twice, a shard missing, or fewer rows than the run's pairs (reports written before shards
/// were recorded are not checked).
fn check_complete(shards: &[(&Path, Option<String>)], set_pairs: Option<usize>, rows: usize) -> Result<(), EvalError> {
    let bad = |path: &Path, reason: String| EvalError::Invalid { path: path.to_path_buf(), reason };
    let parsed: Vec<Option<Shard>> = shards.iter().map(|(_, s)| s.as_deref().and_then(|s| s.parse().ok())).collect();
    let counts: Vec<usize> = parsed.iter().map(|s| s.map_or(1, |s| s.count)).collect();
    if let Some(k) = (1..counts.len()).find(|&k| counts[k] != counts[0]) {
        return Err(bad(
            shards[k].0,
            format!(
                "shard {} is of a split into {} but {} holds shard {} of {}: shards of one run split it alike",
                shards[k].1.as_deref().unwrap_or("(whole set)"),
                counts[k],
                shards[0].0.display(),
                shards[0].1.as_deref().unwrap_or("(whole set)"),
                counts[0]
            ),
        ));
    }
    let n = counts[0];
    let mut seen: Vec<Option<usize>> = vec![None; n];
    for (k, s) in parsed.iter().enumerate() {
        let i = s.map_or(0, |s| s.index);
        if let Some(j) = seen[i] {
            return Err(bad(shards[k].0, format!("shard {i}/{n} is also in {}", shards[j].0.display())));
        }
        seen[i] = Some(k);
    }
    if let Some(missing) = seen.iter().position(Option::is_none) {
        let given: Vec<String> = (0..n).filter(|&i| seen[i].is_some()).map(|i| format!("{i}/{n}")).collect();
        return Err(bad(
            shards[0].0,
            format!("shard {missing}/{n} is missing (given: {}); merge every shard of the run", given.join(", ")),
        ));
    }
    if let Some(total) = set_pairs {
        if rows != total {
            return Err(bad(shards[0].0, format!("the shards hold {rows} pairs of the run's {total}: one of them did not finish")));
        }
    }
    Ok(())
}

/// Pretty JSON of a report value (plain data: serialising cannot fail).
fn pretty<T: Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).expect("report values serialise")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_set_named_several_ways_is_one_set() {
        let dir = tempfile::tempdir().unwrap();
        let set = dir.path().join("set");
        std::fs::create_dir_all(&set).unwrap();
        let abs = set.to_string_lossy().into_owned();
        assert!(same_set(&abs, &format!("{abs}/")));
        assert!(same_set(&abs, &format!("{}/./set", dir.path().display())));
        assert!(same_set("data/none", "./data/none/"), "unresolvable paths compare as written");
        assert!(!same_set(&abs, &dir.path().to_string_lossy()));
        assert!(!same_set("data/a", "data/b"));
    }

    fn pair_with(points: Vec<Point>, faces: Vec<[u32; 3]>, regions: Option<Vec<String>>) -> Pair {
        let mesh = tm_geom::Mesh { points: points.clone(), faces: faces.clone(), ..Default::default() };
        let gt = (0..points.len()).map(Some).collect();
        Pair { name: "p".into(), dir: PathBuf::from("."), a: mesh.clone(), b: mesh, gt, b_surface: None, regions }
    }

    #[test]
    fn region_and_area_weighted_means() {
        // A strip of two big triangles (vertices 0-3) and a tiny fan (4-6): the tiny part's
        // errors count by their small area in the weighted mean, fully in the plain one.
        let points =
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0], [2.01, 0.0, 0.0], [2.0, 0.01, 0.0]];
        let faces = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]];
        let labels: Vec<String> = ["torso", "torso", "torso", "torso", "hands", "hands", "hands"].iter().map(|s| s.to_string()).collect();
        let pair = pair_with(points.clone(), faces, Some(labels));
        let geo = PairGeodesics::for_pair(&pair, false).unwrap();
        // Map the hand vertices wrongly (onto vertex 0), the rest exactly.
        let map = vec![0, 1, 2, 3, 0, 0, 0];
        let (m, errors) = pair_metrics(&pair, &geo, &map, &points, 0.0).unwrap();
        assert_eq!(errors.len(), 7);
        assert_eq!(m.regions["torso"], 0.0);
        assert!(m.regions["hands"] > 0.5, "{:?}", m.regions);
        assert!((m.mean_geodesic_error - m.regions["hands"] * 3.0 / 7.0).abs() < 1e-5);
        assert_eq!(m.regions_misplaced["hands"]["torso"], 1.0);
        assert!(m.regions_misplaced["torso"].is_empty() && !m.regions_in_place.contains_key("hands"));
        assert_eq!(m.regions_in_place["torso"], 0.0);
        assert!(
            m.area_weighted_geodesic_error < 0.01 * m.mean_geodesic_error,
            "{} vs {}",
            m.area_weighted_geodesic_error,
            m.mean_geodesic_error
        );
        let md = summary_markdown(&Evaluation {
            rows: vec![m.clone()],
            errors,
            aggregate: aggregate(
                "nn",
                None,
                &[m],
                &EvalOptions {
                    set: Path::new("s"),
                    limit: None,
                    up: Axis::Y,
                    refine_steps: 0,
                    zoomout: None,
                    output: None,
                    shard: Shard::ALL,
                },
                0.0,
                0.0,
            ),
        });
        assert!(md.contains("| hands |") && md.find("| torso |") < md.find("| hands |"), "{md}");
        // Every hand vertex landed on vertex 0, a torso vertex: all of the hands misplaced, onto
        // the torso, none in place; the torso all in place with no error.
        assert!(md.contains("| hands | ") && md.contains("| — | 100.0 % (torso 100.0 %) |"), "{md}");
        assert!(md.contains("| torso | 0.0000 | 0.0000 | 0.0 % |"), "{md}");
    }

    #[test]
    fn reports_read_with_other_matching_rules_do_not_merge() {
        let dir = tempfile::tempdir().unwrap();
        let points = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let pair = pair_with(points.clone(), vec![[0, 1, 2]], None);
        let geo = PairGeodesics::for_pair(&pair, false).unwrap();
        let (m, errors) = pair_metrics(&pair, &geo, &[0, 1, 2], &points, 0.0).unwrap();
        let opts =
            EvalOptions { set: Path::new("s"), limit: None, up: Axis::Y, refine_steps: 0, zoomout: None, output: None, shard: Shard::ALL };
        for (name, pair, matching) in [("a", "000", "consistent"), ("b", "001", "best-direction"), ("c", "001", "consistent")] {
            let row = PairMetrics { pair: pair.into(), ..m.clone() };
            let aggregate = aggregate("transmatch", Some(matching), std::slice::from_ref(&row), &opts, 0.0, 0.0);
            write_report(&dir.path().join(name), &Evaluation { rows: vec![row], errors: errors.clone(), aggregate }).unwrap();
        }
        let at = |n: &str| dir.path().join(n);
        let err = merge(&[&at("a"), &at("b")]).err().expect("other matching rules").to_string();
        assert!(err.contains("matching must agree"), "{err}");
        let merged = merge(&[&at("a"), &at("c")]).unwrap();
        assert_eq!(merged.aggregate.matching.as_deref(), Some("consistent"));
        assert!(summary_markdown(&merged).contains("refinement 0 steps, consistent matching."));
    }

    #[test]
    fn sets_that_cannot_be_scored_honestly_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let pair = dir.path().join("000");
        std::fs::create_dir_all(&pair).unwrap();
        let off = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        std::fs::write(pair.join("A.off"), off).unwrap();
        std::fs::write(pair.join("B.off"), off).unwrap();
        let opts =
            |limit| EvalOptions { set: dir.path(), limit, up: Axis::Y, refine_steps: 0, zoomout: None, output: None, shard: Shard::ALL };
        let run = |limit| evaluate(&Method::Nn, &opts(limit), &mut |_| Ok(())).err().map(|e| e.to_string());
        // Every row "no counterpart": not a perfect 0.
        std::fs::write(pair.join("gt_matching_A_to_B.txt"), "-1\n-1\n-1\n").unwrap();
        let e = run(None).unwrap();
        assert!(e.contains("no point of A has a counterpart"), "{e}");
        // Non-integer rows are errors, not index 0.
        for bad in ["nan", "-0.5", "1.7"] {
            std::fs::write(pair.join("gt_matching_A_to_B.txt"), format!("0\n{bad}\n2\n")).unwrap();
            let e = run(None).unwrap();
            assert!(e.contains("line 2") && e.contains("not an integer"), "{bad}: {e}");
        }
        std::fs::write(pair.join("gt_matching_A_to_B.txt"), "0\n1\n-1\n").unwrap();
        assert!(run(None).is_none(), "a good pair evaluates");
        assert!(run(Some(0)).unwrap().contains("--limit 0"));
        // Half a pair is reported, not skipped.
        let half = dir.path().join("001");
        std::fs::create_dir_all(&half).unwrap();
        std::fs::write(half.join("B.off"), off).unwrap();
        assert!(run(None).unwrap().contains("without A"));
    }
}
