//! ZoomOut (Melzi et al. 2019): a point map A → B sharpened by alternating, in eigenbases of
//! growing size k, between the functional map it induces and the point map that functional
//! map induces.
//!
//! With `Φ_A` `[n_A, k]` (mass-orthonormal) and `Φ_B` `[n_B, k]`, a point map `T` gives the
//! functional map `C = Φ_Aᵀ M_A Φ_B[T]` (`[k, k]`, functions on B to functions on A); `C`
//! gives back `T(a) = argmin_b ‖(Φ_A C)_a − (Φ_B)_b‖`. Each round recovers `T` at size k and
//! recomputes `C` at size k + step.
use faer::linalg::solvers::SolveLstsq;
use faer::{Accum, Mat, MatRef, Par};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tm_geom::{Mesh, Point};

use crate::eigen::{eigenbasis, Eigenbasis};
use crate::{SpectralError, Surface};

/// Sizes of a ZoomOut run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ZoomOutOptions {
    /// Eigenfunctions the first functional map uses.
    pub k_start: usize,
    /// Eigenfunctions of the last round.
    pub k_end: usize,
    /// Eigenfunctions added per round.
    pub step: usize,
    /// Points of each shape the intermediate rounds use (farthest point samples; 0: all). The
    /// last round maps every point of A onto all of B.
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// Geodesic landmarks that rematch the grossly wrong untrusted points before ZoomOut
    /// ([`refine_disagreeing`], [`crate::landmarks`]; 0: none).
    #[serde(default = "default_landmarks")]
    pub landmarks: usize,
    /// After ZoomOut, fit A's surface onto B as rigidly as possible, its matched ends pulled onto
    /// B's, and take each fitted vertex's nearest B vertex ([`refine_disagreeing`],
    /// [`crate::deform`], [`crate::extremities`]; meshes with landmarks only).
    #[serde(default = "default_surface_fit")]
    pub surface_fit: bool,
}

/// Samples per shape of the intermediate rounds by default: past this, a round's cost
/// (`n_A · n_B · k`) no longer buys accuracy.
pub const DEFAULT_SAMPLES: usize = 3000;

fn default_samples() -> usize {
    DEFAULT_SAMPLES
}

fn default_landmarks() -> usize {
    crate::landmarks::DEFAULT_LANDMARKS
}

fn default_surface_fit() -> bool {
    true
}

impl Default for ZoomOutOptions {
    fn default() -> Self {
        ZoomOutOptions {
            k_start: 40,
            k_end: 100,
            step: 5,
            samples: DEFAULT_SAMPLES,
            landmarks: crate::landmarks::DEFAULT_LANDMARKS,
            surface_fit: true,
        }
    }
}

impl ZoomOutOptions {
    /// `k_end` eigenfunctions, starting from 40 (or fewer when `k_end` is small).
    pub fn up_to(k_end: usize) -> ZoomOutOptions {
        let k_end = k_end.max(2);
        ZoomOutOptions { k_start: 40.min(k_end), k_end, ..ZoomOutOptions::default() }
    }
}

/// The first `k` columns of an eigenbasis, `[n, k]`.
fn first(b: &Eigenbasis, k: usize) -> MatRef<'_, f64> {
    b.vectors.as_ref().subcols(0, k.min(b.k()))
}

/// `C = Φ_Aᵀ M_A Φ_B[T]`, `[k, k]`.
fn functional_map(a: &Eigenbasis, b: &Eigenbasis, map: &[usize], k: usize) -> Mat<f64> {
    let (pa, pb) = (first(a, k), first(b, k));
    let pulled = Mat::<f64>::from_fn(a.n(), pb.ncols(), |i, c| a.mass[i] * pb[(map[i], c)]);
    pa.transpose() * &pulled
}

/// The functional map from a map known on samples `rows` of A only (`map[s]` is the point of B
/// that `rows[s]` goes to): the least-squares `C` of `Φ_A[rows] C ≈ Φ_B[map]`, `[k, k]`.
fn sampled_functional_map(a: &Eigenbasis, b: &Eigenbasis, rows: &[usize], map: &[usize], k: usize) -> Mat<f64> {
    let (pa, pb) = (first(a, k), first(b, k));
    let lhs = Mat::<f64>::from_fn(rows.len(), pa.ncols(), |s, c| pa[(rows[s], c)]);
    let rhs = Mat::<f64>::from_fn(rows.len(), pb.ncols(), |s, c| pb[(map[s], c)]);
    lhs.qr().solve_lstsq(&rhs)
}

/// Rows `rows` of the first `k` columns of a basis, `[rows, k]`.
fn rows_of(b: &Eigenbasis, rows: &[usize], k: usize) -> Mat<f64> {
    let p = first(b, k);
    Mat::<f64>::from_fn(rows.len(), p.ncols(), |s, c| p[(rows[s], c)])
}

/// Rows of `x` per parallel job of [`nearest_rows`].
const X_TILE: usize = 64;
/// Rows of `y` per product of [`nearest_rows`]: a job's dot products `[Y_TILE, X_TILE]`
/// (256 KB) stay in the core's cache while they are scanned.
const Y_TILE: usize = 1024;

/// For every row of `x` `[n_x, k]`, the index of the nearest row of `y` `[n_y, k]` (the first
/// such row on ties; brute force in tiles through single-precision matrix products:
/// `‖x − y‖² = ‖y‖² − 2 x·y + ‖x‖²`).
pub fn nearest_rows(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Vec<usize> {
    let x32 = Mat::<f32>::from_fn(x.nrows(), x.ncols(), |i, c| x[(i, c)] as f32);
    let yt = Mat::<f32>::from_fn(y.ncols(), y.nrows(), |c, j| y[(j, c)] as f32);
    let y_sq: Vec<f32> = (0..yt.ncols()).map(|j| yt.col_as_slice(j).iter().map(|v| v * v).sum()).collect();
    let n_y = yt.ncols();
    let mut out = vec![0usize; x.nrows()];
    out.par_chunks_mut(X_TILE).enumerate().for_each(|(tile, out)| {
        let rows = out.len();
        let xb = x32.as_ref().subrows(tile * X_TILE, rows);
        // Transposed products, `[n_y tile, rows]`: each column holds one x row's dots, contiguous.
        let mut dots = Mat::<f32>::zeros(Y_TILE.min(n_y), rows);
        let mut best = vec![(f32::INFINITY, 0usize); rows];
        for j0 in (0..n_y).step_by(Y_TILE) {
            let cols = Y_TILE.min(n_y - j0);
            let yb = yt.as_ref().subcols(j0, cols);
            faer::linalg::matmul::matmul(dots.as_mut().subrows_mut(0, cols), Accum::Replace, yb.transpose(), xb.transpose(), 1.0, Par::Seq);
            for (r, best) in best.iter_mut().enumerate() {
                let (dist, j) = argmin_shifted(&y_sq[j0..j0 + cols], &dots.col_as_slice(r)[..cols]);
                if dist < best.0 {
                    *best = (dist, j0 + j);
                }
            }
        }
        out.iter_mut().zip(best).for_each(|(o, b)| *o = b.1);
    });
    out
}

/// The first index `j` with the least `y_sq[j] − 2 dots[j]`, and that value; `(∞, 0)` when no
/// value is below infinity. The same answer as a scan in order, on AVX2 eight lanes at a time.
fn argmin_shifted(y_sq: &[f32], dots: &[f32]) -> (f32, usize) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { argmin_shifted_avx2(y_sq, dots) };
    }
    argmin_shifted_lanes(y_sq, dots)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn argmin_shifted_avx2(y_sq: &[f32], dots: &[f32]) -> (f32, usize) {
    argmin_shifted_lanes(y_sq, dots)
}

/// [`argmin_shifted`] written for the compiler's vectoriser: each of 8 lanes keeps its own
/// first least value, then the lanes are merged (least value, then least index) and the tail
/// scanned in order.
#[inline(always)]
fn argmin_shifted_lanes(y_sq: &[f32], dots: &[f32]) -> (f32, usize) {
    const W: usize = 8;
    let n = y_sq.len().min(dots.len());
    let (mut value, mut index) = ([f32::INFINITY; W], [0u32; W]);
    for (c, (ys, ds)) in y_sq[..n].chunks_exact(W).zip(dots[..n].chunks_exact(W)).enumerate() {
        for l in 0..W {
            let d = ys[l] - 2.0 * ds[l];
            let better = d < value[l];
            value[l] = if better { d } else { value[l] };
            index[l] = if better { (c * W + l) as u32 } else { index[l] };
        }
    }
    let mut best = (f32::INFINITY, 0usize);
    for l in 0..W {
        let j = index[l] as usize;
        if value[l] < best.0 || (value[l] == best.0 && value[l] < f32::INFINITY && j < best.1) {
            best = (value[l], j);
        }
    }
    for j in n - n % W..n {
        let d = y_sq[j] - 2.0 * dots[j];
        if d < best.0 {
            best = (d, j);
        }
    }
    best
}

/// Refines a point map `map` (A → B, one index in B per point of A) with ZoomOut.
///
/// # Errors
/// A map of the wrong length or with an index outside B.
pub fn zoomout(a: &Eigenbasis, b: &Eigenbasis, map: &[usize], opts: &ZoomOutOptions) -> Result<Vec<usize>, SpectralError> {
    if map.len() != a.n() {
        return Err(SpectralError::Invalid(format!("a map of {} rows for a shape of {} points", map.len(), a.n())));
    }
    if let Some(&bad) = map.iter().find(|&&j| j >= b.n()) {
        return Err(SpectralError::Invalid(format!("map index {bad} outside a shape of {} points", b.n())));
    }
    let k_max = opts.k_end.min(a.k()).min(b.k());
    let mut k = opts.k_start.clamp(1, k_max);
    let step = opts.step.max(1);
    if opts.samples == 0 || (a.n() <= opts.samples && b.n() <= opts.samples) {
        let mut map = map.to_vec();
        loop {
            let c = functional_map(a, b, &map, k);
            let embedded = first(a, k) * &c;
            map = nearest_rows(embedded.as_ref(), first(b, k));
            if k >= k_max {
                return Ok(map);
            }
            k = (k + step).min(k_max);
        }
    }
    // Intermediate rounds between samples of both shapes drawn in proportion to their mass (so
    // uniform over the surface whatever the mesh's density), the last round from every point of
    // A to all of B.
    let sample = |basis: &Eigenbasis| -> Vec<usize> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x2000);
        let drawn = rand::seq::index::sample_weighted(&mut rng, basis.n(), |i| basis.mass[i].max(0.0), opts.samples.min(basis.n()));
        let mut rows = drawn.map(|d| d.into_vec()).unwrap_or_else(|_| (0..basis.n()).collect());
        if rows.len() < basis.k() {
            rows = (0..basis.n()).collect();
        }
        rows.sort_unstable();
        rows
    };
    let (rows_a, rows_b) = (sample(a), sample(b));
    let mut sampled: Vec<usize> = rows_a.iter().map(|&i| map[i]).collect();
    loop {
        let c = sampled_functional_map(a, b, &rows_a, &sampled, k);
        if k >= k_max {
            let embedded = first(a, k) * &c;
            return Ok(nearest_rows(embedded.as_ref(), first(b, k)));
        }
        let embedded = rows_of(a, &rows_a, k) * &c;
        sampled = nearest_rows(embedded.as_ref(), rows_of(b, &rows_b, k).as_ref()).into_iter().map(|j| rows_b[j]).collect();
        k = (k + step).min(k_max);
    }
}

/// A shape's eigenbasis: of its cotangent Laplacian when it has faces, of a point-cloud
/// Laplacian otherwise.
///
/// # Errors
/// As [`tm_geom::laplacian::laplacian`] and [`eigenbasis`].
pub fn shape_basis(points: &[Point], faces: &[[u32; 3]], k: usize) -> Result<Eigenbasis, SpectralError> {
    eigenbasis(&tm_geom::laplacian::laplacian(points, faces)?, k)
}

/// ZoomOut of a map between two shapes (meshes or clouds), eigenbases computed here on the
/// repaired meshes ([`crate::repair`]: a soup or repeated vertices are solved as the intact mesh).
///
/// # Errors
/// As [`shape_basis`] and [`zoomout`].
pub fn refine_map(a: &Mesh, b: &Mesh, map: &[usize], opts: &ZoomOutOptions) -> Result<Vec<usize>, SpectralError> {
    refine_disagreeing(a, b, map, None, opts)
}

/// A map of `na` rows into a shape of `nb` vertices (and flags of `na` rows).
fn check_map(na: usize, nb: usize, map: &[usize], flags: Option<&[bool]>) -> Result<(), SpectralError> {
    if map.len() != na || flags.is_some_and(|f| f.len() != na) {
        return Err(SpectralError::Invalid(format!("a map of {} rows for a shape of {na} vertices", map.len())));
    }
    if let Some(&j) = map.iter().find(|&&j| j >= nb) {
        return Err(SpectralError::Invalid(format!("a map onto vertex {j} of a shape of {nb}")));
    }
    Ok(())
}

/// Both shapes' eigenbases of `opts.k_end` functions, side by side.
fn bases(a: &Mesh, b: &Mesh, opts: &ZoomOutOptions) -> Result<(Eigenbasis, Eigenbasis), SpectralError> {
    let (ba, bb) = tm_geom::profile::time("eigenbases", || {
        rayon::join(|| shape_basis(&a.points, &a.faces, opts.k_end), || shape_basis(&b.points, &b.faces, opts.k_end))
    });
    Ok((ba?, bb?))
}

fn zoomout_rounds(ba: &Eigenbasis, bb: &Eigenbasis, map: &[usize], opts: &ZoomOutOptions) -> Result<Vec<usize>, SpectralError> {
    tm_geom::profile::time("ZoomOut rounds", || zoomout(ba, bb, map, opts))
}

/// What [`refine_disagreeing`] needs of two meshes alone, before any map: both repaired into
/// the refinement's frame and their eigenbases. Built ahead (while the network registers the
/// shapes, say), it makes [`SpectralPair::refine`] the rest of the work.
pub struct SpectralPair {
    /// Vertices of A and B as given.
    sizes: (usize, usize),
    repaired: crate::repair::Prepared,
    bases: (Eigenbasis, Eigenbasis),
    /// The eigenfunctions in each basis.
    k_end: usize,
}

impl SpectralPair {
    /// Repairs `a` and `b` and builds their eigenbases of `opts.k_end` functions.
    ///
    /// # Errors
    /// Faces naming vertices the shapes lack, or an eigenbasis that cannot be built.
    pub fn new(a: &Mesh, b: &Mesh, opts: &ZoomOutOptions) -> Result<SpectralPair, SpectralError> {
        tm_geom::mesh::check_faces(&a.faces, a.points.len())?;
        tm_geom::mesh::check_faces(&b.faces, b.points.len())?;
        let repaired = tm_geom::profile::time("mesh repair", || crate::repair::prepare(a, b));
        let bases = bases(&repaired.a.mesh, &repaired.b.mesh, opts)?;
        Ok(SpectralPair { sizes: (a.points.len(), b.points.len()), repaired, bases, k_end: opts.k_end })
    }

    /// Runs `work` (registering the shapes, say) on this thread while another builds the pair of
    /// `a` and `b` for `opts`, when given: the eigenbases need no map, so they take the cores
    /// `work` leaves idle.
    pub fn beside<T>(
        a: &Mesh,
        b: &Mesh,
        opts: Option<&ZoomOutOptions>,
        work: impl FnOnce() -> T,
    ) -> (T, Option<Result<SpectralPair, SpectralError>>) {
        let mut pair = None;
        let out = rayon::in_place_scope(|scope| {
            if let Some(opts) = opts {
                scope.spawn(|_| pair = Some(SpectralPair::new(a, b, opts)));
            }
            work()
        });
        (out, pair)
    }

    /// [`refine_disagreeing`] of the two meshes this pair was built from, with the same bits.
    ///
    /// # Errors
    /// As [`refine_disagreeing`]; options asking for another number of eigenfunctions than the
    /// pair was built with.
    pub fn refine(&self, map: &[usize], trusted: Option<&[bool]>, opts: &ZoomOutOptions) -> Result<Vec<usize>, SpectralError> {
        check_map(self.sizes.0, self.sizes.1, map, trusted)?;
        self.refine_checked(map, trusted, opts)
    }

    /// [`SpectralPair::refine`] of a map already checked against the pair's sizes.
    fn refine_checked(&self, map: &[usize], trusted: Option<&[bool]>, opts: &ZoomOutOptions) -> Result<Vec<usize>, SpectralError> {
        if opts.k_end != self.k_end {
            return Err(SpectralError::Invalid(format!("eigenbases of {} functions built, {} asked for", self.k_end, opts.k_end)));
        }
        let p = &self.repaired;
        let flags = trusted.map(|t| p.flags_in(t));
        Ok(p.map_out(&refine_disagreeing_on(&p.a.mesh, &p.b.mesh, &self.bases, &p.map_in(map), flags.as_deref(), opts)?))
    }
}

/// The refinement of a map of which only some rows are in doubt: `trusted` (`[n_A]`, where the
/// two registrations agree) rows keep their match unless the geodesic landmarks contradict it;
/// the others are first rematched by the landmarks where their match is grossly wrong
/// ([`crate::landmarks::rematch`], over `opts.samples` candidates of B), then take ZoomOut's
/// match where the landmarks do not find it worse ([`crate::landmarks::Rematch::settle`]).
/// With `opts.surface_fit`, A's surface is then fitted onto B from that map, every row alike,
/// its ends pulled onto the ends of B they match ([`crate::extremities::match_ends`]), the
/// landmarks and the ends barring matches they find grossly wrong ([`crate::deform::deform_map`]),
/// in [`crate::deform::FIT_PASSES`] passes, each from the last one's map.
/// Without `trusted`, ZoomOut of the whole map ([`refine_map`]). Everything runs on the
/// repaired meshes in a frame of body size ([`crate::repair`]), so the result does not depend
/// on the units or on duplicate and unused vertices.
///
/// # Errors
/// As [`refine_map`] and [`crate::landmarks::rematch`].
pub fn refine_disagreeing(
    a: &Mesh,
    b: &Mesh,
    map: &[usize],
    trusted: Option<&[bool]>,
    opts: &ZoomOutOptions,
) -> Result<Vec<usize>, SpectralError> {
    check_map(a.points.len(), b.points.len(), map, trusted)?;
    SpectralPair::new(a, b, opts)?.refine_checked(map, trusted, opts)
}

fn refine_disagreeing_on(
    a: &Mesh,
    b: &Mesh,
    (ba, bb): &(Eigenbasis, Eigenbasis),
    map: &[usize],
    trusted: Option<&[bool]>,
    opts: &ZoomOutOptions,
) -> Result<Vec<usize>, SpectralError> {
    let Some(trusted) = trusted else { return zoomout_rounds(ba, bb, map, opts) };
    // Each mesh's edge graph, built once for the landmarks, the ends and the fit.
    let surfaces = if a.faces.is_empty() || b.faces.is_empty() || opts.landmarks == 0 {
        None
    } else {
        let (sa, sb) = tm_geom::profile::time("geodesic graphs", || rayon::join(|| Surface::new(a), || Surface::new(b)));
        Some((sa?, sb?))
    };
    let start = tm_geom::profile::time("geodesic landmarks", || match &surfaces {
        Some((sa, sb)) => crate::landmarks::rematch_on(sa, sb, map, trusted, opts.landmarks, opts.samples),
        None => crate::landmarks::rematch(a, b, map, trusted, opts.landmarks, opts.samples),
    })?;
    let refined = zoomout_rounds(ba, bb, &start.map, opts)?;
    let settled = start.settle(&refined);
    match (&start.signatures, &surfaces) {
        // Without the landmarks' judgement a fit can pull a hand onto the thigh it touches.
        (Some(judge), Some((sa, sb))) if opts.surface_fit => {
            let weights = vec![1.0; settled.len()];
            let mut map = settled;
            for _ in 0..crate::deform::FIT_PASSES {
                let ends = tm_geom::profile::time("matched ends", || crate::extremities::match_ends_on(sa, sb, &map))?;
                map = tm_geom::profile::time("surface fit", || {
                    crate::deform::deform_map_on(sa, sb, &map, &weights, Some(judge), &ends, &crate::deform::DeformOptions::default())
                })?
                .1;
            }
            Ok(map)
        }
        _ => Ok(settled),
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rows_agrees_with_a_plain_search() {
        let x = Mat::<f64>::from_fn(700, 6, |i, c| ((i * 31 + c * 7) as f64 * 0.37).sin());
        let y = Mat::<f64>::from_fn(900, 6, |i, c| ((i * 17 + c * 11) as f64 * 0.53).cos());
        let got = nearest_rows(x.as_ref(), y.as_ref());
        for i in (0..700).step_by(37) {
            let d = |j: usize| (0..6).map(|c| (x[(i, c)] - y[(j, c)]).powi(2)).sum::<f64>();
            let best = (0..900).min_by(|&p, &q| d(p).total_cmp(&d(q))).unwrap();
            assert!((d(got[i]) - d(best)).abs() < 1e-5, "row {i}");
        }
    }

    #[test]
    fn nearest_rows_in_tiles_is_one_ordered_scan_of_one_product() {
        // Against one product over all of y and a scan in order: the same index for every row,
        // across tile and lane boundaries, and the first of duplicated rows.
        let (nx, ny, k) = (150, 2 * Y_TILE + 77, 40);
        let mut y = Mat::<f64>::from_fn(ny, k, |j, c| ((j * 13 + c * 5) as f64 * 0.71).sin());
        for (from, to) in [(3, 700), (3, Y_TILE + 5), (1030, 2 * Y_TILE + 70), (9, 10)] {
            for c in 0..k {
                y[(to, c)] = y[(from, c)];
            }
        }
        let x = Mat::<f64>::from_fn(nx, k, |i, c| match i {
            0 => y[(3, c)],
            1 => y[(1030, c)],
            2 => y[(9, c)],
            _ => ((i * 29 + c * 3) as f64 * 0.43).cos(),
        });
        let got = nearest_rows(x.as_ref(), y.as_ref());
        let x32 = Mat::<f32>::from_fn(nx, k, |i, c| x[(i, c)] as f32);
        let yt = Mat::<f32>::from_fn(k, ny, |c, j| y[(j, c)] as f32);
        let y_sq: Vec<f32> = (0..ny).map(|j| yt.col_as_slice(j).iter().map(|v| v * v).sum()).collect();
        let mut dots = Mat::<f32>::zeros(ny, nx);
        faer::linalg::matmul::matmul(dots.as_mut(), Accum::Replace, yt.transpose(), x32.transpose(), 1.0, Par::Seq);
        for i in 0..nx {
            let mut best = (f32::INFINITY, 0usize);
            for j in 0..ny {
                let d = y_sq[j] - 2.0 * dots[(j, i)];
                if d < best.0 {
                    best = (d, j);
                }
            }
            assert_eq!(got[i], best.1, "row {i}");
        }
        assert_eq!(&got[..3], &[3, 1030, 9]);
    }

    /// A squashed sphere (no symmetric eigenfunctions) and a rotated copy of it: the identity is
    /// the right map.
    fn squashed_and_turned() -> (Mesh, Mesh) {
        let sphere = tm_geom::fixtures::icosphere(3);
        let pts: Vec<Point> = sphere.points.iter().map(|p| [p[0] * 1.4, p[1] * 0.9, p[2] * 0.6]).collect();
        let rot = tm_geom::rigid::rotation(tm_geom::rigid::Axis::Y, 1.1);
        let moved = Mesh {
            points: pts.iter().map(|p| tm_geom::rigid::apply(&rot, p)).collect(),
            faces: sphere.faces.clone(),
            ..Default::default()
        };
        (Mesh { points: pts, faces: sphere.faces, ..Default::default() }, moved)
    }

    #[test]
    fn a_pair_built_ahead_refines_as_the_whole_call_and_refuses_other_sizes() {
        let (a, b) = squashed_and_turned();
        let opts = ZoomOutOptions { k_start: 6, k_end: 20, step: 2, surface_fit: false, ..ZoomOutOptions::default() };
        let map: Vec<usize> = (0..a.points.len()).map(|i| (i * 7) % b.points.len()).collect();
        let trusted: Vec<bool> = (0..map.len()).map(|i| i % 3 != 0).collect();
        let pair = SpectralPair::new(&a, &b, &opts).unwrap();
        for t in [None, Some(trusted.as_slice())] {
            assert_eq!(pair.refine(&map, t, &opts).unwrap(), refine_disagreeing(&a, &b, &map, t, &opts).unwrap());
        }
        assert!(pair.refine(&map[1..], None, &opts).is_err());
        assert!(pair.refine(&vec![b.points.len(); map.len()], None, &opts).is_err());
        assert!(pair.refine(&map, None, &ZoomOutOptions { k_end: 30, ..opts }).is_err());
    }

    #[test]
    fn a_scrambled_map_between_a_shape_and_itself_is_repaired() {
        // A map that is right only up to a few rings: ZoomOut brings most points home.
        let (a, moved) = squashed_and_turned();
        let pts = &a.points;
        let index = tm_geom::spatial::PointIndex::new(pts);
        // Noisy start: each point mapped to a random one of its 12 nearest neighbours.
        let start: Vec<usize> = pts.iter().enumerate().map(|(i, p)| index.k_nearest(p, 12)[(i * 7) % 12].0).collect();
        let right = |m: &[usize]| m.iter().enumerate().filter(|(i, &j)| *i == j).count() as f64 / m.len() as f64;
        let refined = refine_map(
            &a,
            &moved,
            &start,
            &ZoomOutOptions { k_start: 10, k_end: 40, step: 2, samples: 0, landmarks: 0, surface_fit: false },
        )
        .unwrap();
        assert!(right(&start) < 0.2, "{}", right(&start));
        assert!(right(&refined) > 0.8, "{} of the points mapped home after ZoomOut", right(&refined));
        // The intermediate rounds on a third of the points do nearly as well.
        let sampled = refine_map(
            &a,
            &moved,
            &start,
            &ZoomOutOptions { k_start: 10, k_end: 40, step: 2, samples: 200, landmarks: 0, surface_fit: false },
        )
        .unwrap();
        assert!(right(&sampled) > 0.75, "{} of the points mapped home after sampled ZoomOut", right(&sampled));
    }

    #[test]
    fn repeated_vertices_a_soup_and_other_units_refine_as_the_intact_mesh() {
        let (a, moved) = squashed_and_turned();
        let index = tm_geom::spatial::PointIndex::new(&a.points);
        let start: Vec<usize> = a.points.iter().enumerate().map(|(i, p)| index.k_nearest(p, 12)[(i * 7) % 12].0).collect();
        let opts = ZoomOutOptions { k_start: 10, k_end: 30, step: 2, samples: 0, landmarks: 0, surface_fit: false };
        let intact = refine_map(&a, &moved, &start, &opts).unwrap();
        // B in millimetres with every vertex repeated after it (the copies in no face).
        let mut doubled = Mesh { points: moved.points.iter().map(|p| p.map(|c| c * 1000.0)).collect(), ..moved.clone() };
        doubled.points.extend(doubled.points.clone());
        let got = refine_map(&a, &doubled, &start, &opts).unwrap();
        let same = got.iter().zip(&intact).filter(|(g, i)| g == i).count() as f64 / intact.len() as f64;
        assert!(same > 0.97, "{same} of the rows as on the intact mesh");
        // A as a triangle soup: each of its vertices still gets the intact mesh's match.
        let soup = Mesh {
            points: a.faces.iter().flat_map(|f| f.map(|v| a.points[v as usize])).collect(),
            faces: (0..a.faces.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect(),
            ..Default::default()
        };
        let corner: Vec<usize> = a.faces.iter().flat_map(|f| f.map(|v| v as usize)).collect();
        let soup_start: Vec<usize> = corner.iter().map(|&v| start[v]).collect();
        let got = refine_map(&soup, &moved, &soup_start, &opts).unwrap();
        let same = got.iter().zip(&corner).filter(|(g, &v)| **g == intact[v]).count() as f64 / got.len() as f64;
        assert!(same > 0.97, "{same} of the soup's corners as on the intact mesh");
    }

    #[test]
    fn only_untrusted_rows_move_and_a_swapped_end_comes_home() {
        // Half the rows trusted and right, the other half noisy, and the +x end swapped onto the
        // −x end (untrusted).
        let (a, moved) = squashed_and_turned();
        let pts = &a.points;
        let index = tm_geom::spatial::PointIndex::new(pts);
        let end = |i: usize| pts[i][0] > 1.0;
        let start: Vec<usize> = (0..pts.len())
            .map(|i| {
                let p = pts[i];
                if end(i) {
                    index.nearest(&[-p[0], p[1], p[2]]).0
                } else if i % 2 == 0 {
                    i
                } else {
                    index.k_nearest(&p, 12)[(i * 7) % 12].0
                }
            })
            .collect();
        let trusted: Vec<bool> = (0..pts.len()).map(|i| !end(i) && i % 2 == 0).collect();
        let ends: Vec<usize> = (0..pts.len()).filter(|&i| end(i)).collect();
        let home = |m: &[usize]| {
            ends.iter().filter(|&&i| tm_geom::mesh::dist_sq(&pts[m[i]], &pts[i]) < 0.2f32.powi(2)).count() as f64 / ends.len() as f64
        };
        let opts = ZoomOutOptions { k_start: 10, k_end: 40, step: 2, samples: 0, landmarks: 32, surface_fit: false };
        let got = refine_disagreeing(&a, &moved, &start, Some(&trusted), &opts).unwrap();
        assert!((0..pts.len()).all(|i| !trusted[i] || got[i] == start[i]), "a trusted row moved");
        let untrusted_right =
            (0..pts.len()).filter(|&i| !trusted[i] && got[i] == i).count() as f64 / trusted.iter().filter(|t| !**t).count() as f64;
        assert!(untrusted_right > 0.6, "{untrusted_right} of the untrusted rows mapped home");
        assert!(home(&start) == 0.0 && home(&got) > 0.9, "{} of the swapped end came home", home(&got));
        // The surface fit may move every row, and keeps them home.
        let fitted = refine_disagreeing(&a, &moved, &start, Some(&trusted), &ZoomOutOptions { surface_fit: true, ..opts }).unwrap();
        let right = |m: &[usize]| m.iter().enumerate().filter(|(i, j)| i == *j).count() as f64 / m.len() as f64;
        assert!(right(&fitted) >= right(&got) - 0.01, "{} of the rows home after the fit, {} before", right(&fitted), right(&got));
        assert!(home(&fitted) > 0.9, "{} of the swapped end home after the fit", home(&fitted));
        // Without a mask it is ZoomOut of the whole map.
        assert_eq!(refine_disagreeing(&a, &moved, &start, None, &opts).unwrap(), refine_map(&a, &moved, &start, &opts).unwrap());
    }
}
