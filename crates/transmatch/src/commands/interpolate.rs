//! `transmatch interpolate SOURCE T1 T2 --steps K -o DIR [--keep …]`: SOURCE decoded with
//! latents blended between T1's and T2's (docs/method.md, "Applications").
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tm_geom::io::{read_shape, write_shape, Format};
use tm_geom::Point;
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::pictures::{panels, Shown};
use crate::failure::CmdResult;

/// `transmatch interpolate`.
#[derive(clap::Args, Debug)]
pub struct InterpolateArgs {
    /// Shape to decode.
    pub source: PathBuf,
    /// First target.
    pub t1: PathBuf,
    /// Second target.
    pub t2: PathBuf,
    /// Number of shapes.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// Output directory.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Latent indices kept at T1's values (comma separated).
    #[arg(long, value_delimiter = ',')]
    pub keep: Vec<usize>,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The most shapes one `interpolate` writes.
pub const MAX_STEPS: usize = 1000;

pub fn run(args: InterpolateArgs, g: &Globals) -> CmdResult {
    Ok(interpolate(&args, g)?)
}

fn interpolate(args: &InterpolateArgs, g: &Globals) -> anyhow::Result<()> {
    let (source, t1, t2, steps, output, keep) =
        (args.source.as_path(), args.t1.as_path(), args.t2.as_path(), args.steps, args.output.as_path(), args.keep.as_slice());
    if steps < 2 {
        bail!("--steps {steps}: at least 2 shapes (T1 and T2 ends)");
    }
    if steps > MAX_STEPS {
        bail!("--steps {steps}: at most {MAX_STEPS} shapes (each is a file in {})", output.display());
    }
    let src = read_shape(source)?;
    let m1 = read_shape(t1)?;
    let m2 = read_shape(t2)?;
    let r = registrar(&args.model, g)?;
    let l = r.model().n_latents();
    if let Some(&bad) = keep.iter().find(|&&k| k >= l) {
        bail!("--keep {bad}: the model has {l} latents (0..{})", l - 1);
    }
    let (s1, p1) = r.prepare_pair(&src.points, &m1.points).map_err(|e| describe(e, source, t1))?;
    let (_, p2) = r.prepare_pair(&src.points, &m2.points).map_err(|e| describe(e, source, t2))?;
    let l1 = r.encode_model_frame(&p1.points, &p1.areas);
    let l2 = r.encode_model_frame(&p2.points, &p2.areas);
    let device = l1.device();
    let mut mask = vec![1f32; l];
    for &k in keep {
        mask[k] = 0.0;
    }
    let mask = burn::tensor::Tensor::<3>::from_data(burn::tensor::TensorData::new(mask, [1, l, 1]), &device);
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let ext =
        source.extension().and_then(|e| e.to_str()).filter(|e| Format::from_path(Path::new(&format!("x.{e}"))).is_ok()).unwrap_or("ply");
    let mut shapes = Vec::new();
    for k in 0..steps {
        let t = k as f32 / (steps - 1) as f32;
        // Kept latents stay at T1's values: L = L1 + t · mask · (L2 − L1).
        let lat = l1.clone() + (l2.clone() - l1.clone()) * mask.clone() * t;
        let model_pts = r.decode_model_frame(&s1.points, &s1.areas, &lat);
        // Output frame: T1's and T2's frames blended.
        let centre: Point = [0, 1, 2].map(|c| (1.0 - t) * p1.frame.center[c] + t * p2.frame.center[c]);
        let scale = (1.0 - t) * p1.frame.scale + t * p2.frame.scale;
        let frame = tm_geom::frame::Frame { center: centre, scale, rotation: p1.frame.rotation };
        let mut mesh = src.clone();
        mesh.points = frame.from_model(&model_pts);
        mesh.normals = None;
        // Each frame's centre is relative to its shape's origin: the origins blend the same way.
        let t64 = t as f64;
        mesh.origin = [0, 1, 2].map(|c| (1.0 - t64) * m1.origin[c] + t64 * m2.origin[c]);
        let path = output.join(format!("step_{k:02}.{ext}"));
        write_shape(&path, &mesh).with_context(|| format!("writing {}", path.display()))?;
        shapes.push((mesh, format!("t = {t:.2}")));
    }
    let refs: Vec<Shown> = shapes.iter().map(|(m, t)| (m, None, t.clone())).collect();
    let clouds: Vec<&[tm_geom::Point]> = shapes.iter().map(|(m, _)| m.points.as_slice()).collect();
    Sheet { panels: panels(&refs, Camera::widest(&clouds)), columns: steps }.save(&output.join("strip.png"))?;
    eprintln!(
        "{steps} shapes{} -> {}",
        if keep.is_empty() { String::new() } else { format!(" (latents {keep:?} kept at T1)") },
        output.display()
    );
    Ok(())
}
