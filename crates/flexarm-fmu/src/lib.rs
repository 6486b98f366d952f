//! flexarm as a Functional Mock-up Unit: FMI 2.0 co-simulation of one
//! condition of a scenario, over the core's model interface (the same
//! engine and the same numbers as `flexarm run`).
//!
//! - [`describe`]: the unit's variables and its `modelDescription.xml`;
//! - [`instance`]: one instance's state machine, in safe Rust;
//! - the C functions an importer calls are `crates/flexarm-fmi2`'s (the
//!   shared library inside the archive);
//! - [`archive`]: the `.fmu` file (a zip) around them.
//!
//! FMI 2.0 rather than 3.0: every importer the docs name (FMPy,
//! OMSimulator, Simulink's FMU Import block, Dymola) reads 2.0
//! co-simulation; 3.0 support is still partial in several of them, and
//! nothing here needs 3.0's additions (clocks, arrays, binary variables).

pub mod archive;
pub mod describe;
pub mod instance;
