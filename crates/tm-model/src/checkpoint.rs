//! Checkpoints: safetensors with our parameter names (through burn-store), or with the
//! authors' PyTorch names (docs/method.md), detected automatically.
//!
//! Our files carry their [`TransMatchConfig`] as JSON in the safetensors metadata (key
//! [`CONFIG_METADATA_KEY`]) and in a `config.json`-style sidecar (`<file>.json`). Files in the
//! authors' naming have no config: it is read from the sidecar when there is one, otherwise
//! inferred from the tensor shapes (heads cannot be inferred: the paper's 4 is used).
//!
//! Loading is strict: a missing tensor, a tensor of the wrong shape (the first one is named) or
//! an unused tensor is an error, never a silent re-initialisation.
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::config::TransMatchConfig;
use crate::transmatch::TransMatch;

/// Metadata key under which our checkpoints store their config as JSON.
pub const CONFIG_METADATA_KEY: &str = "transmatch_config";

/// Why a checkpoint could not be saved or loaded.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("{path}: {cause}")]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        cause: std::io::Error,
    },
    /// Not a valid safetensors file.
    #[error("{path}: not a safetensors checkpoint: {}", tm_geom::error::clip(reason, tm_geom::error::MAX_REASON_CHARS))]
    Format {
        /// File concerned.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The tensors do not fit the configuration.
    #[error("{path}: {}", tm_geom::error::clip(reason, tm_geom::error::MAX_REASON_CHARS))]
    Mismatch {
        /// File concerned.
        path: PathBuf,
        /// The first problem found, naming the tensor.
        reason: String,
    },
}

/// Which naming a checkpoint uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Naming {
    /// Our module paths (`encoder.encoder_layer.0.ln1.ln.gamma`, linears `[in, out]`).
    Ours,
    /// The authors' PyTorch state_dict (`….ln1.ln.weight`, `embedder.0`, linears `[out, in]`).
    Authors,
}

/// Detects the naming from the tensor names.
pub fn detect_naming(names: &[&str]) -> Naming {
    let authors = names.iter().any(|n| n.ends_with(".ln.weight") || n.contains("embedder.0.") || n.starts_with("out.0."));
    if authors {
        Naming::Authors
    } else {
        Naming::Ours
    }
}

/// Maps one authors' parameter name to ours; `true` when the tensor must be transposed
/// (PyTorch linears are `[out, in]`, Burn's `[in, out]`).
pub fn authors_to_ours(name: &str) -> (String, bool) {
    let mut parts: Vec<String> = name.split('.').map(str::to_string).collect();
    // Sequential MLPs: Linear at even indices 0, 2, 4, … (ReLU between) → layers.0, 1, 2, …
    let mut i = 0;
    while i + 1 < parts.len() {
        if (parts[i] == "embedder" || (i == 0 && parts[i] == "out")) && parts[i + 1].parse::<usize>().is_ok() {
            let k: usize = parts[i + 1].parse().expect("checked");
            parts[i + 1] = format!("layers.{}", k / 2);
        }
        i += 1;
    }
    let n = parts.len();
    if n >= 2 && parts[n - 2] == "ln" {
        match parts[n - 1].as_str() {
            "weight" => parts[n - 1] = "gamma".into(),
            "bias" => parts[n - 1] = "beta".into(),
            _ => {}
        }
    }
    let transpose = parts[n - 1] == "weight";
    (parts.join("."), transpose)
}

fn format_err(path: &Path, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Format { path: path.to_path_buf(), reason: e.to_string() }
}

/// Rewrites an authors'-naming safetensors file into ours (renamed, linears transposed).
fn convert_authors(bytes: &[u8], path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| format_err(path, e))?;
    let mut out: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(CheckpointError::Mismatch {
                path: path.into(),
                reason: format!("tensor {name} is {:?}, expected F32", view.dtype()),
            });
        }
        let (ours, transpose) = authors_to_ours(&name);
        let shape = view.shape().to_vec();
        let data = view.data().to_vec();
        if transpose && shape.len() == 2 {
            let (r, c) = (shape[0], shape[1]);
            let mut t = vec![0u8; data.len()];
            for i in 0..r {
                for j in 0..c {
                    let src = (i * c + j) * 4;
                    let dst = (j * r + i) * 4;
                    t[dst..dst + 4].copy_from_slice(&data[src..src + 4]);
                }
            }
            out.push((ours, vec![c, r], t));
        } else {
            out.push((ours, shape, data));
        }
    }
    let views: Vec<(String, TensorView<'_>)> =
        out.iter().map(|(n, s, d)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), d).expect("consistent view"))).collect();
    safetensors::serialize(views, None).map_err(|e| format_err(path, e))
}

/// Tensor name → shape.
type TensorShapes = BTreeMap<String, Vec<usize>>;
/// A safetensors header's `__metadata__`.
type Metadata = HashMap<String, String>;

/// Infers a config from tensor shapes (our naming), for files that carry none.
fn infer_config(shapes: &BTreeMap<String, Vec<usize>>) -> Option<TransMatchConfig> {
    let tokens = shapes.get("tokens")?;
    let count = |prefix: &str| (0..).take_while(|i| shapes.keys().any(|k| k.starts_with(&format!("{prefix}.{i}.")))).count();
    Some(
        TransMatchConfig::new()
            .with_n_latents(tokens[0])
            .with_d_model(tokens[1])
            .with_n_encoder_layers(count("encoder.encoder_layer"))
            .with_n_decoder_layers(count("decoder.decoder_layer"))
            .with_d_ff(shapes.get("encoder.encoder_layer.0.ff.linear_1.weight").map_or(512, |s| s[1]))
            .with_max_seq_len(shapes.get("encoder.pe.pos")?[0]),
    )
}

fn shapes_of(bytes: &[u8], path: &Path) -> Result<(TensorShapes, Option<Metadata>), CheckpointError> {
    let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| format_err(path, e))?;
    let tensors = meta.tensors();
    // The network is f32: an F16, BF16 or F64 file is refused here, before anything is built.
    if let Some((name, info)) = tensors.iter().find(|(_, info)| info.dtype != Dtype::F32) {
        let shown: String = name.chars().take(60).collect();
        return Err(CheckpointError::Mismatch {
            path: path.into(),
            reason: format!("tensor {shown} is {:?}; checkpoints must be F32", info.dtype),
        });
    }
    let shapes = tensors.into_iter().map(|(k, info)| (k, info.shape.clone())).collect();
    Ok((shapes, meta.metadata().clone()))
}

/// The sidecar config path of a checkpoint: `model.safetensors` → `model.json`.
pub fn sidecar_path(path: &Path) -> PathBuf {
    path.with_extension("json")
}

/// Loads a checkpoint in either naming onto `device`.
///
/// Config precedence: `config` argument, metadata, sidecar, inference from shapes.
///
/// # Errors
/// Unreadable file, not safetensors, missing/unused tensors, or the first shape mismatch.
pub fn load_checkpoint(
    path: &Path,
    config: Option<TransMatchConfig>,
    device: &Device,
) -> Result<(TransMatch, TransMatchConfig), CheckpointError> {
    let raw = std::fs::read(path).map_err(|e| CheckpointError::Io { path: path.into(), cause: e })?;
    load_checkpoint_bytes(raw, path, config, device)
}

/// [`load_checkpoint`] on bytes already in memory; `path` names them in errors and locates
/// the sidecar.
///
/// # Errors
/// As [`load_checkpoint`].
pub fn load_checkpoint_bytes(
    raw: Vec<u8>,
    path: &Path,
    config: Option<TransMatchConfig>,
    device: &Device,
) -> Result<(TransMatch, TransMatchConfig), CheckpointError> {
    let (raw_shapes, metadata) = shapes_of(&raw, path)?;
    let names: Vec<&str> = raw_shapes.keys().map(String::as_str).collect();
    let (bytes, shapes) = match detect_naming(&names) {
        Naming::Authors => {
            let converted = convert_authors(&raw, path)?;
            let (shapes, _) = shapes_of(&converted, path)?;
            (converted, shapes)
        }
        Naming::Ours => (raw, raw_shapes),
    };
    let config = match config {
        Some(c) => c,
        None => {
            let from_meta = metadata.as_ref().and_then(|m| m.get(CONFIG_METADATA_KEY)).map(|j| serde_json::from_str::<TransMatchConfig>(j));
            let sidecar = sidecar_path(path);
            match from_meta {
                Some(Ok(c)) => c,
                Some(Err(e)) => return Err(format_err(path, format!("bad config metadata: {e}"))),
                None if sidecar.is_file() => {
                    let text = std::fs::read_to_string(&sidecar).map_err(|e| CheckpointError::Io { path: sidecar.clone(), cause: e })?;
                    serde_json::from_str(&text).map_err(|e| format_err(&sidecar, format!("bad config: {e}")))?
                }
                None => infer_config(&shapes).ok_or_else(|| CheckpointError::Mismatch {
                    path: path.into(),
                    reason: match metadata.as_ref().and_then(|m| m.get("network")).map(String::as_str) {
                        // The competitors' files say what they are in the same metadata key.
                        Some("3dcoded") => "this is a 3D-CODED model, not a TransMatching one: it is evaluated with `eval --method 3dcoded --model FILE` (and trained with `baseline train 3dcoded`)".into(),
                        Some("lininv") => "this is a LinInv model, not a TransMatching one: it is evaluated with `eval --method lininv --model FILE` (and trained with `baseline train lininv`)".into(),
                        _ => "not a TransMatching checkpoint: no config and no `tokens` tensor to infer one from".into(),
                    },
                })?,
            }
        }
    };
    config.check().map_err(|e| CheckpointError::Mismatch { path: path.into(), reason: format!("config: {e}") })?;
    let mut model = config.init(device);
    let expected = expected_shapes(&model);
    for (name, shape) in &expected {
        match shapes.get(name) {
            None => return Err(CheckpointError::Mismatch { path: path.into(), reason: format!("tensor {name} is missing") }),
            Some(s) if s != shape => {
                return Err(CheckpointError::Mismatch {
                    path: path.into(),
                    reason: format!("tensor {name} has shape {s:?}, the config needs {shape:?}"),
                })
            }
            _ => {}
        }
    }
    if let Some(extra) = shapes.keys().find(|k| !expected.contains_key(*k)) {
        return Err(CheckpointError::Mismatch { path: path.into(), reason: format!("tensor {extra} is not part of the model") });
    }
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false).validate(true);
    model.load_from(&mut store).map_err(|e| CheckpointError::Mismatch { path: path.into(), reason: e.to_string() })?;
    if let Some(name) = non_finite_parameter(&model) {
        return Err(CheckpointError::Mismatch { path: path.into(), reason: format!("tensor {name} holds NaN or infinite values") });
    }
    Ok((model, config))
}

/// The path of the first parameter holding a NaN or an infinity (`None` when all are finite).
pub fn non_finite_parameter<M: burn::module::Module>(model: &M) -> Option<String> {
    struct Check {
        path: Vec<String>,
        found: Option<String>,
    }
    impl burn::module::ModuleVisitor for Check {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<burn::tensor::Tensor<D>>) {
            if self.found.is_none() {
                let values = param.val().into_data().convert::<f32>();
                if values.as_slice::<f32>().is_ok_and(|v| v.iter().any(|x| !x.is_finite())) {
                    self.found = Some(self.path.join("."));
                }
            }
        }
    }
    let mut check = Check { path: Vec::new(), found: None };
    burn::module::Module::visit(model, &mut check);
    check.found
}

/// Names and shapes of the model's tensors, as they are saved.
pub fn expected_shapes(model: &TransMatch) -> BTreeMap<String, Vec<usize>> {
    let mut store = SafetensorsStore::from_bytes(None);
    model.save_into(&mut store).expect("in-memory save");
    let bytes = store.get_bytes().expect("in-memory bytes");
    shapes_of(&bytes, Path::new("<memory>")).expect("own bytes parse").0
}

/// Saves the model (our naming, config in the metadata) atomically to `path`, and the config
/// beside it as `<path>.json`.
///
/// # Errors
/// I/O failures.
pub fn save_checkpoint(model: &TransMatch, config: &TransMatchConfig, path: &Path) -> Result<(), CheckpointError> {
    let json = serde_json::to_string_pretty(config).expect("config serialises");
    let mut store = SafetensorsStore::from_file(path).overwrite(true).metadata(CONFIG_METADATA_KEY, json.clone());
    model.save_into(&mut store).map_err(|e| format_err(path, e))?;
    let sidecar = sidecar_path(path);
    let tmp = sidecar.with_extension("json.tmp");
    std::fs::write(&tmp, json)
        .and_then(|_| std::fs::rename(&tmp, &sidecar))
        .map_err(|e| CheckpointError::Io { path: sidecar, cause: e })?;
    Ok(())
}
