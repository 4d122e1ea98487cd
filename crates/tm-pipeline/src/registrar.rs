//! [`Registrar`]: the library entry point for registering and matching shapes.
//!
//! ```no_run
//! use tm_pipeline::{Registrar, RegistrarOptions};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let device = burn::prelude::Device::default();
//! let (model, _config) = tm_model::load_checkpoint("models/paper.safetensors".as_ref(), None, &device)?;
//! let registrar = Registrar::new(model, device, RegistrarOptions::default());
//! let source = tm_geom::io::read_shape("source.ply".as_ref())?;
//! let target = tm_geom::io::read_shape("target.ply".as_ref())?;
//! let reg = registrar.register(&source.points, &target.points)?;
//! println!("chamfer {:.4}", reg.chamfer);
//! # Ok(()) }
//! ```
use burn::prelude::*;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_geom::frame::{extent, without_far_outliers, Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::Axis;
use tm_geom::spatial::PointIndex;
use tm_geom::{chamfer::chamfer_distance, GeomError, Point};
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor};
use tm_model::TransMatch;

pub use crate::cache::TARGET_CACHE_SIZE;
use crate::cache::{cached, cloud_key, sequence_key, TargetCache};
use crate::decoding::Decoder;
pub use crate::decoding::{spread_anchors, Decoding, DEFAULT_ANCHORS, DEFAULT_CHUNK, DEFAULT_EXACT_UP_TO};
use crate::orient::{Orientation, Oriented, Reference, Scores, Searcher};
use crate::refine::{refine_latents, refine_latents_batch, RefineOptions, RefineProblem};
use tm_geom::rigid::Mat3;

/// Fewest points a shape may have: below this the area estimate and attention are meaningless.
pub const MIN_POINTS: usize = 16;
/// When two shapes' up-axis extents differ by more than this factor they are taken to be in
/// different units, and each is scaled to the model height on its own.
pub const UNIT_MISMATCH_RATIO: f32 = 4.0;

/// Errors of the pipeline, naming which input is at fault.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// An input shape is unusable.
    #[error("{which}: {error}")]
    Input {
        /// "source", "target", "A" or "B".
        which: &'static str,
        /// What is wrong.
        error: GeomError,
    },
    /// The network's output is not a usable result (NaN or infinite positions); nothing should
    /// be written from it.
    #[error(
        "the network produced NaN or infinite positions for the {what}; no result was written (check the model file and the inputs' units)"
    )]
    Broken {
        /// Which registration.
        what: &'static str,
    },
}

/// Refuses a registration with a NaN or infinite position.
fn usable(points: &[Point], what: &'static str) -> Result<(), PipelineError> {
    if points.iter().flatten().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(PipelineError::Broken { what })
    }
}

/// How the [`Registrar`] treats inputs.
#[derive(Debug, Clone)]
pub struct RegistrarOptions {
    /// Map inputs into the model frame and outputs back (docs/cli.md); `false` feeds coordinates as given.
    pub normalize: bool,
    /// The inputs' up axis.
    pub up: Axis,
    /// Latent refinement after the forward pass; `None` for a single forward pass.
    pub refine: Option<RefineOptions>,
    /// Sources up to this many points are decoded exactly, whatever [`RegistrarOptions::decoding`] says.
    pub exact_up_to: usize,
    /// Largest chunk of [`Decoding::Chunked`].
    pub chunk: usize,
    /// How larger sources are decoded.
    pub decoding: Decoding,
    /// Surface attention on (`true`) or plain attention.
    pub surface_attention: bool,
    /// Seed of every random choice (chunks, refinement subsets).
    pub seed: u64,
    /// How [`Registrar::match_pair`] reads the map from its two registrations.
    pub matching: Matching,
    /// Which rotations of each shape are tried before registering it (docs/method.md,
    /// "Orientation"); anything but [`Orientation::AsGiven`] needs a reference
    /// ([`Registrar::with_reference`]).
    pub orientation: Orientation,
}

/// How [`Registrar::match_pair`] reads the A → B map when both directions are registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Matching {
    /// The best direction's map, with each point moved to the B point both registrations agree
    /// on where that agreement is much better ([`consistent_map`]), then to the best-agreed point
    /// around its match ([`local_consistent_map`]; on meshes, normals take part).
    #[default]
    Consistent,
    /// The whole map from the direction whose registration has the lower Chamfer distance (the
    /// authors' rule).
    BestDirection,
}

impl Matching {
    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Matching::Consistent => "consistent",
            Matching::BestDirection => "best-direction",
        }
    }
}

/// Candidates per point and per direction of [`Matching::Consistent`].
pub const CONSISTENT_CANDIDATES: usize = 8;
/// B points around each point's match that the local step of [`Matching::Consistent`] searches
/// ([`local_consistent_map`]).
pub const CONSISTENT_NEIGHBOURHOOD: usize = 48;
/// Weight of the normal term in the local step's cost on meshes: a length in the model frame
/// (bodies [`MODEL_HEIGHT`] tall), so opposite normals cost as much as `2 × NORMAL_WEIGHT` apart.
pub const NORMAL_WEIGHT: f32 = 0.03;
/// Where both registrations of [`Matching::Consistent`] agree on a point's match to within this
/// length in the model frame (the root of the consistent cost), a map refinement (ZoomOut) keeps
/// the match unless geodesic landmarks contradict it; it moves only the others
/// ([`MatchResult::agreed`], `tm_spectral::refine_disagreeing`).
pub const AGREED_DISTANCE: f32 = 0.06;
/// A point of [`Matching::Consistent`] leaves the best direction's match only for a candidate
/// whose cost is below this fraction of that match's: where the two registrations disagree
/// about a whole part (a left–right swap), the costs tie and the part stays whole.
pub const CONSISTENT_MARGIN: f32 = 0.25;

impl Default for RegistrarOptions {
    fn default() -> Self {
        RegistrarOptions {
            normalize: true,
            up: Axis::Y,
            refine: None,
            exact_up_to: DEFAULT_EXACT_UP_TO,
            chunk: DEFAULT_CHUNK,
            decoding: Decoding::default(),
            surface_attention: true,
            seed: 0,
            matching: Matching::default(),
            orientation: Orientation::AsGiven,
        }
    }
}

/// The result of registering a source onto a target.
#[derive(Debug, Clone)]
pub struct Registration {
    /// Source points moved onto the target, in the caller's frame, source order.
    pub registered: Vec<Point>,
    /// Chamfer distance (docs/method.md, halved sum) between `registered` and the target's
    /// points that are not far outliers, caller's units.
    pub chamfer: f32,
    /// Refinement losses (empty without refinement).
    pub refine_losses: Vec<f32>,
    /// Far outliers of the source and of the target, set aside (see [`Prepared::far`]).
    pub far_outliers: (usize, usize),
    /// The orientations the source and the target were registered in.
    pub orientation: (Oriented, Oriented),
}

/// A dense correspondence A → B.
#[derive(Debug, Clone)]
pub struct MatchResult {
    /// Row i: index in B of the point matching point i of A.
    pub a_to_b: Vec<usize>,
    /// Chamfer distance of the registration the map was read from.
    pub chamfer: f32,
    /// Which registration was used: `true` when B was registered onto A.
    pub used_b_onto_a: bool,
    /// A registered onto B, in B's coordinates (bidirectional matching only).
    pub a_on_b: Option<Vec<Point>>,
    /// Far outliers of A and of B, set aside (see [`Prepared::far`]).
    pub far_outliers: (usize, usize),
    /// Per A point (`[n_A]`), how far the two registrations disagree on its match `j`: the root
    /// of the consistent cost `|A_i→B − B_j|² + |B_j→A − A_i|²` in the model frame
    /// ([`Matching::Consistent`] only).
    pub disagreement: Option<Vec<f32>>,
    /// The orientations A and B were registered in.
    pub orientation: (Oriented, Oriented),
}

impl MatchResult {
    /// Per A point (`[n_A]`), whether the two registrations agree on its match ([`agreed`]):
    /// the rows a map refinement keeps. `None` without [`MatchResult::disagreement`].
    pub fn agreed(&self) -> Option<Vec<bool>> {
        self.disagreement.as_deref().map(agreed)
    }
}

/// Per point of a disagreement (`[n]`, as [`MatchResult::disagreement`]), whether it is within
/// [`AGREED_DISTANCE`]: the points whose match a refinement (ZoomOut) keeps.
pub fn agreed(disagreement: &[f32]) -> Vec<bool> {
    disagreement.iter().map(|&d| d <= AGREED_DISTANCE).collect()
}

/// A shape in the model frame: points, their area estimate and the frame that maps back.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Points in the model frame, `[n, 3]`.
    pub points: Vec<Point>,
    /// Area estimate of each point, `[n]`.
    pub areas: Vec<f32>,
    /// The similarity transform from user coordinates.
    pub frame: Frame,
    /// Far outliers of the input (`tm_geom::frame::far_outliers`), `[n]`, empty when there are
    /// none: the network sees each at its nearest inlier, so a stray point neither drags the
    /// target's latents nor escapes the source's registration.
    pub far: Vec<bool>,
    /// The orientation the shape was put in (its rotation is the frame's).
    pub orientation: Oriented,
}

impl Prepared {
    /// A shape in the model frame; far outliers are moved onto their nearest inlier and the
    /// areas re-estimated, so every point the network sees lies on the shape.
    fn new(raw: &[Point], points: Vec<Point>, areas: Vec<f32>, frame: Frame, orientation: Oriented) -> Prepared {
        let Some(far) = tm_geom::frame::far_outliers(raw) else { return Prepared { points, areas, frame, far: Vec::new(), orientation } };
        let inliers: Vec<Point> = points.iter().zip(&far).filter(|(_, &f)| !f).map(|(p, _)| *p).collect();
        let (lo, hi) = inliers
            .iter()
            .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| ([0, 1, 2].map(|k| lo[k].min(p[k])), [0, 1, 2].map(|k| hi[k].max(p[k]))));
        let index = PointIndex::new(&inliers);
        let mut points = points;
        for (p, _) in points.iter_mut().zip(&far).filter(|(_, &f)| f) {
            // Clamped into the inliers' box first, so the search never meets an overflowing distance.
            let q = [0, 1, 2].map(|k| p[k].clamp(lo[k], hi[k]));
            *p = inliers[index.nearest(&q).0];
        }
        let areas = estimate_areas(&points, AREA_RADIUS);
        Prepared { points, areas, frame, far, orientation }
    }

    /// Number of far outliers.
    pub fn far_outliers(&self) -> usize {
        self.far.iter().filter(|&&f| f).count()
    }

    /// The points that are not far outliers, `[n_inliers, 3]`.
    pub fn inliers(&self) -> std::borrow::Cow<'_, [Point]> {
        if self.far.is_empty() {
            return std::borrow::Cow::Borrowed(&self.points);
        }
        std::borrow::Cow::Owned(self.points.iter().zip(&self.far).filter(|(_, &f)| !f).map(|(p, _)| *p).collect())
    }
}

/// Registers and matches shapes with one network on one device.
pub struct Registrar {
    model: TransMatch,
    device: Device,
    options: RegistrarOptions,
    cache: std::sync::Mutex<TargetCache>,
    /// The orientation search's reference and its latents (from the search's network).
    reference: Option<(Reference, Tensor<3>)>,
    /// The network the orientation search registers hypotheses with, when it is not `model`.
    search_model: Option<TransMatch>,
}

fn validate(points: &[Point], which: &'static str) -> Result<(), PipelineError> {
    let err = |source| PipelineError::Input { which, error: source };
    if points.len() < MIN_POINTS {
        return Err(err(GeomError::TooFewPoints { needed: MIN_POINTS, got: points.len() }));
    }
    tm_geom::mesh::check_finite(points).map_err(err)?;
    if (0..3).all(|k| extent(points, k) == 0.0) {
        return Err(err(GeomError::Degenerate));
    }
    if let Some(problem) = tm_geom::frame::not_a_surface(points, MIN_POINTS) {
        return Err(err(problem));
    }
    Ok(())
}

impl Registrar {
    /// A registrar using `model` on `device`.
    pub fn new(model: TransMatch, device: Device, options: RegistrarOptions) -> Self {
        Registrar { model, device, options, cache: Default::default(), reference: None, search_model: None }
    }

    /// This registrar with `model` as the network the orientation search registers its
    /// hypotheses with (docs/method.md, "Orientation"); registration keeps its own. A network
    /// fine-tuned on one kind of pose can register those poses better while ranking orientations
    /// worse. A reference already set is encoded again by `model`.
    pub fn with_search_model(mut self, model: TransMatch) -> Self {
        self.search_model = Some(model);
        if let Some((reference, _)) = self.reference.take() {
            let latents = self.reference_latents(&reference);
            self.reference = Some((reference, latents));
        }
        self.cache = Default::default();
        self
    }

    /// The network the orientation search uses.
    fn search_network(&self) -> &TransMatch {
        self.search_model.as_ref().unwrap_or(&self.model)
    }

    /// The reference's latents, `[1, n_latents, d]`, from the search's network.
    fn reference_latents(&self, reference: &Reference) -> Tensor<3> {
        self.search_network().encode(points_to_tensor(&reference.points, &self.device), self.log_areas(&reference.areas))
    }

    /// This registrar with `reference` (points of a shape in canonical facing, up along `up`;
    /// for the body models the body template) as what orientation hypotheses are registered
    /// against (docs/method.md, "Orientation").
    ///
    /// # Errors
    /// A reference that cannot be normalised.
    pub fn with_reference(self, reference: &[Point], up: Axis) -> Result<Self, PipelineError> {
        self.with_reference_core(reference, up, None)
    }

    /// [`Registrar::with_reference`] with the reference's core (`[n]`, a flag per point; for the
    /// body template its torso and head, [`crate::orient::reference_core`]), whose fit refines
    /// the found orientation ([`Reference::with_core`]).
    ///
    /// # Errors
    /// As [`Registrar::with_reference`]; `core` of another length than `reference`.
    pub fn with_reference_core(mut self, reference: &[Point], up: Axis, core: Option<&[bool]>) -> Result<Self, PipelineError> {
        let reference = Reference::with_core(reference, up, core).map_err(|error| PipelineError::Input { which: "reference", error })?;
        let latents = self.reference_latents(&reference);
        self.reference = Some((reference, latents));
        self.cache = Default::default();
        Ok(self)
    }

    /// Whether an orientation reference is set.
    pub fn has_reference(&self) -> bool {
        self.reference.is_some()
    }

    /// Sets which rotations later calls try ([`RegistrarOptions::orientation`]).
    pub fn set_orientation(&mut self, orientation: Orientation) {
        self.options.orientation = orientation;
    }

    fn searcher(&self) -> Option<Searcher<'_>> {
        let (reference, latents) = self.reference.as_ref()?;
        Some(Searcher {
            model: self.search_network(),
            device: &self.device,
            surface_attention: self.options.surface_attention,
            reference,
            reference_latents: latents.clone(),
        })
    }

    /// The orientation of a shape given in the caller's axes (cached per shape): the up axis's
    /// turn alone for [`Orientation::AsGiven`], otherwise the search's choice.
    ///
    /// # Errors
    /// A search without a reference; a shape that cannot be normalised.
    pub fn orientation_of(&self, points: &[Point]) -> Result<Oriented, GeomError> {
        let _timer = tm_geom::profile::Timer::new("orientation search");
        let (up, orientation) = (self.options.up, self.options.orientation);
        if orientation == Orientation::AsGiven {
            return Ok(Oriented::fixed(tm_geom::frame::up_rotation(up)));
        }
        let Some(searcher) = self.searcher() else {
            return Err(GeomError::InvalidArgument(format!(
                "orientation search ({}) needs a reference shape in canonical facing; none was given",
                orientation.name()
            )));
        };
        let key = sequence_key(points) ^ (up.index() as u64) ^ ((orientation as u64) << 8);
        let lock = || self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(found) = lock().orientation(key) {
            return Ok(found);
        }
        // Searched without holding the cache, so parallel workers search their shapes at once.
        let found = searcher.search(points, up, orientation)?;
        let mut cache = lock();
        let TargetCache { orientations, hits, .. } = &mut *cache;
        cached(orientations, key, hits, || Ok::<_, GeomError>(found))
    }

    /// Every hypothesis of `orientation` for a shape with its scores at the coarse and at the
    /// fine sample, unrefined (for studying the search; [`Registrar::orientation_of`] is what
    /// registration uses).
    ///
    /// # Errors
    /// As [`Registrar::orientation_of`].
    pub fn orientation_hypotheses(&self, points: &[Point], orientation: Orientation) -> Result<Vec<(Mat3, Scores, Scores)>, GeomError> {
        let searcher = self.searcher().ok_or_else(|| GeomError::InvalidArgument("no orientation reference".into()))?;
        searcher.score_all(points, self.options.up, orientation)
    }

    /// How often a target's frame, areas or latents came from the cache instead of being
    /// recomputed (one target meeting several sources).
    pub fn cache_hits(&self) -> usize {
        self.cache.lock().map(|c| c.hits).unwrap_or(0)
    }

    /// Sets the latent refinement of later calls (`None`: one forward pass); the target cache
    /// stays.
    pub fn set_refine(&mut self, refine: Option<RefineOptions>) {
        self.options.refine = refine;
    }

    /// The options in use.
    pub fn options(&self) -> &RegistrarOptions {
        &self.options
    }

    /// The network.
    pub fn model(&self) -> &TransMatch {
        &self.model
    }

    /// The device the network runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Frames for a pair: both share the target's scale unless their sizes differ by more than
    /// [`UNIT_MISMATCH_RATIO`]; each keeps its own area-weighted centre.
    ///
    /// # Errors
    /// As [`Registrar::register`].
    pub fn prepare_pair(&self, source: &[Point], target: &[Point]) -> Result<(Prepared, Prepared), PipelineError> {
        validate(source, "source")?;
        validate(target, "target")?;
        let up = self.options.up;
        if !self.options.normalize {
            let identity = Frame { center: [0.0; 3], scale: 1.0, rotation: tm_geom::frame::up_rotation(Axis::Y) };
            let raw = |pts: &[Point]| {
                Prepared::new(pts, pts.to_vec(), estimate_areas(pts, AREA_RADIUS), identity, Oriented::fixed(identity.rotation))
            };
            return Ok((raw(source), raw(target)));
        }
        let as_given = self.options.orientation == Orientation::AsGiven;
        let orient = |pts: &[Point], which| self.orientation_of(pts).map_err(|error| PipelineError::Input { which, error });
        // The two searches side by side, each on its own share of the threads: a search's
        // batched passes of 128-point samples keep one thread busy better than two.
        type Search<'a> = Box<dyn FnOnce() -> Result<Oriented, PipelineError> + Send + 'a>;
        let jobs: Vec<Search<'_>> = vec![Box::new(|| orient(source, "source")), Box::new(|| orient(target, "target"))];
        let searched = (!as_given).then(|| tm_model::cpu::side_by_side(jobs, || ())).flatten().map(<[_; 2]>::try_from);
        let (os, ot) = match searched {
            Some(Ok([os, ot])) => (os?, ot?),
            _ => (orient(source, "source")?, orient(target, "target")?),
        };
        let fit = |pts: &[Point], which, o: &Oriented, mode| {
            let fitted = if as_given { Frame::fit_with_areas(pts, up, mode) } else { Frame::fit_rotated(pts, o.rotation, 'y', mode) };
            fitted.map_err(|source| PipelineError::Input { which, error: source })
        };
        let prep = |pts: &[Point], (frame, areas): (Frame, Vec<f32>), o: Oriented| Prepared::new(pts, frame.to_model(pts), areas, frame, o);
        // The target's frame depends on the target alone: computed once per target.
        let target_fit = {
            let key = sequence_key(target) ^ (up.index() as u64) ^ ((self.options.orientation as u64) << 8);
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            let TargetCache { fits, hits, .. } = &mut *cache;
            cached(fits, key, hits, || fit(target, "target", &ot, ScaleMode::Height(MODEL_HEIGHT)))?
        };
        let height = |pts: &[Point], o: &Oriented| {
            let inliers = without_far_outliers(pts);
            if as_given {
                extent(&inliers, up.index())
            } else {
                tm_geom::frame::extent_along(&inliers, &o.rotation[1])
            }
        };
        let (es, et) = (height(source, &os), height(target, &ot));
        let ratio = if es > 0.0 && et > 0.0 { (es / et).max(et / es) } else { f32::INFINITY };
        let mode = if ratio > UNIT_MISMATCH_RATIO { ScaleMode::Height(MODEL_HEIGHT) } else { ScaleMode::Fixed(target_fit.0.scale) };
        let source_fit = fit(source, "source", &os, mode)?;
        Ok((prep(source, source_fit, os), prep(target, target_fit, ot)))
    }

    fn log_areas(&self, areas: &[f32]) -> Option<Tensor<2>> {
        self.options.surface_attention.then(|| log_areas_to_tensor(areas, &self.device))
    }

    /// The latents `[1, n_latents, d]` of a target given in the model frame, from the cache when
    /// this target was encoded recently.
    pub fn encode_model_frame(&self, target: &[Point], areas: &[f32]) -> Tensor<3> {
        let key = cloud_key(target, self.options.surface_attention.then_some(areas));
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let TargetCache { latents, hits, .. } = &mut *cache;
        let encoded = cached(latents, key, hits, || {
            Ok::<_, std::convert::Infallible>(self.model.encode(points_to_tensor(target, &self.device), self.log_areas(areas)))
        });
        encoded.unwrap_or_else(|never| match never {})
    }

    /// Decodes a model-frame source with `latents`: exactly up to `exact_up_to` points, larger sources
    /// as [`RegistrarOptions::decoding`] says.
    pub fn decode_model_frame(&self, source: &[Point], areas: &[f32], latents: &Tensor<3>) -> Vec<Point> {
        let o = &self.options;
        let decoder = Decoder { model: &self.model, device: &self.device, surface_attention: o.surface_attention };
        decoder.decode(source, areas, latents, o.decoding.effective(source.len(), o.exact_up_to, o.chunk), o.chunk, o.seed)
    }

    fn register_prepared(&self, source: &Prepared, target: &Prepared, progress: &mut dyn FnMut(usize, f32)) -> (Vec<Point>, Vec<f32>) {
        let mut latents = self.encode_model_frame(&target.points, &target.areas);
        let mut losses = Vec::new();
        if let Some(opts) = &self.options.refine {
            let areas = self.options.surface_attention.then_some(source.areas.as_slice());
            let out = refine_latents(&self.model, &source.points, areas, &target.points, latents, opts, progress);
            latents = out.latents;
            losses = out.losses;
        }
        (self.decode_model_frame(&source.points, &source.areas, &latents), losses)
    }

    /// [`Registrar::register_prepared`] of two (source, target) pairs, refined together
    /// ([`refine_latents_batch`]) when refinement is set.
    fn register_prepared_both(&self, s1: &Prepared, t1: &Prepared, s2: &Prepared, t2: &Prepared) -> (Vec<Point>, Vec<Point>) {
        let Some(opts) = &self.options.refine else {
            return (self.register_prepared(s1, t1, &mut |_, _| {}).0, self.register_prepared(s2, t2, &mut |_, _| {}).0);
        };
        let attention = self.options.surface_attention;
        let problems = [(s1, t1), (s2, t2)]
            .into_iter()
            .map(|(s, t)| RefineProblem {
                source: &s.points,
                source_areas: attention.then_some(s.areas.as_slice()),
                target: &t.points,
                latents: self.encode_model_frame(&t.points, &t.areas),
            })
            .collect();
        let mut out = refine_latents_batch(&self.model, problems, opts, &mut |_, _| {});
        let second = out.pop().expect("two outcomes");
        let first = out.pop().expect("two outcomes");
        (self.decode_model_frame(&s1.points, &s1.areas, &first.latents), self.decode_model_frame(&s2.points, &s2.areas, &second.latents))
    }

    /// Deforms `source` onto `target` (docs/method.md, `register(S, T)`), with refinement if set.
    ///
    /// # Errors
    /// An input with fewer than [`MIN_POINTS`] points, non-finite coordinates or zero extent.
    pub fn register(&self, source: &[Point], target: &[Point]) -> Result<Registration, PipelineError> {
        self.register_with_progress(source, target, &mut |_, _| {})
    }

    /// [`Registrar::register`] reporting refinement steps as `(step, loss)`.
    ///
    /// # Errors
    /// As [`Registrar::register`].
    pub fn register_with_progress(
        &self,
        source: &[Point],
        target: &[Point],
        progress: &mut dyn FnMut(usize, f32),
    ) -> Result<Registration, PipelineError> {
        validate(source, "source")?;
        validate(target, "target")?;
        let (s, t) = self.prepare_pair(source, target)?;
        let (registered_model, refine_losses) = tm_geom::profile::time("network", || self.register_prepared(&s, &t, progress));
        let registered = t.frame.from_model(&registered_model);
        usable(&registered, "source registered onto the target")?;
        // Measured in the model frame, so a target in huge units does not overflow.
        let chamfer = chamfer_distance(&registered_model, &t.inliers()) / t.frame.scale;
        Ok(Registration {
            registered,
            chamfer,
            refine_losses,
            far_outliers: (s.far_outliers(), t.far_outliers()),
            orientation: (s.orientation, t.orientation),
        })
    }

    /// The decoder's cross-attention of each latent over the source points at decoder `layer`
    /// (0-based), averaged over heads: `[n_latents][n_source]`, each source point's weights over
    /// the latents summing to 1. Large sources are processed in chunks like [`Registrar::decode_model_frame`].
    pub fn decoder_attention(&self, source: &Prepared, latents: &Tensor<3>, layer: usize) -> Vec<Vec<f32>> {
        let n = source.points.len();
        let l = self.model.n_latents();
        let mut out = vec![vec![0f32; n]; l];
        let step = self.options.chunk.max(1);
        for start in (0..n).step_by(step) {
            let end = (start + step).min(n);
            let pts = &source.points[start..end];
            let ars = &source.areas[start..end];
            let (_, trace) = self.model.decode_with_trace(points_to_tensor(pts, &self.device), self.log_areas(ars), latents.clone());
            let maps = &trace.cross_attention;
            let m = maps[layer.min(maps.len() - 1)].clone().mean_dim(1); // [1, 1, n_chunk, L]
            let values = m.into_data().try_to_vec::<f32>().unwrap_or_default();
            for (i, row) in values.chunks_exact(l).enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    out[j][start + i] = v;
                }
            }
        }
        out
    }

    /// Number of decoder layers of the network.
    pub fn decoder_layers(&self) -> usize {
        self.model.decoder_layers()
    }

    /// Correspondence A → B (docs/method.md, "Bidirectional matching"): register B onto A and A onto
    /// B, then read the map as [`RegistrarOptions::matching`] says. `one_way` registers B onto A only.
    ///
    /// # Errors
    /// As [`Registrar::register`], naming "A" or "B".
    pub fn match_pair(&self, a: &[Point], b: &[Point], one_way: bool) -> Result<MatchResult, PipelineError> {
        self.match_surfaces(a, &[], b, &[], one_way)
    }

    /// [`Registrar::match_pair`] of two meshes. Where both have triangles, the local step of
    /// [`Matching::Consistent`] also compares vertex normals (those of each shape and of its
    /// registration, on its own triangles), so a hand resting on a hip, facing it, is told from it.
    ///
    /// # Errors
    /// As [`Registrar::match_pair`]; a triangle naming a vertex the shape lacks.
    pub fn match_meshes(&self, a: &tm_geom::Mesh, b: &tm_geom::Mesh, one_way: bool) -> Result<MatchResult, PipelineError> {
        self.match_surfaces(&a.points, &a.faces, &b.points, &b.faces, one_way)
    }

    fn match_surfaces(
        &self,
        a: &[Point],
        a_faces: &[[u32; 3]],
        b: &[Point],
        b_faces: &[[u32; 3]],
        one_way: bool,
    ) -> Result<MatchResult, PipelineError> {
        validate(a, "A")?;
        validate(b, "B")?;
        for (which, faces, n) in [("A", a_faces, a.len()), ("B", b_faces, b.len())] {
            tm_geom::mesh::check_faces(faces, n).map_err(|error| PipelineError::Input { which, error })?;
        }
        // B onto A: every point of A takes the index of the nearest registered B point (T→S).
        let (sb, ta) = self.prepare_pair(b, a)?;
        // Both directions, refined together when refinement is on.
        let (b_on_a, a_on_b) = if one_way {
            (tm_geom::profile::time("network", || self.register_prepared(&sb, &ta, &mut |_, _| {}).0), None)
        } else {
            let (sa, tb) = self.prepare_pair(a, b)?;
            let (b_on_a, a_on_b) = tm_geom::profile::time("network", || self.register_prepared_both(&sb, &ta, &sa, &tb));
            (b_on_a, Some((a_on_b, sa, tb)))
        };
        usable(&b_on_a, "B registered onto A")?;
        let far_outliers = (ta.far_outliers(), sb.far_outliers());
        let chamfer_ba = chamfer_distance(&b_on_a, &ta.inliers());
        let from_b_onto_a = || PointIndex::new(&b_on_a).nearest_map(&ta.points);
        if one_way {
            return Ok(MatchResult {
                a_to_b: from_b_onto_a(),
                chamfer: chamfer_ba / ta.frame.scale,
                used_b_onto_a: true,
                a_on_b: None,
                far_outliers,
                disagreement: None,
                orientation: (ta.orientation, sb.orientation),
            });
        }
        let (a_on_b, _sa, tb) = a_on_b.expect("both directions unless one_way");
        usable(&a_on_b, "A registered onto B")?;
        let chamfer_ab = chamfer_distance(&a_on_b, &tb.inliers());
        let a_on_b_user = Some(tb.frame.from_model(&a_on_b));
        let mut result = if chamfer_ba <= chamfer_ab {
            MatchResult {
                a_to_b: from_b_onto_a(),
                chamfer: chamfer_ba / ta.frame.scale,
                used_b_onto_a: true,
                a_on_b: a_on_b_user,
                far_outliers,
                disagreement: None,
                orientation: (ta.orientation, sb.orientation),
            }
        } else {
            // Registered A lies on B: each A point takes its nearest B point (S→T).
            MatchResult {
                a_to_b: PointIndex::new(&tb.points).nearest_map(&a_on_b),
                chamfer: chamfer_ab / tb.frame.scale,
                used_b_onto_a: false,
                a_on_b: a_on_b_user,
                far_outliers,
                disagreement: None,
                orientation: (ta.orientation, sb.orientation),
            }
        };
        if self.options.matching == Matching::Consistent {
            let _timer = tm_geom::profile::Timer::new("consistent map");
            let (a, b) = (&ta.points, &tb.points);
            let global = consistent_map(a, b, &a_on_b, &b_on_a, &result.a_to_b, CONSISTENT_CANDIDATES);
            let normals = (!a_faces.is_empty() && !b_faces.is_empty()).then(|| {
                use tm_geom::mesh::vertex_normals;
                SurfaceNormals {
                    a: vertex_normals(a, a_faces),
                    b: vertex_normals(b, b_faces),
                    a_on_b: vertex_normals(&a_on_b, a_faces),
                    b_on_a: vertex_normals(&b_on_a, b_faces),
                }
            });
            result.a_to_b = local_consistent_map(a, b, &a_on_b, &b_on_a, normals.as_ref(), &global, CONSISTENT_NEIGHBOURHOOD);
            let cost = |i: usize, j: usize| tm_geom::mesh::dist_sq(&a_on_b[i], &b[j]) + tm_geom::mesh::dist_sq(&a[i], &b_on_a[j]);
            result.disagreement = Some(result.a_to_b.iter().enumerate().map(|(i, &j)| cost(i, j).sqrt()).collect());
        }
        Ok(result)
    }
}

/// Cycle-consistent correspondence A → B from both registrations (docs/method.md, "Consistent
/// matching"). The cost of B point `j` for A point `i` is `|a_on_b[i] − b[j]|² + |b_on_a[j] − a[i]|²`
/// (each term in its target's frame): low only where both registrations agree. Each point keeps
/// its match in `base` (the best direction's map) unless one of its candidates — the `k` points
/// of `b` nearest to `a_on_b[i]` and the `k` whose registrations `b_on_a` land nearest to `a[i]` —
/// costs less than [`CONSISTENT_MARGIN`] times as much.
/// `a`, `a_on_b`, `base`: `[n]`; `b`, `b_on_a`: `[m]`, m ≥ 1; returns `[n]` indices into `b`.
pub fn consistent_map(a: &[Point], b: &[Point], a_on_b: &[Point], b_on_a: &[Point], base: &[usize], k: usize) -> Vec<usize> {
    use rayon::prelude::*;
    use tm_geom::mesh::dist_sq;
    let (in_b, in_b_on_a) = (PointIndex::new(b), PointIndex::new(b_on_a));
    a.par_iter()
        .zip(a_on_b)
        .zip(base)
        .map(|((pa, pab), &j0)| {
            let cost = |j: usize| dist_sq(pab, &b[j]) + dist_sq(pa, &b_on_a[j]);
            let best = in_b
                .k_nearest(pab, k)
                .into_iter()
                .chain(in_b_on_a.k_nearest(pa, k))
                .map(|(j, _)| j)
                .min_by(|&x, &y| cost(x).total_cmp(&cost(y)))
                .expect("B has points");
            if cost(best) < CONSISTENT_MARGIN * cost(j0) {
                best
            } else {
                j0
            }
        })
        .collect()
}

/// Unit vertex normals of both shapes and of both registrations (each on its own shape's
/// triangles), for [`local_consistent_map`]: `a`, `a_on_b`: `[n]`; `b`, `b_on_a`: `[m]`.
pub struct SurfaceNormals {
    /// Of A.
    pub a: Vec<Point>,
    /// Of B.
    pub b: Vec<Point>,
    /// Of A registered onto B.
    pub a_on_b: Vec<Point>,
    /// Of B registered onto A.
    pub b_on_a: Vec<Point>,
}

/// The local step of [`Matching::Consistent`] (docs/method.md): each A point `i` moves to the
/// cheapest of its match's `k` nearest B points (the match included), by the cost of
/// [`consistent_map`] plus, with `normals`, `NORMAL_WEIGHT² × (|n(a_on_b[i]) − n(b[j])|² +
/// |n(b_on_a[j]) − n(a[i])|²)`. No margin: a point only moves within its match's surroundings.
/// Shapes as [`consistent_map`]; `map`: `[n]` indices into `b`.
pub fn local_consistent_map(
    a: &[Point],
    b: &[Point],
    a_on_b: &[Point],
    b_on_a: &[Point],
    normals: Option<&SurfaceNormals>,
    map: &[usize],
    k: usize,
) -> Vec<usize> {
    use rayon::prelude::*;
    use tm_geom::mesh::dist_sq;
    let in_b = PointIndex::new(b);
    let w2 = NORMAL_WEIGHT * NORMAL_WEIGHT;
    (0..a.len())
        .into_par_iter()
        .map(|i| {
            let cost = |j: usize| {
                let c = dist_sq(&a_on_b[i], &b[j]) + dist_sq(&a[i], &b_on_a[j]);
                match normals {
                    Some(n) => c + w2 * (dist_sq(&n.a_on_b[i], &n.b[j]) + dist_sq(&n.b_on_a[j], &n.a[i])),
                    None => c,
                }
            };
            let j0 = map[i];
            in_b.k_nearest(&b[j0], k).into_iter().map(|(j, _)| j).fold(j0, |best, j| if cost(j) < cost(best) { j } else { best })
        })
        .collect()
}
