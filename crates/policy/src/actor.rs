//! A trained policy network as an [`Actor`], with checkpoint save/load.

use std::collections::BTreeMap;
use std::path::Path;

use funnel_core::seed::Rng;
use funnel_envs::{ActError, Actor, Batch};
use funnel_models::checkpoint::{self, CheckpointError};
use funnel_models::policy::{Head, PolicyHead, PolicyNet};
use funnel_models::random::init_var_store;
use funnel_models::tensor::{matrix, to_vec};
use tch::Device;
use tch::nn::VarStore;

/// A policy network and its parameters. A GMM head acts with a mode drawn by its weight from
/// the stream set by [`TorchPolicy::seed_acting`] (its most probable mode without one).
pub struct TorchPolicy {
    name: String,
    pub vs: VarStore,
    pub net: PolicyNet,
    obs_dim: usize,
    act_dim: usize,
    acting: Option<Rng>,
}

impl TorchPolicy {
    /// A freshly initialised policy with weights drawn from `rng`.
    pub fn new(
        name: &str,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[i64],
        head: impl Into<Head>,
        rng: &mut Rng,
    ) -> Self {
        let vs = VarStore::new(Device::Cpu);
        let net = PolicyNet::new(
            &(vs.root() / "policy"),
            obs_dim as i64,
            act_dim as i64,
            hidden,
            head,
        );
        init_var_store(&vs, rng);
        Self {
            name: name.to_string(),
            vs,
            net,
            obs_dim,
            act_dim,
            acting: None,
        }
    }

    /// Starts the stream a GMM head draws its modes from (the other heads ignore it).
    pub fn seed_acting(&mut self, seed: u64) {
        self.acting = Some(funnel_core::seed::rng(seed));
    }

    pub fn save(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        checkpoint::save(&self.vs, path, metadata)
    }

    pub fn load(&mut self, path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
        checkpoint::load(&mut self.vs, path)
    }
}

impl crate::Policy for TorchPolicy {
    fn save(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        TorchPolicy::save(self, path, metadata)
    }
}

impl Actor for TorchPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.obs_dim {
            return Err(format!(
                "policy '{}' expects {} observation columns, got {}",
                self.name, self.obs_dim, obs.cols
            )
            .into());
        }
        let x = matrix(&obs.data, obs.rows, obs.cols);
        let a = match (&mut self.acting, self.net.head()) {
            (Some(rng), PolicyHead::Gmm) => {
                use rand::Rng as _;
                let u: Vec<f32> = (0..obs.rows).map(|_| rng.random::<f32>()).collect();
                let u = tch::Tensor::from_slice(&u);
                tch::no_grad(|| self.net.act_drawn(&x, &u))
            }
            _ => tch::no_grad(|| self.net.act(&x)),
        };
        Ok(Batch {
            rows: obs.rows,
            cols: self.act_dim,
            data: to_vec(&a),
        })
    }
}
