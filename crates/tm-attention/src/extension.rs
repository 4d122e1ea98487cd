//! The fused kernel as a Burn backend extension: a primitive operation on the Flex (CPU) backend,
//! and on `Autodiff<Flex>` with a hand-written backward pass that recomputes the probabilities
//! tile by tile instead of storing them. Other backends never reach it (see
//! [`crate::surface_attention`]).
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::tensor::{Bytes, DType, Shape};
use burn_flex::{FlexTensor, Layout};

use crate::kernel::{self, AttentionShape};

/// Backends that run surface attention as one primitive.
#[backend_extension(Flex, Autodiff)]
pub trait SurfaceAttentionBackend: Backend {
    /// `softmax(scale · Q Kᵀ + log a_j) V` per head.
    ///
    /// # Shapes
    /// `query` `[b, n_q, heads · d]`, `key`, `value` `[b, n_k, heads · d]`, `log_areas` `[b, n_k]`
    /// (zeros for plain attention) → `[b, n_q, heads · d]`
    fn surface_attention(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        log_areas: FloatTensor<Self>,
        heads: usize,
        scale: f64,
    ) -> FloatTensor<Self>;
}

/// A contiguous `f32` view of a Flex tensor (copies only when it is a strided view).
fn contiguous(t: &FlexTensor) -> FlexTensor {
    assert_eq!(t.dtype(), DType::F32, "fused surface attention runs in f32");
    t.to_contiguous()
}

fn dims3(t: &FlexTensor) -> [usize; 3] {
    let s = t.layout().shape();
    assert_eq!(s.num_dims(), 3, "fused surface attention takes [batch, n, width] rows");
    [s[0], s[1], s[2]]
}

/// A contiguous `f32` Flex tensor of `shape` owning `values` (no copy).
pub(crate) fn flex_f32(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::new(Bytes::from_elems(values), Layout::contiguous(Shape::from(shape)), DType::F32)
}

/// The inputs of one call, contiguous, with their shape.
#[derive(Debug, Clone)]
struct Inputs {
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    log_areas: FlexTensor,
    shape: AttentionShape,
    scale: f32,
}

impl Inputs {
    fn new(q: FlexTensor, k: FlexTensor, v: FlexTensor, log_areas: FlexTensor, heads: usize, scale: f64) -> Self {
        let (q, k, v, log_areas) = (contiguous(&q), contiguous(&k), contiguous(&v), contiguous(&log_areas));
        let [batch, n_query, width] = dims3(&q);
        let [kb, n_key, kw] = dims3(&k);
        assert!(kb == batch && kw == width && dims3(&v) == [batch, n_key, width], "fused surface attention: key/value shapes");
        assert!(heads > 0 && width % heads == 0, "fused surface attention: width {width} is not a multiple of {heads} heads");
        assert_eq!(log_areas.layout().shape().num_elements(), batch * n_key, "fused surface attention: log areas must be [batch, n_key]");
        let shape = AttentionShape { batch, heads, n_query, n_key, d_head: width / heads };
        Inputs { q, k, v, log_areas, shape, scale: scale as f32 }
    }

    /// Output `[b, n_q, width]` and, when asked, the softmax statistics for the backward pass.
    fn forward(&self, with_stats: bool) -> (FlexTensor, Option<Vec<f32>>) {
        let s = self.shape;
        let mut out = vec![0.0f32; s.batch * s.n_query * s.width()];
        let mut stats = with_stats.then(|| vec![0.0f32; kernel::STATS_PER_ROW * s.batch * s.heads * s.n_query]);
        kernel::forward(
            s,
            self.q.storage(),
            self.k.storage(),
            self.v.storage(),
            Some(self.log_areas.storage()),
            self.scale,
            &mut out,
            stats.as_deref_mut(),
        );
        (flex_f32(out, vec![s.batch, s.n_query, s.width()]), stats)
    }
}

impl SurfaceAttentionBackend for Flex {
    fn surface_attention(
        query: FlexTensor,
        key: FlexTensor,
        value: FlexTensor,
        log_areas: FlexTensor,
        heads: usize,
        scale: f64,
    ) -> FlexTensor {
        Inputs::new(query, key, value, log_areas, heads, scale).forward(false).0
    }
}

/// What the backward pass keeps: the inputs, the output and its softmax statistics (O(n · d),
/// never the `[n_q, n_k]` probabilities).
#[derive(Debug, Clone)]
struct SavedAttention {
    inputs: Inputs,
    out: FlexTensor,
    stats: std::sync::Arc<Vec<f32>>,
}

#[derive(Debug)]
struct SurfaceAttentionBackward;

impl Backward<Flex, 3> for SurfaceAttentionBackward {
    type State = SavedAttention;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_q, node_k, node_v] = ops.parents;
        let d_out = contiguous(&grads.consume::<Flex>(&ops.node));
        let SavedAttention { inputs: x, out, stats } = ops.state;
        let s = x.shape;
        let g = kernel::backward(
            s,
            x.q.storage(),
            x.k.storage(),
            x.v.storage(),
            Some(x.log_areas.storage()),
            x.scale,
            out.storage(),
            &stats,
            d_out.storage(),
        );
        for (node, values, n) in [(node_q, g.query, s.n_query), (node_k, g.key, s.n_key), (node_v, g.value, s.n_key)] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, flex_f32(values, vec![s.batch, n, s.width()]));
            }
        }
    }
}

impl<C: CheckpointStrategy> SurfaceAttentionBackend for Autodiff<Flex, C> {
    fn surface_attention(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        log_areas: FloatTensor<Self>,
        heads: usize,
        scale: f64,
    ) -> FloatTensor<Self> {
        // The log areas are constants of the network (areas are not learnt): no gradient.
        let log_areas = log_areas.into_primitive();
        match SurfaceAttentionBackward.prepare::<C>([query.node(), key.node(), value.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let inputs = Inputs::new(query.into_primitive(), key.into_primitive(), value.into_primitive(), log_areas, heads, scale);
                let (out, stats) = inputs.forward(true);
                let stats = std::sync::Arc::new(stats.expect("stats were asked for"));
                prep.finish(SavedAttention { inputs, out: out.clone(), stats }, out)
            }
            OpsKind::UnTracked(prep) => {
                let inputs = Inputs::new(query.into_primitive(), key.into_primitive(), value.into_primitive(), log_areas, heads, scale);
                prep.finish(inputs.forward(false).0)
            }
        }
    }
}
