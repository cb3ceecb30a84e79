//! The integration tests of this crate, one binary (each module was its own file of tests).

mod ant;
mod demos;
mod fetch;
mod mjrl;
mod planner;
mod rl;
