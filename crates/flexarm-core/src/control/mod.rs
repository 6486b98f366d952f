//! Control design on the arm's linear model: LQR state feedback and the
//! Kalman filter (continuous and discrete, Riccati equations solved here,
//! [`riccati`]), the zero-order-hold discretisation they are designed in,
//! and input shapers from the model's modes ([`shaper`]).
//!
//! The conventions are python-control's (`lqr`, `dlqr`, `lqe`, `dlqe`), so
//! that a design can be checked against it:
//!
//! - `lqr`: `K = R⁻¹ Bᵀ X`, `X` the CARE's stabilising solution, poles
//!   `eig(A − B K)`;
//! - `dlqr`: `K = (R + Bᵀ X B)⁻¹ Bᵀ X A`, `X` the DARE's;
//! - `lqe(A, G, C, Qn, Rn)`: `L = P Cᵀ Rn⁻¹`, `P` the CARE of the dual
//!   `(Aᵀ, Cᵀ, G Qn Gᵀ, Rn)`, poles `eig(A − L C)`;
//! - `dlqe`: the predictor gain `L = A P Cᵀ (C P Cᵀ + Rn)⁻¹`, `P` the dual
//!   DARE's solution (the a priori error covariance).

pub mod closed;
pub mod riccati;
pub mod shaper;

use nalgebra::DMatrix;
use thiserror::Error;

use crate::sim::Simulator;
use crate::statespace::StateSpace;

/// What can go wrong in a control design.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControlError {
    /// The matrices do not fit together (their sizes, in words).
    #[error("the matrices do not fit together: {0}")]
    Shape(String),
    /// A matrix has a non-finite entry (which).
    #[error("{0} has a non-finite entry")]
    NonFinite(&'static str),
    /// A weight that must be positive definite is not (which).
    #[error("{0} is not positive definite")]
    NotPositiveDefinite(&'static str),
    /// A weight that must be positive semidefinite is not (which).
    #[error("{0} is not positive semidefinite")]
    NotPositiveSemidefinite(&'static str),
    /// A matrix to invert is singular (which).
    #[error("{0} is singular")]
    Singular(&'static str),
    /// No stabilising solution: the pair is not stabilisable (for an
    /// estimator: the sensors do not detect every unstable or undamped
    /// mode), or a mode on the stability boundary is not weighted.
    #[error(
        "no stabilising solution: the inputs cannot stabilise every mode (for an estimator: \
         the sensors do not see every mode), or a mode on the stability boundary has no weight"
    )]
    NotStabilisable,
    /// A mode on or beyond the stability boundary that the inputs cannot
    /// move (the PBH test: `[A − λI, B]` loses rank at its eigenvalue).
    #[error(
        "the inputs cannot move the mode at {0} (on or beyond the stability boundary), so no gain \
         stabilises it"
    )]
    Unreachable(Eigenvalue),
    /// A mode on or beyond the stability boundary that the sensors do not
    /// see (the dual test on `[Aᵀ − λI, Cᵀ]`): an estimator cannot track it.
    #[error(
        "the sensors do not see the mode at {0} (on or beyond the stability boundary), so no filter \
         tracks it: add a sensor of what moves it ([[control.sensor]]; a joint's rigid rotation, at \
         z = 1, shows only in that joint's angle, never in a strain)"
    )]
    Unobserved(Eigenvalue),
    /// A mode on the stability boundary that the weights (the regulator's
    /// `Q`, the filter's process noise) leave out, so the Riccati equation
    /// has no stabilising solution.
    #[error("the mode at {0} is on the stability boundary and the weights leave it out: weigh it in Q, or let the process noise drive it")]
    Unweighted(Eigenvalue),
    /// The doubling iteration did not settle.
    #[error("the Riccati iteration did not converge")]
    NotConverged,
    /// The model is not one control can be designed on (why).
    #[error("{0}")]
    Unsupported(&'static str),
}

/// An eigenvalue of a model, for messages: `z = re ± im i` of a discrete
/// one, `s = ...` of a continuous one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eigenvalue {
    /// Real part.
    pub re: f64,
    /// Imaginary part (at least 0: a pair is named by its upper one).
    pub im: f64,
    /// Of a discrete model (`z`), else continuous (`s`).
    pub discrete: bool,
}

impl std::fmt::Display for Eigenvalue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = if self.discrete { "z" } else { "s" };
        if self.im == 0.0 {
            write!(f, "{name} = {:.6}", self.re)
        } else {
            write!(f, "{name} = {:.6} ± {:.6}i", self.re, self.im)
        }
    }
}

/// A gain and what it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The gain: state feedback `u = −K x` (`inputs × states`), or the
    /// estimator's `L` (`states × outputs`).
    pub gain: DMatrix<f64>,
    /// The Riccati solution.
    pub riccati: DMatrix<f64>,
    /// The closed loop's poles (`A − B K` or `A − L C`), `(re, im)`,
    /// ascending by real part.
    pub poles: Vec<(f64, f64)>,
}

/// Whether a symmetric matrix is positive definite (a Cholesky
/// factorisation of its symmetric part exists).
pub(crate) fn positive_definite(m: &DMatrix<f64>, what: &'static str) -> Result<(), ControlError> {
    if !symmetric(m) {
        return Err(ControlError::NotPositiveDefinite(what));
    }
    let sym = (m + m.transpose()) * 0.5;
    sym.cholesky()
        .map(|_| ())
        .ok_or(ControlError::NotPositiveDefinite(what))
}

/// Whether a symmetric matrix is positive semidefinite, to round-off:
/// its smallest eigenvalue at least `−1e-10` of its largest magnitude.
pub(crate) fn positive_semidefinite(m: &DMatrix<f64>, what: &'static str) -> Result<(), ControlError> {
    if !symmetric(m) {
        return Err(ControlError::NotPositiveSemidefinite(what));
    }
    let sym = (m + m.transpose()) * 0.5;
    let eig = sym.symmetric_eigenvalues();
    let top = eig.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let low = eig.iter().copied().fold(f64::INFINITY, f64::min);
    if low < -1e-10 * top || !low.is_finite() {
        return Err(ControlError::NotPositiveSemidefinite(what));
    }
    Ok(())
}

fn symmetric(m: &DMatrix<f64>) -> bool {
    let scale = m.amax();
    m.is_square() && (m - m.transpose()).amax() <= 1e-12 * scale
}

/// Continuous LQR (python-control's `lqr`).
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Design, ControlError> {
    let x = riccati::care(a, b, q, r)?;
    let k = r
        .clone()
        .lu()
        .solve(&(b.transpose() * &x))
        .ok_or(ControlError::Singular("R"))?;
    let poles = riccati::eigenvalues(&(a - b * &k));
    Ok(Design {
        gain: k,
        riccati: x,
        poles,
    })
}

/// Discrete LQR (python-control's `dlqr`).
pub fn dlqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Design, ControlError> {
    let x = riccati::dare(a, b, q, r)?;
    let k = riccati::dlqr_gain(a, b, r, &x)?;
    let poles = riccati::eigenvalues(&(a - b * &k));
    Ok(Design {
        gain: k,
        riccati: x,
        poles,
    })
}

/// Checks the shapes of an estimator problem and forms `G Qn Gᵀ`.
fn process_noise(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let n = a.nrows();
    if g.nrows() != n || qn.shape() != (g.ncols(), g.ncols()) || c.ncols() != n {
        return Err(ControlError::Shape(format!(
            "A is {n}x{n}, G {}x{}, C {}x{}, Qn {}x{}",
            g.nrows(),
            g.ncols(),
            c.nrows(),
            c.ncols(),
            qn.nrows(),
            qn.ncols()
        )));
    }
    positive_semidefinite(qn, "the process noise covariance")?;
    let mut w = g * qn * g.transpose();
    w = (&w + w.transpose()) * 0.5;
    Ok(w)
}

/// A Riccati failure of an estimator's dual problem in the estimator's
/// words: the dual's unreachable mode is one the sensors do not see.
fn dual(e: ControlError) -> ControlError {
    match e {
        ControlError::Unreachable(l) => ControlError::Unobserved(l),
        e => e,
    }
}

/// Continuous Kalman filter (python-control's `lqe`).
pub fn lqe(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> Result<Design, ControlError> {
    let w = process_noise(a, g, c, qn)?;
    positive_definite(rn, "the sensor noise covariance")?;
    let p = riccati::care(&a.transpose(), &c.transpose(), &w, rn).map_err(dual)?;
    let l = rn
        .clone()
        .lu()
        .solve(&(c * &p))
        .ok_or(ControlError::Singular("the sensor noise covariance"))?
        .transpose();
    let poles = riccati::eigenvalues(&(a - &l * c));
    Ok(Design {
        gain: l,
        riccati: p,
        poles,
    })
}

/// Discrete Kalman filter, predictor form (python-control's `dlqe`).
pub fn dlqe(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> Result<Design, ControlError> {
    let w = process_noise(a, g, c, qn)?;
    positive_definite(rn, "the sensor noise covariance")?;
    let p = riccati::dare(&a.transpose(), &c.transpose(), &w, rn).map_err(dual)?;
    let l = riccati::dlqr_gain(&a.transpose(), &c.transpose(), rn, &p)?.transpose();
    let poles = riccati::eigenvalues(&(a - &l * c));
    Ok(Design {
        gain: l,
        riccati: p,
        poles,
    })
}

/// Zero-order-hold discretisation at `dt`: `(Φ, Γ)` with
/// `Φ = e^{A dt}`, `Γ = ∫₀^dt e^{A s} ds B`, from the exponential of the
/// block matrix `[[A, B], [0, 0]] dt`.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    let mut big = DMatrix::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// LQR weights on the design model's states, in physical terms:
/// `Q = angle Σ_j c_θjᵀ c_θj + rate Σ_j c_θ'jᵀ c_θ'j + modes I_flexible`,
/// `c_θj` the output row of joint `j`'s angle (so the weight is on the
/// angle itself, whether it is a state, a rigid mode or a sum of them)
/// and `I_flexible` the identity on the flexible modes' states;
/// `R = torque I`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// On each joint angle, 1/rad².
    pub angle: f64,
    /// On each joint rate, s²/rad².
    pub rate: f64,
    /// On each flexible mode's two states, scaled so that their squares
    /// sum to twice the mode's energy per unit modal mass (J/kg).
    pub modes: f64,
    /// On each joint torque, 1/(N m)².
    pub torque: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            angle: 100.0,
            rate: 1.0,
            modes: 100.0,
            torque: 1.0,
        }
    }
}

/// The model control is designed on: the linear model's joint
/// coordinates and retained modes, static corrections left out (they have
/// no dynamics of their own below the cutoff), `x' = A x + B u` with the
/// joint torques as inputs and the output columns of the full model
/// (their static-correction part left out with the states).
#[derive(Debug, Clone)]
pub struct DesignModel {
    /// The state space on the retained states.
    pub ss: StateSpace,
    /// What each state is.
    pub kinds: Vec<StateKind>,
    /// Each state's natural frequency, Hz (0 for joint coordinates and
    /// rigid modes).
    pub frequencies_hz: Vec<f64>,
    /// Each state's index in the simulator's modal state.
    pub index: Vec<usize>,
}

/// What a design-model state is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateKind {
    /// A joint angle or rate that is a coordinate of its own.
    Joint,
    /// A rigid (hinge) mode's coordinate or rate.
    Rigid,
    /// A flexible mode's scaled displacement or velocity.
    Flexible,
    /// A static correction's coordinate or rate (in the simulated model
    /// only, never in a design).
    Static,
}

impl DesignModel {
    /// No states, `joints` inputs: the stand-in where a model has no
    /// linear design model (nothing is designed on it).
    pub fn empty(joints: usize) -> DesignModel {
        DesignModel {
            ss: StateSpace {
                a: DMatrix::zeros(0, 0),
                b: DMatrix::zeros(0, joints),
                c: DMatrix::zeros(0, 0),
                d: DMatrix::zeros(0, joints),
                states: Vec::new(),
                inputs: Vec::new(),
                outputs: Vec::new(),
            },
            kinds: Vec::new(),
            frequencies_hz: Vec::new(),
            index: Vec::new(),
        }
    }

    /// The design model of a linear simulator.
    pub fn of(sim: &Simulator) -> DesignModel {
        DesignModel::simulated(sim).up_to(f64::INFINITY)
    }

    /// The model exactly as `sim` simulates it: every state of its modal
    /// realisation, the static corrections included (marked
    /// [`StateKind::Static`], frequency infinite). A loop's stability is
    /// judged on this one.
    pub fn simulated(sim: &Simulator) -> DesignModel {
        let full = &sim.realisation;
        let p = sim.system.prescribed;
        let nm = sim.basis.len();
        let kept = sim.basis.retained;
        let rigid = sim.basis.rigid;
        let mut index: Vec<usize> = (0..2 * p).collect();
        let mut kinds = vec![StateKind::Joint; 2 * p];
        let mut frequencies_hz = vec![0.0; 2 * p];
        for offset in [2 * p, 2 * p + nm] {
            for kk in 0..nm {
                index.push(offset + kk);
                let (kind, f) = if kk < rigid {
                    (StateKind::Rigid, 0.0)
                } else if kk < kept {
                    (StateKind::Flexible, sim.basis.omega[kk] / std::f64::consts::TAU)
                } else {
                    (StateKind::Static, f64::INFINITY)
                };
                kinds.push(kind);
                frequencies_hz.push(f);
            }
        }
        let n = index.len();
        let a = DMatrix::from_fn(n, n, |i, j| full.a[(index[i], index[j])]);
        let b = DMatrix::from_fn(n, full.b.ncols(), |i, j| full.b[(index[i], j)]);
        let c = DMatrix::from_fn(full.c.nrows(), n, |i, j| full.c[(i, index[j])]);
        let ss = StateSpace {
            a,
            b,
            c,
            d: full.d.clone(),
            states: index.iter().map(|&i| full.states[i].clone()).collect(),
            inputs: full.inputs.clone(),
            outputs: full.outputs.clone(),
        };
        DesignModel {
            ss,
            kinds,
            frequencies_hz,
            index,
        }
    }

    /// The same model on the modes up to `max_hz` (joint coordinates and
    /// rigid modes always kept, static corrections never): a sampled controller neither sees nor
    /// moves a mode above its Nyquist frequency, and a design that weights
    /// one only spends gain on it.
    #[must_use]
    pub fn up_to(&self, max_hz: f64) -> DesignModel {
        let keep: Vec<usize> = (0..self.kinds.len())
            .filter(|&i| self.kinds[i] != StateKind::Static && self.frequencies_hz[i] <= max_hz)
            .collect();
        let n = keep.len();
        let ss = &self.ss;
        DesignModel {
            ss: StateSpace {
                a: DMatrix::from_fn(n, n, |i, j| ss.a[(keep[i], keep[j])]),
                b: DMatrix::from_fn(n, ss.b.ncols(), |i, j| ss.b[(keep[i], j)]),
                c: DMatrix::from_fn(ss.c.nrows(), n, |i, j| ss.c[(i, keep[j])]),
                d: ss.d.clone(),
                states: keep.iter().map(|&i| ss.states[i].clone()).collect(),
                inputs: ss.inputs.clone(),
                outputs: ss.outputs.clone(),
            },
            kinds: keep.iter().map(|&i| self.kinds[i]).collect(),
            frequencies_hz: keep.iter().map(|&i| self.frequencies_hz[i]).collect(),
            index: keep.iter().map(|&i| self.index[i]).collect(),
        }
    }

    /// The output row named `name`, if there is one.
    pub fn output(&self, name: &str) -> Option<nalgebra::DMatrixView<'_, f64>> {
        let i = self.ss.outputs.iter().position(|o| o == name)?;
        Some(self.ss.c.rows(i, 1))
    }

    /// The state weight `Q` and the input weight `R` of `w`.
    pub fn weights(&self, w: &Weights) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = self.kinds.len();
        let m = self.ss.b.ncols();
        let mut q = DMatrix::zeros(n, n);
        for j in 1..=m {
            for (name, weight) in [(format!("theta{j}"), w.angle), (format!("theta{j}_vel"), w.rate)] {
                if let Some(c) = self.output(&name) {
                    q += c.transpose() * c * weight;
                }
            }
        }
        for (i, k) in self.kinds.iter().enumerate() {
            if *k == StateKind::Flexible {
                q[(i, i)] += w.modes;
            }
        }
        q = (&q + q.transpose()) * 0.5;
        (q, DMatrix::identity(m, m) * w.torque)
    }
}
