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

impl Frame {
    /// The frame of one shape: centred at its area-weighted mean, scaled per `mode`.
    ///
    /// Areas are estimated at a radius of [`AREA_RADIUS`] measured *after* scaling, so the
    /// centre is the one the network would compute in its own frame.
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
        if points.is_empty() {
            return Err(GeomError::TooFewPoints { needed: 1, got: 0 });
        }
        check_finite(points)?;
        let rotation = up_rotation(up);
        let scale = match mode {
            ScaleMode::Fixed(s) => s,
            ScaleMode::Height(h) => {
                let e = extent(points, up.index());
                if !(e > 0.0) {
                    return Err(GeomError::Degenerate);
                }
                h / e
            }
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(GeomError::InvalidArgument(format!("scale {scale} is not a positive number")));
        }
        let scaled: Vec<Point> = points.iter().map(|p| p.map(|c| c * scale)).collect();
        let areas = estimate_areas(&scaled, AREA_RADIUS);
        let center = weighted_centroid(points, &areas);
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
        assert_eq!(Frame::fit(&[[f32::NAN, 0.0, 0.0]], Axis::Y, ScaleMode::Fixed(1.0)), Err(GeomError::NonFinite { index: 0 }));
    }

    #[test]
    fn z_up_maps_to_y_up() {
        let cloud = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.1, 0.0, 1.0]];
        let frame = Frame::fit(&cloud, Axis::Z, ScaleMode::Fixed(1.0)).unwrap();
        let m = frame.to_model(&cloud);
        assert!((extent(&m, 1) - 2.0).abs() < 1e-6 && extent(&m, 2).abs() < 1e-6);
    }
}
