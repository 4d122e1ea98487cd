//! Inference: each shape normalised as in training, its operators computed (the cotangent
//! Laplacian of a mesh, the point-cloud one of a cloud or of a mesh whose Laplacian cannot be
//! factorised), DiffusionNet's features, the regularised map `C` in the first `fmap`
//! eigenfunctions, and each point of A matched to the nearest row of `Φ_B` to its row of
//! `Φ_A C`.
use burn::prelude::*;
use tm_eval::report::{MethodOutput, PairMatcher};
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::Axis;
use tm_geom::{Mesh, Point};

use crate::fmap::{functional_map, spectral};
use crate::model::{Batch, InputFeatures};
use crate::operators::{operators, Operators};
use crate::DiffNetModel;

/// A shape ready for the network: its operators and input features.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The operators.
    pub operators: Operators,
    /// Input features, row-major `[n, channels]`.
    pub input: Vec<f32>,
}

/// `points` (with `faces`, empty for a cloud) in the model frame as the network reads them:
/// its operators with `eigenpairs` eigenpairs and its `input` features.
///
/// # Errors
/// A shape that cannot be normalised or gives no Laplacian, as a sentence.
pub fn prepare(points: &[Point], faces: &[[u32; 3]], up: Axis, eigenpairs: usize, input: InputFeatures) -> Result<Prepared, String> {
    let frame = Frame::fit(points, up, ScaleMode::Height(MODEL_HEIGHT)).map_err(|e| e.to_string())?;
    let model = frame.to_model(points);
    let ops = match operators(&model, faces, eigenpairs) {
        Ok(ops) => ops,
        Err(_) if !faces.is_empty() => operators(&model, &[], eigenpairs)?,
        Err(e) => return Err(e),
    };
    let input = match input {
        InputFeatures::Xyz => model.iter().flatten().copied().collect(),
        InputFeatures::Hks => ops.hks.clone(),
    };
    Ok(Prepared { operators: ops, input })
}

/// DiffNet ready to match pairs.
pub struct DiffNetMatcher {
    model: DiffNetModel,
    device: Device,
}

impl DiffNetMatcher {
    /// The model on `device` (not autodiff).
    pub fn new(model: DiffNetModel, device: Device) -> DiffNetMatcher {
        DiffNetMatcher { model, device }
    }

    /// A shape prepared for this model.
    ///
    /// # Errors
    /// As [`prepare`].
    pub fn prepare(&self, points: &[Point], faces: &[[u32; 3]], up: Axis) -> Result<Prepared, String> {
        let c = &self.model.config;
        prepare(points, faces, up, c.eigenpairs, c.input)
    }

    /// For each point of A the index of its match on B, from prepared shapes.
    ///
    /// # Errors
    /// Shapes with fewer eigenpairs than the map needs, or a map that is not finite.
    pub fn map_prepared(&self, a: &Prepared, b: &Prepared) -> Result<Vec<usize>, String> {
        let c = &self.model.config;
        let k = c.fmap.min(a.operators.k).min(b.operators.k);
        if k < c.fmap.min(8) {
            return Err(format!("the shapes give only {k} eigenfunctions; the map needs {}", c.fmap));
        }
        let channels = c.input.channels();
        let batch_a = Batch::new(&[(&a.operators, &a.input)], channels, &self.device);
        let batch_b = Batch::new(&[(&b.operators, &b.input)], channels, &self.device);
        let (fa, fb) = (self.model.net.forward(&batch_a), self.model.net.forward(&batch_b));
        let (phi_a, phi_b) = (batch_a.basis(k), batch_b.basis(k));
        let map = functional_map(
            spectral(phi_a.clone(), batch_a.mass.clone(), fa),
            spectral(phi_b.clone(), batch_b.mass.clone(), fb),
            batch_a.eigenvalues(k),
            batch_b.eigenvalues(k),
            c.lambda,
        )
        .reshape([k, k]);
        if map.clone().into_data().iter::<f32>().any(|v| !v.is_finite()) {
            return Err("the functional map is not finite (degenerate features)".into());
        }
        let (na, nb) = (batch_a.n, batch_b.n);
        Ok(tm_lininv::linalg::nearest_rows(phi_a.reshape([na, k]).matmul(map), phi_b.reshape([nb, k])))
    }

    /// For each point of A the index of its match on B (`faces` empty for clouds).
    ///
    /// # Errors
    /// As [`DiffNetMatcher::prepare`] and [`DiffNetMatcher::map_prepared`], naming the shape.
    pub fn map(&self, a: &Mesh, b: &Mesh, up: Axis) -> Result<Vec<usize>, String> {
        let pa = self.prepare(&a.points, &a.faces, up).map_err(|e| format!("A: {e}"))?;
        let pb = self.prepare(&b.points, &b.faces, up).map_err(|e| format!("B: {e}"))?;
        self.map_prepared(&pa, &pb)
    }
}

impl PairMatcher for DiffNetMatcher {
    fn match_pair(&self, a: &[Point], b: &[Point], up: Axis) -> Result<MethodOutput, String> {
        self.match_meshes(&Mesh::from_points(a.to_vec()), &Mesh::from_points(b.to_vec()), up)
    }

    /// A's registration onto B is B's matched points (a point map, no deformation).
    fn match_meshes(&self, a: &Mesh, b: &Mesh, up: Axis) -> Result<MethodOutput, String> {
        let a_to_b = self.map(a, b, up)?;
        let registered = a_to_b.iter().map(|&j| b.points[j]).collect();
        Ok(MethodOutput { a_to_b, registered, disagreement: None, orientation: None })
    }
}
