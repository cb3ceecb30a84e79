//! OMME (the RIME paper's baseline): RIME's N x N discriminators, but env `i` is rewarded by
//! one of them per rollout: the `D_ij` whose (normalised) rewards over env `i`'s rollout are
//! lowest on average.

use funnel_config::adversarial::AdversarialMethod;

use crate::scheme::{Combine, HeadId, Net, Scheme, all_pairs};

pub struct Omme;

impl Scheme for Omme {
    fn method(&self) -> AdversarialMethod {
        AdversarialMethod::Omme
    }

    fn nets(&self, n: usize) -> Vec<Net> {
        all_pairs(n)
    }

    fn reward(&self, n: usize, env: usize) -> (Vec<HeadId>, Combine) {
        (
            (0..n).map(|j| (env * n + j, 0)).collect(),
            Combine::LowestMean,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_i_takes_its_lowest_discriminator_for_the_whole_rollout() {
        let (heads, combine) = Omme.reward(3, 2);
        assert_eq!(heads, vec![(6, 0), (7, 0), (8, 0)]);
        assert_eq!(combine, Combine::LowestMean);
        assert_eq!(Omme.nets(3)[7].heads[0].pairs, vec![(2, 1)]);
    }
}
