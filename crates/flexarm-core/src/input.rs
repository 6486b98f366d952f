//! Input signals: joint torques as functions of time (step, sine, chirp,
//! PRBS, a sampled table), added to the excitation's and to a
//! controller's.
//!
//! Every input is sampled at the model's sample instants `t_k = k dt` and
//! held over the interval after it (a zero-order hold), which is what the
//! linear model's exact propagation assumes of its inputs; a frequency
//! above the Nyquist frequency `1 / (2 dt)` would alias, so
//! [`Input::check`] refuses it. The equations are in `docs/physics.md`
//! §12.

use std::sync::Arc;

use crate::engine::Engine;
use crate::error::ModelError;
use crate::model::Arm;
use crate::sim::Response;

/// Orders of the maximum-length sequences [`Waveform::Prbs`] can play.
pub const PRBS_ORDERS: std::ops::RangeInclusive<u32> = 2..=16;

/// Taps (1-based bit numbers) of a maximum-length Fibonacci shift register
/// of each order 2..=16: its feedback polynomial is primitive, so the
/// register runs through all `2^n − 1` nonzero states (a test checks it).
const PRBS_TAPS: [&[u32]; 15] = [
    &[2, 1],
    &[3, 2],
    &[4, 3],
    &[5, 3],
    &[6, 5],
    &[7, 6],
    &[8, 6, 5, 4],
    &[9, 5],
    &[10, 7],
    &[11, 9],
    &[12, 11, 10, 4],
    &[13, 12, 11, 8],
    &[14, 13, 12, 2],
    &[15, 14],
    &[16, 15, 13, 4],
];

/// The shape of an input in time, `τ` the time since its start.
#[derive(Debug, Clone, PartialEq)]
pub enum Waveform {
    /// `a`.
    Step {
        /// Amplitude, N m.
        amplitude: f64,
    },
    /// `a sin(2π f τ + φ)`.
    Sine {
        /// Amplitude, N m.
        amplitude: f64,
        /// Frequency, Hz.
        frequency_hz: f64,
        /// Phase at the start, rad.
        phase: f64,
    },
    /// A linear sweep `a sin(2π (f0 τ + (f1 − f0) τ² / (2 T)))` for
    /// `0 <= τ <= T`, zero after: its instantaneous frequency goes from
    /// `f0` to `f1` in `T`.
    Chirp {
        /// Amplitude, N m.
        amplitude: f64,
        /// Frequency at the start, Hz.
        f0_hz: f64,
        /// Frequency at the end, Hz.
        f1_hz: f64,
        /// Sweep time `T`, s.
        duration: f64,
    },
    /// `±a` by the bits of a maximum-length sequence of `order` (period
    /// `2^order − 1` bits), one bit every `bit_time`, repeated: its
    /// spectrum is flat up to about `0.44 / bit_time`.
    Prbs {
        /// Amplitude, N m.
        amplitude: f64,
        /// Length of one bit, s.
        bit_time: f64,
        /// Order of the shift register, [`PRBS_ORDERS`].
        order: u32,
    },
    /// A joint servo's commanded angle `θc(t)` (commanded moves, shaped
    /// or not) as the torque it adds under the servo condition,
    /// `kp θc + kd θc'`: the servo's `−kp (θ − θc) − kd (θ' − θc')` is
    /// the condition's own `−kp θ − kd θ'` plus this. Only the servo
    /// condition has a servo to command.
    Command {
        /// The commanded angles of every joint (the input's joint is the
        /// one played).
        command: Arc<crate::nonlinear::Command>,
        /// The servo's angle gain, N m/rad (the joint's `servo_kp`).
        kp: f64,
        /// Its rate gain, N m s/rad (`servo_kd`).
        kd: f64,
    },
    /// Linear interpolation in a table (times strictly increasing), zero
    /// outside it: a measured or designed input.
    Table {
        /// Times, s, from the input's start.
        times: Arc<[f64]>,
        /// Values at those times, N m.
        values: Arc<[f64]>,
    },
    /// A joint servo's commanded angle tabulated in time (linear between
    /// rows, zero outside the table), as the torque it adds under the
    /// servo condition, `kp θc + kd θc'` (as [`Waveform::Command`]), with
    /// `θc'` the slope of the row interval a sample starts (the rate held
    /// over the sample's interval with the angle).
    CommandTable {
        /// Times, s, from the input's start.
        times: Arc<[f64]>,
        /// Commanded angles at those times, rad.
        angles: Arc<[f64]>,
        /// The servo's angle gain, N m/rad (the joint's `servo_kp`).
        kp: f64,
        /// Its rate gain, N m s/rad (`servo_kd`).
        kd: f64,
    },
}

impl Waveform {
    /// Its name in scenarios.
    pub fn name(&self) -> &'static str {
        match self {
            Waveform::Step { .. } => "step",
            Waveform::Sine { .. } => "sine",
            Waveform::Chirp { .. } => "chirp",
            Waveform::Prbs { .. } => "prbs",
            Waveform::Command { .. } => "command",
            Waveform::Table { .. } => "table",
            Waveform::CommandTable { .. } => "command table",
        }
    }
}

/// One input: a waveform on a joint's torque from `start` to `stop`.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    /// The joint, 0-based.
    pub joint: usize,
    /// When it starts, s (zero before).
    pub start: f64,
    /// When it stops, s (zero from then on; infinite: never).
    pub stop: f64,
    /// Its shape.
    pub waveform: Waveform,
}

/// Why an input cannot be played.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("input {index} ({kind} on joint {joint}): {why}")]
pub struct InputError {
    /// Its position in the scenario's list, 1-based.
    pub index: usize,
    /// Its waveform's name.
    pub kind: &'static str,
    /// Its joint, 1-based.
    pub joint: usize,
    /// Why, in words.
    pub why: String,
}

impl Input {
    /// Whether it can be played on an arm of `joints` joints sampled every
    /// `dt` without aliasing: every number finite, the joint on the arm,
    /// frequencies below the Nyquist frequency, a PRBS bit no shorter
    /// than a sample, a table of two or more strictly increasing times.
    pub fn check(&self, index: usize, joints: usize, dt: f64) -> Result<(), InputError> {
        let err = |why: String| InputError {
            index: index + 1,
            kind: self.waveform.name(),
            joint: self.joint + 1,
            why,
        };
        if self.joint >= joints {
            return Err(err(format!("the arm has {joints} joints")));
        }
        if !self.start.is_finite() || self.start < 0.0 || self.stop.is_nan() || self.stop < self.start {
            return Err(err(format!(
                "start {} and stop {} must satisfy 0 <= start <= stop",
                self.start, self.stop
            )));
        }
        let nyquist = 0.5 / dt;
        let below_nyquist = |what: &str, f: f64| {
            if !f.is_finite() || f < 0.0 || f >= nyquist {
                Err(err(format!(
                    "{what} {f} Hz must be in [0, {nyquist}) Hz, below the Nyquist frequency of the \
                     sample interval {dt} s (it would alias)"
                )))
            } else {
                Ok(())
            }
        };
        let amplitude = match &self.waveform {
            Waveform::Step { amplitude } => *amplitude,
            Waveform::Sine {
                amplitude,
                frequency_hz,
                phase,
            } => {
                below_nyquist("frequency", *frequency_hz)?;
                if !phase.is_finite() {
                    return Err(err("the phase must be finite".into()));
                }
                *amplitude
            }
            Waveform::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            } => {
                below_nyquist("f0", *f0_hz)?;
                below_nyquist("f1", *f1_hz)?;
                if !duration.is_finite() || *duration <= 0.0 {
                    return Err(err(format!("the sweep time {duration} s must be positive")));
                }
                *amplitude
            }
            Waveform::Prbs {
                amplitude,
                bit_time,
                order,
            } => {
                if !PRBS_ORDERS.contains(order) {
                    return Err(err(format!(
                        "order {order} must be in {}..={}",
                        PRBS_ORDERS.start(),
                        PRBS_ORDERS.end()
                    )));
                }
                if !bit_time.is_finite() || *bit_time < dt * (1.0 - 1e-9) {
                    return Err(err(format!(
                        "the bit time {bit_time} s must be at least the sample interval {dt} s"
                    )));
                }
                *amplitude
            }
            Waveform::Command { command, kp, kd } => {
                if command.initial().len() != joints {
                    return Err(err(format!("a command of {} joints", command.initial().len())));
                }
                if !(kp.is_finite() && kd.is_finite()) {
                    return Err(err("the servo gains must be finite".into()));
                }
                0.0
            }
            Waveform::Table { times, values } => {
                check_table(times, values).map_err(err)?;
                0.0
            }
            Waveform::CommandTable {
                times,
                angles,
                kp,
                kd,
            } => {
                check_table(times, angles).map_err(err)?;
                if !(kp.is_finite() && kd.is_finite()) {
                    return Err(err("the servo gains must be finite".into()));
                }
                0.0
            }
        };
        if !amplitude.is_finite() {
            return Err(err("the amplitude must be finite".into()));
        }
        Ok(())
    }

    /// Its torque at `t`, N m.
    pub fn at(&self, t: f64, prbs: &[bool]) -> f64 {
        // Sample times are `k dt`, products with round-off: a relative
        // slack of 1e-9 puts an edge that falls on a sample at that sample.
        let slack = 1e-9 * t.abs().max(1.0);
        if t + slack < self.start || t + slack >= self.stop {
            return 0.0;
        }
        let tau = (t - self.start).max(0.0);
        match &self.waveform {
            Waveform::Step { amplitude } => *amplitude,
            Waveform::Sine {
                amplitude,
                frequency_hz,
                phase,
            } => amplitude * (std::f64::consts::TAU * frequency_hz * tau + phase).sin(),
            Waveform::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            } => {
                if tau > duration + slack {
                    0.0
                } else {
                    let cycles = f0_hz * tau + (f1_hz - f0_hz) * tau * tau / (2.0 * duration);
                    amplitude * (std::f64::consts::TAU * cycles).sin()
                }
            }
            Waveform::Prbs {
                amplitude, bit_time, ..
            } => {
                let bit = ((tau + slack) / bit_time).floor() as usize % prbs.len().max(1);
                if prbs.get(bit).copied().unwrap_or(false) {
                    *amplitude
                } else {
                    -amplitude
                }
            }
            Waveform::Command { command, kp, kd } => {
                let (angle, rate, _) = command.eval(self.joint, tau);
                kp * angle + kd * rate
            }
            Waveform::Table { times, values } => interpolate(times, values, tau, slack),
            Waveform::CommandTable {
                times,
                angles,
                kp,
                kd,
            } => kp * interpolate(times, angles, tau, slack) + kd * slope(times, angles, tau, slack),
        }
    }
}

/// Whether `times` and `values` make a table: two or more rows, every
/// entry finite, the times strictly increasing; the fault in words.
fn check_table(times: &[f64], values: &[f64]) -> Result<(), String> {
    if times.len() != values.len() || times.len() < 2 {
        return Err(format!(
            "a table needs two or more rows of a time and a value (has {} times, {} values)",
            times.len(),
            values.len()
        ));
    }
    if let Some(i) = times.iter().chain(values.iter()).position(|x| !x.is_finite()) {
        return Err(format!(
            "entry {} of the table is not finite",
            i % times.len() + 1
        ));
    }
    if let Some(i) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(format!(
            "its times must increase: row {} at {} s is not after row {} at {} s",
            i + 2,
            times[i + 1],
            i + 1,
            times[i]
        ));
    }
    Ok(())
}

/// The slope of the row interval `[times[i], times[i + 1])` that `t`
/// starts (a time on a row, within `slack`, takes the interval after it);
/// zero outside the table.
fn slope(times: &[f64], values: &[f64], t: f64, slack: f64) -> f64 {
    let (first, last) = (times[0], times[times.len() - 1]);
    if t + slack < first || t + slack >= last {
        return 0.0;
    }
    let i = times
        .partition_point(|&x| x <= t + slack)
        .clamp(1, times.len() - 1);
    (values[i] - values[i - 1]) / (times[i] - times[i - 1])
}

/// Linear interpolation, zero outside `[times[0], times[last]]`.
fn interpolate(times: &[f64], values: &[f64], t: f64, slack: f64) -> f64 {
    let (first, last) = (times[0], times[times.len() - 1]);
    if t + slack < first || t - slack > last {
        return 0.0;
    }
    linear(times, values, t)
}

/// `values` at time `t`, linear between the rows of `times` (ascending,
/// distinct), held at the first and the last row outside them; 0 for no
/// rows. The one interpolation of a table in time: the CSV inputs, the
/// dashboard's measured torques and its residual against the rig.
pub fn linear(times: &[f64], values: &[f64], t: f64) -> f64 {
    match times.len() {
        0 => 0.0,
        1 => values[0],
        n => {
            let t = t.clamp(times[0], times[n - 1]);
            // The first time after t (at least index 1).
            let i = times.partition_point(|&x| x <= t).clamp(1, n - 1);
            let (t0, t1) = (times[i - 1], times[i]);
            let s = (t - t0) / (t1 - t0);
            values[i - 1] + s * (values[i] - values[i - 1])
        }
    }
}

/// One period of the maximum-length sequence of `order`
/// ([`PRBS_ORDERS`]): `2^order − 1` bits, from the all-ones state.
pub fn prbs(order: u32) -> Vec<bool> {
    let taps = PRBS_TAPS[(order.clamp(2, 16) - 2) as usize];
    let order = order.clamp(2, 16);
    let mask = (1u32 << order) - 1;
    let mut state = mask;
    (0..mask)
        .map(|_| {
            let out = state & 1 == 1;
            let feedback = taps.iter().fold(0, |f, &t| f ^ (state >> (order - t)) & 1);
            state = ((state >> 1) | (feedback << (order - 1))) & mask;
            out
        })
        .collect()
}

/// An engine driven by inputs: the sum of its inputs at each sample is held
/// over that sample's interval, added to what a controller holds
/// ([`Engine::hold_torques`] on this engine).
pub struct Driven {
    inner: Box<dyn Engine>,
    inputs: Vec<Input>,
    /// Per input: its PRBS bits (empty for the other waveforms).
    bits: Vec<Vec<bool>>,
    /// The torques a controller holds.
    extra: Vec<f64>,
    /// The torques held on the inner engine, and from which sample.
    held: Option<(u64, Vec<f64>)>,
}

impl Driven {
    /// `inner` driven by `inputs` (checked with [`Input::check`]).
    pub fn new(inner: Box<dyn Engine>, inputs: Vec<Input>) -> Result<Driven, ModelError> {
        for (i, input) in inputs.iter().enumerate() {
            input.check(i, inner.joints(), inner.dt())?;
            if matches!(
                input.waveform,
                Waveform::Command { .. } | Waveform::CommandTable { .. }
            ) && inner.bc() != crate::model::BoundaryCondition::Servo
            {
                return Err(ModelError::Unsupported(
                    "a commanded move in the linear model drives the joints' servos: the servo condition \
                     (--bc servo); pinned-free has no servo to follow it and clamped-free holds its joints",
                ));
            }
        }
        let bits = inputs
            .iter()
            .map(|i| match i.waveform {
                Waveform::Prbs { order, .. } => prbs(order),
                _ => Vec::new(),
            })
            .collect();
        Ok(Driven {
            extra: vec![0.0; inner.joints()],
            inner,
            inputs,
            bits,
            held: None,
        })
    }

    /// The torques of sample `k`: the inputs' and the controller's.
    fn torques_at(&self, k: u64) -> Vec<f64> {
        let t = k as f64 * self.inner.dt();
        let mut u = self.extra.clone();
        for (input, bits) in self.inputs.iter().zip(&self.bits) {
            u[input.joint] += input.at(t, bits);
        }
        u
    }

    /// Holds the torques of the next sample on the inner engine, if they
    /// are not held already.
    fn hold_next(&mut self) -> Result<(), ModelError> {
        let k = self.inner.next_sample();
        let u = self.torques_at(k);
        if self.held.as_ref().map(|(_, h)| h) != Some(&u) {
            self.inner.hold_torques(&u)?;
        }
        self.held = Some((k, u));
        Ok(())
    }
}

impl Engine for Driven {
    crate::engine::pass_to_inner!();
    fn label(&self) -> &'static str {
        self.inner.label()
    }
    fn describe(&self) -> Vec<String> {
        let mut lines = self.inner.describe();
        for i in &self.inputs {
            lines.push(format!(
                "input: {} on joint {} from {} s{}",
                match i.waveform {
                    Waveform::Command { .. } | Waveform::CommandTable { .. } => i.waveform.name().to_string(),
                    _ => format!("{} torque", i.waveform.name()),
                },
                i.joint + 1,
                i.start,
                if i.stop.is_finite() {
                    format!(" to {} s", i.stop)
                } else {
                    String::new()
                }
            ));
        }
        lines
    }
    fn advance(&mut self, mut count: usize, out: &mut Response) -> Result<(), ModelError> {
        while count > 0 {
            self.hold_next()?;
            let (k, u) = self.held.clone().expect("held");
            // The run of samples with the same torques.
            let mut n = 1;
            while n < count && self.torques_at(k + n as u64) == u {
                n += 1;
            }
            self.inner.advance(n, out)?;
            count -= n;
        }
        Ok(())
    }
    fn rebuild(&mut self, arm: &Arm) -> Result<(), ModelError> {
        self.inner.rebuild(arm)?;
        // A command follows the servo gains of the new arm.
        for input in &mut self.inputs {
            if let Waveform::Command { kp, kd, .. } | Waveform::CommandTable { kp, kd, .. } =
                &mut input.waveform
            {
                let servo = arm.joints()[input.joint].servo;
                (*kp, *kd) = (servo.kp, servo.kd);
            }
        }
        self.held = None;
        self.hold_next()
    }
    fn restart(&mut self) -> Result<(), ModelError> {
        self.inner.restart()?;
        self.extra.fill(0.0);
        self.held = None;
        Ok(())
    }
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError> {
        let old = old
            .as_any()
            .downcast_ref::<Driven>()
            .ok_or(ModelError::Unsupported(
                "a running state continues only on the same model kind",
            ))?;
        self.inner.continue_from(old.inner.as_ref())?;
        self.extra.clone_from(&old.extra);
        self.held = None;
        self.hold_next()
    }
    fn peek_outputs(&mut self) -> Result<Vec<f64>, ModelError> {
        self.hold_next()?;
        self.inner.peek_outputs()
    }
    fn peek_state(&mut self) -> Result<Vec<f64>, ModelError> {
        self.hold_next()?;
        self.inner.peek_state()
    }
    fn hold_torques(&mut self, torques: &[f64]) -> Result<(), ModelError> {
        if torques.len() != self.extra.len() {
            return Err(ModelError::Unsupported("one torque per joint"));
        }
        self.extra.copy_from_slice(torques);
        self.hold_next()
    }
    fn control_metrics(&self) -> Option<crate::control::closed::Metrics> {
        self.inner.control_metrics()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_prbs_order_has_its_maximum_length() {
        for order in PRBS_ORDERS {
            let bits = prbs(order);
            let n = (1usize << order) - 1;
            assert_eq!(bits.len(), n);
            // A maximum-length sequence has 2^(n-1) ones and returns to
            // its first state only after the whole period: every window of
            // `order` bits but all-zeros appears once.
            let ones = bits.iter().filter(|b| **b).count();
            assert_eq!(ones, 1 << (order - 1), "order {order}");
            let mut seen = vec![false; n + 1];
            for i in 0..n {
                let w = (0..order as usize).fold(0usize, |w, j| (w << 1) | bits[(i + j) % n] as usize);
                assert!(w != 0 && !seen[w], "order {order}: window {w} at {i}");
                seen[w] = true;
            }
        }
    }

    #[test]
    fn a_chirp_sweeps_its_instantaneous_frequency() {
        let chirp = Input {
            joint: 0,
            start: 1.0,
            stop: f64::INFINITY,
            waveform: Waveform::Chirp {
                amplitude: 2.0,
                f0_hz: 1.0,
                f1_hz: 11.0,
                duration: 5.0,
            },
        };
        assert_eq!(chirp.at(0.5, &[]), 0.0);
        // Its instantaneous frequency is f0 + (f1 - f0) tau / T, so over
        // tau in [2, 3] s it makes f0 + (f1 - f0) (3^2 - 2^2) / (2 T) = 6
        // cycles (12 sign changes), over the whole sweep 5 + 25 = 30.
        let changes = |from: f64, to: f64| {
            let n = ((to - from) / 1e-5) as usize;
            (0..n)
                .filter(|&i| {
                    let t = 1.0 + from + i as f64 * 1e-5;
                    chirp.at(t, &[]).signum() != chirp.at(t + 1e-5, &[]).signum()
                })
                .count()
        };
        assert!(
            (changes(2.0, 3.0) as i64 - 12).abs() <= 1,
            "{}",
            changes(2.0, 3.0)
        );
        assert!(
            (changes(0.0, 5.0) as i64 - 60).abs() <= 1,
            "{}",
            changes(0.0, 5.0)
        );
        assert_eq!(chirp.at(6.5, &[]), 0.0);
    }

    #[test]
    fn a_table_interpolates_and_is_zero_outside() {
        let input = Input {
            joint: 0,
            start: 0.0,
            stop: f64::INFINITY,
            waveform: Waveform::Table {
                times: vec![0.0, 1.0, 3.0].into(),
                values: vec![0.0, 2.0, -2.0].into(),
            },
        };
        assert_eq!(input.at(0.5, &[]), 1.0);
        assert_eq!(input.at(2.0, &[]), 0.0);
        assert_eq!(input.at(3.0, &[]), -2.0);
        assert_eq!(input.at(3.5, &[]), 0.0);
        assert!(input.check(0, 1, 1e-3).is_ok());
        let bad = Input {
            waveform: Waveform::Table {
                times: vec![0.0, 1.0, 1.0].into(),
                values: vec![0.0; 3].into(),
            },
            ..input
        };
        let e = bad.check(0, 1, 1e-3).unwrap_err();
        assert!(e.why.contains("row 3"), "{e}");
    }

    #[test]
    fn a_frequency_above_nyquist_is_refused() {
        let sine = |f: f64| Input {
            joint: 0,
            start: 0.0,
            stop: f64::INFINITY,
            waveform: Waveform::Sine {
                amplitude: 1.0,
                frequency_hz: f,
                phase: 0.0,
            },
        };
        assert!(sine(499.0).check(0, 3, 1e-3).is_ok());
        let e = sine(500.0).check(0, 3, 1e-3).unwrap_err();
        assert!(e.why.contains("alias"), "{e}");
        assert!(sine(1.0).check(0, 0, 1e-3).is_err());
    }
}
