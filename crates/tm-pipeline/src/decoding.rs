//! How the network decodes a source: exactly, or for large sources in independent chunks or
//! against a fixed set of anchor points (docs/method.md, "Large clouds").
use burn::prelude::*;
use rand::SeedableRng;
use tm_geom::Point;
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor, tensor_to_points};
use tm_model::{SelfKeys, TransMatch};

/// Sources up to this many points are decoded exactly by default; larger ones as
/// [`RegistrarOptions::decoding`] says (docs/method.md, "Large clouds").
pub const DEFAULT_EXACT_UP_TO: usize = 4096;
/// Largest chunk of [`Decoding::Chunked`] by default (the authors' 10 000).
pub const DEFAULT_CHUNK: usize = 10_000;
/// Anchor points of [`Decoding::Anchored`] by default.
pub const DEFAULT_ANCHORS: usize = 2048;

/// How a source of more than [`RegistrarOptions::exact_up_to`] points is decoded (smaller
/// sources are always decoded exactly).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoding {
    /// Self-attention over every source point: the fused kernel keeps memory O(n), time is O(n²).
    Exact,
    /// The authors' method: random chunks of at most `chunk` points decoded independently,
    /// sharing the latents.
    Chunked,
    /// Every source point attends to the same `anchors` source points, spread over the source by
    /// farthest-point sampling, each weighted by the area of the source it stands for
    /// ([`spread_anchors`]): O(n · m) time.
    Anchored {
        /// Number of anchor points m.
        anchors: usize,
    },
}

impl Default for Decoding {
    fn default() -> Self {
        Decoding::Anchored { anchors: DEFAULT_ANCHORS }
    }
}

impl Decoding {
    /// The decoding a source of `n` points gets: exact up to `exact_up_to` points (and where
    /// one chunk or the anchors would be all of it), this one otherwise.
    pub fn effective(self, n: usize, exact_up_to: usize, chunk: usize) -> Decoding {
        match self {
            _ if n <= exact_up_to => Decoding::Exact,
            Decoding::Chunked if n <= chunk => Decoding::Exact,
            Decoding::Anchored { anchors } if anchors >= n => Decoding::Exact,
            other => other,
        }
    }
}

/// The network's decoder on one device.
pub(crate) struct Decoder<'a> {
    pub model: &'a TransMatch,
    pub device: &'a Device,
    /// Weight attention by the points' areas.
    pub surface_attention: bool,
}

impl Decoder<'_> {
    fn log_areas(&self, areas: &[f32]) -> Option<Tensor<2>> {
        self.surface_attention.then(|| log_areas_to_tensor(areas, self.device))
    }

    /// Decodes model-frame `source` points `[n, 3]` (areas `[n]`) with `latents`
    /// `[1, n_latents, d]` into model-frame positions `[n, 3]`; `seed` draws the chunks.
    pub fn decode(&self, source: &[Point], areas: &[f32], latents: &Tensor<3>, decoding: Decoding, chunk: usize, seed: u64) -> Vec<Point> {
        match decoding {
            Decoding::Exact => {
                tensor_to_points(self.model.decode(points_to_tensor(source, self.device), self.log_areas(areas), latents.clone()), 0)
            }
            Decoding::Anchored { anchors } => self.anchored(source, areas, anchors, latents),
            Decoding::Chunked => self.chunked(source, areas, latents, chunk, &mut rand::rngs::StdRng::seed_from_u64(seed ^ 0x9e37_79b9)),
        }
    }

    /// Every source point attends to `anchors` source points spread over it ([`spread_anchors`]).
    fn anchored(&self, source: &[Point], areas: &[f32], anchors: usize, latents: &Tensor<3>) -> Vec<Point> {
        let (index, anchor_areas) = spread_anchors(source, areas, anchors);
        let index: Vec<i64> = index.iter().map(|&i| i as i64).collect();
        let m = index.len();
        let keys = SelfKeys::anchors(Tensor::from_data(TensorData::new(index, [m]), self.device), self.log_areas(&anchor_areas));
        tensor_to_points(self.model.decode_with_keys(points_to_tensor(source, self.device), &keys, latents.clone()), 0)
    }

    /// Random chunks of at most `chunk` points, decoded independently with shared latents.
    fn chunked(&self, source: &[Point], areas: &[f32], latents: &Tensor<3>, chunk: usize, rng: &mut rand::rngs::StdRng) -> Vec<Point> {
        let n = source.len();
        let order = tm_geom::sampling::random_subset(n, n, rng);
        let n_chunks = n.div_ceil(chunk);
        let size = n.div_ceil(n_chunks);
        let mut result = vec![[0f32; 3]; n];
        for part in order.chunks(size) {
            let pts: Vec<Point> = part.iter().map(|&i| source[i]).collect();
            let ars: Vec<f32> = part.iter().map(|&i| areas[i]).collect();
            let out = self.model.decode(points_to_tensor(&pts, self.device), self.log_areas(&ars), latents.clone());
            for (&i, p) in part.iter().zip(tensor_to_points(out, 0)) {
                result[i] = p;
            }
        }
        result
    }
}

/// `anchors` (at least one) indices of `source` spread over it by farthest-point sampling from
/// its first point, in ascending order, and each one's cell area: the sum of `areas` over the
/// source points nearer to it than to any other anchor. The self-attention over the anchors is
/// then a quadrature of the same surface integral as over every point.
pub fn spread_anchors(source: &[Point], areas: &[f32], anchors: usize) -> (Vec<usize>, Vec<f32>) {
    let mut index = tm_geom::sampling::farthest_point_sampling(source, anchors.max(1), 0);
    index.sort_unstable();
    let anchor_points: Vec<Point> = index.iter().map(|&i| source[i]).collect();
    let mut cell = vec![0f32; index.len()];
    for (a, &w) in tm_geom::spatial::PointIndex::new(&anchor_points).nearest_map(source).into_iter().zip(areas) {
        cell[a] += w;
    }
    (index, cell)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_anchors_cover_the_surface_evenly_whatever_its_sampling() {
        // A unit square sampled 9× as densely on its left half, each point's area its share.
        let mut points = Vec::new();
        let mut areas = Vec::new();
        for (x0, n) in [(0.0f32, 60), (0.5, 20)] {
            for i in 0..n {
                for j in 0..2 * n {
                    points.push([x0 + (i as f32 + 0.5) * 0.5 / n as f32, (j as f32 + 0.5) / (2 * n) as f32, 0.0]);
                    areas.push(0.5 / (2 * n * n) as f32);
                }
            }
        }
        let (index, cells) = spread_anchors(&points, &areas, 100);
        assert_eq!((index.len(), cells.len()), (100, 100));
        assert!(index.windows(2).all(|w| w[0] < w[1]), "ascending and distinct");
        assert!((cells.iter().sum::<f32>() - 1.0).abs() < 1e-4, "the cells share out the whole area");
        // The anchors follow the area, not the points (9 in 10 on the dense half), and their
        // cells integrate a smooth function as the surface does: ∫ x² + y = 1/3 + 1/2.
        let left = index.iter().filter(|&&i| points[i][0] < 0.5).count();
        assert!((33..=67).contains(&left), "{left} anchors on the dense half");
        let integral: f32 = index.iter().zip(&cells).map(|(&i, &a)| a * (points[i][0].powi(2) + points[i][1])).sum();
        assert!((integral - 5.0 / 6.0).abs() < 0.01, "{integral}");
        // Every point its own anchor at most: asking for more gives every point, its own area.
        let (all, own) = spread_anchors(&points[..10], &areas[..10], 50);
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(own, areas[..10]);
    }
}
