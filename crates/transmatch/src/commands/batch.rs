//! `transmatch batch register|match --pairs LIST -o DIR`: many pairs in one process, the network
//! loaded once and each target encoded once (its latents cached while its pairs run), outputs
//! written atomically, a preempted run resumed with `--skip-existing`, a share of a cluster run
//! taken with `--shard` (docs/cluster.md).
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;
use tm_geom::io;

use crate::cli::Globals;
use crate::commands::matching::{match_shapes, write_map};
use crate::commands::model::{registrar, ModelArgs};
use crate::commands::output::{print_json, JsonArg};
use crate::commands::progress::Progress;
use crate::commands::register::{register_shapes, Refinements};
use crate::commands::shard::ShardArgs;
use crate::commands::zoomout::ZoomOutArgs;
use crate::failure::CmdResult;

/// `transmatch batch`.
#[derive(clap::Args, Debug)]
pub struct BatchArgs {
    #[command(subcommand)]
    pub action: BatchAction,
}

/// What a batch runs on each pair.
#[derive(clap::Subcommand, Debug)]
pub enum BatchAction {
    /// Register each source onto its target (as `register`).
    Register(BatchRegisterArgs),
    /// Match each A to its B (as `match`).
    Match(BatchMatchArgs),
}

/// `batch register`: the common options and `--surface-fit`.
#[derive(clap::Args, Debug)]
pub struct BatchRegisterArgs {
    #[command(flatten)]
    pub common: BatchCommon,
    /// Fit each source's surface onto its target's after the registration (as `register
    /// --surface-fit`; both must be meshes).
    #[arg(long)]
    pub surface_fit: bool,
}

/// What each pair of a batch runs.
#[derive(Debug, Clone, Copy)]
enum Job {
    Register { surface_fit: bool },
    Match { one_way: bool },
}

impl Job {
    fn name(self) -> &'static str {
        match self {
            Job::Register { .. } => "register",
            Job::Match { .. } => "match",
        }
    }
}

/// `batch match`: the common options and `--one-way`.
#[derive(clap::Args, Debug)]
pub struct BatchMatchArgs {
    #[command(flatten)]
    pub common: BatchCommon,
    /// Register B onto A only (default: both ways, keep the better).
    #[arg(long)]
    pub one_way: bool,
}

/// Options of both batch commands.
#[derive(clap::Args, Debug)]
pub struct BatchCommon {
    /// The pairs: a CSV or TSV file of `source,target[,output]` rows (header row and `#`
    /// comments allowed); paths relative to the list's folder, outputs relative to DIR.
    #[arg(long, value_name = "LIST")]
    pub pairs: PathBuf,
    /// Output folder (created): registered shapes (default `SOURCE_on_TARGET.ply`) or maps
    /// (default `A_to_B.txt`), and `summary.json`.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Leave pairs whose output already exists (resuming a stopped run).
    #[arg(long)]
    pub skip_existing: bool,
    #[command(flatten)]
    pub shard: ShardArgs,
    #[command(flatten)]
    pub zoomout: ZoomOutArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// One row of a pair list, paths resolved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PairRow {
    /// Line of the list (1-based), for messages.
    pub line: usize,
    /// Source (register) or A (match).
    pub source: PathBuf,
    /// Target (register) or B (match).
    pub target: PathBuf,
    /// Output file.
    pub output: PathBuf,
}

/// Reads a pair list: rows of `source,target[,output]` separated by commas or tabs. Relative
/// inputs are taken from the list's folder, outputs from `out_dir`; a row without an output gets
/// `{source stem}{joiner}{target stem}.{extension}`.
///
/// # Errors
/// An unreadable list, a row with fewer than 2 or more than 3 fields, no rows, or two rows with
/// the same output.
pub fn read_pair_list(list: &Path, out_dir: &Path, joiner: &str, extension: &str) -> anyhow::Result<Vec<PairRow>> {
    let text = std::fs::read_to_string(list).with_context(|| format!("reading {}", list.display()))?;
    // A spreadsheet's export may begin with a byte-order mark.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let base = list.parent().unwrap_or(Path::new("."));
    let mut rows: Vec<PairRow> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let sep = if line.contains('\t') { '\t' } else { ',' };
        // Fields may be quoted, as spreadsheets write them.
        let fields: Vec<&str> = line.split(sep).map(|f| unquote(f.trim())).collect();
        // A header: the first row, when neither of its first two fields names a file with an
        // extension (every shape file has one), e.g. `source,target` or `a,b`.
        let named = |f: &str| Path::new(f).extension().is_some();
        if rows.is_empty() && (fields[0].eq_ignore_ascii_case("source") || !fields.iter().take(2).any(|f| named(f))) {
            continue;
        }
        if !(2..=3).contains(&fields.len()) || fields.iter().any(|f| f.is_empty()) {
            anyhow::bail!(
                "{} line {}: expected `source,target[,output]`, found {} field(s) in {line:?}",
                list.display(),
                k + 1,
                fields.len()
            );
        }
        let (source, target) = (base.join(fields[0]), base.join(fields[1]));
        let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let output = match fields.get(2) {
            Some(o) => out_dir.join(o),
            None => out_dir.join(format!("{}{joiner}{}.{extension}", stem(&source), stem(&target))),
        };
        rows.push(PairRow { line: k + 1, source, target, output });
    }
    if rows.is_empty() {
        anyhow::bail!("{}: no pairs (rows of source,target[,output])", list.display());
    }
    // Outputs compared as written paths with `.` and `..` resolved, so `x.ply` and `sub/../x.ply`
    // are one file.
    let mut outputs: Vec<(PathBuf, usize)> = rows.iter().map(|r| (lexical(&r.output), r.line)).collect();
    outputs.sort();
    if let Some(w) = outputs.windows(2).find(|w| w[0].0 == w[1].0) {
        anyhow::bail!(
            "{}: lines {} and {} both write {} (give one of them its own output column)",
            list.display(),
            w[0].1.min(w[1].1),
            w[0].1.max(w[1].1),
            w[0].0.display()
        );
    }
    // No output may replace an input (a pair's shapes, the list) or the run's summary.
    let mut inputs: Vec<PathBuf> = rows.iter().flat_map(|r| [lexical(&r.source), lexical(&r.target)]).collect();
    inputs.push(lexical(list));
    let canonical = |p: &Path| std::fs::canonicalize(p).ok();
    let canonical_inputs: Vec<PathBuf> = inputs.iter().filter_map(|p| canonical(p)).collect();
    let summary = lexical(&out_dir.join("summary.json"));
    for r in &rows {
        let out = lexical(&r.output);
        let replaces_input = inputs.contains(&out) || canonical(&out).is_some_and(|c| canonical_inputs.contains(&c));
        if replaces_input {
            anyhow::bail!(
                "{} line {}: the output {} is also an input; writing it would replace it (choose another output)",
                list.display(),
                r.line,
                r.output.display()
            );
        }
        let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if out == summary || (out.parent() == summary.parent() && name.starts_with("summary-") && name.ends_with(".json")) {
            anyhow::bail!(
                "{} line {}: the output {} is the run's summary file (choose another name)",
                list.display(),
                r.line,
                r.output.display()
            );
        }
    }
    Ok(rows)
}

/// A field without the double quotes around it (a quoted field's `""` stays as written).
fn unquote(field: &str) -> &str {
    field.strip_prefix('"').and_then(|f| f.strip_suffix('"')).map(str::trim).unwrap_or(field)
}

/// The path with `.` components dropped and each `..` taking away the component before it
/// (without touching the file system, so outputs not yet written compare too).
fn lexical(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// One pair's entry in `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PairEntry {
    /// Line of the list.
    pub line: usize,
    /// Source / A.
    pub source: String,
    /// Target / B.
    pub target: String,
    /// The output written.
    pub output: String,
    /// `done`, `skipped` (output already there), `failed`, or `pending` (not run yet: in the
    /// summary written before the first pair).
    pub status: &'static str,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Chamfer distance of the registration (target units).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chamfer: Option<f32>,
    /// Wall time of the pair.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
}

/// `summary.json` (and `--json`).
#[derive(Debug, Serialize)]
pub struct BatchSummary {
    /// `register` or `match`.
    pub command: &'static str,
    /// The shard this process ran, `I/N`.
    pub shard: String,
    /// Pairs of this shard.
    pub pairs: usize,
    /// Written now.
    pub done: usize,
    /// Left as they were (`--skip-existing`).
    pub skipped: usize,
    /// Failed (see their entries).
    pub failed: usize,
    /// Network time of the pairs done, seconds.
    pub seconds: f64,
    /// False while the run is going on (written before the first pair, so a killed run's
    /// summary says which pairs it had not finished).
    pub finished: bool,
    /// What made the outputs: the weights by fingerprint, the model and ZoomOut options, the
    /// job ([`crate::commands::model::run_settings`]); `--skip-existing` keeps only outputs of the
    /// same settings.
    pub settings: std::collections::BTreeMap<String, String>,
    /// One entry per pair, in list order.
    pub entries: Vec<PairEntry>,
}

/// What an earlier run's summary says: its settings (none for summaries written before they
/// were recorded) and the outputs it finished.
struct Earlier {
    settings: Option<std::collections::BTreeMap<String, String>>,
    finished: std::collections::HashSet<String>,
}

fn earlier_summary(path: &Path) -> Option<Earlier> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    let settings = v.get("settings").and_then(|s| serde_json::from_value(s.clone()).ok());
    let finished = v
        .get("entries")
        .and_then(|e| e.as_array())
        .map(|e| {
            e.iter()
                .filter(|e| matches!(e.get("status").and_then(|s| s.as_str()), Some("done" | "skipped")))
                .filter_map(|e| e.get("output").and_then(|o| o.as_str()).map(String::from))
                .collect()
        })
        .unwrap_or_default();
    Some(Earlier { settings, finished })
}

pub fn run(args: BatchArgs, g: &Globals) -> CmdResult {
    let (common, job) = match args.action {
        BatchAction::Register(r) => (r.common, Job::Register { surface_fit: r.surface_fit }),
        BatchAction::Match(m) => (m.common, Job::Match { one_way: m.one_way }),
    };
    let command = job.name();
    let (joiner, extension) = match job {
        Job::Register { .. } => ("_on_", "ply"),
        Job::Match { .. } => ("_to_", "txt"),
    };
    let shard = common.shard.resolve()?;
    let out_dir = common.output.as_path();
    let all = read_pair_list(&common.pairs, out_dir, joiner, extension)?;
    let rows: Vec<PairRow> = all.into_iter().enumerate().filter(|(i, _)| shard.takes(*i)).map(|(_, r)| r).collect();
    for r in &rows {
        if let Job::Register { .. } = job {
            io::Format::from_path(&r.output).with_context(|| format!("{} line {}", common.pairs.display(), r.line))?;
        } else {
            crate::commands::output::text_only(&r.output)?;
        }
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let registrar = registrar(&common.model, g)?;
    let mut settings = crate::commands::model::run_settings(tm_eval::report::MethodKind::TransMatch, &common.model, &common.zoomout);
    settings.insert("job".into(), format!("{job:?}"));
    let name = if shard.count == 1 { "summary.json".to_string() } else { format!("summary-{}-of-{}.json", shard.index, shard.count) };
    let summary_path = out_dir.join(name);
    // `--skip-existing` keeps an output only when the summary beside it says a run of these
    // settings finished it: not a file that a run killed half-way, or another model, left.
    let earlier = if common.skip_existing { earlier_summary(&summary_path) } else { None };
    if let Some(Earlier { settings: Some(before), .. }) = &earlier {
        if let Some(key) = before.keys().chain(settings.keys()).find(|k| before.get(*k) != settings.get(*k)) {
            return Err(anyhow::anyhow!(
                "{}: its outputs were made with other settings ({key} differs); --skip-existing would keep them: run without it to replace them, or into another folder",
                summary_path.display()
            )
            .into());
        }
    }
    let kept = |row: &PairRow| {
        row.output.is_file()
            && match &earlier {
                Some(Earlier { settings: Some(_), finished }) => finished.contains(&row.output.display().to_string()),
                _ => true,
            }
    };
    // Pairs that share a target run one after the other: its latents are encoded once.
    let order: Vec<usize> = {
        let mut o: Vec<usize> = (0..rows.len()).collect();
        o.sort_by(|&x, &y| rows[x].target.cmp(&rows[y].target));
        o
    };
    let mut entries: Vec<Option<PairEntry>> = (0..rows.len()).map(|_| None).collect();
    let mut progress = Progress::new(command, rows.len(), false);
    let entry = |i: usize, status, error, chamfer, seconds| {
        let row = &rows[i];
        PairEntry {
            line: row.line,
            source: row.source.display().to_string(),
            target: row.target.display().to_string(),
            output: row.output.display().to_string(),
            status,
            error,
            chamfer,
            seconds,
        }
    };
    let mut pending = Vec::new();
    for &i in &order {
        if common.skip_existing && kept(&rows[i]) {
            entries[i] = Some(entry(i, "skipped", None, None, None));
            progress.inc("skipped");
        } else {
            pending.push(i);
        }
    }
    // Before the first pair: a summary of this run that lists every pair still to do as pending.
    let started = BatchSummary {
        command,
        shard: shard.to_string(),
        pairs: rows.len(),
        done: 0,
        skipped: entries.iter().flatten().count(),
        failed: 0,
        seconds: 0.0,
        finished: false,
        settings: settings.clone(),
        entries: (0..rows.len()).map(|i| entries[i].clone().unwrap_or_else(|| entry(i, "pending", None, None, None))).collect(),
    };
    io::write_atomic(&summary_path, serde_json::to_string_pretty(&started).expect("a summary serialises").as_bytes())
        .with_context(|| format!("writing {}", summary_path.display()))?;
    let mut record = |i: usize, outcome: anyhow::Result<(f32, f64)>| {
        entries[i] = Some(match outcome {
            Ok((chamfer, seconds)) => entry(i, "done", None, Some(chamfer), Some(seconds)),
            Err(e) => {
                let message = format!("{e:#}");
                eprintln!("line {}: {message}", rows[i].line);
                entry(i, "failed", Some(message), None, None)
            }
        });
        progress.inc(&rows[i].output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
    };
    // On the CPU, runs of consecutive pairs (in target order, so each keeps its cache hits) go
    // side by side, one share of the threads each: most of the network's operations are too
    // small to split between threads (docs/method.md, "Refinement").
    let workers = rayon::current_num_threads().min(pending.len());
    let mut ran = false;
    if workers >= 2 && tm_model::cpu::is_flex(registrar.device()) {
        let (sender, receiver) = std::sync::mpsc::channel::<(usize, anyhow::Result<(f32, f64)>)>();
        let (registrar, rows, common) = (&registrar, &rows, &common);
        let jobs: Vec<_> = pending
            .chunks(pending.len().div_ceil(workers))
            .map(|run| {
                let sender = sender.clone();
                move || {
                    for &i in run {
                        // A closed channel only means the caller stopped listening.
                        let _ = sender.send((i, run_pair(registrar, &rows[i], job, common)));
                    }
                }
            })
            .collect();
        drop(sender);
        ran = tm_model::cpu::side_by_side(jobs, || receiver.iter().for_each(|(i, outcome)| record(i, outcome))).is_some();
    }
    if !ran {
        for &i in &pending {
            record(i, run_pair(&registrar, &rows[i], job, &common));
        }
    }
    progress.finish();
    let entries: Vec<PairEntry> = entries.into_iter().flatten().collect();
    let count = |s: &str| entries.iter().filter(|e| e.status == s).count();
    let summary = BatchSummary {
        command,
        shard: shard.to_string(),
        pairs: rows.len(),
        done: count("done"),
        skipped: count("skipped"),
        failed: count("failed"),
        seconds: entries.iter().filter_map(|e| e.seconds).sum(),
        finished: true,
        settings,
        entries,
    };
    io::write_atomic(&summary_path, serde_json::to_string_pretty(&summary).expect("a summary serialises").as_bytes())
        .with_context(|| format!("writing {}", summary_path.display()))?;
    if common.json.json {
        print_json(&summary)?;
    } else {
        eprintln!(
            "{command}: {} done, {} skipped, {} failed of {} pairs (shard {}) in {:.1} s -> {}",
            summary.done,
            summary.skipped,
            summary.failed,
            summary.pairs,
            summary.shard,
            summary.seconds,
            summary_path.display()
        );
    }
    if summary.failed > 0 {
        return Err(anyhow::anyhow!(
            "{} of {} pairs failed (their reasons are in {})",
            summary.failed,
            summary.pairs,
            summary_path.display()
        )
        .into());
    }
    Ok(())
}

/// Runs one pair and writes its output: its Chamfer distance and seconds.
fn run_pair(registrar: &tm_pipeline::Registrar, row: &PairRow, job: Job, common: &BatchCommon) -> anyhow::Result<(f32, f64)> {
    let source = io::read_shape(&row.source)?;
    let target = io::read_shape(&row.target)?;
    if let Some(parent) = row.output.parent() {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    match job {
        Job::Register { surface_fit } => {
            let (out, report) = register_shapes(
                registrar,
                (&source, &row.source),
                (&target, &row.target),
                Refinements { zoomout: common.zoomout.options(), surface_fit },
                common.model.refine,
                &mut |_, _| {},
            )?;
            io::write_shape(&row.output, &out).with_context(|| format!("writing {}", row.output.display()))?;
            Ok((report.chamfer, report.seconds))
        }
        Job::Match { one_way } => {
            let (map, report) = match_shapes(registrar, (&source, &row.source), (&target, &row.target), one_way, common.zoomout.options())?;
            write_map(&row.output, &map)?;
            Ok((report.chamfer, report.seconds))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_lists_in_csv_and_tsv() {
        let dir = tempfile::tempdir().unwrap();
        let list = dir.path().join("pairs.csv");
        std::fs::write(&list, "source,target,output\n# a comment\na.ply, t.ply\nsub/b.off\tt.ply\tout/b.ply\n\n").unwrap();
        let rows = read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            rows[0],
            PairRow {
                line: 3,
                source: dir.path().join("a.ply"),
                target: dir.path().join("t.ply"),
                output: PathBuf::from("res/a_on_t.ply")
            }
        );
        assert_eq!(rows[1].source, dir.path().join("sub/b.off"));
        assert_eq!(rows[1].output, PathBuf::from("res/out/b.ply"));
        std::fs::write(&list, "a.ply\n").unwrap();
        let e = read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("source,target"), "{e}");
        std::fs::write(&list, "a.ply,t.ply\nx/a.ply,t.ply\n").unwrap();
        let e = read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap_err().to_string();
        assert!(e.contains("lines 1 and 2 both write"), "{e}");
        std::fs::write(&list, "# nothing\n").unwrap();
        assert!(read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap_err().to_string().contains("no pairs"));
        // A byte-order mark, quoted fields and an `a,b` header, as spreadsheets write them.
        std::fs::write(&list, "\u{feff}a,b\n\"a.ply\",\"t.ply\"\n").unwrap();
        let rows = read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].source, dir.path().join("a.ply"));
        // `x.ply` and `sub/../x.ply` are one output.
        std::fs::write(&list, "a.ply,t.ply,x.ply\nb.ply,t.ply,sub/../x.ply\n").unwrap();
        let e = read_pair_list(&list, Path::new("res"), "_on_", "ply").unwrap_err().to_string();
        assert!(e.contains("lines 1 and 2 both write"), "{e}");
        // An output that is an input, or the summary, is refused.
        let out_dir = dir.path().join("out");
        std::fs::write(&list, "a.ply,t.ply,../t.ply\n").unwrap();
        let e = read_pair_list(&list, &out_dir, "_on_", "ply").unwrap_err().to_string();
        assert!(e.contains("also an input"), "{e}");
        std::fs::write(&list, "a.ply,t.ply,../pairs.csv\n").unwrap();
        assert!(read_pair_list(&list, &out_dir, "_on_", "ply").unwrap_err().to_string().contains("also an input"));
        std::fs::write(&list, "a.ply,t.ply,summary.json\n").unwrap();
        let e = read_pair_list(&list, &out_dir, "_on_", "txt").unwrap_err().to_string();
        assert!(e.contains("summary"), "{e}");
    }
}
