//! Running many episodes in lockstep: all live envs step in parallel (rayon) and the actor is
//! called ONCE per step with the observations of every live episode.

use rayon::prelude::*;

use crate::{ActError, Actor, Batch, Env, EpisodeRows, StartState, SuccessRule, World};

/// How a batch of episodes is run.
#[derive(Debug, Clone, Copy)]
pub struct RolloutOptions {
    /// Keep every transition (for demos); evaluation does not need them.
    pub record: bool,
    /// Episodes simulated at once (bounds memory; each holds its own simulation data).
    pub chunk: usize,
    /// End an episode at its first successful step, whatever the env's success rule (demos:
    /// the reference recorded Fetch demos with `terminate_on_success`). Evaluation keeps
    /// the env's rule.
    pub stop_at_success: bool,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            record: false,
            chunk: 2048,
            stop_at_success: false,
        }
    }
}

/// The transitions of one episode, row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub next_obs: Vec<f32>,
}

/// The outcome of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    /// Success under the env's rule (first hit at any `t <= horizon`, or at the last step).
    pub success: bool,
    /// The goal was reached at some step (the start included), whatever the env's rule: the
    /// same as `success` under first-hit success.
    pub reached: bool,
    /// Steps taken.
    pub steps: usize,
    /// The sum of the env's rewards.
    pub ret: f64,
    /// Transitions, when recording.
    pub trace: Option<Trace>,
}

/// Why a batch of episodes could not be run.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    #[error("actor '{actor}' failed: {source}")]
    Actor { actor: String, source: ActError },
    #[error(
        "actor '{actor}' returned a {got_rows}x{got_cols} action batch for {rows} observations; expected {rows}x{cols}"
    )]
    Shape {
        actor: String,
        rows: usize,
        cols: usize,
        got_rows: usize,
        got_cols: usize,
    },
}

/// An actor's own actions, kept per episode of one [`run_episodes`] call as it acts: a wrapper
/// that executes something else (its inner actor's action plus noise) records here what the
/// inner actor chose, row by row, without asking it again on the recorded states.
#[derive(Debug, Default)]
pub struct EpisodeActions {
    /// The episode of each row of the coming `act`.
    rows: Vec<usize>,
    by_episode: Vec<Vec<f32>>,
}

impl EpisodeActions {
    /// What [`Actor::episodes`] was told: the episodes of the next rows (a first step starts
    /// its episode's actions afresh).
    pub fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.rows.clear();
        self.rows.extend_from_slice(rows.episode);
        for (&e, &first) in rows.episode.iter().zip(rows.first) {
            if e >= self.by_episode.len() {
                self.by_episode.resize_with(e + 1, Vec::new);
            }
            if first {
                self.by_episode[e].clear();
            }
        }
    }

    /// Appends each row of `actions` to its episode's; an error if the rows are not those
    /// that [`EpisodeActions::episodes`] announced.
    pub fn record(&mut self, actions: &Batch) -> Result<(), ActError> {
        if actions.rows != self.rows.len() {
            return Err(format!(
                "{} action rows for {} announced episodes (called outside run_episodes?)",
                actions.rows,
                self.rows.len()
            )
            .into());
        }
        for (r, &e) in self.rows.iter().enumerate() {
            self.by_episode[e].extend_from_slice(actions.row(r));
        }
        self.rows.clear();
        Ok(())
    }

    /// No rows announced since the last `record`: the coming `act` is outside
    /// [`run_episodes`] (a batch of states to label), there is nothing to record.
    pub fn is_idle(&self) -> bool {
        self.rows.is_empty()
    }

    /// The actions recorded for `episode`, row-major (empty if none), leaving it empty.
    pub fn take(&mut self, episode: usize) -> Vec<f32> {
        self.by_episode
            .get_mut(episode)
            .map(std::mem::take)
            .unwrap_or_default()
    }
}

struct Slot {
    env: Box<dyn Env>,
    obs: Vec<f32>,
    done: bool,
    result: EpisodeResult,
}

/// Runs one episode from each start, in order; `progress(n)` is told every time `n` more
/// episodes have finished.
pub fn run_episodes(
    world: &dyn World,
    actor: &mut dyn Actor,
    starts: &[StartState],
    opts: RolloutOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<EpisodeResult>, RolloutError> {
    let spec = world.spec();
    let first_hit = spec.success_rule == SuccessRule::FirstHit || opts.stop_at_success;
    let mut out = Vec::with_capacity(starts.len());
    for (c, chunk) in starts.chunks(opts.chunk.max(1)).enumerate() {
        let offset = c * opts.chunk.max(1);
        let mut slots: Vec<Slot> = chunk
            .par_iter()
            .map(|start| {
                let mut env = world.make_env();
                let obs = env.reset(start);
                let at_goal = env.success();
                Slot {
                    env,
                    obs,
                    done: first_hit && at_goal,
                    result: EpisodeResult {
                        success: first_hit && at_goal,
                        reached: at_goal,
                        steps: 0,
                        ret: 0.0,
                        trace: opts.record.then(Trace::default),
                    },
                }
            })
            .collect();
        progress(slots.iter().filter(|s| s.done).count());
        loop {
            let live: Vec<usize> = (0..slots.len()).filter(|&i| !slots[i].done).collect();
            if live.is_empty() {
                break;
            }
            let mut obs = Batch::zeros(live.len(), spec.obs_dim);
            for (row, &i) in live.iter().enumerate() {
                obs.row_mut(row).copy_from_slice(&slots[i].obs);
            }
            let episode: Vec<usize> = live.iter().map(|&i| offset + i).collect();
            let first: Vec<bool> = live.iter().map(|&i| slots[i].result.steps == 0).collect();
            actor.episodes(&EpisodeRows {
                episode: &episode,
                first: &first,
            });
            let actions = actor.act(&obs).map_err(|source| RolloutError::Actor {
                actor: actor.name().to_string(),
                source,
            })?;
            if actions.rows != live.len() || actions.cols != spec.act_dim {
                return Err(RolloutError::Shape {
                    actor: actor.name().to_string(),
                    rows: live.len(),
                    cols: spec.act_dim,
                    got_rows: actions.rows,
                    got_cols: actions.cols,
                });
            }
            let mut row_of = vec![usize::MAX; slots.len()];
            for (row, &i) in live.iter().enumerate() {
                row_of[i] = row;
            }
            let finished: usize = slots
                .par_iter_mut()
                .zip(row_of.par_iter())
                .filter(|(slot, _)| !slot.done)
                .map(|(slot, &row)| {
                    let action = actions.row(row);
                    let step = slot.env.step(action);
                    if let Some(trace) = slot.result.trace.as_mut() {
                        trace.obs.extend_from_slice(&slot.obs);
                        trace.act.extend_from_slice(action);
                        trace.next_obs.extend_from_slice(&step.obs);
                    }
                    slot.result.steps += 1;
                    slot.result.ret += step.reward;
                    slot.obs = step.obs;
                    slot.done = step.done || (opts.stop_at_success && step.success);
                    slot.result.reached |= step.success;
                    if first_hit {
                        slot.result.success |= step.success;
                    } else if step.done {
                        slot.result.success = step.success;
                    }
                    usize::from(step.done)
                })
                .sum();
            progress(finished);
        }
        out.extend(slots.into_iter().map(|s| s.result));
    }
    Ok(out)
}
