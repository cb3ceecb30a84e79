//! Resumable training. At epoch boundaries, at most once per [`Checkpointing::every`], a run
//! writes the state it continues from to one file (`train_state.safetensors`): every network's
//! parameters, every optimiser's moments and step count, the position of every random stream,
//! where the run is (a [`Stage`]) and its log so far. A run of the same identity (method, env,
//! seed, config and env hashes, code version) that finds the file continues from there, and
//! ends with the same parameters, bit for bit, as a run that never stopped: saving only reads
//! the state, and the streams continue where they were, not from a fresh seed.
//!
//! What a method carries from one epoch to the next is a list of [`Part`]s; the same list is
//! written and read, so saving and restoring cannot drift apart.
//!
//! BC (feed-forward and recurrent), GC-BC, BMIL, BMIL-fwd and VINS resume. DAgger and DART do not:
//! their rounds roll out the expert, whose own state (a sampling expert's stream) is not the
//! trainer's to save; they start over.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use funnel_core::seed::Rng;
use funnel_models::adam::{Adam, AdamState};
use funnel_models::checkpoint;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::VarStore;

use crate::{TrainError, TrainLog};

/// The name of the training state file in a job's directory.
pub const STATE_FILE: &str = "train_state.safetensors";

/// Where and how often a run saves the state it continues from, and which run it is.
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// The state file (written to a temp file beside it, then renamed).
    pub path: PathBuf,
    /// A save happens at the first epoch boundary at least this long after the run started or
    /// last saved (zero: at every boundary).
    pub every: Duration,
    /// The run's identity: a saved state is continued only when each of these entries is the
    /// same in it.
    pub identity: BTreeMap<String, String>,
    /// What to do with a state already at `path`.
    pub on_saved: OnSaved,
}

/// What a run does with a training state it finds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnSaved {
    /// Start from the beginning (the next save overwrites it).
    Ignore,
    /// Continue it when it is this run's; another run's state is an error.
    Continue,
    /// Continue it when it is this run's; anything else (another run's, other code's, an
    /// unreadable file) is left for a fresh start, with a warning.
    ContinueOrStartOver,
}

/// Where a run is: a phase of training and the epochs of it done.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stage {
    pub phase: String,
    pub epoch: usize,
}

impl Stage {
    pub fn new(phase: &str, epoch: usize) -> Self {
        Self {
            phase: phase.to_string(),
            epoch,
        }
    }
}

/// One piece of what a run carries between epochs, named within the state file.
pub(crate) enum Part<'a> {
    /// A network's parameters.
    Vars(&'static str, &'a VarStore),
    /// An optimiser's moments and step count.
    Adam(&'static str, &'a mut Adam),
    /// A random stream's position.
    Rng(&'static str, &'a mut Rng),
    /// A permutation or other list of indices carried over (VINS's shuffle order).
    Indices(&'static str, &'a mut Vec<usize>),
}

/// The parts of a policy under training: its parameters, its optimiser and its batch stream.
pub(crate) fn policy_parts<'a>(
    vs: &'a VarStore,
    opt: &'a mut Adam,
    batches: &'a mut Rng,
) -> [Part<'a>; 3] {
    [
        Part::Vars("policy", vs),
        Part::Adam("policy-adam", opt),
        Part::Rng("batches", batches),
    ]
}

/// A random stream's position as saved: seed, stream and word position.
#[derive(Debug, Serialize, Deserialize)]
struct RngPosition {
    seed: String,
    stream: u64,
    /// A u128, as decimal text.
    word_pos: String,
}

fn position(rng: &Rng) -> RngPosition {
    RngPosition {
        seed: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
        stream: rng.get_stream(),
        word_pos: rng.get_word_pos().to_string(),
    }
}

fn at_position(p: &RngPosition) -> Option<Rng> {
    if p.seed.len() != 64 || !p.seed.is_ascii() {
        return None;
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(&p.seed[2 * i..2 * i + 2], 16).ok()?;
    }
    let mut rng = Rng::from_seed(seed);
    rng.set_stream(p.stream);
    rng.set_word_pos(p.word_pos.parse().ok()?);
    Some(rng)
}

/// Metadata keys of the state file besides the identity and the parts'.
const STAGE_KEY: &str = "stage";
const LOG_KEY: &str = "log";

/// Saves a run's state at intervals (or never, without [`Checkpointing`]).
pub(crate) struct Saver<'a> {
    cfg: Option<&'a Checkpointing>,
    last: Instant,
}

impl<'a> Saver<'a> {
    pub(crate) fn new(cfg: Option<&'a Checkpointing>) -> Self {
        Self {
            cfg,
            last: Instant::now(),
        }
    }

    /// A saver that never saves nor restores (DAgger, DART, inner fits).
    pub(crate) fn off() -> Self {
        Self::new(None)
    }

    /// The saved state this run continues from, if there is one to continue.
    pub(crate) fn saved(&self) -> Result<Option<Saved>, TrainError> {
        let Some(cfg) = self.cfg else {
            return Ok(None);
        };
        if cfg.on_saved == OnSaved::Ignore || !cfg.path.is_file() {
            return Ok(None);
        }
        match read_saved(cfg) {
            Ok(s) => {
                tracing::info!(path = %cfg.path.display(), phase = %s.stage.phase, epoch = s.stage.epoch, "continuing training from its saved state");
                Ok(Some(s))
            }
            Err(e) if cfg.on_saved == OnSaved::ContinueOrStartOver => {
                tracing::warn!(error = %funnel_core::error_chain(&e), "not continuing the training state there: training from the start");
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// At an epoch boundary: saves the parts (`parts`, then the caller's `more`) with `stage`
    /// and `log` when a save is due.
    pub(crate) fn boundary(
        &mut self,
        stage: Stage,
        log: &TrainLog,
        parts: &mut [Part],
        more: &mut [Part],
    ) -> Result<(), TrainError> {
        let Some(cfg) = self.cfg else {
            return Ok(());
        };
        if self.last.elapsed() < cfg.every {
            return Ok(());
        }
        let mut tensors = BTreeMap::new();
        let mut meta = cfg.identity.clone();
        meta.insert(STAGE_KEY.into(), to_json(&stage));
        meta.insert(LOG_KEY.into(), to_json(log));
        for part in parts.iter().chain(more.iter()) {
            match part {
                Part::Vars(label, vs) => {
                    for (name, t) in vs.variables() {
                        tensors.insert(format!("{label}/{name}"), t);
                    }
                }
                Part::Adam(label, opt) => {
                    let st = opt.state();
                    for (i, (m, v)) in st.m.iter().zip(&st.v).enumerate() {
                        tensors.insert(format!("{label}/m{i}"), Tensor::from_slice(m));
                        tensors.insert(format!("{label}/v{i}"), Tensor::from_slice(v));
                    }
                    meta.insert(format!("{label}.step"), st.step.to_string());
                }
                Part::Rng(label, rng) => {
                    meta.insert(format!("{label}.rng"), to_json(&position(rng)));
                }
                Part::Indices(label, list) => {
                    meta.insert(format!("{label}.indices"), to_json(list));
                }
            }
        }
        checkpoint::save_named(&tensors, &cfg.path, &meta)?;
        tracing::debug!(path = %cfg.path.display(), phase = %stage.phase, epoch = stage.epoch, "training state saved");
        self.last = Instant::now();
        Ok(())
    }
}

fn to_json<T: Serialize + ?Sized>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// A saved state of this run: where it was, its log, and what to restore the parts from.
pub(crate) struct Saved {
    pub(crate) stage: Stage,
    log: TrainLog,
    path: PathBuf,
    named: checkpoint::Named,
}

fn bad(path: &Path, problem: impl Into<String>) -> TrainError {
    TrainError::State {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

fn read_saved(cfg: &Checkpointing) -> Result<Saved, TrainError> {
    let named = checkpoint::load_named(&cfg.path)?;
    let path = &cfg.path;
    for (key, want) in &cfg.identity {
        let have = named.metadata.get(key);
        if have != Some(want) {
            return Err(bad(
                path,
                format!(
                    "is another run's: its `{key}` is {}, this run's is {want}",
                    have.map_or("missing", String::as_str)
                ),
            ));
        }
    }
    let json = |key: &str| {
        named
            .metadata
            .get(key)
            .ok_or_else(|| bad(path, format!("has no `{key}`")))
    };
    let stage: Stage = serde_json::from_str(json(STAGE_KEY)?)
        .map_err(|e| bad(path, format!("`{STAGE_KEY}`: {e}")))?;
    let log: TrainLog =
        serde_json::from_str(json(LOG_KEY)?).map_err(|e| bad(path, format!("`{LOG_KEY}`: {e}")))?;
    Ok(Saved {
        stage,
        log,
        path: path.clone(),
        named,
    })
}

impl Saved {
    /// An error unless the state is in one of `phases`.
    pub(crate) fn expect_phase(&self, phases: &[&str]) -> Result<(), TrainError> {
        if phases.contains(&self.stage.phase.as_str()) {
            return Ok(());
        }
        Err(bad(
            &self.path,
            format!(
                "is at phase `{}`, which this method does not have (it has {phases:?})",
                self.stage.phase
            ),
        ))
    }

    /// The log up to the saved stage, which records that the run continued there.
    pub(crate) fn log(&self) -> TrainLog {
        let mut log = self.log.clone();
        log.resumed_at.push(self.stage.clone());
        log
    }

    /// Writes the saved values into every part of `parts` and `more`.
    pub(crate) fn restore(&self, parts: &mut [Part], more: &mut [Part]) -> Result<(), TrainError> {
        for part in parts.iter_mut() {
            self.restore_part(part)?;
        }
        for part in more.iter_mut() {
            self.restore_part(part)?;
        }
        Ok(())
    }

    fn restore_part(&self, part: &mut Part) -> Result<(), TrainError> {
        let meta = &self.named.metadata;
        let tensor = |name: &str| {
            self.named
                .tensors
                .get(name)
                .ok_or_else(|| bad(&self.path, format!("has no tensor `{name}`")))
        };
        let text = |key: &str| {
            meta.get(key)
                .ok_or_else(|| bad(&self.path, format!("has no `{key}`")))
        };
        {
            match part {
                Part::Vars(label, vs) => {
                    for (name, mut var) in vs.variables() {
                        let key = format!("{label}/{name}");
                        let t = tensor(&key)?;
                        if t.size() != var.size() {
                            return Err(bad(
                                &self.path,
                                format!(
                                    "`{key}` is {:?}, the network's is {:?}",
                                    t.size(),
                                    var.size()
                                ),
                            ));
                        }
                        tch::no_grad(|| var.copy_(t));
                    }
                }
                Part::Adam(label, opt) => {
                    let n = opt.state().m.len();
                    let values = |kind: &str| -> Result<Vec<Vec<f32>>, TrainError> {
                        (0..n)
                            .map(|i| {
                                tensor(&format!("{label}/{kind}{i}"))
                                    .map(funnel_models::tensor::to_vec)
                            })
                            .collect()
                    };
                    let key = format!("{label}.step");
                    let step = text(&key)?
                        .parse()
                        .map_err(|_| bad(&self.path, format!("`{key}` is not a step count")))?;
                    let state = AdamState {
                        step,
                        m: values("m")?,
                        v: values("v")?,
                    };
                    opt.restore(state)
                        .map_err(|e| bad(&self.path, format!("`{label}`: {e}")))?;
                }
                Part::Rng(label, rng) => {
                    let key = format!("{label}.rng");
                    let p: RngPosition = serde_json::from_str(text(&key)?)
                        .map_err(|e| bad(&self.path, format!("`{key}`: {e}")))?;
                    **rng = at_position(&p).ok_or_else(|| {
                        bad(&self.path, format!("`{key}` is not a stream position"))
                    })?;
                }
                Part::Indices(label, list) => {
                    let key = format!("{label}.indices");
                    let saved: Vec<usize> = serde_json::from_str(text(&key)?)
                        .map_err(|e| bad(&self.path, format!("`{key}`: {e}")))?;
                    if saved.len() != list.len() {
                        return Err(bad(
                            &self.path,
                            format!(
                                "`{key}` has {} entries, this run {}",
                                saved.len(),
                                list.len()
                            ),
                        ));
                    }
                    **list = saved;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    /// A stream saved mid-way continues with the very draws the original goes on to make.
    #[test]
    fn a_stream_continues_from_its_saved_position() {
        let mut a = funnel_core::seed::rng(42);
        for _ in 0..37 {
            let _: u32 = a.random();
        }
        let mut b = at_position(&position(&a)).expect("position");
        let xs: Vec<u64> = (0..100).map(|_| a.random()).collect();
        let ys: Vec<u64> = (0..100).map(|_| b.random()).collect();
        assert_eq!(xs, ys);
        assert!(
            at_position(&RngPosition {
                seed: "zz".repeat(32),
                stream: 0,
                word_pos: "0".into()
            })
            .is_none()
        );
    }

    fn state(dir: &Path, seed: &str) -> Checkpointing {
        Checkpointing {
            path: dir.join(STATE_FILE),
            every: Duration::ZERO,
            identity: [("seed".to_string(), seed.to_string())]
                .into_iter()
                .collect(),
            on_saved: OnSaved::Continue,
        }
    }

    /// Parameters, moments, streams and indices come back as saved; another run's state is
    /// refused by name, or left with a fresh start when the run says so.
    #[test]
    fn parts_come_back_as_saved_and_only_for_the_same_run() {
        let dir = tempfile::tempdir().expect("tmp");
        let cfg = state(dir.path(), "1");
        let vs = VarStore::new(tch::Device::Cpu);
        let w = vs.root().randn("w", &[3, 2], 0.0, 1.0);
        let mut opt = Adam::new(&vs, 0.1, 0.0);
        opt.backward_step(&w.square().sum(tch::Kind::Float));
        let mut rng = funnel_core::seed::rng(7);
        let _: u64 = rng.random();
        let mut order = vec![2, 0, 1];
        let mut log = TrainLog::new("bc");
        log.policy_steps = 5;
        let mut saver = Saver::new(Some(&cfg));
        saver
            .boundary(
                Stage::new("policy", 3),
                &log,
                &mut [Part::Vars("net", &vs), Part::Adam("adam", &mut opt)],
                &mut [Part::Rng("r", &mut rng), Part::Indices("order", &mut order)],
            )
            .expect("save");

        let vs2 = VarStore::new(tch::Device::Cpu);
        let w2 = vs2.root().zeros("w", &[3, 2]);
        let mut opt2 = Adam::new(&vs2, 0.1, 0.0);
        let mut rng2 = funnel_core::seed::rng(0);
        let mut order2 = vec![0, 1, 2];
        let saved = Saver::new(Some(&cfg))
            .saved()
            .expect("read")
            .expect("saved");
        assert_eq!(saved.stage, Stage::new("policy", 3));
        saved.expect_phase(&["policy"]).expect("phase");
        assert!(saved.expect_phase(&["value"]).is_err());
        let restored_log = saved.log();
        assert_eq!(restored_log.policy_steps, 5);
        assert_eq!(restored_log.resumed_at, vec![Stage::new("policy", 3)]);
        saved
            .restore(
                &mut [
                    Part::Vars("net", &vs2),
                    Part::Adam("adam", &mut opt2),
                    Part::Rng("r", &mut rng2),
                ],
                &mut [Part::Indices("order", &mut order2)],
            )
            .expect("restore");
        assert_eq!(
            Vec::<f32>::try_from(&w).ok(),
            Vec::<f32>::try_from(&w2).ok()
        );
        assert_eq!(opt.state(), opt2.state());
        assert_eq!(rng.random::<u64>(), rng2.random::<u64>());
        assert_eq!(order2, vec![2, 0, 1]);

        let other = state(dir.path(), "2");
        let err = Saver::new(Some(&other))
            .saved()
            .err()
            .expect("another run's");
        assert!(
            err.to_string().contains("`seed` is 1, this run's is 2"),
            "{err}"
        );
        let lenient = Checkpointing {
            on_saved: OnSaved::ContinueOrStartOver,
            ..other.clone()
        };
        assert!(
            Saver::new(Some(&lenient))
                .saved()
                .expect("lenient")
                .is_none()
        );
        let ignore = Checkpointing {
            on_saved: OnSaved::Ignore,
            ..cfg
        };
        assert!(Saver::new(Some(&ignore)).saved().expect("ignore").is_none());
    }
}
