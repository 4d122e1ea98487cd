//! `transmatch fit SCAN -o OUT [--template T]`: the template deformed onto the scan, keeping its
//! faces, colours and UVs (docs/method.md, "Applications").
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context};
use serde::Serialize;
use tm_geom::io::{read_shape, write_shape, Format};

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::output::{self, print_json, JsonArg};
use crate::failure::CmdResult;

/// Environment variable naming the default template.
pub const TEMPLATE_ENV: &str = "TRANSMATCH_TEMPLATE";

/// The shipped template: `$TRANSMATCH_TEMPLATE`, `models/template.ply` here, or in the repository.
pub fn default_template() -> PathBuf {
    crate::commands::model::shipped_file(TEMPLATE_ENV, "models/template.ply")
}

/// `transmatch fit`.
#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// The scan.
    pub scan: PathBuf,
    /// Output mesh.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Template mesh (default: the shipped body template).
    #[arg(long)]
    pub template: Option<PathBuf>,
    /// Fit the template's surface onto the scan's after the registration (as rigidly as
    /// possible, its ends such as fingertips pulled onto the scan's; docs/method.md, "Surface
    /// fit"): the fitted template lies on the scan. The scan must be a mesh.
    #[arg(long)]
    pub surface_fit: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// What `fit --json` prints.
#[derive(Debug, Serialize)]
pub struct FitReport {
    /// Symmetric Chamfer distance of the fitted template to the scan (scan units).
    pub chamfer: f32,
    /// The Chamfer distance per body region of the template (when it has `<stem>_regions.txt`).
    pub regions: BTreeMap<String, f32>,
    /// Wall time of the registration.
    pub seconds: f64,
    /// Vertices of the template.
    pub points_template: usize,
    /// Points of the scan.
    pub points_scan: usize,
}

pub fn run(args: FitArgs, g: &Globals) -> CmdResult {
    let (scan, output) = (args.scan.as_path(), args.output.as_path());
    let template_path = args.template.clone().unwrap_or_else(default_template);
    output::check(output, &[scan, &template_path])?;
    Format::from_path(output)?;
    if args.template.is_none() && !template_path.is_file() {
        return Err(anyhow!("no shipped template at {} (pass --template or set {TEMPLATE_ENV})", template_path.display()).into());
    }
    let tmpl = read_shape(&template_path)?;
    let scan_mesh = read_shape(scan)?;
    if args.surface_fit {
        crate::commands::register::check_meshes_for_fit((&tmpl, &template_path), (&scan_mesh, scan))?;
    }
    let r = registrar(&args.model, g)?;
    let start = std::time::Instant::now();
    let regions = template_regions(&template_path, tmpl.len())?;
    let mut reg = r.register(&tmpl.points, &scan_mesh.points).map_err(|e| describe(e, &template_path, scan))?;
    if args.surface_fit {
        reg.registered = tm_spectral::deform::fit_onto(&tmpl, &scan_mesh, &reg.registered, &Default::default())
            .map_err(|e| anyhow!("{} onto {}: surface fit: {e}", template_path.display(), scan.display()))?;
        reg.chamfer = tm_geom::chamfer::chamfer_distance(&reg.registered, &scan_mesh.points);
    }
    // The fit's Chamfer per body region of the template, in the scan's units.
    let by_region =
        regions.map(|labels| tm_geom::chamfer::chamfer_by_label(&reg.registered, &labels, &scan_mesh.points)).unwrap_or_default();
    let mut out = tmpl.clone();
    out.points = reg.registered;
    out.normals = None;
    // The fitted template lies in the scan's coordinates.
    out.origin = scan_mesh.origin;
    write_shape(output, &out).with_context(|| format!("writing {}", output.display()))?;
    if args.json.json {
        print_json(&FitReport {
            chamfer: reg.chamfer,
            regions: by_region,
            seconds: start.elapsed().as_secs_f64(),
            points_template: tmpl.len(),
            points_scan: scan_mesh.len(),
        })?;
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
        crate::commands::register::note_outliers(reg.far_outliers, &template_path, scan);
        if !by_region.is_empty() {
            let parts: Vec<String> = by_region.iter().map(|(r, c)| format!("{r} {c:.5}")).collect();
            eprintln!("chamfer per region: {}", parts.join(", "));
        }
    }
    Ok(())
}

/// The body region of each template vertex from `<stem>_regions.txt` beside the template (one
/// name a line, written by `data template`); `None` when there is no such file.
pub(crate) fn template_regions(template: &Path, n: usize) -> anyhow::Result<Option<Vec<String>>> {
    let stem = template.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let path = template.with_file_name(format!("{stem}_regions.txt"));
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let labels: Vec<String> = tm_geom::io::region_labels(&text).into_iter().map(str::to_string).collect();
    if labels.len() != n {
        bail!("{}: {} region labels, but the template has {n} vertices", path.display(), labels.len());
    }
    Ok(Some(labels))
}
