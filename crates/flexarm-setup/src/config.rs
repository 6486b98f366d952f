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
use crate::model::arm::{bounds, Bound, MAX_ELEMENTS, MAX_LINKS};
use crate::model::{Arm, Damping, Joint, Link, Payload, Section, Structural};
use crate::scenario::ModelKind;
pub use crate::scenario::{defaults, Scenario, Solver, MAX_SAMPLES};
use crate::sim::Excitation;

/// The built-in default scenario (`configs/default.toml`).
pub const DEFAULT_SCENARIO: &str = include_str!("../../../configs/default.toml");
pub const DEFAULT_SOURCE: &str = "<built-in default scenario>";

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
    solver: Option<RawSolver>,
    control: Option<RawControl>,
    input: Option<Vec<RawInput>>,
    shaper: Option<RawShaper>,
    #[serde(rename = "move")]
    moves: Option<Vec<RawMove>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawControl {
    kind: Option<String>,
    rate_hz: Option<f64>,
    torque_limit: Option<f64>,
    slew_limit: Option<f64>,
    seed: Option<i64>,
    max_frequency_hz: Option<f64>,
    q_angle: Option<f64>,
    q_rate: Option<f64>,
    q_modes: Option<f64>,
    r: Option<f64>,
    torque_noise: Option<f64>,
    command: Option<Vec<String>>,
    timeout: Option<f64>,
    strain_gain: Option<f64>,
    strain_rate_gain: Option<f64>,
    sensor: Option<Vec<RawSensor>>,
    motor: Option<RawMotor>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotor {
    resistance: Option<f64>,
    torque_constant: Option<f64>,
    back_emf: Option<f64>,
    voltage_limit: Option<f64>,
}

/// `[control.motor]`, checked: armature resistance (ohm), torque constant
/// (N m/A), back-EMF constant (V s/rad), voltage limit (V).
#[derive(Debug, Clone, Copy)]
struct MotorSpec {
    resistance: f64,
    torque_constant: f64,
    back_emf: f64,
    voltage_limit: f64,
}

impl MotorSpec {
    /// The back-EMF's viscous damping on the motor side, `k_t k_e / R`,
    /// N m s/rad (reflected by `N^2` to the joint, as `motor_damping`).
    fn damping(&self) -> f64 {
        self.torque_constant * self.back_emf / self.resistance
    }
}

/// A limit (torque, slew, voltage): a number > 0, infinite where not given.
fn limit(v: &Validator, key: &str, x: Option<f64>) -> Result<f64, ConfigError> {
    match x {
        None => Ok(f64::INFINITY),
        Some(x) if x > 0.0 && !x.is_nan() => Ok(x),
        Some(x) => Err(v.invalid(key, fmt_f(x), "a number > 0 (inf or leaving it out: no limit)")),
    }
}

/// Whether `ratio` (of two rates) is a whole number >= 1, to round-off.
fn whole_ratio(ratio: f64) -> bool {
    ratio.is_finite() && ratio >= 1.0 - 1e-9 && (ratio - ratio.round()).abs() <= 1e-9 * ratio
}

/// `[control.motor]` where a controller is in the loop (`None` without
/// one, or without the table).
fn motor(v: &Validator, c: Option<&RawControl>) -> Result<Option<MotorSpec>, ConfigError> {
    let Some(c) = c else { return Ok(None) };
    let Some(m) = &c.motor else { return Ok(None) };
    if c.kind.as_deref().unwrap_or("none") == "none" {
        return Ok(None);
    }
    let required = |key: &str, x: Option<f64>| -> Result<f64, ConfigError> {
        match x {
            Some(x) => v.check(key, x, Bound::Positive),
            None => Err(v.invalid(key, "(missing)".into(), "a number > 0 (the motor needs it)")),
        }
    };
    let resistance = required("control.motor.resistance", m.resistance)?;
    let torque_constant = required("control.motor.torque_constant", m.torque_constant)?;
    let back_emf = match m.back_emf {
        // In SI units the two constants are one.
        None => torque_constant,
        Some(x) => v.check("control.motor.back_emf", x, Bound::NonNegative)?,
    };
    let voltage_limit = limit(v, "control.motor.voltage_limit", m.voltage_limit)?;
    Ok(Some(MotorSpec {
        resistance,
        torque_constant,
        back_emf,
        voltage_limit,
    }))
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensor {
    kind: Option<String>,
    joint: Option<i64>,
    noise: Option<f64>,
    counts: Option<i64>,
    resolution: Option<f64>,
    delay: Option<i64>,
    rate_hz: Option<f64>,
    position: Option<f64>,
    thickness: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    kind: Option<String>,
    joint: Option<i64>,
    amplitude: Option<f64>,
    start: Option<f64>,
    stop: Option<f64>,
    frequency_hz: Option<f64>,
    phase: Option<f64>,
    f0_hz: Option<f64>,
    f1_hz: Option<f64>,
    sweep_time: Option<f64>,
    bit_time: Option<f64>,
    order: Option<i64>,
    file: Option<String>,
    signal: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShaper {
    kind: Option<String>,
    modes: Option<i64>,
    tolerance: Option<f64>,
}

/// Accepted values of `[shaper] kind`.
pub const SHAPER_KINDS: [&str; 4] = ["none", "zv", "zvd", "ei"];

/// `[shaper]`: input shaping of the commanded moves.
fn shaping(
    v: &Validator,
    raw: Option<RawShaper>,
    moves: &[crate::nonlinear::Move],
    model: &ModelKind,
) -> Result<Option<crate::scenario::Shaping>, ConfigError> {
    use crate::control::shaper::{Kind, DEFAULT_EI_TOLERANCE};
    let Some(r) = raw else {
        return Ok(None);
    };
    let kind = match r.kind.as_deref().unwrap_or("zv") {
        "none" => return Ok(None),
        "zv" => Kind::Zv,
        "zvd" => Kind::Zvd,
        "ei" => Kind::Ei,
        other => {
            return Err(v.invalid(
                "shaper.kind",
                format!("\"{}\"", printable(other)),
                &format!("one of {}", SHAPER_KINDS.join(", ")),
            ))
        }
    };
    if moves.is_empty() || matches!(model, ModelKind::Modal { .. }) {
        return Err(v.invalid(
            "shaper.kind",
            format!("\"{}\"", kind.name()),
            "a shaper of commanded moves: the scenario needs [[move]] tables (model = \"linear\", its servo \
             condition, or \"nonlinear\")",
        ));
    }
    let modes = match r.modes.unwrap_or(1) {
        m @ 1..=20 => m as usize,
        m => {
            return Err(v.invalid(
                "shaper.modes",
                m.to_string(),
                "a whole number of modes from 1 to 20",
            ))
        }
    };
    let tolerance = r.tolerance.unwrap_or(DEFAULT_EI_TOLERANCE);
    if !(tolerance > 0.0 && tolerance < 1.0) {
        return Err(v.invalid(
            "shaper.tolerance",
            fmt_f(tolerance),
            "0 < V < 1 (the EI's residual at its design frequency)",
        ));
    }
    Ok(Some(crate::scenario::Shaping {
        kind,
        modes,
        tolerance,
    }))
}

/// Accepted values of `[[input]] kind`.
pub const INPUT_KINDS: [&str; 5] = ["step", "sine", "chirp", "prbs", "csv"];

/// What an input table's columns are (`[[input]] signal`, `kind = "csv"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Signal {
    /// Joint torques, N m, added to the joints (the default).
    #[default]
    Torque,
    /// The joint servos' commanded angles, rad: on the servo condition
    /// the torque `kp θc + kd θc'` they add (docs/physics.md §12).
    Command,
}

/// Accepted values of `[[input]] signal`.
pub const INPUT_SIGNALS: [&str; 2] = ["torque", "command"];

impl Signal {
    /// Its name in scenarios.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Torque => "torque",
            Signal::Command => "command",
        }
    }

    /// The input playing `values` (at `times`) on `joint` of `arm`.
    fn waveform(
        self,
        arm: &Arm,
        joint: usize,
        times: std::sync::Arc<[f64]>,
        values: Vec<f64>,
    ) -> crate::input::Waveform {
        use crate::input::Waveform;
        match self {
            Signal::Torque => Waveform::Table {
                times,
                values: values.into(),
            },
            Signal::Command => {
                let servo = arm.joints()[joint].servo;
                Waveform::CommandTable {
                    times,
                    angles: values.into(),
                    kp: servo.kp,
                    kd: servo.kd,
                }
            }
        }
    }
}

/// Accepted values of `[control] kind`.
pub const CONTROL_KINDS: [&str; 5] = ["none", "pd", "lqr", "lqg", "process"];

/// Accepted values of `[[control.sensor]] kind`.
pub const SENSOR_KINDS: [&str; 7] = [
    "encoder",
    "rate",
    "tip",
    "deflection",
    "accelerometer",
    "strain",
    "strain_rate",
];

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

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    max_frequency_hz: Option<f64>,
    spectral_radius: Option<f64>,
    frames_per_link: Option<i64>,
}

/// The excitation kinds accepted in `[excitation] kind`.
pub const EXCITATION_KINDS: [&str; 5] = [
    "tip-deflection",
    "torque-pulse",
    "torque-step",
    "initial-state",
    "none",
];

/// Largest scenario, settings or theme file read, bytes (16 MiB: a
/// scenario is a few kB; this bounds a mistaken `--config /dev/zero`).
pub const MAX_FILE_BYTES: u64 = 16 << 20;

/// Reads a text file of at most [`MAX_FILE_BYTES`]; the error is the
/// reason, for the caller to put after the file name.
pub fn read_text(path: &Path) -> Result<String, String> {
    // A named pipe blocks in open() until something writes to it: it is
    // opened on a thread of its own, and given up (said so) if nothing has
    // come after FIFO_WAIT. A pipe with a writer (`--config <(...)`) reads
    // as any file.
    #[cfg(unix)]
    if std::fs::metadata(path).is_ok_and(|m| std::os::unix::fs::FileTypeExt::is_fifo(&m.file_type())) {
        let (tx, rx) = std::sync::mpsc::channel();
        let p = path.to_path_buf();
        std::thread::spawn(move || {
            let _ = tx.send(std::fs::File::open(&p));
        });
        let file = match rx.recv_timeout(FIFO_WAIT) {
            Ok(f) => f.map_err(|e| e.to_string())?,
            Err(_) => {
                return Err(format!(
                "a named pipe that nothing wrote to within {} s (give a regular file, or write to the pipe)",
                FIFO_WAIT.as_secs()
            ))
            }
        };
        return read_bounded(file);
    }
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    read_bounded(file)
}

/// How long a named pipe given as a file may stay without a writer.
pub const FIFO_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

/// At most [`MAX_FILE_BYTES`] of `file`, as UTF-8 text.
fn read_bounded(file: std::fs::File) -> Result<String, String> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| e.to_string())?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(format!("larger than {} MiB", MAX_FILE_BYTES >> 20));
    }
    String::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())
}

/// A path as a message shows it: every control character escaped, the
/// newline and the tab too (a newline in a file name would otherwise start
/// a line of its own in a log: `wrote new\nline/...`).
pub fn shown_path(path: &Path) -> String {
    path.display()
        .to_string()
        .chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// `text` with its control characters (escape sequences, bells, ...)
/// written as escapes, so that nothing a scenario, a path or an argument
/// holds can drive the terminal it is shown on. Newlines and tabs stay.
pub fn printable(text: &str) -> std::borrow::Cow<'_, str> {
    let unsafe_char = |c: char| c.is_control() && c != '\n' && c != '\t';
    if !text.chars().any(unsafe_char) {
        return std::borrow::Cow::Borrowed(text);
    }
    std::borrow::Cow::Owned(
        text.chars()
            .map(|c| {
                if unsafe_char(c) {
                    c.escape_default().to_string()
                } else {
                    c.to_string()
                }
            })
            .collect(),
    )
}

/// The `--set` settings that give a scenario's arm the payload, damping and
/// servo gains of `arm`: what the dashboard's keys change, put in the form
/// every other edit takes, so that one path (the config's own checks and
/// messages) turns all of them into a scenario. Numbers are written in
/// Rust's shortest round-trip form: parsed back, they are the same `f64`.
pub fn arm_settings(arm: &Arm) -> Vec<String> {
    let num = |x: f64| format!("{x:?}");
    let p = arm.payload;
    let mut out = vec![
        format!("payload.enabled={}", p.enabled),
        format!("payload.mass={}", num(p.mass)),
        format!("payload.inertia={}", num(p.inertia)),
        format!("damping.enabled={}", arm.damping.enabled),
    ];
    match arm.damping.structural {
        Structural::ModalRatio(z) => out.push(format!("damping.ratio={}", num(z))),
        Structural::Rayleigh { alpha, beta } => {
            out.push(format!("damping.rayleigh_alpha={}", num(alpha)));
            out.push(format!("damping.rayleigh_beta={}", num(beta)));
        }
    }
    for (i, j) in arm.joints().iter().enumerate() {
        out.push(format!("joint.{}.servo_kp={}", i + 1, num(j.servo.kp)));
        out.push(format!("joint.{}.servo_kd={}", i + 1, num(j.servo.kd)));
    }
    out
}

/// The settings of [`arm_settings`] that take `from` to `to` (the ones
/// whose values differ).
pub fn arm_changes(from: &Arm, to: &Arm) -> Vec<String> {
    let before = arm_settings(from);
    arm_settings(to)
        .into_iter()
        .filter(|s| !before.contains(s))
        .collect()
}

/// The scenario text with `overrides` applied, as a TOML file to rerun
/// (`flexarm run --config FILE`): a header comment says where it came
/// from; the values are the file's with the overrides in place (the
/// file's own comments do not survive the round trip through TOML).
pub fn scenario_file(text: &str, source: &str, overrides: &[String]) -> Result<String, ConfigError> {
    // Checked first: what is written is a scenario that loads.
    parse(text, source, overrides)?;
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
        file: source.to_string(),
        message: e.message().to_string(),
    })?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    let body = toml::to_string(&table).map_err(|e| ConfigError::Override {
        arg: "(the scenario)".into(),
        message: e.to_string(),
    })?;
    let mut head = format!("# flexarm scenario, saved from {}\n", printable(source));
    if !overrides.is_empty() {
        head.push_str("# with:\n");
        for o in overrides {
            head.push_str("#   --set ");
            head.push_str(&printable(o));
            head.push('\n');
        }
    }
    Ok(format!("{head}\n{body}"))
}

/// The built-in default scenario.
pub fn builtin() -> Scenario {
    parse(DEFAULT_SCENARIO, DEFAULT_SOURCE, &[]).expect("the built-in default scenario is valid")
}

/// `(text, source)` of a scenario file (the built-in default when `None`),
/// `source` naming it in messages.
pub fn read_scenario(path: Option<&Path>) -> Result<(String, String), ConfigError> {
    let Some(p) = path else {
        return Ok((DEFAULT_SCENARIO.to_string(), DEFAULT_SOURCE.to_string()));
    };
    let file = printable(&p.display().to_string()).into_owned();
    let text = read_text(p).map_err(|message| ConfigError::Read {
        file: file.clone(),
        message,
    })?;
    Ok((text, file))
}

/// Reads `path` (or the built-in default when `None`) and applies the
/// `--set KEY=VALUE` overrides.
pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Scenario, ConfigError> {
    let (text, source) = read_scenario(path)?;
    parse(&text, &source, overrides)
}

/// Parses scenario text; `source` names it in errors.
pub fn parse(text: &str, source: &str, overrides: &[String]) -> Result<Scenario, ConfigError> {
    let values = text.bytes().filter(|b| *b == b',').count();
    if values > MAX_VALUES {
        return Err(ConfigError::Syntax {
            file: source.to_string(),
            message: format!(
                "{values} array elements or table entries (commas); a scenario holds at most {MAX_VALUES} \
                 (put long tables in a CSV input file)"
            ),
        });
    }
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
    let src = printable(&src).into_owned();
    let raw: RawScenario = RawScenario::deserialize(table).map_err(|e| ConfigError::Syntax {
        file: src.clone(),
        message: e.to_string(),
    })?;
    // Files a scenario names (an input's CSV) are found beside it.
    let path = Path::new(source);
    let base = match path.parent() {
        Some(dir) if path.is_file() => dir,
        _ => Path::new(""),
    };
    from_raw(raw, &src, base)
}

/// Checks every table and builds the core's scenario.
fn from_raw(raw: RawScenario, file: &str, base: &Path) -> Result<Scenario, ConfigError> {
    let v = Validator { file };
    // A strain gauge's default distance from the neutral axis: half the
    // link's thickness, where the link is given by its dimensions.
    let thicknesses: Vec<Option<f64>> = match &raw.link {
        None => vec![Some(defaults::THICKNESS)],
        Some(ls) => ls
            .iter()
            .map(|l| match (l.thickness, l.flexural_rigidity) {
                (Some(t), _) => Some(t),
                (None, None) => Some(defaults::THICKNESS),
                (None, Some(_)) => None,
            })
            .collect(),
    };
    let links = links(&v, raw.link)?;
    let raw_joints = raw
        .joint
        .unwrap_or_else(|| (0..links.len()).map(|_| RawJoint::default()).collect());
    let mut joints = joints(&v, &raw_joints, links.len())?;
    // A voltage-driven motor's back-EMF is viscous damping of its joint.
    let motor = motor(&v, raw.control.as_ref())?;
    if let Some(m) = &motor {
        for j in &mut joints {
            j.motor_damping += m.damping();
        }
    }
    let payload = payload(&v, &raw.payload.unwrap_or_default())?;
    let damping = damping(&v, &raw.damping.unwrap_or_default())?;
    let excitation = excitation(&v, raw.excitation.unwrap_or_default(), links.len())?;
    let (duration, sample_interval) = simulation(&v, &raw.simulation.unwrap_or_default())?;
    let solver = solver(&v, &raw.solver.unwrap_or_default())?;
    let arm = Arm::new(links, joints, payload, damping)
        .map_err(|e| v.invalid("arm", String::new(), &e.to_string()))?;
    // More floating frames than a link's elements: a configuration error
    // (status 2), said here by key, not when the model is built.
    if let Some(f) = solver.frames_per_link {
        if let Some((i, l)) = arm.links().iter().enumerate().find(|(_, l)| l.elements < f) {
            return Err(v.invalid(
                "solver.frames_per_link",
                f.to_string(),
                &format!(
                    "at most each link's elements: link {} has {} (give it more, link.{}.elements, or fewer frames)",
                    i + 1,
                    l.elements,
                    i + 1
                ),
            ));
        }
    }
    let (model, moves) = model(&v, raw.model.as_deref(), raw.modal, raw.moves, &excitation, &arm)?;
    let shaping = shaping(&v, raw.shaper, &moves, &model)?;
    let control = control(&v, raw.control, &arm, &thicknesses, sample_interval, base, motor)?;
    // The nonlinear model runs every law: a user controller beside its
    // joints' continuous servos; the discrete PD, LQR and LQG in their
    // place (the PD takes their servo_kp/servo_kd; LQR and LQG are
    // designed on the linearisation at the straight pose, whose joints are
    // free), so the model's servos are zeroed, and no moves (the servos
    // follow them; the laws hold the joints at 0). The modal tables run
    // none.
    let mut arm = arm;
    if let Some(c) = &control {
        use crate::control::closed::Law;
        use crate::scenario::ModelKind;
        let ok = match (&model, &c.law) {
            (ModelKind::Linear, _) | (ModelKind::Nonlinear { .. }, Law::External(_)) => true,
            (ModelKind::Nonlinear { .. }, _) => {
                if !moves.is_empty() {
                    return Err(v.invalid(
                        "move",
                        format!("{} move(s)", moves.len()),
                        &format!(
                            "none with control.kind = \"{}\" on the nonlinear model (its law holds the joints at 0 in place of the servos that follow moves)",
                            c.law.name()
                        ),
                    ));
                }
                arm = arm
                    .with_servo(|_| crate::model::Servo::default())
                    .map_err(|e| v.invalid("arm", String::new(), &e.to_string()))?;
                true
            }
            _ => false,
        };
        if !ok {
            return Err(v.invalid(
                "control.kind",
                format!("\"{}\"", c.law.name()),
                "\"none\" with the modal tables",
            ));
        }
    }
    let inputs = inputs(
        &v,
        raw.input.unwrap_or_default(),
        &arm,
        sample_interval,
        duration,
        base,
    )?;
    if !inputs.is_empty() && matches!(model, crate::scenario::ModelKind::Modal { .. }) {
        return Err(v.invalid(
            "input[1].kind",
            format!("\"{}\"", inputs[0].waveform.name()),
            "an input only with model = \"linear\" or \"nonlinear\": the paper's modal tables take no input",
        ));
    }
    Ok(Scenario {
        control,
        inputs,
        moves,
        shaping,
        model,
        name: raw
            .name
            .map_or_else(|| "unnamed scenario".into(), |n| printable(&n).into_owned()),
        arm,
        excitation,
        duration,
        sample_interval,
        solver,
        source: file.to_string(),
    })
}

/// `[[input]]`: input torques. A `csv` input reads `file` (beside the
/// scenario file when relative): a header row, then rows of a time (s)
/// and one torque per joint (N m), times increasing, up to the run's
/// duration at least.
fn inputs(
    v: &Validator,
    raw: Vec<RawInput>,
    arm: &Arm,
    dt: f64,
    duration: f64,
    base: &Path,
) -> Result<Vec<crate::input::Input>, ConfigError> {
    use crate::input::{Input, Waveform, PRBS_ORDERS};
    let joints = arm.links().len();
    let mut out = Vec::new();
    for (i, r) in raw.into_iter().enumerate() {
        let key = |k: &str| format!("input[{}].{k}", i + 1);
        let kind = r.kind.clone().unwrap_or_default();
        let start = v.check(&key("start"), r.start.unwrap_or(0.0), Bound::NonNegative)?;
        let stop = match r.stop {
            None => f64::INFINITY,
            Some(s) if s.is_finite() && s >= start => s,
            Some(s) => {
                return Err(v.invalid(&key("stop"), fmt_f(s), &format!("a time >= start ({start} s)")))
            }
        };
        let joint = || -> Result<usize, ConfigError> {
            match r.joint {
                Some(j) if j >= 1 && j as usize <= joints => Ok(j as usize - 1),
                Some(j) => Err(v.invalid(
                    &key("joint"),
                    j.to_string(),
                    &format!("a joint number from 1 to {joints}"),
                )),
                None => Err(v.invalid(
                    &key("joint"),
                    "(missing)".into(),
                    &format!("a joint number from 1 to {joints}"),
                )),
            }
        };
        let amplitude = || v.check(&key("amplitude"), r.amplitude.unwrap_or(0.0), bounds::TORQUE);
        let nyquist = 0.5 / dt;
        let frequency = |k: &str, f: Option<f64>| -> Result<f64, ConfigError> {
            let allowed = format!(
                "a frequency from 0 to below {nyquist} Hz, the Nyquist frequency of simulation.sample_interval (higher would alias)"
            );
            match f {
                Some(f) if f.is_finite() && (0.0..nyquist).contains(&f) => Ok(f),
                Some(f) => Err(v.invalid(&key(k), fmt_f(f), &allowed)),
                None => Err(v.invalid(&key(k), "(missing)".into(), &allowed)),
            }
        };
        let unused = |names: &[(&str, bool)]| -> Result<(), ConfigError> {
            match names.iter().find(|(_, given)| *given) {
                Some((name, _)) => Err(v.invalid(
                    &key(name),
                    "(given)".into(),
                    &format!("not a key of a {kind} input"),
                )),
                None => Ok(()),
            }
        };
        let one = |waveform: Waveform| -> Result<Input, ConfigError> {
            Ok(Input {
                joint: joint()?,
                start,
                stop,
                waveform,
            })
        };
        let signal = match r.signal.as_deref() {
            None | Some("torque") => Signal::Torque,
            Some("command") if kind == "csv" => Signal::Command,
            Some("command") => {
                return Err(v.invalid(
                    &key("signal"),
                    "\"command\"".into(),
                    "\"torque\" for a generated input: a commanded angle comes from a table (kind = \"csv\") or a [[move]]",
                ))
            }
            Some(other) => {
                return Err(v.invalid(
                    &key("signal"),
                    format!("{other:?}"),
                    &format!("one of {}", INPUT_SIGNALS.join(", ")),
                ))
            }
        };
        match kind.as_str() {
            "step" => {
                unused(&[
                    ("frequency_hz", r.frequency_hz.is_some()),
                    ("file", r.file.is_some()),
                ])?;
                out.push(one(Waveform::Step {
                    amplitude: amplitude()?,
                })?);
            }
            "sine" => {
                unused(&[("f0_hz", r.f0_hz.is_some()), ("file", r.file.is_some())])?;
                out.push(one(Waveform::Sine {
                    amplitude: amplitude()?,
                    frequency_hz: frequency("frequency_hz", r.frequency_hz)?,
                    phase: v.check(&key("phase"), r.phase.unwrap_or(0.0), Bound::Finite)?,
                })?);
            }
            "chirp" => {
                unused(&[
                    ("frequency_hz", r.frequency_hz.is_some()),
                    ("file", r.file.is_some()),
                ])?;
                let rest = (duration - start).max(dt);
                out.push(one(Waveform::Chirp {
                    amplitude: amplitude()?,
                    f0_hz: frequency("f0_hz", r.f0_hz)?,
                    f1_hz: frequency("f1_hz", r.f1_hz)?,
                    duration: v.check(&key("sweep_time"), r.sweep_time.unwrap_or(rest), bounds::SPAN)?,
                })?);
            }
            "prbs" => {
                unused(&[
                    ("frequency_hz", r.frequency_hz.is_some()),
                    ("file", r.file.is_some()),
                ])?;
                let order = match r.order.unwrap_or(10) {
                    o if (*PRBS_ORDERS.start() as i64..=*PRBS_ORDERS.end() as i64).contains(&o) => o as u32,
                    o => {
                        return Err(v.invalid(
                            &key("order"),
                            o.to_string(),
                            &format!(
                                "a whole number from {} to {}",
                                PRBS_ORDERS.start(),
                                PRBS_ORDERS.end()
                            ),
                        ))
                    }
                };
                let bit_time = match r.bit_time {
                    Some(b) if b.is_finite() && b >= dt * (1.0 - 1e-9) && b <= 1e6 => b,
                    b => {
                        return Err(v.invalid(
                            &key("bit_time"),
                            b.map_or_else(|| "(missing)".into(), fmt_f),
                            &format!("a time from the sample interval ({dt} s) to 1e6 s"),
                        ))
                    }
                };
                out.push(one(Waveform::Prbs {
                    amplitude: amplitude()?,
                    bit_time,
                    order,
                })?);
            }
            "csv" => {
                unused(&[
                    ("joint", r.joint.is_some()),
                    ("amplitude", r.amplitude.is_some()),
                    ("frequency_hz", r.frequency_hz.is_some()),
                ])?;
                let Some(file) = r.file.as_deref() else {
                    return Err(v.invalid(&key("file"), "(missing)".into(), "the path of a CSV file"));
                };
                let path = base.join(file);
                let (times, columns) = read_input_csv(&path, joints, signal)
                    .map_err(|why| v.invalid(&key("file"), format!("{file:?}"), &why))?;
                let last = times[times.len() - 1];
                if start + last < duration * (1.0 - 1e-9) {
                    return Err(v.invalid(
                        &key("file"),
                        format!("{file:?}"),
                        &format!(
                            "a table up to the run's end: it ends at {last} s (from start = {start} s), the run lasts simulation.duration = {duration} s"
                        ),
                    ));
                }
                let times: std::sync::Arc<[f64]> = times.into();
                for (j, values) in columns.into_iter().enumerate() {
                    out.push(Input {
                        joint: j,
                        start,
                        stop,
                        waveform: signal.waveform(arm, j, times.clone(), values),
                    });
                }
            }
            other => {
                return Err(v.invalid(
                    &key("kind"),
                    format!("{other:?}"),
                    &format!("one of {}", INPUT_KINDS.join(", ")),
                ))
            }
        }
    }
    for (i, input) in out.iter().enumerate() {
        // What the config did not already catch (it names the keys).
        input
            .check(i, joints, dt)
            .map_err(|e| v.invalid("input", String::new(), &e.to_string()))?;
    }
    Ok(out)
}

/// Joint torques (or, by `signal`, commanded angles) tabulated at
/// `times` (s, from 0 on, increasing), one column per joint, as inputs of
/// `s`: what `[[input]] kind = "csv"` reads from a file (interpolated
/// linearly, held at each sample), checked as that file is, and up to the
/// run's end. For front ends that hold the table already (the Python
/// package's `run(s, inputs=...)` and `run(s, commands=...)`).
pub fn table_inputs(
    s: &Scenario,
    times: Vec<f64>,
    columns: Vec<Vec<f64>>,
    signal: Signal,
) -> Result<Vec<crate::input::Input>, String> {
    use crate::input::Input;
    let joints = s.arm.joint_count();
    if matches!(s.model, ModelKind::Modal { .. }) {
        return Err("the paper's modal tables take no input".into());
    }
    if columns.len() != joints {
        return Err(format!(
            "one {} column per joint ({joints}); the table has {}",
            signal.name(),
            columns.len()
        ));
    }
    if let Some((j, c)) = columns.iter().enumerate().find(|(_, c)| c.len() != times.len()) {
        return Err(format!(
            "column {} has {} values for {} times",
            j + 1,
            c.len(),
            times.len()
        ));
    }
    if times.len() < 2 {
        return Err(format!("at least two rows of data (has {})", times.len()));
    }
    for (k, t) in times.iter().enumerate() {
        if !t.is_finite() || (k == 0 && *t < 0.0) || (k > 0 && *t <= times[k - 1]) {
            return Err(format!(
                "times that are finite, from 0 on and increasing (row {}: {t} s)",
                k + 1
            ));
        }
    }
    if let Some((j, k)) = columns
        .iter()
        .enumerate()
        .find_map(|(j, c)| c.iter().position(|x| !x.is_finite()).map(|k| (j, k)))
    {
        return Err(format!(
            "a finite {} in every cell (row {}, column {})",
            signal.name(),
            k + 1,
            j + 1
        ));
    }
    let last = times[times.len() - 1];
    if last < s.duration * (1.0 - 1e-9) {
        return Err(format!(
            "a table up to the run's end: it ends at {last} s, the run lasts simulation.duration = {} s",
            s.duration
        ));
    }
    let times: std::sync::Arc<[f64]> = times.into();
    let inputs: Vec<Input> = columns
        .into_iter()
        .enumerate()
        .map(|(joint, values)| Input {
            joint,
            start: 0.0,
            stop: f64::INFINITY,
            waveform: signal.waveform(&s.arm, joint, times.clone(), values),
        })
        .collect();
    for (i, input) in inputs.iter().enumerate() {
        input
            .check(i, joints, s.sample_interval)
            .map_err(|e| e.to_string())?;
    }
    Ok(inputs)
}

/// The times and, per joint, the values of an input CSV file (a header
/// row, then a time and `joints` numbers per row); the error in words,
/// with the row and column.
fn read_input_csv(path: &Path, joints: usize, signal: Signal) -> Result<(Vec<f64>, Vec<Vec<f64>>), String> {
    let file =
        std::fs::File::open(path).map_err(|e| format!("a readable CSV file ({}: {e})", path.display()))?;
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(file);
    let header = reader.headers().map_err(|e| format!("a CSV file ({e})"))?.clone();
    if header.len() != joints + 1 {
        return Err(format!(
            "a CSV file of a time column and one {} column per joint ({} columns); its header has {}",
            signal.name(),
            joints + 1,
            header.len()
        ));
    }
    let mut times = Vec::new();
    let mut columns = vec![Vec::new(); joints];
    for (r, record) in reader.records().enumerate() {
        let row = r + 2; // the header is row 1
        let record = record.map_err(|e| format!("a CSV file (row {row}: {e})"))?;
        let mut values = record.iter().enumerate().map(|(c, cell)| {
            cell.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                format!(
                    "a finite number in every cell (row {row}, column {}: {cell:?})",
                    c + 1
                )
            })
        });
        let t = values.next().expect("as many cells as the header")?;
        if let Some(&last) = times.last() {
            if t <= last {
                return Err(format!(
                    "times that increase (row {row}: {t} s is not after {last} s)"
                ));
            }
        } else if t < 0.0 {
            return Err(format!("times from 0 on (row {row}: {t} s)"));
        }
        times.push(t);
        for (column, value) in columns.iter_mut().zip(values) {
            column.push(value?);
        }
    }
    if times.len() < 2 {
        return Err(format!("at least two rows of data (has {})", times.len()));
    }
    Ok((times, columns))
}

/// `[control]`: a controller in the loop, or none.
fn control(
    v: &Validator,
    raw: Option<RawControl>,
    arm: &Arm,
    thicknesses: &[Option<f64>],
    dt: f64,
    base: &Path,
    motor: Option<MotorSpec>,
) -> Result<Option<crate::control::closed::Spec>, ConfigError> {
    use crate::control::closed::{Law, Measured, Motor, Sensor, Spec};
    let Some(c) = raw else {
        return Ok(None);
    };
    let joints = arm.joint_count();
    let kind = c.kind.unwrap_or_else(|| "none".into());
    let weights = || -> Result<crate::control::Weights, ConfigError> {
        let d = crate::control::Weights::default();
        Ok(crate::control::Weights {
            angle: v.check(
                "control.q_angle",
                c.q_angle.unwrap_or(d.angle),
                Bound::NonNegative,
            )?,
            rate: v.check("control.q_rate", c.q_rate.unwrap_or(d.rate), Bound::NonNegative)?,
            modes: v.check(
                "control.q_modes",
                c.q_modes.unwrap_or(d.modes),
                Bound::NonNegative,
            )?,
            torque: v.check("control.r", c.r.unwrap_or(d.torque), Bound::Positive)?,
        })
    };
    let law = match kind.as_str() {
        "none" => return Ok(None),
        "pd" => Law::Pd {
            kp: arm.joints().iter().map(|j| j.servo.kp).collect(),
            kd: arm.joints().iter().map(|j| j.servo.kd).collect(),
            strain_gain: v.check("control.strain_gain", c.strain_gain.unwrap_or(0.0), Bound::Finite)?,
            strain_rate_gain: v.check(
                "control.strain_rate_gain",
                c.strain_rate_gain.unwrap_or(0.0),
                Bound::Finite,
            )?,
        },
        "lqr" => Law::Lqr { weights: weights()? },
        "lqg" => Law::Lqg {
            weights: weights()?,
            torque_noise: v.check(
                "control.torque_noise",
                c.torque_noise.unwrap_or(0.01),
                Bound::Positive,
            )?,
        },
        "process" => {
            let argv = c.command.clone().unwrap_or_default();
            if argv.first().is_none_or(|p| p.trim().is_empty()) {
                return Err(v.invalid(
                    "control.command",
                    format!("{argv:?}"),
                    "the controller's command line as a list, program first: [\"python3\", \"pd.py\"]",
                ));
            }
            let timeout = v.check("control.timeout", c.timeout.unwrap_or(10.0), bounds::SPAN)?;
            Law::External(crate::controller::process_law(
                argv,
                base.to_path_buf(),
                std::time::Duration::from_secs_f64(timeout),
            ))
        }
        other => {
            return Err(v.invalid(
                "control.kind",
                format!("\"{}\"", printable(other)),
                &format!("one of {}", CONTROL_KINDS.join(", ")),
            ))
        }
    };
    if kind != "process" {
        for (key, given) in [
            ("control.command", c.command.is_some()),
            ("control.timeout", c.timeout.is_some()),
        ] {
            if given {
                return Err(v.invalid(key, "(given)".into(), "a key of kind = \"process\" only"));
            }
        }
    }
    let rate = v.check("control.rate_hz", c.rate_hz.unwrap_or(1.0 / dt), Bound::Positive)?;
    let ratio = 1.0 / (rate * dt);
    if !whole_ratio(ratio) {
        return Err(v.invalid(
            "control.rate_hz",
            fmt_f(rate),
            &format!(
                "a rate whose period is a whole number of sample intervals ({} s): {} Hz, {} Hz, {} Hz, ...",
                fmt_f(dt),
                fmt_f(1.0 / dt),
                fmt_f(0.5 / dt),
                fmt_f(0.25 / dt)
            ),
        ));
    }
    let torque_limit = limit(v, "control.torque_limit", c.torque_limit)?;
    let slew_limit = limit(v, "control.slew_limit", c.slew_limit)?;
    let seed = match c.seed {
        None => 1,
        Some(s) if s >= 0 => s as u64,
        Some(s) => return Err(v.invalid("control.seed", s.to_string(), "a whole number >= 0")),
    };
    let max_frequency_hz = match c.max_frequency_hz {
        None => None,
        Some(f) => Some(v.check("control.max_frequency_hz", f, Bound::Positive)?),
    };
    let mut sensors = Vec::new();
    for (i, s) in c.sensor.unwrap_or_default().into_iter().enumerate() {
        let key = |k: &str| format!("control.sensor[{}].{k}", i + 1);
        let measured = match s.kind.as_deref().unwrap_or("encoder") {
            "encoder" => Measured::Angle,
            "rate" => Measured::Rate,
            "tip" => Measured::Tip,
            "deflection" => Measured::Deflection,
            "accelerometer" => Measured::Acceleration,
            "strain" => Measured::Strain,
            "strain_rate" => Measured::StrainRate,
            other => {
                return Err(v.invalid(
                    &key("kind"),
                    format!("\"{}\"", printable(other)),
                    &format!("one of {}", SENSOR_KINDS.join(", ")),
                ))
            }
        };
        let joint = s.joint.unwrap_or(1);
        if joint < 1 || joint as usize > joints {
            return Err(v.invalid(
                &key("joint"),
                joint.to_string(),
                &format!("a joint (or the link after it) from 1 to {joints}"),
            ));
        }
        let noise = v.check(&key("noise"), s.noise.unwrap_or(0.0), Bound::NonNegative)?;
        let resolution = match (s.counts, s.resolution) {
            (Some(_), Some(_)) => {
                return Err(v.invalid(
                    &key("counts"),
                    "both counts and resolution".into(),
                    "one of the two (counts per revolution: resolution 2 pi / counts)",
                ))
            }
            (Some(n), None) if n >= 1 && measured == Measured::Angle => std::f64::consts::TAU / n as f64,
            (Some(n), None) => {
                return Err(v.invalid(
                    &key("counts"),
                    n.to_string(),
                    "a whole number >= 1, on an encoder (other sensors take resolution)",
                ))
            }
            (None, r) => v.check(&key("resolution"), r.unwrap_or(0.0), Bound::NonNegative)?,
        };
        let delay = match s.delay {
            None => 0,
            Some(d) if (0..=1000).contains(&d) => d as usize,
            Some(d) => {
                return Err(v.invalid(
                    &key("delay"),
                    d.to_string(),
                    "0 to 1000 of its samples (controller ticks at the controller's rate)",
                ))
            }
        };
        // Its own rate: the controller's, or that divided by a whole number.
        let every = match s.rate_hz {
            None => 1,
            Some(f) => {
                let ticks = if f > 0.0 { rate / f } else { f64::NAN };
                if !whole_ratio(ticks) {
                    return Err(v.invalid(
                        &key("rate_hz"),
                        fmt_f(f),
                        &format!(
                            "the controller's rate ({} Hz) divided by a whole number: {} Hz, {} Hz, {} Hz, ...",
                            fmt_f(rate),
                            fmt_f(rate),
                            fmt_f(rate / 2.0),
                            fmt_f(rate / 3.0)
                        ),
                    ));
                }
                ticks.round() as usize
            }
        };
        let link = joint as usize - 1;
        let gauge = matches!(measured, Measured::Strain | Measured::StrainRate);
        let (position, half_thickness) = if gauge {
            let length = arm.links()[link].length;
            let position = match s.position.unwrap_or(0.0) {
                x if x.is_finite() && (0.0..=length).contains(&x) => x,
                x => {
                    return Err(v.invalid(
                        &key("position"),
                        fmt_f(x),
                        &format!("a place along link {joint} from its root, 0 to {length} m"),
                    ))
                }
            };
            let thickness = match (s.thickness, thicknesses.get(link).copied().flatten()) {
                (Some(t), _) => v.check(&key("thickness"), t, Bound::Positive)?,
                (None, Some(t)) => t,
                (None, None) => {
                    return Err(v.invalid(
                        &key("thickness"),
                        "(missing)".into(),
                        &format!(
                            "the thickness at the gauge, m (link {joint} is given by its flexural_rigidity, \
                             not its dimensions)"
                        ),
                    ))
                }
            };
            (position, thickness / 2.0)
        } else {
            for (name, given) in [
                ("position", s.position.is_some()),
                ("thickness", s.thickness.is_some()),
            ] {
                if given {
                    return Err(v.invalid(&key(name), "(given)".into(), "a key of a strain gauge only"));
                }
            }
            (0.0, 0.0)
        };
        sensors.push(Sensor {
            measured,
            joint: link,
            noise,
            resolution,
            delay,
            every,
            position,
            half_thickness,
        });
    }
    if let Law::Pd {
        strain_gain,
        strain_rate_gain,
        ..
    } = &law
    {
        for (key, gain, m) in [
            ("control.strain_gain", *strain_gain, Measured::Strain),
            (
                "control.strain_rate_gain",
                *strain_rate_gain,
                Measured::StrainRate,
            ),
        ] {
            if gain != 0.0 && !sensors.iter().any(|s| s.measured == m) {
                return Err(v.invalid(
                    key,
                    fmt_f(gain),
                    &format!(
                        "0 unless a [[control.sensor]] of kind \"{}\" is listed (the gain acts on its reading)",
                        m.name()
                    ),
                ));
            }
        }
    } else if let Some(key) = [
        ("control.strain_gain", c.strain_gain),
        ("control.strain_rate_gain", c.strain_rate_gain),
    ]
    .iter()
    .find_map(|(k, g)| g.map(|_| *k))
    {
        return Err(v.invalid(key, "(given)".into(), "a key of kind = \"pd\" only"));
    }
    if matches!(law, Law::Lqg { .. }) {
        if let Some(i) = sensors.iter().position(|s| s.noise == 0.0 && s.resolution == 0.0) {
            return Err(v.invalid(
                &format!("control.sensor[{}].noise", i + 1),
                "0 (and no resolution)".into(),
                "a noise > 0 or a resolution (counts) for every sensor of lqg: its filter weighs each \
                 sensor by its variance, noise^2 + resolution^2/12",
            ));
        }
    }
    if matches!(law, Law::Lqg { .. }) && sensors.is_empty() {
        return Err(v.invalid(
            "control.sensor",
            "none".into(),
            "at least one [[control.sensor]] for lqg (its filter estimates the state from them)",
        ));
    }
    Ok(Some(Spec {
        law,
        period: ratio.round() as usize,
        sensors,
        torque_limit,
        slew_limit,
        seed,
        max_frequency_hz,
        motor: motor.map(|m| Motor {
            gain: arm
                .joints()
                .iter()
                .map(|j| j.gear_ratio * m.torque_constant / m.resistance)
                .collect(),
            voltage_limit: m.voltage_limit,
        }),
    }))
}

/// `[solver]`.
fn solver(v: &Validator, raw: &RawSolver) -> Result<Solver, ConfigError> {
    let max_frequency_hz = match raw.max_frequency_hz {
        None => None,
        Some(f) if f > 0.0 => Some(f),
        Some(f) => {
            return Err(v.invalid(
                "solver.max_frequency_hz",
                fmt_f(f),
                "a number of Hz > 0 (inf keeps every mode; default 20 / simulation.sample_interval)",
            ))
        }
    };
    let spectral_radius = match raw.spectral_radius {
        None => None,
        Some(r) if (0.0..=1.0).contains(&r) => Some(r),
        Some(r) => {
            return Err(v.invalid(
                "solver.spectral_radius",
                fmt_f(r),
                &format!(
                    "0 to 1 (the generalized-alpha step of the nonlinear model: 1 dissipates \
                     nothing, lower damps the modes a step cannot resolve; default {})",
                    crate::nonlinear::DEFAULT_SPECTRAL_RADIUS
                ),
            ))
        }
    };
    let max = crate::nonlinear::MAX_FRAMES_PER_LINK;
    let frames_per_link = match raw.frames_per_link {
        None => None,
        Some(f) if (1..=max as i64).contains(&f) => Some(f as usize),
        Some(f) => {
            return Err(v.invalid(
                "solver.frames_per_link",
                f.to_string(),
                &format!(
                    "a whole number from 1 to {max}, at most each link's elements (the nonlinear \
                     model's floating frames per link; more follow larger deflections; default 1)"
                ),
            ))
        }
    };
    Ok(Solver {
        max_frequency_hz,
        spectral_radius,
        frames_per_link,
    })
}

/// `[[link]]`: 1 to `MAX_LINKS` links.
fn links(v: &Validator, raw: Option<Vec<RawLink>>) -> Result<Vec<Link>, ConfigError> {
    let raw = raw.unwrap_or_else(|| vec![RawLink::default()]);
    if raw.is_empty() || raw.len() > MAX_LINKS {
        return Err(v.invalid(
            "link",
            format!("{} links", raw.len()),
            &format!("1 to {MAX_LINKS} [[link]] tables"),
        ));
    }
    raw.iter()
        .enumerate()
        .map(|(i, l)| {
            let key = |k: &str| format!("link[{}].{k}", i + 1);
            let length = v.check(
                &key("length"),
                l.length.unwrap_or(defaults::LENGTH),
                bounds::LENGTH,
            )?;
            let elements = l.elements.unwrap_or(defaults::ELEMENTS as i64);
            if !(1..=MAX_ELEMENTS as i64).contains(&elements) {
                return Err(v.invalid(
                    &key("elements"),
                    elements.to_string(),
                    &format!("an integer from 1 to {MAX_ELEMENTS}"),
                ));
            }
            let section = |k: &str, x: f64, bound: Bound| v.check(&key(k), x, bound);
            let e = section(
                "youngs_modulus",
                l.youngs_modulus.unwrap_or(defaults::YOUNGS_MODULUS),
                bounds::YOUNGS_MODULUS,
            )?;
            let rho = section("density", l.density.unwrap_or(defaults::DENSITY), bounds::DENSITY)?;
            let b = section("width", l.width.unwrap_or(defaults::WIDTH), bounds::DIMENSION)?;
            let t = section(
                "thickness",
                l.thickness.unwrap_or(defaults::THICKNESS),
                bounds::DIMENSION,
            )?;
            let rect = Section::rectangular(e, rho, b, t);
            Ok(Link {
                length,
                elements: elements as usize,
                section: Section {
                    flexural_rigidity: match l.flexural_rigidity {
                        Some(x) => section("flexural_rigidity", x, bounds::FLEXURAL_RIGIDITY)?,
                        None => rect.flexural_rigidity,
                    },
                    mass_per_length: match l.mass_per_length {
                        Some(x) => section("mass_per_length", x, bounds::MASS_PER_LENGTH)?,
                        None => rect.mass_per_length,
                    },
                },
            })
        })
        .collect()
}

/// `[[joint]]`: one per link.
fn joints(v: &Validator, raw: &[RawJoint], links: usize) -> Result<Vec<Joint>, ConfigError> {
    if raw.len() != links {
        return Err(v.invalid(
            "joint",
            format!("{} [[joint]] tables", raw.len()),
            &format!("one [[joint]] per [[link]] ({links} here)"),
        ));
    }
    let d = Joint::default();
    raw.iter()
        .enumerate()
        .map(|(i, j)| {
            let key = |k: &str| format!("joint[{}].{k}", i + 1);
            let value = |k: &str, x: Option<f64>, default: f64| {
                v.check(&key(k), x.unwrap_or(default), bounds::NON_NEGATIVE)
            };
            Ok(Joint {
                gear_ratio: v.check(
                    &key("gear_ratio"),
                    j.gear_ratio.unwrap_or(d.gear_ratio),
                    bounds::GEAR_RATIO,
                )?,
                motor_inertia: value("motor_inertia", j.motor_inertia, d.motor_inertia)?,
                gear_inertia: value("gear_inertia", j.gear_inertia, d.gear_inertia)?,
                hub_inertia: value("hub_inertia", j.hub_inertia, d.hub_inertia)?,
                motor_damping: value("motor_damping", j.motor_damping, d.motor_damping)?,
                shaft_damping: value("shaft_damping", j.shaft_damping, d.shaft_damping)?,
                mass: value("mass", j.mass, d.mass)?,
                servo: crate::model::Servo {
                    kp: v.check(&key("servo_kp"), j.servo_kp.unwrap_or(0.0), bounds::GAIN)?,
                    kd: v.check(&key("servo_kd"), j.servo_kd.unwrap_or(0.0), bounds::GAIN)?,
                },
            })
        })
        .collect()
}

/// `[payload]`.
fn payload(v: &Validator, p: &RawPayload) -> Result<Payload, ConfigError> {
    Ok(Payload {
        enabled: p.enabled.unwrap_or(true),
        mass: v.check("payload.mass", p.mass.unwrap_or(0.0), bounds::NON_NEGATIVE)?,
        inertia: v.check("payload.inertia", p.inertia.unwrap_or(0.0), bounds::NON_NEGATIVE)?,
    })
}

/// `[damping]`: a modal ratio or Rayleigh coefficients.
fn damping(v: &Validator, dm: &RawDamping) -> Result<Damping, ConfigError> {
    let structural = match (dm.ratio, dm.rayleigh_alpha, dm.rayleigh_beta) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            return Err(v.invalid(
                "damping",
                "ratio and rayleigh_alpha/rayleigh_beta".into(),
                "either ratio or the Rayleigh coefficients, not both",
            ))
        }
        (_, None, None) => Structural::ModalRatio(v.check(
            "damping.ratio",
            dm.ratio.unwrap_or(defaults::DAMPING_RATIO),
            bounds::DAMPING_RATIO,
        )?),
        (None, a, b) => Structural::Rayleigh {
            alpha: v.check("damping.rayleigh_alpha", a.unwrap_or(0.0), bounds::NON_NEGATIVE)?,
            beta: v.check("damping.rayleigh_beta", b.unwrap_or(0.0), bounds::NON_NEGATIVE)?,
        },
    };
    Ok(Damping {
        enabled: dm.enabled.unwrap_or(true),
        structural,
    })
}

/// `[excitation]` of an arm of `joints` joints.
fn excitation(v: &Validator, ex: RawExcitation, joints: usize) -> Result<Excitation, ConfigError> {
    let kind = ex.kind.unwrap_or_else(|| "tip-deflection".into());
    let joint = ex.joint.unwrap_or(1);
    if joint < 1 || joint as usize > joints {
        return Err(v.invalid(
            "excitation.joint",
            joint.to_string(),
            &format!("a joint number from 1 to {joints}"),
        ));
    }
    let joint = joint as usize - 1;
    let torque = v.check("excitation.torque", ex.torque.unwrap_or(0.0), bounds::TORQUE)?;
    Ok(match kind.as_str() {
        "tip-deflection" => Excitation::TipDeflection {
            amplitude: v.check(
                "excitation.amplitude",
                ex.amplitude.unwrap_or(defaults::AMPLITUDE),
                bounds::DEFLECTION,
            )?,
        },
        "torque-pulse" => Excitation::TorquePulse {
            joint,
            torque,
            duration: v.check(
                "excitation.duration",
                ex.duration.unwrap_or(defaults::PULSE_DURATION),
                bounds::SPAN,
            )?,
        },
        "torque-step" => Excitation::TorqueStep { joint, torque },
        "initial-state" => {
            let pick = |key: &str,
                        values: Option<Vec<f64>>,
                        bound: Bound|
             -> Result<[f64; MAX_LINKS], ConfigError> {
                let values = values.unwrap_or_else(|| vec![0.0; joints]);
                if values.len() != joints {
                    return Err(v.invalid(
                        &format!("excitation.{key}"),
                        format!("{} values", values.len()),
                        &format!("one value per joint ({joints} here)"),
                    ));
                }
                let mut out = [0.0; MAX_LINKS];
                for (i, x) in values.iter().enumerate() {
                    out[i] = v.check(&format!("excitation.{key}[{}]", i + 1), *x, bound)?;
                }
                Ok(out)
            };
            Excitation::InitialState {
                angles: pick("joint_angles", ex.joint_angles, bounds::ANGLE)?,
                velocities: pick("joint_velocities", ex.joint_velocities, bounds::RATE)?,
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
    })
}

/// `[simulation]`: `(duration, sample interval)`, s.
fn simulation(v: &Validator, sim: &RawSimulation) -> Result<(f64, f64), ConfigError> {
    let duration = v.check(
        "simulation.duration",
        sim.duration.unwrap_or(defaults::DURATION),
        Bound::Positive,
    )?;
    let dt = v.check(
        "simulation.sample_interval",
        sim.sample_interval.unwrap_or(defaults::SAMPLE_INTERVAL),
        Bound::Positive,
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
    Ok((duration, dt))
}

/// `model`, with what only one model takes: `[[move]]` and the servo gains
/// (nonlinear), `[modal]` (modal).
fn model(
    v: &Validator,
    kind: Option<&str>,
    modal: Option<RawModal>,
    moves: Option<Vec<RawMove>>,
    excitation: &Excitation,
    arm: &Arm,
) -> Result<(ModelKind, Vec<crate::nonlinear::Move>), ConfigError> {
    let kind = kind.unwrap_or("linear");
    if kind == "modal" && moves.is_some() {
        return Err(v.invalid(
            "move",
            "[[move]] tables".into(),
            "only with model = \"nonlinear\" or \"linear\" (its servo condition)",
        ));
    }
    if kind != "nonlinear" && matches!(excitation, Excitation::InitialState { .. }) {
        return Err(v.invalid(
            "excitation.kind",
            "\"initial-state\"".into(),
            "only with model = \"nonlinear\"",
        ));
    }
    let moves = parse_moves(v, moves.unwrap_or_default(), arm.joint_count())?;
    crate::nonlinear::Command::for_excitation(arm.joint_count(), excitation, &moves).map_err(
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
    match kind {
        "nonlinear" => Ok((
            ModelKind::Nonlinear {
                options: crate::nonlinear::Options::default(),
            },
            moves,
        )),
        "linear" => {
            if modal.is_some() {
                return Err(v.invalid("modal", "a [modal] table".into(), "only with model = \"modal\""));
            }
            Ok((ModelKind::Linear, moves))
        }
        "modal" => {
            let m = modal.unwrap_or_default();
            let pinned_free = modal_table(v, "pinned_free", m.pinned_free)?;
            let clamped_free = modal_table(v, "clamped_free", m.clamped_free)?;
            if pinned_free.len() != clamped_free.len() {
                return Err(v.invalid(
                    "modal.clamped_free",
                    format!("{} rows", clamped_free.len()),
                    "as many rows as modal.pinned_free",
                ));
            }
            Ok((
                ModelKind::Modal {
                    pinned_free,
                    clamped_free,
                },
                moves,
            ))
        }
        other => Err(v.invalid(
            "model",
            format!("\"{other}\""),
            &format!("one of {}", MODEL_KINDS.join(", ")),
        )),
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
            from: v.check(&key("from"), m.from.unwrap_or(0.0), bounds::ANGLE)?,
            to: v.check(
                &key("to"),
                m.to.ok_or_else(|| v.invalid(&key("to"), "missing".into(), "an angle in rad"))?,
                bounds::ANGLE,
            )?,
            start: v.check(&key("start"), m.start.unwrap_or(0.0), bounds::START)?,
            duration: v.check(&key("duration"), duration, bounds::SPAN)?,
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
                amplitude: v.check(&k("amplitude"), r.amplitude, bounds::TABLE_VALUE)?,
                omega: v
                    .check(&k("omega"), r.omega, Bound::Positive)
                    .and_then(|x| v.check(&k("omega"), x, bounds::TABLE_VALUE))?,
                eta: v
                    .check(&k("eta"), r.eta, Bound::NonNegative)
                    .and_then(|x| v.check(&k("eta"), x, bounds::TABLE_VALUE))?,
            })
        })
        .collect()
}

/// A value as the user wrote it, in scientific notation when plain digits
/// would run long (`1e308`, `1e-300`).
fn fmt_f(x: f64) -> String {
    if x.is_finite() && x != 0.0 && !(1e-6..1e16).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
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

    /// The core's range check, the key carried into the message.
    fn check(&self, key: &str, x: f64, bound: Bound) -> Result<f64, ConfigError> {
        if bound.contains(x) {
            Ok(x)
        } else {
            Err(self.invalid(key, fmt_f(x), bound.allowed()))
        }
    }
}

/// Applies `KEY=VALUE` to the TOML table. `KEY` is a dotted path; array
/// tables take a 1-based index (`link.2.length`). `VALUE` is a TOML value
/// (`0.1`, `true`, `"torque-pulse"`); a bare word is taken as a string.
/// `name[N]` segments of a key path as `name.N` (`input[1].kind` is
/// `input.1.kind`); anything else unchanged.
pub fn bracketed_to_dotted(key: &str) -> String {
    let mut out = String::with_capacity(key.len());
    let mut rest = key;
    while let Some(open) = rest.find('[') {
        let (head, tail) = rest.split_at(open);
        match tail[1..].find(']') {
            Some(close) if close > 0 && tail[1..=close].chars().all(|c| c.is_ascii_digit()) => {
                out.push_str(head);
                out.push('.');
                out.push_str(&tail[1..=close]);
                rest = &tail[close + 2..];
            }
            _ => {
                out.push_str(head);
                out.push('[');
                rest = &tail[1..];
            }
        }
    }
    out.push_str(rest);
    out
}

/// The most parts of a `--set` key (`control.sensor.2.noise` has 4).
pub const MAX_KEY_DEPTH: usize = 8;
/// The longest `--set` key, characters.
pub const MAX_KEY_LEN: usize = 256;
/// The longest `--set` value, bytes (an inline array of inputs fits).
pub const MAX_VALUE_LEN: usize = 1 << 16;
/// The most array elements and inline-table entries a scenario may hold
/// (counted as its commas, before it is parsed): a real scenario has a few
/// hundred; an 8-million-element array under the size limit took 25 s and
/// 1.2 GB to parse before it was refused.
pub const MAX_VALUES: usize = 100_000;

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
    // A TOML value; a bare word (`torque-pulse`, `quintic`) is a string.
    // Anything else that is not TOML (`99999999999999999999`, `[1, 2`) is
    // an error here, not a string that fails later with a type error.
    let bare_word = value_text.starts_with(|c: char| c.is_ascii_alphabetic())
        && value_text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    let value: toml::Value = match format!("v = {value_text}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) if bare_word => toml::Value::String(value_text.to_string()),
        Err(e) => {
            let why = e.message().trim_end().to_string();
            return Err(err(format!("`{value_text}` is not a TOML value ({why})")));
        }
    };
    // Bounded before anything is built from it: no key of a scenario is
    // deeper or longer (a 60 000-level key overflowed the stack).
    if key.len() > MAX_KEY_LEN || key.split(['.', '[']).count() > MAX_KEY_DEPTH {
        return Err(err(format!(
            "a key of at most {MAX_KEY_DEPTH} parts and {MAX_KEY_LEN} characters (this one has {} parts, {} characters)",
            key.split(['.', '[']).count(),
            key.len()
        )));
    }
    if value_text.len() > MAX_VALUE_LEN {
        return Err(err(format!(
            "a value of at most {MAX_VALUE_LEN} bytes (this one has {}); put long tables in the scenario file",
            value_text.len()
        )));
    }
    // `link[2].length`, as the messages name keys, is `link.2.length`.
    let key = &bracketed_to_dotted(key);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_in_the_spelling_of_the_messages_are_accepted() {
        assert_eq!(bracketed_to_dotted("link[2].length"), "link.2.length");
        assert_eq!(bracketed_to_dotted("input[1].kind"), "input.1.kind");
        assert_eq!(bracketed_to_dotted("payload.mass"), "payload.mass");
        assert_eq!(bracketed_to_dotted("a[x].b[]"), "a[x].b[]");
        let dotted = parse(DEFAULT_SCENARIO, "default", &["link.2.length=0.5".into()]).unwrap();
        let bracketed = parse(DEFAULT_SCENARIO, "default", &["link[2].length=0.5".into()]).unwrap();
        assert_eq!(dotted.arm, bracketed.arm);
        assert!(parse(DEFAULT_SCENARIO, "default", &["link[9].length=0.5".into()]).is_err());
    }

    /// The settings of an arm's payload, damping and servo gains give that
    /// arm back, to the bit (the dashboard's keys edit through them).
    #[test]
    fn arm_settings_reproduce_the_arm() {
        let base = builtin();
        let arm = base
            .arm
            .with_payload(Payload {
                enabled: false,
                mass: 0.05 * 1.25 * 1.25 * 1.25,
                inertia: 1.0 / 3.0 * 1e-5,
            })
            .unwrap()
            .with_damping(Damping {
                enabled: true,
                structural: Structural::ModalRatio(0.01 * 1.5f64.powi(5)),
            })
            .unwrap()
            .with_servo(|j| crate::model::Servo {
                kp: 1073.0 / (j + 1) as f64,
                kd: 0.1 * std::f64::consts::PI,
            })
            .unwrap();
        let again = parse(DEFAULT_SCENARIO, DEFAULT_SOURCE, &arm_settings(&arm)).unwrap();
        assert_eq!(again.arm, arm);
        let changes = arm_changes(&base.arm, &arm);
        assert!(
            !changes.iter().any(|c| c.starts_with("damping.enabled")),
            "{changes:?}"
        );
        let again = parse(DEFAULT_SCENARIO, DEFAULT_SOURCE, &changes).unwrap();
        assert_eq!(again.arm, arm);
        // Rayleigh damping is written as its two coefficients.
        let rayleigh = arm
            .with_damping(Damping {
                enabled: true,
                structural: Structural::Rayleigh {
                    alpha: 0.3,
                    beta: 2e-5,
                },
            })
            .unwrap();
        let settings = arm_settings(&rayleigh);
        assert!(
            settings.contains(&"damping.rayleigh_beta=2e-5".to_string()),
            "{settings:?}"
        );
        // The built-in file sets a ratio: Rayleigh goes on a file that does not.
        let text = DEFAULT_SCENARIO.replace("ratio = 0.01", "");
        let again = parse(&text, DEFAULT_SOURCE, &settings).unwrap();
        assert_eq!(again.arm, rayleigh);
    }

    /// The core's example scenario and the app's built-in default are one
    /// scenario written twice (Rust for programs using the core alone,
    /// commented TOML for users).
    #[test]
    fn builtin_default_is_the_cores_lab_scenario() {
        assert_eq!(builtin(), Scenario::lab());
    }

    /// The paper's tables as shipped in `configs/paper-tables.toml` are the
    /// core's `TABLE_1` and `TABLE_2`.
    #[test]
    fn paper_tables_config_holds_the_cores_tables() {
        let s = parse(
            include_str!("../../../configs/paper-tables.toml"),
            "configs/paper-tables.toml",
            &[],
        )
        .unwrap();
        let ModelKind::Modal {
            pinned_free,
            clamped_free,
        } = s.model
        else {
            panic!("a modal scenario")
        };
        assert_eq!(pinned_free, crate::paper_modal::TABLE_1);
        assert_eq!(clamped_free, crate::paper_modal::TABLE_2);
    }

    /// Messages name the key, the value and the range of the core's bound.
    #[test]
    fn range_messages_come_from_the_cores_bounds() {
        let e = parse("[[link]]\nlength = -1", "f.toml", &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "f.toml: link[1].length = -1 is not allowed: {}",
                bounds::LENGTH.allowed()
            )
        );
        let e = parse("[damping]\nratio = 1.5", "f.toml", &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml: damping.ratio = 1.5 is not allowed: 0 <= ratio < 1"
        );
        let e = parse("[[link]]\nelements = 201", "f.toml", &[]).unwrap_err();
        assert!(e.to_string().ends_with("an integer from 1 to 200"), "{e}");
    }

    /// `[solver] max_frequency_hz`: absent means the default of the sample
    /// interval, `inf` keeps every mode, and zero, negative or NaN cutoffs
    /// are refused with the file, the key and the range.
    #[test]
    fn solver_cutoff_is_checked() {
        let s = parse("", "f.toml", &[]).unwrap();
        assert_eq!(s.solver.max_frequency_hz, None);
        assert_eq!(s.solver.cutoff_hz(s.sample_interval), 20.0 / s.sample_interval);
        let s = parse("[solver]\nmax_frequency_hz = 5000", "f.toml", &[]).unwrap();
        assert_eq!(s.solver.cutoff_hz(1e-3), 5000.0);
        let s = parse("", "f.toml", &["solver.max_frequency_hz=inf".into()]).unwrap();
        assert_eq!(s.solver.max_frequency_hz, Some(f64::INFINITY));
        for bad in ["0", "-1", "nan"] {
            let e = parse(&format!("[solver]\nmax_frequency_hz = {bad}"), "f.toml", &[]).unwrap_err();
            let text = e.to_string();
            assert!(
                text.starts_with("f.toml: solver.max_frequency_hz = ") && text.contains("a number of Hz > 0"),
                "{text}"
            );
        }
        assert!(parse("[solver]\nmax_frequency = 1", "f.toml", &[]).is_err());
    }

    /// `[solver] spectral_radius`: absent means the default 0.9, 0 and 1
    /// are allowed, and anything outside 0..=1 (or NaN) is refused with the
    /// file, the key and the range; the value reaches the nonlinear engine.
    #[test]
    fn spectral_radius_is_checked() {
        let s = parse("", "f.toml", &[]).unwrap();
        assert_eq!(
            s.solver.spectral_radius(),
            crate::nonlinear::DEFAULT_SPECTRAL_RADIUS
        );
        for good in ["0", "1", "0.6"] {
            let s = parse(&format!("[solver]\nspectral_radius = {good}"), "f.toml", &[]).unwrap();
            assert_eq!(s.solver.spectral_radius(), good.parse::<f64>().unwrap());
        }
        for bad in ["-0.1", "1.01", "nan"] {
            let e = parse(
                "model = \"nonlinear\"",
                "f.toml",
                &[format!("solver.spectral_radius={bad}")],
            )
            .unwrap_err();
            let text = e.to_string();
            assert!(
                text.starts_with("f.toml (with --set solver.spectral_radius=") && text.contains(": 0 to 1 ("),
                "{text}"
            );
        }
        let s = parse(
            "model = \"nonlinear\"\n[solver]\nspectral_radius = 0.5",
            "f.toml",
            &[],
        )
        .unwrap();
        let e = crate::engine::build(&s, crate::model::BoundaryCondition::PinnedFree).unwrap();
        assert_eq!(e.step_count().unwrap().spectral_radius, 0.5);
    }

    /// `[solver] frames_per_link`: absent means 1; 1 to 16 are allowed (and
    /// reach the engine), anything else is refused with the file, the key
    /// and the range; more frames than a link's elements by the config,
    /// and a modal damping ratio with more than one frame by the model, with
    /// what to change.
    #[test]
    fn frames_per_link_is_checked() {
        assert_eq!(parse("", "f.toml", &[]).unwrap().solver.frames_per_link(), 1);
        let nonlinear = "model = \"nonlinear\"\n[damping]\nenabled = false\n";
        for good in [1, 4, 8] {
            let s = parse(nonlinear, "f.toml", &[format!("solver.frames_per_link={good}")]).unwrap();
            let e = crate::engine::build(&s, crate::model::BoundaryCondition::ClampedFree).unwrap();
            assert_eq!(e.step_count().unwrap().frames_per_link, good);
        }
        for bad in ["0", "17", "-2", "2.5"] {
            let e = parse(nonlinear, "f.toml", &[format!("solver.frames_per_link={bad}")]).unwrap_err();
            let text = e.to_string();
            assert!(text.contains("solver.frames_per_link"), "{bad}: {text}");
        }
        // The default arm has 8 elements per link: refused by the config,
        // by key (issue 31, item 16: the model's refusal exited 1).
        let e = parse(nonlinear, "f.toml", &["solver.frames_per_link=9".into()]).unwrap_err();
        assert!(
            e.to_string().contains("solver.frames_per_link") && e.to_string().contains("link 1 has 8"),
            "{e}"
        );
        let damped = "model = \"nonlinear\"\n[solver]\nframes_per_link = 2\n";
        let s = parse(damped, "f.toml", &[]).unwrap();
        let e = crate::engine::build(&s, crate::model::BoundaryCondition::ClampedFree)
            .err()
            .unwrap();
        assert!(e.to_string().contains("rayleigh"), "{e}");
    }
}
