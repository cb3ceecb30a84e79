//! RIME+WSD: RIME with weight-shared discriminators: per env `i` one network, a shared trunk
//! and head `j` separating env `i`'s rollouts from expert `j`'s demos (each head with its own
//! optimiser over the trunk and itself, stepped in turn on the same policy minibatch); env
//! `i`'s reward is the minimum over its heads.

use funnel_config::adversarial::AdversarialMethod;

use crate::scheme::{Combine, Head, HeadId, Net, Scheme};

pub struct RimeWsd;

impl Scheme for RimeWsd {
    fn method(&self) -> AdversarialMethod {
        AdversarialMethod::RimeWsd
    }

    fn nets(&self, n: usize) -> Vec<Net> {
        (0..n)
            .map(|i| Net {
                heads: (0..n)
                    .map(|j| Head {
                        pairs: vec![(i, j)],
                    })
                    .collect(),
            })
            .collect()
    }

    fn reward(&self, n: usize, env: usize) -> (Vec<HeadId>, Combine) {
        ((0..n).map(|j| (env, j)).collect(), Combine::Min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_shared_network_per_env_with_a_head_per_expert() {
        let nets = RimeWsd.nets(2);
        assert_eq!(nets.len(), 2);
        assert_eq!(nets[1].heads.len(), 2);
        assert_eq!(nets[1].heads[0].pairs, vec![(1, 0)]);
        assert_eq!(RimeWsd.reward(2, 1), (vec![(1, 0), (1, 1)], Combine::Min));
    }
}
