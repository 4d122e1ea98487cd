//! Finding and loading the network for the commands that run it.
use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::Device;
use tm_pipeline::{Decoding, RefineOptions, Registrar, RegistrarOptions};

use crate::cli::{DecodingKind, ModelArgs};
use crate::device::select_device;

/// Environment variable naming the default checkpoint.
pub const MODEL_ENV: &str = "TRANSMATCH_MODEL";

/// Where the shipped model lives: `$TRANSMATCH_MODEL`, `models/default.safetensors` in the
/// working directory, or in the repository the binary was built from.
pub fn default_model_path() -> PathBuf {
    shipped_file(MODEL_ENV, "models/default.safetensors")
}

/// `--model NAME` for a shipped model (`small`: the default, 4 + 4 layers; `paper`: the paper
/// configuration, 8 + 8 layers, `models/paper.safetensors`), else the path as given.
pub fn resolve_model(arg: &Path) -> PathBuf {
    match arg.to_str() {
        Some("small" | "default") if !arg.exists() => default_model_path(),
        Some("paper") if !arg.exists() => shipped_file("TRANSMATCH_MODEL_PAPER", "models/paper.safetensors"),
        _ => arg.to_path_buf(),
    }
}

/// A file the repository ships: `$env` if set, else `rel` in the working directory, else `rel` in
/// the repository the binary was built from.
pub fn shipped_file(env: &str, rel: &str) -> PathBuf {
    if let Ok(p) = std::env::var(env) {
        return p.into();
    }
    let local = PathBuf::from(rel);
    if local.exists() {
        return local;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel)
}

/// Loads the checkpoint named by `--model` (or the default) onto the chosen device.
pub fn load(args: &ModelArgs) -> anyhow::Result<(tm_model::TransMatch, Device)> {
    let device = select_device(args.device)?;
    let path = args.model.as_deref().map_or_else(default_model_path, resolve_model);
    if (args.model.is_none() || path != args.model.clone().unwrap_or_default()) && !path.is_file() {
        anyhow::bail!("no shipped model found at {} (set {MODEL_ENV} or pass --model PATH)", path.display());
    }
    let (model, _config) =
        tm_model::load_checkpoint(Path::new(&path), None, &device).with_context(|| format!("loading model {}", path.display()))?;
    Ok((model, device))
}

/// A registrar configured from the command line.
pub fn registrar(args: &ModelArgs, seed: u64) -> anyhow::Result<Registrar> {
    let (model, device) = load(args)?;
    let refine = (args.refine > 0).then(|| RefineOptions { steps: args.refine, seed, ..RefineOptions::default() });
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
