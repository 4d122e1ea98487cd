//! Random plausible poses (body-model-assets.md §8): per-joint limits, the pose families
//! (walk, arms up, sit, bend, random) and their SURREAL-like mixture. Angles are Blender "XYZ"
//! Euler triples in each bone's rest frame; +X is flexion for every spine, neck and limb bone.
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::body::{BodyModel, PoseAngles};
use crate::linalg::{self, V3};

/// Joint limits of the left and centre bones: `(bone, (x min, x max), y ±, (z min, z max))`.
/// A right bone (`*.R`) uses the same X range and the Y and Z ranges negated and swapped.
pub const LIMITS: [(&str, (f64, f64), f64, (f64, f64)); 21] = [
    ("spine05", (-0.10, 0.25), 0.10, (-0.10, 0.10)),
    ("spine04", (-0.10, 0.25), 0.10, (-0.10, 0.10)),
    ("spine03", (-0.10, 0.25), 0.10, (-0.10, 0.10)),
    ("spine02", (-0.08, 0.20), 0.10, (-0.08, 0.08)),
    ("spine01", (-0.08, 0.20), 0.10, (-0.08, 0.08)),
    ("neck01", (-0.25, 0.30), 0.30, (-0.15, 0.15)),
    ("neck02", (-0.15, 0.20), 0.20, (-0.10, 0.10)),
    ("neck03", (-0.15, 0.20), 0.20, (-0.10, 0.10)),
    ("head", (-0.35, 0.35), 0.40, (-0.20, 0.20)),
    ("clavicle.L", (-0.15, 0.25), 0.10, (-0.15, 0.35)),
    ("shoulder01.L", (-0.10, 0.20), 0.10, (-0.10, 0.30)),
    ("upperarm01.L", (-0.70, 1.80), 0.50, (-0.70, 2.00)),
    ("upperarm02.L", (0.0, 0.0), 0.50, (0.0, 0.0)),
    ("lowerarm01.L", (-0.65, 1.90), 0.10, (-0.10, 0.10)),
    ("lowerarm02.L", (0.0, 0.0), 0.80, (0.0, 0.0)),
    ("wrist.L", (-0.60, 0.60), 0.10, (-0.30, 0.30)),
    ("upperleg01.L", (-1.90, 0.45), 0.30, (-0.55, 0.25)),
    ("upperleg02.L", (0.0, 0.0), 0.30, (0.0, 0.0)),
    ("lowerleg01.L", (0.0, 2.30), 0.15, (-0.05, 0.05)),
    ("foot.L", (-0.40, 0.60), 0.20, (-0.20, 0.20)),
    ("root", (0.0, 0.0), 0.0, (0.0, 0.0)),
];

const SPINE: [&str; 5] = ["spine05", "spine04", "spine03", "spine02", "spine01"];

/// The pose families of §8.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseFamily {
    /// Parametric gait at a random phase and amplitude.
    Walk,
    /// Arms raised sideways or forwards.
    ArmsUp,
    /// Hips and knees flexed (sitting or crouching).
    Sit,
    /// Bending forward at the hips and the spine.
    Bend,
    /// Every degree of freedom drawn around the rest pose.
    Random,
    /// The rest A-pose.
    Rest,
}

/// SURREAL-like mixture weights of the families.
pub const MIXTURE: [(PoseFamily, f64); 5] =
    [(PoseFamily::Walk, 0.3), (PoseFamily::ArmsUp, 0.2), (PoseFamily::Sit, 0.15), (PoseFamily::Bend, 0.15), (PoseFamily::Random, 0.2)];

/// A sampled pose: the family, anatomical joint values and the root yaw.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PoseParams {
    /// The family it was drawn from.
    pub family: PoseFamily,
    /// Root yaw about the vertical axis, radians.
    pub yaw: f64,
    /// Root pitch (bend forward), radians.
    pub pitch: f64,
    /// `(bone, [x, y, z])` Euler angles, already clamped to [`LIMITS`].
    pub joints: Vec<(String, [f64; 3])>,
}

/// Limits of any bone: `None` for bones that are never posed.
pub fn limits(bone: &str) -> Option<((f64, f64), (f64, f64), (f64, f64))> {
    let (left, mirrored) = match bone.strip_suffix(".R") {
        Some(stem) => (format!("{stem}.L"), true),
        None => (bone.to_string(), false),
    };
    let &(_, x, y, z) = LIMITS.iter().find(|l| l.0 == left)?;
    let (y, z) = ((-y, y), z);
    Some(if mirrored { (x, (-y.1, -y.0), (-z.1, -z.0)) } else { (x, y, z) })
}

struct Builder {
    joints: Vec<(String, [f64; 3])>,
}

impl Builder {
    fn add(&mut self, bone: &str, e: [f64; 3]) {
        if let Some(j) = self.joints.iter_mut().find(|j| j.0 == bone) {
            for k in 0..3 {
                j.1[k] += e[k];
            }
        } else {
            self.joints.push((bone.to_string(), e));
        }
    }
    /// Anatomical values for side `s` (+1 L, −1 R): flexion → X, twist → ±Y, abduction → ±Z.
    fn side(&mut self, stem: &str, s: f64, flex: f64, twist: f64, abduct: f64) {
        let name = format!("{stem}.{}", if s > 0.0 { "L" } else { "R" });
        self.add(&name, [flex, s * twist, s * abduct]);
    }
    fn spine(&mut self, flex: f64, twist: f64, tilt: f64) {
        for b in SPINE {
            self.add(b, [flex / 5.0, twist / 5.0, tilt / 5.0]);
        }
    }
    fn head(&mut self, e: [f64; 3]) {
        self.add("neck01", [0.4 * e[0], 0.4 * e[1], 0.4 * e[2]]);
        self.add("head", [0.6 * e[0], 0.6 * e[1], 0.6 * e[2]]);
    }
}

fn u(rng: &mut impl Rng, a: f64, b: f64) -> f64 {
    if a < b { rng.random_range(a..b) } else { a }
}

impl PoseParams {
    /// Draws a pose of a family; `max_yaw` bounds the root yaw (radians, uniform in ±max_yaw).
    pub fn sample(family: PoseFamily, max_yaw: f64, rng: &mut impl Rng) -> PoseParams {
        let mut b = Builder { joints: Vec::new() };
        let mut pitch = 0.0;
        match family {
            PoseFamily::Rest => {}
            PoseFamily::Walk => {
                let phi = u(rng, 0.0, std::f64::consts::TAU);
                let amp = u(rng, 0.15, 0.45);
                for s in [1.0, -1.0] {
                    b.side("upperleg01", s, -amp * s * phi.sin(), 0.0, 0.0);
                    let knee = u(rng, 0.05, 0.2) + u(rng, 0.6, 1.1) * (-s * (phi + 0.6).sin()).max(0.0);
                    b.side("lowerleg01", s, knee, 0.0, 0.0);
                    let abduct = u(rng, -0.65, -0.4);
                    b.side("upperarm01", s, 0.8 * amp * s * phi.sin(), 0.0, abduct);
                    b.side("lowerarm01", s, u(rng, 0.0, 0.6), 0.0, 0.0);
                }
                b.spine(0.0, -0.5 * amp * phi.sin(), 0.0);
            }
            PoseFamily::ArmsUp => {
                for s in [1.0, -1.0] {
                    b.side("upperarm01", s, u(rng, -0.3, 1.4), 0.0, u(rng, 0.5, 2.0));
                    b.side("lowerarm01", s, u(rng, -0.6, 1.6), 0.0, 0.0);
                    b.side("upperleg01", s, u(rng, -0.15, 0.1), 0.0, u(rng, -0.1, 0.05));
                    b.side("lowerleg01", s, u(rng, 0.0, 0.15), 0.0, 0.0);
                }
                b.spine(u(rng, -0.3, 0.3), u(rng, -0.3, 0.3), u(rng, -0.3, 0.3));
            }
            PoseFamily::Sit => {
                for s in [1.0, -1.0] {
                    b.side("upperleg01", s, u(rng, -1.75, -1.25), 0.0, u(rng, -0.2, 0.05));
                    b.side("lowerleg01", s, u(rng, 1.2, 1.9), 0.0, 0.0);
                    b.side("upperarm01", s, u(rng, 0.0, 1.0), 0.0, u(rng, -0.5, 0.2));
                    b.side("lowerarm01", s, u(rng, 0.3, 1.5), 0.0, 0.0);
                }
                b.spine(u(rng, 0.0, 0.5), 0.0, 0.0);
            }
            PoseFamily::Bend => {
                let tau = u(rng, 0.3, 1.0);
                pitch = tau;
                for s in [1.0, -1.0] {
                    b.side("upperleg01", s, -tau + u(rng, -0.15, 0.1), 0.0, 0.0);
                    b.side("lowerleg01", s, u(rng, 0.0, 0.2), 0.0, 0.0);
                    b.side("upperarm01", s, u(rng, 0.6, 1.6), 0.0, u(rng, -0.5, 0.3));
                    b.side("lowerarm01", s, u(rng, 0.0, 0.8), 0.0, 0.0);
                }
                b.spine(u(rng, 0.6, 1.2), u(rng, -0.2, 0.2), 0.0);
            }
            PoseFamily::Random => {
                for &(bone, ..) in &LIMITS {
                    // Twist segments get their share from the 01 bone below.
                    if bone == "root" || bone.starts_with("upperarm02") || bone.starts_with("upperleg02") {
                        continue;
                    }
                    let sides: Vec<String> = match bone.strip_suffix(".L") {
                        Some(stem) => vec![bone.to_string(), format!("{stem}.R")],
                        None => vec![bone.to_string()],
                    };
                    for name in sides {
                        let (x, y, z) = limits(&name).expect("listed");
                        let mut e = [0.0; 3];
                        for (k, r) in [x, y, z].into_iter().enumerate() {
                            let sd = 0.3 * (r.1 - r.0);
                            if sd > 0.0 {
                                e[k] = Normal::new(0.0, sd).expect("positive").sample(rng);
                            }
                        }
                        if name.starts_with("lowerleg01") || name.starts_with("lowerarm01") {
                            e[0] = e[0].abs();
                        }
                        b.add(&name, e);
                    }
                }
            }
        }
        if family != PoseFamily::Random && family != PoseFamily::Rest {
            // A little life in the head for every family.
            b.head([u(rng, -0.2, 0.25), u(rng, -0.3, 0.3), u(rng, -0.1, 0.1)]);
        }
        let yaw = if max_yaw > 0.0 { u(rng, -max_yaw, max_yaw) } else { 0.0 };
        let mut joints = b.joints;
        for (name, e) in joints.iter_mut() {
            if let Some((x, y, z)) = limits(name) {
                e[0] = e[0].clamp(x.0, x.1);
                e[1] = e[1].clamp(y.0, y.1);
                e[2] = e[2].clamp(z.0, z.1);
            }
        }
        // Twist split between the 01 and 02 segments keeps LBS candy-wrapping mild.
        for stem in ["upperarm", "upperleg"] {
            for side in ["L", "R"] {
                let one = format!("{stem}01.{side}");
                if let Some(pos) = joints.iter().position(|j| j.0 == one) {
                    let half = joints[pos].1[1] / 2.0;
                    joints[pos].1[1] = half;
                    joints.push((format!("{stem}02.{side}"), [0.0, half, 0.0]));
                }
            }
        }
        PoseParams { family, yaw, pitch, joints }
    }

    /// Draws the family from [`MIXTURE`], then the pose.
    pub fn sample_mixture(max_yaw: f64, rng: &mut impl Rng) -> PoseParams {
        let r: f64 = rng.random_range(0.0..1.0);
        let mut acc = 0.0;
        for &(family, w) in &MIXTURE {
            acc += w;
            if r < acc {
                return Self::sample(family, max_yaw, rng);
            }
        }
        Self::sample(PoseFamily::Random, max_yaw, rng)
    }

    /// The per-bone angles for a model's rig (unlisted bones at identity).
    pub fn angles(&self, model: &BodyModel) -> PoseAngles {
        let mut euler: Vec<V3> = vec![[0.0; 3]; model.bones.len()];
        for (name, e) in &self.joints {
            if let Some(i) = model.bone(name) {
                euler[i] = *e;
            }
        }
        let root = linalg::mul(&linalg::rz(self.yaw), &linalg::rx(self.pitch));
        PoseAngles { euler, root }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn right_limits_mirror_the_left() {
        let (x, y, z) = limits("upperarm01.R").unwrap();
        assert_eq!(x, (-0.70, 1.80));
        assert_eq!(y, (-0.50, 0.50));
        assert_eq!(z, (-2.00, 0.70));
        assert!(limits("finger1-1.L").is_none());
    }

    #[test]
    fn every_sample_respects_the_limits() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..500 {
            let p = PoseParams::sample_mixture(std::f64::consts::PI, &mut rng);
            for (name, e) in &p.joints {
                let (x, y, z) = limits(name).unwrap_or_else(|| panic!("{name} is not a posable bone"));
                for (v, r) in e.iter().zip([x, y, z]) {
                    assert!(*v >= r.0 - 1e-12 && *v <= r.1 + 1e-12, "{name} {e:?}");
                }
            }
        }
    }
}
