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
    /// A checkpoint of another kind than the reader needs (completion weights given where
    /// Q weights are expected, an older format, …).
    #[error("{path}: this is {found}; expected {expected}")]
    WrongKind {
        /// The file.
        path: PathBuf,
        /// What the file is (from its `format` metadata).
        found: String,
        /// What the reader takes.
        expected: String,
    },
    /// A tensor holds NaN or infinite values (a diverged run's weights).
    #[error(
        "{path}: tensor {name:?} holds {count} non-finite value(s) (first at flat index {first}: {value}); weights of a diverged run?"
    )]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// How many values are NaN or infinite.
        count: usize,
        /// Flat index of the first one.
        first: usize,
        /// Its value.
        value: f32,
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

/// What a checkpoint with `format` metadata `format` is, in words (for errors).
pub fn describe_format(format: Option<&str>) -> String {
    match format {
        Some("sscnav-completion-v1") => {
            "a completion + confidence checkpoint (sscnav-completion-v1, from completion-server train-*)".into()
        }
        Some("sscnav-q-v2") => "Q-network weights (sscnav-q-v2, a learner broadcast)".into(),
        Some("sscnav-learner-v2") => "a learner checkpoint (sscnav-learner-v2)".into(),
        Some(f) if f.starts_with("sscnav-") => {
            format!("a checkpoint of format {f} (another or an older version of sscnav-rs)")
        }
        Some(f) => format!("a safetensors file of format {f:?} (not written by sscnav-rs)"),
        None => "a safetensors file without a `format` metadata key (not written by sscnav-rs)".into(),
    }
}

impl Checkpoint {
    /// Refuse a checkpoint whose `format` is none of `accepted`, saying what it is instead.
    pub fn expect_format(&self, path: &Path, accepted: &[&str]) -> Result<(), CheckpointError> {
        let format = self.metadata.get("format").map(String::as_str);
        if format.is_some_and(|f| accepted.contains(&f)) {
            return Ok(());
        }
        let expected = accepted
            .iter()
            .map(|f| describe_format(Some(f)))
            .collect::<Vec<_>>()
            .join(" or ");
        Err(CheckpointError::WrongKind {
            path: path.to_path_buf(),
            found: describe_format(format),
            expected,
        })
    }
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

/// Write `bytes` to `path` through a temp file in the same directory (`<path>.<pid>.tmp`)
/// and a rename. A failed write (a full disk) removes its temp file and names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    use std::io::Write;
    let fail = |what: &str, tmp: &Path, e: std::io::Error| CheckpointError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(e.kind(), format!("{what} (through {}): {e}", tmp.display())),
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| fail("creating the directory", dir, e))?;
    }
    let tmp = temp_path(path, std::process::id());
    let written = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| ("creating", e))?;
        f.write_all(bytes).map_err(|e| ("writing", e))?;
        f.sync_all().map_err(|e| ("syncing", e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| ("renaming", e))
    })();
    written.map_err(|(what, e)| {
        let _ = std::fs::remove_file(&tmp);
        fail(what, &tmp, e)
    })
}

/// The temp file [`write_atomic`] writes `path` through in process `pid`.
pub fn temp_path(path: &Path, pid: u32) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{pid}.tmp"));
    PathBuf::from(tmp)
}

/// Remove the temp files that writers of `path` killed mid-write left behind
/// (`<path>.<pid>.tmp` of any pid); call before the owner of `path` starts writing it.
/// Returns how many were removed.
pub fn remove_stale_temps(path: &Path) -> usize {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else {
        return 0;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let prefix = format!("{name}.");
    entries
        .flatten()
        .filter(|e| {
            e.file_name().to_str().is_some_and(|f| {
                f.strip_prefix(&prefix)
                    .and_then(|rest| rest.strip_suffix(".tmp"))
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            })
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// Read a checkpoint (all tensors onto the CPU) and its metadata.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_bytes(&bytes, path)
}

/// Only the string metadata of a checkpoint (the tensors are not built).
pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    metadata_of(&bytes, path)
}

/// The string metadata of the safetensors file `bytes` (read by safetensors itself, which
/// also checks the header against the file's size).
fn metadata_of(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
    let (_, header) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| CheckpointError::Format {
            path: path.to_path_buf(),
            detail: format!("{e} (truncated or not safetensors)"),
        })?;
    Ok(header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect())
}

/// Parse the bytes of a safetensors file (from disk or a message); `origin` names them in
/// errors.
pub fn from_bytes(bytes: &[u8], origin: &Path) -> Result<Checkpoint, CheckpointError> {
    let path = origin;
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let metadata = metadata_of(bytes, path)?;
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        let t = candle_core::safetensors::Load::load(&view, &Device::Cpu).map_err(|e| {
            CheckpointError::Candle {
                path: path.to_path_buf(),
                detail: format!("tensor {name:?}: {e}"),
            }
        })?;
        check_finite(&t, &name, path)?;
        tensors.insert(name, t);
    }
    Ok(Checkpoint { tensors, metadata })
}

/// Refuse a floating-point tensor with NaN or infinite values (integer tensors pass).
fn check_finite(t: &Tensor, name: &str, path: &Path) -> Result<(), CheckpointError> {
    if !t.dtype().is_float() {
        return Ok(());
    }
    let values = t
        .flatten_all()
        .and_then(|f| f.to_dtype(candle_core::DType::F32))
        .and_then(|f| f.to_vec1::<f32>())
        .map_err(|e| CheckpointError::Candle {
            path: path.to_path_buf(),
            detail: format!("tensor {name:?}: {e}"),
        })?;
    let mut bad = values.iter().enumerate().filter(|(_, v)| !v.is_finite());
    if let Some((first, &value)) = bad.next() {
        return Err(CheckpointError::NonFinite {
            path: path.to_path_buf(),
            name: name.to_string(),
            count: 1 + bad.count(),
            first,
            value,
        });
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    fn tensors(value: f32) -> BTreeMap<String, Tensor> {
        let mut v = vec![0.5f32; 12];
        v[7] = value;
        BTreeMap::from([
            (
                "a".to_string(),
                Tensor::from_vec(v, (3, 4), &Device::Cpu).unwrap(),
            ),
            (
                "b".to_string(),
                Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap(),
            ),
        ])
    }

    #[test]
    fn metadata_is_read_without_the_tensors() {
        let dir = std::env::temp_dir().join(format!("sscnav-meta-{}", std::process::id()));
        let path = dir.join("c.safetensors");
        let meta = BTreeMap::from([("transitions".to_string(), "42".to_string())]);
        save(&path, &tensors(1.0), &meta).unwrap();
        assert_eq!(read_metadata(&path).unwrap(), meta);
        std::fs::write(&path, b"\x10\0\0\0\0\0\0\0{").unwrap();
        assert!(
            read_metadata(&path)
                .unwrap_err()
                .to_string()
                .contains("truncated")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn non_finite_weights_are_refused_naming_tensor_and_index() {
        let origin = Path::new("w.safetensors");
        let good = to_bytes(&tensors(1.0), &BTreeMap::new(), origin).unwrap();
        assert_eq!(from_bytes(&good, origin).unwrap().tensors.len(), 2);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let bytes = to_bytes(&tensors(bad), &BTreeMap::new(), origin).unwrap();
            let e = from_bytes(&bytes, origin).unwrap_err().to_string();
            assert!(
                e.contains("w.safetensors") && e.contains("\"a\"") && e.contains("index 7"),
                "{e}"
            );
        }
    }

    #[test]
    fn atomic_writes_leave_no_temp_file_and_stale_ones_are_swept() {
        let dir = std::env::temp_dir().join(format!("sscnav-ckpt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("checkpoint.safetensors");
        write_atomic(&path, b"abc").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"abc");
        // A write that fails (the destination is a directory) removes its temp file.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("x")).unwrap();
        let e = write_atomic(&blocked, b"abc").unwrap_err().to_string();
        assert!(e.contains("blocked"), "{e}");
        // Stale temps of killed writers go; other files stay.
        for pid in [12, 345] {
            std::fs::write(temp_path(&path, pid), b"junk").unwrap();
        }
        std::fs::write(dir.join("checkpoint.safetensors.notes.tmp"), b"keep").unwrap();
        assert_eq!(remove_stale_temps(&path), 2);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [
                "blocked",
                "checkpoint.safetensors",
                "checkpoint.safetensors.notes.tmp"
            ]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
