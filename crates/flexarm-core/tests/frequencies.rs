#![allow(clippy::needless_range_loop)] // mode and joint numbers index several arrays at once
//! Natural frequencies against closed-form Euler-Bernoulli theory
//! (docs/physics.md §6 and the frequency equations derived in `flexarm_core::analytic`).
//!
//! ```text
//!  clamped-free          pinned-free on a hub       cantilever + tip mass
//!  |========== o        (J)========== o             |==========[M]
//! ```

mod common;
use common::*;
use flexarm_core::analytic;
use flexarm_core::modal::modal_basis;
use flexarm_core::model::{consistent_free_hub, second_order, BoundaryCondition, Payload};

fn frequencies(arm: &flexarm_core::model::Arm, bc: BoundaryCondition) -> Vec<f64> {
    let b = modal_basis(&second_order(arm, bc)).unwrap();
    b.omega[b.rigid..].to_vec()
}

/// Hermite cubics converge like h^4 in frequency; at 32 elements the first
/// four clamped-free modes are within 1e-7 of theory, so 1e-5 is a loose bound
/// that still catches any assembly error (a wrong entry moves them by >1e-3).
#[test]
fn clamped_free_single_link_matches_beta_l_roots() {
    let (l, n) = (0.9, 32);
    let arm = single_link(l, n, 0.0, Payload::default(), undamped());
    let s = strip();
    let w = frequencies(&arm, BoundaryCondition::ClampedFree);
    for (k, root) in analytic::clamped_free_roots(4).iter().enumerate() {
        let exact = analytic::omega(*root, s.flexural_rigidity, s.mass_per_length, l);
        assert!(rel(w[k], exact) < 1e-5, "mode {}: {} vs {exact}", k + 1, w[k]);
        assert!(w[k] >= exact * (1.0 - 1e-12), "FEM must approach from above");
    }
}

#[test]
fn physics_md_one_and_four_element_values() {
    // docs/physics.md §6: n = 1 gives beta L = 1.8796, n = 4 gives 1.87513.
    let s = strip();
    for (n, expect) in [(1, 1.8796), (4, 1.87513)] {
        let arm = single_link(1.0, n, 0.0, Payload::default(), undamped());
        let w = frequencies(&arm, BoundaryCondition::ClampedFree)[0];
        let bl = (w / (s.flexural_rigidity / s.mass_per_length).sqrt()).sqrt();
        assert!((bl - expect).abs() < 6e-5, "n = {n}: beta L = {bl}");
    }
}

/// Observed convergence order of the first two modes between n = 4, 8, 16
/// elements (n = 2 is pre-asymptotic for mode 2): log2(e_n / e_2n) within
/// 3.7..4.3 of the theoretical 4.
#[test]
fn frequency_error_falls_as_h_to_the_fourth() {
    let s = strip();
    let roots = analytic::clamped_free_roots(2);
    for mode in 0..2 {
        let exact = analytic::omega(roots[mode], s.flexural_rigidity, s.mass_per_length, 1.0);
        let err = |n: usize| {
            let arm = single_link(1.0, n, 0.0, Payload::default(), undamped());
            frequencies(&arm, BoundaryCondition::ClampedFree)[mode] / exact - 1.0
        };
        let (e2, e4, e8) = (err(4), err(8), err(16));
        for (a, b) in [(e2, e4), (e4, e8)] {
            let order = (a / b).log2();
            assert!(
                (3.7..4.3).contains(&order),
                "mode {}: order {order} ({a:e} -> {b:e})",
                mode + 1
            );
        }
    }
}

/// Pinned-free single link on a free hub of inertia J: the hub-inertia
/// frequency equation (derived in `flexarm_core::analytic`), for J from nearly
/// hinged to nearly clamped.
#[test]
fn pinned_free_with_hub_inertia_matches_frequency_equation() {
    let s = strip();
    let l: f64 = 0.6;
    for mu in [0.01, 0.3, 1.0, 10.0] {
        let j = mu * s.mass_per_length * l.powi(3);
        let arm = single_link(l, 32, j, Payload::default(), undamped());
        let w = frequencies(&arm, BoundaryCondition::PinnedFree);
        for (k, root) in analytic::hub_inertia_roots(mu, 3).iter().enumerate() {
            let exact = analytic::omega(*root, s.flexural_rigidity, s.mass_per_length, l);
            assert!(
                rel(w[k], exact) < 1e-5,
                "mu {mu} mode {}: {} vs {exact}",
                k + 1,
                w[k]
            );
        }
    }
}

#[test]
fn pinned_free_without_hub_is_hinged_free() {
    let s = strip();
    let arm = single_link(0.5, 32, 0.0, Payload::default(), undamped());
    let m = modal_basis(&second_order(&arm, BoundaryCondition::PinnedFree)).unwrap();
    assert_eq!(m.rigid, 1);
    for (k, root) in analytic::hinged_free_roots(3).iter().enumerate() {
        let exact = analytic::omega(*root, s.flexural_rigidity, s.mass_per_length, 0.5);
        assert!(rel(m.omega[1 + k], exact) < 1e-5);
    }
}

/// Cantilever with tip mass and rotary inertia: frequency equation in
/// `flexarm_core::analytic`.
#[test]
fn tip_payload_matches_cantilever_with_tip_mass() {
    let s = strip();
    let l: f64 = 0.5;
    for (alpha, jr) in [(0.5, 0.0), (2.0, 0.0), (1.0, 0.05)] {
        let payload = Payload {
            enabled: true,
            mass: alpha * s.mass_per_length * l,
            inertia: jr * s.mass_per_length * l.powi(3),
        };
        let arm = single_link(l, 32, 0.0, payload, undamped());
        let w = frequencies(&arm, BoundaryCondition::ClampedFree);
        for (k, root) in analytic::tip_mass_roots(alpha, jr, 3).iter().enumerate() {
            let exact = analytic::omega(*root, s.flexural_rigidity, s.mass_per_length, l);
            assert!(
                rel(w[k], exact) < 1e-5,
                "alpha {alpha} j {jr} mode {}: {} vs {exact}",
                k + 1,
                w[k]
            );
        }
        // And the payload switch really removes it.
        let off = single_link(
            l,
            32,
            0.0,
            Payload {
                enabled: false,
                ..payload
            },
            undamped(),
        );
        assert!(frequencies(&off, BoundaryCondition::ClampedFree)[0] > w[0] * 1.05);
    }
}

/// docs/physics.md §2.2: the clamped beam on a free motor hub (consistent form,
/// built by quadrature of the kinematic map) and the pinned-free model
/// (absolute nodal coordinates, closed-form element matrices) are one
/// physical system in two coordinate sets: equal frequencies to 1e-9.
#[test]
fn consistent_free_hub_equals_pinned_free() {
    for n in [1, 3, 8] {
        let arms = [
            single_link(
                0.7,
                n,
                2e-3,
                Payload {
                    enabled: true,
                    mass: 0.03,
                    inertia: 1e-5,
                },
                undamped(),
            ),
            three_link(n, undamped()),
        ];
        for arm in arms {
            let a = modal_basis(&second_order(&arm, BoundaryCondition::PinnedFree)).unwrap();
            let b = modal_basis(&consistent_free_hub(&arm)).unwrap();
            assert_eq!(a.omega.len(), b.omega.len());
            for k in a.rigid..a.omega.len().min(12) {
                assert!(
                    rel(a.omega[k], b.omega[k]) < 1e-9,
                    "n {n} mode {k}: {} vs {}",
                    a.omega[k],
                    b.omega[k]
                );
            }
        }
    }
}

/// Physical ordering: a free hub is softer than a clamp, so every flexible
/// pinned-free frequency of a one-link arm with a finite hub lies between
/// hinged-free and clamped-free values of the same mode index... and the
/// first pinned-free flexible mode is above the first clamped-free one.
#[test]
fn boundary_conditions_order_the_first_frequency() {
    let arm = single_link(0.6, 16, 1e-3, Payload::default(), undamped());
    let p = frequencies(&arm, BoundaryCondition::PinnedFree)[0];
    let c = frequencies(&arm, BoundaryCondition::ClampedFree)[0];
    // The paper claims pinned-free has the lower natural frequency; for the
    // first flexible mode the free hub gives a *higher* one (beta L between
    // 1.875 and 3.927). Pin that physics down.
    assert!(p > c, "pinned {p} clamped {c}");
}

/// Issue 26, defect 7 (and the dense path generally): one link (L 0.5 m,
/// the steel strip, hub inertia 2.1e-3 kg m^2) in both conditions at 8 to
/// 200 elements, the engine's basis at its default cutoff (dense up to 64
/// elements, Lanczos above): the first three flexible frequencies lie
/// above the continuum's (`analytic::hub_inertia_roots`,
/// `clamped_free_roots`) less 4 ulps and fall at the `h^4` rate (13 to 19
/// times per halving where the error is above 1e-11). The dense solver on
/// the stored `K` left the first clamped-free frequency 4e-8 below the
/// continuum at 64 elements; refined by the exact flexibility it is
/// 5.1e-10 above.
#[test]
fn single_link_converges_from_above_at_every_mesh() {
    use flexarm_core::modal::{default_cutoff_hz, truncated_basis};
    let s = strip();
    let l = 0.5;
    let j = 2.1e-3;
    let mu = j / (s.mass_per_length * l * l * l);
    for (bc, roots) in [
        (BoundaryCondition::PinnedFree, analytic::hub_inertia_roots(mu, 3)),
        (BoundaryCondition::ClampedFree, analytic::clamped_free_roots(3)),
    ] {
        let mut previous: Option<Vec<f64>> = None;
        for n in [8usize, 16, 32, 64, 128, 200] {
            let arm = single_link(l, n, j, Payload::default(), undamped());
            let b = truncated_basis(&second_order(&arm, bc), default_cutoff_hz(1e-3)).unwrap();
            let err: Vec<f64> = roots
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    b.omega[b.rigid + k] / analytic::omega(*r, s.flexural_rigidity, s.mass_per_length, l)
                        - 1.0
                })
                .collect();
            for (k, e) in err.iter().enumerate() {
                assert!(
                    *e >= -4.0 * f64::EPSILON,
                    "{bc} n {n} mode {}: {e:e} below the continuum",
                    k + 1
                );
                if let Some(p) = &previous {
                    if *e > 1e-11 {
                        let rate = p[k] / e;
                        assert!(
                            (13.0..19.0).contains(&rate),
                            "{bc} n {n} mode {}: falls {rate}x",
                            k + 1
                        );
                    }
                }
            }
            previous = (n * 2 <= 200).then_some(err);
        }
    }
}

/// The three-link arm's first clamped-free frequency converges at the
/// `h^4` rate from 8 to 64 elements per link: the differences between
/// successive meshes fall 15 to 17 times per halving (a Richardson check,
/// independent of any reference). The dense solver's round-off of 2e-9 at
/// 16 elements per link (twice the discretisation error there, issue 26)
/// would break it.
#[test]
fn three_link_clamped_free_converges_at_the_h4_rate() {
    use flexarm_core::modal::{default_cutoff_hz, truncated_basis};
    let f: Vec<f64> = [8usize, 16, 32, 64]
        .iter()
        .map(|&n| {
            let b = truncated_basis(
                &second_order(&three_link(n, undamped()), BoundaryCondition::ClampedFree),
                default_cutoff_hz(1e-3),
            )
            .unwrap();
            b.omega[0]
        })
        .collect();
    let d: Vec<f64> = f.windows(2).map(|w| w[0] - w[1]).collect();
    assert!(d.iter().all(|x| *x > 0.0), "from above: {f:?}");
    for pair in d.windows(2) {
        let rate = pair[0] / pair[1];
        assert!((15.0..17.0).contains(&rate), "{f:?}: {rate}");
    }
}
