//! flexarm's library layer, between the physics ([`flexarm_core`]) and the
//! front ends (the `flexarm` binary, the Python extension, the FMU):
//!
//! - [`config`]: scenario files (TOML) and `--set KEY=VALUE` overrides into
//!   a checked [`flexarm_core::scenario::Scenario`], every error naming the
//!   file, the key and the allowed range;
//! - [`sweep`]: sweep plans (`--vary`), their rows and shards;
//! - [`gains`]: the root locus's gain rules;
//! - [`controller`]: a user controller in another process (the line
//!   protocol of `[control] kind = "process"`);
//! - [`summary`]: a run's summary (`summary.json`) and its warnings;
//! - [`tunable`]: the scenario keys an FMU or a fit may set as numbers;
//! - [`fit`]: estimating them from measured data (`flexarm fit`);
//! - [`design`]: the LQR and Kalman gain designs (`flexarm design`,
//!   Python's `lqr` and `kalman`);
//! - [`hash`]: FNV-1a, the hash of identities.
//!
//! It reads files (a scenario, a CSV input table) and starts a controller
//! process; it draws nothing and parses no command line.

// The core's modules under their own names, as the app reads them.
pub(crate) use flexarm_core::{
    control, engine, error, input, locus, model, nonlinear, paper_modal, scenario, sim, study,
};

pub mod config;
pub mod controller;
pub mod design;
pub mod fit;
pub mod gains;
pub mod hash;
pub mod summary;
pub mod sweep;
pub mod tunable;
