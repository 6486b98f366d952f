//! The scenario keys a front end may tune as numbers: their `--set` name,
//! unit, meaning, value in a scenario and the bounds the config checks.
//! The FMU declares them as its parameters; `flexarm fit` estimates any of
//! them from measured data. One list, so both take the same keys.

use flexarm_core::model::arm::{bounds, Bound};
use flexarm_core::model::{BoundaryCondition, Structural};
use flexarm_core::scenario::Scenario;

/// One tunable key.
#[derive(Debug, Clone, PartialEq)]
pub struct Tunable {
    /// The key as `--set` takes it (`link.2.flexural_rigidity`).
    pub key: String,
    /// Its SI unit, as FMI writes units (`N.m2`, `kg.m2`, `1`).
    pub unit: &'static str,
    /// What it is, in words.
    pub description: String,
    /// Its value in the scenario.
    pub value: f64,
    /// The values the config accepts.
    pub bound: Bound,
}

impl Tunable {
    /// The smallest and largest value the config accepts (a damping ratio
    /// below 1: the largest `f64` below it).
    pub fn range(&self) -> (f64, f64) {
        match self.bound {
            Bound::Between { min, max, .. } => (min, max),
            Bound::Fraction => (0.0, 1.0 - f64::EPSILON / 2.0),
            Bound::Positive => (f64::MIN_POSITIVE, f64::INFINITY),
            Bound::NonNegative => (0.0, f64::INFINITY),
            Bound::Finite => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }
}

/// The tunable keys of condition `bc` of `s`: payload mass and inertia,
/// the damping ratio (where the damping is modal), per link its length,
/// flexural rigidity and mass per length, per joint its hub inertia, shaft
/// and motor damping, and on the servo condition the servo gains.
pub fn tunables(s: &Scenario, bc: BoundaryCondition) -> Vec<Tunable> {
    let mut out = Vec::new();
    let mut push = |key: String, unit, description: String, value, bound| {
        out.push(Tunable {
            key,
            unit,
            description,
            value,
            bound,
        });
    };
    let arm = &s.arm;
    push(
        "payload.mass".into(),
        "kg",
        "payload mass at the tip".into(),
        arm.payload.mass,
        bounds::NON_NEGATIVE,
    );
    push(
        "payload.inertia".into(),
        "kg.m2",
        "payload rotary inertia about the tip".into(),
        arm.payload.inertia,
        bounds::NON_NEGATIVE,
    );
    if let Structural::ModalRatio(z) = arm.damping.structural {
        push(
            "damping.ratio".into(),
            "1",
            "damping ratio of every flexible mode".into(),
            z,
            bounds::DAMPING_RATIO,
        );
    }
    for (i, l) in arm.links().iter().enumerate() {
        let n = i + 1;
        push(
            format!("link.{n}.length"),
            "m",
            format!("length of link {n}"),
            l.length,
            bounds::LENGTH,
        );
        push(
            format!("link.{n}.flexural_rigidity"),
            "N.m2",
            format!("flexural rigidity EI of link {n}"),
            l.section.flexural_rigidity,
            bounds::FLEXURAL_RIGIDITY,
        );
        push(
            format!("link.{n}.mass_per_length"),
            "kg/m",
            format!("mass per length of link {n}"),
            l.section.mass_per_length,
            bounds::MASS_PER_LENGTH,
        );
    }
    for (j, jt) in arm.joints().iter().enumerate() {
        let n = j + 1;
        push(
            format!("joint.{n}.hub_inertia"),
            "kg.m2",
            format!("extra hub inertia at joint {n} (link side)"),
            jt.hub_inertia,
            bounds::NON_NEGATIVE,
        );
        push(
            format!("joint.{n}.shaft_damping"),
            "N.m.s/rad",
            format!("viscous friction at joint {n} (link side)"),
            jt.shaft_damping,
            bounds::NON_NEGATIVE,
        );
        push(
            format!("joint.{n}.motor_damping"),
            "N.m.s/rad",
            format!("viscous friction of motor {n} (motor side, times the gear ratio squared)"),
            jt.motor_damping,
            bounds::NON_NEGATIVE,
        );
        if bc == BoundaryCondition::Servo {
            push(
                format!("joint.{n}.servo_kp"),
                "N.m/rad",
                format!("servo {n} proportional gain"),
                jt.servo.kp,
                bounds::GAIN,
            );
            push(
                format!("joint.{n}.servo_kd"),
                "N.m.s/rad",
                format!("servo {n} derivative gain"),
                jt.servo.kd,
                bounds::GAIN,
            );
        }
    }
    out
}
