//! `flexarm design lqr|kalman|shaper`: controller and estimator gains on
//! the linear model's retained modes, and input shapers from its modes.

use clap::{Args, Subcommand, ValueEnum};
use nalgebra::DMatrix;
use serde::Serialize;

use super::{rows, stdout_write, AppError, ScenarioArgs, SingleBc};
use crate::control::shaper::{Kind, Shaper, DEFAULT_EI_TOLERANCE};
use crate::control::{self, ControlError, Design, DesignModel, Weights};
use crate::model::BoundaryCondition;
use crate::scenario::Scenario;

/// What to design.
#[derive(Debug, Subcommand)]
pub(crate) enum DesignWhat {
    /// LQR state feedback u = -K x on the retained modes (continuous, or
    /// discrete with --rate-hz).
    #[command(after_help = "Examples:\n  flexarm design lqr --bc pinned-free\n  \
flexarm design lqr --bc pinned-free --rate-hz 1000 --q-modes 1000 --json > lqr.json\n\n\
States: the joint coordinates of the condition and each retained mode's two states (a flexible mode's\n\
scaled so that their squares sum to twice its energy per unit modal mass); static corrections are left\n\
out. Q = q_angle (sum of C_theta' C_theta) + q_rate (the same for the rates) + q_modes on the flexible\n\
modes' states; R = r I. The conventions are python-control's lqr and dlqr.")]
    Lqr {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        weights: WeightArgs,
    },
    /// Steady-state Kalman filter from measured output columns (continuous, or
    /// discrete with --rate-hz).
    #[command(
        after_help = "Examples:\n  flexarm design kalman --bc pinned-free --sensor joint1_angle=1e-4\n  \
flexarm design kalman --bc pinned-free --sensor joint1_angle=1e-4 --sensor tip3_y=1e-3 --rate-hz 500 --json\n\n\
--sensor NAME=SIGMA: an output column (flexarm statespace --bc ... lists them) measured with white\n\
noise of standard deviation SIGMA (its unit). Process noise: white torque noise of standard deviation\n\
--torque-noise (N m) on every joint, entering through B. The conventions are python-control's lqe and dlqe\n\
(dlqe: the predictor gain)."
    )]
    Kalman {
        #[command(flatten)]
        common: Common,
        /// NAME=SIGMA: a measured output column and its noise standard deviation (repeatable).
        #[arg(long, value_name = "NAME=SIGMA", required = true)]
        sensor: Vec<String>,
        /// Standard deviation of the torque noise on every joint, N m.
        #[arg(long, value_name = "N_M", default_value_t = 0.01)]
        torque_noise: f64,
    },
    /// Input shaper of commanded moves from the model's flexible modes.
    #[command(
        after_help = "Examples:\n  flexarm design shaper --bc servo --kind zv --modes 3\n  \
flexarm design shaper --bc clamped-free --kind ei --tolerance 0.05 --json\n\n\
ZV cancels each mode at its frequency; ZVD also has zero slope there; EI leaves --tolerance of it at the\n\
design frequency and stays below that over the widest band. Several modes: their shapers convolved.\n\
Robustness: the residual vibration (1 = unshaped) of each mode at 0.8..1.2 times its frequency."
    )]
    Shaper {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[arg(long, value_enum)]
        bc: SingleBc,
        /// Which shaper.
        #[arg(long, value_enum, default_value_t = ShaperKind::Zv)]
        kind: ShaperKind,
        /// How many flexible modes, the lowest first.
        #[arg(long, default_value_t = 1)]
        modes: usize,
        /// The EI shaper's residual vibration at its design frequency (0 < V < 1).
        #[arg(long, default_value_t = DEFAULT_EI_TOLERANCE)]
        tolerance: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// What every gain design takes.
#[derive(Debug, Args)]
pub(crate) struct Common {
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[arg(long, value_enum)]
    bc: SingleBc,
    /// Design in discrete time at this controller rate (zero-order hold); its period
    /// must be a whole number of sample intervals.
    #[arg(long, value_name = "HZ")]
    rate_hz: Option<f64>,
    /// Keep the modes up to this frequency, Hz (default: the Nyquist frequency of the
    /// controller rate, or of the sample interval in continuous time).
    #[arg(long, value_name = "HZ")]
    max_frequency_hz: Option<f64>,
    /// Print JSON (the design model's A and B, the weights, the gain, the poles).
    #[arg(long)]
    json: bool,
}

/// The LQR weights.
#[derive(Debug, Args)]
pub(crate) struct WeightArgs {
    /// Weight on each joint angle, 1/rad^2.
    #[arg(long, default_value_t = Weights::default().angle)]
    q_angle: f64,
    /// Weight on each joint rate, s^2/rad^2.
    #[arg(long, default_value_t = Weights::default().rate)]
    q_rate: f64,
    /// Weight on each retained mode's (scaled) states.
    #[arg(long, default_value_t = Weights::default().modes)]
    q_modes: f64,
    /// Weight on each joint torque, 1/(N m)^2.
    #[arg(long, default_value_t = Weights::default().torque)]
    r: f64,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ShaperKind {
    Zv,
    Zvd,
    Ei,
}

impl From<ShaperKind> for Kind {
    fn from(k: ShaperKind) -> Kind {
        match k {
            ShaperKind::Zv => Kind::Zv,
            ShaperKind::Zvd => Kind::Zvd,
            ShaperKind::Ei => Kind::Ei,
        }
    }
}

#[derive(Debug, Serialize)]
struct GainJson {
    condition: String,
    /// "continuous" or "discrete".
    time: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    rate_hz: Option<f64>,
    states: Vec<String>,
    inputs: Vec<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    outputs: Vec<String>,
    /// The matrices designed on (discretised when `time` is discrete).
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    c: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    g: Vec<Vec<f64>>,
    /// LQR: Q and R; Kalman: Qn and Rn.
    q: Vec<Vec<f64>>,
    r: Vec<Vec<f64>>,
    gain: Vec<Vec<f64>>,
    riccati: Vec<Vec<f64>>,
    /// Closed-loop poles [re, im].
    poles: Vec<[f64; 2]>,
}

/// Runs `flexarm design ...`.
pub(crate) fn run(what: DesignWhat) -> Result<(), AppError> {
    match what {
        DesignWhat::Lqr { common, weights } => {
            let (s, bc, model) = load(&common)?;
            let w = Weights {
                angle: weights.q_angle,
                rate: weights.q_rate,
                modes: weights.q_modes,
                torque: weights.r,
            };
            for (key, v) in [
                ("--q-angle", w.angle),
                ("--q-rate", w.rate),
                ("--q-modes", w.modes),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(AppError::Usage(format!(
                        "{key} = {v}: a weight is finite and >= 0"
                    )));
                }
            }
            if !(w.torque.is_finite() && w.torque > 0.0) {
                return Err(AppError::Usage(format!(
                    "--r = {}: the torque weight is finite and > 0",
                    w.torque
                )));
            }
            let (q, r) = model.weights(&w);
            let (a, b, rate) = discretised(&s, &model, common.rate_hz)?;
            let d = match rate {
                None => control::lqr(&a, &b, &q, &r),
                Some(_) => control::dlqr(&a, &b, &q, &r),
            }
            .map_err(|e| design_error("lqr", bc, &e))?;
            let json = GainJson {
                condition: bc.to_string(),
                time: if rate.is_some() { "discrete" } else { "continuous" },
                rate_hz: rate,
                states: model.ss.states.clone(),
                inputs: model.ss.inputs.clone(),
                outputs: Vec::new(),
                a: rows(&a),
                b: rows(&b),
                c: Vec::new(),
                g: Vec::new(),
                q: rows(&q),
                r: rows(&r),
                gain: rows(&d.gain),
                riccati: rows(&d.riccati),
                poles: poles(&d),
            };
            print(
                &json,
                common.json,
                "LQR gain K (u = -K x)",
                &model.ss.inputs,
                &model.ss.states,
                &d,
            )
        }
        DesignWhat::Kalman {
            common,
            sensor,
            torque_noise,
        } => {
            let (s, bc, model) = load(&common)?;
            if !(torque_noise.is_finite() && torque_noise > 0.0) {
                return Err(AppError::Usage(format!(
                    "--torque-noise = {torque_noise}: a standard deviation is finite and > 0"
                )));
            }
            let mut picked = Vec::new();
            let mut sigmas = Vec::new();
            for spec in &sensor {
                let (name, sigma) = spec
                    .split_once('=')
                    .ok_or_else(|| AppError::Usage(format!("--sensor {spec}: expected NAME=SIGMA")))?;
                let Some(i) = model.ss.outputs.iter().position(|o| o == name) else {
                    return Err(AppError::Usage(format!(
                        "--sensor {spec}: no output column {name:?}; the columns are {}",
                        model.ss.outputs.join(", ")
                    )));
                };
                let sigma: f64 = sigma
                    .parse()
                    .ok()
                    .filter(|v: &f64| v.is_finite() && *v > 0.0)
                    .ok_or_else(|| {
                        AppError::Usage(format!(
                            "--sensor {spec}: SIGMA is a standard deviation, finite and > 0"
                        ))
                    })?;
                if picked.contains(&i) {
                    return Err(AppError::Usage(format!("--sensor {name} is given twice")));
                }
                picked.push(i);
                sigmas.push(sigma);
            }
            let full_c = &model.ss.c;
            let c = DMatrix::from_fn(picked.len(), full_c.ncols(), |i, j| full_c[(picked[i], j)]);
            let rn = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
                sigmas.len(),
                sigmas.iter().map(|v| v * v),
            ));
            let m = model.ss.b.ncols();
            let (a, g, rate) = discretised(&s, &model, common.rate_hz)?;
            // Torque noise of standard deviation σ on every joint: in
            // discrete time a white sequence of variance σ² held over each
            // period; in continuous time a spectral density of σ².
            let qn = DMatrix::identity(m, m) * (torque_noise * torque_noise);
            let d = if rate.is_some() {
                control::dlqe(&a, &g, &c, &qn, &rn)
            } else {
                control::lqe(&a, &g, &c, &qn, &rn)
            }
            .map_err(|e| design_error("kalman", bc, &e))?;
            let outputs: Vec<String> = picked.iter().map(|&i| model.ss.outputs[i].clone()).collect();
            let json = GainJson {
                condition: bc.to_string(),
                time: if rate.is_some() { "discrete" } else { "continuous" },
                rate_hz: rate,
                states: model.ss.states.clone(),
                inputs: model.ss.inputs.clone(),
                outputs: outputs.clone(),
                a: rows(&a),
                b: rows(&g),
                c: rows(&c),
                g: rows(&g),
                q: rows(&qn),
                r: rows(&rn),
                gain: rows(&d.gain),
                riccati: rows(&d.riccati),
                poles: poles(&d),
            };
            print(
                &json,
                common.json,
                "Kalman gain L",
                &model.ss.states,
                &outputs,
                &d,
            )
        }
        DesignWhat::Shaper {
            scenario,
            bc,
            kind,
            modes,
            tolerance,
            json,
        } => shaper(&scenario, bc.into(), kind.into(), modes, tolerance, json),
    }
}

fn load(common: &Common) -> Result<(Scenario, BoundaryCondition, DesignModel), AppError> {
    let s = common.scenario.load()?;
    let bc: BoundaryCondition = common.bc.into();
    let model = crate::engine::build(&s, bc)?
        .design_model()
        .map_err(|e| AppError::Usage(format!("{}: design: {e}", s.source)))?;
    let nyquist = 0.5 * common.rate_hz.unwrap_or(1.0 / s.sample_interval);
    let max_hz = common.max_frequency_hz.unwrap_or(nyquist);
    if !(max_hz.is_finite() && max_hz > 0.0) {
        return Err(AppError::Usage(format!(
            "--max-frequency-hz {max_hz}: a frequency, finite and > 0"
        )));
    }
    Ok((s, bc, model.up_to(max_hz)))
}

/// `(A, B, rate)`: the design model's matrices, discretised at the
/// controller rate when there is one.
type Discretised = (DMatrix<f64>, DMatrix<f64>, Option<f64>);

/// The design model's `A`, `B`, discretised at `rate_hz` when given.
fn discretised(s: &Scenario, model: &DesignModel, rate_hz: Option<f64>) -> Result<Discretised, AppError> {
    let Some(rate) = rate_hz else {
        return Ok((model.ss.a.clone(), model.ss.b.clone(), None));
    };
    let dt = s.sample_interval;
    let ratio = 1.0 / (rate * dt);
    if !(rate.is_finite() && rate > 0.0) || ratio < 0.5 || (ratio - ratio.round()).abs() > 1e-9 * ratio {
        return Err(AppError::Usage(format!(
            "--rate-hz {rate}: the controller's period must be a whole number of sample intervals \
             ({dt} s), e.g. {} Hz or {} Hz",
            1.0 / dt,
            0.5 / dt
        )));
    }
    let period = ratio.round() * dt;
    let (a, b) = control::zoh(&model.ss.a, &model.ss.b, period);
    Ok((a, b, Some(1.0 / period)))
}

fn design_error(what: &str, bc: BoundaryCondition, e: &ControlError) -> AppError {
    AppError::Usage(format!("design {what} ({bc}): {e}"))
}

fn poles(d: &Design) -> Vec<[f64; 2]> {
    d.poles.iter().map(|&(re, im)| [re, im]).collect()
}

fn print(
    json: &GainJson,
    as_json: bool,
    title: &str,
    row_names: &[String],
    col_names: &[String],
    d: &Design,
) -> Result<(), AppError> {
    if as_json {
        return stdout_write(|w| crate::export::write_json(json, w));
    }
    stdout_write(|w| {
        writeln!(
            w,
            "{title}, {} ({}{}), {} states",
            json.condition,
            json.time,
            json.rate_hz.map(|r| format!(" at {r} Hz")).unwrap_or_default(),
            json.states.len()
        )?;
        let width = col_names.iter().map(String::len).max().unwrap_or(0).max(10);
        write!(w, "{:width$}", "")?;
        for r in row_names {
            write!(w, " {r:>12}")?;
        }
        writeln!(w)?;
        // Printed transposed: one line per state (or sensor), a column per input.
        let g = if d.gain.nrows() == row_names.len() {
            d.gain.transpose()
        } else {
            d.gain.clone()
        };
        for (i, name) in col_names.iter().enumerate() {
            write!(w, "{name:width$}")?;
            for j in 0..g.ncols() {
                write!(w, " {:>12.5e}", g[(i, j)])?;
            }
            writeln!(w)?;
        }
        writeln!(
            w,
            "closed-loop poles (1/s{}):",
            if json.rate_hz.is_some() { ", as z" } else { "" }
        )?;
        for p in &json.poles {
            writeln!(w, "  {:>14.6e} {:+.6e}i", p[0], p[1])?;
        }
        Ok(())
    })
}

#[derive(Debug, Serialize)]
struct ShaperJson {
    condition: String,
    kind: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    tolerance: Option<f64>,
    /// The modes shaped: frequency Hz and damping ratio.
    modes: Vec<ShapedMode>,
    /// [time s, amplitude].
    impulses: Vec<[f64; 2]>,
    duration_s: f64,
}

#[derive(Debug, Serialize)]
struct ShapedMode {
    frequency_hz: f64,
    damping_ratio: f64,
    /// Residual vibration (1 = unshaped) at 0.8, 0.9, 1.0, 1.1, 1.2 times
    /// the frequency.
    residual: Vec<[f64; 2]>,
}

const RATIOS: [f64; 5] = [0.8, 0.9, 1.0, 1.1, 1.2];

fn shaper(
    scenario: &ScenarioArgs,
    bc: BoundaryCondition,
    kind: Kind,
    count: usize,
    tolerance: f64,
    as_json: bool,
) -> Result<(), AppError> {
    let s = scenario.load()?;
    let engine = crate::engine::build(&s, bc)?;
    let total = Shaper::for_modes(kind, engine.modes(), count, tolerance)
        .map_err(|why| AppError::Usage(format!("--modes {count} --tolerance {tolerance}: {why}")))?;
    let flexible: Vec<_> = engine
        .modes()
        .iter()
        .filter(|m| m.frequency_hz > 0.0 && m.damped_frequency_hz > 0.0)
        .take(count)
        .copied()
        .collect();
    let json = ShaperJson {
        condition: bc.to_string(),
        kind: kind.name(),
        tolerance: (kind == Kind::Ei).then_some(tolerance),
        modes: flexible
            .iter()
            .map(|m| ShapedMode {
                frequency_hz: m.frequency_hz,
                damping_ratio: m.damping_ratio,
                residual: RATIOS
                    .iter()
                    .map(|&r| [r, total.residual(r * m.frequency_hz, m.damping_ratio)])
                    .collect(),
            })
            .collect(),
        impulses: total.impulses.iter().map(|&(t, a)| [t, a]).collect(),
        duration_s: total.duration(),
    };
    if as_json {
        return stdout_write(|w| crate::export::write_json(&json, w));
    }
    stdout_write(|w| {
        writeln!(
            w,
            "{} shaper, {}, {} mode(s): {} impulses over {:.6} s",
            kind.name().to_uppercase(),
            bc,
            flexible.len(),
            json.impulses.len(),
            json.duration_s
        )?;
        writeln!(w, "{:>12} {:>12}", "time (s)", "amplitude")?;
        for i in &json.impulses {
            writeln!(w, "{:>12.6} {:>12.6}", i[0], i[1])?;
        }
        writeln!(w, "residual vibration (1 = unshaped) at a frequency ratio of")?;
        write!(w, "{:>24}", "")?;
        for r in RATIOS {
            write!(w, " {r:>9.1}")?;
        }
        writeln!(w)?;
        for m in &json.modes {
            write!(w, "{:>9.4} Hz, ζ {:<8.4}", m.frequency_hz, m.damping_ratio)?;
            for r in &m.residual {
                write!(w, " {:>9.2e}", r[1])?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
}
