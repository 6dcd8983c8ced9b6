//! Discrete factors, the tables that exact inference multiplies and marginalises.
//!
//! Values are natural logarithms: a product of the hundreds of small probabilities in a large
//! network stays representable, and a zero probability is exactly `-inf` rather than an
//! underflowed denormal.

use crate::runtime::{Result, invalid};

/// The most entries one factor may hold (2 GiB of `f64`): a larger table is refused with an
/// error instead of aborting the process on a failed allocation.
pub const MAX_ENTRIES: usize = 1 << 28;

/// A non-negative function of the joint state of some discrete variables, stored as logs.
///
/// Variables are ids (indices into the network they come from). The table is row-major over
/// [`Factor::vars`] in their order, the last variable fastest: the states `(s_0, .., s_{n-1})`
/// are at `sum_i s_i * stride_i` with `stride_{n-1} = 1` and `stride_i = stride_{i+1} *
/// card_{i+1}`. A BIF conditional table listed with the parents first and the child last has
/// exactly this layout, so CPTs become factors without reordering.
#[derive(Clone, Debug, PartialEq)]
pub struct Factor {
    vars: Vec<usize>,
    cards: Vec<usize>,
    log_values: Vec<f64>,
}

/// The digits (last fastest) of a flat index over `cards`: the joint state a table entry is for.
pub(crate) fn decode(mut index: usize, cards: &[usize]) -> Vec<usize> {
    let mut digits = vec![0; cards.len()];
    for i in (0..cards.len()).rev() {
        digits[i] = index % cards[i];
        index /= cards[i];
    }
    digits
}

/// The row of a CPT (or CPD table) for the joint state of `parents` in `states`, the first
/// parent slowest; `cards` and `states` are indexed by variable, as the network numbers them.
pub(crate) fn row_of(parents: &[usize], cards: &[usize], states: &[usize]) -> usize {
    parents.iter().fold(0, |r, &p| r * cards[p] + states[p])
}

/// Number of entries of a table with these cardinalities, refusing overflow and [`MAX_ENTRIES`].
fn table_size(cards: &[usize]) -> Result<usize> {
    match cards.iter().try_fold(1usize, |n, &c| n.checked_mul(c)) {
        Some(n) if n <= MAX_ENTRIES => Ok(n),
        _ => Err(invalid(format!("a factor over cardinalities {cards:?} exceeds {MAX_ENTRIES} entries"))),
    }
}

/// `ln(sum exp(x))` without overflow or underflow; all `-inf` (all zeros) gives `-inf`.
fn log_sum_exp(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = values.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + values.map(|x| (x - max).exp()).sum::<f64>().ln()
}

impl Factor {
    /// A factor from log values in the layout documented on [`Factor`]. Errors on mismatched
    /// lengths, repeated variables, zero cardinalities, and values that are NaN or `+inf`.
    pub fn new(vars: Vec<usize>, cards: Vec<usize>, log_values: Vec<f64>) -> Result<Self> {
        if vars.len() != cards.len() {
            return Err(invalid(format!("factor has {} variables but {} cardinalities", vars.len(), cards.len())));
        }
        if let Some(i) = (0..vars.len()).find(|&i| vars[..i].contains(&vars[i])) {
            return Err(invalid(format!("factor names variable {} twice", vars[i])));
        }
        if let Some(i) = cards.iter().position(|&c| c == 0) {
            return Err(invalid(format!("factor variable {} has cardinality 0", vars[i])));
        }
        let size = table_size(&cards)?;
        if log_values.len() != size {
            return Err(invalid(format!("factor over {cards:?} needs {size} values, got {}", log_values.len())));
        }
        if let Some(x) = log_values.iter().find(|x| x.is_nan() || **x == f64::INFINITY) {
            return Err(invalid(format!("factor log value {x} is not a log of a finite non-negative number")));
        }
        Ok(Self { vars, cards, log_values })
    }

    /// A factor from plain (non-negative, finite) values, such as a CPT's probabilities.
    pub fn from_values(vars: Vec<usize>, cards: Vec<usize>, values: &[f64]) -> Result<Self> {
        if let Some(p) = values.iter().find(|p| !(p.is_finite() && **p >= 0.0)) {
            return Err(invalid(format!("factor value {p} is not finite and non-negative")));
        }
        Self::new(vars, cards, values.iter().map(|p| p.ln()).collect())
    }

    /// The factor over no variables with value 1, the identity of [`Factor::product`].
    pub fn one() -> Self {
        Self { vars: Vec::new(), cards: Vec::new(), log_values: vec![0.0] }
    }

    pub fn vars(&self) -> &[usize] {
        &self.vars
    }

    pub fn cards(&self) -> &[usize] {
        &self.cards
    }

    pub fn log_values(&self) -> &[f64] {
        &self.log_values
    }

    /// The values out of log space, in the same layout.
    pub fn values(&self) -> Vec<f64> {
        self.log_values.iter().map(|x| x.exp()).collect()
    }

    pub fn contains(&self, var: usize) -> bool {
        self.vars.contains(&var)
    }

    /// `ln` of the sum of all entries: the log partition function.
    pub fn log_total(&self) -> f64 {
        log_sum_exp(self.log_values.iter().copied())
    }

    /// Position of `var` and the table seen as `[outer][card][inner]` around it.
    fn split(&self, var: usize, op: &str) -> Result<(usize, usize, usize, usize)> {
        let axis = self
            .vars
            .iter()
            .position(|&v| v == var)
            .ok_or_else(|| invalid(format!("cannot {op} variable {var}: the factor is over {:?}", self.vars)))?;
        let outer = self.cards[..axis].iter().product();
        let inner = self.cards[axis + 1..].iter().product();
        Ok((axis, outer, self.cards[axis], inner))
    }

    fn without_axis(&self, axis: usize, log_values: Vec<f64>) -> Self {
        let mut vars = self.vars.clone();
        let mut cards = self.cards.clone();
        vars.remove(axis);
        cards.remove(axis);
        Self { vars, cards, log_values }
    }

    /// The pointwise product (a sum of logs). The result's variables are this factor's, then
    /// the other's that this one lacks, in their order. Errors when a shared variable has
    /// different cardinalities.
    pub fn product(&self, other: &Factor) -> Result<Factor> {
        let mut vars = self.vars.clone();
        let mut cards = self.cards.clone();
        for (&v, &c) in other.vars.iter().zip(&other.cards) {
            match self.vars.iter().position(|&u| u == v) {
                Some(i) if self.cards[i] != c => {
                    return Err(invalid(format!(
                        "product: variable {v} has cardinality {} in one factor and {c} in the other",
                        self.cards[i]
                    )));
                }
                Some(_) => {}
                None => {
                    vars.push(v);
                    cards.push(c);
                }
            }
        }
        let size = table_size(&cards)?;
        let stride_a = strides_in(self, &vars);
        let stride_b = strides_in(other, &vars);
        let mut log_values = Vec::with_capacity(size);
        let mut digits = vec![0; vars.len()];
        let (mut a, mut b) = (0, 0);
        for _ in 0..size {
            log_values.push(self.log_values[a] + other.log_values[b]);
            // Odometer over the result's states, last variable fastest, carrying each input's
            // flat index along; after the last entry every digit wraps back to 0.
            for d in (0..vars.len()).rev() {
                digits[d] += 1;
                a += stride_a[d];
                b += stride_b[d];
                if digits[d] < cards[d] {
                    break;
                }
                digits[d] = 0;
                a -= stride_a[d] * cards[d];
                b -= stride_b[d] * cards[d];
            }
        }
        Ok(Factor { vars, cards, log_values })
    }

    /// Sums `var` out, by log-sum-exp so that no entry underflows.
    pub fn sum_out(&self, var: usize) -> Result<Factor> {
        let (axis, outer, card, inner) = self.split(var, "sum out")?;
        let mut log_values = Vec::with_capacity(outer * inner);
        let mut max = vec![0.0; inner];
        let mut sum = vec![0.0; inner];
        for block in self.log_values.chunks_exact(card * inner).take(outer) {
            // Two passes over contiguous rows (max, then the shifted sum) rather than one
            // strided pass per output entry.
            max.fill(f64::NEG_INFINITY);
            for row in block.chunks_exact(inner) {
                for (m, &x) in max.iter_mut().zip(row) {
                    *m = m.max(x);
                }
            }
            sum.fill(0.0);
            for row in block.chunks_exact(inner) {
                for ((s, &m), &x) in sum.iter_mut().zip(&max).zip(row) {
                    if m != f64::NEG_INFINITY {
                        *s += (x - m).exp();
                    }
                }
            }
            log_values.extend(max.iter().zip(&sum).map(|(&m, &s)| if m == f64::NEG_INFINITY { m } else { m + s.ln() }));
        }
        Ok(self.without_axis(axis, log_values))
    }

    /// Maximises `var` out: the max-product step of a most-probable-explanation search.
    pub fn max_out(&self, var: usize) -> Result<Factor> {
        let (axis, outer, card, inner) = self.split(var, "max out")?;
        let mut log_values = Vec::with_capacity(outer * inner);
        for block in self.log_values.chunks_exact(card * inner).take(outer) {
            let mut max = vec![f64::NEG_INFINITY; inner];
            for row in block.chunks_exact(inner) {
                for (m, &x) in max.iter_mut().zip(row) {
                    *m = m.max(x);
                }
            }
            log_values.extend(max);
        }
        Ok(self.without_axis(axis, log_values))
    }

    /// Conditions on hard evidence `var = state`: keeps that slice and drops the variable.
    pub fn reduce(&self, var: usize, state: usize) -> Result<Factor> {
        let (axis, outer, card, inner) = self.split(var, "reduce")?;
        if state >= card {
            return Err(invalid(format!("cannot reduce variable {var} to state {state}: it has {card} states")));
        }
        let mut log_values = Vec::with_capacity(outer * inner);
        for block in self.log_values.chunks_exact(card * inner).take(outer) {
            log_values.extend_from_slice(&block[state * inner..(state + 1) * inner]);
        }
        Ok(self.without_axis(axis, log_values))
    }

    /// The factor divided by its largest entry, and the log of that entry: a product of
    /// factors so scaled adds numbers near 0, where one of raw log densities (-5e15 under
    /// evidence at 1e6 standard deviations) would round every small term away. A factor
    /// whose entries are all 0 is returned as it is, with a log scale of minus infinity.
    pub fn scaled_to_max(mut self) -> (Factor, f64) {
        let top = self.log_values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if top > f64::NEG_INFINITY {
            self.log_values.iter_mut().for_each(|x| *x -= top);
        }
        (self, top)
    }

    /// The factor scaled to sum to 1, and the log of the sum it had (the log probability of
    /// the evidence, when the factor is a posterior before normalisation). Errors when every
    /// entry is zero, since nothing can then be normalised.
    pub fn normalized(&self) -> Result<(Factor, f64)> {
        let log_total = self.log_total();
        if log_total == f64::NEG_INFINITY {
            return Err(invalid(format!("cannot normalise the factor over {:?}: every entry is 0", self.vars)));
        }
        let log_values = self.log_values.iter().map(|x| x - log_total).collect();
        Ok((Factor { vars: self.vars.clone(), cards: self.cards.clone(), log_values }, log_total))
    }
}

/// For each of `vars`, the stride of that variable in `f`'s table (0 where `f` lacks it).
fn strides_in(f: &Factor, vars: &[usize]) -> Vec<usize> {
    let mut own = vec![0; f.vars.len()];
    let mut stride = 1;
    for i in (0..f.vars.len()).rev() {
        own[i] = stride;
        stride *= f.cards[i];
    }
    vars.iter().map(|v| f.vars.iter().position(|u| u == v).map_or(0, |i| own[i])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }

    /// f(A, B) with A binary and B ternary: row-major, B fastest.
    fn f_ab() -> Factor {
        Factor::from_values(vec![0, 1], vec![2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap()
    }

    #[test]
    fn layout_is_row_major_with_the_last_variable_fastest() {
        let f = f_ab();
        // (A=1, B=0) is the fourth entry.
        assert!((f.log_values()[3] - 4f64.ln()).abs() < 1e-15);
        close(&f.values(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn product_matches_hand_computed_table() {
        // g(B, C), B ternary, C binary.
        let g = Factor::from_values(vec![1, 2], vec![3, 2], &[1.0, 0.5, 2.0, 0.0, 3.0, 1.0]).unwrap();
        let h = f_ab().product(&g).unwrap();
        assert_eq!(h.vars(), &[0, 1, 2]);
        assert_eq!(h.cards(), &[2, 3, 2]);
        // h(a, b, c) = f(a, b) g(b, c).
        #[rustfmt::skip]
        let want = [
            1.0, 0.5, 4.0, 0.0, 9.0, 3.0,
            4.0, 2.0, 10.0, 0.0, 18.0, 6.0,
        ];
        close(&h.values(), &want);
        assert_eq!(h.log_values()[3], f64::NEG_INFINITY);
        // The other order gives the same function, laid out over (B, C, A).
        let k = g.product(&f_ab()).unwrap();
        assert_eq!(k.vars(), &[1, 2, 0]);
        close(&k.values(), &[1.0, 4.0, 0.5, 2.0, 4.0, 10.0, 0.0, 0.0, 9.0, 18.0, 3.0, 6.0]);
    }

    #[test]
    fn product_with_one_and_disjoint_scopes() {
        let f = f_ab();
        assert_eq!(Factor::one().product(&f).unwrap(), f);
        let c = Factor::from_values(vec![7], vec![2], &[0.25, 4.0]).unwrap();
        close(&f.product(&c).unwrap().values(), &[0.25, 4.0, 0.5, 8.0, 0.75, 12.0, 1.0, 16.0, 1.25, 20.0, 1.5, 24.0]);
    }

    #[test]
    fn product_refuses_mismatched_cardinalities() {
        let g = Factor::from_values(vec![1], vec![2], &[1.0, 1.0]).unwrap();
        let err = f_ab().product(&g).unwrap_err().to_string();
        assert!(err.contains("variable 1 has cardinality 3 in one factor and 2"), "{err}");
    }

    #[test]
    fn sum_out_each_axis() {
        let f = f_ab();
        let a = f.sum_out(0).unwrap();
        assert_eq!(a.vars(), &[1]);
        close(&a.values(), &[5.0, 7.0, 9.0]);
        let b = f.sum_out(1).unwrap();
        assert_eq!(b.vars(), &[0]);
        close(&b.values(), &[6.0, 15.0]);
        let all = b.sum_out(0).unwrap();
        assert!(all.vars().is_empty());
        close(&all.values(), &[21.0]);
        assert!(f.sum_out(5).is_err());
    }

    #[test]
    fn sum_out_keeps_zeros_exact_and_tiny_values_representable() {
        let zeros = Factor::from_values(vec![0, 1], vec![2, 2], &[0.0, 1.0, 0.0, 2.0]).unwrap();
        let s = zeros.sum_out(0).unwrap();
        assert_eq!(s.log_values()[0], f64::NEG_INFINITY);
        assert!((s.log_values()[1] - 3f64.ln()).abs() < 1e-15);
        // exp(-1000) underflows in linear space; log space sums it exactly.
        let tiny = Factor::new(vec![0], vec![2], vec![-1000.0, -1000.0]).unwrap();
        assert!((tiny.sum_out(0).unwrap().log_values()[0] - (-1000.0 + 2f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn max_out_each_axis() {
        let f = Factor::from_values(vec![0, 1], vec![2, 3], &[1.0, 6.0, 3.0, 4.0, 5.0, 2.0]).unwrap();
        close(&f.max_out(0).unwrap().values(), &[4.0, 6.0, 3.0]);
        close(&f.max_out(1).unwrap().values(), &[6.0, 5.0]);
    }

    #[test]
    fn reduce_keeps_the_observed_slice() {
        let f = f_ab();
        let a1 = f.reduce(0, 1).unwrap();
        assert_eq!(a1.vars(), &[1]);
        close(&a1.values(), &[4.0, 5.0, 6.0]);
        let b2 = f.reduce(1, 2).unwrap();
        assert_eq!(b2.vars(), &[0]);
        close(&b2.values(), &[3.0, 6.0]);
        assert!(f.reduce(1, 3).is_err());
        assert!(f.reduce(4, 0).is_err());
    }

    #[test]
    fn normalized_scales_to_one_and_reports_the_log_total() {
        let (n, log_total) = f_ab().normalized().unwrap();
        assert!((log_total - 21f64.ln()).abs() < 1e-15);
        close(&n.values(), &[1.0 / 21.0, 2.0 / 21.0, 3.0 / 21.0, 4.0 / 21.0, 5.0 / 21.0, 6.0 / 21.0]);
        let zero = Factor::from_values(vec![0], vec![2], &[0.0, 0.0]).unwrap();
        assert!(zero.normalized().unwrap_err().to_string().contains("every entry is 0"));
    }

    #[test]
    fn new_refuses_inconsistent_tables() {
        assert!(Factor::new(vec![0, 0], vec![2, 2], vec![0.0; 4]).is_err());
        assert!(Factor::new(vec![0], vec![0], vec![]).is_err());
        assert!(Factor::new(vec![0], vec![2], vec![0.0; 3]).is_err());
        assert!(Factor::new(vec![0], vec![2], vec![0.0, f64::NAN]).is_err());
        assert!(Factor::from_values(vec![0], vec![2], &[0.5, -0.1]).is_err());
        assert!(Factor::new(vec![0, 1], vec![1 << 20, 1 << 20], vec![]).is_err());
    }
}
