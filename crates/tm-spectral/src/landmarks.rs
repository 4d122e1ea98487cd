//! Geodesic landmark signatures: where a point map is grossly wrong (a hand matched onto the hip
//! it rests on, onto the forearm of a heavier body, or onto the other hand), the point's geodesic
//! distances to matches that are known to be right contradict its match's, whatever the two
//! shapes look like in space.
//!
//! Landmarks `l_k` are `L` farthest-point samples among A's points whose match `T(l_k)` is
//! trusted (the two registrations agree on it). A point `a` has the signature `d_A(a, l_k)`,
//! a point `b` of B the signature `d_B(b, T(l_k))` (graph geodesics on the mesh's edges). Two
//! signatures are compared term by term relative to
//! the distances' size, `r_k = (x_k − y_k) / (x_k + y_k + c)` with `c` a fraction of A's mean
//! landmark distance, so the stretch of a heavier body's girth counts little and a jump across
//! the body counts fully. An untrusted point whose match's RMS residual exceeds
//! [`RESIDUAL_THRESHOLD`] takes the B point whose signature is nearest, when that one's residual
//! is below [`GUARD`] times its match's.
//!
//! Agreement is not proof: both registrations can put a hand resting on the hip onto the hip,
//! or swap the hands alike. So the landmarks are first checked against each other (one whose
//! match the others contradict, residual above [`LANDMARK_THRESHOLD`], is left out), a trusted
//! point whose residual exceeds [`TRUSTED_THRESHOLD`] loses its trust, and after a refinement
//! (ZoomOut) from the rematched map the landmarks have the last word where the refinement made a
//! match grossly wrong again ([`Rematch::settle`]).
//!
//! Meshes only: on clouds (1 000-point samples of bodies) geodesics on a k-nearest-neighbour
//! graph cut across touching and nearby parts, and the rematch made the maps worse (heavy vs
//! slim 0.0333 → 0.0389, touching hands 0.0393 → 0.0442 after ZoomOut), so a cloud's map is
//! left as it is.
use rayon::prelude::*;
use tm_geom::sampling::farthest_point_sampling;
use tm_geom::Mesh;

use crate::{SpectralError, Surface};

/// Landmarks by default: enough that each limb carries several, few enough that the signature
/// search (`n_moved × n_candidates × L`) stays well under ZoomOut's cost.
pub const DEFAULT_LANDMARKS: usize = 32;
/// The RMS relative residual above which a match counts as grossly wrong.
pub const RESIDUAL_THRESHOLD: f32 = 0.15;
/// A grossly wrong match is replaced only by a candidate whose residual is below this fraction
/// of its own.
pub const GUARD: f32 = 1.0;
/// The offset `c` of the relative residual, as a fraction of A's mean landmark distance: on a
/// body about 0.1 m, so distances of a few centimetres (near a landmark) do not dominate.
pub const OFFSET: f32 = 0.15;
/// The RMS residual over the other landmarks above which a landmark's own match is contradicted.
pub const LANDMARK_THRESHOLD: f32 = 0.25;
/// The RMS residual above which a trusted point's match is contradicted by the landmarks.
pub const TRUSTED_THRESHOLD: f32 = 0.2;
/// Fewest trusted points that make landmarks; below it the map is returned as it is.
pub const MIN_LANDMARKS: usize = 4;

/// One relative residual term; an unreachable landmark on one side only counts fully, on both
/// sides not at all (a scan in pieces).
fn term(x: f32, y: f32, c: f32) -> f32 {
    match (x.is_finite(), y.is_finite()) {
        (true, true) => (x - y) / (x + y + c),
        (false, false) => 0.0,
        _ => 1.0,
    }
}

/// Signatures row by row, `[n, l]` from distances `[l, n]`.
fn transpose(d: &[f32], n: usize, l: usize) -> Vec<f32> {
    let mut s = vec![0f32; n * l];
    for (k, row) in d.chunks_exact(n.max(1)).enumerate() {
        for (i, &v) in row.iter().enumerate() {
            s[i * l + k] = v;
        }
    }
    s
}

/// Landmark signatures of A's and B's points (module doc), with the landmarks the others do
/// not contradict.
#[derive(Debug, Clone, PartialEq)]
pub struct Signatures {
    /// A's signatures row by row, `[n_A, L]`.
    a: Vec<f32>,
    /// B's signatures row by row, `[n_B, L]`.
    b: Vec<f32>,
    /// Landmarks `L`.
    l: usize,
    /// The landmark columns that count.
    keep: Vec<usize>,
    /// The offset `c` of the relative terms.
    c: f32,
}

impl Signatures {
    /// The RMS relative residual of A's point `i` matched to B's point `j`.
    pub fn residual(&self, i: usize, j: usize) -> f32 {
        let (x, y) = (&self.a[i * self.l..(i + 1) * self.l], &self.b[j * self.l..(j + 1) * self.l]);
        (self.keep.iter().map(|&k| term(x[k], y[k], self.c).powi(2)).sum::<f32>() / self.keep.len().max(1) as f32).sqrt()
    }
}

/// A map after [`rematch`], the rows still trusted, and the signatures that judged it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rematch {
    /// Row i: the B point matched to A's point i, `[n_A]`.
    pub map: Vec<usize>,
    /// The rows trusted on the way in whose match the landmarks do not contradict, `[n_A]`.
    pub trusted: Vec<bool>,
    /// The signatures; `None` when there were none to make (clouds, too few trusted points).
    pub signatures: Option<Signatures>,
}

impl Rematch {
    /// The map a later refinement `refined` (`[n_A]`, e.g. ZoomOut from [`Rematch::map`]) leaves:
    /// trusted rows keep their match; the others take `refined`'s unless the landmarks find it
    /// grossly wrong (residual above [`RESIDUAL_THRESHOLD`]) and this rematch's match less wrong.
    /// A refinement from a rematched map can pull a small part back where its neighbours'
    /// spectra say (a hand onto the arm it lay on).
    pub fn settle(&self, refined: &[usize]) -> Vec<usize> {
        (0..self.map.len())
            .map(|i| {
                if self.trusted[i] {
                    return self.map[i];
                }
                match &self.signatures {
                    Some(s) => {
                        let r = s.residual(i, refined[i]);
                        if r > RESIDUAL_THRESHOLD && s.residual(i, self.map[i]) < r {
                            self.map[i]
                        } else {
                            refined[i]
                        }
                    }
                    None => refined[i],
                }
            })
            .collect()
    }
}

/// `map` (`[n_A]`, row i: the B point matched to A's point i) with its grossly wrong matches
/// replaced by signature matches (module doc). `landmarks` is `L`; `candidates` caps the B
/// points searched (farthest-point samples of B; 0: all of them).
///
/// Points outside `trusted` (`[n_A]`) are rematched where their residual exceeds
/// [`RESIDUAL_THRESHOLD`]. Both registrations can agree on a wrong match too (a hand resting on
/// the hip matched onto the hip in both directions), so the landmarks are checked against each
/// other first ([`LANDMARK_THRESHOLD`]), and a trusted point whose residual over the landmarks
/// that pass exceeds [`TRUSTED_THRESHOLD`] loses its trust and is rematched like the others.
/// When either shape has no faces, nothing changes (module doc).
///
/// # Errors
/// A map or mask of another length, a match outside B, or faces out of range.
pub fn rematch(a: &Mesh, b: &Mesh, map: &[usize], trusted: &[bool], landmarks: usize, candidates: usize) -> Result<Rematch, SpectralError> {
    let surfaces = if a.faces.is_empty() || b.faces.is_empty() || landmarks == 0 {
        None
    } else {
        let (sa, sb) = rayon::join(|| Surface::new(a), || Surface::new(b));
        Some((sa?, sb?))
    };
    rematch_inner(a, b, surfaces.as_ref().map(|(sa, sb)| (sa, sb)), map, trusted, landmarks, candidates)
}

/// [`rematch`] between two meshes whose edge graphs are built.
///
/// # Errors
/// A map or mask of another length or a match outside B.
pub fn rematch_on(
    sa: &Surface<'_>,
    sb: &Surface<'_>,
    map: &[usize],
    trusted: &[bool],
    landmarks: usize,
    candidates: usize,
) -> Result<Rematch, SpectralError> {
    rematch_inner(sa.mesh(), sb.mesh(), Some((sa, sb)), map, trusted, landmarks, candidates)
}

/// [`rematch`] over the shapes' surfaces when both are meshes (`None`: clouds, nothing changes).
fn rematch_inner(
    a: &Mesh,
    b: &Mesh,
    surfaces: Option<(&Surface<'_>, &Surface<'_>)>,
    map: &[usize],
    trusted: &[bool],
    landmarks: usize,
    candidates: usize,
) -> Result<Rematch, SpectralError> {
    let (na, nb) = (a.points.len(), b.points.len());
    if map.len() != na || trusted.len() != na {
        return Err(SpectralError::Invalid(format!(
            "a map of {} rows and a mask of {} for a shape of {na} points",
            map.len(),
            trusted.len()
        )));
    }
    if let Some(&bad) = map.iter().find(|&&j| j >= nb) {
        return Err(SpectralError::Invalid(format!("map index {bad} outside a shape of {nb} points")));
    }
    let unchanged = || Rematch { map: map.to_vec(), trusted: trusted.to_vec(), signatures: None };
    let trusted_ids: Vec<usize> = (0..na).filter(|&i| trusted[i]).collect();
    let Some((sa, sb)) = surfaces.filter(|_| landmarks > 0 && trusted_ids.len() >= MIN_LANDMARKS.max(1)) else {
        return Ok(unchanged());
    };
    let trusted_points: Vec<_> = trusted_ids.iter().map(|&i| a.points[i]).collect();
    let la: Vec<usize> = farthest_point_sampling(&trusted_points, landmarks, 0).into_iter().map(|k| trusted_ids[k]).collect();
    let lb: Vec<usize> = la.iter().map(|&i| map[i]).collect();
    let l = la.len();
    let (ga, gb) = (sa.graph(), sb.graph());
    let (da, db) = rayon::join(|| ga.distances_from(&la), || gb.distances_from(&lb));
    let finite: Vec<f32> = da.iter().copied().filter(|d| d.is_finite()).collect();
    let c = OFFSET * finite.iter().sum::<f32>() / finite.len().max(1) as f32;
    let all: Vec<usize> = (0..l).collect();
    let mut sig = Signatures { a: transpose(&da, na, l), b: transpose(&db, nb, l), l, keep: all.clone(), c };
    // Landmarks whose own match the others contradict (checked against all, then against the
    // ones that passed) are left out.
    for _ in 0..2 {
        let passed: Vec<usize> = all.iter().copied().filter(|&k| sig.residual(la[k], lb[k]) <= LANDMARK_THRESHOLD).collect();
        if passed.len() < MIN_LANDMARKS {
            return Ok(unchanged());
        }
        sig.keep = passed;
    }
    let still: Vec<bool> = (0..na).map(|i| trusted[i] && sig.residual(i, map[i]) <= TRUSTED_THRESHOLD).collect();
    if still.iter().all(|&t| t) {
        // Nothing to rematch: B's candidates need not be drawn.
        return Ok(Rematch { map: map.to_vec(), trusted: still, signatures: Some(sig) });
    }
    let pool: Vec<usize> =
        if candidates == 0 || candidates >= nb { (0..nb).collect() } else { farthest_point_sampling(&b.points, candidates, 0) };
    let map = (0..na)
        .into_par_iter()
        .map(|i| {
            if still[i] {
                return map[i];
            }
            let current = sig.residual(i, map[i]);
            if current <= RESIDUAL_THRESHOLD {
                return map[i];
            }
            let (best, r) = pool.iter().map(|&j| (j, sig.residual(i, j))).min_by(|p, q| p.1.total_cmp(&q.1)).unwrap_or((map[i], current));
            if r < GUARD * current {
                best
            } else {
                map[i]
            }
        })
        .collect();
    Ok(Rematch { map, trusted: still, signatures: Some(sig) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tm_geom::fixtures::icosphere;

    /// A capsule-like body: a sphere stretched along x, whose +x end (a "hand") is mapped onto
    /// the −x end (a left–right hand swap); elsewhere the identity. The mesh, the map and which
    /// points are at the swapped end.
    fn capsule_with_a_swapped_end() -> (Mesh, Vec<usize>, Vec<bool>) {
        let sphere = icosphere(4);
        let pts: Vec<_> = sphere.points.iter().map(|p| [p[0] * 1.6, p[1] * 0.8, p[2] * 0.5]).collect();
        let n = pts.len();
        // The mirror image of each point across x = 0.
        let mirror = |i: usize| {
            let q = [-pts[i][0], pts[i][1], pts[i][2]];
            (0..n).min_by(|&p, &r| tm_geom::mesh::dist_sq(&pts[p], &q).total_cmp(&tm_geom::mesh::dist_sq(&pts[r], &q))).unwrap()
        };
        let end: Vec<bool> = pts.iter().map(|p| p[0] > 1.2).collect();
        let map: Vec<usize> = (0..n).map(|i| if end[i] { mirror(i) } else { i }).collect();
        (Mesh { points: pts, faces: sphere.faces, normals: None, colors: None, uvs: None, origin: [0.0; 3] }, map, end)
    }

    /// Mean distance of the swapped end's matches from home.
    fn end_error(mesh: &Mesh, map: &[usize], end: &[bool]) -> f32 {
        let ends: Vec<usize> = (0..end.len()).filter(|&i| end[i]).collect();
        ends.iter().map(|&i| tm_geom::mesh::dist_sq(&mesh.points[map[i]], &mesh.points[i]).sqrt()).sum::<f32>() / ends.len() as f32
    }

    /// The end's points untrusted: the landmarks, trusted everywhere else, put them back.
    #[test]
    fn a_swapped_end_is_put_back_and_trusted_rows_never_move() {
        let (mesh, map, end) = capsule_with_a_swapped_end();
        let n = map.len();
        let trusted: Vec<bool> = end.iter().map(|e| !e).collect();
        let swapped = end.iter().filter(|e| **e).count();
        assert!(swapped > 20, "{swapped} points at the end");
        let fixed = rematch(&mesh, &mesh, &map, &trusted, DEFAULT_LANDMARKS, 0).unwrap();
        let err = |m: &[usize]| end_error(&mesh, m, &end);
        assert!(err(&map) > 2.0, "the swap moves the end {} away", err(&map));
        assert!(err(&fixed.map) < 0.15, "after the landmarks the end is {} away", err(&fixed.map));
        assert!((0..n).all(|i| !fixed.trusted[i] || fixed.map[i] == map[i]), "a trusted row moved");
        assert_eq!(fixed.trusted, trusted, "a right trusted match lost its trust");
        // Over a candidate subset it still comes back; clouds are left alone.
        let fixed = rematch(&mesh, &mesh, &map, &trusted, DEFAULT_LANDMARKS, n / 2).unwrap();
        assert!(err(&fixed.map) < 0.25, "over half of B the end is {} away", err(&fixed.map));
        let cloud = Mesh { faces: Vec::new(), ..mesh.clone() };
        let unchanged = Rematch { map: map.clone(), trusted: trusted.clone(), signatures: None };
        assert_eq!(rematch(&cloud, &mesh, &map, &trusted, DEFAULT_LANDMARKS, 0).unwrap(), unchanged);
        // A right map is left alone, and so is a map with no trusted points.
        let identity: Vec<usize> = (0..n).collect();
        assert_eq!(rematch(&mesh, &mesh, &identity, &trusted, DEFAULT_LANDMARKS, 0).unwrap().map, identity);
        let none = vec![false; n];
        assert_eq!(
            rematch(&mesh, &mesh, &map, &none, DEFAULT_LANDMARKS, 0).unwrap(),
            Rematch { map: map.clone(), trusted: none, signatures: None }
        );
        // Bad input is refused.
        assert!(rematch(&mesh, &mesh, &map[1..], &trusted, DEFAULT_LANDMARKS, 0).is_err());
        assert!(rematch(&mesh, &mesh, &vec![n; n], &trusted, DEFAULT_LANDMARKS, 0).is_err());
    }

    /// The same swap with every row trusted (both registrations agreeing on it): the landmarks
    /// on the swapped end are outvoted, the end loses its trust and comes back, and the rest
    /// keeps its trust and its matches.
    #[test]
    fn a_trusted_swap_loses_its_trust_and_comes_back() {
        let (mesh, map, end) = capsule_with_a_swapped_end();
        let n = map.len();
        let fixed = rematch(&mesh, &mesh, &map, &vec![true; n], DEFAULT_LANDMARKS, 0).unwrap();
        let err = end_error(&mesh, &fixed.map, &end);
        assert!(err < 0.15, "after the landmarks the trusted swapped end is {err} away");
        assert!((0..n).all(|i| !end[i] || !fixed.trusted[i]), "a swapped point kept its trust");
        let kept = (0..n).filter(|&i| !end[i] && fixed.trusted[i]).count() as f64 / end.iter().filter(|e| !**e).count() as f64;
        assert!(kept > 0.95, "{kept} of the right matches kept their trust");
        assert!((0..n).all(|i| !fixed.trusted[i] || fixed.map[i] == map[i]), "a trusted row moved");
    }

    /// A refinement that pulls the rematched end back onto the swap is overruled; one that is
    /// right is taken.
    #[test]
    fn settle_overrules_a_refinement_that_undoes_the_rematch() {
        let (mesh, map, end) = capsule_with_a_swapped_end();
        let trusted: Vec<bool> = end.iter().map(|e| !e).collect();
        let rm = rematch(&mesh, &mesh, &map, &trusted, DEFAULT_LANDMARKS, 0).unwrap();
        let settled = rm.settle(&map);
        assert!(end_error(&mesh, &settled, &end) < 0.15, "the end went back to the swap: {}", end_error(&mesh, &settled, &end));
        let identity: Vec<usize> = (0..map.len()).collect();
        assert_eq!(rm.settle(&identity), identity);
    }
}
