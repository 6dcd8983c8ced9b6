//! The wgpu side: adapter choice, a headless device, one compiled pipeline per kernel entry
//! point, pooled buffers, window-by-window dispatch and readback, and typed errors.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use bytemuck::Pod;
use wgpu::util::DeviceExt;

use super::error::{BelError, Result};
use super::pool::BufferPool;
use bel_kernels::{Access, Kernel};

/// How to pick and drive the device; `from_env` reads `BEL_ADAPTER`.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Case-insensitive substring of the adapter name; required for software adapters.
    pub adapter: Option<String>,
    /// Lower cap on workgroups per grid dimension (tests use it to exercise folding).
    pub max_workgroups_per_dim: Option<u32>,
    /// Lower cap on bytes per storage binding (tests use it to exercise windowing).
    pub max_binding_bytes: Option<u64>,
}

impl GpuOptions {
    pub fn from_env() -> GpuOptions {
        GpuOptions {
            adapter: std::env::var("BEL_ADAPTER").ok().filter(|s| !s.trim().is_empty()),
            ..GpuOptions::default()
        }
    }
}

/// What `bel info` prints about one adapter.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
}

impl AdapterSummary {
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }
}

/// An instance of `backends` only: one that includes GL initialises EGL, which prints
/// "XDG_RUNTIME_DIR is invalid" on headless machines even when Vulkan is then chosen.
fn instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    wgpu::Instance::new(desc)
}

fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal => 0,
        wgpu::Backend::Dx12 => 1,
        _ => 2,
    }
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn enumerate(instance: &wgpu::Instance, backends: wgpu::Backends) -> Vec<wgpu::Adapter> {
    pollster::block_on(instance.enumerate_adapters(backends))
}

/// Adapters to choose from: Vulkan, Metal and DX12 first; GL only when none of those exists
/// (probing GL also prints EGL noise on headless machines).
fn candidates() -> Vec<wgpu::Adapter> {
    let primary = enumerate(&instance(wgpu::Backends::PRIMARY), wgpu::Backends::PRIMARY);
    if primary.is_empty() { enumerate(&instance(wgpu::Backends::GL), wgpu::Backends::GL) } else { primary }
}

/// Every adapter wgpu finds, hardware first, Vulkan before GL.
pub fn list_adapters() -> Vec<AdapterSummary> {
    let mut v: Vec<AdapterSummary> = enumerate(&instance(wgpu::Backends::all()), wgpu::Backends::all())
        .iter()
        .map(|a| AdapterSummary { info: a.get_info(), limits: a.limits(), features: a.features() })
        .collect();
    v.sort_by_key(|s| (type_rank(s.info.device_type), backend_rank(s.info.backend)));
    v
}

/// The adapter `wanted` names (substring), or else the best hardware adapter.
fn choose(adapters: Vec<wgpu::Adapter>, wanted: Option<&str>) -> Result<wgpu::Adapter> {
    let describe = |a: &wgpu::Adapter| {
        let i = a.get_info();
        format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
    };
    let available = adapters.iter().map(describe).collect::<Vec<_>>().join(", ");
    let mut candidates: Vec<wgpu::Adapter> = adapters
        .into_iter()
        .filter(|a| {
            let i = a.get_info();
            match wanted {
                Some(w) => i.name.to_lowercase().contains(&w.to_lowercase()),
                None => i.device_type != wgpu::DeviceType::Cpu,
            }
        })
        .collect();
    candidates.sort_by_key(|a| {
        let i = a.get_info();
        (type_rank(i.device_type), backend_rank(i.backend))
    });
    candidates.into_iter().next().ok_or_else(|| BelError::NoAdapter {
        wanted: wanted.map_or("a hardware GPU".to_string(), |w| format!("{w:?}")),
        available,
    })
}

/// Whether any hardware adapter exists (what `Backend::Auto` asks).
pub fn hardware_adapter_present() -> bool {
    choose(candidates(), None).is_ok()
}

/// One storage binding of a dispatch: a buffer window.
#[derive(Clone, Copy)]
pub struct Binding<'a> {
    pub index: u32,
    pub buffer: &'a wgpu::Buffer,
    pub offset: u64,
    pub size: u64,
}

impl<'a> Binding<'a> {
    pub fn whole(index: u32, buffer: &'a wgpu::Buffer, size: u64) -> Self {
        Binding { index, buffer, offset: 0, size }
    }
}

/// A headless wgpu device with its caches.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    max_workgroups_per_dim: u32,
    max_binding_bytes: u64,
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    pipelines: Mutex<HashMap<(&'static str, &'static str), wgpu::ComputePipeline>>,
    pool: BufferPool,
    lost: Arc<Mutex<Option<String>>>,
    /// Error scopes are a per-device stack, so operations from several threads are serialised.
    op_lock: Mutex<()>,
}

impl Gpu {
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        let adapter = choose(candidates(), opts.adapter.as_deref())?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        if limits.max_compute_invocations_per_workgroup < 256 {
            return Err(BelError::MissingFeature {
                adapter: info.name.clone(),
                what: "256 invocations per workgroup".into(),
            });
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("bel"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| BelError::Gpu(format!("requesting a device from {}: {e}", info.name)))?;
        let lost = Arc::new(Mutex::new(None));
        let lost_slot = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            *lost_slot.lock().unwrap() = Some(format!("{reason:?}: {msg}"));
        });
        // Errors outside an error scope must not abort the process; they surface as Gpu errors
        // through the scopes every operation opens.
        device.on_uncaptured_error(Arc::new(|e| eprintln!("bel: uncaptured wgpu error: {e}")));
        let max_workgroups_per_dim =
            opts.max_workgroups_per_dim.map_or(limits.max_compute_workgroups_per_dimension, |m| {
                m.min(limits.max_compute_workgroups_per_dimension)
            });
        let max_binding_bytes = opts
            .max_binding_bytes
            .map_or(limits.max_storage_buffer_binding_size, |m| m.min(limits.max_storage_buffer_binding_size));
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            max_workgroups_per_dim,
            max_binding_bytes,
            modules: Mutex::default(),
            pipelines: Mutex::default(),
            pool: BufferPool::default(),
            lost,
            op_lock: Mutex::new(()),
        })
    }

    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }
    pub fn max_workgroups_per_dim(&self) -> u32 {
        self.max_workgroups_per_dim
    }
    /// Bytes one storage binding may span, as used for windowing.
    pub fn max_binding_bytes(&self) -> u64 {
        self.max_binding_bytes
    }
    pub fn pool(&self) -> &BufferPool {
        &self.pool
    }
    /// Pipelines compiled so far (one per kernel entry point, reused).
    pub fn pipelines_compiled(&self) -> usize {
        self.pipelines.lock().unwrap().len()
    }

    fn check_lost(&self) -> Result<()> {
        match self.lost.lock().unwrap().as_ref() {
            Some(why) => Err(BelError::DeviceLost(why.clone())),
            None => Ok(()),
        }
    }

    /// Runs `f` inside out-of-memory and validation error scopes and maps what they catch.
    /// Operations are serialised per device; `f` must not call `scoped` itself.
    pub fn scoped<T>(&self, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let _serial = self.op_lock.lock().unwrap_or_else(|p| p.into_inner());
        self.check_lost()?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(validation.pop());
        let o = pollster::block_on(oom.pop());
        self.check_lost()?;
        if let Some(e) = o {
            return Err(BelError::OutOfMemory(e.to_string()));
        }
        if let Some(e) = v {
            return Err(BelError::Gpu(e.to_string()));
        }
        out
    }

    fn pipeline(&self, kernel: &Kernel, entry: &'static str) -> wgpu::ComputePipeline {
        let key = (kernel.name, entry);
        if let Some(p) = self.pipelines.lock().unwrap().get(&key) {
            return p.clone();
        }
        let module = {
            let mut modules = self.modules.lock().unwrap();
            modules
                .entry(kernel.name)
                .or_insert_with(|| {
                    let desc = wgpu::ShaderModuleDescriptor {
                        label: Some(kernel.name),
                        source: wgpu::ShaderSource::Wgsl(kernel.source().into()),
                    };
                    self.device.create_shader_module(desc)
                })
                .clone()
        };
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        self.pipelines.lock().unwrap().insert(key, pipeline.clone());
        pipeline
    }

    /// A pooled storage buffer holding `data` (at least 4 bytes).
    pub fn upload<T: Pod>(&self, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let buf = self.storage(bytes.len() as u64);
        if !bytes.is_empty() {
            self.queue.write_buffer(&buf, 0, bytes);
        }
        buf
    }

    /// A pooled, uninitialised storage buffer of at least `size` bytes.
    pub fn storage(&self, size: u64) -> wgpu::Buffer {
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
        self.pool.acquire(&self.device, usage, size.max(4))
    }

    /// Returns buffers to the pool.
    pub fn recycle(&self, buffers: impl IntoIterator<Item = wgpu::Buffer>) {
        buffers.into_iter().for_each(|b| self.pool.release(b));
    }

    pub fn encoder(&self) -> wgpu::CommandEncoder {
        self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("bel") })
    }

    /// Records one dispatch of a kernel entry point over `workgroups` workgroups (folded into a
    /// 2D grid) with a uniform parameter block at binding `params_binding` and storage bindings.
    pub fn record<P: Pod>(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        (kernel, entry): (&Kernel, &'static str),
        params_binding: u32,
        params: &P,
        storage: &[Binding<'_>],
        workgroups: u32,
    ) -> Result<()> {
        if workgroups == 0 {
            return Ok(());
        }
        let grid = super::dispatch::grid(workgroups, self.max_workgroups_per_dim)?;
        check_slots(kernel, entry, params_binding, storage)?;
        for b in storage {
            if b.size > self.max_binding_bytes {
                let name = kernel.slot(b.index).map_or("", |s| s.name);
                return Err(BelError::TooLarge {
                    what: format!("{}::{entry} binding {} ({name})", kernel.name, b.index),
                    needed: b.size,
                    limit: self.max_binding_bytes,
                });
            }
        }
        let pipeline = self.pipeline(kernel, entry);
        let uniform = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("bel params"),
            contents: bytemuck::bytes_of(params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry { binding: params_binding, resource: uniform.as_entire_binding() }];
        entries.extend(storage.iter().map(|b| wgpu::BindGroupEntry {
            binding: b.index,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: b.buffer,
                offset: b.offset,
                size: wgpu::BufferSize::new(b.size.max(4).next_multiple_of(4)),
            }),
        }));
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(entry), timestamp_writes: None });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(grid[0], grid[1], grid[2]);
        Ok(())
    }

    /// Submits `encoder` after appending copies of the `(buffer, offset, bytes)` ranges into one
    /// staging buffer, waits, and returns each range as `T`s.
    pub fn submit_and_read<T: Pod>(
        &self,
        mut encoder: wgpu::CommandEncoder,
        ranges: &[(&wgpu::Buffer, u64, u64)],
    ) -> Result<Vec<Vec<T>>> {
        let total: u64 = ranges.iter().map(|r| r.2.next_multiple_of(4)).sum();
        let usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let staging = self.pool.acquire(&self.device, usage, total.max(4));
        let mut at = 0;
        for &(buf, off, len) in ranges {
            if len > 0 {
                encoder.copy_buffer_to_buffer(buf, off, &staging, at, len.next_multiple_of(4));
            }
            at += len.next_multiple_of(4);
        }
        let index = self.queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        let slice = staging.slice(..total.max(4));
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: None })
            .map_err(|e| BelError::Gpu(format!("waiting for the device: {e}")))?;
        rx.recv()
            .map_err(|_| BelError::Gpu("readback callback dropped".into()))?
            .map_err(|e| BelError::Gpu(format!("mapping the readback buffer: {e}")))?;
        let out = {
            let view =
                slice.get_mapped_range().map_err(|e| BelError::Gpu(format!("reading the readback buffer: {e}")))?;
            let mut at = 0usize;
            ranges
                .iter()
                .map(|r| {
                    let bytes = &view[at..at + r.2 as usize];
                    at += r.2.next_multiple_of(4) as usize;
                    bytemuck::pod_collect_to_vec(bytes)
                })
                .collect()
        };
        staging.unmap();
        self.pool.release(staging);
        Ok(out)
    }
}

/// Checks what an operation binds against its kernel's declared slots (which
/// `kernels/tests/wgsl_contract.rs` checks against the WGSL): the parameter block on a uniform
/// slot, every buffer on a storage slot, no slot twice.
fn check_slots(kernel: &Kernel, entry: &str, params_binding: u32, storage: &[Binding<'_>]) -> Result<()> {
    let bad = |what: String| Err(BelError::Gpu(format!("{}::{entry}: {what}", kernel.name)));
    if kernel.slot(params_binding).map(|s| s.access) != Some(Access::Uniform) {
        return bad(format!("binding {params_binding} is not a uniform slot for the parameters"));
    }
    for (i, b) in storage.iter().enumerate() {
        match kernel.slot(b.index) {
            Some(s) if s.access != Access::Uniform => {}
            _ => return bad(format!("binding {} is not a storage slot", b.index)),
        }
        if b.index == params_binding || storage[..i].iter().any(|o| o.index == b.index) {
            return bad(format!("binding {} is bound twice", b.index));
        }
    }
    Ok(())
}
