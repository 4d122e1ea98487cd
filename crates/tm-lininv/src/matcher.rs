//! Inference: each shape embedded by the basis network (Φ at every point) with its
//! descriptors' coefficients in that basis (`Φ⁺ G`, from a sample of the shape); the map
//! `C = a bᵀ (b bᵀ)⁻¹` between two shapes' bases; each point of A matched to the nearest row of
//! `Φ_B` in the embedding `Φ_A C`.
use burn::prelude::*;
use rand::SeedableRng;
use tm_eval::report::{MethodOutput, PairMatcher};
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::Axis;
use tm_geom::Point;
use tm_model::bridge::points_to_tensor;

use crate::linalg::{coefficients, map_from_descriptors, nearest_rows};
use crate::LinInvModel;

/// How shapes are matched.
#[derive(Debug, Clone)]
pub struct MatchOptions {
    /// Points of a shape the global features and the descriptors' coefficients are computed
    /// from (a seeded random subset of larger shapes, as in training); Φ is evaluated at all.
    pub points: usize,
    /// Seed of the subsets.
    pub seed: u64,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions { points: 1000, seed: 0 }
    }
}

/// A shape in the learned embedding.
#[derive(Debug, Clone)]
pub struct Embedded {
    /// Φ at every point of the shape, `[n, k]`.
    pub basis: Tensor<2>,
    /// The descriptors' coefficients `Φ⁺ G` (over the sample), `[1, k, q]`.
    pub coefficients: Tensor<3>,
}

/// LinInv ready to match pairs.
pub struct LinInvMatcher {
    model: LinInvModel,
    device: Device,
    options: MatchOptions,
}

impl LinInvMatcher {
    /// The model (on `device`, not autodiff) with its options.
    pub fn new(model: LinInvModel, device: Device, options: MatchOptions) -> LinInvMatcher {
        LinInvMatcher { model, device, options }
    }

    /// `shape` (`up`: its vertical axis) in the embedding.
    ///
    /// # Errors
    /// A shape that cannot be normalised (empty, non-finite, zero height), as a sentence.
    pub fn embed(&self, shape: &[Point], up: Axis) -> Result<Embedded, String> {
        let frame = Frame::fit(shape, up, ScaleMode::Height(MODEL_HEIGHT)).map_err(|e| e.to_string())?;
        let points = frame.to_model(shape);
        let net = &self.model.net;
        let k = self.model.config.basis;
        if points.len() <= self.options.points {
            // The whole shape is the sample: one pass of each network.
            let all = points_to_tensor(&points, &self.device);
            let phi = net.basis.forward(all.clone());
            let coefficients = coefficients(phi.clone(), net.descriptors.forward(all));
            return Ok(Embedded { basis: phi.reshape([points.len(), k]), coefficients });
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(self.options.seed);
        let ids = tm_geom::sampling::random_subset(points.len(), self.options.points, &mut rng);
        let sample = points_to_tensor(&ids.into_iter().map(|i| points[i]).collect::<Vec<_>>(), &self.device);
        let (global_basis, global_descriptors) = (net.basis.global(sample.clone()), net.descriptors.global(sample.clone()));
        let phi_sample = net.basis.at(sample.clone(), global_basis.clone());
        let coefficients = coefficients(phi_sample, net.descriptors.at(sample, global_descriptors));
        let basis = net.basis.at(points_to_tensor(&points, &self.device), global_basis).reshape([points.len(), k]);
        Ok(Embedded { basis, coefficients })
    }

    /// For each point of A the index of its match on B.
    ///
    /// # Errors
    /// Shapes that cannot be normalised, or a map that is not finite.
    pub fn map(&self, a: &[Point], b: &[Point], up: Axis) -> Result<Vec<usize>, String> {
        let ea = self.embed(a, up).map_err(|e| format!("A: {e}"))?;
        let eb = self.embed(b, up).map_err(|e| format!("B: {e}"))?;
        let k = self.model.config.basis;
        let c = map_from_descriptors(ea.coefficients, eb.coefficients).reshape([k, k]);
        let values = c.clone().into_data().iter::<f32>().collect::<Vec<_>>();
        if values.iter().any(|v| !v.is_finite()) {
            return Err("the map between the two bases is not finite (degenerate descriptors)".into());
        }
        Ok(nearest_rows(ea.basis.matmul(c), eb.basis))
    }
}

impl PairMatcher for LinInvMatcher {
    /// A's registration onto B is B's matched points (LinInv gives a point map, no deformation).
    fn match_pair(&self, a: &[Point], b: &[Point], up: Axis) -> Result<MethodOutput, String> {
        let a_to_b = self.map(a, b, up)?;
        let registered = a_to_b.iter().map(|&j| b[j]).collect();
        Ok(MethodOutput { a_to_b, registered, disagreement: None, orientation: None })
    }
}
