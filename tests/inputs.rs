//! Input torques (`[[input]]`) through the scenario file: a CSV table
//! plays what it tabulates, inputs add to a controller's torques and
//! balance its gains at rest, and a bad file or key is refused by name
//! with nothing written.

use std::fmt::Write as _;

mod common;
use common::{flexarm, stderr};
use flexarm::engine;
use flexarm::model::BoundaryCondition;
use flexarm::schema::{Derivative, Quantity};

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A scenario file: the built-in default at rest with `extra` appended.
fn scenario_file(dir: &std::path::Path, extra: &str) -> std::path::PathBuf {
    let text = format!(
        "{}\n{extra}\n",
        flexarm::config::DEFAULT_SCENARIO.replace("kind = \"tip-deflection\"", "kind = \"none\"")
    );
    write(dir, "scenario.toml", &text)
}

/// A CSV of a sine sampled at every sample instant (shortest round-trip
/// numbers) reproduces the sine input itself: the table is interpolated
/// at its own rows, so the two runs agree to the rounding of `k dt`
/// against the parsed times (1e-12 of the response's peak).
#[test]
fn a_csv_table_plays_what_it_tabulates() {
    let d = tempfile::tempdir().unwrap();
    let (amplitude, f) = (0.03, 3.0);
    let mut csv = String::from("time,tau1,tau2,tau3\n");
    for k in 0..=1000 {
        let t = k as f64 * 1e-3;
        let u = amplitude * (std::f64::consts::TAU * f * t).sin();
        writeln!(csv, "{t:?},{u:?},0,{:?}", -u).unwrap();
    }
    write(d.path(), "in.csv", &csv);
    let set = ["simulation.duration=1".to_string()];
    let from_csv = flexarm::config::load(
        Some(&scenario_file(
            d.path(),
            "[[input]]\nkind = \"csv\"\nfile = \"in.csv\"\n",
        )),
        &set,
    )
    .unwrap();
    let sine = |joint: u8, a: f64| {
        format!("[[input]]\nkind = \"sine\"\njoint = {joint}\namplitude = {a:?}\nfrequency_hz = {f:?}\n")
    };
    let direct = flexarm::config::load(
        Some(&scenario_file(
            d.path(),
            &format!("{}{}", sine(1, amplitude), sine(3, -amplitude)),
        )),
        &set,
    )
    .unwrap();
    for bc in BoundaryCondition::BOTH {
        let a = engine::build(&from_csv, bc)
            .unwrap()
            .run(from_csv.samples())
            .unwrap();
        let b = engine::build(&direct, bc).unwrap().run(direct.samples()).unwrap();
        assert_eq!(a.len(), 1001);
        for (i, (x, y)) in a.columns.iter().zip(&b.columns).enumerate() {
            let peak = y.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
            let gap = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
            assert!(gap <= 1e-12 * peak, "{bc} {}: {gap} of {peak}", a.names[i]);
        }
        let moved = b.signal(0, Quantity::JointAngle, Derivative::Position);
        assert!(
            moved.iter().any(|v| v.abs() > 1e-6),
            "{bc}: the input did nothing"
        );
    }
}

/// A torque step on joint 1 under the discrete PD: at rest the input
/// balances the joint's angle gain, `theta_1 = u / kp` (no gravity, the
/// links straight), and the other joints return to 0. The slowest
/// closed-loop mode (the soft joints 2 and 3) decays by 1/25 every 20 s
/// (measured: 3e-3, 9e-5, 4e-6 of `u / kp` left at 20, 40, 60 s), so
/// after 60 s the rest state holds to 1e-4 of `u / kp`. (Stiffer rate
/// gains on joints 2 and 3 do not settle it faster: at 1 kHz they make
/// the sampled loop unstable, `kd_3 = 0.02` already.)
#[test]
fn an_input_adds_to_the_controllers_torque() {
    let (u, kp) = (0.02, 30.0);
    let set: Vec<String> = [
        "simulation.duration=60",
        "damping.ratio=0.05",
        "control.kind=pd",
        "joint.1.servo_kp=30",
        "joint.1.servo_kd=0.5",
        "joint.2.servo_kp=7",
        "joint.2.servo_kd=0.05",
        "joint.3.servo_kp=1",
        "joint.3.servo_kd=0.01",
        "excitation.kind=none",
        "input=[{kind=\"step\",joint=1,amplitude=0.02,start=0.5}]",
    ]
    .iter()
    .map(|s| (*s).to_string())
    .collect();
    let s = flexarm::config::load(None, &set).unwrap();
    let mut e = engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
    let r = e.run(s.samples()).unwrap();
    let theta = |j: usize| {
        *r.signal(j, Quantity::JointAngle, Derivative::Position)
            .last()
            .unwrap()
    };
    assert!(
        (theta(0) - u / kp).abs() < 1e-4 * u / kp,
        "theta1 {} vs {}",
        theta(0),
        u / kp
    );
    assert!(theta(1).abs() < 1e-4 * u / kp && theta(2).abs() < 1e-4 * u / kp);
    // The torque column holds the controller's and the input's sum: at
    // rest the controller's -kp theta_1 cancels the input.
    let tau = r.signal(0, Quantity::Torque, Derivative::Position);
    assert_eq!(tau[..500].iter().copied().fold(0.0, f64::max), 0.0);
    assert!(tau.last().unwrap().abs() < 1e-4 * u, "{}", tau.last().unwrap());
}

/// Each bad input names the key (and for a file, what is wrong where);
/// the run exits 2 and writes nothing.
#[test]
fn bad_inputs_are_refused_by_key() {
    let d = tempfile::tempdir().unwrap();
    let scenario = scenario_file(d.path(), "[[input]]\nkind = \"csv\"\nfile = \"in.csv\"\n");
    let cases: [(&str, &str, &[&str]); 7] = [
        ("t,a,b,c\n0,0,0,0\n", "at least two rows", &[]),
        ("t,a\n0,0\n1,0\n", "its header has 2", &[]),
        ("t,a,b,c\n0,0,0,0\n0.5,0,x,0\n", "row 3, column 3", &[]),
        ("t,a,b,c\n0,0,0,0\n0,0,0,0\n", "times that increase (row 3", &[]),
        (
            "t,a,b,c\n0,0,0,0\n1,0,0,0\n",
            "it ends at 1 s",
            &["simulation.duration=2"],
        ),
        (
            "t,a,b,c\n0,0,0,0\n10,0,0,0\n",
            "not a key of a csv input",
            &["input.1.joint=1"],
        ),
        (
            "t,a,b,c\n0,0,0,0\n10,0,0,0\n",
            "one of step, sine",
            &["input.1.kind=square"],
        ),
    ];
    for (i, (csv, needle, set)) in cases.iter().enumerate() {
        write(d.path(), "in.csv", csv);
        let out = d.path().join(format!("out{i}"));
        let mut args = vec![
            "run",
            "--config",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        for s in *set {
            args.extend(["--set", s]);
        }
        let o = flexarm(&args);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
        assert!(!out.exists(), "{needle}: wrote {}", out.display());
    }
    // Keys of the generated waveforms.
    for (set, needle) in [
        (
            "input=[{kind=\"sine\",joint=1,amplitude=1,frequency_hz=500}]",
            "input[1].frequency_hz",
        ),
        (
            "input=[{kind=\"sine\",joint=4,amplitude=1,frequency_hz=5}]",
            "input[1].joint",
        ),
        ("input=[{kind=\"chirp\",joint=1,f0_hz=1}]", "input[1].f1_hz"),
        (
            "input=[{kind=\"prbs\",joint=1,bit_time=1e-4}]",
            "input[1].bit_time",
        ),
        (
            "input=[{kind=\"prbs\",joint=1,bit_time=0.01,order=17}]",
            "input[1].order",
        ),
        (
            "input=[{kind=\"step\",joint=1,amplitude=1,start=2,stop=1}]",
            "input[1].stop",
        ),
        (
            "input=[{kind=\"step\",joint=1,amplitude=1e9}]",
            "input[1].amplitude",
        ),
    ] {
        let o = flexarm(&["check", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{set}: {}", stderr(&o));
    }
}

/// configs/nonlinear-move.toml at rest for 0.3 s (no moves, no
/// excitation), with `extra` overrides.
fn nonlinear_at_rest(extra: &[&str]) -> flexarm::scenario::Scenario {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/nonlinear-move.toml");
    let text = std::fs::read_to_string(cfg).unwrap();
    let mut set: Vec<String> = ["simulation.duration=0.3", "move=[]", "excitation.kind=\"none\""]
        .map(String::from)
        .to_vec();
    set.extend(extra.iter().map(|s| (*s).to_string()));
    flexarm::config::parse(&text, cfg, &set).unwrap()
}

fn run_pinned_free(s: &flexarm::scenario::Scenario) -> flexarm::sim::Response {
    engine::build(s, BoundaryCondition::PinnedFree)
        .unwrap()
        .run(s.samples())
        .unwrap()
}

/// Every joint's angle, tip displacement and torque of `a` within
/// `tol` of each column's peak in `b`.
fn assert_same_runs(a: &flexarm::sim::Response, b: &flexarm::sim::Response, tol: f64) {
    for q in [
        Quantity::JointAngle,
        Quantity::AbsoluteDisplacement,
        Quantity::Torque,
    ] {
        for j in 0..3 {
            let (x, y) = (
                a.signal(j, q, Derivative::Position),
                b.signal(j, q, Derivative::Position),
            );
            let peak = y.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
            let worst = x.iter().zip(y).fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
            assert!(worst <= tol * peak, "{q:?} {}: {worst:e} of {peak:e}", j + 1);
        }
    }
}

/// The nonlinear model takes inputs too: a torque step `[[input]]` is the
/// same run as the torque-step excitation (the same torque through the
/// other door: 1e-12 of the peak, the integrator's steps being the same),
/// a sine differs from it, and the clamped-free joints, prescribed,
/// refuse an input by name with nothing written.
#[test]
fn the_nonlinear_model_takes_inputs() {
    let by_input = run_pinned_free(&nonlinear_at_rest(&[
        "input=[{kind=\"step\",joint=2,amplitude=0.05}]",
    ]));
    let by_excitation = run_pinned_free(&nonlinear_at_rest(&[
        "excitation.kind=\"torque-step\"",
        "excitation.joint=2",
        "excitation.torque=0.05",
    ]));
    assert_same_runs(&by_input, &by_excitation, 1e-12);
    let theta2 = by_input.signal(1, Quantity::JointAngle, Derivative::Position);
    assert!(theta2.last().unwrap().abs() > 1e-4, "the torque moves joint 2");
    let sine = run_pinned_free(&nonlinear_at_rest(&[
        "input=[{kind=\"sine\",joint=2,amplitude=0.05,frequency_hz=3}]",
    ]));
    assert!((sine.signal(1, Quantity::JointAngle, Derivative::Position)[200] - theta2[200]).abs() > 1e-6);
    // Clamped-free: refused by name, nothing written.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let o = flexarm(&[
        "run",
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/nonlinear-move.toml"),
        "--bc",
        "clamped-free",
        "--set",
        "input=[{kind=\"step\",joint=1,amplitude=0.01}]",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("prescribed"), "{}", stderr(&o));
    assert!(!out.exists());
}

/// A user controller runs on the nonlinear model too: a controller in
/// another process (a shell loop) answering a constant torque on joint 2
/// gives the run of that torque as an `[[input]]` step (to 1e-12 of the
/// peak: the same torques held at the same samples). The discrete PD and
/// the designed laws are refused there by name.
#[test]
fn a_user_controller_runs_on_the_nonlinear_model() {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/nonlinear-move.toml");
    let by_input = run_pinned_free(&nonlinear_at_rest(&[
        "input=[{kind=\"step\",joint=2,amplitude=0.05}]",
    ]));
    let by_controller = run_pinned_free(&nonlinear_at_rest(&[
        "control.kind=process",
        "control.command=[\"sh\",\"-c\",\"read header; while read line; do echo 0 0.05 0; done\"]",
    ]));
    assert_same_runs(&by_controller, &by_input, 1e-12);
    for kind in ["pd", "lqr", "lqg"] {
        let o = flexarm(&["check", "--config", cfg, "--set", &format!("control.kind={kind}")]);
        assert_eq!(o.status.code(), Some(2), "{kind}: {}", stderr(&o));
        assert!(stderr(&o).contains("control.kind"), "{kind}: {}", stderr(&o));
    }
}

/// A commanded angle tabulated in a CSV (`signal = "command"`) drives the
/// servo condition as a `[[move]]` of the same angles does. The move adds
/// `kp θc + kd θc'` with the exact rate; the table takes `θc'` as the
/// slope of the row interval a sample starts, a forward difference whose
/// error is `h θc''/2` for rows `h` apart. So the runs differ at first
/// order in `h`: halving the row spacing halves the gap (measured ratio
/// 2.0; asserted 1.8 to 2.2), and at 1 ms rows it is below 1 % of the
/// response's peak (measured 0.36 %), on the default arm under the test
/// servos, joint 1 moved 0.3 rad in 0.5 s.
#[test]
fn a_command_table_drives_the_servos_as_a_move_does() {
    let d = tempfile::tempdir().unwrap();
    let (to, span, duration) = (0.3, 0.5, 2.0);
    let cycloid = |t: f64| {
        if t >= span {
            to
        } else {
            to * (t / span - (std::f64::consts::TAU * t / span).sin() / std::f64::consts::TAU)
        }
    };
    let mut set: Vec<String> = common::GAINS.iter().map(ToString::to_string).collect();
    set.push(format!("simulation.duration={duration}"));
    let by_move = flexarm::config::load(
        Some(&scenario_file(
            d.path(),
            &format!("[[move]]\njoint = 1\nfrom = 0.0\nto = {to:?}\nstart = 0.0\nduration = {span:?}\n"),
        )),
        &set,
    )
    .unwrap();
    let bc = BoundaryCondition::Servo;
    let reference = engine::build(&by_move, bc)
        .unwrap()
        .run(by_move.samples())
        .unwrap();
    let gap = |rows_per_ms: usize| {
        let mut csv = String::from("t,c1,c2,c3\n");
        let n = (duration * 1e3) as usize * rows_per_ms;
        for k in 0..=n {
            let t = k as f64 * 1e-3 / rows_per_ms as f64;
            writeln!(csv, "{t:?},{:?},0,0", cycloid(t)).unwrap();
        }
        write(d.path(), "command.csv", &csv);
        let s = flexarm::config::load(
            Some(&scenario_file(
                d.path(),
                "[[input]]\nkind = \"csv\"\nsignal = \"command\"\nfile = \"command.csv\"\n",
            )),
            &set,
        )
        .unwrap();
        let r = engine::build(&s, bc).unwrap().run(s.samples()).unwrap();
        let theta = r.signal(0, Quantity::JointAngle, Derivative::Position);
        let last = theta[theta.len() - 1];
        let mut worst: f64 = 0.0;
        for (x, y) in r.columns.iter().zip(&reference.columns) {
            let peak = y.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
            let g = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
            worst = worst.max(g / peak);
        }
        (worst, last)
    };
    let (coarse, last) = gap(1);
    let (fine, _) = gap(2);
    eprintln!(
        "command table against the move: {coarse:e} at 1 ms rows, {fine:e} at 0.5 ms; theta1 ends at {last}"
    );
    assert!(coarse < 1e-2, "{coarse}");
    assert!((1.8..=2.2).contains(&(coarse / fine)), "{coarse} / {fine}");
    // (Not yet at rest after 2 s under the soft servos: the move's run is
    // the reference, not the commanded angle.)
    assert!(
        last > 0.5 * to,
        "the command did not move joint 1: theta1 ends at {last}"
    );
    // Only the servo condition has servos to command; a generated
    // waveform is a torque.
    let s = flexarm::config::load(
        Some(&scenario_file(
            d.path(),
            "[[input]]\nkind = \"csv\"\nsignal = \"command\"\nfile = \"command.csv\"\n",
        )),
        &set,
    )
    .unwrap();
    let err = engine::build(&s, BoundaryCondition::PinnedFree)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("--bc servo"), "{err}");
    for (value, needle) in [
        ("\"command\"", "kind = \"csv\""),
        ("\"angle\"", "one of torque, command"),
    ] {
        let set = format!("input=[{{kind=\"step\",joint=1,amplitude=1,signal={value}}}]");
        let o = flexarm(&["check", "--set", &set]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains("input[1].signal"), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{set}: {}", stderr(&o));
    }
}
