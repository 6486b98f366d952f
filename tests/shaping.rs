//! Input shaping of commanded moves (`[shaper]`, docs/physics.md §11.4
//! and §12): on the default arm under its servos, a cycloidal move of
//! joint 1, shaped at the condition's first three modes, leaves a
//! residual tip vibration 100x smaller than unshaped in the linear model
//! and 20x smaller in the nonlinear one; ZVD keeps it 10x smaller with the
//! payload 25 % off the design's.

use flexarm::engine::{self, Engine};
use flexarm::model::BoundaryCondition;
use flexarm::schema::{Derivative, Quantity};

mod common;

/// The move: joint 1 by 0.5 rad in 1 s, cycloidal, under the light servo
/// gains (`common::GAINS`: ζ 0.03 to 0.13 for the first three modes),
/// where shaping matters.
const MOVE: [&str; 6] = [
    "excitation.kind=none",
    "simulation.duration=8",
    "move=[{joint=1,from=0.0,to=0.5,start=0.0,duration=1.0,profile=\"cycloidal\"}]",
    "shaper.modes=3",
    "payload.mass=0.05",
    "damping.ratio=0.01",
];

/// The gains and the move, as `--set` settings.
fn settings() -> impl Iterator<Item = &'static str> {
    common::GAINS.into_iter().chain(MOVE)
}

fn scenario(extra: &[&str]) -> flexarm::scenario::Scenario {
    let set: Vec<String> = settings()
        .map(str::to_string)
        .chain(extra.iter().map(|s| (*s).to_string()))
        .collect();
    flexarm::config::load(None, &set).unwrap()
}

/// The largest |elastic tip deflection| of the last link once the (shaped)
/// command has ended, m.
fn residual(e: &mut Box<dyn Engine>, s: &flexarm::scenario::Scenario, bc: BoundaryCondition) -> f64 {
    let end = engine::move_end(s, bc).unwrap().expect("the scenario has a move");
    let r = e.run(s.samples()).unwrap();
    let w = r.signal(2, Quantity::ElasticDeflection, Derivative::Position);
    r.time
        .iter()
        .zip(w)
        .filter(|(t, _)| **t >= end - 1e-9)
        .fold(0.0, |m, (_, w)| m.max(w.abs()))
}

fn run(extra: &[&str], bc: BoundaryCondition) -> f64 {
    let s = scenario(extra);
    let mut e = engine::build(&s, bc).unwrap();
    residual(&mut e, &s, bc)
}

/// Linear model, servo condition: ZV at three modes cancels them exactly
/// in a linear model (what remains is the higher modes' and the hold's);
/// measured 1.25e-2 m unshaped, 1.1e-5 m shaped (1150x).
#[test]
fn a_zv_shaped_move_leaves_a_hundredth_of_the_vibration_in_the_linear_model() {
    let bc = BoundaryCondition::Servo;
    let unshaped = run(&["shaper.kind=none"], bc);
    let shaped = run(&["shaper.kind=zv"], bc);
    assert!(unshaped > 1e-3, "the unshaped move rings: {unshaped}");
    assert!(shaped * 100.0 < unshaped, "{shaped} vs {unshaped}");
    // The joint arrives: the shaped command ends where the move does.
    let s = scenario(&["shaper.kind=zv"]);
    let r = engine::build(&s, bc).unwrap().run(s.samples()).unwrap();
    let theta = *r
        .signal(0, Quantity::JointAngle, Derivative::Position)
        .last()
        .unwrap();
    assert!((theta - 0.5).abs() < 1e-4, "{theta}");
}

/// Nonlinear model, pinned-free (PD servos at the joints): the shaper is
/// designed on its linearisation (the servo condition), and the large
/// motion shifts the modes a little; measured 1.26e-2 m unshaped, 1.5e-4
/// m shaped (85x).
#[test]
fn a_zv_shaped_move_leaves_a_twentieth_of_the_vibration_in_the_nonlinear_model() {
    let bc = BoundaryCondition::PinnedFree;
    let unshaped = run(&["model=nonlinear", "shaper.kind=none"], bc);
    let shaped = run(&["model=nonlinear", "shaper.kind=zv"], bc);
    assert!(unshaped > 1e-3, "the unshaped move rings: {unshaped}");
    assert!(shaped * 20.0 < unshaped, "{shaped} vs {unshaped}");
}

/// ZVD designed for the nominal payload, run on an arm whose payload is
/// 25 % heavier or lighter (the engine rebuilt in place, so the command
/// is not redesigned), against the unshaped move on that same arm;
/// measured 4.3e-5 vs 1.05e-2 m (x0.75) and 4.5e-5 vs 1.42e-2 m (x1.25).
#[test]
fn zvd_tolerates_a_quarter_change_of_payload() {
    let bc = BoundaryCondition::Servo;
    for factor in [0.75, 1.25] {
        let mass = format!("payload.mass={}", 0.05 * factor);
        let changed = scenario(&[&mass]).arm;
        let mut ratio = [0.0; 2];
        for (i, kind) in ["shaper.kind=none", "shaper.kind=zvd"].iter().enumerate() {
            let s = scenario(&[kind]);
            let mut e = engine::build(&s, bc).unwrap();
            e.rebuild(&changed).unwrap();
            ratio[i] = residual(&mut e, &s, bc);
        }
        assert!(
            ratio[1] * 10.0 < ratio[0],
            "payload x{factor}: {} vs {}",
            ratio[1],
            ratio[0]
        );
    }
}

/// A move in the linear model needs the servo condition; a shaper needs
/// moves; both refused with the key or the reason.
#[test]
fn shaping_refuses_what_it_cannot_shape() {
    let s = scenario(&["shaper.kind=zv"]);
    let err = engine::build(&s, BoundaryCondition::PinnedFree)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("--bc servo"), "{err}");
    let e = flexarm::config::load(None, &["shaper.kind=zv".to_string()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("shaper.kind") && e.contains("[[move]]"), "{e}");
    let mut set: Vec<String> = settings().map(str::to_string).collect();
    set.push("shaper.kind=bang".into());
    let e = flexarm::config::load(None, &set).unwrap_err().to_string();
    assert!(e.contains("shaper.kind") && e.contains("zvd"), "{e}");
    set.pop();
    set.push("shaper.modes=40".into());
    let e = flexarm::config::load(None, &set).unwrap_err().to_string();
    assert!(e.contains("shaper.modes"), "{e}");
}

/// summary.json reports the residual of each condition: when the shaped
/// command ends and each link's largest |w| from then on, the number the
/// tests above compute from the response.
#[test]
fn the_summary_reports_the_residual_vibration() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("r");
    let mut args = vec![
        "run",
        "--bc",
        "servo",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "shaper.kind=zv",
    ];
    for s in settings() {
        args.extend(["--set", s]);
    }
    let o = common::flexarm(&args);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let r = &summary["servo"]["residual"];
    let s = scenario(&["shaper.kind=zv"]);
    let bc = BoundaryCondition::Servo;
    let end = engine::move_end(&s, bc).unwrap().unwrap();
    // (serde_json reads a float back to within an ulp or two.)
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * b.abs();
    assert!(close(r["from_s"].as_f64().unwrap(), end), "{r}");
    let mut e = engine::build(&s, bc).unwrap();
    assert!(
        close(r["w_m"][2].as_f64().unwrap(), residual(&mut e, &s, bc)),
        "{r}"
    );
}
