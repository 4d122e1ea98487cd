//! Supervised, unsupervised and sparse training of the network, resumable.
//!
//! Not built yet: issue #5. Latent refinement already lives in `tm-pipeline::refine`.
#![warn(missing_docs)]
