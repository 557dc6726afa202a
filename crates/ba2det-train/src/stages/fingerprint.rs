//! Fingerprints of a stage's inputs: what decides whether a finished artefact in the run folder is reused.
//!
//! A stage that finds a finished artefact (the G_θ checkpoint in `RUN/gba`, the detector in
//! `RUN/lba/detector`) reuses it only when the fingerprint recorded beside it ([`FINGERPRINT_FILE`]) equals the
//! fingerprint of this invocation's inputs: the config sections that shape it and the bytes of the files it
//! was trained on. Recomputed pseudo labels or reconstructions therefore retrain, even under an unchanged
//! config.
//!
//! The hash is 64-bit FNV-1a: a pure function of the bytes, the same on every platform and Rust version
//! (unlike `std`'s `DefaultHasher`), and fast enough for the run folder's few megabytes. It guards against
//! stale caches, not against adversaries. Every part is closed by its length, so that moving bytes from one
//! part to the next changes the fingerprint.

use std::io::Read;
use std::path::Path;

use ba2det_data::io::write_atomic;
use serde::Serialize;

use crate::TrainError;

/// The file, beside a finished artefact, that holds the fingerprint of the inputs it was made from.
pub(crate) const FINGERPRINT_FILE: &str = "inputs.fingerprint";

/// The code version in every fingerprint: an artefact made by another release of ba2det is recomputed.
pub(crate) const CODE_VERSION: &str = concat!("ba2det ", env!("CARGO_PKG_VERSION"));

const FNV_OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// A 64-bit FNV-1a hash over a sequence of parts (byte strings, serialised values, files).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Fingerprint {
    state: u64,
}

impl Fingerprint {
    /// The fingerprint of no parts.
    pub(crate) fn new() -> Self {
        Self {
            state: FNV_OFFSET_BASIS,
        }
    }

    fn raw(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.state ^= u64::from(b);
            self.state = self.state.wrapping_mul(FNV_PRIME);
        }
    }

    fn end_part(&mut self, tag: u8, len: u64) {
        self.raw(&[tag]);
        self.raw(&len.to_le_bytes());
    }

    /// Adds a byte string.
    pub(crate) fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        self.raw(bytes);
        self.end_part(b'b', bytes.len() as u64);
        self
    }

    /// Adds a value as its JSON (field order is declaration order, maps must be ordered: `BTreeMap`).
    ///
    /// # Errors
    /// [`TrainError::Fingerprint`] naming the value's type when it cannot be serialised.
    pub(crate) fn json<T: Serialize>(&mut self, value: &T) -> Result<&mut Self, TrainError> {
        let text = serde_json::to_vec(value).map_err(|source| TrainError::Fingerprint {
            what: std::any::type_name::<T>(),
            source,
        })?;
        Ok(self.bytes(&text))
    }

    /// Adds the bytes of a file; a missing file adds a marker of its absence (distinct from an empty file).
    ///
    /// # Errors
    /// [`TrainError::Io`] naming the file when it exists but cannot be read.
    pub(crate) fn file(&mut self, path: &Path) -> Result<&mut Self, TrainError> {
        let mut file = match std::fs::File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                self.end_part(b'-', 0);
                return Ok(self);
            }
            Err(e) => return Err(TrainError::io("fingerprinting", path, e)),
        };
        let mut buffer = vec![0u8; 1 << 16];
        let mut len = 0u64;
        loop {
            let n = file
                .read(&mut buffer)
                .map_err(|e| TrainError::io("fingerprinting", path, e))?;
            if n == 0 {
                break;
            }
            self.raw(&buffer[..n]);
            len += n as u64;
        }
        self.end_part(b'f', len);
        Ok(self)
    }

    /// The fingerprint as 16 hex digits.
    pub(crate) fn hex(&self) -> String {
        format!("{:016x}", self.state)
    }
}

/// The fingerprint recorded in `path`, or `None` when there is none (or it cannot be read: nothing to reuse).
pub(crate) fn recorded(path: &Path) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_string())
}

/// Records `fingerprint` in `path`, atomically.
///
/// # Errors
/// [`TrainError::Dataset`] naming the file when it cannot be written.
pub(crate) fn record(path: &Path, fingerprint: &str) -> Result<(), TrainError> {
    Ok(write_atomic(path, format!("{fingerprint}\n").as_bytes())?)
}

/// Removes the fingerprint in `path` (before an artefact is rewritten, so that a killed run never pairs the
/// old fingerprint with new contents).
///
/// # Errors
/// [`TrainError::Io`] naming the file when it exists but cannot be removed.
pub(crate) fn forget(path: &Path) -> Result<(), TrainError> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(TrainError::io("removing", path, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_raw_hash_is_64_bit_fnv_1a() {
        // Reference values of FNV-1a 64 (draft-eastlake-fnv, test vectors "" and "a").
        let mut f = Fingerprint::new();
        assert_eq!(f.hex(), "cbf29ce484222325");
        f.raw(b"a");
        assert_eq!(f.hex(), "af63dc4c8601ec8c");
        let mut g = Fingerprint::new();
        g.raw(b"foobar");
        assert_eq!(g.hex(), "85944171f73967e8");
    }

    #[test]
    fn parts_are_delimited_and_a_missing_file_differs_from_an_empty_one() {
        let hex = |parts: &[&[u8]]| {
            let mut f = Fingerprint::new();
            for p in parts {
                f.bytes(p);
            }
            f.hex()
        };
        assert_ne!(hex(&[b"ab", b"c"]), hex(&[b"a", b"bc"]));
        assert_eq!(hex(&[b"ab", b"c"]), hex(&[b"ab", b"c"]));

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.txt");
        let of_file = |p: &Path| Fingerprint::new().file(p).unwrap().hex();
        let missing = of_file(&path);
        std::fs::write(&path, b"").unwrap();
        let empty = of_file(&path);
        std::fs::write(&path, b"Car 0 0").unwrap();
        let full = of_file(&path);
        assert!(missing != empty && empty != full, "{missing} {empty} {full}");
        // A file hashes as a byte string of its contents would, but for the part's tag.
        assert_ne!(full, hex(&[b"Car 0 0"]));
        std::fs::write(&path, b"Car 0 0").unwrap();
        assert_eq!(of_file(&path), full);
    }

    #[test]
    fn a_recorded_fingerprint_reads_back_and_is_forgotten() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub").join(FINGERPRINT_FILE);
        assert_eq!(recorded(&path), None);
        record(&path, "0123456789abcdef").unwrap();
        assert_eq!(recorded(&path).as_deref(), Some("0123456789abcdef"));
        forget(&path).unwrap();
        forget(&path).unwrap();
        assert_eq!(recorded(&path), None);
    }
}
