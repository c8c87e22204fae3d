//! The files under a checkpoint and a policy: named tensors in safetensors files, each
//! read back checked like a message (type, size, finite and bounded weights, the file named
//! in every error), and the checkpoint directory with its JSON manifest.
//!
//! [`crate::checkpoint`] (a run's whole state) and [`crate::policy`] (a trained actor) are
//! both written in these terms; neither needs the other.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use liayn_core::nets::ParamSet;
use liayn_core::optim::{Adam, AdamState};
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use serde_json::Value;

use crate::error::{ckpt_err, io_err, Result};

/// The manifest's format version.
pub const FORMAT_VERSION: u64 = 1;

/// Named tensors on their way to or from a safetensors file.
#[derive(Default)]
pub(crate) struct Tensors {
    map: BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>,
}

impl Tensors {
    pub(crate) fn f32(&mut self, name: impl Into<String>, shape: Vec<usize>, data: &[f32]) {
        let bytes = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.map.insert(name.into(), (Dtype::F32, shape, bytes));
    }
    pub(crate) fn f64(&mut self, name: impl Into<String>, data: &[f64]) {
        let bytes = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.map
            .insert(name.into(), (Dtype::F64, vec![data.len()], bytes));
    }
    pub(crate) fn u8(&mut self, name: impl Into<String>, data: Vec<u8>) {
        self.map
            .insert(name.into(), (Dtype::U8, vec![data.len()], data));
    }
    pub(crate) fn params(&mut self, prefix: &str, p: &ParamSet) -> Result<()> {
        for (v, n) in p.vars().iter().zip(p.names()) {
            let data = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            self.f32(format!("{prefix}/{n}"), v.dims().to_vec(), &data);
        }
        Ok(())
    }
    pub(crate) fn adam(&mut self, prefix: &str, a: &Adam) -> Result<()> {
        for (i, (m, v)) in a.moments()?.into_iter().enumerate() {
            self.f32(format!("{prefix}.m.{i}"), vec![m.len()], m);
            self.f32(format!("{prefix}.v.{i}"), vec![v.len()], v);
        }
        Ok(())
    }
    pub(crate) fn write(&self, path: &Path) -> Result<()> {
        self.write_with(path, None)
    }
    /// Writes the file with `metadata` in its header.
    pub(crate) fn write_with(
        &self,
        path: &Path,
        metadata: Option<std::collections::HashMap<String, String>>,
    ) -> Result<()> {
        let views: Vec<(String, TensorView<'_>)> = self
            .map
            .iter()
            .map(|(k, (dt, shape, bytes))| {
                Ok((
                    k.clone(),
                    TensorView::new(*dt, shape.clone(), bytes)
                        .map_err(|e| ckpt_err(path, e.to_string()))?,
                ))
            })
            .collect::<Result<_>>()?;
        safetensors::serialize_to_file(views, metadata, path)
            .map_err(|e| ckpt_err(path, e.to_string()))
    }
}

/// The largest weight magnitude a file's network may hold. Trained weights here stay far
/// below 1e3; a larger one is a damaged or foreign file, not a network to act with.
pub const MAX_WEIGHT_MAGNITUDE: f32 = 1e6;

/// Refuses network weights that are not finite or absurdly large, naming the file, the
/// tensor and the value: a file is checked like a weights message.
pub(crate) fn check_weights(path: &Path, name: &str, data: &[f32]) -> Result<()> {
    if let Some(j) = data.iter().position(|x| !x.is_finite()) {
        return Err(ckpt_err(path, format!("tensor {name}: value {j} is {}", data[j])));
    }
    if let Some(j) = data.iter().position(|x| x.abs() > MAX_WEIGHT_MAGNITUDE) {
        return Err(ckpt_err(
            path,
            format!("tensor {name}: value {j} is {:e}, beyond +-{MAX_WEIGHT_MAGNITUDE:e}", data[j]),
        ));
    }
    Ok(())
}

/// A loaded safetensors file with typed accessors that name what is missing.
pub(crate) struct Loaded<'a> {
    pub(crate) st: SafeTensors<'a>,
    pub(crate) path: &'a Path,
}

impl Loaded<'_> {
    pub(crate) fn view(&self, name: &str, dt: Dtype) -> Result<TensorView<'_>> {
        let v = self
            .st
            .tensor(name)
            .map_err(|e| ckpt_err(self.path, format!("tensor {name}: {e}")))?;
        if v.dtype() != dt {
            return Err(ckpt_err(
                self.path,
                format!("tensor {name} is {:?}, expected {dt:?}", v.dtype()),
            ));
        }
        Ok(v)
    }
    pub(crate) fn f32(&self, name: &str) -> Result<Vec<f32>> {
        let v = self.view(name, Dtype::F32)?;
        Ok(v.data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }
    pub(crate) fn f64(&self, name: &str) -> Result<Vec<f64>> {
        let v = self.view(name, Dtype::F64)?;
        Ok(v.data()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
            .collect())
    }
    pub(crate) fn u8(&self, name: &str) -> Result<Vec<u8>> {
        Ok(self.view(name, Dtype::U8)?.data().to_vec())
    }
    pub(crate) fn params(&self, prefix: &str, p: &ParamSet) -> Result<()> {
        for (v, n) in p.vars().iter().zip(p.names()) {
            let name = format!("{prefix}/{n}");
            let data = self.f32(&name)?;
            if data.len() != v.elem_count() {
                return Err(ckpt_err(
                    self.path,
                    format!(
                        "tensor {name} has {} values, the network {}",
                        data.len(),
                        v.elem_count()
                    ),
                ));
            }
            check_weights(self.path, &name, &data)?;
            v.set(&Tensor::from_vec(data, v.shape(), &Device::Cpu)?)?;
        }
        Ok(())
    }
    pub(crate) fn adam(&self, prefix: &str, a: &mut Adam, t: u64) -> Result<()> {
        let n = a.tensor_count();
        let mut s = AdamState {
            t,
            m: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
        };
        for i in 0..n {
            for (kind, out) in [("m", &mut s.m), ("v", &mut s.v)] {
                let name = format!("{prefix}.{kind}.{i}");
                let data = self.f32(&name)?;
                if let Some(j) = data.iter().position(|x| !x.is_finite()) {
                    return Err(ckpt_err(self.path, format!("tensor {name}: value {j} is {}", data[j])));
                }
                out.push(data);
            }
        }
        Ok(a.set_state(s)?)
    }
}

/// The checkpoint directory `path` names: a checkpoint itself (has `manifest.json`), or a run
/// directory / its `checkpoints/` folder (then the one `latest` names).
pub fn resolve(path: &Path) -> Result<PathBuf> {
    if path.join("manifest.json").is_file() {
        return Ok(path.to_owned());
    }
    for root in [path.join("checkpoints"), path.to_owned()] {
        let latest = root.join("latest");
        if latest.is_file() {
            let name = std::fs::read_to_string(&latest).map_err(io_err(&latest))?;
            let dir = root.join(name.trim());
            if dir.join("manifest.json").is_file() {
                return Ok(dir);
            }
            return Err(ckpt_err(
                &latest,
                format!("names {}, which holds no checkpoint", dir.display()),
            ));
        }
    }
    Err(ckpt_err(
        path,
        "neither a checkpoint (manifest.json) nor a run directory with checkpoints/latest",
    ))
}

pub(crate) fn read_manifest(dir: &Path) -> Result<Value> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let m: Value = serde_json::from_str(&text).map_err(|e| ckpt_err(&path, e.to_string()))?;
    if m["format_version"].as_u64() != Some(FORMAT_VERSION) {
        return Err(ckpt_err(
            &path,
            format!(
                "format version {}, this trainer reads {FORMAT_VERSION}",
                m["format_version"]
            ),
        ));
    }
    Ok(m)
}
