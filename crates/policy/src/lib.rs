//! Training algorithms (BC, BMIL, BMIL-forwards, VINS; later DART, DAgger, RIME) behind one
//! `Trainer` interface whose result is a [`funnel_envs::Actor`]-implementing policy.
//!
//! This crate is filled by the methods issue; today it holds no code. Each algorithm will be
//! one file that reads like its algorithm box; it never computes evaluation statistics.

pub use funnel_envs::Actor;
