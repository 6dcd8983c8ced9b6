use bel_kernels::SEGMENT_ASSIGN;
use bel_kernels::segment_assign::{AssignParams, Assignment, Cells, WG, segment_assign_cpu};

use crate::runtime::{Engine, Result, invalid};

impl Engine {
    /// Object-map EM's E-step (see `bel_kernels::segment_assign`): for every point `(x, y, _, _)`
    /// its best segment among `segments` (`(ax, ay, bx, by)`) or none (clutter), that
    /// segment's responsibility and the squared distance. Each point is held only against the
    /// segments near its cell of a uniform grid (see [`grid`]), which leaves every result as the
    /// all-pairs E-step would have it. Errors on values that are not finite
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
        let CandidateGrid { packed, start, listed } = grid(points, segments, sigma, log_clutter)?;
        let cells = Cells { start: &start, segments: &listed };
        let cpu = |()| {
            let mut out = vec![Assignment::default(); n];
            segment_assign_cpu(&packed, segments, cells, &params(n), &mut out);
            Ok(out)
        };
        self.run((), cpu, |gpu, ()| {
            gpu.items(&SEGMENT_ASSIGN, "segment_assign", n)
                .per_item(1, &packed, 1)
                .shared(2, segments)
                .output::<Assignment>(3, 1)
                .shared(4, &start)
                .shared(5, &listed)
                .run(|s, e| params(e - s), |_, m| (m as u32).div_ceil(WG))
        })
    }
}

/// The points with their cell in `z` (as bits), and each cell's candidate segments in
/// compressed rows (`listed[start[c]..start[c + 1]]`, ascending).
struct CandidateGrid {
    packed: Vec<[f32; 4]>,
    start: Vec<u32>,
    listed: Vec<u32>,
}

/// Most cells along one side of the candidate grid.
const MAX_SIDE: usize = 2048;

/// The candidate grid: the points with their cell in `z` (as bits), and for each cell the
/// segments whose box, grown by the cutoff, overlaps it (ascending). The cutoff is where a
/// segment's log-likelihood falls 40 below the clutter's: its term is then below f32 rounding
/// of the sum (which holds the clutter's), and it cannot be the best, so leaving it off changes
/// no result. Cells are the cutoff wide, or wider where the data's extent would need more than
/// [`MAX_SIDE`] of them; this pruning is hand-written (a uniform grid needs no crate).
fn grid(points: &[[f32; 4]], segments: &[[f32; 4]], sigma: f32, log_clutter: f32) -> Result<CandidateGrid> {
    let cutoff = f64::from(sigma) * (2.0 * (40.0 + f64::from(log_clutter.abs()))).sqrt();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut grow = |x: f32, y: f32| {
        lo = [lo[0].min(f64::from(x)), lo[1].min(f64::from(y))];
        hi = [hi[0].max(f64::from(x)), hi[1].max(f64::from(y))];
    };
    points.iter().for_each(|p| grow(p[0], p[1]));
    segments.iter().for_each(|s| {
        grow(s[0], s[1]);
        grow(s[2], s[3]);
    });
    if points.is_empty() {
        return Ok(CandidateGrid { packed: Vec::new(), start: vec![0, 0], listed: Vec::new() });
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let cell = cutoff.max(extent / MAX_SIDE as f64).max(1e-6);
    let side = |k: usize| (((hi[k] - lo[k]) / cell).floor() as usize + 1).min(MAX_SIDE + 1);
    let (nx, ny) = (side(0), side(1));
    let at = |v: f64, k: usize, n: usize| (((v - lo[k]) / cell).floor().max(0.0) as usize).min(n - 1);
    let packed: Vec<[f32; 4]> = points
        .iter()
        .map(|p| {
            let c = at(f64::from(p[1]), 1, ny) * nx + at(f64::from(p[0]), 0, nx);
            [p[0], p[1], f32::from_bits(c as u32), 0.0]
        })
        .collect();
    let span = |s: &[f32; 4]| {
        let (x0, x1) = (f64::from(s[0].min(s[2])) - cutoff, f64::from(s[0].max(s[2])) + cutoff);
        let (y0, y1) = (f64::from(s[1].min(s[3])) - cutoff, f64::from(s[1].max(s[3])) + cutoff);
        (at(x0, 0, nx), at(x1, 0, nx), at(y0, 1, ny), at(y1, 1, ny))
    };
    let mut count = vec![0u32; nx * ny + 1];
    let mut total = 0u64;
    for s in segments {
        let (x0, x1, y0, y1) = span(s);
        total += ((x1 - x0 + 1) * (y1 - y0 + 1)) as u64;
        for y in y0..=y1 {
            for x in x0..=x1 {
                count[y * nx + x + 1] += 1;
            }
        }
    }
    if total > u64::from(u32::MAX) {
        return Err(invalid(format!("{total} segment-cell pairs in the candidate grid: too many for 32-bit indices")));
    }
    for c in 0..nx * ny {
        count[c + 1] += count[c];
    }
    let mut fill = count.clone();
    let mut listed = vec![0u32; total as usize];
    for (i, s) in segments.iter().enumerate() {
        let (x0, x1, y0, y1) = span(s);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let c = y * nx + x;
                listed[fill[c] as usize] = i as u32;
                fill[c] += 1;
            }
        }
    }
    Ok(CandidateGrid { packed, start: count, listed })
}
