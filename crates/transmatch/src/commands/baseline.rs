//! `transmatch baseline train METHOD --config F`: trains a competitor network of the paper on
//! our data (3D-CODED, LinInv, DiffNet); `eval --method 3dcoded|lininv|diffnet` then scores it beside ours.
use std::path::PathBuf;
use std::time::Instant;

use tm_coded::CodedTrainConfig;
use tm_train::network_run::{LogLine, NetworkProgress};
use tm_train::Progress as _;

use crate::cli::Globals;
use crate::commands::train::Bar;
use crate::device::select_device;
use crate::failure::CmdResult;

/// `transmatch baseline`.
#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    #[command(subcommand)]
    pub action: BaselineAction,
}

/// What `baseline` does.
#[derive(clap::Subcommand, Debug)]
pub enum BaselineAction {
    /// Train a competitor network from a TOML config (resumable).
    Train(BaselineTrainArgs),
}

/// The competitor networks.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaselineMethod {
    /// 3D-CODED (Groueix et al., ECCV 2018): template deformation by a PointNet encoder and an MLP decoder.
    #[value(name = "3dcoded")]
    ThreeDCoded,
    /// LinInv (Marin et al., NeurIPS 2020): a learned basis and descriptors, trained in two stages.
    #[value(name = "lininv")]
    LinInv,
    /// DiffNet (Donati et al., CVPR 2020, with DiffusionNet features): a functional map from learned
    /// descriptors, supervised on the ground-truth map.
    #[value(name = "diffnet")]
    DiffNet,
}

/// `transmatch baseline train METHOD --config F`.
#[derive(clap::Args, Debug)]
pub struct BaselineTrainArgs {
    /// The network to train.
    #[arg(value_enum)]
    pub method: BaselineMethod,
    /// Run config (TOML; e.g. models/3dcoded/train.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Continue the run in the config's run_dir from its latest checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many more steps (a checkpoint is written; --resume continues).
    #[arg(long, value_parser = crate::cli::at_least_one)]
    pub steps: Option<usize>,
}

/// Step lines and messages through the training bar, with shapes per second.
struct Report {
    bar: Bar,
    batch: usize,
    since: Instant,
    steps_since: usize,
    rate: f32,
}

impl NetworkProgress for Report {
    fn step(&mut self, line: &LogLine, total: usize) {
        self.steps_since += 1;
        let dt = self.since.elapsed().as_secs_f32();
        if dt >= 5.0 {
            self.rate = (self.steps_since * self.batch) as f32 / dt;
            (self.since, self.steps_since) = (Instant::now(), 0);
        }
        self.bar.step(line.step, total, line.loss, self.rate);
    }
    fn message(&mut self, text: &str) {
        self.bar.message(text);
    }
}

pub fn run(args: BaselineArgs, g: &Globals) -> CmdResult {
    let BaselineAction::Train(t) = args.action;
    match t.method {
        BaselineMethod::ThreeDCoded => {
            let cfg = CodedTrainConfig::from_file(&t.config)?;
            let device = select_device(g.device())?;
            let mut report =
                Report { bar: Bar::for_steps(cfg.steps), batch: cfg.batch_size, since: Instant::now(), steps_since: 0, rate: 0.0 };
            let summary = tm_coded::train(&cfg, &device, t.resume, t.steps, &mut report)?;
            report.bar.finish();
            let best = summary.best_val.map_or(String::new(), |v| format!(", best validation {v:.4}"));
            println!("3dcoded: step {}/{}{best} -> {}", summary.step, cfg.steps, summary.weights.display());
        }
        BaselineMethod::LinInv => {
            let cfg = tm_lininv::LinInvTrainConfig::from_file(&t.config)?;
            let device = select_device(g.device())?;
            let mut report =
                Report { bar: Bar::for_steps(cfg.steps()), batch: cfg.batch_size, since: Instant::now(), steps_since: 0, rate: 0.0 };
            let summary = tm_lininv::train(&cfg, &device, t.resume, t.steps, &mut report)?;
            report.bar.finish();
            let best = summary.best_val.map_or(String::new(), |v| format!(", best validation {v:.4}"));
            println!("lininv: step {}/{}{best} -> {}", summary.step, cfg.steps(), summary.weights.display());
        }
        BaselineMethod::DiffNet => {
            let cfg = tm_diffnet::DiffNetTrainConfig::from_file(&t.config)?;
            let device = select_device(g.device())?;
            let mut report =
                Report { bar: Bar::for_steps(cfg.steps), batch: cfg.batch_size, since: Instant::now(), steps_since: 0, rate: 0.0 };
            let summary = tm_diffnet::train(&cfg, &device, t.resume, t.steps, &mut report)?;
            report.bar.finish();
            let best = summary.best_val.map_or(String::new(), |v| format!(", best validation {v:.4}"));
            println!("diffnet: step {}/{}{best} -> {}", summary.step, cfg.steps, summary.weights.display());
        }
    }
    Ok(())
}
