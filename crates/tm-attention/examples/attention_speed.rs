//! Times the fused kernel (best of 10) on `n` points, heads of `d_head` channels at width 64:
//! `cargo run --release -p tm-attention --example attention_speed [n] [d_head]`.
use std::time::Instant;
use tm_attention::kernel::{self, AttentionShape};

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(6890);
    let d_head: usize = std::env::args().nth(2).and_then(|a| a.parse().ok()).unwrap_or(16);
    let heads = (64 / d_head).max(1);
    let s = AttentionShape { batch: 1, heads, n_query: n, n_key: n, d_head };
    let w = s.width();
    let q: Vec<f32> = (0..n * w).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
    let k: Vec<f32> = (0..n * w).map(|i| ((i * 104729) % 1000) as f32 / 500.0 - 1.0).collect();
    let v = q.clone();
    let la: Vec<f32> = (0..n).map(|i| -7.0 + (i % 13) as f32 / 13.0).collect();
    let mut out = vec![0.0; n * w];
    let mut lse = vec![0.0; kernel::STATS_PER_ROW * heads * n];
    let path = kernel::kernel_path(d_head);
    println!("path {path:?}, {heads} heads of {d_head}, FMA peak {:?} GFLOP/s", kernel::fma_peak_gflops(path));
    let (mut best_f, mut best_b, mut best_i) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for _ in 0..10 {
        let t = Instant::now();
        kernel::forward(s, &q, &k, &v, Some(&la), 0.25, &mut out, None);
        best_i = best_i.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        kernel::forward(s, &q, &k, &v, Some(&la), 0.25, &mut out, Some(&mut lse));
        let f = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let g = kernel::backward(s, &q, &k, &v, Some(&la), 0.25, &out, &lse, &v);
        let bw = t.elapsed().as_secs_f64();
        std::hint::black_box(g);
        (best_f, best_b) = (best_f.min(f), best_b.min(bw));
    }
    println!(
        "n {n}, best of 10: forward {:.4} s ({:.1} GFLOP/s), without statistics (inference) {:.4} s ({:.1} GFLOP/s), backward {:.4} s ({:.1} GFLOP/s)",
        best_f,
        s.forward_flops() / best_f / 1e9,
        best_i,
        s.forward_flops() / best_i / 1e9,
        best_b,
        s.backward_flops() / best_b / 1e9
    );
}
