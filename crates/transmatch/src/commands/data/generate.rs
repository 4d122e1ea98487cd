//! `transmatch data generate`: a training set or an evaluation pair set.
use std::path::PathBuf;
use std::time::Instant;

use tm_data::dataset::{generate_pairs, generate_train, Bodies, PairOptions, PoseWeights, Scenario, TrainOptions, PAIR_MAX_YAW};
use tm_data::pose::PoseFamily;

use crate::cli::Globals;
use crate::commands::data::{load_generator, GeneratorKind};
use crate::commands::progress::Progress;
use crate::failure::CmdResult;

/// `transmatch data generate`.
#[derive(clap::Args, Debug)]
pub struct GenerateArgs {
    /// Output directory (new or empty).
    #[arg(long = "output", short, alias = "out")]
    pub out: PathBuf,
    /// Bodies (train) or ordered pairs (pairs).
    #[arg(long)]
    pub count: usize,
    /// Points per cloud; 0 = full-resolution meshes (pairs).
    #[arg(long, default_value_t = 1000)]
    pub points: usize,
    /// train or pairs.
    #[arg(long, value_enum, default_value = "train")]
    pub kind: DataKind,
    /// Shared vertex IDs stored per training body (the trainer samples --points from them);
    /// default 2 × points.
    #[arg(long)]
    pub pool: Option<usize>,
    /// Gaussian noise σ in metres (pairs).
    #[arg(long, default_value_t = 0.0)]
    pub noise: f32,
    /// Fraction of outlier points appended to each cloud (pairs).
    #[arg(long, default_value_t = 0.0, num_args = 0..=1, default_missing_value = "0.1")]
    pub outliers: f32,
    /// Cut one side of A away (pairs).
    #[arg(long)]
    pub partial: bool,
    /// Different surface samplings and densities for A and B (pairs).
    #[arg(long)]
    pub resample: bool,
    /// Identities in the pair pool (FAUST: 10).
    #[arg(long, default_value_t = 10)]
    pub identities: usize,
    /// Poses per identity (FAUST: 10).
    #[arg(long, default_value_t = 10)]
    pub poses: usize,
    /// Largest root yaw in degrees (default: 180 for train, 23 for pairs).
    #[arg(long)]
    pub max_yaw: Option<f64>,
    /// makehuman (needs fetch-assets), procedural (no assets; a test stand-in) or quadruped
    /// (procedural dog-, horse-, camel- and cat-like animals, no assets).
    #[arg(long, value_enum, default_value = "makehuman")]
    pub generator: GeneratorKind,
    /// Body distribution: wide (real-population builds, scan poses, hand poses) or classic
    /// (moderate builds, SURREAL-like poses, rest hands).
    #[arg(long, value_enum, default_value = "wide")]
    pub bodies: BodiesArg,
    /// Pairs that contrast two kinds of body (pairs): heavy-slim, arms-out (vs arms down),
    /// arms-raised (vs any), open-hands (vs fists), contact (hands on the body vs any), off-feet
    /// (kneeling, sitting, crouching, bending down or lying, vs any); mixed = any two bodies.
    #[arg(long, value_enum, default_value = "mixed")]
    pub scenario: ScenarioArg,
    /// Turn each shape of a pair set by its own uniformly random 3D rotation (a scan whose file
    /// axes are arbitrary; evaluate such sets with `--up auto`).
    #[arg(long)]
    pub any_rotation: bool,
    /// Remesh full-resolution pairs (`--points 0`) to about this many vertices, A and B each on
    /// its own (quadric edge collapse), so the two are meshed differently, as two scans are.
    #[arg(long, value_name = "N")]
    pub vertices: Option<usize>,
    /// Plain farthest point sampling for the training pool (default: hands, feet, head and
    /// forearms over-sampled).
    #[arg(long)]
    pub uniform_pool: bool,
    /// Multiply a pose family's weight in the distribution's mixture (train; repeatable), e.g.
    /// `--pose-weight crossed-arms=3 --pose-weight hands-to-face=3`. Families: walk, arms-up,
    /// sit, bend, random, rest (classic and wide); arms-out, arms-raised, hands-on-hips,
    /// hands-to-face, crossed-arms, behind-back, tree, kneel, crouch, lunge, leg-raised, twist
    /// (wide).
    #[arg(long = "pose-weight", value_name = "FAMILY=W", value_parser = parse_pose_weight)]
    pub pose_weights: Vec<(PoseFamily, f64)>,
    /// Asset directory (default as for fetch-assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    #[command(flatten)]
    pub shard: crate::commands::shard::ShardArgs,
}

/// What `data generate` writes.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataKind {
    /// Bodies in correspondence, `[N, P, 3]`.
    Train,
    /// Evaluation pairs in the authors' layout.
    Pairs,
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
    /// Hands on the body (hips, face, crossed arms, behind the back) against any pose.
    Contact,
    /// Off their feet (kneeling, sitting, crouching, bending down, lying on the back, front or
    /// a side) against any pose.
    OffFeet,
}

impl From<BodiesArg> for Bodies {
    fn from(b: BodiesArg) -> Bodies {
        match b {
            BodiesArg::Wide => Bodies::Wide,
            BodiesArg::Classic => Bodies::Classic,
        }
    }
}

impl From<ScenarioArg> for Scenario {
    fn from(s: ScenarioArg) -> Scenario {
        match s {
            ScenarioArg::Mixed => Scenario::Mixed,
            ScenarioArg::HeavySlim => Scenario::HeavySlim,
            ScenarioArg::ArmsOut => Scenario::ArmsOut,
            ScenarioArg::ArmsRaised => Scenario::ArmsRaised,
            ScenarioArg::OpenHands => Scenario::OpenHands,
            ScenarioArg::Contact => Scenario::Contact,
            ScenarioArg::OffFeet => Scenario::OffFeet,
        }
    }
}

pub fn run(args: GenerateArgs, g: &Globals) -> CmdResult {
    let GenerateArgs {
        out,
        count,
        points,
        kind,
        pool,
        noise,
        outliers,
        partial,
        resample,
        identities,
        poses,
        max_yaw,
        generator,
        bodies,
        scenario,
        any_rotation,
        vertices,
        uniform_pool,
        pose_weights,
        assets,
        shard,
    } = args;
    let sharded = shard.shard.is_some();
    let shard = shard.resolve()?;
    let seed = g.seed();
    if max_yaw.is_some_and(|y| !(0.0..=180.0).contains(&y)) {
        return Err(anyhow::anyhow!("--max-yaw is in degrees, from 0 to 180").into());
    }
    if !(0.0..1.0).contains(&outliers) || !noise.is_finite() || noise < 0.0 {
        return Err(anyhow::anyhow!("--outliers must be in [0, 1) and --noise a non-negative number").into());
    }
    if sharded && kind == DataKind::Train {
        return Err(anyhow::anyhow!("--shard is for pair sets: a training set is one array (points.npy), generated in one process").into());
    }
    // A set is written whole into a new or empty folder, never mixed with an older one (the
    // shards of one set share theirs: generate_pairs checks that it holds the same set).
    if !sharded && std::fs::read_dir(&out).is_ok_and(|mut d| d.next().is_some()) {
        return Err(anyhow::anyhow!(
            "{}: already holds files; generate into a new or empty folder (an older set is never partly overwritten)",
            out.display()
        )
        .into());
    }
    if vertices.is_some() && kind == DataKind::Train {
        return Err(anyhow::anyhow!("--vertices remeshes the meshes of a pair set (--kind pairs --points 0)").into());
    }
    if generator == GeneratorKind::Quadruped && !matches!(scenario, ScenarioArg::Mixed) {
        return Err(anyhow::anyhow!("--scenario contrasts human bodies; quadruped pairs are always mixed").into());
    }
    if !pose_weights.is_empty() && (kind != DataKind::Train || generator != GeneratorKind::Makehuman) {
        return Err(anyhow::anyhow!(
            "--pose-weight weights the MakeHuman training mixture (--kind train); pair sets contrast poses with --scenario"
        )
        .into());
    }
    let gen = load_generator(generator, assets.as_deref())?;
    let started = Instant::now();
    let bar = std::sync::Mutex::new(Progress::new("generate", count, false));
    let progress = |n: usize| bar.lock().unwrap_or_else(|e| e.into_inner()).reach(n, "");
    match kind {
        DataKind::Train => {
            if points == 0 {
                return Err(anyhow::anyhow!("--points 0 (full resolution) is for pair sets; a training set needs a point count").into());
            }
            let opts = TrainOptions {
                count,
                pool: pool.unwrap_or(2 * points),
                max_yaw: max_yaw.unwrap_or(180.0).to_radians(),
                bodies: bodies.into(),
                weighted_pool: !uniform_pool,
                pose_weights: PoseWeights(pose_weights),
                seed,
            };
            let p = generate_train(gen.as_ref(), &out, &opts, &progress)?;
            bar.into_inner().unwrap_or_else(|e| e.into_inner()).finish();
            println!("{count} training bodies ({p} shared points each) in {} [{:.1} s]", out.display(), started.elapsed().as_secs_f64());
        }
        DataKind::Pairs => {
            let opts = PairOptions {
                count,
                identities,
                poses,
                points: (points > 0).then_some(points),
                noise,
                outliers,
                resample,
                partial,
                max_yaw: max_yaw.map(f64::to_radians).unwrap_or(PAIR_MAX_YAW),
                bodies: bodies.into(),
                scenario: scenario.into(),
                any_rotation,
                vertices,
                seed,
            };
            let n = generate_pairs(gen.as_ref(), &out, &opts, shard, &progress)?;
            bar.into_inner().unwrap_or_else(|e| e.into_inner()).finish();
            let of = if sharded { format!(" (shard {shard})") } else { String::new() };
            println!("{n} pairs{of} in {} [{:.1} s]", out.display(), started.elapsed().as_secs_f64());
        }
    }
    Ok(())
}

/// `FAMILY=W` of `--pose-weight`: a pose family (kebab-case) and a number (its range is checked
/// with the mixture, [`PoseWeights::mixture`]).
fn parse_pose_weight(s: &str) -> Result<(PoseFamily, f64), String> {
    let (name, w) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected FAMILY=W, e.g. crossed-arms=3"))?;
    let family = PoseFamily::from_name(name.trim()).ok_or_else(|| {
        let names: Vec<String> = tm_data::pose::WIDE_MIXTURE.iter().map(|m| m.0.name()).collect();
        format!("`{name}` is not a pose family ({})", names.join(", "))
    })?;
    let w: f64 = w.trim().parse().map_err(|_| format!("`{w}` is not a number"))?;
    Ok((family, w))
}
