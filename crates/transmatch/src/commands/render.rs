//! `transmatch render`: shapes side by side, optionally coloured through a map or by errors.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tm_geom::io::read_shape;
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::commands::pictures::panels;
use crate::failure::CmdResult;

/// Reads one integer or number per line.
fn read_column<T: std::str::FromStr>(path: &Path, what: &str) -> anyhow::Result<Vec<T>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            l.split_whitespace()
                .next()
                .unwrap_or("")
                .parse::<T>()
                .map_err(|_| anyhow::anyhow!("{}: line {}: `{}` is not {what}", path.display(), i + 1, l.trim()))
        })
        .collect()
}

/// A shape with owned colours and a title.
type Owned = (tm_geom::Mesh, Option<Vec<[u8; 3]>>, String);

/// `transmatch render`.
#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// Shapes to draw.
    #[arg(required = true)]
    pub shapes: Vec<PathBuf>,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Colour the shapes through this correspondence (row i = index in --reference).
    #[arg(long, requires = "reference")]
    pub colors_from: Option<PathBuf>,
    /// Reference shape whose coordinates give the colours.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Per-point errors (one number a line) shown as a heat map on the first shape.
    #[arg(long)]
    pub errors: Option<PathBuf>,
    /// Views (comma separated); `auto`: the widest silhouette of the shapes, then the view at
    /// right angles to it (front and side for a person, side and front for an animal).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "auto")]
    pub views: Vec<ViewArg>,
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
    /// From the other side (−X).
    OtherSide,
    /// The widest silhouette and the view across it.
    Auto,
}

pub fn run(args: RenderArgs) -> CmdResult {
    Ok(render(&args.shapes, &args.output, args.colors_from.as_deref(), args.reference.as_deref(), args.errors.as_deref(), &args.views)?)
}

fn render(
    shapes: &[PathBuf],
    output: &Path,
    colors_from: Option<&Path>,
    reference: Option<&Path>,
    errors: Option<&Path>,
    views: &[ViewArg],
) -> anyhow::Result<()> {
    if !output.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        bail!("{}: render writes PNG pictures; give a .png output", output.display());
    }
    let meshes: Vec<tm_geom::Mesh> = shapes.iter().map(|p| read_shape(p)).collect::<Result<_, _>>()?;
    let clouds: Vec<&[tm_geom::Point]> = meshes.iter().map(|m| m.points.as_slice()).collect();
    let cameras: Vec<Camera> = views
        .iter()
        .flat_map(|v| match v {
            ViewArg::Front => vec![Camera::Front],
            ViewArg::Side => vec![Camera::Side],
            ViewArg::Back => vec![Camera::Back],
            ViewArg::OtherSide => vec![Camera::OtherSide],
            ViewArg::Auto => Camera::widest_and_across(&clouds).to_vec(),
        })
        .collect();
    let mut colored: Vec<Owned> = Vec::new();
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut colors: Vec<Option<Vec<[u8; 3]>>> = meshes.iter().map(|m| m.colors.clone()).collect();
    if let (Some(map_path), Some(ref_path)) = (colors_from, reference) {
        let reference = read_shape(ref_path)?;
        let map: Vec<usize> = read_column(map_path, "an index")?;
        for (k, m) in meshes.iter().enumerate() {
            if map.len() != m.len() {
                bail!("{}: {} rows, but {} has {} points", map_path.display(), map.len(), shapes[k].display(), m.len());
            }
            if let Some(&bad) = map.iter().find(|&&j| j >= reference.len()) {
                bail!("{}: index {bad} is outside {} ({} points)", map_path.display(), ref_path.display(), reference.len());
            }
            colors[k] = Some(tm_viz::correspondence_colors(&reference.points, &map.iter().map(|&j| Some(j)).collect::<Vec<_>>()));
        }
        let ref_colors = tm_viz::colors::reference_colors(&reference.points);
        colored.push((reference, Some(ref_colors), format!("{} (reference)", name(ref_path))));
    }
    if let Some(err_path) = errors {
        let e: Vec<f32> = read_column(err_path, "a number")?;
        if e.len() != meshes[0].len() {
            bail!("{}: {} values, but {} has {} points", err_path.display(), e.len(), shapes[0].display(), meshes[0].len());
        }
        if !e.iter().any(|x| x.is_finite()) {
            bail!("{}: no finite error value to show", err_path.display());
        }
        colored.push((meshes[0].clone(), Some(tm_viz::error_colors(&e)), format!("{} error", name(&shapes[0]))));
    }
    for ((m, c), p) in meshes.into_iter().zip(colors).zip(shapes) {
        colored.push((m, c, name(p)));
    }
    let refs: Vec<crate::commands::pictures::Shown> = colored.iter().map(|(m, c, t)| (m, c.as_deref(), t.clone())).collect();
    let mut all = Vec::new();
    for &cam in &cameras {
        all.extend(panels(&refs, cam));
    }
    Sheet { panels: all, columns: refs.len() }.save(output)?;
    eprintln!("{} shape(s), {} view(s) -> {}", refs.len(), cameras.len(), output.display());
    Ok(())
}
