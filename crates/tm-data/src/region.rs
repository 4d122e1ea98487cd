//! Body regions: the parts a per-region evaluation reports (hands, forearms, upper arms, legs,
//! feet, torso, head), and the sampling weight each part gets in a training pool.
use serde::{Deserialize, Serialize};

/// A body part. Generated pair sets label every point of A with one (`A_region.txt`, one name
/// per line), so `eval` can report the error per part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Region {
    /// Neck, head and face.
    Head,
    /// Spine, pelvis, chest, clavicles and shoulders.
    Torso,
    /// Upper arms (shoulder to elbow).
    UpperArms,
    /// Forearms (elbow to wrist).
    Forearms,
    /// Wrists, palms and fingers.
    Hands,
    /// Thighs and shins.
    Legs,
    /// Ankles, feet and toes.
    Feet,
    /// A tail (animals).
    Tail,
}

impl Region {
    /// Every region, in report order.
    pub const ALL: [Region; 8] =
        [Region::Head, Region::Torso, Region::UpperArms, Region::Forearms, Region::Hands, Region::Legs, Region::Feet, Region::Tail];

    /// The name written in pair sets and reports.
    pub fn name(self) -> &'static str {
        match self {
            Region::Head => "head",
            Region::Torso => "torso",
            Region::UpperArms => "upper-arms",
            Region::Forearms => "forearms",
            Region::Hands => "hands",
            Region::Legs => "legs",
            Region::Feet => "feet",
            Region::Tail => "tail",
        }
    }

    /// The region of a MakeHuman rig bone (`finger2-3.L`, `lowerarm01.R`, `spine03`, …).
    pub fn of_bone(bone: &str) -> Region {
        let stem = bone.trim_end_matches(".L").trim_end_matches(".R");
        let starts = |p: &[&str]| p.iter().any(|s| stem.starts_with(s));
        if starts(&["finger", "metacarpal", "wrist"]) {
            Region::Hands
        } else if starts(&["lowerarm"]) {
            Region::Forearms
        } else if starts(&["upperarm"]) {
            Region::UpperArms
        } else if starts(&["upperleg", "lowerleg"]) {
            Region::Legs
        } else if starts(&["foot", "toe"]) {
            Region::Feet
        } else if starts(&["spine", "pelvis", "root", "clavicle", "shoulder", "breast"]) {
            Region::Torso
        } else {
            // neck, head, jaw, eyes, tongue and the facial muscles.
            Region::Head
        }
    }

    /// Relative sampling weight in a training pool (weighted farthest point sampling: a part of
    /// weight `w` gets about `w²` times its surface share). Small parts that carry a whole
    /// articulated structure (hands, feet) get more points than their area would give them.
    pub fn pool_weight(self) -> f32 {
        match self {
            Region::Hands => 2.0,
            Region::Feet => 1.4,
            Region::Head => 1.3,
            Region::Forearms | Region::Tail => 1.2,
            _ => 1.0,
        }
    }
}

impl std::fmt::Display for Region {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Region {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Region::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("unknown body region `{s}` (expected one of {})", Region::ALL.map(Region::name).join(", ")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bones_map_to_their_parts() {
        assert_eq!(Region::of_bone("finger2-3.L"), Region::Hands);
        assert_eq!(Region::of_bone("wrist.R"), Region::Hands);
        assert_eq!(Region::of_bone("lowerarm02.L"), Region::Forearms);
        assert_eq!(Region::of_bone("upperarm01.R"), Region::UpperArms);
        assert_eq!(Region::of_bone("lowerleg01.L"), Region::Legs);
        assert_eq!(Region::of_bone("toe3-2.R"), Region::Feet);
        assert_eq!(Region::of_bone("spine04"), Region::Torso);
        assert_eq!(Region::of_bone("oris06.L"), Region::Head);
        assert_eq!(Region::of_bone("neck02"), Region::Head);
        for r in Region::ALL {
            assert_eq!(r.name().parse::<Region>(), Ok(r));
        }
        assert!("elbow".parse::<Region>().is_err());
    }
}
