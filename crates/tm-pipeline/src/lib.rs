//! The registration pipeline: inputs normalised into the model frame, one forward pass,
//! optional latent refinement, matching, and outputs mapped back to the caller's frame.
//!
//! # Example: register, match and fit from Rust
//!
//! ```
//! use burn::prelude::Device;
//! use tm_pipeline::{RefineOptions, Registrar, RegistrarOptions};
//!
//! // A trained network would come from `tm_model::load_checkpoint("models/paper.safetensors", None, &device)`;
//! // a small random one keeps this example self-contained.
//! let device = Device::flex();
//! let config = tm_model::TransMatchConfig::new().with_d_model(16).with_n_heads(2).with_d_ff(32)
//!     .with_n_latents(4).with_n_encoder_layers(1).with_n_decoder_layers(1);
//! let model = config.init(&device);
//! let registrar = Registrar::new(model, device, RegistrarOptions::default());
//!
//! // Two clouds in any units and sampling (here: points on spheres of different sizes).
//! let source = tm_geom::fixtures::sphere(300, 1);
//! let target: Vec<[f32; 3]> = tm_geom::fixtures::sphere(500, 2).iter().map(|p| [p[0] * 2.0, p[1] * 2.0, p[2] * 2.0]).collect();
//!
//! // One forward pass: the source's points, in its order, moved onto the target (target units).
//! let reg = registrar.register(&source, &target)?;
//! assert_eq!(reg.registered.len(), source.len());
//!
//! // Dense correspondence A → B (bidirectional, docs/method.md): one index into B per point of A.
//! let m = registrar.match_pair(&source, &target, false)?;
//! assert!(m.a_to_b.iter().all(|&j| j < target.len()));
//!
//! // With latent refinement (docs/method.md uses 100 steps).
//! let refined = Registrar::new(registrar.model().clone(), registrar.device().clone(),
//!     RegistrarOptions { refine: Some(RefineOptions { steps: 2, ..Default::default() }), ..Default::default() });
//! let reg = refined.register(&source, &target)?;
//! assert_eq!(reg.refine_losses.len(), 2);
//! # Ok::<(), tm_pipeline::PipelineError>(())
//! ```
#![warn(missing_docs)]

mod cache;
mod decoding;
pub mod loss;
pub mod orient;
pub mod refine;
pub mod registrar;

pub use orient::{reference_core, Orientation, Oriented, Reference};
pub use refine::{refine_latents, refine_latents_batch, RefineOptions, RefineOutcome, RefineProblem};
pub use registrar::{Decoding, MatchResult, Matching, PipelineError, Prepared, Registrar, RegistrarOptions, Registration, SurfaceNormals};
