//! `transmatch bench`: timings of the hot paths (docs/cli.md names), median of several runs.
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_geom::geodesic::Graph;
use tm_geom::{fixtures, Mesh, Point};
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor};
use tm_model::TransMatchConfig;

use crate::cli::Globals;
use crate::device::{backend_name, select_device};
use crate::failure::CmdResult;

/// Resets the kernel's peak-RSS counter of this process (Linux), so each figure gets its own.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident set size since the last reset, in bytes (Linux `VmHWM`).
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kb| kb * 1024)
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Median wall time of `reps` runs of `f` (after `prepare`, untimed).
fn median<T>(reps: usize, mut prepare: impl FnMut() -> T, mut f: impl FnMut(T)) -> f64 {
    let mut times: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let input = prepare();
            let t = Instant::now();
            f(input);
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// A closed ~7 000-vertex torus mesh (100 × 70), a body-sized stand-in until bodies ship.
fn torus_mesh(nu: usize, nv: usize) -> Mesh {
    let (big, small) = (0.6f32, 0.2f32);
    let mut points = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            let (u, v) = (i as f32 / nu as f32 * std::f32::consts::TAU, j as f32 / nv as f32 * std::f32::consts::TAU);
            points.push([(big + small * v.cos()) * u.cos(), small * v.sin(), (big + small * v.cos()) * u.sin()]);
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
    let mut faces = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh { points, faces, ..Default::default() }
}

/// Records one timing row (name, seconds) into the table.
type Record<'a> = dyn FnMut(&str, f64, &mut BTreeMap<String, f64>) + 'a;

/// The surface-attention operation alone, 4 heads of 16 (the paper's decoder self-attention):
/// the fused kernel's forward and backward at 6 890 points, with GFLOP/s against this machine's
/// measured FMA peak (on the default path, then rows `…_avx2` for the other fused instruction
/// sets this CPU runs), and fused against Burn's composite attention (forward + backward, autodiff)
/// at 1 000 and 6 890 points.
fn attention_rows(
    wanted: &dyn Fn(&str) -> bool,
    reps: usize,
    timings: &mut BTreeMap<String, f64>,
    notes: &mut BTreeMap<String, String>,
    record: &mut Record<'_>,
) {
    use burn::prelude::*;
    use tm_attention::kernel::{self, AttentionShape, STATS_PER_ROW};
    let path = kernel::kernel_path(16);
    // The default path, then the other fused instruction sets this CPU runs (rows `…_avx2`).
    let mut paths = vec![path];
    paths.extend(kernel::KernelPath::ALL.into_iter().filter(|&p| p != path && p != kernel::KernelPath::Portable && p.runs_here(16)));
    let peaks: Vec<Option<f64>> = paths.iter().map(|&p| kernel::fma_peak_gflops(p)).collect();
    for (name, n) in [("attention_1k", 1000usize), ("attention_7k", 6890)] {
        if !wanted(name) {
            continue;
        }
        let s = AttentionShape { batch: 1, heads: 4, n_query: n, n_key: n, d_head: 16 };
        let w = s.width();
        let wave = |k: usize, f: f32| (0..n * w).map(|i| ((i * k) % 2003) as f32 / 1001.5 * f - f).collect::<Vec<f32>>();
        let (q, k, v, d_out) = (wave(7919, 1.5), wave(104_729, 1.5), wave(1_299_709, 1.0), wave(15_485_863, 1.0));
        let la: Vec<f32> = (0..n).map(|i| -8.0 + (i % 17) as f32 / 17.0).collect();
        let mut out = vec![0.0; n * w];
        let mut stats = vec![0.0; STATS_PER_ROW * 4 * n];
        for (i, (&p, &peak)) in paths.iter().zip(&peaks).enumerate() {
            let row = if i == 0 { name.to_string() } else { format!("{name}_{}", p.name()) };
            let fwd = median(reps, || (), |_| kernel::forward_on(p, s, &q, &k, &v, Some(&la), 0.25, &mut out, Some(&mut stats)));
            let bwd = median(reps, || (), |_| drop(kernel::backward_on(p, s, &q, &k, &v, Some(&la), 0.25, &out, &stats, &d_out)));
            record(&row, fwd, timings);
            record(&format!("{row}_backward"), bwd, timings);
            let (gf, gb) = (s.forward_flops() / fwd / 1e9, s.backward_flops() / bwd / 1e9);
            let of_peak = |g: f64| peak.map_or(String::new(), |pk| format!(" ({:.0} % of its peak)", 100.0 * g / pk));
            notes.insert(
                row,
                format!(
                    "fused kernel ({}), 1 × 4 heads × {n}² × d 16: forward {gf:.1} GFLOP/s{}, backward {gb:.1} GFLOP/s{}",
                    p.name(),
                    of_peak(gf),
                    of_peak(gb)
                ),
            );
        }
        // Inference passes (no statistics kept) on the default path and, where the CPU has
        // AVX-512 BF16 (and AMX tiles), with the opt-in bf16 value products.
        let mut inference = vec![(format!("{name}_inference"), path)];
        for (suffix, bf16) in [("bf16", kernel::KernelPath::Avx512Bf16), ("amx", kernel::KernelPath::Amx)] {
            if bf16.runs_here(16) && path != bf16 {
                inference.push((format!("{name}_inference_{suffix}"), bf16));
            }
        }
        for (row, p) in inference {
            let t = median(reps, || (), |_| kernel::forward_on(p, s, &q, &k, &v, Some(&la), 0.25, &mut out, None));
            record(&row, t, timings);
            let g = s.forward_flops() / t / 1e9;
            let of_peak = peaks[0].map_or(String::new(), |pk| format!(" ({:.0} % of the {} peak)", 100.0 * g / pk, paths[0].name()));
            notes.insert(row, format!("inference forward pass ({}), no statistics kept: {g:.1} GFLOP/s{of_peak}", p.name()));
        }
        // Fused against composite, the way training and refinement call it (autodiff on).
        let device = Device::flex().autodiff();
        let t = |x: &[f32]| Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, n, w]), &device).require_grad();
        let (tq, tk, tv, tw) = (t(&q), t(&k), t(&v), t(&d_out));
        let la_t = Tensor::<2>::from_data(TensorData::new(la.clone(), [1, n]), &device);
        let step = |fused: bool| {
            let attend = if fused { tm_attention::surface_attention } else { tm_attention::composite_surface_attention_rows };
            let out = attend(tq.clone(), tk.clone(), tv.clone(), Some(la_t.clone()), 4);
            let grads = (out * tw.clone()).sum().backward();
            drop(tq.grad(&grads));
        };
        let fused = median(reps, || (), |_| step(true));
        let composite = median(reps.min(3), || (), |_| step(false));
        record(&format!("{name}_train_fused"), fused, timings);
        record(&format!("{name}_train_composite"), composite, timings);
        notes.insert(format!("{name}_train"), format!("forward + backward through Burn autodiff: fused {fused:.4} s, composite (Burn attention, autodiff fallback) {composite:.4} s, {:.1}× faster", composite / fused));
    }
    let peaks: Vec<String> =
        paths.iter().zip(&peaks).filter_map(|(p, pk)| pk.map(|pk| format!("{pk:.0} GFLOP/s with {}", p.name()))).collect();
    if !peaks.is_empty() {
        notes.insert(
            "fma_peak".into(),
            format!("measured f32 FMA throughput of this machine ({} threads): {}", rayon::current_num_threads(), peaks.join(", ")),
        );
    }
}

/// A body-sized cloud: points on a 0.5 × 1.7 × 0.3 ellipsoid, in model units.
fn body_like(n: usize, seed: u64) -> Vec<Point> {
    fixtures::sphere(n, seed).into_iter().map(|p| [p[0] * 0.25, p[1] * 0.85, p[2] * 0.15]).collect()
}

/// The whole default `match --zoomout` (orientation search, both registrations, the consistent
/// map, the landmarks, ZoomOut, the matched ends and the surface fit) of the demo's full-resolution
/// body (12 272 vertices) and a copy of it turned 70° and twisted along its height (the identity is
/// the right map), with the shipped default model, as row `name`; with `vertices`, each of the
/// two remeshed on its own to about that many; its stages in the note.
#[allow(clippy::too_many_arguments)]
fn match_zoomout_row(
    name: &str,
    vertices: Option<usize>,
    g: &Globals,
    reps: usize,
    notes: &mut BTreeMap<String, String>,
    record: &mut Record<'_>,
    timings: &mut BTreeMap<String, f64>,
    json: bool,
) -> anyhow::Result<()> {
    #[derive(clap::Parser)]
    struct Defaults {
        #[command(flatten)]
        model: crate::commands::model::ModelArgs,
    }
    let body_path = crate::commands::model::shipped_file("TRANSMATCH_DEMO_BODY", "models/demo/B_full.ply");
    let model = <Defaults as clap::Parser>::parse_from(["bench"]).model;
    // A fresh registrar for every run: nothing of the last run's caches is reused.
    let fresh = || crate::commands::model::registrar(&model, g);
    let (Ok(body), Ok(_)) = (tm_geom::io::read_shape(&body_path), fresh()) else {
        notes.insert(name.into(), format!("skipped: needs {} and the shipped default model", body_path.display()));
        return Ok(());
    };
    let (lo, hi) = (0..body.len()).fold((f32::MAX, f32::MIN), |(l, h), i| (l.min(body.points[i][1]), h.max(body.points[i][1])));
    let twisted = tm_geom::Mesh {
        points: body
            .points
            .iter()
            .map(|p| {
                let a = 70f32.to_radians() + 0.5 * (p[1] - lo) / (hi - lo).max(1e-6);
                [a.cos() * p[0] + a.sin() * p[2], p[1], -a.sin() * p[0] + a.cos() * p[2]]
            })
            .collect(),
        ..body.clone()
    };
    // At `vertices`, each of the two remeshed on its own (two meshings, as two scans have);
    // `ids` are the body vertices each mesh kept.
    let remeshed = |m: &tm_geom::Mesh| match vertices {
        Some(n) => {
            let (keep, faces) = tm_data::dataset::remesh(&m.points, &m.faces, n);
            (tm_geom::Mesh { points: keep.iter().map(|&v| m.points[v as usize]).collect(), faces, ..Default::default() }, keep)
        }
        None => (m.clone(), (0..m.len() as u32).collect()),
    };
    let ((a, a_ids), (b, b_ids)) = (remeshed(&body), remeshed(&twisted));
    let (path_a, path_b) = (Path::new("body"), Path::new("twisted"));
    let opts = tm_spectral::ZoomOutOptions::default();
    let mut stages = Vec::new();
    let mut right = 0.0;
    let t = median(
        reps,
        || {
            let r = fresh().expect("loaded once already");
            tm_geom::profile::take();
            r
        },
        |registrar| {
            let (map, _) = crate::commands::matching::match_shapes(&registrar, (&a, path_a), (&b, path_b), false, Some(opts))
                .expect("the demo body matches its twisted copy");
            stages = tm_geom::profile::take();
            let at = |ids: &[u32], i: usize| body.points[ids[i] as usize];
            let off: f32 = map.iter().enumerate().map(|(i, &j)| tm_geom::mesh::dist_sq(&at(&a_ids, i), &at(&b_ids, j)).sqrt()).sum();
            right = off / map.len() as f32;
        },
    );
    record(name, t, timings);
    let profile: Vec<String> = stages.iter().map(|(s, t)| format!("{s} {t:.2} s")).collect();
    let meshes = match vertices {
        Some(_) => format!("each remeshed on its own ({} and {} vertices)", a.len(), b.len()),
        None => format!("{} vertices", a.len()),
    };
    let note = format!(
        "match --zoomout of the demo body and a copy turned 70° and twisted, {meshes}, shipped model; \
         the map is {right:.4} m from the identity on average; stages: {}",
        profile.join(", ")
    );
    if !json {
        eprintln!("  {note}");
    }
    notes.insert(name.into(), note);
    Ok(())
}

/// A 12 320-vertex torus, a twisted copy of it (a different embedding, same connectivity) and a
/// map between them off by a few rings.
fn twisted_torus_pair() -> (tm_geom::Mesh, tm_geom::Mesh, Vec<usize>) {
    let mesh = torus_mesh(140, 88);
    let twisted =
        tm_geom::Mesh { points: mesh.points.iter().map(|p| [p[0] * (1.0 + 0.2 * p[2]), p[1], p[2] * 0.8]).collect(), ..mesh.clone() };
    let index = tm_geom::spatial::PointIndex::new(&twisted.points);
    let start = twisted.points.iter().enumerate().map(|(i, p)| index.k_nearest(p, 8)[i % 8].0).collect();
    (mesh, twisted, start)
}

/// Every figure `bench` can measure, in the order it runs them.
pub const FIGURES: [&str; 22] = [
    "match_zoomout_12k",
    "match_zoomout_7k",
    "area_200k",
    "nn_200k",
    "ply_read_1m",
    "dijkstra_7k_1k",
    "eigen_7k_100",
    "zoomout_12k",
    "surface_fit_12k",
    "eigen_100k_100",
    "attention_1k",
    "attention_7k",
    "forward_1k",
    "forward_7k",
    "forward_20k",
    "forward_50k",
    "refine_1k",
    "refine_pair_1k",
    "train_step",
    "forward_200k",
    "forward_200k_chunked",
    "forward_200k_exact",
];

/// What `bench --json` prints.
#[derive(Debug, serde::Serialize)]
pub struct BenchReport {
    /// Cores of the machine.
    pub cores: usize,
    /// Threads used.
    pub threads: usize,
    /// The backend (`--device`).
    pub backend: &'static str,
    /// The CPU model.
    pub machine: String,
    /// Median seconds per figure.
    pub timings: BTreeMap<String, f64>,
    /// Peak resident memory per figure, where the OS reports it.
    pub peak_rss_bytes: BTreeMap<String, u64>,
    /// What each figure measures.
    pub notes: BTreeMap<String, String>,
}

/// `transmatch bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Skip forward_200k and shorten repetitions.
    #[arg(long)]
    pub quick: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Only these figures (names as printed).
    #[arg(long, num_args = 1..)]
    pub only: Vec<String>,
}

pub fn run(args: BenchArgs, g: &Globals) -> CmdResult {
    let BenchArgs { quick, json, only } = args;
    let (device_kind, seed) = (g.device(), g.seed());
    let device = select_device(device_kind)?;
    if let Some(bad) = only.iter().find(|o| !FIGURES.contains(&o.as_str())) {
        return Err(anyhow::anyhow!("--only {bad}: no such figure (figures: {})", FIGURES.join(", ")).into());
    }
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| o == name);
    let reps = if quick { 3 } else { 5 };
    let mut timings: BTreeMap<String, f64> = BTreeMap::new();
    let mut rss: BTreeMap<String, u64> = BTreeMap::new();
    let mut notes: BTreeMap<String, String> = BTreeMap::new();
    let mut record = |name: &str, secs: f64, timings: &mut BTreeMap<String, f64>| {
        timings.insert(name.to_string(), secs);
        if let Some(r) = peak_rss() {
            rss.insert(name.to_string(), r);
        }
        if !json {
            eprintln!("{name:<28} {secs:>10.4} s");
        }
    };
    let big = || fixtures::random_cube(200_000, seed);
    for (name, vertices) in [("match_zoomout_12k", None), ("match_zoomout_7k", Some(6890))] {
        if wanted(name) {
            match_zoomout_row(
                name,
                vertices,
                g,
                reps.min(3),
                &mut notes,
                &mut |name, t, timings| record(name, t, timings),
                &mut timings,
                json,
            )?;
        }
    }
    if wanted("area_200k") {
        let cloud = big();
        reset_peak_rss();
        let t = median(reps, || (), |_| drop(estimate_areas(&cloud, AREA_RADIUS)));
        record("area_200k", t, &mut timings);
        notes.insert("area_200k".into(), "uniform unit cube, r = 0.05 (≈ 26 neighbours each)".into());
    }
    if wanted("nn_200k") {
        let (a, b) = (big(), fixtures::random_cube(200_000, seed + 1));
        reset_peak_rss();
        let t = median(reps, || (), |_| drop(tm_geom::spatial::nearest_map(&a, &b)));
        record("nn_200k", t, &mut timings);
        notes.insert("nn_200k".into(), "kd-tree build on B included".into());
    }
    if wanted("ply_read_1m") {
        let dir = std::env::temp_dir().join(format!("transmatch-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("cloud.ply");
        let mesh = Mesh::from_points(fixtures::random_cube(1_000_000, seed));
        tm_geom::io::write_shape(&path, &mesh)?;
        reset_peak_rss();
        let t = median(reps, || (), |_| drop(tm_geom::io::read_shape(&path).expect("bench file reads")));
        record("ply_read_1m", t, &mut timings);
        let _ = std::fs::remove_dir_all(&dir);
    }
    if wanted("dijkstra_7k_1k") {
        let mesh = torus_mesh(100, 70);
        let graph = Graph::from_mesh(&mesh)?;
        let sources: Vec<usize> = (0..1000).map(|i| i * 7).collect();
        reset_peak_rss();
        let t = median(reps, || (), |_| drop(graph.distances_from(&sources)));
        record("dijkstra_7k_1k", t, &mut timings);
        notes.insert("dijkstra_7k_1k".into(), "7 000-vertex torus mesh (stand-in for a body mesh), 1 000 sources".into());
    }
    if wanted("eigen_7k_100") {
        let mesh = torus_mesh(100, 70);
        let lap = tm_geom::laplacian::cotan_laplacian(&mesh.points, &mesh.faces)?;
        reset_peak_rss();
        let t = median(reps.min(3), || (), |_| drop(tm_spectral::eigenbasis(&lap, 100)));
        record("eigen_7k_100", t, &mut timings);
        notes.insert("eigen_7k_100".into(), "first 100 eigenpairs of the cotangent Laplacian, 7 000-vertex torus".into());
    }
    if wanted("zoomout_12k") {
        // Refined 40 → 100 eigenfunctions in steps of 5, both eigenbases included.
        let (mesh, twisted, start) = twisted_torus_pair();
        reset_peak_rss();
        let t =
            median(reps.min(3), || (), |_| drop(tm_spectral::refine_map(&mesh, &twisted, &start, &tm_spectral::ZoomOutOptions::default())));
        record("zoomout_12k", t, &mut timings);
        notes.insert(
            "zoomout_12k".into(),
            format!(
                "ZoomOut 40 → 100 (step 5, rounds on {} samples) on a 12 320-vertex torus pair, both eigenbases included",
                tm_spectral::zoomout::DEFAULT_SAMPLES
            ),
        );
    }
    if wanted("surface_fit_12k") {
        // The ends matched, then the surface fit.
        let (mesh, twisted, start) = twisted_torus_pair();
        let ones = vec![1.0; start.len()];
        reset_peak_rss();
        let t = median(
            reps.min(3),
            || (),
            |_| {
                let ends = tm_spectral::extremities::match_ends(&mesh, &twisted, &start).unwrap_or_default();
                drop(tm_spectral::deform::deform_map(&mesh, &twisted, &start, &ones, None, &ends, &Default::default()))
            },
        );
        record("surface_fit_12k", t, &mut timings);
        notes.insert(
            "surface_fit_12k".into(),
            "ends matched, then the as-rigid-as-possible surface fit (10 rounds) on the 12 320-vertex torus pair".into(),
        );
    }
    if wanted("eigen_100k_100") {
        let mesh = torus_mesh(400, 250);
        let lap = tm_geom::laplacian::cotan_laplacian(&mesh.points, &mesh.faces)?;
        reset_peak_rss();
        let t = median(1, || (), |_| drop(tm_spectral::eigenbasis(&lap, 100)));
        record("eigen_100k_100", t, &mut timings);
        notes.insert("eigen_100k_100".into(), "first 100 eigenpairs of the cotangent Laplacian, 100 000-vertex torus".into());
    }
    if wanted("attention_7k") || wanted("attention_1k") {
        attention_rows(&wanted, reps, &mut timings, &mut notes, &mut |name, t, timings| record(name, t, timings));
    }
    let config = TransMatchConfig::paper();
    device.seed(seed);
    let model = config.init(&device);
    let forward = |n: usize| {
        let source = body_like(n, seed);
        let target = body_like(n, seed + 1);
        let (model, device) = (&model, &device);
        move || {
            let (sa, ta) = (estimate_areas(&source, AREA_RADIUS), estimate_areas(&target, AREA_RADIUS));
            let out = model.register(
                points_to_tensor(&source, device),
                Some(log_areas_to_tensor(&sa, device)),
                points_to_tensor(&target, device),
                Some(log_areas_to_tensor(&ta, device)),
            );
            let _ = out.into_data();
        }
    };
    for (name, n) in [("forward_1k", 1000usize), ("forward_7k", 6890), ("forward_20k", 20_000), ("forward_50k", 50_000)] {
        if wanted(name) && !(quick && n > 20_000) {
            let f = forward(n);
            if n <= 20_000 {
                f(); // warm-up
            }
            reset_peak_rss();
            let t = median(
                if n > 10_000 {
                    1
                } else if n > 5000 {
                    3
                } else {
                    reps
                },
                || (),
                |_| f(),
            );
            record(name, t, &mut timings);
        }
    }
    notes.insert(
        "forward".into(),
        "paper configuration, random weights, batch 1, areas included, exact surface attention (no chunking)".into(),
    );
    if wanted("refine_1k") {
        let source = body_like(1000, seed);
        let target = body_like(1000, seed + 1);
        let areas = estimate_areas(&source, AREA_RADIUS);
        let ta = estimate_areas(&target, AREA_RADIUS);
        let latents = model.encode(points_to_tensor(&target, &device), Some(log_areas_to_tensor(&ta, &device)));
        let steps = if quick { 10 } else { 100 };
        let options = tm_pipeline::RefineOptions { steps, seed, ..Default::default() };
        reset_peak_rss();
        let t = median(
            if quick { 1 } else { 3 },
            || latents.clone(),
            |l| drop(tm_pipeline::refine_latents(&model, &source, Some(&areas), &target, l, &options, &mut |_, _| {})),
        );
        let t = t * 100.0 / steps as f64;
        record("refine_1k", t, &mut timings);
        notes.insert("refine_1k".into(), if quick { "10 steps timed, scaled to 100".into() } else { "100 steps".into() });
    }
    if wanted("refine_pair_1k") {
        // What `--refine 40` does to a pair by default: both directions together, the fast rule.
        let a = body_like(1000, seed + 2);
        let b = body_like(1000, seed + 3);
        let (area_a, area_b) = (estimate_areas(&a, AREA_RADIUS), estimate_areas(&b, AREA_RADIUS));
        let encode = |p: &[Point], w: &[f32]| model.encode(points_to_tensor(p, &device), Some(log_areas_to_tensor(w, &device)));
        let (latents_a, latents_b) = (encode(&a, &area_a), encode(&b, &area_b));
        let options = tm_pipeline::RefineOptions { seed, ..tm_pipeline::RefineOptions::fast(tm_pipeline::refine::FAST_STEPS) };
        let t = median(
            if quick { 1 } else { 3 },
            || (latents_a.clone(), latents_b.clone()),
            |(la, lb)| {
                let problems = vec![
                    tm_pipeline::RefineProblem { source: &a, source_areas: Some(&area_a), target: &b, latents: lb },
                    tm_pipeline::RefineProblem { source: &b, source_areas: Some(&area_b), target: &a, latents: la },
                ];
                drop(tm_pipeline::refine_latents_batch(&model, problems, &options, &mut |_, _| {}))
            },
        );
        record("refine_pair_1k", t, &mut timings);
        notes.insert(
            "refine_pair_1k".into(),
            format!(
                "both directions of a 1 000-point pair together (side by side with 2+ threads), the fast rule: {} steps, cosine from {}, {} points a step, tear guard",
                tm_pipeline::refine::FAST_STEPS,
                tm_pipeline::refine::FAST_LR,
                tm_pipeline::refine::FAST_SUBSET
            ),
        );
    }
    if wanted("train_step") {
        // Paper configuration, batch 16 = 8 pairs × 1000 points: forward + backward + Adam.
        use burn::module::Module;
        use burn::optim::AdamConfig;
        let ad = device.clone().autodiff();
        let mut train_model = model.clone().to_device(&ad).train();
        let mut optim = AdamConfig::new().with_epsilon(tm_train::config::PAPER_EPS).init();
        let batch: Vec<tm_train::data::PreparedPair> = (0..tm_train::config::PAPER_BATCH / 2)
            .map(|k| {
                let t = body_like(1000, seed + 10 + k as u64);
                let s = body_like(1000, seed + 100 + k as u64);
                tm_train::data::normalise_pair(&t, &s, Some(&t)).expect("bench clouds are valid")
            })
            .collect();
        // `split`: the training loop's step (pairs split between the threads); otherwise the
        // whole batch through all threads at once, for comparison.
        let mut step = |split: bool| {
            let kind = tm_train::config::LossKind::Supervised;
            let grads = if split {
                tm_train::trainer::batch_gradients(&train_model, &batch, kind, 1.0, 0.0, &ad).1
            } else {
                let loss = tm_train::trainer::batch_loss(&train_model, &batch, kind, 1.0, 0.0, &ad);
                burn::optim::GradientsParams::from_grads(loss.backward(), &train_model)
            };
            train_model = optim.step(1e-4, train_model.clone(), grads);
        };
        step(true); // warm-up
        reset_peak_rss();
        let t = median(if quick { 1 } else { 3 }, || (), |_| step(true));
        record("train_step", t, &mut timings);
        let whole = median(if quick { 1 } else { 3 }, || (), |_| step(false));
        record("train_step_one_batch", whole, &mut timings);
        notes.insert(
            "train_step".into(),
            format!(
                "paper configuration, batch 16 (8 pairs) × 1000 points, supervised loss, Adam, pairs split between the threads: {:.2} pairs/s; the whole batch on all threads at once (train_step_one_batch): {:.2} pairs/s",
                8.0 / t,
                8.0 / whole
            ),
        );
    }
    use tm_pipeline::Decoding;
    let large =
        [("forward_200k", Decoding::default()), ("forward_200k_chunked", Decoding::Chunked), ("forward_200k_exact", Decoding::Exact)];
    if !quick && large.iter().any(|(name, _)| wanted(name)) {
        let n = 200_000;
        let source = body_like(n, seed);
        let target = body_like(n, seed + 1);
        for (name, decoding) in large {
            if !wanted(name) {
                continue;
            }
            let registrar = tm_pipeline::Registrar::new(
                model.clone(),
                device.clone(),
                tm_pipeline::RegistrarOptions { normalize: false, seed, decoding, ..Default::default() },
            );
            reset_peak_rss();
            let t = median(1, || (), |_| drop(registrar.register(&source, &target).expect("bench clouds are valid")));
            record(name, t, &mut timings);
            let how = match decoding {
                Decoding::Exact => "exact: every source point attends to all 200 000 (fused streaming kernel)".to_string(),
                Decoding::Chunked => format!(
                    "chunked: random source chunks of at most {} points share the latents (the authors' method)",
                    tm_pipeline::registrar::DEFAULT_CHUNK
                ),
                Decoding::Anchored { anchors } => {
                    format!("anchored (the default): every source point attends to {anchors} source points spread over it")
                }
            };
            notes.insert(name.into(), format!("{how}; areas, encoder over the 200 000 target points and Chamfer included"));
        }
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let threads = rayon::current_num_threads();
    if json {
        crate::commands::output::print_json(&BenchReport {
            cores,
            threads,
            backend: backend_name(device_kind),
            machine: cpu_model(),
            timings,
            peak_rss_bytes: rss,
            notes,
        })?;
    } else {
        eprintln!("{} cores, {threads} threads, backend {}, {}", cores, backend_name(device_kind), cpu_model());
    }
    Ok(())
}
