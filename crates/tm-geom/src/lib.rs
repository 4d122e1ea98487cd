//! Geometry and shape I/O for transmatch: point clouds and meshes, readers and writers for
//! PLY/OBJ/OFF/XYZ/NPY, kd-tree queries, the surface-area estimate of the paper, normalisation
//! into the model frame, sampling, augmentation, Chamfer distance and geodesics.
//!
//! Everything works on `f32` clouds stored as `&[[f32; 3]]` (`[n_points, 3]`). No Burn here: the
//! network crate converts these to tensors.
#![warn(missing_docs)]

pub mod area;
pub mod augment;
pub mod chamfer;
pub mod error;
pub mod fixtures;
pub mod frame;
pub mod geodesic;
pub mod io;
pub mod laplacian;
pub mod linalg;
pub mod memory;
pub mod mesh;
pub mod profile;
pub mod rigid;
pub mod sampling;
pub mod shard;
pub mod spatial;
pub mod weld;

pub use error::{GeomError, IoError};
pub use mesh::{Mesh, Point};
