//! PNG pictures of point clouds and meshes, correspondence colours, error heat maps.
//!
//! Not built yet: issue #7. Plain arrays in, pixels out; never sees a tensor.
#![warn(missing_docs)]
