//! The ends of a shape (fingertips, toes, the top of the head: the local maxima of the geodesic
//! distance from the shape's centre) and their matching between two shapes given a rough map.
//!
//! A map can be right where a part starts and slide along it (a hand matched a few centimetres
//! up the forearm, a thumb onto the index finger), or put a whole hand on the other one where the
//! two lie side by side (arms crossed or raised). The ends do not slide: a fingertip is a
//! fingertip whatever the pose. Ends within [`NEIGHBOURHOOD`] of each other form groups (a
//! hand's fingertips, a foot's toes), and each group of A is matched to the group of B whose
//! ends agree with it best on the end's *ring*: the A vertices 10–80 cm from the end (the palm,
//! the arm, the shoulder), whose matches' distances to a right partner are the ring's own
//! distances to the end. Where the map slid the hand, or sent it to the other hand, the arm and
//! shoulder are still matched right in the large, and the median over the ring follows them.
//! Inside the pair of groups the assignment is the one whose ends' geodesic distances to each
//! other agree best on both shapes (the thumb's tip is farther from the little finger's than
//! the ring finger's is), nearest the map's matches; an end whose ring or whose neighbours'
//! distances contradict its match is left out. Matched ends then serve as a local frame
//! ([`EndFrame`]) in which any match near them can be judged.
use rayon::prelude::*;
use tm_geom::Mesh;

use crate::{SpectralError, Surface};

/// Radius of the geodesic ball over which an end is the farthest point from the centre, in the
/// shape's frame (4 cm on a body in metres: a fingertip, not a knuckle).
pub const END_RADIUS: f32 = 0.04;
/// The least [`persistence`] of an end, in the shape's frame (1.5 cm on a body in metres: a
/// fingertip's is 3–50 cm, the head's mostly 2–20 cm; a bump on the back, the buttocks or the
/// shoulder mostly has 0–2 cm, and its match slides by tens of centimetres; a small toe's is
/// about 1 cm).
pub const END_PERSISTENCE: f32 = 0.015;
/// The inner and outer geodesic radius of an end's ring: the A vertices whose matches judge the
/// end's candidates (a fingertip's palm, wrist and forearm), far enough for a map that slid the
/// end itself to be right there in the large.
pub const RING: (f32, f32) = (0.1, 0.8);
/// Vertices of a ring used (about; as many in each of [`RING_BANDS`] bands of distance).
const RING_SAMPLES: usize = 96;
/// The ring residual of a pair (the root of the median squared relative residual over the
/// ring) above which it is never kept; a group whose pairs' RMS exceeds it is not matched.
pub const RING_THRESHOLD: f32 = 0.4;
/// How far (geodesically, on B) an end of B may lie from the match of an end of A, in the
/// assignment's score, as much as a ring residual of `RING_SCALE` (0.3) or a pairwise residual of
/// `PAIR_SCALE` (0.05) (20 cm: a hand matched most of a hand's length up the arm).
pub const MATCH_RADIUS: f32 = 0.2;
/// The ring residual that weighs as much as a match [`MATCH_RADIUS`] from the map's in the
/// assignment inside a pair of groups.
const RING_SCALE: f32 = 0.3;
/// Groups of more ends than this are not matched (the assignment is exhaustive).
const MAX_GROUP: usize = 7;
/// Two groups are matched only when one has at most this many ends more than the other.
const MAX_SHORTFALL: usize = 3;
/// Ends within this geodesic distance of each other check each other's matches (a hand's
/// fingertips, a foot's toes).
pub const NEIGHBOURHOOD: f32 = 0.3;
/// The RMS relative residual over its neighbours above which an end's match is dropped.
pub const END_THRESHOLD: f32 = 0.2;
/// The offset `c` of the relative residual `(x − y) / (x + y + c)` between two ends' distances.
const DISTANCE_OFFSET: f32 = 0.02;
/// The relative residual of two ends' distances that weighs as much as a match
/// [`MATCH_RADIUS`] from the map's.
const PAIR_SCALE: f32 = 0.05;

/// The ends of a mesh (module doc): the vertices farthest from its centre (the vertex nearest
/// its mean point) within [`END_RADIUS`] around them, farthest first.
///
/// # Errors
/// A mesh whose faces are out of range.
pub fn ends(mesh: &Mesh) -> Result<Vec<usize>, SpectralError> {
    if mesh.points.is_empty() || mesh.faces.is_empty() {
        return Ok(Vec::new());
    }
    Ok(ends_on(&Surface::new(mesh)?))
}

/// [`ends`] of a mesh whose edge graph is built: those of [`ends_scored`] whose persistence is
/// at least [`END_PERSISTENCE`].
pub fn ends_on(surface: &Surface<'_>) -> Vec<usize> {
    ends_scored(surface).into_iter().filter(|e| e.1 >= END_PERSISTENCE).map(|e| e.0).collect()
}

/// Every local maximum of the geodesic distance from the shape's centre (the vertex nearest its
/// mean point) that is the farthest point within [`END_RADIUS`] around it, farthest first, with
/// its [`persistence`].
pub fn ends_scored(surface: &Surface<'_>) -> Vec<(usize, f32)> {
    let (mesh, graph) = (surface.mesh(), surface.graph());
    let n = mesh.points.len();
    if n == 0 {
        return Vec::new();
    }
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
    // A plateau's kept vertex may not be the one its component peaks at: the ball's best.
    let p = persistence(graph, &from_centre);
    kept.into_iter()
        .map(|i| {
            let best = std::iter::once(i).chain(graph.neighbours(i)).map(|j| p[j]).fold(0.0f32, f32::max);
            (i, best)
        })
        .collect()
}

/// The persistence of each vertex as a maximum of `f` over the edge graph (`[n]`): for a local
/// maximum, how far `f` falls from it before a path reaches a higher one (the 0-dimensional
/// persistence of the superlevel sets; the global maximum's is ∞), 0 for any other vertex. A
/// fingertip's is about its finger's length, a bump on the back's 0–2 cm.
pub fn persistence(graph: &tm_geom::geodesic::Graph, f: &[f32]) -> Vec<f32> {
    let n = f.len();
    let mut order: Vec<usize> = (0..n).filter(|&i| f[i].is_finite()).collect();
    order.sort_by(|&i, &j| f[j].total_cmp(&f[i]));
    // Union–find over the vertices added so far; each root's component's highest vertex.
    let (mut parent, mut peak) = (vec![usize::MAX; n], vec![usize::MAX; n]);
    fn root(parent: &mut [usize], mut k: usize) -> usize {
        while parent[k] != k {
            parent[k] = parent[parent[k]];
            k = parent[k];
        }
        k
    }
    let mut out = vec![0.0f32; n];
    for &v in &order {
        parent[v] = v;
        peak[v] = v;
        // ∞ until it dies: at once (0) where it joins a higher neighbour's component.
        out[v] = f32::INFINITY;
        for u in graph.neighbours(v) {
            if parent[u] == usize::MAX {
                continue;
            }
            let (ru, rv) = (root(&mut parent, u), root(&mut parent, v));
            if ru == rv {
                continue;
            }
            // The lower peak dies here.
            let (high, low) = if f[peak[ru]] >= f[peak[rv]] { (ru, rv) } else { (rv, ru) };
            out[peak[low]] = f[peak[low]] - f[v];
            parent[low] = high;
        }
    }
    out
}

/// Bands of an end's ring, each of which gives the ring the same number of vertices.
const RING_BANDS: usize = 14;

/// The ring of an end with distances `d` (`[n_A]`) to it: about [`RING_SAMPLES`] vertices between
/// [`RING`]`.0` and [`RING`]`.1` from it, as many in each band of distance (a hand has more
/// vertices per centimetre than an arm; the arm must count as much).
fn ring_samples(d: &[f32]) -> Vec<usize> {
    let mut bands: Vec<Vec<usize>> = vec![Vec::new(); RING_BANDS];
    for (v, &x) in d.iter().enumerate() {
        if (RING.0..RING.1).contains(&x) {
            bands[(((x - RING.0) / (RING.1 - RING.0)) * RING_BANDS as f32) as usize % RING_BANDS].push(v);
        }
    }
    let per_band = RING_SAMPLES.div_ceil(RING_BANDS);
    bands
        .into_iter()
        .flat_map(|b| {
            let stride = b.len().div_ceil(per_band).max(1);
            b.into_iter().step_by(stride)
        })
        .collect()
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
    if a.faces.is_empty() || b.faces.is_empty() {
        check_map(a, b, map)?;
        return Ok(Vec::new());
    }
    match_ends_on(&Surface::new(a)?, &Surface::new(b)?, map)
}

fn check_map(a: &Mesh, b: &Mesh, map: &[usize]) -> Result<(), SpectralError> {
    if map.len() != a.points.len() || map.iter().any(|&j| j >= b.points.len()) {
        return Err(SpectralError::Invalid(format!(
            "a map of {} rows for shapes of {} and {} points",
            map.len(),
            a.points.len(),
            b.points.len()
        )));
    }
    Ok(())
}

/// [`match_ends`] between two meshes whose edge graphs are built.
///
/// # Errors
/// A map of another length or a match outside B.
pub fn match_ends_on(sa: &Surface<'_>, sb: &Surface<'_>, map: &[usize]) -> Result<Vec<(usize, usize)>, SpectralError> {
    let (a, b) = (sa.mesh(), sb.mesh());
    check_map(a, b, map)?;
    let ((ea, da), (eb, db)) = (sa.ends(), sb.ends());
    if ea.is_empty() || eb.is_empty() {
        return Ok(Vec::new());
    }
    let (na, nb) = (a.points.len(), b.points.len());
    let dist_a = |k: usize, k2: usize| da[k * na + ea[k2]];
    let dist_b = |l: usize, l2: usize| db[l * nb + eb[l2]];
    let (c, na_ends, nb_ends) = (DISTANCE_OFFSET, ea.len(), eb.len());
    let rel = |x: f32, y: f32| (x - y) / (x + y + c);
    // Each A end's ring (A vertices between RING.0 and RING.1 from it, evenly over the distance),
    // and ring[k][l]:
    // the median squared residual between end k's distances to its ring and B end l's to the
    // ring's matches (the median: the part of the ring on the end's own part may be matched
    // wrong with it).
    let ring: Vec<f32> = (0..na_ends)
        .into_par_iter()
        .flat_map_iter(|k| {
            let r = ring_samples(&da[k * na..(k + 1) * na]);
            (0..nb_ends)
                .map(|l| {
                    if r.is_empty() {
                        return f32::INFINITY;
                    }
                    let mut sq: Vec<f32> = r.iter().map(|&v| rel(da[k * na + v], db[l * nb + map[v]]).powi(2)).collect();
                    let mid = sq.len() / 2;
                    *sq.select_nth_unstable_by(mid, f32::total_cmp).1
                })
                .collect::<Vec<f32>>()
        })
        .collect();
    let ring = |k: usize, l: usize| ring[k * nb_ends + l];
    let (groups_a, groups_b) = (groups(na_ends, dist_a), groups(nb_ends, dist_b));
    // How far B's end l lies from the match of A's end k.
    let cost = |k: usize, l: usize| db[l * nb + map[ea[k]]];
    // Every A group against every B group: the injective assignment (from the smaller group
    // into the larger) whose distances between ends agree best, nearest the map's matches and
    // the rings.
    let score = |pairs: &[(usize, usize)]| -> f32 {
        let mut j = 0.0;
        for (x, &(k, l)) in pairs.iter().enumerate() {
            j += (cost(k, l) / MATCH_RADIUS).powi(2) + ring(k, l) / RING_SCALE.powi(2);
            for &(k2, l2) in &pairs[x + 1..] {
                j += (rel(dist_a(k, k2), dist_b(l, l2)) / PAIR_SCALE).powi(2) / pairs.len() as f32;
            }
        }
        j
    };
    // (ring residual, A group, B group, the pairs of ends).
    type Candidate = (f32, usize, usize, Vec<(usize, usize)>);
    let mut candidates: Vec<Candidate> = Vec::new();
    for (gi, ga_members) in groups_a.iter().enumerate() {
        for (hi, gb_members) in groups_b.iter().enumerate() {
            let (fewer, more) = (ga_members.len().min(gb_members.len()), ga_members.len().max(gb_members.len()));
            // An elbow's lone end is no hand's five fingertips (a fist's two or three may be).
            if more > MAX_GROUP || fewer + MAX_SHORTFALL < more {
                continue;
            }
            let a_small = ga_members.len() <= gb_members.len();
            let (small, large) = if a_small { (ga_members.len(), gb_members.len()) } else { (gb_members.len(), ga_members.len()) };
            let pairs_of = |inj: &[usize]| -> Vec<(usize, usize)> {
                inj.iter()
                    .enumerate()
                    .map(|(s, &t)| if a_small { (ga_members[s], gb_members[t]) } else { (ga_members[t], gb_members[s]) })
                    .collect()
            };
            let best =
                injections(small, large).into_iter().map(|inj| pairs_of(&inj)).map(|p| (score(&p), p)).min_by(|p, q| p.0.total_cmp(&q.0));
            if let Some((_, pairs)) = best {
                let rms = (pairs.iter().map(|&(k, l)| ring(k, l)).sum::<f32>() / pairs.len() as f32).sqrt();
                if rms <= RING_THRESHOLD {
                    candidates.push((rms, gi, hi, pairs));
                }
            }
        }
    }
    // Each group to one group at most, the best-agreeing rings first.
    candidates.sort_by(|p, q| p.0.total_cmp(&q.0));
    let (mut taken_a, mut taken_b) = (vec![false; groups_a.len()], vec![false; groups_b.len()]);
    let mut matched: Vec<(usize, usize)> = Vec::new();
    for (_, gi, hi, pairs) in candidates {
        if !taken_a[gi] && !taken_b[hi] {
            taken_a[gi] = true;
            taken_b[hi] = true;
            matched.extend(pairs);
        }
    }
    // Left out: an end whose ring or whose neighbours' distances contradict its match.
    let kept = matched
        .iter()
        .filter(|&&(k, l)| {
            let terms: Vec<f32> = matched
                .iter()
                .filter(|&&(k2, _)| k2 != k && dist_a(k, k2) <= NEIGHBOURHOOD)
                .map(|&(k2, l2)| rel(dist_a(k, k2), dist_b(l, l2)).powi(2))
                .collect();
            ring(k, l).sqrt() <= RING_THRESHOLD
                && (terms.is_empty() || (terms.iter().sum::<f32>() / terms.len() as f32).sqrt() <= END_THRESHOLD)
        })
        .map(|&(k, l)| (ea[k], eb[l]))
        .collect();
    Ok(kept)
}

/// The RMS residual over the matched ends near an A vertex above which a B vertex is never its
/// match in the surface fit ([`EndFrame::residual`]: the other hand, a palm 20 cm up the forearm).
pub const END_JUDGE: f32 = 0.5;
/// The RMS residual over the matched ends near an A vertex below which a B vertex is allowed as
/// its match whatever the landmarks say ([`EndFrame::residual`]).
pub const END_TRUST: f32 = 0.15;

/// Matched ends as a local frame: every vertex's geodesic distances to A's matched ends and to
/// their partners on B. Near the ends a match is judged by how well its distances to the
/// partners agree with the vertex's own to the ends: a hand matched 25 cm up the forearm, or
/// onto the other hand beside it, contradicts its fingertips.
pub struct EndFrame {
    /// `[k, n_A]`: A's vertices' distances to the k matched ends.
    da: Vec<f32>,
    /// `[n_B, k]`: B's vertices' distances to the partners (a vertex's row contiguous, as the
    /// residuals read them).
    db: Vec<f32>,
    k: usize,
    na: usize,
}

impl EndFrame {
    /// The frame of `ends` (`(end of A, end of B)` pairs) on the two meshes.
    pub fn new(sa: &Surface<'_>, sb: &Surface<'_>, ends: &[(usize, usize)]) -> EndFrame {
        let (ea, eb): (Vec<usize>, Vec<usize>) = ends.iter().copied().unzip();
        let (da, by_end) = rayon::join(|| sa.distances_from(&ea), || sb.distances_from(&eb));
        let (k, nb) = (ends.len(), sb.mesh().points.len());
        let mut db = vec![0.0; k * nb];
        for (e, row) in by_end.chunks_exact(nb.max(1)).enumerate().take(k) {
            for (j, &d) in row.iter().enumerate() {
                db[j * k + e] = d;
            }
        }
        EndFrame { da, db, k, na: sa.mesh().points.len() }
    }

    /// The geodesic distance from A's vertex `i` to its nearest matched end (∞ without ends).
    pub fn nearest(&self, i: usize) -> f32 {
        (0..self.k).map(|e| self.da[e * self.na + i]).fold(f32::INFINITY, f32::min)
    }

    /// How many matched ends lie within [`RING`]`.1` of A's vertex `i` (the terms of its
    /// [`EndFrame::residual`]).
    pub fn ends_near(&self, i: usize) -> usize {
        (0..self.k).filter(|&e| self.da[e * self.na + i] <= RING.1).count()
    }

    /// The RMS relative residual `(x − y) / (x + y + c)` between A's vertex `i`'s distances to
    /// the matched ends within [`RING`]`.1` of it and B's vertex `j`'s to their partners;
    /// `None` when no matched end is that near `i`.
    pub fn residual(&self, i: usize, j: usize) -> Option<f32> {
        self.residual_from(self.terms_of(i), j)
    }

    /// A's vertex `i`'s terms of [`EndFrame::residual`]: `(end, distance)` for the matched ends
    /// within [`RING`]`.1` of it, for scoring many B vertices against the same `i`.
    pub fn terms(&self, i: usize) -> Vec<(usize, f32)> {
        self.terms_of(i).collect()
    }

    /// [`EndFrame::residual`] of B's vertex `j` from A's vertex's [`EndFrame::terms`].
    pub fn residual_of(&self, terms: &[(usize, f32)], j: usize) -> Option<f32> {
        self.residual_from(terms.iter().copied(), j)
    }

    fn terms_of(&self, i: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        (0..self.k).map(move |e| (e, self.da[e * self.na + i])).filter(|&(_, x)| x <= RING.1)
    }

    fn residual_from(&self, terms: impl Iterator<Item = (usize, f32)>, j: usize) -> Option<f32> {
        let row = &self.db[j * self.k..(j + 1) * self.k];
        let (sum, count) = terms.fold((0.0f32, 0usize), |(sum, count), (e, x)| {
            let y = row[e];
            (sum + ((x - y) / (x + y + DISTANCE_OFFSET)).powi(2), count + 1)
        });
        (count > 0).then(|| (sum / count as f32).sqrt())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use tm_geom::linalg::dot;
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
    fn the_frame_of_matched_ends_agrees_at_home_and_not_on_another_finger() {
        let (a, b, tips) = hand_and_turned();
        let (sa, sb) = (Surface::new(&a).unwrap(), Surface::new(&b).unwrap());
        let frame = EndFrame::new(&sa, &sb, &tips.iter().map(|&t| (t, t)).collect::<Vec<_>>());
        // A turned copy: every vertex's distances to the ends are its partner's.
        assert!((0..a.points.len()).all(|i| frame.residual(i, i).is_some_and(|r| r < 1e-4)));
        assert!(tips.iter().all(|&t| frame.nearest(t) == 0.0));
        // A fingertip's match on the next finger contradicts the tips.
        assert!(frame.residual(tips[1], tips[2]).is_some_and(|r| r > 0.3), "{:?}", frame.residual(tips[1], tips[2]));
        // No ends, no judgement.
        assert_eq!(EndFrame::new(&sa, &sb, &[]).residual(0, 0), None);
    }

    #[test]
    fn two_poles_give_one_maximum_for_ever_and_one_that_dies_at_the_equator() {
        // f = (p · v)² on a sphere, v one of its vertices: maxima at ±v, the superlevel sets'
        // two caps join at the equator, where f is 0; no other vertex is a maximum.
        let sphere = tm_geom::fixtures::icosphere(3);
        let v = sphere.points[0];
        let f: Vec<f32> = sphere.points.iter().map(|p| dot(p, &v).powi(2)).collect();
        let graph = tm_geom::geodesic::Graph::from_mesh(&sphere).unwrap();
        let p = persistence(&graph, &f);
        let maxima: Vec<usize> = (0..p.len()).filter(|&i| p[i] > 0.0).collect();
        assert_eq!(maxima.len(), 2, "{maxima:?}");
        let (forever, dies): (Vec<usize>, Vec<usize>) = maxima.iter().partition(|&&i| p[i].is_infinite());
        assert_eq!(forever.len(), 1);
        let (i, j) = (forever[0], dies[0]);
        assert!(dot(&sphere.points[i], &sphere.points[j]) < -0.999, "the two maxima are not the poles");
        // It dies where the highest path to the other pole crosses the equator: a little above 0.
        assert!(p[j] <= f[j] && p[j] > f[j] - 0.05, "persistence {} of a maximum at {}", p[j], f[j]);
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
