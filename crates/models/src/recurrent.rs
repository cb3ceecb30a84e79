//! A recurrent policy network (robomimic's BC-RNN): an LSTM or GRU over the observations, then
//! a [`PolicyNet`] (its MLP layers and head) on the recurrent features.
//!
//! Training runs it over windows of consecutive demo steps from a zero state; acting steps it
//! once per env step with each episode's own state (kept by the caller).

use funnel_core::seed::Rng;
use tch::nn::{self, RNN};
use tch::{Kind, Tensor};

use crate::policy::{Head, PolicyNet};

pub use funnel_config::RecurrentCell;

/// The recurrent layers' state for a batch: `[layers, rows, hidden]` (an LSTM also has its
/// cell state).
#[derive(Debug)]
pub struct State {
    pub h: Tensor,
    pub c: Option<Tensor>,
}

impl State {
    /// Row `i` of a batch state, `[layers, 1, hidden]` each.
    pub fn row(&self, i: i64) -> State {
        State {
            h: self.h.narrow(1, i, 1),
            c: self.c.as_ref().map(|c| c.narrow(1, i, 1)),
        }
    }

    /// The rows of `states` stacked into one batch state.
    pub fn stack(states: &[&State]) -> State {
        let hs: Vec<&Tensor> = states.iter().map(|s| &s.h).collect();
        let cs: Option<Vec<&Tensor>> = states.iter().map(|s| s.c.as_ref()).collect();
        State {
            h: Tensor::cat(&hs, 1),
            c: cs.map(|cs| Tensor::cat(&cs, 1)),
        }
    }
}

enum Cell {
    Lstm(nn::LSTM),
    Gru(nn::GRU),
}

/// The recurrent layers and the head on their output.
pub struct RecurrentNet {
    cell: Cell,
    pub head: PolicyNet,
    layers: i64,
    hidden: i64,
}

impl std::fmt::Debug for RecurrentNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecurrentNet")
            .field("layers", &self.layers)
            .field("hidden", &self.hidden)
            .finish_non_exhaustive()
    }
}

impl RecurrentNet {
    /// `layers` x `hidden` recurrent layers of `cell` on `obs_dim` inputs, then the MLP
    /// `mlp_hidden` and `head` to `act_dim` actions.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        path: &nn::Path,
        cell: RecurrentCell,
        obs_dim: i64,
        act_dim: i64,
        layers: i64,
        hidden: i64,
        mlp_hidden: &[i64],
        head: impl Into<Head>,
    ) -> Self {
        let config = nn::RNNConfig {
            num_layers: layers,
            batch_first: true,
            ..Default::default()
        };
        let rnn = path / "rnn";
        let cell = match cell {
            RecurrentCell::Lstm => Cell::Lstm(nn::lstm(&rnn, obs_dim, hidden, config)),
            RecurrentCell::Gru => Cell::Gru(nn::gru(&rnn, obs_dim, hidden, config)),
        };
        Self {
            cell,
            head: PolicyNet::new(&(path / "head"), hidden, act_dim, mlp_hidden, head),
            layers,
            hidden,
        }
    }

    /// A zero state for `rows` sequences.
    pub fn zero_state(&self, rows: i64) -> State {
        let zeros = || {
            Tensor::zeros(
                [self.layers, rows, self.hidden],
                (Kind::Float, tch::Device::Cpu),
            )
        };
        State {
            h: zeros(),
            c: matches!(self.cell, Cell::Lstm(_)).then(zeros),
        }
    }

    /// The features of `obs` (`[rows, T, obs_dim]`) from a zero state: `[rows, T, hidden]`.
    pub fn features(&self, obs: &Tensor) -> Tensor {
        match &self.cell {
            Cell::Lstm(l) => l.seq(obs).0,
            Cell::Gru(g) => g.seq(obs).0,
        }
    }

    /// One step: the features of `obs` (`[rows, obs_dim]`) from `state`, and the next state.
    pub fn step(&self, obs: &Tensor, state: &State) -> (Tensor, State) {
        let x = obs.unsqueeze(1);
        match &self.cell {
            Cell::Lstm(l) => {
                let c = state
                    .c
                    .as_ref()
                    .map_or_else(|| state.h.zeros_like(), Tensor::shallow_clone);
                let (out, s) = l.seq_init(&x, &nn::LSTMState((state.h.shallow_clone(), c)));
                let nn::LSTMState((h, c)) = s;
                (out.squeeze_dim(1), State { h, c: Some(c) })
            }
            Cell::Gru(g) => {
                let (out, nn::GRUState(h)) = g.seq_init(&x, &nn::GRUState(state.h.shallow_clone()));
                (out.squeeze_dim(1), State { h, c: None })
            }
        }
    }
}

/// Draws every recurrent weight and bias of `vs` (names under `rnn.`) from
/// U(-1/sqrt(hidden), 1/sqrt(hidden)), PyTorch's default for its recurrent layers, from `rng`
/// in the order of the variable names.
pub fn init_recurrent(vs: &nn::VarStore, hidden: i64, rng: &mut Rng) {
    let bound = 1.0 / (hidden as f32).sqrt();
    let mut vars: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .filter(|(n, _)| n.contains("rnn."))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    tch::no_grad(|| {
        for (_, mut v) in vars {
            let draw = crate::random::uniform(rng, &v.size(), -bound, bound);
            v.copy_(&draw);
        }
    });
}
