//! What can go wrong writing or reading a record, typed: the message says what and where, with the bound
//! broken; a lower error that caused it is its source.

/// Why a record could not be written or read back: what and where, with the bound broken. Its text is
/// the message; where a lower error caused it, that error is its source (the CLI prints it as
/// `caused by`).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file is not a record this build reads, or is truncated, corrupt or incomplete.
    #[error("{0}")]
    Invalid(String),
    /// What was being done when a lower error (I/O, JSON) happened.
    #[error("{what}")]
    Caused {
        /// What was being done, and where.
        what: String,
        /// The error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The file could not be opened as a regular file.
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// A write failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A header or trailer could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// A result of writing or reading a record.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;

/// Returns a [`RecordError::Invalid`] with the formatted message.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(RecordError::Invalid(format!($($t)*)))
    };
}

/// What was being done, added to a lower error or to a missing value.
pub(crate) trait Context<T> {
    /// The error, caused by the lower one (if any), with `what` as its message.
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T>;
    /// As [`Context::with_context`] with a fixed message.
    fn context(self, what: &str) -> Result<T>
    where
        Self: Sized,
    {
        self.with_context(|| what.to_string())
    }
}

impl<T, E: std::error::Error + Send + Sync + 'static> Context<T> for std::result::Result<T, E> {
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| RecordError::Caused {
            what: what(),
            source: Box::new(e),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.ok_or_else(|| RecordError::Invalid(what()))
    }
}

pub(crate) use bail;
