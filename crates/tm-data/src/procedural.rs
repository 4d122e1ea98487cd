//! An asset-free articulated body: a subdivided sphere grown into a torso with a head, two arms
//! and two legs, each limb bent at a shoulder/hip and an elbow/knee with smooth skinning weights.
//! Closed, genus 0 and connected (so geodesics work), deterministic under its seeds. Unit tests
//! and CI use it so they never depend on the asset fetch; it is not a human body model.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use tm_geom::Point;

use crate::region::Region;
use tm_geom::linalg;

/// A 3-vector of the rig maths.
type V3 = linalg::Vec3<f64>;
/// A 3×3 matrix of the rig maths.
type M3 = linalg::Mat3<f64>;

/// Subdivision level of the icosphere (2 562 vertices at 4).
pub const LEVEL: usize = 4;

/// Limb axes in the rest pose (unit), in the output frame (Y up, +Z front).
const LIMBS: [(&str, V3); 5] = [
    ("head", [0.0, 1.0, 0.0]),
    ("arm.L", [0.94, -0.34, 0.0]),
    ("arm.R", [-0.94, -0.34, 0.0]),
    ("leg.L", [0.2, -0.98, 0.0]),
    ("leg.R", [-0.2, -0.98, 0.0]),
];

/// Sphere, faces and per-vertex limb weights of the procedural body.
pub struct ProceduralBody {
    dirs: Vec<V3>,
    /// Triangles, `[n_faces, 3]`.
    pub faces: Vec<[u32; 3]>,
    /// Per vertex, the limb it belongs to and how far along it (0 at the torso, 1 at the tip).
    limb: Vec<Option<(usize, f64)>>,
}

/// Identity (shape) parameters: limb lengths and torso size.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ProceduralShape {
    /// Torso radius (metres).
    pub torso: f64,
    /// Length of each limb of [`LIMBS`].
    pub lengths: [f64; 5],
    /// Limb thickness factor.
    pub thickness: f64,
}

impl Default for ProceduralBody {
    fn default() -> Self {
        Self::new()
    }
}

impl ProceduralBody {
    /// Builds the sphere and assigns every vertex to a limb cone or the torso.
    pub fn new() -> Self {
        let sphere = tm_geom::fixtures::icosphere(LEVEL);
        let dirs: Vec<V3> = sphere
            .points
            .iter()
            .map(|p| {
                let v = [p[0] as f64, p[1] as f64, p[2] as f64];
                let n = linalg::norm(&v);
                [v[0] / n, v[1] / n, v[2] / n]
            })
            .collect();
        let limb = dirs
            .iter()
            .map(|d| {
                let (k, c) =
                    LIMBS.iter().enumerate().map(|(k, l)| (k, linalg::dot(d, &l.1))).max_by(|a, b| a.1.total_cmp(&b.1)).expect("limbs");
                let start = 0.8;
                (c > start).then(|| (k, ((c - start) / (1.0 - start)).min(1.0)))
            })
            .collect();
        ProceduralBody { dirs, faces: sphere.faces, limb }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// True when empty (never, for a built body).
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    /// The body part of every vertex: head, arms split into upper arm / forearm / hand along
    /// the limb, legs into leg / foot, the rest torso.
    pub fn regions(&self) -> Vec<Region> {
        self.limb
            .iter()
            .map(|l| match *l {
                None => Region::Torso,
                Some((0, _)) => Region::Head,
                Some((1 | 2, t)) if t < 0.45 => Region::UpperArms,
                Some((1 | 2, t)) if t < 0.85 => Region::Forearms,
                Some((1 | 2, _)) => Region::Hands,
                Some((_, t)) if t < 0.85 => Region::Legs,
                Some(_) => Region::Feet,
            })
            .collect()
    }

    /// A random identity.
    pub fn random_shape(seed: u64) -> ProceduralShape {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let arm = rng.random_range(0.55..0.75);
        let leg = rng.random_range(0.75..0.95);
        ProceduralShape {
            torso: rng.random_range(0.22..0.3),
            lengths: [rng.random_range(0.18..0.26), arm, arm, leg, leg],
            thickness: rng.random_range(0.8..1.2),
        }
    }

    /// The body of `shape` with joint bends drawn from `pose_seed` (0 = rest pose), in metres.
    pub fn generate(&self, shape: &ProceduralShape, pose_seed: u64) -> Vec<Point> {
        let mut rng = ChaCha8Rng::seed_from_u64(pose_seed);
        // Per limb: base bend (shoulder/hip) and middle bend (elbow/knee), about axes ⟂ the limb.
        let bends: Vec<(M3, M3)> = LIMBS
            .iter()
            .map(|(_, axis)| {
                if pose_seed == 0 {
                    return (linalg::identity(), linalg::identity());
                }
                let side = linalg::cross(axis, &[0.0, 0.0, 1.0]);
                let side = if linalg::norm(&side) < 1e-6 { [1.0, 0.0, 0.0] } else { side };
                let n = linalg::norm(&side);
                let side = [side[0] / n, side[1] / n, side[2] / n];
                let a = rng.random_range(-0.9..0.9);
                let b = rng.random_range(0.0..1.3);
                (linalg::axis_angle(&side, a), linalg::axis_angle(&[0.0, 0.0, 1.0], b * if axis[0] >= 0.0 { 1.0 } else { -1.0 }))
            })
            .collect();
        let yaw = if pose_seed == 0 { 0.0 } else { rng.random_range(-0.3..0.3) };
        let root = linalg::ry(yaw);
        self.dirs
            .iter()
            .zip(&self.limb)
            .map(|(d, limb)| {
                let r = shape.torso;
                let mut p = [d[0] * r, d[1] * r * 1.5, d[2] * r * 0.7];
                if let Some((k, t)) = *limb {
                    let axis = LIMBS[k].1;
                    let base = [axis[0] * r, axis[1] * r * 1.5, axis[2] * r * 0.7];
                    let along = t * shape.lengths[k];
                    let radial = linalg::sub(
                        d,
                        &[axis[0] * linalg::dot(d, &axis), axis[1] * linalg::dot(d, &axis), axis[2] * linalg::dot(d, &axis)],
                    );
                    let thick = 0.35 * shape.thickness * (1.0 - 0.3 * t);
                    let rest = linalg::add(
                        &linalg::add(&base, &[axis[0] * along, axis[1] * along, axis[2] * along]),
                        &[radial[0] * r * thick * 2.0, radial[1] * r * thick * 2.0, radial[2] * r * thick * 2.0],
                    );
                    // Smooth skinning: base bend fades in over the first 20 %, the middle one around 50 %.
                    let w1 = smooth(t / 0.2);
                    let w2 = smooth((t - 0.4) / 0.2);
                    let mid = linalg::add(
                        &base,
                        &[axis[0] * 0.5 * shape.lengths[k], axis[1] * 0.5 * shape.lengths[k], axis[2] * 0.5 * shape.lengths[k]],
                    );
                    let (b1, b2) = &bends[k];
                    let q = blend(&rest, &mid, b2, w2);
                    p = blend(&q, &base, b1, w1);
                }
                let p = linalg::apply(&root, &p);
                [p[0] as f32, (p[1] + 0.9) as f32, p[2] as f32]
            })
            .collect()
    }
}

fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Linear blend between `p` and `p` rotated by `rot` about `centre`.
fn blend(p: &V3, centre: &V3, rot: &M3, w: f64) -> V3 {
    let moved = linalg::add(&linalg::apply(rot, &linalg::sub(p, centre)), centre);
    [p[0] + w * (moved[0] - p[0]), p[1] + w * (moved[1] - p[1]), p[2] + w * (moved[2] - p[2])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_bodies_are_deterministic_and_closed() {
        let body = ProceduralBody::new();
        let shape = ProceduralBody::random_shape(7);
        let a = body.generate(&shape, 3);
        assert_eq!(a, body.generate(&shape, 3));
        assert_ne!(a, body.generate(&shape, 4));
        // Euler characteristic of a closed genus-0 surface.
        let mut edges = std::collections::HashSet::new();
        for f in &body.faces {
            for k in 0..3 {
                let (u, v) = (f[k], f[(k + 1) % 3]);
                edges.insert((u.min(v), u.max(v)));
            }
        }
        assert_eq!(body.len() as i64 - edges.len() as i64 + body.faces.len() as i64, 2);
        // Limbs grow: the rest body is taller than the torso alone.
        let rest = body.generate(&shape, 0);
        let ext = tm_geom::frame::extent(&rest, 1);
        assert!(ext > 1.2 && ext < 2.2, "height {ext}");
        // Bends keep limb lengths roughly (no exploded vertices).
        let posed_ext = (0..3).map(|k| tm_geom::frame::extent(&a, k)).fold(0.0f32, f32::max);
        assert!(posed_ext < 2.5, "{posed_ext}");
    }
}
