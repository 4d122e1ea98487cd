//! Surfaces repaired for the stages that solve on them (eigenbases, geodesics, the surface fit):
//! vertices at one position welded into one, vertices no face uses set aside, faces with a
//! repeated corner, no area or a twin dropped, and connected pieces much smaller than the
//! largest one (debris) set aside. A triangle soup becomes the surface it draws; a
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
    /// Connected pieces set aside: fewer than [`MIN_PIECE_SHARE`] of the largest piece's
    /// vertices.
    pub pieces_dropped: usize,
}

/// A connected piece with fewer vertices than this share of the largest piece's is set aside.
pub const MIN_PIECE_SHARE: f64 = 0.1;

/// Keeps the connected pieces of `faces` (over vertices `0..rep.len()`) with at least
/// [`MIN_PIECE_SHARE`] of the largest one's vertices, renumbering the kept vertices in order;
/// `new_of` (canonical vertex → repaired vertex or `usize::MAX`) is updated to match.
fn drop_small_pieces(faces: Vec<[u32; 3]>, rep: Vec<usize>, new_of: &mut [usize]) -> (Vec<[u32; 3]>, Vec<usize>, usize) {
    let m = rep.len();
    let mut parent: Vec<usize> = (0..m).collect();
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for f in &faces {
        for k in 0..2 {
            let (a, b) = (root(&mut parent, f[k] as usize), root(&mut parent, f[k + 1] as usize));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let roots: Vec<usize> = (0..m).map(|v| root(&mut parent, v)).collect();
    let mut size = vec![0usize; m];
    for &r in &roots {
        size[r] += 1;
    }
    let largest = size.iter().copied().max().unwrap_or(0);
    let keep_root = |r: usize| size[r] as f64 >= MIN_PIECE_SHARE * largest as f64;
    let pieces = (0..m).filter(|&r| size[r] > 0).count();
    let kept_pieces = (0..m).filter(|&r| size[r] > 0 && keep_root(r)).count();
    if kept_pieces == pieces {
        return (faces, rep, 0);
    }
    let mut renumber = vec![usize::MAX; m];
    let mut kept = Vec::with_capacity(m);
    for v in 0..m {
        if keep_root(roots[v]) {
            renumber[v] = kept.len();
            kept.push(rep[v]);
        }
    }
    for n in new_of.iter_mut() {
        if *n != usize::MAX {
            *n = renumber[*n];
        }
    }
    let faces = faces.into_iter().filter(|f| keep_root(roots[f[0] as usize])).map(|f| f.map(|v| renumber[v as usize] as u32)).collect();
    (faces, kept, pieces - kept_pieces)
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
    // Pieces of less than a tenth of the largest one's vertices (scan debris, a floating
    // fragment) are set aside as well: their vertices take their nearest kept vertex's result.
    let (faces, rep, pieces_dropped) = drop_small_pieces(faces, rep, &mut new_of_canon);
    let duplicates = (0..mesh.points.len()).filter(|&i| canon[i] != i).count();
    let points: Vec<Point> = rep.iter().map(|&v| mesh.points[v]).collect();
    let unused: Vec<usize> = (0..mesh.points.len()).filter(|&i| canon[i] == i && new_of_canon[i] == usize::MAX).collect();
    let report = WeldReport { duplicates, unreferenced: unused.len(), dropped_faces, pieces_dropped };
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
        assert_eq!(w.report, WeldReport { duplicates: 0, unreferenced: 1, dropped_faces: 2, pieces_dropped: 0 });
        assert_eq!(w.mesh.faces.len(), m.faces.len());
        let near = w.of[m.points.len()];
        assert!(w.mesh.points[near][0] > 0.9);
        // A small floating fragment is set aside; its vertices go to the nearest kept vertex.
        let mut debris = m.clone();
        let base = debris.points.len() as u32;
        debris.points.extend([[3.0, 0.0, 0.0], [3.1, 0.0, 0.0], [3.0, 0.1, 0.0]]);
        debris.faces.push([base, base + 1, base + 2]);
        let w = weld(&debris);
        assert_eq!((w.report.pieces_dropped, w.mesh.points.len(), w.mesh.faces.len()), (1, m.points.len(), m.faces.len()));
        assert!(w.mesh.points[w.of[base as usize]][0] > 0.9);
        // Two pieces of one size are both kept.
        let mut two = m.clone();
        two.points.extend(m.points.iter().map(|p| [p[0] + 5.0, p[1], p[2]]));
        two.faces.extend(m.faces.iter().map(|f| f.map(|v| v + m.points.len() as u32)));
        assert!(weld(&two).report.is_clean());
        // An intact mesh is kept as it is.
        let w = weld(&m);
        assert!(w.report.is_clean() && w.mesh.points == m.points && w.mesh.faces == m.faces);
    }
}
