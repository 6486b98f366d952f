//! A named linear state-space model `x' = A x + B u`, `y = C x + D u`.

use nalgebra::DMatrix;

#[derive(Debug, Clone)]
/// A named state-space model `x' = A x + B u`, `y = C x + D u`.
pub struct StateSpace {
    /// State matrix.
    pub a: DMatrix<f64>,
    /// Input matrix.
    pub b: DMatrix<f64>,
    /// Output matrix.
    pub c: DMatrix<f64>,
    /// Feedthrough matrix.
    pub d: DMatrix<f64>,
    /// State names.
    pub states: Vec<String>,
    /// Input names.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
}
