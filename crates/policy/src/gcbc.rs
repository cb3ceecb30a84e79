//! Goal-conditioned BC with hindsight relabelling: the policy pi(a | s, g) learns from the demo
//! pairs (s_t, a_t) with the goal g = phi(s_t'), a state t' > t later in the same demo
//! (uniformly among s_{t+1} .. s_T, the episode's last state included), phi the observation
//! components that make the env's goal (`World::task_goal`: a maze's x, y; Fetch's object
//! position). Every epoch draws every row's goal anew. It acts with the task's own goal
//! appended to each observation. The same network, batch size and gradient steps as BC.

use std::collections::BTreeMap;
use std::path::Path;

use funnel_config::{ExperimentConfig, PolicyConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::{ActError, Actor, Batch, TaskGoal};
use funnel_models::checkpoint::CheckpointError;
use rand::Rng as _;

use crate::data::{Pairs, episode_ends};
use crate::resume::{Part, Saver};
use crate::{
    EpochLog, POLICY_PHASE, Policy, PolicyShape, TorchPolicy, TrainError, TrainInput, TrainLog,
    Trained, Trainer,
};

pub struct Gcbc {
    policy: PolicyConfig,
    /// The demo actions the policy learns (`[demos] labels`).
    labels: funnel_config::DemoLabels,
}

impl Gcbc {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            labels: cfg.demos.labels,
        }
    }
}

/// Checkpoint metadata keys of the goal a saved policy acts with.
const GOAL_INDICES_KEY: &str = "gcbc_goal_indices";
const GOAL_VALUE_KEY: &str = "gcbc_goal";

/// Hindsight goals: for each row `i`, the row `k` in `i..ends[i]` (uniform) whose next state
/// gives row i's goal, so that the goal is a state after row i's, in its episode.
pub fn relabel_rows(ends: &[usize], rng: &mut Rng) -> Vec<usize> {
    ends.iter()
        .enumerate()
        .map(|(i, &end)| rng.random_range(i..end.max(i + 1)))
        .collect()
}

/// The policy's inputs: each demo observation with its relabelled goal after it.
fn goal_inputs(
    obs: &[f32],
    next_obs: &[f32],
    dim: usize,
    goal: &TaskGoal,
    rows: &[usize],
) -> Vec<f32> {
    let mut x = Vec::with_capacity(rows.len() * (dim + goal.indices.len()));
    for (i, &k) in rows.iter().enumerate() {
        x.extend_from_slice(&obs[i * dim..(i + 1) * dim]);
        x.extend(goal.indices.iter().map(|&c| next_obs[k * dim + c]));
    }
    x
}

impl Trainer for Gcbc {
    fn name(&self) -> &'static str {
        "gcbc"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let goal = input.goal.clone().ok_or(TrainError::NoGoal {
            method: self.name(),
        })?;
        let d = input.demos;
        let (obs_dim, act_dim) = (d.meta.obs_dim, d.meta.act_dim);
        if let Some(&bad) = goal.indices.iter().find(|&&c| c >= obs_dim) {
            return Err(TrainError::BadGoal(format!(
                "component {bad} is outside the demos' {obs_dim} observation components"
            )));
        }
        let labels = d.labels(self.labels)?.to_vec();
        let ends = episode_ends(&d.episode);
        let mut init = seed::rng(seed::derive(input.seed, "policy-init"));
        let head = funnel_models::policy::Head::of(&self.policy);
        let mut net = TorchPolicy::new(
            self.name(),
            obs_dim + goal.indices.len(),
            act_dim,
            &self.policy.hidden,
            head,
            &mut init,
        );
        net.seed_acting(crate::acting_seed(input.seed));
        let mut opt = funnel_models::adam::Adam::new(&net.vs, self.policy.lr, 0.0);
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        let mut relabel = seed::rng(seed::derive(input.seed, "gcbc-relabel"));
        let mut log = TrainLog::new(self.name());
        let mut saver = Saver::new(input.checkpoint);
        let mut start = 0;
        if let Some(saved) = saver.saved()? {
            saved.expect_phase(&[POLICY_PHASE])?;
            saved.restore(
                &mut crate::resume::policy_parts(&net.vs, &mut opt, &mut batches),
                &mut [Part::Rng("gcbc-relabel", &mut relabel)],
            )?;
            log = saved.log();
            start = saved.stage.epoch;
        }
        for epoch in start..self.policy.epochs {
            let rows = relabel_rows(&ends, &mut relabel);
            let x = goal_inputs(&d.obs, &d.next_obs, obs_dim, &goal, &rows);
            let pairs = Pairs::new(&x, &labels, obs_dim + goal.indices.len(), act_dim);
            crate::supervised_epochs(
                &net.net,
                &net.vs,
                &mut opt,
                &pairs,
                &self.policy,
                &mut batches,
                epoch..epoch + 1,
                progress,
                &mut log,
                (
                    &mut saver,
                    POLICY_PHASE,
                    &mut [Part::Rng("gcbc-relabel", &mut relabel)],
                ),
            )?;
        }
        Ok(Trained {
            policy: Box::new(GoalPolicy { net, obs_dim, goal }),
            log,
        })
    }

    fn restore(&self, shape: &PolicyShape, path: &Path) -> Result<Box<dyn Policy>, TrainError> {
        let meta = funnel_models::checkpoint::metadata(path)?;
        let bad = |key: &str, problem: String| TrainError::CheckpointMetadata {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem,
        };
        let read = |key: &str| -> Result<&String, TrainError> {
            meta.get(key)
                .ok_or_else(|| bad(key, "is missing (not a gcbc checkpoint)".into()))
        };
        let indices: Vec<usize> = serde_json::from_str(read(GOAL_INDICES_KEY)?)
            .map_err(|e| bad(GOAL_INDICES_KEY, e.to_string()))?;
        let value: Vec<f32> = serde_json::from_str(read(GOAL_VALUE_KEY)?)
            .map_err(|e| bad(GOAL_VALUE_KEY, e.to_string()))?;
        if indices.len() != value.len() || indices.iter().any(|&c| c >= shape.obs_dim) {
            return Err(bad(
                GOAL_INDICES_KEY,
                format!(
                    "{indices:?} does not fit the goal {value:?} and {} observation components",
                    shape.obs_dim
                ),
            ));
        }
        let wide = PolicyShape {
            obs_dim: shape.obs_dim + indices.len(),
            ..*shape
        };
        let mut rng = seed::rng(0);
        let head = funnel_models::policy::Head::of(&self.policy);
        let mut net = TorchPolicy::new(
            self.name(),
            wide.obs_dim,
            shape.act_dim,
            &self.policy.hidden,
            head,
            &mut rng,
        );
        net.load(path)?;
        net.seed_acting(crate::acting_seed(shape.seed));
        Ok(Box::new(GoalPolicy {
            net,
            obs_dim: shape.obs_dim,
            goal: TaskGoal {
                indices,
                labels: Vec::new(),
                value,
            },
        }))
    }
}

/// A goal-conditioned policy acting with one goal: the task's.
pub struct GoalPolicy {
    net: TorchPolicy,
    obs_dim: usize,
    goal: TaskGoal,
}

impl GoalPolicy {
    /// The goal it acts with.
    pub fn goal(&self) -> &TaskGoal {
        &self.goal
    }
}

impl Policy for GoalPolicy {
    fn save(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let mut meta = metadata.clone();
        let indices = serde_json::to_string(&self.goal.indices).unwrap_or_default();
        let value = serde_json::to_string(&self.goal.value).unwrap_or_default();
        meta.insert(GOAL_INDICES_KEY.into(), indices);
        meta.insert(GOAL_VALUE_KEY.into(), value);
        self.net.save(path, &meta)
    }
}

impl Actor for GoalPolicy {
    fn name(&self) -> &str {
        "gcbc"
    }

    fn episodes(&mut self, rows: &funnel_envs::EpisodeRows<'_>) {
        self.net.episodes(rows);
    }

    /// Any goal made of the components it was trained with.
    fn retarget(&mut self, goal: &TaskGoal) -> bool {
        if goal.indices != self.goal.indices || goal.value.len() != self.goal.value.len() {
            return false;
        }
        self.goal.value.clone_from(&goal.value);
        true
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.obs_dim {
            return Err(format!(
                "gcbc expects {} observation columns, got {}",
                self.obs_dim, obs.cols
            )
            .into());
        }
        let cols = self.obs_dim + self.goal.value.len();
        let mut data = Vec::with_capacity(obs.rows * cols);
        for r in 0..obs.rows {
            data.extend_from_slice(obs.row(r));
            data.extend_from_slice(&self.goal.value);
        }
        self.net.act(&Batch {
            rows: obs.rows,
            cols,
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every relabelled goal comes from a later state of the same episode, and over many
    /// draws every later state of it is used.
    #[test]
    fn relabelled_goals_come_from_later_states_of_the_same_episode() {
        // episodes of 3, 1 and 4 rows
        let episode = [0, 0, 0, 1, 2, 2, 2, 2];
        let ends = episode_ends(&episode);
        assert_eq!(ends, vec![3, 3, 3, 4, 8, 8, 8, 8]);
        let mut rng = seed::rng(1);
        let mut seen = vec![std::collections::BTreeSet::new(); episode.len()];
        for _ in 0..200 {
            for (i, &k) in relabel_rows(&ends, &mut rng).iter().enumerate() {
                assert!(k >= i && k < ends[i], "row {i} relabelled with row {k}");
                assert_eq!(episode[k], episode[i]);
                seen[i].insert(k);
            }
        }
        for (i, s) in seen.iter().enumerate() {
            assert_eq!(s.len(), ends[i] - i, "row {i}: {s:?}");
        }
        // the goal is phi of that row's next state: x, y of a 3-d observation
        let goal = TaskGoal {
            indices: vec![0, 1],
            labels: vec!["x".into(), "y".into()],
            value: vec![9.0, 9.0],
        };
        let obs = [0.0, 0.0, 5.0, 1.0, 1.0, 5.0];
        let next_obs = [1.0, 1.0, 5.0, 2.0, 3.0, 5.0];
        let x = goal_inputs(&obs, &next_obs, 3, &goal, &[1, 1]);
        assert_eq!(x, vec![0.0, 0.0, 5.0, 2.0, 3.0, 1.0, 1.0, 5.0, 2.0, 3.0]);
    }
}
