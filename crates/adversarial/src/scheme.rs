//! What makes the adversarial methods differ: which discriminators they train on which data,
//! and how the discriminators' rewards become the reward of each sampled env. One method =
//! one file implementing [`Scheme`] + one arm in [`scheme`].

use funnel_config::adversarial::AdversarialMethod;

/// A discriminator head: the (env, expert) pairs it separates, trained on all of them at once
/// (one pair: env `i`'s rollouts against expert `j`'s demos).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Head {
    pub pairs: Vec<(usize, usize)>,
}

/// A network of one or more heads that share a trunk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Net {
    pub heads: Vec<Head>,
}

impl Net {
    /// A network of one head separating env `env` from expert `expert`.
    pub fn pair(env: usize, expert: usize) -> Self {
        Self {
            heads: vec![Head {
                pairs: vec![(env, expert)],
            }],
        }
    }
}

/// A head of a network: `(network, head)`.
pub type HeadId = (usize, usize);

/// How the normalised rewards of several heads make one reward per step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combine {
    /// One head; its reward.
    Only,
    /// The minimum over the heads, step by step.
    Min,
    /// The head whose rewards over the rollout are lowest on average (the whole rollout).
    LowestMean,
}

impl Combine {
    /// The rewards of one env's steps from each head's (`per_head[h][step]`), and the
    /// index of the head chosen when the rule chooses one.
    pub fn apply(self, per_head: &[Vec<f32>]) -> (Vec<f32>, Option<usize>) {
        assert!(!per_head.is_empty(), "a reward needs a head");
        match self {
            Combine::Only => (per_head[0].clone(), Some(0)),
            Combine::Min => {
                let mut out = per_head[0].clone();
                for h in &per_head[1..] {
                    for (o, x) in out.iter_mut().zip(h) {
                        *o = o.min(*x);
                    }
                }
                (out, None)
            }
            Combine::LowestMean => {
                let mean = |v: &[f32]| v.iter().map(|&x| f64::from(x)).sum::<f64>();
                let best = (0..per_head.len())
                    .min_by(|&a, &b| mean(&per_head[a]).total_cmp(&mean(&per_head[b])))
                    .unwrap_or(0);
                (per_head[best].clone(), Some(best))
            }
        }
    }
}

/// An adversarial method over `n` sampled envs (each with its expert, env `i` with expert
/// `i`).
pub trait Scheme: Send + Sync {
    fn method(&self) -> AdversarialMethod;
    /// The discriminator networks to train.
    fn nets(&self, n: usize) -> Vec<Net>;
    /// The heads whose rewards make env `env`'s reward, and how they combine.
    fn reward(&self, n: usize, env: usize) -> (Vec<HeadId>, Combine);
}

/// The scheme of `method` (`None` for `bc-pooled`, which trains no discriminator).
pub fn scheme(method: AdversarialMethod) -> Option<Box<dyn Scheme>> {
    Some(match method {
        AdversarialMethod::GailSingle => Box::new(crate::gail_single::GailSingle),
        AdversarialMethod::GailMixture => Box::new(crate::gail_mixture::GailMixture),
        AdversarialMethod::Omme => Box::new(crate::omme::Omme),
        AdversarialMethod::Rime => Box::new(crate::rime::Rime),
        AdversarialMethod::RimeWsd => Box::new(crate::rime_wsd::RimeWsd),
        AdversarialMethod::BcPooled => return None,
    })
}

/// The N x N single-head networks `D_ij` (env `i` against expert `j`), network `i * n + j`:
/// RIME's and OMME's.
pub(crate) fn all_pairs(n: usize) -> Vec<Net> {
    (0..n)
        .flat_map(|i| (0..n).map(move |j| Net::pair(i, j)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_is_step_by_step_and_lowest_mean_takes_a_whole_head() {
        let heads = vec![vec![1.0, 5.0, 2.0], vec![3.0, 0.0, 4.0]];
        assert_eq!(Combine::Min.apply(&heads), (vec![1.0, 0.0, 2.0], None));
        // means 8/3 and 7/3: the second head, all of it
        assert_eq!(
            Combine::LowestMean.apply(&heads),
            (vec![3.0, 0.0, 4.0], Some(1))
        );
        assert_eq!(Combine::Only.apply(&heads[..1]).0, heads[0]);
    }

    /// Every env is rewarded, every head that rewards exists, and every head trains on the
    /// env it rewards.
    #[test]
    fn every_scheme_is_consistent() {
        for method in AdversarialMethod::ALL {
            let Some(s) = scheme(method) else {
                assert_eq!(method, AdversarialMethod::BcPooled);
                continue;
            };
            assert_eq!(s.method(), method);
            for n in 1..=4 {
                let nets = s.nets(n);
                for env in 0..n {
                    let (heads, combine) = s.reward(n, env);
                    assert!(!heads.is_empty(), "{method} n {n} env {env}");
                    if combine == Combine::Only {
                        assert_eq!(heads.len(), 1, "{method}");
                    }
                    for (net, head) in heads {
                        let h = &nets[net].heads[head];
                        assert!(
                            h.pairs.iter().any(|&(e, _)| e == env),
                            "{method}: head ({net}, {head}) rewards env {env} without its data"
                        );
                    }
                }
            }
        }
    }
}
