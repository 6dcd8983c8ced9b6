//! The thin junction tree filter (Paskin, "Thin junction tree filters for simultaneous
//! localization and mapping", IJCAI 2003): the SLAM Gaussian over the pose and every landmark held
//! as a junction tree whose clusters hold at most `width` variables, so that an update costs
//! O(width^3) whatever the size of the map.
//!
//! Representation: each cluster holds its marginal in moment form (mean and covariance), the
//! separators are the intersections of neighbouring clusters, and the joint is the tree's
//! product of cluster marginals over separator marginals. Moment form rather than Paskin's
//! information form because the pose starts known exactly (an infinite information) and one
//! odometry step's noise has rank 2; the operations are the same:
//! - **motion** moves the pose inside the one cluster holding it (the pose is first contracted
//!   or merged into that cluster, see [`ThinTree::collapse`]);
//! - **measurement** of a landmark not sharing a cluster with the pose first adds the pose to
//!   every cluster on the path between them (exact: given the separators, the pose is
//!   independent of what lies beyond), then runs the Kalman update inside the landmark's cluster;
//! - **new landmark** joins the pose's cluster;
//! - **thinning** keeps clusters at `width` variables by variable contraction: removing a
//!   variable from a cluster at the edge of its subtree, or splitting it off with the variables
//!   it depends on most, is the maximum-likelihood projection onto the thinner tree, and its KL
//!   divergence is a conditional mutual information; the cheapest one is taken each time;
//! - **lazy propagation**: updates change one cluster, and messages go only along the path to
//!   the next cluster asked for (`stale` marks which clusters lack their neighbour's news), so a
//!   local update costs what its path costs, not what the map does.
//!
//! With an unbounded width nothing is ever thinned and the tree is one cluster: the EKF. Data
//! association and map management are [`super::gaussian`]'s, shared with the EKF.

pub mod linalg;

use bel_kernels::slam_model::{Sym2, wrap};

use super::filter::{LandmarkEstimate, Setup};
use super::gaussian::{EkfConfig, GaussianMap, GaussianSlam};
use super::joint;
use crate::runtime::{Result, invalid};
use linalg::{mul, mutual_information, pick, pinv, transpose};

/// The thin junction tree filter: Gaussian SLAM on a [`ThinTree`].
pub type Tjtf = GaussianSlam<ThinTree>;

impl Tjtf {
    /// Starts at `setup.start_pose` (known exactly) with clusters of at most `width` variables
    /// (the pose counts one, each landmark one; at least 3).
    pub fn new(setup: Setup, cfg: EkfConfig, width: usize) -> Result<Tjtf> {
        Ok(GaussianSlam::with_map(setup, cfg, ThinTree::new(setup.start_pose, width)?))
    }

    /// The joint Gaussian the tree stands for (pose, then the landmarks in order), as the EKF's
    /// [`super::ekf::Ekf::joint`]: the two compare by [`linalg::kl_divergence`].
    pub fn joint(&self) -> (Vec<f64>, Vec<f64>) {
        self.map.dense_joint()
    }
}

type Var = usize;
/// Robot `r`'s pose is variable `r`; landmarks are numbered from `MAX_ROBOTS` in the order
/// they are added, so in every cluster the poses come first.
pub const MAX_ROBOTS: usize = 16;

fn is_pose(v: Var) -> bool {
    v < MAX_ROBOTS
}

fn dim(v: Var) -> usize {
    if is_pose(v) { 3 } else { 2 }
}

/// The positions of the headings among the scalar rows of `vars` (ascending): each pose's
/// third entry. Headings are angles, so differences of them are wrapped.
fn heading_rows(vars: &[Var]) -> Vec<usize> {
    vars.iter().take_while(|&&v| is_pose(v)).enumerate().map(|(k, _)| 3 * k + 2).collect()
}

#[derive(Clone, Debug)]
struct Cluster {
    /// Ascending, so the poses come first where present and two clusters list their common
    /// variables in the same order.
    vars: Vec<Var>,
    mean: Vec<f64>,
    /// Row-major, `mean.len()` square.
    cov: Vec<f64>,
    nbrs: Vec<usize>,
    /// Lacks information that its neighbour towards the last updated cluster has.
    stale: bool,
}

impl Cluster {
    fn n(&self) -> usize {
        self.mean.len()
    }

    fn offset(&self, v: Var) -> Option<usize> {
        let k = self.vars.binary_search(&v).ok()?;
        Some(self.vars[..k].iter().map(|&u| dim(u)).sum())
    }

    /// The scalar rows of `vars` (each must be in the cluster).
    fn rows(&self, vars: &[Var]) -> Vec<usize> {
        vars.iter()
            .flat_map(|&v| {
                let o = self.offset(v).expect("variable of the cluster");
                o..o + dim(v)
            })
            .collect()
    }

    fn common(&self, other: &Cluster) -> Vec<Var> {
        self.vars.iter().copied().filter(|v| other.vars.binary_search(v).is_ok()).collect()
    }

    /// A cluster over `vars` (ascending) from rows of a mean and covariance given in `from`'s
    /// variable order.
    fn from_parts(vars: Vec<Var>, order: &[Var], mean: &[f64], cov: &[f64]) -> Cluster {
        let n = mean.len();
        let offsets: Vec<usize> = order.iter().scan(0, |o, &v| Some(std::mem::replace(o, *o + dim(v)))).collect();
        let rows: Vec<usize> = vars
            .iter()
            .flat_map(|v| {
                let o = offsets[order.iter().position(|u| u == v).expect("variable given")];
                o..o + dim(*v)
            })
            .collect();
        Cluster {
            vars,
            mean: rows.iter().map(|&i| mean[i]).collect(),
            cov: pick(cov, n, &rows, &rows),
            nbrs: Vec::new(),
            stale: false,
        }
    }

    /// The regression coefficients of scalar rows `rows` on scalar rows `given` under this
    /// marginal: Cov(rows, given) Cov(given)^+ (`rows.len()` x `given.len()`).
    fn regression(&self, rows: &[usize], given: &[usize]) -> Vec<f64> {
        let (n, d) = (self.n(), given.len());
        mul(&pick(&self.cov, n, rows, given), &pinv(&pick(&self.cov, n, given, given), d), rows.len(), d, d)
    }

    fn without(&self, v: Var) -> Cluster {
        let vars: Vec<Var> = self.vars.iter().copied().filter(|&u| u != v).collect();
        let mut c = Cluster::from_parts(vars, &self.vars, &self.mean, &self.cov);
        (c.nbrs, c.stale) = (self.nbrs.clone(), self.stale);
        c
    }
}

/// A junction tree of cluster marginals over the pose and the landmarks.
#[derive(Clone, Debug)]
pub struct ThinTree {
    width: usize,
    /// Slots; `None` once merged away.
    clusters: Vec<Option<Cluster>>,
    /// Where the last message or update was: every cluster's information is contained in its
    /// neighbour's towards it.
    root: usize,
    /// Per robot, the cluster its pose is kept in between scans.
    homes: Vec<usize>,
    /// The robot (and its pose's variable) that moves and observes.
    active: Var,
    /// Landmark index -> variable.
    landmarks: Vec<Var>,
    /// Variable -> the clusters holding it (a subtree).
    holders: Vec<Vec<usize>>,
    /// Variable -> its mean as last read from a current cluster.
    hints: Vec<[f64; 2]>,
    /// Clusters that grew since the last thinning (new landmarks, the pose's extensions, merges).
    grown: Vec<usize>,
    /// Sum of the KL divergences of every thinning so far.
    kl: f64,
}

impl ThinTree {
    /// The pose `pose`, known exactly, and no landmarks.
    pub fn new(pose: [f64; 3], width: usize) -> Result<ThinTree> {
        if width < 3 {
            return Err(invalid(format!("the thin junction tree filter needs a width of at least 3, got {width}")));
        }
        let c = Cluster { vars: vec![0], mean: pose.to_vec(), cov: vec![0.0; 9], nbrs: Vec::new(), stale: false };
        let mut holders = vec![Vec::new(); MAX_ROBOTS];
        holders[0].push(0);
        Ok(ThinTree {
            width,
            clusters: vec![Some(c)],
            root: 0,
            homes: vec![0],
            active: 0,
            landmarks: Vec::new(),
            holders,
            hints: vec![[0.0; 2]; MAX_ROBOTS],
            grown: Vec::new(),
            kl: 0.0,
        })
    }

    /// The total KL divergence the thinnings so far cost (each measured on its cluster).
    pub fn thinning_kl(&self) -> f64 {
        self.kl
    }

    /// Sizes (in variables) of the live clusters.
    pub fn cluster_sizes(&self) -> Vec<usize> {
        self.clusters.iter().flatten().map(|c| c.vars.len()).collect()
    }

    fn c(&self, i: usize) -> &Cluster {
        self.clusters[i].as_ref().expect("live cluster")
    }

    fn cm(&mut self, i: usize) -> &mut Cluster {
        self.clusters[i].as_mut().expect("live cluster")
    }

    /// Clusters from `from` to the nearest cluster `goal` accepts, inclusive (breadth first).
    /// The search visits only the clusters nearer than the goal, which the robot's locality
    /// keeps few, so its cost does not grow with the map.
    fn path_to(&self, from: usize, goal: impl Fn(usize) -> bool) -> Vec<usize> {
        let mut parent = std::collections::HashMap::from([(from, from)]);
        let mut queue = std::collections::VecDeque::from([from]);
        while let Some(i) = queue.pop_front() {
            if goal(i) {
                let mut path = vec![i];
                while *path.last().expect("non-empty") != from {
                    path.push(parent[path.last().expect("non-empty")]);
                }
                path.reverse();
                return path;
            }
            for &n in &self.c(i).nbrs {
                parent.entry(n).or_insert_with(|| {
                    queue.push_back(n);
                    i
                });
            }
        }
        panic!("the junction tree is connected and every variable has a holder")
    }

    fn holds(&self, i: usize, v: Var) -> bool {
        self.c(i).vars.binary_search(&v).is_ok()
    }

    fn mark_neighbours_stale(&mut self, i: usize, except: usize) {
        for n in self.c(i).nbrs.clone() {
            if n != except {
                self.cm(n).stale = true;
            }
        }
    }

    fn refresh_hints(&mut self, i: usize) {
        let c = self.c(i);
        let mut updates = Vec::new();
        for &v in &c.vars {
            if !is_pose(v) {
                let o = c.offset(v).expect("own variable");
                updates.push((v, [c.mean[o], c.mean[o + 1]]));
            }
        }
        for (v, m) in updates {
            self.hints[v] = m;
        }
    }

    /// Sends `from`'s marginal on the separator into `to`: `to`'s conditional of the rest given
    /// the separator is kept, its separator marginal replaced (the moment form of HUGIN's
    /// absorption when `to`'s information is contained in `from`'s).
    fn pass(&mut self, from: usize, to: usize) {
        let sep = self.c(from).common(self.c(to));
        let c = self.c(to);
        if !sep.is_empty() {
            let f = self.c(from);
            let (fs, nf) = (f.rows(&sep), f.n());
            let mu_new: Vec<f64> = fs.iter().map(|&i| f.mean[i]).collect();
            let sig_new = pick(&f.cov, nf, &fs, &fs);
            let n = c.n();
            let s = c.rows(&sep);
            let r: Vec<usize> = (0..n).filter(|i| !s.contains(i)).collect();
            let (ds, dr) = (s.len(), r.len());
            let b = c.regression(&r, &s);
            let bt = transpose(&b, ds, dr);
            let cond: Vec<f64> = {
                let red = mul(&b, &pick(&c.cov, n, &s, &r), dr, ds, dr);
                pick(&c.cov, n, &r, &r).iter().zip(&red).map(|(x, y)| x - y).collect()
            };
            let headings = heading_rows(&sep);
            let delta: Vec<f64> = (0..ds)
                .map(|k| {
                    let d = mu_new[k] - c.mean[s[k]];
                    if headings.contains(&k) { wrap(d) } else { d }
                })
                .collect();
            let shift = mul(&b, &delta, dr, ds, 1);
            let rs = mul(&b, &sig_new, dr, ds, ds);
            let rr = mul(&rs, &bt, dr, ds, dr);
            let mut mean = c.mean.clone();
            let mut cov = c.cov.clone();
            for (k, &i) in s.iter().enumerate() {
                mean[i] = mu_new[k];
                for (l, &j) in s.iter().enumerate() {
                    cov[i * n + j] = sig_new[k * ds + l];
                }
            }
            for (k, &i) in r.iter().enumerate() {
                mean[i] += shift[k];
                for (l, &j) in s.iter().enumerate() {
                    cov[i * n + j] = rs[k * ds + l];
                    cov[j * n + i] = rs[k * ds + l];
                }
                for (l, &j) in r.iter().enumerate() {
                    cov[i * n + j] = cond[k * dr + l] + rr[k * dr + l];
                }
            }
            // Rounding makes the regression's blocks asymmetric by an ulp, and repeated passes
            // amplify an asymmetric part until the covariance is no longer one.
            linalg::symmetrize(&mut cov, n);
            for t in heading_rows(&c.vars).into_iter().filter(|t| r.contains(t)) {
                mean[t] = wrap(mean[t]);
            }
            let c = self.cm(to);
            (c.mean, c.cov) = (mean, cov);
            self.mark_neighbours_stale(to, from);
            self.refresh_hints(to);
        }
        self.cm(to).stale = false;
    }

    /// Makes cluster `to` current: messages along the path from the root, where needed.
    fn sync(&mut self, to: usize) {
        if to != self.root {
            let path = self.path_to(self.root, |i| i == to);
            for w in path.windows(2) {
                if self.c(w[1]).stale {
                    self.pass(w[0], w[1]);
                }
            }
            self.root = to;
        }
    }

    /// Every cluster current (for reading all marginals at once).
    fn distribute(&mut self) {
        let mut stack = vec![(self.root, usize::MAX)];
        while let Some((i, parent)) = stack.pop() {
            for n in self.c(i).nbrs.clone() {
                if n != parent {
                    if self.c(n).stale {
                        self.pass(i, n);
                    }
                    stack.push((n, i));
                }
            }
        }
    }

    /// The path from the active pose's nearest holder to `v`'s nearest holder, every cluster on
    /// it current.
    fn pose_path(&mut self, v: Var) -> Vec<usize> {
        let pose = self.active;
        let start = self.path_to(self.root, |i| self.holds(i, pose));
        let start = *start.last().expect("non-empty");
        self.sync(start);
        let path = self.path_to(start, |i| self.holds(i, v));
        self.sync(*path.last().expect("non-empty"));
        // The last cluster on the path that holds the pose, so no interior cluster does.
        let from = path.iter().rposition(|&i| self.holds(i, pose)).expect("the path starts at a pose holder");
        path[from..].to_vec()
    }

    /// Cov(S_next, pose) carried along `path` (current clusters, the pose in the first only):
    /// by the tree's conditional independences, each step is a regression on its separator.
    fn cross_along(&self, path: &[usize]) -> (Vec<Var>, Vec<f64>) {
        let first = self.c(path[0]);
        let mut sep: Vec<Var> = Vec::new();
        let mut cross: Vec<f64> = Vec::new();
        for (k, w) in path.windows(2).enumerate() {
            let (a, b) = (self.c(w[0]), self.c(w[1]));
            let next = a.common(b);
            let rows_next = a.rows(&next);
            cross = if k == 0 {
                let p = first.rows(&[self.active]);
                pick(&first.cov, first.n(), &rows_next, &p)
            } else if sep.is_empty() || next.is_empty() {
                vec![0.0; rows_next.len() * 3]
            } else {
                let rs = a.rows(&sep);
                mul(&a.regression(&rows_next, &rs), &cross, rows_next.len(), rs.len(), 3)
            };
            sep = next;
        }
        (sep, cross)
    }

    /// The covariance of variable `v` (in the last cluster of `path`) with the pose.
    fn pose_cross(&self, path: &[usize], v: Var) -> Vec<f64> {
        let last = self.c(*path.last().expect("non-empty"));
        if path.len() == 1 {
            return pick(&last.cov, last.n(), &last.rows(&[v]), &last.rows(&[self.active]));
        }
        let (sep, cross) = self.cross_along(path);
        if sep.is_empty() {
            return vec![0.0; dim(v) * 3];
        }
        let (rs, rv) = (last.rows(&sep), last.rows(&[v]));
        mul(&last.regression(&rv, &rs), &cross, rv.len(), rs.len(), 3)
    }

    /// Adds the active pose to every cluster of `path` after the first (the regression of the
    /// pose on each separator, exact given the tree's independences); returns the last.
    fn extend_pose(&mut self, path: &[usize]) -> usize {
        let pose = self.active;
        for w in path.windows(2) {
            let (a, b) = (self.c(w[0]), self.c(w[1]));
            let sep = a.common(b);
            let pa = a.rows(&[pose]);
            let pose_mean: Vec<f64> = pa.iter().map(|&i| a.mean[i]).collect();
            let pose_cov = pick(&a.cov, a.n(), &pa, &pa);
            let nb = b.n();
            // Cov(pose, b) = Cov(pose, S) Cov(S)^+ Cov(S, b).
            let cross_pb = if sep.is_empty() {
                vec![0.0; 3 * nb]
            } else {
                let sa = a.rows(&sep);
                let sb = b.rows(&sep);
                let ds = sa.len();
                let ps = pick(&a.cov, a.n(), &pa, &sa);
                let all: Vec<usize> = (0..nb).collect();
                let g = mul(&ps, &pinv(&pick(&b.cov, nb, &sb, &sb), ds), 3, ds, ds);
                mul(&g, &pick(&b.cov, nb, &sb, &all), 3, ds, nb)
            };
            // Built in the order (pose, b's variables), then sorted (a no-op with one robot).
            let mut order = b.vars.clone();
            order.insert(0, pose);
            let n = nb + 3;
            let mut mean = pose_mean.clone();
            mean.extend_from_slice(&b.mean);
            let mut cov = vec![0.0; n * n];
            for i in 0..3 {
                for j in 0..3 {
                    cov[i * n + j] = pose_cov[i * 3 + j];
                }
                for j in 0..nb {
                    cov[i * n + 3 + j] = cross_pb[i * nb + j];
                    cov[(3 + j) * n + i] = cross_pb[i * nb + j];
                }
            }
            for i in 0..nb {
                for j in 0..nb {
                    cov[(3 + i) * n + 3 + j] = b.cov[i * nb + j];
                }
            }
            let mut vars = order.clone();
            vars.sort_unstable();
            let sorted = Cluster::from_parts(vars, &order, &mean, &cov);
            let c = self.cm(w[1]);
            (c.vars, c.mean, c.cov) = (sorted.vars, sorted.mean, sorted.cov);
            self.holders[pose].push(w[1]);
            self.grown.push(w[1]);
        }
        *path.last().expect("non-empty")
    }

    /// Merges the neighbours `a` into `b` exactly: p(a ∪ b) = p(b) p(a \ S | S).
    fn merge(&mut self, a: usize, b: usize) {
        self.sync(b);
        self.sync(a);
        self.sync(b);
        let (ca, cb) = (self.c(a), self.c(b));
        let sep = ca.common(cb);
        let only_a: Vec<Var> = ca.vars.iter().copied().filter(|v| !sep.contains(v)).collect();
        let only_b: Vec<Var> = cb.vars.iter().copied().filter(|v| !sep.contains(v)).collect();
        let (ra, sa) = (ca.rows(&only_a), ca.rows(&sep));
        let (rb, sb) = (cb.rows(&only_b), cb.rows(&sep));
        let cross = if sep.is_empty() {
            vec![0.0; ra.len() * rb.len()]
        } else {
            let ds = sa.len();
            let g =
                mul(&pick(&ca.cov, ca.n(), &ra, &sa), &pinv(&pick(&cb.cov, cb.n(), &sb, &sb), ds), ra.len(), ds, ds);
            mul(&g, &pick(&cb.cov, cb.n(), &sb, &rb), ra.len(), ds, rb.len())
        };
        // The joint in the order (b's variables, a's own), then sorted into a cluster.
        let order: Vec<Var> = cb.vars.iter().chain(&only_a).copied().collect();
        let (nb, na) = (cb.n(), ra.len());
        let n = nb + na;
        let mut mean = cb.mean.clone();
        mean.extend(ra.iter().map(|&i| ca.mean[i]));
        let mut cov = vec![0.0; n * n];
        for i in 0..nb {
            cov[i * n..i * n + nb].copy_from_slice(&cb.cov[i * nb..(i + 1) * nb]);
        }
        let ra_aa = pick(&ca.cov, ca.n(), &ra, &ra);
        // Cov(a's own, b's rows): through the separator for b's own rows, read from a for S.
        for (k, _) in ra.iter().enumerate() {
            for (j, _) in (0..nb).enumerate() {
                let v = if let Some(l) = sb.iter().position(|&x| x == j) {
                    ca.cov[ra[k] * ca.n() + sa[l]]
                } else {
                    cross[k * rb.len() + rb.iter().position(|&x| x == j).expect("b's own row")]
                };
                cov[(nb + k) * n + j] = v;
                cov[j * n + nb + k] = v;
            }
            for l in 0..na {
                cov[(nb + k) * n + nb + l] = ra_aa[k * na + l];
            }
        }
        let mut vars = order.clone();
        vars.sort_unstable();
        let mut merged = Cluster::from_parts(vars, &order, &mean, &cov);
        let mut nbrs: Vec<usize> = cb.nbrs.iter().chain(&ca.nbrs).copied().filter(|&x| x != a && x != b).collect();
        nbrs.dedup();
        merged.nbrs = nbrs.clone();
        for x in nbrs {
            for y in &mut self.cm(x).nbrs {
                if *y == a {
                    *y = b;
                }
            }
            self.cm(x).nbrs.dedup();
        }
        for &v in &merged.vars {
            self.holders[v].retain(|&x| x != a);
            if !self.holders[v].contains(&b) {
                self.holders[v].push(b);
            }
        }
        self.clusters[b] = Some(merged);
        self.clusters[a] = None;
        self.grown.push(b);
        self.rehome(a, b);
        self.root = b;
    }

    /// Removes `v` from `l`, a cluster at the edge of `v`'s subtree (marginalisation of `l`'s
    /// marginal; the projection that makes `v` independent of `l`'s other variables given the
    /// separator). Returns its KL cost.
    fn contract(&mut self, v: Var, l: usize) -> f64 {
        // Both sides current first: what `l` knows of `v` must reach the neighbour that keeps it.
        self.sync(l);
        if let Some(&nb) = self.c(l).nbrs.iter().find(|&&n| self.holds(n, v)) {
            self.sync(nb);
            self.sync(l);
        }
        let cost = self.contraction_cost(v, l);
        let c = self.c(l).without(v);
        self.clusters[l] = Some(c);
        self.holders[v].retain(|&x| x != l);
        self.kl += cost;
        self.absorb(l);
        cost
    }

    fn contraction_cost(&self, v: Var, l: usize) -> f64 {
        let c = self.c(l);
        let Some(&nb) = c.nbrs.iter().find(|&&n| self.holds(n, v)) else { return f64::INFINITY };
        let sep: Vec<Var> = c.common(self.c(nb)).into_iter().filter(|&u| u != v).collect();
        let rest: Vec<Var> = c.vars.iter().copied().filter(|u| *u != v && !sep.contains(u)).collect();
        mutual_information(&c.cov, c.n(), &c.rows(&[v]), &c.rows(&rest), &c.rows(&sep))
    }

    /// The partners `v` keeps when split off `c`: the `required` variables (the separators of
    /// the neighbours that also hold `v`, which move to the new cluster with it) and then, up to
    /// `size`, those `v` depends on most, greedily by conditional mutual information. Returns
    /// them and the split's KL cost, I(v; the rest of c | partners).
    fn split_partners(&self, c: &Cluster, v: Var, required: Vec<Var>, size: usize) -> (Vec<Var>, f64) {
        let rv = c.rows(&[v]);
        let mut chosen = required;
        // Not the active pose: it is contracted back into its home cluster at the next odometry
        // step. (Another robot's pose may go: it is collapsed when that robot moves next.)
        let others: Vec<Var> = c.vars.iter().copied().filter(|&u| u != v && u != self.active).collect();
        while chosen.len() < size {
            let best = others
                .iter()
                .filter(|u| !chosen.contains(u))
                .map(|&u| (u, mutual_information(&c.cov, c.n(), &rv, &c.rows(&[u]), &c.rows(&chosen))))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((u, _)) => chosen.push(u),
                None => break,
            }
        }
        chosen.sort_unstable();
        let rest: Vec<Var> = c.vars.iter().copied().filter(|u| *u != v && !chosen.contains(u)).collect();
        let cost = mutual_information(&c.cov, c.n(), &rv, &c.rows(&rest), &c.rows(&chosen));
        (chosen, cost)
    }

    /// Thins cluster `i` to the width, each time by the cheapest of: contracting a variable
    /// that exactly one neighbour also holds, or splitting a variable off into a new cluster
    /// with its partners, the neighbours that hold it moving to the new cluster (so its
    /// subtree stays connected; a variable held by several neighbours can leave a hub this way).
    fn thin(&mut self, i: usize) -> Result<()> {
        let partners = (self.width / 2).max(1);
        while self.clusters[i].is_some() && self.c(i).vars.len() > self.width {
            self.sync(i);
            let c = self.c(i);
            let mut best: Option<(f64, Var, Option<Vec<Var>>)> = None;
            for &v in &c.vars {
                if v == self.active {
                    continue;
                }
                let sharing: Vec<usize> = c.nbrs.iter().copied().filter(|&n| self.holds(n, v)).collect();
                let mut required: Vec<Var> =
                    sharing.iter().flat_map(|&n| c.common(self.c(n))).filter(|&u| u != v).collect();
                required.sort_unstable();
                required.dedup();
                let mut options = Vec::new();
                if sharing.len() == 1 {
                    options.push((self.contraction_cost(v, i), v, None));
                }
                if required.len() < self.width && !required.contains(&self.active) {
                    let (b, cost) = self.split_partners(c, v, required, partners);
                    options.push((cost, v, Some(b)));
                }
                for option in options {
                    if best.as_ref().is_none_or(|b| option.0 < b.0) {
                        best = Some(option);
                    }
                }
            }
            let Some((cost, v, split)) = best else {
                return Err(invalid(format!(
                    "thin junction tree: no variable of a cluster of {} can leave it within the width {}",
                    self.c(i).vars.len(),
                    self.width
                )));
            };
            match split {
                None => {
                    self.contract(v, i);
                }
                Some(partners) => {
                    let c = self.c(i);
                    let moving: Vec<usize> = c.nbrs.iter().copied().filter(|&n| self.holds(n, v)).collect();
                    let mut vars = partners.clone();
                    vars.push(v);
                    vars.sort_unstable();
                    let mut leaf = Cluster::from_parts(vars, &c.vars, &c.mean, &c.cov);
                    let at = self.clusters.len();
                    leaf.nbrs = std::iter::once(i).chain(moving.iter().copied()).collect();
                    self.clusters.push(Some(leaf));
                    let mut smaller = self.c(i).without(v);
                    smaller.nbrs.retain(|n| !moving.contains(n));
                    smaller.nbrs.push(at);
                    self.clusters[i] = Some(smaller);
                    for &n in &moving {
                        for y in &mut self.cm(n).nbrs {
                            if *y == i {
                                *y = at;
                            }
                        }
                    }
                    for &u in partners.iter().chain([&v]) {
                        self.holders[u].retain(|&x| x != i || u != v);
                        self.holders[u].push(at);
                    }
                    self.kl += cost;
                }
            }
        }
        Ok(())
    }

    /// Folds cluster `i` into a neighbour holding all its variables, if there is one (exact).
    fn absorb(&mut self, i: usize) {
        let c = self.c(i);
        let Some(&into) = c.nbrs.iter().find(|&&n| c.vars.iter().all(|&v| self.holds(n, v))) else { return };
        self.sync(into);
        self.sync(i);
        self.sync(into);
        let c = self.clusters[i].take().expect("live cluster");
        for &x in &c.nbrs {
            if x == into {
                continue;
            }
            for y in &mut self.cm(x).nbrs {
                if *y == i {
                    *y = into;
                }
            }
            self.cm(into).nbrs.push(x);
        }
        self.cm(into).nbrs.retain(|&x| x != i);
        for &v in &c.vars {
            self.holders[v].retain(|&x| x != i);
        }
        self.rehome(i, into);
        if self.root == i {
            self.root = into;
        }
    }

    /// Leaves `v` in `keep` only (or in one cluster if `keep` does not hold it): a leaf of
    /// `v`'s subtree is merged into its neighbour when the union fits the width, else `v` is
    /// contracted from it.
    fn collapse(&mut self, v: Var, keep: usize) {
        while self.holders[v].len() > 1 {
            let leaf = self.holders[v]
                .iter()
                .copied()
                .find(|&l| l != keep && self.c(l).nbrs.iter().filter(|&&n| self.holds(n, v)).count() == 1);
            let Some(l) = leaf else { break };
            let nb =
                *self.c(l).nbrs.iter().find(|&&n| self.holds(n, v)).expect("a leaf has one neighbour in the subtree");
            let union = self.c(l).vars.iter().chain(&self.c(nb).vars).collect::<std::collections::BTreeSet<_>>().len();
            if union <= self.width {
                self.merge(l, nb);
            } else {
                self.contract(v, l);
            }
        }
    }

    /// Points the robots kept in cluster `from` (gone) to `to`.
    fn rehome(&mut self, from: usize, to: usize) {
        for h in self.homes.iter_mut().filter(|h| **h == from) {
            *h = to;
        }
    }

    /// The active robot's home, made a holder of its pose if it no longer is one.
    fn active_home(&mut self) -> usize {
        let (pose, home) = (self.active, self.homes[self.active]);
        let home = if self.holds(home, pose) { home } else { self.holders[pose][0] };
        self.homes[pose] = home;
        home
    }

    /// The joint of every variable as one Gaussian (every cluster merged, exact), in variable
    /// order: for tests and for measuring the thinning's divergence from an exact filter.
    pub fn dense_joint(&self) -> (Vec<f64>, Vec<f64>) {
        let mut t = self.clone();
        t.width = usize::MAX;
        while t.clusters.iter().flatten().count() > 1 {
            let a = (0..t.clusters.len())
                .find(|&i| t.clusters[i].as_ref().is_some_and(|c| !c.nbrs.is_empty()))
                .expect("connected");
            let b = t.c(a).nbrs[0];
            t.merge(a, b);
        }
        let c = t.clusters.iter().flatten().next().expect("one cluster");
        (c.mean.clone(), c.cov.clone())
    }

    /// Whether neighbouring clusters agree on their separators within `tol` once every message
    /// has been passed, and every cluster covariance is positive semi-definite within `tol`.
    pub fn is_calibrated(&self, tol: f64) -> bool {
        let mut t = self.clone();
        t.distribute();
        t.clusters.iter().flatten().all(|c| {
            linalg::min_eigenvalue(&c.cov, c.n()) > -tol
                && c.nbrs.iter().all(|&n| {
                    let d = t.c(n);
                    let sep = c.common(d);
                    let (rc, rd) = (c.rows(&sep), d.rows(&sep));
                    let close = |x: f64, y: f64| (x - y).abs() <= tol * (1.0 + y.abs());
                    rc.iter().zip(&rd).all(|(&a, &b)| close(c.mean[a], d.mean[b]))
                        && rc.iter().zip(&rd).all(|(&a, &b)| {
                            rc.iter().zip(&rd).all(|(&x, &y)| close(c.cov[a * c.n() + x], d.cov[b * d.n() + y]))
                        })
                })
        })
    }
}

impl GaussianMap for ThinTree {
    /// A cluster of its own, linked to the tree by an empty separator: the new pose is known
    /// exactly and independent of everything.
    fn add_robot(&mut self, start: [f64; 3]) -> Result<usize> {
        let r = self.homes.len();
        if r >= MAX_ROBOTS {
            return Err(invalid(format!("the thin junction tree filter maps with at most {MAX_ROBOTS} robots")));
        }
        let at = self.clusters.len();
        let link = self.root;
        let c = Cluster { vars: vec![r], mean: start.to_vec(), cov: vec![0.0; 9], nbrs: vec![link], stale: false };
        self.clusters.push(Some(c));
        self.cm(link).nbrs.push(at);
        self.holders[r].push(at);
        self.homes.push(at);
        Ok(r)
    }

    fn select(&mut self, robot: usize) {
        self.active = robot;
    }

    fn pose(&mut self) -> [f64; 3] {
        let pose = self.active;
        let path = self.path_to(self.root, |i| self.holds(i, pose));
        let at = *path.last().expect("non-empty");
        self.sync(at);
        let c = self.c(at);
        let o = c.offset(pose).expect("a holder");
        [c.mean[o], c.mean[o + 1], c.mean[o + 2]]
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn landmark_hint(&self, j: usize) -> [f64; 2] {
        self.hints[self.landmarks[j]]
    }

    fn block(&mut self, j: usize) -> ([f64; 2], [[f64; 5]; 5]) {
        let v = self.landmarks[j];
        let path = self.pose_path(v);
        let cross = self.pose_cross(&path, v);
        let first = self.c(path[0]);
        let last = self.c(*path.last().expect("non-empty"));
        let rp = first.rows(&[self.active]);
        let rv = last.rows(&[v]);
        let mut b = [[0.0; 5]; 5];
        for i in 0..3 {
            for k in 0..3 {
                b[i][k] = first.cov[rp[i] * first.n() + rp[k]];
            }
        }
        for i in 0..2 {
            for k in 0..2 {
                b[3 + i][3 + k] = last.cov[rv[i] * last.n() + rv[k]];
            }
            for k in 0..3 {
                b[3 + i][k] = cross[i * 3 + k];
                b[k][3 + i] = cross[i * 3 + k];
            }
        }
        let m = [last.mean[rv[0]], last.mean[rv[1]]];
        self.hints[v] = m;
        (m, b)
    }

    /// The same messages as [`GaussianMap::block`], so the same mean, without the path's
    /// regressions.
    fn landmark(&mut self, j: usize) -> [f64; 2] {
        let v = self.landmarks[j];
        let path = self.pose_path(v);
        let last = self.c(*path.last().expect("non-empty"));
        let rv = last.rows(&[v]);
        let m = [last.mean[rv[0]], last.mean[rv[1]]];
        self.hints[v] = m;
        m
    }

    fn predict(&mut self, pose: [f64; 3], f: &[[f64; 3]; 3], g: &[[f64; 2]; 3], q: [f64; 2]) -> bool {
        let v = self.active;
        if self.holders[v].len() > 1 {
            let home = self.homes[v];
            self.collapse(v, home);
        }
        let home = self.holders[v][0];
        self.homes[v] = home;
        self.sync(home);
        let c = self.cm(home);
        let at = c.offset(v).expect("the pose's home holds it");
        joint::predict(&mut c.mean, &mut c.cov, at, pose, f, g, q)
    }

    fn update(&mut self, j: usize, h: &[[f64; 5]; 2], nu: [f64; 2], s_inv: Sym2<f64>) -> Result<()> {
        let (v, pose) = (self.landmarks[j], self.active);
        let path = self.pose_path(v);
        let at = self.extend_pose(&path);
        self.sync(at);
        let c = self.cm(at);
        let cols: Vec<usize> = c.rows(&[pose]).into_iter().chain(c.rows(&[v])).collect();
        joint::update(&mut c.mean, &mut c.cov, &cols, h, nu, s_inv, || {
            format!("thin junction tree update with landmark {j}")
        })?;
        self.mark_neighbours_stale(at, usize::MAX);
        self.refresh_hints(at);
        self.homes[pose] = at;
        Ok(())
    }

    fn augment(&mut self, z: [f64; 2], r: [f64; 2]) {
        let home = self.active_home();
        self.sync(home);
        let v = self.holders.len();
        let pose = self.active;
        let c = self.cm(home);
        let at = c.offset(pose).expect("the pose's home holds it");
        // The new variable has the largest number, so it goes last, where the EKF puts it.
        let m = joint::augment(&mut c.mean, &mut c.cov, at, z, r);
        c.vars.push(v);
        self.holders.push(vec![home]);
        self.hints.push(m);
        self.landmarks.push(v);
        self.grown.push(home);
    }

    fn retain(&mut self, keep: &[bool]) {
        let gone: Vec<Var> = self.landmarks.iter().zip(keep).filter(|(_, k)| !**k).map(|(v, _)| *v).collect();
        for v in gone {
            let first = self.holders[v][0];
            self.collapse(v, first);
            let at = self.holders[v][0];
            self.sync(at);
            let c = self.c(at).without(v);
            self.clusters[at] = Some(c);
            self.holders[v].clear();
            self.absorb(at);
        }
        let mut k = keep.iter();
        self.landmarks.retain(|_| *k.next().expect("one flag per landmark"));
    }

    fn end_scan(&mut self) -> Result<()> {
        let pose = self.active;
        let home = self.active_home();
        self.collapse(pose, home);
        self.homes[pose] = self.holders[pose][0];
        let mut grown = std::mem::take(&mut self.grown);
        grown.sort_unstable();
        grown.dedup();
        for i in grown {
            if self.clusters[i].as_ref().is_some_and(|c| c.vars.len() > self.width) {
                self.thin(i)?;
            }
        }
        self.grown.clear();
        let home = self.holders[pose][0];
        self.homes[pose] = home;
        self.sync(home);
        if let Some(c) = self.clusters.iter().flatten().find(|c| c.vars.len() > self.width) {
            return Err(invalid(format!(
                "thin junction tree: a cluster of {} variables remains above the width {}",
                c.vars.len(),
                self.width
            )));
        }
        Ok(())
    }

    fn pose_marginal(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        let c = self.c(self.homes[self.active]);
        let (n, o) = (c.n(), c.offset(self.active).expect("the pose's home holds it"));
        let mut cov = [[0.0; 3]; 3];
        for (i, row) in cov.iter_mut().enumerate() {
            row.copy_from_slice(&c.cov[(o + i) * n + o..(o + i) * n + o + 3]);
        }
        ([c.mean[o], c.mean[o + 1], c.mean[o + 2]], cov)
    }

    fn diagnostics(&self) -> Vec<(&'static str, f64)> {
        let sizes = self.cluster_sizes();
        vec![
            ("tjtf_width", self.width as f64),
            ("tjtf_clusters", sizes.len() as f64),
            ("tjtf_largest_cluster", sizes.iter().copied().max().unwrap_or(0) as f64),
            ("tjtf_thinning_kl", self.thinning_kl()),
        ]
    }

    fn landmarks(&self) -> Vec<LandmarkEstimate> {
        let mut t = self.clone();
        t.distribute();
        t.landmarks
            .iter()
            .map(|&v| {
                let c = t.c(t.holders[v][0]);
                let r = c.rows(&[v]);
                LandmarkEstimate {
                    xy: [c.mean[r[0]], c.mean[r[1]]],
                    cov: [c.cov[r[0] * c.n() + r[0]], c.cov[r[0] * c.n() + r[1]], c.cov[r[1] * c.n() + r[1]]],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::data::Dataset;
    use super::super::filter::SlamFilter;
    use super::super::run::{add_robots, apply};
    use super::super::sim::{SimConfig, simulate};
    use super::*;

    fn world(scans: usize) -> Dataset {
        simulate(&SimConfig { seed: 1, scans, ..SimConfig::default() }).unwrap()
    }

    /// The default field mapped by `robots` robots, `scans` scans each.
    fn robots(robots: usize, scans: usize) -> Dataset {
        simulate(&SimConfig { seed: 1, scans, robots, ..SimConfig::default() }).unwrap()
    }

    /// Runs `filter` over `ds` (its robots added first), calling `check` after every scan.
    fn drive<F: SlamFilter>(ds: &Dataset, filter: &mut F, mut check: impl FnMut(usize, &F)) {
        add_robots(filter, ds).unwrap();
        let mut scan = 0;
        for e in &ds.events {
            if apply(filter, e).unwrap() {
                check(scan, filter);
                scan += 1;
            }
        }
    }

    #[test]
    fn with_an_unbounded_width_the_thin_filter_is_the_ekf() {
        for ds in [world(300), robots(2, 150)] {
            let mut ekf = super::super::ekf::Ekf::new(ds.setup, EkfConfig::default());
            let mut thin = Tjtf::new(ds.setup, EkfConfig::default(), usize::MAX).unwrap();
            drive(&ds, &mut ekf, |_, _| {});
            drive(&ds, &mut thin, |_, _| {});
            // Nothing is thinned; one robot's tree is one cluster (a second robot starts in a
            // cluster of its own, merged only as far as its observations link the two).
            assert_eq!(thin.map.thinning_kl(), 0.0, "{} robots: nothing is thinned", ds.robot_count());
            assert!(ds.robot_count() > 1 || thin.map.cluster_sizes().len() == 1);
            for ((ta, a), (tb, b)) in ekf.trajectory().iter().zip(&thin.trajectory()) {
                assert_eq!(ta, tb);
                assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-9), "t = {ta}: {a:?} vs {b:?}");
            }
            let (le, lt) = (ekf.landmarks(), thin.landmarks());
            assert_eq!(le.len(), lt.len());
            assert!(le.len() > 30, "{}: {} landmarks", ds.name, le.len());
            for (a, b) in le.iter().zip(&lt) {
                assert!(a.xy.iter().chain(&a.cov).zip(b.xy.iter().chain(&b.cov)).all(|(x, y)| (x - y).abs() <= 1e-9));
            }
            // The whole Gaussian, every robot's pose included, in the same order.
            let (je, jt) = (ekf.joint(), thin.joint());
            assert_eq!(je.0.len(), 3 * ds.robot_count() + 2 * le.len());
            assert!(je.0.iter().chain(&je.1).zip(jt.0.iter().chain(&jt.1)).all(|(x, y)| (x - y).abs() <= 1e-9));
        }
    }

    #[test]
    fn the_divergence_from_the_exact_filter_grows_as_the_width_shrinks() {
        let ds = world(200);
        let mut ekf = super::super::ekf::Ekf::new(ds.setup, EkfConfig::default());
        drive(&ds, &mut ekf, |_, _| {});
        let exact = ekf.joint();
        let divergence: Vec<f64> = [usize::MAX, 16, 8, 5, 3]
            .into_iter()
            .map(|width| {
                let mut f = Tjtf::new(ds.setup, EkfConfig::default(), width).unwrap();
                drive(&ds, &mut f, |_, _| {});
                assert_eq!(f.landmark_count(), ekf.landmark_count(), "width {width}: same map");
                let thin = f.joint();
                linalg::kl_divergence((&exact.0, &exact.1), (&thin.0, &thin.1), 2)
            })
            .collect();
        assert!(divergence[0].abs() < 1e-6, "{divergence:?}");
        assert!(divergence.windows(2).all(|w| w[0] < w[1]), "{divergence:?}");
    }

    #[test]
    fn a_width_below_three_is_an_error() {
        let setup = world(1).setup;
        assert!(Tjtf::new(setup, EkfConfig::default(), 2).is_err());
    }

    #[test]
    fn thin_trees_stay_calibrated_and_positive_definite() {
        for (ds, width) in [(world(400), 4), (world(400), 6), (robots(3, 150), 6)] {
            let mut f = Tjtf::new(ds.setup, EkfConfig::default(), width).unwrap();
            drive(&ds, &mut f, |scan, f| {
                assert!(f.map.is_calibrated(1e-7), "width {width}, scan {scan}: {:?}", f.map.cluster_sizes());
                assert!(f.map.cluster_sizes().iter().all(|&s| s <= width), "width {width}, scan {scan}");
            });
        }
    }

    #[test]
    fn robots_beyond_the_limit_are_an_error() {
        let mut f = Tjtf::new(world(1).setup, EkfConfig::default(), 8).unwrap();
        for r in 1..MAX_ROBOTS {
            assert_eq!(f.add_robot([r as f64, 0.0, 0.0]).unwrap(), r);
        }
        let err = f.add_robot([0.0; 3]).unwrap_err().to_string();
        assert!(err.contains("at most 16 robots"), "{err}");
        assert!(f.select_robot(MAX_ROBOTS).is_err());
        assert!(f.add_robot([f64::NAN, 0.0, 0.0]).is_err());
    }
}
