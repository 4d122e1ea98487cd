//! Finding and loading the network for the commands that run it.
use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::Device;
use tm_pipeline::{Decoding, Matching, Orientation, RefineOptions, Registrar, RegistrarOptions};

use tm_geom::rigid::Axis;

use crate::cli::Globals;
use crate::device::select_device;

/// Parses `--up x|y|z`.
pub fn parse_axis(s: &str) -> Result<Axis, String> {
    s.parse()
}

/// `--up`: an axis, or `auto` (the up axis unknown: any 3D rotation is searched).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpArg {
    /// This axis is up.
    Axis(Axis),
    /// Unknown.
    Auto,
}

impl UpArg {
    /// The axis the inputs are read with (`y` for `auto`, whose search turns them anyway).
    pub fn axis(self) -> Axis {
        match self {
            UpArg::Axis(a) => a,
            UpArg::Auto => Axis::Y,
        }
    }
}

/// Parses `--up x|y|z|auto`.
pub fn parse_up(s: &str) -> Result<UpArg, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(UpArg::Auto);
    }
    s.parse().map(UpArg::Axis).map_err(|_| format!("--up must be x, y, z or auto, got {s:?}"))
}

/// `--orient` values (see [`tm_pipeline::Orientation`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OrientArg {
    /// Any facing about the up axis: 8 turns (every 45°) tried against the reference, the best refined.
    Facing,
    /// Any 3D rotation (what `--up auto` asks for).
    Any,
    /// The inputs as given (the network's trained range is about ±45° around facing +z).
    AsGiven,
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
    /// Up axis of the inputs: x, y, z, or auto when it is not known (each shape's orientation
    /// is then searched over any 3D rotation).
    #[arg(long, default_value = "y", value_parser = parse_up)]
    pub up: UpArg,
    /// How each shape's orientation is found before registering it (docs/method.md,
    /// "Orientation"): facing (default: any turn about the up axis, found against --reference),
    /// any (any 3D rotation; the default with --up auto) or as-given. The default is as-given for
    /// a model that has no shipped reference (the quadruped model) unless --reference is given.
    #[arg(long, value_enum)]
    pub orient: Option<OrientArg>,
    /// The reference the orientation search registers hypotheses against: a shape of the
    /// model's kind, up along --reference-up, facing +z (default: the shipped body template).
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// Up axis of --reference.
    #[arg(long, default_value = "y", value_parser = parse_axis)]
    pub reference_up: Axis,
    /// The network the orientation search registers its hypotheses with (a checkpoint or a
    /// shipped model's name; default: --model itself).
    #[arg(long, value_name = "MODEL")]
    pub search_model: Option<PathBuf>,
    /// Latent refinement steps after the forward pass (40 with the fast rule reach the paper
    /// rule's 100-step error; docs/method.md, "Refinement").
    #[arg(long, default_value_t = 0)]
    pub refine: usize,
    /// Refinement's rule: fast (cosine decay from 0.02, 500 source points a step) or paper (the
    /// paper's: constant 5e-3, 1 000 points a step). --refine-lr, --refine-schedule and
    /// --refine-subset override its parts.
    #[arg(long, value_enum, default_value = "fast")]
    pub refine_rule: RuleArg,
    /// Refinement's learning rate (Adam; the peak of --refine-schedule).
    #[arg(long, value_name = "LR", value_parser = positive_f64)]
    pub refine_lr: Option<f64>,
    /// Refinement's learning-rate schedule: constant or cosine (decays to 5 % of --refine-lr by
    /// the last step).
    #[arg(long, value_enum)]
    pub refine_schedule: Option<ScheduleArg>,
    /// Source points decoded per refinement step (a fresh random subset each step; all of them
    /// when the source has fewer).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(16..))]
    pub refine_subset: Option<u32>,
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
    /// larger ones as --decoding says.
    #[arg(long, value_name = "N", default_value_t = tm_pipeline::registrar::DEFAULT_EXACT_UP_TO as u32)]
    pub exact_up_to: u32,
    /// Largest chunk of `--decoding chunked`.
    #[arg(long, default_value_t = tm_pipeline::registrar::DEFAULT_CHUNK as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub chunk: u32,
    /// How sources larger than --exact-up-to points are decoded: exact (O(n²) time, O(n)
    /// memory), chunked (the authors' independent random chunks) or anchored (every point
    /// attends to --anchors points spread over the source, each weighted by the area it stands
    /// for).
    #[arg(long, value_enum, default_value = "anchored")]
    pub decoding: DecodingKind,
    /// Anchor points of `--decoding anchored`.
    #[arg(long, default_value_t = tm_pipeline::registrar::DEFAULT_ANCHORS as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub anchors: u32,
    /// How a correspondence is read from the two registrations of a pair (`match`, `eval`,
    /// `transfer`, `batch match`; not with `--one-way`).
    #[arg(long, value_enum, default_value = "consistent")]
    pub matching: MatchingArg,
}

/// `--matching` values (see [`tm_pipeline::Matching`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatchingArg {
    /// The best direction's map, each point moved to the target point both registrations agree
    /// on where they agree on it much better (cycle-consistent).
    Consistent,
    /// The whole map from the direction with the lower Chamfer distance (the authors' rule).
    BestDirection,
}

/// `--decoding` values (see [`tm_pipeline::Decoding`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DecodingKind {
    /// Full self-attention over all source points.
    Exact,
    /// Independent random chunks of at most --chunk points.
    Chunked,
    /// Every point attends to --anchors points spread over the source.
    Anchored,
}

/// `--refine-rule` values (see [`tm_pipeline::RefineOptions::fast`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RuleArg {
    /// Cosine decay from 0.02, 500 source points a step.
    Fast,
    /// The paper's: constant 5e-3, 1 000 source points a step.
    Paper,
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

/// The refinement `--refine*` ask for (steps > 0).
pub fn refine_options(args: &ModelArgs, seed: u64) -> RefineOptions {
    let rule = match args.refine_rule {
        RuleArg::Fast => RefineOptions::fast(args.refine),
        RuleArg::Paper => RefineOptions { steps: args.refine, ..RefineOptions::default() },
    };
    RefineOptions {
        lr: args.refine_lr.unwrap_or(rule.lr),
        schedule: args.refine_schedule.map_or(rule.schedule, Into::into),
        subset: args.refine_subset.map_or(rule.subset, |n| n as usize),
        seed,
        tear_guard: (!args.no_tear_guard).then_some(args.tear_guard),
        ..rule
    }
}

/// A registrar configured from the command line.
pub fn registrar(args: &ModelArgs, g: &Globals) -> anyhow::Result<Registrar> {
    let seed = g.seed();
    let (model, device) = load(args, g)?;
    let refine = (args.refine > 0).then(|| refine_options(args, seed));
    let orientation = orientation(args);
    let options = RegistrarOptions {
        normalize: !args.no_normalize,
        up: args.up.axis(),
        orientation,
        refine,
        exact_up_to: args.exact_up_to as usize,
        chunk: args.chunk as usize,
        decoding: match args.decoding {
            DecodingKind::Exact => Decoding::Exact,
            DecodingKind::Chunked => Decoding::Chunked,
            DecodingKind::Anchored => Decoding::Anchored { anchors: args.anchors as usize },
        },
        surface_attention: !args.plain_attention,
        seed,
        matching: match args.matching {
            MatchingArg::Consistent => Matching::Consistent,
            MatchingArg::BestDirection => Matching::BestDirection,
        },
    };
    let mut registrar = Registrar::new(model, device.clone(), options);
    if orientation == Orientation::AsGiven {
        return Ok(registrar);
    }
    if let Some(m) = &args.search_model {
        let path = resolve_model(m);
        let (search, _) =
            tm_model::load_checkpoint(&path, None, &device).with_context(|| format!("loading the search model {}", path.display()))?;
        registrar = registrar.with_search_model(search);
    }
    let path = args.reference.clone().unwrap_or_else(crate::commands::fit::default_template);
    let shape = tm_geom::io::read_shape(&path).with_context(|| format!("reading the orientation reference {}", path.display()))?;
    // Its region labels, where a `<stem>_regions.txt` lies beside it (the shipped template's
    // does): its torso and head decide the refined turn.
    let core = crate::commands::fit::template_regions(&path, shape.points.len())?.map(|labels| tm_pipeline::reference_core(&labels));
    registrar.with_reference_core(&shape.points, args.reference_up, core.as_deref()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Whether the model named by `--model` is one the shipped body template fits (any but the
/// quadruped model).
fn body_model(args: &ModelArgs) -> bool {
    let Some(m) = &args.model else { return true };
    let quadruped = resolve_model(Path::new("quadruped"));
    !(m.to_str() == Some("quadruped") || resolve_model(m) == quadruped)
}

/// The orientation search `--up`, `--orient` and `--reference` ask for.
pub fn orientation(args: &ModelArgs) -> Orientation {
    if args.no_normalize {
        return Orientation::AsGiven;
    }
    match (args.orient, args.up) {
        (Some(OrientArg::AsGiven), _) => Orientation::AsGiven,
        (Some(OrientArg::Any), _) | (_, UpArg::Auto) => Orientation::Any,
        (Some(OrientArg::Facing), _) => Orientation::Facing,
        (None, _) if args.reference.is_some() || body_model(args) => Orientation::Facing,
        (None, _) => Orientation::AsGiven,
    }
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

    #[test]
    fn refinement_flags_pick_a_rule_and_override_its_parts() {
        #[derive(clap::Parser)]
        struct Args {
            #[command(flatten)]
            model: ModelArgs,
        }
        use clap::Parser as _;
        use tm_pipeline::refine::RefineSchedule;
        let options = |argv: &[&str]| refine_options(&Args::parse_from([&["x"], argv].concat()).model, 9);
        let fast = options(&["--refine", "40"]);
        assert_eq!((fast.steps, fast.lr, fast.schedule, fast.subset, fast.seed), (40, 0.02, RefineSchedule::Cosine, 500, 9));
        assert_eq!(fast.tear_guard, Some(tm_pipeline::refine::TEAR_GUARD));
        let paper = options(&["--refine", "100", "--refine-rule", "paper", "--no-tear-guard"]);
        assert_eq!(paper, RefineOptions { steps: 100, seed: 9, tear_guard: None, ..RefineOptions::default() });
        let mixed = options(&[
            "--refine",
            "7",
            "--refine-rule",
            "paper",
            "--refine-lr",
            "0.01",
            "--refine-schedule",
            "cosine",
            "--refine-subset",
            "250",
        ]);
        assert_eq!((mixed.lr, mixed.schedule, mixed.subset, mixed.betas), (0.01, RefineSchedule::Cosine, 250, (0.9, 0.999)));
    }
}

/// What makes two runs one beyond method and data (`eval merge` and `batch --skip-existing`
/// compare it): the
/// weights and the reference by their contents' fingerprint, every other model and ZoomOut
/// setting as given.
pub fn run_settings(
    kind: tm_eval::report::MethodKind,
    model: &ModelArgs,
    zoomout: &crate::commands::zoomout::ZoomOutArgs,
) -> std::collections::BTreeMap<String, String> {
    use tm_eval::report::MethodKind;
    let weights = match kind {
        MethodKind::TransMatch => Some(model.model.as_deref().map_or_else(default_model_path, resolve_model)),
        MethodKind::ThreeDCoded => {
            Some(model.model.clone().unwrap_or_else(|| shipped_file("TRANSMATCH_MODEL_3DCODED", "models/3dcoded.safetensors")))
        }
        MethodKind::LinInv => {
            Some(model.model.clone().unwrap_or_else(|| shipped_file("TRANSMATCH_MODEL_LININV", "models/lininv.safetensors")))
        }
        MethodKind::DiffNet => {
            Some(model.model.clone().unwrap_or_else(|| shipped_file("TRANSMATCH_MODEL_DIFFNET", "models/diffnet.safetensors")))
        }
        MethodKind::Cpd | MethodKind::Nn => None,
    };
    let mut out = std::collections::BTreeMap::new();
    if let Some(w) = weights {
        out.insert("model".to_string(), fingerprint(&w));
    }
    if let Some(r) = &model.reference {
        out.insert("reference".to_string(), fingerprint(r));
    }
    let mut rest = model.clone();
    (rest.model, rest.reference) = (None, None);
    out.insert("options".to_string(), format!("{rest:?} {zoomout:?}"));
    out
}

/// A file's FNV-1a 64 hash and size (`unreadable` when it cannot be read).
pub fn fingerprint(path: &Path) -> String {
    match std::fs::read(path) {
        Ok(bytes) => {
            let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
            format!("{h:016x} ({} bytes)", bytes.len())
        }
        Err(_) => "unreadable".into(),
    }
}
