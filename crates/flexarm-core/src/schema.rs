//! The output schema: every column a response can hold, declared once.
//!
//! A [`Response`](crate::sim::Response) is laid out by a [`Layout`]: the
//! time, then per joint `i` the [`JOINT_COLUMNS`] (named with `i` inserted
//! before the suffix: `theta1`, `theta1_vel`, ...), then, for a model that
//! moves in the plane, the [`PLANAR_COLUMNS`] of every joint, then the
//! energy. Producers (the finite element model, the floating-frame model,
//! the paper's tables), writers (CSV, JSON, NPY), the state-space output
//! names, the README's column table and the dashboard all read this table.
//! Adding a column is one entry here plus what the producers compute for it.

/// What a joint column measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// `theta_i`, the joint angle, rad.
    JointAngle,
    /// `w_i`, the elastic tip deflection of link `i` in its root frame, m.
    ElasticDeflection,
    /// `y_i`, the absolute transverse tip displacement of link `i`, m.
    AbsoluteDisplacement,
    /// The joint torque, link side, N m.
    Torque,
    /// `x_i`, the tip of link `i` along the rest line of joint 1, m.
    TipX,
    /// `z_i`, the tip of link `i` across the rest line of joint 1, m.
    TipZ,
}

/// Which time derivative a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Derivative {
    /// The quantity itself.
    Position = 0,
    /// Its first time derivative.
    Velocity = 1,
    /// Its second time derivative (from the equations of motion).
    Acceleration = 2,
}

impl Derivative {
    /// Position, velocity, acceleration.
    pub const ALL: [Derivative; 3] = [
        Derivative::Position,
        Derivative::Velocity,
        Derivative::Acceleration,
    ];
}

/// One column of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Column {
    /// What it measures.
    pub quantity: Quantity,
    /// Which derivative of it.
    pub derivative: Derivative,
    /// Name with the joint number left out (`theta_vel`: `theta2_vel` for joint 2).
    pub name: &'static str,
    /// SI unit.
    pub unit: &'static str,
    /// What it is, for the README's column table.
    pub description: &'static str,
}

const fn column(
    quantity: Quantity,
    derivative: Derivative,
    name: &'static str,
    unit: &'static str,
    description: &'static str,
) -> Column {
    Column {
        quantity,
        derivative,
        name,
        unit,
        description,
    }
}

use Derivative::{Acceleration as A, Position as P, Velocity as V};
use Quantity::{AbsoluteDisplacement, ElasticDeflection, JointAngle, TipX, TipZ, Torque};

/// The columns of every joint, in output order.
pub const JOINT_COLUMNS: [Column; 10] = [
    column(
        JointAngle,
        P,
        "theta",
        "rad",
        "joint angle (joint 1 against ground, joints 2-3 relative to the link before)",
    ),
    column(JointAngle, V, "theta_vel", "rad/s", "its rate"),
    column(
        JointAngle,
        A,
        "theta_acc",
        "rad/s^2",
        "its acceleration, from the equations of motion (not differences)",
    ),
    column(
        ElasticDeflection,
        P,
        "w",
        "m",
        "elastic tip deflection of link i in its root frame",
    ),
    column(ElasticDeflection, V, "w_vel", "m/s", "its rate"),
    column(
        ElasticDeflection,
        A,
        "w_acc",
        "m/s^2",
        "its acceleration, from the equations of motion (not differences)",
    ),
    column(
        AbsoluteDisplacement,
        P,
        "y",
        "m",
        "absolute transverse tip displacement of link i",
    ),
    column(AbsoluteDisplacement, V, "y_vel", "m/s", "its rate"),
    column(
        AbsoluteDisplacement,
        A,
        "y_acc",
        "m/s^2",
        "its acceleration, from the equations of motion (not differences)",
    ),
    column(
        Torque,
        P,
        "torque",
        "N m",
        "joint torque, link side: the applied motor torque (pinned-free), the servo torque (clamped-free; servo: the PD law plus the applied torque)",
    ),
];

/// The tip of every link in the plane (models of large motion), after the
/// joint columns of all joints: `x1, z1, x2, z2, ...`.
pub const PLANAR_COLUMNS: [Column; 2] = [
    column(
        TipX,
        P,
        "x",
        "m",
        "tip of link i along the rest line of joint 1 (nonlinear model)",
    ),
    column(
        TipZ,
        P,
        "z",
        "m",
        "tip of link i across the rest line of joint 1 (nonlinear model)",
    ),
];

/// With a controller in the loop, after the joint (and planar) columns: per
/// sensor listed in `[[control.sensor]]` (`{s}` its number from 1), these
/// two, `(name, unit, description)`, sampled at the controller's ticks and
/// held between them.
pub const SENSOR_COLUMNS: [(&str, &str, &str); 2] = [
    (
        "sensor{s}",
        "its kind's: rad (encoder), rad/s (rate), m (tip, deflection), m/s^2 (accelerometer), 1 (strain), 1/s (strain_rate)",
        "the reading the controller got at the last tick (noise, quantisation and delay included)",
    ),
    (
        "sensor{s}_clean",
        "the same",
        "what that sensor measured at that tick, before its noise, quantisation and delay",
    ),
];

/// With a motor (`[control.motor]`), after the sensor columns: per joint
/// (`{s}` its number), the armature voltage the drive applies, held
/// between ticks.
pub const VOLTAGE_COLUMN: (&str, &str, &str) = (
    "voltage{s}",
    "V",
    "the motor's armature voltage ([control.motor]; its torque is the joint's torque column, the back-EMF in the joint's damping)",
);

/// The name of column `pattern` ([`SENSOR_COLUMNS`], [`VOLTAGE_COLUMN`])
/// of sensor or joint `s` (0-based).
pub fn sensor_column(pattern: &str, s: usize) -> String {
    pattern.replace("{s}", &(s + 1).to_string())
}

/// The first column of every table: the sample time.
pub const TIME: (&str, &str, &str) = ("t", "s", "sample time");
/// The last column of every table: the total mechanical energy.
pub const ENERGY: (&str, &str, &str) = ("energy", "J", "total mechanical energy");

/// The columns of a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Number of joints.
    pub joints: usize,
    /// Whether the planar tip columns follow the joint columns.
    pub planar: bool,
}

impl Layout {
    /// The joint columns of `joints` joints.
    pub fn joints(joints: usize) -> Self {
        Layout {
            joints,
            planar: false,
        }
    }

    /// The joint columns and the planar tip columns of `joints` joints.
    pub fn planar(joints: usize) -> Self {
        Layout { joints, planar: true }
    }

    /// Number of columns (without time and energy).
    pub fn len(&self) -> usize {
        self.joints * (JOINT_COLUMNS.len() + if self.planar { PLANAR_COLUMNS.len() } else { 0 })
    }

    /// Whether there are no columns.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every column in output order with its (0-based) joint.
    pub fn columns(&self) -> impl Iterator<Item = (usize, &'static Column)> {
        let joint = (0..self.joints).flat_map(|j| JOINT_COLUMNS.iter().map(move |c| (j, c)));
        let planar = (0..if self.planar { self.joints } else { 0 })
            .flat_map(|j| PLANAR_COLUMNS.iter().map(move |c| (j, c)));
        joint.chain(planar)
    }

    /// Column names in output order: `theta1, theta1_vel, ..., torque1, theta2, ...`.
    pub fn names(&self) -> Vec<String> {
        self.columns().map(|(j, c)| numbered(c.name, j + 1)).collect()
    }

    /// Index of the column of `joint` (0-based) holding `derivative` of `quantity`.
    pub fn index(&self, joint: usize, quantity: Quantity, derivative: Derivative) -> Option<usize> {
        if joint >= self.joints {
            return None;
        }
        if let Some(c) = JOINT_COLUMNS
            .iter()
            .position(|c| c.quantity == quantity && c.derivative == derivative)
        {
            return Some(joint * JOINT_COLUMNS.len() + c);
        }
        let c = PLANAR_COLUMNS
            .iter()
            .position(|c| c.quantity == quantity && c.derivative == derivative)?;
        self.planar
            .then(|| self.joints * JOINT_COLUMNS.len() + joint * PLANAR_COLUMNS.len() + c)
    }
}

/// `theta_vel` of joint 2 is `theta2_vel`.
pub fn numbered(name: &str, joint: usize) -> String {
    match name.split_once('_') {
        Some((base, suffix)) => format!("{base}{joint}_{suffix}"),
        None => format!("{name}{joint}"),
    }
}

/// The column table of the README (Markdown), generated from the schema.
pub fn markdown_table() -> String {
    let mut out = String::from("| column | unit | what |\n|---|---|---|\n");
    let row = |out: &mut String, name: &str, unit: &str, what: &str| {
        use std::fmt::Write as _;
        let _ = writeln!(out, "| `{name}` | {unit} | {what} |");
    };
    row(&mut out, TIME.0, TIME.1, TIME.2);
    for c in JOINT_COLUMNS.iter().chain(&PLANAR_COLUMNS) {
        row(
            &mut out,
            &numbered(c.name, 0).replace('0', "{i}"),
            c.unit,
            c.description,
        );
    }
    for (name, unit, what) in SENSOR_COLUMNS {
        row(&mut out, name, unit, what);
    }
    row(&mut out, VOLTAGE_COLUMN.0, VOLTAGE_COLUMN.1, VOLTAGE_COLUMN.2);
    row(&mut out, ENERGY.0, ENERGY.1, ENERGY.2);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_indices_agree() {
        for layout in [Layout::joints(3), Layout::planar(2), Layout::joints(1)] {
            let names = layout.names();
            assert_eq!(names.len(), layout.len());
            for (i, (j, c)) in layout.columns().enumerate() {
                assert_eq!(layout.index(j, c.quantity, c.derivative), Some(i), "{}", names[i]);
            }
        }
        let l = Layout::joints(3);
        assert_eq!(l.names()[10..13], ["theta2", "theta2_vel", "theta2_acc"]);
        assert_eq!(l.index(0, Quantity::TipX, Derivative::Position), None);
        assert_eq!(l.index(3, Quantity::JointAngle, Derivative::Position), None);
        assert_eq!(Layout::planar(2).names()[20..], ["x1", "z1", "x2", "z2"]);
    }
}
