//! The physics of flexarm: finite element models of a planar arm of one to
//! three flexible links under the pinned-free and clamped-free joint
//! conditions, its large-motion (floating-frame) model, the paper's modal
//! tables, modal analysis, exact time stepping and signal analysis.
//!
//! The core does no I/O, reads no clock, knows no terminal and no file
//! format, and returns typed errors ([`error::ModelError`]). Every front end
//! (the command line, the dashboard) goes through one model interface,
//! [`engine::Engine`], built from a validated [`scenario::Scenario`] by
//! [`engine::build`]; [`study`] runs whole scenarios on it. The equations
//! are in `docs/physics.md` of the repository.
//!
//! ```
//! use flexarm_core::engine;
//! use flexarm_core::model::BoundaryCondition;
//! use flexarm_core::scenario::Scenario;
//!
//! let scenario = Scenario::lab();
//! let mut clamped = engine::build(&scenario, BoundaryCondition::ClampedFree)?;
//! let first = clamped.modes()[0].frequency_hz;
//! assert!((first - 1.86).abs() < 0.01, "{first}");
//! let mut response = clamped.new_response(1000);
//! clamped.advance(1000, &mut response)?; // the first second
//! assert_eq!(response.len(), 1000);
//! # Ok::<(), flexarm_core::error::ModelError>(())
//! ```
#![warn(missing_docs)]

pub mod analysis;
pub mod analytic;
pub mod control;
pub mod eigen;
pub mod engine;
pub mod error;
pub mod fem;
pub mod input;
pub mod integrate;
pub mod jacobi;
pub mod locus;
pub mod modal;
pub mod model;
pub mod nonlinear;
pub mod paper_modal;
pub mod scenario;
pub mod schema;
pub mod signal;
pub mod sim;
pub mod statespace;
pub mod study;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;
