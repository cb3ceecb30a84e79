//! mjrl Gaussian-MLP policies: the pretrained DAPG policy for Adroit Relocate, the expert of
//! the BMIL paper's Relocate row (public repository aravindr93/hand_dapg,
//! `dapg/policies/relocate-v0.pickle`, Apache-2.0).
//!
//! The file is third-party data: funnel reads it at run time from a path and never ships it
//! or anything made from it. The path: `$FUNNEL_RELOCATE_EXPERT`, else
//! `../shared/experts/relocate-v0.pickle` beside the checkout, or a path ending in `.pickle`
//! given as the expert's name. The file is an mjrl pickle (torch tensors inside); the stdlib
//! Python script `scripts/mjrl_to_safetensors.py` turns it into plain tensors once, cached
//! under `.deps/experts/` by the pickle's content hash.
//!
//! The policy (mjrl `MLP`): `h = (obs - in_shift) / (in_scale + 1e-8)`, two tanh layers of 32,
//! `mean = (W h + b) * out_scale + out_shift`; stochastic actions add `exp(log_std) N(0, 1)`.
//! Actions are clipped to [-1, 1].

use std::path::{Path, PathBuf};

use funnel_core::seed::Rng;
use funnel_envs::adroit::AdroitWorld;
use funnel_envs::{ActError, Actor, Batch, World};
use rand_distr::{Distribution as _, StandardNormal};
use safetensors::SafeTensors;
use safetensors::tensor::Dtype;

use crate::ExpertError;

/// Where the file comes from, for messages.
pub const SOURCE: &str = "dapg/policies/relocate-v0.pickle of the public repository aravindr93/hand_dapg (commit 9a1de23, Apache-2.0; sha256 41432c3125c97a8eb101d5d482f062b1f9bb72239a3abccae7428ef0e66413fc)";

/// The environment variable that names the pickle's path.
pub const PATH_VAR: &str = "FUNNEL_RELOCATE_EXPERT";

/// The pickle's path: `$FUNNEL_RELOCATE_EXPERT`, else `../shared/experts/relocate-v0.pickle`
/// beside the checkout.
pub fn default_path() -> PathBuf {
    match std::env::var_os(PATH_VAR) {
        Some(p) => PathBuf::from(p),
        None => funnel_core::paths::checkout()
            .join("..")
            .join("shared")
            .join("experts")
            .join("relocate-v0.pickle"),
    }
}

/// Whether `name` names a DAPG pickle rather than a built-in expert.
pub fn is_path(name: &str) -> bool {
    name.ends_with(".pickle")
}

/// How the expert acts.
#[derive(Debug)]
enum Mode {
    Mean,
    Sample(Box<Rng>),
}

/// The DAPG policy as an actor: its mean action, or draws from its Gaussian.
pub struct DapgExpert {
    /// Layers (weight row-major [out, in], bias, out, in).
    layers: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
    in_shift: Vec<f32>,
    in_scale: Vec<f32>,
    out_shift: Vec<f32>,
    out_scale: Vec<f32>,
    std: Vec<f32>,
    mode: Mode,
    name: String,
}

impl DapgExpert {
    pub const NAME: &'static str = "dapg";

    /// The Relocate worlds.
    pub fn supports(world: &dyn World) -> bool {
        world.as_any().downcast_ref::<AdroitWorld>().is_some()
    }

    /// Reads the policy at `pickle` (converting it once) for `world`, acting by its mean; with
    /// `sample_seed`, drawing from its Gaussian with that seed.
    pub fn load(
        world: &dyn World,
        pickle: &Path,
        sample_seed: Option<u64>,
    ) -> Result<Self, ExpertError> {
        let env = world.spec().id.clone();
        let fail = |message: String| ExpertError::Dapg {
            env: env.clone(),
            path: pickle.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(pickle).map_err(|e| {
            fail(format!(
                "cannot read it ({e}). The expert is third-party data that funnel does not ship: download {SOURCE}, then put it at {} or name its path in ${PATH_VAR}",
                default_path().display()
            ))
        })?;
        let hash = funnel_core::hash::short_hash(&bytes);
        let converted = funnel_core::paths::deps_dir()
            .join("experts")
            .join(format!("relocate-{hash}.safetensors"));
        if !converted.is_file() {
            convert(pickle, &converted).map_err(fail)?;
        }
        let data = std::fs::read(&converted)
            .map_err(|e| fail(format!("reading {}: {e}", converted.display())))?;
        let mut expert = Self::from_safetensors(&data)
            .map_err(|m| fail(format!("{} (converted from it): {m}", converted.display())))?;
        let spec = world.spec();
        let (obs_dim, act_dim) = (expert.in_shift.len(), expert.out_shift.len());
        if (obs_dim, act_dim) != (spec.obs_dim, spec.act_dim) {
            return Err(fail(format!(
                "a policy of {obs_dim} observations and {act_dim} actions; env '{}' has {} and {}",
                spec.id, spec.obs_dim, spec.act_dim
            )));
        }
        if let Some(seed) = sample_seed {
            expert.mode = Mode::Sample(Box::new(funnel_core::seed::rng(seed)));
            expert.name = format!("{}-sampled", Self::NAME);
        }
        expert.name = format!("{}-{}", expert.name, &hash[..8]);
        Ok(expert)
    }

    fn from_safetensors(data: &[u8]) -> Result<Self, String> {
        let st = SafeTensors::deserialize(data).map_err(|e| e.to_string())?;
        let tensor = |name: &str, shape: &[usize]| -> Result<Vec<f32>, String> {
            let t = st.tensor(name).map_err(|_| format!("no tensor `{name}`"))?;
            if t.dtype() != Dtype::F32 || t.shape() != shape {
                return Err(format!(
                    "`{name}` is {:?} {:?}, expected F32 {shape:?}",
                    t.dtype(),
                    t.shape()
                ));
            }
            Ok(t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        let width = |name: &str, axis: usize| -> Result<usize, String> {
            let t = st.tensor(name).map_err(|_| format!("no tensor `{name}`"))?;
            t.shape()
                .get(axis)
                .copied()
                .ok_or_else(|| format!("`{name}` has no axis {axis}"))
        };
        let mut layers = Vec::new();
        let mut fan_in = width("in_shift", 0)?;
        for i in 0.. {
            let (w, b) = (format!("w{i}"), format!("b{i}"));
            if st.tensor(&w).is_err() {
                break;
            }
            let out = width(&w, 0)?;
            layers.push((
                tensor(&w, &[out, fan_in])?,
                tensor(&b, &[out])?,
                out,
                fan_in,
            ));
            fan_in = out;
        }
        if layers.is_empty() {
            return Err("no layers (`w0`, `b0`, ...)".into());
        }
        let obs_dim = width("in_shift", 0)?;
        Ok(Self {
            layers,
            in_shift: tensor("in_shift", &[obs_dim])?,
            in_scale: tensor("in_scale", &[obs_dim])?,
            out_shift: tensor("out_shift", &[fan_in])?,
            out_scale: tensor("out_scale", &[fan_in])?,
            std: tensor("log_std", &[fan_in])?
                .iter()
                .map(|l| l.exp())
                .collect(),
            mode: Mode::Mean,
            name: Self::NAME.to_string(),
        })
    }

    /// The mean action of one observation.
    fn mean(&self, obs: &[f32], out: &mut Vec<f32>) {
        let mut h: Vec<f32> = obs
            .iter()
            .zip(self.in_shift.iter().zip(&self.in_scale))
            .map(|(o, (s, c))| (o - s) / (c + 1e-8))
            .collect();
        let last = self.layers.len() - 1;
        for (i, (w, b, n_out, n_in)) in self.layers.iter().enumerate() {
            let mut next = b.clone();
            for (r, v) in next.iter_mut().enumerate() {
                *v += w[r * n_in..(r + 1) * n_in]
                    .iter()
                    .zip(&h)
                    .map(|(a, x)| a * x)
                    .sum::<f32>();
                if i < last {
                    *v = v.tanh();
                }
            }
            debug_assert_eq!(next.len(), *n_out);
            h = next;
        }
        out.extend(
            h.iter()
                .zip(self.out_scale.iter().zip(&self.out_shift))
                .map(|(v, (s, m))| v * s + m),
        );
    }
}

/// Runs `scripts/mjrl_to_safetensors.py` (Python's standard library only) from `pickle`
/// into `out`, which it writes whole or not at all.
fn convert(pickle: &Path, out: &Path) -> Result<(), String> {
    let script = funnel_core::paths::checkout()
        .join("scripts")
        .join("mjrl_to_safetensors.py");
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    }
    tracing::info!(from = %pickle.display(), to = %out.display(), "converting the DAPG policy");
    let run = std::process::Command::new("python3")
        .arg(&script)
        .arg(pickle)
        .arg(out)
        .output()
        .map_err(|e| format!("running python3 {}: {e}", script.display()))?;
    if !run.status.success() {
        return Err(format!(
            "{} could not read it: {}",
            script.display(),
            String::from_utf8_lossy(&run.stderr).trim()
        ));
    }
    Ok(())
}

impl Actor for DapgExpert {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        let (od, ad) = (self.in_shift.len(), self.out_shift.len());
        if obs.cols != od {
            return Err(
                format!("observations of width {}, the policy takes {od}", obs.cols).into(),
            );
        }
        let mut data = Vec::with_capacity(obs.rows * ad);
        for r in 0..obs.rows {
            self.mean(obs.row(r), &mut data);
        }
        if let Mode::Sample(rng) = &mut self.mode {
            for row in data.chunks_exact_mut(ad) {
                for (a, s) in row.iter_mut().zip(&self.std) {
                    let z: f32 = StandardNormal.sample(&mut **rng);
                    *a += s * z;
                }
            }
        }
        for a in &mut data {
            *a = a.clamp(-1.0, 1.0);
        }
        Ok(Batch {
            rows: obs.rows,
            cols: ad,
            data,
        })
    }
}
