//! `transmatch train`: config file + flag overrides → `tm_train::train`.
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};
use tm_train::config::{LossKind, Schedule};
use tm_train::{Progress, TrainConfig};

use crate::cli::Globals;
use crate::device::{select_device, DeviceKind};
use crate::failure::CmdResult;

/// `transmatch train`: every config key can be given as a flag.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Run configuration (TOML); without it, the defaults plus the flags.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue the run in run_dir from its latest checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint) after this step; for interrupted-run tests.
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
    /// Training data directory.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Optimiser steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Shapes per batch (half targets, half sources).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Points per training cloud.
    #[arg(long)]
    pub points: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Training loss.
    #[arg(long, value_enum)]
    pub loss: Option<LossArg>,
    /// Latent probes.
    #[arg(long)]
    pub latents: Option<usize>,
    /// Width.
    #[arg(long)]
    pub width: Option<usize>,
    /// Encoder and decoder layers.
    #[arg(long)]
    pub layers: Option<usize>,
    /// Heads.
    #[arg(long)]
    pub heads: Option<usize>,
    /// Feed-forward width.
    #[arg(long)]
    pub ff: Option<usize>,
    /// Validate every N steps.
    #[arg(long)]
    pub validate_every: Option<usize>,
    /// Validation pair set.
    #[arg(long)]
    pub validation_set: Option<PathBuf>,
    /// Warm-up steps.
    #[arg(long)]
    pub warmup: Option<usize>,
    /// Learning-rate schedule after the warm-up.
    #[arg(long, value_enum)]
    pub schedule: Option<ScheduleArg>,
    /// Gradient-norm clip.
    #[arg(long)]
    pub clip: Option<f32>,
    /// Minutes between checkpoints.
    #[arg(long)]
    pub checkpoint_minutes: Option<f64>,
    /// Initial weights.
    #[arg(long)]
    pub init: Option<PathBuf>,
}

/// Training loss of `train --loss` (see `tm_train::config::LossKind`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossArg {
    /// Squared distance to the ground-truth correspondences.
    Supervised,
    /// Symmetric Chamfer distance to the target (no correspondences needed).
    Chamfer,
    /// Both, Chamfer weighted by `chamfer_weight`.
    Mixed,
}

/// Learning-rate schedule of `train --schedule`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScheduleArg {
    /// Constant after the warm-up.
    Constant,
    /// Cosine decay to 1 % after the warm-up.
    Cosine,
}

/// Training progress: a bar on a terminal; in a log, a line every [`LOG_EVERY`] and every
/// message (resuming, validation, checkpoints) as a line of its own.
pub(crate) enum Bar {
    Terminal(ProgressBar),
    /// `bounded`: the run has a known number of steps (else one bounded by time).
    Log {
        last: Option<std::time::Instant>,
        bounded: bool,
    },
}

impl Bar {
    /// A bar over `total` steps on a terminal, log lines otherwise; `total` 0: a run bounded by
    /// time (steps counted, no length).
    pub(crate) fn for_steps(total: usize) -> Bar {
        if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            let bar = if total > 0 { ProgressBar::new(total as u64) } else { ProgressBar::new_spinner() };
            let template =
                if total > 0 { "{bar:30} {pos}/{len} · {msg} · ETA {eta}" } else { "{spinner} step {pos} · {msg} · {elapsed}" };
            bar.set_style(ProgressStyle::with_template(template).expect("template"));
            Bar::Terminal(bar)
        } else {
            Bar::Log { last: None, bounded: total > 0 }
        }
    }

    /// Clears a terminal bar.
    pub(crate) fn finish(self) {
        if let Bar::Terminal(bar) = self {
            bar.finish_and_clear();
        }
    }
}

/// Between two progress lines of a training log.
const LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(60);

impl Progress for Bar {
    fn step(&mut self, step: usize, total: usize, loss: f32, pairs_per_s: f32) {
        match self {
            Bar::Terminal(bar) => {
                if bar.length().is_some() {
                    bar.set_length(total as u64);
                }
                bar.set_position(step as u64);
                bar.set_message(format!("loss {loss:.4} · {pairs_per_s:.2} pairs/s"));
            }
            Bar::Log { last, bounded } => {
                if last.is_none_or(|t| t.elapsed() >= LOG_EVERY) || step == total {
                    *last = Some(std::time::Instant::now());
                    let of = if *bounded { format!("/{total}") } else { String::new() };
                    tracing::info!("step {step}{of} · loss {loss:.4} · {pairs_per_s:.2} pairs/s");
                }
            }
        }
    }
    fn message(&mut self, text: &str) {
        match self {
            Bar::Terminal(bar) => bar.println(text),
            Bar::Log { .. } => tracing::info!("{text}"),
        }
    }
}

/// The effective configuration: the file (or defaults), then the flags.
pub fn effective_config(args: &TrainArgs, g: &Globals) -> anyhow::Result<TrainConfig> {
    let mut c = match &args.config {
        Some(p) => TrainConfig::from_file(p)?,
        None => TrainConfig::default(),
    };
    macro_rules! set {
        ($($f:ident),*) => { $( if let Some(v) = args.$f.clone() { c.$f = v; } )* };
    }
    set!(data, run_dir, steps, batch_size, points, lr, latents, width, layers, heads, ff, validate_every, warmup, checkpoint_minutes);
    if let Some(v) = &args.validation_set {
        c.validation_set = Some(v.clone());
    }
    if let Some(v) = &args.init {
        c.init = Some(v.clone());
    }
    if let Some(v) = args.clip {
        c.clip = Some(v);
    }
    if let Some(v) = args.loss {
        c.loss = match v {
            LossArg::Supervised => LossKind::Supervised,
            LossArg::Chamfer => LossKind::Chamfer,
            LossArg::Mixed => LossKind::Mixed,
        };
    }
    if let Some(v) = args.schedule {
        c.schedule = match v {
            ScheduleArg::Constant => Schedule::Constant,
            ScheduleArg::Cosine => Schedule::Cosine,
        };
    }
    if let Some(d) = g.device {
        c.device = crate::device::backend_label(d).to_string();
    }
    if let Some(seed) = g.seed {
        c.seed = seed;
    }
    Ok(c)
}

pub fn run(args: TrainArgs, g: &Globals) -> CmdResult {
    let cfg = effective_config(&args, g)?;
    let kind: DeviceKind = parse_enum_device(&cfg.device)?;
    let device = select_device(kind)?;
    let mut progress = Bar::for_steps(cfg.steps);
    let stop_after = args.stop_after;
    let summary = tm_train::train(&cfg, &device, args.resume, &mut progress, &|step| stop_after.is_some_and(|s| step >= s))?;
    progress.finish();
    println!(
        "step {} in {} · {:.2} pairs/s{}{}",
        summary.step,
        cfg.run_dir.display(),
        summary.pairs_per_s,
        summary.last_val.map(|v| format!(" · validation {v:.4}")).unwrap_or_default(),
        summary.best_val.map(|v| format!(" (best {v:.4})")).unwrap_or_default()
    );
    Ok(())
}

fn parse_enum_device(s: &str) -> anyhow::Result<DeviceKind> {
    <DeviceKind as clap::ValueEnum>::from_str(s, true).map_err(|_| anyhow::anyhow!("device `{s}`: use cpu, cuda or wgpu"))
}
