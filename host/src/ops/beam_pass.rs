use std::sync::atomic::AtomicU32;

use bel_kernels::BEAM_PASS;
use bel_kernels::beam_pass::{Beam, PassParams, PassSegment, WG, beam_pass_cpu};

use crate::runtime::{BelError, Engine, Result, invalid};

impl Engine {
    /// The free-space pass of object-map EM (see `bel_kernels::beam_pass`): for every segment,
    /// visit and bin, how many beams of that visit crossed it there and ended more than `margin`
    /// beyond. `counts` is the total length of the count array (each segment's `offset` and
    /// `visits x bins` must lie inside it). Errors on values that are not finite, a visit past
    /// the segments' layout and counts past the storage-binding limit; beams run in windows.
    pub fn beam_passes(
        &self,
        beams: &[Beam],
        segments: &[PassSegment],
        visits: usize,
        counts: usize,
        margin: f32,
    ) -> Result<Vec<u32>> {
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(invalid(format!("beam pass margin {margin} is not a finite non-negative number")));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if let Some(i) = beams
            .iter()
            .position(|b| !(finite(&b.origin) && finite(&b.dir) && b.range.is_finite()) || b.visit as usize >= visits)
        {
            return Err(invalid(format!("beam {i} is not finite or names a visit past {visits}")));
        }
        for (i, s) in segments.iter().enumerate() {
            let end = (s.offset as u64) + (visits as u64) * u64::from(s.bins);
            if !(finite(&s.a) && finite(&s.b)) || s.bins == 0 || end > counts as u64 {
                return Err(invalid(format!(
                    "segment {i} is not finite, has no bins or runs past the {counts} counts"
                )));
            }
        }
        if beams.len() > u32::MAX as usize || segments.len() > u32::MAX as usize || counts > u32::MAX as usize {
            return Err(invalid("too many beams, segments or counts for a 32-bit index"));
        }
        let params = |n: usize| PassParams { beams: n as u32, segments: segments.len() as u32, margin, pad: 0 };
        let cpu = |()| {
            let passes: Vec<AtomicU32> = (0..counts).map(|_| AtomicU32::new(0)).collect();
            beam_pass_cpu(beams, segments, margin, &passes);
            Ok(passes.into_iter().map(AtomicU32::into_inner).collect())
        };
        self.run((), cpu, |gpu, ()| {
            if beams.is_empty() || segments.is_empty() || counts == 0 {
                return Ok(vec![0; counts]);
            }
            let (count_bytes, limit) = (4 * counts as u64, gpu.max_binding_bytes());
            if count_bytes > limit {
                return Err(BelError::TooLarge { what: "beam-pass counts".into(), needed: count_bytes, limit });
            }
            let zeros = vec![0u32; counts];
            gpu.items(&BEAM_PASS, "beam_pass", beams.len())
                .per_item(1, beams, 1)
                .shared(2, segments)
                .accumulator(3, &zeros)
                .run(|s, e| params(e - s), |_, m| (m as u32).div_ceil(WG))
        })
    }
}
