//! `transmatch` for Python: the library (not the CLI) on numpy arrays. Registration and matching
//! run with the GIL released; every error is a Python exception carrying the CLI's sentence; a
//! panic never crosses into Python (it becomes a `RuntimeError`).
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use tm_geom::{Mesh, Point};
use tm_pipeline::{Decoding, Orientation, RefineOptions, RegistrarOptions};

/// The default model, compiled in (the CLI's `models/paper.safetensors`).
const DEFAULT_MODEL: &[u8] = include_bytes!("../../../models/paper.safetensors");
/// The body template, compiled in: the orientation search's reference for the body models.
const TEMPLATE: &[u8] = include_bytes!("../../../models/template.ply");
/// The template's body region of each vertex, a name a line.
const TEMPLATE_REGIONS: &str = include_str!("../../../models/template_regions.txt");

/// `refine` steps of guarded refinement by the fast rule, the CLI's default (none for 0).
fn refinement(refine: usize, seed: u64) -> Option<RefineOptions> {
    (refine > 0).then(|| RefineOptions { seed, ..RefineOptions::fast(refine) })
}

/// Runs `f`, turning a panic (a bug, never the input's fault) into a `RuntimeError`.
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .unwrap_or_else(|_| Err(PyRuntimeError::new_err("internal error in transmatch (a bug, please report it)")))
}

/// `[n, 3]` float32/float64 points (any memory order) as a shape without faces, read as a file's
/// positions are (a `ValueError` naming `name` for anything else): a
/// shape far from the origin keeps its offset in `origin` and its points relative to it
/// ([`Mesh::from_positions`]).
fn mesh_of(name: &str, array: &Bound<'_, PyAny>) -> PyResult<Mesh> {
    let bad = |what: String| PyValueError::new_err(format!("{name}: {what}"));
    let to_vec = |shape: &[usize], values: Vec<f64>| -> PyResult<Mesh> {
        if shape.len() != 2 || shape[1] != 3 {
            return Err(bad(format!("expected an array of shape [n, 3], got {shape:?}")));
        }
        let positions: Vec<[f64; 3]> = values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        Ok(Mesh::from_positions(&positions))
    };
    if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        let shape = a.shape().to_vec();
        let values: Vec<f64> = a.as_array().iter().map(|&v| v as f64).collect();
        return to_vec(&shape, values);
    }
    if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        let shape = a.shape().to_vec();
        let values: Vec<f64> = a.as_array().iter().copied().collect();
        return to_vec(&shape, values);
    }
    let kind = array.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "object".into());
    let dtype = array.getattr("dtype").map(|d| d.to_string()).unwrap_or_default();
    Err(bad(format!("expected a float32 or float64 numpy array of shape [n, 3], got {kind} {dtype}").trim_end().to_string()))
}

fn points_array<'py>(py: Python<'py>, points: &[Point]) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    flat.into_pyarray(py).reshape([points.len(), 3]).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Points stored relative to `origin` as positions: float32 `[n, 3]` when the origin is zero,
/// float64 (origin added in f64) otherwise.
fn positions_array<'py>(py: Python<'py>, points: &[Point], origin: [f64; 3]) -> PyResult<Bound<'py, PyAny>> {
    if origin == [0.0; 3] {
        return Ok(points_array(py, points)?.into_any());
    }
    let flat: Vec<f64> = points.iter().flat_map(|p| [0, 1, 2].map(|c| origin[c] + p[c] as f64)).collect();
    Ok(flat.into_pyarray(py).reshape([points.len(), 3]).map_err(|e| PyRuntimeError::new_err(e.to_string()))?.into_any())
}

/// Registration and matching with a TransMatching model.
///
/// `model`: a checkpoint path (ours or the authors' naming), `None` for the shipped default.
/// `device`: `"cpu"`. `decoding`: `"anchored"` (default), `"chunked"` or `"exact"`, for
/// sources larger than 4 096 points. `seed`: every random choice. `up`: the inputs' up axis,
/// `"x"`, `"y"` (default), `"z"` or `"auto"` (unknown: any 3D rotation is searched). `orient`:
/// how each shape's orientation is found before registering it, `"facing"` (default: any turn
/// about the up axis, against the body template), `"any"` (any 3D rotation) or `"as-given"`.
/// `search_model`: a checkpoint the orientation search registers its hypotheses with instead of
/// `model` (for a network fine-tuned on some poses that ranks orientations worse).
#[pyclass(module = "transmatch")]
struct Registrar {
    /// Boxed: Python allocates its objects 16-byte aligned, and the registrar (its backend's
    /// cache-line-aligned buffers) needs 64; inline in the object it would be misaligned.
    inner: Box<Mutex<tm_pipeline::Registrar>>,
    seed: u64,
}

// Python objects are 16-byte aligned: what lives inline in one must not need more.
const _: () = assert!(std::mem::align_of::<Registrar>() <= 16);

#[pymethods]
impl Registrar {
    #[new]
    #[pyo3(signature = (model=None, device="cpu", decoding="anchored", seed=0, up="y", orient="facing", search_model=None))]
    fn new(
        model: Option<PathBuf>,
        device: &str,
        decoding: &str,
        seed: u64,
        up: &str,
        orient: &str,
        search_model: Option<PathBuf>,
    ) -> PyResult<Self> {
        guarded(|| {
            if device != "cpu" {
                return Err(PyValueError::new_err(format!("device {device:?}: this build runs on \"cpu\"")));
            }
            let decoding = match decoding {
                "anchored" => Decoding::default(),
                "chunked" => Decoding::Chunked,
                "exact" => Decoding::Exact,
                other => return Err(PyValueError::new_err(format!("decoding {other:?}: use \"anchored\", \"chunked\" or \"exact\""))),
            };
            let dev = burn::tensor::Device::default();
            let (raw, path) = match &model {
                Some(p) => (std::fs::read(p).map_err(|e| PyOSError::new_err(format!("{}: {e}", p.display())))?, p.clone()),
                None => (DEFAULT_MODEL.to_vec(), PathBuf::from("paper.safetensors")),
            };
            let (net, _) = tm_model::checkpoint::load_checkpoint_bytes(raw, &path, None, &dev)
                .map_err(|e| PyValueError::new_err(format!("loading model {}: {e}", path.display())))?;
            let (axis, auto) = match up.to_ascii_lowercase().as_str() {
                "auto" => (tm_geom::rigid::Axis::Y, true),
                other => {
                    (other.parse().map_err(|_| PyValueError::new_err(format!("up {up:?}: use \"x\", \"y\", \"z\" or \"auto\"")))?, false)
                }
            };
            let orientation = match orient {
                _ if auto => Orientation::Any,
                "facing" => Orientation::Facing,
                "any" => Orientation::Any,
                "as-given" => Orientation::AsGiven,
                other => return Err(PyValueError::new_err(format!("orient {other:?}: use \"facing\", \"any\" or \"as-given\""))),
            };
            let options = RegistrarOptions { decoding, seed, up: axis, orientation, ..RegistrarOptions::default() };
            let mut registrar = tm_pipeline::Registrar::new(net, dev.clone(), options);
            if orientation != Orientation::AsGiven {
                if let Some(p) = &search_model {
                    let (search, _) = tm_model::load_checkpoint(p, None, &dev)
                        .map_err(|e| PyValueError::new_err(format!("loading the search model {}: {e}", p.display())))?;
                    registrar = registrar.with_search_model(search);
                }
                let template = tm_geom::io::parse_shape(TEMPLATE, tm_geom::io::Format::Ply, Path::new("template.ply"))
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
                let core = tm_pipeline::reference_core(&tm_geom::io::region_labels(TEMPLATE_REGIONS));
                registrar = registrar
                    .with_reference_core(&template.points, tm_geom::rigid::Axis::Y, Some(&core))
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            }
            Ok(Registrar { inner: Box::new(Mutex::new(registrar)), seed })
        })
    }

    /// Deforms `source` `[n, 3]` onto `target` `[m, 3]`: `[n, 3]` float32, the source's points in
    /// its order, on the target. `refine`: latent refinement steps (the CLI's fast rule, with the tear guard; 40 reach
    /// the paper rule's 100). `surface_fit`: then fit the source's surface onto the target's as
    /// rigidly as possible, its ends (fingertips, toes) pulled onto the target's, so that it lies
    /// on the target (the CLI's `fit --surface-fit` / `register --surface-fit`); it needs both
    /// shapes' triangles, `source_faces` and `target_faces` (`[k, 3]` integer indices).
    #[pyo3(signature = (source, target, refine=0, source_faces=None, target_faces=None, surface_fit=false))]
    #[allow(clippy::too_many_arguments)]
    fn register<'py>(
        &self,
        py: Python<'py>,
        source: &Bound<'py, PyAny>,
        target: &Bound<'py, PyAny>,
        refine: usize,
        source_faces: Option<&Bound<'py, PyAny>>,
        target_faces: Option<&Bound<'py, PyAny>>,
        surface_fit: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (mut ms, mut mt) = (mesh_of("source", source)?, mesh_of("target", target)?);
        ms.faces = faces_of("source_faces", source_faces, ms.len())?;
        mt.faces = faces_of("target_faces", target_faces, mt.len())?;
        if surface_fit && (ms.faces.is_empty() || mt.faces.is_empty()) {
            let which = if ms.faces.is_empty() { "source_faces" } else { "target_faces" };
            return Err(PyValueError::new_err(format!("surface_fit needs both shapes' triangles: {which} is missing")));
        }
        let registered = py.detach(|| {
            guarded(|| {
                let mut r = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                r.set_refine(refinement(refine, self.seed));
                let registered =
                    r.register(&ms.points, &mt.points).map(|reg| reg.registered).map_err(|e| PyValueError::new_err(e.to_string()))?;
                if !surface_fit {
                    return Ok(registered);
                }
                tm_spectral::deform::fit_onto(&ms, &mt, &registered, &Default::default())
                    .map_err(|e| PyValueError::new_err(format!("surface fit: {e}")))
            })
        })?;
        // In the target's coordinates: float64 when it lies far from the origin.
        positions_array(py, &registered, mt.origin)
    }

    /// Correspondence `a` → `b`: `[n_a]` int64, row i the index in `b` of the point matching
    /// point i of `a`. `bidirectional`: register both ways and read the map from both (as the CLI's
    /// default `--matching consistent`); `False` registers `b` onto `a` only. `a_faces`, `b_faces`
    /// (`[m, 3]` integer indices): the shapes' triangles; with both, the bidirectional map also
    /// compares surface normals, as the CLI does for meshes. `zoomout` K > 0: refine the map with
    /// ZoomOut up to K eigenfunctions (the CLI's `--zoomout K`: cotangent Laplacians of meshes,
    /// point-cloud Laplacians otherwise; with the bidirectional map, only the points the two
    /// registrations disagree on (or agree on against geodesic landmarks) move, the grossly
    /// wrong ones first rematched by the landmarks, and with both faces A's surface then fitted
    /// onto B as rigidly as possible unless `surface_fit` is false).
    #[pyo3(name = "match", signature = (a, b, bidirectional=true, refine=0, a_faces=None, b_faces=None, zoomout=0, surface_fit=true))]
    #[allow(clippy::too_many_arguments)]
    fn match_shapes<'py>(
        &self,
        py: Python<'py>,
        a: &Bound<'py, PyAny>,
        b: &Bound<'py, PyAny>,
        bidirectional: bool,
        refine: usize,
        a_faces: Option<&Bound<'py, PyAny>>,
        b_faces: Option<&Bound<'py, PyAny>>,
        zoomout: usize,
        surface_fit: bool,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        // Each shape relative to its own origin (if far from it): a map needs no common frame.
        let (mut ma, mut mb) = (mesh_of("a", a)?, mesh_of("b", b)?);
        ma.faces = faces_of("a_faces", a_faces, ma.len())?;
        mb.faces = faces_of("b_faces", b_faces, mb.len())?;
        let map = py.detach(|| {
            guarded(|| {
                let mut r = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                r.set_refine(refinement(refine, self.seed));
                let opts =
                    (zoomout > 0).then(|| tm_spectral::ZoomOutOptions { surface_fit, ..tm_spectral::ZoomOutOptions::up_to(zoomout) });
                let (m, spectral) = tm_spectral::SpectralPair::beside(&ma, &mb, opts.as_ref(), || r.match_meshes(&ma, &mb, !bidirectional));
                let mut m = m.map_err(|e| PyValueError::new_err(e.to_string()))?;
                if let (Some(opts), Some(spectral)) = (opts, spectral) {
                    let failed = |e| PyValueError::new_err(format!("ZoomOut: {e}"));
                    m.a_to_b = spectral.map_err(failed)?.refine(&m.a_to_b, m.agreed().as_deref(), &opts).map_err(failed)?;
                }
                Ok(m.a_to_b)
            })
        })?;
        Ok(map.into_iter().map(|i| i as i64).collect::<Vec<_>>().into_pyarray(py))
    }

    /// The latents the encoder gives `target` `[m, 3]` (in the model frame): `[n_latents, d]`.
    fn latents<'py>(&self, py: Python<'py>, target: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        // Latents are of the normalised shape: its origin does not matter.
        let t = mesh_of("target", target)?.points;
        let (values, dims) = py.detach(|| {
            guarded(|| {
                let r = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                let (_, prepared) = r.prepare_pair(&t, &t).map_err(|e| PyValueError::new_err(e.to_string()))?;
                let latents = r.encode_model_frame(&prepared.points, &prepared.areas);
                let [_, n, d] = latents.dims();
                let values = latents.into_data().try_to_vec::<f32>().map_err(|e| PyRuntimeError::new_err(format!("{e:?}")))?;
                Ok((values, [n, d]))
            })
        })?;
        values.into_pyarray(py).reshape(dims).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }
}

/// `(points [n, 3], faces [m, 3] or None)` as numpy arrays.
type ShapeArrays<'py> = (Bound<'py, PyAny>, Option<Bound<'py, PyArray2<i64>>>);

/// Reads a shape (`.ply .obj .off .xyz .txt .csv .npy`): `(points [n, 3] float32, faces
/// [m, 3] int64 or None)`; the points are float64 for a shape far from the origin for its size
/// (map coordinates), which float32 would round.
#[pyfunction]
fn read_shape<'py>(py: Python<'py>, path: PathBuf) -> PyResult<ShapeArrays<'py>> {
    let mesh = py.detach(|| guarded(|| tm_geom::io::read_shape(&path).map_err(|e| PyValueError::new_err(e.to_string()))))?;
    let faces = if mesh.faces.is_empty() {
        None
    } else {
        let flat: Vec<i64> = mesh.faces.iter().flatten().map(|&i| i as i64).collect();
        Some(flat.into_pyarray(py).reshape([mesh.faces.len(), 3]).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)
    };
    Ok((positions_array(py, &mesh.points, mesh.origin)?, faces))
}

/// Triangles `[m, 3]` of integer indices into `n` points (`None`: no triangles); `name` is the
/// argument named in errors.
fn faces_of(name: &str, faces: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Vec<[u32; 3]>> {
    let Some(f) = faces else { return Ok(Vec::new()) };
    let a: PyReadonlyArrayDyn<'_, i64> = f
        .call_method1("astype", ("int64",))
        .ok()
        .and_then(|c| c.extract().ok())
        .ok_or_else(|| PyValueError::new_err(format!("{name}: expected an integer numpy array of shape [m, 3]")))?;
    if a.shape().len() != 2 || a.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!("{name}: expected shape [m, 3], got {:?}", a.shape())));
    }
    let flat: Vec<i64> = a.as_array().iter().copied().collect();
    if let Some(&bad) = flat.iter().find(|&&i| i < 0 || i as usize >= n) {
        return Err(PyValueError::new_err(format!("{name}: index {bad} outside the {n} points")));
    }
    Ok(flat.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect())
}

/// Writes `points` `[n, 3]` (and `faces` `[m, 3]` integer indices) in the format of `path`'s
/// extension, atomically.
#[pyfunction]
#[pyo3(signature = (path, points, faces=None))]
fn write_shape(py: Python<'_>, path: PathBuf, points: &Bound<'_, PyAny>, faces: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    let mut mesh = mesh_of("points", points)?;
    mesh.faces = faces_of("faces", faces, mesh.len())?;
    py.detach(|| guarded(|| tm_geom::io::write_shape(&path, &mesh).map_err(|e| PyValueError::new_err(e.to_string()))))
}

/// Evaluates the shipped model (or `model`) on a pair set in the authors' layout (the CLI's
/// `eval`, writing no report): the aggregate as a dict (mean geodesic error, …).
#[pyfunction]
#[pyo3(signature = (set_dir, model=None, refine=0, limit=None, seed=0))]
fn evaluate(
    py: Python<'_>,
    set_dir: PathBuf,
    model: Option<PathBuf>,
    refine: usize,
    limit: Option<usize>,
    seed: u64,
) -> PyResult<Py<PyAny>> {
    let registrar = Registrar::new(model, "cpu", "anchored", seed, "y", "facing", None)?;
    let json = py.detach(|| {
        guarded(|| {
            let mut r = registrar.inner.into_inner().unwrap_or_else(|e| e.into_inner());
            r.set_refine(refinement(refine, seed));
            let method = tm_eval::report::Method::TransMatch(Box::new(r));
            let opts = tm_eval::report::EvalOptions {
                set: Path::new(&set_dir),
                limit,
                up: tm_geom::rigid::Axis::Y,
                refine_steps: refine,
                zoomout: None,
                output: None,
                shard: tm_geom::shard::Shard::ALL,
            };
            let e = tm_eval::report::evaluate(&method, &opts, &mut |_| Ok(())).map_err(|e| PyValueError::new_err(e.to_string()))?;
            serde_json::to_string(&e.aggregate).map_err(|e| PyRuntimeError::new_err(e.to_string()))
        })
    })?;
    let loads = py.import("json")?.getattr("loads")?;
    Ok(loads.call1((json,))?.unbind())
}

#[pymodule]
fn _transmatch(m: &Bound<'_, PyModule>) -> PyResult<()> {
    tm_spectral::sequential_kernels();
    m.add_class::<Registrar>()?;
    m.add_function(wrap_pyfunction!(read_shape, m)?)?;
    m.add_function(wrap_pyfunction!(write_shape, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
