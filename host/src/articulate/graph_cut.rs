//! Minimum s-t cuts by Dinic's blocking flows, and alpha-expansion for Potts energies (Boykov,
//! Veksler and Zabih, "Fast approximate energy minimization via graph cuts", PAMI 2001), with the
//! binary-move construction of Kolmogorov and Zabih ("What energy functions can be minimized via
//! graph cuts?", PAMI 2004).
//!
//! Written by hand: no maintained Rust crate offers a max-flow on capacity graphs of this size
//! with the residual cut exposed (`pathfinding`'s Edmonds-Karp is O(V E^2) and dense-first), and
//! none offers alpha-expansion. For two labels one expansion move is the exact minimum; for more,
//! every move is an exact minimum over its binary choice and the result lies within a factor 2
//! of the optimum for Potts (the paper's Theorem 6.1).

/// A directed graph with capacities, a source and a sink, for one max-flow.
pub struct FlowGraph {
    n: usize,
    first: Vec<u32>,
    next: Vec<u32>,
    to: Vec<u32>,
    cap: Vec<f64>,
}

const NONE: u32 = u32::MAX;
/// Residual capacities at or below this count as saturated.
const EPS: f64 = 1e-12;

impl FlowGraph {
    /// `n` inner nodes; the source is node `n` and the sink node `n + 1`.
    pub fn new(n: usize) -> FlowGraph {
        FlowGraph { n, first: vec![NONE; n + 2], next: Vec::new(), to: Vec::new(), cap: Vec::new() }
    }

    pub fn source(&self) -> usize {
        self.n
    }

    pub fn sink(&self) -> usize {
        self.n + 1
    }

    fn arc(&mut self, u: usize, v: usize, c: f64) {
        self.to.push(v as u32);
        self.cap.push(c);
        self.next.push(self.first[u]);
        self.first[u] = (self.to.len() - 1) as u32;
    }

    /// An edge `u -> v` of capacity `uv` and its reverse of capacity `vu` (arcs `2k` and
    /// `2k + 1`, each the other's residual).
    pub fn add_edge(&mut self, u: usize, v: usize, uv: f64, vu: f64) {
        self.arc(u, v, uv.max(0.0));
        self.arc(v, u, vu.max(0.0));
    }

    /// The value of a maximum flow; afterwards [`FlowGraph::source_side`] reads the minimum cut.
    pub fn max_flow(&mut self) -> f64 {
        let (s, t) = (self.source(), self.sink());
        let total_nodes = self.n + 2;
        let mut flow = 0.0;
        let mut level = vec![u32::MAX; total_nodes];
        let mut queue = Vec::with_capacity(total_nodes);
        let mut iter = vec![NONE; total_nodes];
        let mut path: Vec<u32> = Vec::new();
        loop {
            level.fill(u32::MAX);
            level[s] = 0;
            queue.clear();
            queue.push(s as u32);
            let mut head = 0;
            while head < queue.len() {
                let u = queue[head] as usize;
                head += 1;
                let mut a = self.first[u];
                while a != NONE {
                    let v = self.to[a as usize] as usize;
                    if self.cap[a as usize] > EPS && level[v] == u32::MAX {
                        level[v] = level[u] + 1;
                        queue.push(v as u32);
                    }
                    a = self.next[a as usize];
                }
            }
            if level[t] == u32::MAX {
                return flow;
            }
            iter.copy_from_slice(&self.first);
            // Blocking flow: depth-first along level-increasing arcs with an explicit stack of
            // arcs; a dead end retreats one arc and skips it from then on.
            loop {
                path.clear();
                let mut u = s;
                let found = loop {
                    if u == t {
                        break true;
                    }
                    let mut a = iter[u];
                    while a != NONE {
                        let v = self.to[a as usize] as usize;
                        if self.cap[a as usize] > EPS && level[v] == level[u] + 1 {
                            break;
                        }
                        a = self.next[a as usize];
                    }
                    iter[u] = a;
                    if a == NONE {
                        match path.pop() {
                            None => break false,
                            Some(back) => {
                                level[u] = u32::MAX;
                                u = self.to[(back ^ 1) as usize] as usize;
                                iter[u] = self.next[back as usize];
                            }
                        }
                    } else {
                        path.push(a);
                        u = self.to[a as usize] as usize;
                    }
                };
                if !found {
                    break;
                }
                let push = path.iter().map(|&a| self.cap[a as usize]).fold(f64::INFINITY, f64::min);
                for &a in &path {
                    self.cap[a as usize] -= push;
                    self.cap[(a ^ 1) as usize] += push;
                }
                flow += push;
            }
        }
    }

    /// After [`FlowGraph::max_flow`]: whether each inner node is reachable from the source in
    /// the residual graph (the source side of a minimum cut).
    pub fn source_side(&self) -> Vec<bool> {
        let mut seen = vec![false; self.n + 2];
        let mut stack = vec![self.source()];
        seen[self.source()] = true;
        while let Some(u) = stack.pop() {
            let mut a = self.first[u];
            while a != NONE {
                let v = self.to[a as usize] as usize;
                if self.cap[a as usize] > EPS && !seen[v] {
                    seen[v] = true;
                    stack.push(v);
                }
                a = self.next[a as usize];
            }
        }
        seen.truncate(self.n);
        seen
    }
}

/// A Potts labelling problem: `unary[v * labels + l]` is the cost of label `l` at node `v`, and
/// each edge `(u, v, w)` costs `w` when its ends differ.
pub struct Potts<'a> {
    pub labels: usize,
    pub unary: &'a [f64],
    pub edges: &'a [(u32, u32, f64)],
}

impl Potts<'_> {
    pub fn energy(&self, labelling: &[u32]) -> f64 {
        let k = self.labels;
        let data: f64 = labelling.iter().enumerate().map(|(v, &l)| self.unary[v * k + l as usize]).sum();
        let smooth: f64 =
            self.edges.iter().filter(|&&(u, v, _)| labelling[u as usize] != labelling[v as usize]).map(|e| e.2).sum();
        data + smooth
    }

    /// The best labelling reachable from `labelling` by one expansion of `alpha` (every node
    /// keeps its label or takes `alpha`): a minimum cut, exact for this binary choice.
    fn expand(&self, labelling: &[u32], alpha: u32) -> Vec<u32> {
        let (n, k) = (labelling.len(), self.labels);
        // x_v = 1 (sink side) switches v to alpha; e[v] = (cost of x_v = 0, cost of x_v = 1).
        let mut e: Vec<(f64, f64)> =
            (0..n).map(|v| (self.unary[v * k + labelling[v] as usize], self.unary[v * k + alpha as usize])).collect();
        let mut g = FlowGraph::new(n);
        for &(u, v, w) in self.edges {
            let (lu, lv) = (labelling[u as usize], labelling[v as usize]);
            let diff = |a: u32, b: u32| if a != b { w } else { 0.0 };
            let (a, b, c, d) = (diff(lu, lv), diff(lu, alpha), diff(alpha, lv), 0.0);
            // E = A + (C - A) x_u + (D - C) x_v + (B + C - A - D) (1 - x_u) x_v.
            e[u as usize].1 += c - a;
            e[v as usize].1 += d - c;
            let pair = b + c - a - d;
            if pair > 0.0 {
                g.add_edge(u as usize, v as usize, pair, 0.0);
            }
        }
        let (s, t) = (g.source(), g.sink());
        for (v, &(e0, e1)) in e.iter().enumerate() {
            // Cutting s -> v puts v on the sink side (x_v = 1); cutting v -> t keeps it (x_v = 0).
            let m = e0.min(e1);
            if e1 > m {
                g.add_edge(s, v, e1 - m, 0.0);
            }
            if e0 > m {
                g.add_edge(v, t, e0 - m, 0.0);
            }
        }
        g.max_flow();
        let keep = g.source_side();
        labelling.iter().zip(keep).map(|(&l, keep)| if keep { l } else { alpha }).collect()
    }

    /// Alpha-expansion from `labelling`: expansion moves over every label in turn, kept when
    /// they lower the energy, until a whole cycle changes nothing (or `max_cycles` cycles).
    pub fn minimise(&self, mut labelling: Vec<u32>, max_cycles: usize) -> Vec<u32> {
        let mut energy = self.energy(&labelling);
        for _ in 0..max_cycles {
            let mut improved = false;
            for alpha in 0..self.labels as u32 {
                let next = self.expand(&labelling, alpha);
                let e = self.energy(&next);
                if e < energy - 1e-9 * energy.abs().max(1.0) {
                    energy = e;
                    labelling = next;
                    improved = true;
                }
            }
            if !improved {
                break;
            }
        }
        labelling
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every labelling of a small problem, by enumeration.
    fn brute_force(p: &Potts, n: usize) -> f64 {
        let total = p.labels.pow(n as u32);
        (0..total)
            .map(|mut code| {
                let l: Vec<u32> = (0..n)
                    .map(|_| {
                        let x = (code % p.labels) as u32;
                        code /= p.labels;
                        x
                    })
                    .collect();
                p.energy(&l)
            })
            .fold(f64::INFINITY, f64::min)
    }

    fn problem(seed: u64, n: usize, labels: usize) -> (Vec<f64>, Vec<(u32, u32, f64)>) {
        let mut r = bel_kernels::philox::Sequence::new(seed);
        let unary = (0..n * labels).map(|_| r.range(0.0, 3.0)).collect();
        let mut edges = Vec::new();
        for u in 0..n {
            for v in u + 1..n {
                if r.uniform() < 0.4 {
                    edges.push((u as u32, v as u32, r.range(0.0, 1.5)));
                }
            }
        }
        (unary, edges)
    }

    /// The cut's value is the flow's (max-flow min-cut), checked on random graphs against the
    /// cut the source side defines.
    #[test]
    fn max_flow_equals_the_cut_it_leaves() {
        for seed in 0..20 {
            let mut r = bel_kernels::philox::Sequence::new(seed);
            let n = 12;
            let mut arcs = Vec::new();
            let mut g = FlowGraph::new(n);
            for _ in 0..40 {
                let (u, v) = (r.below(n as u64 + 2) as usize, r.below(n as u64 + 2) as usize);
                if u != v {
                    let c = r.range(0.0, 2.0);
                    g.add_edge(u, v, c, 0.0);
                    arcs.push((u, v, c));
                }
            }
            let flow = g.max_flow();
            let mut side = g.source_side();
            side.extend([true, false]);
            let cut: f64 = arcs.iter().filter(|&&(u, v, _)| side[u] && !side[v]).map(|a| a.2).sum();
            assert!((flow - cut).abs() < 1e-9, "seed {seed}: flow {flow} cut {cut}");
        }
    }

    /// Two labels: one expansion is the exact minimum (checked by enumeration); three and four:
    /// within the factor 2 of Potts, and never above the start.
    #[test]
    fn expansion_is_exact_for_two_labels_and_bounded_for_more() {
        for seed in 0..30 {
            for labels in [2usize, 3, 4] {
                let n = if labels == 2 { 12 } else { 8 };
                let (unary, edges) = problem(seed * 7 + labels as u64, n, labels);
                let p = Potts { labels, unary: &unary, edges: &edges };
                let start = vec![0u32; n];
                let got = p.minimise(start.clone(), 20);
                let (e, best) = (p.energy(&got), brute_force(&p, n));
                assert!(e <= p.energy(&start) + 1e-12);
                if labels == 2 {
                    assert!((e - best).abs() < 1e-9, "seed {seed}: {e} vs optimum {best}");
                } else {
                    assert!(e <= 2.0 * best + 1e-9, "seed {seed}, {labels} labels: {e} vs optimum {best}");
                }
            }
        }
    }
}
