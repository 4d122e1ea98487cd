//! Orientation search (docs/method.md, "Orientation"): the rotation that brings a shape into
//! the facing the network was trained on, found by the network itself.
//!
//! The network was trained on bodies standing up along `y` and facing `+z` within about ±45°.
//! A scan turned away, turned sideways, lying down or in a file with arbitrary axes is outside
//! that range. For each shape, a small sample of it is put under several rotation hypotheses
//! (turns about the up axis; with the up axis unknown, each principal axis of the shape as up
//! as well), and registered both ways against a *reference* in canonical facing (the body
//! template) in one batched pass. The hypothesis under which the reference's registration lies
//! closest to the shape (ties broken by how much of the shape it covers) is kept and refined by
//! the rotation that best aligns the reference with its registration onto the shape (Kabsch,
//! reweighted so limbs posed otherwise do not tilt it), so the shape ends up facing the way the
//! reference does, not only within a hypothesis step of it.
use burn::prelude::*;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_geom::frame::{up_rotation, without_far_outliers, Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::linalg::{dot, mul, ry, transpose};
use tm_geom::rigid::{robust_rotation, Axis, Mat3, RotationFreedom};
use tm_geom::sampling::farthest_point_sampling;
use tm_geom::spatial::PointIndex;
use tm_geom::{chamfer::chamfer_distance, GeomError, Point};
use tm_model::bridge::{batch_log_areas, batch_to_tensor, tensor_to_points};
use tm_model::TransMatch;

/// Which rotations of each shape the registrar considers before registering it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Orientation {
    /// As given: the up axis turned onto `y`, the facing left as it is (the network's trained
    /// range is about ±45° around facing `+z`).
    AsGiven,
    /// Any facing about the given up axis: [`FACING_HYPOTHESES`] turns, the best one kept and
    /// refined about the up axis.
    #[default]
    Facing,
    /// Any rotation (the up axis unknown): each principal axis of the shape, either way, as up,
    /// with [`FACING_HYPOTHESES`] turns about it, the best one kept and refined in 3D.
    Any,
}

impl Orientation {
    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Orientation::AsGiven => "as-given",
            Orientation::Facing => "facing",
            Orientation::Any => "any",
        }
    }
}

/// Turns about the up axis tried per up direction (every 45°: the network's trained range is
/// about ±45° around facing `+z`, and the refinement closes the rest).
pub const FACING_HYPOTHESES: usize = 8;
/// Points of each shape (and of the reference) every hypothesis is registered with: the first
/// points of a farthest-point sample.
pub const COARSE_POINTS: usize = 128;
/// Points of each shape (and of the reference) the close calls are registered with again: the
/// farthest-point sample whose first [`COARSE_POINTS`] the coarse pass used.
pub const FINE_POINTS: usize = 512;
/// When the best coarse hypothesis scores less than this factor better than the best one more
/// than [`DISTINCT_DEG`] from it, the [`CLOSE_CALLS`] best distinct hypotheses are scored again
/// at [`FINE_POINTS`].
pub const DOUBT_MARGIN: f32 = 1.15;
/// Distinct hypotheses scored again at [`FINE_POINTS`] on a close call.
pub const CLOSE_CALLS: usize = 3;
/// A refinement turning the shape by more than this (degrees) is not taken: the hypotheses are
/// closer together than that.
pub const MAX_REFINE_DEG: f32 = 45.0;
/// Kabsch refinements of the kept hypothesis (each one batched pass of one hypothesis).
pub const REFINE_ROUNDS: usize = 2;
/// Reweightings of each refinement's Kabsch fit ([`robust_rotation`]): the parts of the shape
/// posed unlike the reference (a raised arm, a bent knee) stop tilting the fit.
pub const ROBUST_ROUNDS: usize = 3;

/// Weight, against 1 for the reference's core (the body template's torso and head), of its other
/// points in the refinement's fit: the limbs are posed anyhow and tilt and turn the fit, the
/// trunk and head stand and face as the network's training bodies do.
pub const LIMB_WEIGHT: f32 = 0.2;

/// The regions of a reference labelled by body region (`<template>_regions.txt`) that are its
/// core: the trunk and the head, whose pose the network's training bodies share.
pub const CORE_REGIONS: [&str; 2] = ["torso", "head"];

/// The core flags of a reference from its per-point region labels: the [`CORE_REGIONS`] points.
pub fn reference_core<S: AsRef<str>>(labels: &[S]) -> Vec<bool> {
    labels.iter().map(|l| CORE_REGIONS.contains(&l.as_ref())).collect()
}

/// Hypotheses per batched network pass.
const BATCH: usize = 12;
/// Two orientations closer than this (degrees) are the same for [`Oriented::runner_up`].
pub const DISTINCT_DEG: f32 = 60.0;

/// A shape in canonical facing that hypotheses are registered against (the body template for
/// the body models), in the model frame, sampled to [`ORIENT_POINTS`].
#[derive(Debug, Clone)]
pub struct Reference {
    /// `[m, 3]`, model frame, a farthest-point sample (its first [`COARSE_POINTS`] are the
    /// coarse pass's).
    pub points: Vec<Point>,
    /// `[m]`, areas of `points`.
    pub areas: Vec<f32>,
    /// Areas of the first [`COARSE_POINTS`] of `points` on their own.
    pub coarse_areas: Vec<f32>,
    /// `[m]`, whether each of `points` is on the reference's core (all `true` without one).
    pub core: Vec<bool>,
}

impl Reference {
    /// The reference from a shape in canonical facing whose up axis is `up`.
    ///
    /// # Errors
    /// A shape that cannot be normalised (too few points, non-finite, flat along `up`).
    pub fn new(points: &[Point], up: Axis) -> Result<Reference, GeomError> {
        Reference::with_core(points, up, None)
    }

    /// [`Reference::new`] with `core` (`[n]`, one flag per point of `points`, e.g. the body
    /// template's torso and head): the refinement weights the other points by [`LIMB_WEIGHT`].
    /// Each sampled point takes the flag of the nearest of `points`.
    ///
    /// # Errors
    /// As [`Reference::new`]; `core` of another length than `points`.
    pub fn with_core(points: &[Point], up: Axis, core: Option<&[bool]>) -> Result<Reference, GeomError> {
        if let Some(core) = core {
            if core.len() != points.len() {
                return Err(GeomError::InvalidArgument(format!("{} core flags for a reference of {} points", core.len(), points.len())));
            }
        }
        let sample = sample(points);
        let core = match core {
            Some(core) => {
                let index = PointIndex::new(points);
                sample.iter().map(|p| core[index.nearest(p).0]).collect()
            }
            None => vec![true; sample.len()],
        };
        let (frame, areas) = Frame::fit_with_areas(&sample, up, ScaleMode::Height(MODEL_HEIGHT))?;
        let points = frame.to_model(&sample);
        let coarse_areas = estimate_areas(&points[..COARSE_POINTS.min(points.len())], AREA_RADIUS);
        Ok(Reference { points, areas, coarse_areas, core })
    }

    /// The weights of a refinement's fit on the first `m` points: their areas (of the whole
    /// sample, or of the coarse one on its own), off the core times [`LIMB_WEIGHT`].
    fn fit_weights(&self, m: usize) -> Vec<f32> {
        let areas = if m == self.points.len() { &self.areas } else { &self.coarse_areas };
        areas.iter().zip(&self.core).take(m).map(|(&a, &core)| if core { a } else { a * LIMB_WEIGHT }).collect()
    }
}

/// The orientation found for one shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oriented {
    /// Rotation from the shape's own axes into the model frame's (before centring and scale).
    pub rotation: Mat3,
    /// Score of the kept rotation ([`Scores::total`]: lower is better, model-frame lengths).
    pub score: f32,
    /// The best score among hypotheses more than [`DISTINCT_DEG`] away from the kept rotation
    /// (`f32::INFINITY` when there are none): how clear the choice was.
    pub runner_up: f32,
    /// Hypotheses scored (refinements included).
    pub hypotheses: usize,
}

impl Oriented {
    /// The identity choice (no search): `rotation` as given, no scores.
    pub fn fixed(rotation: Mat3) -> Oriented {
        Oriented { rotation, score: f32::NAN, runner_up: f32::NAN, hypotheses: 0 }
    }

    /// `runner_up / score`: about 1 when another orientation fitted as well (doubtful), larger
    /// the clearer the choice; NaN without a search.
    pub fn margin(&self) -> f32 {
        self.runner_up / self.score
    }

    /// The turn about the model's up axis (degrees, −180…180) that the rotation applies to the
    /// shape's facing direction, read as if the shape's up were already `y`.
    pub fn yaw_deg(&self, up: Axis) -> f32 {
        let r = mul(&self.rotation, &transpose(&up_rotation(up)));
        r[0][2].atan2(r[0][0]).to_degrees()
    }

    /// The direction, in the shape's own axes, that the rotation takes to the model's up (`y`).
    pub fn up_direction(&self) -> Point {
        self.rotation[1]
    }
}

/// The parts of a hypothesis's score (model-frame lengths, bodies [`MODEL_HEIGHT`] tall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scores {
    /// Chamfer distance of the reference registered onto the shape, to the shape.
    pub reference_on_shape: f32,
    /// Chamfer distance of the shape registered onto the reference, to the reference.
    pub shape_on_reference: f32,
    /// Mean distance of each reference point to where the cycle reference → shape → reference
    /// brings it back.
    pub cycle: f32,
    /// Mean of the largest [`TAIL`] of the distances from the shape's points to the reference
    /// registered onto it: the parts of the shape the reference could not cover.
    pub shape_uncovered: f32,
    /// Mean of the largest [`TAIL`] of the distances from the reference's points to the shape
    /// registered onto it.
    pub reference_uncovered: f32,
}

/// The share of the largest distances [`Scores::shape_uncovered`] averages.
pub const TAIL: f32 = 0.1;

/// Mean of the largest `TAIL` share of the distances from each of `from` to its nearest in `to`.
fn tail(from: &[Point], to: &[Point]) -> f32 {
    let index = PointIndex::new(to);
    let mut d: Vec<f32> = index.nearest_dist_sq(from).into_iter().map(f32::sqrt).collect();
    d.sort_by(|a, b| b.total_cmp(a));
    let k = ((d.len() as f32 * TAIL).ceil() as usize).clamp(1, d.len().max(1));
    d.iter().take(k).sum::<f32>() / k as f32
}

impl Scores {
    /// The score a hypothesis is ranked by: the Chamfer distance of the reference registered
    /// onto the shape, to the shape ([`Scores::reference_on_shape`]), times the
    /// [`UNCOVERED_EXPONENT`] power of the shape's uncovered tail ([`Scores::shape_uncovered`]).
    /// Under a wrong reading the reference's registration lies off the shape where the reading
    /// does not fit; a body read from behind is the exception, reached as closely but with its
    /// toes, heels and face left uncovered, and the tail breaks that near-tie. The tail alone
    /// misreads bodies the reference cannot cover under any reading (limbs posed at random,
    /// lying down), the Chamfer alone the near-ties (docs/method.md, "Orientation").
    pub fn total(&self) -> f32 {
        self.reference_on_shape * self.shape_uncovered.max(f32::MIN_POSITIVE).powf(UNCOVERED_EXPONENT)
    }

    /// How much of either shape the other's registration leaves uncovered: the shape's tail plus
    /// [`REFERENCE_UNCOVERED_WEIGHT`] times the reference's. Above [`UPRIGHT_SCORE`] for every
    /// upright turn, a shape is taken not to stand on the given up axis.
    pub fn uncovered(&self) -> f32 {
        self.shape_uncovered + REFERENCE_UNCOVERED_WEIGHT * self.reference_uncovered
    }
}

/// Exponent of [`Scores::shape_uncovered`] in [`Scores::total`]: small, so the tail only breaks
/// near-ties of the Chamfer distance.
pub const UNCOVERED_EXPONENT: f32 = 0.25;

/// Weight of [`Scores::reference_uncovered`] in [`Scores::uncovered`]: the reference's own pose
/// (arms down) leaves parts of it uncovered by a shape in another pose, so it counts half.
pub const REFERENCE_UNCOVERED_WEIGHT: f32 = 0.5;

/// A farthest-point sample of the shape's inliers, at most [`FINE_POINTS`] points in FPS order
/// (so its first [`COARSE_POINTS`] cover the shape too).
fn sample(points: &[Point]) -> Vec<Point> {
    let inliers = without_far_outliers(points);
    let k = FINE_POINTS.min(inliers.len());
    farthest_point_sampling(&inliers, k, 0).into_iter().map(|i| inliers[i]).collect()
}

/// Which sample a hypothesis is registered with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Level {
    Coarse,
    Fine,
}

/// The minimal rotation taking the unit vector `u` onto `+y`.
fn onto_y(u: &Point) -> Mat3 {
    let y = [0.0, 1.0, 0.0];
    let c = dot(u, &y);
    let axis = [-u[2], 0.0, u[0]]; // u × y
    let s = (axis[0] * axis[0] + axis[2] * axis[2]).sqrt();
    if s < 1e-6 {
        return if c > 0.0 { tm_geom::linalg::identity() } else { tm_geom::linalg::rx(std::f32::consts::PI) };
    }
    tm_geom::linalg::axis_angle(&axis.map(|a| a / s), s.atan2(c))
}

/// Angle between two rotations, degrees.
pub fn rotation_angle_deg(a: &Mat3, b: &Mat3) -> f32 {
    let m = mul(a, &transpose(b));
    ((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The principal axes of the points (rows, unit).
fn principal_axes(points: &[Point]) -> Mat3 {
    let n = points.len().max(1) as f32;
    let c = points.iter().fold([0f32; 3], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]);
    let mut cov = [[0f32; 3]; 3];
    for p in points {
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for r in 0..3 {
            for k in 0..3 {
                cov[r][k] += d[r] * d[k] / n;
            }
        }
    }
    tm_geom::linalg::symmetric_eigen(&cov).1
}

/// With [`Orientation::Facing`], a shape lower along the up axis than this fraction of its
/// longest principal extent is taken to be possibly lying down: turns about its longest
/// principal axis, either way up, are tried too.
pub const LYING_RATIO: f32 = 0.6;
/// With [`Orientation::Facing`], when no upright hypothesis scores below this (coarse
/// [`Scores::uncovered`]; bodies that stand on the given up axis score 0.10–0.25), the shape is taken
/// not to stand on it (lying on a side with a limb raised, on a bed scanned from above) and
/// every principal axis is tried as up, as [`Orientation::Any`] does.
pub const UPRIGHT_SCORE: f32 = 0.3;

/// The hypotheses of `orientation` for a shape (`sample` in its own axes).
pub fn hypotheses(orientation: Orientation, up: Axis, sample: &[Point]) -> Vec<Mat3> {
    let step = std::f32::consts::TAU / FACING_HYPOTHESES as f32;
    let turns = move |base: Mat3| (0..FACING_HYPOTHESES).map(move |k| mul(&ry(k as f32 * step), &base));
    let axes = principal_axes(sample);
    let both_ways = |a: &Point| [*a, a.map(|c| -c)];
    match orientation {
        Orientation::AsGiven => vec![up_rotation(up)],
        Orientation::Facing => {
            let mut out: Vec<Mat3> = turns(up_rotation(up)).collect();
            let longest = axes[2];
            let up_dir = up_rotation(up)[1];
            if tm_geom::frame::extent_along(sample, &up_dir) < LYING_RATIO * tm_geom::frame::extent_along(sample, &longest) {
                out.extend(both_ways(&longest).iter().flat_map(|u| turns(onto_y(u))));
            }
            out
        }
        Orientation::Any => axes.iter().flat_map(both_ways).flat_map(|u| turns(onto_y(&u))).collect(),
    }
}

/// What the search needs of the network.
pub(crate) struct Searcher<'a> {
    pub model: &'a TransMatch,
    pub device: &'a Device,
    pub surface_attention: bool,
    pub reference: &'a Reference,
    /// The reference's latents, `[1, n_latents, d]`.
    pub reference_latents: Tensor<3>,
}

/// One hypothesis evaluated: its scores and the reference registered onto the shape (in the
/// hypothesis's model frame), for the refinement.
struct Evaluated {
    scores: Scores,
    reference_on_shape: Vec<Point>,
}

impl Searcher<'_> {
    fn log_areas(&self, areas: &[&[f32]]) -> Option<Tensor<2>> {
        self.surface_attention.then(|| batch_log_areas(areas, self.device))
    }

    /// Scores `rotations` of `sample` (each with its own height scale and centre), batched.
    fn evaluate(&self, sample: &[Point], rotations: &[Mat3], level: Level) -> Result<Vec<Evaluated>, GeomError> {
        let mut out = Vec::with_capacity(rotations.len());
        let (sample, ref_points, ref_areas) = match level {
            Level::Coarse => {
                let m = COARSE_POINTS.min(self.reference.points.len());
                (&sample[..COARSE_POINTS.min(sample.len())], &self.reference.points[..m], self.reference.coarse_areas.as_slice())
            }
            Level::Fine => (sample, self.reference.points.as_slice(), self.reference.areas.as_slice()),
        };
        let l = self.model.n_latents();
        for chunk in rotations.chunks(BATCH) {
            let shapes: Vec<(Vec<Point>, Vec<f32>)> = chunk
                .iter()
                .map(|r| {
                    let (frame, _) = Frame::fit_rotated(sample, *r, 'y', ScaleMode::Height(MODEL_HEIGHT))?;
                    let pts = frame.to_model(sample);
                    let areas = estimate_areas(&pts, AREA_RADIUS);
                    Ok((pts, areas))
                })
                .collect::<Result<_, GeomError>>()?;
            let k = shapes.len();
            let clouds: Vec<&[Point]> = shapes.iter().map(|s| s.0.as_slice()).collect();
            let areas: Vec<&[f32]> = shapes.iter().map(|s| s.1.as_slice()).collect();
            let latents = self.model.encode(batch_to_tensor(&clouds, self.device), self.log_areas(&areas));
            let refs: Vec<&[Point]> = vec![ref_points; k];
            let ref_area_rows: Vec<&[f32]> = vec![ref_areas; k];
            let ref_on_shape = self.model.decode(batch_to_tensor(&refs, self.device), self.log_areas(&ref_area_rows), latents);
            let d = self.reference_latents.dims()[2];
            let ref_latents = self.reference_latents.clone().expand([k, l, d]);
            let shape_on_ref = self.model.decode(batch_to_tensor(&clouds, self.device), self.log_areas(&areas), ref_latents);
            for (b, (pts, _)) in shapes.into_iter().enumerate() {
                let t_on_s = tensor_to_points(ref_on_shape.clone(), b);
                let s_on_t = tensor_to_points(shape_on_ref.clone(), b);
                let scores = score(ref_points, &pts, &t_on_s, &s_on_t);
                out.push(Evaluated { scores, reference_on_shape: t_on_s });
            }
        }
        Ok(out)
    }

    /// The orientation of a shape (its points in its own axes).
    ///
    /// # Errors
    /// A shape that cannot be normalised under a hypothesis (flat, degenerate).
    pub fn search(&self, points: &[Point], up: Axis, orientation: Orientation) -> Result<Oriented, GeomError> {
        let sample = sample(points);
        let mut rotations = hypotheses(orientation, up, &sample);
        let mut evaluated = self.evaluate(&sample, &rotations, Level::Coarse)?;
        let best_coarse = evaluated.iter().map(|e| e.scores.uncovered()).fold(f32::INFINITY, f32::min);
        if orientation == Orientation::Facing && !(best_coarse < UPRIGHT_SCORE) {
            // Standing on the given up axis explains the shape badly: try every principal axis.
            let more: Vec<Mat3> = hypotheses(Orientation::Any, up, &sample)
                .into_iter()
                .filter(|r| rotations.iter().all(|q| rotation_angle_deg(r, q) > 1.0))
                .collect();
            evaluated.extend(self.evaluate(&sample, &more, Level::Coarse)?);
            rotations.extend(more);
        }
        let mut scored = rotations.len();
        // Hypotheses best first, each more than DISTINCT_DEG from those before it.
        let mut order: Vec<usize> = (0..rotations.len()).collect();
        order.sort_by(|&a, &b| evaluated[a].scores.total().total_cmp(&evaluated[b].scores.total()));
        let mut distinct: Vec<usize> = Vec::new();
        for &i in &order {
            if distinct.iter().all(|&j| rotation_angle_deg(&rotations[i], &rotations[j]) > DISTINCT_DEG) {
                distinct.push(i);
            }
        }
        let total = |e: &Evaluated| e.scores.total();
        let margin_of = |best: f32, second: Option<f32>| second.map_or(f32::INFINITY, |s| s / best);
        let (mut kept, mut kept_score, mut runner_up) =
            (distinct[0], total(&evaluated[distinct[0]]), distinct.get(1).map_or(f32::INFINITY, |&j| total(&evaluated[j])));
        if margin_of(kept_score, distinct.get(1).map(|&j| total(&evaluated[j]))) < DOUBT_MARGIN && sample.len() > COARSE_POINTS {
            // A close call: the best distinct hypotheses again, with four times the points.
            let calls: Vec<usize> = distinct.iter().copied().take(CLOSE_CALLS).collect();
            let fine = self.evaluate(&sample, &calls.iter().map(|&i| rotations[i]).collect::<Vec<_>>(), Level::Fine)?;
            scored += calls.len();
            let mut ranked: Vec<(usize, f32)> = calls.iter().zip(&fine).map(|(&i, e)| (i, total(e))).collect();
            ranked.sort_by(|a, b| a.1.total_cmp(&b.1));
            (kept, kept_score, runner_up) = (ranked[0].0, ranked[0].1, ranked.get(1).map_or(f32::INFINITY, |r| r.1));
        }
        let (mut rotation, mut last) = (rotations[kept], evaluated.into_iter().nth(kept).expect("kept is in range"));
        // Refined about the given up axis only where the kept hypothesis stands on it.
        let upright = dot(&rotation[1], &up_rotation(up)[1]) > 0.99;
        let freedom = if orientation == Orientation::Facing && upright { RotationFreedom::AboutY } else { RotationFreedom::Any };
        if orientation != Orientation::AsGiven {
            for _ in 0..REFINE_ROUNDS {
                // The rotation taking the reference's registration (on the shape) onto the
                // reference turns the shape towards the reference's facing. The score is flat
                // within the network's trained range, so the turn is taken on its own evidence.
                // The core's fit decides the turn (and, with the up axis free, the tilt).
                let m = last.reference_on_shape.len();
                let weights = self.reference.fit_weights(m);
                let turn = robust_rotation(&last.reference_on_shape, &self.reference.points[..m], Some(&weights), freedom, ROBUST_ROUNDS);
                let candidate = mul(&turn, &rotation);
                let angle = rotation_angle_deg(&candidate, &rotation);
                if !(1.0..=MAX_REFINE_DEG).contains(&angle) {
                    break;
                }
                last = self.evaluate(&sample, &[candidate], Level::Coarse)?.pop().expect("one hypothesis");
                scored += 1;
                rotation = candidate;
            }
        }
        Ok(Oriented { rotation, score: kept_score, runner_up, hypotheses: scored })
    }

    /// Every hypothesis of `orientation` with its scores at [`COARSE_POINTS`] and at
    /// [`FINE_POINTS`], in [`hypotheses`] order (no refinement).
    ///
    /// # Errors
    /// As [`Searcher::search`].
    pub fn score_all(&self, points: &[Point], up: Axis, orientation: Orientation) -> Result<Vec<(Mat3, Scores, Scores)>, GeomError> {
        let sample = sample(points);
        let rotations = hypotheses(orientation, up, &sample);
        let coarse = self.evaluate(&sample, &rotations, Level::Coarse)?;
        let fine = self.evaluate(&sample, &rotations, Level::Fine)?;
        Ok(rotations.into_iter().zip(coarse.into_iter().zip(fine)).map(|(r, (c, f))| (r, c.scores, f.scores)).collect())
    }
}

/// The scores of one hypothesis: `reference` `[m]` and `shape` `[n]` in the hypothesis's model
/// frame, `reference_on_shape` `[m]` (near `shape`), `shape_on_reference` `[n]` (near `reference`).
pub fn score(reference: &[Point], shape: &[Point], reference_on_shape: &[Point], shape_on_reference: &[Point]) -> Scores {
    let in_shape = PointIndex::new(shape);
    let back: f32 = reference_on_shape
        .iter()
        .zip(reference)
        .map(|(p, t)| {
            let j = in_shape.nearest(p).0;
            tm_geom::mesh::dist_sq(&shape_on_reference[j], t).sqrt()
        })
        .sum::<f32>()
        / reference.len().max(1) as f32;
    Scores {
        reference_on_shape: chamfer_distance(reference_on_shape, shape),
        shape_on_reference: chamfer_distance(shape_on_reference, reference),
        cycle: back,
        shape_uncovered: tail(shape, reference_on_shape),
        reference_uncovered: tail(reference, shape_on_reference),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tm_geom::rigid::apply;

    #[test]
    fn onto_y_takes_any_direction_to_up() {
        let dirs: [Point; 6] =
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8], [0.48, 0.6, -0.64], [-0.3, -0.9, 0.3162]];
        for u in dirs {
            let n = dot(&u, &u).sqrt();
            let u = u.map(|c| c / n);
            let r = onto_y(&u);
            let v = apply(&r, &u);
            assert!((v[1] - 1.0).abs() < 1e-5 && v[0].abs() < 1e-5 && v[2].abs() < 1e-5, "{u:?} → {v:?}");
            assert!((rotation_angle_deg(&r, &r) - 0.0).abs() < 0.1);
        }
    }

    #[test]
    fn hypotheses_cover_every_facing_and_every_principal_up() {
        // A box longer along z than along x and y: "lying" along z under the y-up reading.
        let shape: Vec<Point> = tm_geom::fixtures::sphere(400, 2).into_iter().map(|p| [p[0] * 0.3, p[1] * 0.4, p[2] * 1.7]).collect();
        let facing = hypotheses(Orientation::Facing, Axis::Y, &shape);
        // Eight turns about y, and eight about each way of the long axis (the shape may lie).
        assert_eq!(facing.len(), 3 * FACING_HYPOTHESES);
        let upright: Vec<&Mat3> = facing.iter().filter(|r| (r[1][1] - 1.0).abs() < 1e-5).collect();
        assert_eq!(upright.len(), FACING_HYPOTHESES);
        for (i, a) in upright.iter().enumerate() {
            for b in &upright[i + 1..] {
                assert!(rotation_angle_deg(a, b) > 44.0);
            }
        }
        let standing: Vec<Point> = shape.iter().map(|p| [p[0], p[2], p[1]]).collect();
        assert_eq!(hypotheses(Orientation::Facing, Axis::Y, &standing).len(), FACING_HYPOTHESES);
        let any = hypotheses(Orientation::Any, Axis::Y, &shape);
        assert_eq!(any.len(), 6 * FACING_HYPOTHESES);
        // Some hypothesis puts the long axis (z) up, either way.
        assert!(any.iter().any(|r| r[1][2].abs() > 0.999));
        assert_eq!(hypotheses(Orientation::AsGiven, Axis::Z, &shape), vec![up_rotation(Axis::Z)]);
    }

    #[test]
    fn a_reference_core_follows_its_sample_and_weights_the_fit() {
        // An elongated cloud standing along y; its upper half is the core.
        let points: Vec<Point> = tm_geom::fixtures::sphere(2000, 3).into_iter().map(|p| [p[0] * 0.4, p[1] * 1.6, p[2] * 0.3]).collect();
        let core: Vec<bool> = points.iter().map(|p| p[1] > 0.0).collect();
        let r = Reference::with_core(&points, Axis::Y, Some(&core)).unwrap();
        assert_eq!(r.core.len(), r.points.len());
        // The frame keeps y up, so the sample's upper half is the core.
        let centre_y = r.points.iter().map(|p| p[1]).sum::<f32>() / r.points.len() as f32;
        let agree = r.points.iter().zip(&r.core).filter(|(p, &c)| (p[1] > centre_y) == c).count();
        assert!(agree as f32 > 0.95 * r.points.len() as f32, "{agree} of {} flags follow their points", r.points.len());
        assert!(r.core.iter().any(|&c| c) && r.core.iter().any(|&c| !c));
        // The fit weights the rest down, on the whole sample and on the coarse one.
        let m = r.points.len();
        for (weights, areas) in [(r.fit_weights(m), &r.areas), (r.fit_weights(COARSE_POINTS), &r.coarse_areas)] {
            assert_eq!(weights.len(), areas.len());
            for ((w, a), c) in weights.iter().zip(areas).zip(&r.core) {
                assert_eq!(*w, if *c { *a } else { a * LIMB_WEIGHT });
            }
        }
        // Without a core every point counts alike; a core of another length is refused.
        let plain = Reference::new(&points, Axis::Y).unwrap();
        assert_eq!(plain.fit_weights(m), plain.areas);
        let err = Reference::with_core(&points, Axis::Y, Some(&core[1..])).unwrap_err();
        assert!(err.to_string().contains("1999 core flags"), "{err}");
    }

    #[test]
    fn uncovered_tails_are_the_largest_distances() {
        let to: Vec<Point> = (0..10).map(|i| [i as f32, 0.0, 0.0]).collect();
        let mut from = to.clone();
        from[3] = [3.0, 2.0, 0.0];
        // The largest tenth of ten distances is the one point two away.
        assert!((tail(&from, &to) - 2.0).abs() < 1e-6);
        assert_eq!(tail(&to, &to), 0.0);
    }
}
