//! A partially observed task: what a learner sees when an experiment config's `[learner]`
//! table hides observation components. The demos, the observation bounds and the task goal
//! are cut down to the visible components for training, and the trained policy is wrapped so
//! that it takes the env's whole observation and cuts it the same way: every method trains on
//! the cut without knowing it, while the env, its expert, its starts and the demo files keep
//! the whole observation (the expert needs the full state to act).

use std::collections::BTreeMap;

use funnel_config::LearnerConfig;
use funnel_envs::{ActError, Actor, Batch, EnvSpec, EpisodeRows, TaskGoal};
use funnel_experts::demos::DemoSet;

use crate::{Policy, TrainError};

/// Checkpoint metadata: the visible components (comma-separated indices) of a policy that
/// sees part of the observation, and the width of the whole observation.
pub const META_SHOWN: &str = "learner_obs";
pub const META_FULL: &str = "learner_obs_of";

/// The components of an observation of width `full` that a learner sees, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LearnerView {
    shown: Vec<usize>,
    full: usize,
}

impl LearnerView {
    /// What `cfg` leaves a learner of an env with `spec` to see; an error naming the pattern
    /// that matches no component, or when none would be left.
    pub fn new(spec: &EnvSpec, cfg: &LearnerConfig) -> Result<Self, TrainError> {
        let labels = &spec.obs_labels;
        let mut hidden = vec![false; labels.len()];
        for pattern in &cfg.hide {
            let matches = |label: &str| match pattern.strip_suffix('*') {
                Some(prefix) => label.starts_with(prefix),
                None => label == pattern,
            };
            let mut any = false;
            for (i, label) in labels.iter().enumerate() {
                if matches(label) {
                    hidden[i] = true;
                    any = true;
                }
            }
            if !any {
                return Err(TrainError::View(format!(
                    "`learner.hide`: `{pattern}` matches no observation component of env '{}' (they are: {})",
                    spec.id,
                    labels.join(", ")
                )));
            }
        }
        let shown: Vec<usize> = (0..labels.len()).filter(|&i| !hidden[i]).collect();
        if shown.is_empty() {
            return Err(TrainError::View(format!(
                "`learner.hide` hides every observation component of env '{}'",
                spec.id
            )));
        }
        Ok(Self {
            shown,
            full: labels.len(),
        })
    }

    /// The view of a run of `cfg` on an env with `spec`; `None` when the learner sees the
    /// whole observation.
    pub fn of(
        spec: &EnvSpec,
        cfg: &funnel_config::ExperimentConfig,
    ) -> Result<Option<Self>, TrainError> {
        cfg.learner.as_ref().map(|l| Self::new(spec, l)).transpose()
    }

    /// The visible components' indices in the env's observation, in order.
    pub fn shown(&self) -> &[usize] {
        &self.shown
    }

    /// The width of the env's whole observation.
    pub fn full(&self) -> usize {
        self.full
    }

    /// Rows of the whole width cut down to the visible components.
    fn cut(&self, rows: &[f32]) -> Vec<f32> {
        rows.chunks_exact(self.full)
            .flat_map(|row| self.shown.iter().map(|&i| row[i]))
            .collect()
    }

    /// `demos` as the learner sees them (observations and next observations cut).
    pub fn demos(&self, demos: &DemoSet) -> Result<DemoSet, TrainError> {
        if demos.meta.obs_dim != self.full {
            return Err(TrainError::View(format!(
                "the demos have observations of {} components, the env {}",
                demos.meta.obs_dim, self.full
            )));
        }
        let mut cut = demos.clone();
        cut.obs = self.cut(&demos.obs);
        cut.next_obs = self.cut(&demos.next_obs);
        cut.meta.obs_dim = self.shown.len();
        Ok(cut)
    }

    /// Per-component bounds of the visible components.
    pub fn bounds(&self, (low, high): (Vec<f32>, Vec<f32>)) -> (Vec<f32>, Vec<f32>) {
        (self.cut(&low), self.cut(&high))
    }

    /// The task goal in the learner's components; `None` when a goal component is hidden (a
    /// goal-conditioned policy could not tell it reached).
    pub fn goal(&self, goal: TaskGoal) -> Option<TaskGoal> {
        let indices = goal
            .indices
            .iter()
            .map(|&i| self.shown.iter().position(|&s| s == i))
            .collect::<Option<_>>()?;
        Some(TaskGoal { indices, ..goal })
    }

    /// `policy` (trained on the cut) as a policy of the whole observation.
    pub fn wrap(&self, policy: Box<dyn Policy>) -> Box<dyn Policy> {
        Box::new(Observing {
            inner: policy,
            view: self.clone(),
        })
    }

    /// The view the checkpoint at `path` was trained with, from its metadata `meta` (`None`:
    /// the whole observation).
    pub fn from_meta(
        path: &std::path::Path,
        meta: &BTreeMap<String, String>,
    ) -> Result<Option<Self>, TrainError> {
        let bad = |key: &str, problem: String| TrainError::CheckpointMetadata {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem,
        };
        let (shown, full) = match (meta.get(META_SHOWN), meta.get(META_FULL)) {
            (None, None) => return Ok(None),
            (Some(shown), Some(full)) => (shown, full),
            (None, Some(_)) => {
                return Err(bad(META_SHOWN, format!("is missing beside `{META_FULL}`")));
            }
            (Some(_), None) => {
                return Err(bad(META_FULL, format!("is missing beside `{META_SHOWN}`")));
            }
        };
        let full: usize = full
            .parse()
            .map_err(|_| bad(META_FULL, format!("is `{full}`, not a whole number")))?;
        let indices = shown
            .split(',')
            .map(|s| s.trim().parse::<usize>().ok().filter(|&i| i < full))
            .collect::<Option<Vec<_>>>()
            .filter(|s| !s.is_empty())
            .ok_or_else(|| {
                bad(
                    META_SHOWN,
                    format!("is `{shown}`, not indices below {full}"),
                )
            })?;
        Ok(Some(Self {
            shown: indices,
            full,
        }))
    }

    fn to_meta(&self, meta: &mut BTreeMap<String, String>) {
        let shown: Vec<String> = self.shown.iter().map(usize::to_string).collect();
        meta.insert(META_SHOWN.into(), shown.join(","));
        meta.insert(META_FULL.into(), self.full.to_string());
    }
}

/// A policy of the learner's components acting on the whole observation.
struct Observing {
    inner: Box<dyn Policy>,
    view: LearnerView,
}

impl Actor for Observing {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.view.full {
            return Err(format!(
                "this policy sees {} of {} observation components; got observations of {}",
                self.view.shown.len(),
                self.view.full,
                obs.cols
            )
            .into());
        }
        let cut = Batch {
            rows: obs.rows,
            cols: self.view.shown.len(),
            data: self.view.cut(&obs.data),
        };
        self.inner.act(&cut)
    }

    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.inner.episodes(rows);
    }

    fn retarget(&mut self, goal: &TaskGoal) -> bool {
        self.view
            .goal(goal.clone())
            .is_some_and(|g| self.inner.retarget(&g))
    }
}

impl Policy for Observing {
    fn save(
        &self,
        path: &std::path::Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), funnel_models::checkpoint::CheckpointError> {
        let mut metadata = metadata.clone();
        self.view.to_meta(&mut metadata);
        self.inner.save(path, &metadata)
    }
}
