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
//! Subnormal numbers: a damped high mode decays through the subnormal range,
//! and every product with a subnormal takes a slow microcode path (it made
//! damped runs 1.5x slower). States below [`FLUSH`] (physical states are
//! metres, radians and their rates, far above it) are flushed to zero after
//! each block, and propagator entries below `1e-100` of the largest are
//! zeroed, so no product ever leaves the normal range.
//!
//! Propagation is blocked: once `m` consecutive states are known,
//! `z_{k+m} = P^m z_k` gives the next `m` states as one matrix-matrix
//! product, which runs several times faster than `m` matrix-vector products
//! and is mathematically the same recursion.

use nalgebra::{DMatrix, DVector};

/// Where the modal states of a realisation are: mode `k` is the pair
/// `(first + k, second + k)`; every other state is a "driver".
#[derive(Debug, Clone, Copy)]
pub struct ModalLayout {
    /// First state of mode 0 (`omega eta` for a flexible mode).
    pub first: usize,
    /// Second state of mode 0 (`eta'`).
    pub second: usize,
    /// Number of modes.
    pub modes: usize,
}

/// `P` with decoupled modes: the 2x2 block of each mode, the driver block,
/// and the driver-to-mode coupling. Same matrix, exact zeros skipped.
#[derive(Debug, Clone)]
struct Decoupled {
    layout: ModalLayout,
    drivers: Vec<usize>,
    dd: DMatrix<f64>,
    /// 2x2 mode blocks `[[pp, pv], [vp, vv]]`, one entry per mode.
    pp: Vec<f64>,
    pv: Vec<f64>,
    vp: Vec<f64>,
    vv: Vec<f64>,
    /// Coupling of each driver into the first and second mode ranges
    /// (column `d` = driver `d`).
    first_from: DMatrix<f64>,
    second_from: DMatrix<f64>,
}

impl Decoupled {
    /// `Some` when the modes of `p` are decoupled from each other and do
    /// not feed the drivers.
    fn detect(p: &DMatrix<f64>, layout: ModalLayout) -> Option<Self> {
        let n = p.nrows();
        let ModalLayout { first, second, modes } = layout;
        let mode_of = |i: usize| {
            if (first..first + modes).contains(&i) {
                Some(i - first)
            } else if (second..second + modes).contains(&i) {
                Some(i - second)
            } else {
                None
            }
        };
        let drivers: Vec<usize> = (0..n).filter(|i| mode_of(*i).is_none()).collect();
        for r in 0..n {
            for c in 0..n {
                let coupled = match (mode_of(r), mode_of(c)) {
                    (Some(a), Some(b)) => a != b,
                    (None, Some(_)) => true,
                    _ => false,
                };
                if coupled && p[(r, c)] != 0.0 {
                    return None;
                }
            }
        }
        let nd = drivers.len();
        Some(Decoupled {
            layout,
            dd: DMatrix::from_fn(nd, nd, |a, b| p[(drivers[a], drivers[b])]),
            pp: (0..modes).map(|k| p[(first + k, first + k)]).collect(),
            pv: (0..modes).map(|k| p[(first + k, second + k)]).collect(),
            vp: (0..modes).map(|k| p[(second + k, first + k)]).collect(),
            vv: (0..modes).map(|k| p[(second + k, second + k)]).collect(),
            first_from: DMatrix::from_fn(modes, nd, |k, d| p[(first + k, drivers[d])]),
            second_from: DMatrix::from_fn(modes, nd, |k, d| p[(second + k, drivers[d])]),
            drivers,
        })
    }

    /// The decoupled `P = exp(G dt)` of the augmented generator `G =
    /// [[A, B], [0, 0]]` (`n` plant states), when `G` has the decoupled
    /// structure (which `P` then has too), made block by block without the
    /// exponential of the whole of `G`: the drivers' block is the
    /// exponential of their own block of `G`; mode `k`'s coupling to the
    /// drivers is the corresponding block of the exponential of `G`
    /// restricted to mode `k` and the drivers (block upper triangular, so
    /// that exponential's blocks are `P`'s); its own 2x2 block is closed
    /// form ([`exp2`]). The cost is `modes (2 + drivers)^3`, not `(n + m)^3`.
    fn from_generator(g: &DMatrix<f64>, n: usize, layout: ModalLayout, dt: f64) -> Option<Self> {
        let mut d = Self::detect(g, layout)?;
        let nd = d.drivers.len();
        let ModalLayout { first, second, modes } = layout;
        let mut dd = DMatrix::from_fn(nd, nd, |a, b| g[(d.drivers[a], d.drivers[b])] * dt);
        if nd > 0 {
            dd = dd.exp();
        }
        // The held inputs stay as they are, exactly.
        for (a, &da) in d.drivers.iter().enumerate() {
            if da >= n {
                dd.row_mut(a).fill(0.0);
                dd[(a, a)] = 1.0;
            }
        }
        d.dd = dd;
        let mut sub = DMatrix::zeros(2 + nd, 2 + nd);
        for k in 0..modes {
            let rows = [first + k, second + k];
            for (r, &i) in rows.iter().enumerate() {
                for (c, &j) in rows.iter().chain(&d.drivers).enumerate() {
                    sub[(r, c)] = g[(i, j)] * dt;
                }
            }
            for a in 0..nd {
                for b in 0..nd {
                    sub[(2 + a, 2 + b)] = g[(d.drivers[a], d.drivers[b])] * dt;
                }
            }
            if nd > 0 && (0..2).any(|r| (0..nd).any(|c| sub[(r, 2 + c)] != 0.0)) {
                let e = sub.exp();
                for c in 0..nd {
                    d.first_from[(k, c)] = e[(0, 2 + c)];
                    d.second_from[(k, c)] = e[(1, 2 + c)];
                }
            } else {
                d.first_from.row_mut(k).fill(0.0);
                d.second_from.row_mut(k).fill(0.0);
            }
        }
        d.exact_blocks(g, layout, dt);
        let tiny = 1e-100
            * [&d.dd, &d.first_from, &d.second_from]
                .iter()
                .map(|m| m.abs().max())
                .chain(
                    d.pp.iter()
                        .chain(&d.pv)
                        .chain(&d.vp)
                        .chain(&d.vv)
                        .map(|v| v.abs()),
                )
                .fold(0.0, f64::max);
        for m in [&mut d.dd, &mut d.first_from, &mut d.second_from] {
            flush(m.as_mut_slice(), tiny);
        }
        Some(d)
    }

    /// Replaces each mode's 2x2 block of `P` by its closed form (the
    /// exponential of the mode's block of `A`, `[[0, w], [-w, -d]]` for a
    /// flexible mode): an undamped mode is then a rotation to the last bit,
    /// `c^2 + s^2 = 1` within an ulp, where the general matrix exponential
    /// leaves a determinant off by ~1e-15, which 10^4 steps compound into
    /// an energy drift of 1e-11.
    fn exact_blocks(&mut self, a: &DMatrix<f64>, layout: ModalLayout, dt: f64) {
        let ModalLayout { first, second, modes } = layout;
        for k in 0..modes {
            let (i, j) = (first + k, second + k);
            let e = exp2([[a[(i, i)], a[(i, j)]], [a[(j, i)], a[(j, j)]]], dt);
            self.pp[k] = e[0][0];
            self.pv[k] = e[0][1];
            self.vp[k] = e[1][0];
            self.vv[k] = e[1][1];
        }
    }

    /// `y = P x` for one state.
    fn step(&self, x: &[f64], y: &mut [f64]) {
        let ModalLayout { first, second, modes } = self.layout;
        for (a, &da) in self.drivers.iter().enumerate() {
            y[da] = self
                .drivers
                .iter()
                .enumerate()
                .map(|(b, &db)| self.dd[(a, b)] * x[db])
                .sum();
        }
        let (xp, xv) = (&x[first..first + modes], &x[second..second + modes]);
        for k in 0..modes {
            y[first + k] = self.pp[k] * xp[k] + self.pv[k] * xv[k];
        }
        for k in 0..modes {
            y[second + k] = self.vp[k] * xp[k] + self.vv[k] * xv[k];
        }
        for (d, &dr) in self.drivers.iter().enumerate() {
            let v = x[dr];
            if v != 0.0 {
                let f = self.first_from.column(d);
                let g = self.second_from.column(d);
                for k in 0..modes {
                    y[first + k] += f[k] * v;
                }
                for k in 0..modes {
                    y[second + k] += g[k] * v;
                }
            }
        }
    }
}

/// [`dense_step`] compiled for 256-bit vectors (no FMA: Rust does not
/// contract `a * b + c`, so the same bits as the portable build's).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dense_step_avx2(p: &DMatrix<f64>, states: usize, x: &[f64], y: &mut [f64]) {
    dense_step(p, states, x, y);
}

/// `y = P x` for a dense augmented propagator `P = [[Phi, Gamma], [0,
/// I]]`: the plant rows as sums of `P`'s columns taken four at a time
/// (each pass over `y` adds four columns, so `y` is read and written a
/// quarter as often as column by column), the held inputs copied. Each
/// entry is the sum `P_i0 x_0 + P_i1 x_1 + ...` term by term in column
/// order, as nalgebra's matrix-vector product forms it ([`Propagator::step`]),
/// so the same bits.
#[inline(always)]
fn dense_step(p: &DMatrix<f64>, states: usize, x: &[f64], y: &mut [f64]) {
    let n = p.nrows();
    if n == 0 {
        return;
    }
    let data = p.as_slice();
    let (plant, inputs) = y.split_at_mut(states);
    let column = |j: usize| &data[j * n..j * n + states];
    for (yi, &e) in plant.iter_mut().zip(column(0)) {
        *yi = e * x[0];
    }
    let mut j = 1;
    while j + 4 <= n {
        let (a, b, c, d) = (x[j], x[j + 1], x[j + 2], x[j + 3]);
        let (pa, pb, pc, pd) = (column(j), column(j + 1), column(j + 2), column(j + 3));
        for ((((yi, &ea), &eb), &ec), &ed) in plant.iter_mut().zip(pa).zip(pb).zip(pc).zip(pd) {
            *yi = (((*yi + ea * a) + eb * b) + ec * c) + ed * d;
        }
        j += 4;
    }
    for (j, &a) in x.iter().enumerate().take(n).skip(j) {
        for (yi, &e) in plant.iter_mut().zip(column(j)) {
            *yi += e * a;
        }
    }
    inputs.copy_from_slice(&x[states..]);
}

/// `exp(m t)` of a 2x2 matrix in closed form: with `tau` half the trace
/// and `delta = ((a - d) / 2)^2 + b c`, `exp(m t) = e^{tau t} (f I + g (m -
/// tau I))`, `f, g = cos(mu t), sin(mu t) / mu` (`delta = -mu^2 < 0`),
/// `cosh, sinh` (`delta > 0`), `1, t` (`delta = 0`).
fn exp2(m: [[f64; 2]; 2], t: f64) -> [[f64; 2]; 2] {
    let [[a, b], [c, d]] = m;
    let tau = 0.5 * (a + d);
    let delta = 0.25 * (a - d) * (a - d) + b * c;
    let (f, g) = if delta < 0.0 {
        let mu = (-delta).sqrt();
        let (s, co) = (mu * t).sin_cos();
        (co, s / mu)
    } else if delta > 0.0 {
        let mu = delta.sqrt();
        ((mu * t).cosh(), (mu * t).sinh() / mu)
    } else {
        (1.0, t)
    };
    let e = (tau * t).exp();
    [
        [e * (f + g * (a - tau)), e * g * b],
        [e * g * c, e * (f + g * (d - tau))],
    ]
}

/// Zero-order-hold propagator of an augmented state `z = [x; u]`.
#[derive(Debug, Clone)]
pub struct Propagator {
    p: DMatrix<f64>,
    p_block: DMatrix<f64>,
    decoupled: Option<Decoupled>,
    block: usize,
    size: usize,
    states: usize,
    /// Sample interval, s.
    pub dt: f64,
}

/// Columns per matrix-matrix block.
pub const BLOCK: usize = 32;

/// States smaller than this are set to zero after each block.
pub const FLUSH: f64 = 1e-200;

fn flush(values: &mut [f64], below: f64) {
    for v in values {
        if v.abs() < below {
            *v = 0.0;
        }
    }
}

impl Propagator {
    /// Discretise `x' = A x + B u` at step `dt`.
    pub fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Self {
        Self::with_layout(a, b, dt, None)
    }

    /// As [`new`](Self::new); when `layout` says where the modal states
    /// are and the discretised modes turn out decoupled, steps skip the
    /// exact zeros of `P` (O(n) per step instead of O(n^2)).
    pub fn with_layout(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64, layout: Option<ModalLayout>) -> Self {
        let n = a.nrows();
        let m = b.ncols();
        let mut g = DMatrix::zeros(n + m, n + m);
        g.view_mut((0, 0), (n, n)).copy_from(a);
        g.view_mut((0, n), (n, m)).copy_from(b);
        if let Some(d) = layout.and_then(|l| Decoupled::from_generator(&g, n, l, dt)) {
            return Propagator {
                p: DMatrix::zeros(0, 0),
                p_block: DMatrix::zeros(0, 0),
                decoupled: Some(d),
                block: 1,
                size: n + m,
                states: n,
                dt,
            };
        }
        let mut p = (g * dt).exp();
        // The input rows of P are exactly [0, I].
        p.view_mut((n, 0), (m, n + m)).fill(0.0);
        for i in 0..m {
            p[(n + i, n + i)] = 1.0;
        }
        let tiny = 1e-100 * p.abs().max();
        flush(p.as_mut_slice(), tiny);
        let mut p_block = p.clone();
        let mut block = 1;
        while block < BLOCK {
            p_block = &p_block * &p_block;
            block *= 2;
        }
        flush(p_block.as_mut_slice(), tiny);
        Propagator {
            p,
            p_block,
            decoupled: None,
            block,
            size: n + m,
            states: n,
            dt,
        }
    }

    /// Size of the augmented state `[x; u]`.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of plant states `x` (without the held inputs).
    pub fn states(&self) -> usize {
        self.states
    }

    /// One step: `z_{k+1} = P z_k`.
    pub fn step(&self, z: &DVector<f64>) -> DVector<f64> {
        match &self.decoupled {
            Some(d) => {
                let mut y = DVector::zeros(self.size);
                d.step(z.as_slice(), y.as_mut_slice());
                y
            }
            None => &self.p * z,
        }
    }

    /// One step in place of the caller's storage: `y = P x` (both of
    /// [`size`](Self::size)), states below [`FLUSH`] set to zero as
    /// [`fill`](Self::fill) does. No allocation: the closed loop's step,
    /// one sample at a time.
    pub fn step_into(&self, x: &[f64], y: &mut [f64]) {
        if let Some(d) = &self.decoupled {
            d.step(x, y);
        } else {
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has the feature `dense_step_avx2` is
                // compiled for.
                unsafe { dense_step_avx2(&self.p, self.states, x, y) };
                flush(y, FLUSH);
                return;
            }
            dense_step(&self.p, self.states, x, y);
        }
        flush(y, FLUSH);
    }

    /// Whether steps use the decoupled-mode kernel.
    pub fn is_decoupled(&self) -> bool {
        self.decoupled.is_some()
    }

    /// Fills columns `known..end` of `z` so that consecutive columns are
    /// consecutive samples; columns `0..known` must already be consecutive
    /// samples (`1 <= known <= end <= z.ncols()`).
    pub fn fill(&self, z: &mut DMatrix<f64>, known: usize, end: usize) {
        let total = end;
        assert!(
            known >= 1 && known <= total && total <= z.ncols(),
            "fill needs a seed column"
        );
        let mut filled = known;
        if let Some(d) = &self.decoupled {
            let n = z.nrows();
            let data = z.as_mut_slice();
            while filled < total {
                let (done, rest) = data.split_at_mut(filled * n);
                let y = &mut rest[..n];
                d.step(&done[(filled - 1) * n..], y);
                flush(y, FLUSH);
                filled += 1;
            }
            return;
        }
        while filled < total && filled < self.block {
            let mut next = &self.p * z.column(filled - 1);
            flush(next.as_mut_slice(), FLUSH);
            z.set_column(filled, &next);
            filled += 1;
        }
        while filled < total {
            let count = self.block.min(total - filled);
            let src = filled - self.block;
            let (source, mut target) = z.columns_range_pair_mut(src..src + count, filled..filled + count);
            target.gemm(1.0, &self.p_block, &source, 0.0);
            filled += count;
            let n = z.nrows();
            flush(&mut z.as_mut_slice()[(filled - count) * n..filled * n], FLUSH);
        }
    }

    /// The number of seed columns beyond which [`fill`](Self::fill) runs in
    /// matrix-matrix blocks.
    pub fn block(&self) -> usize {
        self.block
    }
}
