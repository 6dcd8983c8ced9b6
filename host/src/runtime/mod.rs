//! The runtime: backend choice, the wgpu device and its caches, dispatch splitting, errors.
//! Algorithms call [`Engine`] operations (in `crate::ops`) and never branch on the backend.

mod backend;
pub mod dispatch;
mod error;
mod gpu;
mod item_map;
pub mod limits;
mod pool;

pub use backend::Backend;
pub use error::{BelError, Result, invalid};
pub use gpu::{AdapterSummary, Binding, Gpu, GpuOptions, hardware_adapter_present, list_adapters};
pub use limits::Limit;
pub use pool::BufferPool;
/// wgpu itself, for embedders that report on or hand in devices.
pub use wgpu;
pub use wgpu::DeviceType;

use std::sync::Arc;

/// Where an [`Engine`] runs.
#[derive(Clone)]
enum Exec {
    Cpu,
    Gpu(Arc<Gpu>),
}

/// The handle every algorithm takes: a resolved backend (a GPU device, or the CPU with its own
/// rayon pool). Cheap to clone; embedders may build one around their own options.
#[derive(Clone)]
pub struct Engine {
    exec: Exec,
    threads: Option<Arc<rayon::ThreadPool>>,
}

impl Engine {
    /// The CPU twins on rayon's global pool.
    pub fn cpu() -> Engine {
        Engine { exec: Exec::Cpu, threads: None }
    }

    /// The CPU twins on a private pool of `threads` threads.
    pub fn cpu_with_threads(threads: usize) -> Result<Engine> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| BelError::InvalidInput(format!("thread pool of {threads}: {e}")))?;
        Ok(Engine { exec: Exec::Cpu, threads: Some(Arc::new(pool)) })
    }

    /// A GPU engine with explicit options.
    pub fn gpu(opts: &GpuOptions) -> Result<Engine> {
        Ok(Engine { exec: Exec::Gpu(Arc::new(Gpu::new(opts)?)), threads: None })
    }

    /// Resolves `backend` with `BEL_ADAPTER` from the environment.
    pub fn new(backend: Backend) -> Result<Engine> {
        Self::with_options(backend, &GpuOptions::from_env())
    }

    /// `Auto` takes a hardware GPU when one exists (or the adapter `opts` names), else the CPU.
    pub fn with_options(backend: Backend, opts: &GpuOptions) -> Result<Engine> {
        match backend {
            Backend::Cpu => Ok(Engine::cpu()),
            Backend::Gpu => Engine::gpu(opts),
            Backend::Auto => match Engine::gpu(opts) {
                Ok(e) => Ok(e),
                Err(BelError::NoAdapter { .. }) => Ok(Engine::cpu()),
                Err(e) => Err(e),
            },
        }
    }

    /// `BEL_BACKEND` and `BEL_ADAPTER` from the environment.
    pub fn from_env() -> Result<Engine> {
        Self::new(Backend::from_env()?)
    }

    pub fn backend(&self) -> Backend {
        match self.exec {
            Exec::Cpu => Backend::Cpu,
            Exec::Gpu(_) => Backend::Gpu,
        }
    }

    /// The device, when this engine runs on one.
    pub fn device(&self) -> Option<&Gpu> {
        match &self.exec {
            Exec::Gpu(g) => Some(g),
            Exec::Cpu => None,
        }
    }

    /// `"cpu (N threads)"` or `"gpu: <adapter> (<backend>)"`.
    pub fn describe(&self) -> String {
        match &self.exec {
            Exec::Cpu => format!("cpu ({} threads)", self.cpu_threads()),
            Exec::Gpu(g) => format!("gpu: {} ({:?})", g.info().name, g.info().backend),
        }
    }

    pub fn cpu_threads(&self) -> usize {
        self.threads.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }

    /// Runs a CPU twin inside this engine's thread pool.
    pub(crate) fn on_cpu<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.threads {
            Some(p) => p.install(f),
            None => f(),
        }
    }

    /// The one place an operation's backend is chosen (every `ops` call goes through it):
    /// on a CPU engine `cpu` runs the kernel's twin on this engine's threads; on a GPU engine
    /// `gpu` uploads, records and reads back inside the device's error scopes, so a validation
    /// or out-of-memory error comes back as a [`BelError`], never a panic. `io` is what the
    /// operation writes in place (its `&mut` slices), handed to whichever side runs.
    pub(crate) fn run<S: Send, T: Send>(
        &self,
        io: S,
        cpu: impl FnOnce(S) -> Result<T> + Send,
        gpu: impl FnOnce(&Gpu, S) -> Result<T>,
    ) -> Result<T> {
        match self.device() {
            None => self.on_cpu(|| cpu(io)),
            Some(g) => g.scoped(|| gpu(g, io)),
        }
    }
}
