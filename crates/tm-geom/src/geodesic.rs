//! Geodesic distances: Dijkstra over a weighted graph built from mesh edges (weights = edge
//! lengths) or from a symmetric k-nearest-neighbour graph for clouds without faces.
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rayon::prelude::*;

use crate::error::GeomError;
use crate::mesh::{dist_sq, Mesh, Point};
use crate::spatial::PointIndex;

/// A symmetric weighted graph in compressed sparse row form.
#[derive(Debug, Clone)]
pub struct Graph {
    offsets: Vec<usize>,
    neighbors: Vec<u32>,
    weights: Vec<f32>,
}

#[derive(Copy, Clone, PartialEq)]
struct State {
    dist: f32,
    node: u32,
}
impl Eq for State {}
impl Ord for State {
    fn cmp(&self, other: &Self) -> Ordering {
        other.dist.total_cmp(&self.dist).then_with(|| self.node.cmp(&other.node))
    }
}
impl PartialOrd for State {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Graph {
    /// Builds a graph from undirected edges `(a, b)` over `n` nodes, weight = Euclidean length.
    /// Duplicate edges are merged.
    fn from_edges(points: &[Point], mut edges: Vec<(u32, u32)>) -> Graph {
        let n = points.len();
        for e in edges.iter_mut() {
            if e.0 > e.1 {
                *e = (e.1, e.0);
            }
        }
        edges.retain(|e| e.0 != e.1);
        edges.sort_unstable();
        edges.dedup();
        let mut degree = vec![0usize; n + 1];
        for &(a, b) in &edges {
            degree[a as usize + 1] += 1;
            degree[b as usize + 1] += 1;
        }
        for i in 0..n {
            degree[i + 1] += degree[i];
        }
        let offsets = degree;
        let mut fill = offsets.clone();
        let mut neighbors = vec![0u32; offsets[n]];
        let mut weights = vec![0f32; offsets[n]];
        for &(a, b) in &edges {
            let w = dist_sq(&points[a as usize], &points[b as usize]).sqrt();
            for (u, v) in [(a, b), (b, a)] {
                let slot = &mut fill[u as usize];
                neighbors[*slot] = v;
                weights[*slot] = w;
                *slot += 1;
            }
        }
        Graph { offsets, neighbors, weights }
    }

    /// The edge graph of a triangle mesh.
    ///
    /// # Errors
    /// A mesh without faces, or faces out of range.
    pub fn from_mesh(mesh: &Mesh) -> Result<Graph, GeomError> {
        if mesh.faces.is_empty() {
            return Err(GeomError::InvalidArgument("mesh has no faces: use a k-NN graph".into()));
        }
        mesh.validate()?;
        let edges = mesh.faces.iter().flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])]).collect();
        Ok(Graph::from_edges(&mesh.points, edges))
    }

    /// The edge graph of a mesh plus, for every pair of triangles sharing an edge, the chord
    /// between their two opposite vertices: twice the directions of the plain edge graph, so
    /// paths zig-zag much less (on a regular triangulation the worst overestimate drops from
    /// 15 % to 3.5 %). The evaluation protocol of the paper uses [`Graph::from_mesh`].
    ///
    /// # Errors
    /// As [`Graph::from_mesh`].
    pub fn from_mesh_extended(mesh: &Mesh) -> Result<Graph, GeomError> {
        let base = Graph::from_mesh(mesh)?;
        let mut opposite: std::collections::HashMap<(u32, u32), Vec<u32>> = std::collections::HashMap::new();
        for f in &mesh.faces {
            for k in 0..3 {
                let (a, b, c) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
                opposite.entry((a.min(b), a.max(b))).or_default().push(c);
            }
        }
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(base.neighbors.len());
        for u in 0..base.len() {
            for e in base.offsets[u]..base.offsets[u + 1] {
                edges.push((u as u32, base.neighbors[e]));
            }
        }
        for ops in opposite.values() {
            for i in 0..ops.len() {
                for j in i + 1..ops.len() {
                    edges.push((ops[i], ops[j]));
                }
            }
        }
        Ok(Graph::from_edges(&mesh.points, edges))
    }

    /// The symmetric `k`-nearest-neighbour graph of a cloud (an edge wherever either point is
    /// among the other's `k` nearest).
    ///
    /// # Errors
    /// Fewer than `k + 1` points.
    pub fn knn(points: &[Point], k: usize) -> Result<Graph, GeomError> {
        if points.len() < k + 1 || k == 0 {
            return Err(GeomError::TooFewPoints { needed: k + 1, got: points.len() });
        }
        let index = PointIndex::new(points);
        let edges: Vec<(u32, u32)> = points
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, p)| index.k_nearest(p, k + 1).into_iter().map(move |(j, _)| (i as u32, j as u32)))
            .collect();
        Ok(Graph::from_edges(points, edges))
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// True for a graph with no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Shortest-path distances from `source` to every node (`f32::INFINITY` if unreachable).
    ///
    /// # Panics
    /// If `source` is not a node.
    pub fn dijkstra(&self, source: usize) -> Vec<f32> {
        self.search(source, |_, _| false)
    }

    /// Whether `pred` holds for a node within `radius` of `source` (along the graph); the nodes
    /// are tried nearest first and the search stops at the first that passes.
    ///
    /// # Panics
    /// If `source` is not a node.
    pub fn any_within(&self, source: usize, radius: f32, mut pred: impl FnMut(usize) -> bool) -> bool {
        let mut found = false;
        self.search(source, |u, d| {
            found = d <= radius && pred(u);
            found || d > radius
        });
        found
    }

    /// The neighbours of node `u`.
    ///
    /// # Panics
    /// If `u` is not a node.
    pub fn neighbours(&self, u: usize) -> impl Iterator<Item = usize> + '_ {
        self.neighbors[self.offsets[u]..self.offsets[u + 1]].iter().map(|&v| v as usize)
    }

    /// Shortest-path distances from `source` to each of `targets` (`f32::INFINITY` if
    /// unreachable), the same values as [`Self::dijkstra`] gives; the search stops once every
    /// target is settled, so near targets cost a small ball of the graph instead of all of it.
    ///
    /// # Panics
    /// If `source` or a target is not a node.
    pub fn dijkstra_to(&self, source: usize, targets: &[usize]) -> Vec<f32> {
        let mut wanted = vec![false; self.len()];
        let mut left = 0usize;
        for &t in targets {
            if !std::mem::replace(&mut wanted[t], true) {
                left += 1;
            }
        }
        let dist = self.search(source, |u, _| {
            if std::mem::take(&mut wanted[u]) {
                left -= 1;
            }
            left == 0
        });
        targets.iter().map(|&t| dist[t]).collect()
    }

    /// Dijkstra from `source`; `settled(u, d)` is told each node and its distance as it becomes
    /// final and stops the search by returning true. Distances of nodes not settled by then are upper
    /// bounds (or infinite).
    fn search(&self, source: usize, mut settled: impl FnMut(usize, f32) -> bool) -> Vec<f32> {
        let mut dist = vec![f32::INFINITY; self.len()];
        let mut heap = BinaryHeap::new();
        dist[source] = 0.0;
        heap.push(State { dist: 0.0, node: source as u32 });
        while let Some(State { dist: d, node }) = heap.pop() {
            let u = node as usize;
            if d > dist[u] {
                continue;
            }
            if settled(u, d) {
                break;
            }
            for e in self.offsets[u]..self.offsets[u + 1] {
                let v = self.neighbors[e] as usize;
                let nd = d + self.weights[e];
                if nd < dist[v] {
                    dist[v] = nd;
                    heap.push(State { dist: nd, node: v as u32 });
                }
            }
        }
        dist
    }

    /// Distances from many sources, in parallel: row `r` holds the distances from `sources[r]`,
    /// flattened `[n_sources, n_nodes]`.
    pub fn distances_from(&self, sources: &[usize]) -> Vec<f32> {
        let n = self.len();
        let mut out = vec![0f32; sources.len() * n];
        out.par_chunks_mut(n.max(1)).zip(sources.par_iter()).for_each(|(row, &s)| row.copy_from_slice(&self.dijkstra(s)));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean and worst relative error against great circles, over pairs farther than 0.5 rad.
    fn sphere_errors(graph: &Graph, points: &[Point], sources: &[usize]) -> (f32, f32) {
        let d = graph.distances_from(sources);
        let n = graph.len();
        let (mut sum, mut count, mut worst) = (0f64, 0usize, 0f32);
        for (r, &s) in sources.iter().enumerate() {
            let a = points[s];
            for (j, b) in points.iter().enumerate() {
                let exact = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos();
                if exact > 0.5 {
                    let rel = (d[r * n + j] - exact).abs() / exact;
                    sum += rel as f64;
                    count += 1;
                    worst = worst.max(rel);
                }
            }
        }
        ((sum / count as f64) as f32, worst)
    }

    #[test]
    fn sphere_geodesics_match_great_circles() {
        let mesh = crate::fixtures::icosphere(5);
        let sources = [0usize, 17, 500, 4000];
        // Extended graph: within 2 % on average, 5 % at worst.
        let (mean, worst) = sphere_errors(&Graph::from_mesh_extended(&mesh).unwrap(), &mesh.points, &sources);
        assert!(mean < 0.02 && worst < 0.05, "extended: mean {mean}, worst {worst}");
        // Plain edges (the paper's protocol) overestimate more, by the lattice's zig-zag.
        let (mean_e, worst_e) = sphere_errors(&Graph::from_mesh(&mesh).unwrap(), &mesh.points, &sources);
        assert!(mean_e < 0.10 && worst_e < 0.25 && mean_e > mean, "edges: mean {mean_e}, worst {worst_e}");
    }

    #[test]
    fn early_stopping_dijkstra_gives_the_full_search_values() {
        let mesh = crate::fixtures::icosphere(4);
        let graph = Graph::from_mesh(&mesh).unwrap();
        let n = graph.len();
        for (source, targets) in [(0usize, vec![1usize, 2, 2, 0]), (17, vec![n - 1]), (300, (0..n).step_by(7).collect()), (5, vec![])] {
            let full = graph.dijkstra(source);
            let got = graph.dijkstra_to(source, &targets);
            assert_eq!(got.len(), targets.len());
            for (&t, &d) in targets.iter().zip(&got) {
                assert_eq!(d.to_bits(), full[t].to_bits(), "source {source}, target {t}");
            }
        }
        // Unreachable targets: a graph of two separate triangles.
        let two = Mesh {
            points: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [5.0, 0.0, 0.0], [6.0, 0.0, 0.0], [5.0, 1.0, 0.0]],
            faces: vec![[0, 1, 2], [3, 4, 5]],
            ..Default::default()
        };
        let g = Graph::from_mesh(&two).unwrap();
        assert_eq!(g.dijkstra_to(0, &[2, 4]), vec![1.0, f32::INFINITY]);
    }

    #[test]
    fn knn_graph_on_sphere_is_close_too() {
        let pts = crate::fixtures::sphere(4000, 5);
        let graph = Graph::knn(&pts, 8).unwrap();
        assert!(graph.dijkstra(0).iter().all(|x| x.is_finite()), "k-NN graph is connected");
        let (mean, worst) = sphere_errors(&graph, &pts, &[0, 1000]);
        assert!(mean < 0.08 && worst < 0.3, "mean {mean}, worst {worst}");
    }

    #[test]
    fn faceless_mesh_is_an_error() {
        assert!(Graph::from_mesh(&Mesh::from_points(vec![[0.0; 3]; 3])).is_err());
        assert!(Graph::knn(&[[0.0; 3]; 3], 8).is_err());
    }
}
