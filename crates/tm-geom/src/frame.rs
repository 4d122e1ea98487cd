//! Normalisation into the model's frame and back (docs/cli.md, docs/method.md "Normalisation of inputs").
//!
//! The network was trained on bodies about [`MODEL_HEIGHT`] units tall, up along `y`, centred at
//! their area-weighted mean. A [`Frame`] maps user coordinates into that frame:
//! `p_model = s · R (p − c)`, where `R` turns the user's up axis onto `y`, and back:
//! `p = Rᵀ p_model / s + c` (exact inverse up to float rounding).
use crate::area::{estimate_areas, weighted_centroid, AREA_RADIUS};
use crate::error::GeomError;
use crate::mesh::{check_finite, Point};
use crate::rigid::{apply, rotation, transpose, Axis, Mat3};

/// docs/method.md: bodies in the training data are about this tall along the up axis, in model units.
pub const MODEL_HEIGHT: f32 = 1.7;

/// How to choose the scale factor `s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScaleMode {
    /// Scale so the extent along the up axis becomes this height.
    Height(f32),
    /// Use this factor as is.
    Fixed(f32),
}

/// A similarity transform into the model frame: centre, scale, up-axis rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Centre `c`, in user coordinates.
    pub center: Point,
    /// Scale `s` (model units per user unit).
    pub scale: f32,
    /// Rotation `R` taking the user's up axis to `y`.
    pub rotation: Mat3,
}

/// The rotation taking `up` onto `+y` (identity for `y`).
pub fn up_rotation(up: Axis) -> Mat3 {
    match up {
        Axis::Y => rotation(Axis::Y, 0.0),
        // z up → y up: rotate −90° about x (z goes to y).
        Axis::Z => rotation(Axis::X, -std::f32::consts::FRAC_PI_2),
        // x up → y up: rotate +90° about z (x goes to y).
        Axis::X => rotation(Axis::Z, std::f32::consts::FRAC_PI_2),
    }
}

/// Extent of the points along an axis (`max − min`).
pub fn extent(points: &[Point], axis: usize) -> f32 {
    let (lo, hi) = points.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p[axis]), hi.max(p[axis])));
    hi - lo
}

/// Extent of the points along a unit direction (`max − min` of `p · d`).
pub fn extent_along(points: &[Point], direction: &Point) -> f32 {
    let (lo, hi) = points
        .iter()
        .map(|p| crate::linalg::dot(p, direction))
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    hi - lo
}

/// How far outside the bulk of a shape a point must lie to be a far outlier, in shape sizes
/// (see [`far_outliers`]).
pub const OUTLIER_FENCE: f32 = 1.0;

/// Far outliers of a shape, `[n]` (`None` when there are none): points outside the box that
/// spans, on each axis, the 1st to 99th percentile widened by [`OUTLIER_FENCE`] times the shape's
/// size `S` (its largest 1–99 % spread). Stray scan points a body-length away are caught; any
/// point within one body size of the bulk (a raised hand, a long stick) is kept. At most a few
/// per cent of the points can be flagged, whatever the input.
pub fn far_outliers(points: &[Point]) -> Option<Vec<bool>> {
    let n = points.len();
    if n < 16 {
        return None;
    }
    let (lo_rank, hi_rank) = ((n - 1) / 100, n - 1 - (n - 1) / 100);
    let mut column = vec![0f32; n];
    let mut bounds = [(0f32, 0f32); 3];
    for (k, b) in bounds.iter_mut().enumerate() {
        column.iter_mut().zip(points).for_each(|(c, p)| *c = p[k]);
        let lo = *column.select_nth_unstable_by(lo_rank, f32::total_cmp).1;
        let hi = *column.select_nth_unstable_by(hi_rank, f32::total_cmp).1;
        *b = (lo, hi);
    }
    let size = bounds.iter().map(|(lo, hi)| hi - lo).fold(0f32, f32::max);
    if !(size > 0.0 && size.is_finite()) {
        return None;
    }
    let fence = OUTLIER_FENCE * size;
    let far: Vec<bool> = points.iter().map(|p| (0..3).any(|k| p[k] < bounds[k].0 - fence || p[k] > bounds[k].1 + fence)).collect();
    far.contains(&true).then_some(far)
}

/// Smallest share of the largest principal spread that a second (third) one must have for a
/// shape to count as more than a line (plane).
pub const MIN_SPREAD_RATIO: f64 = 1e-3;

/// Why `points` (far outliers set aside) are no surface, if they are not: fewer than `min_distinct`
/// distinct positions, all on a line, or all in a plane (principal spreads below
/// [`MIN_SPREAD_RATIO`] of the largest).
pub fn not_a_surface(points: &[Point], min_distinct: usize) -> Option<GeomError> {
    let pts = without_far_outliers(points);
    let mut distinct = std::collections::HashSet::new();
    for p in pts.iter() {
        distinct.insert(p.map(|c| (c + 0.0).to_bits()));
        if distinct.len() >= min_distinct {
            break;
        }
    }
    if distinct.len() < min_distinct {
        return Some(GeomError::NotASurface { what: format!("take only {} distinct positions", distinct.len()) });
    }
    let n = pts.len() as f64;
    let mean = (0..3).map(|k| pts.iter().map(|p| p[k] as f64).sum::<f64>() / n).collect::<Vec<_>>();
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for p in pts.iter() {
        let d = nalgebra::Vector3::new(p[0] as f64 - mean[0], p[1] as f64 - mean[1], p[2] as f64 - mean[2]);
        cov += d * d.transpose();
    }
    let mut spreads: Vec<f64> = cov.symmetric_eigenvalues().iter().map(|v| v.max(0.0).sqrt()).collect();
    spreads.sort_by(|a, b| b.total_cmp(a));
    if spreads[1] <= MIN_SPREAD_RATIO * spreads[0] {
        return Some(GeomError::NotASurface { what: "lie on a line".into() });
    }
    if spreads[2] <= MIN_SPREAD_RATIO * spreads[0] {
        return Some(GeomError::NotASurface { what: "lie in a plane".into() });
    }
    None
}

/// The points that are not far outliers (all of them when there are none).
pub fn without_far_outliers(points: &[Point]) -> std::borrow::Cow<'_, [Point]> {
    match far_outliers(points) {
        None => std::borrow::Cow::Borrowed(points),
        Some(far) => std::borrow::Cow::Owned(points.iter().zip(&far).filter(|(_, &f)| !f).map(|(p, _)| *p).collect()),
    }
}

impl Frame {
    /// The frame of one shape: centred at its area-weighted mean, scaled per `mode`.
    ///
    /// Areas are estimated at a radius of [`AREA_RADIUS`] measured *after* scaling, so the
    /// centre is the one the network would compute in its own frame. [`far_outliers`] take no
    /// part in the extent or the centre, so a few stray points do not move or shrink the frame.
    ///
    /// # Errors
    /// Empty or non-finite input, or zero extent along the up axis with `ScaleMode::Height`.
    pub fn fit(points: &[Point], up: Axis, mode: ScaleMode) -> Result<Frame, GeomError> {
        Frame::fit_with_areas(points, up, mode).map(|(frame, _)| frame)
    }

    /// [`Frame::fit`], also returning the area estimate it used, `[n_points]`: the areas of the
    /// points in the model frame (a rigid motion does not change them), so callers need not
    /// estimate them again.
    ///
    /// # Errors
    /// As [`Frame::fit`].
    pub fn fit_with_areas(points: &[Point], up: Axis, mode: ScaleMode) -> Result<(Frame, Vec<f32>), GeomError> {
        Frame::fit_inner(points, up_rotation(up), ['x', 'y', 'z'][up.index()], mode, &|pts| extent(pts, up.index()))
    }

    /// [`Frame::fit_with_areas`] with any rotation `R` into the model frame (an orientation
    /// found for the shape): the height of `ScaleMode::Height` is the extent along the direction
    /// `R` takes to `y` (its second row); `up_name` names that direction in errors.
    ///
    /// # Errors
    /// As [`Frame::fit`].
    pub fn fit_rotated(points: &[Point], rotation: Mat3, up_name: char, mode: ScaleMode) -> Result<(Frame, Vec<f32>), GeomError> {
        let up_dir = rotation[1];
        Frame::fit_inner(points, rotation, up_name, mode, &|pts| extent_along(pts, &up_dir))
    }

    fn fit_inner(
        points: &[Point],
        rotation: Mat3,
        up_name: char,
        mode: ScaleMode,
        height: &dyn Fn(&[Point]) -> f32,
    ) -> Result<(Frame, Vec<f32>), GeomError> {
        if points.is_empty() {
            return Err(GeomError::TooFewPoints { needed: 1, got: 0 });
        }
        check_finite(points)?;
        let far = far_outliers(points);
        let inliers: std::borrow::Cow<[Point]> = match &far {
            None => std::borrow::Cow::Borrowed(points),
            Some(f) => std::borrow::Cow::Owned(points.iter().zip(f).filter(|(_, &o)| !o).map(|(p, _)| *p).collect()),
        };
        let scale = match mode {
            ScaleMode::Fixed(s) => s,
            ScaleMode::Height(h) => {
                let e = height(&inliers);
                if !(e > 0.0) {
                    let spread = (0..3).map(|k| extent(&inliers, k)).fold(0f32, f32::max);
                    return Err(if spread > 0.0 { GeomError::Flat { axis: up_name } } else { GeomError::Degenerate });
                }
                h / e
            }
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(GeomError::InvalidArgument(format!("scale {scale} is not a positive number")));
        }
        let scaled: Vec<Point> = points.iter().map(|p| p.map(|c| c * scale)).collect();
        let areas = estimate_areas(&scaled, AREA_RADIUS);
        let center = match &far {
            None => weighted_centroid(points, &areas),
            Some(f) => {
                let kept: Vec<f32> = areas.iter().zip(f).filter(|(_, &o)| !o).map(|(a, _)| *a).collect();
                weighted_centroid(&inliers, &kept)
            }
        };
        Ok((Frame { center, scale, rotation }, areas))
    }

    /// `s · R (p − c)` for every point.
    pub fn to_model(&self, points: &[Point]) -> Vec<Point> {
        points
            .iter()
            .map(|p| apply(&self.rotation, &[p[0] - self.center[0], p[1] - self.center[1], p[2] - self.center[2]]).map(|c| c * self.scale))
            .collect()
    }

    /// `Rᵀ p / s + c` for every point: the inverse of [`Frame::to_model`].
    pub fn from_model(&self, points: &[Point]) -> Vec<Point> {
        let inv = transpose(&self.rotation);
        points
            .iter()
            .map(|p| {
                let q = apply(&inv, &p.map(|c| c / self.scale));
                [q[0] + self.center[0], q[1] + self.center[1], q[2] + self.center[2]]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn to_model_then_back_is_identity(seed in 0u64..1000, scale_exp in -3i32..3, up in 0usize..3) {
            let scale = 10f32.powi(scale_exp);
            let cloud: Vec<Point> = crate::fixtures::random_cube(200, seed).iter().map(|p| p.map(|c| (c - 0.3) * scale)).collect();
            let up = [Axis::X, Axis::Y, Axis::Z][up];
            let frame = Frame::fit(&cloud, up, ScaleMode::Height(MODEL_HEIGHT)).unwrap();
            let model = frame.to_model(&cloud);
            prop_assert!((extent(&model, 1) - MODEL_HEIGHT).abs() < 1e-4);
            let back = frame.from_model(&model);
            for (a, b) in cloud.iter().zip(&back) {
                for k in 0..3 {
                    prop_assert!((a[k] - b[k]).abs() <= 1e-5 * scale.max(1.0) * 4.0, "{a:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn a_few_far_points_do_not_move_or_shrink_the_frame() {
        // A body-sized stick figure: a trunk and one arm raised well above the head.
        let mut body: Vec<Point> = crate::fixtures::random_cube(2000, 4).iter().map(|p| [p[0] * 0.4, p[1] * 1.7, p[2] * 0.25]).collect();
        body.extend((0..60).map(|i| [0.1, 1.7 + 0.5 * i as f32 / 60.0, 0.0]));
        assert!(far_outliers(&body).is_none(), "a raised arm is part of the body");
        assert!(far_outliers(&crate::fixtures::grid_plane(40, 0.01)).is_none(), "a flat shape has no outliers");
        let clean = Frame::fit(&body, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).unwrap();
        for stray in [[0.0, 1e30, 0.0], [5.0, 0.0, 0.0], [-3.0, -3.0, 9.0]] {
            let mut noisy = body.clone();
            noisy.insert(700, stray);
            noisy.push([stray[0] * 0.9, stray[1] * 0.9, stray[2] * 0.9]);
            let far = far_outliers(&noisy).expect("the stray points are far");
            assert_eq!(far.iter().filter(|&&f| f).count(), 2, "{stray:?}");
            assert!(far[700]);
            let f = Frame::fit(&noisy, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).unwrap();
            assert_eq!(f.scale, clean.scale, "{stray:?}");
            let shift = (0..3).map(|k| (f.center[k] - clean.center[k]).abs()).fold(0f32, f32::max);
            assert!(shift < 1e-4, "{stray:?}: centre moved by {shift}");
            assert_eq!(without_far_outliers(&noisy).len(), body.len());
        }
    }

    proptest! {
        #[test]
        fn far_outliers_are_a_few_per_cent_at_most(seed in 0u64..500, n in 16usize..400) {
            // Heavy-tailed clouds: whatever the input, the fence flags only the tails.
            let cloud: Vec<Point> = crate::fixtures::random_cube(n, seed).iter().map(|p| p.map(|c| (c - 0.5).powi(7) * 1e4)).collect();
            let flagged = far_outliers(&cloud).map_or(0, |f| f.iter().filter(|&&x| x).count());
            prop_assert!(flagged <= 6 * ((n - 1) / 100) + 6, "{flagged} of {n}");
        }
    }

    #[test]
    fn model_frame_is_centred_at_weighted_mean() {
        let cloud = crate::fixtures::random_cube(500, 9);
        let frame = Frame::fit(&cloud, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).unwrap();
        let model = frame.to_model(&cloud);
        let c = weighted_centroid(&model, &estimate_areas(&model, AREA_RADIUS));
        assert!(c.iter().all(|v| v.abs() < 1e-4), "{c:?}");
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        assert_eq!(Frame::fit(&[], Axis::Y, ScaleMode::Height(1.7)), Err(GeomError::TooFewPoints { needed: 1, got: 0 }));
        assert_eq!(Frame::fit(&[[1.0, 2.0, 3.0]; 5], Axis::Y, ScaleMode::Height(1.7)), Err(GeomError::Degenerate));
        // A flat shape lying in the up axis is named as such, not as coinciding points.
        let flat = crate::fixtures::grid_plane(10, 0.1);
        assert_eq!(Frame::fit(&flat, Axis::Y, ScaleMode::Height(1.7)), Err(GeomError::Flat { axis: 'y' }));
        assert!(Frame::fit(&flat, Axis::Z, ScaleMode::Height(1.7)).is_ok());
        assert_eq!(Frame::fit(&[[f32::NAN, 0.0, 0.0]], Axis::Y, ScaleMode::Fixed(1.0)), Err(GeomError::NonFinite { index: 0 }));
    }

    #[test]
    fn lines_planes_and_a_few_positions_are_no_surface() {
        let what = |p: &[Point]| match not_a_surface(p, 16) {
            Some(GeomError::NotASurface { what }) => what,
            other => format!("{other:?}"),
        };
        let line: Vec<Point> = (0..500).map(|i| [i as f32 * 0.003, i as f32 * 0.004, i as f32 * 0.001]).collect();
        assert_eq!(what(&line), "lie on a line");
        let tilted: Vec<Point> = crate::fixtures::random_cube(500, 3).iter().map(|p| [p[0], p[1], 0.2 * p[0] + 0.1 * p[1]]).collect();
        assert_eq!(what(&tilted), "lie in a plane");
        let mut few = vec![[0.1, 0.2, 0.3]; 15];
        few.push([1.0, 2.0, 3.0]);
        assert_eq!(what(&few), "take only 2 distinct positions");
        // A line with one stray point is still a line; a body-like box and a thin slab are not.
        let mut stray = line.clone();
        stray.push([0.0, 5.0, 0.0]);
        assert_eq!(what(&stray), "lie on a line");
        assert!(not_a_surface(&crate::fixtures::random_cube(500, 4), 16).is_none());
        let slab: Vec<Point> = crate::fixtures::random_cube(500, 5).iter().map(|p| [p[0], p[1], 0.01 * p[2]]).collect();
        assert!(not_a_surface(&slab, 16).is_none());
    }

    #[test]
    fn z_up_maps_to_y_up() {
        let cloud = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.1, 0.0, 1.0]];
        let frame = Frame::fit(&cloud, Axis::Z, ScaleMode::Fixed(1.0)).unwrap();
        let m = frame.to_model(&cloud);
        assert!((extent(&m, 1) - 2.0).abs() < 1e-6 && extent(&m, 2).abs() < 1e-6);
    }
}
