//! Typed errors of the core. The core never prints, never exits: it returns
//! these, and the app layer turns them into messages and exit codes.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("an arm has 1 to 3 links, got {0}")]
    LinkCount(usize),
    #[error("there must be one joint per link: {links} links but {joints} joints")]
    JointCount { links: usize, joints: usize },
    #[error("link {link}: elements = {value}, allowed 1..=200")]
    Elements { link: usize, value: usize },
    #[error("{what} {index}: {value} is out of range, allowed {allowed}")]
    OutOfRange {
        what: &'static str,
        index: usize,
        value: f64,
        allowed: &'static str,
    },
    #[error("excitation joint {joint} does not exist (the arm has {joints} joints)")]
    ExcitationJoint { joint: usize, joints: usize },
    #[error("the mass matrix is not positive definite ({0})")]
    MassNotPositiveDefinite(&'static str),
    #[error("the system matrix is singular ({0})")]
    Singular(&'static str),
    #[error("simulation diverged: {what} is not finite at t = {time} s")]
    NonFinite { what: String, time: f64 },
    #[error("move {index}: joint {joint} does not exist (the arm has {joints} joints)")]
    MoveJoint {
        index: usize,
        joint: usize,
        joints: usize,
    },
    #[error("move {index}: {key} = {value} is out of range, allowed {allowed}")]
    Move {
        index: usize,
        key: &'static str,
        value: f64,
        allowed: &'static str,
    },
    #[error("the implicit step did not converge at t = {time} s")]
    NoConvergence { time: f64 },
    #[error("{0}")]
    Unsupported(&'static str),
    #[error("signal too short for analysis: {0} samples")]
    SignalTooShort(usize),
}
