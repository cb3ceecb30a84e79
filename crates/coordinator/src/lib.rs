//! The sweep coordinator: a gRPC service (tonic) that hands jobs (config + seed) to workers
//! under leases, and the SQLite results store (sqlx, migrations) they report into.
//!
//! This crate is filled by the sweeps issue; today it holds no code. It never runs jobs.
