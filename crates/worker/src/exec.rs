//! The job side of `worker exec`: one job in a child process that tells its parent how far it
//! is ([`LineProgress`], one line on stdout per half second) and exits when its parent goes
//! away.

use std::io::Read;

pub use crate::progress::LineProgress;

/// Exits the process as soon as stdin closes (the parent worker died or killed us).
pub fn exit_with_parent() {
    std::thread::spawn(|| {
        let mut buf = [0u8; 64];
        let mut stdin = std::io::stdin();
        loop {
            match stdin.read(&mut buf) {
                Ok(0) | Err(_) => {
                    tracing::warn!("parent worker gone: stopping the job");
                    std::process::exit(3);
                }
                Ok(_) => {}
            }
        }
    });
}
