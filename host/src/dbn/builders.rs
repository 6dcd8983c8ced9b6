//! Seeded 2TBNs on the BAT and WATER structures that Boyen & Koller (UAI-98) used, read from
//! `data/bayesian-networks/dbn/` (Kevin Murphy's BNT node and edge lists, see that folder's
//! README). BNT, like the paper, fills the structures with random CPTs, so only the graphs are
//! real; the tables here come from a seed by the procedure of [`from_structure`].

use bel_kernels::philox;
use serde_json::Value;

use super::hybrid::{ContinuousVar, GaussianCpd, HybridDbn, SoftmaxSensor};
use super::model::{Dbn, SliceVar, TemporalCpt};
use crate::pgm::model::augmented::Softmax;
use crate::pgm::model::clg::LinearGaussian;
use crate::runtime::{Result, invalid};

const BAT: &str = include_str!("../../../data/bayesian-networks/dbn/bat_structure.json");
const WATER: &str = include_str!("../../../data/bayesian-networks/dbn/water_2tbn_structure.json");

/// The BATmobile DBN (28 binary variables per slice, 10 of them sensors, a 10-variable
/// interface) with tables from `seed`.
pub fn bat(seed: u64) -> Result<Dbn> {
    from_structure(BAT, "bat_structure.json", seed)
}

/// The 12-variable 2TBN of WATER (8 hidden, 4 sensors) with tables from `seed`.
pub fn water(seed: u64) -> Result<Dbn> {
    from_structure(WATER, "water_2tbn_structure.json", seed)
}

/// A uniform on (0, 1), never 0, so that its log is finite.
fn uniform(bits: u32) -> f64 {
    (f64::from(bits) + 0.5) / 4294967296.0
}

/// A 2TBN from a structure file (`nodes_per_slice`, `arity`, `observed`,
/// `intra_slice_edges`, `inter_slice_edges_from_t_to_t_plus_1`; edges as `[parent, child]`)
/// with tables drawn from `seed`. States are named `s0, s1, ..`; a variable's parents are
/// listed in the order of the edge lists.
///
/// Every row of every table mixes a structured part with a random one, so that the dynamics
/// look like a monitored system rather than noise:
/// - a random row `r` is Dirichlet(1, .., 1): `w_i = -ln u_i`, normalised;
/// - in the transition, a variable with a persistence arc (itself in the previous slice) keeps
///   its previous value with probability `keep` and otherwise follows `r`:
///   `keep * onehot(previous value) + (1 - keep) * r`, `keep` uniform in [0.90, 0.97] per row;
/// - an observed variable (a sensor) with a same-slice parent of its own cardinality reports
///   the first such parent's value with probability `accuracy` uniform in [0.85, 0.95] per row
///   (so that other parents, such as BAT's `SensorValid`, change how reliable it is), else `r`;
/// - every other row is `r`.
///
/// The uniforms are Philox words (`bel_kernels::philox`) keyed by `seed`: stream 1 for the
/// prior slice and 2 for the transition, counter = the variable's index, draw index
/// `row * (k + 1) + i` for the `k` Dirichlet weights (`i < k`) and `row * (k + 1) + k` for
/// `keep` or `accuracy`, word 0 each time; a seed therefore gives the same network everywhere.
/// Errors name `source` and what is wrong in the file.
pub fn from_structure(text: &str, source: &str, seed: u64) -> Result<Dbn> {
    let bad = |what: String| invalid(format!("{source}: {what}"));
    let top: Value = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let strings = |v: &Value, what: &str| -> Result<Vec<String>> {
        v.as_array()
            .ok_or_else(|| bad(format!("{what} is not a list")))?
            .iter()
            .map(|s| s.as_str().map(str::to_string).ok_or_else(|| bad(format!("{what} holds a non-string"))))
            .collect()
    };
    let names = strings(&top["nodes_per_slice"], "nodes_per_slice")?;
    let observed = strings(&top["observed"], "observed")?;
    let index = |name: &str, what: &str| {
        names.iter().position(|n| n == name).ok_or_else(|| bad(format!("{what} names {name}, which is not a node")))
    };
    let edges = |key: &str| -> Result<Vec<(usize, usize)>> {
        top[key]
            .as_array()
            .ok_or_else(|| bad(format!("{key} is not a list")))?
            .iter()
            .map(|e| {
                let pair = strings(e, key)?;
                match pair.as_slice() {
                    [a, b] => Ok((index(a, key)?, index(b, key)?)),
                    _ => Err(bad(format!("{key} has an edge {pair:?} that is not a pair"))),
                }
            })
            .collect()
    };
    let intra = edges("intra_slice_edges")?;
    let inter = edges("inter_slice_edges_from_t_to_t_plus_1")?;
    for name in &observed {
        index(name, "observed")?;
    }
    let mut variables = Vec::with_capacity(names.len());
    for name in &names {
        let k = top["arity"][name]
            .as_u64()
            .filter(|&k| k >= 1)
            .ok_or_else(|| bad(format!("arity of {name} is missing or not a positive integer")))?;
        variables.push(SliceVar {
            name: name.clone(),
            states: (0..k).map(|s| format!("s{s}")).collect(),
            observed: observed.contains(name),
        });
    }
    let cards: Vec<usize> = variables.iter().map(|v| v.states.len()).collect();
    let key = philox::key(seed);
    let mut prior = Vec::with_capacity(names.len());
    let mut transition = Vec::with_capacity(names.len());
    for v in 0..names.len() {
        let current: Vec<usize> = intra.iter().filter(|e| e.1 == v).map(|e| e.0).collect();
        let previous: Vec<usize> = inter.iter().filter(|e| e.1 == v).map(|e| e.0).collect();
        for (stream, previous) in [(1u32, Vec::new()), (2u32, previous)] {
            let parents: Vec<usize> = previous.iter().chain(&current).copied().collect();
            let k = cards[v];
            let rows: usize = parents.iter().map(|&p| cards[p]).product();
            let persists = previous.iter().position(|&p| p == v);
            let reports = current.iter().position(|&p| cards[p] == k).filter(|_| variables[v].observed);
            let mut table = Vec::with_capacity(rows * k);
            for row in 0..rows {
                // The parents' states of this row, first parent slowest.
                let mut states = vec![0; parents.len()];
                let mut rest = row;
                for (s, &p) in states.iter_mut().zip(&parents).rev() {
                    *s = rest % cards[p];
                    rest /= cards[p];
                }
                let u = |i: usize| {
                    uniform(philox::draw(key, stream, philox::counter_words(v as u64), (row * (k + 1) + i) as u32)[0])
                };
                let w: Vec<f64> = (0..k).map(|i| -u(i).ln()).collect();
                let total: f64 = w.iter().sum();
                let mut r: Vec<f64> = w.iter().map(|x| x / total).collect();
                let structured = match (persists, reports) {
                    (Some(i), _) => Some((0.90 + 0.07 * u(k), states[i])),
                    (None, Some(i)) => Some((0.85 + 0.10 * u(k), states[previous.len() + i])),
                    _ => None,
                };
                if let Some((p, state)) = structured {
                    for (j, x) in r.iter_mut().enumerate() {
                        *x = (1.0 - p) * *x + if j == state { p } else { 0.0 };
                    }
                }
                table.extend(r);
            }
            let cpt = TemporalCpt { previous, current: current.clone(), table };
            if stream == 1 { prior.push(cpt) } else { transition.push(cpt) }
        }
    }
    let name = top["name"].as_str().unwrap_or("dbn").to_string();
    let dbn = Dbn { name, variables, prior, transition };
    dbn.validate().map_err(|e| bad(e.to_string()))?;
    Ok(dbn)
}

/// A regression `intercept + coefficients . parents + N(0, variance)`.
fn lg(intercept: f64, coefficients: Vec<f64>, variance: f64) -> LinearGaussian {
    LinearGaussian { intercept, coefficients, variance }
}

/// A linear-Gaussian CPD (no nonlinear terms) over the given parents, one regression per
/// discrete parent state.
fn cpd(discrete: Vec<usize>, previous: Vec<usize>, current: Vec<usize>, table: Vec<LinearGaussian>) -> GaussianCpd {
    GaussianCpd { discrete, previous, current, table, nonlinear: vec![] }
}

/// A switching linear dynamical system: a target on a line whose manoeuvre `Mode` (cruise,
/// accelerate, brake; it keeps its mode with probability 0.9 per step) sets the acceleration
/// of `Velocity` (0, +0.5, -0.5 per step, noise variance 0.01), `Position` integrates the
/// previous velocity (noise variance 0.001), and a range sensor `Measured` sees the position
/// with noise variance 0.25. Written to `data/bayesian-networks/dbn/manoeuvring_target.json`.
pub fn manoeuvring_target() -> HybridDbn {
    let stay: Vec<f64> = (0..3).flat_map(|from| (0..3).map(move |to| if to == from { 0.9 } else { 0.05 })).collect();
    let mode = SliceVar {
        name: "Mode".into(),
        states: vec!["cruise".into(), "accelerate".into(), "brake".into()],
        observed: false,
    };
    let discrete = Dbn {
        name: "manoeuvring_target".into(),
        variables: vec![mode],
        prior: vec![TemporalCpt { previous: vec![], current: vec![], table: vec![0.8, 0.1, 0.1] }],
        transition: vec![TemporalCpt { previous: vec![0], current: vec![], table: stay }],
    };
    let (velocity, position) = (0, 1);
    let continuous = vec![
        ContinuousVar {
            name: "Velocity".into(),
            observed: false,
            prior: cpd(vec![], vec![], vec![], vec![lg(0.0, vec![], 1.0)]),
            transition: cpd(
                vec![0],
                vec![velocity],
                vec![],
                [0.0, 0.5, -0.5].iter().map(|&a| lg(a, vec![1.0], 0.01)).collect(),
            ),
        },
        ContinuousVar {
            name: "Position".into(),
            observed: false,
            prior: cpd(vec![], vec![], vec![], vec![lg(0.0, vec![], 1.0)]),
            transition: cpd(vec![], vec![position, velocity], vec![], vec![lg(0.0, vec![1.0, 1.0], 0.001)]),
        },
        ContinuousVar {
            name: "Measured".into(),
            observed: true,
            prior: cpd(vec![], vec![], vec![position], vec![lg(0.0, vec![1.0], 0.25)]),
            transition: cpd(vec![], vec![], vec![position], vec![lg(0.0, vec![1.0], 0.25)]),
        },
    ];
    HybridDbn { discrete, continuous, softmax: Vec::new() }
}

/// Two coupled tanks with 3 persistent component faults and 2 persistent sensor faults, the
/// seed's diagnosis setting in small (written to `data/bayesian-networks/dbn/two_tanks.json`).
/// Per step of 1 s: tank 1 takes the pump's inflow (0.2 m/s, 0.06 when `Pump` is degraded)
/// and passes `0.1 (h1 - h2)` to tank 2 through the valve (a fifth of that when `Valve` is
/// clogged); tank 2 drains `0.05 h2` (three times that with a `Leak`). Sensors read the
/// levels with noise variance 0.0025; `Bias1` adds 0.3 m to the first, `Stuck2` freezes the
/// second at 0.5 m. Every fault starts with probability 0.02 per step and then stays.
pub fn two_tanks() -> HybridDbn {
    let fault = |name: &str| SliceVar { name: name.into(), states: vec!["ok".into(), "fault".into()], observed: false };
    let names = ["Pump", "Valve", "Leak", "Bias1", "Stuck2"];
    let discrete = Dbn {
        name: "two_tanks".into(),
        variables: names.iter().map(|n| fault(n)).collect(),
        prior: names.iter().map(|_| TemporalCpt { previous: vec![], current: vec![], table: vec![1.0, 0.0] }).collect(),
        transition: (0..names.len())
            .map(|v| TemporalCpt { previous: vec![v], current: vec![], table: vec![0.98, 0.02, 0.0, 1.0] })
            .collect(),
    };
    let (pump, valve, leak, bias1, stuck2) = (0, 1, 2, 3, 4);
    let (h1, h2) = (0, 1);
    let level0 = |mean: f64| GaussianCpd {
        discrete: vec![],
        previous: vec![],
        current: vec![],
        table: vec![lg(mean, vec![], 0.01)],
        nonlinear: vec![],
    };
    // h1' = h1 + inflow - k (h1 - h2); rows over (Pump, Valve), the first slowest.
    let tank1 = (0..4)
        .map(|row| {
            let inflow = if row / 2 == 1 { 0.06 } else { 0.2 };
            let k = if row % 2 == 1 { 0.02 } else { 0.1 };
            lg(inflow, vec![1.0 - k, k], 1e-4)
        })
        .collect();
    // h2' = h2 + k (h1 - h2) - drain h2; rows over (Valve, Leak).
    let tank2 = (0..4)
        .map(|row| {
            let k = if row / 2 == 1 { 0.02 } else { 0.1 };
            let drain = if row % 2 == 1 { 0.15 } else { 0.05 };
            lg(0.0, vec![k, 1.0 - k - drain], 1e-4)
        })
        .collect();
    let sensor = |discrete: Vec<usize>, parent: usize, table: Vec<LinearGaussian>| GaussianCpd {
        discrete,
        previous: vec![],
        current: vec![parent],
        table,
        nonlinear: vec![],
    };
    let y1 = vec![lg(0.0, vec![1.0], 0.0025), lg(0.3, vec![1.0], 0.0025)];
    let y2 = vec![lg(0.0, vec![1.0], 0.0025), lg(0.5, vec![0.0], 0.0025)];
    let continuous = vec![
        ContinuousVar {
            name: "Level1".into(),
            observed: false,
            prior: level0(2.0),
            transition: GaussianCpd {
                discrete: vec![pump, valve],
                previous: vec![h1, h2],
                current: vec![],
                table: tank1,
                nonlinear: vec![],
            },
        },
        ContinuousVar {
            name: "Level2".into(),
            observed: false,
            prior: level0(1.0),
            transition: GaussianCpd {
                discrete: vec![valve, leak],
                previous: vec![h1, h2],
                current: vec![],
                table: tank2,
                nonlinear: vec![],
            },
        },
        ContinuousVar {
            name: "Sensor1".into(),
            observed: true,
            prior: sensor(vec![bias1], h1, y1.clone()),
            transition: sensor(vec![bias1], h1, y1),
        },
        ContinuousVar {
            name: "Sensor2".into(),
            observed: true,
            prior: sensor(vec![stuck2], h2, y2.clone()),
            transition: sensor(vec![stuck2], h2, y2),
        },
    ];
    HybridDbn { discrete, continuous, softmax: Vec::new() }
}

/// The delayed-evidence case of the hybrid trackers' tests: a persistent `Fault` (onset
/// probability 0.05 per step) sets a hidden `Stage0` to 1 instead of 0; `Stage1` ..
/// `Stage{delay}` each copy the previous stage of the previous step, and `Sensor` reads the
/// last stage with noise variance 0.01, so the fault's signature shows `delay` steps after
/// its onset. The stages' noise variance is 1e-4.
pub fn delayed_fault(delay: usize) -> HybridDbn {
    let discrete = Dbn {
        name: format!("delayed_fault_{delay}"),
        variables: vec![SliceVar { name: "Fault".into(), states: vec!["ok".into(), "fault".into()], observed: false }],
        prior: vec![TemporalCpt { previous: vec![], current: vec![], table: vec![1.0, 0.0] }],
        transition: vec![TemporalCpt { previous: vec![0], current: vec![], table: vec![0.95, 0.05, 0.0, 1.0] }],
    };
    let by_fault = || cpd(vec![0], vec![], vec![], vec![lg(0.0, vec![], 1e-4), lg(1.0, vec![], 1e-4)]);
    let mut continuous =
        vec![ContinuousVar { name: "Stage0".into(), observed: false, prior: by_fault(), transition: by_fault() }];
    for s in 1..=delay {
        continuous.push(ContinuousVar {
            name: format!("Stage{s}"),
            observed: false,
            prior: cpd(vec![], vec![], vec![], vec![lg(0.0, vec![], 1e-4)]),
            transition: cpd(vec![], vec![s - 1], vec![], vec![lg(0.0, vec![1.0], 1e-4)]),
        });
    }
    let read = || cpd(vec![], vec![], vec![delay], vec![lg(0.0, vec![1.0], 0.01)]);
    continuous.push(ContinuousVar { name: "Sensor".into(), observed: true, prior: read(), transition: read() });
    HybridDbn { discrete, continuous, softmax: Vec::new() }
}

/// A tank seen through a float switch, the bundled case of a softmax sensor: a persistent
/// `Leak` (onset 0.02 per step) drains the hidden `Level` (`Level' = 0.8 Level + 2` intact,
/// `+ 0.4` leaking, noise variance 0.01; the steady levels are 10 and 2), an `Outflow` meter
/// reads `0.1 Level` with noise variance 0.09, and a `HighSwitch` float switch is `on` with
/// probability `sigmoid(5 (Level - 9))`. The meter alone tells a leak slowly; the switch
/// drops within a step or two of one.
pub fn float_switch() -> HybridDbn {
    let discrete = Dbn {
        name: "float_switch".into(),
        variables: vec![SliceVar { name: "Leak".into(), states: vec!["no".into(), "yes".into()], observed: false }],
        prior: vec![TemporalCpt { previous: vec![], current: vec![], table: vec![1.0, 0.0] }],
        transition: vec![TemporalCpt { previous: vec![0], current: vec![], table: vec![0.98, 0.02, 0.0, 1.0] }],
    };
    let level = ContinuousVar {
        name: "Level".into(),
        observed: false,
        prior: cpd(vec![], vec![], vec![], vec![lg(10.0, vec![], 0.04)]),
        transition: cpd(vec![0], vec![0], vec![], vec![lg(2.0, vec![0.8], 0.01), lg(0.4, vec![0.8], 0.01)]),
    };
    let read = || cpd(vec![], vec![], vec![0], vec![lg(0.0, vec![0.1], 0.09)]);
    let outflow = ContinuousVar { name: "Outflow".into(), observed: true, prior: read(), transition: read() };
    let switch = SoftmaxSensor {
        name: "HighSwitch".into(),
        states: vec!["off".into(), "on".into()],
        discrete: vec![],
        continuous: vec![0],
        table: vec![Softmax { weights: vec![0.0, 5.0], bias: vec![0.0, -45.0] }],
    };
    HybridDbn { discrete, continuous: vec![level, outflow], softmax: vec![switch] }
}

/// A seeded random hybrid 2TBN for tests: `discrete` binary variables, each persistent (it
/// keeps its state with probability 0.8-0.98, slice 0 drawn from a random prior) and each
/// after the first with the previous variable as a current parent; `continuous` hidden
/// variables, each a regression on one random discrete parent (an intercept per state in
/// [-1, 1]), its own previous value (coefficient 0.5-1), the previous variable's previous
/// value and, every other one, the previous variable's current value (coefficients in
/// [-0.3, 0.3]), noise variance 0.01-0.1; and a sensor per hidden variable reading it with
/// noise variance 0.05-0.2, the last sensor with a bias of 0.5 set by the first discrete
/// variable. Every number comes from a Philox sequence keyed by `seed`.
pub fn random_hybrid(seed: u64, discrete: usize, continuous: usize) -> HybridDbn {
    let mut rng = philox::Sequence::new(seed ^ 0x7261_6e64_6879_6200);
    let variables = (0..discrete)
        .map(|v| SliceVar { name: format!("D{v}"), states: vec!["a".into(), "b".into()], observed: false })
        .collect();
    let mut prior = Vec::new();
    let mut transition = Vec::new();
    for v in 0..discrete {
        let current: Vec<usize> = if v > 0 { vec![v - 1] } else { vec![] };
        let rows = 1 << current.len();
        let row = |rng: &mut philox::Sequence| {
            let p = rng.range(0.1, 0.9);
            [p, 1.0 - p]
        };
        prior.push(TemporalCpt {
            previous: vec![],
            current: current.clone(),
            table: (0..rows).flat_map(|_| row(&mut rng)).collect(),
        });
        // Rows over (previous self, current parent), the first slowest; the state is kept with
        // probability `stay`, whatever the current parent says.
        let table = (0..2 * rows)
            .flat_map(|r| {
                let stay = rng.range(0.8, 0.98);
                if r / rows == 0 { [stay, 1.0 - stay] } else { [1.0 - stay, stay] }
            })
            .collect();
        transition.push(TemporalCpt { previous: vec![v], current, table });
    }
    let discrete_part = Dbn { name: format!("random_hybrid_{seed}"), variables, prior, transition };
    let mut vars = Vec::new();
    for c in 0..continuous {
        let parent = (discrete > 0).then(|| rng.below(discrete as u64) as usize);
        let states = if parent.is_some() { 2 } else { 1 };
        let variance = rng.range(0.01, 0.1);
        let prior_table = (0..states).map(|_| lg(rng.range(-1.0, 1.0), vec![], 0.5)).collect();
        let mut previous = vec![c];
        let mut current = Vec::new();
        if c > 0 {
            previous.push(c - 1);
            if c % 2 == 0 {
                current.push(c - 1);
            }
        }
        let table = (0..states)
            .map(|_| {
                let mut k = vec![rng.range(0.5, 1.0)];
                k.extend((1..previous.len() + current.len()).map(|_| rng.range(-0.3, 0.3)));
                lg(rng.range(-1.0, 1.0), k, variance)
            })
            .collect();
        let discrete_parents: Vec<usize> = parent.into_iter().collect();
        vars.push(ContinuousVar {
            name: format!("X{c}"),
            observed: false,
            prior: GaussianCpd {
                discrete: discrete_parents.clone(),
                previous: vec![],
                current: vec![],
                table: prior_table,
                nonlinear: vec![],
            },
            transition: GaussianCpd { discrete: discrete_parents, previous, current, table, nonlinear: vec![] },
        });
    }
    for c in 0..continuous {
        let noise = rng.range(0.05, 0.2);
        let biased = c + 1 == continuous && discrete > 0;
        let table: Vec<LinearGaussian> = if biased {
            vec![lg(0.0, vec![1.0], noise), lg(0.5, vec![1.0], noise)]
        } else {
            vec![lg(0.0, vec![1.0], noise)]
        };
        let cpd = GaussianCpd {
            discrete: if biased { vec![0] } else { vec![] },
            previous: vec![],
            current: vec![c],
            table,
            nonlinear: vec![],
        };
        vars.push(ContinuousVar { name: format!("Y{c}"), observed: true, prior: cpd.clone(), transition: cpd });
    }
    HybridDbn { discrete: discrete_part, continuous: vars, softmax: Vec::new() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bat_and_water_have_the_published_structure() {
        let bat = bat(1).unwrap();
        assert_eq!(bat.variables.len(), 28);
        assert_eq!(bat.variables.iter().filter(|v| v.observed).count(), 10);
        let intra: usize = bat.transition.iter().map(|c| c.current.len()).sum();
        let inter: usize = bat.transition.iter().map(|c| c.previous.len()).sum();
        assert_eq!((intra, inter), (26, 16));
        let names: Vec<&str> = bat.interface().iter().map(|&v| bat.variables[v].name.as_str()).collect();
        assert_eq!(
            names,
            ["LeftClr", "RightClr", "LatAct", "Xdot", "InLane", "FwdAct", "Ydot", "Stopped", "EngStatus", "FBStatus"]
        );
        let water = water(1).unwrap();
        assert_eq!(water.variables.len(), 12);
        assert_eq!(water.interface(), (0..8).collect::<Vec<_>>());
        assert_eq!(water.transition.iter().map(|c| c.previous.len()).sum::<usize>(), 22);
    }

    #[test]
    fn tables_follow_the_documented_procedure_and_the_seed() {
        let a = bat(11).unwrap();
        assert_eq!(a, bat(11).unwrap());
        assert_ne!(a, bat(12).unwrap());
        let ydot = a.variable_index("Ydot").unwrap();
        let cpt = &a.transition[ydot];
        // Ydot's parents: Ydot (previous), then FwdAct and EngStatus (current); each row keeps
        // the previous value with probability in [0.90, 0.97].
        assert_eq!(cpt.previous, vec![ydot]);
        for (row, p) in cpt.table.chunks_exact(2).enumerate() {
            let previous = row / 4;
            assert!(p[previous] >= 0.90 && p[1 - previous] <= 0.10, "row {row}: {p:?}");
        }
        // A sensor reports its parent's value with probability at least 0.85: LeftClrSens given
        // LeftClr.
        let sens = a.variable_index("LeftClrSens").unwrap();
        for (row, p) in a.transition[sens].table.chunks_exact(2).enumerate() {
            assert!(p[row] >= 0.85 && p[1 - row] <= 0.15, "row {row}: {p:?}");
        }
        let err = from_structure("{\"nodes_per_slice\": [\"A\"], \"observed\": [\"B\"]}", "s.json", 1).unwrap_err();
        assert!(err.to_string().contains("s.json: "), "{err}");
    }
}
