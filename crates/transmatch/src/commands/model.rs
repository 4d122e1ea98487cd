//! Finding and loading the network for the commands that run it.
use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::Device;
use tm_pipeline::{Decoding, RefineOptions, Registrar, RegistrarOptions};

use tm_geom::rigid::Axis;

use crate::cli::Globals;
use crate::device::select_device;

/// Parses `--up x|y|z`.
pub fn parse_axis(s: &str) -> Result<Axis, String> {
    s.parse()
}

/// Options shared by the commands that run the network.
#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// Checkpoint (our safetensors, or the authors' PyTorch names), or a shipped model by name:
    /// `paper` (the default: 8 + 8 layers, trained on the wide body distribution), `small`
    /// (4 + 4 layers, trained on the classic one) or `quadruped` (the paper network fine-tuned on
    /// the procedural quadruped family).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Feed coordinates to the network exactly as given (no centring, scaling or up-axis turn).
    #[arg(long)]
    pub no_normalize: bool,
    /// Up axis of the inputs.
    #[arg(long, default_value = "y", value_parser = parse_axis)]
    pub up: Axis,
    /// Latent refinement steps after the forward pass (docs/method.md uses 100).
    #[arg(long, default_value_t = 0)]
    pub refine: usize,
    /// Refinement's learning rate (Adam; the peak of --refine-schedule).
    #[arg(long, value_name = "LR", default_value_t = tm_pipeline::refine::REFINE_LR, value_parser = positive_f64)]
    pub refine_lr: f64,
    /// Refinement's learning-rate schedule: constant (the paper's) or cosine (decays to 5 % of
    /// --refine-lr by the last step).
    #[arg(long, value_enum, default_value = "constant")]
    pub refine_schedule: ScheduleArg,
    /// Source points decoded per refinement step (a fresh random subset each step; all of them
    /// when the source has fewer).
    #[arg(long, value_name = "N", default_value_t = tm_pipeline::refine::REFINE_SUBSET as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub refine_subset: u32,
    /// Refinement's tear guard: stop (keeping the step before) when the registration's
    /// neighbourhood distortion grows past F times the unrefined one's (docs/method.md,
    /// "Refinement").
    #[arg(long, value_name = "F", default_value_t = tm_pipeline::refine::TEAR_GUARD, value_parser = at_least_one_f32)]
    pub tear_guard: f32,
    /// The paper's plain refinement, without the tear guard.
    #[arg(long)]
    pub no_tear_guard: bool,
    /// Plain attention instead of surface attention (for comparison).
    #[arg(long)]
    pub plain_attention: bool,
    /// Sources up to this many points are decoded exactly (every point attends to every point);
    /// also the chunk size of `--decoding chunked`.
    #[arg(long, default_value_t = tm_pipeline::registrar::DEFAULT_CHUNK as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub chunk: u32,
    /// How sources larger than --chunk points are decoded: exact (O(n²) time, O(n) memory),
    /// chunked (the authors' independent random chunks) or anchored (every point attends to
    /// --anchors random points of the source).
    #[arg(long, value_enum, default_value = "anchored")]
    pub decoding: DecodingKind,
    /// Anchor points of `--decoding anchored`.
    #[arg(long, default_value_t = tm_pipeline::registrar::DEFAULT_ANCHORS as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub anchors: u32,
}

/// `--decoding` values (see [`tm_pipeline::Decoding`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DecodingKind {
    /// Full self-attention over all source points.
    Exact,
    /// Independent random chunks of at most --chunk points.
    Chunked,
    /// Every point attends to --anchors random source points.
    Anchored,
}

/// `--refine-schedule` values (see [`tm_pipeline::refine::RefineSchedule`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleArg {
    /// The same learning rate at every step (the paper's).
    Constant,
    /// Cosine decay to 5 % of the peak by the last step.
    Cosine,
}

impl From<ScheduleArg> for tm_pipeline::refine::RefineSchedule {
    fn from(s: ScheduleArg) -> Self {
        match s {
            ScheduleArg::Constant => tm_pipeline::refine::RefineSchedule::Constant,
            ScheduleArg::Cosine => tm_pipeline::refine::RefineSchedule::Cosine,
        }
    }
}

/// Environment variable naming the default checkpoint.
pub const MODEL_ENV: &str = "TRANSMATCH_MODEL";

/// Where the shipped default model lives: `$TRANSMATCH_MODEL`, `models/paper.safetensors` in the
/// working directory, or in the repository the binary was built from.
pub fn default_model_path() -> PathBuf {
    shipped_file(MODEL_ENV, "models/paper.safetensors")
}

/// `--model NAME` for a shipped model (`paper`, also `default`: the paper configuration, 8 + 8
/// layers, trained on the wide body distribution; `small`: 4 + 4 layers, trained on the classic
/// one, `models/small.safetensors`; `quadruped`: `models/quadruped.safetensors`), else the path as given.
pub fn resolve_model(arg: &Path) -> PathBuf {
    match arg.to_str() {
        Some("paper" | "default") if !arg.exists() => default_model_path(),
        Some("small") if !arg.exists() => shipped_file("TRANSMATCH_MODEL_SMALL", "models/small.safetensors"),
        Some("quadruped") if !arg.exists() => shipped_file("TRANSMATCH_MODEL_QUADRUPED", "models/quadruped.safetensors"),
        _ => arg.to_path_buf(),
    }
}

/// A file the repository ships: `$env` if set, else `rel` in the working directory, else `rel` in
/// the repository the binary was built from, else the copy compiled into the binary.
pub fn shipped_file(env: &str, rel: &str) -> PathBuf {
    if let Ok(p) = std::env::var(env) {
        return p.into();
    }
    let local = PathBuf::from(rel);
    if local.exists() {
        return local;
    }
    let repository = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel);
    if repository.exists() {
        return repository;
    }
    crate::embedded::path(rel).unwrap_or(repository)
}

/// Loads the checkpoint named by `--model` (or the default) onto the chosen device.
pub fn load(args: &ModelArgs, g: &Globals) -> anyhow::Result<(tm_model::TransMatch, Device)> {
    let device = select_device(g.device())?;
    let path = args.model.as_deref().map_or_else(default_model_path, resolve_model);
    if (args.model.is_none() || path != args.model.clone().unwrap_or_default()) && !path.is_file() {
        anyhow::bail!("no shipped model found at {} (set {MODEL_ENV} or pass --model PATH)", path.display());
    }
    let (model, _config) =
        tm_model::load_checkpoint(Path::new(&path), None, &device).with_context(|| format!("loading model {}", path.display()))?;
    Ok((model, device))
}

/// A registrar configured from the command line.
pub fn registrar(args: &ModelArgs, g: &Globals) -> anyhow::Result<Registrar> {
    let seed = g.seed();
    let (model, device) = load(args, g)?;
    let refine = (args.refine > 0).then(|| RefineOptions {
        steps: args.refine,
        lr: args.refine_lr,
        schedule: args.refine_schedule.into(),
        subset: args.refine_subset as usize,
        seed,
        tear_guard: (!args.no_tear_guard).then_some(args.tear_guard),
        ..RefineOptions::default()
    });
    let options = RegistrarOptions {
        normalize: !args.no_normalize,
        up: args.up,
        refine,
        chunk: args.chunk as usize,
        decoding: match args.decoding {
            DecodingKind::Exact => Decoding::Exact,
            DecodingKind::Chunked => Decoding::Chunked,
            DecodingKind::Anchored => Decoding::Anchored { anchors: args.anchors as usize },
        },
        surface_attention: !args.plain_attention,
        seed,
    };
    Ok(Registrar::new(model, device, options))
}

/// Names the file behind a pipeline error ("source: …" → "path: …").
pub fn describe(e: tm_pipeline::PipelineError, first: &Path, second: &Path) -> anyhow::Error {
    match &e {
        tm_pipeline::PipelineError::Input { which, error } => {
            let path = if matches!(*which, "source" | "A") { first } else { second };
            anyhow::anyhow!("{}: {error}", path.display())
        }
        tm_pipeline::PipelineError::Broken { .. } => anyhow::anyhow!("{} and {}: {e}", first.display(), second.display()),
    }
}

/// A finite number ≥ 1.
fn positive_f64(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{text:?} is not a positive number")),
    }
}

fn at_least_one_f32(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 1.0 => Ok(v),
        _ => Err(format!("{text:?} is not a number ≥ 1")),
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;

    #[test]
    fn shipped_model_names_resolve_to_their_checkpoints() {
        for (name, layers) in [("paper", 8), ("small", 4), ("quadruped", 8)] {
            let path = resolve_model(Path::new(name));
            let (_, config) = tm_model::load_checkpoint(&path, None, &Device::flex()).unwrap();
            assert_eq!(config.n_encoder_layers, layers, "{name}: {}", path.display());
        }
        assert_eq!(resolve_model(Path::new("mine.safetensors")), PathBuf::from("mine.safetensors"));
    }
}
