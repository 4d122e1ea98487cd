//! Latent refinement (docs/method.md, "Refinement"): optimise `LS_T`, network frozen, to minimise
//! `Chamfer(D(X_S, LS_T), X_T)` with Adam, decoding a random source subset each step.
use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use tm_geom::spatial::PointIndex;
use tm_geom::Point;
use tm_model::bridge::points_to_tensor;
use tm_model::TransMatch;

/// docs/method.md: refinement learning rate.
pub const REFINE_LR: f64 = 5e-3;
/// docs/method.md: refinement steps.
pub const REFINE_STEPS: usize = 100;
/// docs/method.md: source points decoded per refinement step.
pub const REFINE_SUBSET: usize = 1000;

/// Settings of [`refine_latents`]; defaults are docs/method.md's.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineOptions {
    /// Adam steps (100).
    pub steps: usize,
    /// Learning rate (5e-3).
    pub lr: f64,
    /// Source points decoded per step (1000); all of them when the source is smaller.
    pub subset: usize,
    /// Adam β₁, β₂ (0.9, 0.999).
    pub betas: (f32, f32),
    /// Adam ε (1e-8, PyTorch's default, as the authors' refinement uses).
    pub eps: f32,
    /// Seed of the subset draws.
    pub seed: u64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions { steps: REFINE_STEPS, lr: REFINE_LR, subset: REFINE_SUBSET, betas: (0.9, 0.999), eps: 1e-8, seed: 0 }
    }
}

/// The refined latents and the loss before each step.
#[derive(Debug, Clone)]
pub struct RefineOutcome {
    /// `[1, n_latents, d_model]`, on the caller's (non-autodiff) device.
    pub latents: Tensor<3>,
    /// Chamfer loss before each step.
    pub losses: Vec<f32>,
}

#[derive(Module, Debug)]
struct Latents {
    value: Param<Tensor<3>>,
}

/// Refines `latents` `[1, n_latents, d]` so that decoding `source` lands on `target`.
///
/// `source_areas` are the source's area weights (restricted to each step's subset); `None`
/// uses plain attention. `progress(step, loss)` is called after every step.
pub fn refine_latents(
    model: &TransMatch,
    source: &[Point],
    source_areas: Option<&[f32]>,
    target: &[Point],
    latents: Tensor<3>,
    options: &RefineOptions,
    progress: &mut dyn FnMut(usize, f32),
) -> RefineOutcome {
    let plain_device = latents.device();
    let device = plain_device.clone().autodiff();
    let frozen = model.clone().to_device(&device).no_grad();
    let target_t = points_to_tensor(target, &device);
    let target_index = PointIndex::new(target);
    let mut params = Latents { value: Param::from_tensor(Tensor::from_data(latents.into_data(), &device).require_grad()) };
    let mut optim = AdamConfig::new().with_beta_1(options.betas.0).with_beta_2(options.betas.1).with_epsilon(options.eps).init();
    let mut rng = rand::rngs::StdRng::seed_from_u64(options.seed);
    let mut losses = Vec::with_capacity(options.steps);
    for step in 0..options.steps {
        let subset: Vec<usize> = if source.len() <= options.subset {
            (0..source.len()).collect()
        } else {
            tm_geom::sampling::random_subset(source.len(), options.subset, &mut rng)
        };
        let points: Vec<Point> = subset.iter().map(|&i| source[i]).collect();
        let log_areas = source_areas.map(|a| {
            let sub: Vec<f32> = subset.iter().map(|&i| a[i]).collect();
            tm_model::bridge::log_areas_to_tensor(&sub, &device)
        });
        let decoded = frozen.decode(points_to_tensor(&points, &device), log_areas, params.value.val());
        let loss = crate::loss::chamfer_loss(decoded, &target_t, target, &target_index);
        let value = loss.clone().into_scalar::<f32>();
        losses.push(value);
        let grads = GradientsParams::from_grads(loss.backward(), &params);
        params = optim.step(options.lr, params, grads);
        progress(step, value);
    }
    let latents = Tensor::from_data(params.value.val().into_data(), &plain_device);
    RefineOutcome { latents, losses }
}
