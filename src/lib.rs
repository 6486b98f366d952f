//! flexarm: the app around the physics of [`flexarm_core`].
//!
//! The core's modules are re-exported under their own names so that the
//! app (and its tests) reads `flexarm::model`, `flexarm::sim`, ... The app
//! layer ([`config`], [`export`], [`cli`], [`tui`]) turns files, flags and
//! keys into validated core types, and core results into files and screens.

pub use flexarm_core::{
    analysis, analytic, control, engine, error, fem, input, integrate, locus, modal, model, nonlinear,
    paper_modal, scenario, schema, signal, sim, statespace, study,
};

pub mod cli;
pub mod config;
pub mod controller;
pub mod export;
pub mod tui;
