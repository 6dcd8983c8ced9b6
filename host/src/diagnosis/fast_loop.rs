//! The RWGS recycle loop's fast time scale: the suction and discharge pressures `p = (Ps, Pd)`
//! settle within a fraction of a slow step (time constants of 0.05 s and 2 s against a 10 s
//! step), driven by the slow state `u = (Eta, FCO2, FH2)`:
//!
//! `C dp/dt = A p + B u`, with the suction node gaining the feed and the recycle flow and
//! losing the compressor's, and the discharge node gaining the compressor's and losing the
//! recycle and the product flows (`A`, `B` in [`FastLoop::balance`]).
//!
//! The seed tracks such a plant by "a fixed-point computation to deal with effects that
//! develop at different time scales": within each slow step the fast variables are the fixed
//! point of their balances at the slow state. Here the balances are linear in `(p, u)`, so the
//! fixed point is an affine map `p = M u + m` per recycle-valve state; [`FastLoop::equilibrium`]
//! finds it by the Jacobi iteration of the balances run on the map itself, which is also what
//! a nonlinear loop would use. [`FastLoop::sweep`] is that iteration's single sweep, what a
//! slice-by-slice DAG without the fixed point does (the loop cut by a one-slice delay), and
//! [`FastLoop::integrate`] is the truth: the ODE at a fine step.

/// Parameters of the loop (flows in mol/s, pressures in kPa).
#[derive(Clone, Debug, PartialEq)]
pub struct FastLoop {
    /// The compressor's flow at efficiency 1 and no pressure rise.
    pub capacity: f64,
    /// The compressor's flow lost per kPa of pressure rise.
    pub slip: f64,
    /// The recycle valve's conductance, open and stuck.
    pub conductance: f64,
    pub stuck_conductance: f64,
    /// The product stream's conductance out of the discharge node.
    pub outflow: f64,
    /// Each node's capacitance (mol per kPa).
    pub capacitance: f64,
}

/// Iterations after which [`FastLoop::equilibrium`] gives up converging to 1e-13.
const MAX_ITERATIONS: usize = 100_000;

impl FastLoop {
    /// The plant's loop: Ps = 120 kPa and Pd = 200 kPa at the healthy operating point.
    pub fn rwgs() -> FastLoop {
        FastLoop {
            capacity: 20.0,
            slip: 0.1,
            conductance: 0.1,
            stuck_conductance: 0.02,
            outflow: 0.02,
            capacitance: 0.02,
        }
    }

    pub fn valve(&self, stuck: bool) -> f64 {
        if stuck { self.stuck_conductance } else { self.conductance }
    }

    /// `(A, B)` of the node balances `A p + B u` (mol/s into each node).
    pub fn balance(&self, stuck: bool) -> ([[f64; 2]; 2], [[f64; 3]; 2]) {
        let g = self.valve(stuck) + self.slip;
        let a = [[-g, g], [g, -(g + self.outflow)]];
        let b = [[-self.capacity, 1.0, 1.0], [self.capacity, 0.0, 0.0]];
        (a, b)
    }

    /// The fixed point `p = M u + m` of the balances, `(M, m)`, by Jacobi iteration on the
    /// affine map: `M <- -D^-1 ((A - D) M + B)` from `M = 0` (`m` stays 0: the balances have
    /// no constant term). It converges because the iteration's spectral radius,
    /// `sqrt(G / (G + outflow))`, is below 1 (0.95 with the valve open).
    ///
    /// # Panics
    /// If the iteration does not converge, which the loop's parameters rule out (a test
    /// runs both valve states).
    pub fn equilibrium(&self, stuck: bool) -> ([[f64; 3]; 2], [f64; 2]) {
        let (a, b) = self.balance(stuck);
        let mut m = [[0.0; 3]; 2];
        for _ in 0..MAX_ITERATIONS {
            let mut next = [[0.0; 3]; 2];
            for node in 0..2 {
                let other = 1 - node;
                for k in 0..3 {
                    next[node][k] = -(a[node][other] * m[other][k] + b[node][k]) / a[node][node];
                }
            }
            let change = (0..2).flat_map(|i| (0..3).map(move |k| (i, k))).map(|(i, k)| (next[i][k] - m[i][k]).abs());
            let settled = change.fold(0.0, f64::max) < 1e-13;
            m = next;
            if settled {
                return (m, [0.0; 2]);
            }
        }
        panic!("the recycle loop's fixed point did not converge: its parameters make the iteration diverge")
    }

    /// One Jacobi sweep for `node` (0: Ps, 1: Pd): its balance solved against the other
    /// node's previous value, `p_node = c p_other(t - 1) + g . u + o`, as `(c, g, o)`.
    pub fn sweep(&self, stuck: bool, node: usize) -> (f64, [f64; 3], f64) {
        let (a, b) = self.balance(stuck);
        let other = 1 - node;
        let d = a[node][node];
        (-a[node][other] / d, b[node].map(|v| -v / d), 0.0)
    }

    /// The pressures after `duration` seconds from `p` with `u` held, by `substeps` backward
    /// Euler steps (stable at any step: the fast mode's time constant is 0.05 s).
    pub fn integrate(&self, p: [f64; 2], u: [f64; 3], stuck: bool, duration: f64, substeps: usize) -> [f64; 2] {
        let (a, b) = self.balance(stuck);
        let h = duration / substeps.max(1) as f64 / self.capacitance;
        let drive = [0, 1].map(|i| (0..3).map(|k| b[i][k] * u[k]).sum::<f64>());
        // (I - h A) p' = p + h B u
        let m = [[1.0 - h * a[0][0], -h * a[0][1]], [-h * a[1][0], 1.0 - h * a[1][1]]];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let mut p = p;
        for _ in 0..substeps.max(1) {
            let r = [p[0] + h * drive[0], p[1] + h * drive[1]];
            p = [(m[1][1] * r[0] - m[0][1] * r[1]) / det, (m[0][0] * r[1] - m[1][0] * r[0]) / det];
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixed_point_solves_the_balances_and_matches_the_operating_point() {
        let l = FastLoop::rwgs();
        for stuck in [false, true] {
            let (m, o) = l.equilibrium(stuck);
            let (a, b) = l.balance(stuck);
            let u = [0.9, 1.0, 3.0];
            let p = [0, 1].map(|i| o[i] + (0..3).map(|k| m[i][k] * u[k]).sum::<f64>());
            for i in 0..2 {
                let r: f64 = a[i][0] * p[0] + a[i][1] * p[1] + (0..3).map(|k| b[i][k] * u[k]).sum::<f64>();
                assert!(r.abs() < 1e-9, "stuck {stuck}: node {i} balance {r}");
            }
        }
        let (m, _) = l.equilibrium(false);
        let p = [0, 1].map(|i| m[i][0] + m[i][1] * 1.0 + m[i][2] * 3.0);
        assert!((p[0] - 120.0).abs() < 1e-9 && (p[1] - 200.0).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn the_fine_simulation_settles_to_the_fixed_point_within_one_slow_step() {
        let l = FastLoop::rwgs();
        let (m, _) = l.equilibrium(true);
        let u = [1.0, 1.0, 3.0];
        let eq = [0, 1].map(|i| (0..3).map(|k| m[i][k] * u[k]).sum::<f64>());
        // From the open valve's equilibrium, the valve sticks: 10 s at 0.1 s steps.
        let p = l.integrate([120.0, 200.0], u, true, 10.0, 100);
        let moved = (eq[0] - 120.0).abs();
        assert!((p[0] - eq[0]).abs() < 0.02 * moved && (p[1] - eq[1]).abs() < 0.02 * moved, "{p:?} vs {eq:?}");
        // One sweep of the cut loop is far from it: the discharge node, solved against the
        // suction pressure before the valve stuck, overshoots by tens of kPa.
        let (c, g, _) = l.sweep(true, 1);
        let swept = c * 120.0 + (0..3).map(|k| g[k] * u[k]).sum::<f64>();
        assert!((swept - eq[1]).abs() > 0.5 * moved, "{swept} vs {}", eq[1]);
    }
}
