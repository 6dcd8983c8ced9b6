//! The shape most kernels share: one entry point over `n` items, where each item owns a fixed
//! slice of some buffers (its input and its output) and every item reads the whole of the
//! others (a BVH, a segment list, an accumulator). An operation gives its buffer list; this
//! uploads it, splits the items into windows that keep every binding under the device's
//! limit and its offsets aligned ([`super::dispatch`]), records one dispatch per window,
//! reads the one output back and returns the buffers to the pool.

use bel_kernels::Kernel;
use bytemuck::Pod;

use super::dispatch;
use super::error::{BelError, Result};
use super::gpu::{Binding, Gpu};

/// How one buffer of an [`ItemMap`] is bound.
enum Role {
    /// Bound whole to every window.
    Shared,
    /// `stride` bytes per item; each window binds its own items.
    PerItem(u64),
    /// The output, `stride` bytes per item, read back.
    Output(u64),
    /// The output, bound whole to every window (an accumulator), read back.
    Accumulator,
}

struct Buffer<'a> {
    slot: u32,
    bytes: std::borrow::Cow<'a, [u8]>,
    role: Role,
}

/// A dispatch over items, built by [`Gpu::items`].
pub(crate) struct ItemMap<'g, 'a> {
    gpu: &'g Gpu,
    kernel: &'static Kernel,
    entry: &'static str,
    items: usize,
    granule: usize,
    buffers: Vec<Buffer<'a>>,
}

impl Gpu {
    /// A dispatch of `kernel`'s `entry` over `items` items, with its parameter block at slot 0.
    pub(crate) fn items<'a>(&self, kernel: &'static Kernel, entry: &'static str, items: usize) -> ItemMap<'_, 'a> {
        ItemMap { gpu: self, kernel, entry, items, granule: dispatch::GRANULE, buffers: Vec::new() }
    }
}

impl<'a> ItemMap<'_, 'a> {
    /// Windows hold a multiple of `granule` items (default [`dispatch::GRANULE`]).
    pub(crate) fn granule(mut self, granule: usize) -> Self {
        self.granule = granule;
        self
    }

    /// `data` bound whole to every window. An empty slice is bound as one zeroed element, since
    /// a binding cannot be empty.
    pub(crate) fn shared<T: Pod>(mut self, slot: u32, data: &'a [T]) -> Self {
        let bytes =
            if data.is_empty() { vec![0u8; size_of::<T>().max(4)].into() } else { bytemuck::cast_slice(data).into() };
        self.buffers.push(Buffer { slot, bytes, role: Role::Shared });
        self
    }

    /// `data` as `per` elements for each item.
    pub(crate) fn per_item<T: Pod>(mut self, slot: u32, data: &'a [T], per: usize) -> Self {
        let stride = (per * size_of::<T>()) as u64;
        self.buffers.push(Buffer { slot, bytes: bytemuck::cast_slice(data).into(), role: Role::PerItem(stride) });
        self
    }

    /// The output: `per` elements of `T` for each item.
    pub(crate) fn output<T: Pod>(mut self, slot: u32, per: usize) -> Self {
        let stride = (per * size_of::<T>()) as u64;
        self.buffers.push(Buffer { slot, bytes: Vec::new().into(), role: Role::Output(stride) });
        self
    }

    /// The output as an accumulator starting at `initial`, bound whole to every window.
    pub(crate) fn accumulator<T: Pod>(mut self, slot: u32, initial: &'a [T]) -> Self {
        self.buffers.push(Buffer { slot, bytes: bytemuck::cast_slice(initial).into(), role: Role::Accumulator });
        self
    }

    /// Runs every window: `params(start, end)` is its parameter block and `workgroups(&params,
    /// items)` its grid. Returns the output as `T`s (an accumulator's initial contents when
    /// there are no items).
    pub(crate) fn run<P: Pod, T: Pod>(
        self,
        params: impl Fn(usize, usize) -> P,
        workgroups: impl Fn(&P, usize) -> u32,
    ) -> Result<Vec<T>> {
        let ItemMap { gpu, kernel, entry, items: n, granule, buffers } = self;
        let outputs: Vec<usize> =
            (0..buffers.len()).filter(|&i| matches!(buffers[i].role, Role::Output(_) | Role::Accumulator)).collect();
        let &[out] = outputs.as_slice() else {
            return Err(BelError::Gpu(format!("{}::{entry}: an item map reads back exactly one output", kernel.name)));
        };
        if n == 0 {
            return Ok(bytemuck::pod_collect_to_vec(&buffers[out].bytes));
        }
        if n > u32::MAX as usize {
            return Err(BelError::TooLarge {
                what: format!("{} items of {}::{entry}", n, kernel.name),
                needed: n as u64,
                limit: u32::MAX.into(),
            });
        }
        let size = |b: &Buffer| match b.role {
            Role::Output(stride) => stride * n as u64,
            _ => b.bytes.len() as u64,
        };
        let uploaded: Vec<wgpu::Buffer> = buffers
            .iter()
            .map(|b| match b.role {
                Role::Output(_) => gpu.storage(size(b)),
                _ => gpu.upload(&b.bytes),
            })
            .collect();
        let widest = buffers
            .iter()
            .filter_map(|b| match b.role {
                Role::PerItem(stride) | Role::Output(stride) => Some(stride),
                _ => None,
            })
            .max()
            .unwrap_or(4)
            .max(4);
        let per = dispatch::items_per_window(gpu.max_binding_bytes(), widest as usize, granule);
        let mut enc = gpu.encoder();
        for (s, e) in dispatch::windows(n, per, granule) {
            let (s64, m) = (s as u64, (e - s) as u64);
            let bindings: Vec<Binding> = buffers
                .iter()
                .zip(&uploaded)
                .map(|(b, buffer)| match b.role {
                    Role::Shared | Role::Accumulator => Binding::whole(b.slot, buffer, size(b)),
                    Role::PerItem(stride) | Role::Output(stride) => {
                        Binding { index: b.slot, buffer, offset: stride * s64, size: stride * m }
                    }
                })
                .collect();
            let p = params(s, e);
            gpu.record(&mut enc, (kernel, entry), 0, &p, &bindings, workgroups(&p, e - s))?;
        }
        let mut read = gpu.submit_and_read::<T>(enc, &[(&uploaded[out], 0, size(&buffers[out]))])?;
        gpu.recycle(uploaded);
        Ok(read.remove(0))
    }
}
