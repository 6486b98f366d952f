//! The dashboard state's tests: keys, edits, builds and the clock.

use super::*;
use crate::engine::Shape;

pub(crate) fn app() -> App {
    App::with_defaults(crate::tui::params::Source::builtin()).unwrap()
}

#[test]
fn payload_toggle_rebuilds_and_changes_frequencies_at_once() {
    let mut a = app();
    a.step_samples(500);
    let f_on = a.lab.panels[1].modes()[0].frequency_hz;
    let t = a.time();
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    assert!(!a.lab.arm.payload.enabled);
    assert!(
        a.lab.panels[1].modes()[0].frequency_hz > f_on,
        "lighter arm, higher frequency"
    );
    // The simulation continues from the same time and state.
    a.step_samples(10);
    assert!((a.time() - (t + 0.01)).abs() < 1e-9);
    a.apply(Action::PayloadMore);
    a.settle().unwrap();
    assert!(a.lab.arm.payload.enabled && a.lab.arm.payload.mass > 0.05);
}

#[test]
fn damping_keys() {
    let mut a = app();
    a.apply(Action::ToggleDamping);
    a.settle().unwrap();
    assert!(!a.lab.arm.damping.enabled);
    assert!(a
        .lab
        .panels
        .iter()
        .all(|p| p.modes().iter().all(|m| m.damping_ratio == 0.0)));
    a.apply(Action::DampingMore);
    a.settle().unwrap();
    assert!(a.lab.arm.damping.enabled);
    assert_eq!(a.lab.arm.damping.structural, Structural::ModalRatio(0.015));
    a.apply(Action::DampingLess);
    a.settle().unwrap();
    match a.lab.arm.damping.structural {
        Structural::ModalRatio(z) => assert!((z - 0.01).abs() < 1e-15),
        Structural::Rayleigh { .. } => unreachable!(),
    }
}

#[test]
fn joints_selection_quantity_speed_view_help_quit() {
    let mut a = app();
    a.apply(Action::ToggleJoint(1));
    assert_eq!(a.view.visible, [true, false, true]);
    // Joint 2 is hidden: Tab goes 1 -> 3 -> 1 -> 3.
    a.apply(Action::NextJoint);
    a.apply(Action::NextJoint);
    a.apply(Action::NextJoint);
    assert_eq!(a.view.selected, 2);
    a.apply(Action::PrevJoint);
    assert_eq!(a.view.selected, 0);
    a.apply(Action::CycleQuantity);
    assert_eq!(a.view.quantity, Quantity::ElasticDeflection);
    a.apply(Action::Faster);
    assert_eq!(a.speed(), 2.0);
    a.apply(Action::Slower);
    a.apply(Action::Slower);
    assert_eq!(a.speed(), 0.5);
    a.apply(Action::ToggleModes);
    assert_eq!(a.view.view, View::ModeShapes);
    assert_eq!(a.apply(Action::ToggleHelp), None);
    assert_eq!(a.apply(Action::Back), None, "Esc closes the overlay");
    assert!(!a.view.help);
    assert_eq!(
        a.apply(Action::Back),
        None,
        "Esc never quits: a stray Esc loses nothing"
    );
    assert_eq!(a.apply(Action::Quit), Some(Effect::Quit));
    assert_eq!(a.apply(Action::Export), Some(Effect::Export));
    assert_eq!(a.apply(Action::ToggleRecord), Some(Effect::ToggleRecord));
}

/// Types `line` into the open parameter panel and presses Enter.
fn panel_set(a: &mut App, line: &str) {
    use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    let press = |a: &mut App, code: KeyCode| a.param_key(&KeyEvent::new(code, KeyModifiers::NONE));
    press(a, KeyCode::Char('u'));
    a.param_key(&KeyEvent::new(KeyCode::Char('u'), KeyModifiers::CONTROL));
    for c in line.chars() {
        press(a, KeyCode::Char(c));
    }
    press(a, KeyCode::Enter);
}

fn panel_value(a: &App, key: &str) -> String {
    let p = a.view.params.as_ref().expect("the panel is open");
    p.entries
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.clone())
        .unwrap_or_default()
}

/// A dashboard started with `--set`s runs their scenario, and the keys
/// edit on top of it: a payload press on a 12-element mesh rebuilds in
/// place on that mesh (it once rebuilt the file's 8 elements and was
/// refused: a running state continues only on the same mesh).
#[test]
fn keys_edit_the_command_lines_scenario() {
    let set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements=12")).collect();
    let mut a = App::with_defaults(crate::tui::params::Source::builtin_with(&set)).unwrap();
    a.step_samples(100);
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    assert!(a.view.status.is_empty(), "{}", a.view.status);
    assert!(!a.lab.arm.payload.enabled);
    assert!(a.lab.arm.links().iter().all(|l| l.elements == 12));
    assert!((a.time() - 0.1).abs() < 1e-9, "in place");
}

/// Keys, the parameter panel and `r` edit one scenario: the panel lists
/// what the keys set, a panel edit keeps it, and the running model is
/// the scenario the panel shows. Before, `+` changed the running arm
/// only, the panel still said `payload.mass=0.05`, and setting
/// `simulation.duration` there put the payload back.
#[test]
fn keys_and_the_panel_edit_one_scenario() {
    let mut a = app();
    a.step_samples(200);
    a.apply(Action::PayloadMore);
    a.apply(Action::PayloadMore);
    a.settle().unwrap();
    let mass = a.lab.arm.payload.mass;
    assert!((mass - 0.05 * 1.25 * 1.25).abs() < 1e-15, "{mass}");
    assert!((a.time() - 0.2).abs() < 1e-9, "a key rebuilds in place");
    a.apply(Action::Params);
    assert_eq!(
        panel_value(&a, "payload.mass"),
        format!("{mass:?}"),
        "the panel shows the keys' edit"
    );
    // A key that is not the arm's restarts, and keeps the keys' edits.
    panel_set(&mut a, "simulation.duration=5");
    a.settle().unwrap();
    assert_eq!(a.lab.scenario.duration, 5.0);
    assert_eq!(
        a.lab.arm.payload.mass, mass,
        "the payload stays as the keys set it"
    );
    assert_eq!(panel_value(&a, "payload.mass"), format!("{mass:?}"));
    assert!(a.view.status.contains("running from t = 0"), "{}", a.view.status);
    // An arm key from the panel rebuilds in place, as the keys do.
    a.step_samples(300);
    let t = a.time();
    panel_set(&mut a, "payload.mass=0.1");
    a.settle().unwrap();
    assert!((a.time() - t).abs() < 1e-9, "in place: {} vs {t}", a.time());
    assert_eq!(a.lab.arm.payload.mass, 0.1);
    assert!(a.view.status.contains("running on"), "{}", a.view.status);
    // Close the panel, restart, step with a key: all one scenario.
    a.apply(Action::Back);
    a.view.params = None;
    a.apply(Action::Restart);
    a.apply(Action::PayloadMore);
    a.apply(Action::ToggleDamping);
    a.settle().unwrap();
    assert_eq!(a.lab.arm.payload.mass, 0.1 * 1.25);
    assert!(!a.lab.arm.damping.enabled);
    a.apply(Action::Params);
    assert_eq!(panel_value(&a, "payload.mass"), format!("{:?}", 0.1 * 1.25));
    assert_eq!(panel_value(&a, "damping.enabled"), "false");
    assert_eq!(panel_value(&a, "simulation.duration"), "5");
    // The running model is the scenario the panel's source gives.
    let from_source = a.scenario_source().scenario().unwrap();
    assert_eq!(from_source.arm, a.lab.arm);
    assert_eq!(from_source.duration, a.lab.scenario.duration);
    // And it saves as a file that loads as that scenario.
    let text = a.scenario_source().file_text().unwrap();
    let again = crate::config::parse(&text, "saved.toml", &[]).unwrap();
    assert_eq!(again.arm, a.lab.arm);
    assert_eq!(again.duration, 5.0);
}

/// `e` exports what the charts show: the displayed window, not the
/// whole history kept; `s` says which scale mode it turned on.
#[test]
fn export_takes_the_displayed_window_and_s_says_its_mode() {
    let mut a = app();
    a.step_samples(3000);
    for _ in 0..3 {
        a.apply(Action::WindowShorter);
    }
    assert_eq!(a.view.window_s, 1.25);
    for p in &a.lab.panels {
        let r = a.displayed_window(p);
        // [t - 1.25, t] at 1 ms, both ends included, as the chart draws it.
        assert_eq!(r.len(), 1251, "{}", p.bc());
        assert!(r.time[0] >= a.time() - 1.25 - 1e-9);
        assert_eq!(r.time.last(), p.history.time.last());
        assert!(p.history.len() > 2900);
    }
    a.apply(Action::ToggleSharedScale);
    assert!(a.view.status.contains("per column"), "{}", a.view.status);
    a.apply(Action::ToggleSharedScale);
    assert!(a.view.status.contains("shared"), "{}", a.view.status);
}

/// Tab skips hidden joints; the limits and the keys that switch payload
/// or damping back on say so; tiny masses do not show as 0.000.
#[test]
fn selection_limits_and_switches_are_said() {
    let mut a = app();
    a.apply(Action::ToggleJoint(1));
    a.apply(Action::NextJoint);
    assert_eq!(a.view.selected, 2, "joint 2 is hidden");
    a.apply(Action::PrevJoint);
    assert_eq!(a.view.selected, 0);
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    a.apply(Action::PayloadMore);
    assert!(a.view.status.contains("payload switched on"), "{}", a.view.status);
    a.settle().unwrap();
    for _ in 0..40 {
        a.view.status.clear();
        a.apply(Action::PayloadMore);
    }
    assert!(a.view.status.contains("limit"), "{}", a.view.status);
    a.apply(Action::ToggleDamping);
    a.settle().unwrap();
    a.view.status.clear();
    a.apply(Action::DampingMore);
    assert!(a.view.status.contains("damping switched on"), "{}", a.view.status);
    assert_eq!(mass_text(0.05), "0.050");
    assert_eq!(mass_text(2.6e-5), "2.60e-5");
    assert_eq!(mass_text(0.0), "0.000");
}

#[test]
fn pause_stops_the_clock_and_restart_rewinds() {
    let mut a = app();
    a.apply(Action::TogglePause);
    assert!(!a.advance(1.0));
    a.apply(Action::TogglePause);
    assert!(a.advance(0.5));
    assert!((a.time() - 0.5).abs() < 2e-3, "{}", a.time());
    a.apply(Action::Restart);
    assert_eq!(a.time(), 0.0);
}

/// `r` restarts the models it has: no build.
#[test]
fn restart_does_not_rebuild() {
    let mut a = app();
    a.step_samples(700);
    a.apply(Action::Restart);
    assert!(!a.lab.building(), "a restart builds nothing");
    assert_eq!(a.time(), 0.0);
}

/// A rebuild in the background leaves the old models running until it
/// is installed, then continues from their state at that moment.
#[test]
fn a_background_rebuild_continues_from_the_running_state() {
    let mut a = app();
    a.step_samples(400);
    a.apply(Action::TogglePayload);
    assert!(a.lab.building());
    a.step_samples(100);
    assert!((a.time() - 0.5).abs() < 1e-9, "the old models ran on");
    a.settle().unwrap();
    assert!(!a.lab.arm.payload.enabled);
    a.step_samples(10);
    assert!((a.time() - 0.51).abs() < 1e-9, "{}", a.time());
}

#[test]
fn kick_adds_the_disturbance_to_the_running_state() {
    let mut a = app();
    a.step_samples(3000);
    let tip = |a: &App| match &a.lab.panels[1].shape {
        Shape::Straight(points) => points.last().unwrap().1,
        other => panic!("a straight arm, got {other:?}"),
    };
    let before = tip(&a);
    a.apply(Action::Kick);
    let after = tip(&a);
    assert!((after - before - 0.02).abs() < 1e-6, "{before} -> {after}");
}

#[test]
fn history_is_bounded_by_the_window() {
    let mut a = app();
    for _ in 0..30 {
        a.step_samples(1000);
    }
    assert!(a.lab.panels[0].history.len() <= 10_000 + 10_000 / 8);
    assert!((a.time() - 30.0).abs() < 1e-9);
}

#[test]
fn the_paper_modal_model_runs_in_the_dashboard() {
    let s = crate::tui::params::Source::file(std::path::Path::new("configs/paper-tables.toml"), &[]).unwrap();
    let mut a = App::with_defaults(s).unwrap();
    a.step_samples(250);
    let p = &a.lab.panels[0];
    assert!(!p.engine.has_arm());
    // y1 = 0.85 exp(-0.08 t) cos(1.4 t) at t = 2.5 s (sample 250 at 10 ms).
    let y = p
        .history
        .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
    let t: f64 = 2.5;
    assert!((y.last().unwrap() - 0.85 * (-0.08 * t).exp() * (1.4 * t).cos()).abs() < 1e-12);
    assert!((a.lab.panels[1].modes()[0].damped_frequency_hz - 3.2 / std::f64::consts::TAU).abs() < 1e-12);
    // Payload and damping keys explain instead of changing anything.
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    assert!(a.view.status.contains("modal model"));
    // A kick restarts the curves from their amplitude.
    a.apply(Action::Kick);
    a.step_samples(1);
    let y = a.lab.panels[0]
        .history
        .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
    assert_eq!(*y.last().unwrap(), 0.85);
}

/// `c` cycles the column sets; a new set starts from t = 0 with one
/// panel per condition in order.
#[test]
fn columns_cycle_through_the_sets() {
    let mut a = app();
    a.step_samples(300);
    for expect in &steps::COLUMNS[1..] {
        a.apply(Action::CycleColumns);
        a.settle().unwrap();
        let got: Vec<BoundaryCondition> = a.lab.panels.iter().map(Panel::bc).collect();
        assert_eq!(got, *expect);
        assert_eq!(a.time(), 0.0, "a new set of columns starts at t = 0");
    }
    a.apply(Action::CycleColumns);
    a.settle().unwrap();
    assert_eq!(a.lab.conditions, BoundaryCondition::BOTH);
}

/// `g` from no gain starts at GAIN_FIRST J1 w1^2, then steps by
/// 10^(1/4); the servo column's frequencies rise with it and the run
/// continues from the same time; `G` back below the floor is kp = 0.
#[test]
fn gain_keys_step_the_servo_and_rebuild_in_place() {
    let mut a = app();
    a.apply(Action::CycleColumns); // pinned-free | servo
    a.settle().unwrap();
    let f0 = a.lab.panels[1].modes()[3].frequency_hz;
    a.view.status.clear(); // as the key loop does before each key
    a.apply(Action::GainUp);
    a.settle().unwrap();
    let kp1 = a.lab.arm.joints()[0].servo.kp;
    assert!(kp1 > 0.0 && a.lab.arm.joints().iter().all(|j| j.servo.kp == kp1));
    assert!(a.view.status.contains("servo kp"), "{}", a.view.status);
    a.step_samples(200);
    let t = a.time();
    for _ in 0..8 {
        a.apply(Action::GainUp);
    }
    a.settle().unwrap();
    let kp9 = a.lab.arm.joints()[0].servo.kp;
    assert!(
        (kp9 / kp1 - 100.0).abs() < 1e-9,
        "eight steps are two decades: {kp9} / {kp1}"
    );
    // kd follows sqrt(kp): each rigid servo mode keeps its damping
    // ratio kd / (2 sqrt(kp J)), 0.7 from the first step on.
    let inertia = locus::joint_inertia(&a.lab.arm);
    for (j, joint) in a.lab.arm.joints().iter().enumerate() {
        let zeta = joint.servo.kd / (2.0 * (joint.servo.kp * inertia[j]).sqrt());
        assert!((zeta - 0.7).abs() < 1e-9, "joint {j}: zeta {zeta}");
    }
    assert!((a.time() - t).abs() < 1e-12, "the run continues");
    let f9 = a.lab.panels[1].modes()[3].frequency_hz;
    assert!(f9 > f0, "a stiffer servo raises the frequencies: {f0} -> {f9}");
    for _ in 0..40 {
        a.apply(Action::GainDown);
    }
    a.settle().unwrap();
    assert_eq!(a.lab.arm.joints()[0].servo.kp, 0.0);
    assert!(
        a.lab.panels[1].modes()[0].rigid,
        "no gain: pinned-free's rigid modes"
    );
}

/// `l` computes the servo column's root locus in the background; its
/// current poles follow the gain.
#[test]
fn the_root_locus_follows_the_gain() {
    let mut a = app();
    a.apply(Action::CycleColumns);
    a.apply(Action::ToggleLocus);
    a.settle().unwrap();
    let before = a.lab.locus.as_ref().expect("a locus").current.clone();
    assert_eq!(
        a.lab.locus.as_ref().unwrap().locus.points.len(),
        steps::LOCUS_GAINS
    );
    a.apply(Action::GainUp);
    a.settle().unwrap();
    let view = a.lab.locus.as_ref().unwrap();
    assert_eq!(view.arm, a.lab.arm);
    assert_ne!(view.current, before);
}

/// Left pauses and puts the cursor on the newest sample, then steps it
/// back; the readout's sample and the arm follow it; space resumes and
/// lifts it, Esc lifts it too.
#[test]
fn the_time_cursor_scrubs_the_history() {
    let mut a = app();
    a.step_samples(3000);
    a.apply(Action::CursorLeft);
    assert!(a.view.paused);
    assert_eq!(a.view.cursor, Some(a.time()));
    for _ in 0..20 {
        a.apply(Action::CursorLeft);
    }
    let c = a.view.cursor.unwrap();
    assert!((c - (a.time() - 20.0 * 10.0 / 200.0)).abs() < 1e-9, "{c}");
    let p = &a.lab.panels[1];
    let i = a.cursor_index(p).unwrap();
    assert!((p.history.time[i] - c).abs() <= 0.5e-3 + 1e-12);
    // The arm drawn at the cursor is the one recorded nearest to it (every
    // SHAPE_INTERVAL_S), not the one now.
    let then = p.shape_at(Some(c));
    assert_ne!(then, &p.shape, "the arm moved in the last second");
    let nearest = p
        .shapes
        .iter()
        .map(|(t, _)| (t - c).abs())
        .fold(f64::INFINITY, f64::min);
    assert!(nearest <= 0.5 * SHAPE_INTERVAL_S + 1e-9, "{nearest}");
    for _ in 0..1000 {
        a.apply(Action::CursorLeft);
    }
    assert!(
        a.view.cursor.unwrap() >= a.time() - 10.0 - 1e-9,
        "stays in the window"
    );
    a.apply(Action::Back);
    assert_eq!(a.view.cursor, None);
    a.apply(Action::CursorRight);
    a.apply(Action::TogglePause);
    assert!(!a.view.paused && a.view.cursor.is_none());
}

#[test]
fn gain_text_has_three_digits() {
    assert_eq!(gain_text(562.694), "563");
    assert_eq!(gain_text(56.2694), "56.3");
    assert_eq!(gain_text(0.0), "0");
    assert_eq!(gain_text(1.5e-3), "1.50e-3");
}

#[test]
fn magnification_steps() {
    assert_eq!(nice_magnification(0.3), 1.0);
    assert_eq!(nice_magnification(37.0), 20.0);
    assert_eq!(nice_magnification(5.0), 5.0);
    assert_eq!(nice_magnification(1999.0), 1000.0);
}

/// Issue 26, defect 6, in the dashboard: the large-deflection swing on one
/// floating frame per link says, once, in the status line, that its frames
/// are too few for the deflection reached and which key to set (as `flexarm
/// run` does on stderr); on the configured 16 frames it says nothing.
#[test]
fn too_few_frames_are_said_in_the_status_line() {
    let path = std::path::Path::new("configs/large-deflection.toml");
    let one = crate::tui::params::Source::file(path, &["solver.frames_per_link=1".to_string()]).unwrap();
    let mut a = App::with_defaults(one).unwrap();
    a.view.status.clear();
    for _ in 0..10 {
        a.step_samples(100);
    }
    assert!(
        a.view.status.starts_with("warning: ") && a.view.status.contains("solver.frames_per_link = 8"),
        "{}",
        a.view.status
    );
    // Both conditions pass 16 % in the first second; each says it once:
    // cleared, the status stays clear.
    assert!(a.lab.panels.iter().all(|p| p.frames_warned));
    a.view.status.clear();
    a.step_samples(500);
    assert!(a.view.status.is_empty(), "{}", a.view.status);
    let sixteen = crate::tui::params::Source::file(path, &[]).unwrap();
    let mut b = App::with_defaults(sixteen).unwrap();
    b.view.status.clear();
    for _ in 0..10 {
        b.step_samples(100);
    }
    assert!(!b.view.status.contains("warning"), "{}", b.view.status);
}

/// `u` cycles the controller of every column through the scenario's own
/// path (`control.kind`): pd, lqr, none; each runs from t = 0 with the
/// loop's metrics on the engines, and the panel lists the setting.
#[test]
fn u_cycles_the_controller_in_the_loop() {
    let mut a = app();
    a.step_samples(300);
    for want in ["pd", "lqr"] {
        a.apply(Action::CycleController);
        a.settle().unwrap();
        let kind = a.lab.scenario.control.as_ref().map(|c| c.law.name());
        assert_eq!(kind, Some(want));
        assert!(a.time() < 1e-9, "from t = 0: {}", a.time());
        assert!(
            a.view.status.contains(&format!("control.kind={want}")),
            "{}",
            a.view.status
        );
        a.step_samples(200);
        for p in &a.lab.panels {
            let m = p.engine.control_metrics().expect("a controller in the loop");
            assert_eq!(m.controller, want);
            // (The default arm's servo gains, the PD's, are zero: a PD
            // that holds nothing, judged marginal; the LQR acts.)
            if want == "lqr" {
                assert!(m.peak_torque.iter().any(|t| *t > 0.0), "{m:?}");
                assert_eq!(m.stability, "stable");
            } else {
                assert_eq!(m.stability, "marginal");
            }
        }
    }
    a.apply(Action::CycleController);
    a.settle().unwrap();
    assert!(a.lab.scenario.control.is_none());
    assert!(a.lab.panels.iter().all(|p| p.engine.control_metrics().is_none()));
}

/// A measured file with `input_torque1..3` drives every column's model as
/// `[[input]] kind = "csv"` drives `flexarm run`: the same torques, linear
/// between rows and held over each sample, so the dashboard's histories
/// equal the headless run to round-off (1e-12 of each output's peak, the
/// bound of the CSV-input test in tests/inputs.rs). Following, the clock
/// stops at the newest row and goes on as rows come.
#[test]
fn a_measured_input_drives_the_models_as_a_csv_input_does() {
    use crate::tui::measured::{Follow, Trace};
    use std::fmt::Write as _;
    let d = tempfile::tempdir().unwrap();
    let mut csv = String::from("t,input_torque1,input_torque2,input_torque3\n");
    for k in 0..=400 {
        let t = k as f64 * 2.5e-3; // rows every 2.5 ms: between samples too
                                   // (From 0.01 N m at t = 0: the first sample carries a torque.)
        let u = 0.01 + 0.02 * (std::f64::consts::TAU * 2.0 * t).sin();
        let _ = writeln!(csv, "{t:?},{u:?},0,{:?}", -0.5 * u);
    }
    std::fs::write(d.path().join("rig.csv"), &csv).unwrap();
    let mut a = app();
    a.settle().unwrap();
    let (trace, _) = Trace::load(&d.path().join("rig.csv"), 3, false).unwrap();
    assert!(trace.drives());
    a.lab.driven = true;
    a.measured = Some(trace);
    a.lab.restart().unwrap();
    a.step_samples(1001);
    // The headless run of the same table.
    let text = format!(
        "{}\n[[input]]\nkind = \"csv\"\nfile = \"rig.csv\"\n",
        crate::config::DEFAULT_SCENARIO
    );
    let path = d.path().join("driven.toml");
    std::fs::write(&path, text).unwrap();
    let s = crate::config::load(Some(&path), &["simulation.duration=1".into()]).unwrap();
    for p in &a.lab.panels {
        let r = crate::engine::build(&s, p.bc())
            .unwrap()
            .run(s.samples())
            .unwrap();
        let h = &p.history;
        assert_eq!(h.len(), r.len(), "{}", p.bc());
        for (c, (x, y)) in h.columns.iter().zip(&r.columns).enumerate() {
            let peak = y.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
            let gap = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
            assert!(gap <= 1e-12 * peak, "{} {}: {gap} of {peak}", p.bc(), h.names[c]);
        }
    }
    // Following: no further than the rows there are.
    let mut rows = csv.lines();
    let header = rows.next().unwrap();
    std::fs::write(
        d.path().join("grow.csv"),
        format!("{header}\n0,0,0,0\n0.1,0,0,0\n"),
    )
    .unwrap();
    let (trace, _) = Trace::load(&d.path().join("grow.csv"), 3, true).unwrap();
    a.measured = Some(trace);
    a.lab.restart().unwrap();
    a.step_samples(5000);
    assert!((a.time() - 0.1).abs() < 1e-12, "{}", a.time());
    a.take_measured(Follow::Rows(vec![vec![0.3, 0.0, 0.0, 0.0]]));
    a.step_samples(5000);
    assert!((a.time() - 0.3).abs() < 1e-12, "{}", a.time());
    a.take_measured(Follow::Rows(vec![vec![0.2, 0.0, 0.0, 0.0]]));
    assert!(a.view.status.contains("not after"), "{}", a.view.status);
}
