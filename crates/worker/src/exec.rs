//! The job side of `worker exec`: one job in a child process that tells its parent how far it
//! is (one line on stdout per half second) and exits when its parent goes away.

use std::io::{Read, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use funnel_policy::EpochLog;

use crate::job::Progress;

struct State {
    phase: String,
    total: u64,
    done: u64,
    last_print: Option<Instant>,
    last_loss: Option<f64>,
}

/// Progress as lines `train 12/80 loss 0.0123` on stdout, at most two a second.
pub struct LineProgress {
    state: Mutex<State>,
}

impl Default for LineProgress {
    fn default() -> Self {
        Self {
            state: Mutex::new(State {
                phase: "starting".into(),
                total: 0,
                done: 0,
                last_print: None,
                last_loss: None,
            }),
        }
    }
}

impl LineProgress {
    fn print(s: &mut State, force: bool) {
        let due = s
            .last_print
            .is_none_or(|t| t.elapsed() >= Duration::from_millis(500));
        if !(force || due) {
            return;
        }
        s.last_print = Some(Instant::now());
        let loss = s
            .last_loss
            .map(|l| format!(" loss {l:.4}"))
            .unwrap_or_default();
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{} {}/{}{loss}", s.phase, s.done, s.total);
        let _ = out.flush();
    }
}

impl Progress for LineProgress {
    fn phase(&self, name: &str, total: u64) {
        if let Ok(mut s) = self.state.lock() {
            s.phase = name.to_string();
            s.total = total;
            s.done = 0;
            Self::print(&mut s, true);
        }
    }
    fn advance(&self, n: u64) {
        if let Ok(mut s) = self.state.lock() {
            s.done += n;
            Self::print(&mut s, false);
        }
    }
    fn epoch(&self, e: &EpochLog) {
        if let Ok(mut s) = self.state.lock() {
            s.last_loss = Some(e.policy_loss);
        }
    }
    fn done(&self) {
        if let Ok(mut s) = self.state.lock() {
            Self::print(&mut s, true);
        }
    }
}

/// Exits the process as soon as stdin closes (the parent worker died or killed us).
pub fn exit_with_parent() {
    std::thread::spawn(|| {
        let mut buf = [0u8; 64];
        let mut stdin = std::io::stdin();
        loop {
            match stdin.read(&mut buf) {
                Ok(0) | Err(_) => {
                    tracing::warn!("parent worker gone: stopping the job");
                    std::process::exit(3);
                }
                Ok(_) => {}
            }
        }
    });
}
