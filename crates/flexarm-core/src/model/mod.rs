//! The two boundary-condition models of the same arm, as second-order
//! systems `M q'' + C q' + K q = B u` (docs/physics.md §2-4).
//!
//! ```text
//!   pinned-free   q = [theta_1, y_1, y'_1, ..., y'_in(joint 2), y'_out(joint 2), ...]
//!                 absolute nodal displacements and slopes; y(0) = 0 and the
//!                 root slope is the hub angle (docs/physics.md §2.1). At joints 2
//!                 and 3 the slope has an inboard and an outboard DOF (a hinge).
//!   clamped-free  q = [theta_1 .. theta_k, w_1, w'_1, ...]
//!                 joint angles (held by the servos) and the elastic deflection
//!                 w in the frame of joint 1, clamped at the root and C1 at the
//!                 joints: y(x) = sum_{x_j <= x} (x - x_j) theta_j + w(x).
//!   servo         the pinned-free coordinates, with each joint's PD servo
//!                 added: K += kp_j r_j r_j^T, C += kd_j r_j r_j^T, r_j the
//!                 joint-angle row (docs/physics.md §9).
//! ```
//!
//! Both are built from one [`Discretisation`] (which node carries which DOF,
//! and the kinematic map from coordinates to the absolute displacement field).
//! The pinned-free mass matrix is assembled from the closed-form element
//! matrices; the clamped-free mass matrix is integrated from the kinematic
//! map by Gauss quadrature. Freeing the joint angles of the second gives the
//! "clamped beam on a free motor hub" (docs/physics.md §2.2, consistent form),
//! [`consistent_free_hub`], which must have the frequencies of the first: two
//! independent constructions of one physical system, compared in the tests.
//!
//! Choices beyond the paper (docs/physics.md §7):
//! - the rotor inertia `J_h` of joint `i` acts on the absolute slope just
//!   outboard of the joint; its motor mass is a point mass at the joint;
//! - in clamped-free, a joint torque command `u_i` moves the servo along the
//!   rigid-arm response `J_i theta_i'' + b_i theta_i' = u_i`, where `J_i` is
//!   the inertia outboard of joint `i` with the other joints held; the servo
//!   torque that takes is an output.

pub mod arm;

use nalgebra::{DMatrix, DVector};
use nalgebra_sparse::{CooMatrix, CscMatrix};

use crate::error::ModelError;
use crate::fem;
pub use arm::{Arm, Damping, Joint, Link, Payload, Section, Servo, Structural};

/// How the joints hold the links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoundaryCondition {
    /// Every joint free to rotate under its motor torque.
    PinnedFree,
    /// Every joint held by its position servo.
    ClampedFree,
    /// Every joint driven by its PD servo of finite gains (`servo_kp`,
    /// `servo_kd`) on its joint angle: pinned-free at zero gain,
    /// clamped-free as `kp -> inf`.
    Servo,
}

impl BoundaryCondition {
    /// Both conditions, pinned-free first.
    pub const BOTH: [BoundaryCondition; 2] = [BoundaryCondition::PinnedFree, BoundaryCondition::ClampedFree];

    /// Every condition, in the order of the servo gain: pinned-free (no
    /// servo), servo, clamped-free (infinitely stiff servo).
    pub const ALL: [BoundaryCondition; 3] = [
        BoundaryCondition::PinnedFree,
        BoundaryCondition::Servo,
        BoundaryCondition::ClampedFree,
    ];

    /// The name used in files and messages (`pinned-free`, `clamped-free`, `servo`).
    pub fn name(self) -> &'static str {
        match self {
            BoundaryCondition::PinnedFree => "pinned-free",
            BoundaryCondition::ClampedFree => "clamped-free",
            BoundaryCondition::Servo => "servo",
        }
    }

    /// The name as a key of JSON objects and Python dicts (`pinned_free`, ...).
    pub fn key(self) -> String {
        self.name().replace('-', "_")
    }

    /// The condition named `name` (`pinned-free`, `clamped-free`, `servo`;
    /// underscores for dashes accepted).
    pub fn from_name(name: &str) -> Option<BoundaryCondition> {
        let name = name.replace('_', "-");
        BoundaryCondition::ALL.into_iter().find(|b| b.name() == name)
    }

    /// Whether the joint angles are coordinates the model leaves free
    /// (pinned-free and servo) rather than held (clamped-free).
    pub fn joints_free(self) -> bool {
        self != BoundaryCondition::ClampedFree
    }
}

impl std::fmt::Display for BoundaryCondition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A sparse row: `(coordinate index, coefficient)`.
type Row = Vec<(usize, f64)>;

fn dense(row: &Row, n: usize) -> DVector<f64> {
    let mut v = DVector::zeros(n);
    for &(i, c) in row {
        v[i] += c;
    }
    v
}

fn add_outer(m: &mut CooMatrix<f64>, row: &Row, scale: f64) {
    if scale == 0.0 {
        return;
    }
    for &(i, a) in row {
        for &(j, b) in row {
            m.push(i, j, scale * a * b);
        }
    }
}

/// Entry `(i, j)` of a sparse matrix (0 where it has none).
pub fn entry(m: &CscMatrix<f64>, i: usize, j: usize) -> f64 {
    m.get_entry(i, j)
        .map_or(0.0, nalgebra_sparse::SparseEntry::into_value)
}

/// The dense block of `m` at `(row, col)` of `shape`.
pub fn dense_block(
    m: &CscMatrix<f64>,
    (row, col): (usize, usize),
    (rows, cols): (usize, usize),
) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(rows, cols);
    for c in col..col + cols {
        let column = m.col(c);
        for (r, v) in column.row_indices().iter().zip(column.values()) {
            if (row..row + rows).contains(r) {
                out[(r - row, c - col)] = *v;
            }
        }
    }
    out
}

/// The sparse block of `m` from `(first, first)` to the end (a free
/// partition).
pub fn trailing_block(m: &CscMatrix<f64>, first: usize) -> CscMatrix<f64> {
    let n = m.nrows() - first;
    let mut coo = CooMatrix::new(n, n);
    for c in first..m.ncols() {
        let column = m.col(c);
        for (r, v) in column.row_indices().iter().zip(column.values()) {
            if *r >= first {
                coo.push(r - first, c - first, *v);
            }
        }
    }
    CscMatrix::from(&coo)
}

/// `y = m x` for a sparse `m`.
pub fn multiply(m: &CscMatrix<f64>, x: &[f64], y: &mut [f64]) {
    y.fill(0.0);
    for (c, col) in m.col_iter().enumerate() {
        let xc = x[c];
        if xc == 0.0 {
            continue;
        }
        for (r, v) in col.row_indices().iter().zip(col.values()) {
            y[*r] += v * xc;
        }
    }
}

/// Which DOFs each node carries, and the kinematic map.
#[derive(Debug, Clone)]
pub struct Discretisation {
    /// Leading coordinates that are joint angles (clamped form), 0 for pinned.
    joint_coords: usize,
    /// Per link, per node `a = 0..=n`: (y DOF, outboard slope DOF).
    nodes: Vec<Vec<(Option<usize>, Option<usize>)>>,
    /// Per link, the inboard slope DOF at its tip (equals the outboard slope
    /// of the next root in the clamped form; differs across a hinge).
    x0: Vec<f64>,
    h: Vec<f64>,
    /// Flexural rigidity of each link, N m^2.
    rigidity: Vec<f64>,
    size: usize,
    names: Vec<String>,
}

impl Discretisation {
    fn new(arm: &Arm, bc: BoundaryCondition) -> Self {
        let k = arm.joint_count();
        let mut names = Vec::new();
        let joint_coords = match bc {
            BoundaryCondition::PinnedFree | BoundaryCondition::Servo => 0,
            BoundaryCondition::ClampedFree => {
                for j in 0..k {
                    names.push(format!("theta{}", j + 1));
                }
                k
            }
        };
        let mut next = joint_coords;
        let mut new_dof = |names: &mut Vec<String>, name: String| {
            names.push(name);
            next += 1;
            next - 1
        };
        let mut nodes: Vec<Vec<(Option<usize>, Option<usize>)>> = Vec::new();
        for (l, link) in arm.links().iter().enumerate() {
            let mut row = Vec::with_capacity(link.elements + 1);
            for a in 0..=link.elements {
                let entry = if a == 0 {
                    if l == 0 {
                        if bc.joints_free() {
                            (None, Some(new_dof(&mut names, "theta1".into())))
                        } else {
                            (None, None)
                        }
                    } else {
                        let prev: &(Option<usize>, Option<usize>) =
                            nodes[l - 1].last().expect("link has nodes");
                        if bc.joints_free() {
                            (
                                prev.0,
                                Some(new_dof(&mut names, format!("link{}_root_slope", l + 1))),
                            )
                        } else {
                            *prev
                        }
                    }
                } else {
                    let prefix = if bc.joints_free() { "y" } else { "w" };
                    (
                        Some(new_dof(&mut names, format!("{prefix}_link{}_node{a}", l + 1))),
                        Some(new_dof(
                            &mut names,
                            format!("{prefix}_slope_link{}_node{a}", l + 1),
                        )),
                    )
                };
                row.push(entry);
            }
            nodes.push(row);
        }
        let x0 = (0..k).map(|i| arm.joint_position(i)).collect();
        let h = arm.links().iter().map(|l| l.length / l.elements as f64).collect();
        Discretisation {
            joint_coords,
            nodes,
            x0,
            h,
            rigidity: arm.links().iter().map(|l| l.section.flexural_rigidity).collect(),
            size: next,
            names,
        }
    }

    fn element_dofs(&self, link: usize, e: usize) -> [Option<usize>; 4] {
        let a = self.nodes[link][e];
        let b = self.nodes[link][e + 1];
        [a.0, a.1, b.0, b.1]
    }

    /// Rows giving `y` and `y'` (outboard side) at local coordinate `s` of
    /// element `e` of link `link`.
    fn field_rows(&self, link: usize, e: usize, s: f64) -> (Row, Row) {
        let h = self.h[link];
        let x = self.x0[link] + (e as f64 + s) * h;
        let mut y = Row::new();
        let mut dy = Row::new();
        for j in 0..self.joint_coords.min(link + 1) {
            y.push((j, x - self.x0[j]));
            dy.push((j, 1.0));
        }
        let n = fem::shape(s, h);
        let dn = fem::shape_dx(s, h);
        for (a, dof) in self.element_dofs(link, e).iter().enumerate() {
            if let Some(d) = dof {
                y.push((*d, n[a]));
                dy.push((*d, dn[a]));
            }
        }
        (y, dy)
    }

    fn root_rows(&self, link: usize) -> (Row, Row) {
        self.field_rows(link, 0, 0.0)
    }

    fn tip_rows(&self, link: usize) -> (Row, Row) {
        let n = self.nodes[link].len() - 2;
        self.field_rows(link, n, 1.0)
    }

    /// Rotation of joint `j` relative to the link before it (or to ground).
    fn relative_rotation_row(&self, j: usize) -> Row {
        let mut row = self.root_rows(j).1;
        if j > 0 {
            row.extend(self.tip_rows(j - 1).1.into_iter().map(|(i, c)| (i, -c)));
        }
        row
    }

    /// Elastic tip deflection of link `l` in its root frame:
    /// `w_l = y(tip) - y(root) - L_l y'(root+)`.
    fn elastic_tip_row(&self, arm: &Arm, l: usize) -> Row {
        let (y_tip, _) = self.tip_rows(l);
        let (y_root, dy_root) = self.root_rows(l);
        let length = arm.links()[l].length;
        let mut row = y_tip;
        row.extend(y_root.into_iter().map(|(i, c)| (i, -c)));
        row.extend(dy_root.into_iter().map(|(i, c)| (i, -length * c)));
        row
    }

    fn stiffness(&self, arm: &Arm) -> CooMatrix<f64> {
        let mut k = CooMatrix::new(self.size, self.size);
        for (l, link) in arm.links().iter().enumerate() {
            let ke = fem::element_stiffness(link.section.flexural_rigidity, self.h[l]);
            for e in 0..link.elements {
                let dofs = self.element_dofs(l, e);
                for (a, da) in dofs.iter().enumerate() {
                    for (b, db) in dofs.iter().enumerate() {
                        if let (Some(i), Some(j)) = (da, db) {
                            k.push(*i, *j, ke[(a, b)]);
                        }
                    }
                }
            }
        }
        k
    }

    /// Beam mass from the closed-form element matrices (valid when the
    /// coordinates are nodal values, i.e. without joint-angle coordinates).
    fn beam_mass_closed_form(&self, arm: &Arm) -> CooMatrix<f64> {
        assert_eq!(self.joint_coords, 0, "closed-form mass needs nodal coordinates");
        let mut m = CooMatrix::new(self.size, self.size);
        for (l, link) in arm.links().iter().enumerate() {
            let me = fem::element_mass(link.section.mass_per_length, self.h[l]);
            for e in 0..link.elements {
                let dofs = self.element_dofs(l, e);
                for (a, da) in dofs.iter().enumerate() {
                    for (b, db) in dofs.iter().enumerate() {
                        if let (Some(i), Some(j)) = (da, db) {
                            m.push(*i, *j, me[(a, b)]);
                        }
                    }
                }
            }
        }
        m
    }

    /// Beam mass `∫ m y_row y_row^T dx` by 4-point Gauss quadrature of the
    /// kinematic map (exact: the integrand is a degree-6 polynomial).
    fn beam_mass_quadrature(&self, arm: &Arm) -> CooMatrix<f64> {
        let mut m = CooMatrix::new(self.size, self.size);
        for (l, link) in arm.links().iter().enumerate() {
            let h = self.h[l];
            for e in 0..link.elements {
                for (s, w) in fem::gauss4() {
                    let (y, _) = self.field_rows(l, e, s);
                    add_outer(&mut m, &y, link.section.mass_per_length * w * h);
                }
            }
        }
        m
    }

    /// Motor masses and rotor inertias at the joints, payload at the tip.
    fn add_lumped(&self, arm: &Arm, m: &mut CooMatrix<f64>) {
        for (j, joint) in arm.joints().iter().enumerate() {
            let (y, dy) = self.root_rows(j);
            if j > 0 {
                add_outer(m, &y, joint.mass);
            }
            add_outer(m, &dy, joint.reflected_inertia());
        }
        let (mp, ip) = arm.payload.effective();
        let (y, dy) = self.tip_rows(arm.joint_count() - 1);
        add_outer(m, &y, mp);
        add_outer(m, &dy, ip);
    }

    /// Absolute displacement rows at every node (for drawing the arm).
    fn node_field(&self, arm: &Arm) -> (Vec<f64>, CscMatrix<f64>) {
        let mut xs = Vec::new();
        let mut rows: Vec<Row> = Vec::new();
        for (l, link) in arm.links().iter().enumerate() {
            for e in 0..link.elements {
                let start = i32::from(!(l == 0 && e == 0));
                for s in start..=1 {
                    // s = 0 only for the very first node.
                    let s = s as f64;
                    xs.push(self.x0[l] + (e as f64 + s) * self.h[l]);
                    rows.push(self.field_rows(l, e, s).0);
                }
            }
        }
        let mut field = CooMatrix::new(rows.len(), self.size);
        for (r, row) in rows.iter().enumerate() {
            for &(c, v) in row {
                field.push(r, c, v);
            }
        }
        (xs, CscMatrix::from(&field))
    }

    /// Coordinates of a nodal field `(y, y')` with every joint angle zero.
    fn coordinates_from_nodal(&self, nodal: &[Vec<(f64, f64)>]) -> DVector<f64> {
        let mut q = DVector::zeros(self.size);
        for (l, row) in self.nodes.iter().enumerate() {
            for (a, (yd, sd)) in row.iter().enumerate() {
                let (y, s) = nodal[l][a];
                if let Some(i) = yd {
                    q[*i] = y;
                }
                if let Some(i) = sd {
                    q[*i] = s;
                }
            }
        }
        // Inboard slopes across hinges (pinned form): the tip slope DOF of the
        // previous link was set by its own node entry already.
        q
    }
}

/// A linear second-order model of one boundary condition, with its outputs.
#[derive(Debug, Clone)]
pub struct SecondOrder {
    /// The condition it models.
    pub bc: BoundaryCondition,
    /// Name of each coordinate (`theta1`, `y1`, `s1`, ...).
    pub dof_names: Vec<String>,
    /// The first `prescribed` coordinates are held by the joint servos
    /// (clamped-free: the joint angles); the rest are free.
    pub prescribed: usize,
    /// kg, kg m, kg m^2 (mixed translational/rotational coordinates),
    /// sparse (banded: each element couples four consecutive coordinates).
    pub mass: CscMatrix<f64>,
    /// N/m, N, N m (as the coordinates), sparse.
    pub stiffness: CscMatrix<f64>,
    /// `b_j + kd_j` of each joint (hub friction and servo rate gain; 0 for
    /// a held joint), N m s/rad.
    pub joint_friction: Vec<f64>,
    /// Generalized force of each joint torque on the free coordinates, `n x k`.
    pub input: DMatrix<f64>,
    /// Servo reference model of each prescribed coordinate:
    /// `inertia_i theta_i'' + friction_i theta_i' = u_i`.
    pub reference_inertia: Vec<f64>,
    /// `friction_i` of the reference model, N m s/rad.
    pub reference_friction: Vec<f64>,
    /// Rows mapping `q` to joint angles, elastic tip deflections, absolute
    /// tip displacements (`k x n` each).
    pub joint_angle: DMatrix<f64>,
    /// Rows mapping `q` to the elastic tip deflections.
    pub elastic_tip: DMatrix<f64>,
    /// Rows mapping `q` to the absolute tip displacements.
    pub absolute_tip: DMatrix<f64>,
    /// Node positions along the straight arm (m) and rows mapping `q` to the
    /// absolute displacement there.
    pub node_x: Vec<f64>,
    /// Rows mapping `q` to the absolute displacement at every node.
    pub node_field: CscMatrix<f64>,
    /// Number of zero-frequency (rigid) modes of the free partition.
    pub rigid_modes: usize,
    /// The servo gains of each joint in the model (zero but in the `servo`
    /// condition); `kp` is in `stiffness`, `kd` in [`SecondOrder::hub_damping`] and
    /// `joint_friction`.
    pub servo: Vec<Servo>,
    /// Structural damping to apply to the flexible modes (None: damping off).
    pub structural: Option<Structural>,
    discretisation: Discretisation,
    /// The hinged arm's exact flexibility (pinned-free and the servo
    /// condition, whose springs sit on the same hinges).
    hinged: Option<HingedFlexibility>,
    /// The servo condition's stiffness without its springs (pinned-free's).
    unsprung: Option<CscMatrix<f64>>,
}

/// The exact inverse of the clamped-free stiffness `K_ff` (the free
/// coordinates of a cantilever chain held at its joints), by beam statics
/// rather than by factoring `K_ff`. Hermite elements are exact at the nodes
/// for nodal loads, so the static deflection under nodal forces `f_i` and
/// moments `c_i` is that of the continuous beam: the bending moment
/// `EI y'' = m(x) = sum_{x_i > x} f_i (x_i - x) + c_i`, linear within each
/// element (a backward sweep of shear and moment), integrated twice from
/// the clamped root (a forward sweep): per element of length `h`,
/// `theta_b = theta_a + h (m_a + m_b) / (2 EI)`,
/// `y_b = y_a + h theta_a + h^2 (2 m_a + m_b) / (6 EI)`.
///
/// Why: every sum is of physical moments and slopes, so the result is
/// accurate to a few ulps whatever the mesh, whereas `K_ff` itself is
/// stored with a relative error of an ulp in entries of size `EI / h^3`
/// that cancel to the small stiffness of a smooth shape: the lowest
/// eigenvalue of the stored matrix is off by about `eps lambda_max`, 7e-7
/// of the first clamped-free mode at 200 elements per link.
#[derive(Debug, Clone)]
pub struct Flexibility {
    /// `(h, EI)` of each element, root to tip (element `i` ends at free
    /// node `i`, whose coordinates are `2 i` (deflection) and `2 i + 1`
    /// (slope)).
    elements: Vec<(f64, f64)>,
}

impl Flexibility {
    /// Of a clamped-form discretisation (joint angles first, then the
    /// nodes' deflection and slope, root to tip).
    fn of(d: &Discretisation) -> Option<Flexibility> {
        let mut elements = Vec::new();
        let mut next = d.joint_coords;
        if next == 0 {
            return None;
        }
        for (l, nodes) in d.nodes.iter().enumerate() {
            for node in &nodes[1..] {
                // The free coordinates must run node by node, deflection
                // then slope, from the root.
                if *node != (Some(next), Some(next + 1)) {
                    return None;
                }
                next += 2;
                elements.push((d.h[l], d.rigidity[l]));
            }
        }
        (next == d.size).then_some(Flexibility { elements })
    }

    /// `x = K_ff^-1 f`.
    pub fn apply(&self, f: &[f64], x: &mut [f64]) {
        let n = self.elements.len();
        // m_a, m_b: the moment just outboard of the element's first node
        // and just inboard of its last.
        let mut moments = vec![(0.0, 0.0); n];
        let (mut shear, mut outboard) = (0.0, 0.0);
        for i in (0..n).rev() {
            let (h, _) = self.elements[i];
            let inboard_of_node = outboard + f[2 * i + 1];
            shear += f[2 * i];
            let at_root = inboard_of_node + shear * h;
            moments[i] = (at_root, inboard_of_node);
            outboard = at_root;
        }
        let (mut y, mut theta) = (0.0, 0.0);
        for (i, ((h, ei), (ma, mb))) in self.elements.iter().zip(&moments).enumerate() {
            y += h * theta + h * h * (2.0 * ma + mb) / (6.0 * ei);
            theta += h * (ma + mb) / (2.0 * ei);
            x[2 * i] = y;
            x[2 * i + 1] = theta;
        }
    }
}

/// The exact flexibility of the hinged (pinned-free) arm on its flexible
/// modes, by inertia relief in the free-hub coordinates (the clamped-free
/// coordinates with every joint angle free, `q_p = T q_c`): a load `b` is
/// first relieved of its rigid part, `b' = b - M R R^T b` (`R` the
/// `M`-orthonormal hinge rotations, exactly `T` of the unit joint angles);
/// `b'` then loads no joint angle, so `K_p x = b'` is solved by the
/// cantilever chain's [`Flexibility`], `x = T [0; K_ww^-1 (T^T b')_w]`, and
/// `x` is made `M`-orthogonal to `R`. So the operator is `sum_flexible
/// phi phi^T / omega^2`, computed by statics as for clamped-free, with no
/// factorisation and no round-off of the stored `K`.
#[derive(Debug, Clone)]
pub struct HingedFlexibility {
    t: CscMatrix<f64>,
    joints: usize,
    flex: Flexibility,
    mass: CscMatrix<f64>,
    rigid: DMatrix<f64>,
}

impl HingedFlexibility {
    fn new(arm: &Arm, pinned: &Discretisation, mass: &CscMatrix<f64>) -> Option<HingedFlexibility> {
        let hub = Discretisation::new(arm, BoundaryCondition::ClampedFree);
        let flex = Flexibility::of(&hub)?;
        let k = hub.joint_coords;
        let mut coo = CooMatrix::new(pinned.size, hub.size);
        let mut set = |dof: Option<usize>, row: &Row| {
            if let Some(i) = dof {
                for &(c, v) in row {
                    coo.push(i, c, v);
                }
            }
        };
        for (l, nodes) in pinned.nodes.iter().enumerate() {
            for (a, (y, slope)) in nodes.iter().enumerate() {
                if a == 0 {
                    // The root slope of the link (its y is the previous
                    // link's last node, or held at zero).
                    set(*slope, &hub.field_rows(l, 0, 0.0).1);
                } else {
                    let (ry, rs) = hub.field_rows(l, a - 1, 1.0);
                    set(*y, &ry);
                    set(*slope, &rs);
                }
            }
        }
        let t = CscMatrix::from(&coo);
        if t.nnz() == 0 || pinned.size != hub.size {
            return None;
        }
        // The hinge rotations, M-orthonormalised.
        let mut r = dense_block(&t, (0, 0), (pinned.size, k));
        let mut mr = DMatrix::zeros(pinned.size, k);
        for j in 0..k {
            multiply(mass, r.column(j).as_slice(), mr.column_mut(j).as_mut_slice());
        }
        let l = r.tr_mul(&mr).cholesky()?.l();
        r = l.solve_lower_triangular(&r.transpose())?.transpose();
        Some(HingedFlexibility {
            t,
            joints: k,
            flex,
            mass: mass.clone(),
            rigid: r,
        })
    }

    /// `x -= R R^T M x` (or, with `load`, `b -= M R R^T b`).
    fn relieve(&self, x: &mut [f64], load: bool) {
        let n = x.len();
        let mut mx = vec![0.0; n];
        if load {
            let c = self.rigid.tr_mul(&DVector::from_column_slice(x));
            let rc = &self.rigid * c;
            multiply(&self.mass, rc.as_slice(), &mut mx);
            for (xi, m) in x.iter_mut().zip(&mx) {
                *xi -= m;
            }
        } else {
            multiply(&self.mass, x, &mut mx);
            let c = self.rigid.tr_mul(&DVector::from_column_slice(&mx));
            let rc = &self.rigid * c;
            for (xi, r) in x.iter_mut().zip(rc.iter()) {
                *xi -= r;
            }
        }
    }
}

impl crate::eigen::Inverse for HingedFlexibility {
    fn sigma(&self) -> f64 {
        0.0
    }
    fn solve(&self, b: &mut [f64]) {
        self.relieve(b, true);
        // g = T^T b'
        let nc = self.t.ncols();
        let mut g = vec![0.0; nc];
        for (c, col) in self.t.col_iter().enumerate() {
            g[c] = col
                .row_indices()
                .iter()
                .zip(col.values())
                .map(|(r, v)| v * b[*r])
                .sum();
        }
        let mut q = vec![0.0; nc];
        self.flex.apply(&g[self.joints..], &mut q[self.joints..]);
        multiply(&self.t, &q, b);
        self.relieve(b, false);
    }
    fn rigid_modes(&self) -> Option<&DMatrix<f64>> {
        Some(&self.rigid)
    }
}

impl crate::eigen::Inverse for Flexibility {
    fn sigma(&self) -> f64 {
        0.0
    }
    fn solve(&self, b: &mut [f64]) {
        let f = b.to_vec();
        self.apply(&f, b);
    }
}

impl SecondOrder {
    /// The exact inverse of the free stiffness, when the model is the
    /// clamped-free chain held at its joints ([`Flexibility`]).
    pub fn flexibility(&self) -> Option<Flexibility> {
        if self.bc != BoundaryCondition::ClampedFree || self.prescribed != self.joints() {
            return None;
        }
        Flexibility::of(&self.discretisation)
    }

    /// An exact inverse of the free stiffness by statics, when the model
    /// has one: the clamped-free chain ([`Flexibility`]) or the hinged
    /// pinned-free arm on its flexible modes ([`HingedFlexibility`]).
    pub fn exact_inverse(&self) -> Option<Box<dyn crate::eigen::Inverse>> {
        if let Some(f) = self.flexibility() {
            return Some(Box::new(f));
        }
        // With a servo spring the stiffness is no longer the hinged arm's.
        if self.servo.iter().any(|s| s.kp != 0.0) {
            return None;
        }
        self.hinged
            .clone()
            .map(|h| Box::new(h) as Box<dyn crate::eigen::Inverse>)
    }

    /// The servo condition without its springs (every `kp` zero; the rate
    /// gains stay in the damping): pinned-free's stiffness, its hinges'
    /// rigid modes and its exact flexibility. `None` for another condition.
    pub fn unsprung(&self) -> Option<SecondOrder> {
        let stiffness = self.unsprung.clone()?;
        let mut s = self.clone();
        s.stiffness = stiffness;
        s.unsprung = None;
        for servo in &mut s.servo {
            servo.kp = 0.0;
        }
        s.rigid_modes = s.joints();
        Some(s)
    }

    /// The hub friction and servo rate gain as a damping matrix over the
    /// coordinates, `sum_j (b_j + kd_j) r_j r_j^T` (`r_j` the joint-angle
    /// rows; structural damping is applied in modal form).
    pub fn hub_damping(&self) -> DMatrix<f64> {
        let n = self.size();
        let mut c = DMatrix::zeros(n, n);
        for (j, b) in self.joint_friction.iter().enumerate() {
            if *b != 0.0 {
                let r = self.joint_angle.row(j);
                c.ger(*b, &r.transpose(), &r.transpose(), 1.0);
            }
        }
        c
    }

    /// Number of coordinates.
    pub fn size(&self) -> usize {
        self.mass.nrows()
    }

    /// The mass matrix, dense.
    pub fn mass_dense(&self) -> DMatrix<f64> {
        DMatrix::from(&self.mass)
    }

    /// The stiffness matrix, dense.
    pub fn stiffness_dense(&self) -> DMatrix<f64> {
        DMatrix::from(&self.stiffness)
    }

    /// Number of free (not prescribed) coordinates.
    pub fn free(&self) -> usize {
        self.size() - self.prescribed
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.joint_angle.nrows()
    }

    /// The row of the coordinates giving the curvature `w''` of link
    /// `link` at `x` m from its root (`0 <= x <= L`): the second derivative
    /// of the Hermite interpolation in the element holding `x` (at a node,
    /// the element outboard of it; at the tip, the last). A rigid rotation
    /// adds a field linear in `x`, which has none, so this is the link's
    /// bending curvature in its own frame, 1/m.
    pub fn curvature_row(&self, link: usize, x: f64) -> DVector<f64> {
        let d = &self.discretisation;
        let h = d.h[link];
        let elements = d.nodes[link].len() - 1;
        let e = ((x / h).floor().max(0.0) as usize).min(elements - 1);
        let s = (x / h - e as f64).clamp(0.0, 1.0);
        let n = fem::shape_dxx(s, h);
        let mut row = DVector::zeros(d.size);
        for (a, dof) in d.element_dofs(link, e).iter().enumerate() {
            if let Some(i) = dof {
                row[*i] += n[a];
            }
        }
        row
    }

    /// Coordinates of a nodal field `(y, y')` per link node, joints at zero.
    pub fn coordinates_from_nodal(&self, nodal: &[Vec<(f64, f64)>]) -> DVector<f64> {
        self.discretisation.coordinates_from_nodal(nodal)
    }
}

fn build(arm: &Arm, bc: BoundaryCondition, free_hub: bool) -> SecondOrder {
    let d = Discretisation::new(arm, bc);
    let n = d.size;
    let k = arm.joint_count();
    let mut mass = if d.joint_coords == 0 {
        d.beam_mass_closed_form(arm)
    } else {
        d.beam_mass_quadrature(arm)
    };
    d.add_lumped(arm, &mut mass);
    let mass = CscMatrix::from(&mass);
    let mut stiffness = d.stiffness(arm);

    let rel: Vec<Row> = (0..k).map(|j| d.relative_rotation_row(j)).collect();
    let mut joint_angle = DMatrix::zeros(k, n);
    let mut elastic_tip = DMatrix::zeros(k, n);
    let mut absolute_tip = DMatrix::zeros(k, n);
    for (j, r) in rel.iter().enumerate() {
        joint_angle.set_row(j, &dense(r, n).transpose());
        elastic_tip.set_row(j, &dense(&d.elastic_tip_row(arm, j), n).transpose());
        absolute_tip.set_row(j, &dense(&d.tip_rows(j).0, n).transpose());
    }

    let held = bc == BoundaryCondition::ClampedFree && !free_hub;
    // The servo condition's stiffness before its springs: pinned-free's.
    let unsprung = (bc == BoundaryCondition::Servo).then(|| CscMatrix::from(&stiffness));
    let mut input = DMatrix::zeros(n, k);
    let (mut reference_inertia, mut reference_friction) = (Vec::new(), Vec::new());
    let mut joint_friction = vec![0.0; k];
    let servo: Vec<Servo> = if bc == BoundaryCondition::Servo {
        arm.joints().iter().map(|j| j.servo).collect()
    } else {
        vec![Servo::default(); k]
    };
    for j in 0..k {
        let b = arm.hub_friction(j);
        if held {
            reference_inertia.push(entry(&mass, j, j));
            reference_friction.push(b);
        } else {
            // The servo: a torsional spring kp and a dashpot kd on the
            // joint angle (relative rotation), besides the hub friction.
            let c = b + servo[j].kd;
            joint_friction[j] = c;
            add_outer(&mut stiffness, &rel[j], servo[j].kp);
            input.set_column(j, &dense(&rel[j], n));
        }
    }
    // A joint with no servo spring is a hinge: one zero-frequency mode each.
    let rigid_modes = if held {
        0
    } else {
        servo.iter().filter(|s| s.kp == 0.0).count()
    };
    let stiffness = CscMatrix::from(&stiffness);
    let (node_x, node_field) = d.node_field(arm);
    let hinged = if matches!(bc, BoundaryCondition::PinnedFree | BoundaryCondition::Servo) && !free_hub {
        HingedFlexibility::new(arm, &d, &mass)
    } else {
        None
    };
    SecondOrder {
        bc,
        dof_names: d.names.clone(),
        prescribed: if held { k } else { 0 },
        mass,
        stiffness,
        joint_friction,
        input,
        reference_inertia,
        reference_friction,
        joint_angle,
        elastic_tip,
        absolute_tip,
        node_x,
        node_field,
        rigid_modes,
        servo,
        structural: arm.damping.enabled.then_some(arm.damping.structural),
        discretisation: d,
        hinged,
        unsprung,
    }
}

/// The model of `arm` under boundary condition `bc`.
pub fn second_order(arm: &Arm, bc: BoundaryCondition) -> SecondOrder {
    build(arm, bc, false)
}

/// The clamped-free coordinates with every joint angle released: the
/// clamped beam on a free motor hub, consistent (symmetric) form of
/// docs/physics.md §2.2. Physically the pinned-free arm.
pub fn consistent_free_hub(arm: &Arm) -> SecondOrder {
    let mut s = build(arm, BoundaryCondition::ClampedFree, true);
    s.bc = BoundaryCondition::PinnedFree;
    s
}

/// The arm's static shape under a tip force with every joint held, scaled
/// so the tip deflects by `amplitude` (m). Nodal `(y, y')` per link node.
pub fn tip_deflection_shape(arm: &Arm, amplitude: f64) -> Result<Vec<Vec<(f64, f64)>>, ModelError> {
    let d = Discretisation::new(arm, BoundaryCondition::ClampedFree);
    let k = arm.joint_count();
    let tip = dense(&d.tip_rows(k - 1).0, d.size);
    let f = tip.rows(k, d.size - k).into_owned();
    // The cantilever chain's exact flexibility (statics, linear in the mesh).
    let flex = Flexibility::of(&d).ok_or(ModelError::Singular("cantilever stiffness"))?;
    let mut w = DVector::zeros(f.len());
    flex.apply(f.as_slice(), w.as_mut_slice());
    let tip_value = f.dot(&w);
    let scale = amplitude / tip_value;
    let mut out = Vec::new();
    for row in &d.nodes {
        out.push(
            row.iter()
                .map(|(y, s)| {
                    let g = |i: &Option<usize>| i.map_or(0.0, |i| w[i - k] * scale);
                    (g(y), g(s))
                })
                .collect(),
        );
    }
    Ok(out)
}
