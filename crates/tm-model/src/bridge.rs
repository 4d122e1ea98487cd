//! Conversions between geometry types (plain `[f32; 3]` arrays) and tensors.
use burn::prelude::*;
use tm_geom::Point;

/// A batch of one cloud: `[1, n_points, 3]`.
pub fn points_to_tensor(points: &[Point], device: &Device) -> Tensor<3> {
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [1, points.len(), 3]), device)
}

/// Clouds of equal size stacked into `[batch, n_points, 3]`.
///
/// # Panics
/// If the clouds differ in size or `clouds` is empty.
pub fn batch_to_tensor(clouds: &[&[Point]], device: &Device) -> Tensor<3> {
    let n = clouds[0].len();
    assert!(clouds.iter().all(|c| c.len() == n), "clouds of a batch must have equal sizes");
    let flat: Vec<f32> = clouds.iter().flat_map(|c| c.iter().flatten().copied()).collect();
    Tensor::from_data(TensorData::new(flat, [clouds.len(), n, 3]), device)
}

/// Per-point areas as the attention bias `log a_j`, `[1, n_points]`.
pub fn log_areas_to_tensor(areas: &[f32], device: &Device) -> Tensor<2> {
    let logs: Vec<f32> = areas.iter().map(|a| a.ln()).collect();
    Tensor::from_data(TensorData::new(logs, [1, areas.len()]), device)
}

/// Several area vectors of equal length as `[batch, n_points]` log areas.
pub fn batch_log_areas(areas: &[&[f32]], device: &Device) -> Tensor<2> {
    let n = areas[0].len();
    let logs: Vec<f32> = areas.iter().flat_map(|a| a.iter().map(|v| v.ln())).collect();
    Tensor::from_data(TensorData::new(logs, [areas.len(), n]), device)
}

/// The points of batch item `b` of a `[batch, n, 3]` tensor.
pub fn tensor_to_points(t: Tensor<3>, b: usize) -> Vec<Point> {
    let [_, n, _] = t.dims();
    let data = t.slice(s![b..b + 1, .., ..]).into_data().convert::<f32>();
    let flat = data.as_slice::<f32>().expect("f32 tensor data");
    (0..n).map(|i| [flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]]).collect()
}
