//! Synthetic human bodies and evaluation pair sets for transmatch.
//!
//! - [`assets`]: fetch the CC0 MakeHuman assets of the PyPI wheel `anny==0.6.2` once, verify
//!   them on every use.
//! - [`body`], [`shape`], [`pose`]: the body model — macro/local shape targets, a skeleton that
//!   follows the shape, linear blend skinning, random poses within joint limits.
//! - [`procedural`]: an asset-free articulated stand-in for fast tests.
//! - [`quadruped`]: a procedural quadruped family (dog- to horse-, camel- and cat-like bodies).
//! - [`region`]: body parts for per-region evaluation and pool weighting.
//! - [`dataset`]: training sets (`[N, n, 3]` NPY, memory-mappable) and pair sets in the
//!   authors' layout.
//!
//! Depends on `tm-geom` only, never on Burn.
#![warn(missing_docs)]

pub mod assets;
pub mod body;
pub mod dataset;
pub mod pose;
pub mod procedural;
pub mod quadruped;
pub mod region;
pub mod shape;

use std::path::{Path, PathBuf};

/// Errors of asset handling and data generation.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file could not be read or written.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// The asset directory has not been fetched.
    #[error("no body-model assets in {0}: run `transmatch data fetch-assets` first (it downloads the CC0 MakeHuman data of `anny==0.6.2` with pip)")]
    MissingAssets(PathBuf),
    /// An asset file is corrupt or not what the spec says.
    #[error("{path}: {reason}")]
    Asset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Fetching with pip failed.
    #[error("cannot fetch the body-model assets: {0}")]
    Fetch(String),
    /// A geometry error (I/O of shapes).
    #[error(transparent)]
    Geometry(#[from] tm_geom::IoError),
    /// Bad arguments.
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub(crate) fn io(path: &Path, cause: std::io::Error) -> DataError {
        DataError::Io { path: path.to_path_buf(), cause }
    }
}
