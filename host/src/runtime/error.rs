//! The one error type of the runtime and the algorithms built on it.

/// Everything that can go wrong, typed so callers can react (fall back to the CPU, fix input).
#[derive(Debug, thiserror::Error)]
pub enum BelError {
    #[error(
        "no GPU adapter matches {wanted}; adapters found: [{available}]. Set BEL_ADAPTER to a \
         substring of one of them (software adapters such as llvmpipe are used only when named), \
         or use --backend cpu"
    )]
    NoAdapter { wanted: String, available: String },
    #[error("adapter {adapter} lacks what bel needs: {what}")]
    MissingFeature { adapter: String, what: String },
    #[error("GPU out of memory: {0}")]
    OutOfMemory(String),
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    #[error("GPU error: {0}")]
    Gpu(String),
    #[error("unknown backend {0:?}: expected cpu, gpu or auto")]
    UnknownBackend(String),
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("{what} needs {needed} but the device allows {limit}")]
    TooLarge { what: String, needed: u64, limit: u64 },
}

impl BelError {
    /// The message without the `invalid input: ` prefix that the display adds, for an error
    /// that is passed on with its source prefixed ("file:line: ...") so it reads once.
    pub fn detail(&self) -> String {
        match self {
            BelError::InvalidInput(m) => m.clone(),
            other => other.to_string(),
        }
    }
}

pub type Result<T> = std::result::Result<T, BelError>;

/// Shorthand for an [`BelError::InvalidInput`].
pub fn invalid(msg: impl Into<String>) -> BelError {
    BelError::InvalidInput(msg.into())
}
