//! Scenario files: TOML in, validated core types out.
//!
//! Parsing happens in two steps (raw serde structs with every key optional,
//! then `Scenario::from_raw` checks every value and builds the core
//! [`Arm`]). Every error names the source (file, built-in default, or a
//! `--set` argument), the key, the value and the allowed range.

use std::fmt;
use std::path::Path;

use serde::Deserialize;

use crate::error::ModelError;
use crate::model::{Arm, Damping, Joint, Link, Payload, Section, Structural};
use crate::sim::Excitation;

/// The built-in default scenario (`configs/default.toml`).
pub const DEFAULT_SCENARIO: &str = include_str!("../../configs/default.toml");
pub const DEFAULT_SOURCE: &str = "<built-in default scenario>";

/// Largest number of samples one run may produce (memory bound: about
/// 250 bytes per sample per boundary condition in the dashboard and the
/// exported columns).
pub const MAX_SAMPLES: f64 = 2e7;

#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    Read {
        file: String,
        message: String,
    },
    Syntax {
        file: String,
        message: String,
    },
    Invalid {
        file: String,
        key: String,
        value: String,
        allowed: String,
    },
    Override {
        arg: String,
        message: String,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { file, message } => write!(f, "{file}: cannot read: {message}"),
            ConfigError::Syntax { file, message } => {
                write!(f, "{file}: {}", message.trim_end())
            }
            ConfigError::Invalid {
                file,
                key,
                value,
                allowed,
            } => {
                write!(f, "{file}: {key} = {value} is not allowed: {allowed}")
            }
            ConfigError::Override { arg, message } => write!(f, "--set {arg}: {message}"),
        }
    }
}

impl std::error::Error for ConfigError {}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    model: Option<String>,
    modal: Option<RawModal>,
    link: Option<Vec<RawLink>>,
    joint: Option<Vec<RawJoint>>,
    payload: Option<RawPayload>,
    damping: Option<RawDamping>,
    excitation: Option<RawExcitation>,
    simulation: Option<RawSimulation>,
    #[serde(rename = "move")]
    moves: Option<Vec<RawMove>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMove {
    joint: Option<i64>,
    from: Option<f64>,
    to: Option<f64>,
    start: Option<f64>,
    duration: Option<f64>,
    profile: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModal {
    pinned_free: Option<Vec<RawTerm>>,
    clamped_free: Option<Vec<RawTerm>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTerm {
    amplitude: f64,
    omega: f64,
    eta: f64,
}

/// Which model a scenario runs.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelKind {
    /// The finite element arm (default).
    Linear,
    /// The paper's Tables 1-2 as `A exp(-eta t) cos(omega t)` per mode.
    Modal {
        pinned_free: Vec<crate::paper_modal::ModalTerm>,
        clamped_free: Vec<crate::paper_modal::ModalTerm>,
    },
    /// The large-motion floating-frame model: joint servos and commanded moves.
    Nonlinear {
        options: crate::nonlinear::Options,
        moves: Vec<crate::nonlinear::Move>,
    },
}

/// Accepted values of `model`.
pub const MODEL_KINDS: [&str; 3] = ["linear", "nonlinear", "modal"];

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    length: Option<f64>,
    elements: Option<i64>,
    youngs_modulus: Option<f64>,
    density: Option<f64>,
    width: Option<f64>,
    thickness: Option<f64>,
    flexural_rigidity: Option<f64>,
    mass_per_length: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    gear_ratio: Option<f64>,
    motor_inertia: Option<f64>,
    gear_inertia: Option<f64>,
    hub_inertia: Option<f64>,
    motor_damping: Option<f64>,
    shaft_damping: Option<f64>,
    mass: Option<f64>,
    servo_kp: Option<f64>,
    servo_kd: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPayload {
    enabled: Option<bool>,
    mass: Option<f64>,
    inertia: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDamping {
    enabled: Option<bool>,
    ratio: Option<f64>,
    rayleigh_alpha: Option<f64>,
    rayleigh_beta: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExcitation {
    kind: Option<String>,
    amplitude: Option<f64>,
    joint: Option<i64>,
    torque: Option<f64>,
    duration: Option<f64>,
    joint_angles: Option<Vec<f64>>,
    joint_velocities: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSimulation {
    duration: Option<f64>,
    sample_interval: Option<f64>,
}

/// Documented defaults of every key (README "Scenario file").
pub mod defaults {
    pub const LENGTH: f64 = 0.5;
    pub const ELEMENTS: i64 = 8;
    pub const YOUNGS_MODULUS: f64 = 200e9;
    pub const DENSITY: f64 = 7850.0;
    pub const WIDTH: f64 = 0.02;
    pub const THICKNESS: f64 = 0.001;
    pub const DAMPING_RATIO: f64 = 0.01;
    pub const AMPLITUDE: f64 = 0.01;
    pub const PULSE_DURATION: f64 = 0.05;
    pub const DURATION: f64 = 10.0;
    pub const SAMPLE_INTERVAL: f64 = 0.001;
}

/// The excitation kinds accepted in `[excitation] kind`.
pub const EXCITATION_KINDS: [&str; 5] = [
    "tip-deflection",
    "torque-pulse",
    "torque-step",
    "initial-state",
    "none",
];

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub model: ModelKind,
    pub arm: Arm,
    pub excitation: Excitation,
    /// s.
    pub duration: f64,
    /// s.
    pub sample_interval: f64,
    /// Where it came from (file path or the built-in default).
    pub source: String,
}

impl Scenario {
    /// Samples in a run, including `t = 0`.
    pub fn samples(&self) -> usize {
        (self.duration / self.sample_interval).round() as usize + 1
    }

    /// The built-in default scenario.
    pub fn builtin() -> Scenario {
        Scenario::parse(DEFAULT_SCENARIO, DEFAULT_SOURCE, &[])
            .expect("the built-in default scenario is valid")
    }

    /// Reads `path` (or the built-in default when `None`) and applies the
    /// `--set KEY=VALUE` overrides.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Scenario, ConfigError> {
        match path {
            None => Scenario::parse(DEFAULT_SCENARIO, DEFAULT_SOURCE, overrides),
            Some(p) => {
                let file = p.display().to_string();
                let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                    file: file.clone(),
                    message: e.to_string(),
                })?;
                Scenario::parse(&text, &file, overrides)
            }
        }
    }

    /// Parses scenario text; `source` names it in errors.
    pub fn parse(text: &str, source: &str, overrides: &[String]) -> Result<Scenario, ConfigError> {
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
            file: source.to_string(),
            message: e.to_string(),
        })?;
        for o in overrides {
            apply_override(&mut table, o)?;
        }
        let src = if overrides.is_empty() {
            source.to_string()
        } else {
            format!("{source} (with --set {})", overrides.join(", --set "))
        };
        let raw: RawScenario = RawScenario::deserialize(table).map_err(|e| ConfigError::Syntax {
            file: src.clone(),
            message: e.to_string(),
        })?;
        Scenario::from_raw(raw, &src)
    }

    fn from_raw(raw: RawScenario, file: &str) -> Result<Scenario, ConfigError> {
        let v = Validator { file };
        let raw_links = raw.link.unwrap_or_else(|| vec![RawLink::default()]);
        if raw_links.is_empty() || raw_links.len() > crate::model::arm::MAX_LINKS {
            return Err(v.invalid(
                "link",
                format!("{} links", raw_links.len()),
                "1 to 3 [[link]] tables",
            ));
        }
        let mut links = Vec::new();
        for (i, l) in raw_links.iter().enumerate() {
            let key = |k: &str| format!("link[{}].{k}", i + 1);
            let length = v.positive(&key("length"), l.length.unwrap_or(defaults::LENGTH))?;
            let elements = l.elements.unwrap_or(defaults::ELEMENTS);
            if !(1..=crate::model::arm::MAX_ELEMENTS as i64).contains(&elements) {
                return Err(v.invalid(&key("elements"), elements.to_string(), "an integer from 1 to 200"));
            }
            let e = v.positive(
                &key("youngs_modulus"),
                l.youngs_modulus.unwrap_or(defaults::YOUNGS_MODULUS),
            )?;
            let rho = v.positive(&key("density"), l.density.unwrap_or(defaults::DENSITY))?;
            let b = v.positive(&key("width"), l.width.unwrap_or(defaults::WIDTH))?;
            let t = v.positive(&key("thickness"), l.thickness.unwrap_or(defaults::THICKNESS))?;
            let rect = Section::rectangular(e, rho, b, t);
            let section = Section {
                flexural_rigidity: match l.flexural_rigidity {
                    Some(x) => v.positive(&key("flexural_rigidity"), x)?,
                    None => rect.flexural_rigidity,
                },
                mass_per_length: match l.mass_per_length {
                    Some(x) => v.positive(&key("mass_per_length"), x)?,
                    None => rect.mass_per_length,
                },
            };
            links.push(Link {
                length,
                elements: elements as usize,
                section,
            });
        }
        let raw_joints = match raw.joint {
            None => (0..links.len()).map(|_| RawJoint::default()).collect(),
            Some(j) => j,
        };
        if raw_joints.len() != links.len() {
            return Err(v.invalid(
                "joint",
                format!("{} [[joint]] tables", raw_joints.len()),
                &format!("one [[joint]] per [[link]] ({} here)", links.len()),
            ));
        }
        let mut joints = Vec::new();
        let d = Joint::default();
        for (i, j) in raw_joints.iter().enumerate() {
            let key = |k: &str| format!("joint[{}].{k}", i + 1);
            joints.push(Joint {
                gear_ratio: v.positive(&key("gear_ratio"), j.gear_ratio.unwrap_or(d.gear_ratio))?,
                motor_inertia: v
                    .non_negative(&key("motor_inertia"), j.motor_inertia.unwrap_or(d.motor_inertia))?,
                gear_inertia: v
                    .non_negative(&key("gear_inertia"), j.gear_inertia.unwrap_or(d.gear_inertia))?,
                hub_inertia: v.non_negative(&key("hub_inertia"), j.hub_inertia.unwrap_or(d.hub_inertia))?,
                motor_damping: v
                    .non_negative(&key("motor_damping"), j.motor_damping.unwrap_or(d.motor_damping))?,
                shaft_damping: v
                    .non_negative(&key("shaft_damping"), j.shaft_damping.unwrap_or(d.shaft_damping))?,
                mass: v.non_negative(&key("mass"), j.mass.unwrap_or(d.mass))?,
            });
        }
        let p = raw.payload.unwrap_or_default();
        let payload = Payload {
            enabled: p.enabled.unwrap_or(true),
            mass: v.non_negative("payload.mass", p.mass.unwrap_or(0.0))?,
            inertia: v.non_negative("payload.inertia", p.inertia.unwrap_or(0.0))?,
        };
        let dm = raw.damping.unwrap_or_default();
        let structural = match (dm.ratio, dm.rayleigh_alpha, dm.rayleigh_beta) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(v.invalid(
                    "damping",
                    "ratio and rayleigh_alpha/rayleigh_beta".into(),
                    "either ratio or the Rayleigh coefficients, not both",
                ))
            }
            (_, None, None) => {
                let z = dm.ratio.unwrap_or(defaults::DAMPING_RATIO);
                if !(z.is_finite() && (0.0..1.0).contains(&z)) {
                    return Err(v.invalid("damping.ratio", fmt_f(z), "0 <= ratio < 1"));
                }
                Structural::ModalRatio(z)
            }
            (None, a, b) => Structural::Rayleigh {
                alpha: v.non_negative("damping.rayleigh_alpha", a.unwrap_or(0.0))?,
                beta: v.non_negative("damping.rayleigh_beta", b.unwrap_or(0.0))?,
            },
        };
        let damping = Damping {
            enabled: dm.enabled.unwrap_or(true),
            structural,
        };

        let ex = raw.excitation.unwrap_or_default();
        let kind = ex.kind.unwrap_or_else(|| "tip-deflection".into());
        let joint = ex.joint.unwrap_or(1);
        if joint < 1 || joint as usize > links.len() {
            return Err(v.invalid(
                "excitation.joint",
                joint.to_string(),
                &format!("a joint number from 1 to {}", links.len()),
            ));
        }
        let joint = joint as usize - 1;
        let torque = v.finite("excitation.torque", ex.torque.unwrap_or(0.0))?;
        let excitation = match kind.as_str() {
            "tip-deflection" => Excitation::TipDeflection {
                amplitude: v.finite(
                    "excitation.amplitude",
                    ex.amplitude.unwrap_or(defaults::AMPLITUDE),
                )?,
            },
            "torque-pulse" => Excitation::TorquePulse {
                joint,
                torque,
                duration: v.positive(
                    "excitation.duration",
                    ex.duration.unwrap_or(defaults::PULSE_DURATION),
                )?,
            },
            "torque-step" => Excitation::TorqueStep { joint, torque },
            "initial-state" => {
                let k = links.len();
                let pick = |key: &str, values: Option<Vec<f64>>| -> Result<[f64; 3], ConfigError> {
                    let values = values.unwrap_or_else(|| vec![0.0; k]);
                    if values.len() != k {
                        return Err(v.invalid(
                            &format!("excitation.{key}"),
                            format!("{} values", values.len()),
                            &format!("one value per joint ({k} here)"),
                        ));
                    }
                    let mut out = [0.0; 3];
                    for (i, x) in values.iter().enumerate() {
                        out[i] = v.finite(&format!("excitation.{key}[{}]", i + 1), *x)?;
                    }
                    Ok(out)
                };
                Excitation::InitialState {
                    angles: pick("joint_angles", ex.joint_angles)?,
                    velocities: pick("joint_velocities", ex.joint_velocities)?,
                }
            }
            "none" => Excitation::None,
            other => {
                return Err(v.invalid(
                    "excitation.kind",
                    format!("\"{other}\""),
                    &format!("one of {}", EXCITATION_KINDS.join(", ")),
                ))
            }
        };
        let sim = raw.simulation.unwrap_or_default();
        let duration = v.positive("simulation.duration", sim.duration.unwrap_or(defaults::DURATION))?;
        let dt = v.positive(
            "simulation.sample_interval",
            sim.sample_interval.unwrap_or(defaults::SAMPLE_INTERVAL),
        )?;
        if dt > duration {
            return Err(v.invalid(
                "simulation.sample_interval",
                fmt_f(dt),
                "at most simulation.duration",
            ));
        }
        if duration / dt > MAX_SAMPLES {
            return Err(v.invalid(
                "simulation.duration",
                fmt_f(duration),
                &format!("at most {MAX_SAMPLES:e} samples (duration / sample_interval)"),
            ));
        }
        let arm = Arm::new(links, joints, payload, damping)
            .map_err(|e| v.invalid("arm", String::new(), &e.to_string()))?;
        let kind = raw.model.as_deref().unwrap_or("linear");
        let servo_keys = raw_joints
            .iter()
            .any(|j| j.servo_kp.is_some() || j.servo_kd.is_some());
        if kind != "nonlinear" {
            if raw.moves.is_some() {
                return Err(v.invalid(
                    "move",
                    "[[move]] tables".into(),
                    "only with model = \"nonlinear\"",
                ));
            }
            if servo_keys {
                return Err(v.invalid(
                    "joint.servo_kp",
                    "servo gains".into(),
                    "only with model = \"nonlinear\"",
                ));
            }
            if matches!(excitation, Excitation::InitialState { .. }) {
                return Err(v.invalid(
                    "excitation.kind",
                    "\"initial-state\"".into(),
                    "only with model = \"nonlinear\"",
                ));
            }
        }
        let model = match kind {
            "nonlinear" => {
                let mut servo = Vec::new();
                for (i, j) in raw_joints.iter().enumerate() {
                    let key = |k: &str| format!("joint[{}].{k}", i + 1);
                    servo.push(crate::nonlinear::Servo {
                        kp: v.non_negative(&key("servo_kp"), j.servo_kp.unwrap_or(0.0))?,
                        kd: v.non_negative(&key("servo_kd"), j.servo_kd.unwrap_or(0.0))?,
                    });
                }
                let moves = parse_moves(&v, raw.moves.unwrap_or_default(), arm.joint_count())?;
                crate::nonlinear::Command::for_excitation(arm.joint_count(), &excitation, &moves).map_err(
                    |e| match e {
                        ModelError::Move {
                            index,
                            key,
                            value,
                            allowed,
                        } => v.invalid(&format!("move[{index}].{key}"), fmt_f(value), allowed),
                        other => v.invalid("move", String::new(), &other.to_string()),
                    },
                )?;
                ModelKind::Nonlinear {
                    options: crate::nonlinear::Options {
                        servo,
                        stiffening: true,
                    },
                    moves,
                }
            }
            "linear" => {
                if raw.modal.is_some() {
                    return Err(v.invalid("modal", "a [modal] table".into(), "only with model = \"modal\""));
                }
                ModelKind::Linear
            }
            "modal" => {
                let m = raw.modal.unwrap_or_default();
                let pinned_free = modal_table(&v, "pinned_free", m.pinned_free)?;
                let clamped_free = modal_table(&v, "clamped_free", m.clamped_free)?;
                if pinned_free.len() != clamped_free.len() {
                    return Err(v.invalid(
                        "modal.clamped_free",
                        format!("{} rows", clamped_free.len()),
                        "as many rows as modal.pinned_free",
                    ));
                }
                ModelKind::Modal {
                    pinned_free,
                    clamped_free,
                }
            }
            other => {
                return Err(v.invalid(
                    "model",
                    format!("\"{other}\""),
                    &format!("one of {}", MODEL_KINDS.join(", ")),
                ))
            }
        };
        Ok(Scenario {
            model,
            name: raw.name.unwrap_or_else(|| "unnamed scenario".into()),
            arm,
            excitation,
            duration,
            sample_interval: dt,
            source: file.to_string(),
        })
    }
}

fn parse_moves(
    v: &Validator,
    raw: Vec<RawMove>,
    joints: usize,
) -> Result<Vec<crate::nonlinear::Move>, ConfigError> {
    use crate::nonlinear::{motion::PROFILES, Move, Profile};
    let mut out = Vec::new();
    for (i, m) in raw.into_iter().enumerate() {
        let key = |k: &str| format!("move[{}].{k}", i + 1);
        let joint = m.joint.unwrap_or(1);
        if joint < 1 || joint as usize > joints {
            return Err(v.invalid(
                &key("joint"),
                joint.to_string(),
                &format!("a joint number from 1 to {joints}"),
            ));
        }
        let profile = match m.profile.as_deref().unwrap_or("cycloidal") {
            "cycloidal" => Profile::Cycloidal,
            "quintic" => Profile::Quintic,
            other => {
                return Err(v.invalid(
                    &key("profile"),
                    format!("\"{other}\""),
                    &format!("one of {}", PROFILES.join(", ")),
                ))
            }
        };
        let duration = m
            .duration
            .ok_or_else(|| v.invalid(&key("duration"), "missing".into(), "a time > 0 s"))?;
        out.push(Move {
            joint: joint as usize - 1,
            from: v.finite(&key("from"), m.from.unwrap_or(0.0))?,
            to: v.finite(
                &key("to"),
                m.to.ok_or_else(|| v.invalid(&key("to"), "missing".into(), "an angle in rad"))?,
            )?,
            start: v.non_negative(&key("start"), m.start.unwrap_or(0.0))?,
            duration: v.positive(&key("duration"), duration)?,
            profile,
        });
    }
    Ok(out)
}

fn modal_table(
    v: &Validator,
    key: &str,
    rows: Option<Vec<RawTerm>>,
) -> Result<Vec<crate::paper_modal::ModalTerm>, ConfigError> {
    let rows = rows.ok_or_else(|| {
        v.invalid(
            &format!("modal.{key}"),
            "missing".into(),
            "1 to 3 {amplitude, omega, eta} rows",
        )
    })?;
    if rows.is_empty() || rows.len() > 3 {
        return Err(v.invalid(
            &format!("modal.{key}"),
            format!("{} rows", rows.len()),
            "1 to 3 rows",
        ));
    }
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let k = |f: &str| format!("modal.{key}[{}].{f}", i + 1);
            Ok(crate::paper_modal::ModalTerm {
                amplitude: v.finite(&k("amplitude"), r.amplitude)?,
                omega: v.positive(&k("omega"), r.omega)?,
                eta: v.non_negative(&k("eta"), r.eta)?,
            })
        })
        .collect()
}

fn fmt_f(x: f64) -> String {
    format!("{x}")
}

struct Validator<'a> {
    file: &'a str,
}

impl Validator<'_> {
    fn invalid(&self, key: &str, value: String, allowed: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value,
            allowed: allowed.to_string(),
        }
    }

    fn finite(&self, key: &str, x: f64) -> Result<f64, ConfigError> {
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.invalid(key, fmt_f(x), "a finite number"))
        }
    }

    fn positive(&self, key: &str, x: f64) -> Result<f64, ConfigError> {
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(key, fmt_f(x), "a finite number > 0"))
        }
    }

    fn non_negative(&self, key: &str, x: f64) -> Result<f64, ConfigError> {
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(key, fmt_f(x), "a finite number >= 0"))
        }
    }
}

/// Applies `KEY=VALUE` to the TOML table. `KEY` is a dotted path; array
/// tables take a 1-based index (`link.2.length`). `VALUE` is a TOML value
/// (`0.1`, `true`, `"torque-pulse"`); a bare word is taken as a string.
pub fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError::Override {
        arg: arg.to_string(),
        message,
    };
    let (key, value) = arg
        .split_once('=')
        .ok_or_else(|| err("expected KEY=VALUE, e.g. payload.mass=0.1".into()))?;
    let key = key.trim();
    let value_text = value.trim();
    let value: toml::Value = match format!("v = {value_text}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) => toml::Value::String(value_text.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err(format!("`{key}` is not a dotted key path")));
    }
    let mut current = table;
    let mut i = 0;
    while i < parts.len() - 1 {
        let part = parts[i];
        let is_index = parts.get(i + 1).is_some_and(|p| p.parse::<usize>().is_ok());
        if is_index {
            let index: usize = parts[i + 1].parse().expect("checked");
            let arr = current
                .get_mut(part)
                .and_then(|v| v.as_array_mut())
                .ok_or_else(|| err(format!("there is no [[{part}]] array to index")))?;
            let len = arr.len();
            if index == 0 || index > len {
                return Err(err(format!("{part} index {index} out of range 1..={len}")));
            }
            let entry = arr[index - 1]
                .as_table_mut()
                .ok_or_else(|| err(format!("{part}.{index} is not a table")))?;
            if i + 2 == parts.len() {
                return Err(err(format!("`{key}` names a whole table; name a key inside it")));
            }
            current = entry;
            i += 2;
        } else {
            let entry = current
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            current = entry
                .as_table_mut()
                .ok_or_else(|| err(format!("`{part}` is not a table")))?;
            i += 1;
        }
    }
    current.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}
