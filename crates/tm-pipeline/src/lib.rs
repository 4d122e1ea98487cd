//! The registration pipeline: inputs normalised into the model frame, one forward pass,
//! optional latent refinement, matching, and outputs mapped back to the caller's frame.
#![warn(missing_docs)]

pub mod loss;
pub mod refine;
pub mod registrar;

pub use refine::{refine_latents, RefineOptions, RefineOutcome};
pub use registrar::{MatchResult, PipelineError, Prepared, Registrar, RegistrarOptions, Registration};
