//! Symmetric Chamfer distance between two clouds (Euclidean, not squared).
use crate::mesh::Point;
use crate::spatial::PointIndex;

/// The two directed terms of the Chamfer distance:
/// `(mean_{a∈A} min_{b∈B} ‖a − b‖, mean_{b∈B} min_{a∈A} ‖a − b‖)`.
///
/// # Panics
/// If either cloud is empty.
pub fn chamfer_terms(a: &[Point], b: &[Point]) -> (f32, f32) {
    let mean_dist = |from: &[Point], to: &[Point]| {
        let d = PointIndex::new(to).nearest_dist_sq(from);
        (d.iter().map(|&x| (x as f64).sqrt()).sum::<f64>() / from.len() as f64) as f32
    };
    (mean_dist(a, b), mean_dist(b, a))
}

/// docs/method.md, "Evaluation protocol": `(mean_a min_b + mean_b min_a) / 2`.
///
/// # Panics
/// If either cloud is empty.
pub fn chamfer_distance(a: &[Point], b: &[Point]) -> f32 {
    let (ab, ba) = chamfer_terms(a, b);
    (ab + ba) / 2.0
}

/// The Chamfer distance split by a labelling of A's points (body regions of a fitted
/// template): for label `r`, `(mean_{a∈A_r} min_b ‖a − b‖ + mean_{b: nearest a in A_r} ‖a − b‖) / 2`,
/// where the second term takes the B points whose nearest A point carries `r`. Labels that get
/// no B point use the first term alone.
///
/// # Panics
/// If either cloud is empty or `labels` is not one per point of `a`.
pub fn chamfer_by_label<L: Ord + Clone>(a: &[Point], labels: &[L], b: &[Point]) -> std::collections::BTreeMap<L, f32> {
    assert_eq!(a.len(), labels.len(), "one label per point");
    let mut sums: std::collections::BTreeMap<L, [(f64, usize); 2]> = std::collections::BTreeMap::new();
    let to_b = PointIndex::new(b).nearest_dist_sq(a);
    for (l, d) in labels.iter().zip(&to_b) {
        let e = &mut sums.entry(l.clone()).or_insert([(0.0, 0); 2])[0];
        e.0 += (*d as f64).sqrt();
        e.1 += 1;
    }
    let index_a = PointIndex::new(a);
    for q in b {
        let (i, d) = index_a.nearest(q);
        let e = &mut sums.get_mut(&labels[i]).expect("label of a point of A")[1];
        e.0 += (d as f64).sqrt();
        e.1 += 1;
    }
    sums.into_iter()
        .map(|(l, [ab, ba])| {
            let ab = ab.0 / ab.1.max(1) as f64;
            let v = if ba.1 > 0 { (ab + ba.0 / ba.1 as f64) / 2.0 } else { ab };
            (l, v as f32)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_by_label_isolates_the_moved_part() {
        // Two clusters; only the second one's copy is displaced by 0.1.
        let a: Vec<Point> = (0..20).map(|i| [i as f32 * 0.01, 0.0, if i < 10 { 0.0 } else { 5.0 }]).collect();
        let labels: Vec<u8> = (0..20).map(|i| (i >= 10) as u8).collect();
        let b: Vec<Point> = a.iter().map(|p| if p[2] > 1.0 { [p[0], 0.1, p[2]] } else { *p }).collect();
        let by = chamfer_by_label(&a, &labels, &b);
        assert!(by[&0] < 1e-6, "{by:?}");
        assert!((by[&1] - 0.1).abs() < 1e-5, "{by:?}");
    }

    #[test]
    fn zero_on_itself_and_symmetric() {
        let a = crate::fixtures::random_cube(300, 1);
        let b = crate::fixtures::random_cube(200, 2);
        assert_eq!(chamfer_distance(&a, &a), 0.0);
        assert!((chamfer_distance(&a, &b) - chamfer_distance(&b, &a)).abs() < 1e-7);
    }

    #[test]
    fn shift_of_a_single_point() {
        let a = vec![[0.0, 0.0, 0.0]];
        let b = vec![[3.0, 4.0, 0.0]];
        assert_eq!(chamfer_terms(&a, &b), (5.0, 5.0));
        assert_eq!(chamfer_distance(&a, &b), 5.0);
    }
}
