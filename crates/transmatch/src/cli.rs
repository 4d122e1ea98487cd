//! The command line (clap derive): global options and the list of subcommands. Each command's
//! own options are an `Args` struct in its module under `commands/`; the contract is docs/cli.md.
use clap::{Parser, Subcommand};

use crate::commands::{
    adapt, attention, baseline, batch, bench, compare, convert, data, demo, eval, fit, interpolate, matching, register, render, train,
    transfer,
};
use crate::device::DeviceKind;

/// Shape registration in the time of transformers: deform one 3D shape onto another, match
/// scans, fit a template, with a Perceiver-style network and surface attention.
#[derive(Parser, Debug)]
#[command(name = "transmatch", version, about, propagate_version = true)]
pub struct Cli {
    /// Cap on CPU threads (default: all cores).
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: Option<u16>,
    /// More messages (-v: debug, -vv: trace); `RUST_LOG` overrides (e.g. `RUST_LOG=tm_train=debug`).
    #[arg(short, long, global = true, action = clap::ArgAction::Count, conflicts_with = "quiet")]
    pub verbose: u8,
    /// Only warnings, errors and results.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    #[command(flatten)]
    pub globals: Globals,
    #[command(subcommand)]
    pub command: Command,
}

/// Options every command sees.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct Globals {
    /// Backend to run the network on (default cpu; for `train`, the config's `device`).
    #[arg(long, global = true, value_enum)]
    pub device: Option<DeviceKind>,
    /// Seed for every random choice (default 0; for `train`, the config's seed).
    #[arg(long, global = true)]
    pub seed: Option<u64>,
}

impl Globals {
    /// The seed, 0 when not given.
    pub fn seed(&self) -> u64 {
        self.seed.unwrap_or(0)
    }

    /// The backend, the CPU when not given.
    pub fn device(&self) -> DeviceKind {
        self.device.unwrap_or(DeviceKind::Cpu)
    }
}

/// Parses a count of at least 1.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a whole number")),
    }
}

/// The subcommands of docs/cli.md.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Read any supported shape and write it in OUT's format (.ply .obj .off .xyz .txt .csv .npy).
    Convert(convert::ConvertArgs),
    /// Deform SOURCE onto TARGET; OUT has SOURCE's points in SOURCE's order and SOURCE's faces.
    Register(register::RegisterArgs),
    /// Correspondence A→B: row i of MAP.txt is the index in B matching point i of A.
    Match(matching::MatchArgs),
    /// Template registration: deform the template onto SCAN, keeping its faces, UVs and colours.
    Fit(fit::FitArgs),
    /// Transfer per-vertex colours or UVs of SOURCE onto TARGET through the matching.
    Transfer(transfer::TransferArgs),
    /// Decode SOURCE with latents interpolated between T1's and T2's; writes K shapes and a PNG strip.
    Interpolate(interpolate::InterpolateArgs),
    /// Per-latent decoder cross-attention over SOURCE points, as coloured PLYs and a PNG sheet.
    Attention(attention::AttentionArgs),
    /// Pictures of point clouds and meshes, side by side (front, side and back views).
    Render(render::RenderArgs),
    /// Run a method over a pair set in the authors' layout and write a report.
    Eval(eval::EvalArgs),
    /// Several eval reports in one table, their cumulative curves on one plot.
    Compare(compare::CompareArgs),
    /// Body-model assets and data generation.
    Data(data::DataArgs),
    /// Train the network from a TOML config (flags override its keys).
    Train(Box<train::TrainArgs>),
    /// Fine-tune a model on an unlabelled collection of shapes (Chamfer + cycle consistency).
    Adapt(Box<adapt::AdaptArgs>),
    /// Train the paper's competitor networks on our data (3D-CODED), for `eval --method`.
    Baseline(baseline::BaselineArgs),
    /// Register two shipped sample bodies with the shipped model and write pictures and metrics.
    Demo(demo::DemoArgs),
    /// Timings of the hot paths on this machine (median of several runs, seconds).
    Bench(bench::BenchArgs),
    /// Register or match every pair of a list (CSV/TSV), resumable and shardable over a cluster.
    Batch(batch::BatchArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(crate::commands::CompletionsArgs),
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_is_consistent() {
        // clap's own checks: no two flags with one name or short letter, valid requirements.
        <super::Cli as clap::CommandFactory>::command().debug_assert();
    }
}
