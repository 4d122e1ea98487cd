//! How the network decodes a source: exactly, or for large sources in independent chunks or
//! against a fixed set of anchor points (docs/method.md, "Large clouds").
use burn::prelude::*;
use rand::SeedableRng;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_geom::Point;
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor, tensor_to_points};
use tm_model::{SelfKeys, TransMatch};

/// Sources up to this many points are always decoded exactly; larger ones as
/// [`RegistrarOptions::decoding`] says (docs/method.md, "Large clouds").
pub const DEFAULT_CHUNK: usize = 10_000;
/// Anchor points of [`Decoding::Anchored`] by default.
pub const DEFAULT_ANCHORS: usize = 2048;

/// How a source of more than [`RegistrarOptions::chunk`] points is decoded (smaller sources
/// are always decoded exactly).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoding {
    /// Self-attention over every source point: the fused kernel keeps memory O(n), time is O(n²).
    Exact,
    /// The authors' method: random chunks of at most `chunk` points decoded independently,
    /// sharing the latents.
    Chunked,
    /// Every source point attends to the same `anchors` random source points, whose areas are
    /// estimated on the anchors alone: O(n · m) time.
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
    /// The decoding a source of `n` points gets: exact up to `chunk` points (and where the
    /// anchors would be all of it), this one otherwise.
    pub fn effective(self, n: usize, chunk: usize) -> Decoding {
        match self {
            _ if n <= chunk => Decoding::Exact,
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
    /// `[1, n_latents, d]` into model-frame positions `[n, 3]`; `seed` draws chunks and anchors.
    pub fn decode(&self, source: &[Point], areas: &[f32], latents: &Tensor<3>, decoding: Decoding, chunk: usize, seed: u64) -> Vec<Point> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x9e37_79b9);
        match decoding {
            Decoding::Exact => {
                tensor_to_points(self.model.decode(points_to_tensor(source, self.device), self.log_areas(areas), latents.clone()), 0)
            }
            Decoding::Anchored { anchors } => self.anchored(source, anchors, latents, &mut rng),
            Decoding::Chunked => self.chunked(source, areas, latents, chunk, &mut rng),
        }
    }

    /// Every source point attends to `anchors` random source points, areas estimated on them.
    fn anchored(&self, source: &[Point], anchors: usize, latents: &Tensor<3>, rng: &mut rand::rngs::StdRng) -> Vec<Point> {
        let mut index = tm_geom::sampling::random_subset(source.len(), anchors.max(1), rng);
        index.sort_unstable();
        let anchor_points: Vec<Point> = index.iter().map(|&i| source[i]).collect();
        let anchor_areas = estimate_areas(&anchor_points, AREA_RADIUS);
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
