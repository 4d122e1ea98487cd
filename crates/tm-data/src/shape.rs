//! Body shape parameters and the MakeHuman 1.1 macro formula (docs/body-model.md §4.2–§4.3).
use rand::Rng;
use rand_distr::{Distribution, Gamma};
use serde::{Deserialize, Serialize};

/// Local targets worth randomising (§4.3): `(group, category stem, max |v|)`. A category
/// `x-decr-incr` uses `x-incr` for `v > 0` and `x-decr` for `v < 0`; arm/leg categories have a
/// left and a right file (`l-…`, `r-…`, except the `measure-` ones) that share one value, so the
/// body stays symmetric.
pub const LOCAL_TARGETS: [(&str, &str, f64); 27] = [
    ("stomach", "stomach-pregnant", 0.3),
    ("buttocks", "buttocks-volume", 0.5),
    ("hip", "hip-scale-horiz", 0.5),
    ("hip", "hip-scale-depth", 0.5),
    ("hip", "hip-scale-vert", 0.5),
    ("torso", "torso-scale-horiz", 0.5),
    ("torso", "torso-scale-depth", 0.5),
    ("torso", "torso-vshape", 0.5),
    ("torso", "measure-waist-circ", 0.5),
    ("torso", "measure-hips-circ", 0.5),
    ("torso", "measure-bust-circ", 0.5),
    ("torso", "measure-underbust-circ", 0.5),
    ("torso", "measure-shoulder-dist", 0.5),
    ("arms", "upperarm-fat", 0.5),
    ("arms", "lowerarm-fat", 0.5),
    ("arms", "upperarm-muscle", 0.5),
    ("arms", "lowerarm-muscle", 0.5),
    ("arms", "measure-upperarm-length", 0.5),
    ("arms", "measure-lowerarm-length", 0.5),
    ("arms", "measure-upperarm-circ", 0.5),
    ("legs", "upperleg-fat", 0.5),
    ("legs", "lowerleg-fat", 0.5),
    ("legs", "measure-upperleg-height", 0.5),
    ("legs", "measure-lowerleg-height", 0.5),
    ("legs", "measure-thigh-circ", 0.5),
    ("neck", "measure-neck-circ", 0.5),
    ("neck", "measure-neck-height", 0.5),
];

/// Groups whose targets come as a left and a right file.
const SIDED_GROUPS: [&str; 2] = ["arms", "legs"];

/// Macro and local shape inputs, each macro value in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeParams {
    /// 0 = female, 1 = male.
    pub gender: f64,
    /// 0 = 1 year, 0.5 = 25 years, 1 = 90 years.
    pub age: f64,
    /// Muscle tone.
    pub muscle: f64,
    /// Body weight.
    pub weight: f64,
    /// Height slider (non-linear in stature; keep ≤ 0.65 for adults).
    pub height: f64,
    /// Proportions (0 uncommon … 1 ideal).
    pub proportions: f64,
    /// Race weights `[african, asian, caucasian]` (normalised to sum 1 when used).
    pub race: [f64; 3],
    /// Local slider values, `(category stem, v ∈ [−1, 1])`.
    pub local: Vec<(String, f64)>,
}

impl Default for ShapeParams {
    /// The default MakeHuman body: every input 0.5, races 1/3, no local targets.
    fn default() -> Self {
        ShapeParams {
            gender: 0.5,
            age: 0.5,
            muscle: 0.5,
            weight: 0.5,
            height: 0.5,
            proportions: 0.5,
            race: [1.0 / 3.0; 3],
            local: Vec::new(),
        }
    }
}

/// Body-weight range of [`ShapeParams::random_adult_wide`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Build {
    /// The whole range, extremes over-represented.
    #[default]
    Any,
    /// Weight slider 0.75–1 (heavy to obese).
    Heavy,
    /// Weight slider 0–0.22 (very slim).
    Slim,
}

/// `(min, average, max)` split of a slider.
fn three_way(x: f64) -> [(&'static str, f64); 3] {
    let max = (2.0 * x - 1.0).max(0.0);
    let min = (1.0 - 2.0 * x).max(0.0);
    [("min", min), ("average", 1.0 - min - max), ("max", max)]
}

impl ShapeParams {
    /// A random adult (§4.2 "recommended random adult") with random local targets.
    pub fn random_adult(rng: &mut impl Rng) -> Self {
        let gamma = Gamma::new(1.0, 1.0).expect("valid gamma");
        let race = [gamma.sample(rng), gamma.sample(rng), gamma.sample(rng)];
        let local = LOCAL_TARGETS.iter().map(|&(_, stem, max)| (stem.to_string(), rng.random_range(-0.5..=max))).collect();
        ShapeParams {
            gender: rng.random_range(0.0..=1.0),
            age: rng.random_range(0.35..=0.85),
            muscle: rng.random_range(0.2..=0.85),
            weight: rng.random_range(0.15..=0.85),
            height: rng.random_range(0.25..=0.65),
            proportions: rng.random_range(0.3..=1.0),
            race,
            local,
        }
    }

    /// A random adult over the wider range of real adult populations: weight and muscle over
    /// the whole slider (very slim to obese, frail to very muscular; a quarter of the bodies heavy,
    /// a fifth very slim), stature about 1.40–1.85 m (women) and 1.53–2.0 m (men), wider local
    /// targets (belly, hips, chest, limb girth). `build` narrows the weight: see [`Build`].
    pub fn random_adult_wide(build: Build, rng: &mut impl Rng) -> Self {
        let gamma = Gamma::new(1.0, 1.0).expect("valid gamma");
        let race = [gamma.sample(rng), gamma.sample(rng), gamma.sample(rng)];
        let r: f64 = rng.random_range(0.0..1.0);
        let weight = match build {
            Build::Heavy => rng.random_range(0.75..=1.0),
            Build::Slim => rng.random_range(0.0..=0.22),
            Build::Any if r < 0.25 => rng.random_range(0.75..=1.0),
            Build::Any if r < 0.45 => rng.random_range(0.0..=0.22),
            Build::Any => rng.random_range(0.15..=0.85),
        };
        let muscle = if rng.random_bool(0.2) { rng.random_range(0.75..=1.0) } else { rng.random_range(0.0..=0.85) };
        // Heavier bodies carry more local volume; slim ones less.
        let girth: f64 = (weight - 0.5) * 0.8;
        let local = LOCAL_TARGETS
            .iter()
            .map(|&(_, stem, max)| {
                let volume = stem.contains("fat")
                    || stem.contains("circ")
                    || stem.contains("pregnant")
                    || stem.contains("volume")
                    || stem.contains("scale-horiz")
                    || stem.contains("scale-depth");
                let centre = if volume { girth } else { 0.0 };
                let wide_max = if stem == "stomach-pregnant" { 0.6 } else { 1.0_f64.min(max * 1.6) };
                (stem.to_string(), (centre + rng.random_range(-0.5..=0.5_f64)).clamp(-0.8, wide_max))
            })
            .collect();
        ShapeParams {
            gender: rng.random_range(0.0..=1.0),
            age: rng.random_range(0.35..=0.85),
            muscle,
            weight,
            height: rng.random_range(0.22..=0.69),
            proportions: rng.random_range(0.2..=1.0),
            race,
            local,
        }
    }

    /// The targets and weights this shape mixes: names are paths below `targets/` without
    /// `.target.gz`. Zero weights are skipped.
    pub fn target_weights(&self) -> Vec<(String, f64)> {
        let c = |x: f64| x.clamp(0.0, 1.0);
        let genders = [("female", 1.0 - c(self.gender)), ("male", c(self.gender))];
        let a = c(self.age);
        let ages = if a < 0.5 {
            let baby = (1.0 - a / 0.1875).max(0.0);
            let young = ((a - 0.1875) / 0.3125).max(0.0);
            let child = ((a / 0.1875).min(1.0) - young).max(0.0);
            [("baby", baby), ("child", child), ("young", young), ("old", 0.0)]
        } else {
            let old = 2.0 * a - 1.0;
            [("baby", 0.0), ("child", 0.0), ("young", 1.0 - old), ("old", old)]
        };
        let muscles = three_way(c(self.muscle));
        let weights = three_way(c(self.weight));
        let h = c(self.height);
        let heights = [("min", (1.0 - 2.0 * h).max(0.0)), ("max", (2.0 * h - 1.0).max(0.0))];
        let p = c(self.proportions);
        let props = [("uncommon", (1.0 - 2.0 * p).max(0.0)), ("ideal", (2.0 * p - 1.0).max(0.0))];
        let race_sum: f64 = self.race.iter().map(|r| r.max(0.0)).sum();
        let races = ["african", "asian", "caucasian"]
            .iter()
            .zip(self.race)
            .map(|(n, r)| (*n, if race_sum > 0.0 { r.max(0.0) / race_sum } else { 1.0 / 3.0 }))
            .collect::<Vec<_>>();

        let mut out = Vec::new();
        let mut push = |name: String, w: f64| {
            if w > 0.0 {
                out.push((name, w));
            }
        };
        for &(g, wg) in &genders {
            for &(ag, wa) in &ages {
                if wg * wa == 0.0 {
                    continue;
                }
                for &(r, wr) in &races {
                    push(format!("macrodetails/{r}-{g}-{ag}"), wr * wg * wa);
                }
                for &(m, wm) in &muscles {
                    for &(wt, ww) in &weights {
                        let base = wg * wa * wm * ww;
                        if base == 0.0 {
                            continue;
                        }
                        let stem = format!("{g}-{ag}-{m}muscle-{wt}weight");
                        push(format!("macrodetails/universal-{stem}"), base);
                        for &(hn, wh) in &heights {
                            push(format!("macrodetails/height/{stem}-{hn}height"), base * wh);
                        }
                        if ag != "baby" {
                            for &(pn, wp) in &props {
                                push(format!("macrodetails/proportions/{stem}-{pn}proportions"), base * wp);
                            }
                        }
                    }
                }
            }
        }
        for (stem, v) in &self.local {
            let Some(&(group, _, _)) = LOCAL_TARGETS.iter().find(|t| t.1 == stem) else { continue };
            let v = v.clamp(-1.0, 1.0);
            let dir = if v > 0.0 { "incr" } else { "decr" };
            let sides: &[&str] = if SIDED_GROUPS.contains(&group) && !stem.starts_with("measure-") { &["l-", "r-"] } else { &[""] };
            for side in sides {
                push(format!("{group}/{side}{stem}-{dir}"), v.abs());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn macro_weights_partition_unity() {
        // Gender × age weights of the race targets sum to 1 for any input.
        for (g, a) in [(0.0, 0.1), (0.3, 0.4), (1.0, 0.9), (0.5, 0.5)] {
            let s = ShapeParams { gender: g, age: a, ..Default::default() };
            let total: f64 = s
                .target_weights()
                .iter()
                .filter(|(n, _)| n.starts_with("macrodetails/") && n.matches('/').count() == 1 && !n.starts_with("macrodetails/universal"))
                .map(|x| x.1)
                .sum();
            assert!((total - 1.0).abs() < 1e-9, "g {g} a {a}: {total}");
        }
    }

    #[test]
    fn default_body_uses_the_expected_files() {
        let w = ShapeParams::default().target_weights();
        let names: Vec<&str> = w.iter().map(|x| x.0.as_str()).collect();
        assert!(names.contains(&"macrodetails/caucasian-male-young"));
        assert!(names.contains(&"macrodetails/universal-female-young-averagemuscle-averageweight"));
        assert!(!names.iter().any(|n| n.contains("height/")), "h = 0.5 adds no height target");
        assert_eq!(names.len(), 8, "{names:?}");
    }

    #[test]
    fn wide_adults_span_the_weight_range() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let w: Vec<f64> = (0..2000).map(|_| ShapeParams::random_adult_wide(Build::Any, &mut rng).weight).collect();
        let heavy = w.iter().filter(|&&x| x >= 0.75).count();
        let slim = w.iter().filter(|&&x| x <= 0.22).count();
        assert!(heavy > 500 && slim > 400, "heavy {heavy}, slim {slim} of 2000");
        for _ in 0..100 {
            let h = ShapeParams::random_adult_wide(Build::Heavy, &mut rng);
            assert!(h.weight >= 0.75 && h.local.iter().all(|(_, v)| (-0.8..=1.0).contains(v)));
            assert!(ShapeParams::random_adult_wide(Build::Slim, &mut rng).weight <= 0.22);
        }
    }

    #[test]
    fn local_targets_are_sided_for_limbs() {
        let s = ShapeParams { local: vec![("upperarm-fat".into(), -0.4), ("stomach-pregnant".into(), 0.2)], ..Default::default() };
        let w = s.target_weights();
        assert!(w.iter().any(|(n, v)| n == "arms/l-upperarm-fat-decr" && (*v - 0.4).abs() < 1e-12));
        assert!(w.iter().any(|(n, _)| n == "arms/r-upperarm-fat-decr"));
        assert!(w.iter().any(|(n, _)| n == "stomach/stomach-pregnant-incr"));
    }
}
