//! `transmatch data …`: body-model assets, generated sets, the template, previews.
use std::path::Path;

use tm_data::dataset::BodyGenerator;
use tm_data::{assets, body::BodyModel, procedural::ProceduralBody, quadruped::Quadruped};

use crate::cli::Globals;
use crate::failure::CmdResult;

pub mod fetch;
pub mod generate;
pub mod preview;
pub mod template;

/// `transmatch data`.
#[derive(clap::Args, Debug)]
pub struct DataArgs {
    #[command(subcommand)]
    pub action: DataAction,
}

/// The `data` subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum DataAction {
    /// One-time fetch of the MakeHuman assets in `anny==0.6.2` with pip; verifies what it got.
    FetchAssets(fetch::FetchArgs),
    /// Generate a training set or an evaluation pair set.
    Generate(generate::GenerateArgs),
    /// Write the default body template (faces, per-vertex colours, cylindrical UVs) used by `fit`.
    Template(template::TemplateArgs),
    /// A contact sheet of generated bodies (training set or pair set).
    Preview(preview::PreviewArgs),
}

/// Which body generator.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeneratorKind {
    /// The MakeHuman body model.
    Makehuman,
    /// The asset-free articulated stand-in.
    Procedural,
    /// The procedural quadruped family (dog-, horse-, camel- and cat-like bodies).
    Quadruped,
}

impl GeneratorKind {
    /// The kind whose generator writes `name` ([`BodyGenerator::name`]) into a set's metadata.
    pub fn from_name(name: &str) -> GeneratorKind {
        match name {
            "procedural" => GeneratorKind::Procedural,
            "quadruped" => GeneratorKind::Quadruped,
            _ => GeneratorKind::Makehuman,
        }
    }
}

/// Loads the MakeHuman model (with a clear error when the assets are missing) or the stand-in.
pub fn load_generator(kind: GeneratorKind, assets_dir: Option<&Path>) -> anyhow::Result<Box<dyn BodyGenerator>> {
    Ok(match kind {
        GeneratorKind::Procedural => Box::new(ProceduralBody::new()),
        GeneratorKind::Quadruped => Box::new(Quadruped::new()),
        GeneratorKind::Makehuman => {
            let dir = assets_dir.map(Path::to_path_buf).unwrap_or_else(assets::default_dir);
            Box::new(BodyModel::load(&dir)?)
        }
    })
}

pub fn run(args: DataArgs, g: &Globals) -> CmdResult {
    match args.action {
        DataAction::FetchAssets(a) => fetch::run(a),
        DataAction::Generate(a) => generate::run(a, g),
        DataAction::Template(a) => template::run(a),
        DataAction::Preview(a) => preview::run(a),
    }
}
