//! `transmatch eval`: a method over a pair set → per-pair metrics, aggregates, curve, renders;
//! `transmatch compare`: several reports in one table and one plot.
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use tm_eval::baselines;
use tm_eval::cpd::CpdOptions;
use tm_eval::pairs::{list_pairs, Pair, PairGeodesics};
use tm_geom::chamfer::chamfer_distance;
use tm_geom::Point;
use tm_viz::curve::{plot, Series};
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::ModelArgs;
use crate::commands::pictures::{colors_through, panels};
use crate::failure::CmdResult;

/// Per-pair metrics (one row of `pairs.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairMetrics {
    /// Pair directory name.
    pub pair: String,
    /// Mean geodesic error (method.md).
    pub mean_geodesic_error: f32,
    /// Chamfer between registered A and B.
    pub chamfer: f32,
    /// Max Euclidean distance between registered A and B[gt].
    pub max_eu: f32,
    /// Mean Euclidean distance between registered A and B[gt].
    pub mean_eu: f32,
    /// Method time for the pair, seconds.
    pub seconds: f64,
}

/// The aggregate (`metrics.json`, `--json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Aggregate {
    /// Method name.
    pub method: String,
    /// Pairs evaluated.
    pub pairs: usize,
    /// Mean over pairs of the per-pair mean geodesic error.
    pub mean_geodesic_error: f32,
    /// Mean Chamfer.
    pub chamfer: f32,
    /// Mean of per-pair Max EU.
    pub max_eu: f32,
    /// Mean of per-pair Mean EU.
    pub mean_eu: f32,
    /// Mean method time per pair.
    pub seconds_per_pair: f64,
    /// Refinement steps (transmatch).
    pub refine_steps: usize,
    /// The set evaluated.
    pub set: String,
    /// Evaluation time excluding the method (geodesics, metrics, pictures), seconds.
    pub overhead_seconds: f64,
}

/// A method that maps A → B and registers A onto B.
pub enum Method {
    /// The network.
    TransMatch(Box<tm_pipeline::Registrar>),
    /// Non-rigid CPD.
    Cpd(CpdOptions),
    /// Nearest neighbour after normalisation.
    Nn,
}

impl Method {
    /// Builds a method by name.
    pub fn from_name(name: &str, model: &ModelArgs, seed: u64) -> anyhow::Result<Method> {
        Ok(match name {
            "transmatch" => Method::TransMatch(Box::new(crate::commands::model::registrar(model, seed)?)),
            "cpd" => Method::Cpd(CpdOptions { seed, ..Default::default() }),
            "nn" => Method::Nn,
            other => bail!("unknown method `{other}`: use transmatch, cpd or nn"),
        })
    }

    /// `(map A → B, A registered onto B)`.
    pub fn run(&self, a: &[Point], b: &[Point], up: tm_geom::rigid::Axis) -> anyhow::Result<(Vec<usize>, Vec<Point>)> {
        Ok(match self {
            Method::TransMatch(r) => {
                let m = r.match_pair(a, b, false)?;
                let reg = match m.a_on_b {
                    Some(p) => p,
                    None => r.register(a, b)?.registered,
                };
                (m.a_to_b, reg)
            }
            Method::Cpd(o) => {
                let r = baselines::cpd(a, b, up, o)?;
                (r.a_to_b, r.registered)
            }
            Method::Nn => {
                let r = baselines::nearest_neighbour(a, b, up)?;
                (r.a_to_b, r.registered)
            }
        })
    }
}

/// Metrics of one pair from a map and a registration (shared with `match --gt`).
pub fn pair_metrics(pair: &Pair, geo: &PairGeodesics, map: &[usize], registered: &[Point], seconds: f64) -> anyhow::Result<(PairMetrics, Vec<f32>)> {
    let errors = geo.errors(pair, map)?;
    let rows: Vec<(usize, usize)> = pair.gt.iter().enumerate().filter_map(|(i, g)| g.map(|g| (i, g))).collect();
    let d: Vec<f32> = rows.iter().map(|&(i, g)| tm_geom::mesh::dist_sq(&registered[i], &pair.b.points[g]).sqrt()).collect();
    let m = PairMetrics {
        pair: pair.name.clone(),
        mean_geodesic_error: tm_eval::mean(&errors),
        chamfer: chamfer_distance(registered, &pair.b.points),
        max_eu: d.iter().copied().fold(0.0, f32::max),
        mean_eu: tm_eval::mean(&d),
        seconds,
    };
    Ok((m, errors))
}

fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    tm_geom::io::write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// Evaluation options from the command line.
pub struct EvalArgs<'a> {
    /// Pair set.
    pub set: &'a Path,
    /// Report directory.
    pub output: &'a Path,
    /// Method name.
    pub method: &'a str,
    /// Network options.
    pub model: &'a ModelArgs,
    /// Evaluate only the first N pairs.
    pub limit: Option<usize>,
    /// Rendered pairs.
    pub renders: usize,
    /// Seed.
    pub seed: u64,
}

pub fn run(args: EvalArgs) -> CmdResult {
    let method = Method::from_name(args.method, args.model, args.seed)?;
    let mut dirs = list_pairs(args.set)?;
    if let Some(l) = args.limit {
        dirs.truncate(l.max(1));
    }
    for sub in ["maps", "registered"] {
        std::fs::create_dir_all(args.output.join(sub)).with_context(|| format!("creating {}", args.output.display()))?;
    }
    let started = Instant::now();
    let mut method_time = 0.0;
    let mut rows = Vec::new();
    let mut all_errors = Vec::new();
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) { indicatif::ProgressBar::new(dirs.len() as u64) } else { indicatif::ProgressBar::hidden() };
    for (k, dir) in dirs.iter().enumerate() {
        let pair = Pair::load(dir)?;
        let geo = PairGeodesics::for_pair(&pair, true)?;
        let t0 = Instant::now();
        let (map, registered) = method.run(&pair.a.points, &pair.b.points, args.model.up).with_context(|| format!("{}", dir.display()))?;
        let seconds = t0.elapsed().as_secs_f64();
        method_time += seconds;
        let (metrics, errors) = pair_metrics(&pair, &geo, &map, &registered, seconds)?;
        let map_text: String = map.iter().map(|i| format!("{i}\n")).collect();
        write_text(&args.output.join("maps").join(format!("{}.txt", pair.name)), &map_text)?;
        let reg_path = args.output.join("registered").join(format!("{}.npy", pair.name));
        tm_geom::io::write_shape(&reg_path, &tm_geom::mesh::Mesh::from_points(registered.clone())).with_context(|| format!("writing {}", reg_path.display()))?;
        if k < args.renders {
            render_pair(&pair, &map, &errors, &args.output.join(format!("pair_{}.png", pair.name)), args.method)?;
        }
        all_errors.extend(errors);
        rows.push(metrics);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = rows.len().max(1) as f32;
    let avg = |f: fn(&PairMetrics) -> f32| rows.iter().map(f).sum::<f32>() / n;
    let agg = Aggregate {
        method: args.method.to_string(),
        pairs: rows.len(),
        mean_geodesic_error: avg(|r| r.mean_geodesic_error),
        chamfer: avg(|r| r.chamfer),
        max_eu: avg(|r| r.max_eu),
        mean_eu: avg(|r| r.mean_eu),
        seconds_per_pair: method_time / rows.len().max(1) as f64,
        refine_steps: if args.method == "transmatch" { args.model.refine } else { 0 },
        set: args.set.display().to_string(),
        overhead_seconds: 0.0,
    };
    write_text(&args.output.join("pairs.json"), &serde_json::to_string_pretty(&rows)?)?;
    let errs_text: String = all_errors.iter().map(|e| format!("{e}\n")).collect();
    write_text(&args.output.join("errors.txt"), &errs_text)?;
    let curve = plot(&[Series { label: args.method.to_string(), errors: all_errors }], 0.25, &format!("{}: cumulative geodesic error", args.method));
    tm_viz::sheet::save_png(&curve, &args.output.join("curve.png"))?;
    let agg = Aggregate { overhead_seconds: started.elapsed().as_secs_f64() - method_time, ..agg };
    write_text(&args.output.join("metrics.json"), &serde_json::to_string_pretty(&agg)?)?;
    let mut md = format!(
        "# Evaluation: {}\n\nSet `{}`, {} pairs, refinement {} steps.\n\n| metric | value |\n|---|---|\n| mean geodesic error | {:.4} |\n| Chamfer | {:.4} |\n| Max EU | {:.4} |\n| Mean EU | {:.4} |\n| seconds per pair | {:.3} |\n\n![curve](curve.png)\n\n| pair | geodesic | Chamfer | Max EU | Mean EU | s |\n|---|---|---|---|---|---|\n",
        agg.method, agg.set, agg.pairs, agg.refine_steps, agg.mean_geodesic_error, agg.chamfer, agg.max_eu, agg.mean_eu, agg.seconds_per_pair
    );
    for r in &rows {
        md.push_str(&format!("| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2} |\n", r.pair, r.mean_geodesic_error, r.chamfer, r.max_eu, r.mean_eu, r.seconds));
    }
    write_text(&args.output.join("summary.md"), &md)?;
    if args.model.json {
        writeln!(std::io::stdout(), "{}", serde_json::to_string(&agg)?)?;
    } else {
        eprintln!(
            "{}: {} pairs, mean geodesic error {:.4}, chamfer {:.4}, {:.2} s/pair (+{:.1} s evaluation) -> {}",
            agg.method, agg.pairs, agg.mean_geodesic_error, agg.chamfer, agg.seconds_per_pair, agg.overhead_seconds, args.output.display()
        );
    }
    Ok(())
}

/// B with reference colours, A through the predicted map, A through the ground truth, A's error.
pub fn render_pair(pair: &Pair, map: &[usize], errors: &[f32], out: &Path, method: &str) -> anyhow::Result<()> {
    let b_ref = tm_viz::colors::reference_colors(&pair.b.points);
    let pred: Vec<Option<usize>> = map.iter().map(|&j| Some(j)).collect();
    let via_map = colors_through(&pair.b.points, &pred);
    let via_gt = colors_through(&pair.b.points, &pair.gt);
    let mut err = vec![f32::NAN; pair.a.len()];
    let mut k = 0;
    for (i, g) in pair.gt.iter().enumerate() {
        if g.is_some() {
            err[i] = errors[k];
            k += 1;
        }
    }
    let heat: Vec<[u8; 3]> = err.iter().map(|&e| if e.is_nan() { [160, 160, 160] } else { tm_viz::colors::error_color(e) }).collect();
    let shapes = [
        (&pair.b, Some(b_ref.as_slice()), "B (reference)".to_string()),
        (&pair.a, Some(via_map.as_slice()), format!("A via {method}")),
        (&pair.a, Some(via_gt.as_slice()), "A ground truth".to_string()),
        (&pair.a, Some(heat.as_slice()), "A error (0-0.25)".to_string()),
    ];
    let mut all = panels(&shapes, Camera::Front);
    all.extend(panels(&shapes, Camera::Back));
    Sheet { panels: all, columns: 4 }.save(out)?;
    Ok(())
}

/// Mean distance between the registrations of two reports (`registered/*.npy`, A onto B, in
/// B's units), over the points of the pairs both have; `None` when they share none.
fn registration_distance(first: &Path, other: &Path) -> Option<f32> {
    let entries = std::fs::read_dir(first.join("registered")).ok()?;
    let (mut total, mut count) = (0.0f64, 0usize);
    for entry in entries.flatten() {
        let (Ok(a), Ok(b)) = (tm_geom::io::read_shape(&entry.path()), tm_geom::io::read_shape(&other.join("registered").join(entry.file_name()))) else { continue };
        if a.points.len() != b.points.len() {
            continue;
        }
        total += a.points.iter().zip(&b.points).map(|(p, q)| tm_geom::mesh::dist_sq(p, q).sqrt() as f64).sum::<f64>();
        count += a.points.len();
    }
    (count > 0).then(|| (total / count as f64) as f32)
}

/// `transmatch compare`: one table and one plot over several reports.
pub fn compare(reports: &[PathBuf], output: &Path, json: bool) -> CmdResult {
    if reports.is_empty() {
        return Err(anyhow::anyhow!("give at least one report directory").into());
    }
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let mut series = Vec::new();
    let mut table = String::from("| report | method | set | pairs | refine | mean geodesic | Δ geodesic vs first | distance to first | Chamfer | Max EU | Mean EU | s/pair |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut aggs: Vec<Aggregate> = Vec::new();
    for r in reports {
        let path = r.join("metrics.json");
        let agg: Aggregate = serde_json::from_slice(&std::fs::read(&path).with_context(|| format!("{}: not an eval report", r.display()))?).with_context(|| format!("{}: malformed", path.display()))?;
        let errors: Vec<f32> = std::fs::read_to_string(r.join("errors.txt")).unwrap_or_default().lines().filter_map(|l| l.parse().ok()).collect();
        let label = format!("{} {}", agg.method, r.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
        // Against the first report (itself the reference: dashes).
        let (delta, distance) = match aggs.first() {
            None => ("—".to_string(), "—".to_string()),
            Some(first) => (
                format!("{:+.4}", agg.mean_geodesic_error - first.mean_geodesic_error),
                registration_distance(&reports[0], r).map_or("n/a".to_string(), |d| format!("{d:.4}")),
            ),
        };
        table.push_str(&format!("| {} | {} | {} | {} | {} | {:.4} | {} | {} | {:.4} | {:.4} | {:.4} | {:.3} |\n", r.display(), agg.method, agg.set, agg.pairs, agg.refine_steps, agg.mean_geodesic_error, delta, distance, agg.chamfer, agg.max_eu, agg.mean_eu, agg.seconds_per_pair));
        series.push(Series { label, errors });
        aggs.push(agg);
    }
    write_text(&output.join("compare.md"), &format!("# Comparison\n\n{table}\n![curves](curves.png)\n"))?;
    tm_viz::sheet::save_png(&plot(&series, 0.25, "cumulative geodesic error"), &output.join("curves.png"))?;
    if json {
        writeln!(std::io::stdout(), "{}", serde_json::to_string(&aggs)?)?;
    } else {
        print!("{table}");
    }
    Ok(())
}
