//! Where the hands of a pose family end up: contact with the body and penetration.
//!
//! `cargo run --release -p tm-data --example pose_contact [FAMILY] [COUNT]` (default: the four
//! contact families, 200 bodies each, wide shapes). Needs the assets (`transmatch data
//! fetch-assets`). Per hand, over the bodies drawn:
//! - `touch`: the share of hands with a vertex within 2 cm of the torso (head for hands to the
//!   face, the other arm for crossed arms),
//! - `gap`: the median of that nearest distance, metres,
//! - `deep`: the share of hands with a vertex more than 2 cm inside the body (a signed distance
//!   along the nearest body vertex's normal),
//! - `y`, `z`: the hand centroid's height above the crotch (the torso's lowest vertex) and depth in front of the torso
//!   centre, and `elbow-out`: the share whose forearm centroid is further from the body's mid
//!   plane than the hand (elbows out, as on the hips).
//!
//! `… --example pose_contact search hips|behind|face|crossed` is how the recipes were fitted: a
//! grid over one arm's shoulder, upper-arm twist and elbow on the mean shape, ranked by how close
//! the hand and forearm come to where the pose puts them, touching the body without entering it.

use rand::SeedableRng;
use tm_data::body::BodyModel;
use tm_data::pose::{PoseFamily, PoseParams};
use tm_data::region::Region;
use tm_data::shape::{Build, ShapeParams};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let families: Vec<PoseFamily> = match args.first() {
        Some(name) if name == "search" => Vec::new(),
        Some(name) => vec![PoseFamily::from_name(name).unwrap_or_else(|| panic!("unknown family {name}"))],
        None => vec![PoseFamily::HandsOnHips, PoseFamily::HandsToFace, PoseFamily::CrossedArms, PoseFamily::BehindBack],
    };
    let count: usize = args.get(1).and_then(|c| c.parse().ok()).unwrap_or(200);
    let model = BodyModel::load(&tm_data::assets::default_dir()).expect("assets (transmatch data fetch-assets)");
    let regions = model.regions();
    let rest = model
        .generate(
            &ShapeParams::default(),
            &PoseParams::sample(PoseFamily::Rest, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).angles(&model),
        )
        .expect("rest body");
    let ids = |r: Region| -> Vec<usize> { (0..regions.len()).filter(|&i| regions[i] == r).collect() };
    let side_of = |i: usize| rest.vertices[i][0] > 0.0;
    let (hands, forearms, upper, torso, head) =
        (ids(Region::Hands), ids(Region::Forearms), ids(Region::UpperArms), ids(Region::Torso), ids(Region::Head));
    let legs = ids(Region::Legs);
    if args.first().map(String::as_str) == Some("search") {
        // search FAMILY: grid over the left shoulder and elbow for the mean shape, hand and
        // forearm centroids towards a target (torso-centre coordinates, y above the crotch).
        let fam = args[1].as_str();
        let (hand_t, fore_t, target): ([Option<f64>; 3], [Option<f64>; 3], &[usize]) = match fam {
            "hips" => ([None, Some(0.22), Some(0.0)], [Some(0.33), Some(0.33), Some(-0.02)], &torso),
            "behind" => ([Some(0.06), Some(0.2), None], [Some(0.25), Some(0.3), Some(-0.1)], &torso),
            "face" => ([Some(0.04), Some(0.82), None], [None, Some(0.6), Some(0.2)], &head),
            _ => ([Some(-0.12), Some(0.42), None], [Some(0.05), Some(0.42), Some(0.2)], &torso),
        };
        let grid = |a: f64, b: f64, n: usize| (0..n).map(move |i| a + (b - a) * i as f64 / (n - 1) as f64);
        let mut results = Vec::new();
        for flex in grid(-0.7, 1.8, 8) {
            for twist in grid(-1.0, 1.0, 5) {
                for abduct in grid(-0.7, 1.4, 8) {
                    for elbow in grid(0.6, 1.9, 6) {
                        for twist2 in grid(-1.0, 1.0, 5) {
                            let pose = PoseParams {
                                family: PoseFamily::Rest,
                                yaw: 0.0,
                                pitch: 0.0,
                                joints: vec![
                                    ("upperarm01.L".into(), [flex, twist / 2.0, abduct]),
                                    ("upperarm02.L".into(), [0.0, twist / 2.0 + twist2, 0.0]),
                                    ("lowerarm01.L".into(), [elbow, 0.0, 0.0]),
                                ],
                            };
                            let body = model.generate(&ShapeParams::default(), &pose.angles(&model)).expect("body");
                            let v: Vec<[f64; 3]> = body.vertices.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
                            let mean = |ids: &[usize]| -> [f64; 3] {
                                let mut s = [0.0; 3];
                                for &i in ids {
                                    (0..3).for_each(|a| s[a] += v[i][a]);
                                }
                                s.map(|x| x / ids.len() as f64)
                            };
                            let hand: Vec<usize> = hands.iter().copied().filter(|&i| side_of(i)).collect();
                            let fore: Vec<usize> = forearms.iter().copied().filter(|&i| side_of(i)).collect();
                            let crotch = torso.iter().map(|&i| v[i][1]).fold(f64::INFINITY, f64::min);
                            let tc = mean(&torso);
                            let rel = |p: [f64; 3]| [p[0] - tc[0], p[1] - crotch, p[2] - tc[2]];
                            let (h, f) = (rel(mean(&hand)), rel(mean(&fore)));
                            let mut cost = 0.0;
                            for a in 0..3 {
                                cost += hand_t[a].map_or(0.0, |t| (h[a] - t).powi(2)) + fore_t[a].map_or(0.0, |t| (f[a] - t).powi(2));
                            }
                            let gap = hand.iter().map(|&i| nearest(&v, i, target).1).fold(f64::INFINITY, f64::min);
                            cost += 4.0 * (gap - 0.01).powi(2);
                            let normals = tm_geom::mesh::vertex_normals(&v, &model.faces);
                            let body_ids: Vec<usize> = torso.iter().chain(&head).copied().collect();
                            let deep = hand
                                .iter()
                                .map(|&i| {
                                    let (j, _) = nearest(&v, i, &body_ids);
                                    (0..3).map(|a| (v[i][a] - v[j][a]) * normals[j][a]).sum::<f64>()
                                })
                                .fold(f64::INFINITY, f64::min);
                            cost += 4.0 * (deep.min(0.0)).powi(2);
                            results.push((cost, [flex, twist, abduct, elbow, twist2], h, f, gap, deep));
                        }
                    }
                }
            }
        }
        results.sort_by(|a, b| a.0.total_cmp(&b.0));
        for r in results.iter().take(12) {
            println!("cost {:.4}  flex {:+.2} twist {:+.2} abduct {:+.2} elbow {:.2} twist2 {:+.2}  hand {:+.2?}  fore {:+.2?}  gap {:.3} deep {:+.3}", r.0, r.1[0], r.1[1], r.1[2], r.1[3], r.1[4], r.2, r.3, r.4, r.5);
        }
        return;
    }
    for family in families {
        let mut stats = Stats::default();
        for k in 0..count {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1000 + k as u64);
            let shape = ShapeParams::random_adult_wide(Build::Any, &mut rng);
            let pose = PoseParams::sample(family, 0.0, &mut rng);
            let body = model.generate(&shape, &pose.angles(&model)).expect("body");
            let v: Vec<[f64; 3]> = body.vertices.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
            let normals = tm_geom::mesh::vertex_normals(&v, &model.faces);
            let mean = |ids: &[usize]| -> [f64; 3] {
                let mut s = [0.0; 3];
                for &i in ids {
                    (0..3).for_each(|a| s[a] += v[i][a]);
                }
                s.map(|x| x / ids.len() as f64)
            };
            let hip_y = torso.iter().map(|&i| v[i][1]).fold(f64::INFINITY, f64::min);
            let torso_c = mean(&torso);
            for left in [true, false] {
                let hand: Vec<usize> = hands.iter().copied().filter(|&i| side_of(i) == left).collect();
                let fore: Vec<usize> = forearms.iter().copied().filter(|&i| side_of(i) == left).collect();
                let other_arm: Vec<usize> = upper.iter().chain(&forearms).copied().filter(|&i| side_of(i) != left).collect();
                let target: &[usize] = match family {
                    PoseFamily::HandsToFace => &head,
                    PoseFamily::CrossedArms => &other_arm,
                    _ => &torso,
                };
                let body_ids: Vec<usize> = torso.iter().chain(&head).chain(&legs).copied().collect();
                let gap = hand.iter().map(|&i| nearest(&v, i, target).1).fold(f64::INFINITY, f64::min);
                let deep = hand.iter().any(|&i| {
                    let (j, _) = nearest(&v, i, &body_ids);
                    let d: f64 = (0..3).map(|a| (v[i][a] - v[j][a]) * normals[j][a]).sum();
                    d < -0.02
                });
                let c = mean(&hand);
                let f = mean(&fore);
                stats.add(gap, deep, c[1] - hip_y, c[2] - torso_c[2], (f[0] - torso_c[0]).abs() > (c[0] - torso_c[0]).abs());
            }
        }
        stats.print(&family.name());
    }
}

/// Nearest vertex of `set` to vertex `i` and its distance.
fn nearest(v: &[[f64; 3]], i: usize, set: &[usize]) -> (usize, f64) {
    let mut best = (i, f64::INFINITY);
    for &j in set {
        let d = (0..3).map(|a| (v[i][a] - v[j][a]).powi(2)).sum::<f64>();
        if d < best.1 {
            best = (j, d);
        }
    }
    (best.0, best.1.sqrt())
}

#[derive(Default)]
struct Stats {
    gaps: Vec<f64>,
    deep: usize,
    y: f64,
    z: f64,
    elbow_out: usize,
}

impl Stats {
    fn add(&mut self, gap: f64, deep: bool, y: f64, z: f64, elbow_out: bool) {
        self.gaps.push(gap);
        self.deep += deep as usize;
        self.y += y;
        self.z += z;
        self.elbow_out += elbow_out as usize;
    }
    fn print(&mut self, name: &str) {
        let n = self.gaps.len() as f64;
        self.gaps.sort_by(f64::total_cmp);
        let touch = self.gaps.iter().filter(|&&g| g < 0.02).count() as f64 / n;
        println!(
            "{name:14} hands {n:4}  touch {:5.1} %  gap {:.3}  deep {:5.1} %  y {:+.3}  z {:+.3}  elbow-out {:5.1} %",
            100.0 * touch,
            self.gaps[self.gaps.len() / 2],
            100.0 * self.deep as f64 / n,
            self.y / n,
            self.z / n,
            100.0 * self.elbow_out as f64 / n
        );
    }
}
