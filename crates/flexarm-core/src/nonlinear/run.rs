//! Time integration of the floating-frame model.
//!
//! Newmark's average-acceleration rule (trapezoidal, `beta = 1/4`,
//! `gamma = 1/2`): implicit, unconditionally stable and without numerical
//! dissipation for the linear elastic part, so stiff links (32 elements at
//! 1 ms) need no small step, and the equations of motion hold at every
//! sample (the reported accelerations are theirs). Each step solves
//! `Q(q_{n+1}, v_{n+1}, a_{n+1}) = f(t_{n+1})` for `a_{n+1}` by Newton's
//! method with the iteration matrix `M(q) + h^2/4 K + h/2 C` (factored once
//! per step by [`super::solver`]); the neglected velocity and position
//! derivatives are `O(h omega)` of it. The predictor is the last
//! acceleration or, per link where that predicted the last step better, its
//! linear extrapolation; on the benchmark move 1.1 to 1.2 corrections per
//! step reach the tolerance. Steps are at most 1 ms; a longer sample
//! interval is split.

use nalgebra::DVector;

use super::motion::{Command, Move};
use super::solver::Solver;
use super::{Nonlinear, Options};
use crate::error::ModelError;
use crate::modal::Mode;
use crate::model::arm::MAX_LINKS;
use crate::model::{self, Arm, BoundaryCondition};
use crate::schema::{Layout, Quantity};
use crate::sim::{Excitation, Response};

/// Longest integration step, s.
pub const MAX_STEP: f64 = 1e-3;
/// Newton stops when the estimated error left in the accelerations is
/// below this fraction of them (infinity norms). The trapezoidal rule's own
/// error is far larger (`(omega h)^2 / 12`, 1e-5 at the first flexible mode
/// of the default arm); tightening this to 1e-8 changes no test result and
/// costs 20 to 50 % more iterations.
const TOLERANCE: f64 = 1e-7;
const MAX_ITERATIONS: usize = 30;

/// Commanded `(angle, rate, acceleration)` of every joint at one time.
type Refs = [(f64, f64, f64); MAX_LINKS];

/// A nonlinear simulation: model, command, excitation, sampling.
#[derive(Debug, Clone)]
pub struct NonlinearSim {
    /// The floating-frame model.
    pub model: Nonlinear,
    arm: Arm,
    command: Command,
    excitation: Excitation,
    dt: f64,
    substeps: usize,
    solver: Solver,
    /// Clamped-free torque excitation: the rigid-arm inertia of each joint
    /// in the initial pose (empty otherwise).
    reference_inertia: Vec<f64>,
    pulse_end: f64,
}

/// State at a sample: time index, coordinates, rates, accelerations, and
/// the generalized forces of the last residual (joint rows: torques).
#[derive(Debug, Clone)]
pub struct State {
    /// Sample index.
    pub sample: u64,
    /// Coordinates (joint angles, then link deflections).
    pub q: Vec<f64>,
    /// Their rates.
    pub v: Vec<f64>,
    /// Their accelerations.
    pub a: Vec<f64>,
    torque: Vec<f64>,
    /// Largest acceleration seen (sets the round-off floor of convergence).
    scale: f64,
    /// Last measured contraction of the Newton corrections, and the steps
    /// since it was measured.
    contraction: f64,
    since: u32,
    /// The same for the first correction (`c1 / c0`).
    first_contraction: f64,
    since_first: u32,
    /// Accelerations of the two samples before (for the predictor).
    history: [Vec<f64>; 2],
    steps: u64,
}

impl NonlinearSim {
    /// The simulation of `arm` under `bc`, following `moves`, set in motion by `excitation`, sampled every `dt` seconds.
    pub fn new(
        arm: &Arm,
        bc: BoundaryCondition,
        options: &Options,
        moves: &[Move],
        excitation: Excitation,
        dt: f64,
    ) -> Result<Self, ModelError> {
        let command = Command::for_excitation(arm.joint_count(), &excitation, moves)?;
        NonlinearSim::with_command(arm, bc, options, command, excitation, dt)
    }

    /// As [`NonlinearSim::new`] with a prepared command (for spins).
    pub fn with_command(
        arm: &Arm,
        bc: BoundaryCondition,
        options: &Options,
        command: Command,
        excitation: Excitation,
        dt: f64,
    ) -> Result<Self, ModelError> {
        crate::sim::check_sample_interval(dt)?;
        let k = arm.joint_count();
        if command.initial().len() != k {
            return Err(ModelError::JointCount {
                links: k,
                joints: command.initial().len(),
            });
        }
        if let Excitation::TorquePulse { joint, .. } | Excitation::TorqueStep { joint, .. } = excitation {
            if joint >= k {
                return Err(ModelError::ExcitationJoint {
                    joint: joint + 1,
                    joints: k,
                });
            }
        }
        let model = Nonlinear::new(arm, bc, options)?;
        let substeps = ((dt / MAX_STEP) - 1e-9).ceil().max(1.0) as usize;
        let h = dt / substeps as f64;
        let solver = Solver::new(&model, h * h / 4.0, h / 2.0)?;
        // Only a clamped-free torque excitation needs the joints' inertias.
        let torque = matches!(
            excitation,
            Excitation::TorquePulse { .. } | Excitation::TorqueStep { .. }
        );
        let reference_inertia = if bc == BoundaryCondition::ClampedFree && torque {
            let mut q = vec![0.0; model.size()];
            q[..k].copy_from_slice(command.initial());
            let mass = model.mass_matrix(&q);
            (0..k).map(|j| mass[(j, j)]).collect()
        } else {
            Vec::new()
        };
        let pulse_end = match excitation {
            Excitation::TorquePulse { duration, .. } => (duration / dt).round() * dt,
            _ => f64::INFINITY,
        };
        Ok(NonlinearSim {
            reference_inertia,
            model,
            arm: arm.clone(),
            command,
            excitation,
            dt,
            substeps,
            solver,
            pulse_end,
        })
    }

    /// The boundary condition.
    pub fn bc(&self) -> BoundaryCondition {
        self.model.bc
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Sample interval, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.model.joints()
    }

    /// The joints' command.
    pub fn command(&self) -> &Command {
        &self.command
    }

    /// Modes of the linearisation about the initial pose at rest: the
    /// undamped frequencies, each with the damped eigenvalue nearest to it
    /// in modulus (damping ratio `-Re/|lambda|`, damped frequency `Im/2 pi`).
    pub fn modes(&self) -> Result<Vec<Mode>, ModelError> {
        let mut q = vec![0.0; self.model.size()];
        q[..self.joints()].copy_from_slice(self.command.initial());
        let linear = self.model.linearisation(&q);
        let (omega, _) = linear.undamped()?;
        let mut lambda = linear.eigenvalues()?;
        let rigid = if self.model.prescribed() == 0 {
            self.model.servo.iter().filter(|s| s.kp == 0.0).count()
        } else {
            0
        };
        let tau = 2.0 * std::f64::consts::PI;
        Ok(omega
            .iter()
            .enumerate()
            .map(|(i, w)| {
                if i < rigid {
                    return Mode {
                        retained: true,
                        frequency_hz: 0.0,
                        damping_ratio: 0.0,
                        damped_frequency_hz: 0.0,
                        rigid: true,
                    };
                }
                let nearest = (0..lambda.len()).min_by(|&a, &b| {
                    (lambda[a].norm() - w)
                        .abs()
                        .total_cmp(&(lambda[b].norm() - w).abs())
                });
                let (zeta, fd) = match nearest {
                    Some(k) => {
                        let l = lambda.swap_remove(k);
                        let m = l.norm();
                        (if m > 0.0 { -l.re / m } else { 0.0 }, l.im / tau)
                    }
                    None => (0.0, w / tau),
                };
                Mode {
                    retained: true,
                    frequency_hz: w / tau,
                    damping_ratio: zeta,
                    damped_frequency_hz: fd,
                    rigid: false,
                }
            })
            .collect())
    }

    /// Excitation torque of joint `j` at `t` (pinned-free), N m.
    fn excitation_torque(&self, j: usize, t: f64) -> f64 {
        match self.excitation {
            Excitation::TorquePulse { joint, torque, .. } if joint == j && t < self.pulse_end - 1e-9 => {
                torque
            }
            Excitation::TorqueStep { joint, torque } if joint == j => torque,
            _ => 0.0,
        }
    }

    /// Commanded `(angle, rate, acceleration)` of joint `j` at `t`. In
    /// clamped-free a torque excitation moves the servo along the rigid-arm
    /// response `J_j theta'' + b_j theta' = u` (as in the linear model).
    #[inline(always)]
    fn reference(&self, j: usize, t: f64) -> (f64, f64, f64) {
        let (mut th, mut rate, mut acc) = self.command.eval(j, t);
        if self.model.bc == BoundaryCondition::ClampedFree {
            if let Excitation::TorquePulse { joint, torque, .. } | Excitation::TorqueStep { joint, torque } =
                self.excitation
            {
                if joint == j {
                    let (x, v, a) = rigid_response(
                        self.reference_inertia[j],
                        self.model.friction[j],
                        torque,
                        self.pulse_end,
                        t,
                    );
                    th += x;
                    rate += v;
                    acc += a;
                }
            }
        }
        (th, rate, acc)
    }

    /// Joint torques applied by the motors of a pinned-free arm at `t`:
    /// servo and excitation (and `d torque / d q`, `d torque / d v` are the
    /// servo gains, in the solver).
    #[inline(always)]
    fn applied(&self, j: usize, t: f64, refs: &Refs, q: &[f64], v: &[f64]) -> f64 {
        let s = self.model.servo[j];
        let (th, rate, _) = refs[j];
        s.kp * (th - q[j]) + s.kd * (rate - v[j]) + self.excitation_torque(j, t)
    }

    /// Commanded motion of every joint at `t`.
    #[inline(always)]
    fn references(&self, t: f64) -> Refs {
        let mut r = [(0.0, 0.0, 0.0); MAX_LINKS];
        for (j, x) in r.iter_mut().enumerate().take(self.joints()) {
            *x = self.reference(j, t);
        }
        r
    }

    /// Residual of the equations of motion at `t` into `r`; `forces` keeps
    /// the generalized forces (for the joint torques).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn residual(
        &self,
        t: f64,
        refs: &Refs,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        forces: &mut [f64],
        r: &mut [f64],
    ) {
        self.model.forces(q, v, a, forces);
        r.copy_from_slice(forces);
        let p = self.model.prescribed();
        for x in &mut r[..p] {
            *x = 0.0;
        }
        if p == 0 {
            for j in 0..self.joints() {
                r[j] += self.model.friction[j] * v[j] - self.applied(j, t, refs, q, v);
            }
        }
    }

    /// The state at `t = 0`.
    pub fn initial_state(&self) -> Result<State, ModelError> {
        let n = self.model.size();
        let k = self.joints();
        let (mut q, mut v, mut a) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for j in 0..k {
            let (th, rate, acc) = self.reference(j, 0.0);
            q[j] = th;
            v[j] = rate;
            if self.model.prescribed() > 0 {
                a[j] = acc;
            }
        }
        if let Excitation::TipDeflection { amplitude } = self.excitation {
            let shape = model::tip_deflection_shape(&self.arm, amplitude)?;
            add_link_shape(&self.model, &shape, &mut q);
        }
        let mut state = State {
            sample: 0,
            q,
            v,
            a,
            torque: vec![0.0; k],
            scale: 0.0,
            contraction: 1.0,
            since: 0,
            first_contraction: 1.0,
            since_first: 0,
            history: [Vec::new(), Vec::new()],
            steps: 0,
        };
        self.settle(&mut state)?;
        Ok(state)
    }

    /// Recomputes the accelerations (and torques) of `state` from the
    /// equations of motion: after the model or the state changed.
    pub fn settle(&self, state: &mut State) -> Result<(), ModelError> {
        let n = self.model.size();
        let p = self.model.prescribed();
        let t = state.sample as f64 * self.dt;
        let refs = self.references(t);
        for j in 0..p {
            state.a[j] = refs[j].2;
        }
        let (mut forces, mut r) = (vec![0.0; n], vec![0.0; n]);
        for x in &mut state.a[p..] {
            *x = 0.0;
        }
        self.residual(t, &refs, &state.q, &state.v, &state.a, &mut forces, &mut r);
        let m = self.model.mass_matrix(&state.q);
        let nf = n - p;
        let mff = m.view((p, p), (nf, nf)).into_owned();
        let rhs = -DVector::from_column_slice(&r[p..]);
        let af = mff
            .cholesky()
            .ok_or(ModelError::MassNotPositiveDefinite("nonlinear mass matrix"))?
            .solve(&rhs);
        state.a[p..].copy_from_slice(af.as_slice());
        self.residual(t, &refs, &state.q, &state.v, &state.a, &mut forces, &mut r);
        let mut torque = vec![0.0; self.joints()];
        self.torques(t, &refs, &state.q, &state.v, &forces, &mut torque);
        state.torque = torque;
        state.contraction = 1.0;
        state.first_contraction = 1.0;
        state.steps = 0;
        Ok(())
    }

    /// Adds the held tip-deflection shape of `amplitude` (m) to the links'
    /// deflections of `state` (the dashboard's kick).
    pub fn perturb(&self, state: &mut State, amplitude: f64) -> Result<(), ModelError> {
        let shape = model::tip_deflection_shape(&self.arm, amplitude)?;
        add_link_shape(&self.model, &shape, &mut state.q);
        self.settle(state)
    }

    fn torques(&self, t: f64, refs: &Refs, q: &[f64], v: &[f64], forces: &[f64], out: &mut [f64]) {
        for (j, x) in out.iter_mut().enumerate() {
            *x = if self.model.prescribed() > 0 {
                forces[j] + self.model.friction[j] * v[j]
            } else {
                self.applied(j, t, refs, q, v)
            };
        }
    }

    /// One Newmark step of length `h` from time `t`.
    #[inline(always)]
    fn step(&mut self, state: &mut State, t: f64, h: f64, work: &mut Work) -> Result<(), ModelError> {
        let n = self.model.size();
        let p = self.model.prescribed();
        let t1 = t + h;
        let (q0, v0, a0) = (&state.q, &state.v, &state.a);
        let a = &mut work.a;
        // Predictor: the last acceleration, or its linear extrapolation when
        // that would have predicted the last step better (smooth motion; not
        // when unresolved stiff modes alternate from step to step).
        a.copy_from_slice(a0);
        if state.steps >= 2 {
            let [a1, a2] = &state.history;
            // Per link (and for the free joint angles as one group).
            let mut groups: [(usize, usize); MAX_LINKS + 1] = [(0, 0); MAX_LINKS + 1];
            groups[0] = (p, self.joints().max(p));
            for (g, b) in groups[1..].iter_mut().zip(&self.model.bodies) {
                *g = (b.offset, b.offset + b.dofs);
            }
            for &(lo, hi) in &groups[..=self.joints()] {
                let (mut constant, mut linear) = (0.0f64, 0.0f64);
                for i in lo..hi {
                    constant = constant.max((a0[i] - a1[i]).abs());
                    linear = linear.max((a0[i] - 2.0 * a1[i] + a2[i]).abs());
                }
                if linear < constant {
                    for i in lo..hi {
                        a[i] = 2.0 * a0[i] - a1[i];
                    }
                }
            }
        }
        let (q, v) = (&mut work.q, &mut work.v);
        let refs = self.references(t1);
        for j in 0..p {
            let (th, rate, acc) = refs[j];
            q[j] = th;
            v[j] = rate;
            a[j] = acc;
        }
        // Accept when the error left after a correction, estimated as the
        // contraction rate times the correction, is below the tolerance.
        let mut converged = false;
        let mut previous = f64::INFINITY;
        let floor = 1e-12 * state.scale;
        for iteration in 0..MAX_ITERATIONS {
            for i in p..n {
                q[i] = q0[i] + h * v0[i] + 0.25 * h * h * (a0[i] + a[i]);
                v[i] = v0[i] + 0.5 * h * (a0[i] + a[i]);
            }
            self.residual(t1, &refs, q, v, a, &mut work.forces, &mut work.r);
            if iteration == 0 {
                self.solver.factor(&self.model, q, &mut work.dx)?;
            }
            self.solver.solve(&work.r, &mut work.dx);
            let (mut big, mut step) = (0.0f64, 0.0f64);
            for i in p..n {
                a[i] -= work.dx[i];
                big = big.max(a[i].abs());
                step = step.max(work.dx[i].abs());
            }
            if !step.is_finite() {
                return Err(ModelError::NonFinite {
                    what: "acceleration".into(),
                    time: t1,
                });
            }
            state.scale = state.scale.max(big);
            // The first correction removes the predictor's error, which the
            // iteration matrix handles almost exactly (the linear elastic
            // part), so its contraction c1/c0 is far stronger than the
            // asymptotic one (c2/c1). Each is measured when it occurs and
            // reused to judge later steps' first (for 16 steps) and second
            // (for 32 steps) corrections; past that a step iterates once more
            // to measure it again.
            let rate = match iteration {
                0 if state.since_first < 16 => state.first_contraction,
                0 => f64::INFINITY,
                1 => {
                    state.first_contraction = (step / previous).min(1.0);
                    state.since_first = 0;
                    if state.since < 32 {
                        state.contraction
                    } else {
                        f64::INFINITY
                    }
                }
                _ => {
                    let r = (step / previous).min(1.0);
                    state.contraction = r;
                    state.since = 0;
                    r
                }
            };
            // Round-off floor: the residual carries the elastic forces of the
            // unresolved stiff modes, so its round-off can reach ~1e-7 of the
            // accelerations; once the corrections stop contracting below
            // 1e-6 of them, the step has converged as far as it can.
            let stalled = iteration >= 2 && step >= 0.5 * previous && step <= 1e-6 * big;
            if step <= floor || rate * step <= TOLERANCE * big + floor || stalled {
                converged = true;
                break;
            }
            previous = step;
        }
        state.since += 1;
        state.since_first += 1;
        if !converged {
            return Err(ModelError::NoConvergence { time: t1 });
        }
        // Keep the accelerations of the last two steps for the predictor.
        let [h1, h2] = &mut state.history;
        std::mem::swap(h1, h2);
        h1.clear();
        h1.extend_from_slice(&state.a);
        state.steps += 1;
        for i in p..n {
            q[i] = q0[i] + h * v0[i] + 0.25 * h * h * (a0[i] + a[i]);
            v[i] = v0[i] + 0.5 * h * (a0[i] + a[i]);
        }
        self.torques(t1, &refs, q, v, &work.forces, &mut state.torque);
        std::mem::swap(&mut state.q, &mut work.q);
        std::mem::swap(&mut state.v, &mut work.v);
        std::mem::swap(&mut state.a, &mut work.a);
        Ok(())
    }

    /// An empty response with this model's outputs.
    pub fn response(&self, capacity: usize) -> Response {
        Response::new(self.bc(), Layout::planar(self.joints()), capacity)
    }

    /// Appends the sample `state` to `out`.
    #[inline(always)]
    pub fn record(&self, state: &State, out: &mut Response) {
        let mut frames = [super::Frame::default(); MAX_LINKS];
        self.model.frames(&state.q, &state.v, &state.a, &mut frames);
        let tips = self.model.tip_motion(&state.q, &state.v, &state.a, &frames);
        let layout = out.layout();
        for ((j, c), column) in layout.columns().zip(out.columns.iter_mut()) {
            let d = c.derivative as usize;
            let by_derivative = [&state.q, &state.v, &state.a];
            column.push(match c.quantity {
                Quantity::JointAngle => by_derivative[d][j],
                Quantity::ElasticDeflection => by_derivative[d][self.model.tip_deflection_index(j)],
                Quantity::AbsoluteDisplacement => tips[j][d][1],
                Quantity::Torque => state.torque[j],
                Quantity::TipX => tips[j][0][0],
                Quantity::TipZ => tips[j][0][1],
            });
        }
        out.time.push(state.sample as f64 * self.dt);
        let (t, u) = self.model.energy_in(&state.q, &state.v, &frames);
        out.energy.push(t + u + self.servo_energy(state));
    }

    /// `1/2 kp (theta_ref - theta)^2` of the pinned-free servos, J.
    #[inline(always)]
    fn servo_energy(&self, state: &State) -> f64 {
        let time = state.sample as f64 * self.dt;
        if self.model.prescribed() > 0 {
            return 0.0;
        }
        (0..self.joints())
            .map(|j| {
                let kp = self.model.servo[j].kp;
                let e = self.reference(j, time).0 - state.q[j];
                0.5 * kp * e * e
            })
            .sum()
    }

    /// Advances `state` by `samples` samples, appending each to `out`.
    pub fn advance(
        &mut self,
        state: &mut State,
        samples: usize,
        out: &mut Response,
    ) -> Result<(), ModelError> {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature `advance_avx2` is compiled for.
            return unsafe { self.advance_avx2(state, samples, out) };
        }
        self.advance_portable(state, samples, out)
    }

    /// [`NonlinearSim::advance`] compiled for 256-bit vectors. No FMA: Rust
    /// does not contract `a * b + c`, so the results are the same bits as
    /// the portable build's.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn advance_avx2(
        &mut self,
        state: &mut State,
        samples: usize,
        out: &mut Response,
    ) -> Result<(), ModelError> {
        self.advance_portable(state, samples, out)
    }

    #[inline(always)]
    fn advance_portable(
        &mut self,
        state: &mut State,
        samples: usize,
        out: &mut Response,
    ) -> Result<(), ModelError> {
        let n = self.model.size();
        let mut work = Work::new(n);
        let h = self.dt / self.substeps as f64;
        for _ in 0..samples {
            let t0 = state.sample as f64 * self.dt;
            for s in 0..self.substeps {
                self.step(state, t0 + s as f64 * h, h, &mut work)?;
            }
            state.sample += 1;
            if let Some(bad) = state.q.iter().position(|x| !x.is_finite()) {
                return Err(ModelError::NonFinite {
                    what: format!("coordinate {bad}"),
                    time: state.sample as f64 * self.dt,
                });
            }
            self.record(state, out);
        }
        Ok(())
    }

    /// `samples` samples from `t = 0` (the first is the initial state).
    pub fn run(&self, samples: usize) -> Result<Response, ModelError> {
        let mut sim = self.clone();
        let mut state = sim.initial_state()?;
        let mut out = sim.response(samples);
        if samples == 0 {
            return Ok(out);
        }
        sim.record(&state, &mut out);
        sim.advance(&mut state, samples - 1, &mut out)?;
        Ok(out)
    }
}

/// Adds a straight-arm nodal field `(y, y')` per link node (the linear
/// model's clamped-free shape) to the link-frame deflections in `q`: each
/// link's deflection relative to the tangent at its root.
fn add_link_shape(model: &Nonlinear, shape: &[Vec<(f64, f64)>], q: &mut [f64]) {
    for (i, body) in model.bodies.iter().enumerate() {
        let (y0, s0) = shape[i][0];
        let h = body.length / (body.dofs / 2) as f64;
        for (node, (y, s)) in shape[i].iter().enumerate().skip(1) {
            let x = node as f64 * h;
            q[body.offset + 2 * node - 2] += y - y0 - x * s0;
            q[body.offset + 2 * node - 1] += s - s0;
        }
    }
}

/// Scratch vectors of a step.
struct Work {
    q: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    r: Vec<f64>,
    dx: Vec<f64>,
    forces: Vec<f64>,
}

impl Work {
    fn new(n: usize) -> Self {
        Work {
            q: vec![0.0; n],
            v: vec![0.0; n],
            a: vec![0.0; n],
            r: vec![0.0; n],
            dx: vec![0.0; n],
            forces: vec![0.0; n],
        }
    }
}

/// Response of `J x'' + b x' = u` from rest, `u` on for `t < t_off`:
/// `(x, x', x'')` at `t`.
fn rigid_response(inertia: f64, friction: f64, u: f64, t_off: f64, t: f64) -> (f64, f64, f64) {
    let constant = |x0: f64, v0: f64, u: f64, tau: f64| {
        if friction > 0.0 {
            let r = friction / inertia;
            let vinf = u / friction;
            let e = (-r * tau).exp();
            let v = vinf + (v0 - vinf) * e;
            (
                x0 + vinf * tau + (v0 - vinf) * (1.0 - e) / r,
                v,
                (u - friction * v) / inertia,
            )
        } else {
            (
                x0 + v0 * tau + 0.5 * u * tau * tau / inertia,
                v0 + u * tau / inertia,
                u / inertia,
            )
        }
    };
    if t < t_off {
        constant(0.0, 0.0, u, t)
    } else {
        let (x, v, _) = constant(0.0, 0.0, u, t_off);
        constant(x, v, 0.0, t - t_off)
    }
}
