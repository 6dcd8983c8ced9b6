//! Hard EM for an articulated model in coordinates centred on the rest pose and scaled to unit
//! size (which keeps the f32 data term well conditioned): candidates from local rigid motions,
//! a greedy facility location over them for the start, then labels by graph cuts and motions by
//! Kabsch fits in turn.

use bel_geometry::TriMesh;
use bel_geometry::mesh::VertexAdjacency;
use bel_geometry::procrustes::fit_rigid_weighted;
use bel_kernels::part_cost::Rigid;
use glam::DVec3;

use super::graph_cut::Potts;
use super::{ArticulateParams, ArticulatedModel, Motion, PartCount, skeleton};
use crate::runtime::{Engine, Result, invalid};

/// The meshes in normalised coordinates, packed for the kernel too.
pub struct Problem {
    centre: DVec3,
    scale: f64,
    instances: usize,
    rest: Vec<DVec3>,
    /// Vertex-major: `poses[v * instances + i]`, instance 0 the first posed mesh.
    poses: Vec<DVec3>,
    rest_f: Vec<[f32; 4]>,
    poses_f: Vec<[f32; 4]>,
    pub(super) edges: Vec<[u32; 2]>,
    adjacency: VertexAdjacency,
}

/// A part count's EM result, in normalised coordinates.
pub struct Fit {
    labels: Vec<u32>,
    /// Part-major: `motions[p * instances + i]`.
    motions: Vec<Motion>,
    pub ssr: f64,
    energy: f64,
    iterations: usize,
}

fn pack(x: DVec3) -> [f32; 4] {
    [x.x as f32, x.y as f32, x.z as f32, 0.0]
}

fn rigid(m: &Motion) -> Rigid {
    let r =
        |k: usize| [m.rotation[k][0] as f32, m.rotation[k][1] as f32, m.rotation[k][2] as f32, m.translation[k] as f32];
    Rigid { r0: r(0), r1: r(1), r2: r(2) }
}

impl Problem {
    pub fn new(meshes: &[TriMesh]) -> Result<Problem> {
        let rest_mesh = &meshes[0];
        let n = rest_mesh.vertices.len();
        let centre = rest_mesh.vertices.iter().map(|v| v.as_dvec3()).sum::<DVec3>() / n as f64;
        let (lo, hi) = rest_mesh
            .vertices
            .iter()
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), v| (lo.min(v.as_dvec3()), hi.max(v.as_dvec3())));
        let scale = (hi - lo).length();
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(invalid("the rest mesh's vertices all coincide"));
        }
        let norm = |v: glam::Vec3| (v.as_dvec3() - centre) / scale;
        let rest: Vec<DVec3> = rest_mesh.vertices.iter().map(|&v| norm(v)).collect();
        let instances = meshes.len() - 1;
        let mut poses = vec![DVec3::ZERO; n * instances];
        for (i, m) in meshes[1..].iter().enumerate() {
            for (v, &x) in m.vertices.iter().enumerate() {
                poses[v * instances + i] = norm(x);
            }
        }
        let edges = rest_mesh.edges().pairs;
        Ok(Problem {
            centre,
            scale,
            instances,
            rest_f: rest.iter().map(|&x| pack(x)).collect(),
            poses_f: poses.iter().map(|&x| pack(x)).collect(),
            rest,
            poses,
            edges,
            adjacency: rest_mesh.adjacency(),
        })
    }

    pub fn vertices(&self) -> usize {
        self.rest.len()
    }

    /// The reconstruction RMS in the input's units of a fit's summed squared residual.
    pub fn rms(&self, ssr: f64) -> f64 {
        (ssr / (self.vertices() * self.instances) as f64).sqrt() * self.scale
    }

    /// The RMS below which differences are f32 rounding of the data term (1e-5 of the
    /// object's size), where the score stops rewarding a smaller RMS.
    pub fn rms_floor(&self) -> f64 {
        1e-5 * self.scale
    }

    /// The data term of every vertex under every motion set (`motions` part-major).
    fn costs(&self, engine: &Engine, motions: &[Motion]) -> Result<Vec<f32>> {
        let packed: Vec<Rigid> = motions.iter().map(rigid).collect();
        engine.part_costs(&self.rest_f, &self.poses_f, &packed, self.instances)
    }

    /// Kabsch fits of each instance's motion to the vertices in `members` (each weight 1).
    fn fit_motions(&self, members: &[u32]) -> Result<Vec<Motion>> {
        (0..self.instances)
            .map(|i| {
                let pairs = members.iter().map(|&v| {
                    let v = v as usize;
                    (self.rest[v].to_array(), self.poses[v * self.instances + i].to_array(), 1.0)
                });
                let (rotation, translation) =
                    fit_rigid_weighted(pairs).map_err(|e| invalid(format!("a part's rigid fit: {e}")))?;
                Ok(Motion { rotation, translation })
            })
            .collect()
    }

    /// The first `size` vertices a breadth-first search from `seed` reaches.
    fn patch(&self, seed: usize, size: usize) -> Vec<u32> {
        let mut seen = vec![false; self.vertices()];
        let mut out = vec![seed as u32];
        seen[seed] = true;
        let mut head = 0;
        while head < out.len() && out.len() < size {
            let u = out[head] as usize;
            head += 1;
            for &w in self.adjacency.of(u) {
                if !seen[w as usize] && out.len() < size {
                    seen[w as usize] = true;
                    out.push(w);
                }
            }
        }
        out
    }

    /// The model in the input's coordinates: motions conjugated back, the skeleton, the RMS
    /// per instance.
    pub fn model(&self, fit: Fit, params: &ArticulateParams, selection: Vec<PartCount>) -> ArticulatedModel {
        let k = fit.motions.len() / self.instances;
        let (c, s) = (self.centre, self.scale);
        let back = |m: &Motion| {
            let r = m.matrix();
            let t = DVec3::from_array(m.translation) * s + c - r * c;
            Motion { rotation: m.rotation, translation: t.to_array() }
        };
        let motions: Vec<Vec<Motion>> = (0..k)
            .map(|p| {
                std::iter::once(Motion::IDENTITY)
                    .chain(fit.motions[p * self.instances..(p + 1) * self.instances].iter().map(back))
                    .collect()
            })
            .collect();
        let mut rms = vec![0.0; self.instances + 1];
        for i in 0..self.instances {
            let ssr: f64 = (0..self.vertices())
                .map(|v| {
                    let m = &fit.motions[fit.labels[v] as usize * self.instances + i];
                    (m.apply(self.rest[v]) - self.poses[v * self.instances + i]).length_squared()
                })
                .sum();
            rms[i + 1] = (ssr / self.vertices() as f64).sqrt() * s;
        }
        let rest: Vec<DVec3> = self.rest.iter().map(|&x| x * s + c).collect();
        let joints = skeleton::joints(&rest, &self.edges, &fit.labels, &motions, params.min_contact);
        ArticulatedModel {
            labels: fit.labels,
            motions,
            joints,
            rms,
            iterations: fit.iterations,
            energy: fit.energy,
            selection,
        }
    }
}

/// Local rigid motions of surface patches around well-spread seed vertices, and the data term
/// of every vertex under each: the pool EM starts from and refills empty parts from.
pub struct Candidates {
    motions: Vec<Vec<Motion>>,
    /// Vertex-major, one value per candidate.
    costs: Vec<f32>,
    /// Costs above this count as this much when candidates are chosen, so that a vertex no
    /// candidate explains (noise, a joint) does not decide the choice.
    cap: f32,
}

/// Seeds: at most this many, spread by farthest-point sampling on the rest pose.
const SEEDS: usize = 200;

impl Candidates {
    /// Candidates for a fit of `parts` parts.
    pub fn new(engine: &Engine, p: &Problem, parts: usize) -> Result<Candidates> {
        let n = p.vertices();
        let seeds = farthest_points(&p.rest, SEEDS.max(8 * parts).min(n));
        // A patch about a fifth of a part in an even split.
        let size = (n / (5 * parts.max(1))).clamp(12, 200).min(n);
        let motions: Vec<Vec<Motion>> =
            seeds.iter().map(|&s| p.fit_motions(&p.patch(s, size))).collect::<Result<_>>()?;
        let flat: Vec<Motion> = motions.iter().flatten().copied().collect();
        let costs = p.costs(engine, &flat)?;
        let m = motions.len();
        let mut best: Vec<f32> = costs.chunks(m).map(|c| c.iter().copied().fold(f32::INFINITY, f32::min)).collect();
        best.sort_by(f32::total_cmp);
        let cap = (25.0 * best[n / 2]).max(1e-12);
        Ok(Candidates { motions, costs, cap })
    }

    fn len(&self) -> usize {
        self.motions.len()
    }

    /// The candidate that most lowers `sum_v min(current_v, cost(v, c))`, each cost capped.
    fn best_addition(&self, current: &[f32]) -> usize {
        let m = self.len();
        (0..m)
            .map(|c| {
                let gain: f64 = current
                    .iter()
                    .zip(self.costs.chunks(m))
                    .map(|(&cur, row)| f64::from((cur - row[c].min(self.cap)).max(0.0)))
                    .sum();
                (c, gain)
            })
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
            .0
    }

    /// `k` candidates by greedy facility location: each the one that most lowers the capped
    /// total cost given those before it.
    fn choose(&self, k: usize, n: usize) -> Vec<usize> {
        let m = self.len();
        let mut current = vec![self.cap; n];
        let mut chosen = Vec::with_capacity(k);
        for _ in 0..k {
            let c = self.best_addition(&current);
            chosen.push(c);
            for (cur, row) in current.iter_mut().zip(self.costs.chunks(m)) {
                *cur = cur.min(row[c].min(self.cap));
            }
        }
        chosen
    }
}

fn farthest_points(points: &[DVec3], m: usize) -> Vec<usize> {
    let mut dist = vec![f64::INFINITY; points.len()];
    let mut out = Vec::with_capacity(m);
    let mut next = 0;
    for _ in 0..m {
        out.push(next);
        let x = points[next];
        for (d, p) in dist.iter_mut().zip(points) {
            *d = d.min(p.distance_squared(x));
        }
        next = dist.iter().enumerate().fold((0, -1.0), |a, (i, &d)| if d > a.1 { (i, d) } else { a }).0;
    }
    out
}

/// Squared-residual variance floor (normalised units): noise-free data would otherwise make
/// the data term infinite.
const MIN_VARIANCE: f64 = 1e-12;
/// Vertices a part needs for its Kabsch fits to be determined.
const MIN_MEMBERS: usize = 3;
/// Expansion cycles per E-step.
const CYCLES: usize = 10;

/// EM for `k` parts.
pub fn fit(engine: &Engine, p: &Problem, cand: &Candidates, k: usize, params: &ArticulateParams) -> Result<Fit> {
    let (n, inst) = (p.vertices(), p.instances);
    let mut motions: Vec<Motion> =
        cand.choose(k, n).into_iter().flat_map(|c| cand.motions[c].iter().copied()).collect();
    let argmin = |costs: &[f32]| -> Vec<u32> {
        costs
            .chunks(k)
            .map(|c| {
                c.iter().enumerate().fold((0, f32::INFINITY), |a, (i, &x)| if x < a.1 { (i, x) } else { a }).0 as u32
            })
            .collect()
    };
    let mut costs = p.costs(engine, &motions)?;
    let mut labels = argmin(&costs);
    let edges: Vec<(u32, u32, f64)> = p.edges.iter().map(|&[a, b]| (a, b, params.smoothness)).collect();
    let mut iterations = 0;
    let mut energy = f64::INFINITY;
    for it in 0..params.iterations {
        iterations = it + 1;
        let ssr: f64 = labels.iter().enumerate().map(|(v, &l)| f64::from(costs[v * k + l as usize])).sum();
        let variance = (ssr / (3 * n * inst) as f64).max(MIN_VARIANCE);
        let unary: Vec<f64> = costs.iter().map(|&c| f64::from(c) / (2.0 * variance)).collect();
        let potts = Potts { labels: k, unary: &unary, edges: &edges };
        let mut next = if k == 1 { vec![0; n] } else { potts.minimise(labels.clone(), CYCLES) };
        energy = potts.energy(&next);
        let refilled = refill_empty_parts(&mut next, &mut motions, &costs, cand, k, inst);
        let mut members = vec![Vec::new(); k];
        for (v, &l) in next.iter().enumerate() {
            members[l as usize].push(v as u32);
        }
        for (part, m) in members.iter().enumerate() {
            if m.len() >= MIN_MEMBERS {
                motions.splice(part * inst..(part + 1) * inst, p.fit_motions(m)?);
            }
        }
        let settled = !refilled && next == labels;
        labels = next;
        costs = p.costs(engine, &motions)?;
        if settled {
            break;
        }
    }
    let ssr = labels.iter().enumerate().map(|(v, &l)| f64::from(costs[v * k + l as usize])).sum();
    Ok(Fit { labels, motions, ssr, energy, iterations })
}

/// A part left with fewer than [`MIN_MEMBERS`] vertices takes the candidate that best explains
/// the vertices worst explained now, and those vertices it explains better; true if any did.
fn refill_empty_parts(
    labels: &mut [u32],
    motions: &mut [Motion],
    costs: &[f32],
    cand: &Candidates,
    k: usize,
    inst: usize,
) -> bool {
    let mut refilled = false;
    for part in 0..k {
        if labels.iter().filter(|&&l| l as usize == part).count() >= MIN_MEMBERS {
            continue;
        }
        let current: Vec<f32> =
            labels.iter().enumerate().map(|(v, &l)| costs[v * k + l as usize].min(cand.cap)).collect();
        let c = cand.best_addition(&current);
        motions[part * inst..(part + 1) * inst].copy_from_slice(&cand.motions[c]);
        let m = cand.len();
        for (v, l) in labels.iter_mut().enumerate() {
            if cand.costs[v * m + c] < current[v] {
                *l = part as u32;
            }
        }
        refilled = true;
    }
    refilled
}
