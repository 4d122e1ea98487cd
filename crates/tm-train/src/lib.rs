//! Training for transmatch (docs/method.md, "Training"): run configuration, data loading and batch
//! preparation, the loop with validation, atomic checkpoints and exact resume.
//!
//! Backend-generic: the caller picks the [`burn::prelude::Device`]; autodiff is taken from it.
#![warn(missing_docs)]

pub mod config;
pub mod data;
pub mod network_run;
mod run_dir;
pub mod trainer;

pub use config::{MixSource, TrainConfig};
pub use run_dir::{publish_checkpoint, RunLock};
pub use trainer::{train, LogLine, Progress, RunSummary, Trainer};

use std::path::{Path, PathBuf};

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// File I/O.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// Bad configuration.
    #[error("config: {0}")]
    Config(String),
    /// Bad training or validation data.
    #[error("data: {0}")]
    Data(String),
    /// A checkpoint that cannot be used.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The loss became NaN or infinite.
    #[error("{}: training diverged at step {step} (loss {loss}); resume from the last checkpoint with a lower lr or a gradient clip", run.display())]
    Diverged {
        /// The run directory.
        run: PathBuf,
        /// Step.
        step: usize,
        /// Loss value.
        loss: f32,
    },
    /// Shape I/O.
    #[error(transparent)]
    Geometry(#[from] tm_geom::IoError),
    /// Evaluation set.
    #[error(transparent)]
    Eval(#[from] tm_eval::pairs::EvalError),
    /// Model checkpoints.
    #[error(transparent)]
    Model(#[from] tm_model::CheckpointError),
}

impl TrainError {
    pub(crate) fn io(path: &Path, cause: std::io::Error) -> TrainError {
        TrainError::Io { path: path.to_path_buf(), cause }
    }
}
