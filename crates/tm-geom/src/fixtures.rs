//! Small seeded shapes for tests, benchmarks and examples.
use rand::{Rng, SeedableRng};

use crate::mesh::{Mesh, Point};

fn rng(seed: u64) -> rand::rngs::StdRng {
    rand::rngs::StdRng::seed_from_u64(seed)
}

/// `n` points uniform in the unit cube `[0, 1]³`.
pub fn random_cube(n: usize, seed: u64) -> Vec<Point> {
    let mut r = rng(seed);
    (0..n).map(|_| [r.random(), r.random(), r.random()]).collect()
}

/// `n` points uniform in the unit square of the `y = 0` plane.
pub fn random_square(n: usize, seed: u64) -> Vec<Point> {
    let mut r = rng(seed);
    (0..n).map(|_| [r.random(), 0.0, r.random()]).collect()
}

/// `n` points uniform on the unit sphere.
pub fn sphere(n: usize, seed: u64) -> Vec<Point> {
    use rand_distr::{Distribution, StandardNormal};
    let mut r = rng(seed);
    (0..n)
        .map(|_| {
            let v: [f32; 3] = [StandardNormal.sample(&mut r), StandardNormal.sample(&mut r), StandardNormal.sample(&mut r)];
            let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
            v.map(|c| c / norm)
        })
        .collect()
}

/// A `k × k` grid in the `y = 0` plane with the given spacing, starting at the origin.
pub fn grid_plane(k: usize, spacing: f32) -> Vec<Point> {
    (0..k).flat_map(|i| (0..k).map(move |j| [i as f32 * spacing, 0.0, j as f32 * spacing])).collect()
}

/// The regular tetrahedron with unit-length coordinates.
pub fn tetrahedron() -> Mesh {
    Mesh {
        points: vec![[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]],
        faces: vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
        ..Default::default()
    }
}

/// A unit icosphere: the icosahedron subdivided `levels` times, vertices on the sphere.
pub fn icosphere(levels: usize) -> Mesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut points: Vec<Point> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let normalize = |p: Point| {
        let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        p.map(|c| c / n)
    };
    points = points.into_iter().map(normalize).collect();
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::with_capacity(faces.len() * 4);
        let mut midpoint = |a: u32, b: u32, points: &mut Vec<Point>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                let (pa, pb) = (points[a as usize], points[b as usize]);
                points.push(normalize([(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, (pa[2] + pb[2]) / 2.0]));
                (points.len() - 1) as u32
            })
        };
        for [a, b, c] in faces {
            let ab = midpoint(a, b, &mut points);
            let bc = midpoint(b, c, &mut points);
            let ca = midpoint(c, a, &mut points);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    Mesh { points, faces, ..Default::default() }
}
