//! Applications of a trained network (docs/method.md, "Applications"): template fitting, attribute
//! transfer, latent interpolation, attention maps.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tm_geom::io::{read_shape, write_shape, Format};
use tm_geom::Point;
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::{Attribute, ModelArgs};
use crate::commands::model::registrar;
use crate::commands::pictures::{panels, Shown};

/// Environment variable naming the default template.
pub const TEMPLATE_ENV: &str = "TRANSMATCH_TEMPLATE";

/// The shipped template: `$TRANSMATCH_TEMPLATE`, `models/template.ply` here, or in the repository.
pub fn default_template() -> PathBuf {
    crate::commands::model::shipped_file(TEMPLATE_ENV, "models/template.ply")
}

fn describe(e: tm_pipeline::PipelineError, first: &Path, second: &Path) -> anyhow::Error {
    let tm_pipeline::PipelineError::Input { which, error } = &e;
    let path = if matches!(*which, "source" | "A") { first } else { second };
    anyhow::anyhow!("{}: {error}", path.display())
}

/// `fit SCAN -o OUT [--template T]`: the template deformed onto the scan, keeping its faces,
/// colours and UVs.
pub fn fit(scan: &Path, output: &Path, template: Option<&Path>, args: &ModelArgs, json: bool, seed: u64) -> anyhow::Result<()> {
    Format::from_path(output)?;
    let template_path = template.map(Path::to_path_buf).unwrap_or_else(default_template);
    if template.is_none() && !template_path.is_file() {
        bail!("no shipped template at {} (pass --template or set {TEMPLATE_ENV})", template_path.display());
    }
    let tmpl = read_shape(&template_path)?;
    let scan_mesh = read_shape(scan)?;
    let r = registrar(args, seed)?;
    let start = std::time::Instant::now();
    let regions = template_regions(&template_path, tmpl.len())?;
    let reg = r.register(&tmpl.points, &scan_mesh.points).map_err(|e| describe(e, &template_path, scan))?;
    // The fit's Chamfer per body region of the template, in the scan's units.
    let by_region =
        regions.map(|labels| tm_geom::chamfer::chamfer_by_label(&reg.registered, &labels, &scan_mesh.points)).unwrap_or_default();
    let mut out = tmpl.clone();
    out.points = reg.registered;
    out.normals = None;
    write_shape(output, &out).with_context(|| format!("writing {}", output.display()))?;
    if json {
        println!(
            "{}",
            serde_json::json!({"chamfer": reg.chamfer, "regions": by_region, "seconds": start.elapsed().as_secs_f64(), "points_template": tmpl.len(), "points_scan": scan_mesh.len()})
        );
    } else {
        eprintln!(
            "fitted {} ({} vertices, {} faces) onto {} in {:.2} s, chamfer {:.5} -> {}",
            template_path.display(),
            tmpl.len(),
            tmpl.faces.len(),
            scan.display(),
            start.elapsed().as_secs_f64(),
            reg.chamfer,
            output.display()
        );
        if !by_region.is_empty() {
            let parts: Vec<String> = by_region.iter().map(|(r, c)| format!("{r} {c:.5}")).collect();
            eprintln!("chamfer per region: {}", parts.join(", "));
        }
    }
    Ok(())
}

/// The body region of each template vertex from `<stem>_regions.txt` beside the template (one
/// name a line, written by `data template`); `None` when there is no such file.
fn template_regions(template: &Path, n: usize) -> anyhow::Result<Option<Vec<String>>> {
    let stem = template.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let path = template.with_file_name(format!("{stem}_regions.txt"));
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let labels: Vec<String> = text.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_string).collect();
    if labels.len() != n {
        bail!("{}: {} region labels, but the template has {n} vertices", path.display(), labels.len());
    }
    Ok(Some(labels))
}

/// `transfer SOURCE TARGET -o OUT --attribute colors|uv`: each TARGET point takes the attribute
/// of its matching SOURCE point.
pub fn transfer(source: &Path, target: &Path, output: &Path, attribute: Attribute, args: &ModelArgs, seed: u64) -> anyhow::Result<()> {
    let format = Format::from_path(output)?;
    let src = read_shape(source)?;
    let tgt = read_shape(target)?;
    match attribute {
        Attribute::Colors if src.colors.is_none() => bail!("{}: has no per-vertex colours to transfer", source.display()),
        Attribute::Uv if src.uvs.is_none() => bail!("{}: has no texture coordinates to transfer", source.display()),
        Attribute::Uv if !matches!(format, Format::Obj | Format::Ply) => {
            bail!("{}: texture coordinates need an .obj or .ply output", output.display())
        }
        Attribute::Colors if !matches!(format, Format::Ply | Format::Obj | Format::Off) => {
            bail!("{}: colours need a .ply, .obj or .off output", output.display())
        }
        _ => {}
    }
    let r = registrar(args, seed)?;
    // A = target, B = source: every target point gets an index in the source.
    let m = r.match_pair(&tgt.points, &src.points, false).map_err(|e| describe(e, target, source))?;
    let mut out = tgt.clone();
    if attribute == Attribute::Colors {
        let c = src.colors.as_ref().expect("checked");
        out.colors = Some(m.a_to_b.iter().map(|&j| c[j]).collect());
    } else {
        let uv = src.uvs.as_ref().expect("checked");
        out.uvs = Some(m.a_to_b.iter().map(|&j| uv[j]).collect());
    }
    write_shape(output, &out).with_context(|| format!("writing {}", output.display()))?;
    eprintln!("transferred {attribute:?} of {} onto {} ({} points) -> {}", source.display(), target.display(), tgt.len(), output.display());
    Ok(())
}

/// `interpolate SOURCE T1 T2 --steps K -o DIR [--keep …]`.
#[allow(clippy::too_many_arguments)]
pub fn interpolate(
    source: &Path,
    t1: &Path,
    t2: &Path,
    steps: usize,
    output: &Path,
    keep: &[usize],
    args: &ModelArgs,
    seed: u64,
) -> anyhow::Result<()> {
    if steps < 2 {
        bail!("--steps {steps}: at least 2 shapes (T1 and T2 ends)");
    }
    let src = read_shape(source)?;
    let m1 = read_shape(t1)?;
    let m2 = read_shape(t2)?;
    let r = registrar(args, seed)?;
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
        let path = output.join(format!("step_{k:02}.{ext}"));
        write_shape(&path, &mesh).with_context(|| format!("writing {}", path.display()))?;
        shapes.push((mesh, format!("t = {t:.2}")));
    }
    let refs: Vec<Shown> = shapes.iter().map(|(m, t)| (m, None, t.clone())).collect();
    Sheet { panels: panels(&refs, Camera::Front), columns: steps }.save(&output.join("strip.png"))?;
    eprintln!(
        "{steps} shapes{} -> {}",
        if keep.is_empty() { String::new() } else { format!(" (latents {keep:?} kept at T1)") },
        output.display()
    );
    Ok(())
}

/// `attention SOURCE TARGET -o DIR [--layer first|last|N]`.
pub fn attention(source: &Path, target: &Path, output: &Path, layer: &str, args: &ModelArgs, seed: u64) -> anyhow::Result<()> {
    let src = read_shape(source)?;
    let tgt = read_shape(target)?;
    let r = registrar(args, seed)?;
    let n_layers = r.decoder_layers();
    let index = match layer {
        "first" => 0,
        "last" => n_layers - 1,
        n => match n.parse::<usize>() {
            Ok(i) if i < n_layers => i,
            _ => bail!("--layer {n}: use first, last or 0..{} (the model has {n_layers} decoder layers)", n_layers - 1),
        },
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
    let mut ps = panels(&refs, Camera::Front);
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
