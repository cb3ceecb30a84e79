//! `configs/rl/<name>.toml`: one reinforcement-learning run (`funnel rl train`).
//!
//! ```toml
//! env = "hopper"
//! algorithm = "ppo"
//! total_steps = 1_000_000
//! [ppo]          # every field optional: CleanRL's ppo_continuous_action.py defaults
//! update_epochs = 10
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{ConfigError, FieldError};

/// The RL algorithms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    Ppo,
    Sac,
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Algorithm::Ppo => "ppo",
            Algorithm::Sac => "sac",
        })
    }
}

/// One RL run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlConfig {
    /// The env id (`configs/envs/<env>.toml`); its reward and termination are the task.
    pub env: String,
    /// More envs the run also trains in (PPO), of `env`'s observation and action shapes:
    /// `num_envs` envs of each beside `env`'s, their episodes in every rollout (one walker
    /// for several mazes). The policy is `env`'s and is evaluated there.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub also: Vec<String>,
    pub algorithm: Algorithm,
    /// Env steps over all parallel envs.
    pub total_steps: u64,
    /// Episodes with the deterministic policy after training, for the final score.
    #[serde(default = "default_eval_episodes")]
    pub eval_episodes: usize,
    #[serde(default)]
    pub ppo: Option<PpoConfig>,
    #[serde(default)]
    pub sac: Option<SacConfig>,
    /// Train on a shaped task instead of the env's own reward and end (the final
    /// evaluation still runs the env's own task).
    #[serde(default)]
    pub task: Option<TaskConfig>,
}

/// A shaped task (the reference's point-maze training tasks): the agent aims at the next
/// waypoint, passed within `radius`, then at the goal; the reward per step is minus the path
/// still to go (to the point aimed at, then along the later waypoints to the goal) divided by
/// `distance_scale`, and `goal_reward` on reaching the goal within `radius`, which ends the
/// episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Points (x, y) to pass in order before the goal.
    #[serde(default)]
    pub waypoints: Vec<[f64; 2]>,
    pub goal: [f64; 2],
    #[serde(default = "default_task_radius")]
    pub radius: f64,
    #[serde(default = "default_distance_scale")]
    pub distance_scale: f64,
    #[serde(default = "default_goal_reward")]
    pub goal_reward: f64,
    /// Added to the reward of the step that passes a waypoint (the reference: 100); 0 leaves
    /// the path still to go as the only signal for passing within `radius`.
    #[serde(default)]
    pub waypoint_reward: f64,
    /// The learner also sees the point aimed at and its own position (the reference's
    /// goal-conditioned input: `desired_goal`, `achieved_goal`); without it the reward
    /// depends on waypoints passed, which the observation does not show.
    #[serde(default = "default_goal_input")]
    pub goal_input: bool,
}

fn default_goal_input() -> bool {
    true
}

fn default_task_radius() -> f64 {
    0.6
}

fn default_distance_scale() -> f64 {
    1.0
}

fn default_goal_reward() -> f64 {
    1000.0
}

impl TaskConfig {
    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, v) in [
            ("radius", self.radius),
            ("distance_scale", self.distance_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(field, format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [
            ("goal_reward", self.goal_reward),
            ("waypoint_reward", self.waypoint_reward),
        ] {
            if !v.is_finite() {
                return Err(FieldError::new(field, format!("must be a number, got {v}")));
            }
        }
        for (i, p) in self.waypoints.iter().chain([&self.goal]).enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                let field = if i < self.waypoints.len() {
                    "waypoints"
                } else {
                    "goal"
                };
                return Err(FieldError::new(field, format!("{p:?} is not a point")));
            }
        }
        Ok(())
    }
}

fn default_eval_episodes() -> usize {
    10
}

/// PPO (clipped surrogate, GAE, value net). Defaults: CleanRL's `ppo_continuous_action.py`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Envs stepped in parallel; a rollout is `num_steps` steps of each.
    pub num_envs: usize,
    pub num_steps: usize,
    pub learning_rate: f64,
    /// Decay the learning rate linearly to 0 over the run.
    pub anneal_lr: bool,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub num_minibatches: usize,
    pub update_epochs: usize,
    /// Normalise the advantages of each minibatch.
    pub norm_adv: bool,
    pub clip_coef: f64,
    /// Clip the value loss around the rollout's values too.
    pub clip_vloss: bool,
    pub ent_coef: f64,
    pub vf_coef: f64,
    pub max_grad_norm: f64,
    /// Stop an update's epochs early once the approximate KL passes this.
    pub target_kl: Option<f64>,
    /// Hidden widths of the policy mean and of the value net (tanh).
    pub hidden: Vec<usize>,
    pub adam_eps: f64,
    /// Running mean/std observation normalisation (the normaliser is saved with the policy).
    pub normalize_obs: bool,
    /// Normalised observations are clipped to +-this.
    pub obs_clip: f64,
    /// Scale rewards by the running std of the discounted return.
    pub normalize_reward: bool,
    /// Scaled rewards are clipped to +-this.
    pub reward_clip: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            num_envs: 1,
            num_steps: 2048,
            learning_rate: 3e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: 32,
            update_epochs: 10,
            norm_adv: true,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            hidden: vec![64, 64],
            adam_eps: 1e-5,
            normalize_obs: true,
            obs_clip: 10.0,
            normalize_reward: true,
            reward_clip: 10.0,
        }
    }
}

impl PpoConfig {
    /// Samples per update (`num_envs * num_steps`).
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, v) in [
            ("num_envs", self.num_envs),
            ("num_steps", self.num_steps),
            ("num_minibatches", self.num_minibatches),
            ("update_epochs", self.update_epochs),
        ] {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        if self.num_minibatches > self.batch_size() {
            return Err(FieldError::new(
                "num_minibatches",
                format!(
                    "{} minibatches of a batch of {} samples",
                    self.num_minibatches,
                    self.batch_size()
                ),
            ));
        }
        for (field, v) in [
            ("learning_rate", self.learning_rate),
            ("clip_coef", self.clip_coef),
            ("max_grad_norm", self.max_grad_norm),
            ("adam_eps", self.adam_eps),
            ("obs_clip", self.obs_clip),
            ("reward_clip", self.reward_clip),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(field, format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(FieldError::new(
                    field,
                    format!("must be in [0, 1], got {v}"),
                ));
            }
        }
        for (field, v) in [("ent_coef", self.ent_coef), ("vf_coef", self.vf_coef)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FieldError::new(field, format!("must be >= 0, got {v}")));
            }
        }
        if let Some(kl) = self.target_kl
            && !(kl.is_finite() && kl > 0.0)
        {
            return Err(FieldError::new(
                "target_kl",
                format!("must be positive, got {kl}"),
            ));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(FieldError::new(
                "hidden",
                "must list at least one positive width",
            ));
        }
        Ok(())
    }
}

/// SAC (twin Q, target nets, automatic entropy temperature, replay buffer). Defaults:
/// CleanRL's `sac_continuous_action.py`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Envs stepped in parallel; every step of all of them is followed by one gradient step.
    pub num_envs: usize,
    pub buffer_size: usize,
    pub gamma: f64,
    /// Polyak factor of the target nets.
    pub tau: f64,
    pub batch_size: usize,
    /// Env steps of uniformly random actions before learning starts.
    pub learning_starts: u64,
    pub policy_lr: f64,
    pub q_lr: f64,
    /// The actor (and temperature) take this many steps every this many Q steps.
    pub policy_frequency: u64,
    /// Target nets are updated every this many Q steps.
    pub target_network_frequency: u64,
    /// Tune the entropy temperature towards an entropy of -act_dim (`target_entropy`).
    pub autotune: bool,
    /// The temperature when it is not tuned.
    pub alpha: f64,
    /// Where the tuned temperature starts (CleanRL: 1, log alpha = 0).
    pub initial_alpha: f64,
    /// Adam's learning rate for log alpha (CleanRL uses `q_lr`).
    pub alpha_lr: f64,
    /// Env steps (all envs) per line of the learning curve; the run saves its state every
    /// `checkpoint_every` of these.
    pub steps_per_update: u64,
    /// Hidden widths of the actor and of each Q net (ReLU).
    pub hidden: Vec<usize>,
    /// Bounds of the actor's log std (squashed by tanh into them).
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            num_envs: 1,
            buffer_size: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            learning_starts: 5_000,
            policy_lr: 3e-4,
            q_lr: 1e-3,
            policy_frequency: 2,
            target_network_frequency: 1,
            autotune: true,
            alpha: 0.2,
            initial_alpha: 1.0,
            alpha_lr: 1e-3,
            steps_per_update: 1_000,
            hidden: vec![256, 256],
            log_std_min: -5.0,
            log_std_max: 2.0,
        }
    }
}

impl SacConfig {
    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, v) in [
            ("num_envs", self.num_envs),
            ("buffer_size", self.buffer_size),
            ("batch_size", self.batch_size),
        ] {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        for (field, v) in [
            ("policy_frequency", self.policy_frequency),
            ("target_network_frequency", self.target_network_frequency),
            ("steps_per_update", self.steps_per_update),
        ] {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        for (field, v) in [
            ("policy_lr", self.policy_lr),
            ("q_lr", self.q_lr),
            ("alpha", self.alpha),
            ("initial_alpha", self.initial_alpha),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(field, format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [("gamma", self.gamma), ("tau", self.tau)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(FieldError::new(
                    field,
                    format!("must be in [0, 1], got {v}"),
                ));
            }
        }
        if !(self.log_std_min.is_finite()
            && self.log_std_max.is_finite()
            && self.log_std_min < self.log_std_max)
        {
            return Err(FieldError::new(
                "log_std_max",
                format!(
                    "log_std_min ({}) must be below log_std_max ({})",
                    self.log_std_min, self.log_std_max
                ),
            ));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(FieldError::new(
                "hidden",
                "must list at least one positive width",
            ));
        }
        Ok(())
    }
}

impl RlConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::parse(&crate::error::read(path)?, path)
    }

    /// Parses and validates config text (`path` is used in messages). A run of PPO without a
    /// `[ppo]` section gets every default.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut cfg: Self = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        if cfg.algorithm == Algorithm::Ppo && cfg.ppo.is_none() {
            cfg.ppo = Some(PpoConfig::default());
        }
        if cfg.algorithm == Algorithm::Sac && cfg.sac.is_none() {
            cfg.sac = Some(SacConfig::default());
        }
        cfg.validate().map_err(|source| ConfigError::Invalid {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        if self.env.is_empty() {
            return Err(FieldError::new("env", "must name an env"));
        }
        if self.total_steps == 0 {
            return Err(FieldError::new("total_steps", "must be at least 1"));
        }
        if self.eval_episodes == 0 {
            return Err(FieldError::new("eval_episodes", "must be at least 1"));
        }
        if let Some(task) = &self.task {
            task.validate().map_err(|e| e.under("task"))?;
        }
        if !self.also.is_empty() {
            if self.algorithm != Algorithm::Ppo {
                return Err(FieldError::new(
                    "also",
                    "only a PPO run trains in several envs",
                ));
            }
            if self.task.is_some() {
                return Err(FieldError::new(
                    "also",
                    "a [task] is one env's shaped task; a run with `also` trains the envs' own",
                ));
            }
            for (i, id) in self.also.iter().enumerate() {
                if id.is_empty() || *id == self.env || self.also[..i].contains(id) {
                    return Err(FieldError::new(
                        "also",
                        format!("'{id}' is empty, `env` or named twice"),
                    ));
                }
            }
        }
        for (section, present, owner) in [
            ("ppo", self.ppo.is_some(), Algorithm::Ppo),
            ("sac", self.sac.is_some(), Algorithm::Sac),
        ] {
            if present && self.algorithm != owner {
                return Err(FieldError::new(
                    section,
                    format!(
                        "algorithm '{}' does not use a [{section}] section; remove it",
                        self.algorithm
                    ),
                ));
            }
        }
        match self.algorithm {
            Algorithm::Ppo => self
                .ppo
                .as_ref()
                .ok_or_else(|| FieldError::new("ppo", "algorithm 'ppo' needs a [ppo] section"))?
                .validate()
                .map_err(|e| e.under("ppo")),
            Algorithm::Sac => self
                .sac
                .as_ref()
                .ok_or_else(|| FieldError::new("sac", "algorithm 'sac' needs a [sac] section"))?
                .validate()
                .map_err(|e| e.under("sac")),
        }
    }

    /// The PPO settings (present whenever `algorithm = "ppo"` after [`RlConfig::parse`]).
    pub fn ppo(&self) -> Option<&PpoConfig> {
        self.ppo.as_ref()
    }

    /// The SAC settings (present whenever `algorithm = "sac"` after [`RlConfig::parse`]).
    pub fn sac(&self) -> Option<&SacConfig> {
        self.sac.as_ref()
    }

    /// The resolved config as TOML, every field written out (saved with checkpoints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The identity of the resolved config (hash of its full TOML).
    pub fn hash(&self) -> String {
        funnel_core::hash::short_hash(self.to_toml().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RlConfig, String> {
        RlConfig::parse(text, Path::new("x.toml")).map_err(|e| match e {
            ConfigError::Invalid { source, .. } => source.to_string(),
            other => format!("{other}: {:?}", std::error::Error::source(&other)),
        })
    }

    #[test]
    fn ppo_defaults_are_cleanrls() {
        let c =
            parse("env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 1000\n").expect("valid");
        let p = c.ppo().expect("valid");
        assert_eq!(
            (p.num_steps, p.num_minibatches, p.update_epochs),
            (2048, 32, 10)
        );
        assert_eq!(
            (p.learning_rate, p.clip_coef, p.gae_lambda),
            (3e-4, 0.2, 0.95)
        );
        assert_eq!(p.hidden, vec![64, 64]);
        assert_eq!(c.eval_episodes, 10);
    }

    #[test]
    fn also_names_other_envs_of_a_ppo_run() {
        let base = "env = \"a\"\ntotal_steps = 1000\n";
        let c = parse(&format!(
            "{base}algorithm = \"ppo\"\nalso = [\"b\", \"c\"]\n"
        ))
        .expect("valid");
        assert_eq!(c.also, ["b", "c"]);
        assert!(c.to_toml().contains("also"));
        let plain = parse(&format!("{base}algorithm = \"ppo\"\n")).expect("valid");
        assert!(
            !plain.to_toml().contains("also"),
            "old configs keep their hash"
        );
        for (extra, says) in [
            ("algorithm = \"sac\"\nalso = [\"b\"]\n", "only a PPO run"),
            (
                "algorithm = \"ppo\"\nalso = [\"a\"]\n",
                "'a' is empty, `env`",
            ),
            (
                "algorithm = \"ppo\"\nalso = [\"b\", \"b\"]\n",
                "named twice",
            ),
            (
                "algorithm = \"ppo\"\nalso = [\"b\"]\n[task]\ngoal = [1.0, 2.0]\n",
                "one env's shaped task",
            ),
        ] {
            let e = parse(&format!("{base}{extra}")).expect_err(extra);
            assert!(e.contains("also") && e.contains(says), "{extra}: {e}");
        }
    }

    #[test]
    fn bad_fields_are_named() {
        let base = "env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 1000\n";
        for (extra, field) in [
            ("[ppo]\nnum_steps = 0\n", "ppo.num_steps"),
            ("[ppo]\ngamma = 1.5\n", "ppo.gamma"),
            (
                "[ppo]\nnum_steps = 4\nnum_minibatches = 8\n",
                "ppo.num_minibatches",
            ),
            ("[ppo]\nhidden = []\n", "ppo.hidden"),
        ] {
            let e = parse(&format!("{base}{extra}")).expect_err("refused");
            assert!(e.contains(&format!("`{field}`")), "{extra}: {e}");
        }
        let e =
            parse("env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 0\n").expect_err("refused");
        assert!(e.contains("`total_steps`"), "{e}");
        let e = parse(&format!("{base}[ppo]\nlr = 1.0\n")).expect_err("refused");
        assert!(e.contains("lr"), "{e}");
    }

    #[test]
    fn sac_defaults_are_cleanrls_and_sections_belong_to_their_algorithm() {
        let c = parse("env = \"ant\"\nalgorithm = \"sac\"\ntotal_steps = 1000\n").expect("valid");
        let s = c.sac().expect("defaults");
        assert_eq!(
            (s.batch_size, s.learning_starts, s.policy_frequency),
            (256, 5000, 2)
        );
        assert_eq!((s.q_lr, s.policy_lr, s.tau), (1e-3, 3e-4, 0.005));
        assert!(c.ppo().is_none());
        let e = parse("env = \"ant\"\nalgorithm = \"sac\"\ntotal_steps = 1000\n[ppo]\n")
            .expect_err("refused");
        assert!(e.contains("`ppo`"), "{e}");
        let e = parse("env = \"ant\"\nalgorithm = \"sac\"\ntotal_steps = 1000\n[sac]\ntau = 2.0\n")
            .expect_err("refused");
        assert!(e.contains("`sac.tau`"), "{e}");
    }

    #[test]
    fn a_shaped_task_is_parsed_and_checked() {
        let base = "env = \"point-umaze\"\nalgorithm = \"sac\"\ntotal_steps = 1000\n[task]\n";
        let c = parse(&format!(
            "{base}waypoints = [[12.0, 8.0]]\ngoal = [-2.0, 34.0]\n"
        ))
        .expect("valid");
        let t = c.task.expect("task");
        assert_eq!((t.waypoints, t.goal), (vec![[12.0, 8.0]], [-2.0, 34.0]));
        assert_eq!(
            (t.radius, t.distance_scale, t.goal_reward, t.goal_input),
            (0.6, 1.0, 1000.0, true)
        );
        let e = parse(&format!("{base}goal = [1.0, 2.0]\nradius = 0.0\n")).expect_err("refused");
        assert!(e.contains("`task.radius`"), "{e}");
        let e = parse(&format!("{base}radius = 1.0\n")).expect_err("no goal");
        assert!(e.contains("goal"), "{e}");
    }

    #[test]
    fn the_hash_follows_the_resolved_config() {
        let a =
            parse("env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 1000\n").expect("valid");
        let b = parse(
            "env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 1000\n[ppo]\nupdate_epochs = 10\n",
        )
        .expect("valid");
        let c =
            parse("env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 2000\n").expect("valid");
        assert_eq!(a.hash(), b.hash());
        assert_ne!(a.hash(), c.hash());
    }
}
