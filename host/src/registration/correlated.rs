//! Correlated correspondence (Anguelov, Srinivasan, Pang, Koller, Thrun, Davis, NIPS 2004),
//! simplified: register a model mesh to a scan mesh of the same (deformed) object in any pose.
//! A scan without faces (a point cloud) is measured by its points, and the model then by its
//! points too (`measure`).
//!
//! 1. **Samples**: K model vertices by farthest-point sampling (geodesic metric) and a pool of
//!    M scan vertices the same way; the pool is every model sample's label space.
//! 2. **Descriptor** (rotation- and pose-invariant, documented choice): the distribution of
//!    geodesic distances from the point to the whole surface (area-weighted, distances in units
//!    of sqrt(surface area)), compared as the L1 distance of the cumulative histograms (the 1-D
//!    earth mover's distance). Geodesics survive bending, so the descriptor tells tip from base
//!    of a finger in any pose; it cannot tell mirror-symmetric points apart, which the
//!    pairwise terms must settle. On a scan with a boundary (a partial scan: the model is taken
//!    to be the whole surface) a pool point's histogram is compared only up to its geodesic
//!    distance to that boundary (at least an eighth of the range): within it the scan's
//!    surface is all there, beyond it the missing part would bias the comparison.
//! 3. **Candidates**: per sample, the `labels - 1` pool points of least descriptor distance
//!    (kept apart by at least `candidate_separation` pool radii so they cover distinct places),
//!    plus a "missing" label with the constant unary `missing_cost` (its pairs cost
//!    `missing_pair`), which a sample whose candidates all fit badly takes on a partial scan.
//! 4. **Potentials**: deformation potentials on the `near` nearest samples (model geodesic
//!    neighbours): the scan distance of the two labels should keep the model Euclidean distance,
//!    sigma = `sigma_near` times that distance; geodesic potentials on `far` seeded far pairs
//!    per sample: the scan geodesic distance of the labels (per-edge L x L tables from pool
//!    Dijkstras) should keep the model geodesic distance, sigma = `sigma_far` sqrt(area).
//! 5. **Inference**: `sweeps` damped min-sum sweeps of [`Engine::loopy_bp_sweep`], decoding by
//!    least belief; then a consistency check over all pairs, not only the MRF's edges: a
//!    decoded match whose median geodesic disagreement with the other matches exceeds
//!    `consistency` sqrt(area) is dropped (taken as missing), worst first. A group of samples
//!    that slid together onto the wrong part (a finger's tip onto a partial scan's cut end)
//!    keeps its near potentials happy, but its distances to the rest of the matches are off.
//! 6. **Dense**: every matched sample gets a local rigid motion (a least-squares rigid fit on
//!    its `local` geodesically nearest matched samples, refitted once without the worst
//!    quarter); every model vertex moves by the inverse-geodesic-distance weighted blend of its
//!    `blend` nearest matched samples' motions plus their residuals (linear blend skinning, so
//!    a bent part and a part beyond the scan's edge follow their neighbours' rotation), then
//!    takes the scan vertex nearest that position (BVH).
//! 7. **Missing surface**: a model vertex whose nearest sample took the missing label and which
//!    lands farther than `fill_distance` sqrt(area) from the scan has no counterpart; the
//!    completed scan adds those vertices, where the deformed model puts them, and the model's
//!    faces that touch them, their other corners replaced by their scan vertices, so the fill-in
//!    is stitched to the scan's edge.

use bel_geometry::bvh::MeshBvh;
use bel_geometry::cloud::PointCloud;
use bel_geometry::geodesic::EdgeGraph;
use bel_geometry::mesh::TriMesh;
use bel_geometry::sampling::farthest_point_sampling_on;
use bel_kernels::loopy_bp::BpEdge;
use glam::Vec3;
use rayon::prelude::*;

use crate::pgm::infer::loopy_bp::{BpProblem, push_undirected};
use crate::runtime::{Engine, Result, invalid};

/// Knobs of [`register`]; the defaults are the ones measured on the finger and cactus pairs (a
/// pool of 1,600 scan points keeps the label spacing well under 0.05 sqrt(area)).
#[derive(Clone, Debug)]
pub struct CorrelatedParams {
    /// Model samples K (MRF nodes).
    pub samples: usize,
    /// Scan pool points M (the label space).
    pub pool: usize,
    /// Labels per node including the missing label (<= 64).
    pub labels: usize,
    /// Nearest samples joined by deformation potentials.
    pub near: usize,
    /// Far samples per sample joined by geodesic potentials.
    pub far: usize,
    /// Histogram bins of the descriptor.
    pub bins: usize,
    pub sigma_near: f32,
    pub sigma_far: f32,
    /// Weight of the descriptor distance in the unary.
    pub unary_weight: f32,
    pub missing_cost: f32,
    pub missing_pair: f32,
    pub pair_cap: f32,
    pub candidate_separation: f32,
    pub sweeps: usize,
    pub damping: f32,
    /// Matched samples blended per model vertex in the dense step.
    pub blend: usize,
    /// Matched samples in each sample's local rigid fit.
    pub local: usize,
    /// Distance from the scan (in sqrt(model area)) beyond which a vertex near a missing sample
    /// is declared missing.
    pub fill_distance: f32,
    /// Median geodesic disagreement (in sqrt(model area)) above which a decoded match is dropped.
    pub consistency: f32,
    pub seed: u64,
}

impl Default for CorrelatedParams {
    fn default() -> Self {
        CorrelatedParams {
            samples: 300,
            pool: 1600,
            labels: 32,
            near: 6,
            far: 3,
            bins: 32,
            sigma_near: 0.25,
            sigma_far: 0.05,
            unary_weight: 40.0,
            missing_cost: 8.0,
            missing_pair: 1.0,
            pair_cap: 4.0,
            candidate_separation: 1.0,
            sweeps: 40,
            damping: 0.5,
            blend: 4,
            local: 16,
            fill_distance: 0.03,
            consistency: 0.08,
            seed: 1,
        }
    }
}

/// What [`register`] found.
#[derive(Clone, Debug)]
pub struct Registration {
    /// Scan vertex of every model vertex, `None` where the scan lacks that part.
    pub correspondence: Vec<Option<u32>>,
    /// The model's vertices moved into the scan's pose (same faces as the model).
    pub deformed: TriMesh,
    /// The scan with its missing surface filled in from the deformed model (the scan itself
    /// when nothing is missing): the scan's vertices first, then the filled-in ones.
    pub completed: TriMesh,
    /// Model vertices sampled (MRF nodes).
    pub samples: Vec<u32>,
    /// Scan vertex of each sample, `None` where it took the missing label.
    pub sample_matches: Vec<Option<u32>>,
    /// MRF energy of the decoded labelling.
    pub energy: f64,
    pub bp_iterations: usize,
    /// The MRF, for inspection.
    pub problem: BpProblem,
}

fn geo(e: bel_geometry::GeometryError) -> crate::BelError {
    invalid(format!("registration: {e}"))
}

/// Area per vertex: a third of each incident face.
fn vertex_areas(mesh: &TriMesh) -> Vec<f64> {
    let mut w = vec![0f64; mesh.vertices.len()];
    for (f, a) in mesh.faces.iter().zip(mesh.face_areas()) {
        for &v in f {
            w[v as usize] += f64::from(a) / 3.0;
        }
    }
    w
}

/// `areas` divided by `total` (the model's area for both shapes, so a partial scan's
/// histograms hold less mass instead of a stretched shape).
fn weights(mut areas: Vec<f64>, total: f64) -> Vec<f64> {
    if total > 0.0 {
        areas.iter_mut().for_each(|v| *v /= total);
    }
    areas
}

/// How a shape's geodesic distances and areas are measured: along the edges of its faces with
/// a third of each face per vertex, or, `by_points`, along its points' neighbour graph with
/// areas from their neighbours' spread ([`PointCloud`], returned for the scan's other needs).
/// A mesh without faces is always measured by its points.
fn measure(mesh: &TriMesh, by_points: bool) -> Result<(EdgeGraph, Vec<f64>, Option<PointCloud<'_>>)> {
    if by_points || mesh.faces.is_empty() {
        let cloud = PointCloud::new(&mesh.vertices).map_err(geo)?;
        return Ok((cloud.graph(), cloud.areas(), Some(cloud)));
    }
    Ok((EdgeGraph::new(mesh).map_err(geo)?, vertex_areas(mesh), None))
}

/// What registration needs of the scan: its [`measure`], the total area, the boundary and each
/// point's nearest scan vertex; from its faces, or, for a point cloud, from each point's
/// nearest neighbours (points whose neighbours leave a wide gap as the boundary). Then the
/// model is measured by its points too, although it has faces: its descriptors and the
/// scan's must come from the same estimators, or their differences (the neighbour graph's
/// paths run a few percent shorter than the edges', the areas are estimates) read as a
/// different shape. Measured on the finger: with the scan's graph or areas from its points
/// and the model's from its faces, the share of matches within 0.1 sqrt(area) falls from 1.0
/// to 0.74 and 0.77. The model needs only its measure: no boundary, no nearest-point index.
struct Scan<'a> {
    mesh: &'a TriMesh,
    graph: EdgeGraph,
    areas: Vec<f64>,
    area: f64,
    boundary: Vec<u32>,
    nearest: Nearest<'a>,
}

enum Nearest<'a> {
    Faces(MeshBvh),
    Points(PointCloud<'a>),
}

impl<'a> Scan<'a> {
    fn new(mesh: &'a TriMesh) -> Result<Scan<'a>> {
        let (graph, areas, cloud) = measure(mesh, false)?;
        Ok(match cloud {
            Some(cloud) => Scan {
                mesh,
                graph,
                area: areas.iter().sum(),
                areas,
                boundary: cloud.boundary(),
                nearest: Nearest::Points(cloud),
            },
            None => Scan {
                mesh,
                graph,
                areas,
                area: mesh.total_area(),
                boundary: mesh.boundary_vertices(),
                nearest: Nearest::Faces(MeshBvh::build(mesh).map_err(geo)?),
            },
        })
    }

    /// Each point's nearest scan vertex and its distance to the scan (to the closest face's
    /// point on a mesh, to the vertex itself on a point cloud).
    fn nearest_vertices(&self, points: &[Vec3]) -> Result<Vec<(u32, f32)>> {
        let vertices = &self.mesh.vertices;
        match &self.nearest {
            Nearest::Points(cloud) => cloud.nearest(points).map_err(geo),
            Nearest::Faces(bvh) => {
                let hits = bvh.closest_points(points).map_err(geo)?;
                Ok(hits
                    .par_iter()
                    .zip(points)
                    .map(|(h, &p)| {
                        let f = self.mesh.faces[h.face as usize];
                        let v = f
                            .into_iter()
                            .min_by(|&a, &b| {
                                vertices[a as usize]
                                    .distance_squared(p)
                                    .total_cmp(&vertices[b as usize].distance_squared(p))
                            })
                            .unwrap_or(f[0]);
                        (v, h.dist_sq.sqrt())
                    })
                    .collect())
            }
        }
    }
}

/// Cumulative area-weighted histogram of `dist` / scale over `bins` bins of [0, range).
fn cumulative_histogram(dist: &[f64], weights: &[f64], scale: f64, range: f64, bins: usize) -> Vec<f32> {
    let mut h = vec![0f64; bins];
    for (&d, &w) in dist.iter().zip(weights) {
        if d.is_finite() {
            let b = ((d / scale / range) * bins as f64) as usize;
            h[b.min(bins - 1)] += w;
        }
    }
    let mut acc = 0f64;
    h.iter()
        .map(|v| {
            acc += v;
            acc as f32
        })
        .collect()
}

/// Mean absolute difference of the first `upto` bins of two cumulative histograms (the 1-D
/// earth mover's distance when `upto` is all of them).
fn emd(a: &[f32], b: &[f32], upto: usize) -> f32 {
    let upto = upto.clamp(1, a.len());
    a[..upto].iter().zip(&b[..upto]).map(|(x, y)| (x - y).abs()).sum::<f32>() / upto as f32
}

fn check(params: &CorrelatedParams, model: &TriMesh, scan: &TriMesh) -> Result<()> {
    model.check().map_err(geo)?;
    scan.check().map_err(geo)?;
    if model.faces.is_empty() {
        return Err(invalid("registration: the model needs faces (a scan may be a point cloud)"));
    }
    if !(2..=bel_kernels::loopy_bp::MAX_LABELS).contains(&params.labels) {
        return Err(invalid(format!("registration: {} labels outside 2..=64", params.labels)));
    }
    if params.samples < 2 || params.pool < params.labels || params.bins == 0 || params.blend == 0 || params.local < 3 {
        return Err(invalid(
            "registration: need >= 2 samples, a pool of >= labels points, bins and blend >= 1, local >= 3",
        ));
    }
    if !(params.fill_distance.is_finite() && params.fill_distance >= 0.0 && params.consistency > 0.0) {
        return Err(invalid("registration: fill_distance must be >= 0 and consistency > 0"));
    }
    if !(params.sigma_near > 0.0 && params.sigma_far > 0.0) {
        return Err(invalid("registration: sigmas must be positive"));
    }
    Ok(())
}

/// Registers `model` to `scan` (see the module docs for the method).
pub fn register(engine: &Engine, model: &TriMesh, scan: &TriMesh, params: &CorrelatedParams) -> Result<Registration> {
    check(params, model, scan)?;
    let k = params.samples.min(model.vertices.len());
    let m = params.pool.min(scan.vertices.len());
    let nl = params.labels.min(m + 1);
    let by_points = scan.faces.is_empty();
    let (model_graph, model_areas, _) = measure(model, by_points)?;
    let model_graph = &model_graph;
    let surface = Scan::new(scan)?;
    let scan_graph = &surface.graph;
    let samples = farthest_point_sampling_on(model_graph, k, 0).map_err(geo)?.vertices;
    let pool_sample = farthest_point_sampling_on(scan_graph, m, 0).map_err(geo)?;
    let pool = pool_sample.vertices;
    let pool_radius = pool_sample.radii.last().copied().filter(|r| r.is_finite()).unwrap_or(0.0);
    let model_geo: Vec<Vec<f64>> =
        samples.par_iter().map(|&s| model_graph.distances(&[s])).collect::<std::result::Result<_, _>>().map_err(geo)?;
    let scan_geo: Vec<Vec<f64>> =
        pool.par_iter().map(|&s| scan_graph.distances(&[s])).collect::<std::result::Result<_, _>>().map_err(geo)?;
    let model_scale = model.total_area().sqrt();
    // Both meshes in the same units: the model's scale measures both, so a partial scan (less
    // area) is not mistaken for a smaller object.
    let scan_scale = model_scale;
    if !(model_scale > 0.0 && surface.area > 0.0) {
        return Err(invalid("registration: a mesh has zero area"));
    }
    let range = model_geo.iter().flatten().filter(|d| d.is_finite()).fold(0f64, |a, &d| a.max(d)) / model_scale;
    let range = if range > 0.0 { range * 1.05 } else { 1.0 };
    let model_area = model.total_area();
    let (mw, sw) = (weights(model_areas, model_area), weights(surface.areas.clone(), model_area));
    let bins = params.bins;
    let model_desc: Vec<Vec<f32>> =
        model_geo.par_iter().map(|d| cumulative_histogram(d, &mw, model_scale, range, bins)).collect();
    let scan_desc: Vec<Vec<f32>> =
        scan_geo.par_iter().map(|d| cumulative_histogram(d, &sw, scan_scale, range, bins)).collect();
    let boundary = &surface.boundary;
    let compared: Vec<usize> = scan_geo
        .iter()
        .map(|d| {
            let r = boundary.iter().map(|&b| d[b as usize]).fold(f64::INFINITY, f64::min) / scan_scale / range;
            if r.is_finite() { ((r * bins as f64) as usize).clamp(bins.div_ceil(8), bins) } else { bins }
        })
        .collect();

    // Candidates: best descriptor matches, spread out, then the missing label.
    let sep = f64::from(params.candidate_separation) * pool_radius;
    let cands: Vec<Vec<(usize, f32)>> = model_desc
        .par_iter()
        .map(|md| {
            let mut order: Vec<(usize, f32)> =
                scan_desc.iter().enumerate().map(|(j, sd)| (j, emd(md, sd, compared[j]))).collect();
            order.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            let mut chosen: Vec<(usize, f32)> = Vec::with_capacity(nl - 1);
            for &(j, c) in &order {
                if chosen.len() == nl - 1 {
                    break;
                }
                if chosen.iter().all(|&(q, _)| scan_geo[q][pool[j] as usize] >= sep) {
                    chosen.push((j, c));
                }
            }
            for &(j, c) in &order {
                if chosen.len() == nl - 1 {
                    break;
                }
                if !chosen.iter().any(|&(q, _)| q == j) {
                    chosen.push((j, c));
                }
            }
            chosen
        })
        .collect();
    let mut unary = vec![0f32; k * nl];
    let mut positions = vec![[0f32; 4]; k * nl];
    for (i, c) in cands.iter().enumerate() {
        for (l, &(j, cost)) in c.iter().enumerate() {
            unary[i * nl + l] = params.unary_weight * cost;
            let p = scan.vertices[pool[j] as usize];
            positions[i * nl + l] = [p.x, p.y, p.z, 1.0];
        }
        unary[i * nl + nl - 1] = params.missing_cost;
    }

    // Edges: near (deformation) and far (geodesic) potentials, each undirected pair once.
    let scale = (scan_scale / model_scale) as f32;
    let mut edges: Vec<BpEdge> = Vec::new();
    let mut tables: Vec<f32> = Vec::new();
    let mut linked = std::collections::HashSet::new();
    let model_euclid =
        |a: usize, b: usize| model.vertices[samples[a] as usize].distance(model.vertices[samples[b] as usize]);
    for (i, gi) in model_geo.iter().enumerate() {
        let mut by_geo: Vec<usize> = (0..k).filter(|&j| j != i).collect();
        by_geo.sort_by(|&a, &b| gi[samples[a] as usize].total_cmp(&gi[samples[b] as usize]));
        for &j in by_geo.iter().take(params.near) {
            if linked.insert((i.min(j), i.max(j))) {
                let d = model_euclid(i, j) * scale;
                let s = params.sigma_near * d.max(1e-12);
                push_undirected(&mut edges, i as u32, j as u32, d, 1.0 / (s * s), None);
            }
        }
    }
    let mut rng = bel_kernels::philox::Sequence::new(params.seed);
    let s_far = params.sigma_far * scan_scale as f32;
    let w_far = 1.0 / (s_far * s_far);
    for i in 0..k {
        let mut added = 0;
        let mut tries = 0;
        while added < params.far && tries < 20 * params.far.max(1) {
            tries += 1;
            let j = rng.below(k as u64) as usize;
            if j == i || !linked.insert((i.min(j), i.max(j))) {
                continue;
            }
            added += 1;
            let d = model_geo[i][samples[j] as usize] as f32 * scale;
            if !d.is_finite() {
                continue;
            }
            let (ta, tb) = (tables.len() as u32, (tables.len() + nl * nl) as u32);
            let (ci, cj) = (&cands[i], &cands[j]);
            let table = |a: &[(usize, f32)], b: &[(usize, f32)], out: &mut Vec<f32>| {
                for la in 0..nl {
                    for lb in 0..nl {
                        let v = match (a.get(la), b.get(lb)) {
                            (Some(&(p, _)), Some(&(q, _))) if la < nl - 1 && lb < nl - 1 => {
                                scan_geo[p][pool[q] as usize] as f32
                            }
                            _ => 0.0,
                        };
                        out.push(if v.is_finite() { v } else { 1e6 });
                    }
                }
            };
            table(ci, cj, &mut tables);
            table(cj, ci, &mut tables);
            push_undirected(&mut edges, i as u32, j as u32, d, w_far, Some([ta, tb]));
        }
    }
    // A missing label's position has w = 0; candidates short of nl - 1 (tiny pools) are missing too.
    let problem =
        BpProblem::new(k, nl, unary, positions, edges, tables, params.damping, params.missing_pair, params.pair_cap)?;
    let messages = engine.loopy_bp_sweep(&problem, &vec![0f32; problem.message_len()], params.sweeps)?;
    let labelling = problem.decode(&messages)?;
    let energy = problem.energy(&labelling)?;
    let mut decoded: Vec<Option<usize>> = labelling
        .iter()
        .enumerate()
        .map(|(i, &l)| cands[i].get(l as usize).filter(|_| (l as usize) < nl - 1).map(|&(j, _)| j))
        .collect();
    drop_inconsistent(
        &mut decoded,
        &samples,
        &pool,
        &model_geo,
        &scan_geo,
        f64::from(params.consistency) * model_scale,
    );
    let sample_matches: Vec<Option<u32>> = decoded.iter().map(|d| d.map(|j| pool[j])).collect();
    let (correspondence, deformed, completed) =
        densify(model, &surface, &samples, &sample_matches, &model_geo, params)?;
    Ok(Registration {
        correspondence,
        deformed,
        completed,
        samples,
        sample_matches,
        energy,
        bp_iterations: params.sweeps,
        problem,
    })
}

/// Drops the decoded match (a pool index per sample) whose median disagreement between scan
/// and model geodesic distances to the other matches is largest, while it exceeds `tolerance`.
fn drop_inconsistent(
    decoded: &mut [Option<usize>],
    samples: &[u32],
    pool: &[u32],
    model_geo: &[Vec<f64>],
    scan_geo: &[Vec<f64>],
    tolerance: f64,
) {
    loop {
        let matched: Vec<(usize, usize)> = decoded.iter().enumerate().filter_map(|(i, d)| d.map(|j| (i, j))).collect();
        if matched.len() < 4 {
            return;
        }
        let worst = matched
            .par_iter()
            .map(|&(i, p)| {
                let mut dev: Vec<f64> = matched
                    .iter()
                    .filter(|&&(j, _)| j != i)
                    .map(|&(j, q)| (scan_geo[p][pool[q] as usize] - model_geo[i][samples[j] as usize]).abs())
                    .map(|d| if d.is_finite() { d } else { f64::INFINITY })
                    .collect();
                let mid = dev.len() / 2;
                dev.select_nth_unstable_by(mid, f64::total_cmp);
                (dev[mid], i)
            })
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        match worst {
            Some((dev, i)) if dev > tolerance => decoded[i] = None,
            _ => return,
        }
    }
}

/// A rigid fit, refitted once without the worst quarter so a few wrong matches do not tilt it.
fn trimmed_fit(pairs: &[(Vec3, Vec3)]) -> Result<Rigid> {
    let fit = rigid_fit(pairs)?;
    let res: Vec<f32> = pairs.iter().map(|p| (fit.apply(p.0) - p.1).length()).collect();
    let mut sorted = res.clone();
    sorted.sort_by(f32::total_cmp);
    let cut = sorted[(sorted.len() * 3 / 4).min(sorted.len() - 1)];
    let kept: Vec<(Vec3, Vec3)> = pairs.iter().zip(&res).filter(|(_, r)| **r <= cut).map(|(p, _)| *p).collect();
    if kept.len() >= 3 { rigid_fit(&kept) } else { Ok(fit) }
}

/// Local motions, blending, nearest scan vertex and the missing surface (steps 6 and 7).
fn densify(
    model: &TriMesh,
    surface: &Scan,
    samples: &[u32],
    matches: &[Option<u32>],
    model_geo: &[Vec<f64>],
    params: &CorrelatedParams,
) -> Result<(Vec<Option<u32>>, TriMesh, TriMesh)> {
    let scan = surface.mesh;
    let pairs: Vec<(usize, Vec3, Vec3)> = matches
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.map(|v| (i, model.vertices[samples[i] as usize], scan.vertices[v as usize])))
        .collect();
    if pairs.len() < 3 {
        return Err(invalid(format!("registration: only {} samples found a match in the scan", pairs.len())));
    }
    // Each matched sample's motion: a rigid fit to its nearest matched samples, and the residual
    // that takes the sample exactly onto its match.
    let motions: Vec<(Rigid, Vec3)> = pairs
        .par_iter()
        .map(|&(i, m, s)| {
            let mut near: Vec<&(usize, Vec3, Vec3)> = pairs.iter().collect();
            near.sort_by(|a, b| model_geo[i][samples[a.0] as usize].total_cmp(&model_geo[i][samples[b.0] as usize]));
            let local: Vec<(Vec3, Vec3)> = near.iter().take(params.local).map(|p| (p.1, p.2)).collect();
            let fit = trimmed_fit(&local)?;
            Ok((fit, s - fit.apply(m)))
        })
        .collect::<Result<_>>()?;
    let moved: Vec<Vec3> = (0..model.vertices.len())
        .into_par_iter()
        .map(|v| {
            let mut near: Vec<(f64, usize)> = pairs.iter().enumerate().map(|(k, p)| (model_geo[p.0][v], k)).collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut sum = Vec3::ZERO;
            let mut wsum = 0f32;
            for &(d, k) in near.iter().take(params.blend) {
                let w = 1.0 / (d as f32).max(1e-6);
                let w = if w.is_finite() { w } else { 0.0 };
                let (fit, residual) = motions[k];
                sum += w * (fit.apply(model.vertices[v]) + residual);
                wsum += w;
            }
            if wsum > 0.0 { sum / wsum } else { motions[near[0].1].0.apply(model.vertices[v]) }
        })
        .collect();
    let hits = surface.nearest_vertices(&moved)?;
    let far = params.fill_distance * model.total_area().sqrt() as f32;
    let correspondence: Vec<Option<u32>> = hits
        .par_iter()
        .enumerate()
        .map(|(v, &(vertex, dist))| {
            let nearest_sample =
                (0..samples.len()).min_by(|&a, &b| model_geo[a][v].total_cmp(&model_geo[b][v])).unwrap_or(0);
            if matches[nearest_sample].is_none() && dist > far { None } else { Some(vertex) }
        })
        .collect();
    let completed = complete(scan, model, &moved, &correspondence);
    Ok((correspondence, TriMesh { vertices: moved, faces: model.faces.clone() }, completed))
}

/// The scan plus the missing model vertices at `moved` and the model faces touching them, their
/// present corners replaced by their scan vertices (faces that collapse are dropped).
fn complete(scan: &TriMesh, model: &TriMesh, moved: &[Vec3], correspondence: &[Option<u32>]) -> TriMesh {
    let mut vertices = scan.vertices.clone();
    let index: Vec<u32> = correspondence
        .iter()
        .zip(moved)
        .map(|(c, &p)| {
            c.unwrap_or_else(|| {
                vertices.push(p);
                (vertices.len() - 1) as u32
            })
        })
        .collect();
    let mut faces = scan.faces.clone();
    for f in &model.faces {
        if f.iter().any(|&v| correspondence[v as usize].is_none()) {
            let g = f.map(|v| index[v as usize]);
            if g[0] != g[1] && g[1] != g[2] && g[0] != g[2] {
                faces.push(g);
            }
        }
    }
    TriMesh { vertices, faces }
}

/// A rotation and translation `x -> r x + t`.
#[derive(Clone, Copy, Debug)]
struct Rigid {
    r: glam::Mat3,
    t: Vec3,
}

impl Rigid {
    fn apply(&self, p: Vec3) -> Vec3 {
        self.r * p + self.t
    }
}

/// Least-squares rotation and translation taking the first points onto the second
/// ([`bel_geometry::procrustes::fit_rigid`], the fit rigid CPD uses too).
fn rigid_fit(pairs: &[(Vec3, Vec3)]) -> Result<Rigid> {
    let p: Vec<([f64; 3], [f64; 3])> =
        pairs.iter().map(|(a, b)| (a.as_dvec3().to_array(), b.as_dvec3().to_array())).collect();
    let (r, t) = bel_geometry::procrustes::fit_rigid(&p).map_err(geo)?;
    // `r` is row-major; glam builds from columns.
    let r = glam::DMat3::from_cols_array_2d(&r).transpose();
    Ok(Rigid { r: r.as_mat3(), t: glam::DVec3::from_array(t).as_vec3() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rigid_fit_recovers_a_rotation() {
        let r = glam::Mat3::from_quat(glam::Quat::from_euler(glam::EulerRot::XYZ, 2.0, -0.7, 1.3));
        let t = Vec3::new(1.0, -2.0, 0.5);
        let pts = [Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(1.0, 2.0, 3.0), Vec3::new(-1.0, 0.5, 0.2)];
        let pairs: Vec<(Vec3, Vec3)> = pts.iter().map(|&p| (p, r * p + t)).collect();
        let fit = rigid_fit(&pairs).unwrap();
        for (a, b) in pairs {
            assert!((fit.apply(a) - b).length() < 1e-4);
        }
    }
}
