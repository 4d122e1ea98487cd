//! Surfaces repaired for the stages that solve on them (eigenbases, geodesics, the surface fit):
//! vertices at one position welded into one, vertices no face uses set aside, faces with a
//! repeated corner, no area or a twin dropped. A triangle soup becomes the surface it draws; a
//! mesh that repeats its vertices (the copies in no face) becomes the intact mesh.
//!
//! Results on the repaired mesh are carried back to the vertices as given through [`Welded::of`]
//! and [`Welded::rep`].
use std::collections::{HashMap, HashSet};

use crate::mesh::{triangle_area, Mesh, Point};
use crate::spatial::PointIndex;

/// What [`weld`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WeldReport {
    /// Vertices merged into another at the same position.
    pub duplicates: usize,
    /// Vertices that no face uses (after welding).
    pub unreferenced: usize,
    /// Faces dropped: a repeated corner, zero area, or the same three corners as another.
    pub dropped_faces: usize,
}

impl WeldReport {
    /// True when nothing was repaired.
    pub fn is_clean(&self) -> bool {
        *self == WeldReport::default()
    }
}

/// A repaired mesh and the way back to the vertices as given.
#[derive(Debug, Clone)]
pub struct Welded {
    /// Positions and faces only: one vertex per distinct position that a kept face uses.
    pub mesh: Mesh,
    /// Vertex as given → repaired vertex, `[n_given]` (a vertex in no face: the repaired vertex
    /// nearest it).
    pub of: Vec<usize>,
    /// Repaired vertex → one vertex as given at its position, `[n_repaired]`.
    pub rep: Vec<usize>,
    /// What was changed.
    pub report: WeldReport,
}

impl Welded {
    /// The identity: `mesh` is kept as it is.
    pub fn identity(mesh: &Mesh) -> Welded {
        let n = mesh.points.len();
        Welded {
            mesh: Mesh { points: mesh.points.clone(), faces: mesh.faces.clone(), ..Default::default() },
            of: (0..n).collect(),
            rep: (0..n).collect(),
            report: WeldReport::default(),
        }
    }
}

/// Repairs `mesh` (see the module). A cloud (no faces) is returned as it is. Faces must be in
/// range ([`Mesh::validate`]).
pub fn weld(mesh: &Mesh) -> Welded {
    if mesh.faces.is_empty() {
        return Welded::identity(mesh);
    }
    let key = |p: &Point| p.map(|c| (c + 0.0).to_bits());
    // Each position's first vertex.
    let mut first: HashMap<[u32; 3], usize> = HashMap::with_capacity(mesh.points.len());
    let canon: Vec<usize> = (0..mesh.points.len()).map(|i| *first.entry(key(&mesh.points[i])).or_insert(i)).collect();
    let mut seen = HashSet::with_capacity(mesh.faces.len());
    let mut faces = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let g = f.map(|v| canon[v as usize]);
        if g[0] == g[1] || g[1] == g[2] || g[0] == g[2] {
            continue;
        }
        if triangle_area(&mesh.points[g[0]], &mesh.points[g[1]], &mesh.points[g[2]]) <= 0.0 {
            continue;
        }
        let mut sorted = g;
        sorted.sort_unstable();
        if seen.insert(sorted) {
            faces.push(g);
        }
    }
    let dropped_faces = mesh.faces.len() - faces.len();
    // Repaired vertices: the canonical vertices kept faces use, in order of first use.
    let mut new_of_canon = vec![usize::MAX; mesh.points.len()];
    let mut rep = Vec::new();
    let faces: Vec<[u32; 3]> = faces
        .iter()
        .map(|g| {
            g.map(|v| {
                if new_of_canon[v] == usize::MAX {
                    new_of_canon[v] = rep.len();
                    rep.push(v);
                }
                new_of_canon[v] as u32
            })
        })
        .collect();
    let duplicates = (0..mesh.points.len()).filter(|&i| canon[i] != i).count();
    let points: Vec<Point> = rep.iter().map(|&v| mesh.points[v]).collect();
    let unused: Vec<usize> = (0..mesh.points.len()).filter(|&i| canon[i] == i && new_of_canon[i] == usize::MAX).collect();
    let report = WeldReport { duplicates, unreferenced: unused.len(), dropped_faces };
    if report.is_clean() {
        return Welded::identity(mesh);
    }
    if points.is_empty() {
        // No face has any area: the vertices as a cloud.
        let mut w = Welded::identity(mesh);
        w.mesh.faces.clear();
        w.report = report;
        return w;
    }
    let index = PointIndex::new(&points);
    let of = (0..mesh.points.len())
        .map(|i| {
            let c = canon[i];
            if new_of_canon[c] != usize::MAX {
                new_of_canon[c]
            } else {
                index.nearest(&mesh.points[i]).0
            }
        })
        .collect();
    Welded { mesh: Mesh { points, faces, ..Default::default() }, of, rep, report }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_soup_and_repeated_vertices_become_the_intact_mesh() {
        let m = crate::fixtures::icosphere(2);
        // Every triangle with its own three vertices.
        let soup = Mesh {
            points: m.faces.iter().flat_map(|f| f.map(|v| m.points[v as usize])).collect(),
            faces: (0..m.faces.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect(),
            ..Default::default()
        };
        let w = weld(&soup);
        assert_eq!(w.mesh.points.len(), m.points.len());
        assert_eq!(w.mesh.faces.len(), m.faces.len());
        assert_eq!(w.report.duplicates, soup.points.len() - m.points.len());
        for (i, &r) in w.of.iter().enumerate() {
            assert_eq!(w.mesh.points[r], soup.points[i]);
        }
        // Every vertex repeated after the mesh, the copies in no face.
        let mut doubled = m.clone();
        doubled.points.extend(m.points.clone());
        let w = weld(&doubled);
        assert_eq!((w.mesh.points.len(), w.report.duplicates, w.report.unreferenced), (m.points.len(), m.points.len(), 0));
        assert!(w.of[m.points.len()..].iter().zip(&w.of[..m.points.len()]).all(|(a, b)| a == b));
        // A far vertex in no face goes to its nearest; a zero-area face and a twin are dropped.
        let mut extra = m.clone();
        extra.points.push([5.0, 0.0, 0.0]);
        extra.faces.push(extra.faces[0]);
        extra.faces.push([0, 0, 1]);
        let w = weld(&extra);
        assert_eq!(w.report, WeldReport { duplicates: 0, unreferenced: 1, dropped_faces: 2 });
        assert_eq!(w.mesh.faces.len(), m.faces.len());
        let near = w.of[m.points.len()];
        assert!(w.mesh.points[near][0] > 0.9);
        // An intact mesh is kept as it is.
        let w = weld(&m);
        assert!(w.report.is_clean() && w.mesh.points == m.points && w.mesh.faces == m.faces);
    }
}
