//! DiffNet, the deep geometric functional maps of Donati, Sharma and Ovsjanikov (CVPR 2020)
//! with DiffusionNet (Sharp et al., ToG 2022) as the feature extractor, in Burn, as a competitor
//! of TransMatching in the same evaluation:
//!
//! - [`operators`]: a shape's Laplacian eigenbasis, mass, tangent-frame gradient and heat
//!   kernel signature, computed once per shape;
//! - [`model`]: DiffusionNet (learned diffusion times, spatial-gradient features, per-point
//!   MLPs);
//! - [`fmap`]: the regularised functional map with the Laplacian-commutativity term, and the
//!   loss against the ground-truth map;
//! - [`train`]: supervised training on a generated set, the operators of its shapes cached;
//! - [`matcher`]: the point map by nearest neighbours in the spectral embedding.
//!
//! A [`DiffNetModel`] file is safetensors: the network's weights, with its widths as JSON in the
//! metadata.
#![warn(missing_docs)]

pub mod fmap;
pub mod matcher;
pub mod model;
pub mod operators;
pub mod train;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};

pub use matcher::DiffNetMatcher;
pub use model::{DiffNetConfig, DiffusionNet, InputFeatures};
pub use train::{train, DiffNetTrainConfig};

/// The value of the `network` metadata key in a DiffNet file.
pub const KIND: &str = "diffnet";
const CONFIG_KEY: &str = "diffnet_config";

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum DiffNetError {
    /// File I/O.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// A file that is not a usable DiffNet model.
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
    /// Training data or checkpoints.
    #[error(transparent)]
    Train(#[from] tm_train::TrainError),
    /// Shapes.
    #[error(transparent)]
    Geometry(#[from] tm_geom::IoError),
    /// Evaluation set.
    #[error(transparent)]
    Eval(#[from] tm_eval::pairs::EvalError),
}

/// The network with its widths.
#[derive(Debug, Clone)]
pub struct DiffNetModel {
    /// The weights.
    pub net: DiffusionNet,
    /// Their widths.
    pub config: DiffNetConfig,
}

impl DiffNetModel {
    /// Saves atomically (a temporary file renamed into place).
    ///
    /// # Errors
    /// I/O failures.
    pub fn save(&self, path: &Path) -> Result<(), DiffNetError> {
        let tmp = path.with_extension("safetensors.tmp");
        let config = serde_json::to_string(&self.config).expect("config serialises");
        let mut store = SafetensorsStore::from_file(&tmp).overwrite(true).metadata(tm_coded::KIND_KEY, KIND).metadata(CONFIG_KEY, config);
        self.net.save_into(&mut store).map_err(|e| DiffNetError::Model { path: path.into(), reason: e.to_string() })?;
        std::fs::rename(&tmp, path).map_err(|e| DiffNetError::Io { path: path.into(), cause: e })
    }

    /// Loads a file written by [`DiffNetModel::save`] onto `device`.
    ///
    /// # Errors
    /// Unreadable file, another network's file (named as such), tensors that do not fit the
    /// stored widths, non-finite weights.
    pub fn load(path: &Path, device: &Device) -> Result<DiffNetModel, DiffNetError> {
        let bad = |reason: String| DiffNetError::Model { path: path.into(), reason };
        let bytes = std::fs::read(path).map_err(|e| DiffNetError::Io { path: path.into(), cause: e })?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let meta: HashMap<String, String> = header.metadata().clone().unwrap_or_default();
        match meta.get(tm_coded::KIND_KEY).map(String::as_str) {
            Some(KIND) => {}
            Some(tm_coded::KIND) => return Err(bad("this is a 3D-CODED model; use it with --method 3dcoded".into())),
            Some(tm_lininv::KIND) => return Err(bad("this is a LinInv model; use it with --method lininv".into())),
            _ if meta.contains_key(tm_model::checkpoint::CONFIG_METADATA_KEY) => {
                return Err(bad("this is a TransMatching checkpoint; use it with --method transmatch (DiffNet needs its own model, e.g. models/diffnet.safetensors)".into()))
            }
            other => return Err(bad(format!("not a DiffNet model (network: {other:?})"))),
        }
        let config: DiffNetConfig = serde_json::from_str(meta.get(CONFIG_KEY).ok_or_else(|| bad(format!("metadata has no {CONFIG_KEY}")))?)
            .map_err(|e| bad(format!("bad {CONFIG_KEY}: {e}")))?;
        config.check().map_err(&bad)?;
        let mut net = config.init(device);
        let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false).validate(true);
        net.load_from(&mut store).map_err(|e| bad(e.to_string()))?;
        if let Some(name) = tm_model::non_finite_parameter(&net) {
            return Err(bad(format!("tensor {name} holds NaN or infinite values")));
        }
        Ok(DiffNetModel { net, config })
    }
}

#[cfg(test)]
mod tests;
