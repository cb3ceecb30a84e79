//! The integration tests of this crate, one binary (each module was its own file of tests).

mod fetch;
mod locomotion;
mod point_maze;
