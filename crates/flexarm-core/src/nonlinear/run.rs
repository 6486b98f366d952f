//! Time integration of the floating-frame model.
//!
//! The generalized-alpha method (Chung & Hulbert 1993) in the form of
//! Arnold & Brüls (2007), [`Alpha`]: implicit, unconditionally stable,
//! second order, with its numerical dissipation set by one number, the
//! spectral radius at infinity `rho` (`[solver] spectral_radius`). At
//! `rho = 1` it is Newmark's average-acceleration rule (no dissipation);
//! below 1 the modes the step does not resolve (the stiff modes of a fine
//! mesh, `omega h >> 1`) lose the factor `rho` per step, while the resolved
//! ones keep their energy to `O((omega h)^3)`. The equations of motion hold
//! at every sample (the reported accelerations are theirs): each step solves
//! `Q(q_{n+1}, v_{n+1}, a_{n+1}) = f(t_{n+1})` for `a_{n+1}` by Newton's
//! method with the iteration matrix `M(q) + beta' h^2 K + gamma' h C`
//! (factored by [`super::solver`] at most every 8 steps, `REFACTOR_AFTER`,
//! and afresh for a step's second correction); the neglected velocity and
//! position derivatives are `O(h omega)` of it. The predictor is the last
//! acceleration or, per link where that predicted the last step better, its
//! linear extrapolation; on the benchmark move 1.1 to 1.2 corrections per
//! step reach the tolerance. The torques of prescribed joints are the joint
//! rows of `Q` at each reported state.
//!
//! Steps are at most 1 ms; a longer sample interval is split. A step whose
//! Newton iteration fails (no convergence, a non-finite value, an
//! indefinite iteration matrix) is rejected and retried at half the length,
//! down to [`MAX_HALVINGS`] halvings; after [`GROW_AFTER`] accepted steps the
//! length doubles again (never past a sample boundary). A run that fails at
//! the smallest step is diagnosed: the error names the physical limit the
//! arm reached (a deflection beyond the model's range, a link that buckles
//! under its centrifugal load) and when.

use nalgebra::DVector;

use super::motion::{Command, Move};
use super::solver::Solver;
use super::{Nonlinear, Options};
use crate::error::ModelError;
use crate::modal::Mode;
use crate::model::arm::MAX_LINKS;
use crate::model::{self, Arm, BoundaryCondition};
use crate::schema::{Layout, Quantity};
use crate::signal::all_finite;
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
/// Steps an iteration matrix's factor serves before it is taken again at
/// the current configuration. `M(q)` changes by `O(h q')` of itself per step
/// (1e-3 on the benchmark move), so a factor 8 steps old contracts the
/// first correction almost as well as a fresh one: on the benchmark move
/// the corrections per step rise by 0.2 % (pinned-free) and 1.4 %
/// (clamped-free), and 7 factors in 8 are saved. A step that needs a
/// second correction takes a fresh factor for it.
const REFACTOR_AFTER: u32 = 8;
/// A Newton iteration that has stopped contracting is accepted when its
/// correction moves the coordinates by less than this fraction of the arm's
/// length: the round-off floor of the accelerations of a fine mesh's slope
/// coordinates (their mass falls as the cube of the element length) is far
/// above 1e-6 of the accelerations, but far below any deflection.
const STALL_DISPLACEMENT: f64 = 1e-10;
/// A rejected step is retried at half the length, at most this many times
/// in a row (the smallest step is `2^-10`, about a thousandth, of the
/// largest).
pub const MAX_HALVINGS: u32 = 10;
/// Accepted steps at a reduced length before it doubles again.
pub const GROW_AFTER: u32 = 4;
/// Elastic slope (rad, in the link's frame) beyond which the floating-frame
/// model is out of its range: its foreshortening is the second-order term
/// `1/2 w'^2`, whose error is a quarter of it at 0.4 rad, and the mass
/// matrix it gives loses positive definiteness near there.
pub const SLOPE_RANGE: f64 = 0.4;

/// The generalized-alpha step (Chung & Hulbert 1993) as Arnold & Brüls
/// (2007) write it for multibody systems: the equations of motion hold at
/// the end of each step for the true accelerations `x = q''_{n+1}`, and a
/// pseudo-acceleration `p` carries the dissipation,
///
/// ```text
/// (1 - alpha_m) p_{n+1} + alpha_m p_n = (1 - alpha_f) x_{n+1} + alpha_f x_n
/// q_{n+1} = q_n + h v_n + h^2 ((1/2 - beta) p_n + beta p_{n+1})
/// v_{n+1} = v_n + h ((1 - gamma) p_n + gamma p_{n+1})
/// alpha_m = (2 rho - 1) / (rho + 1),  alpha_f = rho / (rho + 1),
/// gamma = 1/2 - alpha_m + alpha_f,    beta = (1 - alpha_m + alpha_f)^2 / 4
/// ```
///
/// with `p_0 = x_0`. `rho = 1` gives `alpha_m = alpha_f = 1/2`, `p = x`:
/// the average-acceleration rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alpha {
    /// Spectral radius at infinity.
    pub rho: f64,
    beta: f64,
    gamma: f64,
    /// `p_{n+1} = cx x_{n+1} + (ca x_n - cp p_n)`.
    cx: f64,
    ca: f64,
    cp: f64,
}

impl Alpha {
    /// The step of spectral radius `rho` at infinity (`0..=1`).
    pub fn new(rho: f64) -> Self {
        let am = (2.0 * rho - 1.0) / (rho + 1.0);
        let af = rho / (rho + 1.0);
        Alpha {
            rho,
            beta: 0.25 * (1.0 - am + af) * (1.0 - am + af),
            gamma: 0.5 - am + af,
            cx: (1.0 - af) / (1.0 - am),
            ca: af / (1.0 - am),
            cp: am / (1.0 - am),
        }
    }

    /// `p_{n+1}` from the new acceleration `x`, the last one `x0` and the
    /// last pseudo-acceleration `p0` (`x` itself at `rho = 1`: `x0 - p0`
    /// is then exactly zero).
    #[inline(always)]
    pub fn pseudo(&self, x: f64, x0: f64, p0: f64) -> f64 {
        self.cx * x + (self.ca * x0 - self.cp * p0)
    }

    /// `q_{n+1}`.
    #[inline(always)]
    pub fn position(&self, q0: f64, v0: f64, p0: f64, p1: f64, h: f64) -> f64 {
        q0 + h * v0 + h * h * ((0.5 - self.beta) * p0 + self.beta * p1)
    }

    /// `v_{n+1}`.
    #[inline(always)]
    pub fn velocity(&self, v0: f64, p0: f64, p1: f64, h: f64) -> f64 {
        v0 + h * ((1.0 - self.gamma) * p0 + self.gamma * p1)
    }

    /// `d q_{n+1} / d x_{n+1}` per `h^2` (the stiffness weight of the
    /// iteration matrix).
    pub fn stiffness_weight(&self) -> f64 {
        self.beta * self.cx
    }

    /// `d v_{n+1} / d x_{n+1}` per `h` (its damping weight).
    pub fn damping_weight(&self) -> f64 {
        self.gamma * self.cx
    }

    /// The iteration matrix of `model` for steps of length `h`.
    fn iteration_matrix(&self, model: &Nonlinear, h: f64) -> Result<Solver, ModelError> {
        Solver::new(model, self.stiffness_weight() * h * h, self.damping_weight() * h)
    }
}

/// Steps of a run so far (`summary.json`'s `integration`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepCount {
    /// The integrator.
    pub method: &'static str,
    /// Its spectral radius at infinity.
    pub spectral_radius: f64,
    /// Floating frames per link.
    pub frames_per_link: usize,
    /// Steps accepted.
    pub steps: u64,
    /// Steps rejected and retried at half the length.
    pub rejected: u64,
    /// Newton corrections (residuals and solves) over all steps, the
    /// rejected ones included.
    pub newton_iterations: u64,
    /// The longest step, s.
    pub largest_step_s: f64,
    /// The shortest step taken, s.
    pub smallest_step_s: f64,
    /// The largest elastic tip deflection of any link so far, as a
    /// fraction of its length.
    pub peak_deflection_ratio: f64,
    /// The frames' own error at that deflection, as a fraction of the
    /// response's peak ([`frames_error`]).
    pub frames_error_estimate: f64,
}

impl StepCount {
    /// `Some(frames)` when the frames' own error at the deflection reached
    /// is above [`FRAMES_BUDGET`]: the fewest frames per link that hold it
    /// there ([`MAX_FRAMES_PER_LINK`](super::MAX_FRAMES_PER_LINK) if none
    /// does).
    pub fn frames_advice(&self) -> Option<usize> {
        (self.frames_error_estimate > FRAMES_BUDGET)
            .then(|| frames_for(self.peak_deflection_ratio).unwrap_or(super::MAX_FRAMES_PER_LINK))
    }
}

/// The budget the floating frames' own error is held to, 0.2 % of the
/// response's peak.
pub const FRAMES_BUDGET: f64 = 2e-3;

/// The error of `frames` floating frames per link at a peak elastic tip
/// deflection of `deflection` (fraction of the link length), as a fraction
/// of the response's peak: `c(frames) deflection^2`, the foreshortening a
/// frame leaves out growing as the square of the deflection it carries.
/// `c` is measured (docs/physics.md §8): a steel strip spun up by 0.15 to
/// 1.2 rad in 0.5 s (peak deflections 2.6 % to 21 % of its length), 16
/// elements, against the geometrically exact reference of
/// `tests/large_deflection.rs`, less the 16-frame error (the step's);
/// between the frame counts measured (1, 2, 4, 8, 16) it is interpolated
/// in `log c` over `log frames`.
pub fn frames_error(frames: usize, deflection: f64) -> f64 {
    const MEASURED: [(f64, f64); 5] = [(1.0, 0.44), (2.0, 1.9), (4.0, 0.26), (8.0, 0.032), (16.0, 0.0033)];
    let f = (frames.max(1) as f64).min(16.0);
    let c = MEASURED
        .windows(2)
        .find(|w| f <= w[1].0)
        .map_or(MEASURED[4].1, |w| {
            let t = (f.ln() - w[0].0.ln()) / (w[1].0.ln() - w[0].0.ln());
            (w[0].1.ln() + t * (w[1].1.ln() - w[0].1.ln())).exp()
        });
    c * deflection * deflection
}

/// The fewest frames per link, of the counts measured for
/// [`frames_error`] (1, 4, 8, 16; two frames are worse than one), whose own
/// error at `deflection` stays within [`FRAMES_BUDGET`] (`None` if even
/// the most do not).
pub fn frames_for(deflection: f64) -> Option<usize> {
    [1, 4, 8, super::MAX_FRAMES_PER_LINK]
        .into_iter()
        .find(|&f| frames_error(f, deflection) <= FRAMES_BUDGET)
}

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
    alpha: Alpha,
    /// The iteration matrix of each step length `h / 2^level` (built when
    /// a step of that length is first needed).
    solvers: Vec<Option<Solver>>,
    /// Clamped-free torque excitation: the rigid-arm inertia of each joint
    /// in the initial pose (empty otherwise).
    reference_inertia: Vec<f64>,
    pulse_end: f64,
    /// Joint torques held from outside (an input, a controller, an FMU's
    /// importer), N m, link side: added to a pinned-free joint's motor.
    held: [f64; MAX_LINKS],
}

/// State at a sample: time index, coordinates, rates and accelerations,
/// with the pseudo-accelerations and the step statistics.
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
    /// Pseudo-accelerations of the generalized-alpha step ([`Alpha`]).
    pseudo: Vec<f64>,
    /// Current step length, as halvings of the longest.
    level: u32,
    /// Steps accepted at this length in a row.
    run_length: u32,
    /// Steps accepted and rejected since the start.
    taken: u64,
    rejected: u64,
    iterations: u64,
    smallest: f64,
}

impl State {
    /// Forgets what the last steps taught the predictor and the
    /// convergence test (after the step length changed).
    fn restart_history(&mut self) {
        self.steps = 0;
        self.since = u32::MAX;
        self.since_first = u32::MAX;
    }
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
        let mut command = Command::for_excitation(arm.joint_count(), &excitation, moves)?;
        if let Some(shaper) = &options.shaper {
            command = command.shaped(shaper);
        }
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
        if !(0.0..=1.0).contains(&options.spectral_radius) {
            return Err(ModelError::OutOfRange {
                what: "spectral radius",
                index: 0,
                value: options.spectral_radius,
                allowed: "0..=1",
            });
        }
        let model = Nonlinear::new(arm, bc, options)?;
        let substeps = ((dt / MAX_STEP) - 1e-9).ceil().max(1.0) as usize;
        let h = dt / substeps as f64;
        let alpha = Alpha::new(options.spectral_radius);
        let mut solvers = vec![None; MAX_HALVINGS as usize + 1];
        solvers[0] = Some(alpha.iteration_matrix(&model, h)?);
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
            alpha,
            solvers,
            pulse_end,
            held: [0.0; MAX_LINKS],
        })
    }

    /// The torques held on the joints ([`NonlinearSim::hold`]).
    pub fn held(&self) -> &[f64] {
        &self.held[..self.joints()]
    }

    /// Holds `torques` (one per joint, N m) on the joints from now on,
    /// added to the motors' (the joints must be free: a clamped-free joint
    /// is prescribed, and a torque on it moves nothing).
    pub fn hold(&mut self, torques: &[f64]) -> Result<(), ModelError> {
        if self.model.prescribed() > 0 {
            return Err(ModelError::Unsupported(
                "the nonlinear clamped-free joints are prescribed: an applied torque moves nothing (use pinned-free or servo)",
            ));
        }
        if torques.len() != self.joints() {
            return Err(ModelError::Unsupported("one torque per joint"));
        }
        self.held[..torques.len()].copy_from_slice(torques);
        Ok(())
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
        let rigid = if self.model.prescribed() == 0 {
            self.model.servo.iter().filter(|s| s.kp == 0.0).count()
        } else {
            0
        };
        // A fine mesh: the modes up to the linear model's default cutoff.
        let cut = (std::f64::consts::TAU * crate::modal::default_cutoff_hz(self.dt)).powi(2);
        let lowest = if linear.mass.nrows() > crate::modal::DENSE_LIMIT {
            // The free joint angles and the inboard tips (the boundary set
            // of the solver), as free coordinates.
            let p = self.model.prescribed();
            let mut last: Vec<usize> = (p..self.joints()).map(|j| j - p).collect();
            for b in &self.model.bodies[..self.model.bodies() - 1] {
                let (d, s) = b.tip();
                last.extend([d - p, s - p]);
            }
            linear.lowest(rigid, cut, crate::modal::REPORTED_BEYOND, &last)?
        } else {
            None
        };
        let (omega, mut lambda) = match lowest {
            Some(found) => found,
            None => (linear.undamped()?.0, linear.eigenvalues()?),
        };
        Ok(omega
            .iter()
            .enumerate()
            .map(|(i, w)| {
                if i < rigid {
                    return Mode::rigid_mode();
                }
                let nearest = |lambda: &[nalgebra::Complex<f64>]| {
                    (0..lambda.len()).min_by(|&a, &b| {
                        (lambda[a].norm() - w)
                            .abs()
                            .total_cmp(&(lambda[b].norm() - w).abs())
                    })
                };
                match nearest(&lambda) {
                    Some(k) if lambda[k].im > 0.0 => {
                        let l = lambda.swap_remove(k);
                        Mode::from_poles(*w, &[l])
                    }
                    Some(k) => {
                        // A real pole: the mode is overdamped, and owns
                        // the real pole nearest it as well.
                        let a = lambda.swap_remove(k);
                        let reals: Vec<nalgebra::Complex<f64>> =
                            lambda.iter().copied().filter(|l| l.im == 0.0).collect();
                        match nearest(&reals).map(|r| reals[r]) {
                            Some(b) => {
                                lambda.retain(|l| *l != b);
                                Mode::from_poles(*w, &[a, b])
                            }
                            None => Mode::from_poles(*w, &[]),
                        }
                    }
                    None => Mode::from_poles(*w, &[]),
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
        s.kp * (th - q[j]) + s.kd * (rate - v[j]) + self.excitation_torque(j, t) + self.held[j]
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

    /// Residual of the equations of motion at `t` into `r`.
    #[inline(always)]
    fn residual(&self, t: f64, refs: &Refs, q: &[f64], v: &[f64], a: &[f64], r: &mut [f64]) {
        self.model.forces(q, v, a, r);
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
            scale: 0.0,
            contraction: 1.0,
            since: 0,
            first_contraction: 1.0,
            since_first: 0,
            history: [Vec::new(), Vec::new()],
            steps: 0,
            pseudo: Vec::new(),
            level: 0,
            run_length: 0,
            taken: 0,
            rejected: 0,
            iterations: 0,
            smallest: f64::INFINITY,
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
        let mut r = vec![0.0; n];
        for x in &mut state.a[p..] {
            *x = 0.0;
        }
        self.residual(t, &refs, &state.q, &state.v, &state.a, &mut r);
        let m = self.model.mass_matrix(&state.q);
        let nf = n - p;
        let mff = m.view((p, p), (nf, nf)).into_owned();
        let rhs = -DVector::from_column_slice(&r[p..]);
        let af = mff
            .cholesky()
            .ok_or(ModelError::MassNotPositiveDefinite("nonlinear mass matrix"))?
            .solve(&rhs);
        state.a[p..].copy_from_slice(af.as_slice());
        state.contraction = 1.0;
        state.first_contraction = 1.0;
        state.steps = 0;
        state.pseudo.clone_from(&state.a);
        Ok(())
    }

    /// Adds the held tip-deflection shape of `amplitude` (m) to the links'
    /// deflections of `state` (the dashboard's kick).
    pub fn perturb(&self, state: &mut State, amplitude: f64) -> Result<(), ModelError> {
        let shape = model::tip_deflection_shape(&self.arm, amplitude)?;
        add_link_shape(&self.model, &shape, &mut state.q);
        self.settle(state)
    }

    /// The joint torques at `state` (time `t`, commands `refs`, frames
    /// `frames`) into `out`: what a prescribed joint carries (the joint rows
    /// of the equations of motion at the state, with the hub friction), or
    /// what a pinned-free joint's motor applies.
    #[inline(always)]
    fn torques(&self, t: f64, refs: &Refs, state: &State, frames: &[super::Frame], out: &mut [f64]) {
        let (q, v) = (&state.q, &state.v);
        if self.model.prescribed() > 0 {
            self.model.joint_forces(q, v, &state.a, frames, out);
            for (j, x) in out.iter_mut().enumerate() {
                *x += self.model.friction[j] * v[j];
            }
        } else {
            for (j, x) in out.iter_mut().enumerate() {
                *x = self.applied(j, t, refs, q, v);
            }
        }
    }

    /// One generalized-alpha step of length `h` from time `t`, with the
    /// iteration matrix `solver` of that length. On an error `state` is left as it was (but for the statistics
    /// of the convergence test).
    #[inline(always)]
    fn step(
        &self,
        solver: &mut Solver,
        state: &mut State,
        t: f64,
        h: f64,
        work: &mut Work,
    ) -> Result<(), ModelError> {
        let n = self.model.size();
        let p = self.model.prescribed();
        let t1 = t + h;
        let alpha = self.alpha;
        let (q0, v0, a0, p0) = (&state.q, &state.v, &state.a, &state.pseudo);
        let a = &mut work.a;
        // Predictor: the last acceleration, or its linear extrapolation when
        // that would have predicted the last step better (smooth motion; not
        // when unresolved stiff modes alternate from step to step).
        a.copy_from_slice(a0);
        if state.steps >= 2 {
            let [a1, a2] = &state.history;
            // Per link (and for the free joint angles as one group).
            let groups = std::iter::once((p, self.joints().max(p)))
                .chain(self.model.bodies.iter().map(|b| (b.offset, b.offset + b.dofs)));
            for (lo, hi) in groups {
                let (mut constant, mut linear) = (0.0f64, 0.0f64);
                for i in lo..hi {
                    constant = larger(constant, (a0[i] - a1[i]).abs());
                    linear = larger(linear, (a0[i] - 2.0 * a1[i] + a2[i]).abs());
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
        let mut scale = state.scale;
        let stall = STALL_DISPLACEMENT * self.arm.length() / (alpha.stiffness_weight() * h * h);
        for iteration in 0..MAX_ITERATIONS {
            for i in p..n {
                let p1 = alpha.pseudo(a[i], a0[i], p0[i]);
                q[i] = alpha.position(q0[i], v0[i], p0[i], p1, h);
                v[i] = alpha.velocity(v0[i], p0[i], p1, h);
            }
            self.residual(t1, &refs, q, v, a, &mut work.r);
            // A factor up to REFACTOR_AFTER steps old serves a step's first
            // correction; a step that needs a second is given a fresh one.
            if (iteration == 0 && solver.age() >= REFACTOR_AFTER) || (iteration == 1 && solver.age() > 0) {
                solver.factor(&self.model, q, &mut work.dx)?;
            }
            solver.solve(&work.r, &mut work.dx);
            state.iterations += 1;
            let (mut big, mut step) = (0.0f64, 0.0f64);
            for i in p..n {
                a[i] -= work.dx[i];
                big = larger(big, a[i].abs());
                step = larger(step, work.dx[i].abs());
            }
            // (`larger` passes NaN by: test every correction.)
            if !all_finite(&work.dx[p..n]) {
                return Err(ModelError::NonFinite {
                    what: "acceleration".into(),
                    time: t1,
                });
            }
            // Kept for this step only until it is accepted: a rejected
            // step's wild accelerations must not raise later floors.
            scale = scale.max(big);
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
            let stalled = iteration >= 2 && step >= 0.5 * previous && (step <= 1e-6 * big || step <= stall);
            if step <= floor || rate * step <= TOLERANCE * big + floor || stalled {
                converged = true;
                break;
            }
            previous = step;
        }
        solver.grow_older();
        state.since = state.since.saturating_add(1);
        state.since_first = state.since_first.saturating_add(1);
        if !converged {
            return Err(ModelError::NoConvergence { time: t1, step: h });
        }
        let pseudo = &mut work.pseudo;
        pseudo[..p].copy_from_slice(&a[..p]);
        for i in p..n {
            pseudo[i] = alpha.pseudo(a[i], a0[i], p0[i]);
            q[i] = alpha.position(q0[i], v0[i], p0[i], pseudo[i], h);
            v[i] = alpha.velocity(v0[i], p0[i], pseudo[i], h);
        }
        if !(all_finite(q) && all_finite(v) && all_finite(a)) {
            return Err(ModelError::NonFinite {
                what: "state".into(),
                time: t1,
            });
        }
        state.scale = scale;
        // Keep the accelerations of the last two steps for the predictor.
        let [h1, h2] = &mut state.history;
        std::mem::swap(h1, h2);
        h1.clear();
        h1.extend_from_slice(&state.a);
        state.steps += 1;
        std::mem::swap(&mut state.q, &mut work.q);
        std::mem::swap(&mut state.v, &mut work.v);
        std::mem::swap(&mut state.a, &mut work.a);
        std::mem::swap(&mut state.pseudo, &mut work.pseudo);
        Ok(())
    }

    /// An empty response with this model's outputs.
    pub fn response(&self, capacity: usize) -> Response {
        Response::new(self.bc(), Layout::planar(self.joints()), capacity)
    }

    /// Appends the sample `state` to `out`.
    #[inline(always)]
    pub fn record(&self, state: &State, out: &mut Response) {
        super::with_frames(&self.model, |frames| self.record_in(state, out, frames));
    }

    /// [`NonlinearSim::record`] with scratch for the frames.
    #[inline(always)]
    fn record_in(&self, state: &State, out: &mut Response, frames: &mut [super::Frame]) {
        self.model.frames(&state.q, &state.v, &state.a, frames);
        let tips = self.model.tip_motion(&state.q, &state.v, &state.a, frames);
        let deflections = self.model.link_deflections(&state.q, &state.v, &state.a, frames);
        let time = state.sample as f64 * self.dt;
        // The commands enter the outputs only through the pinned-free servos.
        let refs = if self.model.prescribed() == 0 {
            self.references(time)
        } else {
            [(0.0, 0.0, 0.0); MAX_LINKS]
        };
        let mut torque = [0.0; MAX_LINKS];
        self.torques(time, &refs, state, frames, &mut torque[..self.joints()]);
        let layout = out.layout();
        for ((j, c), column) in layout.columns().zip(out.columns.iter_mut()) {
            let d = c.derivative as usize;
            let by_derivative = [&state.q, &state.v, &state.a];
            column.push(match c.quantity {
                Quantity::JointAngle => by_derivative[d][j],
                Quantity::ElasticDeflection => deflections[j][d],
                Quantity::AbsoluteDisplacement => tips[j][d][1],
                Quantity::Torque => torque[j],
                Quantity::TipX => tips[j][0][0],
                Quantity::TipZ => tips[j][0][1],
            });
        }
        out.time.push(time);
        let (t, u) = self.model.energy_in(&state.q, &state.v, frames);
        out.energy.push(t + u + self.servo_energy(state, &refs));
    }

    /// `1/2 kp (theta_ref - theta)^2` of the pinned-free servos at `state`,
    /// commanded `refs`, J.
    #[inline(always)]
    fn servo_energy(&self, state: &State, refs: &Refs) -> f64 {
        if self.model.prescribed() > 0 {
            return 0.0;
        }
        (0..self.joints())
            .map(|j| {
                let kp = self.model.servo[j].kp;
                let e = refs[j].0 - state.q[j];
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
        for _ in 0..samples {
            let t0 = state.sample as f64 * self.dt;
            self.sample_interval(state, t0, &mut work)?;
            // (Every accepted step's state is finite: `step` checks it.)
            state.sample += 1;
            // A state past the model's range is not an answer, even when
            // Newton converges on it.
            if self.largest_slope(state) > SLOPE_RANGE {
                let time = state.sample as f64 * self.dt;
                return Err(self.diagnose(state, time, ModelError::NoConvergence { time, step: self.dt }));
            }
            self.record(state, out);
        }
        Ok(())
    }

    /// Integrates one sample interval from `t0`: steps of the current
    /// length, halved on a failure and doubled back after [`GROW_AFTER`]
    /// accepted ones, landing exactly on the sample (lengths are binary
    /// fractions of the longest, positions counted in the shortest).
    #[inline(always)]
    fn sample_interval(&mut self, state: &mut State, t0: f64, work: &mut Work) -> Result<(), ModelError> {
        let units = (self.substeps as u64) << MAX_HALVINGS;
        let unit = self.dt / units as f64;
        let mut pos = 0u64;
        while pos < units {
            let level = state.level;
            let size = 1u64 << (MAX_HALVINGS - level);
            let h = unit * size as f64;
            let mut solver = match self.solvers[level as usize].take() {
                Some(s) => s,
                None => self.alpha.iteration_matrix(&self.model, h)?,
            };
            let result = self.step(&mut solver, state, t0 + pos as f64 * unit, h, work);
            self.solvers[level as usize] = Some(solver);
            match result {
                Ok(()) => {
                    pos += size;
                    state.taken += 1;
                    state.smallest = state.smallest.min(h);
                    state.run_length += 1;
                    if level > 0 && state.run_length >= GROW_AFTER && pos % (2 * size) == 0 {
                        state.level -= 1;
                        state.run_length = 0;
                        state.restart_history();
                    }
                }
                Err(e) if retryable(&e) => {
                    state.rejected += 1;
                    if level == MAX_HALVINGS {
                        return Err(self.diagnose(state, t0 + pos as f64 * unit, e));
                    }
                    state.level += 1;
                    state.run_length = 0;
                    state.restart_history();
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// The steps of `state`'s run so far.
    pub fn step_count(&self, state: &State) -> StepCount {
        let largest = self.dt / self.substeps as f64;
        StepCount {
            method: "generalized-alpha",
            spectral_radius: self.alpha.rho,
            frames_per_link: self.model.frames_per_link,
            steps: state.taken,
            rejected: state.rejected,
            newton_iterations: state.iterations,
            largest_step_s: largest,
            smallest_step_s: if state.taken == 0 { largest } else { state.smallest },
            peak_deflection_ratio: 0.0,
            frames_error_estimate: 0.0,
        }
    }

    /// The largest elastic slope of any body in its frame, rad.
    fn largest_slope(&self, state: &State) -> f64 {
        self.model
            .bodies
            .iter()
            .fold(0.0, |m, b| m.max(b.largest_slope(&state.q)))
    }

    /// What stopped a run at `time` (s) from `state`, the last accepted
    /// state, when even the shortest step failed with `cause` (or the
    /// state went past the slope range): the first physical limit the arm
    /// is past, else `cause` itself.
    fn diagnose(&self, state: &State, time: f64, cause: ModelError) -> ModelError {
        let time = (time / self.dt).round() * self.dt;
        let k = self.joints();
        // Each link's largest elastic slope (in the frames of its bodies)
        // and its tip deflection (in its root frame).
        let mut frames = vec![super::Frame::default(); self.model.bodies()];
        self.model.frames(&state.q, &state.v, &state.a, &mut frames);
        let tips = self.model.link_deflections(&state.q, &state.v, &state.a, &frames);
        let bent: Vec<(f64, f64)> = (0..k)
            .map(|i| {
                let (first, last) = self.model.link_bodies(i);
                let slope = self.model.bodies[first..=last]
                    .iter()
                    .fold(0.0f64, |m, b| m.max(b.largest_slope(&state.q)));
                let length: f64 = self.model.bodies[first..=last].iter().map(|b| b.length).sum();
                (slope, tips[i][0].abs() / length)
            })
            .collect();
        let most_bent = (0..k)
            .max_by(|&i, &j| bent[i].0.total_cmp(&bent[j].0))
            .unwrap_or(0);
        let beyond = |link: usize| ModelError::DeflectionBeyondRange {
            link: link + 1,
            slope: bent[link].0,
            deflection: bent[link].1,
            time,
        };
        // Each body's bending stiffness in its rotating frame, K - omega^2 E.
        for (i, b) in self.model.bodies.iter().enumerate() {
            let omega = frames[i].vel[2];
            let softening = &b.mass_t - &b.geometric;
            if (&b.stiffness - omega * omega * softening).cholesky().is_none() {
                return ModelError::CentrifugalBuckling {
                    link: b.link + 1,
                    rate: omega,
                    time,
                };
            }
        }
        if self.model.mass_matrix(&state.q).cholesky().is_none() || bent[most_bent].0 > SLOPE_RANGE {
            return beyond(most_bent);
        }
        match cause {
            ModelError::NoConvergence { step, .. } => ModelError::NoConvergence { time, step },
            ModelError::NonFinite { what, .. } => ModelError::NonFinite { what, time },
            other => other,
        }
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
/// model's clamped-free shape) to the body-frame deflections in `q`: each
/// body's deflection relative to the tangent at its root (to first order,
/// as the frames of welded bodies turn with the tip slope inboard).
fn add_link_shape(model: &Nonlinear, shape: &[Vec<(f64, f64)>], q: &mut [f64]) {
    for body in &model.bodies {
        let h = body.element_length;
        // The body's first node among its link's nodes.
        let first = (body.root / h).round() as usize;
        let link = &shape[body.link];
        let (y0, s0) = link[first];
        for node in 1..=body.dofs / 2 {
            let (y, s) = link[first + node];
            let x = node as f64 * h;
            q[body.offset + 2 * node - 2] += y - y0 - x * s0;
            q[body.offset + 2 * node - 1] += s - s0;
        }
    }
}

/// Whether a step that failed with `e` may succeed when shorter.
fn retryable(e: &ModelError) -> bool {
    matches!(
        e,
        ModelError::NoConvergence { .. }
            | ModelError::NonFinite { .. }
            | ModelError::MassNotPositiveDefinite(_)
    )
}

/// Scratch vectors of a step.
struct Work {
    q: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    pseudo: Vec<f64>,
    r: Vec<f64>,
    dx: Vec<f64>,
}

impl Work {
    fn new(n: usize) -> Self {
        Work {
            q: vec![0.0; n],
            v: vec![0.0; n],
            a: vec![0.0; n],
            pseudo: vec![0.0; n],
            r: vec![0.0; n],
            dx: vec![0.0; n],
        }
    }
}

/// The larger of `x` and `y` (no NaN handling: the caller tests
/// finiteness).
#[inline(always)]
fn larger(x: f64, y: f64) -> f64 {
    if y > x {
        y
    } else {
        x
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn larger_is_the_maximum() {
        assert_eq!(larger(1.0, 2.0), 2.0);
        assert_eq!(larger(2.0, -3.0), 2.0);
    }
}
