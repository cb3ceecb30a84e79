//! The sweep worker: leases a job from the coordinator, runs train + eval, heartbeats, and
//! reports the robustness counts.
//!
//! This crate is filled by the sweeps issue; today it holds no code. It never decides what
//! to run.
