//! Reuse of device buffers across calls: buffers are pooled by usage and power-of-two size
//! class, so a filter that resamples every step allocates once.

use std::collections::HashMap;
use std::sync::Mutex;

/// Buffers kept per (usage, size class).
const KEEP_PER_CLASS: usize = 8;
const MIN_CLASS: u64 = 256;

#[derive(Default)]
pub struct BufferPool {
    free: Mutex<HashMap<(u32, u64), Vec<wgpu::Buffer>>>,
}

impl BufferPool {
    pub fn size_class(size: u64) -> u64 {
        size.max(MIN_CLASS).next_power_of_two()
    }

    /// A buffer of at least `size` bytes with exactly `usage`, pooled or new.
    pub fn acquire(&self, device: &wgpu::Device, usage: wgpu::BufferUsages, size: u64) -> wgpu::Buffer {
        let class = Self::size_class(size);
        let reused = self.free.lock().unwrap().get_mut(&(usage.bits(), class)).and_then(Vec::pop);
        reused.unwrap_or_else(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("bel pooled buffer"),
                size: class,
                usage,
                mapped_at_creation: false,
            })
        })
    }

    pub fn release(&self, buffer: wgpu::Buffer) {
        let key = (buffer.usage().bits(), buffer.size());
        let mut free = self.free.lock().unwrap();
        let list = free.entry(key).or_default();
        if list.len() < KEEP_PER_CLASS {
            list.push(buffer);
        }
    }

    /// Buffers currently held for reuse.
    pub fn pooled(&self) -> usize {
        self.free.lock().unwrap().values().map(Vec::len).sum()
    }
}
