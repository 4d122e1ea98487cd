//! `transmatch convert IN OUT [--points N] [--up AXIS] [--ascii]`.
use std::path::Path;

use anyhow::Context;
use tm_geom::io::{self, ply, Format};
use tm_geom::rigid::{rotate_all, Axis};

use crate::failure::CmdResult;

pub fn run(input: &Path, output: &Path, points: Option<usize>, up: Option<Axis>, ascii: bool) -> CmdResult {
    let format = Format::from_path(output)?;
    let mut mesh = io::read_shape(input)?;
    if let Some(k) = points {
        if k == 0 {
            return Err(anyhow::anyhow!("--points must be at least 1").into());
        }
        let chosen = tm_geom::sampling::farthest_point_sampling(&mesh.points, k, 0);
        mesh = mesh.select(&chosen);
    }
    if let Some(axis) = up {
        let rot = tm_geom::frame::up_rotation(axis);
        rotate_all(&mut mesh.points, &rot);
        if let Some(n) = mesh.normals.as_mut() {
            rotate_all(n, &rot);
        }
    }
    let bytes =
        if format == Format::Ply && ascii { ply::encode(&mesh, ply::Encoding::Ascii) } else { io::encode_shape(&mesh, format, output)? };
    io::write_atomic(output, &bytes).with_context(|| format!("writing {}", output.display()))?;
    eprintln!("{}: {} points, {} faces -> {}", input.display(), mesh.len(), mesh.faces.len(), output.display());
    Ok(())
}
