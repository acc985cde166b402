//! Authenticated detection datagrams (`camera_bridge run --key-file`): an HMAC-SHA256 tag over
//! the datagram, appended to either form (JSON or compact) as a trailer (docs/camera.md
//! "Authentication"):
//!
//! ```text
//! datagram = body || "PMAC" || HMAC-SHA256(key, body)      (36 bytes after the body)
//! ```
//!
//! The trailer's magic lets the bridge tell a datagram without a tag from one with a wrong tag
//! (both are refused and counted as `unauthenticated`, but the log says which), and lets a bridge
//! without a key take tagged datagrams unchecked, so the detector can sign before the bridge is
//! given the key. The tag is compared in constant time (`hmac`'s `verify_slice`), so its timing
//! tells a forger nothing about how many bytes were right.

use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::path::Path;

/// The magic that starts the trailer.
pub const TAG_MAGIC: &[u8; 4] = b"PMAC";
/// HMAC-SHA256 tag length (bytes).
pub const TAG_LEN: usize = 32;
/// The trailer: magic and tag.
pub const TRAILER_LEN: usize = TAG_MAGIC.len() + TAG_LEN;
/// Shortest key accepted (bytes): below 128 bits a key could be guessed.
pub const MIN_KEY_LEN: usize = 16;

/// The shared key, as the HMAC state keyed with it (each tag starts from a copy).
#[derive(Clone)]
pub struct Key {
    keyed: Hmac<Sha256>,
    len: usize,
}

impl std::fmt::Debug for Key {
    // Never the key itself into a log.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Key({} bytes)", self.len)
    }
}

/// Why a datagram was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// No trailer: the sender does not sign.
    Missing,
    /// A trailer whose tag is not the body's under our key.
    Mismatch,
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Refused::Missing => "no HMAC tag (the bridge has a --key-file)",
            Refused::Mismatch => "HMAC tag does not match (another key, or the datagram altered)",
        })
    }
}

impl Key {
    /// A key from its bytes; at least [`MIN_KEY_LEN`].
    pub fn new(bytes: &[u8]) -> Result<Key, String> {
        if bytes.len() < MIN_KEY_LEN {
            return Err(format!(
                "{} bytes, expected at least {MIN_KEY_LEN} (e.g. `openssl rand -hex 32 > FILE`)",
                bytes.len()
            ));
        }
        Key::any_length(bytes)
    }

    fn any_length(bytes: &[u8]) -> Result<Key, String> {
        let keyed = <Hmac<Sha256> as Mac>::new_from_slice(bytes)
            .map_err(|e| format!("not an HMAC key: {e}"))?;
        Ok(Key {
            keyed,
            len: bytes.len(),
        })
    }

    /// Reads a key file: its bytes, less leading and trailing ASCII whitespace (so that an
    /// editor's final newline is not part of the key; the detector script trims the same way).
    pub fn load(path: &Path) -> Result<Key, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Key::new(bytes.trim_ascii()).map_err(|e| format!("{}: {e}", path.display()))
    }

    fn mac(&self, body: &[u8]) -> Hmac<Sha256> {
        let mut mac = self.keyed.clone();
        mac.update(body);
        mac
    }

    /// `body` with its trailer.
    pub fn sign(&self, body: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(body.len() + TRAILER_LEN);
        out.extend_from_slice(body);
        out.extend_from_slice(TAG_MAGIC);
        out.extend_from_slice(&self.mac(body).finalize().into_bytes());
        out
    }

    /// The body of a datagram whose tag is right.
    pub fn verify<'a>(&self, datagram: &'a [u8]) -> Result<&'a [u8], Refused> {
        let (body, tag) = split(datagram).ok_or(Refused::Missing)?;
        self.mac(body)
            .verify_slice(tag)
            .map_err(|_| Refused::Mismatch)?;
        Ok(body)
    }
}

/// The body and tag of a datagram that ends in a trailer; None without one.
pub fn split(datagram: &[u8]) -> Option<(&[u8], &[u8])> {
    let at = datagram.len().checked_sub(TRAILER_LEN)?;
    let (body, trailer) = datagram.split_at(at);
    let (magic, tag) = trailer.split_at(TAG_MAGIC.len());
    (magic == TAG_MAGIC).then_some((body, tag))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RFC 4231 test case 2 ("Jefe" is below our minimum, so the check goes through `mac`).
    #[test]
    fn the_tag_is_rfc_4231_hmac_sha256() {
        let key = Key::any_length(b"Jefe").unwrap();
        let tag = key
            .mac(b"what do ya want for nothing?")
            .finalize()
            .into_bytes();
        let hex: String = tag.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn signed_datagrams_verify_and_every_other_is_refused_saying_why() {
        let key = Key::new(b"0123456789abcdef0123456789abcdef").unwrap();
        let body = br#"{"frame": 1, "markers": []}"#;
        let signed = key.sign(body);
        assert_eq!(signed.len(), body.len() + TRAILER_LEN);
        assert_eq!(key.verify(&signed), Ok(&body[..]));
        assert_eq!(split(&signed), Some((&body[..], &signed[body.len() + 4..])));
        // Unsigned, or too short to hold a trailer at all.
        assert_eq!(key.verify(body), Err(Refused::Missing));
        assert_eq!(key.verify(b""), Err(Refused::Missing));
        assert_eq!(key.verify(b"PMAC"), Err(Refused::Missing));
        // Any flipped bit, in the body or the tag.
        for i in 0..signed.len() {
            let mut bad = signed.clone();
            bad[i] ^= 0x01;
            let want = if (body.len()..body.len() + 4).contains(&i) {
                Refused::Missing
            } else {
                Refused::Mismatch
            };
            assert_eq!(key.verify(&bad), Err(want), "byte {i}");
        }
        // Another key.
        let other = Key::new(b"fedcba9876543210fedcba9876543210").unwrap();
        assert_eq!(other.verify(&signed), Err(Refused::Mismatch));
        // A truncated tag is not a tag.
        assert_eq!(
            key.verify(&signed[..signed.len() - 1]),
            Err(Refused::Missing)
        );
    }

    #[test]
    fn short_and_unreadable_key_files_are_refused_with_the_file_named() {
        assert!(Key::new(b"short").unwrap_err().contains("at least 16"));
        let dir = std::env::temp_dir().join(format!("camera-bridge-auth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("k");
        std::fs::write(&file, "  0123456789abcdef0123\n").unwrap();
        let key = Key::load(&file).unwrap();
        // Surrounding whitespace is not part of the key.
        let same = Key::new(b"0123456789abcdef0123").unwrap();
        let signed = same.sign(b"body");
        assert_eq!(key.verify(&signed), Ok(&b"body"[..]));
        assert_eq!(format!("{key:?}"), "Key(20 bytes)");
        std::fs::write(&file, "\n").unwrap();
        let e = Key::load(&file).unwrap_err();
        assert!(e.contains("/k: 0 bytes, expected at least 16"), "{e}");
        let e = Key::load(&dir.join("none")).unwrap_err();
        assert!(e.contains("none: "), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
