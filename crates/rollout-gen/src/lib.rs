//! Backward (BMIL) and forward (ablation) traces generated from learned dynamics models,
//! the perturbation strategies for a trace's first action, and rollout-length schedules.
//!
//! This crate is filled by the methods issue; today it holds no code. It depends only on
//! crates to its left in the data flow (envs, experts, models) and never chooses batches for
//! the policy.
