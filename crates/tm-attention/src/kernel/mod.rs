//! Surface attention on `f32` slices: per head, `softmax(scale · Q Kᵀ + log a_j) V`, streamed over
//! key tiles with an online (running max / running sum) softmax, so no `[n_query, n_key]` buffer
//! is ever allocated: memory is O(n · d).
//!
//! # Layout
//! - `query` `[batch, n_query, heads · d_head]`, `key` and `value` `[batch, n_key, heads · d_head]`:
//!   the rows the linear projections produce, heads side by side (no transposes, no copies);
//! - `log_areas` `[batch, n_key]`: the key-only bias, shared by every head and query;
//! - output like `query`; per softmax row, its statistics `[batch, heads, n_query, 2]` (the score
//!   the row's exponentials are taken from, its maximum or, in the fused kernel, a running maximum
//!   at most 8 below it, and the reciprocal of its sum of exponentials, in the kernel's own base-2
//!   score units),
//!   kept by the forward pass for the backward pass, which recomputes the probabilities tile by
//!   tile (FlashAttention-2 style) bit for bit as the forward pass had them.
//!
//! Three implementations with one contract: the fused SIMD kernel ([`fused`]) for heads of up to
//! 64 channels (rows of one, two or four 16-lane vectors, zero-padded: the paper's 64 / 4 = 16 is
//! one vector), compiled for AVX-512 and for AVX2 + FMA with the same bits, and a portable one
//! for every other machine and for wider heads.
//! The fastest this CPU runs is chosen at run time; `TRANSMATCH_KERNEL=avx512|avx2|portable`
//! forces one ([`kernel_path`]). All are parallel (rayon) over batch × heads (× query blocks in
//! the forward pass). On CPUs with AVX-512 BF16, `TRANSMATCH_KERNEL=avx512-bf16` asks for
//! inference passes whose value products run in bf16 ([`KernelPath::Avx512Bf16`]; not the same
//! bits, never the default), and on CPUs with AMX tiles `TRANSMATCH_KERNEL=amx` the same products
//! on the tiles ([`KernelPath::Amx`]).
use std::sync::OnceLock;

use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
mod amx;
#[cfg(target_arch = "x86_64")]
mod fused;
mod portable;
#[cfg(target_arch = "x86_64")]
mod simd;

/// Sizes of one surface-attention call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionShape {
    /// Independent problems (clouds).
    pub batch: usize,
    /// Heads per problem.
    pub heads: usize,
    /// Query rows per problem.
    pub n_query: usize,
    /// Key (and value) rows per problem.
    pub n_key: usize,
    /// Width of one head.
    pub d_head: usize,
}

impl AttentionShape {
    /// Width of a row, `heads · d_head`.
    pub fn width(&self) -> usize {
        self.heads * self.d_head
    }

    /// Multiply-adds of the two products, counted as 2 FLOP each: `4 · b · h · n_q · n_k · d`.
    pub fn forward_flops(&self) -> f64 {
        4.0 * (self.batch * self.heads) as f64 * self.n_query as f64 * self.n_key as f64 * self.d_head as f64
    }

    /// The five products of the backward pass (scores recomputed, dP, dV, dQ, dK).
    pub fn backward_flops(&self) -> f64 {
        2.5 * self.forward_flops()
    }

    fn check(&self, q: &[f32], k: &[f32], v: &[f32], log_areas: Option<&[f32]>) {
        let w = self.width();
        assert_eq!(q.len(), self.batch * self.n_query * w, "surface attention: query length");
        assert_eq!(k.len(), self.batch * self.n_key * w, "surface attention: key length");
        assert_eq!(v.len(), self.batch * self.n_key * w, "surface attention: value length");
        if let Some(la) = log_areas {
            assert_eq!(la.len(), self.batch * self.n_key, "surface attention: log-area length");
        }
    }

    /// Offset of row `i` of problem `b`, head `h`, in a `[batch, n, width]` buffer.
    #[inline]
    fn row(&self, n: usize, b: usize, i: usize, h: usize) -> usize {
        (b * n + i) * self.width() + h * self.d_head
    }
}

/// Gradients of a surface-attention call, each in the layout of its input.
#[derive(Debug, Clone)]
pub struct AttentionGradients {
    /// `[batch, n_query, width]`
    pub query: Vec<f32>,
    /// `[batch, n_key, width]`
    pub key: Vec<f32>,
    /// `[batch, n_key, width]`
    pub value: Vec<f32>,
}

/// An implementation of [`forward`] and [`backward`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelPath {
    /// The fused kernel on AVX-512F (`d_head` 1 to 64).
    Avx512,
    /// The fused kernel on AVX2 + FMA (`d_head` 1 to 64), bit for bit the AVX-512 results.
    Avx2,
    /// Plain Rust, any machine, any width.
    Portable,
    /// The AVX-512 kernel with the forward pass's value products in bf16 (`vdpbf16ps`: the
    /// probabilities and values rounded to bf16, the sums in f32), on CPUs with AVX-512 BF16.
    /// Never chosen by itself: [`KERNEL_ENV`]`=avx512-bf16` asks for it. Forward passes that keep
    /// statistics for a backward pass, and the backward pass, are those of [`KernelPath::Avx512`].
    Avx512Bf16,
    /// [`KernelPath::Avx512Bf16`] with the value products on AMX tiles (`tdpbf16ps`: 16 rows ×
    /// 32 keys × 16 channels an instruction), on CPUs with `amx_tile` and `amx_bf16` whose OS
    /// grants the tiles (Linux). The same roundings to bf16; the f32 sums in another order. Never
    /// chosen by itself: [`KERNEL_ENV`]`=amx` asks for it; statistics passes and the backward
    /// pass are those of [`KernelPath::Avx512`].
    Amx,
}

/// The environment variable that forces a [`KernelPath`]: `avx512`, `avx2`, `portable`,
/// `avx512-bf16` or `amx`.
pub const KERNEL_ENV: &str = "TRANSMATCH_KERNEL";

impl KernelPath {
    /// Every f32 path, fastest first: the one this CPU runs first is the default.
    pub const ALL: [KernelPath; 3] = [KernelPath::Avx512, KernelPath::Avx2, KernelPath::Portable];
    /// Every path [`KERNEL_ENV`] can ask for.
    pub const FORCEABLE: [KernelPath; 5] =
        [KernelPath::Avx512, KernelPath::Avx2, KernelPath::Portable, KernelPath::Avx512Bf16, KernelPath::Amx];

    /// The name [`KERNEL_ENV`] takes.
    pub fn name(self) -> &'static str {
        match self {
            KernelPath::Avx512 => "avx512",
            KernelPath::Avx2 => "avx2",
            KernelPath::Portable => "portable",
            KernelPath::Avx512Bf16 => "avx512-bf16",
            KernelPath::Amx => "amx",
        }
    }

    /// Whether this CPU can run the path for heads of `d_head` channels.
    pub fn runs_here(self, d_head: usize) -> bool {
        match self {
            KernelPath::Portable => true,
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => (1..=fused::MAX_D).contains(&d_head) && std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512Bf16 => KernelPath::Avx512.runs_here(d_head) && std::arch::is_x86_feature_detected!("avx512bf16"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Amx => KernelPath::Avx512Bf16.runs_here(d_head) && amx::available(),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => {
                (1..=fused::MAX_D).contains(&d_head)
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fused kernel's instruction set, `None` for the portable path.
    #[cfg(target_arch = "x86_64")]
    fn isa(self) -> Option<fused::Isa> {
        match self {
            KernelPath::Avx512 | KernelPath::Avx512Bf16 | KernelPath::Amx => Some(fused::Isa::Avx512),
            KernelPath::Avx2 => Some(fused::Isa::Avx2),
            KernelPath::Portable => None,
        }
    }
}

/// The path [`KERNEL_ENV`] asks for (read once); `None` when unset. An unknown name, or a path
/// this CPU lacks, is reported once on stderr and the fastest path is used instead.
fn forced_path() -> Option<KernelPath> {
    static FORCED: OnceLock<Option<KernelPath>> = OnceLock::new();
    *FORCED.get_or_init(|| {
        let name = std::env::var(KERNEL_ENV).ok()?;
        let Some(path) = KernelPath::FORCEABLE.into_iter().find(|p| p.name() == name.trim().to_ascii_lowercase()) else {
            let names: Vec<&str> = KernelPath::FORCEABLE.iter().map(|p| p.name()).collect();
            eprintln!("warning: {KERNEL_ENV}={name:?} is not a kernel ({}); using the fastest this CPU runs", names.join(", "));
            return None;
        };
        if path != KernelPath::Portable && !path.runs_here(16) {
            eprintln!("warning: {KERNEL_ENV}={name}: this CPU cannot run it; using the fastest it runs");
            return None;
        }
        Some(path)
    })
}

/// The implementation used here for heads of `d_head`: the one [`KERNEL_ENV`] forces where it
/// runs them, else the fastest this CPU runs.
pub fn kernel_path(d_head: usize) -> KernelPath {
    if let Some(path) = forced_path().filter(|p| p.runs_here(d_head)) {
        return path;
    }
    KernelPath::ALL.into_iter().find(|p| p.runs_here(d_head)).unwrap_or(KernelPath::Portable)
}

/// Floats of softmax statistics per query row (see [`forward`]).
pub const STATS_PER_ROW: usize = 2;

/// `out = softmax(scale · Q Kᵀ + log a) V` per head; `stats` (when given) receives each row's
/// softmax statistics `[batch, heads, n_query, 2]` for [`backward`] (read them with
/// [`log_sum_exp`]). On [`kernel_path`]`(d_head)`.
///
/// # Panics
/// When a slice length does not match `shape` (a caller bug, not an input error).
#[allow(clippy::too_many_arguments)]
pub fn forward(
    shape: AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    log_areas: Option<&[f32]>,
    scale: f32,
    out: &mut [f32],
    stats: Option<&mut [f32]>,
) {
    forward_on(kernel_path(shape.d_head), shape, q, k, v, log_areas, scale, out, stats)
}

/// [`forward`] on a given path (tests and benchmarks compare them).
///
/// # Panics
/// When a slice length does not match `shape`, or `path` cannot run here
/// ([`KernelPath::runs_here`]).
#[allow(clippy::too_many_arguments)]
pub fn forward_on(
    path: KernelPath,
    shape: AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    log_areas: Option<&[f32]>,
    scale: f32,
    out: &mut [f32],
    stats: Option<&mut [f32]>,
) {
    shape.check(q, k, v, log_areas);
    assert!(path.runs_here(shape.d_head), "surface attention: the {} kernel cannot run here for heads of {}", path.name(), shape.d_head);
    assert_eq!(out.len(), q.len(), "surface attention: output length");
    if let Some(st) = &stats {
        assert_eq!(st.len(), STATS_PER_ROW * shape.batch * shape.heads * shape.n_query, "surface attention: stats length");
    }
    if shape.n_query == 0 || shape.batch == 0 {
        return;
    }
    if shape.n_key == 0 {
        out.fill(0.0);
        if let Some(st) = stats {
            st.fill(0.0);
        }
        return;
    }
    let out = SharedMut::new(out);
    let stats = stats.map(SharedMut::new);
    let inputs = ForwardInputs { shape, q, k, v, log_areas, scale };
    // The bf16 products are for inference: a pass whose statistics a backward pass will read
    // (training) runs in f32, so that its gradients are those of the outputs it computed.
    #[cfg(target_arch = "x86_64")]
    if path == KernelPath::Avx512Bf16 && stats.is_none() {
        // SAFETY: `runs_here` checked AVX-512 BF16 and the head width.
        return unsafe { fused::forward_bf16(&inputs, &out) };
    }
    #[cfg(target_arch = "x86_64")]
    if path == KernelPath::Amx && stats.is_none() {
        // SAFETY: `runs_here` checked AMX, AVX-512 BF16, the tiles' permission and the head width.
        return unsafe { fused::forward_amx::<amx::Hardware>(&inputs, &out) };
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(isa) = path.isa() {
        // SAFETY: `runs_here` checked the instruction set and the head width.
        return unsafe { fused::forward(isa, &inputs, &out, stats.as_ref()) };
    }
    portable::forward(&inputs, &out, stats.as_ref())
}

/// Gradients of [`forward`] with respect to `q`, `k` and `v`, given the forward output `out`, its
/// `stats` and the output gradient `d_out`. The log areas are constants (no gradient). On
/// [`kernel_path`]`(d_head)`, as the forward pass that left `stats`.
///
/// # Panics
/// When a slice length does not match `shape`.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    shape: AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    log_areas: Option<&[f32]>,
    scale: f32,
    out: &[f32],
    stats: &[f32],
    d_out: &[f32],
) -> AttentionGradients {
    backward_on(kernel_path(shape.d_head), shape, q, k, v, log_areas, scale, out, stats, d_out)
}

/// [`backward`] on a given path; `stats` must come from [`forward_on`] the same path.
///
/// # Panics
/// As [`forward_on`].
#[allow(clippy::too_many_arguments)]
pub fn backward_on(
    path: KernelPath,
    shape: AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    log_areas: Option<&[f32]>,
    scale: f32,
    out: &[f32],
    stats: &[f32],
    d_out: &[f32],
) -> AttentionGradients {
    shape.check(q, k, v, log_areas);
    assert!(path.runs_here(shape.d_head), "surface attention: the {} kernel cannot run here for heads of {}", path.name(), shape.d_head);
    assert_eq!(out.len(), q.len(), "surface attention: output length");
    assert_eq!(d_out.len(), q.len(), "surface attention: output-gradient length");
    assert_eq!(stats.len(), STATS_PER_ROW * shape.batch * shape.heads * shape.n_query, "surface attention: stats length");
    let mut grads = AttentionGradients { query: vec![0.0; q.len()], key: vec![0.0; k.len()], value: vec![0.0; v.len()] };
    if shape.n_query == 0 || shape.n_key == 0 || shape.batch == 0 {
        return grads;
    }
    {
        let dq = SharedMut::new(&mut grads.query);
        let dk = SharedMut::new(&mut grads.key);
        let dv = SharedMut::new(&mut grads.value);
        let inputs = BackwardInputs { fwd: ForwardInputs { shape, q, k, v, log_areas, scale }, out, stats, d_out };
        #[cfg(target_arch = "x86_64")]
        if let Some(isa) = path.isa() {
            // SAFETY: `runs_here` checked the instruction set and the head width.
            unsafe { fused::backward(isa, &inputs, &dq, &dk, &dv) };
            return grads;
        }
        portable::backward(&inputs, &dq, &dk, &dv);
    }
    grads
}

/// The natural log-sum-exp of each softmax row, `[batch, heads, n_query]`, from the `stats` that
/// [`forward_on`] `path` left (the fused kernel keeps them in base 2).
pub fn log_sum_exp(path: KernelPath, stats: &[f32]) -> Vec<f32> {
    let base2 = path != KernelPath::Portable;
    stats
        .chunks_exact(STATS_PER_ROW)
        .map(|st| if base2 { (st[0] - st[1].log2()) * std::f32::consts::LN_2 } else { st[0] - st[1].ln() })
        .collect()
}

/// What a forward pass reads.
#[derive(Clone, Copy)]
struct ForwardInputs<'a> {
    shape: AttentionShape,
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    log_areas: Option<&'a [f32]>,
    scale: f32,
}

/// Everything the backward pass reads.
struct BackwardInputs<'a> {
    fwd: ForwardInputs<'a>,
    out: &'a [f32],
    stats: &'a [f32],
    d_out: &'a [f32],
}

/// A buffer that parallel jobs write in disjoint places (one head's columns of some rows each).
struct SharedMut {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: jobs only write disjoint index ranges (see each caller), so sharing the pointer is sound.
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

impl SharedMut {
    fn new(slice: &mut [f32]) -> Self {
        SharedMut { ptr: slice.as_mut_ptr(), len: slice.len() }
    }

    /// Writes `values` at `offset`.
    ///
    /// # Safety
    /// No other job may touch `offset .. offset + values.len()` during the parallel section.
    #[inline]
    unsafe fn write(&self, offset: usize, values: &[f32]) {
        assert!(offset + values.len() <= self.len, "surface attention: write out of bounds");
        // SAFETY: bounds checked above; exclusivity promised by the caller.
        unsafe { std::ptr::copy_nonoverlapping(values.as_ptr(), self.ptr.add(offset), values.len()) }
    }
}

/// This machine's measured f32 FMA throughput over all rayon threads with the vectors of `path`,
/// GFLOP/s: the peak the kernel's figures are compared with. `None` for the portable path or
/// a path this CPU cannot run.
pub fn fma_peak_gflops(path: KernelPath) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    if let Some(isa) = path.isa().filter(|_| path.runs_here(16)) {
        const ITERS: usize = 20_000_000;
        let threads = rayon::current_num_threads();
        // SAFETY: `runs_here` checked the instruction set.
        let run = || (0..threads).into_par_iter().map(|_| unsafe { fused::fma_chains_on(isa, ITERS) }).sum::<f32>();
        std::hint::black_box(run()); // warm-up: clocks and thread pool
        let flop = (threads * ITERS * fused::fma_round_flop(isa)) as f64;
        // Best of several short runs: a shared VM's neighbours only ever slow a run down.
        let best = (0..7)
            .map(|_| {
                let start = std::time::Instant::now();
                std::hint::black_box(run());
                start.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        return Some(flop / best / 1e9);
    }
    let _ = path;
    None
}

/// Runs `job(b, h)` for every problem and head in parallel.
fn for_each_head(shape: AttentionShape, job: impl Fn(usize, usize) + Sync + Send) {
    (0..shape.batch * shape.heads).into_par_iter().for_each(|bh| job(bh / shape.heads, bh % shape.heads));
}

#[cfg(test)]
mod tests;
