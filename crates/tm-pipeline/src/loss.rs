//! Differentiable Chamfer distance with kd-tree correspondences (no `n × m` matrix).
use burn::prelude::*;
use tm_geom::spatial::PointIndex;
use tm_geom::Point;

/// `mean_i min_j ‖y_i − t_j‖ + mean_j min_i ‖y_i − t_j‖` (Euclidean, both directions summed)
/// for one cloud `y` `[1, n_y, 3]` against a fixed target.
///
/// The nearest neighbours are found on the CPU with kd-trees, then the distances to them are
/// computed on tensors: the value and the gradient are those of the min-based formula (ties
/// aside), in `O((n_y + n_t) log n)` time and `O(n_y + n_t)` memory.
pub fn chamfer_loss(y: Tensor<3>, target: &Tensor<3>, target_points: &[Point], target_index: &PointIndex) -> Tensor<1> {
    let device = y.device();
    let [_, n_y, _] = y.dims();
    let y_points = tm_model::bridge::tensor_to_points(y.clone().detach(), 0);
    let to_target: Vec<i64> = target_index.nearest_map(&y_points).into_iter().map(|i| i as i64).collect();
    let to_y: Vec<i64> = PointIndex::new(&y_points).nearest_map(target_points).into_iter().map(|i| i as i64).collect();
    let idx_t = Tensor::<1, Int>::from_data(TensorData::new(to_target, [n_y]), &device);
    let idx_y = Tensor::<1, Int>::from_data(TensorData::new(to_y, [target_points.len()]), &device);
    let forward = (y.clone() - target.clone().select(1, idx_t)).powi_scalar(2).sum_dim(2).sqrt().mean();
    let backward = (y.select(1, idx_y) - target.clone()).powi_scalar(2).sum_dim(2).sqrt().mean();
    forward + backward
}
