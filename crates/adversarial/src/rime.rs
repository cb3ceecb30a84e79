//! RIME (Chae et al. 2022): N x N discriminators `D_ij`, env `i`'s rollouts against expert
//! `j`'s demos; env `i`'s reward at each step is the minimum over `j` of `D_ij`'s (each
//! normalised by its own return statistics first), so that the policy is rewarded only for
//! what every expert would do.

use funnel_config::adversarial::AdversarialMethod;

use crate::scheme::{Combine, HeadId, Net, Scheme, all_pairs};

pub struct Rime;

impl Scheme for Rime {
    fn method(&self) -> AdversarialMethod {
        AdversarialMethod::Rime
    }

    fn nets(&self, n: usize) -> Vec<Net> {
        all_pairs(n)
    }

    fn reward(&self, n: usize, env: usize) -> (Vec<HeadId>, Combine) {
        ((0..n).map(|j| (env * n + j, 0)).collect(), Combine::Min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_i_takes_the_minimum_over_its_row_of_discriminators() {
        let nets = Rime.nets(2);
        assert_eq!(nets.len(), 4);
        let (heads, combine) = Rime.reward(2, 1);
        assert_eq!(combine, Combine::Min);
        let pairs: Vec<(usize, usize)> = heads
            .iter()
            .map(|&(net, head)| nets[net].heads[head].pairs[0])
            .collect();
        assert_eq!(pairs, vec![(1, 0), (1, 1)]);
        // the reward is the smaller of the two, step by step
        let r = combine.apply(&[vec![0.5, 2.0], vec![1.0, 0.25]]).0;
        assert_eq!(r, vec![0.5, 0.25]);
    }
}
