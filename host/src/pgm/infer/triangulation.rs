//! The one triangulation behind every junction tree and elimination order: greedy vertex
//! elimination over the interaction graph of a set of scopes ([`greedy`]), and the junction
//! tree of the maximal cliques of a complete elimination ([`clique_tree`]).
//!
//! The graph is sparse (each vertex's neighbours in a sorted list) and every score is kept up
//! to date incrementally, so that a step costs time in the size of the clique it eliminates and
//! the fill it adds, not in the number of vertices: a chain or a tree of any size is
//! triangulated in `O(n log n)`. For that, each vertex keeps the number of edges among its
//! neighbours (its fill is the pairs of neighbours less those), their weighted sum for weighted
//! min-fill, and the table size of its clique; only the vertices whose neighbourhood changed
//! are queued again, and the entries they leave behind are skipped when they come up.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BinaryHeap};

/// Greedy rules for the next variable to eliminate; ties go to the smaller clique, then the
/// lower index. No rule wins everywhere (min-fill gives alarm its smallest tree, weighted
/// min-fill water's), so the junction tree tries each and keeps the smallest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heuristic {
    /// Fewest edges added between the variable's neighbours.
    MinFill,
    /// Smallest table over the variable and its neighbours.
    MinWeight,
    /// Least added weight, an added edge `(a, b)` weighing `states(a) * states(b)`.
    WeightedMinFill,
}

/// The size of a clique's table, exact while it fits in `u64` (so that two cliques of equal
/// size tie however their cardinalities factor), else by its logarithm.
#[derive(Clone, Copy, Debug)]
struct Weight {
    /// `u64::MAX` when the product overflows.
    product: u64,
    log: f64,
}

impl PartialEq for Weight {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Weight {}

impl PartialOrd for Weight {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Weight {
    fn cmp(&self, other: &Self) -> Ordering {
        self.product.cmp(&other.product).then_with(|| self.log.total_cmp(&other.log))
    }
}

/// The vertices of one key, lowest index first, each with the stamp it was queued under.
type Bucket = BinaryHeap<Reverse<(usize, u32)>>;

/// What a vertex keeps about its neighbourhood `N(u)`.
#[derive(Clone, Copy, Debug, Default)]
struct Stats {
    /// Edges among `N(u)`.
    edges: u128,
    /// `sum of states(a) * states(b)` over the edges `(a, b)` among `N(u)`.
    edge_weight: u128,
    /// `sum of states(a)` and `sum of states(a)^2` over `N(u)`.
    s1: u128,
    s2: u128,
    /// The product of the cardinalities of `u` and `N(u)`, `u64::MAX` once it has overflowed
    /// (then recomputed when asked for).
    product: u64,
}

/// The interaction graph as it is eliminated: each vertex's neighbours ascending, with those
/// already eliminated left in place (skipped, and swept out once they are the majority) so that
/// a vertex of high degree does not pay for each of its neighbours that goes.
struct Graph<'c> {
    neighbours: Vec<Vec<usize>>,
    degree: Vec<usize>,
    gone: Vec<usize>,
    alive: Vec<bool>,
    cards: &'c [usize],
}

impl Graph<'_> {
    fn card(&self, v: usize) -> u64 {
        self.cards[v].max(1) as u64
    }

    fn has_edge(&self, a: usize, b: usize) -> bool {
        self.alive[b] && self.neighbours[a].binary_search(&b).is_ok()
    }

    fn live(&self, a: usize) -> impl Iterator<Item = usize> + '_ {
        self.neighbours[a].iter().copied().filter(|&w| self.alive[w])
    }

    /// The common neighbours of `a` and `b`, from the one of fewer.
    fn common(&self, a: usize, b: usize) -> Vec<usize> {
        let (small, large) = if self.neighbours[a].len() <= self.neighbours[b].len() { (a, b) } else { (b, a) };
        self.live(small).filter(|&w| self.neighbours[large].binary_search(&w).is_ok()).collect()
    }

    fn add_edge(&mut self, a: usize, b: usize) {
        for (x, y) in [(a, b), (b, a)] {
            if let Err(at) = self.neighbours[x].binary_search(&y) {
                self.neighbours[x].insert(at, y);
            }
            self.degree[x] += 1;
        }
    }

    /// Marks `v` eliminated; `around` are its neighbours.
    fn remove(&mut self, v: usize, around: &[usize]) {
        self.alive[v] = false;
        for &a in around {
            self.degree[a] -= 1;
            self.gone[a] += 1;
            if self.gone[a] > self.degree[a] {
                let alive = &self.alive;
                self.neighbours[a].retain(|&w| alive[w]);
                self.gone[a] = 0;
            }
        }
        self.neighbours[v] = Vec::new();
    }

    /// The table size of `u` and its neighbours.
    fn weight(&self, u: usize, stats: &mut Stats) -> Weight {
        if stats.product == u64::MAX {
            stats.product = self.live(u).try_fold(self.card(u), |p, w| p.checked_mul(self.card(w))).unwrap_or(u64::MAX);
        }
        if stats.product < u64::MAX {
            return Weight { product: stats.product, log: 0.0 };
        }
        let log = self.live(u).map(|w| (self.card(w) as f64).ln()).sum::<f64>() + (self.card(u) as f64).ln();
        Weight { product: u64::MAX, log }
    }
}

impl Stats {
    fn gain(&mut self, card: u64) {
        let c = u128::from(card);
        self.s1 += c;
        self.s2 += c * c;
        if self.product != u64::MAX {
            self.product = self.product.saturating_mul(card);
        }
    }

    fn lose(&mut self, card: u64) {
        let c = u128::from(card);
        self.s1 -= c;
        self.s2 -= c * c;
        if self.product != u64::MAX {
            self.product /= card;
        }
    }
}

/// Eliminates every vertex of `eliminate` from the interaction graph of `scopes` (each scope a
/// clique; vertices are `0..cards.len()`), greedily by `heuristic`, and returns each eliminated
/// vertex with its neighbours at that moment, ascending: variable elimination needs only the
/// order, a junction tree builds its cliques from these sets (with every vertex eliminated
/// they triangulate the graph). Vertices not in `eliminate` stay in the graph and are never
/// chosen. With `stages`, every vertex is eliminated after every vertex of a lower stage (a
/// strong elimination order: continuous before discrete; a DBN unrolled: slice by slice).
/// Ties go to the smaller table (the
/// product of the cardinalities of the vertex and its neighbours), then to the lower index.
pub(crate) fn greedy<'a>(
    scopes: impl IntoIterator<Item = &'a [usize]>,
    eliminate: &[usize],
    cards: &[usize],
    heuristic: Heuristic,
    stages: Option<&[u32]>,
) -> Vec<(usize, Vec<usize>)> {
    let n = cards.len();
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
    for scope in scopes {
        for &a in scope {
            neighbours[a].extend(scope.iter().copied().filter(|&b| b != a));
        }
    }
    for list in &mut neighbours {
        list.sort_unstable();
        list.dedup();
    }
    let degree = neighbours.iter().map(Vec::len).collect();
    let mut g = Graph { neighbours, degree, gone: vec![0; n], alive: vec![true; n], cards };
    let fill = heuristic != Heuristic::MinWeight;
    let card = |v: usize| u128::from(cards[v].max(1) as u64);
    let mut stats: Vec<Stats> = (0..n)
        .map(|u| {
            let mut s = Stats { product: g.card(u), ..Stats::default() };
            for &a in &g.neighbours[u] {
                s.gain(g.card(a));
            }
            s
        })
        .collect();
    if fill {
        // Each triangle a < b < w once: it puts an edge among the neighbours of each corner.
        for a in 0..n {
            let above = g.neighbours[a].partition_point(|&b| b <= a);
            for i in above..g.neighbours[a].len() {
                let b = g.neighbours[a][i];
                for w in g.common(a, b).into_iter().filter(|&w| w > b) {
                    for (x, y, z) in [(a, b, w), (b, a, w), (w, a, b)] {
                        stats[x].edges += 1;
                        stats[x].edge_weight += card(y) * card(z);
                    }
                }
            }
        }
    }
    let key = |u: usize, g: &Graph, stats: &mut Stats| -> (u64, Weight) {
        let d = g.degree[u] as u128;
        let f = match heuristic {
            Heuristic::MinFill => d * d.saturating_sub(1) / 2 - stats.edges,
            Heuristic::WeightedMinFill => (stats.s1 * stats.s1 - stats.s2) / 2 - stats.edge_weight,
            Heuristic::MinWeight => 0,
        };
        // The stage in the top 24 bits, the fill (saturated) below.
        let stage = stages.map_or(0, |s| u64::from(s[u].min((1 << 24) - 1))) << 40;
        (stage | u64::try_from(f).unwrap_or(u64::MAX).min((1 << 40) - 1), g.weight(u, stats))
    };

    let mut wanted = vec![false; n];
    for &v in eliminate {
        wanted[v] = true;
    }
    // The queue: vertices by key (`rank`: the stage in the top bits, then fill, saturated;
    // then the table size), the keys in a map (there
    // are few distinct ones) and each key's vertices in a heap by index, with a stamp so that an
    // entry left behind by a re-keyed vertex is skipped.
    let mut version = vec![0u32; n];
    let mut queue: BTreeMap<(u64, Weight), Bucket> = BTreeMap::new();
    let mut left = 0;
    for v in (0..n).filter(|&v| wanted[v]) {
        queue.entry(key(v, &g, &mut stats[v])).or_default().push(Reverse((v, 0)));
        left += 1;
    }
    let mut touched = vec![usize::MAX; n];
    let mut dirty: Vec<usize> = Vec::new();
    let mut order = Vec::with_capacity(left);
    while order.len() < left {
        let Some(mut entry) = queue.first_entry() else { break };
        let Some(Reverse((v, stamp))) = entry.get_mut().pop() else {
            entry.remove();
            continue;
        };
        if !wanted[v] || stamp != version[v] {
            continue;
        }
        let step = order.len();
        let around: Vec<usize> = g.live(v).collect();
        dirty.clear();
        let mut mark = |u: usize, dirty: &mut Vec<usize>| {
            if touched[u] != step {
                touched[u] = step;
                dirty.push(u);
            }
        };
        // Fill in: the neighbours of v become a clique.
        for (i, &a) in around.iter().enumerate() {
            mark(a, &mut dirty);
            for &b in &around[i + 1..] {
                if g.has_edge(a, b) {
                    continue;
                }
                if fill {
                    for w in g.common(a, b) {
                        for (x, y, z) in [(w, a, b), (a, b, w), (b, a, w)] {
                            stats[x].edges += 1;
                            stats[x].edge_weight += card(y) * card(z);
                        }
                        mark(w, &mut dirty);
                    }
                }
                g.add_edge(a, b);
                stats[a].gain(g.card(b));
                stats[b].gain(g.card(a));
            }
        }
        // Then v leaves: each neighbour loses it and its edges to the other neighbours.
        let others: u128 = around.iter().map(|&w| card(w)).sum();
        for &a in &around {
            let s = &mut stats[a];
            s.lose(g.card(v));
            if fill {
                s.edges -= around.len() as u128 - 1;
                s.edge_weight -= card(v) * (others - card(a));
            }
        }
        g.remove(v, &around);
        wanted[v] = false;
        for &u in &dirty {
            if wanted[u] {
                version[u] += 1;
                queue.entry(key(u, &g, &mut stats[u])).or_default().push(Reverse((u, version[u])));
            }
        }
        order.push((v, around));
    }
    order
}

/// A junction tree of maximal cliques, root first.
pub(crate) struct CliqueTree {
    /// Each clique's vertices, ascending.
    pub cliques: Vec<Vec<usize>>,
    /// `parent[i] < i` for every clique but the root, clique 0.
    pub parent: Vec<Option<usize>>,
}

impl CliqueTree {
    /// For each vertex below `n`, the cliques that hold it, ascending.
    pub fn holding(&self, n: usize) -> Vec<Vec<usize>> {
        let mut holding = vec![Vec::new(); n];
        for (i, c) in self.cliques.iter().enumerate() {
            for &v in c {
                holding[v].push(i);
            }
        }
        holding
    }
}

/// The maximal cliques of a complete elimination (as [`greedy`] returns it, every vertex of the
/// graph eliminated) joined into a junction tree, in linear time: the clique of `v` is `v` with
/// its neighbours, its parent the clique of the first of those neighbours to be eliminated (the
/// elimination tree), and a clique that is not maximal is merged into the child that holds it
/// (the clique of a child `u` of `v` holds `v`'s exactly when `u` had one more neighbour).
/// Separate components hang from the root, the clique of the last vertex eliminated, with an
/// empty separator. Cliques are numbered depth first from the root.
pub(crate) fn clique_tree(eliminated: &[(usize, Vec<usize>)]) -> CliqueTree {
    let k = eliminated.len();
    let n = eliminated.iter().map(|(v, _)| v + 1).max().unwrap_or(0);
    let mut position = vec![usize::MAX; n];
    for (i, (v, _)) in eliminated.iter().enumerate() {
        position[*v] = i;
    }
    // Elimination tree over positions.
    let up: Vec<Option<usize>> =
        eliminated.iter().map(|(_, around)| around.iter().map(|&u| position[u]).min()).collect();
    // absorbed[p] = a child whose clique holds p's.
    let mut absorbed: Vec<Option<usize>> = vec![None; k];
    for (i, (_, around)) in eliminated.iter().enumerate() {
        if let Some(p) = up[i]
            && absorbed[p].is_none()
            && around.len() == eliminated[p].1.len() + 1
        {
            absorbed[p] = Some(i);
        }
    }
    // The maximal clique each position ends up in (children come before their parents).
    let mut rep: Vec<usize> = (0..k).collect();
    for i in 0..k {
        if let Some(u) = absorbed[i] {
            rep[i] = rep[u];
        }
    }
    // The tree between maximal cliques: above a maximal i is the clique of its first ancestor
    // that was not merged into i.
    let mut above: Vec<Option<usize>> = vec![None; k];
    for i in (0..k).filter(|&i| absorbed[i].is_none()) {
        let mut p = up[i];
        while let Some(q) = p {
            if rep[q] != i {
                break;
            }
            p = up[q];
        }
        above[i] = p.map(|q| rep[q]);
    }
    let maximal: Vec<usize> = (0..k).filter(|&i| absorbed[i].is_none()).collect();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); k];
    let mut roots = Vec::new();
    for &i in &maximal {
        match above[i] {
            Some(p) => children[p].push(i),
            None => roots.push(i),
        }
    }
    // Root: the clique of the last vertex eliminated; the other components hang from it.
    let mut cliques = Vec::with_capacity(maximal.len());
    let mut parent = Vec::with_capacity(maximal.len());
    let mut index = vec![usize::MAX; k];
    let mut stack: Vec<(usize, Option<usize>)> = Vec::new();
    if let Some(&last) = rep.last() {
        stack.extend(roots.iter().rev().filter(|&&r| r != last).map(|&r| (r, Some(last))));
        stack.push((last, None));
    }
    while let Some((i, p)) = stack.pop() {
        index[i] = cliques.len();
        let (v, around) = &eliminated[i];
        let mut c = around.clone();
        c.push(*v);
        c.sort_unstable();
        cliques.push(c);
        parent.push(p.map(|p| index[p]));
        stack.extend(children[i].iter().rev().map(|&c| (c, Some(i))));
    }
    CliqueTree { cliques, parent }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::pgm::io::bif;

    /// The search as it was before it went sparse: a bit matrix, every remaining vertex scored
    /// at each step. Kept as the reference the sparse one must agree with.
    fn dense(scopes: &[Vec<usize>], eliminate: &[usize], cards: &[usize], heuristic: Heuristic) -> Vec<usize> {
        let n = cards.len();
        let mut adjacent = vec![vec![false; n]; n];
        for s in scopes {
            for &a in s {
                for &b in s {
                    adjacent[a][b] |= a != b;
                }
            }
        }
        let mut remaining: Vec<usize> = eliminate.to_vec();
        remaining.sort_unstable();
        remaining.dedup();
        let mut order = Vec::new();
        while !remaining.is_empty() {
            let score = |v: usize| {
                let nb: Vec<usize> = (0..n).filter(|&u| adjacent[v][u]).collect();
                let mut f = 0u128;
                for (i, &a) in nb.iter().enumerate() {
                    for &b in &nb[i + 1..] {
                        if !adjacent[a][b] {
                            f += match heuristic {
                                Heuristic::MinFill => 1,
                                Heuristic::WeightedMinFill => (cards[a] * cards[b]) as u128,
                                Heuristic::MinWeight => 0,
                            };
                        }
                    }
                }
                let size: u128 = nb.iter().chain([&v]).map(|&u| cards[u] as u128).product();
                (f, size, v)
            };
            let at = (0..remaining.len()).min_by_key(|&i| score(remaining[i])).unwrap();
            let v = remaining.remove(at);
            let nb: Vec<usize> = (0..n).filter(|&u| adjacent[v][u]).collect();
            for &a in &nb {
                for &b in &nb {
                    adjacent[a][b] |= a != b;
                }
                adjacent[a][v] = false;
            }
            adjacent[v].fill(false);
            order.push(v);
        }
        order
    }

    fn sparse(scopes: &[Vec<usize>], eliminate: &[usize], cards: &[usize], heuristic: Heuristic) -> Vec<usize> {
        greedy(scopes.iter().map(Vec::as_slice), eliminate, cards, heuristic, None)
            .into_iter()
            .map(|(v, _)| v)
            .collect()
    }

    const HEURISTICS: [Heuristic; 3] = [Heuristic::MinFill, Heuristic::WeightedMinFill, Heuristic::MinWeight];

    #[test]
    fn the_sparse_search_gives_the_dense_one_s_orders_on_the_bundled_networks() {
        for name in ["asia", "child", "insurance", "alarm", "water", "hailfinder", "win95pts"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../data/bayesian-networks/{name}.bif"));
            let net = bif::read(&path).unwrap();
            let scopes: Vec<Vec<usize>> =
                net.cpts.iter().map(|c| c.parents.iter().copied().chain([c.child]).collect()).collect();
            let cards = net.cardinalities();
            let all: Vec<usize> = (0..cards.len()).collect();
            // Half the variables kept, as a query leaves them.
            let half: Vec<usize> = all.iter().copied().filter(|v| v % 2 == 0).collect();
            for h in HEURISTICS {
                assert_eq!(sparse(&scopes, &all, &cards, h), dense(&scopes, &all, &cards, h), "{name} {h:?}");
                assert_eq!(sparse(&scopes, &half, &cards, h), dense(&scopes, &half, &cards, h), "{name} {h:?}");
            }
        }
    }

    #[test]
    fn the_sparse_search_gives_the_dense_one_s_orders_on_random_graphs() {
        let mut rng = bel_kernels::philox::Sequence::new(1);
        let mut next = move |k: usize| rng.below(k as u64) as usize;
        for _ in 0..200 {
            let n = 2 + next(30);
            let cards: Vec<usize> = (0..n).map(|_| 2 + next(4)).collect();
            let scopes: Vec<Vec<usize>> = (0..next(2 * n))
                .map(|_| {
                    let mut s: Vec<usize> = (0..1 + next(4)).map(|_| next(n)).collect();
                    s.sort_unstable();
                    s.dedup();
                    s
                })
                .collect();
            let eliminate: Vec<usize> = (0..n).filter(|_| next(5) > 0).collect();
            for h in HEURISTICS {
                assert_eq!(sparse(&scopes, &eliminate, &cards, h), dense(&scopes, &eliminate, &cards, h), "{h:?}");
            }
        }
    }

    #[test]
    fn a_constrained_group_goes_first() {
        // A chain 0 - 1 - 2 - 3 with 2 and 3 constrained: they go first, 3 (a leaf) before 2.
        let scopes = [vec![0, 1], vec![1, 2], vec![2, 3]];
        let first = [1, 1, 0, 0];
        let order: Vec<usize> =
            greedy(scopes.iter().map(Vec::as_slice), &[0, 1, 2, 3], &[2; 4], Heuristic::MinFill, Some(&first))
                .into_iter()
                .map(|(v, _)| v)
                .collect();
        assert_eq!(order, [3, 2, 0, 1]);
    }

    /// Checks the junction tree property of `tree` over `n` vertices.
    fn assert_junction_tree(tree: &CliqueTree, n: usize) {
        let CliqueTree { cliques, parent } = tree;
        assert!(parent[0].is_none() && parent[1..].iter().enumerate().all(|(i, p)| p.is_some_and(|p| p <= i)));
        for (i, c) in cliques.iter().enumerate() {
            for (j, d) in cliques.iter().enumerate() {
                assert!(i == j || !c.iter().all(|v| d.binary_search(v).is_ok()), "{c:?} is not maximal");
            }
        }
        let holding = tree.holding(n);
        for (v, h) in holding.iter().enumerate() {
            // The cliques of v are connected: all but one have their parent among them.
            let tops = h.iter().filter(|&&i| parent[i].is_none_or(|p| cliques[p].binary_search(&v).is_err())).count();
            assert_eq!(tops, 1, "the cliques of {v} are not a subtree");
        }
    }

    #[test]
    fn clique_trees_are_junction_trees_of_maximal_cliques() {
        let mut rng = bel_kernels::philox::Sequence::new(2);
        let mut next = move |k: usize| rng.below(k as u64) as usize;
        for round in 0..300 {
            let n = 1 + next(25);
            let cards: Vec<usize> = (0..n).map(|_| 2 + next(3)).collect();
            let scopes: Vec<Vec<usize>> = (0..next(2 * n))
                .map(|_| {
                    let mut s: Vec<usize> = (0..1 + next(4)).map(|_| next(n)).collect();
                    s.sort_unstable();
                    s.dedup();
                    s
                })
                .collect();
            let all: Vec<usize> = (0..n).collect();
            let h = HEURISTICS[round % 3];
            let eliminated = greedy(scopes.iter().map(Vec::as_slice), &all, &cards, h, None);
            let tree = clique_tree(&eliminated);
            assert_junction_tree(&tree, n);
            for s in &scopes {
                assert!(tree.cliques.iter().any(|c| s.iter().all(|v| c.binary_search(v).is_ok())), "{s:?} lost");
            }
            // Every maximal candidate clique is kept.
            let mut want: Vec<Vec<usize>> = eliminated
                .iter()
                .map(|(v, a)| {
                    let mut c = a.clone();
                    c.push(*v);
                    c.sort_unstable();
                    c
                })
                .collect();
            want = want
                .iter()
                .filter(|c| !want.iter().any(|d| d.len() > c.len() && c.iter().all(|v| d.binary_search(v).is_ok())))
                .cloned()
                .collect();
            want.sort();
            want.dedup();
            let mut got = tree.cliques.clone();
            got.sort();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn a_long_chain_is_eliminated_from_its_ends_into_a_path_of_cliques() {
        let n = 200_000;
        let scopes: Vec<[usize; 2]> = (1..n).map(|i| [i - 1, i]).collect();
        let all: Vec<usize> = (0..n).collect();
        for h in HEURISTICS {
            let eliminated = greedy(scopes.iter().map(|s| &s[..]), &all, &vec![2; n], h, None);
            assert!(eliminated.iter().all(|(_, a)| a.len() <= 1), "{h:?}: a chain needs no fill");
            let tree = clique_tree(&eliminated);
            assert_eq!(tree.cliques.len(), n - 1);
            assert!(tree.cliques.iter().all(|c| c.len() == 2 && c[1] == c[0] + 1));
        }
    }
}
