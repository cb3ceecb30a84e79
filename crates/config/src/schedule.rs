//! Trace-length schedules.

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// L = `start` until epoch `from_epoch`, then linear up to `end`, reached exactly at epoch
/// `to_epoch - 1` (the last epoch of the range; the reference truncated and never got there).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LengthSchedule {
    pub start: usize,
    pub end: usize,
    #[serde(default)]
    pub from_epoch: usize,
    pub to_epoch: usize,
}

impl LengthSchedule {
    /// A constant length.
    pub fn constant(l: usize) -> Self {
        Self {
            start: l,
            end: l,
            from_epoch: 0,
            to_epoch: 1,
        }
    }

    /// The trace length at `epoch` (0-based).
    pub fn at(&self, epoch: usize) -> usize {
        let last = self.to_epoch.saturating_sub(1).max(self.from_epoch);
        if epoch >= last {
            return self.end;
        }
        if epoch <= self.from_epoch {
            return self.start;
        }
        let frac = (epoch - self.from_epoch) as f64 / (last - self.from_epoch) as f64;
        let l = self.start as f64 + frac * (self.end as f64 - self.start as f64);
        l.round() as usize
    }

    /// The schedule with its epochs scaled by `f` (for reduced budgets).
    pub fn scaled(&self, f: f64) -> Self {
        let s = |e: usize| (e as f64 * f).round() as usize;
        Self {
            from_epoch: s(self.from_epoch),
            to_epoch: s(self.to_epoch).max(s(self.from_epoch) + 1),
            ..*self
        }
    }

    /// Checks the fields; the field is named relative to the schedule.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.start == 0 || self.end == 0 {
            return Err(FieldError::new(
                "start/end",
                "trace lengths must be at least 1",
            ));
        }
        if self.to_epoch <= self.from_epoch {
            return Err(FieldError::new(
                "to_epoch",
                format!("must be greater than from_epoch ({})", self.from_epoch),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_its_end_value() {
        let s = LengthSchedule {
            start: 1,
            end: 10,
            from_epoch: 100,
            to_epoch: 800,
        };
        assert_eq!(s.at(0), 1);
        assert_eq!(s.at(100), 1);
        assert_eq!(s.at(799), 10);
        assert_eq!(s.at(5000), 10);
        let mid = s.at(449);
        assert!((5..=6).contains(&mid), "{mid}");
        // monotone
        assert!((0..800).all(|e| s.at(e) <= s.at(e + 1)));
        // 1 -> 3 over 200 epochs (pick-and-place) also reaches 3
        let p = LengthSchedule {
            start: 1,
            end: 3,
            from_epoch: 0,
            to_epoch: 200,
        };
        assert_eq!((p.at(0), p.at(199)), (1, 3));
        assert_eq!(LengthSchedule::constant(4).at(0), 4);
        let small = s.scaled(0.01);
        assert_eq!(small.at(small.to_epoch - 1), 10);
    }
}
