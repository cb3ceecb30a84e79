//! Seeding: a run has ONE seed; every random stream in it is derived from that seed and a
//! label, so two runs with the same seed draw the same numbers and two components of one run
//! never share a stream by accident.

use rand::SeedableRng;
use sha2::{Digest, Sha256};

/// The random generator used everywhere in funnel (fast, portable, reproducible).
pub type Rng = rand_chacha::ChaCha8Rng;

/// Derives a child seed from `parent` and a label, e.g. `derive(run_seed, "eval")`.
pub fn derive(parent: u64, label: &str) -> u64 {
    let mut h = Sha256::new();
    h.update(parent.to_le_bytes());
    h.update((label.len() as u64).to_le_bytes());
    h.update(label.as_bytes());
    let out = h.finalize();
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&out[..8]);
    u64::from_le_bytes(bytes)
}

/// Derives a child seed from `parent`, a label and an index (trial number, cell, ...).
pub fn derive_indexed(parent: u64, label: &str, index: u64) -> u64 {
    derive(derive(parent, label), &index.to_string())
}

/// A seed that content determines (e.g. a start state's bytes): for streams that belong to a
/// state rather than to a run, so the same state always continues the same way.
pub fn from_bytes(bytes: &[u8]) -> u64 {
    let out = Sha256::digest(bytes);
    let mut first = [0u8; 8];
    first.copy_from_slice(&out[..8]);
    u64::from_le_bytes(first)
}

/// A generator seeded with `seed`.
pub fn rng(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn derived_seeds_are_stable_and_distinct() {
        assert_eq!(derive(7, "eval"), derive(7, "eval"));
        assert_ne!(derive(7, "eval"), derive(7, "train"));
        assert_ne!(derive(7, "eval"), derive(8, "eval"));
        assert_ne!(derive_indexed(7, "cell", 1), derive_indexed(7, "cell", 2));
        // label/index boundaries cannot collide: ("ab", 1) vs ("a", ...) differ
        assert_ne!(derive(1, "ab"), derive(derive(1, "a"), "b"));
        assert_eq!(from_bytes(b"start"), from_bytes(b"start"));
        assert_ne!(from_bytes(b"start"), from_bytes(b"starts"));
    }

    #[test]
    fn same_seed_same_stream() {
        let a: Vec<u32> = (0..5)
            .map(|_| 0)
            .scan(rng(3), |r, _| Some(r.random()))
            .collect();
        let b: Vec<u32> = (0..5)
            .map(|_| 0)
            .scan(rng(3), |r, _| Some(r.random()))
            .collect();
        assert_eq!(a, b);
    }
}
