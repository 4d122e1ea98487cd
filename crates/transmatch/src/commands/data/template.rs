//! `transmatch data template`: the default body template used by `fit`, with its body regions.
use std::path::PathBuf;

use tm_data::dataset::{Bodies, Draw};

use crate::commands::data::{load_generator, GeneratorKind};
use crate::failure::CmdResult;

/// `transmatch data template`.
#[derive(clap::Args, Debug)]
pub struct TemplateArgs {
    /// Output mesh (.ply or .obj).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Asset directory.
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

pub fn run(args: TemplateArgs) -> CmdResult {
    let TemplateArgs { output, assets } = args;
    let gen = load_generator(GeneratorKind::Makehuman, assets.as_deref())?;
    let body = gen.body(0, 0, &Draw::new(Bodies::Classic, 0.0))?;
    let colors = tm_viz::colors::reference_colors(&body.vertices);
    // Cylindrical UVs about the vertical axis: u = angle, v = height.
    let (lo, hi) = body.vertices.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| (a.min(p[1]), b.max(p[1])));
    let uvs = body.vertices.iter().map(|p| [0.5 + p[0].atan2(p[2]) / std::f32::consts::TAU, (p[1] - lo) / (hi - lo).max(1e-6)]).collect();
    let mesh = tm_geom::Mesh {
        points: body.vertices,
        faces: gen.faces().to_vec(),
        normals: None,
        colors: Some(colors),
        origin: [0.0; 3],
        uvs: Some(uvs),
    };
    tm_geom::io::write_shape(&output, &mesh)?;
    let stem = output.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let regions_path = output.with_file_name(format!("{stem}_regions.txt"));
    let labels: String = gen.regions().iter().map(|r| format!("{r}\n")).collect();
    tm_geom::io::write_atomic(&regions_path, labels.as_bytes())?;
    println!(
        "template with {} vertices, {} triangles -> {} (body regions: {})",
        mesh.len(),
        mesh.faces.len(),
        output.display(),
        regions_path.display()
    );
    Ok(())
}
