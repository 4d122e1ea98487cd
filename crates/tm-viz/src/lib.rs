//! PNG pictures of point clouds and meshes without a GPU or a window: z-buffered triangles or
//! splats with simple shading, front/side/back cameras, titled panels laid out in sheets,
//! correspondence colours and error heat maps, and cumulative error curves; and a
//! self-contained HTML report page with a sortable table and interactive 3D views ([`html`]).
//!
//! Plain arrays in, pixels out; never sees a tensor.
#![warn(missing_docs)]

pub mod colors;
pub mod curve;
pub mod html;
pub mod render;
pub mod sheet;

pub use colors::{correspondence_colors, error_colors};
pub use render::{render, Camera, View};
pub use sheet::{Panel, Sheet};
