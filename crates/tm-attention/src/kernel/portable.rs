//! Plain-Rust surface attention for any machine and any head width: the same streaming
//! algorithm as the AVX-512 kernel, row by row.
use rayon::prelude::*;

use super::{for_each_head, BackwardInputs, ForwardInputs, SharedMut, STATS_PER_ROW};

/// Keys scored at a time per query row.
const KEY_TILE: usize = 256;
/// Query rows per parallel job.
const QUERY_BLOCK: usize = 64;

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// See [`super::forward`]. Jobs are (problem, head, query block); each writes its own rows'
/// head columns of `out` and its own `stats` entries (max, 1 / sum), natural units.
pub(super) fn forward(x: &ForwardInputs, out: &SharedMut, stats: Option<&SharedMut>) {
    let ForwardInputs { shape: s, q, k, v, log_areas, scale } = *x;
    let d = s.d_head;
    let blocks = s.n_query.div_ceil(QUERY_BLOCK);
    (0..s.batch * s.heads * blocks).into_par_iter().for_each(|job| {
        let (bh, block) = (job / blocks, job % blocks);
        let (b, h) = (bh / s.heads, bh % s.heads);
        let mut scores = vec![0.0f32; KEY_TILE];
        let mut acc = vec![0.0f32; d];
        for i in block * QUERY_BLOCK..((block + 1) * QUERY_BLOCK).min(s.n_query) {
            let qi = &q[s.row(s.n_query, b, i, h)..][..d];
            let (mut m, mut l) = (f32::NEG_INFINITY, 0.0f32);
            acc.fill(0.0);
            for j0 in (0..s.n_key).step_by(KEY_TILE) {
                let j1 = (j0 + KEY_TILE).min(s.n_key);
                let mut tile_max = f32::NEG_INFINITY;
                for (j, sc) in (j0..j1).zip(scores.iter_mut()) {
                    let bias = log_areas.map_or(0.0, |la| la[b * s.n_key + j]);
                    *sc = scale * dot(qi, &k[s.row(s.n_key, b, j, h)..][..d]) + bias;
                    tile_max = tile_max.max(*sc);
                }
                if tile_max > m {
                    let alpha = (m - tile_max).exp();
                    l *= alpha;
                    acc.iter_mut().for_each(|a| *a *= alpha);
                    m = tile_max;
                }
                for (j, &sc) in (j0..j1).zip(scores.iter()) {
                    let p = (sc - m).exp();
                    l += p;
                    let vj = &v[s.row(s.n_key, b, j, h)..][..d];
                    acc.iter_mut().zip(vj).for_each(|(a, &x)| *a += p * x);
                }
            }
            let inv = 1.0 / l;
            acc.iter_mut().for_each(|a| *a *= inv);
            // SAFETY: row i, head h belongs to this job alone.
            unsafe { out.write(s.row(s.n_query, b, i, h), &acc) };
            if let Some(stats) = stats {
                // SAFETY: the stats of row (b, h, i) belong to this job alone.
                unsafe { stats.write(STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i), &[m, inv]) };
            }
        }
    });
}

/// See [`super::backward`]. Jobs are (problem, head): each owns that head's columns of the
/// three gradients.
pub(super) fn backward(x: &BackwardInputs, dq_out: &SharedMut, dk_out: &SharedMut, dv_out: &SharedMut) {
    let s = x.fwd.shape;
    let d = s.d_head;
    for_each_head(s, |b, h| {
        let mut dq = vec![0.0f32; s.n_query * d];
        let mut dk = vec![0.0f32; s.n_key * d];
        let mut dv = vec![0.0f32; s.n_key * d];
        for i in 0..s.n_query {
            let ri = s.row(s.n_query, b, i, h);
            let (qi, doi) = (&x.fwd.q[ri..][..d], &x.d_out[ri..][..d]);
            let delta = dot(doi, &x.out[ri..][..d]);
            let st = STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i);
            let (m, inv) = (x.stats[st], x.stats[st + 1]);
            let dqi = &mut dq[i * d..][..d];
            for j in 0..s.n_key {
                let rj = s.row(s.n_key, b, j, h);
                let (kj, vj) = (&x.fwd.k[rj..][..d], &x.fwd.v[rj..][..d]);
                let bias = x.fwd.log_areas.map_or(0.0, |la| la[b * s.n_key + j]);
                let p = (x.fwd.scale * dot(qi, kj) + bias - m).exp() * inv;
                let ds = p * (dot(doi, vj) - delta) * x.fwd.scale;
                dv[j * d..][..d].iter_mut().zip(doi).for_each(|(g, &o)| *g += p * o);
                dk[j * d..][..d].iter_mut().zip(qi).for_each(|(g, &qq)| *g += ds * qq);
                dqi.iter_mut().zip(kj).for_each(|(g, &kk)| *g += ds * kk);
            }
        }
        for i in 0..s.n_query {
            // SAFETY: head h's columns of problem b belong to this job alone.
            unsafe { dq_out.write(s.row(s.n_query, b, i, h), &dq[i * d..][..d]) };
        }
        for j in 0..s.n_key {
            // SAFETY: as above.
            unsafe {
                dk_out.write(s.row(s.n_key, b, j, h), &dk[j * d..][..d]);
                dv_out.write(s.row(s.n_key, b, j, h), &dv[j * d..][..d]);
            }
        }
    });
}
