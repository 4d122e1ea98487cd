//! `transmatch eval`: a method over a pair set → per-pair metrics, aggregates, curve, renders,
//! `report.html`.
use std::path::{Path, PathBuf};

use anyhow::Context;
use tm_eval::cpd::CpdOptions;
use tm_eval::pairs::Pair;
use tm_eval::report::{evaluate, write_report, EvalOptions, Method, MethodKind};
use tm_viz::curve::{plot, Series};
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::Globals;
use crate::commands::model::ModelArgs;
use crate::commands::output::{print_json, JsonArg};
use crate::commands::pictures::{colors_through, panels};
use crate::commands::report_page;
use crate::failure::CmdResult;

/// Builds a method by name (`transmatch` loads the model the flags name).
pub fn method(kind: MethodKind, model: &ModelArgs, g: &Globals) -> anyhow::Result<Method> {
    Ok(match kind {
        MethodKind::TransMatch => Method::TransMatch(Box::new(crate::commands::model::registrar(model, g)?)),
        MethodKind::Cpd => Method::Cpd(CpdOptions { seed: g.seed(), ..Default::default() }),
        MethodKind::Nn => Method::Nn,
        MethodKind::ThreeDCoded => {
            let path = model
                .model
                .clone()
                .unwrap_or_else(|| crate::commands::model::shipped_file("TRANSMATCH_MODEL_3DCODED", "models/3dcoded.safetensors"));
            let device = crate::device::select_device(g.device())?;
            let loaded = tm_coded::CodedModel::load(&path, &device)?;
            let options = tm_coded::MatchOptions { refine: model.refine, seed: g.seed(), ..Default::default() };
            Method::Learned(kind, Box::new(tm_coded::CodedMatcher::new(loaded, device, options)))
        }
        MethodKind::LinInv => {
            if model.refine > 0 {
                anyhow::bail!("--refine applies to transmatch and 3dcoded; LinInv has no refinement step");
            }
            let path = model
                .model
                .clone()
                .unwrap_or_else(|| crate::commands::model::shipped_file("TRANSMATCH_MODEL_LININV", "models/lininv.safetensors"));
            let device = crate::device::select_device(g.device())?;
            let loaded = tm_lininv::LinInvModel::load(&path, &device)?;
            let options = tm_lininv::MatchOptions { seed: g.seed(), ..Default::default() };
            Method::Learned(kind, Box::new(tm_lininv::LinInvMatcher::new(loaded, device, options)))
        }
        MethodKind::DiffNet => {
            if model.refine > 0 {
                anyhow::bail!("--refine applies to transmatch and 3dcoded; DiffNet has no refinement step (use --zoomout)");
            }
            let path = model
                .model
                .clone()
                .unwrap_or_else(|| crate::commands::model::shipped_file("TRANSMATCH_MODEL_DIFFNET", "models/diffnet.safetensors"));
            let device = crate::device::select_device(g.device())?;
            let loaded = tm_diffnet::DiffNetModel::load(&path, &device)?;
            Method::Learned(kind, Box::new(tm_diffnet::DiffNetMatcher::new(loaded, device)))
        }
    })
}

/// `transmatch eval`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub action: Option<EvalAction>,
    /// Pair set directory.
    #[arg(long, required = true)]
    pub set: Option<PathBuf>,
    /// Report directory.
    #[arg(short, long, required = true)]
    pub output: Option<PathBuf>,
    #[command(flatten)]
    pub shard: crate::commands::shard::ShardArgs,
    /// The method to evaluate.
    #[arg(long, value_enum, default_value = "transmatch")]
    pub method: MethodArg,
    /// Evaluate only the first N pairs.
    #[arg(long, value_parser = crate::cli::at_least_one)]
    pub limit: Option<usize>,
    /// Pairs rendered as pictures.
    #[arg(long, default_value_t = 5)]
    pub renders: usize,
    #[command(flatten)]
    pub zoomout: crate::commands::zoomout::ZoomOutArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// What `eval` can do besides evaluating.
#[derive(clap::Subcommand, Debug)]
pub enum EvalAction {
    /// Join the reports of the shards of one run (`eval --shard I/N`) into one report.
    Merge(MergeArgs),
}

/// `transmatch eval merge REPORT… -o REPORT`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards' report directories.
    #[arg(required = true)]
    pub reports: Vec<PathBuf>,
    /// The merged report directory.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub json: JsonArg,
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
    /// 3D-CODED (template deformation; `--model` its checkpoint, default models/3dcoded.safetensors;
    /// `--refine N` steps of the authors' Chamfer refinement of the shape feature).
    #[value(name = "3dcoded")]
    ThreeDCoded,
    /// LinInv (learned basis and descriptors, a linear map between the bases; `--model` its
    /// checkpoint, default models/lininv.safetensors).
    #[value(name = "lininv")]
    LinInv,
    /// DiffNet (DiffusionNet features and a regularised functional map; `--model` its checkpoint,
    /// default models/diffnet.safetensors).
    #[value(name = "diffnet")]
    DiffNet,
}

impl From<MethodArg> for MethodKind {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Transmatch => MethodKind::TransMatch,
            MethodArg::Cpd => MethodKind::Cpd,
            MethodArg::Nn => MethodKind::Nn,
            MethodArg::ThreeDCoded => MethodKind::ThreeDCoded,
            MethodArg::LinInv => MethodKind::LinInv,
            MethodArg::DiffNet => MethodKind::DiffNet,
        }
    }
}

pub fn run(args: EvalArgs, g: &Globals) -> CmdResult {
    if let Some(EvalAction::Merge(m)) = args.action {
        return merge(m);
    }
    let (Some(set), Some(output)) = (args.set.as_deref(), args.output.as_deref()) else {
        return Err(anyhow::anyhow!("eval needs --set and --output").into());
    };
    let shard = args.shard.resolve()?;
    let kind = MethodKind::from(args.method);
    let method = method(kind, &args.model, g)?;
    let name = kind.name();
    let limit = args.limit;
    let n_set = tm_eval::pairs::list_pairs(set)?.len().min(limit.unwrap_or(usize::MAX));
    let n_pairs = (0..n_set).filter(|&i| shard.takes(i)).count();
    // Maps, registrations and pictures go to a staging folder moved into place only when every
    // pair is done: a failed run leaves an earlier report whole and no half-written one.
    let created = !output.exists();
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let stage = output.join(format!(".eval-{}.tmp", std::process::id()));
    tm_geom::io::remove_stale(output, ".eval-", ".tmp");
    let _ = std::fs::remove_dir_all(&stage);
    std::fs::create_dir_all(&stage).with_context(|| format!("creating {}", stage.display()))?;
    let mut views = Vec::new();
    let staged = (|| -> anyhow::Result<tm_eval::report::Evaluation> {
        let mut bar = crate::commands::progress::Progress::new("eval", n_pairs, false);
        let mut k = 0;
        let refine_steps = if matches!(kind, MethodKind::TransMatch | MethodKind::ThreeDCoded) { args.model.refine } else { 0 };
        let opts = EvalOptions {
            set,
            limit,
            up: args.model.up.axis(),
            refine_steps,
            zoomout: args.zoomout.options(),
            output: Some(&stage),
            shard,
        };
        let evaluation = evaluate(&method, &opts, &mut |o| {
            if k < args.renders {
                let picture = format!("pair_{}.png", o.pair.name);
                let colours = report_page::pair_colours(o.pair, o.map, o.errors);
                render_coloured_pair(o.pair, &colours, &stage.join(&picture), name)
                    .map_err(|e| tm_eval::pairs::EvalError::Invalid { path: output.to_path_buf(), reason: e.to_string() })?;
                views.push(report_page::pair_view(o.pair, colours, o.registered, name, &picture));
            }
            k += 1;
            bar.inc(&format!("pair {} {:.4}", o.pair.name, o.metrics.mean_geodesic_error));
            Ok(())
        })?;
        bar.finish();
        Ok(evaluation)
    })();
    let mut evaluation = match staged {
        Ok(e) => e,
        Err(e) => {
            let _ = std::fs::remove_dir_all(if created { output } else { &stage });
            return Err(e.into());
        }
    };
    evaluation.aggregate.settings = crate::commands::model::run_settings(kind, &args.model, &args.zoomout);
    publish(&stage, output)?;
    finish(output, &evaluation, views, args.json.json)
}

/// Writes the report files, the curve and `report.html` (with `views` of the rendered pairs) of
/// a finished evaluation and prints its aggregate.
fn finish(output: &Path, evaluation: &tm_eval::report::Evaluation, views: Vec<tm_viz::html::View3d>, json: bool) -> CmdResult {
    write_report(output, evaluation)?;
    let page = tm_viz::html::render(&report_page::eval_page(evaluation, views));
    tm_geom::io::write_atomic(&output.join("report.html"), page.as_bytes())?;
    let name = evaluation.aggregate.method.as_str();
    let curve =
        plot(&[Series { label: name.to_string(), errors: evaluation.errors.clone() }], 0.25, &format!("{name}: cumulative geodesic error"));
    tm_viz::sheet::save_png(&curve, &output.join("curve.png"))?;
    let agg = &evaluation.aggregate;
    if json {
        print_json(agg)?;
    } else {
        let regions: Vec<String> = agg.regions.iter().map(|(r, e)| format!("{r} {e:.4}")).collect();
        eprintln!(
            "{}: {} pairs, mean geodesic error {:.4} (area-weighted {:.4}), chamfer {:.4}, {:.2} s/pair (+{:.1} s evaluation) -> {}",
            agg.method,
            agg.pairs,
            agg.mean_geodesic_error,
            agg.area_weighted_geodesic_error,
            agg.chamfer,
            agg.seconds_per_pair,
            agg.overhead_seconds,
            output.display()
        );
        if !regions.is_empty() {
            eprintln!("per region: {}", regions.join(", "));
        }
        let misplaced: Vec<String> = agg
            .regions_misplaced
            .iter()
            .filter(|(_, to)| to.values().sum::<f32>() >= 0.01)
            .map(|(r, to)| format!("{r} {}", tm_eval::report::misplaced_text(Some(to))))
            .collect();
        if !misplaced.is_empty() {
            eprintln!("matched onto other regions: {}", misplaced.join("; "));
        }
    }
    Ok(())
}

/// `eval merge`: the shards' maps, registrations and pictures copied into one report, the
/// report files recomputed from their rows.
fn merge(args: MergeArgs) -> CmdResult {
    let output = args.output.as_path();
    let reports: Vec<&Path> = args.reports.iter().map(PathBuf::as_path).collect();
    if reports.contains(&output) {
        return Err(anyhow::anyhow!("{}: the merged report must be a new directory, not one of the shards", output.display()).into());
    }
    let evaluation = tm_eval::report::merge(&reports)?;
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let stage = output.join(format!(".merge-{}.tmp", std::process::id()));
    tm_geom::io::remove_stale(output, ".merge-", ".tmp");
    let _ = std::fs::remove_dir_all(&stage);
    let copied = (|| -> anyhow::Result<()> {
        for sub in ["maps", "registered"] {
            std::fs::create_dir_all(stage.join(sub)).with_context(|| format!("creating {}", stage.join(sub).display()))?;
        }
        for report in &reports {
            for sub in ["maps", "registered", "."] {
                let Ok(entries) = std::fs::read_dir(report.join(sub)) else { continue };
                for entry in entries.flatten() {
                    let name = entry.file_name();
                    let is_picture = sub == "." && name.to_string_lossy().starts_with("pair_");
                    if entry.path().is_file() && (sub != "." || is_picture) {
                        std::fs::copy(entry.path(), stage.join(sub).join(&name))
                            .with_context(|| format!("copying {}", entry.path().display()))?;
                    }
                }
            }
        }
        Ok(())
    })();
    if let Err(e) = copied {
        let _ = std::fs::remove_dir_all(&stage);
        return Err(e.into());
    }
    publish(&stage, output)?;
    finish(output, &evaluation, report_page::picture_views(output), args.json.json)
}

/// Moves everything in `stage` into `output` (replacing entries of the same name), then
/// removes `stage`.
fn publish(stage: &Path, output: &Path) -> anyhow::Result<()> {
    for entry in std::fs::read_dir(stage).with_context(|| format!("listing {}", stage.display()))? {
        let entry = entry?;
        let dest = output.join(entry.file_name());
        if dest.is_dir() {
            std::fs::remove_dir_all(&dest).with_context(|| format!("replacing {}", dest.display()))?;
        }
        std::fs::rename(entry.path(), &dest).with_context(|| format!("writing {}", dest.display()))?;
    }
    std::fs::remove_dir(stage).with_context(|| format!("removing {}", stage.display()))?;
    Ok(())
}

/// B with reference colours, A through the predicted map, A through the ground truth, A's error.
pub fn render_pair(pair: &Pair, map: &[usize], errors: &[f32], out: &Path, method: &str) -> anyhow::Result<()> {
    render_coloured_pair(pair, &report_page::pair_colours(pair, map, errors), out, method)
}

/// [`render_pair`] in colours [`report_page::pair_colours`] gave (A through the map, A's error).
fn render_coloured_pair(pair: &Pair, (via_map, heat): &(Vec<[u8; 3]>, Vec<[u8; 3]>), out: &Path, method: &str) -> anyhow::Result<()> {
    let b_ref = tm_viz::colors::reference_colors(&pair.b.points);
    let via_gt = colors_through(&pair.b.points, &pair.gt);
    let shapes = [
        (&pair.b, Some(b_ref.as_slice()), "B (reference)".to_string()),
        (&pair.a, Some(via_map.as_slice()), format!("A via {method}")),
        (&pair.a, Some(via_gt.as_slice()), "A ground truth".to_string()),
        (&pair.a, Some(heat.as_slice()), "A error (0-0.25)".to_string()),
    ];
    let [first, second] = Camera::widest_and_opposite(&[&pair.a.points, &pair.b.points]);
    let mut all = panels(&shapes, first);
    all.extend(panels(&shapes, second));
    Sheet { panels: all, columns: 4 }.save(out)?;
    Ok(())
}
