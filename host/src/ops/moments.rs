use bel_kernels::MOMENTS;
use bel_kernels::moments::{
    MAX_CLASSES, MAX_DIM, MAX_POINTS, MomentsInput, MomentsParams, OUT_STRIDE, WG, family_len, lanes_per_component,
    moments_cpu, packed_len,
};

use super::moments_batch::{SoftmaxBatch, TiltedBatch};
use crate::runtime::{BelError, Engine, Result, invalid};

fn validate(batch: &SoftmaxBatch<'_>, points: &[f32], weights: &[f32]) -> Result<()> {
    let (d, k) = (batch.dim, batch.classes);
    if !(1..=MAX_DIM).contains(&d) {
        return Err(invalid(format!("softmax moments: dimension {d} outside 1..={MAX_DIM}")));
    }
    if !(1..=MAX_CLASSES).contains(&k) {
        return Err(invalid(format!("softmax moments: {k} classes outside 1..={MAX_CLASSES}")));
    }
    if weights.is_empty() || weights.len() > MAX_POINTS {
        return Err(BelError::TooLarge {
            what: "softmax-moments quadrature rule (points)".into(),
            needed: weights.len() as u64,
            limit: MAX_POINTS as u64,
        });
    }
    if points.len() != weights.len() * d {
        return Err(invalid(format!("{} rule floats for {} points of dimension {d}", points.len(), weights.len())));
    }
    let n = batch.components.len();
    if batch.means.len() != n * d || batch.chols.len() != n * packed_len(d) {
        return Err(invalid(format!(
            "{n} components need {} mean and {} Cholesky floats, got {} and {}",
            n * d,
            n * packed_len(d),
            batch.means.len(),
            batch.chols.len()
        )));
    }
    let fl = family_len(d, k);
    if !batch.families.len().is_multiple_of(fl) {
        return Err(invalid(format!("{} family floats are not whole families of {fl}", batch.families.len())));
    }
    let families = batch.families.len() / fl;
    if let Some((c, comp)) =
        batch.components.iter().enumerate().find(|(_, m)| m.family as usize >= families || m.observed as usize >= k)
    {
        return Err(invalid(format!(
            "component {c}: family {} of {families} or class {} of {k} out of range",
            comp.family, comp.observed
        )));
    }
    let floats = [batch.means, batch.chols, batch.families, points, weights];
    if let Some(bad) = floats.iter().position(|s| !s.iter().all(|v| v.is_finite())) {
        let what = ["means", "Cholesky factors", "softmax families", "rule points", "rule weights"][bad];
        return Err(invalid(format!("softmax moments: the {what} hold a NaN or an infinity")));
    }
    if n > u32::MAX as usize {
        return Err(BelError::TooLarge {
            what: "softmax-moments batch".into(),
            needed: n as u64,
            limit: u32::MAX.into(),
        });
    }
    Ok(())
}

/// A quadrature rule as the moments kernel takes it: its points (`len * dim` f32, row by row)
/// and weights in dimension `dim`. [`crate::quadrature::Rule`] is one; the kernel layer names
/// only this, not the algorithms above it.
pub trait QuadratureRule {
    fn points_and_weights_f32(&self, dim: usize) -> Result<(Vec<f32>, Vec<f32>)>;
}

impl Engine {
    /// Softmax-tilted moments of every component with the quadrature `rule` (see
    /// [`bel_kernels::moments`] for the method and its tolerance). Shapes, limits (dim <= 8,
    /// classes <= 16, rule points <= 4096), indices and finiteness are checked up front; a
    /// component whose result overflows or whose Z is not positive gets a status, not a NaN.
    pub fn softmax_moments(&self, batch: &SoftmaxBatch<'_>, rule: &impl QuadratureRule) -> Result<TiltedBatch> {
        let (points, weights) = rule.points_and_weights_f32(batch.dim)?;
        self.softmax_moments_with(batch, &points, &weights)
    }

    /// [`Engine::softmax_moments`] with explicit rule points (`len * dim`, row by row) and weights.
    pub fn softmax_moments_with(
        &self,
        batch: &SoftmaxBatch<'_>,
        points: &[f32],
        weights: &[f32],
    ) -> Result<TiltedBatch> {
        validate(batch, points, weights)?;
        let input = MomentsInput {
            dim: batch.dim,
            classes: batch.classes,
            means: batch.means,
            chols: batch.chols,
            components: batch.components,
            families: batch.families,
            points,
            weights,
        };
        let n = batch.components.len();
        let cpu = |()| {
            let mut raw = vec![0f32; n * OUT_STRIDE];
            moments_cpu(&input, &mut raw);
            Ok(TiltedBatch::from_raw(batch.dim, &raw))
        };
        self.run((), cpu, |gpu, ()| {
            let lanes = lanes_per_component(weights.len());
            let per_workgroup = WG / lanes;
            let params = |s: usize, e: usize| MomentsParams {
                count: (e - s) as u32,
                dim: batch.dim as u32,
                classes: batch.classes as u32,
                points: weights.len() as u32,
                lanes: lanes as u32,
                pad0: 0,
                pad1: 0,
                pad2: 0,
            };
            let raw: Vec<f32> = gpu
                .items(&MOMENTS, "softmax_moments", n)
                .per_item(1, batch.means, batch.dim)
                .per_item(2, batch.chols, packed_len(batch.dim))
                .per_item(3, batch.components, 1)
                .shared(4, batch.families)
                .shared(5, points)
                .shared(6, weights)
                .output::<f32>(7, OUT_STRIDE)
                .run(params, |_, m| m.div_ceil(per_workgroup) as u32)?;
            Ok(TiltedBatch::from_raw(batch.dim, &raw))
        })
    }
}
