use bel_kernels::resample::{
    BLOCK, ScanParams, Scheme, SearchParams, output_position, search_cpu, step_fixed, weight_prefix_cpu,
};
use bel_kernels::{RESAMPLE, philox};

use crate::runtime::{BelError, Binding, Engine, Gpu, Result, dispatch, invalid};

/// Search outputs are dispatched from a multiple of 64, so their binding offsets are aligned.
const OUTPUT_ALIGN: usize = 64;

/// Rejects weights the quantised scan cannot represent: the sum must lie in (0, 1.5] (the u32
/// prefix sum of floor(w 2^31) then cannot overflow).
fn validate(weights: &[f32]) -> Result<()> {
    if weights.is_empty() {
        return Err(invalid("no weights to resample"));
    }
    if weights.len() > u32::MAX as usize {
        return Err(invalid(format!("{} particles exceed u32 indices", weights.len())));
    }
    if let Some((i, w)) = weights.iter().enumerate().find(|(_, w)| !(w.is_finite() && **w >= 0.0)) {
        return Err(invalid(format!("weight {i} is {w}: weights must be finite and non-negative")));
    }
    let sum: f64 = weights.iter().map(|&w| f64::from(w)).sum();
    if !(sum > 0.0 && sum <= 1.5) {
        return Err(invalid(format!("weights sum to {sum}: resampling takes normalised weights")));
    }
    Ok(())
}

fn zero_total() -> BelError {
    invalid("every weight is below 2^-31: nothing to resample")
}

fn search_params(scheme: Scheme, seed: u64, stream: u32, counter: u64, total: u32, n: usize) -> SearchParams {
    let [key_lo, key_hi] = philox::key(seed);
    let [counter_lo, counter_hi] = philox::counter_words(counter);
    let (step_hi, step_lo) = step_fixed(total, n as u32);
    SearchParams {
        count: n as u32,
        step_hi,
        step_lo,
        key_lo,
        key_hi,
        stream,
        counter_lo,
        counter_hi,
        stratified: u32::from(scheme == Scheme::Stratified),
        cum_len: n as u32,
        ..SearchParams::default()
    }
}

impl Engine {
    /// Ancestor indices for `weights.len()` offspring by systematic or stratified resampling of
    /// normalised `weights`; random offsets come from (seed, stream, counter). Identical on every
    /// backend for the same inputs.
    pub fn resample(&self, weights: &[f32], scheme: Scheme, seed: u64, stream: u32, counter: u64) -> Result<Vec<u32>> {
        validate(weights)?;
        let n = weights.len();
        let cpu = |()| {
            let cum = weight_prefix_cpu(weights);
            let total = cum[n - 1];
            if total == 0 {
                return Err(zero_total());
            }
            let mut anc = vec![0u32; n];
            search_cpu(&search_params(scheme, seed, stream, counter, total, n), &cum, &mut anc);
            Ok(anc)
        };
        self.run((), cpu, |gpu, ()| resample_gpu(gpu, weights, search_params(scheme, seed, stream, counter, 0, n)))
    }
}

/// Records the inclusive scan of `count` u32 in `values` and returns the scanned buffer.
fn scan_u32(
    gpu: &Gpu,
    enc: &mut wgpu::CommandEncoder,
    values: &wgpu::Buffer,
    count: usize,
    spent: &mut Vec<wgpu::Buffer>,
) -> Result<wgpu::Buffer> {
    let blocks = count.div_ceil(BLOCK);
    let cum = gpu.storage(4 * count as u64);
    let sums = gpu.storage(4 * blocks as u64);
    let p = ScanParams { count: count as u32, ..ScanParams::default() };
    let b = [
        Binding::whole(2, values, 4 * count as u64),
        Binding::whole(3, &cum, 4 * count as u64),
        Binding::whole(4, &sums, 4 * blocks as u64),
    ];
    gpu.record(enc, (&RESAMPLE, "scan_u32"), 0, &p, &b, blocks as u32)?;
    add_block_offsets(gpu, enc, &cum, 0, count, &sums, spent)?;
    spent.push(sums);
    Ok(cum)
}

/// If `cum[offset..offset + count]` spans several blocks, scans the block totals `sums` and
/// adds them back.
fn add_block_offsets(
    gpu: &Gpu,
    enc: &mut wgpu::CommandEncoder,
    cum: &wgpu::Buffer,
    offset: usize,
    count: usize,
    sums: &wgpu::Buffer,
    spent: &mut Vec<wgpu::Buffer>,
) -> Result<()> {
    let blocks = count.div_ceil(BLOCK);
    if blocks <= 1 {
        return Ok(());
    }
    let offsets = scan_u32(gpu, enc, sums, blocks, spent)?;
    let p = ScanParams { count: count as u32, ..ScanParams::default() };
    let b = [
        Binding { index: 3, buffer: cum, offset: 4 * offset as u64, size: 4 * count as u64 },
        Binding::whole(5, &offsets, 4 * blocks as u64),
    ];
    gpu.record(enc, (&RESAMPLE, "scan_add"), 0, &p, &b, blocks as u32)?;
    spent.push(offsets);
    Ok(())
}

/// Window by window: quantised block scans of each particle window, then the searches of the
/// outputs whose positions fall in it (found on the host with the same integer positions).
fn resample_gpu(gpu: &Gpu, weights: &[f32], mut params: SearchParams) -> Result<Vec<u32>> {
    let n = weights.len();
    let w = gpu.upload(weights);
    let cum = gpu.storage(4 * n as u64);
    let mut spent = Vec::new();
    let mut enc = gpu.encoder();
    let per = dispatch::items_per_window(gpu.max_binding_bytes(), 4, BLOCK);
    let wins = dispatch::windows(n, per, BLOCK);
    for &(s, e) in &wins {
        let m = e - s;
        let blocks = m.div_ceil(BLOCK);
        let sums = gpu.storage(4 * blocks as u64);
        let p = ScanParams { count: m as u32, ..ScanParams::default() };
        let b = [
            Binding { index: 1, buffer: &w, offset: 4 * s as u64, size: 4 * m as u64 },
            Binding { index: 3, buffer: &cum, offset: 4 * s as u64, size: 4 * m as u64 },
            Binding::whole(4, &sums, 4 * blocks as u64),
        ];
        gpu.record(&mut enc, (&RESAMPLE, "scan_weights"), 0, &p, &b, blocks as u32)?;
        add_block_offsets(gpu, &mut enc, &cum, s, m, &sums, &mut spent)?;
        spent.push(sums);
    }
    let ranges: Vec<_> = wins.iter().map(|&(_, e)| (&cum, 4 * (e as u64 - 1), 4u64)).collect();
    let totals: Vec<u32> = gpu.submit_and_read::<u32>(enc, &ranges)?.into_iter().map(|v| v[0]).collect();
    let grand: u64 = totals.iter().map(|&t| u64::from(t)).sum();
    if grand == 0 {
        return Err(zero_total());
    }
    let total =
        u32::try_from(grand).map_err(|_| invalid("quantised weights overflow u32: weights are not normalised"))?;
    (params.step_hi, params.step_lo) = step_fixed(total, n as u32);

    let anc = gpu.storage(4 * n as u64);
    let mut enc = gpu.encoder();
    let first_output_at = |base: u32| {
        // Positions are non-decreasing in j: binary search the first one at or past `base`.
        let (mut lo, mut hi) = (0usize, n);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if output_position(&params, mid as u32) >= base { hi = mid } else { lo = mid + 1 }
        }
        lo
    };
    let out_per = dispatch::items_per_window(gpu.max_binding_bytes(), 4, BLOCK);
    let mut base = 0u32;
    for (k, &(s, e)) in wins.iter().enumerate() {
        let t = totals[k];
        if t == 0 {
            continue;
        }
        let j0 = first_output_at(base) / OUTPUT_ALIGN * OUTPUT_ALIGN;
        let j1 = if k + 1 == wins.len() { n } else { first_output_at(base + t).min(n) };
        for (a, b) in dispatch::windows(j1 - j0, out_per, BLOCK) {
            let (a, b) = (j0 + a, j0 + b);
            let p = SearchParams {
                count: (b - a) as u32,
                first_output: a as u32,
                cum_len: (e - s) as u32,
                cum_base: base,
                particle_base: s as u32,
                ..params
            };
            let bind = [
                Binding { index: 7, buffer: &cum, offset: 4 * s as u64, size: 4 * (e - s) as u64 },
                Binding { index: 8, buffer: &anc, offset: 4 * a as u64, size: 4 * (b - a) as u64 },
            ];
            gpu.record(&mut enc, (&RESAMPLE, "search"), 6, &p, &bind, ((b - a) as u32).div_ceil(64))?;
        }
        base += t;
    }
    let mut read = gpu.submit_and_read::<u32>(enc, &[(&anc, 0, 4 * n as u64)])?;
    spent.extend([w, cum, anc]);
    gpu.recycle(spent);
    Ok(read.remove(0))
}
