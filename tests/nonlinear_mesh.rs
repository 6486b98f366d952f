//! The nonlinear move (`configs/nonlinear-move.toml`) on refined meshes, as
//! a user checks convergence: it runs to the end at every mesh, damping on
//! and off, and its tip trajectories converge.

use flexarm::config;
use flexarm::engine;
use flexarm::model::BoundaryCondition;
use flexarm::sim::{Derivative, Quantity, Response};

/// The move at `elements` per link, damping `damped`, for `seconds`.
fn run(elements: usize, damped: bool, seconds: f64, bc: BoundaryCondition) -> Response {
    let sets: Vec<String> = (1..=3)
        .map(|l| format!("link.{l}.elements={elements}"))
        .chain([
            format!("damping.enabled={damped}"),
            format!("simulation.duration={seconds}"),
        ])
        .collect();
    let s = config::load(Some(std::path::Path::new("configs/nonlinear-move.toml")), &sets).unwrap();
    let mut e = engine::build(&s, bc).unwrap();
    let n = s.samples();
    let mut out = e.new_response(n);
    e.advance(n, &mut out)
        .unwrap_or_else(|err| panic!("{elements} el, damping {damped}, {bc}: {err}"));
    let count = e.step_count().expect("the nonlinear model counts its steps");
    assert_eq!(count.steps as usize, n - 1, "{count:?}");
    out
}

/// `max |a - b| / max |b|` of link 3's tip deflection `w3`.
fn w3_difference(a: &Response, b: &Response) -> f64 {
    let (x, y) = (
        a.signal(2, Quantity::ElasticDeflection, Derivative::Position),
        b.signal(2, Quantity::ElasticDeflection, Derivative::Position),
    );
    let peak = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max) / peak
}

/// 10 s at 16, 32 and 64 elements per link, damping on and off, both
/// conditions: every run ends, and link 3's tip deflection converges with
/// the mesh (Hermite elements: the difference falls about 8 to 16 times per
/// halving, down to a floor near 1e-9; seen 4e-7, 3e-8, 4e-9 clamped-free,
/// damped). Before the
/// generalized-alpha step and its round-off-aware convergence test, 64
/// elements stopped at t = 1.572 s.
#[test]
fn the_move_runs_to_the_end_and_converges_with_the_mesh() {
    for damped in [true, false] {
        for bc in BoundaryCondition::BOTH {
            let r: Vec<Response> = [16, 32, 64].iter().map(|&n| run(n, damped, 10.0, bc)).collect();
            let (d1, d2) = (w3_difference(&r[0], &r[2]), w3_difference(&r[1], &r[2]));
            assert!(d1 < 1e-5 && d2 < 1e-6, "damping {damped}, {bc}: {d1:e}, {d2:e}");
            // Converging, or already at the floor the Newton tolerance (1e-7
            // of the accelerations) leaves (pinned-free: 8e-10, 5e-10).
            assert!(
                d2 < 0.5 * d1 || d2 < 1e-8,
                "damping {damped}, {bc}: no convergence {d1:e} -> {d2:e}"
            );
        }
    }
}

/// The finest meshes (128 and 200 elements per link) through the whole
/// 2 s move and past it, both conditions, damping on.
#[test]
fn the_finest_meshes_run_the_move() {
    for bc in BoundaryCondition::BOTH {
        for n in [128, 200] {
            run(n, true, 2.5, bc);
        }
    }
}
