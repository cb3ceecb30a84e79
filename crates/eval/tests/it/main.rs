//! The integration tests of this crate, one binary (each module was its own file of tests).

mod cache;
mod goals;
mod plots;
mod robustness;
