//! `transmatch transfer SOURCE TARGET -o OUT --attribute colors|uv`: each TARGET point takes the
//! attribute of its matching SOURCE point.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tm_geom::io::{read_shape, write_shape, Format};

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::output;
use crate::failure::CmdResult;

/// `transmatch transfer`.
#[derive(clap::Args, Debug)]
pub struct TransferArgs {
    /// Shape carrying the attribute.
    pub source: PathBuf,
    /// Shape receiving it.
    pub target: PathBuf,
    /// Output (TARGET with the attribute).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Which attribute.
    #[arg(long, value_enum, default_value = "colors")]
    pub attribute: Attribute,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Per-vertex attribute of `transfer`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attribute {
    /// Vertex colours.
    #[value(alias = "colours")]
    Colors,
    /// Texture coordinates.
    #[value(alias = "uvs")]
    Uv,
}

pub fn run(args: TransferArgs, g: &Globals) -> CmdResult {
    let (source, target, output, attribute) = (args.source.as_path(), args.target.as_path(), args.output.as_path(), args.attribute);
    output::check(output, &[source, target])?;
    Ok(transfer(source, target, output, attribute, &args.model, g)?)
}

fn transfer(source: &Path, target: &Path, output: &Path, attribute: Attribute, model: &ModelArgs, g: &Globals) -> anyhow::Result<()> {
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
    let r = registrar(model, g)?;
    // A = target, B = source: every target point gets an index in the source.
    let m = r.match_meshes(&tgt, &src, false).map_err(|e| describe(e, target, source))?;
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
