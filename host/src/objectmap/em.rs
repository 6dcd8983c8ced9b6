//! The object-map pipeline: segments from every scan, EM over point assignments, pieces cut
//! where the visits or the colours disagree, doors from pieces that come and go around a
//! hinge, and EM over the class of the static pieces.

use bel_kernels::beam_pass::{Beam, PassSegment};
use bel_kernels::segment_assign::Assignment;
use glam::DVec2;

use super::{Class, Door, MapParams, MapSegment, ObjectMap, Observations, Point};
use crate::runtime::{Engine, Result, invalid};

/// Split-and-merge: a run splits where a point lies farther than this from its chord (m).
const SPLIT: f64 = 0.05;
/// Points a segment needs.
const MIN_POINTS: usize = 5;
/// Shortest segment kept (m).
const MIN_LENGTH: f64 = 0.2;
/// Segments merge when their directions differ by less than this (radians, 5 degrees) ...
const MERGE_ANGLE: f64 = 0.0873;
/// ... their ends lie this close to each other's line (m) ...
const MERGE_OFFSET: f64 = 0.08;
/// ... and the gap between them along the line is below this (m).
const MERGE_GAP: f64 = 0.3;
/// A point farther than 3 sigma from every segment is clutter: `-(3^2) / 2`.
const LOG_CLUTTER: f32 = -4.5;
/// Profile bins along a segment (m).
const BIN: f64 = 0.05;
/// A colour change along a segment larger than this cuts it.
const COLOUR_SPLIT: f64 = 0.12;
/// Pieces shorter than this join their neighbour (m).
const MIN_PIECE: f64 = 0.15;
/// Ends of pieces this close share a hinge (m).
const HINGE_RADIUS: f64 = 0.2;
/// Lengths a door can have (m): the bounds of the door-shaped gaps looked for in walls.
const DOOR_LENGTH: (f64, f64) = (0.5, 1.5);

/// A line segment with the least-squares sums of its points.
#[derive(Clone, Debug)]
struct Line {
    a: DVec2,
    b: DVec2,
}

impl Line {
    fn dir(&self) -> DVec2 {
        (self.b - self.a).normalize_or(DVec2::X)
    }

    fn len(&self) -> f64 {
        (self.b - self.a).length()
    }

    fn offset(&self, p: DVec2) -> f64 {
        (p - self.a).perp_dot(self.dir()).abs()
    }
}

/// Weighted total least squares: the line through the weighted centroid along the principal
/// axis, spanning the points' projections.
fn fit(points: &[(DVec2, f64)]) -> Option<Line> {
    let w: f64 = points.iter().map(|p| p.1).sum();
    if points.len() < 2 || w <= 0.0 {
        return None;
    }
    let c = points.iter().map(|(p, q)| *p * *q).sum::<DVec2>() / w;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (p, q) in points {
        let d = *p - c;
        sxx += q * d.x * d.x;
        sxy += q * d.x * d.y;
        syy += q * d.y * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let u = DVec2::new(angle.cos(), angle.sin());
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (p, _)| {
        let t = (*p - c).dot(u);
        (lo.min(t), hi.max(t))
    });
    Some(Line { a: c + u * lo, b: c + u * hi })
}

/// Recursive split of one run of consecutive returns.
fn split(run: &[DVec2], out: &mut Vec<Line>) {
    if run.len() < MIN_POINTS {
        return;
    }
    let (a, b) = (run[0], run[run.len() - 1]);
    let chord = Line { a, b };
    let (k, d) =
        run.iter().enumerate().map(|(i, p)| (i, chord.offset(*p))).fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m });
    if d > SPLIT && k > 0 && k + 1 < run.len() {
        split(&run[..=k], out);
        split(&run[k..], out);
    } else if let Some(l) = fit(&run.iter().map(|p| (*p, 1.0)).collect::<Vec<_>>())
        && l.len() >= MIN_LENGTH
    {
        out.push(l);
    }
}

/// Segments of every scan: runs of consecutive returns broken at range jumps, split and fitted.
fn extract(obs: &Observations, points: &[Point]) -> Vec<Line> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < points.len() {
        let mut end = start + 1;
        while end < points.len() && points[end].scan == points[start].scan {
            end += 1;
        }
        let scan = &points[start..end];
        let mut run: Vec<DVec2> = Vec::new();
        for (i, p) in scan.iter().enumerate() {
            if i > 0 {
                let q = &scan[i - 1];
                let r = (p.p - p.origin).length();
                let gap = (0.2f64).max(5.0 * r * obs.step);
                if p.beam != q.beam + 1 || (p.p - q.p).length() > gap {
                    split(&run, &mut out);
                    run.clear();
                }
            }
            run.push(p.p);
        }
        split(&run, &mut out);
        start = end;
    }
    out
}

/// Whether `l` and `m` are pieces of one line.
fn mergeable(l: &Line, m: &Line) -> bool {
    let cos = l.dir().dot(m.dir()).abs();
    if cos < MERGE_ANGLE.cos() {
        return false;
    }
    if [m.a, m.b].iter().any(|p| l.offset(*p) > MERGE_OFFSET) || [l.a, l.b].iter().any(|p| m.offset(*p) > MERGE_OFFSET)
    {
        return false;
    }
    let u = l.dir();
    let (l0, l1) = (0.0, l.len());
    let (t0, t1) = {
        let (x, y) = ((m.a - l.a).dot(u), (m.b - l.a).dot(u));
        (x.min(y), x.max(y))
    };
    t0 <= l1 + MERGE_GAP && t1 >= l0 - MERGE_GAP
}

/// The union of two mergeable segments, along the longer one's direction.
fn union(l: &Line, m: &Line) -> Line {
    let (base, other) = if l.len() >= m.len() { (l, m) } else { (m, l) };
    let u = base.dir();
    let ts = [0.0, base.len(), (other.a - base.a).dot(u), (other.b - base.a).dot(u)];
    let (lo, hi) = ts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    Line { a: base.a + u * lo, b: base.a + u * hi }
}

/// Greedy merging until no two segments merge.
fn merge_all(mut lines: Vec<Line>) -> Vec<Line> {
    lines.sort_by(|x, y| y.len().total_cmp(&x.len()));
    loop {
        let mut out: Vec<Line> = Vec::with_capacity(lines.len());
        let mut merged = false;
        for l in lines {
            match out.iter_mut().find(|m| mergeable(m, &l)) {
                Some(m) => {
                    *m = union(m, &l);
                    merged = true;
                }
                None => out.push(l),
            }
        }
        lines = out;
        if !merged {
            return lines;
        }
    }
}

/// What EM over assignments ends with: the lines, each point's last assignment to them (the
/// kernel's: segment, responsibility, squared distance), the estimated sigma and the iterations.
struct Refined {
    lines: Vec<Line>,
    assignments: Vec<Assignment>,
    sigma: f64,
    iterations: usize,
}

/// EM over assignments: the kernel's E-step, weighted TLS refits, sigma re-estimated, lines
/// without support dropped.
fn refine(
    engine: &Engine,
    points: &[Point],
    centre: DVec2,
    mut lines: Vec<Line>,
    params: &MapParams,
) -> Result<Refined> {
    let packed: Vec<[f32; 4]> = points
        .iter()
        .map(|p| {
            let q = p.p - centre;
            [q.x as f32, q.y as f32, 0.0, 0.0]
        })
        .collect();
    let mut sigma = params.sigma;
    let mut assignments = Vec::new();
    let mut iterations = 0;
    for it in 0..params.em_iterations.max(1) {
        iterations = it + 1;
        let segs: Vec<[f32; 4]> = lines
            .iter()
            .map(|l| {
                let (a, b) = (l.a - centre, l.b - centre);
                [a.x as f32, a.y as f32, b.x as f32, b.y as f32]
            })
            .collect();
        let out = engine.segment_assign(&packed, &segs, sigma as f32, LOG_CLUTTER)?;
        let mut members: Vec<Vec<(DVec2, f64)>> = vec![Vec::new(); lines.len()];
        let (mut sw, mut sd) = (0.0, 0.0);
        for (p, a) in points.iter().zip(&out) {
            if a.segment != bel_kernels::segment_assign::NONE && a.resp > 0.5 {
                members[a.segment as usize].push((p.p, f64::from(a.resp)));
                sw += f64::from(a.resp);
                sd += f64::from(a.resp) * f64::from(a.dist_sq);
            }
        }
        sigma = if sw > 0.0 { (sd / sw).sqrt().clamp(params.sigma, 3.0 * params.sigma) } else { params.sigma };
        assignments = out;
        if it + 1 == params.em_iterations.max(1) {
            break;
        }
        let refit: Vec<Line> = members
            .iter()
            .filter(|m| m.len() >= MIN_POINTS)
            .filter_map(|m| fit(m))
            .filter(|l| l.len() >= MIN_LENGTH)
            .collect();
        lines = merge_all(refit);
    }
    Ok(Refined { lines, assignments, sigma, iterations })
}

/// What one visit saw along a segment, per bin: returns on it and beams through it.
struct Profile {
    hits: Vec<Vec<u32>>,
    passes: Vec<Vec<u32>>,
    colour_sum: Vec<f64>,
    colour_n: Vec<u32>,
    /// Sum and count of the sensor origins of the returns on the line: the side it was seen from.
    viewer: (DVec2, u32),
}

/// Profiles of every line over the visits: the assigned returns binned along it, and every
/// beam of a visit that crossed it and ended beyond it (the line was not there then), counted
/// by the `beam_pass` kernel.
fn profiles(
    engine: &Engine,
    obs: &Observations,
    points: &[Point],
    centre: DVec2,
    lines: &[Line],
    assign: &[Assignment],
    sigma: f64,
) -> Result<Vec<Profile>> {
    let visits = obs.visits();
    let bins: Vec<usize> = lines.iter().map(|l| ((l.len() / BIN).ceil() as usize).max(1)).collect();
    let mut prof: Vec<Profile> = bins
        .iter()
        .map(|&n| Profile {
            hits: vec![vec![0; n]; visits],
            passes: vec![vec![0; n]; visits],
            colour_sum: vec![0.0; n],
            colour_n: vec![0; n],
            viewer: (DVec2::ZERO, 0),
        })
        .collect();
    let bin_of = |l: &Line, n: usize, p: DVec2| (((p - l.a).dot(l.dir()) / BIN).floor().max(0.0) as usize).min(n - 1);
    for (p, a) in points.iter().zip(assign) {
        let s = a.segment;
        if s == bel_kernels::segment_assign::NONE || a.resp <= 0.5 {
            continue;
        }
        let (l, pr) = (&lines[s as usize], &mut prof[s as usize]);
        let b = bin_of(l, bins[s as usize], p.p);
        pr.hits[p.visit][b] += 1;
        pr.viewer.0 += p.origin;
        pr.viewer.1 += 1;
        if p.colour.is_finite() {
            pr.colour_sum[b] += p.colour;
            pr.colour_n[b] += 1;
        }
    }
    // Beams through each line: the beam_pass kernel, every beam against every line, in
    // coordinates centred on the points (f32 on the GPU).
    let f = |p: DVec2| [(p.x - centre.x) as f32, (p.y - centre.y) as f32];
    let mut offset = 0u32;
    let segs: Vec<PassSegment> = lines
        .iter()
        .zip(&bins)
        .map(|(l, &n)| {
            let s = PassSegment { a: f(l.a), b: f(l.b), offset, bins: n as u32, pad0: 0, pad1: 0 };
            offset += (visits * n) as u32;
            s
        })
        .collect();
    let beams: Vec<Beam> = obs
        .scans
        .iter()
        .flat_map(|s| {
            let o = f(DVec2::new(s.pose[0], s.pose[1]));
            s.ranges.iter().enumerate().map(move |(b, &r)| {
                let a = obs.beam_angle(s, b);
                Beam {
                    origin: o,
                    dir: [a.cos() as f32, a.sin() as f32],
                    range: r.min(obs.max_range) as f32,
                    visit: s.visit as u32,
                    pad0: 0,
                    pad1: 0,
                }
            })
        })
        .collect();
    let margin = (3.0 * sigma + 0.05) as f32;
    let passes = engine.beam_passes(&beams, &segs, visits, offset as usize, margin)?;
    for (pr, (seg, &n)) in prof.iter_mut().zip(segs.iter().zip(&bins)) {
        for v in 0..visits {
            let start = seg.offset as usize + v * n;
            pr.passes[v].copy_from_slice(&passes[start..start + n]);
        }
    }
    Ok(prof)
}

/// A piece of a line with what each visit saw there (`Some(true)`: present).
#[derive(Clone, Debug)]
struct Piece {
    line: Line,
    seen: Vec<Option<bool>>,
    colour: f64,
    /// Where the returns on its line were seen from, on average (NaN without returns).
    viewer: DVec2,
}

impl Piece {
    fn is_static(&self) -> bool {
        self.seen.iter().all(|s| *s != Some(false)) && self.seen.contains(&Some(true))
    }

    fn is_dynamic(&self) -> bool {
        self.seen.contains(&Some(true)) && self.seen.contains(&Some(false))
    }
}

/// Per visit and bin: present, absent or unseen; unseen bins take their nearest seen
/// neighbour's state, then a 5-bin majority smooths each visit.
fn states(pr: &Profile) -> Vec<Vec<Option<bool>>> {
    pr.hits
        .iter()
        .zip(&pr.passes)
        .map(|(h, p)| {
            let raw: Vec<Option<bool>> =
                h.iter().zip(p).map(|(&h, &p)| if h + p == 0 { None } else { Some(h >= p) }).collect();
            let n = raw.len();
            let known: Vec<usize> = (0..n).filter(|&i| raw[i].is_some()).collect();
            if known.is_empty() {
                return vec![None; n];
            }
            let filled: Vec<bool> = (0..n)
                .map(|i| {
                    let k = known.partition_point(|&j| j < i);
                    let near = [k.checked_sub(1).map(|k| known[k]), known.get(k).copied()]
                        .into_iter()
                        .flatten()
                        .min_by_key(|&j| j.abs_diff(i))
                        .unwrap_or(known[0]);
                    raw[near].unwrap_or(false)
                })
                .collect();
            (0..n)
                .map(|i| {
                    let w = &filled[i.saturating_sub(2)..(i + 3).min(n)];
                    Some(w.iter().filter(|&&x| x).count() * 2 > w.len())
                })
                .collect()
        })
        .collect()
}

/// Cuts a line into pieces where a visit's state changes or (with `appearance`) the colour
/// changes by more than [`COLOUR_SPLIT`].
fn pieces(line: &Line, pr: &Profile, appearance: bool) -> Vec<Piece> {
    let st = states(pr);
    let n = pr.colour_sum.len();
    let visits = st.len();
    // Smoothed colour per bin: the mean of the 7 bins around it that have colour.
    let colour: Vec<f64> = (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(3), (i + 4).min(n));
            let (s, c) = (lo..hi).fold((0.0, 0u32), |(s, c), j| (s + pr.colour_sum[j], c + pr.colour_n[j]));
            if c > 0 { s / f64::from(c) } else { f64::NAN }
        })
        .collect();
    let mut cuts = vec![0usize];
    let mut run_colour = (0.0, 0u32);
    for i in 1..n {
        let state_change = (0..visits).any(|v| st[v][i] != st[v][i - 1]);
        let mean = if run_colour.1 > 0 { run_colour.0 / f64::from(run_colour.1) } else { f64::NAN };
        let colour_change = appearance
            && mean.is_finite()
            && (i..(i + 3).min(n)).all(|j| colour[j].is_finite() && (colour[j] - mean).abs() > COLOUR_SPLIT);
        if state_change || colour_change {
            cuts.push(i);
            run_colour = (0.0, 0);
        }
        if pr.colour_n[i] > 0 {
            run_colour.0 += pr.colour_sum[i];
            run_colour.1 += pr.colour_n[i];
        }
    }
    cuts.push(n);
    // Runs shorter than MIN_PIECE join the run before them.
    let min_bins = (MIN_PIECE / BIN).ceil() as usize;
    let mut merged: Vec<(usize, usize)> = Vec::new();
    for w in cuts.windows(2) {
        match merged.last_mut() {
            Some(last) if w[1] - w[0] < min_bins => last.1 = w[1],
            _ => merged.push((w[0], w[1])),
        }
    }
    if merged.len() > 1 && merged[0].1 - merged[0].0 < min_bins {
        let first = merged.remove(0);
        merged[0].0 = first.0;
    }
    let u = line.dir();
    let len = line.len();
    merged
        .into_iter()
        .map(|(s, e)| {
            let seen = (0..visits)
                .map(|v| {
                    let (h, p): (u32, u32) = (s..e).fold((0, 0), |(h, p), b| (h + pr.hits[v][b], p + pr.passes[v][b]));
                    if h + p < 3 {
                        None
                    } else {
                        Some(st[v][s..e].iter().filter(|x| **x == Some(true)).count() * 2 > e - s)
                    }
                })
                .collect();
            let (cs, cn) = (s..e).fold((0.0, 0u32), |(a, c), b| (a + pr.colour_sum[b], c + pr.colour_n[b]));
            Piece {
                line: Line { a: line.a + u * (s as f64 * BIN).min(len), b: line.a + u * (e as f64 * BIN).min(len) },
                seen,
                colour: if cn > 0 { cs / f64::from(cn) } else { f64::NAN },
                viewer: if pr.viewer.1 > 0 { pr.viewer.0 / f64::from(pr.viewer.1) } else { DVec2::NAN },
            }
        })
        .collect()
}

/// Doors from dynamic pieces whose ends meet at a hinge; the pieces they use are marked.
fn doors(pieces: &[Piece], visits: usize) -> (Vec<Door>, Vec<bool>) {
    let dynamic: Vec<usize> = (0..pieces.len()).filter(|&i| pieces[i].is_dynamic()).collect();
    let mut used = vec![false; pieces.len()];
    let mut out = Vec::new();
    let ends: Vec<(usize, DVec2)> =
        dynamic.iter().flat_map(|&i| [(i, pieces[i].line.a), (i, pieces[i].line.b)]).collect();
    let mut taken = vec![false; ends.len()];
    for k in 0..ends.len() {
        if taken[k] || used[ends[k].0] {
            continue;
        }
        let members: Vec<usize> = (0..ends.len())
            .filter(|&j| !taken[j] && !used[ends[j].0] && (ends[j].1 - ends[k].1).length() < HINGE_RADIUS)
            .collect();
        let mut pieces_here: Vec<usize> = members.iter().map(|&j| ends[j].0).collect();
        pieces_here.sort_unstable();
        pieces_here.dedup();
        if pieces_here.len() < 2 || pieces_here.len() != members.len() {
            continue;
        }
        let hinge = members.iter().map(|&j| ends[j].1).sum::<DVec2>() / members.len() as f64;
        // Doors hang on walls: a hinge away from every static piece is clutter meeting by chance.
        if !pieces.iter().any(|p| p.is_static() && dist_to(p, hinge) < HINGE_RADIUS) {
            continue;
        }
        let far: Vec<DVec2> = members
            .iter()
            .map(|&j| {
                let l = &pieces[ends[j].0].line;
                if (l.a - ends[j].1).length() < (l.b - ends[j].1).length() { l.b } else { l.a }
            })
            .collect();
        let mut widths: Vec<f64> = far.iter().map(|f| (*f - hinge).length()).collect();
        widths.sort_by(f64::total_cmp);
        let width = widths[widths.len() / 2];
        if (widths[widths.len() - 1] - widths[0]) > 0.4 {
            continue;
        }
        // The closed direction: along the static wall piece whose end is the hinge, pointing
        // from that piece into the doorway; without one, the first member.
        let wall_dir = pieces
            .iter()
            .filter(|p| p.is_static())
            .filter_map(|p| {
                let (da, db) = ((p.line.a - hinge).length(), (p.line.b - hinge).length());
                let far_end = if da < db { p.line.b } else { p.line.a };
                (da.min(db) < 0.3).then_some((da.min(db), (hinge - far_end).normalize_or(p.line.dir())))
            })
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .map(|x| x.1);
        let dirs: Vec<DVec2> = far.iter().map(|f| (*f - hinge).normalize_or(DVec2::X)).collect();
        let closed_dir = wall_dir.unwrap_or(dirs[0]);
        let angles: Vec<Option<f64>> = (0..visits)
            .map(|v| {
                pieces_here
                    .iter()
                    .zip(&dirs)
                    .find(|(i, _)| pieces[**i].seen[v] == Some(true))
                    .map(|(_, d)| closed_dir.perp_dot(*d).atan2(closed_dir.dot(*d)))
            })
            .collect();
        let seen: Vec<f64> = angles.iter().flatten().copied().collect();
        let spread = seen.iter().fold(0.0f64, |m, a| m.max(*a)) - seen.iter().fold(f64::INFINITY, |m, a| m.min(*a));
        if seen.len() < 2 || spread < 0.2 {
            continue;
        }
        for &j in &members {
            taken[j] = true;
            used[ends[j].0] = true;
        }
        out.push(Door { hinge, width, closed_dir, angles, moved: true, probability: 1.0, swing: None });
    }
    // A dynamic piece of door width filling a gap in a wall line is a door closed in the visits
    // that saw it and open in the others, even where its open states were not extracted.
    for (i, p) in pieces.iter().enumerate() {
        let len = p.line.len();
        if used[i] || !p.is_dynamic() || !(DOOR_LENGTH.0..=DOOR_LENGTH.1).contains(&len) {
            continue;
        }
        let u = p.line.dir();
        let on_wall = |x: DVec2| {
            pieces
                .iter()
                .any(|q| q.is_static() && q.line.dir().dot(u).abs() > MERGE_ANGLE.cos() && dist_to(q, x) < HINGE_RADIUS)
        };
        if !(on_wall(p.line.a) || on_wall(p.line.b)) {
            continue;
        }
        used[i] = true;
        let angles = p.seen.iter().map(|s| if *s == Some(true) { Some(0.0) } else { None }).collect();
        out.push(Door {
            hinge: p.line.a,
            width: len,
            closed_dir: u,
            angles,
            moved: true,
            probability: 1.0,
            swing: None,
        });
    }
    // Any other piece hanging from a door's hinge with the door's width is a state of it that
    // only the visits with the door in that state saw (so it looks static).
    for d in &out {
        for (i, p) in pieces.iter().enumerate() {
            let (na, nb) = ((p.line.a - d.hinge).length(), (p.line.b - d.hinge).length());
            if !used[i] && na.min(nb) < HINGE_RADIUS && (p.line.len() - d.width).abs() < 0.3 {
                used[i] = true;
            }
        }
    }
    (out, used)
}

fn dist_to(p: &Piece, x: DVec2) -> f64 {
    let e = p.line.b - p.line.a;
    let t = if e.length_squared() > 0.0 { ((x - p.line.a).dot(e) / e.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (p.line.a + e * t - x).length()
}

/// A Gaussian's log density.
fn log_normal_pdf(x: f64, mean: f64, sd: f64) -> f64 {
    -0.5 * ((x - mean) / sd).powi(2) - sd.ln() - 0.5 * (std::f64::consts::TAU).ln()
}

/// Weighted mean and standard deviation, the latter at least `floor`.
fn moments(xs: impl Iterator<Item = (f64, f64)> + Clone, floor: f64) -> (f64, f64) {
    let w: f64 = xs.clone().map(|x| x.1).sum();
    if w <= 0.0 {
        return (0.0, floor);
    }
    let m = xs.clone().map(|(x, q)| x * q).sum::<f64>() / w;
    let v = xs.map(|(x, q)| q * (x - m).powi(2)).sum::<f64>() / w;
    (m, v.sqrt().max(floor))
}

/// EM over the class of the static pieces from width (door: normal; wall: log-normal) and
/// colour (normal per class), the moved doors as labelled doors: each piece's door posterior.
fn classify(statics: &[&Piece], moved: &[(f64, f64)], appearance: bool) -> (Vec<f64>, serde_json::Value) {
    if moved.is_empty() || statics.is_empty() {
        return (vec![0.0; statics.len()], serde_json::json!({ "note": "no moved door to learn the door class from" }));
    }
    let use_colour =
        appearance && statics.iter().all(|p| p.colour.is_finite()) && moved.iter().all(|m| m.1.is_finite());
    let mut post: Vec<f64> = vec![0.1; statics.len()];
    let mut params = serde_json::Value::Null;
    for _ in 0..30 {
        let door = || {
            moved
                .iter()
                .map(|m| (m.0, m.1, 1.0))
                .chain(statics.iter().zip(&post).map(|(p, &q)| (p.line.len(), p.colour, q)))
        };
        let wall = || statics.iter().zip(&post).map(|(p, &q)| (p.line.len(), p.colour, 1.0 - q));
        let (dw_m, dw_s) = moments(door().map(|d| (d.0, d.2)), 0.03);
        let (dc_m, dc_s) = moments(door().map(|d| (d.1, d.2)), 0.02);
        let (wl_m, wl_s) = moments(wall().map(|d| (d.0.ln(), d.2)), 0.1);
        let (wc_m, wc_s) = moments(wall().map(|d| (d.1, d.2)), 0.02);
        let prior = (post.iter().sum::<f64>() / post.len() as f64).clamp(1e-3, 0.5);
        params = serde_json::json!({
            "door_width_mean": dw_m, "door_width_sd": dw_s,
            "door_colour_mean": if use_colour { serde_json::json!(dc_m) } else { serde_json::Value::Null },
            "door_colour_sd": if use_colour { serde_json::json!(dc_s) } else { serde_json::Value::Null },
            "wall_log_length_mean": wl_m, "wall_log_length_sd": wl_s,
            "wall_colour_mean": if use_colour { serde_json::json!(wc_m) } else { serde_json::Value::Null },
            "wall_colour_sd": if use_colour { serde_json::json!(wc_s) } else { serde_json::Value::Null },
            "never_moved_door_prior": prior,
        });
        post = statics
            .iter()
            .map(|p| {
                let l = p.line.len();
                let mut d = prior.ln() + log_normal_pdf(l, dw_m, dw_s);
                // Log-normal in length: the density of ln l, less ln l for the change of variable.
                let mut w = (1.0 - prior).ln() + log_normal_pdf(l.ln(), wl_m, wl_s) - l.ln();
                if use_colour {
                    d += log_normal_pdf(p.colour, dc_m, dc_s);
                    w += log_normal_pdf(p.colour, wc_m, wc_s);
                }
                let m = d.max(w);
                (d - m).exp() / ((d - m).exp() + (w - m).exp())
            })
            .collect();
    }
    (post, params)
}

/// A door found by its looks: closed along its piece, or, when one end lies on a wall it
/// crosses at an angle, open, hinged at that end with the wall as its closed direction
/// (pointing away from the wall piece it touches, into the doorway).
fn open_or_closed(p: &Piece, statics: &[&Piece], probability: f64) -> Door {
    let u = p.line.dir();
    for (end, other) in [(p.line.a, p.line.b), (p.line.b, p.line.a)] {
        let wall = statics
            .iter()
            .filter(|w| w.line.dir().dot(u).abs() < 20f64.to_radians().cos() && dist_to(w, end) < HINGE_RADIUS)
            .min_by(|x, y| dist_to(x, end).total_cmp(&dist_to(y, end)));
        if let Some(w) = wall {
            let mut closed = w.line.dir();
            // From the wall piece's far end through the hinge: into the doorway.
            let far = if (w.line.a - end).length() > (w.line.b - end).length() { w.line.a } else { w.line.b };
            if closed.dot(end - far) < 0.0 {
                closed = -closed;
            }
            let d = (other - end).normalize_or(closed);
            let angle = closed.perp_dot(d).atan2(closed.dot(d));
            return Door {
                hinge: end,
                width: p.line.len(),
                closed_dir: closed,
                angles: p.seen.iter().map(|s| s.map(|_| angle)).collect(),
                moved: false,
                probability,
                swing: None,
            };
        }
    }
    Door {
        hinge: p.line.a,
        width: p.line.len(),
        closed_dir: u,
        angles: p.seen.iter().map(|s| s.map(|_| 0.0)).collect(),
        moved: false,
        probability,
        swing: None,
    }
}

/// Builds the object map of `obs`.
pub fn build(engine: &Engine, obs: &Observations, params: &MapParams) -> Result<ObjectMap> {
    if !(params.sigma > 0.0 && params.sigma.is_finite()) {
        return Err(invalid(format!("sigma {} must be a positive number", params.sigma)));
    }
    let points = obs.points();
    if points.len() < MIN_POINTS {
        return Err(invalid(format!("{} returns: too few to map", points.len())));
    }
    let centre = points.iter().map(|p| p.p).sum::<DVec2>() / points.len() as f64;
    let lines = merge_all(extract(obs, &points));
    let Refined { lines, assignments, sigma, iterations: em_iterations } =
        refine(engine, &points, centre, lines, params)?;
    // The last E-step's distances: the points' spread about the lines they are assigned to.
    let inliers = assignments.iter().filter(|a| a.segment != bel_kernels::segment_assign::NONE && a.resp > 0.5);
    let (sd, n_in) = inliers.fold((0.0, 0usize), |(sd, n), a| (sd + f64::from(a.dist_sq), n + 1));
    let appearance = params.appearance && obs.has_colour();
    let prof = profiles(engine, obs, &points, centre, &lines, &assignments, sigma)?;
    let all: Vec<Piece> = lines.iter().zip(&prof).flat_map(|(l, pr)| pieces(l, pr, appearance)).collect();
    let visits = obs.visits();
    let (mut found, used) = doors(&all, visits);
    let statics: Vec<&Piece> = all.iter().zip(&used).filter(|(p, u)| !**u && p.is_static()).map(|(p, _)| p).collect();
    let moved: Vec<(f64, f64)> = found
        .iter()
        .map(|d| {
            let c: Vec<f64> = all
                .iter()
                .zip(&used)
                .filter(|(p, u)| {
                    **u && ((p.line.a - d.hinge).length() < HINGE_RADIUS
                        || (p.line.b - d.hinge).length() < HINGE_RADIUS)
                })
                .map(|(p, _)| p.colour)
                .collect();
            (d.width, if c.is_empty() { f64::NAN } else { c.iter().sum::<f64>() / c.len() as f64 })
        })
        .collect();
    let (post, mut classes) = classify(&statics, &moved, appearance);
    // The class's orientation against the wall: which side of it doors swing to, against the
    // side they were seen from, learned from the doors seen open.
    let viewer_side = |d: &Door, viewer: DVec2| {
        let side = d.closed_dir.perp_dot(viewer - d.hinge);
        (side.is_finite() && side != 0.0).then_some(side.signum())
    };
    let door_viewer = |d: &Door| {
        let v: Vec<DVec2> = all
            .iter()
            .zip(&used)
            .filter(|(p, u)| **u && dist_to(p, d.hinge) < HINGE_RADIUS && p.viewer.is_finite())
            .map(|(p, _)| p.viewer)
            .collect();
        if v.is_empty() { DVec2::NAN } else { v.iter().sum::<DVec2>() / v.len() as f64 }
    };
    let (mut away, mut with_swing) = (0usize, 0usize);
    for d in found.iter_mut() {
        let open: Vec<f64> = d.angles.iter().flatten().copied().filter(|a| a.abs() > 0.2).collect();
        if open.is_empty() {
            continue;
        }
        let swing = open.iter().sum::<f64>().signum();
        d.swing = Some(swing);
        if let Some(side) = viewer_side(d, door_viewer(d)) {
            with_swing += 1;
            away += usize::from(swing != side);
        }
    }
    let p_away = (away as f64 + 1.0) / (with_swing as f64 + 2.0);
    classes["door_swings_away_from_viewer"] = p_away.into();
    classes["doors_seen_open"] = with_swing.into();
    let mut segments: Vec<MapSegment> = found
        .iter()
        .zip(&moved)
        .map(|(d, m)| MapSegment {
            a: d.hinge,
            b: d.hinge + d.closed_dir * d.width,
            class: Class::Door,
            probability: 1.0,
            colour: m.1,
        })
        .collect();
    let moved_doors = found.len();
    for (p, &q) in statics.iter().zip(&post) {
        let door = q > 0.5;
        // A door-like piece touching a door that moved is that door again (a state of it seen
        // from one side only): not a second door.
        let touches = |d: &Door| {
            let closed = Piece {
                line: Line { a: d.hinge, b: d.hinge + d.closed_dir * d.width },
                seen: Vec::new(),
                colour: f64::NAN,
                viewer: DVec2::NAN,
            };
            dist_to(&closed, p.line.a) < HINGE_RADIUS || dist_to(&closed, p.line.b) < HINGE_RADIUS
        };
        if door && found[..moved_doors].iter().any(touches) {
            continue;
        }
        segments.push(MapSegment {
            a: p.line.a,
            b: p.line.b,
            class: if door { Class::Door } else { Class::Wall },
            probability: if door { q } else { 1.0 - q },
            colour: p.colour,
        });
        if door {
            let mut d = open_or_closed(p, &statics, q);
            // Its swing side: the one the class prefers against the side it was seen from.
            d.swing = viewer_side(&d, p.viewer).map(|side| if p_away >= 0.5 { -side } else { side });
            found.push(d);
        }
    }
    Ok(ObjectMap {
        segments,
        doors: found,
        rms: if n_in > 0 { (sd / n_in as f64).sqrt() } else { 0.0 },
        explained: n_in as f64 / points.len() as f64,
        em_iterations,
        classes,
    })
}
