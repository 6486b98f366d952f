//! Typed errors of the core. The core never prints, never exits: it returns
//! these, and the app layer turns them into messages and exit codes.

use thiserror::Error;

/// A time in s for messages: at most 9 decimals, no float noise
/// (`1.572`, not `1.5719999999999998`).
pub fn seconds(t: f64) -> String {
    let s = format!("{t:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.into()
    }
}

#[cfg(test)]
#[test]
fn times_print_without_float_noise() {
    assert_eq!(seconds(1.5719999999999998), "1.572");
    assert_eq!(seconds(0.0), "0");
    assert_eq!(seconds(12.0), "12");
    assert_eq!(seconds(0.000_25), "0.00025");
    let e = ModelError::NoConvergence {
        time: 1.5719999999999998,
        step: 1e-3 / 1024.0,
    };
    assert!(
        e.to_string()
            .starts_with("the implicit step did not converge at t = 1.572 s, even at steps of 0.977 µs"),
        "{e}"
    );
}

/// Everything that can go wrong in the core.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The modes of an arm cannot be computed to any useful accuracy
    /// (links whose stiffnesses differ by many orders of magnitude): a
    /// result would be wrong, so there is none.
    #[error("{bc}: the modes of this arm cannot be computed accurately ({detail}); its links' flexural rigidities span {span:.1e} (from {min:e} to {max:e} N m^2): bring them within about 1e8 of each other")]
    IllConditioned {
        /// The condition.
        bc: crate::model::BoundaryCondition,
        /// What gave it away.
        detail: String,
        /// Largest over smallest flexural rigidity.
        span: f64,
        /// Smallest, N m^2.
        min: f64,
        /// Largest, N m^2.
        max: f64,
    },
    /// Stopped before the end, as asked (Ctrl-C).
    #[error("stopped before the end (interrupted)")]
    Interrupted,
    /// A whole response held in memory would not fit: the memory it
    /// needs, bytes (asked of the allocator before the run starts).
    #[error(
        "the whole run needs {:.2} GB in memory, more than this process can allocate: \
a shorter simulation.duration, a longer simulation.sample_interval or fewer conditions, \
or `flexarm run`, which streams it to files",
        *.0 as f64 / 1e9
    )]
    OutOfMemory(usize),
    /// An arm has 1 to 3 links.
    #[error("an arm has 1 to 3 links, got {0}")]
    LinkCount(usize),
    /// There must be one joint per link.
    #[error("there must be one joint per link: {links} links but {joints} joints")]
    JointCount {
        /// Links given.
        links: usize,
        /// Joints given.
        joints: usize,
    },
    /// Elements per link out of range.
    #[error("link {link}: elements = {value}, allowed 1..=200")]
    Elements {
        /// 1-based link.
        link: usize,
        /// Elements given.
        value: usize,
    },
    /// A parameter out of its range ([`crate::model::arm::Bound`]).
    #[error("{what} {index}: {value} is out of range, allowed {allowed}")]
    OutOfRange {
        /// What it is.
        what: &'static str,
        /// 1-based link or joint, 0 for none.
        index: usize,
        /// The value given.
        value: f64,
        /// The range in words.
        allowed: &'static str,
    },
    /// An excitation names a joint the arm does not have.
    #[error("excitation joint {joint} does not exist (the arm has {joints} joints)")]
    ExcitationJoint {
        /// 1-based joint named.
        joint: usize,
        /// Joints of the arm.
        joints: usize,
    },
    /// A mass matrix is not positive definite (what it was, in words).
    #[error("the mass matrix is not positive definite ({0})")]
    MassNotPositiveDefinite(&'static str),
    /// A system matrix is singular (which one).
    #[error("the system matrix is singular ({0})")]
    Singular(&'static str),
    /// A simulation produced a non-finite value.
    #[error("simulation diverged: {what} is not finite at t = {} s", seconds(*.time))]
    NonFinite {
        /// The output (or state) that went non-finite.
        what: String,
        /// When, s.
        time: f64,
    },
    /// A commanded move names a joint the arm does not have.
    #[error("move {index}: joint {joint} does not exist (the arm has {joints} joints)")]
    MoveJoint {
        /// 1-based move.
        index: usize,
        /// 1-based joint named.
        joint: usize,
        /// Joints of the arm.
        joints: usize,
    },
    /// A commanded move's parameter is out of range.
    #[error("move {index}: {key} = {value} is out of range, allowed {allowed}")]
    Move {
        /// 1-based move.
        index: usize,
        /// The key (`start`, `duration`, ...).
        key: &'static str,
        /// The value given.
        value: f64,
        /// The range in words.
        allowed: &'static str,
    },
    /// The implicit step of the nonlinear model did not converge, even at
    /// its shortest length.
    #[error(
        "the implicit step did not converge at t = {} s, even at steps of {:.3} µs; \
         no physical limit of the model was reached (the slopes are within its range, \
         no link buckles): a shorter sample interval or a smoother move may help",
        seconds(*.time),
        .step * 1e6
    )]
    NoConvergence {
        /// When, s.
        time: f64,
        /// The step length that failed, s.
        step: f64,
    },
    /// A link of the nonlinear model bent beyond the range of its
    /// floating-frame kinematics.
    #[error(
        "link {link} bent beyond the range of the floating-frame model at t = {} s: \
         its elastic slope reached {slope:.2} rad in a frame (each frame holds to about \
         0.4 rad) and its tip deflection {:.0} % of its length; split the links into more \
         frames (solver.frames_per_link, up to 16), slow the move, lighten the payload or \
         stiffen the link",
        seconds(*.time),
        .deflection * 100.0
    )]
    DeflectionBeyondRange {
        /// 1-based link.
        link: usize,
        /// Its largest elastic slope in its own frame, rad.
        slope: f64,
        /// Its tip deflection over its length.
        deflection: f64,
        /// When, s.
        time: f64,
    },
    /// A link's bending stiffness in its rotating frame vanished: it
    /// buckles under its centrifugal (inertial) load.
    #[error(
        "link {link} buckles under its centrifugal load at t = {} s: turning at {rate:.1} rad/s, \
         its bending stiffness in its rotating frame is gone (K - omega^2 (M - G) is no longer \
         positive definite); lower the joint speeds or stiffen the link",
        seconds(*.time)
    )]
    CentrifugalBuckling {
        /// 1-based link.
        link: usize,
        /// Its frame's angular velocity, rad/s.
        rate: f64,
        /// When, s.
        time: f64,
    },
    /// The model does not offer this (why, in words).
    #[error("{0}")]
    Unsupported(&'static str),
    /// A controller in the loop cannot be set up (why, in words).
    #[error("control: {0}")]
    Control(String),
    /// An input signal cannot be played.
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// A signal is too short to analyse (its length).
    #[error("signal too short for analysis: {0} samples")]
    SignalTooShort(usize),
}
