#![allow(dead_code)]
//! Arms for the verification tests.

use flexarm_core::model::{Arm, Damping, Joint, Link, Payload, Section, Structural};

/// Steel strip 20 mm x 1 mm: EI = 0.3333 N m^2, m = 0.157 kg/m.
pub fn strip() -> Section {
    Section::rectangular(200e9, 7850.0, 0.02, 0.001)
}

pub fn undamped() -> Damping {
    Damping {
        enabled: false,
        structural: Structural::ModalRatio(0.0),
    }
}

/// A joint with reflected inertia `j` (kg m^2) and no friction or mass.
pub fn hub(j: f64) -> Joint {
    Joint {
        gear_ratio: 1.0,
        motor_inertia: 0.0,
        gear_inertia: 0.0,
        hub_inertia: j,
        motor_damping: 0.0,
        shaft_damping: 0.0,
        mass: 0.0,
        servo: flexarm_core::model::Servo::default(),
    }
}

pub fn single_link(
    length: f64,
    elements: usize,
    hub_inertia: f64,
    payload: Payload,
    damping: Damping,
) -> Arm {
    Arm::new(
        vec![Link {
            length,
            elements,
            section: strip(),
        }],
        vec![hub(hub_inertia)],
        payload,
        damping,
    )
    .unwrap()
}

/// A three-link arm with motor masses, rotor inertias, hub friction and a payload.
pub fn three_link(elements: usize, damping: Damping) -> Arm {
    let links = vec![
        Link {
            length: 0.4,
            elements,
            section: Section::rectangular(70e9, 2700.0, 0.03, 0.004),
        },
        Link {
            length: 0.35,
            elements,
            section: Section::rectangular(70e9, 2700.0, 0.025, 0.003),
        },
        Link {
            length: 0.3,
            elements,
            section: Section::rectangular(200e9, 7850.0, 0.02, 0.001),
        },
    ];
    let joint = |m: f64, b: f64| Joint {
        gear_ratio: 70.0,
        motor_inertia: 3.9e-7,
        gear_inertia: 1e-5,
        hub_inertia: 2e-4,
        motor_damping: b,
        shaft_damping: 1e-3,
        mass: m,
        servo: flexarm_core::model::Servo::default(),
    };
    let joints = vec![joint(0.0, 2e-6), joint(0.25, 1e-6), joint(0.12, 1e-6)];
    Arm::new(
        links,
        joints,
        Payload {
            enabled: true,
            mass: 0.05,
            inertia: 1e-5,
        },
        damping,
    )
    .unwrap()
}

pub fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

/// Largest deviation of an energy column from its first sample, relative
/// to it.
pub fn energy_drift(energy: &[f64]) -> f64 {
    let e0 = energy[0];
    energy.iter().map(|e| (e - e0).abs()).fold(0.0, f64::max) / e0
}
