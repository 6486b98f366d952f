//! The iteration matrix `S = M(q) + c_K K + c_C C` of an implicit step,
//! solved by a Schur complement on the few coordinates where the
//! configuration enters.
//!
//! With `T_i = [G_i(q); E_i]` mapping `q'` to link `i`'s frame twist and its
//! elastic rates, `M(q) = sum_i T_i^T M_i(w_i) T_i`, where the twist map
//! `G_i` has nonzeros only in the joint angles and the tip coordinates of
//! inboard links (the boundary set `B`, at most 7 coordinates), and the
//! elastic block of each link is constant. So, with `I` the other
//! (interior) coordinates:
//!
//! ```text
//!   S_II          constant, block diagonal per link: inverted once
//!   S_IB(q)     = F0 + sum_i a_i,I g_i(q)^T     (g_i: transverse row of G_i)
//!   S_BB - S_BI S_II^-1 S_IB
//!               = S_BB(q) - P0 - sum_i (p_i g_i^T + g_i p_i^T + c_i g_i g_i^T)
//! ```
//!
//! with `X0 = S_II^-1 F0`, `y_i = S_II^-1 a_i,I`, `P0 = F0^T X0`,
//! `p_i = F0^T y_i`, `c_i = a_i,I^T y_i` all precomputed. A step then costs
//! a few small dense products and a Cholesky factor of order `|B|`.

use nalgebra::{DMatrix, DVector};

use super::{dot, gemv, scratch as scratch_buf, Frame, Nonlinear, RateDamping, DENSE_LINK, SMALL};
use crate::error::ModelError;

#[derive(Debug, Clone)]
struct Part {
    /// Global coordinate of each interior row of this link.
    rows: Vec<usize>,
    /// `S_II^-1` of this link.
    inverse: Interior,
    /// Rows of `F0` and `X0` for this link (`interior x |B|`).
    f0: DMatrix<f64>,
    x0: DMatrix<f64>,
    /// `a_i` on the interior, `y_i`, `c_i`.
    a: DVector<f64>,
    y: DVector<f64>,
    c: f64,
    /// `a_i` on this body's own tip coordinates in `B` minus `p_i`: the
    /// coefficient of `g_i` in the Schur complement (`|B|` values).
    u: Vec<f64>,
}

/// `S_II^-1` of one link: dense on a short link; on a long one the banded
/// factor of `M + c_K K (+ c_C C)` when the damping is banded, with the
/// low-rank modal damping `c_C U D U^T` added by the Woodbury identity,
/// `S^-1 = B^-1 - W (D^-1 / c_C + U^T W)^-1 W^T`, `W = B^-1 U`: a solve
/// costs `O(n (7 + rank))`, not `O(n^2)`.
#[derive(Debug, Clone)]
enum Interior {
    Dense(DMatrix<f64>),
    Banded(Box<Banded>),
}

/// The banded factor of a long link's interior block, and its low-rank
/// damping.
#[derive(Debug, Clone)]
struct Banded {
    factor: nalgebra_sparse::factorization::CscCholesky<f64>,
    /// Absent without low-rank damping.
    low_rank: Option<LowRank>,
}

/// `U` on the interior rows, `W = B^-1 U`, and the Cholesky factor of the
/// capacitance matrix `D^-1 / c_C + U^T W`.
#[derive(Debug, Clone)]
struct LowRank {
    u: DMatrix<f64>,
    w: DMatrix<f64>,
    capacitance: nalgebra::Cholesky<f64, nalgebra::Dyn>,
}

impl Interior {
    fn new(body: &super::Body, interior: &[usize], c_k: f64, c_c: f64) -> Result<Self, ModelError> {
        let ni = interior.len();
        let pick = |m: &DMatrix<f64>| DMatrix::from_fn(ni, ni, |r, c| m[(interior[r], interior[c])]);
        let failed = ModelError::MassNotPositiveDefinite("link iteration matrix");
        if ni <= DENSE_LINK {
            let a = &body.mass + &body.stiffness * c_k + &body.damping * c_c;
            return Ok(Interior::Dense(pick(&a).cholesky().ok_or(failed)?.inverse()));
        }
        let mut banded = &body.mass + &body.stiffness * c_k;
        let mut low_rank = None;
        match &body.rate_damping {
            RateDamping::None => {}
            RateDamping::Band(_) | RateDamping::Dense => banded += &body.damping * c_c,
            RateDamping::LowRank { u, d } => {
                let ui = DMatrix::from_fn(ni, u.ncols(), |r, c| u[(interior[r], c)]);
                low_rank = Some((ui, d.map(|x| 1.0 / (c_c * x))));
            }
        }
        let b = pick(&banded);
        let csc = nalgebra_sparse::CscMatrix::from(&b);
        let factor = nalgebra_sparse::factorization::CscCholesky::factor(&csc).map_err(|_| failed.clone())?;
        let low_rank = match low_rank {
            None => None,
            Some((ui, dinv)) => {
                let mut w = ui.clone();
                factor.solve_mut(&mut w);
                let capacitance = DMatrix::from_diagonal(&dinv) + ui.transpose() * &w;
                Some(LowRank {
                    u: ui,
                    w,
                    capacitance: capacitance.cholesky().ok_or(failed)?,
                })
            }
        };
        Ok(Interior::Banded(Box::new(Banded { factor, low_rank })))
    }

    /// `z = S_II^-1 r`.
    #[inline(always)]
    fn apply(&self, r: &[f64], z: &mut [f64]) {
        match self {
            Interior::Dense(inverse) => gemv(inverse, r, z, 0.0),
            Interior::Banded(banded) => {
                z.copy_from_slice(r);
                let n = z.len();
                banded
                    .factor
                    .solve_mut(nalgebra::DMatrixViewMut::from_slice(z, n, 1));
                if let Some(LowRank { u, w, capacitance }) = &banded.low_rank {
                    let mut t = u.tr_mul(&nalgebra::DVectorView::from_slice(z, n));
                    capacitance.solve_mut(&mut t);
                    let (data, m) = (w.as_slice(), t.len());
                    for k in 0..m {
                        let col = &data[k * n..(k + 1) * n];
                        for (zi, wi) in z.iter_mut().zip(col) {
                            *zi -= t[k] * wi;
                        }
                    }
                }
            }
        }
    }

    /// `S_II^-1 X` for the columns of `x`.
    fn apply_columns(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(x.nrows(), x.ncols());
        for c in 0..x.ncols() {
            self.apply(x.column(c).as_slice(), out.column_mut(c).as_mut_slice());
        }
        out
    }
}

/// Factorisable iteration matrix for fixed `(c_K, c_C)`.
#[derive(Debug, Clone)]
pub(crate) struct Solver {
    /// Steps taken since the last factor (`u32::MAX`: never factored).
    age: u32,
    boundary: Vec<usize>,
    parts: Vec<Part>,
    /// The constant part of the Schur complement: `S_BB` constants, the
    /// rotation-row couplings, minus `P0` (`|B| x |B|`, by rows).
    base: Vec<f64>,
    /// Per step: the transverse twist rows `g_i` on `B` (per body, `|B|`
    /// each) and the Cholesky factor (lower triangle, by rows) of the Schur
    /// complement.
    g: Vec<Vec<f64>>,
    chol: Vec<f64>,
    /// Scratch: the twist of every body per unit rate of each boundary
    /// coordinate (`|B| x bodies`), and the boundary unknowns.
    twist: Vec<[f64; 3]>,
    xb: Vec<f64>,
    /// Scratch: the frames and the relative rotations of every body.
    frames: Vec<Frame>,
    rot: Vec<(f64, f64)>,
    /// Scratch: interior solutions per link.
    z: Vec<DVector<f64>>,
    ri: Vec<DVector<f64>>,
}

/// In-place Cholesky of the `n x n` matrix `a` (by rows; lower triangle).
#[inline(always)]
fn cholesky(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let rj = &a[j * n..j * n + j];
        let d = a[j * n + j] - dot(rj, rj);
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let x = a[i * n + j] - dot(&a[i * n..i * n + j], &a[j * n..j * n + j]);
            a[i * n + j] = x / d;
        }
    }
    true
}

#[inline(always)]
fn cholesky_solve(l: &[f64], n: usize, x: &mut [f64]) {
    for i in 0..n {
        let v = x[i] - dot(&l[i * n..i * n + i], &x[..i]);
        x[i] = v / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in i + 1..n {
            v -= l[k * n + i] * x[k];
        }
        x[i] = v / l[i * n + i];
    }
}

impl Solver {
    pub fn new(model: &Nonlinear, c_k: f64, c_c: f64) -> Result<Self, ModelError> {
        let k = model.joints();
        let nbodies = model.bodies();
        let pinned = model.prescribed() == 0;
        let mut boundary = Vec::new();
        if pinned {
            boundary.extend(0..k);
        }
        for body in &model.bodies[..nbodies - 1] {
            let (d, s) = body.tip();
            boundary.extend([d, s]);
        }
        let nb = boundary.len();
        let pos = |c: usize| boundary.iter().position(|&b| b == c);
        let mut sbb_const = DMatrix::<f64>::zeros(nb, nb);
        if pinned {
            for j in 0..k {
                let s = model.servo[j];
                sbb_const[(j, j)] += c_c * (model.friction[j] + s.kd) + c_k * s.kp;
            }
        }
        let mut parts = Vec::with_capacity(nbodies);
        let mut p0 = DMatrix::<f64>::zeros(nb, nb);
        for (i, body) in model.bodies.iter().enumerate() {
            let a_mat = &body.mass + &body.stiffness * c_k + &body.damping * c_c;
            let inboard = i + 1 < nbodies;
            let own_b: Vec<usize> = if inboard {
                vec![body.dofs - 2, body.dofs - 1]
            } else {
                Vec::new()
            };
            let interior: Vec<usize> = (0..body.dofs).filter(|l| !own_b.contains(l)).collect();
            let ni = interior.len();
            let inverse = Interior::new(body, &interior, c_k, c_c)?;
            let mut g_omega = DVector::zeros(nb);
            for (j, coord) in boundary.iter().enumerate() {
                let is_angle =
                    pinned && *coord < k && model.bodies[..=i].iter().any(|b| b.joint == Some(*coord));
                let is_slope = model.bodies[..i].iter().any(|b| b.tip().1 == *coord);
                if is_angle || is_slope {
                    g_omega[j] = 1.0;
                }
            }
            let mut f0 = DMatrix::zeros(ni, nb);
            let (mut a_tip, mut b_tip) = (DVector::zeros(nb), DVector::zeros(nb));
            for &l in &own_b {
                let bp = pos(body.offset + l).expect("tip coordinate in B");
                for (r, &lr) in interior.iter().enumerate() {
                    f0[(r, bp)] += a_mat[(lr, l)];
                }
                for &l2 in &own_b {
                    let bp2 = pos(body.offset + l2).expect("tip coordinate in B");
                    sbb_const[(bp, bp2)] += a_mat[(l, l2)];
                }
                a_tip[bp] = body.a[l];
                b_tip[bp] = body.b[l];
            }
            let a_int = DVector::from_fn(ni, |r, _| body.a[interior[r]]);
            let b_int = DVector::from_fn(ni, |r, _| body.b[interior[r]]);
            f0 += &b_int * g_omega.transpose();
            let x0 = inverse.apply_columns(&f0);
            let y = DVector::from_column_slice(
                inverse
                    .apply_columns(&DMatrix::from_column_slice(ni, 1, a_int.as_slice()))
                    .as_slice(),
            );
            p0 += f0.transpose() * &x0;
            // Constant rotation-row couplings g_omega (x) b_tip + transpose.
            p0 -= &g_omega * b_tip.transpose() + &b_tip * g_omega.transpose();
            let p = f0.transpose() * &y;
            let u: Vec<f64> = (0..nb).map(|j| a_tip[j] - p[j]).collect();
            parts.push(Part {
                rows: interior.iter().map(|l| body.offset + l).collect(),
                c: a_int.dot(&y),
                inverse,
                f0,
                x0,
                a: a_int,
                y,
                u,
            });
        }
        let mut base = vec![0.0; nb * nb];
        for r in 0..nb {
            for c in 0..nb {
                base[r * nb + c] = sbb_const[(r, c)] - p0[(r, c)];
            }
        }
        Ok(Solver {
            age: u32::MAX,
            g: vec![vec![0.0; nb]; nbodies],
            boundary,
            z: parts.iter().map(|p| DVector::zeros(p.rows.len())).collect(),
            ri: parts.iter().map(|p| DVector::zeros(p.rows.len())).collect(),
            parts,
            chol: base.clone(),
            base,
            twist: vec![[0.0; 3]; nb * nbodies],
            xb: vec![0.0; nb],
            frames: vec![Frame::default(); nbodies],
            rot: vec![(1.0, 0.0); nbodies],
        })
    }

    /// Steps taken since the last [`Solver::factor`].
    pub fn age(&self) -> u32 {
        self.age
    }

    /// Counts one more step on the current factor.
    pub fn grow_older(&mut self) {
        self.age = self.age.saturating_add(1);
    }

    /// Factors the Schur complement at configuration `q`.
    #[inline(always)]
    pub fn factor(&mut self, model: &Nonlinear, q: &[f64], scratch: &mut [f64]) -> Result<(), ModelError> {
        let nbodies = model.bodies();
        let nb = self.boundary.len();
        // Twist map columns on B (by body): unit rates through the outward
        // pass.
        let twist = &mut self.twist;
        let frames = &mut self.frames;
        model.rotations(q, &mut self.rot);
        scratch.fill(0.0);
        for (j, &c) in self.boundary.iter().enumerate() {
            scratch[c] = 1.0;
            model.frames_velocity(q, scratch, &self.rot, frames);
            scratch[c] = 0.0;
            for i in 0..nbodies {
                twist[i * nb + j] = frames[i].vel;
            }
        }
        let schur = &mut self.chol;
        schur.copy_from_slice(&self.base);
        for (i, body) in model.bodies.iter().enumerate() {
            let w = &q[body.offset..body.offset + body.dofs];
            let nd = body.dofs;
            let mut stack = [0.0; SMALL];
            let mut heap = Vec::new();
            let ew = scratch_buf(&mut stack, &mut heap, nd);
            body.softening_band.apply(w, ew);
            let aw = dot(body.a.as_slice(), w);
            let rot = body.second_moment + dot(ew, w);
            let first = body.first_moment - body.inward(w, ew);
            let mm = [
                [body.mass_total, 0.0, -aw],
                [0.0, body.mass_total, first],
                [-aw, first, rot],
            ];
            let part = &self.parts[i];
            let g = &mut self.g[i];
            let tw = &twist[i * nb..(i + 1) * nb];
            for (gj, t) in g.iter_mut().zip(tw) {
                *gj = t[1];
            }
            let (g, u, cc) = (&g[..nb], &part.u[..nb], part.c);
            for r in 0..nb {
                let gr = tw[r];
                let mg = [
                    mm[0][0] * gr[0] + mm[0][1] * gr[1] + mm[0][2] * gr[2],
                    mm[1][0] * gr[0] + mm[1][1] * gr[1] + mm[1][2] * gr[2],
                    mm[2][0] * gr[0] + mm[2][1] * gr[1] + mm[2][2] * gr[2],
                ];
                let (g_r, u_r) = (g[r], u[r]);
                let row = &mut schur[r * nb..=r * nb + r];
                for (((x, gc), &g_c), &u_c) in row.iter_mut().zip(tw).zip(g).zip(u) {
                    *x += mg[0] * gc[0] + mg[1] * gc[1] + mg[2] * gc[2] + g_r * (u_c - cc * g_c) + u_r * g_c;
                }
            }
        }
        if !cholesky(schur, nb) {
            self.age = u32::MAX;
            return Err(ModelError::MassNotPositiveDefinite("iteration matrix"));
        }
        self.age = 0;
        Ok(())
    }

    /// `x = S^-1 r` on the unknown coordinates (prescribed ones left at 0).
    #[inline(always)]
    pub fn solve(&mut self, r: &[f64], x: &mut [f64]) {
        let nb = self.boundary.len();
        let xb = &mut self.xb;
        for j in 0..nb {
            xb[j] = r[self.boundary[j]];
        }
        for (((part, g), z), ri) in self.parts.iter().zip(&self.g).zip(&mut self.z).zip(&mut self.ri) {
            for (j, &c) in part.rows.iter().enumerate() {
                ri[j] = r[c];
            }
            part.inverse.apply(ri.as_slice(), z.as_mut_slice());
            let z = z.as_slice();
            let az = dot(part.a.as_slice(), z);
            let ni = z.len();
            for (j, col) in part.f0.as_slice().chunks_exact(ni.max(1)).enumerate().take(nb) {
                xb[j] -= dot(col, z) + g[j] * az;
            }
        }
        cholesky_solve(&self.chol, nb, xb);
        x.fill(0.0);
        for (j, &c) in self.boundary.iter().enumerate() {
            x[c] = xb[j];
        }
        for ((part, g), z) in self.parts.iter().zip(&self.g).zip(&mut self.z) {
            let gx: f64 = (0..nb).map(|j| g[j] * xb[j]).sum();
            let z = z.as_mut_slice();
            let ni = z.len();
            for (j, col) in part.x0.as_slice().chunks_exact(ni.max(1)).enumerate().take(nb) {
                let xj = xb[j];
                for (zi, ci) in z.iter_mut().zip(col) {
                    *zi -= xj * ci;
                }
            }
            for (zi, yi) in z.iter_mut().zip(part.y.as_slice()) {
                *zi -= gx * yi;
            }
            for (j, &c) in part.rows.iter().enumerate() {
                x[c] = z[j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::BoundaryCondition;
    use crate::nonlinear::{Options, Servo};

    /// The Schur-complement solve equals a dense solve of
    /// `M(q) + c_K (K + servo kp) + c_C (C + hub friction + servo kd)` at a
    /// bent, deflected configuration (to the reference's round-off): on the
    /// lab arm's 8 elements per link (dense interior blocks) and at 40
    /// (banded factors, with the modal damping by Woodbury, or Rayleigh in
    /// the band). Split into frames, the same at a bent pose of straight
    /// links: at a deflected one the structured matrix leaves out the
    /// inertial couplings of the shortening (proportional to the slopes),
    /// which the step's Newton iteration absorbs (about two corrections a
    /// step at 21 % deflection, tests/large_deflection.rs).
    #[test]
    fn structured_solve_matches_dense() {
        use crate::model::{Damping, Structural};
        let servo = [
            Servo { kp: 3.0, kd: 0.4 },
            Servo { kp: 2.0, kd: 0.1 },
            Servo { kp: 1.0, kd: 0.2 },
        ];
        let lab = crate::scenario::Scenario::lab()
            .arm
            .with_servo(|j| servo[j])
            .unwrap();
        let fine = lab.with_elements(40).unwrap();
        let rayleigh = fine
            .with_damping(Damping {
                enabled: true,
                structural: Structural::Rayleigh {
                    alpha: 0.3,
                    beta: 2e-5,
                },
            })
            .unwrap();
        let lab_rayleigh = lab.with_damping(rayleigh.damping).unwrap();
        for ((arm, frames), bc) in [
            (&lab, 1),
            (&lab_rayleigh, 4),
            (&fine, 1),
            (&rayleigh, 1),
            (&rayleigh, 3),
        ]
        .into_iter()
        .flat_map(|a| BoundaryCondition::BOTH.into_iter().map(move |bc| (a, bc)))
        {
            let options = Options {
                frames_per_link: frames,
                ..Options::default()
            };
            let model = Nonlinear::new(arm, bc, &options).unwrap();
            let banded = model.bodies[0].dofs > DENSE_LINK;
            let n = model.size();
            let q: Vec<f64> = (0..n)
                // The elastic part as rough as on 8 elements, whatever the mesh.
                .map(|i| {
                    0.3 * ((i as f64) * 1.7).sin()
                        * if i < 3 {
                            3.0
                        } else if frames > 1 {
                            // Segmented: exact only where the shortening's
                            // couplings vanish, at zero deflection (see below).
                            0.0
                        } else {
                            0.08 / arm.links()[0].elements as f64
                        }
                })
                .collect();
            let (c_k, c_c) = (0.25e-6, 0.5e-3);
            let mut solver = Solver::new(&model, c_k, c_c).unwrap();
            let mut scratch = vec![0.0; n];
            solver.factor(&model, &q, &mut scratch).unwrap();
            let mut s = model.mass_matrix(&q) + model.stiffness_matrix() * c_k;
            for b in &model.bodies {
                let mut view = s.view_mut((b.offset, b.offset), (b.dofs, b.dofs));
                view += &b.damping * c_c;
            }
            let p = model.prescribed();
            if p == 0 {
                for j in 0..3 {
                    s[(j, j)] += c_k * servo[j].kp + c_c * (servo[j].kd + model.friction[j]);
                }
            }
            let r: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.37).cos()).collect();
            let mut x = vec![0.0; n];
            solver.solve(&r, &mut x);
            let nf = n - p;
            let sf = s.view((p, p), (nf, nf)).into_owned();
            let rf = DVector::from_column_slice(&r[p..]);
            let dense = sf.lu().solve(&rf).unwrap();
            let err = (0..nf).map(|i| (x[p + i] - dense[i]).abs()).fold(0.0, f64::max);
            // The dense LU reference's own round-off grows with the condition
            // number, as the fourth power of the element count: 1.5e-10 at 8
            // elements, 6.8e-9 at 40 (the dense interior inverse the banded
            // solve replaced gave the same 6.8e-9).
            let tolerance = if banded { 2e-8 } else { 1e-9 };
            assert!(
                err <= tolerance * dense.amax(),
                "{bc}, banded {banded}, {frames} frames: {err:e} vs {:e}",
                dense.amax()
            );
            if banded {
                assert!(solver
                    .parts
                    .iter()
                    .all(|p| matches!(p.inverse, Interior::Banded(_))));
            }
        }
    }
}
