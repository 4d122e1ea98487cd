//! `transmatch convert IN OUT [--points N] [--up AXIS] [--ascii]`.
use std::path::PathBuf;

use anyhow::Context;
use tm_geom::io::{self, ply, Format};
use tm_geom::rigid::{rotate_all, Axis};

use crate::commands::model::parse_axis;
use crate::commands::output;
use crate::failure::CmdResult;

/// `transmatch convert`.
#[derive(clap::Args, Debug)]
pub struct ConvertArgs {
    /// Input shape.
    pub input: PathBuf,
    /// Output shape; its extension picks the format.
    pub output: PathBuf,
    /// Resample to this many points by farthest point sampling (drops faces).
    #[arg(long, value_parser = crate::cli::at_least_one)]
    pub points: Option<usize>,
    /// The input's up axis; when not y, the output is turned so that it becomes y.
    #[arg(long, value_parser = parse_axis)]
    pub up: Option<Axis>,
    /// Write PLY as ascii instead of binary little endian.
    #[arg(long)]
    pub ascii: bool,
}

pub fn run(args: ConvertArgs) -> CmdResult {
    let ConvertArgs { input, output, points, up, ascii } = args;
    let (input, output) = (input.as_path(), output.as_path());
    output::check(output, &[input])?;
    let format = Format::from_path(output)?;
    let mut mesh = io::read_shape(input)?;
    if let Some(k) = points {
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
