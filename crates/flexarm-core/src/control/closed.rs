//! The loop: sampled sensors, a discrete controller at its own rate, a
//! zero-order hold, and the actuator's limits, around any engine that
//! takes torques ([`Engine::peek_outputs`], [`Engine::hold_torques`]).
//!
//! At each controller tick `k` (every `period` samples, the first at the
//! first sample), in this order:
//!
//! 1. the sensors read the outputs of sample `k` as the model is about to
//!    produce it (positions and rates of the state at `t_k`; an
//!    acceleration with the torque held until then), each with its white
//!    noise (a seeded generator: the same seed, the same run to the bit),
//!    its quantisation and its delay (in ticks);
//! 2. the controller turns the readings into joint torques;
//! 3. the actuator limits them: the slew limit against the torque of the
//!    previous tick (`|Δu| <= slew · period`), then the torque limit;
//! 4. the torques are held from sample `k` on until the next tick.
//!
//! So a controller at the sample rate acts on each sample with no delay of
//! its own, as a discrete design on [`super::zoh`] assumes.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use super::{ControlError, DesignModel, Weights};
use crate::engine::Engine;
use crate::error::ModelError;
use crate::model::Arm;
use crate::schema::{Derivative, Quantity};
use crate::sim::Response;

/// What a sensor measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measured {
    /// A joint angle (an encoder), rad.
    Angle,
    /// A joint rate (a tachometer), rad/s.
    Rate,
    /// The absolute transverse tip displacement of a link, m.
    Tip,
    /// The elastic tip deflection of a link in its root frame (a strain
    /// gauge's bridge calibrated to it), m.
    Deflection,
    /// The absolute transverse tip acceleration of a link, m/s².
    Acceleration,
    /// A strain gauge: the bending strain `(t/2) w''` of a link at
    /// [`Sensor::position`] on a surface [`Sensor::half_thickness`] from
    /// the neutral axis (positive in tension where the link bends toward
    /// positive `w`'s opposite side), dimensionless.
    Strain,
    /// The rate of a strain gauge's reading, 1/s.
    StrainRate,
}

impl Measured {
    /// Its name in scenarios.
    pub fn name(self) -> &'static str {
        match self {
            Measured::Angle => "encoder",
            Measured::Rate => "rate",
            Measured::Tip => "tip",
            Measured::Deflection => "deflection",
            Measured::Acceleration => "accelerometer",
            Measured::Strain => "strain",
            Measured::StrainRate => "strain_rate",
        }
    }

    /// Its SI unit.
    pub fn unit(self) -> &'static str {
        match self {
            Measured::Angle => "rad",
            Measured::Rate => "rad/s",
            Measured::Tip | Measured::Deflection => "m",
            Measured::Acceleration => "m/s^2",
            Measured::Strain => "1",
            Measured::StrainRate => "1/s",
        }
    }

    /// Whether it is read from the state (a strain gauge) rather than from
    /// an output column.
    fn reads_state(self) -> bool {
        matches!(self, Measured::Strain | Measured::StrainRate)
    }

    fn column(self) -> (Quantity, Derivative) {
        match self {
            Measured::Strain | Measured::StrainRate => unreachable!("a strain gauge reads the state"),
            Measured::Angle => (Quantity::JointAngle, Derivative::Position),
            Measured::Rate => (Quantity::JointAngle, Derivative::Velocity),
            Measured::Tip => (Quantity::AbsoluteDisplacement, Derivative::Position),
            Measured::Deflection => (Quantity::ElasticDeflection, Derivative::Position),
            Measured::Acceleration => (Quantity::AbsoluteDisplacement, Derivative::Acceleration),
        }
    }
}

/// One sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    /// What it measures.
    pub measured: Measured,
    /// Of which joint (or of the link after it), 0-based.
    pub joint: usize,
    /// Standard deviation of its white noise, in its unit.
    pub noise: f64,
    /// Its quantum (an encoder's `2π / counts`), 0 for none.
    pub resolution: f64,
    /// Its delay, in its own samples (controller ticks at the
    /// controller's rate).
    pub delay: usize,
    /// It samples every this many controller ticks (its rate the
    /// controller's divided by it; 1: every tick), its reading held
    /// between.
    pub every: usize,
    /// A strain gauge's place along its link from the root, m (0 for the
    /// other sensors).
    pub position: f64,
    /// A strain gauge's distance from the neutral axis (half the link's
    /// thickness), m (0 for the other sensors).
    pub half_thickness: f64,
}

impl Sensor {
    /// An ideal sensor (no noise, no quantum, no delay) of `measured` on
    /// joint `joint`.
    pub fn ideal(measured: Measured, joint: usize) -> Sensor {
        Sensor {
            measured,
            joint,
            noise: 0.0,
            resolution: 0.0,
            delay: 0,
            every: 1,
            position: 0.0,
            half_thickness: 0.0,
        }
    }

    /// Its name as a reading (`theta1`, `theta1_vel`, `strain2`, ...).
    fn reading_name(&self, layout_names: &[String], column: Option<usize>) -> String {
        match (self.measured, column) {
            (Measured::Strain, _) => format!("strain{}", self.joint + 1),
            (Measured::StrainRate, _) => format!("strain{}_rate", self.joint + 1),
            (_, Some(c)) => layout_names[c].clone(),
            (_, None) => unreachable!("an output sensor has its column"),
        }
    }
}

/// The control law.
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    /// `u_j = −kp_j θ_j − kd_j θ'_j − g ε_j − g_r ε'_j` from each joint's
    /// angle and rate sensors (ideal ones where none is given) and the
    /// strain and strain-rate gauges on its link, if listed (active
    /// damping by strain feedback).
    Pd {
        /// Angle gains, N m/rad.
        kp: Vec<f64>,
        /// Rate gains, N m s/rad.
        kd: Vec<f64>,
        /// Strain gain `g`, N m per unit strain.
        strain_gain: f64,
        /// Strain-rate gain `g_r`, N m s per unit strain.
        strain_rate_gain: f64,
    },
    /// LQR state feedback `u = −K x` on the design model's true state,
    /// designed in discrete time at the controller rate.
    Lqr {
        /// Its weights.
        weights: Weights,
    },
    /// LQR on the estimate of a steady-state Kalman filter from the
    /// sensors (current-estimate form), both designed at the controller rate.
    Lqg {
        /// The regulator's weights.
        weights: Weights,
        /// The process noise the filter assumes: white torque noise of this
        /// standard deviation on every joint, N m.
        torque_noise: f64,
    },
    /// A user controller of the sensors' readings (ideal angle then rate
    /// sensors of every joint where none is listed).
    External(External),
}

impl Law {
    /// Its name in scenarios.
    pub fn name(&self) -> &'static str {
        match self {
            Law::Pd { .. } => "pd",
            Law::Lqr { .. } => "lqr",
            Law::Lqg { .. } => "lqg",
            Law::External(e) => e.kind,
        }
    }
}

/// A controller written outside the core: a function of the time and the
/// readings, called at every tick (the app's subprocess controller, a
/// Python function).
pub trait UserController: Send {
    /// The joint torques (N m, one per joint) at tick time `t` (s) from the
    /// sensors' `readings` (in [`Interface::readings`] order); an error in
    /// words stops the run.
    fn update(&mut self, t: f64, readings: &[f64]) -> Result<Vec<f64>, String>;
}

/// What a user controller is told when it is made.
#[derive(Debug, Clone, PartialEq)]
pub struct Interface {
    /// Number of joints (torques it returns).
    pub joints: usize,
    /// Its rate, Hz.
    pub rate_hz: f64,
    /// The output column each reading is of (`theta1`, `theta1_vel`,
    /// ...), in order.
    pub readings: Vec<String>,
}

/// Makes a user controller for one run (again on each restart).
pub type MakeController = dyn Fn(&Interface) -> Result<Box<dyn UserController>, String> + Send + Sync;

/// A user controller's law: how to make one, and what to call it.
#[derive(Clone)]
pub struct External {
    /// Its kind in scenarios and summaries (`process`, `python`).
    pub kind: &'static str,
    /// What it is, for messages (the command line, the function's name).
    pub describe: String,
    /// Makes one.
    pub make: std::sync::Arc<MakeController>,
}

impl std::fmt::Debug for External {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("External")
            .field("kind", &self.kind)
            .field("describe", &self.describe)
            .finish_non_exhaustive()
    }
}

/// Two are equal when they make controllers the same way (the same
/// maker).
impl PartialEq for External {
    fn eq(&self, other: &External) -> bool {
        self.kind == other.kind
            && self.describe == other.describe
            && std::sync::Arc::ptr_eq(&self.make, &other.make)
    }
}

/// A scenario's `[control]`: the law and what is around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    /// The law.
    pub law: Law,
    /// Ticks every this many samples (`>= 1`).
    pub period: usize,
    /// The sensors, in the order their readings reach the controller.
    pub sensors: Vec<Sensor>,
    /// Largest |torque| on each joint, N m (infinite: none).
    pub torque_limit: f64,
    /// Largest |d torque / dt| on each joint, N m/s (infinite: none).
    pub slew_limit: f64,
    /// Seed of the sensors' noise.
    pub seed: u64,
    /// The design model keeps the modes up to this frequency, Hz; `None`:
    /// the Nyquist frequency of the controller rate.
    pub max_frequency_hz: Option<f64>,
    /// A DC motor on every joint, driven by voltage (`None`: the law's
    /// torques act directly).
    pub motor: Option<Motor>,
}

/// A voltage-driven DC motor on every joint (docs/physics.md §11.5): the
/// link-side torque is `N k_t (V - k_e N theta') / R`, the drive applying
/// `V = u / gain` for the law's torque `u`, limited to the voltage limit.
/// The back-EMF part, `-(N^2 k_t k_e / R) theta'`, is viscous damping of
/// the joint, in the arm's motor damping (the plant and every design see
/// it); the loop applies `gain V`.
#[derive(Debug, Clone, PartialEq)]
pub struct Motor {
    /// Per joint: the link-side torque per volt at stall, `N k_t / R`,
    /// N m/V.
    pub gain: Vec<f64>,
    /// Largest |V|, V (infinite: none).
    pub voltage_limit: f64,
}

/// What the loop measured of itself, for the summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// The law's name.
    pub controller: &'static str,
    /// The controller rate, Hz.
    pub rate_hz: f64,
    /// The loop on the plant as simulated (every state, discretised at
    /// the controller period): `stable` (spectral radius below
    /// `1 − 1e-9`), `marginal` (within 1e-9 of 1: an undamped mode or a
    /// free joint the law does not hold), `unstable`, or `unknown` (a
    /// user controller, which flexarm cannot linearise).
    pub stability: &'static str,
    /// That spectral radius (the largest |z| of the closed loop's poles;
    /// `None` when unknown).
    pub spectral_radius: Option<f64>,
    /// The torque limit on every joint, N m (`None`: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<f64>,
    /// Per joint: largest |torque|, N m.
    pub peak_torque: Vec<f64>,
    /// Per joint: RMS torque, N m.
    pub rms_torque: Vec<f64>,
    /// Per joint: time at the torque or slew limit, s.
    pub time_saturated: Vec<f64>,
    /// Per joint: `∫ |τ θ'| dt`, the actuator's absolute mechanical work, J.
    pub control_energy: Vec<f64>,
    /// The listed sensors' output columns, in `[[control.sensor]]` order.
    pub sensors: Vec<SensorColumns>,
    /// With a motor: per joint, the largest |armature voltage|, V (its
    /// column `voltage{i}`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_voltage: Option<Vec<f64>>,
}

/// The output columns of one listed sensor (docs/physics.md §11.5): its
/// reading as the controller got it and what it measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SensorColumns {
    /// `sensor{i}`: the reading the controller got at the last tick (noise,
    /// quantisation and delay included), held between ticks.
    pub column: String,
    /// `sensor{i}_clean`: what the sensor measured at that tick, before
    /// its noise, quantisation and delay.
    pub clean: String,
    /// Its kind (`encoder`, `rate`, ...).
    pub kind: &'static str,
    /// Its joint (or the link after it), from 1.
    pub joint: usize,
    /// Its unit.
    pub unit: &'static str,
}

impl SensorColumns {
    fn of(i: usize, s: &Sensor) -> SensorColumns {
        use crate::schema::{sensor_column, SENSOR_COLUMNS};
        SensorColumns {
            column: sensor_column(SENSOR_COLUMNS[0].0, i),
            clean: sensor_column(SENSOR_COLUMNS[1].0, i),
            kind: s.measured.name(),
            joint: s.joint + 1,
            unit: s.measured.unit(),
        }
    }
}

/// A controller in the loop.
trait Controller: Send {
    fn update(&mut self, t: f64, readings: &[f64], state: Option<&[f64]>) -> Result<Vec<f64>, String>;
    fn reset(&mut self) -> Result<(), String>;
    fn needs_state(&self) -> bool {
        false
    }
}

/// A user controller, made again on each restart.
struct User {
    law: External,
    interface: Interface,
    controller: Box<dyn UserController>,
}

impl Controller for User {
    fn update(&mut self, t: f64, r: &[f64], _: Option<&[f64]>) -> Result<Vec<f64>, String> {
        let u = self.controller.update(t, r)?;
        if u.len() != self.interface.joints {
            return Err(format!(
                "it returned {} torques at t = {t} s, not one per joint ({})",
                u.len(),
                self.interface.joints
            ));
        }
        Ok(u)
    }
    fn reset(&mut self) -> Result<(), String> {
        self.controller = (self.law.make)(&self.interface)?;
        Ok(())
    }
}

struct Pd {
    kp: Vec<f64>,
    kd: Vec<f64>,
    /// Per joint: the readings' index of its angle and of its rate.
    angle: Vec<usize>,
    rate: Vec<usize>,
    /// Per joint: `(gain, reading)` of the strain terms on its link.
    strain: Vec<Vec<(f64, usize)>>,
}

impl Controller for Pd {
    fn update(&mut self, _: f64, r: &[f64], _: Option<&[f64]>) -> Result<Vec<f64>, String> {
        Ok((0..self.kp.len())
            .map(|j| {
                let pd = -self.kp[j] * r[self.angle[j]] - self.kd[j] * r[self.rate[j]];
                self.strain[j].iter().fold(pd, |u, &(g, i)| u - g * r[i])
            })
            .collect())
    }
    fn reset(&mut self) -> Result<(), String> {
        Ok(())
    }
}

struct StateFeedback {
    k: DMatrix<f64>,
}

impl Controller for StateFeedback {
    fn update(&mut self, _: f64, _: &[f64], x: Option<&[f64]>) -> Result<Vec<f64>, String> {
        let x = DVector::from_column_slice(x.expect("state feedback is given the state"));
        Ok((-(&self.k * x)).as_slice().to_vec())
    }
    fn reset(&mut self) -> Result<(), String> {
        Ok(())
    }
    fn needs_state(&self) -> bool {
        true
    }
}

/// LQG, current-estimate form: with the prediction `x̂⁻`,
/// `x̂ = x̂⁻ + M (y − C x̂⁻)`, `u = −K x̂`, `x̂⁻ ← Φ x̂ + Γ u`, where
/// `M = P Cᵀ (C P Cᵀ + Rn)⁻¹` from the filter's a priori covariance `P`.
struct Lqg {
    k: DMatrix<f64>,
    m: DMatrix<f64>,
    c: DMatrix<f64>,
    phi: DMatrix<f64>,
    gamma: DMatrix<f64>,
    predicted: DVector<f64>,
}

impl Controller for Lqg {
    fn update(&mut self, _: f64, r: &[f64], _: Option<&[f64]>) -> Result<Vec<f64>, String> {
        let y = DVector::from_column_slice(r);
        let innovation = y - &self.c * &self.predicted;
        let estimate = &self.predicted + &self.m * innovation;
        let u = -(&self.k * &estimate);
        self.predicted = &self.phi * estimate + &self.gamma * &u;
        Ok(u.as_slice().to_vec())
    }
    fn reset(&mut self) -> Result<(), String> {
        self.predicted.fill(0.0);
        Ok(())
    }
}

/// Where a sensor's reading comes from.
#[derive(Debug, Clone)]
enum Source {
    /// An output column.
    Column(usize),
    /// A row over the simulated state ([`Engine::peek_state`]).
    Row(Vec<f64>),
}

/// An engine with a controller in the loop.
pub struct Closed {
    inner: Box<dyn Engine>,
    /// Per sensor: its row over the simulated state when the inner engine
    /// runs the loop itself ([`Engine::advance_ticked`]; every source an
    /// output row or a strain row), else `None`.
    rows: Option<Vec<Vec<f64>>>,
    lp: Loop,
}

/// Everything of the loop but the plant: what a tick reads and decides.
struct Loop {
    spec: Spec,
    /// The design model (`None`: a model without one, the nonlinear
    /// model, under a law that needs none).
    design: Option<DesignModel>,
    controller: Box<dyn Controller>,
    /// Per sensor: its output column, or its row over the simulated state
    /// (a strain gauge).
    sources: Vec<Source>,
    /// Per sensor: its last `delay + 1` readings, newest last.
    history: Vec<std::collections::VecDeque<f64>>,
    /// How many of the sensors the scenario lists (the rest are the ideal
    /// ones a law adds): those have output columns.
    listed: usize,
    /// Per listed sensor: the reading the law got at the last tick, then
    /// what it measured then (before noise, quantum and delay).
    readings: Vec<f64>,
    clean: Vec<f64>,
    rng: rand_pcg::Pcg64Mcg,
    held: Vec<f64>,
    /// Torques added to the law's from outside ([`Engine::hold_torques`]:
    /// an importer's input, the FMU's), N m per joint.
    external: Vec<f64>,
    /// The tick of the torques held (`None`: before the first).
    last_tick: Option<u64>,
    /// The sample interval, s.
    dt: f64,
    stats: Stats,
    stability: (&'static str, Option<f64>),
    label: &'static str,
}

#[derive(Debug, Clone)]
struct Stats {
    samples: u64,
    peak: Vec<f64>,
    square: Vec<f64>,
    saturated: Vec<u64>,
    work: Vec<f64>,
    /// Per joint: whether the torques held now are at a limit.
    limited: Vec<bool>,
}

impl Stats {
    fn new(joints: usize) -> Stats {
        Stats {
            samples: 0,
            peak: vec![0.0; joints],
            square: vec![0.0; joints],
            saturated: vec![0; joints],
            work: vec![0.0; joints],
            limited: vec![false; joints],
        }
    }
}

impl Closed {
    /// Puts `inner` under the control of `spec`.
    pub fn new(inner: Box<dyn Engine>, spec: Spec) -> Result<Closed, ModelError> {
        let k = inner.joints();
        let layout = inner.layout();
        let dt = inner.dt() * spec.period as f64;
        let bad = |why: String| ModelError::Control(why);
        for s in &spec.sensors {
            if s.joint >= k {
                return Err(bad(format!(
                    "a {} sensor on joint {} (the arm has {k} joints)",
                    s.measured.name(),
                    s.joint + 1
                )));
            }
        }
        let source = |s: &Sensor| -> Result<Source, ModelError> {
            if s.measured.reads_state() {
                let (strain, rate) = inner.strain_rows(s.joint, s.position, s.half_thickness)?;
                Ok(Source::Row(if s.measured == Measured::Strain {
                    strain
                } else {
                    rate
                }))
            } else {
                let (q, d) = s.measured.column();
                Ok(Source::Column(
                    layout
                        .index(s.joint, q, d)
                        .expect("every joint has these columns"),
                ))
            }
        };
        let columns = spec
            .sensors
            .iter()
            .map(source)
            .collect::<Result<Vec<Source>, ModelError>>()?;
        // The linear models of the plant, for the designs and the stability
        // verdict (the nonlinear model's: its linearisation at the straight
        // pose). A model without them runs the laws that need none (PD, a
        // user controller), its stability unknown; a user controller on the
        // nonlinear model is not judged, so its linearisation is not made.
        let floating = inner.label() == "floating-frame model";
        let models = if floating && matches!(spec.law, Law::External(_)) {
            None
        } else {
            match (inner.design_model(), inner.simulated_model()) {
                (Ok(full), Ok(plant)) => Some((full, plant)),
                (Err(e), _) | (_, Err(e)) if matches!(spec.law, Law::Lqr { .. } | Law::Lqg { .. }) => {
                    return Err(e)
                }
                _ => None,
            }
        };
        let nyquist = 0.5 / dt;
        let linear = models.is_some();
        let (plant, design) = match models {
            Some((full, plant)) => (plant, full.up_to(spec.max_frequency_hz.unwrap_or(nyquist))),
            None => (DesignModel::empty(k), DesignModel::empty(k)),
        };
        let (phi_p, gamma_p) = super::zoh(&plant.ss.a, &plant.ss.b, dt);
        let np = plant.ss.a.nrows();
        let (phi, gamma) = super::zoh(&design.ss.a, &design.ss.b, dt);
        let control_error = |e: ControlError| bad(format!("{} design: {e}", spec.law.name()));
        let mut sensors = spec.sensors.clone();
        let listed = sensors.len();
        let mut columns = columns;
        let (controller, feedback): (Box<dyn Controller>, Feedback) = match &spec.law {
            Law::Pd {
                kp,
                kd,
                strain_gain,
                strain_rate_gain,
            } => {
                if kp.len() != k || kd.len() != k {
                    return Err(bad(format!("pd: one kp and one kd per joint ({k})")));
                }
                // Ideal sensors for what is not measured.
                let mut find = |m: Measured, j: usize| {
                    if let Some(i) = sensors.iter().position(|s| s.measured == m && s.joint == j) {
                        return i;
                    }
                    sensors.push(Sensor::ideal(m, j));
                    let (q, d) = m.column();
                    columns.push(Source::Column(layout.index(j, q, d).expect("a joint column")));
                    sensors.len() - 1
                };
                let angle: Vec<usize> = (0..k).map(|j| find(Measured::Angle, j)).collect();
                let rate: Vec<usize> = (0..k).map(|j| find(Measured::Rate, j)).collect();
                // The strain terms: each listed gauge on a joint's link.
                let strain: Vec<Vec<(f64, usize)>> = (0..k)
                    .map(|j| {
                        sensors
                            .iter()
                            .enumerate()
                            .filter(|(_, s)| s.joint == j)
                            .filter_map(|(i, s)| match s.measured {
                                Measured::Strain if *strain_gain != 0.0 => Some((*strain_gain, i)),
                                Measured::StrainRate if *strain_rate_gain != 0.0 => {
                                    Some((*strain_rate_gain, i))
                                }
                                _ => None,
                            })
                            .collect()
                    })
                    .collect();
                // Its gain on the plant's state, for the stability check, by
                // the delay of the readings it acts on (`g[d]`: on the state
                // `d` ticks before). A sensor slower than the controller
                // makes the loop periodic: not judged.
                let used = |j: usize| {
                    [(angle[j], kp[j]), (rate[j], kd[j])]
                        .into_iter()
                        .chain(strain[j].iter().map(|&(gain, i)| (i, gain)))
                        .filter(|(_, gain)| *gain != 0.0)
                        .collect::<Vec<(usize, f64)>>()
                };
                let longest = (0..k)
                    .flat_map(used)
                    .map(|(i, _)| sensors[i].delay)
                    .max()
                    .unwrap_or(0);
                let slow = (0..k).flat_map(used).any(|(i, _)| sensors[i].every > 1);
                let mut g = vec![DMatrix::zeros(k, np); longest + 1];
                for j in (0..k).filter(|_| linear) {
                    for (i, gain) in used(j) {
                        let row = on_states(&columns[i], &plant.ss.c, &plant.index);
                        let mut r = g[sensors[i].delay].row_mut(j);
                        r += row.transpose() * gain;
                    }
                }
                (
                    Box::new(Pd {
                        kp: kp.clone(),
                        kd: kd.clone(),
                        angle,
                        rate,
                        strain,
                    }),
                    if linear && !slow {
                        Feedback::Delayed(g)
                    } else {
                        Feedback::Unknown
                    },
                )
            }
            Law::Lqr { weights } => {
                let (q, r) = design.weights(weights);
                let d = super::dlqr(&phi, &gamma, &q, &r).map_err(control_error)?;
                // On the plant's state: the design states are a subset.
                let mut g = DMatrix::zeros(k, np);
                for (col, &i) in design.index.iter().enumerate() {
                    let at = plant
                        .index
                        .iter()
                        .position(|&p| p == i)
                        .expect("a design state is simulated");
                    g.column_mut(at).copy_from(&d.gain.column(col));
                }
                (Box::new(StateFeedback { k: d.gain }), Feedback::Static(g))
            }
            Law::External(law) => {
                if sensors.is_empty() {
                    for m in [Measured::Angle, Measured::Rate] {
                        for j in 0..k {
                            sensors.push(Sensor::ideal(m, j));
                            let (q, d) = m.column();
                            columns.push(Source::Column(layout.index(j, q, d).expect("a joint column")));
                        }
                    }
                }
                let names = layout.names();
                let interface = Interface {
                    joints: k,
                    rate_hz: 1.0 / dt,
                    readings: sensors
                        .iter()
                        .zip(&columns)
                        .map(|(s, c)| {
                            s.reading_name(
                                &names,
                                match c {
                                    Source::Column(i) => Some(*i),
                                    Source::Row(_) => None,
                                },
                            )
                        })
                        .collect(),
                };
                let controller = (law.make)(&interface)
                    .map_err(|why| bad(format!("{} controller {}: {why}", law.kind, law.describe)))?;
                (
                    Box::new(User {
                        law: law.clone(),
                        interface,
                        controller,
                    }),
                    Feedback::Unknown,
                )
            }
            Law::Lqg {
                weights,
                torque_noise,
            } => {
                if sensors.is_empty() {
                    return Err(bad("lqg needs at least one sensor ([[control.sensor]])".into()));
                }
                if let Some(s) = sensors
                    .iter()
                    .find(|s| s.measured == Measured::Acceleration || s.delay > 0 || s.every > 1)
                {
                    return Err(bad(format!(
                        "lqg's filter takes positions and rates without delay, at its own rate; the {} sensor on joint {} is not one",
                        s.measured.name(),
                        s.joint + 1
                    )));
                }
                let (q, r) = design.weights(weights);
                let reg = super::dlqr(&phi, &gamma, &q, &r).map_err(control_error)?;
                let c = DMatrix::from_fn(sensors.len(), design.ss.a.ncols(), |i, j| {
                    on_states(&columns[i], &design.ss.c, &design.index)[j]
                });
                // A sensor's variance: its noise, and its quantisation's
                // q²/12 (a filter trusting a perfect sensor has no
                // steady state to speak of).
                if let Some(i) = sensors.iter().position(|s| s.noise == 0.0 && s.resolution == 0.0) {
                    return Err(bad(format!(
                        "lqg: sensor {} ({} on joint {}) has neither noise nor resolution; the filter \
                         weighs each sensor by its variance, noise² + resolution²/12",
                        i + 1,
                        sensors[i].measured.name(),
                        sensors[i].joint + 1
                    )));
                }
                let rn = DMatrix::from_diagonal(&DVector::from_iterator(
                    sensors.len(),
                    sensors
                        .iter()
                        .map(|s| s.noise * s.noise + s.resolution * s.resolution / 12.0),
                ));
                let qn = DMatrix::identity(k, k) * (torque_noise * torque_noise);
                let est = super::dlqe(&phi, &gamma, &c, &qn, &rn).map_err(control_error)?;
                let p = &est.riccati;
                let s = &c * p * c.transpose() + &rn;
                let m = (p * c.transpose())
                    * s.clone()
                        .try_inverse()
                        .ok_or_else(|| bad("lqg: the innovation covariance is singular".into()))?;
                let n = design.ss.a.nrows();
                (
                    Box::new(Lqg {
                        k: reg.gain.clone(),
                        m: m.clone(),
                        c: c.clone(),
                        phi: phi.clone(),
                        gamma: gamma.clone(),
                        predicted: DVector::zeros(n),
                    }),
                    Feedback::Estimator {
                        k: reg.gain,
                        m,
                        c,
                        phi: phi.clone(),
                        gamma: gamma.clone(),
                        c_plant: DMatrix::from_fn(sensors.len(), np, |i, j| {
                            on_states(&columns[i], &plant.ss.c, &plant.index)[j]
                        }),
                    },
                )
            }
        };
        let stability = stability(&phi_p, &gamma_p, &feedback);
        let history = sensors
            .iter()
            .map(|s| std::collections::VecDeque::with_capacity(s.delay + 1))
            .collect();
        let mut spec = spec;
        spec.sensors = sensors;
        // The inner model's name, then the law's.
        let label = match (&spec.law, floating) {
            (Law::Pd { .. }, false) => "finite element model, discrete PD in the loop",
            (Law::Pd { .. }, true) => "floating-frame model, discrete PD in the loop",
            (Law::Lqr { .. }, false) => "finite element model, LQR in the loop",
            (Law::Lqr { .. }, true) => "floating-frame model, LQR in the loop",
            (Law::Lqg { .. }, false) => "finite element model, LQG in the loop",
            (Law::Lqg { .. }, true) => "floating-frame model, LQG in the loop",
            (Law::External(_), false) => "finite element model, a user controller in the loop",
            (Law::External(_), true) => "floating-frame model, a user controller in the loop",
        };
        // The rows the inner engine's own loop reads the sensors by (an
        // engine with output rows runs the loop itself).
        let rows = inner.output_row(0).is_ok().then(|| {
            columns
                .iter()
                .map(|c| match c {
                    Source::Column(i) => inner.output_row(*i),
                    Source::Row(r) => Ok(r.clone()),
                })
                .collect::<Result<Vec<Vec<f64>>, ModelError>>()
        });
        let rows = rows.transpose()?;
        let dt = inner.dt();
        Ok(Closed {
            rows,
            inner,
            lp: Loop {
                rng: rand_pcg::Pcg64Mcg::seed_from_u64(spec.seed),
                stats: Stats::new(k),
                held: vec![0.0; k],
                external: vec![0.0; k],
                last_tick: None,
                dt,
                spec,
                design: linear.then_some(design),
                controller,
                sources: columns,
                history,
                listed,
                readings: vec![0.0; listed],
                clean: vec![0.0; listed],
                stability,
                label,
            },
        })
    }

    /// What the loop measured of itself so far.
    pub fn metrics(&self) -> Metrics {
        self.lp.metrics()
    }

    /// A tick through the engine's sampling interface: the outputs and
    /// state it is about to produce, the law's torques held.
    fn tick(&mut self) -> Result<(), ModelError> {
        let y = self.inner.peek_outputs()?;
        let z = if self.lp.sources.iter().any(|s| matches!(s, Source::Row(_))) {
            self.inner.peek_state()?
        } else {
            Vec::new()
        };
        let state = if self.lp.controller.needs_state() {
            let design = self
                .lp
                .design
                .as_ref()
                .expect("a law that needs the state has a design model");
            Some(self.inner.design_state(design)?)
        } else {
            None
        };
        let raw: Vec<f64> = self
            .lp
            .sources
            .iter()
            .map(|s| match s {
                Source::Column(c) => y[*c],
                Source::Row(row) => dot(row, &z),
            })
            .collect();
        self.lp
            .decide(self.inner.next_sample(), |i| raw[i], state.as_deref())?;
        self.hold()
    }

    /// Holds the law's torques plus the external ones on the plant.
    fn hold(&mut self) -> Result<(), ModelError> {
        self.inner.hold_torques(&self.lp.total())
    }

    /// The samples as [`Engine::advance`] makes them, the inner engine
    /// running the loop itself: the same ticks read from its states
    /// ([`Engine::advance_ticked`]).
    fn advance_by_rows(&mut self, count: usize, out: &mut Response) -> Result<(), ModelError> {
        let rows = self.rows.as_ref().expect("rows for the engine's own loop");
        let lp = &mut self.lp;
        let (k0, from) = (self.inner.next_sample(), out.len());
        let before = (lp.held.clone(), lp.stats.limited.clone());
        let before_read = (lp.readings.clone(), lp.clean.clone());
        let mut changes: Vec<(u64, Vec<f64>, Vec<bool>)> = Vec::new();
        let mut reads: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        let index: Option<Vec<usize>> = lp
            .controller
            .needs_state()
            .then(|| lp.design.as_ref().expect("a design model").index.clone());
        let mut state = Vec::new();
        let ran = self.inner.advance_ticked(count, out, &mut |k, z| {
            if !lp.due(k) {
                return Ok(None);
            }
            let x = index.as_ref().map(|index| {
                state.clear();
                state.extend(index.iter().map(|&i| z[i]));
                state.as_slice()
            });
            lp.decide(k, |i| dot(&rows[i], z), x)?;
            changes.push((k, lp.held.clone(), lp.stats.limited.clone()));
            if lp.listed > 0 {
                reads.push((lp.readings.clone(), lp.clean.clone()));
            }
            Ok(Some(lp.total()))
        });
        // What was held over each stretch of the samples produced.
        let mut start = from;
        let (mut held, mut limited) = before;
        let (mut read, mut clean) = before_read;
        let mut reads = reads.into_iter();
        for (k, h, l) in changes {
            let at = (from + (k - k0) as usize).min(out.len());
            lp.account(out, start..at, &held, &limited);
            lp.fill_with(out, at, &read, &clean, &held);
            (start, held, limited) = (at, h, l);
            if let Some((r, c)) = reads.next() {
                (read, clean) = (r, c);
            }
        }
        lp.account(out, start..out.len(), &held, &limited);
        lp.fill_with(out, out.len(), &read, &clean, &held);
        ran
    }
}

impl Loop {
    /// What the loop measured of itself so far.
    fn metrics(&self) -> Metrics {
        let dt = self.dt;
        let n = self.stats.samples.max(1) as f64;
        Metrics {
            controller: self.spec.law.name(),
            rate_hz: 1.0 / (dt * self.spec.period as f64),
            stability: self.stability.0,
            spectral_radius: self.stability.1,
            torque_limit: self
                .spec
                .torque_limit
                .is_finite()
                .then_some(self.spec.torque_limit),
            peak_torque: self.stats.peak.clone(),
            rms_torque: self.stats.square.iter().map(|s| (s / n).sqrt()).collect(),
            time_saturated: self.stats.saturated.iter().map(|s| *s as f64 * dt).collect(),
            control_energy: self.stats.work.clone(),
            sensors: self.spec.sensors[..self.listed]
                .iter()
                .enumerate()
                .map(|(i, s)| SensorColumns::of(i, s))
                .collect(),
            peak_voltage: self
                .spec
                .motor
                .as_ref()
                .map(|m| self.stats.peak.iter().zip(&m.gain).map(|(u, g)| u / g).collect()),
        }
    }

    /// The tick before sample `k`: each sensor's reading (`read(i)`: the
    /// value sensor `i` sees, before its noise) noised, quantised and
    /// delayed, the law's torques from them (and from `state`, the design
    /// model's state, for state feedback), limited, and kept as the
    /// torques held from `k` on.
    fn decide(
        &mut self,
        k: u64,
        read: impl Fn(usize) -> f64,
        state: Option<&[f64]>,
    ) -> Result<(), ModelError> {
        let mut readings = Vec::with_capacity(self.sources.len());
        let tick = k / self.spec.period as u64;
        for (i, s) in self.spec.sensors.iter().enumerate() {
            let h = &mut self.history[i];
            // A sensor slower than the controller samples at its own ticks
            // (its first at the first tick) and holds its reading between.
            if s.every == 1 || tick % s.every as u64 == 0 || h.is_empty() {
                let mut v = read(i);
                if i < self.listed {
                    self.clean[i] = v;
                }
                if s.noise > 0.0 {
                    let e: f64 = StandardNormal.sample(&mut self.rng);
                    v += s.noise * e;
                }
                if s.resolution > 0.0 {
                    v = (v / s.resolution).round() * s.resolution;
                }
                h.push_back(v);
                while h.len() > s.delay + 1 {
                    h.pop_front();
                }
            }
            // Before the delay has filled, the first reading.
            readings.push(*h.front().expect("a reading"));
        }
        self.readings.copy_from_slice(&readings[..self.listed]);
        let t = k as f64 * self.dt;
        let wanted = self.controller.update(t, &readings, state).map_err(|why| {
            ModelError::Control(match &self.spec.law {
                Law::External(e) => format!("{} controller {}: {why}", e.kind, e.describe),
                law => format!("{}: {why}", law.name()),
            })
        })?;
        let period = self.dt * self.spec.period as f64;
        let step = self.spec.slew_limit * period;
        for (j, w) in wanted.iter().enumerate() {
            let mut u = if w.is_finite() { *w } else { 0.0 };
            let mut limited = false;
            if self.last_tick.is_some() && (u - self.held[j]).abs() > step {
                u = self.held[j] + step.copysign(u - self.held[j]);
                limited = true;
            }
            if u.abs() > self.spec.torque_limit {
                u = self.spec.torque_limit.copysign(u);
                limited = true;
            }
            if let Some(m) = &self.spec.motor {
                // The drive's voltage for it, within the limit.
                if (u / m.gain[j]).abs() > m.voltage_limit {
                    u = (m.voltage_limit * m.gain[j]).copysign(u);
                    limited = true;
                }
            }
            self.held[j] = u;
            self.stats.limited[j] = limited;
        }
        if let Some(bad) = wanted.iter().position(|w| !w.is_finite()) {
            return Err(ModelError::NonFinite {
                what: format!("the controller's torque {}", bad + 1),
                time: t,
            });
        }
        self.last_tick = Some(k);
        Ok(())
    }

    /// The law's torques plus the external ones.
    fn total(&self) -> Vec<f64> {
        self.held.iter().zip(&self.external).map(|(a, b)| a + b).collect()
    }

    /// Whether the law is due to update before sample `k`.
    fn due(&self, k: u64) -> bool {
        k % self.spec.period as u64 == 0 && self.last_tick != Some(k)
    }

    /// Adds the samples `range` of `out`, produced with the law's torques
    /// `held` (`limited`: at a limit), to the statistics.
    fn account(&mut self, out: &Response, range: std::ops::Range<usize>, held: &[f64], limited: &[bool]) {
        let n = range.len();
        if n == 0 {
            return;
        }
        for (j, &u) in held.iter().enumerate() {
            let rate = &out.signal(j, Quantity::JointAngle, Derivative::Velocity)[range.clone()];
            self.stats.peak[j] = self.stats.peak[j].max(u.abs());
            self.stats.square[j] += u * u * n as f64;
            self.stats.work[j] += rate.iter().map(|w| (u * w).abs()).sum::<f64>() * self.dt;
            if limited[j] {
                self.stats.saturated[j] += n as u64;
            }
        }
        self.stats.samples += n as u64;
    }

    /// Extends the listed sensors' columns of `out` to `upto` samples with
    /// the readings and clean values of the last tick (none where `out`
    /// has no such columns: a response not made by
    /// [`Engine::new_response`]).
    fn fill(&self, out: &mut Response, upto: usize) {
        self.fill_with(out, upto, &self.readings, &self.clean, &self.held);
    }

    /// [`fill`](Self::fill) with the readings, clean values and law's
    /// torques (the motor's voltage columns) of a tick.
    fn fill_with(&self, out: &mut Response, upto: usize, readings: &[f64], clean: &[f64], held: &[f64]) {
        let first = out.layout().len();
        let values = readings.iter().zip(clean).flat_map(|(r, c)| [*r, *c]);
        let volts = self
            .spec
            .motor
            .iter()
            .flat_map(|m| held.iter().zip(&m.gain).map(|(u, g)| u / g));
        for (column, v) in out.columns[first..].iter_mut().zip(values.chain(volts)) {
            column.resize(upto, v);
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// A sensor's row over the states of a model (`c`, `index` of
/// [`DesignModel`]): its output row, or its row over the simulated state
/// at the model's states (a strain gauge; the held inputs' part, a
/// position's static correction, left out as the stability check and the
/// filter treat the other outputs' `D`).
fn on_states(source: &Source, c: &DMatrix<f64>, index: &[usize]) -> DVector<f64> {
    match source {
        Source::Column(i) => c.row(*i).transpose(),
        Source::Row(row) => DVector::from_iterator(index.len(), index.iter().map(|&i| row[i])),
    }
}

/// The most stacked states the stability check of a delayed PD takes
/// (a dense eigenvalue problem of that size, about a second).
const DELAYED_STATES: usize = 2000;

/// How the controller acts on the state, for the stability check.
enum Feedback {
    /// A user controller: not known.
    Unknown,
    /// `u = −G x_plant` (PD from the plant's outputs, LQR on the design
    /// states within the plant's).
    Static(DMatrix<f64>),
    /// `u_k = −Σ_d G_d x_plant,k−d`: PD from readings delayed `d` ticks
    /// (`G_0` alone: [`Feedback::Static`]).
    Delayed(Vec<DMatrix<f64>>),
    /// LQG: regulator `K` and filter `M` on the design model `(Φ, Γ, C)`,
    /// the filter reading `C_p x_plant`.
    Estimator {
        k: DMatrix<f64>,
        m: DMatrix<f64>,
        c: DMatrix<f64>,
        phi: DMatrix<f64>,
        gamma: DMatrix<f64>,
        c_plant: DMatrix<f64>,
    },
}

/// The closed loop's stability on the plant as simulated (every state,
/// static corrections included, discretised at the controller period):
/// the spectral radius of `Φ_p − Γ_p G`, or with an estimator of the
/// augmented `[x_p; x̂⁻]` loop, with `x̂ = M C_p x_p + (I − M C) x̂⁻`:
/// `x_p⁺ = Φ_p x_p − Γ_p K x̂`, `x̂⁻⁺ = (Φ − Γ K) x̂`.
fn stability(phi_p: &DMatrix<f64>, gamma_p: &DMatrix<f64>, fb: &Feedback) -> (&'static str, Option<f64>) {
    let closed = match fb {
        Feedback::Unknown => return ("unknown", None),
        Feedback::Static(g) => phi_p - gamma_p * g,
        Feedback::Delayed(g) if g.len() == 1 => phi_p - gamma_p * &g[0],
        Feedback::Delayed(g) => {
            // On the stacked states `[x_k; x_k−1; ...; x_k−D]`: the first
            // block row steps the plant, the others shift.
            let (np, d) = (phi_p.nrows(), g.len() - 1);
            if np * (d + 1) > DELAYED_STATES {
                // Too long a delay to judge at a dense eigenvalue cost.
                return ("unknown", None);
            }
            let mut big = DMatrix::zeros(np * (d + 1), np * (d + 1));
            big.view_mut((0, 0), (np, np)).copy_from(phi_p);
            for (lag, gl) in g.iter().enumerate() {
                let mut block = big.view_mut((0, lag * np), (np, np));
                block -= gamma_p * gl;
            }
            for b in 1..=d {
                big.view_mut((b * np, (b - 1) * np), (np, np))
                    .copy_from(&DMatrix::identity(np, np));
            }
            big
        }
        Feedback::Estimator {
            k,
            m,
            c,
            phi,
            gamma,
            c_plant,
        } => {
            let (np, n) = (phi_p.nrows(), phi.nrows());
            let eye = DMatrix::<f64>::identity(n, n);
            let mc = m * c_plant; // n x np
            let rest = &eye - m * c; // n x n
            let gk = gamma_p * k; // np x n
            let cl = phi - gamma * k; // n x n
            let mut big = DMatrix::zeros(np + n, np + n);
            big.view_mut((0, 0), (np, np)).copy_from(&(phi_p - &gk * &mc));
            big.view_mut((0, np), (np, n)).copy_from(&(-(&gk * &rest)));
            big.view_mut((np, 0), (n, np)).copy_from(&(&cl * &mc));
            big.view_mut((np, np), (n, n)).copy_from(&(&cl * &rest));
            big
        }
    };
    let rho = super::riccati::spectral_radius(&closed);
    let verdict = if rho < 1.0 - 1e-9 {
        "stable"
    } else if rho <= 1.0 + 1e-9 {
        "marginal"
    } else {
        "unstable"
    };
    (verdict, Some(rho))
}

impl Engine for Closed {
    crate::engine::pass_to_inner!();
    fn label(&self) -> &'static str {
        self.lp.label
    }
    /// The inner engine's columns, then each listed sensor's reading and
    /// clean value ([`SensorColumns`]).
    fn new_response(&self, capacity: usize) -> Response {
        let mut r = self.inner.new_response(capacity);
        for c in self.metrics().sensors {
            r.add_column(c.column, capacity);
            r.add_column(c.clean, capacity);
        }
        if self.lp.spec.motor.is_some() {
            for j in 0..self.inner.joints() {
                r.add_column(
                    crate::schema::sensor_column(crate::schema::VOLTAGE_COLUMN.0, j),
                    capacity,
                );
            }
        }
        r
    }
    fn describe(&self) -> Vec<String> {
        let mut lines = self.inner.describe();
        let m = self.metrics();
        lines.push(match (&self.lp.spec.law, m.spectral_radius) {
            (Law::External(e), _) => format!(
                "control: {} controller {} at {} Hz, {} reading(s); closed loop stability unknown",
                e.kind,
                e.describe,
                m.rate_hz,
                self.lp.spec.sensors.len()
            ),
            (_, None) => format!(
                "control: {} at {} Hz, {} sensor(s); closed loop stability unknown ({})",
                m.controller,
                m.rate_hz,
                self.lp.spec.sensors.len(),
                if self.lp.design.is_none() {
                    "no linear model of this plant to judge it by"
                } else {
                    "not judged: a sensor slower than the controller, or a delay longer than the check takes"
                }
            ),
            (_, rho) => format!(
                "control: {} at {} Hz on {} design states, {} sensor(s); closed loop {} (spectral radius {:.9}{})",
                m.controller,
                m.rate_hz,
                self.lp.design.as_ref().map_or(0, |d| d.ss.a.nrows()),
                self.lp.spec.sensors.len(),
                m.stability,
                rho.unwrap_or(f64::NAN),
                if self.lp.label.starts_with("floating-frame") {
                    ", of its linearisation at the straight pose"
                } else {
                    ""
                }
            ),
        });
        lines
    }
    fn advance(&mut self, mut count: usize, out: &mut Response) -> Result<(), ModelError> {
        let ran = if self.rows.is_some() {
            self.advance_by_rows(count, out)
        } else {
            let period = self.lp.spec.period as u64;
            let mut ran = Ok(());
            while count > 0 && ran.is_ok() {
                let k = self.inner.next_sample();
                if self.lp.due(k) {
                    self.tick()?;
                }
                let n = ((period - k % period) as usize).min(count);
                let from = out.len();
                ran = self.inner.advance(n, out);
                let (held, limited) = (self.lp.held.clone(), self.lp.stats.limited.clone());
                self.lp.account(out, from..out.len(), &held, &limited);
                self.lp.fill(out, out.len());
                count -= n;
            }
            ran
        };
        ran.map_err(|e| match e {
            ModelError::NonFinite { .. } if self.lp.stability.0 == "unstable" => {
                ModelError::Control(format!(
                    "the closed loop is unstable (spectral radius {:.9} at {} Hz), and the run diverged: {e}",
                    self.lp.stability.1.unwrap_or(f64::NAN),
                    1.0 / (self.inner.dt() * self.lp.spec.period as f64)
                ))
            }
            e => e,
        })
    }
    fn rebuild(&mut self, arm: &Arm) -> Result<(), ModelError> {
        self.inner.rebuild(arm)?;
        self.hold()
    }
    fn restart(&mut self) -> Result<(), ModelError> {
        self.inner.restart()?;
        let lp = &mut self.lp;
        lp.controller.reset().map_err(ModelError::Control)?;
        for h in &mut lp.history {
            h.clear();
        }
        lp.held.fill(0.0);
        lp.external.fill(0.0);
        lp.last_tick = None;
        lp.readings.fill(0.0);
        lp.clean.fill(0.0);
        lp.rng = rand_pcg::Pcg64Mcg::seed_from_u64(lp.spec.seed);
        lp.stats = Stats::new(lp.held.len());
        Ok(())
    }
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError> {
        let old = old
            .as_any()
            .downcast_ref::<Closed>()
            .ok_or(ModelError::Unsupported(
                "a running state continues only on the same model kind",
            ))?;
        self.inner.continue_from(old.inner.as_ref())?;
        self.lp.held.clone_from(&old.lp.held);
        self.lp.external.clone_from(&old.lp.external);
        self.lp.last_tick = old.lp.last_tick;
        if self.lp.listed == old.lp.listed {
            self.lp.readings.clone_from(&old.lp.readings);
            self.lp.clean.clone_from(&old.lp.clean);
        }
        self.hold()
    }
    /// The outputs of the next sample with the torques held then: the law
    /// updates first where it is due (once: the advance after it does not
    /// update again).
    fn peek_outputs(&mut self) -> Result<Vec<f64>, ModelError> {
        if self.lp.due(self.inner.next_sample()) {
            self.tick()?;
        }
        self.inner.peek_outputs()
    }
    /// Torques added to the law's from the next sample on (an importer's
    /// input), replacing what an earlier call added.
    fn hold_torques(&mut self, torques: &[f64]) -> Result<(), ModelError> {
        if torques.len() != self.lp.external.len() {
            return Err(ModelError::Unsupported("one torque per joint"));
        }
        self.lp.external.copy_from_slice(torques);
        self.hold()
    }
    fn control_metrics(&self) -> Option<Metrics> {
        Some(self.metrics())
    }
}
