//! `transmatch adapt`: fine-tune a model on a user's unlabelled collection (no correspondences):
//! symmetric Chamfer plus cycle consistency, started from a shipped or given model, bounded by
//! minutes or steps, resumable, with an error proxy before and after.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use tm_geom::Point;
use tm_pipeline::{Registrar, RegistrarOptions};
use tm_train::config::{LossKind, Schedule, TrainConfig};

use crate::cli::Globals;
use crate::commands::model::{default_model_path, resolve_model};
use crate::commands::train::Bar;
use crate::device::select_device;
use crate::failure::CmdResult;

/// Pairs the before / after proxy is measured on.
const PROXY_PAIRS: usize = 8;
/// Points per shape in the proxy (farthest point samples).
const PROXY_POINTS: usize = 1000;

/// `transmatch adapt --shapes DIR -o MODEL [--from MODEL] [--minutes M | --steps N]`.
#[derive(clap::Args, Debug)]
pub struct AdaptArgs {
    /// A folder of shapes (any supported format, any point counts, in any order); no
    /// correspondences are used.
    #[arg(long)]
    pub shapes: PathBuf,
    /// The adapted model (`.safetensors`; its architecture JSON is written beside it).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The model to start from: a checkpoint or a shipped name (default: the shipped default).
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Training budget in minutes (default 9, so that the whole command, proxies included,
    /// ends within 10; unless --steps is given).
    #[arg(long, conflicts_with = "steps")]
    pub minutes: Option<f64>,
    /// Optimiser steps instead of a time budget.
    #[arg(long, value_parser = crate::cli::at_least_one)]
    pub steps: Option<usize>,
    /// Learning rate (a fine-tune: smaller than training from scratch).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Weight of the cycle-consistency term (0: Chamfer alone).
    #[arg(long, default_value_t = 1.0)]
    pub cycle: f32,
    /// Points per training cloud.
    #[arg(long, default_value_t = 256, value_parser = crate::cli::at_least_one)]
    pub points: usize,
    /// Shapes per batch (half targets, half sources).
    #[arg(long, default_value_t = 8)]
    pub batch_size: usize,
    /// Checkpoints, log and loss curve (default: OUTPUT with `.adapt` appended).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in the run directory (same flags) instead of refusing to overwrite it.
    #[arg(long)]
    pub resume: bool,
}

/// The error proxy of a model on a collection: mean Chamfer distance of registrations and mean
/// cycle error (a source registered onto a target and back, distance to its own points), both
/// as a share of the target's height, over [`PROXY_PAIRS`] pairs of consecutive shapes.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Proxy {
    /// Mean Chamfer distance, registration to target.
    pub chamfer: f32,
    /// Mean distance of a point registered there and back to where it started.
    pub cycle: f32,
}

fn proxy(registrar: &Registrar, clouds: &[Vec<Point>]) -> anyhow::Result<Proxy> {
    let n = clouds.len();
    let pairs = PROXY_PAIRS.min(n * (n - 1));
    let (mut chamfer, mut cycle) = (0.0f32, 0.0f32);
    for k in 0..pairs {
        let (s, t) = (&clouds[k % n], &clouds[(k + 1 + k / n) % n]);
        let there = registrar.register(s, t)?;
        let height = tm_geom::frame::extent(t, 1).max(f32::EPSILON);
        chamfer += there.chamfer / height;
        // A registration collapsed onto a line or a plane (an untrained network's) cannot be
        // registered back: its cycle error counts as a collapse onto the source's centroid.
        let home: f32 = match registrar.register(&there.registered, s) {
            Ok(back) => back.registered.iter().zip(s).map(|(a, b)| tm_geom::mesh::dist_sq(a, b).sqrt()).sum::<f32>() / s.len() as f32,
            Err(tm_pipeline::PipelineError::Input { .. }) => {
                let c = [0, 1, 2].map(|k| s.iter().map(|p| p[k]).sum::<f32>() / s.len() as f32);
                s.iter().map(|p| tm_geom::mesh::dist_sq(p, &c).sqrt()).sum::<f32>() / s.len() as f32
            }
            Err(e) => return Err(e.into()),
        };
        cycle += home / tm_geom::frame::extent(s, 1).max(f32::EPSILON);
    }
    Ok(Proxy { chamfer: chamfer / pairs as f32, cycle: cycle / pairs as f32 })
}

/// Up to [`PROXY_POINTS`] farthest point samples of every shape of `shapes`.
fn proxy_clouds(shapes: &tm_train::data::Shapes) -> Vec<Vec<Point>> {
    (0..shapes.len())
        .map(|i| {
            let p = shapes.points(i);
            if p.len() <= PROXY_POINTS {
                p
            } else {
                tm_geom::sampling::farthest_point_sampling(&p, PROXY_POINTS, 0).into_iter().map(|j| p[j]).collect()
            }
        })
        .collect()
}

pub fn run(args: AdaptArgs, g: &Globals) -> CmdResult {
    Ok(adapt(args, g)?)
}

fn adapt(args: AdaptArgs, g: &Globals) -> anyhow::Result<()> {
    if !args.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("safetensors")) {
        bail!("{}: the adapted model is written as .safetensors; give an output ending in .safetensors", args.output.display());
    }
    if !(args.lr > 0.0 && args.lr.is_finite() && (0.0..=tm_train::config::MAX_LOSS_WEIGHT).contains(&args.cycle)) {
        bail!("--lr must be positive and --cycle a number from 0 to {}", tm_train::config::MAX_LOSS_WEIGHT);
    }
    if args.batch_size < 2 {
        bail!("--batch-size must be at least 2 (one target and one source)");
    }
    let from = args.from.as_deref().map_or_else(default_model_path, resolve_model);
    // Refused before any training: an output that would replace the starting checkpoint (or its
    // report) or that cannot be written.
    let report_file = args.output.with_extension("adapt.json");
    crate::commands::output::check(&args.output, &[&from])?;
    crate::commands::output::check(&report_file, &[&from])?;
    crate::commands::output::writable(&args.output)?;
    let device = select_device(g.device())?;
    let (model, net) = tm_model::load_checkpoint(&from, None, &device).with_context(|| format!("loading model {}", from.display()))?;
    if net.n_encoder_layers != net.n_decoder_layers {
        bail!(
            "{}: encoder and decoder depths differ ({} and {}); adapt fine-tunes models with equal depths",
            from.display(),
            net.n_encoder_layers,
            net.n_decoder_layers
        );
    }
    let shapes = tm_train::data::Shapes::open(&args.shapes)?;
    let clouds = proxy_clouds(&shapes);
    let run_dir = args.run_dir.clone().unwrap_or_else(|| {
        let mut p = args.output.clone().into_os_string();
        p.push(".adapt");
        PathBuf::from(p)
    });
    let budget = match (args.minutes, args.steps) {
        (Some(m), _) if !(m > 0.0 && m.is_finite()) => bail!("--minutes must be a positive number"),
        (Some(m), _) => Some(Duration::from_secs_f64(m * 60.0)),
        (None, Some(_)) => None,
        (None, None) => Some(Duration::from_secs(540)),
    };
    let cfg = TrainConfig {
        data: args.shapes.clone(),
        run_dir: run_dir.clone(),
        steps: args.steps.unwrap_or(10_000_000),
        batch_size: args.batch_size,
        points: args.points,
        lr: args.lr,
        seed: g.seed(),
        loss: LossKind::Chamfer,
        cycle_weight: args.cycle,
        latents: net.n_latents,
        width: net.d_model,
        layers: net.n_encoder_layers,
        heads: net.n_heads,
        ff: net.d_ff,
        validate_every: 0,
        validation_set: None,
        warmup: 20,
        schedule: Schedule::Constant,
        clip: Some(1000.0),
        rotation_degrees: 15.0,
        checkpoint_minutes: 2.0,
        init: Some(from.clone()),
        ..TrainConfig::default()
    };
    // Sizes and settings are refused here, before the proxies and the training start.
    cfg.check()?;
    let proxy_options = RegistrarOptions { seed: g.seed(), ..RegistrarOptions::default() };
    let before = proxy(&Registrar::new(model, device.clone(), proxy_options.clone()), &clouds)?;
    eprintln!(
        "adapting {} on {} shapes of {} ({}); before: chamfer {:.4}, cycle {:.4} (shares of the height)",
        from.display(),
        shapes.len(),
        args.shapes.display(),
        budget.map_or_else(|| format!("{} steps", cfg.steps), |b| format!("{:.1} minutes", b.as_secs_f64() / 60.0)),
        before.chamfer,
        before.cycle
    );
    let started = Instant::now();
    let mut progress = Bar::for_steps(if budget.is_some() { 0 } else { cfg.steps });
    let summary = tm_train::train(&cfg, &device, args.resume, &mut progress, &|_| budget.is_some_and(|b| started.elapsed() >= b))?;
    progress.finish();
    let last = run_dir.join("last.safetensors");
    let (adapted, _) = tm_model::load_checkpoint(&last, None, &device).with_context(|| format!("loading {}", last.display()))?;
    write_model(&adapted, &net, &args.output)?;
    let after = proxy(&Registrar::new(adapted, device, proxy_options), &clouds)?;
    let report = serde_json::json!({
        "from": from, "shapes": args.shapes, "steps": summary.step, "minutes": started.elapsed().as_secs_f64() / 60.0,
        "cycle_weight": args.cycle, "lr": args.lr, "before": before, "after": after,
    });
    let report_path = report_file;
    tm_geom::io::write_atomic(&report_path, serde_json::to_string_pretty(&report).expect("report").as_bytes())?;
    println!(
        "adapted in {} steps ({:.1} min) -> {}; chamfer {:.4} -> {:.4}, cycle {:.4} -> {:.4} (shares of the height; {})",
        summary.step,
        started.elapsed().as_secs_f64() / 60.0,
        args.output.display(),
        before.chamfer,
        after.chamfer,
        before.cycle,
        after.cycle,
        report_path.display()
    );
    Ok(())
}

/// Writes the model and its architecture JSON whole or not at all: into a fresh folder beside
/// `output`, then renamed into place.
fn write_model(model: &tm_model::TransMatch, net: &tm_model::TransMatchConfig, output: &Path) -> anyhow::Result<()> {
    let parent = output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let staging = parent.join(format!(".adapt-{}", std::process::id()));
    std::fs::create_dir_all(&staging).with_context(|| format!("writing into {}", parent.display()))?;
    let tmp = staging.join("model.safetensors");
    let written = tm_model::save_checkpoint(model, net, &tmp).map_err(anyhow::Error::from).and_then(|_| {
        std::fs::rename(tm_model::checkpoint::sidecar_path(&tmp), tm_model::checkpoint::sidecar_path(output))
            .and_then(|_| std::fs::rename(&tmp, output))
            .with_context(|| format!("writing {}", output.display()))
    });
    let _ = std::fs::remove_dir_all(&staging);
    written
}
