//! flexarm: the app around the physics of [`flexarm_core`].
//!
//! The core's modules are re-exported under their own names so that the
//! app (and its tests) reads `flexarm::model`, `flexarm::sim`, ... The app
//! layer ([`export`], [`cli`], [`tui`]) turns flags and keys into
//! validated core types, and core results into files and screens; the
//! scenario files, overrides and sweep plans are the library layer's
//! ([`flexarm_setup`], re-exported as [`config`] and [`controller`]).

pub use flexarm_core::{
    analysis, analytic, control, engine, error, fem, input, integrate, locus, modal, model, nonlinear,
    paper_modal, scenario, schema, signal, sim, statespace, study,
};

pub use flexarm_setup::{config, controller};

pub mod cli;
pub mod export;
pub mod tui;
