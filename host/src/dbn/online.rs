//! Online EM slice by slice while a sequence is tracked: stepwise EM (Cappé & Moulines 2009)
//! on fixed-lag smoothed statistics, the filter running on the parameters as they change.
//!
//! Each slice is filtered exactly with the current parameters. Once `lag` more slices have
//! been seen, the posterior family tables of the slice `lag` back given everything up to now
//! (the filter's belief before it, times the backward message from the slices after it) move
//! the running statistics: `S <- (1 - eta_k) S + eta_k s`, `eta_k = (k + 2)^-decay` for the
//! `k`-th slice counted. After a burn-in the parameters are re-estimated after every slice from
//! the average of `S` over the latter half of the updates (Polyak-Ruppert averaging: on a
//! 20,000-slice hidden chain one pass ended 14 nats from batch EM's log-likelihood with it
//! and 63 without), as rows of `m S + pseudo_count` normalised (`m` the slices counted, so the
//! Dirichlet prior weighs as in batch EM), and handed to the filter. Filtered statistics alone (lag 0)
//! are biased for hidden variables, whose posterior still moves with later slices; the lag
//! bounds that bias at `lag` extra propagations per slice. A first slice of a sequence counts
//! towards the prior's tables, every later one towards the transition's.

use std::collections::VecDeque;

use super::em::{EmOptions, m_step};
use super::exact::ExactFilter;
use super::model::Dbn;
use super::sequences::Slice;
use crate::runtime::{Result, invalid};

/// Running statistics of one set of CPTs (the prior's or the transition's) and how many
/// slices they have counted.
#[derive(Clone, Debug, Default)]
struct Running {
    tables: Vec<Vec<f64>>,
    /// The mean of `tables` over the second half of the updates so far (Polyak-Ruppert
    /// averaging, restarted whenever the count reaches a power of two).
    average: Vec<Vec<f64>>,
    counted: usize,
}

impl Running {
    fn update(&mut self, slice: Vec<Vec<f64>>, decay: f64) {
        if self.counted == 0 {
            self.tables = slice;
        } else {
            let eta = ((self.counted + 1) as f64).powf(-decay);
            for (acc, x) in self.tables.iter_mut().zip(&slice) {
                acc.iter_mut().zip(x).for_each(|(a, x)| *a = (1.0 - eta) * *a + eta * x);
            }
        }
        self.counted += 1;
        let k = self.counted;
        // Restarted at each power of two, so it averages the last half or more of the updates.
        let since = k - (1usize << k.ilog2()) + 1;
        if since == 1 {
            self.average = self.tables.clone();
        } else {
            let w = 1.0 / since as f64;
            for (acc, x) in self.average.iter_mut().zip(&self.tables) {
                acc.iter_mut().zip(x).for_each(|(a, x)| *a += w * (x - *a));
            }
        }
    }

    /// The averaged statistics as counts of `counted` slices.
    fn counts(&self) -> Vec<Vec<f64>> {
        let m = self.counted as f64;
        self.average.iter().map(|t| t.iter().map(|x| x * m).collect()).collect()
    }
}

/// A 2TBN learning its tables from the slices it filters (the graphs stay as given).
#[derive(Clone, Debug)]
pub struct OnlineEm {
    dbn: Dbn,
    cards: Vec<usize>,
    filter: ExactFilter,
    opts: EmOptions,
    /// Slices filtered and not yet counted, oldest first: the belief before each (`None` for
    /// a sequence's first slice) and its observation.
    window: VecDeque<(Option<Vec<f64>>, Slice)>,
    prior: Running,
    transition: Running,
}

impl OnlineEm {
    /// Starts from `init`'s tables. Errors as [`ExactFilter::new`] does, and on options EM
    /// refuses.
    pub fn new(init: &Dbn, opts: &EmOptions) -> Result<OnlineEm> {
        if !(opts.pseudo_count > 0.0 && opts.pseudo_count.is_finite()) {
            return Err(invalid(format!("pseudo-count {} must be positive", opts.pseudo_count)));
        }
        if !(opts.decay > 0.5 && opts.decay <= 1.0) {
            return Err(invalid(format!("online EM's decay {} must lie in (0.5, 1]", opts.decay)));
        }
        Ok(OnlineEm {
            filter: ExactFilter::new(init)?,
            cards: init.cardinalities(),
            dbn: init.clone(),
            opts: opts.clone(),
            window: VecDeque::new(),
            prior: Running::default(),
            transition: Running::default(),
        })
    }

    /// Filters one slice on the current tables and returns `log P(y_t | y_0..y_{t-1})` under
    /// them; counts the slice `lag` back and re-estimates. Errors on a bad observation (see
    /// [`Dbn::check_observations`]) and on evidence the current tables make impossible.
    pub fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        let observation = observation.to_vec();
        self.dbn.check_observations(std::slice::from_ref(&observation))?;
        let before = self.filter.belief_table().map(<[f64]>::to_vec);
        let log_z = self.filter.step(&observation)?;
        self.window.push_back((before, observation));
        if self.window.len() > self.opts.lag {
            self.count_oldest()?;
        }
        Ok(log_z)
    }

    /// Ends the sequence: the slices still in the window are counted (each given the rest of
    /// the sequence), and the next step starts a new sequence at the prior slice.
    pub fn end_sequence(&mut self) -> Result<()> {
        while !self.window.is_empty() {
            self.count_oldest()?;
        }
        self.filter.restart();
        Ok(())
    }

    /// The tables as learned so far.
    pub fn dbn(&self) -> &Dbn {
        &self.dbn
    }

    /// Every variable's filtered marginal after the last step (on the tables of that step).
    pub fn marginals(&self) -> &[Vec<f64>] {
        self.filter.marginals()
    }

    /// Counts the window's oldest slice and re-estimates once the burn-in is over.
    fn count_oldest(&mut self) -> Result<()> {
        let families = {
            let (before, _) = &self.window[0];
            self.filter.window_families(before.as_deref(), self.window.iter().map(|(_, o)| o.as_slice()))?
        };
        let (before, _) = self.window.pop_front().expect("the window holds the slice just counted");
        let (first, decay, pseudo) = (before.is_none(), self.opts.decay, self.opts.pseudo_count);
        if first {
            self.prior.update(families, decay);
            m_step(&mut self.dbn.prior, &self.prior.counts(), &self.cards, pseudo);
        } else {
            self.transition.update(families, decay);
            if self.transition.counted < self.opts.burn_in {
                return Ok(());
            }
            m_step(&mut self.dbn.transition, &self.transition.counts(), &self.cards, pseudo);
        }
        self.filter.retabulate(&self.dbn)
    }
}
