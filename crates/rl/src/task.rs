//! A shaped task: an env's dynamics and starts with another reward and end, what an RL config's
//! `[task]` section asks for. The reference trained its point-maze demonstrators this way: a
//! dense reward of minus the distance to the next waypoint (divided by `distance_scale`),
//! `reach_reward` when it comes within `radius` of it, then the next one, and the episode
//! ends within `radius` of the final `goal`, not at the env's own goal.
//!
//! The agent's position is read from the observation components labelled `x` and `y`. The
//! env's own success and end are ignored (the horizon stays); the episode's success is
//! reaching the final goal.

use std::sync::Arc;

use funnel_config::rl::TaskConfig;
use funnel_core::seed::Rng;
use funnel_envs::{Env, EnvSpec, StartGroup, StartState, Step, World};

use crate::RlError;

/// `inner` with the reward and end of a [`TaskConfig`].
pub struct ShapedWorld {
    inner: Arc<dyn World>,
    task: Arc<Shaping>,
}

struct Shaping {
    cfg: TaskConfig,
    x: usize,
    y: usize,
}

impl ShapedWorld {
    /// Wraps `inner`; an error if its observation has no `x` and `y` components.
    pub fn new(inner: Arc<dyn World>, cfg: &TaskConfig) -> Result<Self, RlError> {
        let labels = &inner.spec().obs_labels;
        let find = |name: &str| {
            labels.iter().position(|l| l == name).ok_or_else(|| {
                RlError::Config(format!(
                    "[task] needs the agent's position, but env '{}' has no observation component '{name}' (it has {labels:?})",
                    inner.spec().id
                ))
            })
        };
        let (x, y) = (find("x")?, find("y")?);
        Ok(Self {
            task: Arc::new(Shaping {
                cfg: cfg.clone(),
                x,
                y,
            }),
            inner,
        })
    }
}

impl World for ShapedWorld {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(ShapedEnv {
            inner: self.inner.make_env(),
            task: self.task.clone(),
            next: 0,
            reached: false,
        })
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
        self.inner.sample_train_start(rng)
    }

    fn robust_groups(&self) -> &[StartGroup] {
        self.inner.robust_groups()
    }

    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState {
        self.inner.sample_robust_start(group, rng)
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.inner.obs_bounds()
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

struct ShapedEnv {
    inner: Box<dyn Env>,
    task: Arc<Shaping>,
    /// The waypoint aimed at (`waypoints.len()`: the goal).
    next: usize,
    reached: bool,
}

impl ShapedEnv {
    fn target(&self) -> [f64; 2] {
        let w = &self.task.cfg.waypoints;
        if self.next < w.len() {
            w[self.next]
        } else {
            self.task.cfg.goal
        }
    }
}

impl Env for ShapedEnv {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        self.next = 0;
        self.reached = false;
        self.inner.reset(start)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let s = self.inner.step(action);
        let cfg = &self.task.cfg;
        let xy = [f64::from(s.obs[self.task.x]), f64::from(s.obs[self.task.y])];
        let target = self.target();
        let dist = (xy[0] - target[0]).hypot(xy[1] - target[1]);
        let mut reward = -dist / cfg.distance_scale;
        if dist <= cfg.radius {
            reward = cfg.reach_reward;
            if self.next < cfg.waypoints.len() {
                self.next += 1;
            } else {
                self.reached = true;
            }
        }
        let horizon = self.inner.spec().horizon;
        Step {
            obs: s.obs,
            reward,
            success: self.reached,
            terminated: self.reached,
            done: self.reached || self.inner.t() >= horizon,
        }
    }

    fn success(&self) -> bool {
        self.reached
    }

    fn observe(&self) -> Vec<f32> {
        self.inner.observe()
    }

    fn t(&self) -> usize {
        self.inner.t()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64, heading: f64) -> StartState {
        StartState {
            qpos: vec![x, y, heading],
            qvel: vec![0.0; 3],
        }
    }

    #[test]
    fn waypoints_are_passed_in_order_then_the_goal_ends_the_episode() {
        let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
        let cfg = TaskConfig {
            waypoints: vec![[0.5, 0.0]],
            goal: [1.0, 0.0],
            radius: 0.15,
            distance_scale: 2.0,
            reach_reward: 100.0,
        };
        let world = ShapedWorld::new(maze, &cfg).expect("maze has x, y");
        let mut env = world.make_env();
        env.reset(&at(0.0, 0.0, 0.0));
        // each step moves 0.2 along +x: 0.2, 0.4 (within 0.15 of the waypoint), 0.6, 0.8, 1.0
        let steps: Vec<Step> = (0..5).map(|_| env.step(&[1.0, 0.0])).collect();
        let r: Vec<f64> = steps.iter().map(|s| s.reward).collect();
        assert!((r[0] + 0.3 / 2.0).abs() < 1e-4, "{r:?}");
        assert_eq!(r[1], 100.0);
        // now the goal: 0.6 -> 0.4 away, 0.8 -> 0.2 away, then reached
        assert!((r[2] + 0.4 / 2.0).abs() < 1e-4, "{r:?}");
        assert!((r[3] + 0.2 / 2.0).abs() < 1e-4, "{r:?}");
        assert_eq!(r[4], 100.0);
        assert!(steps[..4].iter().all(|s| !s.done && !s.success));
        assert!(steps[4].done && steps[4].terminated && steps[4].success);
        // a fresh episode aims at the waypoint again
        env.reset(&at(0.0, 0.0, 0.0));
        assert!((env.step(&[1.0, 0.0]).reward + 0.15).abs() < 1e-4);
    }

    #[test]
    fn an_env_without_a_position_is_refused() {
        let hopper = funnel_envs::load_shipped("hopper").expect("hopper");
        let cfg = TaskConfig {
            waypoints: vec![],
            goal: [1.0, 0.0],
            radius: 0.6,
            distance_scale: 1.0,
            reach_reward: 100.0,
        };
        let Err(e) = ShapedWorld::new(hopper, &cfg) else {
            panic!("hopper has no x, y observation")
        };
        assert!(e.to_string().contains("'x'"), "{e}");
    }
}
