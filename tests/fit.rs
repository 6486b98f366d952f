//! `flexarm fit` as a user runs it: a rig's CSV (here the response of a
//! hidden arm, written by `flexarm run`) in, the estimates and a
//! calibrated scenario out; bad data refused by file, row and column with
//! nothing written; Ctrl-C ends it with the best estimate so far.

mod common;
use common::{flexarm, stderr};

const HIDDEN: [&str; 3] = [
    "link.3.flexural_rigidity=0.73",
    "damping.ratio=0.013",
    "payload.mass=0.064",
];

/// The hidden arm's clamped-free response over `duration` s as `rig.csv`
/// in `dir`.
fn rig(dir: &std::path::Path, duration: f64, extra: &[&str]) -> std::path::PathBuf {
    let path = dir.join("rig.csv");
    let d = format!("simulation.duration={duration}");
    let mut args = vec!["run", "--bc", "clamped-free", "--out", "-", "--set", &d];
    for h in HIDDEN.iter().chain(extra) {
        args.extend(["--set", h]);
    }
    let o = flexarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(&path, &o.stdout).unwrap();
    path
}

#[test]
fn the_hidden_arm_comes_back_and_its_scenario_is_written() {
    let d = tempfile::tempdir().unwrap();
    let data = rig(d.path(), 2.0, &[]);
    let out = d.path().join("fitted.toml");
    let o = flexarm(&[
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--free",
        "link.3.flexural_rigidity,damping.ratio,payload.mass",
        "--signals",
        "y3,y2",
        "--set",
        "simulation.duration=2",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for (e, truth) in report["estimates"]
        .as_array()
        .unwrap()
        .iter()
        .zip([0.73, 0.013, 0.064])
    {
        let v = e["value"].as_f64().unwrap();
        assert!((v - truth).abs() <= 1e-6 * truth, "{e}");
        let [lo, hi] = [0, 1].map(|i| e["interval_95"][i].as_f64().unwrap());
        assert!(lo <= v && v <= hi, "{e}");
    }
    assert!(report["evaluations"].as_u64().unwrap() > 3, "{report}");
    // The calibrated scenario loads, with the estimates in it.
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# Fitted by flexarm fit"), "{text}");
    let c = flexarm(&["check", "--config", out.to_str().unwrap()]);
    assert!(c.status.success(), "{}", stderr(&c));
    let checked = String::from_utf8_lossy(&c.stdout);
    assert!(checked.contains("EI = 7.30000e-1"), "{checked}");
    // Text report, default signals (every output column of the file).
    let o = flexarm(&[
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--free",
        "payload.mass",
        "--set",
        "simulation.duration=2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("payload.mass") && text.contains("95 % interval"),
        "{text}"
    );
    assert!(text.contains("residual RMS of y3"), "{text}");
}

#[test]
fn bad_data_is_refused_by_file_row_and_column_with_nothing_written() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("fitted.toml");
    let cases: [(&str, &str, &[&str]); 7] = [
        (
            "t,y3\n0,0.1\n0.002,0.1\n0.001,0.2\n",
            "row 4, column \"t\": times must increase",
            &[],
        ),
        ("t,y3\n0,0.1\n0.001,nan\n0.002,0.2\n", "row 3, column \"y3\"", &[]),
        (
            "t,y3\n0,0.1\n0.001,x\n0.002,0.2\n",
            "row 3, column \"y3\": \"x\" is not a number",
            &[],
        ),
        (
            "y3,t\n0,0.1\n0.001,0.2\n0.002,0.2\n",
            "row 1, column \"y3\": the first column must be the time",
            &[],
        ),
        (
            "t,y3\n0,0.1\n0.001,0.2\n0.002,0.2\n",
            "column \"w9\": --signals names a column",
            &["--signals", "w9"],
        ),
        (
            "t,y3\n0,0.1\n0.0005,0.2\n0.001,0.2\n",
            "closer than the model's simulation.sample_interval",
            &[],
        ),
        ("t,y3\n0,0.1\n0.001,0.2\n", "at least three rows", &[]),
    ];
    for (i, (csv, needle, extra)) in cases.iter().enumerate() {
        let data = d.path().join(format!("bad{i}.csv"));
        std::fs::write(&data, csv).unwrap();
        let mut args = vec![
            "fit",
            "--data",
            data.to_str().unwrap(),
            "--free",
            "payload.mass",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(*extra);
        let o = flexarm(&args);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains(&format!("bad{i}.csv")) && e.contains(needle),
            "{needle}: {e}"
        );
        assert!(!out.exists(), "{needle}: wrote the scenario");
    }
    // Keys and options.
    let data = d.path().join("ok.csv");
    std::fs::write(&data, "t,y3\n0,0.1\n0.001,0.2\n0.002,0.2\n").unwrap();
    for (args, needle) in [
        (vec!["--free", "payload.mas"], "not a key the fit can estimate"),
        (
            vec!["--free", "payload.mass", "--offset", "soon"],
            "--offset \"soon\"",
        ),
        (vec!["--free", "payload.mass", "--signals", "energy"], "--signals"),
    ] {
        let mut all = vec!["fit", "--data", data.to_str().unwrap()];
        all.extend(args);
        let o = flexarm(&all);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
    }
}

/// SIGINT during a fit: the best estimate so far is reported (marked
/// interrupted), the process exits 130 soon after.
#[test]
fn ctrl_c_returns_the_best_estimate_so_far() {
    let d = tempfile::tempdir().unwrap();
    let data = rig(d.path(), 10.0, &[]);
    let out = d.path().join("fitted.toml");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args([
            "fit",
            "--data",
            data.to_str().unwrap(),
            "--free",
            "link.3.flexural_rigidity,damping.ratio,payload.mass,link.2.flexural_rigidity",
            "--signals",
            "y3",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "link.1.elements=40",
            "--set",
            "link.2.elements=40",
            "--set",
            "link.3.elements=40",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(800));
    let asked = std::time::Instant::now();
    sigint(child.id());
    let o = child.wait_with_output().unwrap();
    let took = asked.elapsed();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["interrupted"], true, "{report}");
    assert!(!out.exists(), "an interrupted fit wrote its scenario");
    assert!(
        report["estimates"][0]["value"].as_f64().unwrap() > 0.0,
        "{report}"
    );
    // One round of simulations (five 40-element runs on two cores) at most.
    assert!(took < std::time::Duration::from_secs(3), "{took:?}");
}

/// SIGINT to `pid`, by the `kill` command (no unsafe code in tests).
fn sigint(pid: u32) {
    let s = std::process::Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    assert!(s.success());
}
