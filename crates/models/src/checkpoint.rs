//! Checkpoints: every variable of a var store as an F32 safetensors tensor, plus string
//! metadata (env, config hash, seed, code version, ...). Readable from Python with
//! `safetensors.torch.load_file`; written to a temp file and renamed.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use tch::nn::VarStore;

use crate::tensor::to_vec;

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot write checkpoint {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode checkpoint {path}")]
    Encode {
        path: PathBuf,
        #[source]
        source: safetensors::SafeTensorError,
    },
    #[error("cannot save checkpoint {path}: variable `{name}` appears in two networks")]
    Duplicate { path: PathBuf, name: String },
    #[error("cannot read checkpoint {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("checkpoint {path} is not a valid safetensors file")]
    Decode {
        path: PathBuf,
        #[source]
        source: safetensors::SafeTensorError,
    },
    #[error("checkpoint {path} does not match the network: {message}")]
    Mismatch { path: PathBuf, message: String },
}

/// Saves every variable of `vs` with `metadata`.
pub fn save(
    vs: &VarStore,
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    save_many(&[vs], path, metadata)
}

/// Saves the variables of several var stores (their names must not collide) in one file.
pub fn save_many(
    stores: &[&VarStore],
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let mut vars: BTreeMap<String, tch::Tensor> = BTreeMap::new();
    for vs in stores {
        for (name, t) in vs.variables() {
            if vars.insert(name.clone(), t).is_some() {
                return Err(CheckpointError::Duplicate {
                    path: path.to_path_buf(),
                    name,
                });
            }
        }
    }
    save_named(&vars, path, metadata)
}

/// Saves named f32 tensors (any shape) with `metadata`, written to a temp file and renamed.
pub fn save_named(
    tensors: &BTreeMap<String, tch::Tensor>,
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let werr = |source| CheckpointError::Write {
        path: path.to_path_buf(),
        source,
    };
    let encode = |source| CheckpointError::Encode {
        path: path.to_path_buf(),
        source,
    };
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(name, t)| {
            let shape = t.size().iter().map(|&d| d as usize).collect();
            let bytes = to_vec(t).iter().flat_map(|x| x.to_le_bytes()).collect();
            (name.clone(), shape, bytes)
        })
        .collect();
    let views = data
        .iter()
        .map(|(n, s, b)| TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(encode)?;
    let info: HashMap<String, String> = metadata.clone().into_iter().collect();
    let bytes = safetensors::serialize(views, Some(info)).map_err(encode)?;
    funnel_core::fs::write_atomic(path, &bytes).map_err(werr)
}

/// Every tensor of the checkpoint at `path` by name (F32 only), and its metadata.
pub fn load_named(path: &Path) -> Result<Named, CheckpointError> {
    read(path, |st, metadata| {
        let mut tensors = BTreeMap::new();
        for (name, t) in st.tensors() {
            if t.dtype() != Dtype::F32 {
                return Err(CheckpointError::Mismatch {
                    path: path.to_path_buf(),
                    message: format!("`{name}` is {:?}, not F32", t.dtype()),
                });
            }
            let shape: Vec<i64> = t.shape().iter().map(|&d| d as i64).collect();
            tensors.insert(
                name,
                tch::Tensor::from_slice(&f32_values(t.data())).view(shape.as_slice()),
            );
        }
        Ok(Named { tensors, metadata })
    })
}

/// `f` of the decoded safetensors file at `path` and its metadata.
fn read<T>(
    path: &Path,
    f: impl FnOnce(&SafeTensors, BTreeMap<String, String>) -> Result<T, CheckpointError>,
) -> Result<T, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let metadata = header_metadata(&bytes, path)?;
    let st = SafeTensors::deserialize(&bytes).map_err(|source| CheckpointError::Decode {
        path: path.to_path_buf(),
        source,
    })?;
    f(&st, metadata)
}

/// What [`load_named`] reads: the tensors by name and the metadata.
#[derive(Debug)]
pub struct Named {
    pub tensors: BTreeMap<String, tch::Tensor>,
    pub metadata: BTreeMap<String, String>,
}

fn f32_values(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// The metadata of the checkpoint at `path`, without loading its tensors.
pub fn metadata(path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    header_metadata(&bytes, path)
}

/// The string metadata in the header of the safetensors `bytes` (read from `path`).
fn header_metadata(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|source| CheckpointError::Decode {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect())
}

/// Loads a checkpoint into `vs` (every variable must be present with its shape) and returns
/// its metadata.
pub fn load(vs: &mut VarStore, path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
    read(path, |st, metadata| {
        let mismatch = |message: String| CheckpointError::Mismatch {
            path: path.to_path_buf(),
            message,
        };
        for (name, mut var) in vs.variables() {
            let t = st
                .tensor(&name)
                .map_err(|_| mismatch(format!("variable `{name}` is missing")))?;
            let want: Vec<usize> = var.size().iter().map(|&d| d as usize).collect();
            if t.dtype() != Dtype::F32 || t.shape() != want.as_slice() {
                return Err(mismatch(format!(
                    "`{name}` is {:?} {:?}, the network has F32 {want:?}",
                    t.dtype(),
                    t.shape()
                )));
            }
            let values = f32_values(t.data());
            let src = tch::Tensor::from_slice(&values).view(var.size().as_slice());
            tch::no_grad(|| var.copy_(&src));
        }
        Ok(metadata)
    })
}
