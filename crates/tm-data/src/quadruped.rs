//! A procedural quadruped family: a subdivided sphere grown into a torso (with an optional
//! hump), a neck carrying the head and snout, a tail and four legs of three bones each, posed by
//! linear blend skinning along each bone chain. Proportions span dog-, horse-, camel- and
//! cat-like bodies; poses come from walk / trot / gallop cycles or random joint angles within
//! limits. Every body shares one topology (10 242 vertices, closed, genus 0, connected), so
//! vertex ids are the ground truth between any two of them.
//!
//! Frame: metres, Y up, +Z the direction the animal faces, feet on `y = 0` in the rest pose.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use tm_geom::linalg;
use tm_geom::Point;

use crate::region::Region;

type V3 = linalg::Vec3<f64>;
type M3 = linalg::Mat3<f64>;

/// Subdivision level of the icosphere (10 242 vertices at 5).
pub const LEVEL: usize = 5;

/// The appendages grown out of the sphere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    Neck,
    Tail,
    FrontLeft,
    FrontRight,
    HindLeft,
    HindRight,
}

impl Part {
    fn is_leg(self) -> bool {
        !matches!(self, Part::Neck | Part::Tail)
    }
    fn is_front_leg(self) -> bool {
        matches!(self, Part::FrontLeft | Part::FrontRight)
    }
}

/// Per appendage: its direction on the sphere (the centre of the cone of vertices it takes) and
/// the cosine where that cone starts (a wider cone gives it more vertices). The cones are
/// disjoint.
const PARTS: [(Part, V3, f64); 6] = [
    (Part::Neck, [0.0, 0.5, 0.866], 0.82),
    (Part::Tail, [0.0, 0.3, -0.954], 0.93),
    (Part::FrontLeft, [0.45, -0.7, 0.55], 0.9),
    (Part::FrontRight, [-0.45, -0.7, 0.55], 0.9),
    (Part::HindLeft, [0.45, -0.7, -0.55], 0.9),
    (Part::HindRight, [-0.45, -0.7, -0.55], 0.9),
];

/// Share of an appendage (from the torso) over which it blends out of the torso surface.
const ROOT_BLEND: f64 = 0.12;
/// Share at the tip that is a rounded cap.
const CAP: f64 = 0.07;

/// Identity parameters of one animal (metres, radians).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct QuadrupedShape {
    /// The family it is closest to (`dog`, `horse`, `camel`, `cat`).
    pub family: &'static str,
    /// Torso half-width, half-height, half-length.
    pub torso: [f64; 3],
    /// Height of the hump on the back (0: none).
    pub hump: f64,
    /// Leg length, hip to ground.
    pub leg_length: f64,
    /// Leg radius at the knee.
    pub leg_radius: f64,
    /// Neck length.
    pub neck_length: f64,
    /// Neck elevation above the horizontal.
    pub neck_angle: f64,
    /// Neck radius.
    pub neck_radius: f64,
    /// Head length, skull to snout tip.
    pub head_length: f64,
    /// Skull radius.
    pub head_radius: f64,
    /// Snout tip radius as a share of the skull's.
    pub snout: f64,
    /// Tail length.
    pub tail_length: f64,
    /// Tail radius at the root.
    pub tail_radius: f64,
}

/// The family presets: the corners of the shape space.
pub const FAMILIES: [&str; 4] = ["dog", "horse", "camel", "cat"];

impl QuadrupedShape {
    /// A family's typical animal.
    ///
    /// # Panics
    /// On a name not in [`FAMILIES`].
    pub fn preset(family: &str) -> QuadrupedShape {
        let p = |family, torso, hump, leg_length, leg_radius, neck: [f64; 3], head: [f64; 3], tail: [f64; 2]| QuadrupedShape {
            family,
            torso,
            hump,
            leg_length,
            leg_radius,
            neck_length: neck[0],
            neck_angle: neck[1],
            neck_radius: neck[2],
            head_length: head[0],
            head_radius: head[1],
            snout: head[2],
            tail_length: tail[0],
            tail_radius: tail[1],
        };
        match family {
            "dog" => p("dog", [0.13, 0.16, 0.36], 0.0, 0.45, 0.04, [0.22, 0.8, 0.07], [0.26, 0.08, 0.5], [0.35, 0.025]),
            "horse" => p("horse", [0.25, 0.31, 0.75], 0.0, 0.95, 0.065, [0.65, 0.9, 0.13], [0.55, 0.11, 0.6], [0.6, 0.05]),
            "camel" => p("camel", [0.24, 0.29, 0.7], 0.35, 1.15, 0.06, [0.85, 0.45, 0.09], [0.45, 0.09, 0.55], [0.4, 0.03]),
            "cat" => p("cat", [0.07, 0.09, 0.22], 0.0, 0.24, 0.022, [0.08, 0.7, 0.045], [0.12, 0.055, 0.35], [0.38, 0.015]),
            other => panic!("unknown quadruped family {other:?}"),
        }
    }

    /// A random animal: a family, blended up to a third of the way towards another, every
    /// dimension jittered by about ±10 %, and one in seven non-camels with a hump.
    pub fn random(seed: u64) -> QuadrupedShape {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9a0d_2ed1);
        let a = QuadrupedShape::preset(FAMILIES[rng.random_range(0..FAMILIES.len())]);
        let b = QuadrupedShape::preset(FAMILIES[rng.random_range(0..FAMILIES.len())]);
        let w = rng.random_range(0.0..0.35);
        let mut jitter = |x: f64, y: f64| (x + w * (y - x)) * rng.random_range(-0.1f64..0.1).exp();
        let mut s = QuadrupedShape {
            family: a.family,
            torso: [jitter(a.torso[0], b.torso[0]), jitter(a.torso[1], b.torso[1]), jitter(a.torso[2], b.torso[2])],
            hump: a.hump + w * (b.hump - a.hump),
            leg_length: jitter(a.leg_length, b.leg_length),
            leg_radius: jitter(a.leg_radius, b.leg_radius),
            neck_length: jitter(a.neck_length, b.neck_length),
            neck_angle: jitter(a.neck_angle, b.neck_angle),
            neck_radius: jitter(a.neck_radius, b.neck_radius),
            head_length: jitter(a.head_length, b.head_length),
            head_radius: jitter(a.head_radius, b.head_radius),
            snout: jitter(a.snout, b.snout).min(0.9),
            tail_length: jitter(a.tail_length, b.tail_length),
            tail_radius: jitter(a.tail_radius, b.tail_radius),
        };
        if s.hump == 0.0 && rng.random_bool(1.0 / 7.0) {
            s.hump = rng.random_range(0.3..0.9) * s.torso[1];
        }
        s
    }

    /// Bone lengths and radii at each bone's start and end of an appendage, root first.
    fn chain(&self, part: Part) -> Vec<(f64, f64, f64)> {
        match part {
            Part::Neck => {
                let (n, h) = (self.neck_radius, self.head_radius);
                vec![(self.neck_length, n * 1.3, n), (self.head_length * 0.45, h, h), (self.head_length * 0.55, h, h * self.snout)]
            }
            Part::Tail => {
                let (l, r) = (self.tail_length / 3.0, self.tail_radius);
                vec![(l, r * 1.5, r), (l, r, r * 0.7), (l, r * 0.7, r * 0.35)]
            }
            _ => {
                let (l, r) = (self.leg_length, self.leg_radius);
                vec![(l * 0.42, r * 2.2, r), (l * 0.4, r, r * 0.8), (l * 0.18, r * 0.8, r * 0.9)]
            }
        }
    }
}

impl Default for QuadrupedShape {
    /// The dog preset.
    fn default() -> Self {
        QuadrupedShape::preset("dog")
    }
}

/// Joint angles of one pose: per appendage, per bone, flexion (about the bone's lateral axis)
/// and side bend; the root's yaw and pitch.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct QuadrupedPose {
    /// How the pose was drawn: `rest`, `walk`, `trot`, `gallop` or `random`.
    pub kind: &'static str,
    /// `[part][bone] = (flexion, side)`, parts in the order neck, tail, front left, front right,
    /// hind left, hind right.
    pub joints: [[(f64, f64); 3]; 6],
    /// Root yaw about Y.
    pub yaw: f64,
    /// Root pitch about X.
    pub pitch: f64,
}

/// Gait cycles: each leg's phase offset (front left, front right, hind left, hind right).
const GAITS: [(&str, [f64; 4]); 3] = [("walk", [0.25, 0.75, 0.0, 0.5]), ("trot", [0.0, 0.5, 0.5, 0.0]), ("gallop", [0.0, 0.1, 0.5, 0.6])];

impl QuadrupedPose {
    /// Standing, legs straight, head and tail at their rest angles.
    pub fn rest() -> QuadrupedPose {
        QuadrupedPose { kind: "rest", joints: [[(0.0, 0.0); 3]; 6], yaw: 0.0, pitch: 0.0 }
    }

    /// A random pose: three in five from a gait cycle at a random phase, the rest random joint
    /// angles within limits; neck, head and tail always random; root yaw in `±max_yaw`.
    pub fn random(seed: u64, max_yaw: f64) -> QuadrupedPose {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x51de_5eed);
        let mut joints = [[(0.0, 0.0); 3]; 6];
        let gait = rng.random_bool(0.6).then(|| GAITS[rng.random_range(0..GAITS.len())]);
        let phase = rng.random_range(0.0..1.0);
        let (swing, lift) = (rng.random_range(0.2..0.55), rng.random_range(0.3..1.1));
        for (leg, j) in joints[2..].iter_mut().enumerate() {
            // Front knees (carpi) fold backwards, hind hocks forwards: opposite signs.
            let fold = if leg < 2 { 1.0 } else { -1.0 };
            let (hip, knee, foot) = match gait {
                Some((_, offsets)) => {
                    let th = std::f64::consts::TAU * (phase + offsets[leg]);
                    (swing * th.sin(), lift * th.cos().max(0.0), 0.4 * lift * th.cos().max(0.0))
                }
                None => (rng.random_range(-0.6..0.6), rng.random_range(0.0..1.4), rng.random_range(-0.3..0.9)),
            };
            let side = rng.random_range(-0.12..0.12);
            *j = [(hip, side), (fold * knee, 0.0), (-fold * foot, 0.0)];
        }
        joints[0] = [
            (rng.random_range(-0.5..0.6), rng.random_range(-0.6..0.6)),
            (rng.random_range(-0.6..0.5), rng.random_range(-0.4..0.4)),
            (rng.random_range(-0.1..0.1), 0.0),
        ];
        for bone in joints[1].iter_mut() {
            *bone = (rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
        }
        let yaw = if max_yaw > 0.0 { rng.random_range(-max_yaw..max_yaw) } else { 0.0 };
        QuadrupedPose { kind: gait.map_or("random", |g| g.0), joints, yaw, pitch: rng.random_range(-0.08..0.08) }
    }
}

/// The quadruped family's topology and per-vertex rig.
pub struct Quadruped {
    dirs: Vec<V3>,
    /// Triangles, `[n_faces, 3]`.
    pub faces: Vec<[u32; 3]>,
    /// Per vertex: the appendage it belongs to (index into [`PARTS`]), how far along it (0 at
    /// the torso, 1 at the tip) and its angle about the appendage axis; `None` on the torso.
    rig: Vec<Option<(usize, f64, f64)>>,
}

impl Default for Quadruped {
    fn default() -> Self {
        Self::new()
    }
}

/// A unit vector.
fn unit(v: V3) -> V3 {
    let n = linalg::norm(&v);
    [v[0] / n, v[1] / n, v[2] / n]
}

fn scale(v: &V3, s: f64) -> V3 {
    [v[0] * s, v[1] * s, v[2] * s]
}

fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The rotation taking unit `a` onto unit `b` about their common normal.
fn rotation_between(a: &V3, b: &V3) -> M3 {
    let axis = linalg::cross(a, b);
    let s = linalg::norm(&axis);
    if s < 1e-12 {
        return linalg::identity();
    }
    linalg::axis_angle(&scale(&axis, 1.0 / s), s.atan2(linalg::dot(a, b)))
}

impl Quadruped {
    /// Builds the sphere and assigns every vertex to an appendage cone or the torso.
    pub fn new() -> Self {
        let sphere = tm_geom::fixtures::icosphere(LEVEL);
        let dirs: Vec<V3> = sphere.points.iter().map(|p| unit([p[0] as f64, p[1] as f64, p[2] as f64])).collect();
        let rig = dirs
            .iter()
            .map(|d| {
                let (k, c) = PARTS
                    .iter()
                    .enumerate()
                    .map(|(k, p)| (k, linalg::dot(d, &unit(p.1))))
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .expect("parts");
                let start = PARTS[k].2;
                (c > start).then(|| {
                    let axis = unit(PARTS[k].1);
                    let (u, v) = Self::cone_basis(&axis);
                    let radial = linalg::sub(d, &scale(&axis, c));
                    (k, ((c - start) / (1.0 - start)).min(1.0), linalg::dot(&radial, &v).atan2(linalg::dot(&radial, &u)))
                })
            })
            .collect();
        Quadruped { dirs, faces: sphere.faces, rig }
    }

    /// Two unit vectors perpendicular to a cone axis and to each other: `u` lateral-ish.
    fn cone_basis(axis: &V3) -> (V3, V3) {
        let helper = if axis[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let v = unit(linalg::cross(axis, &helper));
        (linalg::cross(&v, axis), v)
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// True when empty (never, for a built family).
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    /// The part of every vertex: neck and head → head, legs → legs, the lowest fifth of each leg
    /// → feet, tail, the rest torso.
    pub fn regions(&self) -> Vec<Region> {
        self.rig
            .iter()
            .map(|r| match *r {
                None => Region::Torso,
                Some((k, t, _)) => match PARTS[k].0 {
                    Part::Neck => Region::Head,
                    Part::Tail => Region::Tail,
                    _ if t > 0.8 => Region::Feet,
                    _ => Region::Legs,
                },
            })
            .collect()
    }

    /// The torso surface point in sphere direction `d` (before the root transform), with the
    /// hump on the back.
    fn torso_point(shape: &QuadrupedShape, d: &V3) -> V3 {
        let [w, h, l] = shape.torso;
        // A rounded bump over the middle of the back, flat at its top.
        let hump = shape.hump * smooth(1.0 - ((d[2] - 0.1).powi(2) + 2.0 * d[0] * d[0]) / 0.3) * d[1].max(0.0);
        [d[0] * w, d[1] * h + hump, d[2] * l]
    }

    /// The rest direction of each bone of an appendage (root first), world frame.
    fn rest_directions(shape: &QuadrupedShape, part: Part) -> [V3; 3] {
        match part {
            Part::Neck => {
                let a = shape.neck_angle;
                [[0.0, a.sin(), a.cos()], unit([0.0, -0.45, 1.0]), unit([0.0, -0.6, 1.0])]
            }
            Part::Tail => [unit([0.0, -0.3, -1.0]), unit([0.0, -0.9, -1.0]), unit([0.0, -1.0, -0.4])],
            _ => [[0.0, -1.0, 0.0]; 3],
        }
    }

    /// The body of `shape` in `pose`, in metres.
    pub fn generate(&self, shape: &QuadrupedShape, pose: &QuadrupedPose) -> Vec<Point> {
        let height = shape.leg_length + 0.7 * shape.torso[1];
        let root = linalg::mul(&linalg::ry(pose.yaw), &linalg::rx(pose.pitch));
        let place = |p: &V3| -> Point {
            let q = linalg::apply(&root, p);
            [q[0] as f32, (q[1] + height) as f32, q[2] as f32]
        };
        // Per appendage, per bone: its rotation, start point and arc length from the root, in
        // the torso frame. A bone's rotation is its parent's, then the rest bend between their
        // rest directions, then the pose's side bend and flexion about its own axes.
        let rigs: Vec<Vec<(M3, V3, f64)>> = PARTS
            .iter()
            .enumerate()
            .map(|(k, &(part, axis, _))| {
                let rest = Self::rest_directions(shape, part);
                let mut start = Self::torso_point(shape, &unit(axis));
                if part.is_leg() {
                    // Legs hang from under the torso's sides, a little in from its ends.
                    start[0] *= 0.8;
                    start[2] = shape.torso[2] * if part.is_front_leg() { 0.62 } else { -0.62 };
                }
                let (mut rot, mut rest_world) = (linalg::identity::<f64>(), linalg::identity::<f64>());
                let mut rest_dir = [0.0, 0.0, 1.0];
                let mut arc = 0.0;
                shape
                    .chain(part)
                    .into_iter()
                    .enumerate()
                    .map(|(i, (len, _, _))| {
                        let (flex, side) = pose.joints[k][i];
                        let turn = rotation_between(&rest_dir, &rest[i]);
                        let next_rest = linalg::mul(&turn, &rest_world);
                        let local_rest = linalg::mul(&linalg::transpose(&rest_world), &next_rest);
                        (rest_world, rest_dir) = (next_rest, rest[i]);
                        rot = linalg::mul(&rot, &linalg::mul(&local_rest, &linalg::mul(&linalg::ry(side), &linalg::rx(flex))));
                        let bone = (rot, start, arc);
                        start = linalg::add(&start, &scale(&linalg::apply(&rot, &[0.0, 0.0, 1.0]), len));
                        arc += len;
                        bone
                    })
                    .collect()
            })
            .collect();
        self.dirs
            .iter()
            .zip(&self.rig)
            .map(|(d, rig)| {
                let torso = Self::torso_point(shape, d);
                let Some((k, t, phi)) = *rig else { return place(&torso) };
                let chain = shape.chain(PARTS[k].0);
                let bones = &rigs[k];
                let total: f64 = chain.iter().map(|b| b.0).sum();
                // Arc length along the appendage, with the cap folded onto the last bone's end.
                let body_t = (t / (1.0 - CAP)).min(1.0);
                let s = body_t * total;
                let radius_at = |s: f64| -> f64 {
                    let mut acc = 0.0;
                    for &(len, r0, r1) in &chain {
                        if s <= acc + len {
                            return r0 + (r1 - r0) * ((s - acc) / len).clamp(0.0, 1.0);
                        }
                        acc += len;
                    }
                    chain.last().map_or(0.0, |b| b.2)
                };
                let mut r = radius_at(s);
                let mut tip = 0.0;
                if t > 1.0 - CAP {
                    let u = ((t - (1.0 - CAP)) / CAP).min(1.0);
                    tip = r * u * 0.8;
                    r *= (1.0 - u * u).max(0.0).sqrt();
                }
                // Straight-tube offset of the vertex, then each bone's transform, blended over a
                // window around every joint (linear blend skinning).
                let local = |bone: usize| -> V3 {
                    let (rot, start, arc) = &bones[bone];
                    let along = s - arc + if bone + 1 == bones.len() { tip } else { 0.0 };
                    let offset = [r * phi.cos(), r * phi.sin(), along];
                    linalg::add(start, &linalg::apply(rot, &offset))
                };
                let mut weights = vec![0.0; bones.len()];
                let mut prev_sigma = 1.0;
                for (j, w) in weights.iter_mut().enumerate() {
                    let sigma = if j + 1 < bones.len() {
                        let at = bones[j + 1].2;
                        let half = 1.2 * radius_at(at).max(0.02 * total);
                        smooth((s - at + half) / (2.0 * half))
                    } else {
                        0.0
                    };
                    *w = prev_sigma - sigma;
                    prev_sigma = sigma;
                }
                let mut p = [0.0; 3];
                for (j, &w) in weights.iter().enumerate() {
                    if w > 0.0 {
                        p = linalg::add(&p, &scale(&local(j), w));
                    }
                }
                let blend = smooth(t / ROOT_BLEND);
                place(&linalg::add(&scale(&torso, 1.0 - blend), &scale(&p, blend)))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn extent(points: &[Point], axis: usize) -> (f32, f32) {
        points.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p[axis]), hi.max(p[axis])))
    }

    #[test]
    fn quadrupeds_are_closed_deterministic_and_stand_on_the_ground() {
        let q = Quadruped::new();
        assert_eq!(q.len(), 10_242);
        let mut edges = std::collections::HashSet::new();
        for f in &q.faces {
            for k in 0..3 {
                let (u, v) = (f[k], f[(k + 1) % 3]);
                edges.insert((u.min(v), u.max(v)));
            }
        }
        assert_eq!(q.len() as i64 - edges.len() as i64 + q.faces.len() as i64, 2, "closed genus 0");
        for family in FAMILIES {
            let shape = QuadrupedShape::preset(family);
            let rest = q.generate(&shape, &QuadrupedPose::rest());
            assert!(rest.iter().all(|p| p.iter().all(|c| c.is_finite())));
            let (y0, y1) = extent(&rest, 1);
            assert!(y0.abs() < 0.05 * y1, "{family}: feet at {y0}, top {y1}");
            // Longer than wide, head in front (+Z) and above the torso, tail behind.
            let (z0, z1) = extent(&rest, 2);
            let (x0, x1) = extent(&rest, 0);
            assert!(z1 - z0 > 1.3 * (x1 - x0), "{family}: length {} width {}", z1 - z0, x1 - x0);
            let regions = q.regions();
            let mean = |r: Region, axis: usize| {
                let v: Vec<f32> = rest.iter().zip(&regions).filter(|(_, &g)| g == r).map(|(p, _)| p[axis]).collect();
                v.iter().sum::<f32>() / v.len() as f32
            };
            assert!(mean(Region::Head, 2) > mean(Region::Torso, 2) + 0.5 * shape.torso[2] as f32, "{family}: head in front");
            assert!(mean(Region::Tail, 2) < mean(Region::Torso, 2) - 0.5 * shape.torso[2] as f32, "{family}: tail behind");
            assert!(mean(Region::Feet, 1) < 0.2 * mean(Region::Torso, 1), "{family}: feet below");
        }
        let shape = QuadrupedShape::random(5);
        let pose = QuadrupedPose::random(9, 0.3);
        let a = q.generate(&shape, &pose);
        assert_eq!(a, q.generate(&shape, &pose));
        assert_ne!(a, q.generate(&shape, &QuadrupedPose::random(10, 0.3)));
    }

    #[test]
    fn posing_keeps_bone_lengths_and_surface_smooth() {
        // Neighbouring vertices stay neighbours: no edge of a posed body is much longer than
        // the longest edge of its rest body (no torn or exploded parts).
        let q = Quadruped::new();
        for seed in 1..8 {
            let shape = QuadrupedShape::random(seed);
            let rest = q.generate(&shape, &QuadrupedPose::rest());
            let posed = q.generate(&shape, &QuadrupedPose::random(seed, 0.5));
            let longest = |p: &[Point]| {
                q.faces
                    .iter()
                    .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
                    .map(|(a, b)| tm_geom::mesh::dist_sq(&p[a as usize], &p[b as usize]).sqrt())
                    .fold(0.0f32, f32::max)
            };
            let (lr, lp) = (longest(&rest), longest(&posed));
            assert!(lp < 2.5 * lr, "seed {seed}: longest edge {lr} at rest, {lp} posed");
        }
    }

    #[test]
    fn every_family_and_part_is_reachable() {
        let families: std::collections::HashSet<&str> = (0..200).map(|s| QuadrupedShape::random(s).family).collect();
        assert_eq!(families.len(), FAMILIES.len());
        assert!((0..200).any(|s| QuadrupedShape::random(s).hump > 0.0 && QuadrupedShape::random(s).family != "camel"));
        let kinds: std::collections::HashSet<&str> = (0..100).map(|s| QuadrupedPose::random(s, 0.0).kind).collect();
        assert_eq!(kinds.len(), 4, "{kinds:?}");
        let q = Quadruped::new();
        let regions = q.regions();
        for r in [Region::Head, Region::Torso, Region::Legs, Region::Feet, Region::Tail] {
            let n = regions.iter().filter(|&&g| g == r).count();
            assert!(n > 100, "{r}: {n} vertices");
        }
    }
}
