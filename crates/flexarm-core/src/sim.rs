//! Time response of one boundary-condition model.
//!
//! The model is realised in scaled modal coordinates of its free partition
//! (the natural modes up to the cutoff and the static-correction modes of
//! the rest, [`truncated_basis`]; every mode on a small mesh),
//!
//! ```text
//! x = [q_p, q_p', p, eta'],   p_k = omega_k eta_k (flexible), p_k = eta_k (rigid)
//! q_p''  = R^-1 (u - b q_p')                         servo reference (clamped-free)
//! eta_k'' = -omega_k p_k - (D eta')_k + (Phi^T B u)_k - (Phi^T M_fp q_p'')_k
//! ```
//!
//! so that each undamped flexible mode is a pure rotation of `(p_k, eta_k')`
//! and the total energy `1/2 q'^T M q' + 1/2 q^T K q` is a sparse quadratic
//! form of the state. The realisation is discretised exactly
//! ([`crate::integrate`]) at the sample interval. Every output (joint angle,
//! elastic and absolute tip displacement, their velocities and their
//! accelerations from the equations of motion, joint torque) is a linear
//! function of `[x; u]`.

use nalgebra::{DMatrix, DVector, RowDVector};

use crate::error::ModelError;
use crate::integrate::{ModalLayout, Propagator};
use crate::modal::{modal_basis, truncated_basis, ModalBasis, Mode};
use crate::model::arm::MAX_LINKS;
use crate::model::{self, dense_block, Arm, BoundaryCondition, SecondOrder};
use crate::schema::Layout;
pub use crate::schema::{Derivative, Quantity};
use crate::signal::all_finite;
use crate::statespace::StateSpace;

/// How the arm is set in motion at `t = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Excitation {
    /// Static shape under a tip force with every joint held, tip deflected by
    /// `amplitude` (m), released at rest.
    TipDeflection {
        /// Tip deflection, m.
        amplitude: f64,
    },
    /// Joint torque `torque` (N m, link side) at `joint` (0-based) during
    /// `duration` seconds (rounded to whole samples).
    TorquePulse {
        /// Joint, 0-based.
        joint: usize,
        /// Torque, N m, link side.
        torque: f64,
        /// Duration, s.
        duration: f64,
    },
    /// Joint torque from `t = 0` on.
    TorqueStep {
        /// Joint, 0-based.
        joint: usize,
        /// Torque, N m, link side.
        torque: f64,
    },
    /// Joint angles (rad) and rates (rad/s) at `t = 0`, links undeformed
    /// (nonlinear model only; `MAX_LINKS` entries, the unused ones zero).
    InitialState {
        /// Joint angles, rad.
        angles: [f64; MAX_LINKS],
        /// Joint rates, rad/s.
        velocities: [f64; MAX_LINKS],
    },
    /// At rest, undeformed.
    None,
}

/// In words, for messages and reports: `tip deflection 0.02 m`,
/// `torque pulse 0.05 N m at joint 1 for 0.05 s`, ...
impl std::fmt::Display for Excitation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Excitation::TipDeflection { amplitude } => write!(f, "tip deflection {amplitude} m"),
            Excitation::TorquePulse {
                joint,
                torque,
                duration,
            } => write!(
                f,
                "torque pulse {torque} N m at joint {} for {duration} s",
                joint + 1
            ),
            Excitation::TorqueStep { joint, torque } => {
                write!(f, "torque step {torque} N m at joint {}", joint + 1)
            }
            Excitation::InitialState { angles, velocities } => {
                write!(
                    f,
                    "initial state: joint angles {angles:?} rad, rates {velocities:?} rad/s"
                )
            }
            Excitation::None => f.write_str("none (at rest)"),
        }
    }
}

impl Excitation {
    fn joint(&self) -> Option<usize> {
        match *self {
            Excitation::TorquePulse { joint, .. } | Excitation::TorqueStep { joint, .. } => Some(joint),
            _ => None,
        }
    }
}

/// A sample interval must be a finite number of seconds > 0.
pub(crate) fn check_sample_interval(dt: f64) -> Result<(), ModelError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(ModelError::OutOfRange {
            what: "sample interval",
            index: 0,
            value: dt,
            allowed: "a finite number > 0",
        })
    }
}

/// Output names of `joints` joints (the state-space outputs and the
/// finite element response): [`Layout::names`] of the joint columns.
pub fn output_names(joints: usize) -> Vec<String> {
    Layout::joints(joints).names()
}

/// Linear maps from `[x; u]` to coordinates, velocities, accelerations.
struct Kinematics {
    q: DMatrix<f64>,
    qd: DMatrix<f64>,
    qdd: DMatrix<f64>,
}

/// Quadratic form `1/2 v^T Q v = sum_i d_i v_i^2 + sum_{r in R} v_r (O v)_r`:
/// a dense diagonal plus the strictly-upper off-diagonal part `O`, kept as
/// dense rows `R` (in modal coordinates only the held joints' rates have
/// off-diagonal terms, [`modal_energy`]). Off-diagonal terms below `1e-13`
/// of the largest coefficient are dropped (less than 1e-12 relative in
/// energy).
#[derive(Debug, Clone)]
struct Quadratic {
    diag: DVector<f64>,
    rows: Vec<usize>,
    off: DMatrix<f64>,
}

impl Quadratic {
    fn from_dense(q: &DMatrix<f64>) -> Self {
        let n = q.nrows();
        let floor = 1e-13 * q.abs().max();
        let diag = DVector::from_fn(n, |i, _| 0.5 * q[(i, i)]);
        let mut rows = Vec::new();
        let mut entries = Vec::new();
        for i in 0..n {
            let row: Vec<f64> = (0..n)
                .map(|j| {
                    let v = 0.5 * (q[(i, j)] + q[(j, i)]);
                    if j > i && v.abs() > 0.5 * floor {
                        v
                    } else {
                        0.0
                    }
                })
                .collect();
            if row.iter().any(|v| *v != 0.0) {
                rows.push(i);
                entries.extend(row);
            }
        }
        let off = DMatrix::from_row_slice(rows.len(), n, &entries);
        Quadratic { diag, rows, off }
    }

    fn eval(&self, v: &[f64]) -> f64 {
        let z = DVector::from_column_slice(v);
        let w = &self.off * &z;
        let diag: f64 = self.diag.iter().zip(v).map(|(d, x)| d * x * x).sum();
        diag + self
            .rows
            .iter()
            .zip(w.iter())
            .map(|(r, w)| v[*r] * w)
            .sum::<f64>()
    }

    /// Energies of the `m` consecutive columns of the column-major block
    /// `z` (`n x m`, as a slice), appended to `out`; `scratch` holds
    /// `(O z)^T` (at least `m` rows).
    fn eval_columns(&self, z: &[f64], m: usize, scratch: &mut DMatrix<f64>, out: &mut Vec<f64>) {
        let n = self.diag.len();
        let r = self.rows.len();
        if scratch.ncols() != r || scratch.nrows() < m {
            *scratch = DMatrix::zeros(m, r);
        }
        product_transposed(&self.off, z, m, scratch);
        let diag = self.diag.as_slice();
        // `ENERGY_LANES` samples at a time, each its own sum in the order
        // of `Iterator::sum` (from -0.0, term by term), so the same bits;
        // the sums of different samples overlap instead of each addition
        // waiting for the one before (a fifth of a default run's stepping).
        let mut c = 0;
        while c + ENERGY_LANES <= m {
            let cols: [&[f64]; ENERGY_LANES] = std::array::from_fn(|k| &z[(c + k) * n..(c + k + 1) * n]);
            let mut d = [-0.0f64; ENERGY_LANES];
            for (i, di) in diag.iter().enumerate() {
                for (dk, col) in d.iter_mut().zip(&cols) {
                    *dk += di * col[i] * col[i];
                }
            }
            let mut cross = [-0.0f64; ENERGY_LANES];
            for (j, i) in self.rows.iter().enumerate() {
                let o = scratch.column(j);
                for (k, (ck, col)) in cross.iter_mut().zip(&cols).enumerate() {
                    *ck += col[*i] * o[c + k];
                }
            }
            out.extend(d.iter().zip(&cross).map(|(d, x)| d + x));
            c += ENERGY_LANES;
        }
        for c in c..m {
            let col = &z[c * n..(c + 1) * n];
            let d: f64 = diag.iter().zip(col).map(|(d, x)| d * x * x).sum();
            let cross: f64 = self
                .rows
                .iter()
                .enumerate()
                .map(|(j, i)| col[*i] * scratch[(c, j)])
                .sum();
            out.push(d + cross);
        }
    }
}

/// Samples whose energies [`Quadratic::eval_columns`] sums side by side.
const ENERGY_LANES: usize = 8;

/// The product of `c` (`p x n`) and the `m` consecutive columns of the
/// column-major `z` (`n x m`, as a slice), written transposed into the
/// first `m` rows of `out` (`p` columns): each output's samples come out
/// contiguous, ready to append to its column of a [`Response`].
///
/// matrixmultiply (nalgebra's own kernel) is called directly because
/// neither of nalgebra's routes fits: its `gemm_tr` is a loop of
/// matrix-vector products, and the product `c z` packs all `m` columns of
/// `z` at once, a buffer of `n m` numbers that is over the allocator's mmap
/// threshold at the stepper's chunk and so is faulted in afresh on every
/// call (it was about 40 % of the page faults of a default `flexarm run`). This way
/// round the packed operands are at most 64 rows of `z^T` and `c^T`.
/// Each entry is the same dot product in the same order either way.
fn product_transposed(c: &DMatrix<f64>, z: &[f64], m: usize, out: &mut DMatrix<f64>) {
    let (p, n) = c.shape();
    assert!(
        z.len() >= n * m && out.nrows() >= m && out.ncols() == p,
        "product_transposed: shapes"
    );
    if m == 0 || p == 0 {
        return;
    }
    if n == 0 {
        out.rows_mut(0, m).fill(0.0);
        return;
    }
    if m == 1 {
        // One sample (a controller in the loop steps sample by sample): a
        // matrix-vector product, without the packing of a matrix product.
        let y = c * nalgebra::DVectorView::from_slice(&z[..n], n);
        for (o, v) in y.iter().enumerate() {
            out[(0, o)] = *v;
        }
        return;
    }
    let ld = out.nrows();
    // SAFETY: the three operands are read and written within their slices:
    // `a = z^T` (m x n) has entry (i, s) at `i n + s < n m <= z.len()`;
    // `b = c^T` (n x p) has entry (s, o) at `s p + o`, that is `c[(o, s)]`;
    // `out` (i, o) is at `i + o ld < ld p`, and `out` is borrowed mutably
    // apart from the other two.
    unsafe {
        matrixmultiply::dgemm(
            m,
            n,
            p,
            1.0,
            z.as_ptr(),
            n as isize,
            1,
            c.as_ptr(),
            p as isize,
            1,
            0.0,
            out.as_mut_ptr(),
            1,
            ld as isize,
        );
    }
}

/// One boundary-condition model, analysed and discretised.
#[derive(Debug, Clone)]
pub struct Simulator {
    /// The second-order model.
    pub system: SecondOrder,
    /// Its modes.
    pub basis: ModalBasis,
    /// Modal realisation `x' = A x + B u`, `y = C x + D u`.
    pub realisation: StateSpace,
    kin_q: DMatrix<f64>,
    kin_qd: DMatrix<f64>,
    output: DMatrix<f64>,
    energy: Quadratic,
    /// Built on first use (a model asked only for its modes never needs
    /// it; at 200 elements per link it is a third of the build).
    propagator: std::sync::OnceLock<Propagator>,
    layout: ModalLayout,
    dt: f64,
    arm: Arm,
    max_frequency_hz: f64,
}

impl Simulator {
    /// Builds, analyses and discretises `arm` under `bc` at `dt` seconds,
    /// keeping the modes up to the default cutoff
    /// ([`default_cutoff_hz`](crate::modal::default_cutoff_hz)).
    pub fn new(arm: &Arm, bc: BoundaryCondition, dt: f64) -> Result<Self, ModelError> {
        Self::with_cutoff(arm, bc, dt, crate::modal::default_cutoff_hz(dt))
    }

    /// As [`new`](Self::new), keeping the natural modes up to
    /// `max_frequency_hz` (infinity: all of them) and the static
    /// correction of the others ([`truncated_basis`]).
    pub fn with_cutoff(
        arm: &Arm,
        bc: BoundaryCondition,
        dt: f64,
        max_frequency_hz: f64,
    ) -> Result<Self, ModelError> {
        check_sample_interval(dt)?;
        let system = model::second_order(arm, bc);
        let basis = truncated_basis(&system, max_frequency_hz)?;
        let (realisation, kin) = modal_realisation(&system, &basis);
        let n_x = realisation.a.nrows();
        let energy = Quadratic::from_dense(&modal_energy(&system, &basis, realisation.b.ncols()));
        let mut output = DMatrix::zeros(realisation.c.nrows(), n_x + realisation.b.ncols());
        output
            .view_mut((0, 0), realisation.c.shape())
            .copy_from(&realisation.c);
        output
            .view_mut((0, n_x), realisation.d.shape())
            .copy_from(&realisation.d);
        let p = system.prescribed;
        let nm = basis.len();
        let layout = ModalLayout {
            first: 2 * p,
            second: 2 * p + nm,
            modes: nm,
        };
        Ok(Simulator {
            system,
            basis,
            realisation,
            kin_q: kin.q,
            kin_qd: kin.qd,
            output,
            energy,
            propagator: std::sync::OnceLock::new(),
            layout,
            dt,
            arm: arm.clone(),
            max_frequency_hz,
        })
    }

    /// The exact discretisation of the realisation (computed on first use).
    pub fn propagator(&self) -> &Propagator {
        self.propagator.get_or_init(|| {
            Propagator::with_layout(
                &self.realisation.a,
                &self.realisation.b,
                self.dt,
                Some(self.layout),
            )
        })
    }

    /// The cutoff of the retained modes, Hz.
    pub fn max_frequency_hz(&self) -> f64 {
        self.max_frequency_hz
    }

    /// The boundary condition.
    pub fn bc(&self) -> BoundaryCondition {
        self.system.bc
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Sample interval, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.system.joints()
    }

    /// Natural frequencies and damping ratios, lowest first.
    pub fn modes(&self) -> Vec<Mode> {
        self.basis.modes()
    }

    /// Whether the discretised modes are decoupled (proportional damping).
    pub fn decoupled(&self) -> bool {
        self.propagator().is_decoupled()
    }

    /// Size of the augmented state `[x; u]`.
    pub fn state_size(&self) -> usize {
        self.realisation.a.nrows() + self.realisation.b.ncols()
    }

    fn plant_states(&self) -> usize {
        self.realisation.a.nrows()
    }

    /// Augmented state from physical coordinates, velocities and inputs.
    pub fn state_from_physical(&self, q: &DVector<f64>, qd: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        let p = self.system.prescribed;
        let nf = self.system.free();
        let nm = self.basis.len();
        let mass = &self.system.mass;
        let eta = self.basis.project(mass, p, &q.rows(p, nf).into_owned());
        let eta_d = self.basis.project(mass, p, &qd.rows(p, nf).into_owned());
        let mut z = DVector::zeros(self.state_size());
        for i in 0..p {
            z[i] = q[i];
            z[p + i] = qd[i];
        }
        for k in 0..nm {
            z[2 * p + k] = eta[k] * scale(self.basis.omega[k]);
            z[2 * p + nm + k] = eta_d[k];
        }
        z.rows_mut(self.plant_states(), u.len()).copy_from(u);
        z
    }

    /// The bending strain `ε = (t/2) w''` of link `link` at `x` m from its
    /// root, on a surface `half_thickness` m from the neutral axis, and its
    /// rate, as rows over the augmented state `[x; u]` (what a strain
    /// gauge there reads).
    pub fn strain_rows(&self, link: usize, x: f64, half_thickness: f64) -> (DVector<f64>, DVector<f64>) {
        let c = self.system.curvature_row(link, x) * half_thickness;
        (
            (c.transpose() * &self.kin_q).transpose(),
            (c.transpose() * &self.kin_qd).transpose(),
        )
    }

    /// Physical coordinates and velocities of an augmented state.
    pub fn physical(&self, z: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
        (&self.kin_q * z, &self.kin_qd * z)
    }

    /// Output column `column` (of the response's layout) as a row over
    /// the augmented state `[x; u]`.
    pub fn output_row(&self, column: usize) -> Option<Vec<f64>> {
        (column < self.output.nrows()).then(|| self.output.row(column).iter().copied().collect())
    }

    /// Absolute displacement at every node (m), at positions `system.node_x`.
    pub fn node_displacement(&self, z: &DVector<f64>) -> DVector<f64> {
        let q = &self.kin_q * z;
        let mut y = DVector::zeros(self.system.node_field.nrows());
        model::multiply(&self.system.node_field, q.as_slice(), y.as_mut_slice());
        y
    }

    /// Total mechanical energy of an augmented state, J.
    pub fn energy(&self, z: &[f64]) -> f64 {
        self.energy.eval(z)
    }

    /// The state at rest released from the excitation (inputs zero).
    pub fn initial_state(&self, excitation: &Excitation) -> Result<DVector<f64>, ModelError> {
        let n = self.system.size();
        let k = self.joints();
        if let Some(j) = excitation.joint() {
            if j >= k {
                return Err(ModelError::ExcitationJoint {
                    joint: j + 1,
                    joints: k,
                });
            }
        }
        let q = match *excitation {
            Excitation::TipDeflection { amplitude } => {
                let shape = model::tip_deflection_shape(&self.arm, amplitude)?;
                self.system.coordinates_from_nodal(&shape)
            }
            Excitation::InitialState { .. } => {
                return Err(ModelError::Unsupported(
                    "an initial-state excitation needs the nonlinear model (model = \"nonlinear\")",
                ))
            }
            _ => DVector::zeros(n),
        };
        Ok(self.state_from_physical(&q, &DVector::zeros(n), &DVector::zeros(k)))
    }

    /// Input schedule: `(first sample, joint torques)` segments.
    pub fn schedule(&self, excitation: &Excitation) -> Vec<(u64, DVector<f64>)> {
        let k = self.joints();
        let torque = |j: usize, t: f64| {
            let mut u = DVector::zeros(k);
            u[j] = t;
            u
        };
        match *excitation {
            Excitation::TorquePulse {
                joint,
                torque: t,
                duration,
            } => {
                let end = (duration / self.dt()).round().max(0.0) as u64;
                vec![(0, torque(joint, t)), (end, DVector::zeros(k))]
            }
            Excitation::TorqueStep { joint, torque: t } => vec![(0, torque(joint, t))],
            _ => vec![(0, DVector::zeros(k))],
        }
    }

    /// A stepper at the start of the response to `excitation`.
    pub fn start(&self, excitation: &Excitation) -> Result<Stepper, ModelError> {
        let z0 = self.initial_state(excitation)?;
        Ok(Stepper::new(self, z0, self.schedule(excitation)))
    }

    /// The response to `excitation` over `samples` samples.
    pub fn run(&self, excitation: &Excitation, samples: usize) -> Result<Response, ModelError> {
        let mut stepper = self.start(excitation)?;
        let mut response = Response::new(self.bc(), Layout::joints(self.joints()), samples);
        stepper.advance(self, samples, &mut response)?;
        Ok(response)
    }

    /// The first `count` flexible mode shapes as absolute displacement
    /// along the arm, each normalised to a largest magnitude of 1.
    pub fn mode_shapes(&self, count: usize) -> Vec<crate::engine::ModeShape> {
        let sys = &self.system;
        let b = &self.basis;
        (b.rigid..b.len().min(b.rigid + count))
            .map(|k| {
                let mut q = DVector::zeros(sys.size());
                q.rows_mut(sys.prescribed, sys.free())
                    .copy_from(&b.shapes.column(k));
                let mut y = DVector::zeros(sys.node_field.nrows());
                model::multiply(&sys.node_field, q.as_slice(), y.as_mut_slice());
                let peak = y
                    .iter()
                    .fold(0.0f64, |m, v| if v.abs() > m.abs() { *v } else { m });
                let scale = if peak == 0.0 { 1.0 } else { 1.0 / peak };
                crate::engine::ModeShape {
                    frequency_hz: b.omega[k] / std::f64::consts::TAU,
                    points: sys
                        .node_x
                        .iter()
                        .zip(y.iter())
                        .map(|(x, v)| (*x, v * scale))
                        .collect(),
                }
            })
            .collect()
    }

    /// The physical state-space model `x = [q; q']` (see
    /// [`physical_state_space`]), from every mode of the model (not only
    /// the retained ones).
    pub fn physical_state_space(&self) -> Result<StateSpace, ModelError> {
        let all;
        let basis = if self.basis.discarded.is_empty() && self.basis.retained == self.basis.len() {
            &self.basis
        } else {
            all = modal_basis(&self.system)?;
            &all
        };
        Ok(physical_state_space(&self.system, basis))
    }
}

fn scale(omega: f64) -> f64 {
    if omega > 0.0 {
        omega
    } else {
        1.0
    }
}

/// Outputs of a set of samples, one column per output.
#[derive(Debug, Clone)]
pub struct Response {
    /// The boundary condition that produced it.
    pub bc: BoundaryCondition,
    /// Sample times, s.
    pub time: Vec<f64>,
    /// Output names, [`Layout::names`].
    pub names: Vec<String>,
    /// `columns[i][k]`: output `i` at sample `k`.
    pub columns: Vec<Vec<f64>>,
    /// Total mechanical energy, J.
    pub energy: Vec<f64>,
    layout: Layout,
}

impl Response {
    /// An empty response laid out by `layout`, room for `capacity` samples.
    pub fn new(bc: BoundaryCondition, layout: Layout, capacity: usize) -> Self {
        let names = layout.names();
        Response {
            bc,
            time: Vec::with_capacity(capacity),
            columns: names.iter().map(|_| Vec::with_capacity(capacity)).collect(),
            names,
            energy: Vec::with_capacity(capacity),
            layout,
        }
    }

    /// An empty response with the same outputs.
    #[must_use]
    pub fn empty_like(&self, capacity: usize) -> Self {
        let mut r = Response::new(self.bc, self.layout, capacity);
        for name in &self.names[r.names.len()..] {
            r.add_column(name.clone(), capacity);
        }
        r
    }

    /// Adds a column after the layout's (and those added before), empty:
    /// what a wrapper engine writes beside its inner engine's (a
    /// controller's sensors). The inner engine leaves it alone.
    pub fn add_column(&mut self, name: String, capacity: usize) {
        self.names.push(name);
        self.columns.push(Vec::with_capacity(capacity));
    }

    /// The columns it holds.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Tip position `(x, z)` columns of link `joint`, when the model has them.
    pub fn tip_position(&self, joint: usize) -> Option<(&[f64], &[f64])> {
        let x = self.layout.index(joint, Quantity::TipX, Derivative::Position)?;
        let z = self.layout.index(joint, Quantity::TipZ, Derivative::Position)?;
        Some((&self.columns[x][..], &self.columns[z][..]))
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether it holds no sample.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Room for `more` samples beyond those held, asked of the allocator
    /// (so a response too large to hold is an error, not an abort):
    /// [`ModelError::OutOfMemory`] with the bytes the whole needs.
    pub fn try_reserve(&mut self, more: usize) -> Result<(), ModelError> {
        let columns = self.columns.len() + 2;
        let bytes = more
            .saturating_mul(columns)
            .saturating_mul(std::mem::size_of::<f64>());
        let fail = |_| ModelError::OutOfMemory(bytes);
        self.time.try_reserve_exact(more).map_err(fail)?;
        self.energy.try_reserve_exact(more).map_err(fail)?;
        for c in &mut self.columns {
            c.try_reserve_exact(more).map_err(fail)?;
        }
        Ok(())
    }

    /// Removes every sample, keeping the memory for the next ones.
    pub fn clear(&mut self) {
        self.time.clear();
        self.energy.clear();
        for c in &mut self.columns {
            c.clear();
        }
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.layout.joints
    }

    /// Joint `joint` (0-based) signal.
    ///
    /// # Panics
    /// If the layout has no such column (a joint beyond the arm's, or a
    /// planar quantity of a straight-arm model).
    pub fn signal(&self, joint: usize, quantity: Quantity, derivative: Derivative) -> &[f64] {
        let i = self
            .layout
            .index(joint, quantity, derivative)
            .expect("a column of the response's layout");
        &self.columns[i]
    }

    /// Joint torque (link side), N m.
    pub fn torque(&self, joint: usize) -> &[f64] {
        self.signal(joint, Quantity::Torque, Derivative::Position)
    }

    /// Appends the samples of `other` (same outputs).
    pub fn append(&mut self, other: Response) {
        self.time.extend(other.time);
        self.energy.extend(other.energy);
        for (c, o) in self.columns.iter_mut().zip(other.columns) {
            c.extend(o);
        }
    }

    /// Drops every sample before `keep_from`.
    pub fn drain_front(&mut self, keep_from: usize) {
        let n = keep_from.min(self.len());
        self.time.drain(..n);
        self.energy.drain(..n);
        for c in &mut self.columns {
            c.drain(..n);
        }
    }
}

/// A sampled loop's tick ([`Stepper::advance_ticked`]): called before
/// sample `k` with its state, it returns the torques to hold from `k` on
/// (`None`: keep those held).
pub type Tick<'a> = dyn FnMut(u64, &[f64]) -> Result<Option<Vec<f64>>, ModelError> + 'a;

/// Columns computed per chunk.
const CHUNK: usize = 1024;

/// Streams the response sample by sample, in blocks.
#[derive(Debug, Clone)]
pub struct Stepper {
    buf: DMatrix<f64>,
    /// Valid consecutive columns at the front of `buf` (the last one is the
    /// most recent emitted sample).
    keep: usize,
    /// State of the next sample when it is not `P` times the last one (at
    /// the start, after an input switch, after the state was set).
    pending: Option<DVector<f64>>,
    next_sample: u64,
    schedule: Vec<(u64, DVector<f64>)>,
    /// Joint torques added to the schedule's from the sample they were
    /// set at on ([`Stepper::hold`]: a controller's output).
    held: Option<DVector<f64>>,
    outputs: DMatrix<f64>,
    scratch: DMatrix<f64>,
}

impl Stepper {
    fn new(sim: &Simulator, z0: DVector<f64>, schedule: Vec<(u64, DVector<f64>)>) -> Self {
        let n = sim.state_size();
        let mut stepper = Stepper {
            // Sized at the first advance (by the propagator's block).
            buf: DMatrix::zeros(n, 0),
            keep: 0,
            pending: None,
            next_sample: 0,
            schedule,
            held: None,
            outputs: DMatrix::zeros(0, sim.output.nrows()),
            scratch: DMatrix::zeros(0, 0),
        };
        stepper.set_state(sim, z0);
        stepper
    }

    /// Index of the next sample to be produced.
    pub fn next_sample(&self) -> u64 {
        self.next_sample
    }

    /// The scheduled inputs of `sample` (the last segment begun by then).
    fn scheduled(&self, sample: u64) -> Option<&DVector<f64>> {
        self.schedule
            .iter()
            .rev()
            .find(|(s, _)| *s <= sample)
            .map(|(_, u)| u)
    }

    fn input_at(&self, sample: u64) -> Option<DVector<f64>> {
        match (self.scheduled(sample), &self.held) {
            (Some(u), Some(h)) => Some(u + h),
            (None, Some(h)) => Some(h.clone()),
            (Some(u), None) => Some(u.clone()),
            (None, None) => None,
        }
    }

    /// Writes [`input_at`](Self::input_at)`(sample)` into `u` (left as it
    /// is where there is none), without allocating.
    fn write_inputs(&self, sample: u64, u: &mut [f64]) {
        match (self.scheduled(sample), &self.held) {
            (Some(s), Some(h)) => {
                for ((u, s), h) in u.iter_mut().zip(s.iter()).zip(h.iter()) {
                    *u = s + h;
                }
            }
            (None, Some(v)) | (Some(v), None) => u[..v.len()].copy_from_slice(v.as_slice()),
            (None, None) => {}
        }
    }

    /// Adds joint torques `u` to the scheduled ones from the next sample
    /// on (replacing what an earlier call added): a zero-order hold of a
    /// controller's output.
    pub fn hold(&mut self, sim: &Simulator, u: &[f64]) {
        let z = self.state(sim);
        self.held = Some(DVector::from_column_slice(u));
        self.set_state(sim, z);
    }

    /// The outputs of the next sample, with the inputs it would be
    /// produced with now (call [`hold`](Self::hold) first to change them).
    /// The next state is computed once and kept, so that a [`hold`](Self::hold) and the
    /// [`advance`](Self::advance) after it do not compute it again.
    pub fn peek(&mut self, sim: &Simulator) -> DVector<f64> {
        if self.pending.is_none() {
            self.pending = Some(self.state(sim));
            self.keep = 0;
        }
        &sim.output * self.pending.as_ref().expect("the next state")
    }

    fn next_switch(&self) -> u64 {
        self.schedule
            .iter()
            .map(|(s, _)| *s)
            .find(|s| *s > self.next_sample)
            .unwrap_or(u64::MAX)
    }

    /// Replaces the state of the next sample (inputs taken from the schedule).
    pub fn set_state(&mut self, sim: &Simulator, mut z: DVector<f64>) {
        let nx = sim.plant_states();
        if let Some(u) = self.input_at(self.next_sample) {
            z.rows_mut(nx, u.len()).copy_from(&u);
        }
        self.pending = Some(z);
        self.keep = 0;
    }

    /// The state of the next sample to be produced.
    pub fn state(&self, sim: &Simulator) -> DVector<f64> {
        match &self.pending {
            Some(z) => z.clone(),
            None => sim
                .propagator()
                .step(&self.buf.column(self.keep - 1).into_owned()),
        }
    }

    /// Continues with a new simulator (rebuilt model) from the same physical
    /// state: coordinates and velocities are carried over.
    pub fn rebase(&mut self, old: &Simulator, new: &Simulator) {
        let z = self.state(old);
        let (q, qd) = old.physical(&z);
        let u = DVector::zeros(new.joints());
        let z_new = new.state_from_physical(&q, &qd, &u);
        self.buf = DMatrix::zeros(new.state_size(), 0);
        self.outputs = DMatrix::zeros(0, new.output.nrows());
        self.set_state(new, z_new);
    }

    /// Replaces the input schedule from the next sample on with a pulse of
    /// joint torques `u` lasting `samples` samples, then zero.
    pub fn schedule_pulse(&mut self, sim: &Simulator, u: DVector<f64>, samples: u64) {
        let z = self.state(sim);
        let s = self.next_sample;
        let zero = DVector::zeros(u.len());
        self.schedule = vec![(s, u), (s + samples.max(1), zero)];
        self.set_state(sim, z);
    }

    /// Adds `dz` (plant part) to the state of the next sample.
    pub fn perturb(&mut self, sim: &Simulator, dz: &DVector<f64>) {
        let mut z = self.state(sim);
        let nx = sim.plant_states();
        for i in 0..nx {
            z[i] += dz[i];
        }
        self.set_state(sim, z);
    }

    /// Produces the next `count` samples into `out`. Stops with an error at
    /// the first non-finite value.
    pub fn advance(
        &mut self,
        sim: &Simulator,
        mut count: usize,
        out: &mut Response,
    ) -> Result<(), ModelError> {
        let nx = sim.plant_states();
        let propagator = sim.propagator();
        let block = propagator.block();
        if self.buf.ncols() != block + CHUNK {
            self.buf = DMatrix::zeros(sim.state_size(), block + CHUNK);
            self.outputs = DMatrix::zeros(block + CHUNK, sim.output.nrows());
        }
        while count > 0 {
            let until_switch = self.next_switch() - self.next_sample;
            let n = (count as u64).min(until_switch) as usize;
            let (known, offset) = match self.pending.take() {
                Some(z) => {
                    self.buf.set_column(0, &z);
                    (1, 0)
                }
                None => (self.keep, self.keep),
            };
            let width = self.buf.ncols().min(offset + n);
            propagator.fill(&mut self.buf, known, width);
            let emitted = width - offset;
            self.emit(sim, offset, emitted, out)?;
            count -= emitted;
            let keep = width.min(block);
            let tail = self.buf.columns(width - keep, keep).into_owned();
            self.buf.columns_mut(0, keep).copy_from(&tail);
            self.keep = keep;
            if self.next_sample == self.next_switch_from(self.next_sample - 1) {
                // The input changes at this sample: the next state is P z_last
                // with the new input held from here on.
                let mut z = propagator.step(&self.buf.column(keep - 1).into_owned());
                if let Some(u) = self.input_at(self.next_sample) {
                    z.rows_mut(nx, u.len()).copy_from(&u);
                }
                self.pending = Some(z);
                self.keep = 0;
            }
        }
        Ok(())
    }

    /// Appends the outputs and energies of the states in columns
    /// `offset..offset + emitted` of the buffer, the next samples, to
    /// `out`; an error at the first non-finite one, with nothing appended.
    fn emit(
        &mut self,
        sim: &Simulator,
        offset: usize,
        emitted: usize,
        out: &mut Response,
    ) -> Result<(), ModelError> {
        let nz = self.buf.nrows();
        let zs = &self.buf.as_slice()[offset * nz..(offset + emitted) * nz];
        product_transposed(&sim.output, zs, emitted, &mut self.outputs);
        let first_energy = out.energy.len();
        sim.energy
            .eval_columns(zs, emitted, &mut self.scratch, &mut out.energy);
        let ld = self.outputs.nrows();
        let ys = self.outputs.as_slice().chunks(ld).map(|y| &y[..emitted]);
        let finite = ys.clone().all(all_finite) && all_finite(&out.energy[first_energy..]);
        if !finite {
            out.energy.truncate(first_energy);
            return Err(self.diverged(sim, offset, emitted, out));
        }
        out.time
            .extend((0..emitted).map(|c| (self.next_sample + c as u64) as f64 * sim.dt()));
        for (column, y) in out.columns.iter_mut().zip(ys) {
            column.extend_from_slice(y);
        }
        self.next_sample += emitted as u64;
        Ok(())
    }

    /// Produces the next `count` samples into `out` as
    /// [`advance`](Self::advance) does, calling `tick(k, z_k)` before each
    /// sample `k` with its state `z_k = [x_k; u]` (`u` sample `k`'s
    /// scheduled inputs plus the torques held until then): where it
    /// returns torques, they are held from sample `k` on
    /// ([`hold`](Self::hold)). A sampled controller's loop, one
    /// step at a time without allocating: the states are stepped one by
    /// one ([`Propagator::step_into`]) and their outputs and energies made
    /// a chunk at a time, as in open loop. An error from `tick` ends the
    /// run after the samples before `k`, with `z_k` the next state.
    pub fn advance_ticked(
        &mut self,
        sim: &Simulator,
        mut count: usize,
        out: &mut Response,
        tick: &mut Tick<'_>,
    ) -> Result<(), ModelError> {
        let nx = sim.plant_states();
        let propagator = sim.propagator();
        let block = propagator.block();
        if self.buf.ncols() != block + CHUNK {
            self.buf = DMatrix::zeros(sim.state_size(), block + CHUNK);
            self.outputs = DMatrix::zeros(block + CHUNK, sim.output.nrows());
        }
        let nz = self.buf.nrows();
        while count > 0 {
            // Column 0: the state of the next sample.
            if let Some(z) = self.pending.take() {
                self.buf.set_column(0, &z);
            } else {
                let last = self.keep - 1;
                let (seed, rest) = self.buf.as_mut_slice().split_at_mut(last * nz);
                if last == 0 {
                    let mut next = vec![0.0; nz];
                    propagator.step_into(&rest[..nz], &mut next);
                    rest[..nz].copy_from_slice(&next);
                } else {
                    propagator.step_into(&rest[..nz], &mut seed[..nz]);
                }
            }
            let width = count.min(self.buf.ncols());
            // The first input switch from the next sample on (one at the
            // next sample itself may already be in a pending state:
            // writing it again changes nothing).
            let mut switch = self
                .schedule
                .iter()
                .map(|(s, _)| *s)
                .find(|s| *s >= self.next_sample)
                .unwrap_or(u64::MAX);
            let mut emitted = width;
            let mut failed = None;
            // Out of `self` while the loop writes it and reads the schedule.
            let mut buf = std::mem::replace(&mut self.buf, DMatrix::zeros(0, 0));
            for m in 0..width {
                let k = self.next_sample + m as u64;
                let data = buf.as_mut_slice();
                let (done, rest) = data.split_at_mut(m * nz);
                let z = &mut rest[..nz];
                if m > 0 {
                    propagator.step_into(&done[(m - 1) * nz..], z);
                }
                if !all_finite(z) {
                    // Emitted with it, so that the error names what diverged.
                    emitted = m + 1;
                    break;
                }
                if k == switch {
                    // The scheduled inputs change here: the controller
                    // reads the state with them, as in `advance`.
                    self.write_inputs(k, &mut z[nx..]);
                    switch = self.next_switch_from(k);
                }
                match tick(k, z) {
                    Ok(Some(u)) => {
                        self.held = Some(DVector::from_vec(u));
                        self.write_inputs(k, &mut z[nx..]);
                    }
                    Ok(None) => {}
                    Err(e) => {
                        emitted = m;
                        failed = Some(e);
                        break;
                    }
                }
            }
            self.buf = buf;
            if emitted > 0 {
                self.emit(sim, 0, emitted, out)?;
                count -= emitted;
            }
            if let Some(e) = failed {
                // The state of the sample the tick failed at comes next.
                self.pending = Some(self.buf.column(emitted).into_owned());
                self.keep = 0;
                return Err(e);
            }
            let last = self.buf.column(emitted - 1).into_owned();
            if self.next_switch_from(self.next_sample - 1) == self.next_sample {
                // As in `advance`: the next state, with the inputs that
                // switch at it, is pending, so that `state` sees them.
                let mut z = vec![0.0; nz];
                propagator.step_into(last.as_slice(), &mut z);
                self.write_inputs(self.next_sample, &mut z[nx..]);
                self.pending = Some(DVector::from_vec(z));
                self.keep = 0;
            } else {
                self.buf.set_column(0, &last);
                self.keep = 1;
            }
        }
        Ok(())
    }

    /// The first non-finite output (or energy) among the `emitted` samples
    /// just computed.
    fn diverged(&self, sim: &Simulator, offset: usize, emitted: usize, out: &Response) -> ModelError {
        for c in 0..emitted {
            let time = (self.next_sample + c as u64) as f64 * sim.dt();
            let ys = self.outputs.row(c);
            if let Some(i) = ys.iter().position(|v| !v.is_finite()) {
                return ModelError::NonFinite {
                    what: out.names[i].clone(),
                    time,
                };
            }
            if !sim.energy(self.buf.column(offset + c).as_slice()).is_finite() {
                return ModelError::NonFinite {
                    what: "energy".into(),
                    time,
                };
            }
        }
        ModelError::NonFinite {
            what: "a sum of outputs (overflow)".into(),
            time: self.next_sample as f64 * sim.dt(),
        }
    }

    fn next_switch_from(&self, sample: u64) -> u64 {
        self.schedule
            .iter()
            .map(|(s, _)| *s)
            .find(|s| *s > sample)
            .unwrap_or(u64::MAX)
    }
}

/// Builds the kinematic maps and the modal realisation.
fn modal_realisation(sys: &SecondOrder, basis: &ModalBasis) -> (StateSpace, Kinematics) {
    let n = sys.size();
    let p = sys.prescribed;
    let nf = sys.free();
    let nm = basis.len();
    let k = sys.joints();
    let nx = 2 * p + 2 * nm;
    let nxu = nx + k;
    let (ip, ipv, ie, iev, iu) = (0, p, 2 * p, 2 * p + nm, nx);
    let phi = &basis.shapes;

    // q_p'' over [x; u]
    let mut qp_dd = DMatrix::zeros(p, nxu);
    for i in 0..p {
        let r = sys.reference_inertia[i];
        qp_dd[(i, ipv + i)] = -sys.reference_friction[i] / r;
        qp_dd[(i, iu + i)] = 1.0 / r;
    }
    // eta'' over [x; u]
    let mut eta_dd = DMatrix::zeros(nm, nxu);
    for kk in basis.rigid..nm {
        eta_dd[(kk, ie + kk)] = -basis.omega[kk];
    }
    eta_dd.view_mut((0, iev), (nm, nm)).copy_from(&(-&basis.damping));
    let bf = sys.input.rows(p, nf);
    eta_dd
        .view_mut((0, iu), (nm, k))
        .copy_from(&(phi.transpose() * bf));
    if p > 0 {
        let mfp = dense_block(&sys.mass, (p, 0), (nf, p));
        eta_dd -= phi.transpose() * mfp * &qp_dd;
    }

    let mut q = DMatrix::zeros(n, nxu);
    let mut qd = DMatrix::zeros(n, nxu);
    let mut qdd = DMatrix::zeros(n, nxu);
    for i in 0..p {
        q[(i, ip + i)] = 1.0;
        qd[(i, ipv + i)] = 1.0;
    }
    qdd.rows_mut(0, p).copy_from(&qp_dd);
    for kk in 0..nm {
        let s = scale(basis.omega[kk]);
        for r in 0..nf {
            q[(p + r, ie + kk)] = phi[(r, kk)] / s;
            qd[(p + r, iev + kk)] = phi[(r, kk)];
        }
    }
    qdd.rows_mut(p, nf).copy_from(&(phi * &eta_dd));

    // d/dt x
    let mut ab = DMatrix::zeros(nx, nxu);
    for i in 0..p {
        ab[(ip + i, ipv + i)] = 1.0;
    }
    ab.rows_mut(ipv, p).copy_from(&qp_dd);
    for kk in 0..nm {
        ab[(ie + kk, iev + kk)] = scale(basis.omega[kk]);
    }
    ab.rows_mut(iev, nm).copy_from(&eta_dd);

    let kin = Kinematics { q, qd, qdd };
    let (mut c, d) = outputs(sys, &kin, nx);
    // A rigid (hinge) mode bends no link: its elastic deflection is zero
    // exactly, and is set so. Left as computed, the round-off of the mode
    // shape (about 1e-16 of its size) times the rigid coordinates, which
    // grow without bound under a torque, would show as a slowly growing
    // elastic deflection.
    for (i, (j, col)) in Layout::joints(k).columns().enumerate() {
        if col.quantity != Quantity::ElasticDeflection || basis.rigid == 0 {
            continue;
        }
        match col.derivative {
            Derivative::Position | Derivative::Velocity => {
                for kk in 0..basis.rigid {
                    c[(i, ie + kk)] = 0.0;
                    c[(i, iev + kk)] = 0.0;
                }
            }
            Derivative::Acceleration => {
                // w'' = e_p q_p'' + (e_f Phi) eta'', the rigid entries of
                // e_f Phi being zero.
                let mut modal = sys.elastic_tip.row(j).columns(p, nf) * phi;
                modal.columns_mut(0, basis.rigid).fill(0.0);
                let row = sys.elastic_tip.row(j).columns(0, p) * &qp_dd + modal * &eta_dd;
                c.row_mut(i).copy_from(&row.columns(0, nx));
            }
        }
    }
    let mut states = Vec::new();
    for i in 0..p {
        states.push(sys.dof_names[i].clone());
    }
    for i in 0..p {
        states.push(format!("{}_vel", sys.dof_names[i]));
    }
    let mode_name = |kk: usize| {
        if kk < basis.retained {
            format!("mode{}", kk + 1)
        } else {
            format!("static{}", kk + 1 - basis.retained)
        }
    };
    for kk in 0..nm {
        states.push(format!("{}_p", mode_name(kk)));
    }
    for kk in 0..nm {
        states.push(format!("{}_vel", mode_name(kk)));
    }
    let ss = StateSpace {
        a: ab.columns(0, nx).into_owned(),
        b: ab.columns(nx, k).into_owned(),
        c,
        d,
        states,
        inputs: (1..=k).map(|j| format!("tau{j}")).collect(),
        outputs: output_names(k),
    };
    (ss, kin)
}

/// The energy `1/2 q'^T M q' + 1/2 q^T K q` as a quadratic form of the
/// augmented modal state `[q_p, q_p', p, eta', u]` (`inputs` inputs), from
/// the modal identities `Phi^T M Phi = I`, `Phi^T K Phi = Omega^2` rather
/// than from products of the physical maps (whose round-off grows with the
/// stiffness spectrum): `1/2 sum p_k^2 + 1/2 sum eta'_k^2`, plus the
/// prescribed joints' `1/2 q_p'^T M_pp q_p' + q_p'^T M_pf Phi eta'` (and
/// their stiffness terms, zero for joint angles, which do not bend a link).
fn modal_energy(sys: &SecondOrder, basis: &ModalBasis, inputs: usize) -> DMatrix<f64> {
    let p = sys.prescribed;
    let nf = sys.free();
    let nm = basis.len();
    let nx = 2 * p + 2 * nm;
    let (ipv, ie, iev) = (p, 2 * p, 2 * p + nm);
    let mut q = DMatrix::zeros(nx + inputs, nx + inputs);
    for kk in 0..nm {
        if kk >= basis.rigid {
            q[(ie + kk, ie + kk)] = 1.0;
        }
        q[(iev + kk, iev + kk)] = 1.0;
    }
    if p > 0 {
        q.view_mut((ipv, ipv), (p, p))
            .copy_from(&dense_block(&sys.mass, (0, 0), (p, p)));
        q.view_mut((0, 0), (p, p))
            .copy_from(&dense_block(&sys.stiffness, (0, 0), (p, p)));
        let cross = dense_block(&sys.mass, (0, p), (p, nf)) * &basis.shapes;
        q.view_mut((ipv, iev), (p, nm)).copy_from(&cross);
        q.view_mut((iev, ipv), (nm, p)).copy_from(&cross.transpose());
        // K_pf: q_p against the modal displacement eta = p / omega.
        let kpf = dense_block(&sys.stiffness, (0, p), (p, nf)) * &basis.shapes;
        for kk in 0..nm {
            let s = scale(basis.omega[kk]);
            for i in 0..p {
                q[(i, ie + kk)] = kpf[(i, kk)] / s;
                q[(ie + kk, i)] = kpf[(i, kk)] / s;
            }
        }
    }
    q
}

/// Output matrices `(C, D)` from the kinematic maps over `[x; u]`, one
/// row per column of [`Layout::joints`].
fn outputs(sys: &SecondOrder, kin: &Kinematics, nx: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let k = sys.joints();
    let p = sys.prescribed;
    let nxu = kin.q.ncols();
    let layout = Layout::joints(k);
    let mut rows = DMatrix::zeros(layout.len(), nxu);
    for (i, (j, c)) in layout.columns().enumerate() {
        let map = match c.quantity {
            Quantity::JointAngle => &sys.joint_angle,
            Quantity::ElasticDeflection => &sys.elastic_tip,
            Quantity::AbsoluteDisplacement => &sys.absolute_tip,
            Quantity::Torque => {
                let torque = if j < p {
                    // Servo torque: the prescribed coordinate's row of the
                    // equations of motion, M_j. q'' + b_j q_j'.
                    dense_block(&sys.mass, (j, 0), (1, sys.size())) * &kin.qdd
                        + kin.qd.row(j) * sys.reference_friction[j]
                } else {
                    // The commanded torque, plus the servo's own
                    // -kp theta_j - kd theta_j' (zero but under `servo`).
                    let mut t = RowDVector::zeros(nxu);
                    t[nx + j] = 1.0;
                    let s = sys.servo[j];
                    t - sys.joint_angle.row(j) * (&kin.q * s.kp + &kin.qd * s.kd)
                };
                rows.set_row(i, &torque);
                continue;
            }
            Quantity::TipX | Quantity::TipZ => unreachable!("a straight-arm layout has no planar columns"),
        };
        let state = match c.derivative {
            Derivative::Position => &kin.q,
            Derivative::Velocity => &kin.qd,
            Derivative::Acceleration => &kin.qdd,
        };
        // The output rows touch a few coordinates (a joint's two slopes,
        // a tip's deflection): sum their rows of the map rather than
        // multiply by the whole dense row.
        let mut row = RowDVector::zeros(nxu);
        for (c, a) in map.row(j).iter().enumerate() {
            if *a != 0.0 {
                row += state.row(c) * *a;
            }
        }
        rows.set_row(i, &row);
    }
    (rows.columns(0, nx).into_owned(), rows.columns(nx, k).into_owned())
}

/// The state-space model in physical coordinates, `x = [q; q']`.
///
/// ```text
/// q_p'' = R^-1 (u - b q_p')
/// q_f'' = M_ff^-1 (B_f u - C_ff q_f' - K_ff q_f - M_fp q_p''),
/// C_ff = M_ff Phi D Phi^T M_ff   (hub friction plus structural damping)
/// ```
pub fn physical_state_space(sys: &SecondOrder, basis: &ModalBasis) -> StateSpace {
    let n = sys.size();
    let p = sys.prescribed;
    let nf = sys.free();
    let k = sys.joints();
    let nx = 2 * n;
    let nxu = nx + k;
    let mff = dense_block(&sys.mass, (p, p), (nf, nf));
    let kff = dense_block(&sys.stiffness, (p, p), (nf, nf));
    let mphi = &mff * &basis.shapes;
    let cff = &mphi * &basis.damping * mphi.transpose();
    // M_ff^-1 = Phi Phi^T (mass-normalised modes).
    let minv = &basis.shapes * basis.shapes.transpose();

    let mut qp_dd = DMatrix::zeros(p, nxu);
    for i in 0..p {
        let r = sys.reference_inertia[i];
        qp_dd[(i, n + i)] = -sys.reference_friction[i] / r;
        qp_dd[(i, nx + i)] = 1.0 / r;
    }
    let mut force = DMatrix::zeros(nf, nxu);
    force.view_mut((0, p), (nf, nf)).copy_from(&(-&kff));
    force.view_mut((0, n + p), (nf, nf)).copy_from(&(-&cff));
    force.view_mut((0, nx), (nf, k)).copy_from(&sys.input.rows(p, nf));
    if p > 0 {
        force -= dense_block(&sys.mass, (p, 0), (nf, p)) * &qp_dd;
    }
    let qf_dd = minv * force;

    let mut q = DMatrix::zeros(n, nxu);
    let mut qd = DMatrix::zeros(n, nxu);
    let mut qdd = DMatrix::zeros(n, nxu);
    for i in 0..n {
        q[(i, i)] = 1.0;
        qd[(i, n + i)] = 1.0;
    }
    qdd.rows_mut(0, p).copy_from(&qp_dd);
    qdd.rows_mut(p, nf).copy_from(&qf_dd);
    let mut ab = DMatrix::zeros(nx, nxu);
    ab.rows_mut(0, n).copy_from(&qd.rows(0, n));
    ab.rows_mut(n, n).copy_from(&qdd);
    let kin = Kinematics { q, qd, qdd };
    let (c, d) = outputs(sys, &kin, nx);
    let mut states = sys.dof_names.clone();
    states.extend(sys.dof_names.iter().map(|s| format!("{s}_vel")));
    StateSpace {
        a: ab.columns(0, nx).into_owned(),
        b: ab.columns(nx, k).into_owned(),
        c,
        d,
        states,
        inputs: (1..=k).map(|j| format!("tau{j}")).collect(),
        outputs: output_names(k),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The energies of a block of samples, eight at a time, are bit for
    /// bit the plain sums of each sample (`Iterator::sum`, the order the
    /// stepper used before): at block widths that leave a remainder, with
    /// cross terms, and for a zero state (whose energy keeps its sign of
    /// zero).
    #[test]
    fn blocked_energies_are_the_plain_sums() {
        let n = 23;
        let q = DMatrix::from_fn(n, n, |i, j| {
            let d = if i == j { 1.0 + 0.3 * i as f64 } else { 0.0 };
            let off = if (i < 3 || j < 3) && i != j {
                0.01 * ((i * 7 + j * 3) % 5) as f64
            } else {
                0.0
            };
            d + off
        });
        let quad = Quadratic::from_dense(&q);
        assert!(!quad.rows.is_empty(), "no cross terms to check");
        for m in [1, 7, 8, 19, 64] {
            let mut z = DMatrix::from_fn(n, m, |i, j| {
                ((i * 13 + j * 29) % 31) as f64 * 0.37 - 5.0 + 1e-3 * j as f64
            });
            z.column_mut(m / 2).fill(0.0);
            let (mut scratch, mut got) = (DMatrix::zeros(0, 0), Vec::new());
            quad.eval_columns(z.as_slice(), m, &mut scratch, &mut got);
            product_transposed(&quad.off, z.as_slice(), m, &mut scratch);
            for c in 0..m {
                let col = z.column(c);
                let d: f64 = quad.diag.iter().zip(col.iter()).map(|(d, x)| d * x * x).sum();
                let cross: f64 = quad
                    .rows
                    .iter()
                    .enumerate()
                    .map(|(j, i)| col[*i] * scratch[(c, j)])
                    .sum();
                let want = d + cross;
                assert_eq!(
                    got[c].to_bits(),
                    want.to_bits(),
                    "m = {m}, sample {c}: {} vs {want}",
                    got[c]
                );
            }
        }
    }

    /// The transposed product is `(c z)^T` into the first rows of a taller
    /// `out` (the rest untouched), at the shapes the stepper meets (wider
    /// and narrower than the kernel's panels, an empty model): entrywise
    /// the same dot products as nalgebra's `c * z`, to 1e-15 of the
    /// largest entry (the kernels may differ in their last bits).
    #[test]
    fn the_transposed_product_is_the_product_transposed() {
        for (p, n, m) in [(32, 105, 1024), (7, 9, 3), (1, 1, 1), (6, 0, 5), (3, 70, 65)] {
            let c = DMatrix::from_fn(p, n, |i, j| ((3 * i + 7 * j) % 11) as f64 - 5.0 + 0.1 * j as f64);
            let z = DMatrix::from_fn(n, m, |i, j| ((i * 13 + j * 5) % 17) as f64 * 0.25 - 2.0);
            let mut out = DMatrix::from_element(m + 3, p, 7.0);
            product_transposed(&c, z.as_slice(), m, &mut out);
            let want = (&c * &z).transpose();
            let scale = want.abs().max().max(1.0);
            for i in 0..m {
                for o in 0..p {
                    assert!(
                        (out[(i, o)] - want[(i, o)]).abs() <= 1e-15 * scale,
                        "{p}x{n}x{m} at ({i}, {o})"
                    );
                }
            }
            assert!(
                out.rows(m, 3).iter().all(|v| *v == 7.0),
                "{p}x{n}x{m}: rows past m written"
            );
        }
    }
}
