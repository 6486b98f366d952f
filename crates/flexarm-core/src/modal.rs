//! Modal analysis of a [`SecondOrder`] model.
//!
//! ```text
//! K_ff phi = omega^2 M_ff phi          (free partition, generalized symmetric)
//! M_ff = L L^T,  L^-1 K_ff L^-T = U diag(omega^2) U^T,  Phi = L^-T U
//! Phi^T M_ff Phi = I,  Phi^T K_ff Phi = diag(omega^2)
//! D = Phi^T C_hub Phi + D_struct       (modal damping matrix)
//!   D_struct = diag(2 zeta omega_k) on flexible modes       (modal ratio)
//!            = alpha I + beta diag(omega^2) on every mode    (Rayleigh)
//! ```
//!
//! Damped eigenvalues are those of the first-order state matrix
//! `[[0, I], [-Omega^2, -D]]`, exact for non-proportional damping (hub
//! friction couples the modes). When `D` is diagonal they are computed per
//! mode in closed form. Hub friction is low-rank, `D = D_0 + F F^T` with
//! `D_0` diagonal and `F` (`n x k`, one column `sqrt(b_j) Phi^T r_j` per
//! joint), so each eigenvalue near mode `i` is a root of the scalar secular
//! function (matrix determinant lemma on `det(s^2 + s D + Omega^2)`)
//!
//! ```text
//! g_i(s) = p_i(s) + s F_i A_i(s)^-1 F_i^T,   p_j(s) = s^2 + s d0_j + omega_j^2
//! A_i(s) = I_k + s sum_{j != i} F_j^T F_j / p_j(s)
//! ```
//!
//! found by Newton's method from the uncoupled eigenvalue (O(n k^2) per
//! step instead of the O(n^3) dense eigensolver). If any root fails to
//! converge, is real, or repeats another, the dense eigensolver is used.
//!
//! [`truncated_basis`] is the basis of the time response: on a large model
//! only the modes up to the cutoff are found (shift-invert Lanczos,
//! [`crate::eigen`]), and the static response of the others is kept as a
//! few static-correction modes (docs/physics.md §10).

use nalgebra::{Complex, DMatrix, DVector, Matrix3, Vector3};

type C64 = Complex<f64>;

use crate::eigen::{lowest_modes, residual_flexibility, SparsePencil};
use crate::error::ModelError;
use crate::model::{dense_block, trailing_block, SecondOrder, Servo, Structural};
use nalgebra_sparse::CscMatrix;

/// Mass-normalised modes of the free coordinates.
#[derive(Debug, Clone)]
pub struct ModalBasis {
    /// Natural angular frequencies, rad/s, ascending; rigid modes are 0.
    pub omega: Vec<f64>,
    /// Mode shapes (columns) over the free coordinates, `Phi^T M Phi = I`.
    pub shapes: DMatrix<f64>,
    /// The first `rigid` modes have zero frequency.
    pub rigid: usize,
    /// Modal damping matrix `Phi^T C Phi = D_0 + F F^T`, 1/s.
    pub damping: DMatrix<f64>,
    /// Diagonal structural part `D_0`, 1/s.
    structural: Vec<f64>,
    /// Rows `F_j` of `F` padded to three joints, and their outer products.
    rows: Vec<Vector3<f64>>,
    outer: Vec<Matrix3<f64>>,
    /// The first `retained` columns are natural modes; the rest are the
    /// static-correction modes of the truncation (docs/physics.md §10).
    pub retained: usize,
    /// Natural angular frequencies (rad/s) of the modes known but not
    /// retained (above the cutoff), ascending.
    pub discarded: Vec<f64>,
    /// The structural damping rule (for the modes not retained).
    rule: Option<Structural>,
}

/// One mode as reported: undamped natural frequency and the damped
/// eigenvalues (poles) of the state matrix that belong to it.
///
/// An underdamped mode owns one complex pair `lambda`; an overdamped one
/// owns two real poles, reported as real: `damping_ratio` is then 1 (the
/// `-Re/|lambda|` of each real pole, as the root locus gives it), there is
/// no damped frequency, and `time_constants_s` holds `-1/s` of both.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mode {
    /// Undamped natural frequency, Hz (0 for rigid modes).
    pub frequency_hz: f64,
    /// `-Re(lambda)/|lambda|` of the mode's pole (0 for rigid modes, 1 for
    /// an overdamped one).
    pub damping_ratio: f64,
    /// `Im(lambda)/(2 pi)`, Hz: the frequency a free vibration shows (0
    /// for an overdamped mode).
    pub damped_frequency_hz: f64,
    /// Whether it is a zero-frequency (rigid-body) mode.
    pub rigid: bool,
    /// Whether the time response keeps it (it is below the cutoff).
    pub retained: bool,
    /// An overdamped mode's two real poles `s` as time constants `-1/s`,
    /// seconds, slower first; `None` for an underdamped or rigid mode.
    pub time_constants_s: Option<[f64; 2]>,
}

impl Mode {
    /// A rigid (zero-frequency) mode.
    pub fn rigid_mode() -> Mode {
        Mode {
            frequency_hz: 0.0,
            damping_ratio: 0.0,
            damped_frequency_hz: 0.0,
            rigid: true,
            retained: true,
            time_constants_s: None,
        }
    }

    /// The mode of undamped angular frequency `omega` (rad/s) owning
    /// `poles`: one complex pole (`Im > 0`) or two real ones. Any other
    /// set gives the mode without damping.
    pub fn from_poles(omega: f64, poles: &[Complex<f64>]) -> Mode {
        let tau = std::f64::consts::TAU;
        let mut mode = Mode {
            frequency_hz: omega / tau,
            damping_ratio: 0.0,
            damped_frequency_hz: omega / tau,
            rigid: false,
            retained: true,
            time_constants_s: None,
        };
        match poles {
            [l] if l.im > 0.0 => {
                mode.damping_ratio = -l.re / l.norm();
                mode.damped_frequency_hz = l.im / tau;
            }
            [a, b] if a.im == 0.0 && b.im == 0.0 => {
                let (slow, fast) = if a.re.abs() <= b.re.abs() {
                    (a.re, b.re)
                } else {
                    (b.re, a.re)
                };
                mode.damping_ratio = 1.0;
                mode.damped_frequency_hz = 0.0;
                mode.time_constants_s = Some([-1.0 / slow, -1.0 / fast]);
            }
            _ => {}
        }
        mode
    }
}

fn free_block(m: &CscMatrix<f64>, p: usize) -> DMatrix<f64> {
    let n = m.nrows() - p;
    dense_block(m, (p, p), (n, n))
}

/// Eigenvalues (ascending) and mass-normalised eigenvectors of the
/// symmetric pencil `(k, m)`, `m` positive definite: `k phi = lambda m phi`.
pub fn generalized_symmetric(
    m: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
    let l = m
        .clone()
        .cholesky()
        .ok_or(ModelError::MassNotPositiveDefinite("free partition"))?
        .l();
    let y = l
        .solve_lower_triangular(k)
        .ok_or(ModelError::Singular("mass factor"))?;
    let mut a = l
        .solve_lower_triangular(&y.transpose())
        .ok_or(ModelError::Singular("mass factor"))?;
    a = (&a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let n = order.len();
    let mut u = DMatrix::zeros(n, n);
    for (c, &i) in order.iter().enumerate() {
        u.set_column(c, &eig.eigenvectors.column(i));
    }
    let shapes = l
        .transpose()
        .solve_upper_triangular(&u)
        .ok_or(ModelError::Singular("mass factor"))?;
    Ok((order.iter().map(|&i| eig.eigenvalues[i]).collect(), shapes))
}

/// Modes of the free partition of `sys`.
pub fn modal_basis(sys: &SecondOrder) -> Result<ModalBasis, ModelError> {
    if let Some(basis) = servo_basis(sys, f64::INFINITY)? {
        return Ok(basis);
    }
    let p = sys.prescribed;
    let m = free_block(&sys.mass, p);
    let k = free_block(&sys.stiffness, p);
    let (lambda, shapes) = dense_modes(sys, &m, &k)?;
    let hub_factor = hub_factor(sys, &shapes);
    Ok(assemble(
        &lambda,
        sys.rigid_modes,
        sys.structural,
        &hub_factor,
        shapes,
    ))
}

/// Every mode of the free partition by the dense eigensolver, refined by
/// the model's exact flexibility where it has one ([`refine`]).
fn dense_modes(
    sys: &SecondOrder,
    m: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
    let (lambda, shapes) = generalized_symmetric(m, k)?;
    Ok(match sys.exact_inverse() {
        Some(inverse) => refine(
            &trailing_block(&sys.mass, sys.prescribed),
            sys.rigid_modes,
            inverse.as_ref(),
            &shapes,
        )
        .unwrap_or((lambda, shapes)),
        None => (lambda, shapes),
    })
}

/// Every mode again from the exact flexibility `F = K^-1` (beam statics,
/// [`SecondOrder::exact_inverse`]), in the basis of the dense solver's
/// modes `shapes` (all of them): `Phi^T M F M Phi`, whose eigenvalues are
/// `1 / lambda`, solved by Jacobi's method ([`crate::jacobi`]).
///
/// Why: the dense solver works on the stored `K`, whose entries of size
/// `EI / h^3` carry an ulp of error each, and finds every eigenvalue to
/// about `eps lambda_max` absolute: the first mode of a single link at 64
/// elements came out 4e-8 below the continuum, which no consistent-mass
/// model can be. In the basis of its own (nearly exact) modes the
/// flexibility is nearly diagonal, graded from `1 / lambda_1` down to
/// `1 / lambda_max`, and Jacobi's method finds each of its eigenvalues to
/// a few ulps of itself: the low modes as exactly as statics allows, the
/// high ones as exactly as before. The hinged arm's rigid modes are the
/// exact ones of its flexibility (`F` leaves them out), put first; the
/// flexible shapes are made `M`-orthogonal to them. `None` (keep the dense
/// solver's) if the basis is not complete or a step breaks down.
fn refine(
    mass: &CscMatrix<f64>,
    rigid: usize,
    inverse: &dyn crate::eigen::Inverse,
    shapes: &DMatrix<f64>,
) -> Option<(Vec<f64>, DMatrix<f64>)> {
    let times = |x: &DMatrix<f64>| crate::eigen::times(mass, x);
    let n = shapes.nrows();
    if shapes.ncols() != n {
        return None;
    }
    let r = match inverse.rigid_modes() {
        Some(r) if r.ncols() == rigid => r.clone(),
        None if rigid == 0 => DMatrix::zeros(n, 0),
        _ => return None,
    };
    let mut phi = shapes.columns(rigid, n - rigid).into_owned();
    let mut mphi = times(&phi);
    if rigid > 0 {
        // M-orthogonal to the exact rigid modes (twice, against round-off),
        // then M-orthonormal again.
        let mr = times(&r);
        for _ in 0..2 {
            let c = mr.tr_mul(&phi);
            phi -= &r * &c;
            mphi -= &mr * c;
        }
        let gram = phi.tr_mul(&mphi);
        let l = ((&gram + gram.transpose()) * 0.5).cholesky()?.l();
        phi = l.solve_lower_triangular(&phi.transpose())?.transpose();
        mphi = l.solve_lower_triangular(&mphi.transpose())?.transpose();
    }
    let mut y = mphi.clone();
    for mut col in y.column_iter_mut() {
        inverse.solve(col.as_mut_slice());
    }
    let f = mphi.tr_mul(&y);
    let (flexible, shapes) = flexibility_modes(&((&f + f.transpose()) * 0.5), &phi)?;
    let mut out = DMatrix::zeros(n, n);
    out.columns_mut(0, rigid).copy_from(&r);
    out.columns_mut(rigid, n - rigid).copy_from(&shapes);
    let mut lambda = vec![0.0; rigid];
    lambda.extend(flexible);
    Some((lambda, out))
}

/// The modes of a flexibility `f` given in the `M`-orthonormal `basis`
/// (`f = basis^T M K^-1 M basis`): its eigenvalues `1 / lambda` by Jacobi's
/// method, returned as `lambda` ascending with the shapes `basis V`.
/// `None` if Jacobi's method fails or an eigenvalue is not positive.
fn flexibility_modes(f: &DMatrix<f64>, basis: &DMatrix<f64>) -> Option<(Vec<f64>, DMatrix<f64>)> {
    let (theta, v) = crate::jacobi::symmetric_eigen(f)?;
    if theta.iter().any(|t| t.is_nan() || *t <= 0.0) {
        return None;
    }
    let mut order: Vec<usize> = (0..theta.len()).collect();
    order.sort_by(|&a, &b| theta[b].total_cmp(&theta[a]));
    let mut shapes = DMatrix::zeros(basis.nrows(), order.len());
    for (c, &i) in order.iter().enumerate() {
        shapes.set_column(c, &(basis * v.column(i)));
    }
    Some((order.iter().map(|&i| 1.0 / theta[i]).collect(), shapes))
}

/// The servo condition's modes when every joint has a spring (`kp > 0`):
/// the Rayleigh-Ritz projection of the servo stiffness onto pinned-free's
/// basis (its hinges' exact rigid modes, its flexible modes by statics,
/// and, at a finite cutoff, the static-correction modes of the joint
/// torques, which are the springs' loads: so every static response stays
/// exact), solved through its exact inverse (docs/physics.md §10.4).
///
/// In that basis (`M = I`) the stiffness is `A = diag(0, Lambda_f) + G P
/// G^T`, `G` the joint angles of the basis (rigid rows `G_r`, `k x k` and
/// invertible; flexible rows `G_f`), `P = diag(kp)`. With `z = G^T y`, `y_r
/// = G_r^-T (z - G_f^T y_f)`, the energy is `z^T P z + y_f^T Lambda_f y_f`,
/// so `A^-1 = B B^T`, `B = [[G_r^-T P^-1/2, -G_r^-T G_f^T Lambda_f^-1/2],
/// [0, Lambda_f^-1/2]]`: a sum of positive terms, with no cancellation for
/// any `kp`. Its eigenvalues `1 / omega^2` by Jacobi's method are accurate
/// relative to each one: the huge `1 / kp` of a soft servo's joints and the
/// flexible modes' beside them (the dense solver on the stored `K` left a
/// soft mode 77 times too high, and a soft servo at 128 elements failed to
/// factor), and the flexible modes of a stiff one (`B` then nearly drops
/// rank `k`, and the low modes are the largest eigenvalues).
///
/// `None` for another condition, or when a joint has no spring (a hinge:
/// the stored-`K` solvers are used).
fn servo_basis(sys: &SecondOrder, max_frequency_hz: f64) -> Result<Option<ModalBasis>, ModelError> {
    let k = sys.joints();
    if sys.servo.iter().any(|s| s.kp.is_nan() || s.kp <= 0.0) || sys.prescribed != 0 {
        return Ok(None);
    }
    let Some(hinged) = sys.unsprung() else {
        return Ok(None);
    };
    let pinned = truncated_basis(&hinged, max_frequency_hz)?;
    if pinned.rigid != k {
        return Ok(None);
    }
    let q = &pinned.shapes;
    let m = q.ncols();
    // Joint angles of the basis, m x k.
    let g = q.tr_mul(&sys.joint_angle.transpose());
    let gr_inv_t = g
        .rows(0, k)
        .transpose()
        .try_inverse()
        .ok_or(ModelError::Singular("joint angles of the rigid modes"))?;
    let mut b = DMatrix::zeros(m, m);
    for j in 0..k {
        let scale = 1.0 / sys.servo[j].kp.sqrt();
        b.view_mut((0, j), (k, 1))
            .copy_from(&(gr_inv_t.column(j) * scale));
    }
    let coupling = -&gr_inv_t * g.rows(k, m - k).transpose();
    for c in k..m {
        let w = pinned.omega[c];
        if w.is_nan() || w <= 0.0 {
            return Err(ModelError::Singular("flexible modes of the hinged arm"));
        }
        b.view_mut((0, c), (k, 1))
            .copy_from(&(coupling.column(c - k) / w));
        b[(c, c)] = 1.0 / w;
    }
    let (lambda, shapes) =
        flexibility_modes(&(&b * b.transpose()), q).ok_or(ModelError::Singular("servo flexibility"))?;
    // With every pinned-free mode in the basis the projection is exact:
    // every servo mode is a natural mode, kept and reported (a stiff
    // servo's highest modes above the cutoff too). Else those above the
    // cutoff stand in for the dropped ones, as static-correction modes.
    let complete = pinned.retained == m && pinned.discarded.is_empty();
    let cut = (std::f64::consts::TAU * max_frequency_hz).powi(2);
    let kept = if complete {
        m
    } else {
        lambda.iter().filter(|l| **l <= cut).count()
    };
    let factor = hub_factor(sys, &shapes);
    let mut basis = assemble(&lambda, 0, sys.structural, &factor, shapes);
    basis.retained = kept;
    Ok(Some(basis))
}

/// `F` with `Phi^T C_hub Phi = F F^T`: `C_hub = sum_j b_j r_j r_j^T` over
/// the joints the model leaves free, so `F_j = sqrt(b_j) Phi^T r_j`.
fn hub_factor(sys: &SecondOrder, shapes: &DMatrix<f64>) -> DMatrix<f64> {
    let p = sys.prescribed;
    let nf = sys.free();
    let k = sys.joints();
    let mut factor = DMatrix::zeros(shapes.ncols(), k);
    for j in 0..k {
        let r = sys.joint_angle.row(j).columns(p, nf).transpose();
        let b = sys.joint_friction[j];
        if b > 0.0 {
            factor.set_column(j, &(shapes.transpose() * &r * b.sqrt()));
        }
    }
    factor
}

/// Free coordinates at or below which modes are found by the dense
/// eigensolver (all of them); above, by shift-invert Lanczos.
pub const DENSE_LIMIT: usize = 150;

/// Natural modes above the cutoff found (and reported) besides the
/// retained ones by the Lanczos solver.
pub const REPORTED_BEYOND: usize = 6;

/// The default cutoff of the time response: twenty times the sample rate,
/// Hz. A mode that far above the rate the inputs change at responds
/// quasi-statically (its static correction is exact) and is not resolved
/// by the samples anyway.
pub fn default_cutoff_hz(dt: f64) -> f64 {
    20.0 / dt
}

/// The loads whose static response the truncation keeps exact (columns
/// over the free coordinates): each joint torque, each prescribed joint's
/// frame acceleration (`M_fp`), and a force at the last tip (the
/// tip-deflection excitation's load).
fn correction_loads(sys: &SecondOrder) -> DMatrix<f64> {
    let p = sys.prescribed;
    let nf = sys.free();
    let k = sys.joints();
    let mut cols: Vec<DVector<f64>> = Vec::new();
    for j in 0..k {
        let c = sys.input.column(j).rows(p, nf).into_owned();
        if c.amax() > 0.0 {
            cols.push(c);
        }
    }
    for j in 0..p {
        cols.push(dense_block(&sys.mass, (p, j), (nf, 1)).column(0).into_owned());
    }
    cols.push(sys.absolute_tip.row(k - 1).columns(p, nf).transpose());
    DMatrix::from_columns(&cols)
}

/// The mass coupling of each prescribed (held) joint to the free
/// coordinates, `M_fp` (columns): the held joint's reaction torque at an
/// instant is `M_pf q_f''`, and right after a step of the load `q_f'' =
/// M_ff^-1 (f - K q)` has every mode in it. With the dropped part of
/// `M_ff^-1 M_fp` in the basis, `M_pf Phi Phi^T (f - K q)` is that torque
/// exactly: the servo torque at the release of a tip deflection is `-F L`
/// to round-off (the rigid rotation `x` is what `M_ff^-1 M_fp` is, in
/// Hermite elements), where the truncated basis left it 6.5e-5 of its
/// peak off on a strip of 32 elements (docs/physics.md §10.3).
fn frame_loads(sys: &SecondOrder) -> DMatrix<f64> {
    let p = sys.prescribed;
    dense_block(&sys.mass, (p, 0), (sys.free(), p))
}

/// `a` with the columns of `b` after its own.
fn append_columns(a: DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    if b.ncols() == 0 {
        return a;
    }
    let n = a.ncols();
    let mut out = a.resize_horizontally(n + b.ncols(), 0.0);
    out.columns_mut(n, b.ncols()).copy_from(b);
    out
}

/// Modes of the free partition of `sys` for a time response that keeps
/// the natural modes up to `max_frequency_hz` and replaces the others by
/// their static response to the correction loads (`correction_loads`) (docs/physics.md §10):
/// the residual flexibility vectors `X = sum_{k dropped} phi_k phi_k^T F /
/// omega_k^2`, `M`-orthonormalised, become a few more modes (the
/// static-correction modes, their stiffness `X^T K X` diagonalised), so
/// that the static response to every such load, and the tip-deflection
/// shape, stay exact. Every mode is kept when `max_frequency_hz` is above
/// the highest (and infinity keeps them all).
pub fn truncated_basis(sys: &SecondOrder, max_frequency_hz: f64) -> Result<ModalBasis, ModelError> {
    if let Some(basis) = servo_basis(sys, max_frequency_hz)? {
        return Ok(basis);
    }
    let p = sys.prescribed;
    let nf = sys.free();
    let cut = (std::f64::consts::TAU * max_frequency_hz).powi(2);
    let rigid = sys.rigid_modes;
    let loads = correction_loads(sys);
    let lanczos = if nf > DENSE_LIMIT && max_frequency_hz.is_finite() {
        let pencil = SparsePencil::new(trailing_block(&sys.mass, p), trailing_block(&sys.stiffness, p));
        let exact = sys.exact_inverse();
        lowest_modes(&pencil, rigid, cut, REPORTED_BEYOND, exact)?.map(|found| (pencil, found))
    } else {
        None
    };
    let (lambda, retained_shapes, discarded, extra) = if let Some((pencil, (found, solver))) = lanczos {
        let kept = found.lambda.iter().filter(|l| **l <= cut).count().max(rigid);
        let phi = found.shapes.columns(0, kept).into_owned();
        // Lanczos runs only where modes are dropped (the cutoff is finite
        // and below the top of a large model's spectrum).
        let mut residual = residual_flexibility(solver.as_ref(), &pencil, &phi, &loads);
        let frames = frame_loads(sys);
        if frames.ncols() > 0 {
            // The dropped part of M^-1 M_fp (see `frame_loads`).
            let mut y = pencil.mass_solve(&frames)?;
            for _ in 0..2 {
                let c = phi.tr_mul(&pencil.mass_times(&y));
                y -= &phi * c;
            }
            residual = append_columns(residual, &y);
        }
        let extra = correction_modes(
            &|x| pencil.mass_times(x),
            &|x| pencil.stiffness_times(x),
            &phi,
            residual,
        );
        (
            found.lambda[..kept].to_vec(),
            phi,
            found.lambda[kept..].to_vec(),
            extra,
        )
    } else {
        let (m, k) = (free_block(&sys.mass, p), free_block(&sys.stiffness, p));
        let (lambda, shapes) = dense_modes(sys, &m, &k)?;
        let kept = lambda.iter().filter(|l| **l <= cut).count().max(rigid);
        let phi = shapes.columns(0, kept).into_owned();
        let extra = if kept < nf {
            let dropped = shapes.columns(kept, nf - kept);
            let mut coef = dropped.tr_mul(&loads);
            for (r, l) in lambda[kept..].iter().enumerate() {
                coef.row_mut(r).scale_mut(1.0 / l);
            }
            // With the dropped part of M^-1 M_fp (see `frame_loads`):
            // sum_dropped phi phi^T M_fp.
            let x = append_columns(dropped * coef, &(dropped * dropped.tr_mul(&frame_loads(sys))));
            correction_modes(&|x| &m * x, &|x| &k * x, &phi, x)
        } else {
            (Vec::new(), DMatrix::zeros(nf, 0))
        };
        (lambda[..kept].to_vec(), phi, lambda[kept..].to_vec(), extra)
    };
    let (extra_lambda, extra_shapes) = extra;
    let kept = lambda.len();
    let mut all_lambda = lambda;
    all_lambda.extend(&extra_lambda);
    let mut shapes = DMatrix::zeros(nf, kept + extra_lambda.len());
    shapes.columns_mut(0, kept).copy_from(&retained_shapes);
    shapes
        .columns_mut(kept, extra_lambda.len())
        .copy_from(&extra_shapes);
    let factor = hub_factor(sys, &shapes);
    let mut basis = assemble(&all_lambda, rigid, sys.structural, &factor, shapes);
    basis.retained = kept;
    basis.discarded = discarded.iter().map(|l| l.max(0.0).sqrt()).collect();
    Ok(basis)
}

/// `M x` or `K x` for a block of columns.
type Product<'a> = &'a dyn Fn(&DMatrix<f64>) -> DMatrix<f64>;

/// The static-correction modes from the residual flexibility vectors
/// `x`: made `M`-orthogonal to the retained modes `phi` (again, against
/// round-off) and to each other, the dependent ones dropped, and the
/// stiffness on their span diagonalised.
fn correction_modes(
    m: Product<'_>,
    k: Product<'_>,
    phi: &DMatrix<f64>,
    mut x: DMatrix<f64>,
) -> (Vec<f64>, DMatrix<f64>) {
    for _ in 0..2 {
        let c = phi.tr_mul(&m(&x));
        x -= phi * c;
    }
    // Each column to unit M-norm first: the static responses (1e-6 m and
    // less) and the frame vectors `M^-1 M_fp` (of order one) differ by many
    // decades, and a dependence test against the largest would drop the
    // small ones.
    let norms = x.tr_mul(&m(&x)).diagonal();
    for (mut col, n) in x.column_iter_mut().zip(norms.iter()) {
        if *n > 0.0 {
            col /= n.sqrt();
        }
    }
    let gram = x.tr_mul(&m(&x));
    let gram = (&gram + gram.transpose()) * 0.5;
    let eig = gram.symmetric_eigen();
    let largest = eig.eigenvalues.iter().fold(0.0f64, |a, b| a.max(*b));
    let keep: Vec<usize> = (0..eig.eigenvalues.len())
        .filter(|&i| largest > 0.0 && eig.eigenvalues[i] > 1e-12 * largest)
        .collect();
    if keep.is_empty() {
        return (Vec::new(), DMatrix::zeros(x.nrows(), 0));
    }
    let w = DMatrix::from_fn(x.ncols(), keep.len(), |r, c| {
        eig.eigenvectors[(r, keep[c])] / eig.eigenvalues[keep[c]].sqrt()
    });
    let basis = &x * w;
    let kx = basis.tr_mul(&k(&basis));
    let kx = (&kx + kx.transpose()) * 0.5;
    let e = kx.symmetric_eigen();
    let mut order: Vec<usize> = (0..e.eigenvalues.len()).collect();
    order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let u = DMatrix::from_fn(keep.len(), keep.len(), |r, c| e.eigenvectors[(r, order[c])]);
    (order.iter().map(|&i| e.eigenvalues[i]).collect(), basis * u)
}

/// The diagonal structural damping `D_0` of a mode of frequency `omega`
/// (rad/s) under `rule`, 1/s: `2 zeta omega` (modal ratio) or
/// `alpha + beta omega^2` (Rayleigh); 0 with damping off.
fn structural_damping(rule: Option<Structural>, omega: f64) -> f64 {
    match rule {
        None => 0.0,
        Some(Structural::ModalRatio(zeta)) => 2.0 * zeta * omega,
        Some(Structural::Rayleigh { alpha, beta }) => alpha + beta * omega * omega,
    }
}

/// The basis from the eigenvalues `lambda` (ascending, the first `rigid`
/// zero), the structural damping rule and the hub factor `F`.
fn assemble(
    lambda: &[f64],
    rigid: usize,
    rule: Option<Structural>,
    hub_factor: &DMatrix<f64>,
    shapes: DMatrix<f64>,
) -> ModalBasis {
    let n = lambda.len();
    let k = hub_factor.ncols();
    let omega: Vec<f64> = lambda
        .iter()
        .enumerate()
        .map(|(c, l)| if c < rigid { 0.0 } else { l.max(0.0).sqrt() })
        .collect();
    // Rigid modes have omega = 0: no modal-ratio damping, Rayleigh's alpha.
    let structural: Vec<f64> = omega.iter().map(|w| structural_damping(rule, *w)).collect();
    let mut damping = hub_factor * hub_factor.transpose();
    for (i, d) in structural.iter().enumerate() {
        damping[(i, i)] += d;
    }
    let rows: Vec<Vector3<f64>> = (0..n)
        .map(|j| Vector3::from_fn(|r, _| if r < k { hub_factor[(j, r)] } else { 0.0 }))
        .collect();
    let outer = rows.iter().map(|r| r * r.transpose()).collect();
    ModalBasis {
        retained: n,
        discarded: Vec::new(),
        rule,
        omega,
        shapes,
        rigid,
        damping,
        structural,
        rows,
        outer,
    }
}

/// The servo condition of one arm prepared for many gains (the root
/// locus): the mass does not change with the gains, so its Cholesky factor
/// `M = L L^T`, `A_0 = L^-1 K_0 L^-T` and `G = L^-1 R^T` (`R` the
/// joint-angle rows) are computed once, and each gain costs one symmetric
/// eigensolve of `A_0 + G diag(kp) G^T = U diag(omega^2) U^T`, with the
/// hub factor `F = U^T G diag(sqrt(b + kd))` (since `Phi = L^-T U`,
/// `Phi^T R^T = U^T G`).
#[derive(Debug, Clone)]
pub struct GainPencil {
    a0: DMatrix<f64>,
    g: DMatrix<f64>,
    friction: Vec<f64>,
    structural: Option<Structural>,
}

impl GainPencil {
    /// From the servo condition's model with no servo gain (`sys.servo`
    /// all zero: the hub friction alone in `joint_friction`).
    pub fn new(sys: &SecondOrder) -> Result<GainPencil, ModelError> {
        let p = sys.prescribed;
        let m = free_block(&sys.mass, p);
        let k = free_block(&sys.stiffness, p);
        let l = m
            .cholesky()
            .ok_or(ModelError::MassNotPositiveDefinite("free partition"))?
            .l();
        let y = l
            .solve_lower_triangular(&k)
            .ok_or(ModelError::Singular("mass factor"))?;
        let a = l
            .solve_lower_triangular(&y.transpose())
            .ok_or(ModelError::Singular("mass factor"))?;
        let n = l.nrows();
        let rt = sys.joint_angle.columns(p, n).transpose();
        let g = l
            .solve_lower_triangular(&rt)
            .ok_or(ModelError::Singular("mass factor"))?;
        // The hub friction alone (the model's servo gains, if any, are
        // replaced by those `basis` is given).
        let friction = (0..sys.joints())
            .map(|j| sys.joint_friction[j] - sys.servo[j].kd)
            .collect();
        Ok(GainPencil {
            a0: (&a + a.transpose()) * 0.5,
            g,
            friction,
            structural: sys.structural,
        })
    }

    /// As [`GainPencil::new`], on the truncated basis of the servo
    /// condition's model with no servo gain ([`truncated_basis`] of the
    /// hinged arm at `max_frequency_hz`: its natural modes up to the cutoff
    /// and the static-correction modes of the joint torques, which are the
    /// servo springs' loads). The Rayleigh-Ritz projection of the servo
    /// stiffness: in that basis (`Q^T M Q = I`, `Q^T K Q = diag(lambda)`)
    /// the pencil is `diag(lambda) + G P G^T`, `G = Q^T R^T` the joint
    /// angles of the basis, so every gain's solve is of the basis' size,
    /// not the mesh's (docs/physics.md §10.6). The time response runs on
    /// the same basis.
    pub fn truncated(sys: &SecondOrder, max_frequency_hz: f64) -> Result<GainPencil, ModelError> {
        let p = sys.prescribed;
        let basis = truncated_basis(sys, max_frequency_hz)?;
        let q = &basis.shapes;
        let rt = sys.joint_angle.columns(p, sys.free()).transpose();
        let n = q.ncols();
        let a0 = DMatrix::from_diagonal(&DVector::from_iterator(n, basis.omega.iter().map(|w| w * w)));
        let friction = (0..sys.joints())
            .map(|j| sys.joint_friction[j] - sys.servo[j].kd)
            .collect();
        Ok(GainPencil {
            a0,
            g: q.tr_mul(&rt),
            friction,
            structural: sys.structural,
        })
    }

    /// The modal basis at the servo gains `servo` (one per joint). Its
    /// `shapes` are not computed (a `0 x 0` matrix): it serves the poles
    /// and the modes.
    pub fn basis(&self, servo: &[Servo]) -> ModalBasis {
        let n = self.a0.nrows();
        let k = self.g.ncols();
        let mut a = self.a0.clone();
        for (j, s) in servo.iter().enumerate().take(k) {
            if s.kp != 0.0 {
                let col = self.g.column(j);
                a.ger(s.kp, &col, &col, 1.0);
            }
        }
        let eig = a.symmetric_eigen();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
        let lambda: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let mut hub_factor = DMatrix::zeros(n, k);
        for (c, &i) in order.iter().enumerate() {
            let u = eig.eigenvectors.column(i);
            for j in 0..k {
                let b = self.friction[j] + servo.get(j).map_or(0.0, |s| s.kd);
                if b > 0.0 {
                    hub_factor[(c, j)] = u.dot(&self.g.column(j)) * b.sqrt();
                }
            }
        }
        let rigid = servo.iter().take(k).filter(|s| s.kp == 0.0).count();
        assemble(&lambda, rigid, self.structural, &hub_factor, DMatrix::zeros(0, 0))
    }
}

impl ModalBasis {
    /// Number of modes.
    pub fn len(&self) -> usize {
        self.omega.len()
    }

    /// Whether there is no mode.
    pub fn is_empty(&self) -> bool {
        self.omega.is_empty()
    }

    /// Whether the modal damping matrix is diagonal (proportional damping).
    pub fn is_diagonal(&self) -> bool {
        let n = self.len();
        let scale = self.damping.abs().max().max(f64::MIN_POSITIVE);
        (0..n).all(|i| (0..n).all(|j| i == j || self.damping[(i, j)].abs() <= 1e-14 * scale))
    }

    /// Modal coordinates `eta` of free coordinates `q_f`: `eta = Phi^T
    /// M_ff q_f` (`mass` over every coordinate, the first `p` prescribed).
    pub fn project(&self, mass: &CscMatrix<f64>, p: usize, q_free: &DVector<f64>) -> DVector<f64> {
        let n = mass.nrows();
        let mut q = vec![0.0; n];
        q[p..].copy_from_slice(q_free.as_slice());
        let mut y = vec![0.0; n];
        crate::model::multiply(mass, &q, &mut y);
        self.shapes.tr_mul(&DVector::from_column_slice(&y[p..]))
    }

    /// Every mode with its damped eigenvalue (see [`Mode`]).
    pub fn modes(&self) -> Vec<Mode> {
        self.spectrum(false).1
    }

    /// Every pole of the model (eigenvalue of the state matrix) with
    /// `Im >= 0`: one of each complex pair and every real pole (two per
    /// overdamped or rigid mode), ascending in modulus.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.spectrum(true).0
    }

    /// The poles (when `with_poles`, else empty) and the modes, from one
    /// solve: in closed form per mode when the damping is proportional; by
    /// the secular equation (each mode's roots near those of its diagonal
    /// quadratic: one complex root, or two real ones when it is
    /// overdamped); else by the dense eigensolver.
    pub fn spectrum(&self, with_poles: bool) -> (Vec<Complex<f64>>, Vec<Mode>) {
        let n = self.len();
        // The poles each mode owns (rigid modes: when known).
        let mut owned: Vec<Vec<Complex<f64>>> = vec![Vec::new(); n];
        let mut poles = Vec::new();
        if self.is_diagonal() {
            for (i, o) in owned.iter_mut().enumerate() {
                *o = quadratic_roots(self.omega[i], self.damping[(i, i)]);
            }
            if with_poles {
                poles = owned.iter().flatten().copied().collect();
            }
        } else if let Some(roots) = self.secular_roots() {
            for (o, r) in owned[self.rigid..].iter_mut().zip(roots) {
                *o = r;
            }
            if with_poles {
                poles = if self.rigid == 0 {
                    owned.iter().flatten().copied().collect()
                } else {
                    self.dense_poles()
                };
            }
        } else if let Some(assigned) = self.assigned_poles() {
            owned = assigned;
            if with_poles {
                poles = owned.iter().flatten().copied().collect();
            }
        } else if with_poles {
            poles = self.dense_poles();
        }
        poles.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        let mut modes: Vec<Mode> = (0..self.retained)
            .map(|i| {
                if i < self.rigid {
                    Mode::rigid_mode()
                } else if owned[i].is_empty() {
                    // No clean solve: the mode's own quadratic.
                    Mode::from_poles(
                        self.omega[i],
                        &quadratic_roots(self.omega[i], self.damping[(i, i)]),
                    )
                } else {
                    Mode::from_poles(self.omega[i], &owned[i])
                }
            })
            .collect();
        // Modes above the cutoff: their structural damping alone (the hub
        // friction's coupling is not solved for them).
        modes.extend(self.discarded.iter().map(|&w| {
            let mut m = Mode::from_poles(w, &quadratic_roots(w, structural_damping(self.rule, w)));
            m.retained = false;
            m
        }));
        (poles, modes)
    }

    /// Every pole of the state matrix assigned to the mode it belongs to,
    /// for damping that couples the modes strongly (where the secular
    /// equation's roots, each followed from its own mode, meet): the dense
    /// eigenvalues, polished on the characteristic polynomial, each given
    /// to the mode that carries most of its eigenvector's kinetic energy
    /// (`|x_i|^2` of the modal displacement `x`, `(s^2 + s D + Omega^2) x =
    /// 0`), under the rule that each mode owns one complex pair or two real
    /// poles: the complex poles first, most clearly owned first, then the
    /// real ones to the modes left. `None` if the eigenvalues do not count
    /// up to two per mode.
    fn assigned_poles(&self) -> Option<Vec<Vec<Complex<f64>>>> {
        let n = self.len();
        let mut poles = self.dense_poles();
        let weight: usize = poles.iter().map(|s| if s.im > 0.0 { 2 } else { 1 }).sum();
        if weight != 2 * n {
            return None;
        }
        if let Some(followed) = self.follow_poles(&poles) {
            poles = followed.into_iter().map(|(_, s)| s).collect();
        } else {
            poles = self.polish(&poles);
        }
        let shares: Vec<Vec<f64>> = poles
            .iter()
            .map(|s| self.participation(*s))
            .collect::<Option<_>>()?;
        let most = |p: usize| shares[p].iter().copied().fold(0.0, f64::max);
        let mut owned: Vec<Vec<Complex<f64>>> = vec![Vec::new(); n];
        for complex in [true, false] {
            let mut order: Vec<usize> = (0..poles.len())
                .filter(|&p| (poles[p].im > 0.0) == complex)
                .collect();
            order.sort_by(|&a, &b| most(b).total_cmp(&most(a)));
            for p in order {
                let open = |i: usize| {
                    if complex {
                        owned[i].is_empty()
                    } else {
                        owned[i].len() < 2 && owned[i].iter().all(|s| s.im == 0.0)
                    }
                };
                let best = (0..n)
                    .filter(|&i| open(i))
                    .max_by(|&a, &b| shares[p][a].total_cmp(&shares[p][b]))?;
                owned[best].push(poles[p]);
            }
        }
        Some(owned)
    }

    /// Each pole polished by Newton's method on the characteristic
    /// polynomial (`h'/h`, [`log_derivative`](Self::log_derivative)); a
    /// pole whose polishing fails or lands on another's keeps its value.
    fn polish(&self, poles: &[Complex<f64>]) -> Vec<Complex<f64>> {
        let scale = self.omega.iter().copied().fold(0.0, f64::max).max(1.0);
        let mut out: Vec<Complex<f64>> = poles
            .iter()
            .map(|&start| {
                if start.norm() <= 1e-9 * scale {
                    return start;
                }
                let about = self.nearest_mode(start);
                let mut s = start;
                for _ in 0..30 {
                    let Some(step) = self.log_derivative(about, s).map(|l| C64::new(1.0, 0.0) / l) else {
                        return start;
                    };
                    if !(step.re.is_finite() && step.im.is_finite()) {
                        return start;
                    }
                    s -= step;
                    if start.im == 0.0 {
                        s.im = 0.0;
                    }
                    if step.norm() <= 1e-15 * s.norm() {
                        return if (s.im > 0.0) == (start.im > 0.0) {
                            s
                        } else {
                            start
                        };
                    }
                }
                start
            })
            .collect();
        for a in 0..out.len() {
            if (0..out.len()).any(|b| b != a && (out[a] - out[b]).norm() <= 1e-8 * out[a].norm()) {
                out[a] = poles[a];
            }
        }
        out
    }

    /// The share of each mode in the kinetic energy of the eigenvector of
    /// pole `s`, `|x_i|^2 / |x|^2`. With `D = D_0 + F F^T` and
    /// `p_j(s) = s^2 + s d0_j + omega_j^2`, `(P + s F F^T) x = 0` gives
    /// `x = -s P^-1 F z`,
    /// `z = F^T x` a null vector of `A(s) = I + s sum_j F_j^T F_j / p_j`
    /// (`k x k`, the secular equation's matrix): `x_j = -s F_j z / p_j`,
    /// in `O(n k^2)`. A pole that is one mode's own (`A` regular: the mode
    /// has no joint motion to couple by) belongs to that mode alone.
    fn participation(&self, s: Complex<f64>) -> Option<Vec<f64>> {
        let n = self.len();
        let p: Vec<C64> = (0..n)
            .map(|j| s * s + s * self.structural[j] + self.omega[j] * self.omega[j])
            .collect();
        let own = (0..n).min_by(|&a, &b| {
            let size =
                |j: usize| p[j].norm() / (s.norm_sqr() + self.omega[j] * self.omega[j] + f64::MIN_POSITIVE);
            size(a).total_cmp(&size(b))
        })?;
        let alone = |j: usize| {
            (0..n)
                .map(|i| if i == j { 1.0 } else { 0.0 })
                .collect::<Vec<f64>>()
        };
        if p.iter().any(|v| v.norm() == 0.0) {
            return Some(alone(own));
        }
        let mut a = Matrix3::<C64>::identity();
        for (o, pj) in self.outer.iter().zip(&p) {
            a += o.map(|v| C64::new(v, 0.0)) * (s / pj);
        }
        let svd = a.svd(false, true);
        let v_t = svd.v_t?;
        let sigma = &svd.singular_values;
        let smallest = sigma.imin();
        if sigma[smallest] > 1e-6 * sigma.max().max(1.0) {
            return Some(alone(own));
        }
        let z = v_t.row(smallest).adjoint();
        let x: Vec<f64> = (0..n)
            .map(|j| {
                let fj = self.rows[j].map(|v| C64::new(v, 0.0));
                (s * fj.dot(&z) / p[j]).norm_sqr()
            })
            .collect();
        let total: f64 = x.iter().sum();
        (total.is_finite() && total > 0.0).then(|| x.iter().map(|v| v / total).collect())
    }

    /// The mode whose diagonal quadratic `s^2 + D_ii s + omega_i^2` is
    /// smallest at `s` (relative to its size): the mode a pole belongs to.
    pub fn nearest_mode(&self, s: Complex<f64>) -> usize {
        let s2 = s * s;
        let size = |j: usize| {
            let w2 = self.omega[j] * self.omega[j];
            let p = s2 + s * self.damping[(j, j)] + w2;
            let scale = s.norm_sqr() + w2 + f64::MIN_POSITIVE;
            p.norm_sqr() / (scale * scale)
        };
        (0..self.len())
            .min_by(|&a, &b| size(a).total_cmp(&size(b)))
            .unwrap_or(0)
    }

    /// The poles of this model followed from `guesses`, the poles (Im >= 0)
    /// of a nearby model (the same arm at a nearby servo gain), by the
    /// Aberth-Ehrlich iteration on the characteristic polynomial (every
    /// root at once, each kept away from the others and from the complex
    /// conjugates; a real guess stays real). Each pole comes with its
    /// nearest mode. `None` when the iteration does not settle, two roots
    /// coincide, or a complex pair meets the real axis (the count of real
    /// poles would change): then solve afresh.
    pub fn follow_poles(&self, guesses: &[Complex<f64>]) -> Option<Vec<(usize, Complex<f64>)>> {
        let weight: usize = guesses.iter().map(|s| if s.im > 0.0 { 2 } else { 1 }).sum();
        if self.rigid > 0 || weight != 2 * self.len() {
            return None;
        }
        let mut z: Vec<C64> = guesses.to_vec();
        let one = C64::new(1.0, 0.0);
        let mut settled = false;
        // Roots whose last correction was at round-off stop moving (they
        // still repel the others).
        let mut done = vec![false; z.len()];
        // The mode each root is evaluated about (any mode gives the same
        // function; the nearest keeps it well conditioned).
        let about: Vec<usize> = z.iter().map(|r| self.nearest_mode(*r)).collect();
        // The size of the last plain Newton correction of each root.
        let mut newton_size = vec![f64::INFINITY; z.len()];
        for _ in 0..50 {
            let mut largest = 0.0f64;
            for m in 0..z.len() {
                if done[m] {
                    continue;
                }
                let zm = z[m];
                // On a root exactly, h'/h is infinite (or the solve breaks
                // down): the root stays.
                let Some(newton) = self
                    .log_derivative(about[m], zm)
                    .map(|l| one / l)
                    .filter(|n| n.re.is_finite() && n.im.is_finite())
                else {
                    newton_size[m] = 0.0;
                    continue;
                };
                let mut repulsion = C64::new(0.0, 0.0);
                for (l, zl) in z.iter().enumerate() {
                    if l != m {
                        repulsion += one / (zm - zl);
                    }
                    if zl.im > 0.0 {
                        repulsion += one / (zm - zl.conj());
                    }
                }
                newton_size[m] = newton.norm() / zm.norm().max(f64::MIN_POSITIVE);
                let step = newton / (one - newton * repulsion);
                if !step.re.is_finite() || !step.im.is_finite() {
                    continue;
                }
                let mut next = zm - step;
                if zm.im == 0.0 {
                    next.im = 0.0;
                }
                z[m] = next;
                let moved = step.norm() / next.norm().max(f64::MIN_POSITIVE);
                done[m] = moved <= 1e-14;
                largest = largest.max(moved);
            }
            if largest <= 1e-11 {
                settled = true;
                break;
            }
        }
        if !settled || z.iter().zip(guesses).any(|(r, g)| (r.im > 0.0) != (g.im > 0.0)) {
            return None;
        }
        // Each root is a root (the plain Newton correction is small: the
        // repulsion of a pair squeezed onto the real axis can stall the
        // iteration away from any root), and no complex root is nearly
        // real (a pair about to split into two real poles).
        for (r, newton) in z.iter().zip(&newton_size) {
            if r.im > 0.0 && r.im <= 1e-6 * r.norm() {
                return None;
            }
            if *newton > 1e-8 {
                return None;
            }
        }
        let mut sorted = z.clone();
        sorted.sort_by(|x, y| x.re.total_cmp(&y.re));
        // Coincident roots: any two within 1e-8 of each other's size.
        for (a, x) in sorted.iter().enumerate() {
            for y in &sorted[a + 1..] {
                if y.re - x.re > 1e-8 * x.norm().max(y.norm()) {
                    break;
                }
                if (x - y).norm() <= 1e-8 * x.norm() {
                    return None;
                }
            }
        }
        Some(z.into_iter().map(|s| (self.nearest_mode(s), s)).collect())
    }

    /// The modes with the damping of the poles assigned to them (`(mode,
    /// pole)` pairs as [`follow_poles`](Self::follow_poles) gives): one
    /// complex pole or two real ones per mode; a mode with any other
    /// assignment keeps its diagonal estimate.
    pub fn modes_of_poles(&self, poles: &[(usize, Complex<f64>)]) -> Vec<Mode> {
        let n = self.len();
        let mut per: Vec<Vec<Complex<f64>>> = vec![Vec::new(); n];
        for (i, s) in poles {
            per[*i].push(*s);
        }
        (0..n)
            .map(|i| {
                let fits = matches!(per[i].as_slice(), [l] if l.im > 0.0)
                    || matches!(per[i].as_slice(), [a, b] if a.im == 0.0 && b.im == 0.0);
                if i < self.rigid {
                    Mode::rigid_mode()
                } else if fits {
                    Mode::from_poles(self.omega[i], &per[i])
                } else {
                    Mode::from_poles(
                        self.omega[i],
                        &quadratic_roots(self.omega[i], self.damping[(i, i)]),
                    )
                }
            })
            .collect()
    }

    /// Every eigenvalue of the state matrix with `Im >= 0`, unsorted, by
    /// the dense eigensolver (absolute accuracy about `eps |A|`, `|A| ~
    /// omega_max^2`: small poles of a fine model only to a few digits;
    /// [`follow_poles`](Self::follow_poles) from them polishes them).
    pub fn dense_poles(&self) -> Vec<Complex<f64>> {
        self.state_matrix()
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im >= 0.0)
            .copied()
            .collect()
    }

    /// The secular function `g_i(s)` and its derivative, with the hub
    /// friction scaled by `t` (`D = D_0 + t F F^T`). With `c_j = s t / p_j`,
    /// `A = I + sum_j c_j F_j^T F_j`, `x = A^-1 F_i^T`:
    /// `g = p_i + s t F_i x`, `g' = p_i' + t F_i x - s t x^T A' x`.
    fn secular(&self, i: usize, s: C64, t: f64) -> Option<(C64, C64)> {
        let f = &self.outer;
        let p = |j: usize| s * s + s * self.structural[j] + self.omega[j] * self.omega[j];
        let dp = |j: usize| s * 2.0 + self.structural[j];
        let mut a = Matrix3::<C64>::identity();
        let mut da = Matrix3::<C64>::zeros();
        for j in (0..self.len()).filter(|&j| j != i) {
            let pj = p(j);
            let c = s * t / pj;
            let dc = (pj - s * dp(j)) * t / (pj * pj);
            let o = f[j].map(|v| C64::new(v, 0.0));
            a += o * c;
            da += o * dc;
        }
        let fi = self.rows[i].map(|v| C64::new(v, 0.0));
        let x = a.lu().solve(&fi)?;
        let fx = fi.dot(&x);
        let g = p(i) + s * t * fx;
        let dg = dp(i) + fx * t - s * t * x.dot(&(da * x));
        Some((g, dg))
    }

    /// `h'(s) / h(s)` of the characteristic polynomial
    /// `h = det(s^2 + s D + Omega^2) = prod_{j != i} p_j det(A_i) g_i`
    /// (`A_i`, `g_i` as in [`secular`](Self::secular), friction scale 1):
    /// `sum_{j != i} p_j' / p_j + tr(A_i^-1 A_i') + g_i' / g_i`. Mode `i`'s
    /// own pole is kept out of the sums, so the form is regular where `p_i`
    /// vanishes, and it is the same function for every `i`: a root of `h`
    /// that no single mode owns (a joint locked by a stiff dashpot) is found
    /// as well as one near mode `i`.
    fn log_derivative(&self, i: usize, s: C64) -> Option<C64> {
        let p = |j: usize| s * s + s * self.structural[j] + self.omega[j] * self.omega[j];
        let dp = |j: usize| s * 2.0 + self.structural[j];
        let mut a = Matrix3::<C64>::identity();
        let mut da = Matrix3::<C64>::zeros();
        let mut sum = C64::new(0.0, 0.0);
        for j in (0..self.len()).filter(|&j| j != i) {
            let (inv, dpj) = (C64::new(1.0, 0.0) / p(j), dp(j));
            let r = dpj * inv;
            sum += r;
            // s / p_j and its derivative (1 - s p_j' / p_j) / p_j.
            let (c, dc) = (s * inv, (C64::new(1.0, 0.0) - s * r) * inv);
            let o = &self.outer[j];
            for col in 0..3 {
                for row in col..3 {
                    let v = o[(row, col)];
                    if v != 0.0 {
                        a[(row, col)] += c * v;
                        da[(row, col)] += dc * v;
                    }
                }
            }
        }
        for col in 0..3 {
            for row in col + 1..3 {
                a[(col, row)] = a[(row, col)];
                da[(col, row)] = da[(row, col)];
            }
        }
        let lu = a.lu();
        let fi = self.rows[i].map(|v| C64::new(v, 0.0));
        let x = lu.solve(&fi)?;
        let y = lu.solve(&da)?;
        let fx = fi.dot(&x);
        let g = p(i) + s * fx;
        let dg = dp(i) + fx - s * x.dot(&(da * x));
        Some(sum + y.trace() + dg / g)
    }

    /// Newton's method on `g_i` at friction scale `t` from `s`.
    fn newton(&self, i: usize, mut s: C64, t: f64) -> Option<C64> {
        for _ in 0..60 {
            let (g, dg) = self.secular(i, s, t)?;
            let step = g / dg;
            if !step.re.is_finite() || !step.im.is_finite() {
                return None;
            }
            s -= step;
            if step.norm() <= 1e-14 * s.norm() {
                return Some(s);
            }
        }
        None
    }

    /// The uncoupled eigenvalue of mode `i` (`D_0` only).
    fn uncoupled(&self, i: usize) -> Option<Complex<f64>> {
        let (w, d) = (self.omega[i], self.structural[i]);
        (d < 2.0 * w).then(|| Complex::new(-0.5 * d, (w * w - 0.25 * d * d).sqrt()))
    }

    /// Follows mode `i`'s eigenvalue from no friction (`t = 0`) to full
    /// friction in `steps` Newton solves.
    fn continuation(&self, i: usize, steps: usize) -> Option<Complex<f64>> {
        let mut s = self.uncoupled(i)?;
        for step in 1..=steps {
            s = self.newton(i, s, step as f64 / steps as f64)?;
        }
        (s.im > 0.0).then_some(s)
    }

    /// Damped eigenvalues `lambda` (Im > 0) of every flexible mode by the
    /// secular equation, in mode order; `None` if the solve is not clean or
    /// some mode is overdamped (then use
    /// [`dense_eigenvalues`](Self::dense_eigenvalues)).
    pub fn secular_eigenvalues(&self) -> Option<Vec<Complex<f64>>> {
        self.secular_roots()?
            .into_iter()
            .map(|r| (r.len() == 1).then(|| r[0]))
            .collect()
    }

    /// The roots of every flexible mode's secular function, in mode order:
    /// `[lambda]` (Im > 0) for an underdamped mode, two real roots for an
    /// overdamped one, each found by Newton's method from the roots of the
    /// mode's diagonal quadratic `s^2 + D_ii s + omega_i^2` (a real start
    /// stays real: the secular function has real coefficients). `None` if
    /// a root does not converge, changes kind, or repeats another's.
    fn secular_roots(&self) -> Option<Vec<Vec<Complex<f64>>>> {
        let n = self.len();
        let first: Vec<Option<Vec<Complex<f64>>>> = (self.rigid..n)
            .map(|i| {
                quadratic_roots(self.omega[i], self.damping[(i, i)])
                    .into_iter()
                    .map(|start| {
                        let root = self.newton(i, start, 1.0)?;
                        ((root.im > 0.0) == (start.im > 0.0)).then_some(root)
                    })
                    .collect()
            })
            .collect();
        let clash = |roots: &[Option<Vec<Complex<f64>>>], m: usize| match &roots[m] {
            None => true,
            Some(r) => r.iter().enumerate().any(|(a, x)| {
                roots.iter().enumerate().any(|(o, q)| {
                    q.as_ref().is_some_and(|q| {
                        q.iter()
                            .enumerate()
                            .any(|(b, y)| (o, b) != (m, a) && (x - y).norm() <= 1e-8 * x.norm())
                    })
                })
            }),
        };
        let mut roots = first.clone();
        for (m, root) in roots.iter_mut().enumerate() {
            if clash(&first, m) {
                *root = self.continuation(self.rigid + m, 32).map(|r| vec![r]);
            }
        }
        if (0..roots.len()).any(|m| clash(&roots, m)) {
            return None;
        }
        roots.into_iter().collect()
    }

    /// Damped eigenvalues (Im > 0) of the flexible modes from the dense
    /// eigensolver of the state matrix, sorted by modulus; `None` if they
    /// cannot be matched one-to-one with the flexible modes (some mode
    /// overdamped).
    pub fn dense_eigenvalues(&self) -> Option<Vec<Complex<f64>>> {
        let n = self.len();
        let mut lambdas: Vec<Complex<f64>> = self
            .state_matrix()
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im > 0.0)
            .copied()
            .collect();
        lambdas.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        (lambdas.len() == n - self.rigid).then_some(lambdas)
    }

    /// The first-order state matrix `[[0, I], [-Omega^2, -D]]`.
    fn state_matrix(&self) -> DMatrix<f64> {
        let n = self.len();
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for i in 0..n {
            a[(i, n + i)] = 1.0;
            a[(n + i, i)] = -self.omega[i] * self.omega[i];
        }
        a.view_mut((n, n), (n, n)).copy_from(&(-&self.damping));
        a
    }
}

/// Roots of `s^2 + d s + omega^2` with `Im >= 0`: one complex root, or
/// two real ones.
fn quadratic_roots(omega: f64, d: f64) -> Vec<Complex<f64>> {
    let disc = d * d - 4.0 * omega * omega;
    if disc < 0.0 {
        vec![Complex::new(-0.5 * d, 0.5 * (-disc).sqrt())]
    } else {
        let r = disc.sqrt();
        // The root of larger modulus without cancellation; the other from
        // the product of the roots, omega^2.
        let big = -0.5 * (d + r);
        let small = if big == 0.0 { 0.0 } else { omega * omega / big };
        vec![Complex::new(small, 0.0), Complex::new(big, 0.0)]
    }
}
