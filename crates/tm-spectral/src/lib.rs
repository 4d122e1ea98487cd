//! Spectral refinement of correspondences (docs/method.md, "Spectral refinement"): the first
//! eigenpairs of a shape's Laplace–Beltrami operator ([`eigen`]) and ZoomOut, which sharpens a
//! point map by alternating between it and a functional map in growing eigenbases ([`zoomout`](mod@zoomout));
//! before it, geodesic landmark signatures put grossly wrong matches back ([`landmarks`]); after
//! it, A's surface is fitted onto B as rigidly as possible ([`deform`]), its ends (fingertips,
//! toes) pulled onto the ends of B they match ([`extremities`]).
#![warn(missing_docs)]

pub mod deform;
pub mod eigen;
pub mod extremities;
pub mod landmarks;
pub mod repair;
pub mod zoomout;

pub use eigen::{eigenbasis, Eigenbasis};
use std::sync::OnceLock;

use tm_geom::geodesic::Graph;
use tm_geom::Mesh;
pub use zoomout::{refine_disagreeing, refine_map, zoomout, SpectralPair, ZoomOutOptions};

/// Runs faer's dense and sparse kernels on the calling thread, for the whole process. The
/// spectral stages are already parallel at a coarser grain (the two shapes' eigenbases side by
/// side, the surface fit's rows, the pairs of a batch), and faer's own threads nested in them
/// cost more in synchronisation than they gain: on a 2-core AMD EPYC the eigenbasis of 6 890
/// vertices (100 pairs) took 0.46 s instead of 1.0 s and of 100 000 vertices 9.1 s instead of
/// 14.8 s (`transmatch bench --only eigen_7k_100 eigen_100k_100`). The `transmatch` binary and
/// the Python module call it once at start; a Rust program that uses faer itself may prefer not to.
pub fn sequential_kernels() {
    faer::set_global_parallelism(faer::Par::Seq);
}

/// A mesh with its edge graph, built once for every step that measures geodesics on it (the
/// landmarks, the ends, the surface fit's reach around them).
pub struct Surface<'a> {
    mesh: &'a Mesh,
    graph: Graph,
    /// Its ends ([`extremities::ends_on`]) and their distances (`[n_ends × n]`), found the
    /// first time they are asked for: they do not depend on any map.
    ends: OnceLock<(Vec<usize>, Vec<f32>)>,
    /// The surface fit's stiffness of the mesh ([`deform`]), built the first time it is asked for.
    stiffness: OnceLock<deform::Stiffness>,
}

impl<'a> Surface<'a> {
    /// The mesh's edge graph ([`Graph::from_mesh`]).
    ///
    /// # Errors
    /// A mesh without faces, or faces out of range.
    pub fn new(mesh: &'a Mesh) -> Result<Surface<'a>, SpectralError> {
        Ok(Surface { mesh, graph: Graph::from_mesh(mesh)?, ends: OnceLock::new(), stiffness: OnceLock::new() })
    }

    /// The mesh.
    pub fn mesh(&self) -> &'a Mesh {
        self.mesh
    }

    /// Its edge graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Its ends ([`extremities::ends_on`]) and each one's geodesic distances to every vertex
    /// (`[n_ends × n]`, row k for end k), computed once.
    pub fn ends(&self) -> (&[usize], &[f32]) {
        let (ends, distances) = self.ends.get_or_init(|| {
            let ends = extremities::ends_on(self);
            let distances = if ends.is_empty() { Vec::new() } else { self.graph.distances_from(&ends) };
            (ends, distances)
        });
        (ends, distances)
    }

    /// The surface fit's rings, masses and analysed system ([`deform`]), built once.
    ///
    /// # Errors
    /// A mesh whose Laplacian cannot be built or analysed.
    pub(crate) fn stiffness(&self) -> Result<&deform::Stiffness, SpectralError> {
        if let Some(s) = self.stiffness.get() {
            return Ok(s);
        }
        let built = deform::Stiffness::new(self.mesh)?;
        Ok(self.stiffness.get_or_init(|| built))
    }

    /// The geodesic distances from each of `vertices` to every vertex (`[len × n]`), copied from
    /// [`Surface::ends`]' when all of them are ends.
    pub fn distances_from(&self, vertices: &[usize]) -> Vec<f32> {
        let (ends, distances) = self.ends();
        let n = self.mesh.points.len();
        let rows: Option<Vec<usize>> = vertices.iter().map(|v| ends.iter().position(|e| e == v)).collect();
        match rows {
            Some(rows) => rows.iter().flat_map(|&k| distances[k * n..(k + 1) * n].iter().copied()).collect(),
            None => self.graph.distances_from(vertices),
        }
    }
}

/// Errors of the spectral tools.
#[derive(Debug, thiserror::Error)]
pub enum SpectralError {
    /// The shape cannot give a Laplacian.
    #[error(transparent)]
    Geometry(#[from] tm_geom::GeomError),
    /// The operator could not be factorised (a shape without a surface).
    #[error("the Laplacian could not be factorised ({0}); the shape may have no surface to speak of")]
    Factorisation(String),
    /// Fewer points than eigenfunctions asked for, or a map of the wrong size.
    #[error("{0}")]
    Invalid(String),
}
