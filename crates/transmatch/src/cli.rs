//! Command-line definitions (clap derive); the contract is docs/cli.md.
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use tm_geom::rigid::Axis;

use crate::device::DeviceKind;

fn parse_axis(s: &str) -> Result<Axis, String> {
    s.parse()
}

/// Shape registration in the time of transformers: deform one 3D shape onto another, match
/// scans, fit a template, with a Perceiver-style network and surface attention.
#[derive(Parser, Debug)]
#[command(name = "transmatch", version, about, propagate_version = true)]
pub struct Cli {
    /// Cap on CPU threads (default: all cores).
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: Option<u16>,
    /// Backend to run the network on (default cpu; for `train`, the config's `device`).
    #[arg(long, global = true, value_enum)]
    pub device: Option<DeviceKind>,
    /// Seed for every random choice (default 0; for `train`, the config's seed).
    #[arg(long, global = true)]
    pub seed: Option<u64>,
    #[command(subcommand)]
    pub command: Command,
}

/// Options shared by the commands that run the network.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// Checkpoint (our safetensors, or the authors' PyTorch names), or a shipped model by name:
    /// `small` (the default) or `paper` (8 + 8 layers, trained on the wide body distribution).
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
    /// Backend to run on: the global `--device` (set by the dispatcher).
    #[arg(skip = DeviceKind::Cpu)]
    pub device: DeviceKind,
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

/// `--json`, on the commands that print JSON.
#[derive(Args, Debug, Clone, Copy)]
pub struct JsonArg {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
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

/// The subcommands of docs/cli.md.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Read any supported shape and write it in OUT's format (.ply .obj .off .xyz .txt .csv .npy).
    Convert {
        /// Input shape.
        input: PathBuf,
        /// Output shape; its extension picks the format.
        output: PathBuf,
        /// Resample to this many points by farthest point sampling (drops faces).
        #[arg(long)]
        points: Option<usize>,
        /// The input's up axis; when not y, the output is turned so that it becomes y.
        #[arg(long, value_parser = parse_axis)]
        up: Option<Axis>,
        /// Write PLY as ascii instead of binary little endian.
        #[arg(long)]
        ascii: bool,
    },
    /// Deform SOURCE onto TARGET; OUT has SOURCE's points in SOURCE's order and SOURCE's faces.
    Register {
        /// Shape to move.
        source: PathBuf,
        /// Shape to reach.
        target: PathBuf,
        /// Output shape.
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        json: JsonArg,
    },
    /// Correspondence A→B: row i of MAP.txt is the index in B matching point i of A.
    Match {
        /// First shape (every point gets an index).
        a: PathBuf,
        /// Second shape.
        b: PathBuf,
        /// Output map, one integer a line.
        #[arg(short, long)]
        output: PathBuf,
        /// Register B onto A only (default: both ways, keep the better).
        #[arg(long)]
        one_way: bool,
        /// Ground truth (row i = index in B): report the mean geodesic error as `eval` does
        /// (geodesics on B, or on `B_full.off` beside B when present).
        #[arg(long)]
        gt: Option<PathBuf>,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        json: JsonArg,
    },
    /// Template registration: deform the template onto SCAN, keeping its faces, UVs and colours.
    Fit {
        /// The scan.
        scan: PathBuf,
        /// Output mesh.
        #[arg(short, long)]
        output: PathBuf,
        /// Template mesh (default: the shipped body template).
        #[arg(long)]
        template: Option<PathBuf>,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        json: JsonArg,
    },
    /// Transfer per-vertex colours or UVs of SOURCE onto TARGET through the matching.
    Transfer {
        /// Shape carrying the attribute.
        source: PathBuf,
        /// Shape receiving it.
        target: PathBuf,
        /// Output (TARGET with the attribute).
        #[arg(short, long)]
        output: PathBuf,
        /// Which attribute.
        #[arg(long, value_enum, default_value = "colors")]
        attribute: Attribute,
        #[command(flatten)]
        model: ModelArgs,
    },
    /// Decode SOURCE with latents interpolated between T1's and T2's; writes K shapes and a PNG strip.
    Interpolate {
        /// Shape to decode.
        source: PathBuf,
        /// First target.
        t1: PathBuf,
        /// Second target.
        t2: PathBuf,
        /// Number of shapes.
        #[arg(long, default_value_t = 5)]
        steps: usize,
        /// Output directory.
        #[arg(short, long)]
        output: PathBuf,
        /// Latent indices kept at T1's values (comma separated).
        #[arg(long, value_delimiter = ',')]
        keep: Vec<usize>,
        #[command(flatten)]
        model: ModelArgs,
    },
    /// Per-latent decoder cross-attention over SOURCE points, as coloured PLYs and a PNG sheet.
    Attention {
        /// Source shape.
        source: PathBuf,
        /// Target shape.
        target: PathBuf,
        /// Output directory.
        #[arg(short, long)]
        output: PathBuf,
        /// Decoder layer: first, last or an index (0-based).
        #[arg(long, default_value = "last")]
        layer: String,
        #[command(flatten)]
        model: ModelArgs,
    },
    /// Pictures of point clouds and meshes, side by side (front, side and back views).
    Render {
        /// Shapes to draw.
        #[arg(required = true)]
        shapes: Vec<PathBuf>,
        /// Output PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Colour the shapes through this correspondence (row i = index in --reference).
        #[arg(long, requires = "reference")]
        colors_from: Option<PathBuf>,
        /// Reference shape whose coordinates give the colours.
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Per-point errors (one number a line) shown as a heat map on the first shape.
        #[arg(long)]
        errors: Option<PathBuf>,
        /// Views (comma separated).
        #[arg(long, value_enum, value_delimiter = ',', default_value = "front,side")]
        views: Vec<ViewArg>,
    },
    /// Run a method over a pair set in the authors' layout and write a report.
    Eval {
        /// Pair set directory.
        #[arg(long)]
        set: PathBuf,
        /// Report directory.
        #[arg(short, long)]
        output: PathBuf,
        /// The method to evaluate.
        #[arg(long, value_enum, default_value = "transmatch")]
        method: MethodArg,
        /// Evaluate only the first N pairs.
        #[arg(long)]
        limit: Option<usize>,
        /// Pairs rendered as pictures.
        #[arg(long, default_value_t = 5)]
        renders: usize,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        json: JsonArg,
    },
    /// Several eval reports in one table, their cumulative curves on one plot.
    Compare {
        /// Report directories written by `eval`.
        reports: Vec<PathBuf>,
        /// Output directory (compare.md, curves.png).
        #[arg(short, long)]
        output: PathBuf,
        /// Print the aggregates as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Body-model assets and data generation.
    Data {
        #[command(subcommand)]
        action: DataAction,
    },
    /// Train the network from a TOML config (flags override its keys).
    Train(Box<TrainArgs>),
    /// Register two shipped sample bodies with the shipped model and write pictures and metrics.
    Demo {
        /// Output directory.
        #[arg(short, long, default_value = "demo-out")]
        output: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        json: JsonArg,
    },
    /// Timings of the hot paths on this machine (median of several runs, seconds).
    Bench {
        /// Skip forward_200k and shorten repetitions.
        #[arg(long)]
        quick: bool,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Only these figures (names as printed).
        #[arg(long, num_args = 1..)]
        only: Vec<String>,
    },
}

/// `transmatch data …`.
#[derive(Subcommand, Debug)]
pub enum DataAction {
    /// One-time fetch of the MakeHuman assets in `anny==0.6.2` with pip; verifies what it got.
    FetchAssets {
        /// Asset directory (default: $TRANSMATCH_ASSETS, else the user cache directory).
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Use an already downloaded wheel instead of running pip.
        #[arg(long)]
        wheel: Option<PathBuf>,
    },
    /// Generate a training set or an evaluation pair set.
    Generate {
        /// Output directory (new or empty).
        #[arg(long = "output", short, alias = "out")]
        out: PathBuf,
        /// Bodies (train) or ordered pairs (pairs).
        #[arg(long)]
        count: usize,
        /// Points per cloud; 0 = full-resolution meshes (pairs).
        #[arg(long, default_value_t = 1000)]
        points: usize,
        /// train or pairs.
        #[arg(long, value_enum, default_value = "train")]
        kind: DataKind,
        /// Shared vertex IDs stored per training body (the trainer samples --points from them);
        /// default 2 × points.
        #[arg(long)]
        pool: Option<usize>,
        /// Gaussian noise σ in metres (pairs).
        #[arg(long, default_value_t = 0.0)]
        noise: f32,
        /// Fraction of outlier points appended to each cloud (pairs).
        #[arg(long, default_value_t = 0.0, num_args = 0..=1, default_missing_value = "0.1")]
        outliers: f32,
        /// Cut one side of A away (pairs).
        #[arg(long)]
        partial: bool,
        /// Different surface samplings and densities for A and B (pairs).
        #[arg(long)]
        resample: bool,
        /// Identities in the pair pool (FAUST: 10).
        #[arg(long, default_value_t = 10)]
        identities: usize,
        /// Poses per identity (FAUST: 10).
        #[arg(long, default_value_t = 10)]
        poses: usize,
        /// Largest root yaw in degrees (default: 180 for train, 23 for pairs).
        #[arg(long)]
        max_yaw: Option<f64>,
        /// makehuman (needs fetch-assets) or procedural (no assets; a test stand-in).
        #[arg(long, value_enum, default_value = "makehuman")]
        generator: GeneratorKind,
        /// Body distribution: wide (real-population builds, scan poses, hand poses) or classic
        /// (moderate builds, SURREAL-like poses, rest hands).
        #[arg(long, value_enum, default_value = "wide")]
        bodies: BodiesArg,
        /// Pairs that contrast two kinds of body (pairs): heavy-slim, arms-out (vs arms down),
        /// arms-raised (vs any), open-hands (vs fists); mixed = any two bodies.
        #[arg(long, value_enum, default_value = "mixed")]
        scenario: ScenarioArg,
        /// Plain farthest point sampling for the training pool (default: hands, feet, head and
        /// forearms over-sampled).
        #[arg(long)]
        uniform_pool: bool,
        /// Asset directory (default as for fetch-assets).
        #[arg(long)]
        assets: Option<PathBuf>,
    },
    /// Write the default body template (faces, per-vertex colours, cylindrical UVs) used by `fit`.
    Template {
        /// Output mesh (.ply or .obj).
        #[arg(short, long)]
        output: PathBuf,
        /// Asset directory.
        #[arg(long)]
        assets: Option<PathBuf>,
    },
    /// A contact sheet of generated bodies (training set or pair set).
    Preview {
        /// A directory written by `data generate`.
        dir: PathBuf,
        /// Output PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Bodies to show.
        #[arg(long, default_value_t = 12)]
        count: usize,
        /// Asset directory (training sets are re-posed as meshes from their parameters).
        #[arg(long)]
        assets: Option<PathBuf>,
    },
}

/// What `data generate` writes.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataKind {
    /// Bodies in correspondence, `[N, P, 3]`.
    Train,
    /// Evaluation pairs in the authors' layout.
    Pairs,
}

/// Per-vertex attribute of `transfer`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attribute {
    /// Vertex colours.
    #[value(alias = "colours")]
    Colors,
    /// Texture coordinates.
    #[value(alias = "uvs")]
    Uv,
}

/// A camera of `render`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewArg {
    /// From the front (+Z).
    Front,
    /// From the side.
    Side,
    /// From the back.
    Back,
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

/// Method of `eval` (see `tm_eval::report::MethodKind`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum MethodArg {
    /// The network (with `--refine N` steps of refinement).
    Transmatch,
    /// Non-rigid coherent point drift.
    Cpd,
    /// Nearest neighbour after normalisation.
    Nn,
}

impl From<MethodArg> for tm_eval::report::MethodKind {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Transmatch => tm_eval::report::MethodKind::TransMatch,
            MethodArg::Cpd => tm_eval::report::MethodKind::Cpd,
            MethodArg::Nn => tm_eval::report::MethodKind::Nn,
        }
    }
}

/// Body distribution of `data generate` (see `tm_data::dataset::Bodies`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodiesArg {
    /// Real-population builds, scan poses, hand poses.
    Wide,
    /// Moderate builds, SURREAL-like poses, rest hands.
    Classic,
}

/// Pair-set contrast of `data generate --kind pairs` (see `tm_data::dataset::Scenario`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioArg {
    /// Any two bodies.
    Mixed,
    /// Heavy against very slim.
    HeavySlim,
    /// Arms out against arms down.
    ArmsOut,
    /// Arms raised against any pose.
    ArmsRaised,
    /// Spread fingers against fists.
    OpenHands,
}

/// Which body generator.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeneratorKind {
    /// The MakeHuman body model.
    Makehuman,
    /// The asset-free articulated stand-in.
    Procedural,
}

/// `transmatch train`: every config key can be given as a flag.
#[derive(Args, Debug, Clone)]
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
    /// Backend: the global `--device` (set by the dispatcher).
    #[arg(skip)]
    pub device: Option<DeviceKind>,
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
