//! Which side runs the kernels.

use std::fmt;
use std::str::FromStr;

use super::error::BelError;

/// `Cpu`: the rayon twins. `Gpu`: wgpu (a hardware adapter, or the one `BEL_ADAPTER` names).
/// `Auto`: a hardware GPU when there is one, the CPU otherwise; never a software adapter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    Cpu,
    Gpu,
    #[default]
    Auto,
}

impl Backend {
    /// `BEL_BACKEND=cpu|gpu|auto`, `Auto` when unset.
    pub fn from_env() -> Result<Backend, BelError> {
        match std::env::var("BEL_BACKEND") {
            Ok(v) if !v.trim().is_empty() => v.parse(),
            _ => Ok(Backend::Auto),
        }
    }
}

impl FromStr for Backend {
    type Err = BelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            _ => Err(BelError::UnknownBackend(s.to_string())),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
            Backend::Auto => "auto",
        })
    }
}
