//! What every refinement does to its two shapes first, and undoes after: each mesh repaired
//! ([`tm_geom::weld`]: duplicate vertices welded, vertices in no face and degenerate faces set
//! aside), then both put by one similarity at the size the stages' lengths are given for (a body
//! in metres: [`BODY_AREA`]), so that a scan in millimetres, at half size or far from the origin
//! is refined as the same body in metres would be.
use tm_geom::weld::{weld, Welded};
use tm_geom::{Mesh, Point};

/// Surface area (square units) that the refinement's lengths are tuned for: an adult body in
/// metres (the generated bodies have 1.3–2.3 m²).
pub const BODY_AREA: f64 = 1.7;

/// `p ↦ (p − centre) · scale`, computed in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Subtracted first (B's bounding-box centre).
    pub centre: [f64; 3],
    /// Then multiplied.
    pub scale: f64,
}

impl Similarity {
    /// Into the refinement's frame.
    pub fn apply(&self, p: &Point) -> Point {
        [0, 1, 2].map(|c| ((p[c] as f64 - self.centre[c]) * self.scale) as f32)
    }
    /// Back into the shapes' own frame.
    pub fn invert(&self, p: &Point) -> Point {
        [0, 1, 2].map(|c| (p[c] as f64 / self.scale + self.centre[c]) as f32)
    }
}

/// Total triangle area in f64.
fn area(m: &Mesh) -> f64 {
    m.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|v| m.points[v as usize].map(f64::from));
            let (u, w) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
            let x = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
            0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
        })
        .sum()
}

fn bbox(points: &[Point]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c] as f64);
            hi[c] = hi[c].max(p[c] as f64);
        }
    }
    (lo, hi)
}

/// Two repaired shapes in the refinement's frame.
pub struct Prepared {
    /// A repaired, in the frame.
    pub a: Welded,
    /// B repaired, in the frame.
    pub b: Welded,
    /// The frame.
    pub frame: Similarity,
}

/// Repairs `a` and `b` and moves both into one frame: B's bounding-box centre at the origin,
/// scaled so that the geometric mean of their areas is [`BODY_AREA`] (the diagonals of their
/// boxes where a shape has no faces).
pub fn prepare(a: &Mesh, b: &Mesh) -> Prepared {
    let (mut wa, mut wb) = rayon::join(|| weld(a), || weld(b));
    let (lo, hi) = bbox(&wb.mesh.points);
    let centre = [0, 1, 2].map(|c| if lo[c].is_finite() { 0.5 * (lo[c] + hi[c]) } else { 0.0 });
    let (aa, ab) = (area(&wa.mesh), area(&wb.mesh));
    let scale = if aa > 0.0 && ab > 0.0 {
        (BODY_AREA / (aa * ab).sqrt()).sqrt()
    } else {
        let diag = |m: &Mesh| {
            let (lo, hi) = bbox(&m.points);
            ((0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>()).sqrt()
        };
        let d = (diag(&wa.mesh) * diag(&wb.mesh)).sqrt();
        // A standing adult's box has a diagonal of about 1.9 m.
        if d > 0.0 && d.is_finite() {
            1.9 / d
        } else {
            1.0
        }
    };
    let frame = Similarity { centre, scale: if scale.is_finite() && scale > 0.0 { scale } else { 1.0 } };
    for m in [&mut wa.mesh, &mut wb.mesh] {
        for p in &mut m.points {
            *p = frame.apply(p);
        }
    }
    Prepared { a: wa, b: wb, frame }
}

impl Prepared {
    /// A map of the shapes as given (`[n_A]` → B vertices) as a map of the repaired ones.
    pub fn map_in(&self, map: &[usize]) -> Vec<usize> {
        self.a.rep.iter().map(|&v| self.b.of[map[v]]).collect()
    }
    /// Per-vertex flags of A as given, on the repaired A.
    pub fn flags_in(&self, flags: &[bool]) -> Vec<bool> {
        self.a.rep.iter().map(|&v| flags[v]).collect()
    }
    /// A map of the repaired shapes back onto the shapes as given.
    pub fn map_out(&self, map: &[usize]) -> Vec<usize> {
        self.a.of.iter().map(|&r| self.b.rep[map[r]]).collect()
    }
    /// Positions of A's vertices as given, in the frame, on the repaired A.
    pub fn positions_in(&self, x: &[Point]) -> Vec<Point> {
        self.a.rep.iter().map(|&v| self.frame.apply(&x[v])).collect()
    }
    /// Positions of the repaired A back for every vertex as given: a vertex moves as its
    /// repaired vertex does (`start` is where the vertices were before).
    pub fn positions_out(&self, fitted: &[Point], start: &[Point]) -> Vec<Point> {
        self.a
            .of
            .iter()
            .enumerate()
            .map(|(v, &r)| {
                let moved = self.frame.invert(&fitted[r]);
                let from = start[self.a.rep[r]];
                [0, 1, 2].map(|c| start[v][c] + (moved[c] - from[c]))
            })
            .collect()
    }
}
