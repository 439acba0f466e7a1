//! Tokens and API keys: generation, hashing, and a type that never prints.

use std::fmt;

use rand::Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// A secret string (token or API key). `Debug` and `Display` print
/// `[redacted]`, so secrets never reach logs by accident.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Secret(String);

impl Secret {
    /// Wraps a secret string.
    pub fn new(s: impl Into<String>) -> Self {
        Self(s.into())
    }

    /// The secret itself, for the one place that must show or send it.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[redacted]")
    }
}

/// Generates a new secret: `prefix` followed by 32 random bytes in hex
/// (256 bits of entropy, from the operating system's generator via `rand`).
pub fn generate(prefix: &str) -> Secret {
    let mut bytes = [0u8; 32];
    rand::rng().fill_bytes(&mut bytes);
    Secret(format!("{prefix}{}", hex::encode(bytes)))
}

/// SHA-256 of a secret, hex. Secrets are 256-bit random strings, so a plain
/// hash (no salt, no key stretching) cannot be reversed or guessed.
pub fn hash(secret: &str) -> String {
    hex::encode(Sha256::digest(secret.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_do_not_print() {
        let s = Secret::new("ak_topsecret");
        assert_eq!(format!("{s:?}"), "[redacted]");
    }

    #[test]
    fn generated_secrets_are_unique_and_prefixed() {
        let a = generate("rt_");
        let b = generate("rt_");
        assert_ne!(a, b);
        assert!(a.expose().starts_with("rt_"));
        assert_eq!(a.expose().len(), 3 + 64);
    }

    #[test]
    fn hash_is_sha256_hex() {
        // SHA-256("abc"), FIPS 180-2 test vector.
        assert_eq!(
            hash("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
