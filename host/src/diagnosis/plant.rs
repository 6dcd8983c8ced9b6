//! An RWGS-like plant as a hybrid 2TBN (the seed's section 1.3; Lerner, Koller et al., UAI
//! 2002). NASA's Reverse Water Gas Shift rig turns CO2 and H2 into CO and H2O over a heated
//! catalyst, condenses the water and electrolyses it to O2, and drives a recycle loop with a
//! compressor through a membrane. Its data are not public, so this is a simulated plant with
//! the same structure, built component by component. One slow step is 10 s.
//!
//! **Components** (hidden continuous state, then what reads it):
//! - *Gas supply*: the CO2 and H2 flow controllers, `FCO2` and `FH2` (mol/s), first-order
//!   towards their set points 1 and 3; a failed CO2 controller (`FlowController`) lets its
//!   flow decay to 0. Read by `yFCO2`, `yFH2`.
//! - *Heated reactor*: heater power `Q` (kW, set point 8 in `run` mode, 4 in `hold`, decaying
//!   to 0 after a `Heater` shutdown) heats a catalyst bed of `zones` zones `T1..` (°C), each
//!   exchanging heat with the zone upstream (the first with the 350 °C inlet gas), losing heat
//!   to 25 °C surroundings and cooled by the endothermic reaction. The reaction rate `R`
//!   (mol/s) is Arrhenius-like in the middle zone's temperature and proportional to the loop's
//!   CO2 fraction `X`: `R = 2.5 X exp(4000/673 - 4000/(T + 273))`, a nonlinear CPD taken by
//!   the hybrid filters' quadrature. A thermocouple `yT<z>` per zone; the middle one can stick
//!   (`Thermocouple`: it repeats its last reading).
//! - *Recycle loop*: the compressor (efficiency `Eta`, mean-reverting to 1; a degraded
//!   compressor loses 0.01 per step, the slow fault) draws from the suction node `Ps` and
//!   delivers to the discharge node `Pd` (kPa); the membrane's recycle valve (conductance 0.1,
//!   0.02 when `RecycleValve` sticks) returns gas from `Pd` to `Ps`, and the product stream
//!   leaves `Pd` towards the condenser. The node pressures settle within a fraction of a slow
//!   step: the fast time scale, see [`FastLoop`]. Compressor flow `Fc` and recycle flow `Fm`
//!   follow from the pressures. Read by `yPs`, `yPd` (biased by 15 kPa when `PressureSensor`
//!   is faulty, and noisier when the compressor is degraded: noise that depends on the
//!   state), `yFc`.
//! - *Composition*: `X` rises with the CO2 feed and falls with the reaction; an analyser `yX`.
//! - *Condenser, separator and electrolyser*: the separator's water level `W` (cm) gains the
//!   reaction's water and loses what the electrolyser takes, `E`, which follows the water
//!   production unless the `Electrolyser` fails; the O2 stream `O2 = E / 2`. Read by `yW`,
//!   `yE`, `yO2`.
//!
//! **Discrete variables**: the seven faults above (persistent: once on, on for good, onset
//! probability [`PlantConfig::onset`] per step) and the controller's `Mode` (run / hold),
//! which the operator sets and the sequences give as evidence. With the default 77 zones the
//! slice holds 8 discrete and 22 + 2 x 77 = 176 continuous variables, the seed's sizes;
//! [`PlantConfig::zones`] scales the plant, and [`PlantConfig::faults`] keeps a subset of the
//! faults (a reduced plant the exact filter can track).

use super::fast_loop::FastLoop;
use crate::dbn::hybrid::{ContinuousVar, GaussianCpd, HybridDbn};
use crate::dbn::model::{Dbn, SliceVar, TemporalCpt};
use crate::pgm::model::clg::LinearGaussian;
use crate::pgm::model::expression::Expr;
use crate::runtime::{Result, invalid, limits};

/// The plant's component faults, in the order of its discrete variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fault {
    Heater,
    Compressor,
    RecycleValve,
    FlowController,
    PressureSensor,
    Thermocouple,
    Electrolyser,
}

impl Fault {
    pub const ALL: [Fault; 7] = [
        Fault::Heater,
        Fault::Compressor,
        Fault::RecycleValve,
        Fault::FlowController,
        Fault::PressureSensor,
        Fault::Thermocouple,
        Fault::Electrolyser,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Fault::Heater => "Heater",
            Fault::Compressor => "Compressor",
            Fault::RecycleValve => "RecycleValve",
            Fault::FlowController => "FlowController",
            Fault::PressureSensor => "PressureSensor",
            Fault::Thermocouple => "Thermocouple",
            Fault::Electrolyser => "Electrolyser",
        }
    }

    /// The name of the variable's fault state.
    pub fn state(self) -> &'static str {
        match self {
            Fault::Heater => "shutdown",
            Fault::Compressor => "degraded",
            Fault::RecycleValve | Fault::Thermocouple => "stuck",
            Fault::FlowController | Fault::Electrolyser => "failed",
            Fault::PressureSensor => "biased",
        }
    }

    pub fn parse(name: &str) -> Result<Fault> {
        Fault::ALL.into_iter().find(|f| f.name().eq_ignore_ascii_case(name)).ok_or_else(|| {
            invalid(format!("unknown plant fault {name:?}: expected one of {}", Fault::ALL.map(Fault::name).join(", ")))
        })
    }
}

/// How the fast pressure equilibria enter each slow step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeScales {
    /// The node pressures are the equilibrium of the loop at the slice's slow state, found by
    /// [`FastLoop::equilibrium`]'s fixed-point iteration (the seed's treatment).
    FixedPoint,
    /// The loop cut by a one-slice delay, as a slice-by-slice DAG has it without the fixed
    /// point: each node's balance solved against the other node's previous value (one sweep
    /// of that iteration per slow step).
    Lagged,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PlantConfig {
    /// Catalyst bed zones, each with a thermocouple: the continuous variables are
    /// `22 + 2 zones`.
    pub zones: usize,
    /// The faults modelled (each a discrete variable), in [`Fault::ALL`]'s order.
    pub faults: Vec<Fault>,
    /// Probability per step that a fault not yet present starts.
    pub onset: f64,
    pub time_scales: TimeScales,
}

impl Default for PlantConfig {
    /// The seed's plant: 77 zones (8 discrete and 176 continuous variables per slice), every
    /// fault, onset probability 0.005 per step, the fixed point.
    fn default() -> PlantConfig {
        PlantConfig { zones: 77, faults: Fault::ALL.to_vec(), onset: 0.005, time_scales: TimeScales::FixedPoint }
    }
}

impl PlantConfig {
    /// A plant the exact filter can track over a long run: 2 zones and the heater fault alone
    /// (one persistent fault: the histories grow by one a step).
    pub fn reduced() -> PlantConfig {
        PlantConfig { zones: 2, faults: vec![Fault::Heater], ..PlantConfig::default() }
    }

    pub fn continuous_variables(&self) -> usize {
        22 + 2 * self.zones
    }
}

/// Zones beyond which [`plant`] refuses (1,000 zones is 2,022 continuous variables, whose
/// per-hypothesis Gaussian alone is 4 million entries).
pub const MAX_ZONES: usize = 1000;

/// The plant: its network, the fast loop behind its pressures, and where its variables are.
#[derive(Clone, Debug)]
pub struct Plant {
    pub config: PlantConfig,
    pub net: HybridDbn,
    pub fast: FastLoop,
    /// The middle zone, the reaction's temperature and the stuck thermocouple's.
    pub mid_zone: usize,
}

impl Plant {
    /// The plant's components as subsystems for the factored tracker
    /// ([`crate::dbn::hybrid::FactoredFilter`]), each with its faults and the variables it
    /// holds: the reactor (heater, bed, thermocouples, reaction, composition; the mode, which
    /// sets the heater), the recycle loop (compressor, valve, pressures, flows and their
    /// sensors), and the supply with the water train (flow controllers, separator,
    /// electrolyser). Faults the plant does not model are left out; a component left with no
    /// variable is dropped.
    pub fn subsystems(&self) -> Vec<Vec<String>> {
        let loop_vars = ["Eta", "Ps", "Pd", "Fc", "Fm", "yPs", "yPd", "yFc"];
        let supply = ["FCO2", "FH2", "W", "E", "O2", "yFCO2", "yFH2", "yW", "yE", "yO2"];
        let faults = |of: &[Fault]| -> Vec<String> {
            of.iter().filter(|f| self.config.faults.contains(f)).map(|f| f.name().to_string()).collect()
        };
        let mut reactor = faults(&[Fault::Heater, Fault::Thermocouple]);
        reactor.extend(["Mode", "Q", "R", "X", "yX"].map(String::from));
        reactor.extend((0..self.config.zones).flat_map(|z| [zone(z), thermocouple(z)]));
        let mut recycle = faults(&[Fault::Compressor, Fault::RecycleValve, Fault::PressureSensor]);
        recycle.extend(loop_vars.map(String::from));
        let mut water = faults(&[Fault::FlowController, Fault::Electrolyser]);
        water.extend(supply.map(String::from));
        vec![reactor, recycle, water]
    }
}

// Component parameters (units in the module docs).
const Q_RUN: f64 = 8.0;
const Q_HOLD: f64 = 4.0;
const Q_LAG: f64 = 0.3;
const T_INLET: f64 = 350.0;
const T_AMBIENT: f64 = 25.0;
const CONDUCTION: f64 = 0.2;
const LOSS: f64 = 0.02;
const HEATING: f64 = 0.94;
const REACTION_COOLING: f64 = 1.0;
const FCO2_SET: f64 = 1.0;
const FH2_SET: f64 = 3.0;
const FLOW_LAG: f64 = 0.2;
const PRESSURE_BIAS: f64 = 15.0;
/// A stuck thermocouple repeats its last reading to within 1e-5 °C (a stuck digitised
/// reading repeats exactly). With a looser 0.1 °C, two successive healthy readings that
/// happened to agree that closely read as a stuck sensor: 3 of the 4 false alarms of hybrid:3
/// on 200 scenarios (one pair agreed to 0.0006 °C, which 0.001 °C would still have taken for
/// a stuck sensor).
const STUCK_VARIANCE: f64 = 1e-10;
/// The node pressures' noise variance (kPa²) about the loop's state, in the model and the
/// simulator alike.
pub const PRESSURE_VARIANCE: f64 = 0.25;

/// Whether each fault is on and the mode is hold, for one row of a CPD.
struct Row<'a> {
    deps: &'a [Dep],
    states: Vec<usize>,
}

impl Row<'_> {
    fn on(&self, f: Fault) -> bool {
        self.deps.iter().zip(&self.states).any(|(d, &s)| *d == Dep::Fault(f) && s == 1)
    }
    fn hold(&self) -> bool {
        self.deps.iter().zip(&self.states).any(|(d, &s)| *d == Dep::Mode && s == 1)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dep {
    Fault(Fault),
    Mode,
}

/// Builds the CPDs by variable name, the discrete parents by what they stand for.
struct Builder<'a> {
    config: &'a PlantConfig,
    names: Vec<String>,
}

impl Builder<'_> {
    fn at(&self, name: &str) -> usize {
        self.names.iter().position(|n| n == name).unwrap_or_else(|| panic!("plant variable {name} is declared"))
    }

    fn discrete_index(&self, d: Dep) -> Option<usize> {
        match d {
            Dep::Fault(f) => self.config.faults.iter().position(|g| *g == f),
            Dep::Mode => Some(self.config.faults.len()),
        }
    }

    /// A CPD over the discrete parents `deps` the plant has (the others count as healthy), the
    /// previous- and current-slice parents by name, one regression per row from `f`.
    fn cpd(
        &self,
        deps: &[Dep],
        previous: &[&str],
        current: &[&str],
        f: impl Fn(&Row) -> LinearGaussian,
    ) -> GaussianCpd {
        let present: Vec<Dep> = deps.iter().copied().filter(|d| self.discrete_index(*d).is_some()).collect();
        let rows = 1usize << present.len();
        let table = (0..rows)
            .map(|r| {
                let states = (0..present.len()).map(|i| (r >> (present.len() - 1 - i)) & 1).collect();
                f(&Row { deps: &present, states })
            })
            .collect();
        GaussianCpd {
            discrete: present.iter().map(|d| self.discrete_index(*d).expect("kept above")).collect(),
            previous: previous.iter().map(|n| self.at(n)).collect(),
            current: current.iter().map(|n| self.at(n)).collect(),
            table,
            nonlinear: Vec::new(),
        }
    }
}

fn lg(intercept: f64, coefficients: Vec<f64>, variance: f64) -> LinearGaussian {
    LinearGaussian { intercept, coefficients, variance }
}

fn zone(z: usize) -> String {
    format!("T{}", z + 1)
}

fn thermocouple(z: usize) -> String {
    format!("yT{}", z + 1)
}

/// The plant of `config`. Errors on no zones, more than [`MAX_ZONES`], an onset probability
/// outside (0, 1) or a fault listed twice.
pub fn plant(config: &PlantConfig) -> Result<Plant> {
    if config.zones == 0 || config.zones > MAX_ZONES {
        return Err(invalid(format!("the plant has 1 to {MAX_ZONES} bed zones, got {}", config.zones)));
    }
    limits::TABLE_ENTRIES.check_usize(config.continuous_variables().pow(2), "the plant's slice Gaussian")?;
    if !(config.onset > 0.0 && config.onset < 1.0) {
        return Err(invalid(format!("the fault onset probability must lie in (0, 1), got {}", config.onset)));
    }
    if config.faults.iter().enumerate().any(|(i, f)| config.faults[..i].contains(f)) {
        return Err(invalid(format!("plant faults {:?} list one twice", config.faults)));
    }
    let mut faults = config.faults.clone();
    faults.sort_by_key(|f| Fault::ALL.iter().position(|g| g == f));
    let config = &PlantConfig { faults, ..config.clone() };
    let fast = FastLoop::rwgs();
    let mid = config.zones / 2;
    let hidden = ["Q", "R", "X", "FCO2", "FH2", "Eta", "Ps", "Pd", "Fc", "Fm", "W", "E", "O2"];
    let sensors = ["yPs", "yPd", "yFc", "yFCO2", "yFH2", "yX", "yW", "yE", "yO2"];
    let mut names: Vec<String> = hidden.iter().map(|s| s.to_string()).collect();
    names.extend((0..config.zones).map(zone));
    names.extend(sensors.iter().map(|s| s.to_string()));
    names.extend((0..config.zones).map(thermocouple));
    let b = Builder { config, names };
    let f = |fault| Dep::Fault(fault);
    let (tm, ym) = (zone(mid), thermocouple(mid));

    let mut transition: Vec<(String, GaussianCpd)> = Vec::new();
    let mut push = |name: &str, cpd: GaussianCpd| transition.push((name.to_string(), cpd));
    push(
        "Q",
        b.cpd(&[f(Fault::Heater), Dep::Mode], &["Q"], &[], |r| {
            let target = if r.on(Fault::Heater) {
                0.0
            } else if r.hold() {
                Q_HOLD
            } else {
                Q_RUN
            };
            lg((1.0 - Q_LAG) * target, vec![Q_LAG], 0.04)
        }),
    );
    for z in 0..config.zones {
        let up = if z == 0 { None } else { Some(zone(z - 1)) };
        let own = zone(z);
        let mut previous = vec![own.as_str(), "Q", "R"];
        if let Some(u) = &up {
            previous.push(u);
        }
        let inlet = if up.is_none() { CONDUCTION * T_INLET } else { 0.0 };
        push(
            &own,
            b.cpd(&[], &previous, &[], |_| {
                let mut c = vec![1.0 - CONDUCTION - LOSS, HEATING, -REACTION_COOLING];
                if up.is_some() {
                    c.push(CONDUCTION);
                }
                lg(inlet + LOSS * T_AMBIENT, c, 0.25)
            }),
        );
    }
    let mut reaction = b.cpd(&[], &[], &[tm.as_str(), "X"], |_| lg(0.0, vec![0.0, 0.0], 0.0025));
    // The Arrhenius-like rate over (T_mid, X): 1 mol/s at 400 °C and X = 0.4.
    let text = format!("2.5 * X * exp(4000 / 673 - 4000 / ({tm} + 273))");
    reaction.nonlinear = vec![Some(Expr::parse(&text, &[tm.clone(), "X".into()])?)];
    push("R", reaction);
    push("X", b.cpd(&[], &["X", "FCO2", "R"], &[], |_| lg(0.0, vec![0.9, 0.05, -0.02], 1e-5)));
    push(
        "FCO2",
        b.cpd(&[f(Fault::FlowController)], &["FCO2"], &[], |r| {
            let set = if r.on(Fault::FlowController) { 0.0 } else { FCO2_SET };
            lg((1.0 - FLOW_LAG) * set, vec![FLOW_LAG], 4e-4)
        }),
    );
    push("FH2", b.cpd(&[], &["FH2"], &[], |_| lg((1.0 - FLOW_LAG) * FH2_SET, vec![FLOW_LAG], 2.5e-3)));
    push(
        "Eta",
        b.cpd(&[f(Fault::Compressor)], &["Eta"], &[], |r| {
            if r.on(Fault::Compressor) { lg(-0.01, vec![1.0], 1e-5) } else { lg(0.1, vec![0.9], 1e-5) }
        }),
    );
    let valve = [f(Fault::RecycleValve)];
    let stuck = |r: &Row| r.on(Fault::RecycleValve);
    match config.time_scales {
        TimeScales::FixedPoint => {
            for (node, name) in ["Ps", "Pd"].iter().enumerate() {
                push(
                    name,
                    b.cpd(&valve, &[], &["Eta", "FCO2", "FH2"], |r| {
                        let (gain, offset) = fast.equilibrium(stuck(r));
                        lg(offset[node], gain[node].to_vec(), PRESSURE_VARIANCE)
                    }),
                );
            }
        }
        TimeScales::Lagged => {
            for (node, (name, other)) in [("Ps", "Pd"), ("Pd", "Ps")].iter().enumerate() {
                push(
                    name,
                    b.cpd(&valve, &[other], &["Eta", "FCO2", "FH2"], |r| {
                        let (other_gain, gain, offset) = fast.sweep(stuck(r), node);
                        let mut c = vec![other_gain];
                        c.extend(gain);
                        lg(offset, c, PRESSURE_VARIANCE)
                    }),
                );
            }
        }
    }
    push("Fc", b.cpd(&[], &[], &["Eta", "Ps", "Pd"], |_| lg(0.0, vec![fast.capacity, fast.slip, -fast.slip], 0.01)));
    push(
        "Fm",
        b.cpd(&valve, &[], &["Ps", "Pd"], |r| {
            let g = fast.valve(stuck(r));
            lg(0.0, vec![-g, g], 0.01)
        }),
    );
    push("W", b.cpd(&[], &["W", "R", "E"], &[], |_| lg(0.0, vec![1.0, 0.5, -0.5], 0.01)));
    push(
        "E",
        b.cpd(&[f(Fault::Electrolyser)], &["E", "R"], &[], |r| {
            if r.on(Fault::Electrolyser) { lg(0.0, vec![0.1, 0.0], 1e-3) } else { lg(0.0, vec![0.5, 0.5], 1e-3) }
        }),
    );
    push("O2", b.cpd(&[], &[], &["E"], |_| lg(0.0, vec![0.5], 1e-4)));
    let read = |var: &str, variance: f64| b.cpd(&[], &[], &[var], |_| lg(0.0, vec![1.0], variance));
    push("yPs", read("Ps", 1.0));
    push(
        "yPd",
        b.cpd(&[f(Fault::PressureSensor), f(Fault::Compressor)], &[], &["Pd"], |r| {
            let bias = if r.on(Fault::PressureSensor) { PRESSURE_BIAS } else { 0.0 };
            lg(bias, vec![1.0], if r.on(Fault::Compressor) { 4.0 } else { 1.0 })
        }),
    );
    push("yFc", read("Fc", 0.04));
    push("yFCO2", read("FCO2", 2.5e-3));
    push("yFH2", read("FH2", 0.01));
    push("yX", read("X", 4e-4));
    push("yW", read("W", 0.04));
    push("yE", read("E", 0.01));
    push("yO2", read("O2", 4e-4));
    for z in 0..config.zones {
        let (t, y) = (zone(z), thermocouple(z));
        let cpd = if z == mid {
            b.cpd(&[f(Fault::Thermocouple)], &[&ym], &[&tm], |r| {
                if r.on(Fault::Thermocouple) {
                    lg(0.0, vec![1.0, 0.0], STUCK_VARIANCE)
                } else {
                    lg(0.0, vec![0.0, 1.0], 4.0)
                }
            })
        } else {
            read(&t, 4.0)
        };
        push(&y, cpd);
    }
    transition.sort_by_key(|(n, _)| b.at(n));
    let operating = operating_point(&b.names, &transition)?;
    let continuous = transition
        .into_iter()
        .enumerate()
        .map(|(i, (name, transition))| {
            // Slice 0 starts at the healthy operating point in run mode: a CPD without
            // previous parents is its own prior; the others start at the point with a spread.
            let prior = if transition.previous.is_empty() {
                transition.clone()
            } else if name == ym {
                read(&tm, 4.0)
            } else {
                let spread = (0.01 * operating[i].abs()).max(0.01).powi(2);
                GaussianCpd {
                    discrete: Vec::new(),
                    previous: Vec::new(),
                    current: Vec::new(),
                    table: vec![lg(operating[i], Vec::new(), spread)],
                    nonlinear: Vec::new(),
                }
            };
            let observed = name.starts_with('y');
            ContinuousVar { name, observed, prior, transition }
        })
        .collect();
    let mut variables: Vec<SliceVar> = config
        .faults
        .iter()
        .map(|f| SliceVar { name: f.name().into(), states: vec!["ok".into(), f.state().into()], observed: false })
        .collect();
    variables.push(SliceVar { name: "Mode".into(), states: vec!["run".into(), "hold".into()], observed: true });
    let n = config.faults.len();
    let persistent = TemporalCpt { previous: vec![], current: vec![], table: vec![] };
    let mut prior: Vec<TemporalCpt> =
        (0..n).map(|_| TemporalCpt { table: vec![1.0 - config.onset, config.onset], ..persistent.clone() }).collect();
    prior.push(TemporalCpt { table: vec![0.9, 0.1], ..persistent.clone() });
    let mut dynamics: Vec<TemporalCpt> = (0..n)
        .map(|v| TemporalCpt {
            previous: vec![v],
            current: vec![],
            table: vec![1.0 - config.onset, config.onset, 0.0, 1.0],
        })
        .collect();
    dynamics.push(TemporalCpt { previous: vec![n], current: vec![], table: vec![0.95, 0.05, 0.05, 0.95] });
    let discrete = Dbn { name: format!("rwgs_{}_zones", config.zones), variables, prior, transition: dynamics };
    let net = HybridDbn { discrete, continuous, softmax: Vec::new() };
    net.validate()?;
    Ok(Plant { config: config.clone(), net, fast, mid_zone: mid })
}

/// The healthy plant's operating point in run mode: the transition's mean dynamics, noise
/// free, iterated from a rough start until they settle (the bed's slowest mode decays by
/// 0.78 a step, so 400 steps leave nothing of the start).
fn operating_point(names: &[String], transition: &[(String, GaussianCpd)]) -> Result<Vec<f64>> {
    let mut x: Vec<f64> = names
        .iter()
        .map(|n| match n.as_str() {
            "Q" => Q_RUN,
            "X" => 0.3,
            "FCO2" => FCO2_SET,
            "FH2" => FH2_SET,
            "Eta" | "R" | "E" => 1.0,
            _ if n.starts_with('T') => 380.0,
            _ => 0.0,
        })
        .collect();
    let order = Dbn::topological_order(
        &transition
            .iter()
            .map(|(_, c)| TemporalCpt { previous: vec![], current: c.current.clone(), table: vec![] })
            .collect::<Vec<_>>(),
    );
    for _ in 0..400 {
        let prev = x.clone();
        for &v in &order {
            let cpd = &transition[v].1;
            x[v] = cpd.mean(0, &cpd.parent_values(&prev, &x));
        }
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(invalid("the plant's operating point is not finite"));
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::json::{parse_hybrid, write_hybrid};

    #[test]
    fn the_default_plant_has_the_seeds_sizes_and_survives_its_json() {
        let p = plant(&PlantConfig::default()).unwrap();
        assert_eq!(p.net.discrete.variables.len(), 8);
        assert_eq!(p.net.continuous.len(), 176);
        assert_eq!(p.net.continuous.iter().filter(|c| c.observed).count(), 86);
        let reaction = &p.net.continuous[p.net.continuous_index("R").unwrap()].transition;
        assert!(reaction.nonlinear_term(0).is_some());
        let text = write_hybrid(&p.net, None).unwrap();
        assert_eq!(parse_hybrid(&text, "rwgs.json").unwrap(), p.net);
        let bundled = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/bayesian-networks/dbn/rwgs.json");
        let read = crate::dbn::json::read_hybrid(std::path::Path::new(bundled)).unwrap();
        assert!(read == p.net, "data/bayesian-networks/dbn/rwgs.json is not the builder's plant: regenerate it");
        let small = plant(&PlantConfig { zones: 5, ..PlantConfig::reduced() }).unwrap();
        assert_eq!((small.net.discrete.variables.len(), small.net.continuous.len()), (2, 32));
    }

    #[test]
    fn the_plant_starts_at_its_operating_point() {
        let p = plant(&PlantConfig::default()).unwrap();
        let prior_mean = |name: &str| {
            let c = &p.net.continuous[p.net.continuous_index(name).unwrap()];
            assert!(c.prior.previous.is_empty());
            c.prior.table[0].intercept
        };
        assert!((prior_mean("Q") - Q_RUN).abs() < 1e-9);
        assert!((prior_mean("Eta") - 1.0).abs() < 1e-9);
        let mid = prior_mean(&format!("T{}", p.mid_zone + 1));
        // Heating, losses and the reaction's cooling balance near 367 °C, where the rate is
        // 0.7 mol/s.
        assert!((355.0..=380.0).contains(&mid), "{mid}");
        // The electrolyser takes what the reaction makes (the rate itself has no previous
        // parent, so its prior is its own CPD).
        let r = prior_mean("E");
        assert!((0.5..1.0).contains(&r), "{r}");
        // The zones warm from the inlet towards the heater's equilibrium.
        let t1 = prior_mean("T1");
        assert!((350.0..mid).contains(&t1), "{t1}");
    }

    #[test]
    fn bad_plants_are_refused_with_their_reason() {
        let d = PlantConfig::default;
        for (cfg, want) in [
            (PlantConfig { zones: 0, ..d() }, "zones"),
            (PlantConfig { zones: MAX_ZONES + 1, ..d() }, "zones"),
            (PlantConfig { onset: 0.0, ..d() }, "onset"),
            (PlantConfig { onset: f64::NAN, ..d() }, "onset"),
            (PlantConfig { faults: vec![Fault::Heater, Fault::Heater], ..d() }, "twice"),
        ] {
            let e = plant(&cfg).unwrap_err().to_string();
            assert!(e.contains(want), "{cfg:?}: {e}");
        }
        assert!(Fault::parse("compressor").is_ok());
        assert!(Fault::parse("boiler").unwrap_err().to_string().contains("Heater"));
    }

    #[test]
    fn the_components_hold_every_variable_once() {
        for cfg in [PlantConfig::default(), PlantConfig::reduced()] {
            let p = plant(&cfg).unwrap();
            let mut names: Vec<String> = p.subsystems().concat();
            let all = p.net.discrete.variables.len() + p.net.continuous.len();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), all);
            assert!(
                names.iter().all(|n| p.net.discrete.variable_index(n).is_some() || p.net.continuous_index(n).is_some())
            );
        }
    }

    #[test]
    fn faults_given_in_any_order_give_the_same_plant() {
        let a = plant(&PlantConfig {
            zones: 3,
            faults: vec![Fault::RecycleValve, Fault::Heater],
            ..PlantConfig::default()
        });
        let b = plant(&PlantConfig {
            zones: 3,
            faults: vec![Fault::Heater, Fault::RecycleValve],
            ..PlantConfig::default()
        });
        assert_eq!(a.unwrap().net, b.unwrap().net);
    }
}
