//! `flexarm design lqr|kalman|shaper`: controller and estimator gains on
//! the linear model's retained modes, and input shapers from its modes.

use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;

use super::{rows, stdout_write, AppError, ScenarioArgs, SingleBc};
use crate::control::shaper::{Kind, Shaper, DEFAULT_EI_TOLERANCE};
use crate::control::{Design, Weights};
use crate::model::BoundaryCondition;
use crate::scenario::Scenario;
use flexarm_setup::design;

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
            let (s, bc) = (common.scenario.load()?, common.bc.into());
            let w = Weights {
                angle: weights.q_angle,
                rate: weights.q_rate,
                modes: weights.q_modes,
                torque: weights.r,
            };
            let d = design::lqr(&s, bc, &w, common.rate_hz, common.max_frequency_hz, design::flag)
                .map_err(|e| refused(&s, e))?;
            let ss = &d.plant.model.ss;
            let json = GainJson {
                condition: bc.to_string(),
                time: time(d.plant.rate_hz),
                rate_hz: d.plant.rate_hz,
                states: ss.states.clone(),
                inputs: ss.inputs.clone(),
                outputs: Vec::new(),
                a: rows(&d.plant.a),
                b: rows(&d.plant.b),
                c: Vec::new(),
                g: Vec::new(),
                q: rows(&d.q),
                r: rows(&d.r),
                gain: rows(&d.design.gain),
                riccati: rows(&d.design.riccati),
                poles: poles(&d.design),
            };
            print(
                &json,
                common.json,
                "LQR gain K (u = -K x)",
                &ss.inputs,
                &ss.states,
                &d.design,
            )
        }
        DesignWhat::Kalman {
            common,
            sensor,
            torque_noise,
        } => {
            let (s, bc) = (common.scenario.load()?, common.bc.into());
            let mut sensors = Vec::new();
            for spec in &sensor {
                let (name, sigma) = spec
                    .split_once('=')
                    .ok_or_else(|| AppError::Usage(format!("--sensor {spec}: expected NAME=SIGMA")))?;
                let sigma: f64 = sigma.parse().map_err(|_| {
                    AppError::Usage(format!(
                        "--sensor {spec}: SIGMA is a number (a standard deviation)"
                    ))
                })?;
                sensors.push((name.to_string(), sigma));
            }
            let d = design::kalman(
                &s,
                bc,
                &sensors,
                torque_noise,
                common.rate_hz,
                common.max_frequency_hz,
                design::flag,
            )
            .map_err(|e| refused(&s, e))?;
            let ss = &d.plant.model.ss;
            let json = GainJson {
                condition: bc.to_string(),
                time: time(d.plant.rate_hz),
                rate_hz: d.plant.rate_hz,
                states: ss.states.clone(),
                inputs: ss.inputs.clone(),
                outputs: d.outputs.clone(),
                a: rows(&d.plant.a),
                b: rows(&d.plant.b),
                c: rows(&d.c),
                g: rows(&d.plant.b),
                q: rows(&d.qn),
                r: rows(&d.rn),
                gain: rows(&d.design.gain),
                riccati: rows(&d.design.riccati),
                poles: poles(&d.design),
            };
            print(
                &json,
                common.json,
                "Kalman gain L",
                &ss.states,
                &d.outputs,
                &d.design,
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

/// "continuous" or "discrete".
fn time(rate_hz: Option<f64>) -> &'static str {
    if rate_hz.is_some() {
        "discrete"
    } else {
        "continuous"
    }
}

/// A refused design as the command line says it: a bad argument, or a
/// condition with no design model, is a usage error (status 2).
fn refused(s: &Scenario, e: design::DesignError) -> AppError {
    match e {
        design::DesignError::Argument(m) => AppError::Usage(m),
        design::DesignError::Model(e @ crate::error::ModelError::Unsupported(_)) => {
            AppError::Usage(format!("{}: design: {e}", s.source))
        }
        design::DesignError::Model(e) => AppError::Model(e),
        design::DesignError::Unsolvable(m) => AppError::Usage(format!("design {m}")),
    }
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
