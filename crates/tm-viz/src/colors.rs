//! Colour maps: the authors' coordinate-based correspondence colouring and an error heat map.
use tm_geom::Point;

/// Errors at or above this value get the darkest heat-map colour (mean geodesic error units).
pub const ERROR_SATURATION: f32 = 0.25;

/// Colour of every point of a reference shape from its position: the bounding box mapped to the
/// RGB cube (x → red, y → green, z → blue), so nearby points get nearby colours.
pub fn reference_colors(reference: &[Point]) -> Vec<[u8; 3]> {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in reference {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    reference
        .iter()
        .map(|p| {
            [0, 1, 2].map(|k| {
                let t = if hi[k] > lo[k] { (p[k] - lo[k]) / (hi[k] - lo[k]) } else { 0.5 };
                (40.0 + 215.0 * t.clamp(0.0, 1.0)).round() as u8
            })
        })
        .collect()
}

/// Correspondence colours: point i of a shape gets the reference colour of `map[i]` (an index
/// into `reference`); `None` entries (no match) are grey.
pub fn correspondence_colors(reference: &[Point], map: &[Option<usize>]) -> Vec<[u8; 3]> {
    let base = reference_colors(reference);
    map.iter().map(|m| m.and_then(|j| base.get(j).copied()).unwrap_or([128, 128, 128])).collect()
}

/// Heat map: white at 0 through yellow and red to black at [`ERROR_SATURATION`] and above.
pub fn error_color(error: f32) -> [u8; 3] {
    if !error.is_finite() {
        return [0, 0, 0];
    }
    let t = (error / ERROR_SATURATION).clamp(0.0, 1.0);
    let stops: [(f32, [f32; 3]); 4] =
        [(0.0, [255.0, 255.0, 255.0]), (0.25, [255.0, 220.0, 60.0]), (0.6, [220.0, 30.0, 20.0]), (1.0, [0.0, 0.0, 0.0])];
    for w in stops.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t <= t1 {
            let s = (t - t0) / (t1 - t0);
            return [0, 1, 2].map(|k| (c0[k] + s * (c1[k] - c0[k])).round() as u8);
        }
    }
    [0, 0, 0]
}

/// [`error_color`] for every value.
pub fn error_colors(errors: &[f32]) -> Vec<[u8; 3]> {
    errors.iter().map(|&e| error_color(e)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_map_ends() {
        assert_eq!(error_color(0.0), [255, 255, 255]);
        assert_eq!(error_color(0.25), [0, 0, 0]);
        assert_eq!(error_color(3.0), [0, 0, 0]);
        let mid = error_color(0.15);
        assert!(mid[0] > mid[2], "reddish in the middle: {mid:?}");
    }

    #[test]
    fn correspondence_colours_follow_the_map() {
        let reference = vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]];
        let c = correspondence_colors(&reference, &[Some(1), Some(0), None]);
        assert_eq!(c[0], [255, 255, 255]);
        assert_eq!(c[1], [40, 40, 40]);
        assert_eq!(c[2], [128, 128, 128]);
    }
}
