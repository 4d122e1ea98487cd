//! Random plausible poses (docs/body-model.md §8): per-joint limits, the pose families
//! (walk, arms up, sit, bend, random) and their SURREAL-like mixture. Angles are Blender "XYZ"
//! Euler triples in each bone's rest frame; +X is flexion for every spine, neck and limb bone.
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::body::{BodyModel, PoseAngles};
use tm_geom::linalg;

/// A 3-vector of the rig maths.
type V3 = linalg::Vec3<f64>;

/// An angle range `(min, max)`, radians.
pub type Range = (f64, f64);

/// Joint limits of the left and centre bones: `(bone, (x min, x max), y ±, (z min, z max))`.
/// A right bone (`*.R`) uses the same X range and the Y and Z ranges negated and swapped.
pub const LIMITS: [(&str, Range, f64, Range); 29] = [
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
    ("upperarm01.L", (-0.70, 1.80), 1.00, (-0.70, 2.60)),
    ("upperarm02.L", (0.0, 0.0), 1.00, (0.0, 0.0)),
    ("lowerarm01.L", (-0.65, 1.90), 0.10, (-0.10, 0.10)),
    ("lowerarm02.L", (0.0, 0.0), 0.80, (0.0, 0.0)),
    ("wrist.L", (-0.60, 0.60), 0.10, (-0.30, 0.30)),
    ("upperleg01.L", (-2.30, 0.45), 0.30, (-1.30, 0.25)),
    ("upperleg02.L", (0.0, 0.0), 0.30, (0.0, 0.0)),
    ("lowerleg01.L", (0.0, 2.30), 0.15, (-0.05, 0.05)),
    ("foot.L", (-0.40, 0.60), 0.20, (-0.20, 0.20)),
    ("finger1-1.L", (-0.30, 0.90), 0.20, (-0.50, 0.50)),
    ("finger1-2.L", (-0.20, 1.00), 0.00, (0.0, 0.0)),
    ("finger1-3.L", (-0.20, 1.20), 0.00, (0.0, 0.0)),
    ("finger2-1.L", (-0.25, 1.60), 0.10, (-0.35, 0.35)),
    ("finger3-1.L", (-0.25, 1.60), 0.10, (-0.35, 0.35)),
    ("finger4-1.L", (-0.25, 1.60), 0.10, (-0.35, 0.35)),
    ("finger5-1.L", (-0.25, 1.60), 0.10, (-0.35, 0.35)),
    ("finger-tip.L", (-0.10, 1.70), 0.00, (0.0, 0.0)),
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
    /// Arms held out to the side, from a wide A-pose to a T-pose.
    ArmsOut,
    /// Arms raised with bent elbows (hands beside the head) or straight overhead.
    ArmsRaised,
    /// Hands on the hips.
    HandsOnHips,
    /// Hands at the face or the chest.
    HandsToFace,
    /// Arms crossed in front of the chest.
    CrossedArms,
    /// Hands behind the back.
    BehindBack,
    /// Standing on one leg, the other knee turned out with its foot at the standing knee (yoga
    /// tree), arms overhead or at the chest.
    Tree,
    /// Kneeling on both knees or on one.
    Kneel,
    /// Deep squat.
    Crouch,
    /// One leg forward with the knee bent, the other stretched back.
    Lunge,
    /// One leg raised forward or to the side.
    LegRaised,
    /// Torso twisted and tilted.
    Twist,
}

impl PoseFamily {
    /// The kebab-case name (as on the command line and in `params.jsonl`).
    pub fn name(self) -> String {
        serde_json::to_value(self).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
    }

    /// The family called `name` ([`Self::name`]), if any.
    pub fn from_name(name: &str) -> Option<PoseFamily> {
        WIDE_MIXTURE.iter().map(|m| m.0).find(|f| f.name() == name)
    }
}

/// What the fingers do; drawn per hand in the scan-pose mixture ([`WIDE_MIXTURE`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandPose {
    /// The model's rest hand (slightly curled).
    Rest,
    /// Flat, fingers straight and together.
    Flat,
    /// Open, fingers straight and spread.
    Spread,
    /// Relaxed, fingers loosely curled.
    Relaxed,
    /// Closed fist.
    Fist,
}

/// Mixture of hand poses of [`WIDE_MIXTURE`] draws.
pub const HAND_MIXTURE: [(HandPose, f64); 5] =
    [(HandPose::Rest, 0.2), (HandPose::Flat, 0.2), (HandPose::Spread, 0.2), (HandPose::Relaxed, 0.25), (HandPose::Fist, 0.15)];

/// The scan-pose mixture: the SURREAL-like families plus the arm, leg and torso poses people
/// hold in scanners and in real collections (A / T poses, raised arms, hands on hips or at the
/// face, crossed arms, tree pose, kneeling, squats, lunges, twists), each with random hands.
pub const WIDE_MIXTURE: [(PoseFamily, f64); 18] = [
    (PoseFamily::Walk, 0.09),
    (PoseFamily::ArmsUp, 0.06),
    (PoseFamily::Sit, 0.06),
    (PoseFamily::Bend, 0.05),
    (PoseFamily::Random, 0.07),
    (PoseFamily::Rest, 0.03),
    (PoseFamily::ArmsOut, 0.09),
    (PoseFamily::ArmsRaised, 0.10),
    (PoseFamily::HandsOnHips, 0.05),
    (PoseFamily::HandsToFace, 0.05),
    (PoseFamily::CrossedArms, 0.05),
    (PoseFamily::BehindBack, 0.04),
    (PoseFamily::Tree, 0.06),
    (PoseFamily::Kneel, 0.04),
    (PoseFamily::Crouch, 0.04),
    (PoseFamily::Lunge, 0.05),
    (PoseFamily::LegRaised, 0.04),
    (PoseFamily::Twist, 0.03),
];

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
pub fn limits(bone: &str) -> Option<(Range, Range, Range)> {
    let (left, mirrored) = match bone.strip_suffix(".R") {
        Some(stem) => (format!("{stem}.L"), true),
        None => (bone.to_string(), false),
    };
    // Middle and distal segments of the four fingers share one row.
    let tip = left.starts_with("finger") && !left.starts_with("finger1") && !left.contains("-1.");
    let left = if tip { "finger-tip.L".to_string() } else { left };
    let &(_, x, y, z) = LIMITS.iter().find(|l| l.0 == left)?;
    let (y, z) = ((-y, y), z);
    Some(if mirrored { (x, (-y.1, -y.0), (-z.1, -z.0)) } else { (x, y, z) })
}

/// Draws one entry of a weighted list (weights need not sum to 1).
fn pick<T: Copy>(mixture: &[(T, f64)], rng: &mut impl Rng) -> T {
    let total: f64 = mixture.iter().map(|m| m.1).sum();
    let r = rng.random_range(0.0..total.max(f64::MIN_POSITIVE));
    let mut acc = 0.0;
    for &(x, w) in mixture {
        acc += w;
        if r < acc {
            return x;
        }
    }
    mixture[mixture.len() - 1].0
}

/// Clamps every joint to [`limits`].
fn clamp_all(joints: &mut [(String, [f64; 3])]) {
    for (name, e) in joints.iter_mut() {
        if let Some((x, y, z)) = limits(name) {
            e[0] = e[0].clamp(x.0, x.1);
            e[1] = e[1].clamp(y.0, y.1);
            e[2] = e[2].clamp(z.0, z.1);
        }
    }
}

struct Builder {
    joints: Vec<(String, [f64; 3])>,
}

impl Builder {
    fn add(&mut self, bone: &str, e: [f64; 3]) {
        if let Some(j) = self.joints.iter_mut().find(|j| j.0 == bone) {
            for (a, b) in j.1.iter_mut().zip(e) {
                *a += b;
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

/// Arm recipes of the scan-pose families, per side (anatomical values, see [`Builder::side`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Arm {
    Down,
    Out,
    RaisedBent,
    Overhead,
    OnHip,
    ToFace,
    Crossed,
    Behind,
}

impl Arm {
    const ANY: [Arm; 8] = [Arm::Down, Arm::Out, Arm::RaisedBent, Arm::Overhead, Arm::OnHip, Arm::ToFace, Arm::Crossed, Arm::Behind];
}

impl Builder {
    /// One arm: shoulder flexion / twist / abduction, elbow, clavicle, the upper arm's own twist
    /// (`upperarm02`), pronation, wrist.
    ///
    /// The contact recipes (hands on the hips, at the face, crossed, behind the back) were fitted
    /// on the mean shape so that the hand touches the body without entering it, then widened;
    /// `cargo run --release -p tm-data --example pose_contact` measures where the hands land.
    fn arm(&mut self, s: f64, arm: Arm, rng: &mut impl Rng) {
        let (flex, twist, abduct, elbow, clav, twist2) = match arm {
            Arm::Down => (u(rng, -0.3, 0.4), u(rng, -0.3, 0.3), u(rng, -0.7, -0.2), u(rng, -0.5, 0.5), 0.0, 0.0),
            Arm::Out => (u(rng, -0.25, 0.35), u(rng, -0.3, 0.3), u(rng, 0.3, 1.05), u(rng, -0.65, 0.3), u(rng, 0.0, 0.1), 0.0),
            Arm::RaisedBent => (u(rng, -0.3, 0.6), u(rng, -0.5, 0.5), u(rng, 1.4, 2.4), u(rng, 1.1, 1.9), u(rng, 0.1, 0.35), 0.0),
            Arm::Overhead => (u(rng, -0.3, 0.5), u(rng, -0.5, 0.5), u(rng, 2.0, 2.6), u(rng, -0.65, 0.3), u(rng, 0.15, 0.35), 0.0),
            // Elbow out to the side, the forearm turned in so the hand rests on the hip.
            Arm::OnHip => (u(rng, -0.4, 0.1), u(rng, 0.5, 1.0), u(rng, 0.15, 0.55), u(rng, 1.05, 1.35), u(rng, 0.0, 0.1), u(rng, 0.5, 1.0)),
            // Elbow forward and up, the hand at the chin, cheek or mouth.
            Arm::ToFace => (u(rng, 1.3, 1.6), u(rng, 0.4, 1.0), u(rng, -0.2, 0.3), u(rng, 1.1, 1.4), u(rng, 0.0, 0.2), u(rng, -1.0, -0.5)),
            // The forearm across the chest, the hand at the other arm.
            Arm::Crossed => (u(rng, 0.9, 1.3), u(rng, 0.6, 1.0), u(rng, 0.2, 0.9), u(rng, 0.9, 1.15), 0.0, u(rng, -0.5, 0.3)),
            // The upper arm back, the forearm turned in so the hand lies on the lower back.
            Arm::Behind => (u(rng, -0.7, -0.5), u(rng, 0.7, 1.0), u(rng, -0.1, 0.1), u(rng, 0.95, 1.25), 0.0, u(rng, 0.5, 0.85)),
        };
        self.side("clavicle", s, 0.0, 0.0, clav);
        self.side("upperarm01", s, flex, twist, abduct);
        if twist2 != 0.0 {
            self.side("upperarm02", s, 0.0, twist2, 0.0);
        }
        self.side("lowerarm01", s, elbow, 0.0, 0.0);
        self.side("lowerarm02", s, 0.0, u(rng, -0.6, 0.6), 0.0);
        self.side("wrist", s, u(rng, -0.4, 0.4), 0.0, u(rng, -0.2, 0.2));
    }

    /// A standing leg (slightly bent, a little abduction).
    fn stand(&mut self, s: f64, rng: &mut impl Rng) {
        self.side("upperleg01", s, u(rng, -0.15, 0.1), 0.0, u(rng, -0.2, 0.05));
        self.side("lowerleg01", s, u(rng, 0.0, 0.15), 0.0, 0.0);
    }

    /// The fingers of one hand. Thumb is `finger1`; 2–5 index to little finger.
    fn hand(&mut self, s: f64, hand: HandPose, rng: &mut impl Rng) {
        let (curl, spread, thumb) = match hand {
            HandPose::Rest => return,
            HandPose::Flat => (u(rng, -0.15, 0.05), u(rng, -0.05, 0.05), u(rng, -0.2, 0.1)),
            HandPose::Spread => (u(rng, -0.2, 0.1), u(rng, 0.15, 0.35), u(rng, -0.3, 0.0)),
            HandPose::Relaxed => (u(rng, 0.2, 0.7), u(rng, -0.05, 0.1), u(rng, 0.1, 0.4)),
            HandPose::Fist => (u(rng, 1.2, 1.6), 0.0, u(rng, 0.5, 0.9)),
        };
        for f in 2..=5 {
            // Spread fans the fingers out from the middle one.
            let fan = (f as f64 - 3.5) * spread;
            let c = curl + u(rng, -0.1, 0.1);
            self.side(&format!("finger{f}-1"), s, c, 0.0, fan);
            self.side(&format!("finger{f}-2"), s, c * 1.1, 0.0, 0.0);
            self.side(&format!("finger{f}-3"), s, c * 0.8, 0.0, 0.0);
        }
        self.side("finger1-1", s, thumb * 0.6, 0.0, -2.0 * spread);
        self.side("finger1-2", s, thumb, 0.0, 0.0);
        self.side("finger1-3", s, thumb, 0.0, 0.0);
    }
}

fn u(rng: &mut impl Rng, a: f64, b: f64) -> f64 {
    if a < b {
        rng.random_range(a..b)
    } else {
        a
    }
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
            PoseFamily::ArmsOut
            | PoseFamily::ArmsRaised
            | PoseFamily::HandsOnHips
            | PoseFamily::HandsToFace
            | PoseFamily::CrossedArms
            | PoseFamily::BehindBack => {
                let main = match family {
                    PoseFamily::ArmsOut => Arm::Out,
                    PoseFamily::ArmsRaised => {
                        if rng.random_bool(0.6) {
                            Arm::RaisedBent
                        } else {
                            Arm::Overhead
                        }
                    }
                    PoseFamily::HandsOnHips => Arm::OnHip,
                    PoseFamily::HandsToFace => Arm::ToFace,
                    PoseFamily::CrossedArms => Arm::Crossed,
                    _ => Arm::Behind,
                };
                // Three in ten are asymmetric: the other arm does something else.
                let other = if rng.random_bool(0.3) { Arm::ANY[rng.random_range(0..Arm::ANY.len())] } else { main };
                let first = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                b.arm(first, main, rng);
                b.arm(-first, other, rng);
                for s in [1.0, -1.0] {
                    b.stand(s, rng);
                }
                b.spine(u(rng, -0.1, 0.2), u(rng, -0.15, 0.15), u(rng, -0.1, 0.1));
            }
            PoseFamily::Tree => {
                let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                b.stand(-s, rng);
                b.side("upperleg01", s, u(rng, -0.9, -0.3), u(rng, -0.6, 0.0), u(rng, -1.3, -0.7));
                b.side("lowerleg01", s, u(rng, 1.8, 2.3), 0.0, 0.0);
                let arms = [Arm::Overhead, Arm::ToFace, Arm::Out, Arm::RaisedBent][rng.random_range(0..4)];
                b.arm(1.0, arms, rng);
                b.arm(-1.0, arms, rng);
                b.spine(u(rng, -0.1, 0.1), u(rng, -0.1, 0.1), u(rng, -0.1, 0.1));
            }
            PoseFamily::Kneel => {
                let both = rng.random_bool(0.5);
                let front = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                for s in [1.0, -1.0] {
                    if !both && s == front {
                        b.side("upperleg01", s, u(rng, -1.7, -1.2), 0.0, u(rng, -0.3, 0.05));
                        b.side("lowerleg01", s, u(rng, 1.2, 1.7), 0.0, 0.0);
                    } else {
                        b.side("upperleg01", s, u(rng, -0.4, 0.15), 0.0, u(rng, -0.25, 0.05));
                        b.side("lowerleg01", s, u(rng, 1.6, 2.3), 0.0, 0.0);
                        b.side("foot", s, u(rng, 0.2, 0.6), 0.0, 0.0);
                    }
                    b.arm(s, Arm::ANY[rng.random_range(0..Arm::ANY.len())], rng);
                }
                b.spine(u(rng, -0.1, 0.4), u(rng, -0.2, 0.2), 0.0);
            }
            PoseFamily::Crouch => {
                pitch = u(rng, 0.0, 0.4);
                for s in [1.0, -1.0] {
                    b.side("upperleg01", s, u(rng, -2.3, -1.7) + pitch, u(rng, -0.3, 0.0), u(rng, -0.6, -0.1));
                    b.side("lowerleg01", s, u(rng, 1.9, 2.3), 0.0, 0.0);
                    b.side("foot", s, u(rng, -0.4, -0.1), 0.0, 0.0);
                    b.arm(s, [Arm::Down, Arm::ToFace, Arm::Crossed, Arm::Out][rng.random_range(0..4)], rng);
                }
                b.spine(u(rng, 0.2, 0.8), u(rng, -0.2, 0.2), 0.0);
            }
            PoseFamily::Lunge => {
                let front = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                b.side("upperleg01", front, u(rng, -1.4, -0.8), 0.0, u(rng, -0.3, 0.05));
                b.side("lowerleg01", front, u(rng, 0.9, 1.6), 0.0, 0.0);
                b.side("upperleg01", -front, u(rng, 0.2, 0.45), 0.0, u(rng, -0.2, 0.05));
                b.side("lowerleg01", -front, u(rng, 0.0, 0.6), 0.0, 0.0);
                b.side("foot", -front, u(rng, 0.2, 0.6), 0.0, 0.0);
                for s in [1.0, -1.0] {
                    b.arm(s, [Arm::Down, Arm::Out, Arm::OnHip, Arm::Overhead][rng.random_range(0..4)], rng);
                }
                b.spine(u(rng, -0.2, 0.3), u(rng, -0.3, 0.3), 0.0);
            }
            PoseFamily::LegRaised => {
                let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                b.stand(-s, rng);
                b.side("upperleg01", s, u(rng, -1.7, -0.6), u(rng, -0.3, 0.3), u(rng, -1.2, 0.1));
                b.side("lowerleg01", s, u(rng, 0.0, 1.8), 0.0, 0.0);
                for s in [1.0, -1.0] {
                    b.arm(s, Arm::ANY[rng.random_range(0..Arm::ANY.len())], rng);
                }
                b.spine(u(rng, -0.1, 0.3), u(rng, -0.2, 0.2), u(rng, -0.2, 0.2));
            }
            PoseFamily::Twist => {
                for s in [1.0, -1.0] {
                    b.stand(s, rng);
                    b.arm(s, Arm::ANY[rng.random_range(0..Arm::ANY.len())], rng);
                }
                b.spine(u(rng, -0.1, 0.5), u(rng, -0.5, 0.5), u(rng, -0.4, 0.4));
            }
            PoseFamily::Random => {
                for &(bone, ..) in &LIMITS {
                    // Twist segments get their share from the 01 bone below.
                    // Hands get their own pose ([`HandPose`]).
                    if bone == "root" || bone.starts_with("upperarm02") || bone.starts_with("upperleg02") || bone.starts_with("finger") {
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
        clamp_all(&mut joints);
        // Twist split between the 01 and 02 segments keeps LBS candy-wrapping mild.
        for stem in ["upperarm", "upperleg"] {
            for side in ["L", "R"] {
                let one = format!("{stem}01.{side}");
                if let Some(pos) = joints.iter().position(|j| j.0 == one) {
                    let half = joints[pos].1[1] / 2.0;
                    joints[pos].1[1] = half;
                    let two = format!("{stem}02.{side}");
                    // A recipe's own twist of the 02 segment (the contact arms) comes on top.
                    match joints.iter_mut().find(|j| j.0 == two) {
                        Some(j) => j.1[1] += half,
                        None => joints.push((two, [0.0, half, 0.0])),
                    }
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

    /// Draws the family from [`WIDE_MIXTURE`], then the pose, then each hand from
    /// [`HAND_MIXTURE`] (or `hands` for both when given).
    pub fn sample_wide(max_yaw: f64, hands: Option<HandPose>, rng: &mut impl Rng) -> PoseParams {
        let family = pick(&WIDE_MIXTURE, rng);
        let mut pose = Self::sample(family, max_yaw, rng);
        pose.add_hands(hands, rng);
        pose
    }

    /// Draws a family from a mixture, then the pose and the hands (as [`Self::sample_wide`]).
    pub fn sample_from(mixture: &[(PoseFamily, f64)], max_yaw: f64, hands: Option<HandPose>, rng: &mut impl Rng) -> PoseParams {
        let family = pick(mixture, rng);
        let mut pose = Self::sample(family, max_yaw, rng);
        pose.add_hands(hands, rng);
        pose
    }

    /// Sets both hands' fingers (clamped to the limits).
    fn add_hands(&mut self, hands: Option<HandPose>, rng: &mut impl Rng) {
        let mut b = Builder { joints: std::mem::take(&mut self.joints) };
        for s in [1.0, -1.0] {
            let h = hands.unwrap_or_else(|| pick(&HAND_MIXTURE, rng));
            b.hand(s, h, rng);
        }
        self.joints = b.joints;
        clamp_all(&mut self.joints);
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
    fn wide_mixture_draws_every_family_and_hand() {
        let total: f64 = WIDE_MIXTURE.iter().map(|m| m.1).sum();
        assert!((total - 1.0).abs() < 1e-9, "{total}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut seen = std::collections::HashSet::new();
        let mut fists = 0;
        for _ in 0..3000 {
            let p = PoseParams::sample_wide(0.0, None, &mut rng);
            seen.insert(format!("{:?}", p.family));
            // A fist curls the index finger's first joint by more than 1 rad.
            fists += p.joints.iter().any(|(n, e)| n == "finger2-1.L" && e[0] > 1.0) as usize;
        }
        assert_eq!(seen.len(), WIDE_MIXTURE.len(), "{seen:?}");
        assert!(fists > 200 && fists < 800, "{fists} left fists in 3000");
        let open = PoseParams::sample_wide(0.0, Some(HandPose::Spread), &mut rng);
        let spread = open.joints.iter().find(|(n, _)| n == "finger5-1.R").unwrap().1[2];
        assert!(spread.abs() > 0.2, "little finger spread {spread}");
    }

    #[test]
    fn family_names_round_trip() {
        for &(f, _) in &WIDE_MIXTURE {
            assert_eq!(PoseFamily::from_name(&f.name()), Some(f));
        }
        assert_eq!(PoseFamily::CrossedArms.name(), "crossed-arms");
        assert_eq!(PoseFamily::from_name("crossed arms"), None);
    }

    #[test]
    fn right_limits_mirror_the_left() {
        let (x, y, z) = limits("upperarm01.R").unwrap();
        assert_eq!(x, (-0.70, 1.80));
        assert_eq!(y, (-1.00, 1.00));
        assert_eq!(z, (-2.60, 0.70));
        assert!(limits("toe1-1.L").is_none());
        // The four fingers' middle and distal segments share one row; the thumb has its own.
        assert_eq!(limits("finger3-2.R"), limits("finger5-3.R"));
        assert_ne!(limits("finger1-2.L"), limits("finger2-2.L"));
        assert_eq!(limits("finger2-1.R").unwrap().2, (-0.35, 0.35));
    }

    #[test]
    fn every_sample_respects_the_limits() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for i in 0..2000 {
            let p = if i % 2 == 0 {
                PoseParams::sample_mixture(std::f64::consts::PI, &mut rng)
            } else {
                PoseParams::sample_wide(0.5, None, &mut rng)
            };
            for (name, e) in &p.joints {
                let (x, y, z) = limits(name).unwrap_or_else(|| panic!("{name} is not a posable bone"));
                for (v, r) in e.iter().zip([x, y, z]) {
                    assert!(*v >= r.0 - 1e-12 && *v <= r.1 + 1e-12, "{name} {e:?}");
                }
            }
        }
    }
}
