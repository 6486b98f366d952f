#![allow(clippy::needless_range_loop)] // mode and joint numbers index several arrays at once
//! Element and assembly properties of both boundary-condition models.

mod common;
use common::*;
use flexarm_core::model::{consistent_free_hub, second_order, BoundaryCondition, Payload};
use nalgebra::DVector;

fn symmetric(m: &nalgebra::DMatrix<f64>) -> f64 {
    (m - m.transpose()).abs().max() / m.abs().max().max(f64::MIN_POSITIVE)
}

#[test]
fn mass_and_stiffness_are_symmetric_and_mass_is_positive_definite() {
    for damping in [undamped(), flexarm_core::model::Damping::default()] {
        let arm = three_link(5, damping);
        for bc in BoundaryCondition::BOTH {
            let s = second_order(&arm, bc);
            assert!(symmetric(&s.mass_dense()) < 1e-14, "{bc} M");
            assert!(symmetric(&s.stiffness_dense()) < 1e-14, "{bc} K");
            assert!(symmetric(&s.hub_damping()) <= 1e-14, "{bc} C");
            assert!(
                s.mass_dense().clone().cholesky().is_some(),
                "{bc} M not positive definite"
            );
        }
    }
}

/// The rigid translation of the beam shape is not an admissible motion
/// (y(0) = 0), but the kinetic energy of a rigid rotation about joint 1 at
/// unit rate is the arm's inertia about joint 1, computed by hand here.
#[test]
fn rigid_rotation_inertia_matches_hand_calculation() {
    let arm = three_link(4, undamped());
    let ls: Vec<_> = arm.links().to_vec();
    let mut inertia = 0.0;
    let mut x0 = 0.0;
    for l in &ls {
        let m = l.section.mass_per_length;
        inertia += m * ((x0 + l.length).powi(3) - x0.powi(3)) / 3.0;
        x0 += l.length;
    }
    let joints = arm.joints();
    let (x2, x3) = (ls[0].length, ls[0].length + ls[1].length);
    inertia += joints[1].mass * x2 * x2 + joints[2].mass * x3 * x3;
    inertia += joints
        .iter()
        .map(flexarm_core::model::Joint::reflected_inertia)
        .sum::<f64>();
    let (mp, ip) = arm.payload.effective();
    inertia += mp * x0 * x0 + ip;

    // Pinned-free: the rigid rotation is theta = 1, y = x, slopes 1.
    let s = second_order(&arm, BoundaryCondition::PinnedFree);
    let q = rigid_rotation(&arm, &s);
    let ke = (q.transpose() * &s.mass_dense() * &q)[0];
    assert!(rel(ke, inertia) < 1e-12, "{ke} vs {inertia}");
    // Clamped-free coordinates: theta_1 = 1, everything else 0.
    let c = second_order(&arm, BoundaryCondition::ClampedFree);
    assert!(
        rel(c.mass_dense()[(0, 0)], inertia) < 1e-12,
        "{} vs {inertia}",
        c.mass_dense()[(0, 0)]
    );
}

/// The rigid rotation q = [1, h, 1, 2h, 1, ...] of docs/physics.md §2.1: every
/// node at `y = x`, every slope 1.
fn rigid_rotation(arm: &flexarm_core::model::Arm, s: &flexarm_core::model::SecondOrder) -> DVector<f64> {
    let nodal: Vec<Vec<(f64, f64)>> = arm
        .links()
        .iter()
        .enumerate()
        .map(|(l, link)| {
            let (x0, h) = (arm.joint_position(l), link.length / link.elements as f64);
            (0..=link.elements).map(|a| (x0 + a as f64 * h, 1.0)).collect()
        })
        .collect();
    s.coordinates_from_nodal(&nodal)
}

#[test]
fn rigid_rotation_is_in_the_null_space_of_pinned_free_stiffness() {
    let arm = three_link(6, undamped());
    let s = second_order(&arm, BoundaryCondition::PinnedFree);
    let q = rigid_rotation(&arm, &s);
    assert_eq!(q[0], 1.0);
    let residual = (&s.stiffness_dense() * &q).norm() / (s.stiffness_dense().norm() * q.norm());
    assert!(residual < 1e-13, "{residual}");
    // And it is the only kind of null vector besides the hinge mechanisms:
    // the pinned-free stiffness has exactly one zero eigenvalue per joint.
    let eig = s.stiffness_dense().clone().symmetric_eigen();
    let max = eig.eigenvalues.amax();
    let zeros = eig.eigenvalues.iter().filter(|l| l.abs() < 1e-10 * max).count();
    assert_eq!(zeros, 3);
    // The clamped-free elastic block is non-singular.
    let c = second_order(&arm, BoundaryCondition::ClampedFree);
    let kw = c
        .stiffness_dense()
        .view((3, 3), (c.free(), c.free()))
        .into_owned();
    assert!(kw.cholesky().is_some());
}

#[test]
fn total_mass_is_the_translational_mass() {
    // A unit transverse translation is not admissible, but sum of the
    // consistent element masses is: check the arm's total mass against the
    // element matrices directly.
    let arm = single_link(
        0.7,
        9,
        0.0,
        Payload {
            enabled: true,
            mass: 0.2,
            inertia: 0.0,
        },
        undamped(),
    );
    let l = arm.links()[0];
    let mut total = 0.0;
    let h = l.length / l.elements as f64;
    let u = nalgebra::Vector4::new(1.0, 0.0, 1.0, 0.0);
    for _ in 0..l.elements {
        total += (u.transpose() * flexarm_core::fem::element_mass(l.section.mass_per_length, h) * u)[0];
    }
    assert!(rel(total + 0.2, arm.total_mass()) < 1e-13);
}

#[test]
fn consistent_free_hub_has_the_paper_form_for_one_element() {
    // docs/physics.md §2.2: M = [[J_h + m L^3/3 + m_p L^2 + I_p, r^T], [r, M_w]],
    // r = [7 m L^2/20, -m L^3/20] + [m_p L, I_p] for n = 1.
    let (l, j, mp, ip) = (0.8, 0.01, 0.1, 0.002);
    let arm = single_link(
        l,
        1,
        j,
        Payload {
            enabled: true,
            mass: mp,
            inertia: ip,
        },
        undamped(),
    );
    let m = strip().mass_per_length;
    let s = consistent_free_hub(&arm);
    let expect_00 = j + m * l.powi(3) / 3.0 + mp * l * l + ip;
    assert!(rel(s.mass_dense()[(0, 0)], expect_00) < 1e-13);
    assert!(rel(s.mass_dense()[(0, 1)], 7.0 * m * l * l / 20.0 + mp * l) < 1e-13);
    assert!(rel(s.mass_dense()[(0, 2)], -m * l.powi(3) / 20.0 + ip) < 1e-12);
    assert_eq!(
        s.stiffness_dense().row(0).iter().map(|v| v.abs()).sum::<f64>(),
        0.0
    );
}
