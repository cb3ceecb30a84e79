//! GAIL-single: one discriminator per sampled env, env `i`'s rollouts against expert `i`'s
//! demos; env `i` is rewarded by its own.

use funnel_config::adversarial::AdversarialMethod;

use crate::scheme::{Combine, HeadId, Net, Scheme};

pub struct GailSingle;

impl Scheme for GailSingle {
    fn method(&self) -> AdversarialMethod {
        AdversarialMethod::GailSingle
    }

    fn nets(&self, n: usize) -> Vec<Net> {
        (0..n).map(|i| Net::pair(i, i)).collect()
    }

    fn reward(&self, _n: usize, env: usize) -> (Vec<HeadId>, Combine) {
        (vec![(env, 0)], Combine::Only)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_env_has_its_own_expert() {
        let nets = GailSingle.nets(3);
        assert_eq!(nets.len(), 3);
        for (i, net) in nets.iter().enumerate() {
            assert_eq!(net.heads[0].pairs, vec![(i, i)]);
        }
        assert_eq!(GailSingle.reward(3, 2).0, vec![(2, 0)]);
    }
}
