//! The gain designs behind `flexarm design lqr|kalman` and Python's
//! `flexarm.lqr` and `flexarm.kalman`: one check of the arguments, one
//! design model, one solve, so the two front ends give the same gains to
//! the bit (python/tests/test_design.py compares them).

use flexarm_core::control::{self, Design, DesignModel, Weights};
use nalgebra::{DMatrix, DVector};

use crate::engine;
use crate::error::ModelError;
use crate::model::BoundaryCondition;
use crate::scenario::Scenario;

/// Why a design was refused.
#[derive(Debug)]
pub enum DesignError {
    /// An argument out of its range (named as the front end spells it).
    Argument(String),
    /// The condition has no design model (not the linear model), or its
    /// model did not build.
    Model(ModelError),
    /// The Riccati equation has no stabilising solution: why, in words.
    Unsolvable(String),
}

impl std::fmt::Display for DesignError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DesignError::Argument(m) | DesignError::Unsolvable(m) => f.write_str(m),
            DesignError::Model(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for DesignError {}

/// How a front end spells a parameter: `rate_hz` is `--rate-hz` on the
/// command line, `rate_hz` in Python.
pub type Spelling = fn(&str) -> String;

/// The command line's spelling of a parameter.
pub fn flag(name: &str) -> String {
    format!("--{}", name.replace('_', "-"))
}

/// Python's spelling of a parameter: its own name.
pub fn keyword(name: &str) -> String {
    name.to_string()
}

/// What a design is made on: the condition's design model (its retained
/// modes up to the frequency asked) and its `A`, `B`, discretised with a
/// zero-order hold at the controller rate when there is one.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The design model.
    pub model: DesignModel,
    /// Its state matrix (discrete when `rate_hz` is given).
    pub a: DMatrix<f64>,
    /// Its input matrix (likewise).
    pub b: DMatrix<f64>,
    /// The controller rate, Hz (a whole number of sample intervals in its
    /// period); `None` for a continuous design.
    pub rate_hz: Option<f64>,
}

/// The plant of `bc` of `s`: the modes up to `max_frequency_hz` (default:
/// the Nyquist frequency of the controller rate, or of the sample interval
/// in continuous time), discretised at `rate_hz`.
pub fn plant(
    s: &Scenario,
    bc: BoundaryCondition,
    rate_hz: Option<f64>,
    max_frequency_hz: Option<f64>,
    spell: Spelling,
) -> Result<Plant, DesignError> {
    let dt = s.sample_interval;
    let period = match rate_hz {
        None => None,
        Some(rate) => {
            let ratio = 1.0 / (rate * dt);
            if !(rate.is_finite() && rate > 0.0)
                || ratio < 0.5
                || (ratio - ratio.round()).abs() > 1e-9 * ratio
            {
                return Err(DesignError::Argument(format!(
                    "{} = {rate}: the controller's period must be a whole number of sample intervals \
                     ({dt} s), e.g. {} Hz or {} Hz",
                    spell("rate_hz"),
                    1.0 / dt,
                    0.5 / dt
                )));
            }
            Some(ratio.round() * dt)
        }
    };
    let max_hz = max_frequency_hz.unwrap_or(0.5 / period.unwrap_or(dt));
    if !(max_hz.is_finite() && max_hz > 0.0) {
        return Err(DesignError::Argument(format!(
            "{} = {max_hz}: a frequency, finite and > 0",
            spell("max_frequency_hz")
        )));
    }
    let model = engine::build(s, bc)
        .and_then(|e| e.design_model())
        .map_err(DesignError::Model)?
        .up_to(max_hz);
    let (a, b) = match period {
        None => (model.ss.a.clone(), model.ss.b.clone()),
        Some(p) => control::zoh(&model.ss.a, &model.ss.b, p),
    };
    Ok(Plant {
        model,
        a,
        b,
        rate_hz: period.map(|p| 1.0 / p),
    })
}

/// An LQR design.
#[derive(Debug, Clone)]
pub struct Lqr {
    /// What it was designed on.
    pub plant: Plant,
    /// The state weight.
    pub q: DMatrix<f64>,
    /// The torque weight.
    pub r: DMatrix<f64>,
    /// The gain `K` (`u = -K x`), the Riccati solution and the closed-loop
    /// poles.
    pub design: Design,
}

/// The LQR gain of `bc` of `s` with `weights` (python-control's `lqr`, or
/// `dlqr` at `rate_hz`).
pub fn lqr(
    s: &Scenario,
    bc: BoundaryCondition,
    weights: &Weights,
    rate_hz: Option<f64>,
    max_frequency_hz: Option<f64>,
    spell: Spelling,
) -> Result<Lqr, DesignError> {
    for (key, v) in [
        ("q_angle", weights.angle),
        ("q_rate", weights.rate),
        ("q_modes", weights.modes),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(DesignError::Argument(format!(
                "{} = {v}: a weight is finite and >= 0",
                spell(key)
            )));
        }
    }
    if !(weights.torque.is_finite() && weights.torque > 0.0) {
        return Err(DesignError::Argument(format!(
            "{} = {}: the torque weight is finite and > 0",
            spell("r"),
            weights.torque
        )));
    }
    let plant = plant(s, bc, rate_hz, max_frequency_hz, spell)?;
    let (q, r) = plant.model.weights(weights);
    let design = match plant.rate_hz {
        None => control::lqr(&plant.a, &plant.b, &q, &r),
        Some(_) => control::dlqr(&plant.a, &plant.b, &q, &r),
    }
    .map_err(|e| DesignError::Unsolvable(format!("lqr ({bc}): {e}")))?;
    Ok(Lqr { plant, q, r, design })
}

/// A steady-state Kalman filter design.
#[derive(Debug, Clone)]
pub struct Kalman {
    /// What it was designed on (`b` is the noise input matrix `G`).
    pub plant: Plant,
    /// The measured rows of the design model's `C`.
    pub c: DMatrix<f64>,
    /// The process noise covariance (torque noise on every joint).
    pub qn: DMatrix<f64>,
    /// The measurement noise covariance.
    pub rn: DMatrix<f64>,
    /// The measured output columns, in the order of `c`'s rows.
    pub outputs: Vec<String>,
    /// The gain `L`, the Riccati solution and the estimator's poles.
    pub design: Design,
}

/// The steady-state Kalman gain of `bc` of `s` from the output columns
/// `sensors` (`(name, sigma)`: white noise of that standard deviation) and
/// white torque noise of standard deviation `torque_noise` on every joint
/// (python-control's `lqe`, or `dlqe` at `rate_hz`: the predictor gain).
pub fn kalman(
    s: &Scenario,
    bc: BoundaryCondition,
    sensors: &[(String, f64)],
    torque_noise: f64,
    rate_hz: Option<f64>,
    max_frequency_hz: Option<f64>,
    spell: Spelling,
) -> Result<Kalman, DesignError> {
    if !(torque_noise.is_finite() && torque_noise > 0.0) {
        return Err(DesignError::Argument(format!(
            "{} = {torque_noise}: a standard deviation is finite and > 0",
            spell("torque_noise")
        )));
    }
    if sensors.is_empty() {
        return Err(DesignError::Argument(
            "a Kalman filter needs at least one sensor".into(),
        ));
    }
    let plant = plant(s, bc, rate_hz, max_frequency_hz, spell)?;
    let names = &plant.model.ss.outputs;
    let mut picked = Vec::new();
    for (name, sigma) in sensors {
        let Some(i) = names.iter().position(|o| o == name) else {
            return Err(DesignError::Argument(format!(
                "{} {name}: no output column of that name; the columns are {}",
                spell("sensor"),
                names.join(", ")
            )));
        };
        if !(sigma.is_finite() && *sigma > 0.0) {
            return Err(DesignError::Argument(format!(
                "{} {name}: its noise {sigma} is a standard deviation, finite and > 0",
                spell("sensor")
            )));
        }
        if picked.contains(&i) {
            return Err(DesignError::Argument(format!(
                "{} {name} is given twice",
                spell("sensor")
            )));
        }
        picked.push(i);
    }
    let full = &plant.model.ss.c;
    let c = DMatrix::from_fn(picked.len(), full.ncols(), |i, j| full[(picked[i], j)]);
    let rn = DMatrix::from_diagonal(&DVector::from_iterator(
        sensors.len(),
        sensors.iter().map(|(_, v)| v * v),
    ));
    // Torque noise of standard deviation σ on every joint: in discrete
    // time a white sequence of variance σ² held over each period; in
    // continuous time a spectral density of σ².
    let m = plant.b.ncols();
    let qn = DMatrix::identity(m, m) * (torque_noise * torque_noise);
    let design = match plant.rate_hz {
        None => control::lqe(&plant.a, &plant.b, &c, &qn, &rn),
        Some(_) => control::dlqe(&plant.a, &plant.b, &c, &qn, &rn),
    }
    .map_err(|e| DesignError::Unsolvable(format!("kalman ({bc}): {e}")))?;
    let outputs = picked.iter().map(|&i| names[i].clone()).collect();
    Ok(Kalman {
        plant,
        c,
        qn,
        rn,
        outputs,
        design,
    })
}
