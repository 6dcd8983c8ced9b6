use bel_kernels::SEGMENT_ASSIGN;
use bel_kernels::segment_assign::{AssignParams, Assignment, WG, segment_assign_cpu};

use crate::runtime::{Binding, Engine, Result, dispatch, invalid};

impl Engine {
    /// Object-map EM's E-step (see `bel_kernels::segment_assign`): for every point `(x, y, _, _)`
    /// its best segment among `segments` (`(ax, ay, bx, by)`) or none (clutter), that
    /// segment's responsibility and the squared distance. Errors on values that are not finite
    /// and a non-positive `sigma`; points past the binding limit run in windows.
    pub fn segment_assign(
        &self,
        points: &[[f32; 4]],
        segments: &[[f32; 4]],
        sigma: f32,
        log_clutter: f32,
    ) -> Result<Vec<Assignment>> {
        if !(sigma > 0.0 && sigma.is_finite() && log_clutter.is_finite()) {
            return Err(invalid(format!(
                "segment assignment needs sigma > 0 and a finite clutter level (got {sigma}, {log_clutter})"
            )));
        }
        if let Some(i) = points.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(invalid(format!("scan point {i} is not finite")));
        }
        if let Some(i) = segments.iter().position(|s| !s.iter().all(|x| x.is_finite())) {
            return Err(invalid(format!("segment {i} is not finite")));
        }
        let n = points.len();
        if n > u32::MAX as usize || segments.len() > u32::MAX as usize {
            return Err(invalid("too many points or segments for a 32-bit index"));
        }
        let params = |count: usize| AssignParams {
            points: count as u32,
            segments: segments.len() as u32,
            inv_two_var: 1.0 / (2.0 * sigma * sigma),
            log_clutter,
        };
        let cpu = |()| {
            let mut out = vec![Assignment::default(); n];
            segment_assign_cpu(points, segments, &params(n), &mut out);
            Ok(out)
        };
        self.run((), cpu, |gpu, ()| {
            if n == 0 {
                return Ok(Vec::new());
            }
            let limit = gpu.max_binding_bytes();
            let seg_bytes = 16 * segments.len().max(1) as u64;
            let segs = if segments.is_empty() { gpu.upload(&[[0.0f32; 4]]) } else { gpu.upload(segments) };
            let pts = gpu.upload(points);
            let out = gpu.storage(16 * n as u64);
            let mut enc = gpu.encoder();
            let per = dispatch::items_per_window(limit, 16, dispatch::GRANULE);
            for (s, e) in dispatch::windows(n, per, dispatch::GRANULE) {
                let (s64, m) = (s as u64, (e - s) as u64);
                let bindings = [
                    Binding { index: 1, buffer: &pts, offset: 16 * s64, size: 16 * m },
                    Binding::whole(2, &segs, seg_bytes),
                    Binding { index: 3, buffer: &out, offset: 16 * s64, size: 16 * m },
                ];
                gpu.record(
                    &mut enc,
                    (&SEGMENT_ASSIGN, "segment_assign"),
                    0,
                    &params(m as usize),
                    &bindings,
                    (m as u32).div_ceil(WG),
                )?;
            }
            let mut read = gpu.submit_and_read::<Assignment>(enc, &[(&out, 0, 16 * n as u64)])?;
            gpu.recycle([segs, pts, out]);
            Ok(read.remove(0))
        })
    }
}
