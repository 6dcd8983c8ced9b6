//! The explicit limits on what one input may make bel allocate or run: each is checked before
//! the memory is taken or the work starts, named in its error with the environment variable
//! that raises it, and listed in the README. Without them a 1 KB file could ask for 80 TB, a
//! counter typed with three zeros too many would run for days, and a gzip bomb would fill the
//! memory before the first line is parsed.

use super::{BelError, Result};

/// One limit: the environment variable that overrides it, its default and what it counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limit {
    pub var: &'static str,
    pub default: u64,
    /// What is counted, as the error says it ("entries in one table").
    pub unit: &'static str,
}

/// Entries of one probability table or clique (f64: 2 GiB at the default).
pub const TABLE_ENTRIES: Limit = Limit { var: "BEL_MAX_TABLE_ENTRIES", default: 1 << 28, unit: "entries in one table" };
/// Bytes of one input file after decompression.
/// The mesh readers of `bel-geometry` read the same variable, so the two constants live there.
pub const INPUT_BYTES: Limit = Limit {
    var: bel_geometry::io::INPUT_LIMIT_VAR,
    default: bel_geometry::io::INPUT_LIMIT_DEFAULT,
    unit: "bytes of input",
};
/// Particles of one filter (FastSLAM's or a DBN's).
pub const PARTICLES: Limit = Limit { var: "BEL_MAX_PARTICLES", default: 10_000_000, unit: "particles" };
/// Time steps sampled or simulated in one run.
pub const STEPS: Limit = Limit { var: "BEL_MAX_STEPS", default: 100_000_000, unit: "steps" };
/// Samples of one Monte Carlo estimate (likelihood weighting).
pub const SAMPLES: Limit = Limit { var: "BEL_MAX_SAMPLES", default: 1_000_000_000, unit: "samples" };
/// Iterations of one iterative method (EM, relinearisation).
pub const ITERATIONS: Limit = Limit { var: "BEL_MAX_ITERATIONS", default: 100_000, unit: "iterations" };
/// Nesting depth of one expression (parentheses, unary signs, powers, calls).
pub const EXPRESSION_DEPTH: Limit =
    Limit { var: "BEL_MAX_EXPRESSION_DEPTH", default: 256, unit: "levels of nesting in one expression" };

/// Every limit, for the README and for `bel info`.
pub const ALL: [Limit; 7] = [TABLE_ENTRIES, INPUT_BYTES, PARTICLES, STEPS, SAMPLES, ITERATIONS, EXPRESSION_DEPTH];

impl Limit {
    /// The limit in force: the environment variable when it is set to a number, else the
    /// default. A variable that is set but not a positive number is an error, not ignored.
    pub fn value(&self) -> Result<u64> {
        self.given_setting(std::env::var(self.var).ok().as_deref())
    }

    /// The limit given the environment variable's text, `None` when it is unset.
    fn given_setting(&self, text: Option<&str>) -> Result<u64> {
        match text {
            None => Ok(self.default),
            Some(text) => {
                text.trim().parse::<u64>().ok().filter(|&n| n > 0).ok_or_else(|| {
                    BelError::InvalidInput(format!("{}={text:?} is not a positive whole number", self.var))
                })
            }
        }
    }

    /// Errors when `count` (of `what`, e.g. "the CPT of X") exceeds the limit; the message
    /// names the limit and how to raise it. `None` stands for a count past `u64`.
    pub fn check(&self, count: Option<u64>, what: &str) -> Result<()> {
        let limit = self.value()?;
        match count {
            Some(n) if n <= limit => Ok(()),
            Some(n) => Err(BelError::InvalidInput(format!(
                "{what} needs {n} {}, above the limit of {limit}; set {} to raise it",
                self.unit, self.var
            ))),
            None => Err(BelError::InvalidInput(format!(
                "{what} needs more {} than a 64-bit count holds (the limit is {limit}, set by {})",
                self.unit, self.var
            ))),
        }
    }

    /// [`Limit::check`] of a `usize` count.
    pub fn check_usize(&self, count: usize, what: &str) -> Result<()> {
        self.check(u64::try_from(count).ok(), what)
    }
}

/// The product of `factors` (a table's cardinalities), `None` past `u64`.
pub fn checked_product(factors: impl IntoIterator<Item = usize>) -> Option<u64> {
    factors.into_iter().try_fold(1u64, |acc, k| acc.checked_mul(u64::try_from(k).ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_count_over_the_limit_names_the_limit_and_its_variable() {
        assert!(TABLE_ENTRIES.check(Some(1 << 20), "the CPT of X").is_ok());
        let err = TABLE_ENTRIES.check(Some(1 << 40), "the CPT of X").unwrap_err().to_string();
        assert!(err.contains("the CPT of X") && err.contains("BEL_MAX_TABLE_ENTRIES") && err.contains("268435456"));
        let err = TABLE_ENTRIES.check(checked_product([10; 40]), "the CPT of Y").unwrap_err().to_string();
        assert!(err.contains("64-bit") && err.contains("the CPT of Y"), "{err}");
        assert_eq!(checked_product([2, 3, 4]), Some(24));
    }

    #[test]
    fn an_override_replaces_the_default_and_one_that_is_not_a_number_is_an_error() {
        assert_eq!(PARTICLES.given_setting(None).unwrap(), PARTICLES.default);
        assert_eq!(PARTICLES.given_setting(Some(" 12 ")).unwrap(), 12);
        for bad in ["lots", "0", "-3", ""] {
            assert!(PARTICLES.given_setting(Some(bad)).unwrap_err().to_string().contains("BEL_MAX_PARTICLES"), "{bad}");
        }
    }
}
