use bel_kernels::FASTSLAM;
use bel_kernels::fastslam::{
    MAX_CONTROLS_PER_DISPATCH, SlamAssoc, SlamControl, SlamLandmark, SlamObs, SlamParams, SlamPose, observe_cpu,
    predict_cpu,
};
use bytemuck::Pod;

use crate::runtime::{Binding, Engine, Gpu, Result, dispatch, invalid};

/// A non-empty upload (WGSL bindings need at least one element).
fn upload_nonempty<T: Pod + Default>(gpu: &Gpu, data: &[T]) -> wgpu::Buffer {
    if data.is_empty() { gpu.upload(&[T::default()]) } else { gpu.upload(data) }
}

fn size_of<T>(n: usize) -> u64 {
    (n * std::mem::size_of::<T>()) as u64
}

impl Engine {
    /// FastSLAM `predict` for `params.particles` poses over the scan's controls (FastSLAM 1.0
    /// samples noisy controls, 2.0 propagates the mean and its covariance).
    pub fn fastslam_predict(
        &self,
        params: &SlamParams,
        controls: &[SlamControl],
        poses: &mut [SlamPose],
    ) -> Result<()> {
        let n = params.particles as usize;
        if poses.len() < n || controls.len() < params.n_controls as usize {
            return Err(invalid("fastslam_predict: fewer poses or controls than the parameters say"));
        }
        let cpu = |poses| {
            predict_cpu(params, controls, poses);
            Ok(())
        };
        self.run(poses, cpu, |gpu, poses| {
            if n == 0 {
                return Ok(());
            }
            let c = upload_nonempty(gpu, controls);
            let p = gpu.upload(&poses[..n]);
            let mut enc = gpu.encoder();
            let per =
                dispatch::items_per_window(gpu.max_binding_bytes(), size_of::<SlamPose>(1) as usize, dispatch::GRANULE);
            let runs = dispatch::windows(params.n_controls as usize, MAX_CONTROLS_PER_DISPATCH, 1);
            for (c0, c1) in if runs.is_empty() { vec![(0, 0)] } else { runs } {
                for (s, e) in dispatch::windows(n, per, dispatch::GRANULE) {
                    let w = SlamParams {
                        particles: (e - s) as u32,
                        first_particle: params.first_particle + s as u32,
                        first_control: c0 as u32,
                        n_controls: (c1 - c0) as u32,
                        ..*params
                    };
                    let b = [
                        Binding {
                            index: 1,
                            buffer: &c,
                            offset: size_of::<SlamControl>(c0),
                            size: size_of::<SlamControl>((c1 - c0).max(1)),
                        },
                        Binding {
                            index: 2,
                            buffer: &p,
                            offset: size_of::<SlamPose>(s),
                            size: size_of::<SlamPose>(e - s),
                        },
                    ];
                    gpu.record(&mut enc, (&FASTSLAM, "predict"), 0, &w, &b, ((e - s) as u32).div_ceil(64))?;
                }
            }
            let read = gpu.submit_and_read::<SlamPose>(enc, &[(&p, 0, size_of::<SlamPose>(n))])?;
            poses[..n].copy_from_slice(&read[0]);
            gpu.recycle([c, p]);
            Ok(())
        })
    }

    /// FastSLAM `observe`: `cands` holds `n_obs * max_cand` slots per particle (empty slots have
    /// id `EMPTY_SLOT`); fills `assoc` (`n_obs` per particle) and the log-weight increments.
    pub fn fastslam_observe(
        &self,
        params: &SlamParams,
        obs: &[SlamObs],
        cands: &[SlamLandmark],
        poses: &mut [SlamPose],
        assoc: &mut [SlamAssoc],
        dlogw: &mut [f32],
    ) -> Result<()> {
        let n = params.particles as usize;
        let (no, k) = (params.n_obs as usize, params.max_cand as usize);
        if obs.len() < no || cands.len() < n * no * k || poses.len() < n || assoc.len() < n * no || dlogw.len() < n {
            return Err(invalid("fastslam_observe: buffers shorter than the parameters say"));
        }
        let cpu = |(poses, assoc, dlogw)| {
            observe_cpu(params, obs, cands, poses, assoc, dlogw);
            Ok(())
        };
        self.run((poses, assoc, dlogw), cpu, |gpu, (poses, assoc, dlogw)| {
            if n == 0 {
                return Ok(());
            }
            let o = upload_nonempty(gpu, &obs[..no]);
            let c = upload_nonempty(gpu, &cands[..n * no * k]);
            let p = gpu.upload(&poses[..n]);
            let a = gpu.storage(size_of::<SlamAssoc>((n * no).max(1)));
            let d = gpu.storage(size_of::<f32>(n));
            let mut enc = gpu.encoder();
            let widest = size_of::<SlamLandmark>(no * k).max(size_of::<SlamPose>(1)) as usize;
            let per = dispatch::items_per_window(gpu.max_binding_bytes(), widest, dispatch::GRANULE);
            for (s, e) in dispatch::windows(n, per, dispatch::GRANULE) {
                let m = e - s;
                let w = SlamParams { particles: m as u32, first_particle: params.first_particle + s as u32, ..*params };
                let b = [
                    Binding::whole(3, &o, size_of::<SlamObs>(no.max(1))),
                    Binding {
                        index: 4,
                        buffer: &c,
                        offset: size_of::<SlamLandmark>(s * no * k),
                        size: size_of::<SlamLandmark>((m * no * k).max(1)),
                    },
                    Binding { index: 2, buffer: &p, offset: size_of::<SlamPose>(s), size: size_of::<SlamPose>(m) },
                    Binding {
                        index: 5,
                        buffer: &a,
                        offset: size_of::<SlamAssoc>(s * no),
                        size: size_of::<SlamAssoc>((m * no).max(1)),
                    },
                    Binding { index: 6, buffer: &d, offset: size_of::<f32>(s), size: size_of::<f32>(m) },
                ];
                gpu.record(&mut enc, (&FASTSLAM, "observe"), 0, &w, &b, (m as u32).div_ceil(64))?;
            }
            let ranges =
                [(&p, 0, size_of::<SlamPose>(n)), (&a, 0, size_of::<SlamAssoc>(n * no)), (&d, 0, size_of::<f32>(n))];
            let read = gpu.submit_and_read::<u8>(enc, &ranges)?;
            poses[..n].copy_from_slice(&bytemuck::pod_collect_to_vec::<u8, SlamPose>(&read[0]));
            assoc[..n * no].copy_from_slice(&bytemuck::pod_collect_to_vec::<u8, SlamAssoc>(&read[1]));
            dlogw[..n].copy_from_slice(&bytemuck::pod_collect_to_vec::<u8, f32>(&read[2]));
            gpu.recycle([o, c, p, a, d]);
            Ok(())
        })
    }
}
