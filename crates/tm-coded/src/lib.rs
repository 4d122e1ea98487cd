//! 3D-CODED (Groueix, Fisher, Kim, Russell, Aubry: "3D-CODED: 3D Correspondences by Deep
//! Deformation", ECCV 2018) in Burn, as a competitor of TransMatching in the same evaluation:
//!
//! - [`model`]: the network (PointNet encoder → shape feature → decoder MLP moving the
//!   template's points);
//! - [`train`]: supervised training on a generated set, whose bodies share the template's
//!   vertex IDs (same data, samplings and rotation augmentation as transmatch's training);
//! - [`matcher`]: inference (deform the template onto a shape, optionally refine the feature
//!   by Chamfer — the authors' "refined" variant) and the map A → template → B.
//!
//! A [`CodedModel`] file is safetensors: the weights, with the widths and the template (in the
//! model frame) as JSON in its metadata.
#![warn(missing_docs)]

pub mod matcher;
pub mod model;
pub mod train;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};
use tm_geom::Point;

pub use matcher::{CodedMatcher, MatchOptions};
pub use model::{Coded, CodedConfig};
pub use train::{train, CodedTrainConfig};

/// Metadata key naming the network kind (value [`KIND`]).
pub const KIND_KEY: &str = "network";
/// The value of [`KIND_KEY`] in a 3D-CODED file.
pub const KIND: &str = "3dcoded";
const CONFIG_KEY: &str = "coded_config";
const TEMPLATE_KEY: &str = "coded_template";

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum CodedError {
    /// File I/O.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// A file that is not a usable 3D-CODED model.
    #[error("{path}: {reason}")]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Bad configuration.
    #[error("config: {0}")]
    Config(String),
    /// Bad training data.
    #[error("data: {0}")]
    Data(String),
    /// Training data or validation.
    #[error(transparent)]
    Train(#[from] tm_train::TrainError),
    /// Shapes.
    #[error(transparent)]
    Geometry(#[from] tm_geom::IoError),
    /// Evaluation set.
    #[error(transparent)]
    Eval(#[from] tm_eval::pairs::EvalError),
}

/// The network with its widths and template.
#[derive(Debug, Clone)]
pub struct CodedModel {
    /// The weights.
    pub net: Coded,
    /// Its widths.
    pub config: CodedConfig,
    /// The template's points in the model frame (centred, 1.7 units tall, Y up), `[t, 3]`.
    pub template: Vec<Point>,
}

impl CodedModel {
    /// Saves atomically (a temporary file renamed into place).
    ///
    /// # Errors
    /// I/O failures.
    pub fn save(&self, path: &Path) -> Result<(), CodedError> {
        let tmp = path.with_extension("safetensors.tmp");
        let config = serde_json::to_string(&self.config).expect("config serialises");
        let template = serde_json::to_string(&self.template).expect("points serialise");
        let mut store = SafetensorsStore::from_file(&tmp)
            .overwrite(true)
            .metadata(KIND_KEY, KIND)
            .metadata(CONFIG_KEY, config)
            .metadata(TEMPLATE_KEY, template);
        self.net.save_into(&mut store).map_err(|e| CodedError::Model { path: path.into(), reason: e.to_string() })?;
        std::fs::rename(&tmp, path).map_err(|e| CodedError::Io { path: path.into(), cause: e })
    }

    /// Loads a file written by [`CodedModel::save`] onto `device`.
    ///
    /// # Errors
    /// Unreadable file, another network's file (a transmatch checkpoint is named as such),
    /// tensors that do not fit the stored widths, non-finite weights.
    pub fn load(path: &Path, device: &Device) -> Result<CodedModel, CodedError> {
        let bad = |reason: String| CodedError::Model { path: path.into(), reason };
        let bytes = std::fs::read(path).map_err(|e| CodedError::Io { path: path.into(), cause: e })?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let meta: HashMap<String, String> = header.metadata().clone().unwrap_or_default();
        match meta.get(KIND_KEY).map(String::as_str) {
            Some(KIND) => {}
            _ if meta.contains_key(tm_model::checkpoint::CONFIG_METADATA_KEY) => {
                return Err(bad("this is a TransMatching checkpoint; use it with --method transmatch (3D-CODED needs its own model, e.g. models/3dcoded.safetensors)".into()))
            }
            other => return Err(bad(format!("not a 3D-CODED model (network: {other:?})"))),
        }
        let field = |key: &str| meta.get(key).ok_or_else(|| bad(format!("metadata has no {key}")));
        let config: CodedConfig = serde_json::from_str(field(CONFIG_KEY)?).map_err(|e| bad(format!("bad {CONFIG_KEY}: {e}")))?;
        config.check().map_err(&bad)?;
        let template: Vec<Point> = serde_json::from_str(field(TEMPLATE_KEY)?).map_err(|e| bad(format!("bad {TEMPLATE_KEY}: {e}")))?;
        if template.len() < 3 || template.iter().flatten().any(|c| !c.is_finite()) {
            return Err(bad(format!("the template must be at least 3 finite points ({} given)", template.len())));
        }
        let mut net = config.init(device);
        let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false).validate(true);
        net.load_from(&mut store).map_err(|e| bad(e.to_string()))?;
        if let Some(name) = tm_model::non_finite_parameter(&net) {
            return Err(bad(format!("tensor {name} holds NaN or infinite values")));
        }
        Ok(CodedModel { net, config, template })
    }
}

#[cfg(test)]
mod tests;
