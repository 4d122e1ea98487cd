//! The TransMatching registration network (Trappolini et al., NeurIPS 2021) in Burn 0.22:
//! a Perceiver-style encoder that reads the target cloud into `L` latent vectors, and a decoder
//! that moves every source point onto the target, with *surface attention* (keys weighted by
//! the surface area each point stands for) wherever keys are points.
//!
//! The specification is `docs/method.md`; parameter names follow the authors' PyTorch
//! release so their checkpoints import ([`checkpoint`]). Backend-generic: the backend travels
//! inside the `Device`.
#![warn(missing_docs)]

pub mod attention;
mod blocks;
pub mod bridge;
pub mod checkpoint;
pub mod config;
pub mod cpu;
mod decoder;
mod encoder;
mod layer;
pub mod transmatch;

pub use checkpoint::{load_checkpoint, non_finite_parameter, save_checkpoint, CheckpointError};
pub use config::TransMatchConfig;
pub use layer::SelfKeys;
pub use tm_attention::{composite_surface_attention, surface_attention};
pub use transmatch::{DecoderTrace, TransMatch};
