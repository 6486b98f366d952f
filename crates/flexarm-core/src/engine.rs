//! The one model interface: every front end (the command line, sweeps, the
//! report, the dashboard) builds an [`Engine`] with [`build`] and talks to
//! nothing else. [`build`] is the only place that looks at the
//! [`ModelKind`]; a new model kind is one more arm there and one more
//! `impl Engine`.
//!
//! An engine is one boundary condition of one scenario, running: it has
//! its modes, a current state, and produces samples on demand. It is a
//! trait object rather than an enum so that the front ends cannot match on
//! the kind: what differs between models is said by the methods
//! ([`Engine::has_arm`], [`Engine::si_units`], [`Engine::state_space`]
//! returning [`ModelError::Unsupported`]).

use nalgebra::DVector;

use crate::error::ModelError;
use crate::modal::Mode;
use crate::model::{Arm, BoundaryCondition};
use crate::nonlinear::{Move, NonlinearSim, Options, State, StepCount};
use crate::paper_modal::{self, ModalTerm};
use crate::scenario::{defaults, ModelKind, Scenario};
use crate::schema::{Derivative, Layout, Quantity};
use crate::sim::{Excitation, Response, Simulator, Stepper};
use crate::statespace::StateSpace;

/// Flexible mode shapes an engine reports (the first ones).
pub const MODE_SHAPES: usize = 3;

/// A flexible mode shape along the straight arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeShape {
    /// Natural frequency, Hz.
    pub frequency_hz: f64,
    /// `(x, y)`: position along the arm (m) and absolute displacement,
    /// normalised to a largest magnitude of 1.
    pub points: Vec<(f64, f64)>,
}

/// The arm as drawn now.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// The model describes no arm (the paper's tables).
    None,
    /// Small motion: `(x, y)` per node, position along the straight arm and
    /// absolute transverse displacement (m).
    Straight(Vec<(f64, f64)>),
    /// Large motion: every node in the plane `(x, z)` at true scale (m), and
    /// which of them are the joints.
    Planar {
        /// The nodes.
        points: Vec<(f64, f64)>,
        /// Indices of the joints among `points`.
        joints: Vec<usize>,
    },
}

/// What an engine is, the same for every model: the part of the
/// interface that is data.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// The boundary condition at the joints.
    pub bc: BoundaryCondition,
    /// Sample interval, s.
    pub dt: f64,
    /// The columns of its responses.
    pub layout: Layout,
    /// Natural frequencies and damping ratios, lowest first.
    pub modes: Vec<Mode>,
    /// The first [`MODE_SHAPES`] flexible mode shapes (empty when the model
    /// has none to draw).
    pub shapes: Vec<ModeShape>,
}

/// One boundary condition of one scenario, running.
///
/// Sample `k` is at `t = k dt`; a new engine is before sample 0 (its first
/// [`advance`](Engine::advance) emits `t = 0`).
pub trait Engine: Send + 'static {
    /// What the model is: condition, sampling, columns, modes.
    fn summary(&self) -> &Summary;
    /// The boundary condition at the joints.
    fn bc(&self) -> BoundaryCondition {
        self.summary().bc
    }
    /// Number of joints.
    fn joints(&self) -> usize {
        self.summary().layout.joints
    }
    /// Sample interval, s.
    fn dt(&self) -> f64 {
        self.summary().dt
    }
    /// The columns of its responses.
    fn layout(&self) -> Layout {
        self.summary().layout
    }
    /// Natural frequencies and damping ratios, lowest first.
    fn modes(&self) -> &[Mode] {
        &self.summary().modes
    }
    /// The first [`MODE_SHAPES`] flexible mode shapes (empty when the model
    /// has none to draw).
    fn mode_shapes(&self) -> &[ModeShape] {
        &self.summary().shapes
    }
    /// A one-line name of the model, for titles.
    fn label(&self) -> &'static str;
    /// Lines describing the model's settings (the `check` command).
    fn describe(&self) -> Vec<String>;
    /// Whether the model describes an arm: the payload and damping can be
    /// changed ([`rebuild`](Engine::rebuild)) and the arm can be drawn.
    fn has_arm(&self) -> bool {
        true
    }
    /// Whether lengths are in m (false for the paper's tables, whose unit
    /// is not stated).
    fn si_units(&self) -> bool {
        true
    }
    /// Index of the next sample [`advance`](Engine::advance) produces.
    fn next_sample(&self) -> u64;
    /// Produces the next `count` samples into `out` (laid out by
    /// [`layout`](Engine::layout)). Stops at the first non-finite value
    /// with [`ModelError::NonFinite`].
    fn advance(&mut self, count: usize, out: &mut Response) -> Result<(), ModelError>;
    /// The arm as drawn at the next sample.
    fn shape(&self) -> Shape;
    /// Applies the scenario's disturbance again, to the running state: a
    /// torque pulse is scheduled again, otherwise the tip-deflection shape
    /// (the scenario's amplitude, else [`defaults::AMPLITUDE`]) is added.
    fn kick(&mut self) -> Result<(), ModelError>;
    /// Continues on another arm (payload, damping changed) from the current
    /// physical state. On error the engine is unchanged.
    fn rebuild(&mut self, arm: &Arm) -> Result<(), ModelError>;
    /// Back to the state before sample 0, with the same model.
    fn restart(&mut self) -> Result<(), ModelError>;
    /// Takes over the running state of `old`, an engine of the same model
    /// kind, condition and mesh built for another payload or damping (the
    /// new engine was built elsewhere, on another thread, while `old` ran):
    /// the same physical state, sample and inputs, on this model.
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError>;
    /// For [`Engine::continue_from`]: the engine as `Any`, to find its kind.
    fn as_any(&self) -> &dyn std::any::Any;
    /// The physical state-space model `x = [q; q']`, for the models that
    /// are linear.
    fn state_space(&self) -> Result<StateSpace, ModelError>;
    /// The model control is designed on ([`crate::control::DesignModel`]):
    /// the linear finite element model's joint coordinates and retained
    /// modes. Only the linear model has one.
    fn design_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        Err(ModelError::Unsupported(
            "control is designed on the linear finite element model (model = \"linear\")",
        ))
    }
    /// The model exactly as simulated, every state included
    /// ([`crate::control::DesignModel::simulated`]): what a loop's
    /// stability is judged on.
    fn simulated_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        self.design_model()
    }
    /// The outputs of the next sample (laid out by
    /// [`layout`](Engine::layout)) with the inputs held now: what a
    /// sampled sensor reads at that instant, before a controller updates
    /// the torques (see [`hold_torques`](Engine::hold_torques)).
    fn peek_outputs(&mut self) -> Result<Vec<f64>, ModelError> {
        Err(ModelError::Unsupported(
            "a controller in the loop needs the linear finite element model (model = \"linear\")",
        ))
    }
    /// Adds joint torques (N m, link side) to the excitation's from the next
    /// sample on, replacing what an earlier call added: a controller's
    /// output through a zero-order hold.
    fn hold_torques(&mut self, _torques: &[f64]) -> Result<(), ModelError> {
        Err(ModelError::Unsupported(
            "a controller in the loop needs the linear finite element model (model = \"linear\")",
        ))
    }
    /// A strain gauge's reading and its rate as rows over the simulated
    /// state ([`Engine::peek_state`]): link `link`, `x` m from its root,
    /// `half_thickness` m from the neutral axis.
    fn strain_rows(
        &self,
        _link: usize,
        _x: f64,
        _half_thickness: f64,
    ) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
        Err(ModelError::Unsupported(
            "a strain gauge needs the linear finite element model (model = \"linear\")",
        ))
    }
    /// The simulated state of the next sample with the inputs held now
    /// (the linear model's augmented `[x; u]`).
    fn peek_state(&mut self) -> Result<Vec<f64>, ModelError> {
        Err(ModelError::Unsupported(
            "a strain gauge needs the linear finite element model (model = \"linear\")",
        ))
    }
    /// Output column `column` as a row over the simulated state
    /// ([`Engine::peek_state`]), for the engines that run a sampled loop
    /// themselves ([`Engine::advance_ticked`]).
    fn output_row(&self, _column: usize) -> Result<Vec<f64>, ModelError> {
        Err(ModelError::Unsupported(
            "output rows are of the linear finite element model (model = \"linear\")",
        ))
    }
    /// As [`advance`](Engine::advance), with `tick(k, z_k)` called before
    /// each sample `k` with the simulated state it is about to produce
    /// (the torques held until then in it): where it returns torques, they
    /// are held from sample `k` on, replacing the last ones held (as
    /// [`hold_torques`](Engine::hold_torques)). An engine that has
    /// [`output_row`](Engine::output_row) has this; it is a controller's
    /// loop without a call through the engine per sample.
    fn advance_ticked(
        &mut self,
        _count: usize,
        _out: &mut Response,
        _tick: &mut crate::sim::Tick<'_>,
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported(
            "a loop run by the engine is of the linear finite element model (model = \"linear\")",
        ))
    }
    /// The state of the next sample in the coordinates of
    /// [`design_model`](Engine::design_model) (full-state feedback).
    fn design_state(&self, _model: &crate::control::DesignModel) -> Result<Vec<f64>, ModelError> {
        Err(ModelError::Unsupported(
            "state feedback needs a model with a linear design model (model = \"linear\" or \"nonlinear\")",
        ))
    }
    /// What a controller in the loop measured of itself (`None`: no
    /// controller).
    fn control_metrics(&self) -> Option<crate::control::closed::Metrics> {
        None
    }
    /// The steps taken and rejected so far, for the models integrated
    /// step by step (`None`: exact propagation, no steps to count).
    fn step_count(&self) -> Option<StepCount> {
        None
    }

    /// An empty response with this engine's columns.
    fn new_response(&self, capacity: usize) -> Response {
        Response::new(self.bc(), self.layout(), capacity)
    }

    /// The next `samples` samples as a new response.
    fn run(&mut self, samples: usize) -> Result<Response, ModelError> {
        let mut out = self.new_response(samples);
        self.advance(samples, &mut out)?;
        Ok(out)
    }
}

/// The [`Engine`] methods a wrapper of another engine (a field `inner:
/// Box<dyn Engine>`) passes on unchanged: the wrappers
/// ([`crate::input::Driven`], [`crate::control::closed::Closed`]) write
/// only what they change.
macro_rules! pass_to_inner {
    () => {
        fn summary(&self) -> &$crate::engine::Summary {
            self.inner.summary()
        }
        fn has_arm(&self) -> bool {
            self.inner.has_arm()
        }
        fn si_units(&self) -> bool {
            self.inner.si_units()
        }
        fn next_sample(&self) -> u64 {
            self.inner.next_sample()
        }
        fn shape(&self) -> $crate::engine::Shape {
            self.inner.shape()
        }
        fn kick(&mut self) -> Result<(), $crate::error::ModelError> {
            self.inner.kick()
        }
        fn as_any(&self) -> &dyn std::any::Any {
            self
        }
        fn state_space(&self) -> Result<$crate::statespace::StateSpace, $crate::error::ModelError> {
            self.inner.state_space()
        }
        fn design_model(&self) -> Result<$crate::control::DesignModel, $crate::error::ModelError> {
            self.inner.design_model()
        }
        fn simulated_model(&self) -> Result<$crate::control::DesignModel, $crate::error::ModelError> {
            self.inner.simulated_model()
        }
        fn design_state(
            &self,
            model: &$crate::control::DesignModel,
        ) -> Result<Vec<f64>, $crate::error::ModelError> {
            self.inner.design_state(model)
        }
        fn strain_rows(
            &self,
            link: usize,
            x: f64,
            half_thickness: f64,
        ) -> Result<(Vec<f64>, Vec<f64>), $crate::error::ModelError> {
            self.inner.strain_rows(link, x, half_thickness)
        }
        fn step_count(&self) -> Option<$crate::nonlinear::StepCount> {
            self.inner.step_count()
        }
    };
}
pub(crate) use pass_to_inner;

/// The free coordinates of `bc` (of its free joints and elements) when the
/// model of `scenario` solves every mode of them densely: the linear
/// model with `solver.max_frequency_hz = inf` on a mesh of more than
/// [`crate::modal::DENSE_LIMIT`] coordinates (where a finite cutoff would
/// find only the modes kept). Its cost grows as their cube. `None`
/// otherwise.
pub fn dense_coordinates(scenario: &Scenario, bc: BoundaryCondition) -> Option<usize> {
    if scenario.model != ModelKind::Linear
        || scenario.solver.cutoff_hz(scenario.sample_interval).is_finite()
        || (bc == BoundaryCondition::Servo && scenario.arm.joints().iter().any(|j| j.servo.kp <= 0.0))
    {
        return None;
    }
    let n = crate::model::second_order(&scenario.arm, bc).free();
    (n > crate::modal::DENSE_LIMIT).then_some(n)
}

/// Builds the engine of `bc` for `scenario`: the one place that dispatches
/// on the model kind (with [`dense_coordinates`], which says what a build
/// will cost).
pub fn build(scenario: &Scenario, bc: BoundaryCondition) -> Result<Box<dyn Engine>, ModelError> {
    let mut open = build_open(scenario, bc)?;
    let mut inputs = scenario.inputs.clone();
    if scenario.model == ModelKind::Linear && !scenario.moves.is_empty() {
        // The linear model's servos follow the moves through the torque
        // `kp θc + kd θc'` they add (input::Waveform::Command).
        let mut command = crate::nonlinear::Command::for_excitation(
            scenario.arm.joint_count(),
            &scenario.excitation,
            &scenario.moves,
        )?;
        if let Some(shaper) = shaper(scenario, bc)? {
            command = command.shaped(&shaper);
        }
        let command = std::sync::Arc::new(command);
        let mut joints: Vec<usize> = scenario.moves.iter().map(|m| m.joint).collect();
        joints.sort_unstable();
        joints.dedup();
        for j in joints {
            let servo = scenario.arm.joints()[j].servo;
            inputs.push(crate::input::Input {
                joint: j,
                start: 0.0,
                stop: f64::INFINITY,
                waveform: crate::input::Waveform::Command {
                    command: std::sync::Arc::clone(&command),
                    kp: servo.kp,
                    kd: servo.kd,
                },
            });
        }
    }
    if !inputs.is_empty() {
        open = Box::new(crate::input::Driven::new(open, inputs)?);
    }
    Ok(match &scenario.control {
        None => open,
        Some(spec) => Box::new(crate::control::closed::Closed::new(open, spec.clone())?),
    })
}

/// The input shaper of the scenario's moves under `bc`, designed on the
/// modes of the linear model of that condition (the nonlinear model's
/// pinned-free joints are servos: its linear model is the servo
/// condition); `None` without `[shaper]` or without moves.
pub fn shaper(
    scenario: &Scenario,
    bc: BoundaryCondition,
) -> Result<Option<crate::control::shaper::Shaper>, ModelError> {
    let Some(shaping) = scenario.shaping else {
        return Ok(None);
    };
    if scenario.moves.is_empty() {
        return Ok(None);
    }
    let linear_bc = match (&scenario.model, bc) {
        (ModelKind::Nonlinear { .. }, BoundaryCondition::PinnedFree) => BoundaryCondition::Servo,
        (_, bc) => bc,
    };
    let dt = scenario.sample_interval;
    let linear = Fem::new(
        &scenario.arm,
        linear_bc,
        Excitation::None,
        dt,
        scenario.solver.cutoff_hz(dt),
    )?;
    crate::control::shaper::Shaper::for_modes(shaping.kind, linear.modes(), shaping.modes, shaping.tolerance)
        .map(Some)
        .map_err(|why| ModelError::Control(format!("shaper: {why} ({linear_bc})")))
}

/// When the scenario's commanded moves end under `bc`, s: the last move's
/// end, plus the shaper's duration where it has one; `None` without moves.
pub fn move_end(scenario: &Scenario, bc: BoundaryCondition) -> Result<Option<f64>, ModelError> {
    let Some(last) = scenario
        .moves
        .iter()
        .map(|m| m.start + m.duration)
        .reduce(f64::max)
    else {
        return Ok(None);
    };
    Ok(Some(last + shaper(scenario, bc)?.map_or(0.0, |s| s.duration())))
}

/// The model of `bc` without the scenario's controller.
fn build_open(scenario: &Scenario, bc: BoundaryCondition) -> Result<Box<dyn Engine>, ModelError> {
    let dt = scenario.sample_interval;
    Ok(match &scenario.model {
        ModelKind::Linear => Box::new(Fem::new(
            &scenario.arm,
            bc,
            scenario.excitation,
            dt,
            scenario.solver.cutoff_hz(dt),
        )?),
        ModelKind::Nonlinear { options } => Box::new(Floating::new(
            &scenario.arm,
            Setup {
                bc,
                options: Options {
                    spectral_radius: scenario.solver.spectral_radius(),
                    frames_per_link: scenario.solver.frames_per_link(),
                    shaper: shaper(scenario, bc)?,
                    ..options.clone()
                },
                moves: scenario.moves.clone(),
                excitation: scenario.excitation,
                dt,
            },
        )?),
        ModelKind::Modal {
            pinned_free,
            clamped_free,
        } => Box::new(Tables::new(
            bc,
            match bc {
                BoundaryCondition::PinnedFree => pinned_free.clone(),
                BoundaryCondition::ClampedFree => clamped_free.clone(),
                BoundaryCondition::Servo => {
                    return Err(ModelError::Unsupported(
                        "the paper's tables have no servo condition (model = \"modal\"); \
                         the servo condition needs the linear model",
                    ))
                }
            },
            dt,
        )),
    })
}

/// `old` as an engine of kind `E` under condition `bc`.
fn same_kind<E: 'static>(bc: BoundaryCondition, old: &dyn Engine) -> Result<&E, ModelError> {
    if old.bc() != bc {
        return Err(ModelError::Unsupported(
            "a running state continues only under the same condition",
        ));
    }
    old.as_any().downcast_ref::<E>().ok_or(ModelError::Unsupported(
        "a running state continues only on the same model kind",
    ))
}

/// The tip-deflection amplitude a kick applies for `excitation`.
fn kick_amplitude(excitation: &Excitation) -> f64 {
    match *excitation {
        Excitation::TipDeflection { amplitude } => amplitude,
        _ => defaults::AMPLITUDE,
    }
}

/// The finite element model (small motion), stepped exactly.
struct Fem {
    sim: Simulator,
    stepper: Stepper,
    excitation: Excitation,
    summary: Summary,
}

/// The modes of a passive arm (structural damping, hub friction and servo
/// gains all non-negative) have finite, positive frequencies and damping
/// ratios of at least 0; a mode that breaks this comes from eigenvalues
/// the arithmetic could not resolve, and is refused rather than shown.
/// (Round-off leaves an undamped mode at `-1e-12` or so: the bound is
/// `-1e-6`.)
fn check_modes(sim: &Simulator, arm: &Arm) -> Result<(), ModelError> {
    let bad = sim.modes().into_iter().enumerate().find_map(|(i, m)| {
        if m.rigid {
            return None;
        }
        if !m.frequency_hz.is_finite() || m.frequency_hz <= 0.0 {
            Some(format!("mode {} has frequency {} Hz", i + 1, m.frequency_hz))
        } else if !m.damping_ratio.is_finite() || m.damping_ratio < -1e-6 {
            Some(format!(
                "mode {} at {:.4e} Hz has damping ratio {:.4}, negative for a passive arm",
                i + 1,
                m.frequency_hz,
                m.damping_ratio
            ))
        } else {
            None
        }
    });
    let Some(detail) = bad else { return Ok(()) };
    let ei: Vec<f64> = arm.links().iter().map(|l| l.section.flexural_rigidity).collect();
    let (min, max) = ei
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    Err(ModelError::IllConditioned {
        bc: sim.bc(),
        detail,
        span: max / min,
        min,
        max,
    })
}

impl Fem {
    fn new(
        arm: &Arm,
        bc: BoundaryCondition,
        excitation: Excitation,
        dt: f64,
        max_frequency_hz: f64,
    ) -> Result<Self, ModelError> {
        let sim = Simulator::with_cutoff(arm, bc, dt, max_frequency_hz)?;
        check_modes(&sim, arm)?;
        let stepper = sim.start(&excitation)?;
        Ok(Fem {
            summary: Fem::summary_of(&sim),
            sim,
            stepper,
            excitation,
        })
    }

    fn summary_of(sim: &Simulator) -> Summary {
        Summary {
            bc: sim.bc(),
            dt: sim.dt(),
            layout: Layout::joints(sim.joints()),
            modes: sim.modes(),
            shapes: sim.mode_shapes(MODE_SHAPES),
        }
    }
}

impl Engine for Fem {
    fn summary(&self) -> &Summary {
        &self.summary
    }
    fn label(&self) -> &'static str {
        "finite element model"
    }
    fn describe(&self) -> Vec<String> {
        let b = &self.sim.basis;
        let cutoff = self.sim.max_frequency_hz();
        let limit = if cutoff.is_finite() {
            format!("{cutoff}")
        } else {
            "inf".into()
        };
        let rest = if b.len() > b.retained {
            format!(
                ", the {} above by {} static-correction modes",
                self.sim.system.free() - b.retained,
                b.len() - b.retained
            )
        } else {
            ", all of them".into()
        };
        let response = format!(
            "time response ({}): {} natural modes retained (up to {limit} Hz){rest}",
            self.bc(),
            b.retained
        );
        vec![
            "model: linear (small motion about the straight pose)".into(),
            response,
        ]
    }
    fn next_sample(&self) -> u64 {
        self.stepper.next_sample()
    }
    fn advance(&mut self, count: usize, out: &mut Response) -> Result<(), ModelError> {
        self.stepper.advance(&self.sim, count, out)
    }
    fn shape(&self) -> Shape {
        let z = self.stepper.state(&self.sim);
        let y = self.sim.node_displacement(&z);
        Shape::Straight(
            self.sim
                .system
                .node_x
                .iter()
                .zip(y.iter())
                .map(|(x, y)| (*x, *y))
                .collect(),
        )
    }
    fn kick(&mut self) -> Result<(), ModelError> {
        if let Excitation::TorquePulse {
            joint,
            torque,
            duration,
        } = self.excitation
        {
            let mut u = DVector::zeros(self.sim.joints());
            u[joint] = torque;
            let samples = (duration / self.sim.dt()).round() as u64;
            self.stepper.schedule_pulse(&self.sim, u, samples);
        } else {
            let amplitude = kick_amplitude(&self.excitation);
            let dz = self.sim.initial_state(&Excitation::TipDeflection { amplitude })?;
            self.stepper.perturb(&self.sim, &dz);
        }
        Ok(())
    }
    fn rebuild(&mut self, arm: &Arm) -> Result<(), ModelError> {
        let new = Simulator::with_cutoff(arm, self.sim.bc(), self.sim.dt(), self.sim.max_frequency_hz())?;
        check_modes(&new, arm)?;
        self.stepper.rebase(&self.sim, &new);
        self.summary = Fem::summary_of(&new);
        self.sim = new;
        Ok(())
    }
    fn restart(&mut self) -> Result<(), ModelError> {
        self.stepper = self.sim.start(&self.excitation)?;
        Ok(())
    }
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError> {
        let old = same_kind::<Fem>(self.bc(), old)?;
        if old.sim.system.size() != self.sim.system.size() {
            return Err(ModelError::Unsupported(
                "a running state continues only on the same mesh",
            ));
        }
        let mut stepper = old.stepper.clone();
        stepper.rebase(&old.sim, &self.sim);
        self.stepper = stepper;
        Ok(())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn state_space(&self) -> Result<StateSpace, ModelError> {
        self.sim.physical_state_space()
    }
    fn design_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        Ok(crate::control::DesignModel::of(&self.sim))
    }
    fn simulated_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        Ok(crate::control::DesignModel::simulated(&self.sim))
    }
    fn peek_outputs(&mut self) -> Result<Vec<f64>, ModelError> {
        Ok(self.stepper.peek(&self.sim).as_slice().to_vec())
    }
    fn hold_torques(&mut self, torques: &[f64]) -> Result<(), ModelError> {
        if torques.len() != self.sim.joints() {
            return Err(ModelError::Unsupported("one torque per joint"));
        }
        self.stepper.hold(&self.sim, torques);
        Ok(())
    }
    fn strain_rows(
        &self,
        link: usize,
        x: f64,
        half_thickness: f64,
    ) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
        let links = self.sim.joints();
        if link >= links {
            return Err(ModelError::Control(format!(
                "a strain gauge on link {} (the arm has {links})",
                link + 1
            )));
        }
        let (e, r) = self.sim.strain_rows(link, x, half_thickness);
        Ok((e.as_slice().to_vec(), r.as_slice().to_vec()))
    }
    fn peek_state(&mut self) -> Result<Vec<f64>, ModelError> {
        self.stepper.peek(&self.sim);
        Ok(self.stepper.state(&self.sim).as_slice().to_vec())
    }
    fn output_row(&self, column: usize) -> Result<Vec<f64>, ModelError> {
        self.sim
            .output_row(column)
            .ok_or(ModelError::Unsupported("no such output column"))
    }
    fn advance_ticked(
        &mut self,
        count: usize,
        out: &mut Response,
        tick: &mut crate::sim::Tick<'_>,
    ) -> Result<(), ModelError> {
        self.stepper.advance_ticked(&self.sim, count, out, tick)
    }
    fn design_state(&self, model: &crate::control::DesignModel) -> Result<Vec<f64>, ModelError> {
        design_entries(model, self.stepper.state(&self.sim).as_slice())
    }
}

/// The design model's states (its `index`) picked from a simulated state
/// `z` of the linear model it was made of.
fn design_entries(model: &crate::control::DesignModel, z: &[f64]) -> Result<Vec<f64>, ModelError> {
    model
        .index
        .iter()
        .map(|&i| z.get(i).copied())
        .collect::<Option<Vec<f64>>>()
        .ok_or(ModelError::Unsupported("the design model is of another engine"))
}

/// What the floating-frame model is built from, besides the arm.
struct Setup {
    bc: BoundaryCondition,
    options: Options,
    moves: Vec<Move>,
    excitation: Excitation,
    dt: f64,
}

impl Setup {
    fn sim(&self, arm: &Arm) -> Result<NonlinearSim, ModelError> {
        NonlinearSim::new(arm, self.bc, &self.options, &self.moves, self.excitation, self.dt)
    }

    fn summary(&self, sim: &NonlinearSim) -> Result<Summary, ModelError> {
        Ok(Summary {
            bc: self.bc,
            dt: self.dt,
            layout: Layout::planar(sim.joints()),
            modes: sim.modes()?,
            shapes: Vec::new(),
        })
    }
}

/// The floating-frame model (large motion), stepped implicitly.
struct Floating {
    sim: NonlinearSim,
    state: State,
    /// Whether the sample of `state` has been emitted.
    emitted: bool,
    setup: Setup,
    summary: Summary,
    /// Each link's length, m.
    lengths: Vec<f64>,
    /// The largest elastic tip deflection emitted so far, as a fraction of
    /// its link's length.
    peak_deflection: f64,
    /// The arm it models.
    arm: Arm,
    /// Its linearisation at the straight pose, the linear model of the arm
    /// with free joints (its modes to the default cutoff), made when a
    /// controller first asks for a design: the model state feedback is
    /// designed on (docs/physics.md §11.6).
    linear: std::sync::OnceLock<Result<Simulator, ModelError>>,
}

impl Floating {
    fn new(arm: &Arm, setup: Setup) -> Result<Self, ModelError> {
        let sim = setup.sim(arm)?;
        let state = sim.initial_state()?;
        Ok(Floating {
            summary: setup.summary(&sim)?,
            sim,
            state,
            emitted: false,
            setup,
            lengths: arm.links().iter().map(|l| l.length).collect(),
            peak_deflection: 0.0,
            arm: arm.clone(),
            linear: std::sync::OnceLock::new(),
        })
    }

    /// The linear model state feedback is designed on, the nonlinear
    /// model's linearisation at the straight pose: its joints are free and
    /// run the arm's servos, so it is the linear servo condition, which is
    /// pinned-free where the servos are off (as a law in their place has
    /// them). Not with prescribed joints (clamped-free).
    fn linear(&self) -> Result<&Simulator, ModelError> {
        if self.sim.model.prescribed() > 0 {
            return Err(ModelError::Unsupported(
                "a design needs free joints: the nonlinear model's clamped-free joints are prescribed (use --bc pinned-free)",
            ));
        }
        let dt = self.setup.dt;
        self.linear
            .get_or_init(|| {
                let cutoff = crate::modal::default_cutoff_hz(dt);
                let servos = self
                    .arm
                    .joints()
                    .iter()
                    .any(|j| j.servo != crate::model::Servo::default());
                let bc = if servos {
                    BoundaryCondition::Servo
                } else {
                    BoundaryCondition::PinnedFree
                };
                Simulator::with_cutoff(&self.arm, bc, dt, cutoff)
            })
            .as_ref()
            .map_err(Clone::clone)
    }

    /// Takes the last `count` samples of `out` into the peak deflection.
    fn track_deflection(&mut self, out: &Response, count: usize) {
        let layout = out.layout();
        for (j, length) in self.lengths.iter().enumerate() {
            if let Some(i) = layout.index(j, Quantity::ElasticDeflection, Derivative::Position) {
                let column = &out.columns[i];
                let recent = &column[column.len().saturating_sub(count)..];
                let peak = crate::signal::peak_abs(recent) / length;
                if peak.is_finite() {
                    self.peak_deflection = self.peak_deflection.max(peak);
                }
            }
        }
    }
}

impl Floating {
    /// Where the state's sample has been emitted: steps it to the next
    /// sample (not emitted), with the torques held until now.
    fn step_to_next(&mut self) -> Result<(), ModelError> {
        if self.emitted {
            let mut scratch = self.sim.response(1);
            self.sim.advance(&mut self.state, 1, &mut scratch)?;
            self.emitted = false;
        }
        Ok(())
    }
}

impl Engine for Floating {
    fn summary(&self) -> &Summary {
        &self.summary
    }
    fn label(&self) -> &'static str {
        "floating-frame model"
    }
    fn describe(&self) -> Vec<String> {
        let frames = self.setup.options.frames_per_link;
        let mut lines = vec![
            "model: nonlinear (floating frames, large motion)".to_string(),
            if frames == 1 {
                "  frames: one per link (rotating-beam foreshortening; \
                 solver.frames_per_link splits the links for large deflection)"
                    .to_string()
            } else {
                format!(
                    "  frames: {frames} per link, each welded to the tip tangent inboard (large deflection)"
                )
            },
            format!(
                "  integrator: generalized-alpha, spectral radius {} (steps of at most {} ms, \
                 halved on a failure down to 1/{})",
                self.setup.options.spectral_radius,
                crate::error::seconds(self.sim.step_count(&self.state).largest_step_s * 1e3),
                1u32 << crate::nonlinear::run::MAX_HALVINGS
            ),
        ];
        for m in &self.setup.moves {
            lines.push(format!(
                "  move joint {}: {} -> {} rad from {} s over {} s ({})",
                m.joint + 1,
                m.from,
                m.to,
                m.start,
                m.duration,
                m.profile
            ));
        }
        lines
    }
    fn next_sample(&self) -> u64 {
        self.state.sample + u64::from(self.emitted)
    }
    fn advance(&mut self, count: usize, out: &mut Response) -> Result<(), ModelError> {
        let before = out.len();
        let mut steps = count;
        if steps > 0 && !self.emitted {
            self.sim.record(&self.state, out);
            self.emitted = true;
            steps -= 1;
        }
        let result = self.sim.advance(&mut self.state, steps, out);
        self.track_deflection(out, out.len() - before);
        result
    }
    fn shape(&self) -> Shape {
        let (points, joints) = self.sim.model.node_positions(&self.state.q);
        Shape::Planar { points, joints }
    }
    fn kick(&mut self) -> Result<(), ModelError> {
        self.sim
            .perturb(&mut self.state, kick_amplitude(&self.setup.excitation))
    }
    fn step_count(&self) -> Option<StepCount> {
        let mut count = self.sim.step_count(&self.state);
        count.peak_deflection_ratio = self.peak_deflection;
        count.frames_error_estimate =
            crate::nonlinear::frames_error(count.frames_per_link, self.peak_deflection);
        Some(count)
    }
    fn rebuild(&mut self, arm: &Arm) -> Result<(), ModelError> {
        let mut new = self.setup.sim(arm)?;
        if new.model.prescribed() == 0 {
            new.hold(self.sim.held())?;
        }
        let mut state = self.state.clone();
        new.settle(&mut state)?;
        self.summary = self.setup.summary(&new)?;
        self.sim = new;
        self.state = state;
        self.arm = arm.clone();
        self.linear = std::sync::OnceLock::new();
        Ok(())
    }
    fn restart(&mut self) -> Result<(), ModelError> {
        if self.sim.model.prescribed() == 0 {
            self.sim.hold(&vec![0.0; self.sim.joints()])?;
        }
        self.state = self.sim.initial_state()?;
        self.emitted = false;
        self.peak_deflection = 0.0;
        Ok(())
    }
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError> {
        let old = same_kind::<Floating>(self.bc(), old)?;
        if old.state.q.len() != self.state.q.len() {
            return Err(ModelError::Unsupported(
                "a running state continues only on the same mesh",
            ));
        }
        if self.sim.model.prescribed() == 0 {
            self.sim.hold(old.sim.held())?;
        }
        let mut state = old.state.clone();
        self.sim.settle(&mut state)?;
        self.state = state;
        self.emitted = old.emitted;
        self.peak_deflection = old.peak_deflection;
        Ok(())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    /// The outputs of the next sample: the state is stepped to it first
    /// where its own sample was emitted (with the torques held until now),
    /// so that torques held after this act from that sample on.
    fn peek_outputs(&mut self) -> Result<Vec<f64>, ModelError> {
        self.step_to_next()?;
        let mut row = self.sim.response(1);
        self.sim.record(&self.state, &mut row);
        Ok(row.columns.iter().map(|c| c[0]).collect())
    }
    /// Adds joint torques from the next sample on (pinned-free and servo:
    /// the clamped-free joints are prescribed).
    fn hold_torques(&mut self, torques: &[f64]) -> Result<(), ModelError> {
        if self.sim.model.prescribed() == 0 && torques == self.sim.held() {
            // Nothing changes: the integration goes on undisturbed.
            return Ok(());
        }
        self.step_to_next()?;
        self.sim.hold(torques)?;
        // The accelerations of the sample follow its torques.
        self.sim.settle(&mut self.state)
    }
    fn state_space(&self) -> Result<StateSpace, ModelError> {
        Err(ModelError::Unsupported(
            "needs the linear finite element model (model = \"linear\"); the nonlinear model supports \
modes (linearised about the initial pose), run and the dashboard",
        ))
    }
    /// Its linearisation's design model: state feedback on the nonlinear
    /// model is designed at the straight pose.
    fn design_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        Ok(crate::control::DesignModel::of(self.linear()?))
    }
    /// The same linearisation, every mode to the default cutoff: the
    /// stability verdict is the linearisation's.
    fn simulated_model(&self) -> Result<crate::control::DesignModel, ModelError> {
        Ok(crate::control::DesignModel::simulated(self.linear()?))
    }
    /// The design state of the next sample: its coordinates and rates as
    /// the linear model's physical ones ([`crate::nonlinear::Nonlinear::linear_coordinates`]),
    /// projected on the linear model's modes.
    fn design_state(&self, model: &crate::control::DesignModel) -> Result<Vec<f64>, ModelError> {
        let linear = self.linear()?;
        let unsupported = ModelError::Unsupported("the design model is of another engine");
        let m = &self.sim.model;
        let (Some(q), Some(v)) = (
            m.linear_coordinates(&self.state.q),
            m.linear_coordinates(&self.state.v),
        ) else {
            return Err(unsupported);
        };
        if q.len() != linear.system.size() {
            return Err(unsupported);
        }
        let u = DVector::from_column_slice(self.sim.held());
        let z = linear.state_from_physical(&DVector::from_vec(q), &DVector::from_vec(v), &u);
        design_entries(model, z.as_slice())
    }
}

/// The paper's tables: closed-form curves that restart at sample `origin`
/// (a kick restarts them).
struct Tables {
    terms: Vec<ModalTerm>,
    summary: Summary,
    origin: u64,
    next: u64,
}

impl Tables {
    fn new(bc: BoundaryCondition, terms: Vec<ModalTerm>, dt: f64) -> Self {
        Tables {
            summary: Summary {
                bc,
                dt,
                layout: Layout::joints(terms.len()),
                modes: terms.iter().map(ModalTerm::mode).collect(),
                shapes: Vec::new(),
            },
            terms,
            origin: 0,
            next: 0,
        }
    }
}

impl Engine for Tables {
    fn summary(&self) -> &Summary {
        &self.summary
    }
    fn label(&self) -> &'static str {
        "paper's modal model (Tables 1-2)"
    }
    fn describe(&self) -> Vec<String> {
        vec!["model: modal (the paper's tables)".into()]
    }
    fn has_arm(&self) -> bool {
        false
    }
    fn si_units(&self) -> bool {
        false
    }
    fn next_sample(&self) -> u64 {
        self.next
    }
    fn advance(&mut self, count: usize, out: &mut Response) -> Result<(), ModelError> {
        let (bc, dt) = (self.summary.bc, self.summary.dt);
        let chunk = paper_modal::response_from(bc, &self.terms, dt, self.origin, self.next, count);
        // Non-finite values stop here, as in the other models.
        let columns = chunk.columns.iter().chain(std::iter::once(&chunk.energy));
        for (column, name) in columns.zip(chunk.names.iter().map(String::as_str).chain(["energy"])) {
            if let Some(k) = column.iter().position(|x| !x.is_finite()) {
                return Err(ModelError::NonFinite {
                    what: name.to_string(),
                    time: chunk.time[k],
                });
            }
        }
        self.next += count as u64;
        out.append(chunk);
        Ok(())
    }
    fn shape(&self) -> Shape {
        Shape::None
    }
    fn kick(&mut self) -> Result<(), ModelError> {
        self.origin = self.next;
        Ok(())
    }
    fn rebuild(&mut self, _arm: &Arm) -> Result<(), ModelError> {
        Err(ModelError::Unsupported(
            "the paper's modal model has no payload or damping to change (its tables are fixed)",
        ))
    }
    fn restart(&mut self) -> Result<(), ModelError> {
        self.origin = 0;
        self.next = 0;
        Ok(())
    }
    fn continue_from(&mut self, old: &dyn Engine) -> Result<(), ModelError> {
        let old = same_kind::<Tables>(self.bc(), old)?;
        (self.origin, self.next) = (old.origin, old.next);
        Ok(())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn state_space(&self) -> Result<StateSpace, ModelError> {
        Err(ModelError::Unsupported(
            "needs the finite element model (model = \"linear\"); the modal model (the paper's tables) \
supports modes, run and the dashboard",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Payload;

    /// An engine built for another payload and continued from a running one
    /// is the running one rebuilt in place: the same samples, to the bit.
    #[test]
    fn continue_from_equals_rebuild_in_place() {
        for model in [
            ModelKind::Linear,
            ModelKind::Nonlinear {
                options: Options::default(),
            },
        ] {
            let s = Scenario {
                model,
                duration: 1.0,
                ..Scenario::lab()
            };
            for bc in BoundaryCondition::BOTH {
                let mut a = build(&s, bc).unwrap();
                let _ = a.run(300).unwrap();
                let arm = s
                    .arm
                    .with_payload(Payload {
                        mass: 0.2,
                        ..s.arm.payload
                    })
                    .unwrap();
                let mut fresh = build(&s.with_arm(arm.clone()), bc).unwrap();
                fresh.continue_from(a.as_ref()).unwrap();
                a.rebuild(&arm).unwrap();
                let (x, y) = (a.run(200).unwrap(), fresh.run(200).unwrap());
                assert_eq!(x.columns, y.columns, "{bc}");
                assert_eq!(x.time, y.time);
            }
        }
        // Another kind or condition is refused.
        let s = Scenario::lab();
        let a = build(&s, BoundaryCondition::PinnedFree).unwrap();
        let mut b = build(&s, BoundaryCondition::ClampedFree).unwrap();
        assert!(b.continue_from(a.as_ref()).is_err());
    }
}
