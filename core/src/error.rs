//! The one error type of the core.

use core::fmt;

use crate::name::Name;

/// Everything that can go wrong in the core. Every variant says what was wrong and where
/// (which input, which index), so a caller can report it without guessing.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Error {
    /// A frame must be at least 2×2 pixels (coordinates divide by `W-1` and `H-1`).
    InvalidFrameSize {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// A value was NaN or infinite.
    NonFinite {
        /// Which input held it.
        what: &'static str,
        /// Index of the offending element in that input.
        index: usize,
    },
    /// A value lies outside its allowed range.
    OutOfRange {
        /// Which input held it.
        what: &'static str,
        /// Index of the offending element in that input.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// An input needs more elements than it has.
    TooFew {
        /// Which input is too short.
        what: &'static str,
        /// How many elements are needed.
        needed: usize,
        /// How many were given.
        found: usize,
    },
    /// Two inputs that must have the same length do not.
    LengthMismatch {
        /// Which pair of inputs disagrees.
        what: &'static str,
        /// The length required by the first input.
        expected: usize,
        /// The length found in the second input.
        found: usize,
    },
    /// A caller-provided buffer is too small.
    BufferTooSmall {
        /// Which buffer.
        what: &'static str,
        /// How many elements it must hold.
        needed: usize,
        /// How many it holds.
        available: usize,
    },
    /// Frame indices must increase strictly.
    NotIncreasing {
        /// Which input.
        what: &'static str,
        /// Index of the first element that is not larger than its predecessor.
        index: usize,
    },
    /// A fixed capacity of this crate would be exceeded.
    CapacityExceeded {
        /// Which capacity.
        what: &'static str,
        /// The limit.
        capacity: usize,
        /// What was asked for.
        requested: usize,
    },
    /// A name (of an extrapolator, setting, protocol, …) is not known.
    UnknownName {
        /// What kind of name was expected.
        what: &'static str,
    },
    /// A weights file (safetensors) is malformed or does not match the architecture.
    InvalidWeights {
        /// What is wrong.
        what: &'static str,
        /// The tensor or architecture key concerned (empty when none; long names are
        /// truncated).
        name: Name,
        /// Byte offset in the file where the problem was found.
        offset: usize,
    },
    /// A valid request this runtime does not support (an architecture choice, a mode).
    Unsupported {
        /// What is not supported.
        what: &'static str,
    },
}

/// Shorthand for results whose error is [`Error`].
pub type Result<T> = core::result::Result<T, Error>;

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::InvalidFrameSize { width, height } => write!(
                f,
                "invalid frame size {width}x{height}: width and height must be at least 2"
            ),
            Error::NonFinite { what, index } => {
                write!(f, "{what}[{index}] is not a finite number")
            }
            Error::OutOfRange { what, index, value } => {
                write!(f, "{what}[{index}] = {value} is out of range")
            }
            Error::TooFew {
                what,
                needed,
                found,
            } => write!(f, "{what}: needs at least {needed}, found {found}"),
            Error::LengthMismatch {
                what,
                expected,
                found,
            } => write!(f, "{what}: expected length {expected}, found {found}"),
            Error::BufferTooSmall {
                what,
                needed,
                available,
            } => write!(
                f,
                "buffer {what} too small: needs {needed} elements, has {available}"
            ),
            Error::NotIncreasing { what, index } => write!(
                f,
                "{what}[{index}] does not increase strictly over the previous entry"
            ),
            Error::CapacityExceeded {
                what,
                capacity,
                requested,
            } => write!(f, "{what}: {requested} exceeds the capacity {capacity}"),
            Error::UnknownName { what } => write!(f, "unknown {what}"),
            Error::InvalidWeights { what, name, offset } => {
                if name.as_str().is_empty() {
                    write!(f, "invalid weights at byte {offset}: {what}")
                } else {
                    write!(f, "invalid weights at byte {offset}: {what} ({name})")
                }
            }
            Error::Unsupported { what } => write!(f, "unsupported: {what}"),
        }
    }
}

impl core::error::Error for Error {}
