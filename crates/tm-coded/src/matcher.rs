//! Inference: the template deformed onto a shape (one forward pass, then optionally the
//! authors' refinement: the shape feature optimised so that the deformed template's Chamfer
//! distance to the shape falls), and the map A → template → B by nearest neighbours.
use burn::module::Param;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use tm_eval::report::{MethodOutput, PairMatcher};
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::Axis;
use tm_geom::spatial::PointIndex;
use tm_geom::Point;
use tm_model::bridge::{points_to_tensor, tensor_to_points};

use crate::CodedModel;

/// How shapes are matched.
#[derive(Debug, Clone)]
pub struct MatchOptions {
    /// Points of a shape the encoder reads (a seeded random subset of larger shapes).
    pub points: usize,
    /// Steps of feature refinement by Chamfer (0: the forward pass only).
    pub refine: usize,
    /// Adam learning rate of the refinement.
    pub refine_lr: f64,
    /// Template points (a fresh random subset each step) and shape points the refinement's
    /// Chamfer distance compares.
    pub subset: usize,
    /// Seed of the subsets.
    pub seed: u64,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions { points: 1000, refine: 0, refine_lr: 1e-3, subset: 1000, seed: 0 }
    }
}

/// A shape with the template deformed onto it, both in the shape's model frame.
#[derive(Debug, Clone)]
pub struct Deformed {
    /// The shape's frame (centre, scale, up axis).
    pub frame: Frame,
    /// The shape in its model frame, `[n, 3]`.
    pub points: Vec<Point>,
    /// The deformed template, `[t, 3]`.
    pub template: Vec<Point>,
    /// Chamfer loss before each refinement step.
    pub losses: Vec<f32>,
}

/// 3D-CODED ready to match pairs.
pub struct CodedMatcher {
    model: CodedModel,
    device: Device,
    options: MatchOptions,
}

#[derive(Module, Debug)]
struct Feature {
    value: Param<Tensor<2>>,
}

impl CodedMatcher {
    /// The model (on `device`, not autodiff) with its options.
    pub fn new(model: CodedModel, device: Device, options: MatchOptions) -> CodedMatcher {
        CodedMatcher { model, device, options }
    }

    /// The template deformed onto `shape` (`up`: its vertical axis).
    ///
    /// # Errors
    /// A shape that cannot be normalised (empty, non-finite, zero height), as a sentence.
    pub fn deform(&self, shape: &[Point], up: Axis) -> Result<Deformed, String> {
        let frame = Frame::fit(shape, up, ScaleMode::Height(MODEL_HEIGHT)).map_err(|e| e.to_string())?;
        let points = frame.to_model(shape);
        let input: Vec<Point> = if points.len() > self.options.points {
            let mut rng = rand::rngs::StdRng::seed_from_u64(self.options.seed);
            tm_geom::sampling::random_subset(points.len(), self.options.points, &mut rng).into_iter().map(|i| points[i]).collect()
        } else {
            points.clone()
        };
        let net = &self.model.net;
        let template = points_to_tensor(&self.model.template, &self.device);
        let feature = net.encode(points_to_tensor(&input, &self.device));
        let (feature, losses) = if self.options.refine > 0 { self.refine(feature, &points) } else { (feature, Vec::new()) };
        let template = tensor_to_points(net.decode(template, feature), 0);
        Ok(Deformed { frame, points, template, losses })
    }

    /// Adam on the feature `[1, feature]` against the symmetric Chamfer distance between the
    /// deformed template and `target` (model frame), both subsampled to `subset` points.
    fn refine(&self, feature: Tensor<2>, target: &[Point]) -> (Tensor<2>, Vec<f32>) {
        let ad = self.device.clone().autodiff();
        let frozen = self.model.net.clone().to_device(&ad).no_grad();
        let mut rng = rand::rngs::StdRng::seed_from_u64(self.options.seed ^ 0x3dc0);
        let subset = |n: usize, rng: &mut rand::rngs::StdRng| -> Vec<usize> {
            if n <= self.options.subset {
                (0..n).collect()
            } else {
                tm_geom::sampling::random_subset(n, self.options.subset, rng)
            }
        };
        let target: Vec<Point> = subset(target.len(), &mut rng).into_iter().map(|i| target[i]).collect();
        let target_t = points_to_tensor(&target, &ad);
        let index = PointIndex::new(&target);
        let mut params = Feature { value: Param::from_tensor(Tensor::from_data(feature.into_data(), &ad).require_grad()) };
        let mut optim = AdamConfig::new().init();
        let mut losses = Vec::with_capacity(self.options.refine);
        for _ in 0..self.options.refine {
            let ids = subset(self.model.template.len(), &mut rng);
            let template: Vec<Point> = ids.into_iter().map(|i| self.model.template[i]).collect();
            let decoded = frozen.decode(points_to_tensor(&template, &ad), params.value.val());
            let loss = tm_pipeline::loss::chamfer_loss(decoded, &target_t, &target, &index);
            losses.push(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &params);
            params = optim.step(self.options.refine_lr, params, grads);
        }
        (Tensor::from_data(params.value.val().into_data(), &self.device), losses)
    }
}

impl PairMatcher for CodedMatcher {
    /// Each point of A goes to its nearest point of the template deformed onto A; that template
    /// point, deformed onto B, goes to its nearest point of B. A's registration onto B is the
    /// template deformed onto B at those points.
    fn match_pair(&self, a: &[Point], b: &[Point], up: Axis) -> Result<MethodOutput, String> {
        let da = self.deform(a, up).map_err(|e| format!("A: {e}"))?;
        let db = self.deform(b, up).map_err(|e| format!("B: {e}"))?;
        let a_to_t = PointIndex::new(&da.template).nearest_map(&da.points);
        let t_to_b = PointIndex::new(&db.points).nearest_map(&db.template);
        let a_to_b = a_to_t.iter().map(|&t| t_to_b[t]).collect();
        let on_b: Vec<Point> = a_to_t.iter().map(|&t| db.template[t]).collect();
        Ok(MethodOutput { a_to_b, registered: db.frame.from_model(&on_b), disagreement: None, orientation: None })
    }
}
