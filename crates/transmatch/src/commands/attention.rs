//! `transmatch attention SOURCE TARGET -o DIR [--layer first|last|N]`: per-latent decoder
//! cross-attention over the source points.
use std::path::PathBuf;

use anyhow::{bail, Context};
use tm_geom::io::{read_shape, write_shape};
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::pictures::{panels, Shown};
use crate::failure::CmdResult;

/// `transmatch attention`.
#[derive(clap::Args, Debug)]
pub struct AttentionArgs {
    /// Source shape.
    pub source: PathBuf,
    /// Target shape.
    pub target: PathBuf,
    /// Output directory.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Decoder layer: first, last or an index (0-based).
    #[arg(long, default_value = "last", value_parser = parse_layer)]
    pub layer: Layer,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// A decoder layer of `attention --layer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// The first decoder layer.
    First,
    /// The last decoder layer.
    Last,
    /// A 0-based index (checked against the model when it is loaded).
    Index(usize),
}

fn parse_layer(s: &str) -> Result<Layer, String> {
    match s {
        "first" => Ok(Layer::First),
        "last" => Ok(Layer::Last),
        n => n.parse().map(Layer::Index).map_err(|_| format!("`{n}`: use first, last or a 0-based layer index")),
    }
}

pub fn run(args: AttentionArgs, g: &Globals) -> CmdResult {
    Ok(attention(&args, g)?)
}

fn attention(args: &AttentionArgs, g: &Globals) -> anyhow::Result<()> {
    let (source, target, output) = (args.source.as_path(), args.target.as_path(), args.output.as_path());
    let src = read_shape(source)?;
    let tgt = read_shape(target)?;
    let r = registrar(&args.model, g)?;
    let n_layers = r.decoder_layers();
    let index = match args.layer {
        Layer::First => 0,
        Layer::Last => n_layers - 1,
        Layer::Index(i) if i < n_layers => i,
        Layer::Index(i) => bail!("--layer {i}: use first, last or 0..{} (the model has {n_layers} decoder layers)", n_layers - 1),
    };
    let (s, t) = r.prepare_pair(&src.points, &tgt.points).map_err(|e| describe(e, source, target))?;
    let latents = r.encode_model_frame(&t.points, &t.areas);
    let maps = r.decoder_attention(&s, &latents, index);
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let mut meshes = Vec::new();
    for (j, w) in maps.iter().enumerate() {
        let hi = w.iter().copied().fold(f32::MIN_POSITIVE, f32::max);
        // Heat map scaled per latent: black = no attention, bright yellow = the maximum.
        let colors: Vec<[u8; 3]> = w.iter().map(|&v| heat(v / hi)).collect();
        let mut mesh = src.clone();
        mesh.colors = Some(colors);
        mesh.normals = None;
        let path = output.join(format!("latent_{j:02}.ply"));
        write_shape(&path, &mesh).with_context(|| format!("writing {}", path.display()))?;
        meshes.push((mesh, format!("latent {j}")));
    }
    let refs: Vec<Shown> = meshes.iter().map(|(m, t)| (m, m.colors.as_deref(), t.clone())).collect();
    let mut ps = panels(&refs, Camera::widest(&[&src.points]));
    for p in ps.iter_mut() {
        p.image = image::imageops::resize(&p.image, 130, 160, image::imageops::FilterType::Triangle);
    }
    Sheet { panels: ps, columns: 8 }.save(&output.join("attention.png"))?;
    eprintln!("{} latents, decoder layer {index} -> {}", maps.len(), output.display());
    Ok(())
}

fn heat(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    [(255.0 * (1.5 * t).min(1.0)) as u8, (255.0 * (1.5 * t - 0.5).clamp(0.0, 1.0)) as u8, (80.0 * (1.0 - t)) as u8]
}
