//! Shared, dependency-light pieces every funnel crate agrees on.
//!
//! * [`seed`]: one run seed drives everything; named sub-seeds are derived from it.
//! * [`hash`]: content hashes of configs, recorded in every artefact.
//! * [`code_version`]: the code that produced an artefact.
//! * [`paths`]: where configs and the unpacked native assets live.
//! * [`fs`]: atomic file writes (temporary file, fsync, rename).
//! * [`numerics`]: the process's floating-point mode (subnormals flushed to zero).
//!
//! Invariant: this crate does no I/O beyond reading environment variables and the writes its
//! callers ask [`fs::write_atomic`] for.

pub mod fs;
pub mod hash;
pub mod numerics;
pub mod paths;
pub mod seed;

/// One line for an error and its causes, outermost first, joined by ": ". A cause whose
/// message the line already holds (an error whose message prints its source, as most of
/// ours do) is left out, so nothing is said twice.
pub fn error_report<I, S>(messages: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let mut line = String::new();
    for m in messages {
        let m = m.as_ref();
        if line.is_empty() {
            line.push_str(m);
        } else if !m.is_empty() && !line.contains(m) {
            line.push_str(": ");
            line.push_str(m);
        }
    }
    line
}

/// [`error_report`] of an error and its `source()` chain.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut messages = Vec::new();
    let mut next = Some(e);
    while let Some(err) = next {
        messages.push(err.to_string());
        next = err.source();
    }
    error_report(messages)
}

/// How a binary ends: success, or `error: <report>` ([`error_report`]) on stderr and a
/// failure code. On error, `result` holds the error's messages, outermost first (anyhow's
/// `e.chain()`).
pub fn exit<I, S>(result: Result<(), I>) -> std::process::ExitCode
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(messages) => {
            eprintln!("error: {}", error_report(messages));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Version of the code that built this binary: `<crate version>+<git describe>`, `-dirty` when
/// tracked files outside `results/` differ from the commit.
pub fn code_version() -> &'static str {
    env!("FUNNEL_CODE_VERSION")
}

#[cfg(test)]
mod tests {
    #[test]
    fn error_report_says_each_cause_once() {
        let io = "No such file or directory (os error 2)";
        let outer = format!("cannot read config a.toml: {io}");
        assert_eq!(super::error_report([outer.as_str(), io]), outer);
        assert_eq!(
            super::error_report([
                "training failed",
                "dynamics model: too few rows",
                "too few rows"
            ]),
            "training failed: dynamics model: too few rows"
        );
        assert_eq!(super::error_report(["a", "", "b"]), "a: b");
        assert_eq!(super::error_report(Vec::<String>::new()), "");
    }
}
