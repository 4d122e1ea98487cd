//! `transmatch train`: config file + flag overrides → `tm_train::train`.
use indicatif::{ProgressBar, ProgressStyle};
use tm_train::config::{LossKind, Schedule};
use tm_train::{Progress, TrainConfig};

use crate::cli::{LossArg, ScheduleArg, TrainArgs};
use crate::device::{select_device, DeviceKind};
use crate::failure::CmdResult;

struct Bar(ProgressBar);

impl Progress for Bar {
    fn step(&mut self, step: usize, total: usize, loss: f32, pairs_per_s: f32) {
        self.0.set_length(total as u64);
        self.0.set_position(step as u64);
        self.0.set_message(format!("loss {loss:.4} · {pairs_per_s:.2} pairs/s"));
    }
    fn message(&mut self, text: &str) {
        self.0.println(text);
    }
}

/// The effective configuration: the file (or defaults), then the flags.
pub fn effective_config(args: &TrainArgs, seed: Option<u64>) -> anyhow::Result<TrainConfig> {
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
    if let Some(d) = args.device {
        c.device = crate::device::backend_label(d).to_string();
    }
    if let Some(seed) = seed {
        c.seed = seed;
    }
    Ok(c)
}

pub fn run(args: TrainArgs, seed: Option<u64>) -> CmdResult {
    let cfg = effective_config(&args, seed)?;
    let kind: DeviceKind = parse_enum_device(&cfg.device)?;
    let device = select_device(kind)?;
    let bar = ProgressBar::new(cfg.steps as u64);
    bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} · {msg} · ETA {eta}").expect("template"));
    let mut progress = Bar(bar);
    let stop_after = args.stop_after;
    let summary = tm_train::train(&cfg, &device, args.resume, &mut progress, &|step| stop_after.is_some_and(|s| step >= s))?;
    progress.0.finish_and_clear();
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
