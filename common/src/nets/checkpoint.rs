//! Checkpoints: safetensors files with string metadata, written atomically (temp file +
//! rename), read back with every tensor's name and shape checked against the model that
//! loads it, so a file from another preset or a truncated file is refused with an error
//! naming the file, the tensor and what was expected.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use candle_nn::VarMap;

/// Errors reading or writing a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not a readable safetensors file (truncated, corrupt header, …).
    #[error("{path}: not a valid safetensors checkpoint: {detail}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        detail: String,
    },
    /// A tensor the model needs is not in the file.
    #[error(
        "{path}: tensor {name:?} missing (expected shape {expected:?}); is this a checkpoint of another model?"
    )]
    Missing {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
    },
    /// A tensor with another shape than the model's (e.g. another preset's widths).
    #[error(
        "{path}: tensor {name:?} has shape {found:?}, expected {expected:?} (another preset or map size?)"
    )]
    Shape {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
        /// Its shape in the file.
        found: Vec<usize>,
    },
    /// A tensor in the file that the model does not have.
    #[error("{path}: unexpected tensor {name:?} (not part of this model)")]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A metadata entry missing or different from what the reader expects.
    #[error("{path}: metadata {key:?} is {found:?}, expected {expected:?}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// Metadata key.
        key: String,
        /// Expected value.
        expected: String,
        /// Value in the file (`None` = absent).
        found: Option<String>,
    },
    /// candle failed while converting tensors.
    #[error("{path}: {detail}")]
    Candle {
        /// The file.
        path: PathBuf,
        /// candle's error.
        detail: String,
    },
}

/// A checkpoint's contents.
#[derive(Debug)]
pub struct Checkpoint {
    /// Tensors by name.
    pub tensors: HashMap<String, Tensor>,
    /// String metadata (format, preset, step, …).
    pub metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    /// Metadata `key`, which must equal `expected`.
    pub fn expect_meta(
        &self,
        path: &Path,
        key: &str,
        expected: &str,
    ) -> Result<(), CheckpointError> {
        let found = self.metadata.get(key).cloned();
        if found.as_deref() == Some(expected) {
            Ok(())
        } else {
            Err(CheckpointError::Metadata {
                path: path.to_path_buf(),
                key: key.to_string(),
                expected: expected.to_string(),
                found,
            })
        }
    }
}

/// Write `tensors` and `metadata` to `path` atomically (a temp file beside it, then rename).
pub fn save(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let bytes = to_bytes(tensors, metadata, path)?;
    write_atomic(path, &bytes)
}

/// `tensors` and `metadata` as the bytes of a safetensors file (for [`save`], or to send
/// over IPC); `origin` names the destination in errors.
pub fn to_bytes(
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
    origin: &Path,
) -> Result<Vec<u8>, CheckpointError> {
    let cand = |e: candle_core::Error| CheckpointError::Candle {
        path: origin.to_path_buf(),
        detail: e.to_string(),
    };
    // Contiguous CPU copies (safetensors reads raw bytes).
    let mut owned = Vec::with_capacity(tensors.len());
    for (k, t) in tensors {
        owned.push((
            k.clone(),
            t.to_device(&Device::Cpu)
                .map_err(cand)?
                .contiguous()
                .map_err(cand)?,
        ));
    }
    let meta: HashMap<String, String> = metadata.clone().into_iter().collect();
    safetensors::tensor::serialize(owned.iter().map(|(k, t)| (k.as_str(), t)), Some(meta)).map_err(
        |e| CheckpointError::Format {
            path: origin.to_path_buf(),
            detail: e.to_string(),
        },
    )
}

/// Write `bytes` to `path` through a temp file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    use std::io::Write;
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| CheckpointError::Io { path: p, source }
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Read a checkpoint (all tensors onto the CPU) and its metadata.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_bytes(&bytes, path)
}

/// Parse the bytes of a safetensors file (from disk or a message); `origin` names them in
/// errors.
pub fn from_bytes(bytes: &[u8], origin: &Path) -> Result<Checkpoint, CheckpointError> {
    let path = origin;
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let (_, header) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| CheckpointError::Format {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        let t = candle_core::safetensors::Load::load(&view, &Device::Cpu).map_err(|e| {
            CheckpointError::Candle {
                path: path.to_path_buf(),
                detail: format!("tensor {name:?}: {e}"),
            }
        })?;
        tensors.insert(name, t);
    }
    Ok(Checkpoint { tensors, metadata })
}

/// Every variable of `varmap` as a name → tensor map (for [`save`]).
pub fn varmap_tensors(varmap: &VarMap) -> BTreeMap<String, Tensor> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    data.iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect()
}

/// Set every variable of `varmap` whose name starts with `prefix` from the checkpoint
/// entries with the same names, checking that the file has each of them with the same shape
/// and has no other entry under `prefix`.
pub fn load_into(
    varmap: &VarMap,
    ckpt: &Checkpoint,
    path: &Path,
    prefix: &str,
) -> Result<(), CheckpointError> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut names: Vec<&String> = data.keys().filter(|k| k.starts_with(prefix)).collect();
    names.sort();
    for name in &names {
        let var = &data[*name];
        let expected = var.dims().to_vec();
        let t = ckpt
            .tensors
            .get(*name)
            .ok_or_else(|| CheckpointError::Missing {
                path: path.to_path_buf(),
                name: (*name).clone(),
                expected: expected.clone(),
            })?;
        if t.dims() != expected.as_slice() {
            return Err(CheckpointError::Shape {
                path: path.to_path_buf(),
                name: (*name).clone(),
                expected,
                found: t.dims().to_vec(),
            });
        }
        let t = t
            .to_dtype(var.dtype())
            .and_then(|t| t.to_device(var.device()));
        t.and_then(|t| var.set(&t))
            .map_err(|e| CheckpointError::Candle {
                path: path.to_path_buf(),
                detail: format!("tensor {name:?}: {e}"),
            })?;
    }
    let mut extra: Vec<&String> = ckpt
        .tensors
        .keys()
        .filter(|k| k.starts_with(prefix) && !data.contains_key(*k))
        .collect();
    extra.sort();
    if let Some(name) = extra.first() {
        return Err(CheckpointError::Unexpected {
            path: path.to_path_buf(),
            name: (*name).clone(),
        });
    }
    Ok(())
}
