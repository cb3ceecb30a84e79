//! GAIL-mixture: one discriminator of the pooled experts against the pooled rollouts (each
//! minibatch holds a batch of every expert and of every env, as RIME's code trains it); every
//! env is rewarded by it.

use funnel_config::adversarial::AdversarialMethod;

use crate::scheme::{Combine, Head, HeadId, Net, Scheme};

pub struct GailMixture;

impl Scheme for GailMixture {
    fn method(&self) -> AdversarialMethod {
        AdversarialMethod::GailMixture
    }

    fn nets(&self, n: usize) -> Vec<Net> {
        vec![Net {
            heads: vec![Head {
                pairs: (0..n).map(|k| (k, k)).collect(),
            }],
        }]
    }

    fn reward(&self, _n: usize, _env: usize) -> (Vec<HeadId>, Combine) {
        (vec![(0, 0)], Combine::Only)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_discriminator_pools_every_expert_and_every_env() {
        let nets = GailMixture.nets(3);
        assert_eq!(nets.len(), 1);
        assert_eq!(nets[0].heads.len(), 1);
        let pairs = &nets[0].heads[0].pairs;
        let mut experts: Vec<usize> = pairs.iter().map(|p| p.1).collect();
        let mut envs: Vec<usize> = pairs.iter().map(|p| p.0).collect();
        experts.sort();
        envs.sort();
        assert_eq!((experts, envs), (vec![0, 1, 2], vec![0, 1, 2]));
        for env in 0..3 {
            assert_eq!(GailMixture.reward(3, env).0, vec![(0, 0)]);
        }
    }
}
