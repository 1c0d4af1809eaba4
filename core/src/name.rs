//! Short fixed-capacity names (of a tensor or an architecture key) that errors carry:
//! the bottom layer, used by the error type and the model loader alike.

use core::fmt;

/// The most bytes a [`Name`] keeps.
pub const NAME_CAP: usize = 47;

/// A short name (of a tensor or an architecture key) carried by errors: fixed capacity,
/// longer names are truncated.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Name {
    len: u8,
    bytes: [u8; NAME_CAP],
}

impl Name {
    /// The empty name.
    pub const EMPTY: Name = Name {
        len: 0,
        bytes: [0; NAME_CAP],
    };

    /// A name from bytes (truncated to [`NAME_CAP`]).
    pub fn from_bytes(b: &[u8]) -> Self {
        let mut n = Self::EMPTY;
        n.push(b);
        n
    }

    fn push(&mut self, b: &[u8]) {
        let len = usize::from(self.len);
        let k = b.len().min(NAME_CAP - len);
        self.bytes[len..len + k].copy_from_slice(&b[..k]);
        self.len = (len + k) as u8;
    }

    /// The name as text (the longest valid UTF-8 prefix).
    pub fn as_str(&self) -> &str {
        let b = &self.bytes[..usize::from(self.len)];
        match core::str::from_utf8(b) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

impl From<&str> for Name {
    fn from(s: &str) -> Self {
        Self::from_bytes(s.as_bytes())
    }
}

impl fmt::Write for Name {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.push(s.as_bytes());
        Ok(())
    }
}

impl fmt::Debug for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}
