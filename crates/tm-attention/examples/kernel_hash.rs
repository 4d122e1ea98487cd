//! Prints a hash of the kernel's outputs, statistics and gradients over six shapes, so that two
//! builds can be checked for the same bits: `cargo run --release -p tm-attention --example kernel_hash [d_head]`.
use tm_attention::kernel::{self, AttentionShape};

fn main() {
    let d: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(16);
    let mut h: u64 = 0xcbf29ce484222325;
    for (i, &(nq, nk)) in [(70, 131), (200, 1000), (1000, 32), (32, 32), (3, 1), (9, 200)].iter().enumerate() {
        let s = AttentionShape { batch: 2, heads: 4, n_query: nq, n_key: nk, d_head: d };
        let w = s.width();
        let val = |n: usize, m: usize, c: f32| -> Vec<f32> { (0..n).map(|j| ((j * m + i) % 997) as f32 / c - 997.0 / (2.0 * c)).collect() };
        let (q, k, v, dout) =
            (val(2 * nq * w, 7919, 150.0), val(2 * nk * w, 104_729, 150.0), val(2 * nk * w, 31, 500.0), val(2 * nq * w, 17, 500.0));
        let la: Vec<f32> = (0..2 * nk).map(|j| -7.0 + ((j + i) % 13) as f32 / 5.0).collect();
        let mut out = vec![0.0; q.len()];
        let mut st = vec![0.0; kernel::STATS_PER_ROW * 2 * 4 * nq];
        let p = kernel::kernel_path(d);
        kernel::forward_on(p, s, &q, &k, &v, Some(&la), 0.25, &mut out, Some(&mut st));
        let g = kernel::backward_on(p, s, &q, &k, &v, Some(&la), 0.25, &out, &st, &dout);
        for x in out.iter().chain(&st).chain(&g.query).chain(&g.key).chain(&g.value) {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x100000001b3);
        }
    }
    println!("d {d} path {:?} hash {h:016x}", kernel::kernel_path(d));
}
