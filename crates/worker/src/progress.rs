//! How a job shows its progress, in one place for every binary: [`Bars`] (terminal bars,
//! or log lines with rate and ETA when there is no terminal) for `funnel`, [`LineProgress`]
//! (lines on stdout that the parent `worker run` reads) for `worker exec`, and [`bar`] for
//! any other long loop.

use std::io::Write;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use funnel_policy::EpochLog;
use indicatif::{ProgressBar, ProgressStyle};
use tracing::info;

use crate::job::Progress;

/// A progress bar of `len` steps named `what`, with rate and ETA.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let template = format!(
        "{{spinner}} {what} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} ({{per_sec}}, ETA {{eta}})"
    );
    if let Ok(style) = ProgressStyle::with_template(&template) {
        pb.set_style(style);
    }
    pb
}

/// Progress bars for the phases of a job. Without a terminal (a run under `nohup`, a log
/// file) the bar is hidden, so a line with the rate and ETA is logged instead at each tenth of
/// a phase that comes at least `LOG_EVERY` after the last line.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    log: Mutex<Option<PhaseLog>>,
    terminal: bool,
}

/// The least time between two progress lines logged without a terminal.
const LOG_EVERY: Duration = Duration::from_secs(10);

/// Where a phase is, for the lines logged without a terminal.
struct PhaseLog {
    name: String,
    total: u64,
    done: u64,
    next: u64,
    started: Instant,
    last_line: Instant,
    every: Duration,
}

impl PhaseLog {
    fn new(name: &str, total: u64, every: Duration) -> Self {
        let now = Instant::now();
        Self {
            name: name.to_string(),
            total,
            done: 0,
            next: total.div_ceil(10).max(1),
            started: now,
            last_line: now,
            every,
        }
    }

    /// Counts `n` more done; a line to log when another tenth of the phase is done and the
    /// last line is at least `every` old (short phases stay quiet).
    fn advance(&mut self, n: u64) -> Option<String> {
        self.done += n;
        if self.done < self.next || self.total == 0 {
            return None;
        }
        while self.next <= self.done {
            self.next += self.total.div_ceil(10).max(1);
        }
        if self.done < self.total {
            // the end of the phase is always a line
            self.next = self.next.min(self.total);
        }
        if self.last_line.elapsed() < self.every {
            return None;
        }
        self.last_line = Instant::now();
        let secs = self.started.elapsed().as_secs_f64();
        let rate = self.done as f64 / secs.max(1e-9);
        let left = self.total.saturating_sub(self.done) as f64 / rate.max(1e-9);
        Some(format!(
            "{}: {}/{} ({:.0}%) in {secs:.0} s, {rate:.1}/s, ETA {left:.0} s",
            self.name,
            self.done,
            self.total,
            100.0 * self.done as f64 / self.total as f64
        ))
    }
}

impl Bars {
    pub fn new() -> Self {
        use std::io::IsTerminal;
        Self {
            bar: Mutex::new(None),
            log: Mutex::new(None),
            terminal: std::io::stderr().is_terminal(),
        }
    }

    fn with<F: FnOnce(&ProgressBar)>(&self, f: F) {
        if let Ok(guard) = self.bar.lock()
            && let Some(pb) = guard.as_ref()
        {
            f(pb);
        }
    }
}

impl Progress for Bars {
    fn phase(&self, name: &str, total: u64) {
        if let Ok(mut guard) = self.bar.lock() {
            *guard = Some(bar(total, name));
        }
        if !self.terminal
            && let Ok(mut guard) = self.log.lock()
        {
            *guard = Some(PhaseLog::new(name, total, LOG_EVERY));
        }
    }
    fn advance(&self, n: u64) {
        self.with(|pb| pb.inc(n));
        if !self.terminal
            && let Ok(mut guard) = self.log.lock()
            && let Some(line) = guard.as_mut().and_then(|p| p.advance(n))
        {
            info!("{line}");
        }
    }
    fn epoch(&self, e: &EpochLog) {
        let model = e.model.as_ref().map_or(String::new(), |m| {
            format!(" | model {} passes, holdout {:.4}", m.passes, m.holdout_mse)
        });
        let traces = e.trace_length.map_or(String::new(), |l| {
            format!(" | L={l}, {} samples", e.model_samples.unwrap_or(0))
        });
        let msg = format!(
            "epoch {}/{} policy loss {:.5}{model}{traces}",
            e.epoch + 1,
            e.epochs,
            e.policy_loss
        );
        self.with(|pb| pb.set_message(msg.clone()));
        if (e.epoch + 1).is_multiple_of(e.epochs.div_ceil(20)) || e.epoch + 1 == e.epochs {
            info!("{msg}");
        }
    }
    fn done(&self) {
        if let Ok(mut guard) = self.bar.lock()
            && let Some(pb) = guard.take()
        {
            pb.finish_and_clear();
        }
        if let Ok(mut guard) = self.log.lock() {
            *guard = None;
        }
    }
}

impl Default for Bars {
    fn default() -> Self {
        Self::new()
    }
}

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

#[cfg(test)]
mod tests {
    use super::PhaseLog;
    use std::time::Duration;

    #[test]
    fn phase_log_reports_every_tenth_once() {
        let mut p = PhaseLog::new("evaluation", 95, Duration::ZERO);
        let lines: Vec<String> = (0..95).filter_map(|_| p.advance(1)).collect();
        assert_eq!(lines.len(), 10, "{lines:?}");
        assert!(
            lines[0].starts_with("evaluation: 10/95 (11%)"),
            "{}",
            lines[0]
        );
        assert!(
            lines[9].starts_with("evaluation: 95/95 (100%)"),
            "{}",
            lines[9]
        );
        // a jump over several tenths gives one line, and the next comes a tenth later
        let mut p = PhaseLog::new("trials", 100, Duration::ZERO);
        assert!(
            p.advance(35)
                .is_some_and(|l| l.starts_with("trials: 35/100"))
        );
        assert!(p.advance(4).is_none());
        assert!(p.advance(1).is_some());
        assert!(
            PhaseLog::new("empty", 0, Duration::ZERO)
                .advance(1)
                .is_none()
        );
        // counting past the end neither hangs nor repeats the last line
        assert!(p.advance(60).is_some() && p.advance(5).is_none());
        // a phase shorter than the interval logs nothing
        let mut p = PhaseLog::new("demos", 10, Duration::from_secs(3600));
        assert!((0..10).all(|_| p.advance(1).is_none()));
    }
}
