//! The sweep coordinator: a gRPC service (tonic) that hands jobs (one resolved config + one
//! seed) to workers under leases, and the SQLite results store (sqlx, `migrations/`) the
//! workers report counts into.
//!
//! - [`sweep`] (`funnel_config::sweep`): sweep files -> validated job plans (nothing queued
//!   unless all resolve).
//! - [`store`]: every state change is one transaction; the file is the whole state.
//! - [`service`]: the `funnel.v1.Coordinator` RPCs behind the bearer token; [`service::serve`].
//!
//! It links neither libtorch nor MuJoCo: planning needs only `funnel-config`.
//!
//! Invariant: the coordinator never runs jobs and never trusts a report it cannot tie to the
//! job's current lease.

pub mod fixtures;
pub mod service;
pub mod store;

pub use funnel_config::sweep;

pub use service::{ServeOptions, serve};
pub use store::{Store, StoreError};
