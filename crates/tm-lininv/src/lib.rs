//! LinInv (Marin, Rakotosaona, Melzi, Ovsjanikov: "Correspondence learning via
//! linearly-invariant embedding", NeurIPS 2020) in Burn, as a competitor of TransMatching in the
//! same evaluation:
//!
//! - [`model`]: the basis network (a learned embedding Φ, `[n, k]` per shape) and the
//!   descriptor network (probe functions G, `[n, q]`), both PointNets;
//! - [`linalg`]: least squares, the k × k map between two bases and the losses, from matrix
//!   products only (differentiable on every backend);
//! - [`train`]: the authors' two stages on a generated set (basis by a soft-map loss, then
//!   descriptors against the optimal map with the basis fixed);
//! - [`matcher`]: the map `C` from the descriptors' coefficients and each point of A matched to
//!   the nearest point of B in the embedding (`Φ_A C` against `Φ_B`).
//!
//! A [`LinInvModel`] file is safetensors: both networks' weights, with their widths as JSON in
//! the metadata.
#![warn(missing_docs)]

pub mod linalg;
pub mod matcher;
pub mod model;
pub mod train;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};

pub use matcher::{LinInvMatcher, MatchOptions};
pub use model::{LinInv, LinInvConfig};
pub use train::{train, LinInvTrainConfig};

/// The value of the `network` metadata key in a LinInv file.
pub const KIND: &str = "lininv";
const CONFIG_KEY: &str = "lininv_config";

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum LinInvError {
    /// File I/O.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// A file that is not a usable LinInv model.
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

/// Both networks with their widths.
#[derive(Debug, Clone)]
pub struct LinInvModel {
    /// The weights.
    pub net: LinInv,
    /// Their widths.
    pub config: LinInvConfig,
}

impl LinInvModel {
    /// Saves atomically (a temporary file renamed into place).
    ///
    /// # Errors
    /// I/O failures.
    pub fn save(&self, path: &Path) -> Result<(), LinInvError> {
        let tmp = path.with_extension("safetensors.tmp");
        let config = serde_json::to_string(&self.config).expect("config serialises");
        let mut store = SafetensorsStore::from_file(&tmp).overwrite(true).metadata(tm_coded::KIND_KEY, KIND).metadata(CONFIG_KEY, config);
        self.net.save_into(&mut store).map_err(|e| LinInvError::Model { path: path.into(), reason: e.to_string() })?;
        std::fs::rename(&tmp, path).map_err(|e| LinInvError::Io { path: path.into(), cause: e })
    }

    /// Loads a file written by [`LinInvModel::save`] onto `device`.
    ///
    /// # Errors
    /// Unreadable file, another network's file (named as such), tensors that do not fit the
    /// stored widths, non-finite weights.
    pub fn load(path: &Path, device: &Device) -> Result<LinInvModel, LinInvError> {
        let bad = |reason: String| LinInvError::Model { path: path.into(), reason };
        let bytes = std::fs::read(path).map_err(|e| LinInvError::Io { path: path.into(), cause: e })?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let meta: HashMap<String, String> = header.metadata().clone().unwrap_or_default();
        match meta.get(tm_coded::KIND_KEY).map(String::as_str) {
            Some(KIND) => {}
            Some(tm_coded::KIND) => return Err(bad("this is a 3D-CODED model; use it with --method 3dcoded".into())),
            _ if meta.contains_key(tm_model::checkpoint::CONFIG_METADATA_KEY) => {
                return Err(bad("this is a TransMatching checkpoint; use it with --method transmatch (LinInv needs its own model, e.g. models/lininv.safetensors)".into()))
            }
            other => return Err(bad(format!("not a LinInv model (network: {other:?})"))),
        }
        let config: LinInvConfig = serde_json::from_str(meta.get(CONFIG_KEY).ok_or_else(|| bad(format!("metadata has no {CONFIG_KEY}")))?)
            .map_err(|e| bad(format!("bad {CONFIG_KEY}: {e}")))?;
        config.check().map_err(&bad)?;
        let mut net = config.init(device);
        let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false).validate(true);
        net.load_from(&mut store).map_err(|e| bad(e.to_string()))?;
        if let Some(name) = tm_model::non_finite_parameter(&net) {
            return Err(bad(format!("tensor {name} holds NaN or infinite values")));
        }
        Ok(LinInvModel { net, config })
    }
}

#[cfg(test)]
mod tests;
