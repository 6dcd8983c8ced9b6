//! The backend option that every subcommand doing computation flattens into its arguments, so
//! that `--backend` and `BEL_BACKEND` mean the same everywhere and one place turns them into an
//! [`Engine`].

use bel::{Backend, Engine};
use clap::Args;

use super::CliResult;

#[derive(Args, Clone, Copy, Debug)]
pub struct EngineArgs {
    /// Where the kernels run: cpu (rayon), gpu (wgpu) or auto (a GPU when one is found, else
    /// the CPU).
    #[arg(long, env = "BEL_BACKEND", default_value = "auto", value_parser = parse_backend)]
    pub backend: Backend,
}

/// A set but empty `BEL_BACKEND` means auto, as [`Backend::from_env`] reads it.
fn parse_backend(s: &str) -> Result<Backend, String> {
    if s.trim().is_empty() { Ok(Backend::Auto) } else { s.parse().map_err(|e: bel::BelError| e.to_string()) }
}

impl EngineArgs {
    pub fn engine(&self) -> CliResult<Engine> {
        Ok(Engine::new(self.backend)?)
    }
}
