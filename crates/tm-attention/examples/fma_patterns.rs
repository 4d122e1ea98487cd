//! The FMA throughput of the fused kernel's load patterns on AVX-512, next to the register-only
//! peak, all threads, best of 5: what its products could reach on this CPU if nothing else ran.
//! `cargo run --release -p tm-attention --example fma_patterns`.
//!
//! - `registers`: 16 independent FMA chains on registers (the peak the kernel is measured by).
//! - `score products`: per step four 16-key vectors loaded and four query values broadcast, 16
//!   FMAs (a 4-row × 64-key score block).
//! - `value products`: per step one 16-channel value row loaded and 16 probabilities broadcast
//!   from 16 rows, 16 FMAs (a 16-row group's value products).
//! - `one vector load per FMA`: each FMA reads a whole vector from L1.
#[cfg(target_arch = "x86_64")]
// Register-blocked loops read clearest with explicit indices, as in the kernel.
#[allow(clippy::needless_range_loop)]
mod patterns {
    use core::arch::x86_64::*;
    use rayon::prelude::*;

    const STEPS: usize = 20_000_000;
    /// FLOP of one step: 16 FMAs of 16 lanes.
    const STEP_FLOP: usize = 16 * 16 * 2;
    /// Floats in the buffer the patterns read (every offset they take is below it).
    const BUF: usize = 4096;

    #[target_feature(enable = "avx512f")]
    fn sum(a: [__m512; 16]) -> f32 {
        _mm512_reduce_add_ps(a.into_iter().fold(_mm512_setzero_ps(), |s, x| _mm512_add_ps(s, x)))
    }

    #[target_feature(enable = "avx512f")]
    fn registers() -> f32 {
        let mut a = [_mm512_setzero_ps(); 16];
        let (x, y) = (_mm512_set1_ps(0.999), _mm512_set1_ps(0.001));
        for _ in 0..STEPS {
            for c in 0..16 {
                a[c] = _mm512_fmadd_ps(a[c], x, y);
            }
        }
        sum(a)
    }

    #[target_feature(enable = "avx512f")]
    fn score_products(buf: &[f32]) -> f32 {
        let mut a = [_mm512_setzero_ps(); 16];
        let mut d = 0;
        for _ in 0..STEPS {
            // SAFETY: d · 80 + 64 <= 16 · 80 <= BUF.
            let k: [__m512; 4] = core::array::from_fn(|c| unsafe { _mm512_loadu_ps(buf.as_ptr().add(d * 80 + c * 16)) });
            for r in 0..4 {
                // SAFETY: r · 16 + d < 64.
                let q = _mm512_set1_ps(unsafe { *buf.get_unchecked(r * 16 + d) });
                for c in 0..4 {
                    a[r * 4 + c] = _mm512_fmadd_ps(q, k[c], a[r * 4 + c]);
                }
            }
            d = (d + 1) % 16;
        }
        sum(a)
    }

    #[target_feature(enable = "avx512f")]
    fn value_products(buf: &[f32]) -> f32 {
        let mut a = [_mm512_setzero_ps(); 16];
        let mut j = 0;
        for _ in 0..STEPS {
            // SAFETY: j · 16 + 16 <= 64 · 16 <= BUF.
            let v = unsafe { _mm512_loadu_ps(buf.as_ptr().add(j * 16)) };
            for r in 0..16 {
                // SAFETY: r · 64 + j < 1024.
                a[r] = _mm512_fmadd_ps(_mm512_set1_ps(unsafe { *buf.get_unchecked(r * 64 + j) }), v, a[r]);
            }
            j = (j + 1) % 64;
        }
        sum(a)
    }

    #[target_feature(enable = "avx512f")]
    fn vector_loads(buf: &[f32]) -> f32 {
        let mut a = [_mm512_setzero_ps(); 16];
        let v = _mm512_set1_ps(0.001);
        let mut off = 0;
        for _ in 0..STEPS {
            for c in 0..16 {
                // SAFETY: off + c · 16 + 16 <= 2048 <= BUF.
                a[c] = _mm512_fmadd_ps(unsafe { _mm512_loadu_ps(buf.as_ptr().add(off + c * 16)) }, v, a[c]);
            }
            off = (off + 256) % 2048;
        }
        sum(a)
    }

    /// GFLOP/s of `f` on every rayon thread at once, best of 5.
    fn gflops(f: &(dyn Fn() -> f32 + Sync)) -> f64 {
        let threads = rayon::current_num_threads();
        let best = (0..5)
            .map(|_| {
                let t = std::time::Instant::now();
                std::hint::black_box((0..threads).into_par_iter().map(|_| f()).sum::<f32>());
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        (threads * STEPS * STEP_FLOP) as f64 / best / 1e9
    }

    pub fn run() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            println!("no AVX-512 on this CPU: nothing to measure");
            return;
        }
        let buf: Vec<f32> = (0..BUF).map(|i| (i % 7) as f32 * 1e-3).collect();
        // SAFETY (each closure): AVX-512F was detected above.
        let peak = gflops(&|| unsafe { registers() });
        println!("{} threads, AVX-512", rayon::current_num_threads());
        println!("registers                {peak:>6.0} GFLOP/s");
        for (name, g) in [
            ("score products", gflops(&|| unsafe { score_products(&buf) })),
            ("value products", gflops(&|| unsafe { value_products(&buf) })),
            ("one vector load per FMA", gflops(&|| unsafe { vector_loads(&buf) })),
        ] {
            println!("{name:<24} {g:>6.0} GFLOP/s ({:.0} % of the registers' figure)", 100.0 * g / peak);
        }
    }
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    patterns::run();
    #[cfg(not(target_arch = "x86_64"))]
    println!("the fused kernel's patterns are x86-64 only");
}
