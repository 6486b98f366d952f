//! The servo condition from the command line: `--bc servo` on every
//! command, and `flexarm locus`.

mod common;
use common::{flexarm, stderr};
use std::path::Path;

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `modes --bc all --json` has the three conditions in the order of the
/// gain, and a servo gain moves the servo column between the other two.
#[test]
fn modes_of_all_three_conditions() {
    let o = flexarm(&[
        "modes",
        "--bc",
        "all",
        "--json",
        "--set",
        "joint.1.servo_kp=20",
        "--set",
        "joint.2.servo_kp=5",
        "--set",
        "joint.3.servo_kp=1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, ["pinned_free", "servo", "clamped_free"]);
    let f = |bc: &str, i: usize| v[bc]["modes"][i]["frequency_hz"].as_f64().unwrap();
    // With a spring on every joint the servo condition has no rigid mode;
    // its fourth mode lies between pinned-free's and clamped-free's
    // (Courant-Fischer: a positive stiffness raises every frequency, a
    // clamp raises them more).
    assert!(v["servo"]["modes"][0]["rigid"] == false);
    assert!(f("pinned_free", 3) < f("servo", 3) && f("servo", 3) < f("clamped_free", 3));
    // The text table has three columns.
    let o = flexarm(&["modes", "--bc", "all"]);
    let text = stdout(&o);
    assert!(
        text.contains("pinned-free") && text.contains("servo") && text.contains("clamped-free"),
        "{text}"
    );
}

/// `run --bc servo` writes servo.csv whose torque column is the PD law;
/// `statespace --bc servo` has the pinned-free coordinates.
#[test]
fn run_and_statespace_of_the_servo_condition() {
    let d = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "run",
        "--bc",
        "servo",
        "--out",
        d.path().to_str().unwrap(),
        "--set",
        "simulation.duration=1",
        "--set",
        "joint.1.servo_kp=10",
        "--set",
        "joint.1.servo_kd=0.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(d.path().join("servo.csv")).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    let (th, om, tau) = (col("theta1"), col("theta1_vel"), col("torque1"));
    let mut checked = 0;
    for rec in r.records().step_by(97) {
        let rec = rec.unwrap();
        let v = |i: usize| rec[i].parse::<f64>().unwrap();
        let expect = -10.0 * v(th) - 0.5 * v(om);
        assert!(
            (v(tau) - expect).abs() <= 1e-9 * (1.0 + expect.abs()),
            "{expect} vs {}",
            v(tau)
        );
        checked += 1;
    }
    assert!(checked > 5);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("summary.json")).unwrap()).unwrap();
    assert!(summary["servo"]["modes"].is_array());
    let o = flexarm(&["statespace", "--bc", "servo", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ss: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(ss["states"][0], "theta1");
}

/// The servo condition needs the linear model: the others say so.
#[test]
fn servo_needs_the_linear_model() {
    let d = tempfile::tempdir().unwrap();
    for config in ["configs/paper-tables.toml", "configs/nonlinear-move.toml"] {
        let o = flexarm(&[
            "run",
            "--config",
            config,
            "--bc",
            "servo",
            "--out",
            d.path().to_str().unwrap(),
        ]);
        assert_ne!(o.status.code(), Some(0));
        let e = stderr(&o);
        assert!(e.contains("servo"), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
}

fn locus_rows(path: &Path) -> Vec<(String, f64, f64, f64)> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    let (c, kp, re, im) = (col("condition"), col("kp"), col("re"), col("im"));
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            (
                rec[c].to_string(),
                rec[kp].parse().unwrap(),
                rec[re].parse().unwrap(),
                rec[im].parse().unwrap(),
            )
        })
        .collect()
}

/// `flexarm locus`: the CSV has both limits and every gain, all poles
/// stable; the figure is drawn; the milestones are said; a bad range is a
/// usage error that names the flag and writes nothing.
#[test]
fn locus_writes_csv_and_figure() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("l.csv");
    let o = flexarm(&[
        "locus",
        "--kp",
        "0.1:1e4:30",
        "--out",
        out.to_str().unwrap(),
        "--plots",
        "png,svg",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("first flexible mode") && e.contains("halfway"), "{e}");
    let rows = locus_rows(&out);
    let servo: Vec<_> = rows.iter().filter(|r| r.0 == "servo").collect();
    let mut gains: Vec<f64> = servo.iter().map(|r| r.1).collect();
    gains.dedup();
    assert_eq!(gains.len(), 30);
    assert!((gains[0] - 0.1).abs() < 1e-12 && (gains[29] - 1e4).abs() < 1e-6);
    assert!(rows.iter().any(|r| r.0 == "pinned-free" && r.1 == 0.0));
    assert!(rows.iter().any(|r| r.0 == "clamped-free" && r.1.is_infinite()));
    assert!(rows.iter().all(|r| r.2 <= 1e-9 && r.3 >= 0.0), "stable, Im >= 0");
    let png = image::open(d.path().join("l.png")).unwrap().to_rgb8();
    let mut colours: Vec<[u8; 3]> = png.pixels().map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(colours.len() > 50, "the locus figure looks blank");
    assert!(std::fs::read_to_string(d.path().join("l.svg"))
        .unwrap()
        .contains("<svg"));
    // Again without --force: refused, nothing changed.
    let o = flexarm(&["locus", "--kp", "0.1:1:3", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"));
    // Bad ranges.
    for bad in ["0:1:3", "1:2", "5:1:3", "1:2:0"] {
        let target = d.path().join("bad.csv");
        let o = flexarm(&["locus", "--kp", bad, "--out", target.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        assert!(stderr(&o).contains("--kp"), "{}", stderr(&o));
        assert!(!target.exists());
    }
    let o = flexarm(&["locus", "--kd", "0.1", "--kd-ratio", "0.5", "--out", "x.csv"]);
    assert_eq!(o.status.code(), Some(2));
}

/// `sweep --bc all` has the servo condition's columns between the other
/// two; `check` says the servo gains.
#[test]
fn sweep_and_check_know_the_servo() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("kp.csv");
    let o = flexarm(&[
        "sweep",
        "--bc",
        "all",
        "--vary",
        "joint.1.servo_kp=0:50:3",
        "--set",
        "simulation.duration=0.5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(&out).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        h[1..4],
        ["pinned_free_f1_hz", "pinned_free_f2_hz", "pinned_free_f3_hz"]
    );
    assert_eq!(h[4], "servo_f1_hz");
    let rows: Vec<Vec<String>> = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    // No gain: the servo column is pinned-free; a gain lowers its first
    // flexible frequency to the joint's new servo mode.
    assert_eq!(rows[0][1], rows[0][4]);
    let f = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    assert!(f(&rows[2], 4) < f(&rows[2], 1));
    let o = flexarm(&[
        "check",
        "--set",
        "joint.2.servo_kp=3",
        "--set",
        "joint.2.servo_kd=0.1",
    ]);
    assert!(stdout(&o).contains("kp = 3 N m/rad, kd = 0.1"), "{}", stdout(&o));
}
