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

/// The fast rule's peak learning rate (docs/method.md, "Fewer steps").
pub const FAST_LR: f64 = 0.02;
/// The fast rule's source points per step.
pub const FAST_SUBSET: usize = 500;
/// Steps of the fast rule that reach the paper rule's 100-step error.
pub const FAST_STEPS: usize = 40;

/// Settings of [`refine_latents`]; defaults are docs/method.md's (the paper's rule).
#[derive(Debug, Clone, PartialEq)]
pub struct RefineOptions {
    /// Adam steps (100).
    pub steps: usize,
    /// Learning rate (5e-3), the peak of `schedule`.
    pub lr: f64,
    /// How the learning rate moves over the steps (the paper's: constant).
    pub schedule: RefineSchedule,
    /// Source points decoded per step (1000); all of them when the source is smaller.
    pub subset: usize,
    /// Adam β₁, β₂ (0.9, 0.999).
    pub betas: (f32, f32),
    /// Adam ε (1e-8, PyTorch's default, as the authors' refinement uses).
    pub eps: f32,
    /// Seed of the subset draws.
    pub seed: u64,
    /// The tear guard: every [`GUARD_EVERY`] steps the registration's distortion
    /// ([`distortion`], on a fixed subset of the source) is checked against this multiple of the
    /// unrefined registration's, and refinement returns the latents of the last check that
    /// passed. Chamfer alone cannot tell a better fit from points slid along the target or a
    /// part pulled onto another (arms in contact swapping hands); those stretch the source's
    /// neighbourhoods, a better fit does not. `None`: the paper's plain refinement.
    pub tear_guard: Option<f32>,
}

impl RefineOptions {
    /// The fast rule (docs/method.md, "Fewer steps"): `steps` Adam steps with a cosine decay from
    /// [`FAST_LR`], each decoding [`FAST_SUBSET`] source points; [`FAST_STEPS`] of them reach the
    /// error of the paper's 100 at about a sixth of its time. Tear guard and Adam constants as the
    /// paper rule's.
    pub fn fast(steps: usize) -> RefineOptions {
        RefineOptions { steps, lr: FAST_LR, schedule: RefineSchedule::Cosine, subset: FAST_SUBSET, ..RefineOptions::default() }
    }
}

/// The learning rate over the refinement's steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RefineSchedule {
    /// `lr` at every step (the paper's).
    #[default]
    Constant,
    /// Cosine decay from `lr` at the first step to [`COSINE_FLOOR`] × `lr` at the last: large
    /// early steps, fine late ones, so fewer steps reach the same Chamfer.
    Cosine,
}

/// The last step's share of the peak learning rate under [`RefineSchedule::Cosine`].
pub const COSINE_FLOOR: f64 = 0.05;

impl RefineSchedule {
    /// Learning rate of step `step` (0-based) of `steps`, with peak `lr`.
    pub fn lr_at(self, lr: f64, step: usize, steps: usize) -> f64 {
        match self {
            RefineSchedule::Constant => lr,
            RefineSchedule::Cosine => {
                let t = if steps > 1 { step as f64 / (steps - 1) as f64 } else { 0.0 };
                lr * (COSINE_FLOOR + (1.0 - COSINE_FLOOR) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
            }
        }
    }
}

/// docs/method.md: the tear guard's default bound (distortion may grow by half, no more).
pub const TEAR_GUARD: f32 = 1.5;

/// Steps between two checks of the tear guard (and one after the last step).
pub const GUARD_EVERY: usize = 10;

/// Source neighbours per point in [`distortion`].
pub const DISTORTION_NEIGHBOURS: usize = 6;

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            steps: REFINE_STEPS,
            lr: REFINE_LR,
            schedule: RefineSchedule::Constant,
            subset: REFINE_SUBSET,
            betas: (0.9, 0.999),
            eps: 1e-8,
            seed: 0,
            tear_guard: Some(TEAR_GUARD),
        }
    }
}

/// How much a deformation `source → moved` (same order) stretches or squeezes neighbourhoods:
/// the 95th percentile over the edges from each source point to its
/// [`DISTORTION_NEIGHBOURS`] nearest of `|‖y_i − y_j‖ / ‖x_i − x_j‖ − 1|`. About 0.8–0.9 for the
/// network's registrations of bodies in other poses and builds; a part torn away and pulled
/// elsewhere makes it several times that.
pub fn distortion(source: &[Point], moved: &[Point]) -> f32 {
    let index = PointIndex::new(source);
    let mut ratios = Vec::with_capacity(source.len() * DISTORTION_NEIGHBOURS);
    for (i, p) in source.iter().enumerate() {
        for (j, d2) in index.k_nearest(p, DISTORTION_NEIGHBOURS + 1) {
            if j != i && d2 > 0.0 {
                let moved_len = tm_geom::mesh::dist_sq(&moved[i], &moved[j]).sqrt();
                ratios.push((moved_len / d2.sqrt() - 1.0).abs());
            }
        }
    }
    if ratios.is_empty() {
        return 0.0;
    }
    let k = (ratios.len() * 95 / 100).min(ratios.len() - 1);
    *ratios.select_nth_unstable_by(k, f32::total_cmp).1
}

/// The refined latents and the loss before each step.
#[derive(Debug, Clone)]
pub struct RefineOutcome {
    /// `[1, n_latents, d_model]`, on the caller's (non-autodiff) device.
    pub latents: Tensor<3>,
    /// Chamfer loss before each step taken.
    pub losses: Vec<f32>,
    /// Steps whose result the latents are: all of them, or fewer when the tear guard rejected
    /// the later ones.
    pub kept_steps: usize,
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
    let problem = RefineProblem { source, source_areas, target, latents };
    refine_batch(model, vec![problem], options, progress).pop().expect("one outcome per problem")
}

/// The tear guard's fixed source points of one problem, with their area weights.
type GuardSubset = (Vec<Point>, Option<Vec<f32>>);

/// One refinement problem of [`refine_latents_batch`]: a source (model frame, with its area
/// weights or `None` for plain attention), its target and the target's latents `[1, L, d]`.
#[derive(Clone)]
pub struct RefineProblem<'a> {
    /// Source points `[n, 3]`.
    pub source: &'a [Point],
    /// Source area weights `[n]`.
    pub source_areas: Option<&'a [f32]>,
    /// Target points `[m, 3]`.
    pub target: &'a [Point],
    /// Initial latents `[1, L, d]` (the target's encoding).
    pub latents: Tensor<3>,
}

/// [`refine_latents`] of several problems at once (e.g. the two directions of a pair), with the
/// same subsets, Adam moments and tear guard per problem as separate calls (Adam acts
/// element-wise, so the result is theirs up to float rounding). On the CPU with as many threads
/// as problems or more, the problems run side by side, each on its own share of the threads
/// ([`refine_side_by_side`]); otherwise one batched decoding a step serves them all (problems
/// whose per-step subsets differ in size, or whose attention kinds differ, one after another).
/// `progress(step, loss)` gets the summed loss of each step.
pub fn refine_latents_batch(
    model: &TransMatch,
    problems: Vec<RefineProblem<'_>>,
    options: &RefineOptions,
    progress: &mut dyn FnMut(usize, f32),
) -> Vec<RefineOutcome> {
    let side_by_side = (2..=rayon::current_num_threads()).contains(&problems.len());
    if side_by_side && tm_model::cpu::is_flex(&problems[0].latents.device()) {
        // The problems go to the jobs; kept here in case no pool can be made.
        if let Some(out) = refine_side_by_side(model, problems.clone(), options, progress) {
            return out;
        }
    }
    let take = |p: &RefineProblem<'_>| p.source.len().min(options.subset);
    let uniform = problems.windows(2).all(|w| take(&w[0]) == take(&w[1]) && w[0].source_areas.is_some() == w[1].source_areas.is_some());
    if !uniform {
        return problems.into_iter().flat_map(|p| refine_batch(model, vec![p], options, progress)).collect();
    }
    refine_batch(model, problems, options, progress)
}

/// Each problem on its own share of the threads, all at once ([`tm_model::cpu::side_by_side`]):
/// at the sizes of a refinement step (500 points × 64 channels) two 1-thread refinements side by
/// side take about half the time of one 2-thread batch. `None` when a pool cannot be made (the
/// caller goes batched).
fn refine_side_by_side(
    model: &TransMatch,
    problems: Vec<RefineProblem<'_>>,
    options: &RefineOptions,
    progress: &mut dyn FnMut(usize, f32),
) -> Option<Vec<RefineOutcome>> {
    let count = problems.len();
    let (sender, receiver) = std::sync::mpsc::channel::<(usize, f32)>();
    let jobs: Vec<_> = problems
        .into_iter()
        .map(|problem| {
            let sender = sender.clone();
            move || {
                refine_batch(model, vec![problem], options, &mut |step, loss| {
                    // A closed channel only means the caller stopped listening.
                    let _ = sender.send((step, loss));
                })
                .pop()
                .expect("one outcome per problem")
            }
        })
        .collect();
    drop(sender);
    // Each step's summed loss, once every problem has taken it (each takes its steps in order).
    let report = || {
        let mut sums = vec![(0usize, 0f32); options.steps];
        for (step, loss) in receiver {
            let slot = &mut sums[step];
            (slot.0, slot.1) = (slot.0 + 1, slot.1 + loss);
            if slot.0 == count {
                progress(step, slot.1);
            }
        }
    };
    tm_model::cpu::side_by_side(jobs, report)
}

/// The batched refinement of problems whose per-step subsets have one size and whose attention
/// kind is the same.
fn refine_batch(
    model: &TransMatch,
    problems: Vec<RefineProblem<'_>>,
    options: &RefineOptions,
    progress: &mut dyn FnMut(usize, f32),
) -> Vec<RefineOutcome> {
    let plain_device = problems[0].latents.device();
    let device = plain_device.clone().autodiff();
    let frozen = model.clone().to_device(&device).no_grad();
    let targets: Vec<Tensor<3>> = problems.iter().map(|p| points_to_tensor(p.target, &device)).collect();
    let indices: Vec<PointIndex> = problems.iter().map(|p| PointIndex::new(p.target)).collect();
    let start = Tensor::cat(problems.iter().map(|p| p.latents.clone()).collect(), 0);
    let mut params = Latents { value: Param::from_tensor(Tensor::from_data(start.into_data(), &device).require_grad()) };
    let mut optim = AdamConfig::new().with_beta_1(options.betas.0).with_beta_2(options.betas.1).with_epsilon(options.eps).init();
    // Each problem draws its subsets from its own generator, seeded as a separate call's.
    let mut rngs: Vec<rand::rngs::StdRng> = problems.iter().map(|_| rand::rngs::StdRng::seed_from_u64(options.seed)).collect();
    let subset_of = |n: usize, rng: &mut rand::rngs::StdRng| -> Vec<usize> {
        if n <= options.subset {
            (0..n).collect()
        } else {
            tm_geom::sampling::random_subset(n, options.subset, rng)
        }
    };
    // The guard's fixed subsets and bounds, from the unrefined latents.
    let guards: Option<Vec<GuardSubset>> = options.tear_guard.map(|_| {
        problems
            .iter()
            .map(|p| {
                let mut check_rng = rand::rngs::StdRng::seed_from_u64(options.seed ^ 0x7ea2);
                let ids = subset_of(p.source.len(), &mut check_rng);
                (ids.iter().map(|&i| p.source[i]).collect(), p.source_areas.map(|a| ids.iter().map(|&i| a[i]).collect()))
            })
            .collect()
    });
    let row = |latents: &Tensor<3>, k: usize| latents.clone().slice(k..k + 1);
    let plain_latents = |p: &Latents| Tensor::<3>::from_data(p.value.val().into_data(), &plain_device);
    let distortion_of = |k: usize, latents: Tensor<3>| -> f32 {
        let (points, areas) = &guards.as_ref().expect("only called when guarded")[k];
        let log_areas = areas.as_ref().map(|a| tm_model::bridge::log_areas_to_tensor(a, &plain_device));
        let moved = model.decode(points_to_tensor(points, &plain_device), log_areas, latents);
        distortion(points, &tm_model::bridge::tensor_to_points(moved, 0))
    };
    let initial = plain_latents(&params);
    let bounds: Option<Vec<f32>> =
        options.tear_guard.map(|factor| (0..problems.len()).map(|k| factor * distortion_of(k, row(&initial, k))).collect());
    let mut kept: Vec<(Tensor<3>, usize)> = (0..problems.len()).map(|k| (row(&initial, k), 0)).collect();
    let mut losses: Vec<Vec<f32>> = vec![Vec::with_capacity(options.steps); problems.len()];
    for step in 0..options.steps {
        let mut points: Vec<Vec<Point>> = Vec::with_capacity(problems.len());
        let mut areas: Vec<Vec<f32>> = Vec::with_capacity(problems.len());
        for (p, rng) in problems.iter().zip(rngs.iter_mut()) {
            let ids = subset_of(p.source.len(), rng);
            points.push(ids.iter().map(|&i| p.source[i]).collect());
            if let Some(a) = p.source_areas {
                areas.push(ids.iter().map(|&i| a[i]).collect());
            }
        }
        let batch = tm_model::bridge::batch_to_tensor(&points.iter().map(Vec::as_slice).collect::<Vec<_>>(), &device);
        let log_areas =
            (!areas.is_empty()).then(|| tm_model::bridge::batch_log_areas(&areas.iter().map(Vec::as_slice).collect::<Vec<_>>(), &device));
        let decoded = frozen.decode(batch, log_areas, params.value.val());
        let mut total: Option<Tensor<1>> = None;
        for (k, p) in problems.iter().enumerate() {
            let loss = crate::loss::chamfer_loss(row(&decoded, k), &targets[k], p.target, &indices[k]);
            losses[k].push(loss.clone().into_scalar::<f32>());
            total = Some(match total {
                Some(t) => t + loss,
                None => loss,
            });
        }
        let total = total.expect("at least one problem");
        let value = total.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(total.backward(), &params);
        params = optim.step(options.schedule.lr_at(options.lr, step, options.steps), params, grads);
        progress(step, value);
        let done = step + 1;
        let now = plain_latents(&params);
        for (k, slot) in kept.iter_mut().enumerate() {
            match &bounds {
                Some(b) if done % GUARD_EVERY == 0 || done == options.steps => {
                    if distortion_of(k, row(&now, k)) <= b[k] {
                        *slot = (row(&now, k), done);
                    }
                }
                Some(_) => {}
                None => *slot = (row(&now, k), done),
            }
        }
    }
    kept.into_iter().zip(losses).map(|((latents, kept_steps), losses)| RefineOutcome { latents, losses, kept_steps }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_runs_from_the_peak_to_the_floor() {
        let s = RefineSchedule::Cosine;
        assert_eq!(s.lr_at(0.02, 0, 25), 0.02);
        assert!((s.lr_at(0.02, 24, 25) - 0.02 * COSINE_FLOOR).abs() < 1e-12);
        let lrs: Vec<f64> = (0..25).map(|t| s.lr_at(0.02, t, 25)).collect();
        assert!(lrs.windows(2).all(|w| w[1] < w[0]), "{lrs:?}");
        assert!((0..25).all(|t| RefineSchedule::Constant.lr_at(0.02, t, 25) == 0.02));
    }

    #[test]
    fn distortion_of_rigid_scaled_and_torn_deformations() {
        let sphere = tm_geom::fixtures::icosphere(3);
        let pts = &sphere.points;
        let rot = tm_geom::rigid::rotation(tm_geom::rigid::Axis::Y, 0.8);
        let rigid: Vec<Point> = pts.iter().map(|p| tm_geom::rigid::apply(&rot, p).map(|c| c + 3.0)).collect();
        assert!(distortion(pts, &rigid) < 1e-4, "a rigid motion does not distort");
        let doubled: Vec<Point> = pts.iter().map(|p| p.map(|c| 2.0 * c)).collect();
        assert!((distortion(pts, &doubled) - 1.0).abs() < 1e-4, "twice the size: every edge +100 %");
        // The upper half pulled out sideways to 4 times its width: its edges stretch up to 3×.
        let pulled: Vec<Point> = pts.iter().map(|&p| if p[1] > 0.0 { [p[0] * 4.0, p[1], p[2]] } else { p }).collect();
        assert!(distortion(pts, &pulled) > 1.5, "{}", distortion(pts, &pulled));
    }
}
