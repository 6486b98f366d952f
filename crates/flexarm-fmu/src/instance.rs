//! One instance of the unit, in safe Rust: the FMI 2.0 co-simulation state
//! machine over the model interface ([`flexarm_core::engine::Engine`]).
//! The C functions (crates/flexarm-fmi2) only translate to and from it.
//!
//! Time: the engine samples every `dt` (the scenario's sample interval);
//! the instance's time is `start + k dt` after `k` samples. A step of any
//! size advances the samples that fall inside it (none for a step shorter
//! than the time to the next sample); outputs are those of the sample at
//! or just after the instance's time, with the inputs held then, and
//! inputs set before a step act from the next sample on (a zero-order
//! hold at the sample interval).

use flexarm_core::engine::{self, Engine};
use flexarm_core::model::BoundaryCondition;
use flexarm_core::sim::Response;

use crate::describe::{self, Causality, Description, Drive};

/// The phase of the FMI state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Instantiated,
    Initialization,
    Stepping,
    Terminated,
    /// After an error: only reset or free.
    Failed,
}

/// An error to report to the importer (as fmi2Error, with this message).
#[derive(Debug, Clone, PartialEq)]
pub struct Fault(pub String);

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

fn fault(m: impl Into<String>) -> Fault {
    Fault(m.into())
}

/// One instance.
pub struct Instance {
    text: String,
    source: String,
    pub description: Description,
    /// Current value of every variable (outputs as last computed).
    values: Vec<f64>,
    /// Parameters the importer set.
    set: Vec<bool>,
    pub phase: Phase,
    engine: Option<Box<dyn Engine>>,
    buffer: Option<Response>,
    start: f64,
    samples: u64,
    /// The importer's time: where the last step ended.
    clock: f64,
    /// Per joint, the servo's `(kp, kd)` (for the commanded inputs).
    servo: Vec<(f64, f64)>,
    /// Whether the outputs are behind the inputs set since they were read.
    stale: bool,
}

impl Instance {
    /// A new instance of the scenario `text` (read from `source`, a path
    /// CSV files would be relative to) on `bc`. `guid`, where given, must
    /// be the description's.
    pub fn new(
        text: &str,
        source: &str,
        bc: BoundaryCondition,
        guid: Option<&str>,
    ) -> Result<Instance, Fault> {
        let s = flexarm_setup::config::parse(text, source, &[]).map_err(|e| fault(e.to_string()))?;
        let description = describe::describe(&s, text, bc).map_err(|e| fault(e.0))?;
        if let Some(g) = guid {
            if g != description.guid {
                return Err(fault(format!(
                    "GUID {g} is not this unit's ({}): the modelDescription.xml and the resources are of different FMUs",
                    description.guid
                )));
            }
        }
        let values = description.variables.iter().map(|v| v.start).collect();
        let set = vec![false; description.variables.len()];
        Ok(Instance {
            text: text.to_string(),
            source: source.to_string(),
            description,
            values,
            set,
            phase: Phase::Instantiated,
            engine: None,
            buffer: None,
            start: 0.0,
            samples: 0,
            clock: 0.0,
            servo: Vec::new(),
            stale: false,
        })
    }

    /// The instance's time.
    pub fn time(&self) -> f64 {
        self.start + self.samples as f64 * self.description.dt
    }

    /// The importer's time: where the last step ended.
    pub fn clock(&self) -> f64 {
        self.clock
    }

    fn variable(&self, vr: u32) -> Result<usize, Fault> {
        let i = vr as usize;
        if i < self.description.variables.len() {
            Ok(i)
        } else {
            Err(fault(format!(
                "value reference {vr} is not a variable of this unit (it has {})",
                self.description.variables.len()
            )))
        }
    }

    /// `fmi2SetupExperiment`: the start time.
    pub fn setup(&mut self, start: f64) -> Result<(), Fault> {
        if self.phase != Phase::Instantiated {
            return Err(fault("fmi2SetupExperiment is allowed only after fmi2Instantiate"));
        }
        if !start.is_finite() {
            return Err(fault(format!("start time {start}: a finite number")));
        }
        self.start = start;
        self.clock = start;
        Ok(())
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization(&mut self) -> Result<(), Fault> {
        if self.phase != Phase::Instantiated {
            return Err(fault(
                "fmi2EnterInitializationMode is allowed only after fmi2Instantiate",
            ));
        }
        self.phase = Phase::Initialization;
        Ok(())
    }

    /// `fmi2ExitInitializationMode`: the scenario with the parameters
    /// set, as `--set KEY=VALUE` would give it, and its engine.
    pub fn exit_initialization(&mut self) -> Result<(), Fault> {
        if self.phase != Phase::Initialization {
            return Err(fault(
                "fmi2ExitInitializationMode is allowed only in initialization mode",
            ));
        }
        let overrides: Vec<String> = self
            .description
            .variables
            .iter()
            .enumerate()
            .filter(|(i, v)| v.causality == Causality::Parameter && self.set[*i])
            .map(|(i, v)| format!("{}={:?}", v.name, self.values[i]))
            .collect();
        let s = flexarm_setup::config::parse(&self.text, &self.source, &overrides).map_err(|e| {
            self.phase = Phase::Failed;
            fault(e.to_string())
        })?;
        let engine = engine::build(&s, self.description.bc).map_err(|e| {
            self.phase = Phase::Failed;
            fault(e.to_string())
        })?;
        self.buffer = Some(engine.new_response(64));
        self.servo = s.arm.joints().iter().map(|j| (j.servo.kp, j.servo.kd)).collect();
        self.engine = Some(engine);
        self.samples = 0;
        self.clock = self.start;
        self.phase = Phase::Stepping;
        self.hold()?;
        self.refresh()
    }

    /// The joint torques the inputs ask for now.
    fn torques(&self) -> Result<Vec<f64>, Fault> {
        let engine = self
            .engine
            .as_ref()
            .ok_or_else(|| fault("no model before initialization"))?;
        let mut u = vec![0.0; engine.joints()];
        for (i, v) in self.description.of(Causality::Input) {
            let x = self.values[i];
            match v.drive {
                Some(Drive::Torque(j)) => u[j] += x,
                Some(Drive::Angle(j)) => u[j] += self.servo[j].0 * x,
                Some(Drive::Rate(j)) => u[j] += self.servo[j].1 * x,
                None => {}
            }
        }
        Ok(u)
    }

    fn hold(&mut self) -> Result<(), Fault> {
        let u = self.torques()?;
        let engine = self.engine.as_mut().expect("a model in step mode");
        engine.hold_torques(&u).map_err(|e| fault(e.to_string()))
    }

    /// The outputs of the sample at the instance's time.
    fn refresh(&mut self) -> Result<(), Fault> {
        let engine = self.engine.as_mut().expect("a model in step mode");
        let y = engine.peek_outputs().map_err(|e| fault(e.to_string()))?;
        let first = self
            .description
            .of(Causality::Output)
            .next()
            .map_or(0, |(i, _)| i);
        let outputs = first..first + y.len();
        if let Some(k) = y.iter().position(|v| !v.is_finite()) {
            return Err(fault(format!(
                "the model diverged: output {} is {} at t = {} s",
                self.description.variables[first + k].name,
                y[k],
                self.time()
            )));
        }
        self.values[outputs].copy_from_slice(&y);
        Ok(())
    }

    /// `fmi2SetReal`.
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fault> {
        for (&vr, &x) in vrs.iter().zip(values) {
            let i = self.variable(vr)?;
            let v = &self.description.variables[i];
            match v.causality {
                Causality::Output => {
                    return Err(fault(format!("{} is an output; it cannot be set", v.name)));
                }
                Causality::Parameter
                    if !matches!(self.phase, Phase::Instantiated | Phase::Initialization) =>
                {
                    return Err(fault(format!(
                        "{} is a fixed parameter: set it before fmi2ExitInitializationMode (or after fmi2Reset)",
                        v.name
                    )));
                }
                Causality::Parameter => {
                    let ok = x.is_finite() && x >= v.min && x <= v.max;
                    if !ok {
                        return Err(fault(format!("{} = {x}: {}", v.name, v.allowed)));
                    }
                    self.values[i] = x;
                    self.set[i] = true;
                }
                Causality::Input => {
                    if !x.is_finite() {
                        return Err(fault(format!("{} = {x}: a finite number", v.name)));
                    }
                    if matches!(self.phase, Phase::Terminated | Phase::Failed) {
                        return Err(fault("fmi2SetReal after fmi2Terminate or an error"));
                    }
                    self.values[i] = x;
                }
            }
        }
        if self.phase == Phase::Stepping {
            self.hold()?;
            // The torque columns follow the inputs at once (they are the
            // torques held over the next sample): refreshed when read.
            self.stale = true;
        }
        Ok(())
    }

    /// `fmi2GetReal`.
    pub fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), Fault> {
        if self.stale {
            self.stale = false;
            if let Err(e) = self.refresh() {
                self.phase = Phase::Failed;
                return Err(e);
            }
        }
        for (&vr, o) in vrs.iter().zip(out.iter_mut()) {
            *o = self.values[self.variable(vr)?];
        }
        Ok(())
    }

    /// `fmi2DoStep` from `t` over `h`.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), Fault> {
        if self.phase != Phase::Stepping {
            return Err(fault(
                "fmi2DoStep is allowed only after fmi2ExitInitializationMode",
            ));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(fault(format!("communication step size {h}: a finite number > 0")));
        }
        let dt = self.description.dt;
        // The importer's time and ours differ by the round-off of its sum
        // of steps at most.
        let tol = 1e-6 * dt + 8.0 * f64::EPSILON * self.clock.abs();
        if !t.is_finite() || (t - self.clock).abs() > tol {
            return Err(fault(format!(
                "fmi2DoStep from t = {t} s, but the unit is at t = {} s (the end of the last step)",
                self.clock
            )));
        }
        self.clock = t + h;
        // The samples at or before the step's end (to a millionth of a
        // sample: the round-off of the importer's sum).
        let target = ((self.clock - self.start) / dt + 1e-6).floor().max(0.0) as u64;
        if target > self.samples {
            let n = (target - self.samples) as usize;
            let engine = self.engine.as_mut().expect("a model in step mode");
            let buffer = self.buffer.as_mut().expect("a buffer in step mode");
            buffer.clear();
            if let Err(e) = engine.advance(n, buffer) {
                self.phase = Phase::Failed;
                return Err(fault(e.to_string()));
            }
            self.samples = target;
            self.stale = true;
        }
        Ok(())
    }

    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Result<(), Fault> {
        if !matches!(self.phase, Phase::Stepping | Phase::Initialization) {
            return Err(fault("fmi2Terminate is allowed only after initialization"));
        }
        self.phase = Phase::Terminated;
        Ok(())
    }

    /// `fmi2Reset`: back to just after instantiation, parameters at
    /// their start values.
    pub fn reset(&mut self) {
        self.values = self.description.variables.iter().map(|v| v.start).collect();
        self.set.fill(false);
        self.engine = None;
        self.buffer = None;
        self.stale = false;
        self.samples = 0;
        self.start = 0.0;
        self.clock = 0.0;
        self.phase = Phase::Instantiated;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ARM: &str = flexarm_setup::config::DEFAULT_SCENARIO;

    fn stepping(bc: BoundaryCondition) -> Instance {
        let mut i = Instance::new(ARM, "default", bc, None).unwrap();
        i.setup(0.0).unwrap();
        i.enter_initialization().unwrap();
        i.exit_initialization().unwrap();
        i
    }

    /// The unit's outputs are the engine's output matrix times the next
    /// state (`peek_outputs`); a run's rows are the same product summed in
    /// another order (blocked over many samples): they agree to a few
    /// units in the last place of the column's peak.
    fn close(a: f64, b: f64, peak: f64) -> bool {
        (a - b).abs() <= 4.0 * f64::EPSILON * peak
    }

    fn peak(x: &[f64]) -> f64 {
        x.iter().fold(0.0, |m: f64, v| m.max(v.abs()))
    }

    fn vr(i: &Instance, name: &str) -> u32 {
        i.description
            .variables
            .iter()
            .position(|v| v.name == name)
            .unwrap() as u32
    }

    #[test]
    fn steps_of_any_size_land_on_the_same_samples_as_the_engine() {
        // The engine run alone, then the unit stepped by irregular steps:
        // at every step's end the unit's outputs are the sample there.
        let s = flexarm_setup::config::parse(ARM, "default", &[]).unwrap();
        let bc = BoundaryCondition::ClampedFree;
        let mut e = engine::build(&s, bc).unwrap();
        let r = e.run(400).unwrap();
        let mut u = stepping(bc);
        let y1 = vr(&u, "y3");
        let col = r.layout().names().iter().position(|n| n == "y3").unwrap();
        let dt = s.sample_interval;
        let mut t = 0.0;
        for h in [dt, 2.5 * dt, 0.4 * dt, 0.6 * dt, 7.0 * dt, 13.0 * dt, dt] {
            u.step(t, h).unwrap();
            t += h;
            let k = (t / dt + 1e-9).floor() as usize;
            let mut y = [0.0];
            u.get_real(&[y1], &mut y).unwrap();
            let want = r.columns[col][k];
            assert!(
                close(y[0], want, peak(&r.columns[col])),
                "t = {t}: {} against {want}",
                y[0]
            );
        }
    }

    #[test]
    fn a_servo_command_is_its_gains_times_the_setpoint() {
        // command_angle1 = a and command_rate1 = r add kp a + kd r to
        // joint 1's torque: the same run as that torque as input_torque1.
        let bc = BoundaryCondition::Servo;
        let set: Vec<String> = ["joint.1.servo_kp=30", "joint.1.servo_kd=0.5"]
            .map(String::from)
            .to_vec();
        let text = flexarm_setup::config::scenario_file(ARM, "default", &set).unwrap();
        let run = |inputs: &[(&str, f64)]| {
            let mut u = Instance::new(&text, "default", bc, None).unwrap();
            u.enter_initialization().unwrap();
            u.exit_initialization().unwrap();
            for (name, x) in inputs {
                let r = vr(&u, name);
                u.set_real(&[r], &[*x]).unwrap();
            }
            u.step(0.0, 0.3).unwrap();
            let names = ["theta1", "y3", "torque1"].map(|n| vr(&u, n));
            let mut y = [0.0; 3];
            u.get_real(&names, &mut y).unwrap();
            y
        };
        let commanded = run(&[("command_angle1", 0.1), ("command_rate1", 0.2)]);
        let torque = run(&[("input_torque1", 30.0 * 0.1 + 0.5 * 0.2)]);
        let idle = run(&[]);
        for k in 0..3 {
            assert!(
                (commanded[k] - torque[k]).abs() <= 1e-12 * torque[k].abs().max(1e-9),
                "{k}: {commanded:?} {torque:?}"
            );
        }
        assert!(
            (commanded[0] - idle[0]).abs() > 1e-3,
            "the command moves the joint: {commanded:?} {idle:?}"
        );
    }

    #[test]
    fn bad_use_is_a_fault_not_a_panic() {
        let mut u = Instance::new(ARM, "default", BoundaryCondition::PinnedFree, None).unwrap();
        assert!(u.step(0.0, 1e-3).is_err(), "a step before initialization");
        let m = vr(&u, "payload.mass");
        let e = u.set_real(&[m], &[-1.0]).unwrap_err();
        assert!(e.0.contains("payload.mass") && e.0.contains(">= 0"), "{e}");
        assert!(u.set_real(&[m], &[f64::NAN]).is_err());
        let mut u = stepping(BoundaryCondition::PinnedFree);
        assert!(u.step(0.0, -1e-3).unwrap_err().0.contains("> 0"));
        assert!(u.step(0.0, f64::NAN).is_err());
        assert!(u.step(5.0, 1e-3).unwrap_err().0.contains("the unit is at"));
        let tau = vr(&u, "input_torque1");
        assert!(u
            .set_real(&[tau], &[f64::NAN])
            .unwrap_err()
            .0
            .contains("input_torque1"));
        assert!(u
            .set_real(&[m], &[0.1])
            .unwrap_err()
            .0
            .contains("fixed parameter"));
        assert!(u.set_real(&[9999], &[0.0]).is_err());
        // Still usable after each refusal.
        u.step(0.0, 1e-3).unwrap();
        assert!(Instance::new(ARM, "default", BoundaryCondition::PinnedFree, Some("{nope}")).is_err());
    }

    #[test]
    fn a_parameter_changes_the_run_as_set_does() {
        let bc = BoundaryCondition::PinnedFree;
        let s = flexarm_setup::config::parse(ARM, "default", &["payload.mass=0.2".into()]).unwrap();
        let r = engine::build(&s, bc).unwrap().run(200).unwrap();
        let col = r.layout().names().iter().position(|n| n == "y3").unwrap();
        let mut u = Instance::new(ARM, "default", bc, None).unwrap();
        let m = vr(&u, "payload.mass");
        u.set_real(&[m], &[0.2]).unwrap();
        u.enter_initialization().unwrap();
        u.exit_initialization().unwrap();
        let y = vr(&u, "y3");
        let dt = s.sample_interval;
        u.step(0.0, 199.0 * dt).unwrap();
        let mut out = [0.0];
        u.get_real(&[y], &mut out).unwrap();
        assert!(close(out[0], r.columns[col][199], peak(&r.columns[col])));
        // And not the run without the parameter.
        let base = flexarm_setup::config::parse(ARM, "default", &[]).unwrap();
        let r0 = engine::build(&base, bc).unwrap().run(200).unwrap();
        assert!((out[0] - r0.columns[col][199]).abs() > 1e-3 * peak(&r0.columns[col]));
    }
}
