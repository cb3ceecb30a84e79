//! The integration tests of this crate, one binary (each module was its own file of tests).

mod adroit;
mod ant_arena;
mod ant_maze;
mod fetch;
mod locomotion;
mod point_maze;

/// Values recorded from the Python envs, `tests/data/<file>`.
fn recorded(file: &str) -> serde_json::Value {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(file);
    let text = std::fs::read_to_string(&path).expect("recorded parity data");
    serde_json::from_str(&text).expect("parity json")
}

/// A JSON array of numbers.
fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}
