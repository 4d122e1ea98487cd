//! As-rigid-as-possible refinement of a point map between two meshes (the surface fit): A's
//! surface is deformed onto B, first towards the map's matches, then onto B's surface
//! (non-rigid ICP), while each vertex's ring stays as close to a rotation of its rest shape as it
//! can; the refined map is the nearest B vertex of each deformed vertex ([`deform_map`]). The
//! same fit from a registration places a template on a scan ([`fit_onto`]).
//!
//! A map that is right in the large and a few rings off everywhere (ZoomOut's between bodies of
//! different build or pose) is smoothed and pulled onto the right places. A map that slides
//! along a part (a hand matched a few centimetres up the forearm, a thumb onto the index finger)
//! is not: the surface lies under the slid part as well. Matched ends ([`crate::extremities`])
//! pull the part's tips onto B's, and near them the map's pull fades, so the part follows: with
//! the distance to the nearest end, and with the residual of the match against the ends'
//! distances ([`crate::extremities::EndFrame`]), so a hand the map put on the other hand or
//! 25 cm up the arm lets go of that match. Before the fit, near the ends, a match those distances
//! contradict moves to the B vertex near it they agree with (a whole arm the map slid along
//! itself: the surface would hold it there). Near the ends a B vertex those distances contradict
//! is never a vertex's surface or match.
//!
//! Energy over A's deformed vertices `x` (rest positions `p`, edges `(i, j)` of A's faces,
//! cotangent weights `w_ij`): `Σ_ij w_ij |(x_i − x_j) − R_i (p_i − p_j)|² + Σ_i μ_i |x_i − t_i|²`,
//! minimised by alternating the rotations `R_i` (the proper rotation nearest each ring's
//! covariance) and a sparse Cholesky solve of `(L + diag μ) x = …` (`L` the weighted graph
//! Laplacian of A's edges, factorised once per round). The data weights `μ_i` scale with each
//! vertex's area. The targets `t_i` are the map's matches in the first round; afterwards the
//! foot of `x_i` on the tangent plane of its nearest B vertex, where their normals agree, blended
//! with the map's match at a lower weight so the map keeps anchoring where the surfaces slide;
//! matched ends pull towards their partners in every round.
use faer::linalg::solvers::Solve;
use faer::sparse::SparseColMat;
use faer::{Mat, Side};
use rayon::prelude::*;
use tm_geom::linalg::{cross, dot, symmetric_eigen_from_lanes};
use tm_geom::mesh::vertex_normals;
use tm_geom::spatial::PointIndex;
use tm_geom::{Mesh, Point};

use crate::extremities::{EndFrame, END_JUDGE, END_TRUST};
use crate::landmarks::{Signatures, RESIDUAL_THRESHOLD};
use crate::{SpectralError, Surface};

/// Passes of the surface fit (after ZoomOut and onto a scan), each from the one before with its
/// ends matched anew: a part the first brings home gives the ends around it rings that agree.
pub const FIT_PASSES: usize = 2;

/// The schedule of the refinement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DeformOptions {
    /// Weight of the map's matches against the rigidity, first round, per unit area: a pull of
    /// weight `μ` lets the surface bend over lengths of about `1 / √μ` (in the shapes' frame;
    /// 100 is 10 cm on a body in metres).
    pub map_weight: f64,
    /// Weight of the map's matches in the surface rounds.
    pub anchor_weight: f64,
    /// Weight of the surface (nearest B vertex's tangent plane) in the last surface round.
    pub surface_weight: f64,
    /// Weight of the surface in the first surface round; the rounds between grow geometrically
    /// (stiff first, so a part settles where it fits as a whole before its details do).
    pub first_surface_weight: f64,
    /// Surface rounds (each: new nearest points, a factorisation, `iterations` solves).
    pub rounds: usize,
    /// Local–global iterations per round.
    pub iterations: usize,
    /// Weight of each matched end (fingertip, toe: [`crate::extremities`]) pulling towards its
    /// match, in every round.
    pub end_weight: f64,
    /// Within this geodesic distance of a matched end, the map's pull fades (as the square of
    /// the distance), so the part follows its end rigidly rather than the map.
    pub end_reach: f32,
    /// Near matched ends, the map's pull fades as `1 − (r / end_consistency)²` with the residual
    /// `r` of the match's distances to the ends' partners ([`EndFrame::residual`]): a hand the
    /// map slid up the forearm lets go of it (0: no fade).
    pub end_consistency: f32,
    /// Near matched ends, a B vertex whose residual exceeds this is never a vertex's surface
    /// or match ([`crate::extremities::END_JUDGE`]; ∞: no judgement).
    pub end_judge: f32,
    /// Cosine between a deformed vertex's normal and its nearest B vertex's below which the
    /// surface does not pull it (the back of a hand against a thigh).
    pub normal_cosine: f32,
    /// Within this geodesic distance of a matched end, a vertex's match is read out by the ends'
    /// frame: of the [`FRAME_CANDIDATES`] B vertices nearest its fitted position, the one whose
    /// [`EndFrame::residual`] plus its distance over [`DeformOptions::frame_scale`] is least
    /// (the right finger of a fist, where the nearest vertex lies on the next one; 0: none).
    pub frame_reach: f32,
    /// The distance from the fitted position that weighs as much as a frame residual of 1.
    pub frame_scale: f32,
    /// Within this geodesic distance of a matched end, a match the ends' frame contradicts
    /// (residual above [`REMATCH_RESIDUAL`], over at least [`REMATCH_ENDS`] ends) is moved before
    /// the fit: of the [`REMATCH_CANDIDATES`] B vertices nearest it, to the one whose
    /// [`EndFrame::residual`] plus its distance from the match over
    /// [`DeformOptions::rematch_scale`] is least (an arm the map slid along itself; 0: none).
    pub rematch_reach: f32,
    /// The distance from the map's match that weighs as much as a frame residual of 1.
    pub rematch_scale: f32,
}

/// The frame residual of a match above which it is rematched ([`DeformOptions::rematch_reach`]).
pub const REMATCH_RESIDUAL: f32 = 0.05;

/// Matched ends within [`crate::extremities::RING`]`.1` of a vertex without which its match is
/// not rematched ([`DeformOptions::rematch_reach`]): one end's distance places a vertex on a
/// circle around it (a foot's one end), three place it on a surface.
pub const REMATCH_ENDS: usize = 3;

/// B vertices nearest a match among which the ends' frame rematches it
/// ([`DeformOptions::rematch_reach`]; 15–30 cm around it on a full-resolution body).
pub const REMATCH_CANDIDATES: usize = 1024;

/// B vertices nearest a fitted position among which the ends' frame reads out a match
/// ([`DeformOptions::frame_reach`]; about 5 cm around it on a full-resolution body).
pub const FRAME_CANDIDATES: usize = 256;

impl Default for DeformOptions {
    fn default() -> Self {
        DeformOptions {
            map_weight: 100.0,
            anchor_weight: 10.0,
            surface_weight: 1000.0,
            first_surface_weight: 1000.0,
            rounds: 10,
            iterations: 4,
            end_weight: 10.0,
            end_reach: 0.15,
            end_consistency: 0.3,
            end_judge: END_JUDGE,
            normal_cosine: 0.5,
            frame_reach: 0.2,
            frame_scale: 0.05,
            rematch_reach: 0.2,
            rematch_scale: 2.0,
        }
    }
}

/// Each vertex's neighbours with their edge weights.
type Rings = Vec<Vec<(usize, f64)>>;

/// A's rings from its cotangent Laplacian: vertex i's neighbours with their edge weights
/// `(cot α + cot β) / 2`, floored at a small fraction of the mean (obtuse triangles give negative
/// ones, which would make the system indefinite), and the lumped mass of each vertex.
fn rings(a: &Mesh) -> Result<(Rings, Vec<f64>), SpectralError> {
    let lap = tm_geom::laplacian::cotan_laplacian(&a.points, &a.faces)?;
    let mut rings: Rings = vec![Vec::new(); lap.n];
    for &(i, j, v) in lap.stiffness.iter().filter(|(i, j, _)| i != j) {
        rings[i as usize].push((j as usize, -v));
    }
    for r in &mut rings {
        r.sort_unstable_by_key(|e| e.0);
        r.dedup_by(|e, kept| {
            if e.0 == kept.0 {
                kept.1 += e.1;
                true
            } else {
                false
            }
        });
    }
    let positive: Vec<f64> = rings.iter().flatten().map(|e| e.1).filter(|w| *w > 0.0).collect();
    let floor = 0.01 * positive.iter().sum::<f64>() / positive.len().max(1) as f64;
    rings.iter_mut().flatten().for_each(|e| e.1 = e.1.max(floor));
    Ok((rings, lap.mass))
}

type M3 = [[f64; 3]; 3];

/// Rings whose local steps run side by side ([`nearest_rotations_from`]).
const LANES: usize = 4;

const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The rotation nearest `s` (`argmax_R tr(Rᵀ s)`, proper), or the identity when `s` has rank < 2.
#[cfg(test)]
fn nearest_rotation(s: &M3) -> M3 {
    let [(r, _)] = nearest_rotations_from([s], [&IDENTITY]);
    r
}

/// [`nearest_rotation`] of `W` matrices, with the eigen-decompositions of each `sᵀ s` started
/// from its `frame` (the eigenvectors, as rows, of a nearby `s`: the same vertex's in the last
/// local step) and run side by side ([`symmetric_eigen_from_lanes`], each with the bits it gets
/// alone); with each rotation the eigenvectors found, to start the next one from.
fn nearest_rotations_from<const W: usize>(s: [&M3; W], frame: [&M3; W]) -> [(M3, M3); W] {
    // sᵀ s = V Σ² Vᵀ; u_k = s v_k / σ_k for the two largest, u_3 = u_1 × u_2, v_3 = v_1 × v_2.
    let sts: [M3; W] = std::array::from_fn(|l| {
        let mut sts = [[0.0; 3]; 3];
        for (r, row) in sts.iter_mut().enumerate() {
            for (c, x) in row.iter_mut().enumerate() {
                *x = (0..3).map(|k| s[l][k][r] * s[l][k][c]).sum();
            }
        }
        sts
    });
    let eigen = symmetric_eigen_from_lanes(std::array::from_fn(|l| &sts[l]), frame);
    std::array::from_fn(|l| {
        let (values, vectors) = eigen[l];
        // Where `s` has rank < 2 the next local step starts afresh from the identity.
        rotation_from_eigen(s[l], &values, &vectors).map_or((IDENTITY, IDENTITY), |r| (r, vectors))
    })
}

/// The rotation nearest `s` from the eigen-decomposition `values`, `vectors` (ascending, rows)
/// of `sᵀ s`; `None` when `s` has rank < 2.
fn rotation_from_eigen(s: &M3, values: &[f64; 3], vectors: &M3) -> Option<M3> {
    let (v1, v2) = (vectors[2], vectors[1]);
    if !(values[1] > 1e-12 * values[2].max(1e-300)) {
        return None;
    }
    let sv = |v: &[f64; 3]| [dot(&s[0], v), dot(&s[1], v), dot(&s[2], v)];
    let unit = |u: [f64; 3]| {
        let n = dot(&u, &u).sqrt();
        [u[0] / n, u[1] / n, u[2] / n]
    };
    let u1 = unit(sv(&v1));
    let u2 = sv(&v2);
    let along = dot(&u2, &u1);
    let u2 = unit([u2[0] - along * u1[0], u2[1] - along * u1[1], u2[2] - along * u1[2]]);
    let (u3, v3) = (cross(&u1, &u2), cross(&v1, &v2));
    let mut r = [[0.0; 3]; 3];
    for (u, v) in [(u1, v1), (u2, v2), (u3, v3)] {
        for a in 0..3 {
            for b in 0..3 {
                r[a][b] += u[a] * v[b];
            }
        }
    }
    Some(r)
}

fn to64(p: &Point) -> [f64; 3] {
    [p[0] as f64, p[1] as f64, p[2] as f64]
}

/// A's rings, masses and the sparsity of `L + diag(μ)` with its symbolic Cholesky factorisation:
/// the same in every round of a fit (only the diagonal changes), so it is analysed once.
pub(crate) struct Stiffness {
    rings: Rings,
    mass: Vec<f64>,
    /// Lower triangle of `L + diag(μ)`, column-major: column j holds its diagonal, then the
    /// neighbours i > j in order.
    pattern: faer::sparse::SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::solvers::SymbolicLlt<usize>,
}

impl Stiffness {
    /// A's stiffness ([`rings`]) and its analysed pattern.
    ///
    /// # Errors
    /// A Laplacian that cannot be built or a pattern that cannot be analysed.
    pub(crate) fn new(a: &Mesh) -> Result<Stiffness, SpectralError> {
        let (rings, mass) = rings(a)?;
        let n = rings.len();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(n + rings.iter().map(Vec::len).sum::<usize>() / 2);
        col_ptr.push(0);
        for (j, ring) in rings.iter().enumerate() {
            row_idx.push(j);
            row_idx.extend(ring.iter().map(|e| e.0).filter(|&i| i > j));
            col_ptr.push(row_idx.len());
        }
        let pattern = faer::sparse::SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = faer::sparse::linalg::solvers::SymbolicLlt::try_new(pattern.as_ref(), Side::Lower)
            .map_err(|e| SpectralError::Factorisation(format!("{e:?}")))?;
        Ok(Stiffness { rings, mass, pattern, symbolic })
    }

    /// `L + diag(μ)` with `weights` as `μ`, factorised on the analysed pattern.
    fn factorise(&self, weights: &[f64]) -> Result<System, SpectralError> {
        let n = self.rings.len();
        let floor = 1e-9 * weights.iter().sum::<f64>() / n.max(1) as f64;
        let mut values = Vec::with_capacity(self.pattern.row_idx().len());
        for (j, ring) in self.rings.iter().enumerate() {
            // A tiny weight keeps vertices without edges or data (and parts without either) definite.
            values.push(ring.iter().map(|e| e.1).sum::<f64>() + weights[j].max(floor).max(1e-300));
            values.extend(ring.iter().filter(|e| e.0 > j).map(|e| -e.1));
        }
        let k = SparseColMat::<usize, f64>::new(self.pattern.clone(), values);
        let llt = faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(self.symbolic.clone(), k.as_ref(), Side::Lower)
            .map_err(|e| SpectralError::Factorisation(format!("{e:?}")))?;
        Ok(System { llt })
    }
}

/// The factorised system `L + diag(μ)` of one round.
struct System {
    llt: faer::sparse::linalg::solvers::Llt<usize, f64>,
}

impl System {
    /// Solves in place for the columns of `rhs` (`[n, 3]`: x, y, z), the first on one thread and
    /// the others on another (faer's kernels run on the calling thread, `crate::sequential_kernels`):
    /// the same columns whatever the threads, within an ulp or so of the three solved together.
    fn solve(&self, rhs: faer::MatMut<'_, f64>) {
        let (first, rest) = rhs.split_at_col_mut(1);
        rayon::join(|| self.llt.solve_in_place(first), || self.llt.solve_in_place(rest));
    }
}

/// `iterations` local–global steps from `x` towards `targets` with `weights` (module doc), on
/// the system `L + diag(weights)` that `stiffness` factorises: the factorisation runs beside the
/// first local step, which does not need it. `frames` (`[n]`): each vertex's last local step's
/// eigenvectors, where its next one starts.
///
/// # Errors
/// A system that cannot be factorised.
#[allow(clippy::too_many_arguments)]
fn arap(
    rest: &[[f64; 3]],
    stiffness: &Stiffness,
    targets: &[[f64; 3]],
    weights: &[f64],
    x: &mut [[f64; 3]],
    frames: &mut [M3],
    iterations: usize,
) -> Result<(), SpectralError> {
    if iterations == 0 {
        return Ok(());
    }
    let rings = &stiffness.rings;
    let (system, mut rhs) = rayon::join(|| stiffness.factorise(weights), || local_step(rest, rings, targets, weights, x, frames));
    let system = system?;
    for iteration in 0..iterations {
        if iteration > 0 {
            rhs = local_step(rest, rings, targets, weights, x, frames);
        }
        system.solve(rhs.as_mut());
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = [rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]];
        }
    }
    Ok(())
}

/// One local step from `x`: each ring's rotation (updating its `frames` entry), and the
/// right-hand side (`[n, 3]`) of the global step towards `targets` with `weights`.
fn local_step(
    rest: &[[f64; 3]],
    rings: &[Vec<(usize, f64)>],
    targets: &[[f64; 3]],
    weights: &[f64],
    x: &[[f64; 3]],
    frames: &mut [M3],
) -> Mat<f64> {
    let n = rest.len();
    // Four rings at a time, their eigen-decompositions side by side.
    let mut rotations = vec![IDENTITY; n];
    rotations.par_chunks_mut(LANES).zip(frames.par_chunks_mut(LANES)).enumerate().for_each(|(chunk, (rotations, frames))| {
        let i0 = chunk * LANES;
        let mut s = [[[0.0; 3]; 3]; LANES];
        for (l, s) in s.iter_mut().enumerate().take(rotations.len()) {
            let i = i0 + l;
            for &(j, w) in &rings[i] {
                let e = [rest[i][0] - rest[j][0], rest[i][1] - rest[j][1], rest[i][2] - rest[j][2]];
                let d = [x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]];
                for a in 0..3 {
                    for b in 0..3 {
                        s[a][b] += w * d[a] * e[b];
                    }
                }
            }
        }
        // A last chunk of fewer rings repeats its first in the lanes left over.
        let last = rotations.len() - 1;
        let out = nearest_rotations_from::<LANES>(std::array::from_fn(|l| &s[l.min(last)]), std::array::from_fn(|l| &frames[l.min(last)]));
        for (l, (r, frame)) in out.into_iter().take(rotations.len()).enumerate() {
            (rotations[l], frames[l]) = (r, frame);
        }
    });
    let rows: Vec<[f64; 3]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut b = [weights[i] * targets[i][0], weights[i] * targets[i][1], weights[i] * targets[i][2]];
            for &(j, w) in &rings[i] {
                let e = [rest[i][0] - rest[j][0], rest[i][1] - rest[j][1], rest[i][2] - rest[j][2]];
                for (a, bv) in b.iter_mut().enumerate() {
                    *bv += 0.5 * w * (0..3).map(|c| (rotations[i][a][c] + rotations[j][a][c]) * e[c]).sum::<f64>();
                }
            }
            b
        })
        .collect();
    Mat::<f64>::from_fn(n, 3, |i, c| rows[i][c])
}

/// A deformed onto B (`[n_A]`) and the refined map (`[n_A]`, each deformed vertex's nearest B
/// vertex whose normal agrees; where none of the nearest does, its old match, or the nearest B
/// vertex the ends allow when they bar the old one), from `map` (`[n_A]`, row i: the B point
/// matched to A's point i). `weights` (`[n_A]`, e.g. 1 where the match is trusted, less where
/// it is in doubt) scales each row's pull towards its match. `judge`: landmark signatures that
/// bar any B vertex they find grossly wrong and worse than the row's match, except near matched
/// ends whose distances agree closely ([`crate::extremities::END_TRUST`]). `ends`: matched ends
/// `(A vertex, B vertex)` ([`crate::extremities::match_ends`]); near them the map is first
/// rematched by their distances ([`DeformOptions::rematch_reach`]).
///
/// # Errors
/// A map or weights of another length, a match outside B, a shape without faces, or a system
/// that cannot be factorised.
pub fn deform_map(
    a: &Mesh,
    b: &Mesh,
    map: &[usize],
    weights: &[f64],
    judge: Option<&Signatures>,
    ends: &[(usize, usize)],
    opts: &DeformOptions,
) -> Result<(Vec<Point>, Vec<usize>), SpectralError> {
    if a.faces.is_empty() || b.faces.is_empty() {
        return Err(SpectralError::Invalid("the deformation refinement needs two meshes with faces".into()));
    }
    let (sa, sb) = rayon::join(|| Surface::new(a), || Surface::new(b));
    deform_map_on(&sa?, &sb?, map, weights, judge, ends, opts)
}

/// [`deform_map`] between two meshes whose edge graphs are built.
///
/// # Errors
/// As [`deform_map`].
pub fn deform_map_on(
    sa: &Surface<'_>,
    sb: &Surface<'_>,
    map: &[usize],
    weights: &[f64],
    judge: Option<&Signatures>,
    ends: &[(usize, usize)],
    opts: &DeformOptions,
) -> Result<(Vec<Point>, Vec<usize>), SpectralError> {
    let (a, b) = (sa.mesh(), sb.mesh());
    let (na, nb) = (a.points.len(), b.points.len());
    if map.len() != na || weights.len() != na {
        return Err(SpectralError::Invalid(format!(
            "a map of {} rows and {} weights for a shape of {na} points",
            map.len(),
            weights.len()
        )));
    }
    if let Some(&bad) = map.iter().find(|&&j| j >= nb) {
        return Err(SpectralError::Invalid(format!("map index {bad} outside a shape of {nb} points")));
    }
    if let Some(&(i, j)) = ends.iter().find(|&&(i, j)| i >= na || j >= nb) {
        return Err(SpectralError::Invalid(format!("an end matched {i} → {j} outside shapes of {na} and {nb} points")));
    }
    // Near the ends, a match their distances contradict moves to one they agree with.
    let frame = EndFrame::new(sa, sb, ends);
    let index = PointIndex::new(&b.points);
    let map = &rematched(&frame, &index, b, map, opts);
    // A B vertex the landmarks find grossly wrong for A's vertex i (a hand's vertex on the thigh
    // it touches), and worse than i's match, is never its surface.
    let allowed = |i: usize, j: usize| {
        judge.is_none_or(|s| {
            let r = s.residual(i, j);
            r <= RESIDUAL_THRESHOLD || r <= s.residual(i, map[i])
        })
    };
    // Near matched ends their distances judge too, and where they agree closely they overrule
    // the landmarks, which can find both hands equally right where the ends tell them apart.
    let allowed = |i: usize, j: usize| match frame.residual(i, j) {
        Some(r) => r <= opts.end_judge && (r <= END_TRUST || allowed(i, j)),
        None => allowed(i, j),
    };
    let weights = faded(weights, &frame, map, opts);
    let matched: Vec<[f64; 3]> = map.iter().map(|&j| to64(&b.points[j])).collect();
    let (x, nearest) = fit(sa, b, matched, &weights, &allowed, ends, opts)?;
    // Near the ends, the B vertex near the fitted position whose distances to the ends agree
    // best. Elsewhere the nearest agreeing B vertex; a vertex with none keeps its match, unless
    // the ends bar that: then it takes the nearest B vertex they allow, whatever its normal.
    let read_out = |i: usize| -> Option<usize> {
        if opts.frame_reach <= 0.0 || frame.nearest(i) > opts.frame_reach {
            return None;
        }
        best_in_frame(&frame, &index, i, &x[i], FRAME_CANDIDATES, opts.frame_scale)
    };
    let refined: Vec<usize> = (0..na)
        .into_par_iter()
        .map(|i| match (read_out(i), nearest[i]) {
            (Some(j), _) | (None, Some(j)) => j,
            (None, None) if frame.residual(i, map[i]).is_some_and(|r| r > opts.end_judge) => {
                index.k_nearest(&x[i], 32).into_iter().map(|(j, _)| j).find(|&j| allowed(i, j)).unwrap_or(map[i])
            }
            (None, None) => map[i],
        })
        .collect();
    Ok((x, refined))
}

/// A (`a`, with faces) fitted onto the surface of B (`b`, with faces) from the network's
/// registration `start` (`[n_A]`, A's vertices placed on B, e.g. a template registered onto a
/// scan): the registration pulls as a map's matches do in [`deform_map`], A's ends are matched
/// to B's from the B vertices nearest the registration, and the fitted vertices (`[n_A]`) are
/// returned as they lie, on B's surface where it is near.
///
/// # Errors
/// A registration of another length or with non-finite points, a shape without faces, or a
/// system that cannot be factorised.
pub fn fit_onto(a: &Mesh, b: &Mesh, start: &[Point], opts: &DeformOptions) -> Result<Vec<Point>, SpectralError> {
    let na = a.points.len();
    if start.len() != na {
        return Err(SpectralError::Invalid(format!("a registration of {} points for a shape of {na}", start.len())));
    }
    tm_geom::mesh::check_finite(start)?;
    if a.faces.is_empty() || b.faces.is_empty() {
        return Err(SpectralError::Invalid("the surface fit needs two meshes with faces".into()));
    }
    tm_geom::mesh::check_faces(&a.faces, na)?;
    tm_geom::mesh::check_faces(&b.faces, b.points.len())?;
    // On the repaired meshes, at body size ([`crate::repair`]): the fit's lengths are a body's
    // in metres, whatever the units, and a soup or unused vertices do not break its surfaces.
    let p = tm_geom::profile::time("mesh repair", || crate::repair::prepare(a, b));
    if p.a.mesh.faces.is_empty() || p.b.mesh.faces.is_empty() {
        return Err(SpectralError::Invalid("the surface fit needs two meshes whose faces have area".into()));
    }
    let fitted = fit_onto_prepared(&p.a.mesh, &p.b.mesh, &p.positions_in(start), opts)?;
    Ok(p.positions_out(&fitted, start))
}

fn fit_onto_prepared(a: &Mesh, b: &Mesh, start: &[Point], opts: &DeformOptions) -> Result<Vec<Point>, SpectralError> {
    let na = a.points.len();
    let index = PointIndex::new(&b.points);
    let (sa, sb) = tm_geom::profile::time("geodesic graphs", || rayon::join(|| Surface::new(a), || Surface::new(b)));
    let (sa, sb) = (sa?, sb?);
    // Each pass from the last one's fit, its ends matched anew (as after ZoomOut).
    let (mut x, mut nearest) = (start.to_vec(), vec![None; na]);
    for _ in 0..FIT_PASSES {
        let map = index.nearest_map(&x);
        let ends = tm_geom::profile::time("matched ends", || crate::extremities::match_ends_on(&sa, &sb, &map))?;
        let frame = EndFrame::new(&sa, &sb, &ends);
        // A vertex the ends' frame rematches is pulled towards its new match instead.
        let moved = rematched(&frame, &index, b, &map, opts);
        let targets = (0..na).map(|i| if moved[i] == map[i] { to64(&x[i]) } else { to64(&b.points[moved[i]]) }).collect();
        let allowed = |i: usize, j: usize| frame.residual(i, j).is_none_or(|r| r <= opts.end_judge);
        let weights = faded(&vec![1.0; na], &frame, &moved, opts);
        (x, nearest) = tm_geom::profile::time("surface fit", || fit(&sa, b, targets, &weights, &allowed, &ends, opts))?;
    }
    // Each fitted vertex onto the tangent plane of its nearest agreeing B vertex: the rigidity
    // keeps the fit a little off B where the shapes differ in build.
    let normals = vertex_normals(&b.points, &b.faces);
    Ok(x.iter()
        .zip(nearest)
        .map(|(p, j)| match j {
            Some(j) => {
                let (q, n) = (b.points[j], normals[j]);
                let off = (0..3).map(|c| (p[c] - q[c]) * n[c]).sum::<f32>();
                [0, 1, 2].map(|c| p[c] - off * n[c])
            }
            None => *p,
        })
        .collect())
}

/// `map` (`[n_A]`) with each match within [`DeformOptions::rematch_reach`] of a matched end that
/// the ends' frame contradicts moved to the candidate near it the frame agrees with best.
fn rematched(frame: &EndFrame, index: &PointIndex, b: &Mesh, map: &[usize], opts: &DeformOptions) -> Vec<usize> {
    (0..map.len())
        .into_par_iter()
        .map(|i| {
            let j0 = map[i];
            if opts.rematch_reach <= 0.0
                || frame.nearest(i) > opts.rematch_reach
                || frame.ends_near(i) < REMATCH_ENDS
                || frame.residual(i, j0).is_none_or(|r| r <= REMATCH_RESIDUAL)
            {
                return j0;
            }
            best_in_frame(frame, index, i, &b.points[j0], REMATCH_CANDIDATES, opts.rematch_scale).unwrap_or(j0)
        })
        .collect()
}

/// Of the `candidates` B vertices nearest `around`, the one whose [`EndFrame::residual`] for A's
/// vertex `i` plus its distance from `around` over `scale` is least (`None` where no matched end
/// is near `i`).
fn best_in_frame(frame: &EndFrame, index: &PointIndex, i: usize, around: &Point, candidates: usize, scale: f32) -> Option<usize> {
    let terms = frame.terms(i);
    let score = |j: usize, d2: f32| frame.residual_of(&terms, j).map(|r| r + d2.sqrt() / scale);
    let scored = index.k_nearest_unsorted(around, candidates).into_iter().filter_map(|(j, d2)| Some((j, score(j, d2)?)));
    scored.min_by(|p, q| p.1.total_cmp(&q.1)).map(|(j, _)| j)
}

/// The map's weights (`[n_A]`) faded near the matched ends: by the distance to the nearest
/// ([`DeformOptions::end_reach`]) and by the residual of the match `map` (`[n_A]`) against them
/// ([`DeformOptions::end_consistency`]).
fn faded(weights: &[f64], frame: &EndFrame, map: &[usize], opts: &DeformOptions) -> Vec<f64> {
    (0..weights.len())
        .into_par_iter()
        .map(|i| {
            let mut w = weights[i];
            if opts.end_reach > 0.0 {
                w *= ((frame.nearest(i) / opts.end_reach).min(1.0) as f64).powi(2);
            }
            if opts.end_consistency > 0.0 {
                if let Some(r) = frame.residual(i, map[i]) {
                    w *= (1.0 - (r / opts.end_consistency).powi(2)).max(0.0) as f64;
                }
            }
            w
        })
        .collect()
}

/// The fit of [`deform_map`] from the targets `matched` (`[n_A]`): the fitted vertices and each
/// one's nearest B vertex whose normal agrees and that `allowed` lets it take.
fn fit(
    sa: &Surface<'_>,
    b: &Mesh,
    matched: Vec<[f64; 3]>,
    weights: &[f64],
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
    ends: &[(usize, usize)],
    opts: &DeformOptions,
) -> Result<(Vec<Point>, Vec<Option<usize>>), SpectralError> {
    let a = sa.mesh();
    let na = a.points.len();
    let add_ends = |targets: &mut [[f64; 3]], w: &mut [f64]| {
        for &(i, j) in ends {
            let q = to64(&b.points[j]);
            let total = w[i] + opts.end_weight;
            targets[i] = [0, 1, 2].map(|c| (targets[i][c] * w[i] + q[c] * opts.end_weight) / total);
            w[i] = total;
        }
    };
    let rest: Vec<[f64; 3]> = a.points.iter().map(to64).collect();
    let stiffness = sa.stiffness()?;
    let mass = &stiffness.mass;
    let mut x = matched.clone();
    let mut w0: Vec<f64> = (0..na).map(|i| opts.map_weight * mass[i] * weights[i].max(0.0)).collect();
    let mut t0 = matched.clone();
    add_ends(&mut t0, &mut w0);
    // Each ring's covariance changes little from one local step to the next: its
    // eigen-decomposition starts from the last one's.
    let mut frames = vec![IDENTITY; na];
    arap(&rest, stiffness, &t0, &w0, &mut x, &mut frames, opts.iterations)?;

    let index = PointIndex::new(&b.points);
    let b_normals = vertex_normals(&b.points, &b.faces);
    let near = |x: &[[f64; 3]]| -> Vec<Option<usize>> {
        let xf: Vec<Point> = x.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
        let normals = vertex_normals(&xf, &a.faces);
        (0..na)
            .into_par_iter()
            .map(|i| {
                let agrees = |j: usize| dot(&normals[i], &b_normals[j]) >= opts.normal_cosine && allowed(i, j);
                // Mostly the nearest vertex agrees: one cheaper query.
                let (nearest, _) = index.nearest(&xf[i]);
                if agrees(nearest) {
                    return Some(nearest);
                }
                index.k_nearest(&xf[i], 8).into_iter().map(|(j, _)| j).find(|&j| agrees(j))
            })
            .collect()
    };
    for round in 0..opts.rounds {
        let f = if opts.rounds > 1 { round as f64 / (opts.rounds - 1) as f64 } else { 1.0 };
        let surface = opts.first_surface_weight.max(1e-300).powf(1.0 - f) * opts.surface_weight.max(1e-300).powf(f);
        let nearest = near(&x);
        let mut targets = vec![[0.0; 3]; na];
        let mut w = vec![0.0; na];
        for i in 0..na {
            let anchor = opts.anchor_weight * mass[i] * weights[i].max(0.0);
            let (mut t, mut total) = ([anchor * matched[i][0], anchor * matched[i][1], anchor * matched[i][2]], anchor);
            if let Some(j) = nearest[i] {
                let (q, nrm) = (to64(&b.points[j]), to64(&b_normals[j]));
                let off = (0..3).map(|c| (x[i][c] - q[c]) * nrm[c]).sum::<f64>();
                for c in 0..3 {
                    t[c] += surface * mass[i] * (x[i][c] - off * nrm[c]);
                }
                total += surface * mass[i];
            }
            w[i] = total;
            targets[i] = if total > 0.0 { [t[0] / total, t[1] / total, t[2] / total] } else { x[i] };
        }
        add_ends(&mut targets, &mut w);
        arap(&rest, stiffness, &targets, &w, &mut x, &mut frames, opts.iterations)?;
    }
    let nearest = near(&x);
    Ok((x.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect(), nearest))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tm_geom::fixtures::icosphere;

    /// A squashed sphere (no symmetries to slide along) and the same shape stretched by `stretch`
    /// along x, then turned: the identity is the right map.
    fn squashed_and_moved(stretch: f32) -> (Mesh, Mesh) {
        let sphere = icosphere(4);
        let pts: Vec<Point> = sphere.points.iter().map(|p| [p[0] * 1.4, p[1] * 0.9, p[2] * 0.6]).collect();
        let rot = tm_geom::rigid::rotation(tm_geom::rigid::Axis::Y, 1.1);
        let moved: Vec<Point> = pts.iter().map(|p| tm_geom::rigid::apply(&rot, &[p[0] * stretch, p[1], p[2]])).collect();
        (
            Mesh { points: pts, faces: sphere.faces.clone(), ..Default::default() },
            Mesh { points: moved, faces: sphere.faces, ..Default::default() },
        )
    }

    /// Each point matched to one of its 16 nearest neighbours, picked by a fixed rule: a map right
    /// in the large and wrong by a few rings everywhere (as ZoomOut's between bodies of different
    /// build).
    fn jittered_map(a: &Mesh) -> Vec<usize> {
        let index = PointIndex::new(&a.points);
        a.points.iter().enumerate().map(|(i, p)| index.k_nearest(p, 16)[(i * 7) % 16].0).collect()
    }

    fn mean_distance(b: &Mesh, map: &[usize]) -> f32 {
        map.iter().enumerate().map(|(i, &j)| tm_geom::mesh::dist_sq(&b.points[i], &b.points[j]).sqrt()).sum::<f32>() / map.len() as f32
    }

    #[test]
    fn the_columns_solved_apart_solve_the_system_as_the_three_together_do() {
        // As the binary and the Python module run them; a mesh large enough for a supernodal
        // factorisation, uneven weights, uneven columns.
        crate::sequential_kernels();
        let mesh = icosphere(5);
        let stiffness = Stiffness::new(&mesh).unwrap();
        let n = mesh.points.len();
        let weights: Vec<f64> = (0..n).map(|i| 1.0 + (i % 13) as f64 * 0.7).collect();
        let system = stiffness.factorise(&weights).unwrap();
        let rhs = Mat::<f64>::from_fn(n, 3, |i, c| ((i * (c + 3)) as f64 * 0.37).sin() * (1.0 + c as f64));
        let mut together = rhs.clone();
        system.llt.solve_in_place(together.as_mut());
        let mut apart = rhs.clone();
        system.solve(apart.as_mut());
        let scale = (0..n).flat_map(|i| (0..3).map(move |c| (i, c))).map(|(i, c)| together[(i, c)].abs()).fold(0.0, f64::max);
        for i in 0..n {
            for c in 0..3 {
                assert!((apart[(i, c)] - together[(i, c)]).abs() <= 1e-13 * scale, "row {i}, column {c}");
            }
        }
        // And they solve the system: L x + μ x = b, checked through the rings.
        let x = |i: usize, c: usize| apart[(i, c)];
        for i in (0..n).step_by(97) {
            for c in 0..3 {
                let lx: f64 = stiffness.rings[i].iter().map(|&(j, w)| w * (x(i, c) - x(j, c))).sum();
                let got = lx + weights[i] * x(i, c);
                assert!((got - rhs[(i, c)]).abs() < 1e-8 * (1.0 + rhs[(i, c)].abs()), "row {i}: {got} vs {}", rhs[(i, c)]);
            }
        }
    }

    #[test]
    fn a_jittered_map_between_a_shape_and_its_moved_copy_comes_home() {
        for stretch in [1.0f32, 1.15] {
            let (a, b) = squashed_and_moved(stretch);
            let start = jittered_map(&a);
            let ones = vec![1.0; start.len()];
            let (deformed, map) = deform_map(&a, &b, &start, &ones, None, &[], &DeformOptions::default()).unwrap();
            let (before, after) = (mean_distance(&b, &start), mean_distance(&b, &map));
            assert!(before > 0.05, "the jittered map is {before} off");
            assert!(after < 0.1 * before, "stretch {stretch}: {before} → {after}");
            // The deformed surface lies on B.
            let on_b = PointIndex::new(&b.points).nearest_dist_sq(&deformed);
            let gap = on_b.iter().map(|d| d.sqrt()).sum::<f32>() / on_b.len() as f32;
            assert!(gap < 0.02, "the deformed surface is {gap} from B");
            // The right map stays right.
            let identity: Vec<usize> = (0..start.len()).collect();
            let (_, kept) = deform_map(&a, &b, &identity, &ones, None, &[], &DeformOptions::default()).unwrap();
            let home = kept.iter().enumerate().filter(|(i, j)| i == *j).count() as f64 / kept.len() as f64;
            assert!(home > 0.95 && mean_distance(&b, &kept) < 0.01, "stretch {stretch}: {home} of a right map kept");
        }
    }

    /// Two fingers swapped by the map: without the ends the fit keeps them swapped; with the
    /// matched fingertips pulling, they come home.
    #[test]
    fn matched_ends_bring_swapped_fingers_home() {
        let (a, b, tips) = crate::extremities::tests::hand_and_turned();
        let map = crate::extremities::tests::swapped_fingers(&a, &tips);
        let moved: Vec<usize> = (0..map.len()).filter(|&i| map[i] != i).collect();
        assert!(moved.len() > 50, "{} points swapped", moved.len());
        let off = |m: &[usize]| {
            moved.iter().map(|&i| tm_geom::mesh::dist_sq(&b.points[i], &b.points[m[i]]).sqrt()).sum::<f32>() / moved.len() as f32
        };
        let ones = vec![1.0; map.len()];
        let o = DeformOptions::default();
        let (_, without) = deform_map(&a, &b, &map, &ones, None, &[], &o).unwrap();
        let ends = crate::extremities::match_ends(&a, &b, &map).unwrap();
        let (_, with) = deform_map(&a, &b, &map, &ones, None, &ends, &o).unwrap();
        assert!(off(&map) > 0.03 && off(&without) > 0.02, "swapped by {}, {} after a fit without the ends", off(&map), off(&without));
        assert!(off(&with) < 0.2 * off(&map), "{} → {} with the ends", off(&map), off(&with));
        let bad = [(0, b.points.len())];
        assert!(deform_map(&a, &b, &map, &ones, None, &bad, &o).is_err());
    }

    /// The body model's assets, fetched once per test binary (as tm-data's tests do: with pip,
    /// into `target/anny-assets`, or `$TRANSMATCH_ASSETS`).
    fn body_model() -> &'static tm_data::body::BodyModel {
        static MODEL: std::sync::OnceLock<tm_data::body::BodyModel> = std::sync::OnceLock::new();
        MODEL.get_or_init(|| {
            let dir = std::env::var_os(tm_data::assets::ASSETS_ENV)
                .map(std::path::PathBuf::from)
                .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/anny-assets"));
            tm_data::assets::fetch(&dir, &mut |m| eprintln!("{m}")).expect("fetching the anny wheel with pip (needs PyPI)");
            tm_data::body::BodyModel::load(&dir).expect("the body model")
        })
    }

    /// The body model's default shape in a pose of `family` drawn with `seed`.
    fn posed_body(family: tm_data::pose::PoseFamily, seed: u64) -> Mesh {
        use rand::SeedableRng;
        let model = body_model();
        let pose = tm_data::pose::PoseParams::sample(family, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        let b = model.generate(&tm_data::shape::ShapeParams::default(), &pose.angles(model)).unwrap();
        Mesh { points: b.vertices, faces: model.faces.clone(), ..Default::default() }
    }

    /// The surface fit of a body onto the same body in another pose, in metres, and again in
    /// millimetres with B's vertices repeated (the copies in no face): the same fit, scaled.
    #[test]
    fn the_surface_fit_depends_neither_on_units_nor_on_unused_vertices() {
        use tm_data::pose::PoseFamily;
        let (a, b) = (posed_body(PoseFamily::Rest, 0), posed_body(PoseFamily::ArmsOut, 1));
        // Start: A's vertices at their counterparts on B, 1 cm off along a fixed direction.
        let start: Vec<Point> = b.points.iter().map(|p| [p[0] + 0.01, p[1], p[2] - 0.005]).collect();
        let fitted = fit_onto(&a, &b, &start, &DeformOptions::default()).unwrap();
        let mm = |m: &Mesh| Mesh {
            points: m.points.iter().map(|p| p.map(|c| c * 1000.0)).collect(),
            faces: m.faces.clone(),
            ..Default::default()
        };
        let (a_mm, mut b_mm) = (mm(&a), mm(&b));
        b_mm.points.extend(b_mm.points.clone());
        let start_mm: Vec<Point> = start.iter().map(|p| p.map(|c| c * 1000.0)).collect();
        let fitted_mm = fit_onto(&a_mm, &b_mm, &start_mm, &DeformOptions::default()).unwrap();
        let gap = fitted.iter().zip(&fitted_mm).map(|(p, q)| tm_geom::mesh::dist_sq(p, &q.map(|c| c / 1000.0)).sqrt()).sum::<f32>()
            / fitted.len() as f32;
        assert!(gap < 1e-3, "the fits in metres and in millimetres differ by {gap} m on average");
    }

    /// A body standing at rest and the same body with its arms crossed (the hands beside each
    /// other on the upper arms; the identity is the right map), and a map right everywhere but
    /// on the +x hand, which is mapped onto the other hand (each vertex onto its mirror image).
    /// The ends' own matches point at the wrong hand; their rings (the arm, the shoulder) at the
    /// right one, and the fit, judged by them, brings the hand home.
    #[test]
    fn a_hand_mapped_onto_the_other_hand_comes_home() {
        use tm_data::pose::PoseFamily;
        let model = body_model();
        let (a, b) = (posed_body(PoseFamily::Rest, 0), posed_body(PoseFamily::CrossedArms, 3));
        let regions = model.regions();
        let hand: Vec<usize> =
            (0..a.points.len()).filter(|&i| regions[i] == tm_data::region::Region::Hands && a.points[i][0] > 0.0).collect();
        let index = PointIndex::new(&a.points);
        let mut map: Vec<usize> = (0..a.points.len()).collect();
        for &i in &hand {
            let p = a.points[i];
            map[i] = index.nearest(&[-p[0], p[1], p[2]]).0;
        }
        let off = |m: &[usize]| {
            hand.iter().map(|&i| tm_geom::mesh::dist_sq(&b.points[i], &b.points[m[i]]).sqrt()).sum::<f32>() / hand.len() as f32
        };
        assert!(hand.len() > 500 && off(&map) > 0.1, "{} hand vertices, {} off", hand.len(), off(&map));
        let ends = crate::extremities::match_ends(&a, &b, &map).unwrap();
        let home = |&(i, j): &(usize, usize)| tm_geom::mesh::dist_sq(&b.points[i], &b.points[j]) < 0.02f32.powi(2);
        let tips: Vec<&(usize, usize)> = ends.iter().filter(|(i, _)| hand.contains(i)).collect();
        assert!(tips.len() >= 3 && tips.iter().all(|e| home(e)), "the hand's ends matched: {tips:?}");
        let ones = vec![1.0; map.len()];
        let (_, fitted) = deform_map(&a, &b, &map, &ones, None, &ends, &DeformOptions::default()).unwrap();
        assert!(off(&fitted) < 0.1 * off(&map), "the hand {} → {} off", off(&map), off(&fitted));
        // Without its ends the fit keeps the hand on the other one.
        let (_, unfitted) = deform_map(&a, &b, &map, &ones, None, &[], &DeformOptions::default()).unwrap();
        assert!(off(&unfitted) > 0.5 * off(&map), "the hand {} → {} off without the ends", off(&map), off(&unfitted));
    }

    /// A body at rest and the same body with its arms held out (the identity is the right map),
    /// and a map right everywhere but on the +x arm, which it slides 6 cm up along itself, hand
    /// and all (as maps between arms down and arms out do). The surface lies under the slid
    /// matches as well; the hand's fingertips, matched, say how far from them each vertex lies,
    /// and the rematch brings the hand and the wrist home.
    #[test]
    fn an_arm_slid_along_itself_comes_home() {
        use tm_data::pose::PoseFamily;
        use tm_data::region::Region;
        let model = body_model();
        let (a, b) = (posed_body(PoseFamily::Rest, 0), posed_body(PoseFamily::ArmsOut, 1));
        let regions = model.regions();
        let side = |r: Region| -> Vec<usize> { (0..a.points.len()).filter(|&i| regions[i] == r && a.points[i][0] > 0.0).collect() };
        let (hand, forearm, upper) = (side(Region::Hands), side(Region::Forearms), side(Region::UpperArms));
        let centroid = |v: &[usize]| {
            let s = v.iter().fold([0.0f32; 3], |s, &i| [0, 1, 2].map(|c| s[c] + a.points[i][c]));
            s.map(|x| x / v.len() as f32)
        };
        // Up the arm: from the forearm's centroid towards the upper arm's, on A at rest.
        let (f, u) = (centroid(&forearm), centroid(&upper));
        let len = tm_geom::mesh::dist_sq(&f, &u).sqrt();
        let up = [0, 1, 2].map(|c| (u[c] - f[c]) / len);
        let index = PointIndex::new(&a.points);
        let truth: Vec<usize> = (0..a.points.len()).collect();
        let mut map = truth.clone();
        for &i in hand.iter().chain(&forearm).chain(&upper) {
            let p = a.points[i];
            map[i] = index.nearest(&[0, 1, 2].map(|c| p[c] + 0.06 * up[c])).0;
        }
        let off = |m: &[usize], part: &[usize]| {
            part.iter().map(|&i| tm_geom::mesh::dist_sq(&b.points[i], &b.points[m[i]]).sqrt()).sum::<f32>() / part.len() as f32
        };
        assert!(
            off(&map, &hand) > 0.04 && off(&map, &forearm) > 0.04,
            "slid {} (hand), {} (forearm)",
            off(&map, &hand),
            off(&map, &forearm)
        );
        let ends = crate::extremities::match_ends(&a, &b, &truth).unwrap();
        assert!(ends.iter().filter(|(i, _)| hand.contains(i)).count() >= 3, "ends {ends:?}");
        let ones = vec![1.0; map.len()];
        let fitted = |o: DeformOptions| deform_map(&a, &b, &map, &ones, None, &ends, &o).unwrap().1;
        let (with, without) = (fitted(DeformOptions::default()), fitted(DeformOptions { rematch_reach: 0.0, ..Default::default() }));
        let (h, fa) = ((off(&with, &hand), off(&without, &hand)), (off(&with, &forearm), off(&without, &forearm)));
        assert!(
            h.0 < 0.6 * h.1 && fa.0 < 0.9 * fa.1,
            "the hand {} → {} off, {} without the rematch; the forearm {} → {}, {}",
            off(&map, &hand),
            h.0,
            h.1,
            off(&map, &forearm),
            fa.0,
            fa.1
        );
    }

    /// A real body at rest: its fingertips persist as ends; bumps on the torso, the buttocks or
    /// the upper arms are maxima of the distance from the centre too, and are dropped.
    #[test]
    fn a_bodys_ends_keep_its_fingertips_and_drop_its_bumps() {
        use crate::extremities::{ends_on, ends_scored, END_PERSISTENCE};
        use tm_data::region::Region;
        let model = body_model();
        let a = posed_body(tm_data::pose::PoseFamily::Rest, 0);
        let regions = model.regions();
        let s = Surface::new(&a).unwrap();
        let (scored, kept) = (ends_scored(&s), ends_on(&s));
        assert_eq!(kept, scored.iter().filter(|e| e.1 >= END_PERSISTENCE).map(|e| e.0).collect::<Vec<_>>());
        for side in [1.0f32, -1.0] {
            let tips = kept.iter().filter(|&&i| regions[i] == Region::Hands && a.points[i][0] * side > 0.0).count();
            assert!(tips >= 4, "{tips} ends on the hand at x·{side} > 0: {scored:?}");
        }
        let dropped: Vec<usize> = scored.iter().filter(|e| e.1 < END_PERSISTENCE).map(|e| e.0).collect();
        assert!(dropped.iter().all(|&i| regions[i] != Region::Hands), "a fingertip dropped: {scored:?}");
        let bumps = dropped.iter().filter(|&&i| !matches!(regions[i], Region::Hands | Region::Feet | Region::Head)).count();
        assert!(bumps > 0, "no bump dropped: {scored:?}");
    }

    /// A registration right in the large, a little off the surface and a few rings off along it
    /// (as the network's of a template onto a scan): the fit lies on B, at the right places.
    #[test]
    fn a_registration_is_fitted_onto_the_surface() {
        let (a, b) = squashed_and_moved(1.15);
        let jitter = jittered_map(&a);
        let start: Vec<Point> = (0..a.points.len())
            .map(|i| {
                let (p, q) = (b.points[jitter[i]], b.points[i]);
                // Off the surface by 3 % of its distance from the centre, half-way towards the
                // jittered point.
                [0, 1, 2].map(|c| 1.03 * (0.5 * p[c] + 0.5 * q[c]))
            })
            .collect();
        let fitted = fit_onto(&a, &b, &start, &DeformOptions::default()).unwrap();
        let gap = |x: &[Point]| {
            let d = PointIndex::new(&b.points).nearest_dist_sq(x);
            d.iter().map(|d| d.sqrt()).sum::<f32>() / d.len() as f32
        };
        // The share of points whose nearest B vertex is their own.
        let home = |x: &[Point]| {
            PointIndex::new(&b.points).nearest_map(x).iter().enumerate().filter(|(i, j)| i == *j).count() as f64 / x.len() as f64
        };
        assert!(
            gap(&start) > 0.03 && gap(&fitted) < 0.6 * gap(&start),
            "the fit is {} off B's vertices, the start {}",
            gap(&fitted),
            gap(&start)
        );
        assert!(
            home(&start) < 0.3 && home(&fitted) > 0.8,
            "{} of the fitted points nearest their own vertex, {} before",
            home(&fitted),
            home(&start)
        );
        assert!(fit_onto(&a, &b, &start[1..], &DeformOptions::default()).is_err());
        let cloud = Mesh { faces: Vec::new(), ..b.clone() };
        assert!(fit_onto(&a, &cloud, &start, &DeformOptions::default()).is_err());
    }

    #[test]
    fn bad_input_is_refused() {
        let (a, b) = squashed_and_moved(1.0);
        let n = a.points.len();
        let (map, ones) = ((0..n).collect::<Vec<_>>(), vec![1.0; n]);
        let o = DeformOptions::default();
        assert!(deform_map(&a, &b, &map[1..], &ones, None, &[], &o).is_err());
        assert!(deform_map(&a, &b, &map, &ones[1..], None, &[], &o).is_err());
        assert!(deform_map(&a, &b, &vec![n; n], &ones, None, &[], &o).is_err());
        let cloud = Mesh { faces: Vec::new(), ..b.clone() };
        assert!(deform_map(&a, &cloud, &map, &ones, None, &[], &o).is_err());
    }

    #[test]
    fn the_nearest_rotation_of_a_rotation_is_itself() {
        let r = tm_geom::linalg::euler_xyz(&[0.3f64, -1.1, 2.0]);
        // A rotation scaled anisotropically on the right: s = R diag(3, 2, 0.5).
        let s: M3 = std::array::from_fn(|a| std::array::from_fn(|b| r[a][b] * [3.0, 2.0, 0.5][b]));
        let got = nearest_rotation(&s);
        for a in 0..3 {
            for b in 0..3 {
                assert!((got[a][b] - r[a][b]).abs() < 1e-9, "{got:?} vs {r:?}");
            }
        }
        // A reflection gives a proper rotation.
        let m: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        let got = nearest_rotation(&m);
        let det = dot(&got[0], &cross(&got[1], &got[2]));
        assert!((det - 1.0).abs() < 1e-9, "det {det}");
    }
}
