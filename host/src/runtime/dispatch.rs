//! Splitting work that exceeds one dispatch or one binding (the cubecl approach): grids fold
//! into y when x would pass the per-dimension limit, and inputs larger than the storage-binding
//! limit are processed window by window through aligned binding offsets.

use super::error::{BelError, Result};

/// Items per window granule of the kernels whose bindings hold whole 4-byte words per item:
/// windows of a multiple of 256 items keep every binding's byte offset a multiple of 256, the
/// largest storage-offset alignment wgpu lets a device ask for. (`rng` and the weights
/// reduction use coarser granules of their own, for their per-block layouts.)
pub const GRANULE: usize = 256;

/// Workgroup grid for `workgroups` workgroups: x capped at `max_per_dim`, the rest folded into
/// y. Kernels compute their linear index as `gid.x + gid.y * nwg.x * WG` and guard it.
pub fn grid(workgroups: u32, max_per_dim: u32) -> Result<[u32; 3]> {
    let max = max_per_dim.max(1);
    if workgroups <= max {
        return Ok([workgroups, 1, 1]);
    }
    let y = workgroups.div_ceil(max);
    if y > max {
        return Err(BelError::TooLarge {
            what: "dispatch".into(),
            needed: u64::from(workgroups),
            limit: u64::from(max) * u64::from(max),
        });
    }
    Ok([workgroups.div_ceil(y), y, 1])
}

/// Windows `[start, end)` over `n` items with at most `per_window` items each, `per_window`
/// a multiple of `granule` (so every window's byte offset keeps the binding alignment).
pub fn windows(n: usize, per_window: usize, granule: usize) -> Vec<(usize, usize)> {
    let per = (per_window / granule).max(1) * granule;
    (0..n.div_ceil(per)).map(|w| (w * per, ((w + 1) * per).min(n))).collect()
}

/// Items per window when each item takes `bytes_per_item` in its largest binding.
pub fn items_per_window(max_binding_bytes: u64, bytes_per_item: usize, granule: usize) -> usize {
    let items = (max_binding_bytes / bytes_per_item as u64) as usize;
    (items / granule).max(1) * granule
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_folds_past_the_limit_and_covers_every_workgroup() {
        assert_eq!(grid(10, 65535).unwrap(), [10, 1, 1]);
        for (wg, max) in [(65536u32, 65535u32), (40, 7), (49, 7), (1, 1)] {
            let g = grid(wg, max).unwrap();
            assert!(g[0] <= max && g[1] <= max, "{wg} {max}: {g:?}");
            assert!(g[0] * g[1] >= wg && (g[0] * (g[1] - 1)) < wg, "{wg} {max}: {g:?}");
        }
        assert!(grid(50, 7).is_err());
    }

    #[test]
    fn windows_are_aligned_and_cover_exactly() {
        let w = windows(10_000, 3000, 1024);
        assert_eq!(w, vec![(0, 2048), (2048, 4096), (4096, 6144), (6144, 8192), (8192, 10_000)]);
        assert_eq!(windows(5, 1 << 20, 256), vec![(0, 5)]);
        assert!(windows(0, 1024, 256).is_empty());
        assert_eq!(items_per_window(1 << 20, 40, 256), 26_112);
    }
}
