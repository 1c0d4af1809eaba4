//! The one error type of this crate; the bindings turn it into a JS exception whose
//! message is [`Error`]'s `Display`.

use sutureformer_bundle::BundleError;

/// What went wrong, naming the input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A bundle failed verification (the same check as the CLI's).
    #[error("model bundle: {0}")]
    Bundle(#[from] BundleError),
    /// The core refused an input (sizes, ranges, non-finite values).
    #[error("{during}: {source}")]
    Core {
        /// What was being done.
        during: &'static str,
        /// The core's error.
        #[source]
        source: sutureformer_core::Error,
    },
    /// The synthetic clip generator refused a request.
    #[error("synthetic clip: {0}")]
    Synth(#[from] sutureformer_synth::Error),
    /// An argument from the caller is unusable.
    #[error("{what}: {message}")]
    Argument {
        /// The argument.
        what: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// A labels file is not in the reference format (data-format.md §1).
    #[error("labels file{}: {message}", .index.map(|i| format!(", entry {i}")).unwrap_or_default())]
    Labels {
        /// The entry (index into `labels`), when one is at fault.
        index: Option<usize>,
        /// What is wrong.
        message: String,
    },
}

impl Error {
    /// An [`Error::Argument`].
    pub(crate) fn argument(what: &'static str, message: impl Into<String>) -> Self {
        Self::Argument {
            what,
            message: message.into(),
        }
    }
}

/// Attaches what was being done to a core error.
pub(crate) trait During<T> {
    /// The result with core errors wrapped as [`Error::Core`].
    fn during(self, what: &'static str) -> Result<T, Error>;
}

impl<T> During<T> for Result<T, sutureformer_core::Error> {
    fn during(self, during: &'static str) -> Result<T, Error> {
        self.map_err(|source| Error::Core { during, source })
    }
}
