//! `transmatch data preview`: a contact sheet of generated bodies.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tm_data::dataset::{Bodies, Draw, PoseWeights};
use tm_viz::render::{fit_frame, render, Camera, View};
use tm_viz::{Panel, Sheet};

use crate::commands::data::{load_generator, GeneratorKind};
use crate::failure::CmdResult;

/// `transmatch data preview`.
#[derive(clap::Args, Debug)]
pub struct PreviewArgs {
    /// A directory written by `data generate`.
    pub dir: PathBuf,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Bodies to show.
    #[arg(long, default_value_t = 12)]
    pub count: usize,
    /// Asset directory (training sets are re-posed as meshes from their parameters).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

pub fn run(args: PreviewArgs) -> CmdResult {
    preview(&args.dir, &args.output, args.count, args.assets.as_deref())
}

/// Shapes to show: re-posed meshes for a training set, the A shapes of a pair set.
fn preview_shapes(dir: &Path, count: usize, assets_dir: Option<&Path>) -> anyhow::Result<Vec<(String, tm_geom::Mesh)>> {
    let meta_path = dir.join("meta.json");
    if meta_path.exists() {
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&meta_path)?).with_context(|| format!("{}: not JSON", meta_path.display()))?;
        let kind = GeneratorKind::from_name(meta["generator"].as_str().unwrap_or_default());
        let gen = load_generator(kind, assets_dir)?;
        let max_yaw = meta["max_yaw"].as_f64().unwrap_or(0.0);
        // Sets written before the wide distribution have no `bodies` field: classic.
        let bodies: Bodies = serde_json::from_value(meta["bodies"].clone()).unwrap_or(Bodies::Classic);
        // Sets generated with `--pose-weight` are redrawn from the same weighted mixture.
        let weights: PoseWeights = serde_json::from_value(meta["pose_weights"].clone()).unwrap_or_default();
        let mixture = weights.mixture(bodies)?;
        let draw = Draw { poses: mixture.as_deref(), ..Draw::new(bodies, max_yaw) };
        let params = std::fs::read_to_string(dir.join("params.jsonl")).with_context(|| format!("{}: no params.jsonl", dir.display()))?;
        let mut out = Vec::new();
        for line in params.lines().take(count) {
            let p: serde_json::Value = serde_json::from_str(line)?;
            let (id, pose) = (p["identity"].as_u64().unwrap_or(0), p["pose"].as_u64().unwrap_or(0));
            let s = gen.body(id, pose, &draw)?;
            let family = p["pose_params"]["family"].as_str().unwrap_or("").to_string();
            out.push((family, tm_geom::Mesh { points: s.vertices, faces: gen.faces().to_vec(), ..Default::default() }));
        }
        return Ok(out);
    }
    let mut subdirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("A.off").exists())
        .collect();
    subdirs.sort();
    if subdirs.is_empty() {
        bail!("{}: neither a training set (meta.json) nor a pair set (NNN/A.off)", dir.display());
    }
    let mut out = Vec::new();
    for d in subdirs.iter().take(count) {
        let name = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        out.push((name, tm_geom::io::read_shape(&d.join("A.off"))?));
    }
    Ok(out)
}

fn preview(dir: &Path, output: &Path, count: usize, assets_dir: Option<&Path>) -> CmdResult {
    let shapes = preview_shapes(dir, count.max(1), assets_dir)?;
    let mut panels = Vec::new();
    for (name, mesh) in &shapes {
        for camera in Camera::widest_and_across(&[&mesh.points]) {
            let tag = camera.name();
            let frame = fit_frame(&[&mesh.points]);
            let view = View { points: &mesh.points, faces: &mesh.faces, colors: None, camera, size: (200, 260), frame: Some(frame) };
            let height = tm_geom::frame::extent(&mesh.points, 1);
            panels.push(Panel { title: format!("{name} {tag} {height:.2}m"), image: render(&view) });
        }
    }
    Sheet { panels, columns: 8 }.save(output)?;
    println!("{} bodies drawn to {}", shapes.len(), output.display());
    Ok(())
}
