//! Exact discretisation of linear time-invariant systems.
//!
//! ```text
//! x' = A x + B u,   u constant over each sample interval (zero-order hold)
//! z = [x; u],  z' = [[A, B], [0, 0]] z
//! z_{k+1} = P z_k,  P = exp([[A, B], [0, 0]] dt) = [[Phi, Gamma], [0, I]]
//! ```
//!
//! `P` is exact for any step (no stability limit): the only error is the
//! round-off of the matrix exponential and of the products. Input switches
//! (the end of a torque pulse) happen at sample boundaries by overwriting
//! the `u` part of `z`.
//!
//! Propagation is blocked: once `m` consecutive states are known,
//! `z_{k+m} = P^m z_k` gives the next `m` states as one matrix-matrix
//! product, which runs several times faster than `m` matrix-vector products
//! and is mathematically the same recursion.

use nalgebra::{DMatrix, DVector};

/// Zero-order-hold propagator of an augmented state `z = [x; u]`.
#[derive(Debug, Clone)]
pub struct Propagator {
    p: DMatrix<f64>,
    p_block: DMatrix<f64>,
    block: usize,
    states: usize,
    /// Sample interval, s.
    pub dt: f64,
}

/// Columns per matrix-matrix block.
pub const BLOCK: usize = 32;

impl Propagator {
    /// Discretise `x' = A x + B u` at step `dt`.
    pub fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Self {
        let n = a.nrows();
        let m = b.ncols();
        let mut aug = DMatrix::zeros(n + m, n + m);
        aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
        aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
        let mut p = aug.exp();
        // The input rows of P are exactly [0, I].
        p.view_mut((n, 0), (m, n + m)).fill(0.0);
        for i in 0..m {
            p[(n + i, n + i)] = 1.0;
        }
        let mut p_block = p.clone();
        let mut block = 1;
        while block < BLOCK {
            p_block = &p_block * &p_block;
            block *= 2;
        }
        Propagator {
            p,
            p_block,
            block,
            states: n,
            dt,
        }
    }

    /// Size of the augmented state `[x; u]`.
    pub fn size(&self) -> usize {
        self.p.nrows()
    }

    /// Number of plant states `x` (without the held inputs).
    pub fn states(&self) -> usize {
        self.states
    }

    /// One step: `z_{k+1} = P z_k`.
    pub fn step(&self, z: &DVector<f64>) -> DVector<f64> {
        &self.p * z
    }

    /// Fills columns `known..end` of `z` so that consecutive columns are
    /// consecutive samples; columns `0..known` must already be consecutive
    /// samples (`1 <= known <= end <= z.ncols()`).
    pub fn fill(&self, z: &mut DMatrix<f64>, known: usize, end: usize) {
        let total = end;
        assert!(known >= 1 && known <= total && total <= z.ncols(), "fill needs a seed column");
        let mut filled = known;
        while filled < total && filled < self.block {
            let next = &self.p * z.column(filled - 1);
            z.set_column(filled, &next);
            filled += 1;
        }
        while filled < total {
            let count = self.block.min(total - filled);
            let src = filled - self.block;
            let (source, mut target) =
                z.columns_range_pair_mut(src..src + count, filled..filled + count);
            target.gemm(1.0, &self.p_block, &source, 0.0);
            filled += count;
        }
    }

    /// The number of seed columns beyond which [`fill`](Self::fill) runs in
    /// matrix-matrix blocks.
    pub fn block(&self) -> usize {
        self.block
    }
}
