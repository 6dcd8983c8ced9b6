use bel_kernels::TABLE_OPS;
use bel_kernels::table_ops::{Step, TableOp, WG};

use crate::runtime::{BelError, Binding, Engine, Gpu, Result};

impl Engine {
    /// Runs a junction-tree propagation plan (see `bel_kernels::table_ops`) for every case:
    /// `messages` holds `message_len` entries per case, its likelihoods in place, and comes
    /// back with the messages; `logs` gets `log_len` log slots per case. The CPU backend runs
    /// the twin in f64; a GPU runs f32, as many cases per submission as one binding holds.
    #[allow(clippy::too_many_arguments)]
    pub fn table_plan(
        &self,
        steps: &[(Step, TableOp)],
        index: &[u32],
        potentials: &[f64],
        message_len: usize,
        log_len: usize,
        messages: &mut [f64],
        logs: &mut [f64],
    ) -> Result<()> {
        let cpu = |(messages, logs)| {
            bel_kernels::table_ops::run_plan(steps, index, potentials, messages, logs);
            Ok(())
        };
        self.run((messages, logs), cpu, |gpu, (messages, logs)| {
            let potentials: Vec<f32> = potentials.iter().map(|&p| p as f32).collect();
            let cases = messages.len() / message_len.max(1);
            let per_entry = gpu.max_binding_bytes() / 4;
            let largest = potentials.len().max(message_len).max(log_len) as u64;
            if largest > per_entry {
                return Err(BelError::TooLarge {
                    what: "junction tree tables of one case".into(),
                    needed: largest * 4,
                    limit: gpu.max_binding_bytes(),
                });
            }
            let per_chunk = ((per_entry / largest) as usize).clamp(1, 1 << 16);
            let pot = gpu.upload(&potentials);
            let idx = gpu.upload(index);
            for first in (0..cases).step_by(per_chunk) {
                let n = per_chunk.min(cases - first);
                let msg32: Vec<f32> =
                    messages[first * message_len..(first + n) * message_len].iter().map(|&m| m as f32).collect();
                let (read_msg, read_log) = chunk(gpu, steps, &pot, &idx, potentials.len(), &msg32, n, log_len)?;
                messages[first * message_len..(first + n) * message_len]
                    .iter_mut()
                    .zip(read_msg)
                    .for_each(|(m, g)| *m = f64::from(g));
                logs[first * log_len..(first + n) * log_len]
                    .iter_mut()
                    .zip(read_log)
                    .for_each(|(l, g)| *l = f64::from(g));
            }
            gpu.recycle([pot, idx]);
            Ok(())
        })
    }
}

/// One submission: `n` cases from their initial tables through every step, read back.
#[allow(clippy::too_many_arguments)]
fn chunk(
    gpu: &Gpu,
    steps: &[(Step, TableOp)],
    pot: &wgpu::Buffer,
    idx: &wgpu::Buffer,
    arena_len: usize,
    messages: &[f32],
    n: usize,
    log_len: usize,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let bytes = |entries: usize| (entries * 4) as u64;
    let arena = gpu.storage(bytes(n * arena_len));
    let msg = gpu.upload(messages);
    let logs = gpu.storage(bytes(n * log_len));
    let (a, m, l) = (
        Binding::whole(1, &arena, bytes(n * arena_len)),
        Binding::whole(2, &msg, bytes(messages.len())),
        Binding::whole(4, &logs, bytes(n * log_len)),
    );
    let i = Binding::whole(3, idx, idx.size());
    let p = Binding::whole(5, pot, bytes(arena_len));
    let mut enc = gpu.encoder();
    let cases = n as u32;
    let init = TableOp { cases, arena_len: arena_len as u32, ..steps.first().map_or(TableOp::default(), |s| s.1) };
    let wgs = |threads: usize| threads.div_ceil(WG) as u32;
    gpu.record(&mut enc, (&TABLE_OPS, "init"), 0, &init, &[a, p], wgs(n * arena_len))?;
    for (step, op) in steps {
        let op = TableOp { cases, ..*op };
        match step {
            Step::Marginalize => {
                let (sep, comp) = (op.sep_len as usize, op.comp_len as usize);
                let gathers = if comp < WG { wgs(n * sep) } else { (n * sep) as u32 };
                gpu.record(&mut enc, (&TABLE_OPS, "gather"), 0, &op, &[a, m, i], gathers)?;
                gpu.record(&mut enc, (&TABLE_OPS, "scale"), 0, &op, &[m, l], cases)?;
                gpu.record(&mut enc, (&TABLE_OPS, "divide"), 0, &op, &[m], wgs(n * sep))?;
            }
            Step::Absorb => {
                let threads = n * op.sep_len as usize * op.comp_len as usize;
                gpu.record(&mut enc, (&TABLE_OPS, "absorb"), 0, &op, &[a, m, i], wgs(threads))?
            }
        }
    }
    let mut out =
        gpu.submit_and_read::<f32>(enc, &[(&msg, 0, bytes(messages.len())), (&logs, 0, bytes(n * log_len))])?;
    gpu.recycle([arena, msg, logs]);
    let read_log = out.pop().unwrap_or_default();
    let read_msg = out.pop().unwrap_or_default();
    Ok((read_msg, read_log))
}
