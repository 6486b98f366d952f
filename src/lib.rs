//! flexarm: finite element models of flexible robot arms under pinned-free
//! and clamped-free joint conditions.
//!
//! The core ([`fem`], [`model`], [`modal`], [`integrate`], [`sim`],
//! [`signal`], [`analytic`]) does no I/O and returns typed errors
//! ([`error::ModelError`]). The app layer ([`config`], [`export`], [`cli`])
//! turns files and flags into core types and core results into files.

pub mod analysis;
pub mod analytic;
pub mod cli;
pub mod config;
pub mod error;
pub mod export;
pub mod fem;
pub mod integrate;
pub mod modal;
pub mod model;
pub mod nonlinear;
pub mod paper_modal;
pub mod signal;
pub mod sim;
pub mod statespace;
pub mod tui;
