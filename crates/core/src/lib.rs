//! Shared, dependency-light pieces every funnel crate agrees on.
//!
//! * [`seed`]: one run seed drives everything; named sub-seeds are derived from it.
//! * [`hash`]: content hashes of configs, recorded in every artefact.
//! * [`code_version`]: the code that produced an artefact.
//! * [`paths`]: where configs and the unpacked native assets live.
//! * [`fs`]: atomic file writes (temporary file, fsync, rename).
//!
//! Invariant: this crate does no I/O beyond reading environment variables and the writes its
//! callers ask [`fs::write_atomic`] for.

pub mod fs;
pub mod hash;
pub mod paths;
pub mod seed;

/// Version of the code that built this binary: `<crate version>+<git describe>`.
pub fn code_version() -> &'static str {
    env!("FUNNEL_CODE_VERSION")
}
