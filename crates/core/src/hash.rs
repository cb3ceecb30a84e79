//! Content hashes recorded in artefacts (demo files, results) to tie them to their inputs.

use sha2::{Digest, Sha256};

/// Hex SHA-256 of `bytes`, shortened to 16 hex digits (64 bits): enough to tell configs apart.
pub fn short_hash(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest[..8].iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn hash_is_hex_and_content_sensitive() {
        let a = super::short_hash(b"scale = 8");
        assert_eq!(a.len(), 16);
        assert!(a.chars().all(|c| c.is_ascii_hexdigit()));
        assert_eq!(a, super::short_hash(b"scale = 8"));
        assert_ne!(a, super::short_hash(b"scale = 4"));
    }
}
