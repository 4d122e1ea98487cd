//! The ends of a shape (fingertips, toes, the top of the head: the local maxima of the geodesic
//! distance from the shape's centre) and their matching between two shapes given a rough map.
//!
//! A map can be right where a part starts and slide along it (a hand matched a few centimetres
//! up the forearm, a thumb onto the index finger). The ends do not slide: a fingertip is a
//! fingertip whatever the pose. Each end of A is matched to an end of B near its match, the
//! assignment chosen so that the ends' geodesic distances to each other agree on both shapes
//! (the thumb's tip is farther from the little finger's than the ring finger's is), and an end
//! whose distances to its neighbours the other ends contradict is left out.
use tm_geom::geodesic::Graph;
use tm_geom::Mesh;

use crate::SpectralError;

/// Radius of the geodesic ball over which an end is the farthest point from the centre, in the
/// shape's frame (4 cm on a body in metres: a fingertip, not a knuckle).
pub const END_RADIUS: f32 = 0.04;
/// How far (geodesically, on B) an end's match may lie from an end of B for that end's group to
/// get its vote (20 cm: a hand matched most of a hand's length up the arm); a pair farther apart
/// than twice this is never kept.
pub const MATCH_RADIUS: f32 = 0.2;
/// Ends within this geodesic distance of each other check each other's matches (a hand's
/// fingertips, a foot's toes).
pub const NEIGHBOURHOOD: f32 = 0.3;
/// The RMS relative residual over its neighbours above which an end's match is dropped.
pub const END_THRESHOLD: f32 = 0.2;
/// The offset `c` of the relative residual `(x − y) / (x + y + c)` between two ends' distances.
const DISTANCE_OFFSET: f32 = 0.02;
/// The relative residual of two ends' distances that weighs as much as a match
/// [`MATCH_RADIUS`] away from its end's match.
const PAIR_SCALE: f32 = 0.05;

/// The ends of a mesh (module doc): the vertices farthest from its centre (the vertex nearest
/// its mean point) within [`END_RADIUS`] around them, farthest first.
///
/// # Errors
/// A mesh whose faces are out of range.
pub fn ends(mesh: &Mesh) -> Result<Vec<usize>, SpectralError> {
    let n = mesh.points.len();
    if n == 0 || mesh.faces.is_empty() {
        return Ok(Vec::new());
    }
    let graph = Graph::from_mesh(mesh)?;
    let mean = mesh.points.iter().fold([0f64; 3], |s, p| [s[0] + p[0] as f64, s[1] + p[1] as f64, s[2] + p[2] as f64]);
    let mean = [(mean[0] / n as f64) as f32, (mean[1] / n as f64) as f32, (mean[2] / n as f64) as f32];
    let centre = (0..n)
        .min_by(|&i, &j| tm_geom::mesh::dist_sq(&mesh.points[i], &mean).total_cmp(&tm_geom::mesh::dist_sq(&mesh.points[j], &mean)))
        .unwrap_or(0);
    let from_centre = graph.dijkstra(centre);
    // Local maxima over the ring first (cheap), then over the ball.
    let mut found: Vec<usize> = (0..n)
        .filter(|&i| {
            from_centre[i].is_finite()
                && graph.neighbours(i).next().is_some()
                && graph.neighbours(i).all(|j| from_centre[j] <= from_centre[i])
        })
        .filter(|&i| !graph.any_within(i, END_RADIUS, |j| from_centre[j] > from_centre[i]))
        .collect();
    found.sort_by(|&i, &j| from_centre[j].total_cmp(&from_centre[i]));
    // Plateaus give ties: keep one vertex per end.
    let mut kept: Vec<usize> = Vec::new();
    for i in found {
        if kept.iter().all(|&k| tm_geom::mesh::dist_sq(&mesh.points[k], &mesh.points[i]) > (END_RADIUS * 0.5).powi(2)) {
            kept.push(i);
        }
    }
    Ok(kept)
}

/// Groups of ends within [`NEIGHBOURHOOD`] of each other (single linkage), from their mutual
/// distances `d(k, k2)`.
fn groups(m: usize, d: impl Fn(usize, usize) -> f32) -> Vec<Vec<usize>> {
    let mut label: Vec<usize> = (0..m).collect();
    fn root(label: &mut [usize], k: usize) -> usize {
        let mut r = k;
        while label[r] != r {
            r = label[r];
        }
        label[k] = r;
        r
    }
    for k in 0..m {
        for k2 in k + 1..m {
            if d(k, k2) <= NEIGHBOURHOOD {
                let (r, r2) = (root(&mut label, k), root(&mut label, k2));
                label[r.max(r2)] = r.min(r2);
            }
        }
    }
    let mut out: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for k in 0..m {
        let r = root(&mut label, k);
        out.entry(r).or_default().push(k);
    }
    out.into_values().collect()
}

/// Every injective assignment of the first `small` of `0..small` into `0..large`, as the images.
fn injections(small: usize, large: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut cur = Vec::with_capacity(small);
    fn go(small: usize, large: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == small {
            out.push(cur.clone());
            return;
        }
        for l in 0..large {
            if !cur.contains(&l) {
                cur.push(l);
                go(small, large, cur, out);
                cur.pop();
            }
        }
    }
    go(small, large, &mut cur, &mut out);
    out
}

/// A's ends matched to B's given `map` (`[n_A]`, row i: the B point matched to A's point i):
/// pairs `(end of A, end of B)` (module doc).
///
/// # Errors
/// A map of another length, a match outside B, or faces out of range.
pub fn match_ends(a: &Mesh, b: &Mesh, map: &[usize]) -> Result<Vec<(usize, usize)>, SpectralError> {
    if map.len() != a.points.len() || map.iter().any(|&j| j >= b.points.len()) {
        return Err(SpectralError::Invalid(format!(
            "a map of {} rows for shapes of {} and {} points",
            map.len(),
            a.points.len(),
            b.points.len()
        )));
    }
    let (ea, eb) = (ends(a)?, ends(b)?);
    if ea.is_empty() || eb.is_empty() {
        return Ok(Vec::new());
    }
    let (ga, gb) = (Graph::from_mesh(a)?, Graph::from_mesh(b)?);
    let (na, nb) = (a.points.len(), b.points.len());
    let (da, db) = (ga.distances_from(&ea), gb.distances_from(&eb));
    let dist_a = |k: usize, k2: usize| da[k * na + ea[k2]];
    let dist_b = |l: usize, l2: usize| db[l * nb + eb[l2]];
    // How far B's end l lies from the match of A's end k.
    let cost = |k: usize, l: usize| db[l * nb + map[ea[k]]];
    let (radius, c) = (MATCH_RADIUS, DISTANCE_OFFSET);
    let rel = |x: f32, y: f32| (x - y) / (x + y + c);
    let (groups_a, groups_b) = (groups(ea.len(), dist_a), groups(eb.len(), dist_b));
    let group_of_b: Vec<usize> = {
        let mut g = vec![0; eb.len()];
        for (gi, members) in groups_b.iter().enumerate() {
            for &l in members {
                g[l] = gi;
            }
        }
        g
    };
    let mut matched: Vec<(usize, usize)> = Vec::new();
    for ga_members in &groups_a {
        // The B group most of this group's ends' matches lie nearest.
        let mut votes = vec![0usize; groups_b.len()];
        for &k in ga_members {
            if let Some(l) = (0..eb.len()).filter(|&l| cost(k, l) <= radius).min_by(|&l, &l2| cost(k, l).total_cmp(&cost(k, l2))) {
                votes[group_of_b[l]] += 1;
            }
        }
        let Some((gb_index, _)) = votes.iter().enumerate().filter(|(_, v)| **v > 0).max_by_key(|(_, v)| **v) else { continue };
        let gb_members = &groups_b[gb_index];
        if ga_members.len().max(gb_members.len()) > 7 {
            continue;
        }
        // The assignment (injective, from the smaller group into the larger) whose distances
        // between ends, shortfalls and distances from the map agree best.
        let a_small = ga_members.len() <= gb_members.len();
        let (small, large) = if a_small { (ga_members.len(), gb_members.len()) } else { (gb_members.len(), ga_members.len()) };
        let pairs_of = |inj: &[usize]| -> Vec<(usize, usize)> {
            inj.iter()
                .enumerate()
                .map(|(s, &t)| if a_small { (ga_members[s], gb_members[t]) } else { (ga_members[t], gb_members[s]) })
                .collect()
        };
        let score = |pairs: &[(usize, usize)]| -> f32 {
            let mut j = 0.0;
            for (x, &(k, l)) in pairs.iter().enumerate() {
                j += (cost(k, l) / radius).powi(2);
                for &(k2, l2) in &pairs[x + 1..] {
                    j += (rel(dist_a(k, k2), dist_b(l, l2)) / PAIR_SCALE).powi(2) / pairs.len() as f32;
                }
            }
            j
        };
        let best = injections(small, large).into_iter().map(|inj| pairs_of(&inj)).min_by(|p, q| score(p).total_cmp(&score(q)));
        matched.extend(best.unwrap_or_default());
    }
    // Left out: an end too far from its match, or whose neighbours' distances contradict it.
    let kept = matched
        .iter()
        .filter(|&&(k, l)| {
            let terms: Vec<f32> = matched
                .iter()
                .filter(|&&(k2, _)| k2 != k && dist_a(k, k2) <= NEIGHBOURHOOD)
                .map(|&(k2, l2)| rel(dist_a(k, k2), dist_b(l, l2)).powi(2))
                .collect();
            cost(k, l) <= 2.0 * radius && (terms.is_empty() || (terms.iter().sum::<f32>() / terms.len() as f32).sqrt() <= END_THRESHOLD)
        })
        .map(|&(k, l)| (ea[k], eb[l]))
        .collect();
    Ok(kept)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use tm_geom::Point;

    /// A ball 5 cm across with five fingers 6 cm long in one plane, unevenly spaced (as a hand's),
    /// and a copy of it turned 30° about the fingers' axis: the identity is the right map. The
    /// two meshes and the index of each fingertip.
    pub(crate) fn hand_and_turned() -> (Mesh, Mesh, Vec<usize>) {
        let sphere = tm_geom::fixtures::icosphere(4);
        let angles = [0.0f32, 0.9, 1.7, 2.4, 3.4];
        let bump = |p: &Point, k: usize| {
            let d = [angles[k].cos(), angles[k].sin(), 0.0];
            let cos = (p[0] * d[0] + p[1] * d[1] + p[2] * d[2]).clamp(-1.0, 1.0);
            (1.0 - cos.acos() / 0.3).max(0.0)
        };
        let pts: Vec<Point> = sphere
            .points
            .iter()
            .map(|p| {
                let w = (0..angles.len()).map(|k| bump(p, k)).fold(0.0, f32::max);
                let s = 0.025 * (1.0 + 2.4 * w * w);
                [p[0] * s, p[1] * s, p[2] * s]
            })
            .collect();
        let tips: Vec<usize> = (0..angles.len())
            .map(|k| (0..pts.len()).max_by(|&i, &j| bump(&sphere.points[i], k).total_cmp(&bump(&sphere.points[j], k))).unwrap())
            .collect();
        let rot = tm_geom::rigid::rotation(tm_geom::rigid::Axis::Z, 0.5);
        let turned = pts.iter().map(|p| tm_geom::rigid::apply(&rot, p)).collect();
        (
            Mesh { points: pts, faces: sphere.faces.clone(), ..Default::default() },
            Mesh { points: turned, faces: sphere.faces, ..Default::default() },
            tips,
        )
    }

    /// The identity with the second and third fingers swapped (each of their points sent to the
    /// point of the other finger nearest its mirror image across the bisector).
    pub(crate) fn swapped_fingers(a: &Mesh, tips: &[usize]) -> Vec<usize> {
        let index = tm_geom::spatial::PointIndex::new(&a.points);
        let (p1, p2) = (a.points[tips[1]], a.points[tips[2]]);
        let angle = |p: &Point| p[1].atan2(p[0]);
        let (t1, t2) = (angle(&p1), angle(&p2));
        let radius = |p: &Point| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        (0..a.points.len())
            .map(|i| {
                let p = a.points[i];
                let t = angle(&p);
                if radius(&p) < 0.03 {
                    return i;
                }
                let to = if (t - t1).abs() < 0.3 {
                    t2 + (t - t1)
                } else if (t - t2).abs() < 0.3 {
                    t1 + (t - t2)
                } else {
                    return i;
                };
                let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                index.nearest(&[r * to.cos(), r * to.sin(), p[2]]).0
            })
            .collect()
    }

    #[test]
    fn fingertips_are_ends_and_a_swap_of_two_is_undone() {
        let (a, b, tips) = hand_and_turned();
        let found = ends(&a).unwrap();
        for &t in &tips {
            assert!(
                found.iter().any(|&e| tm_geom::mesh::dist_sq(&a.points[e], &a.points[t]) < 0.012f32.powi(2)),
                "fingertip {t} is not among the ends {found:?}"
            );
        }
        let map = swapped_fingers(&a, &tips);
        let near = |i: usize, j: usize| tm_geom::mesh::dist_sq(&b.points[i], &b.points[j]) < 0.012f32.powi(2);
        assert!(!near(map[tips[1]], tips[1]) && !near(map[tips[2]], tips[2]), "the fingers are not swapped");
        let matched = match_ends(&a, &b, &map).unwrap();
        for &t in &tips {
            let m = matched.iter().find(|&&(i, _)| tm_geom::mesh::dist_sq(&a.points[i], &a.points[t]) < 0.012f32.powi(2));
            let &(i, j) = m.unwrap_or_else(|| panic!("fingertip {t} unmatched: {matched:?}"));
            assert!(near(i, j), "fingertip {t} matched {} away from home", tm_geom::mesh::dist_sq(&b.points[i], &b.points[j]).sqrt());
        }
        // The identity keeps its ends; bad input is refused.
        let identity: Vec<usize> = (0..a.points.len()).collect();
        assert!(match_ends(&a, &b, &identity).unwrap().iter().all(|&(i, j)| near(i, j)));
        assert!(match_ends(&a, &b, &identity[1..]).is_err());
        assert!(ends(&Mesh { faces: Vec::new(), ..a.clone() }).unwrap().is_empty());
    }
}
