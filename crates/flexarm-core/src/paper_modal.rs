//! The paper's "simulation" (docs/physics.md §5): no finite elements, only its
//! Tables 1 and 2, mode `i` drawn as joint `i`:
//!
//! ```text
//! x_i(t)   = A_i exp(-eta_i t) cos(omega_i t)
//! x_i'(t)  = A_i exp(-eta_i t) (-eta_i cos - omega_i sin)
//! x_i''(t) = A_i exp(-eta_i t) ((eta_i^2 - omega_i^2) cos + 2 eta_i omega_i sin)
//! ```
//!
//! It is the free response of `x'' + 2 eta x' + (omega^2 + eta^2) x = 0`, so
//! each term is reported as a mode of natural frequency
//! `sqrt(omega^2 + eta^2)`, damping ratio `eta / sqrt(omega^2 + eta^2)`,
//! damped frequency `omega`. In the response, `y_i = w_i = x_i` (the
//! paper's "displacement"), `theta_i = 0`, `torque_i = 0`, and `energy` is
//! `sum_i (x_i'^2 + (omega_i^2 + eta_i^2) x_i^2) / 2` per unit modal mass.

use crate::modal::Mode;
use crate::model::BoundaryCondition;
use crate::schema::{Derivative, Layout, Quantity};
use crate::sim::Response;

/// One row of the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModalTerm {
    /// `A`, in the paper's (unstated) displacement unit.
    pub amplitude: f64,
    /// `omega`, rad/s.
    pub omega: f64,
    /// `eta`, 1/s.
    pub eta: f64,
}

const fn term(amplitude: f64, omega: f64, eta: f64) -> ModalTerm {
    ModalTerm {
        amplitude,
        omega,
        eta,
    }
}

/// The paper's Table 1 (pinned-free), modes 1-3 (`configs/paper-tables.toml`
/// holds the same rows; a test of the app keeps them equal).
pub const TABLE_1: [ModalTerm; 3] = [
    term(0.85, 1.4, 0.08),
    term(0.65, 1.1, 0.10),
    term(0.55, 0.9, 0.12),
];
/// The paper's Table 2 (clamped-free), modes 1-3.
pub const TABLE_2: [ModalTerm; 3] = [
    term(0.35, 3.2, 0.22),
    term(0.28, 2.7, 0.27),
    term(0.22, 2.2, 0.32),
];

impl ModalTerm {
    /// The mode this term is the free response of.
    pub fn mode(&self) -> Mode {
        let wn = (self.omega * self.omega + self.eta * self.eta).sqrt();
        Mode {
            retained: true,
            frequency_hz: wn / std::f64::consts::TAU,
            damping_ratio: self.eta / wn,
            damped_frequency_hz: self.omega / std::f64::consts::TAU,
            rigid: false,
            time_constants_s: None,
        }
    }

    /// `(x, x', x'')` at `t`.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let (a, w, e) = (self.amplitude, self.omega, self.eta);
        let env = a * (-e * t).exp();
        let (c, s) = ((w * t).cos(), (w * t).sin());
        (
            env * c,
            env * (-e * c - w * s),
            env * ((e * e - w * w) * c + 2.0 * e * w * s),
        )
    }
}

/// The response of one table sampled every `dt` seconds.
pub fn response(bc: BoundaryCondition, terms: &[ModalTerm], dt: f64, samples: usize) -> Response {
    response_from(bc, terms, dt, 0, 0, samples)
}

/// Samples `first..first + count`, the curves starting (`t = 0` of the
/// tables) at sample `origin`; before it they are at rest at `x = A`.
pub fn response_from(
    bc: BoundaryCondition,
    terms: &[ModalTerm],
    dt: f64,
    origin: u64,
    first: u64,
    count: usize,
) -> Response {
    let k = terms.len();
    let layout = Layout::joints(k);
    let mut r = Response::new(bc, layout, count);
    for n in first..first + count as u64 {
        r.time.push(n as f64 * dt);
        let t = n.saturating_sub(origin) as f64 * dt;
        let mut energy = 0.0;
        let values: Vec<(f64, f64, f64)> = terms.iter().map(|term| term.at(t)).collect();
        for ((j, c), column) in layout.columns().zip(r.columns.iter_mut()) {
            let (x, v, a) = values[j];
            column.push(match (c.quantity, c.derivative) {
                // The paper's "displacement" is both y and w.
                (Quantity::ElasticDeflection | Quantity::AbsoluteDisplacement, Derivative::Position) => x,
                (Quantity::ElasticDeflection | Quantity::AbsoluteDisplacement, Derivative::Velocity) => v,
                (Quantity::ElasticDeflection | Quantity::AbsoluteDisplacement, Derivative::Acceleration) => a,
                _ => 0.0,
            });
        }
        for (term, (x, v, _)) in terms.iter().zip(values) {
            energy += 0.5 * (v * v + (term.omega * term.omega + term.eta * term.eta) * x * x);
        }
        r.energy.push(energy);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_are_consistent() {
        let m = ModalTerm {
            amplitude: 0.85,
            omega: 1.4,
            eta: 0.08,
        };
        let h = 1e-5;
        for t in [0.0, 1.3, 7.7] {
            let (x0, v0, a0) = m.at(t);
            let (x1, v1, _) = m.at(t + h);
            let (xm, vm, _) = m.at(t - h);
            assert!(((x1 - xm) / (2.0 * h) - v0).abs() < 1e-8);
            assert!(((v1 - vm) / (2.0 * h) - a0).abs() < 1e-8);
            // The ODE it solves.
            assert!((a0 + 2.0 * 0.08 * v0 + (1.4f64.powi(2) + 0.0064) * x0).abs() < 1e-12);
        }
        assert_eq!(m.at(0.0).0, 0.85);
    }
}
