//! The `flexarm` binary: interfaces other tools rely on, and bad input.

use std::path::{Path, PathBuf};
mod common;
use common::{flexarm, stderr};

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs `check` on a scenario text and expects a config error (exit 2)
/// whose message contains every one of `needles`.
fn rejects(text: &str, needles: &[&str]) {
    let d = tempdir();
    let f = write(d.path(), "bad.toml", text);
    let o = flexarm(&["check", f.to_str().unwrap()]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{text}\n{e}");
    assert!(e.contains("bad.toml"), "message must name the file: {e}");
    for n in needles {
        assert!(e.contains(n), "message must contain `{n}`: {e}");
    }
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn missing_file() {
    let o = flexarm(&["check", "/nonexistent/arm.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/arm.toml"), "{}", stderr(&o));
}

#[test]
fn toml_syntax_error_names_line() {
    rejects("[[link]]\nlength = = 3\n", &["line 2"]);
}

#[test]
fn unknown_key() {
    rejects("[[link]]\nlenght = 0.5\n", &["lenght"]);
    rejects("[payload]\nweight = 1\n", &["weight"]);
    rejects("colour = \"red\"\n", &["colour"]);
}

#[test]
fn non_positive_geometry_and_material() {
    rejects("[[link]]\nlength = -0.5\n", &["link[1].length", "-0.5", "> 0"]);
    rejects("[[link]]\nlength = 0\n", &["link[1].length", "> 0"]);
    rejects("[[link]]\ndensity = 0\n", &["link[1].density", "> 0"]);
    rejects(
        "[[link]]\nyoungs_modulus = -2e11\n",
        &["link[1].youngs_modulus", "> 0"],
    );
    rejects(
        "[[link]]\nflexural_rigidity = 0.0\n",
        &["link[1].flexural_rigidity", "> 0"],
    );
    rejects(
        "[[link]]\n[[link]]\nmass_per_length = -1\n[[joint]]\n[[joint]]\n",
        &["link[2].mass_per_length"],
    );
}

#[test]
fn element_count_out_of_range() {
    rejects("[[link]]\nelements = 0\n", &["link[1].elements", "0", "1 to 200"]);
    rejects(
        "[[link]]\nelements = 201\n",
        &["link[1].elements", "201", "1 to 200"],
    );
}

#[test]
fn too_many_links_and_joint_mismatch() {
    rejects(
        "[[link]]\n[[link]]\n[[link]]\n[[link]]\n",
        &["link", "4 links", "1 to 3"],
    );
    rejects(
        "[[link]]\n[[link]]\n[[joint]]\n",
        &["joint", "1 [[joint]]", "one [[joint]] per [[link]]"],
    );
}

#[test]
fn nan_and_infinity() {
    rejects("[[link]]\nlength = nan\n", &["link[1].length", "NaN", "finite"]);
    rejects("[payload]\nmass = inf\n", &["payload.mass", "inf", "finite"]);
    rejects(
        "[excitation]\namplitude = -inf\n",
        &["excitation.amplitude", "finite"],
    );
}

#[test]
fn other_ranges() {
    rejects(
        "[damping]\nratio = 1.5\n",
        &["damping.ratio", "1.5", "0 <= ratio < 1"],
    );
    rejects("[excitation]\njoint = 2\n", &["excitation.joint", "2", "1 to 1"]);
    rejects(
        "[excitation]\nkind = \"hammer\"\n",
        &["excitation.kind", "hammer", "tip-deflection"],
    );
    rejects(
        "[simulation]\nsample_interval = 0\n",
        &["simulation.sample_interval", "> 0"],
    );
    rejects("[joint]\n", &["joint"]);
}

#[test]
fn set_override_changes_and_validates() {
    let o = flexarm(&["modes", "--json", "--set", "payload.enabled=false"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let off: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let o = flexarm(&["modes", "--json"]);
    let on: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = |v: &serde_json::Value| v["clamped_free"]["modes"][0]["frequency_hz"].as_f64().unwrap();
    assert!(
        f(&off) > f(&on),
        "removing the payload raises the first frequency"
    );
    let o = flexarm(&["modes", "--set", "link.2.elements=0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("link[2].elements"), "{}", stderr(&o));
    let o = flexarm(&["modes", "--set", "link.9.elements=4"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--set link.9.elements=4"), "{}", stderr(&o));
    let o = flexarm(&["modes", "--set", "nonsense"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("KEY=VALUE"), "{}", stderr(&o));
}

#[test]
fn modes_json_has_the_documented_shape() {
    let o = flexarm(&["modes", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for bc in ["pinned_free", "clamped_free"] {
        let modes = v[bc]["modes"].as_array().unwrap();
        assert!(!modes.is_empty());
        let f: Vec<f64> = modes
            .iter()
            .map(|m| m["frequency_hz"].as_f64().unwrap())
            .collect();
        assert!(f.windows(2).all(|w| w[0] <= w[1]), "{bc} modes sorted");
        for m in modes {
            assert!(m["damping_ratio"].is_number() && m["rigid"].is_boolean());
        }
        let rigid = modes.iter().filter(|m| m["rigid"].as_bool().unwrap()).count();
        assert_eq!(rigid, if bc == "pinned_free" { 3 } else { 0 });
    }
}

#[test]
fn run_writes_csv_and_summary_and_nothing_else() {
    let d = tempdir();
    let out = d.path().join("results");
    let o = flexarm(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "simulation.duration=2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["clamped-free.csv", "pinned-free.csv", "summary.json"]);
    let csv = std::fs::read_to_string(out.join("pinned-free.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header
        .starts_with("t,theta1,theta1_vel,theta1_acc,w1,w1_vel,w1_acc,y1,y1_vel,y1_acc,torque1,theta2,"));
    assert!(header.ends_with(",torque3,energy"));
    assert_eq!(lines.count(), 2001);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let j1 = &summary["clamped_free"]["joints"][0];
    assert!(j1["peak_y_m"].as_f64().unwrap() > 0.0);
    assert!(j1["y_peaks"][0]["frequency_hz"].as_f64().unwrap() > 0.0);
    assert!(summary["pinned_free"]["modes"].is_array());
    // One boundary condition only.
    let out2 = d.path().join("one");
    let o = flexarm(&[
        "run",
        "--out",
        out2.to_str().unwrap(),
        "--bc",
        "clamped-free",
        "--set",
        "simulation.duration=1",
    ]);
    assert!(o.status.success());
    assert!(out2.join("clamped-free.csv").exists() && !out2.join("pinned-free.csv").exists());
}

#[test]
fn unwritable_out_fails_cleanly() {
    let d = tempdir();
    let file = write(d.path(), "not-a-dir", "x");
    let target = file.join("sub");
    let o = flexarm(&["run", "--out", target.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--out"), "{}", stderr(&o));
    // A config error leaves an existing output directory untouched.
    let out = d.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let o = flexarm(&["run", "--out", out.to_str().unwrap(), "--set", "link.1.length=-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
}

#[test]
fn statespace_json_dimensions() {
    for bc in ["pinned-free", "clamped-free"] {
        let o = flexarm(&[
            "statespace",
            "--bc",
            bc,
            "--json",
            "--set",
            "link.1.elements=2",
            "--set",
            "link.2.elements=2",
            "--set",
            "link.3.elements=2",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let n = v["states"].as_array().unwrap().len();
        let a = v["a"].as_array().unwrap();
        assert_eq!(a.len(), n);
        assert_eq!(a[0].as_array().unwrap().len(), n);
        assert_eq!(v["b"].as_array().unwrap().len(), n);
        assert_eq!(v["inputs"].as_array().unwrap().len(), 3);
        let outs = v["outputs"].as_array().unwrap().len();
        assert_eq!(outs, 30);
        assert_eq!(v["c"].as_array().unwrap().len(), outs);
        assert_eq!(v["d"].as_array().unwrap()[0].as_array().unwrap().len(), 3);
    }
}

#[test]
fn check_describes_the_shipped_configs() {
    for f in [
        "configs/default.toml",
        "configs/single-link.toml",
        "configs/nonlinear-move.toml",
        "configs/large-deflection.toml",
        "configs/paper-tables.toml",
    ] {
        let o = flexarm(&["check", f]);
        assert!(o.status.success(), "{f}: {}", stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("valid scenario"));
    }
}

#[test]
fn dashboard_without_a_terminal_points_to_the_headless_commands() {
    for args in [&[][..], &["tui"][..]] {
        let o = flexarm(args);
        assert_eq!(o.status.code(), Some(2));
        let e = stderr(&o);
        assert!(
            e.contains("needs a terminal") && e.contains("flexarm modes") && e.contains("flexarm run"),
            "{e}"
        );
    }
    let o = flexarm(&["tui", "--print-settings"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("[keys]"));
}

/// The nonlinear model's keys: bad moves, negative servo gains, an unknown
/// model kind, and its moves used with the linear model.
#[test]
fn nonlinear_scenario_errors() {
    let nl = "model = \"nonlinear\"\n[[link]]\n[[joint]]\n";
    let mv = |body: &str| format!("{nl}[[move]]\njoint = 1\nto = 1.0\n{body}\n");
    rejects(&mv("duration = 0.0"), &["move[1].duration", "0", "> 0"]);
    rejects(&mv("duration = -1.0"), &["move[1].duration"]);
    rejects(
        &mv("duration = 1.0\nprofile = \"linear\""),
        &["move[1].profile", "cycloidal"],
    );
    rejects(
        &format!("{nl}[[move]]\njoint = 2\nto = 1.0\nduration = 1.0\n"),
        &["move[1].joint", "1 to 1"],
    );
    rejects(
        &format!(
            "{}[[move]]\njoint = 1\nfrom = 0.3\nto = 0.0\nstart = 0.5\nduration = 1.0\n",
            mv("duration = 1.0")
        ),
        &["move[2]"],
    );
    rejects(
        &format!("{nl}servo_kp = -1.0\n"),
        &["joint[1].servo_kp", "-1", ">= 0"],
    );
    rejects(&format!("{nl}servo_kd = nan\n"), &["joint[1].servo_kd"]);
    rejects(
        "model = \"floppy\"\n",
        &["model", "floppy", "linear, nonlinear, modal"],
    );
    // The servo gains are the linear model's too (its servo condition).
    rejects(
        "[[link]]\n[[joint]]\nservo_kp = -1.0\n",
        &["joint[1].servo_kp", ">= 0"],
    );
    rejects(
        "model = \"modal\"\n[[link]]\n[[move]]\njoint = 1\nto = 1\nduration = 1\n",
        &["move", "nonlinear"],
    );
    rejects(
        "[excitation]\nkind = \"initial-state\"\n",
        &["initial-state", "nonlinear"],
    );
    rejects(
        &format!("{nl}[excitation]\nkind = \"initial-state\"\njoint_angles = [0.1, 0.2]\n"),
        &["excitation.joint_angles", "one value per joint"],
    );
}

/// The nonlinear scenario runs headless: `modes` is the linearisation about
/// the initial pose (the straight pose of this file: the linear model's
/// 1.86 Hz), `run` writes the tip positions before `energy`.
#[test]
fn nonlinear_scenario_runs_headless() {
    let o = flexarm(&["modes", "--config", "configs/nonlinear-move.toml", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f1 = v["clamped_free"]["modes"][0]["frequency_hz"].as_f64().unwrap();
    assert!((f1 - 1.8569).abs() < 1e-3, "{f1}");
    let d = tempdir();
    let o = flexarm(&[
        "run",
        "--config",
        "configs/nonlinear-move.toml",
        "--set",
        "simulation.duration=1",
        "--out",
        d.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(d.path().join("pinned-free.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.ends_with("torque3,x1,z1,x2,z2,x3,z3,energy"), "{header}");
    assert_eq!(csv.lines().count(), 1002);
}

/// A nonlinear run that cannot go on says which physical limit the arm
/// reached, and when (on the sample grid), exits 1, and leaves no folder
/// behind; `summary.json` of a run that ends counts its steps.
#[test]
fn nonlinear_failure_names_the_limit_and_leaves_nothing() {
    let d = tempdir();
    let out = d.path().join("x");
    let o = flexarm(&[
        "run",
        "--set",
        "model=nonlinear",
        "--set",
        "excitation.kind=initial-state",
        "--set",
        "excitation.joint_velocities=[30,0,-30]",
        "--bc",
        "pinned-free",
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("link 3 bent beyond the range of the floating-frame model at t = 0.031 s"),
        "{e}"
    );
    assert!(!out.exists(), "the folder the run made is gone");
    let o = flexarm(&[
        "run",
        "--config",
        "configs/nonlinear-move.toml",
        "--set",
        "simulation.duration=0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let i = &v["pinned_free"]["integration"];
    assert_eq!(i["method"], "generalized-alpha");
    assert_eq!(i["spectral_radius"], 0.9);
    assert_eq!(i["steps"], 500);
    assert_eq!(i["rejected"], 0);
    assert_eq!(i["frames_per_link"], 1);
}

/// The shipped large-deflection swing runs to the end in both conditions
/// with 16 frames per link (reported in `summary.json`), and the
/// clamped-free strip's hub-frame tip deflection peaks at about a fifth of
/// its 0.5 m (the reference elastica: 0.1029 m, 20.6 %).
#[test]
fn large_deflection_swing_runs_split_into_frames() {
    let d = tempdir();
    let out = d.path().join("swing");
    let o = flexarm(&[
        "run",
        "--config",
        "configs/large-deflection.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    for bc in ["pinned_free", "clamped_free"] {
        let i = &v[bc]["integration"];
        assert_eq!(i["frames_per_link"], 16, "{bc}");
        assert_eq!(i["steps"], 3000, "{bc}");
    }
    let csv = std::fs::read_to_string(out.join("clamped-free.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let w1 = header.iter().position(|h| *h == "w1").unwrap();
    let peak = lines
        .map(|l| l.split(',').nth(w1).unwrap().parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max);
    assert!((0.100..0.106).contains(&peak), "peak w1 {peak} m");
    // 16 frames hold the 21 % deflection: no warning, in either place.
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    assert!(v["clamped_free"].get("warnings").is_none());
    let peak_ratio = v["clamped_free"]["integration"]["peak_deflection_ratio"]
        .as_f64()
        .unwrap();
    assert!(
        (peak / 0.5 - peak_ratio).abs() < 1e-12,
        "{peak_ratio} vs {}",
        peak / 0.5
    );
}

/// Issue 26, defect 6: the same swing on the default one frame per link
/// says plainly, on stderr and in `summary.json`, that the frames are too
/// few for the deflection reached and which key to set (one frame is 2 %
/// off the geometrically exact strip there,
/// `flexarm-core/tests/large_deflection.rs`).
#[test]
fn too_few_frames_for_the_deflection_are_said() {
    let d = tempdir();
    let out = d.path().join("swing");
    let o = flexarm(&[
        "run",
        "--config",
        "configs/large-deflection.toml",
        "--set",
        "solver.frames_per_link=1",
        "--set",
        "simulation.duration=1",
        "--bc",
        "clamped-free",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("warning: clamped-free: the tip deflection reached 20.")
            && e.contains("solver.frames_per_link = 8"),
        "{e}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let w = v["clamped_free"]["warnings"][0].as_str().unwrap();
    assert!(w.contains("solver.frames_per_link = 8"), "{w}");
    let estimate = v["clamped_free"]["integration"]["frames_error_estimate"]
        .as_f64()
        .unwrap();
    assert!((0.015..0.025).contains(&estimate), "{estimate}");
}

/// The README's column table is the output schema, generated: a column
/// added to `flexarm::schema` fails here until the README shows it.
#[test]
fn readme_column_table_is_the_schema() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let table = flexarm::schema::markdown_table();
    assert!(
        readme.contains(&table),
        "the README's column table differs from the schema; it should read:\n{table}"
    );
}

/// Every column name a response carries is the schema's, in its order:
/// the CSV header of each model kind.
#[test]
fn csv_headers_follow_the_schema() {
    use flexarm::schema::Layout;
    for (args, layout) in [
        (
            vec!["run", "--out", "-", "--bc", "pinned-free"],
            Layout::joints(3),
        ),
        (
            vec![
                "run",
                "--config",
                "configs/paper-tables.toml",
                "--out",
                "-",
                "--bc",
                "clamped-free",
            ],
            Layout::joints(3),
        ),
        (
            vec![
                "run",
                "--config",
                "configs/nonlinear-move.toml",
                "--set",
                "simulation.duration=0.01",
                "--out",
                "-",
                "--bc",
                "clamped-free",
            ],
            Layout::planar(3),
        ),
    ] {
        let o = flexarm(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let csv = String::from_utf8(o.stdout).unwrap();
        let mut expected = vec!["t".to_string()];
        expected.extend(layout.names());
        expected.push("energy".into());
        assert_eq!(csv.lines().next().unwrap(), expected.join(","), "{args:?}");
    }
}

/// `sweep --shard I/4` in four separate processes and `sweep merge` give
/// the file of the unsharded sweep, byte for byte; a missing or repeated
/// shard is refused.
#[test]
fn sharded_sweep_merges_to_the_whole_sweep() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    let vary = [
        "--vary",
        "payload.mass=0:0.2:9",
        "--vary",
        "damping.ratio=0.005:0.05:5",
        "--set",
        "simulation.duration=0.5",
        "-q",
    ];
    let whole = p("all.csv");
    let o = flexarm(&[&["sweep", "--out", whole.as_str()][..], &vary[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let shards: Vec<String> = (1..=4).map(|i| p(&format!("shard-{i}.csv"))).collect();
    let children: Vec<_> = shards
        .iter()
        .enumerate()
        .map(|(i, s)| {
            std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"))
                .args(["sweep", "--shard", &format!("{}/4", i + 1), "--out", s])
                .args(vary)
                .spawn()
                .unwrap()
        })
        .collect();
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let merged = p("merged.csv");
    let mut args = vec!["sweep", "merge", "--out", merged.as_str()];
    args.extend(shards.iter().rev().map(String::as_str));
    let o = flexarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&whole).unwrap(), std::fs::read(&merged).unwrap());
    let partial = flexarm(&["sweep", "merge", "--out", &p("x.csv"), &shards[0], &shards[2]]);
    assert_eq!(partial.status.code(), Some(2));
    assert!(stderr(&partial).contains("missing"), "{}", stderr(&partial));
    let twice = flexarm(&[
        "sweep",
        "merge",
        "--out",
        &p("x.csv"),
        &shards[0],
        &shards[0],
        &shards[1],
        &shards[2],
        &shards[3],
    ]);
    assert_eq!(twice.status.code(), Some(2));
    let not_shard = flexarm(&["sweep", "merge", "--out", &p("x.csv"), &whole]);
    assert_eq!(not_shard.status.code(), Some(2));

    // Issue 31, item 6: shards of another sweep with the same keys and
    // counts (another range, another --set) are refused, naming both;
    // so are a case beyond the total and a shard cut short inside a
    // quoted field; nothing is written.
    let refused = |files: &[&str], needle: &str| {
        let out = p("refused.csv");
        let mut args = vec!["sweep", "merge", "--out", out.as_str()];
        args.extend(files);
        let o = flexarm(&args);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
        assert!(!std::path::Path::new(&out).exists());
    };
    for (name, change) in [
        ("range", ["--vary", "payload.mass=0:0.3:9"]),
        ("set", ["--set", "link.1.elements=6"]),
    ] {
        let other = p(&format!("other-{name}.csv"));
        let mut args = vec!["sweep", "--shard", "2/4", "--out", other.as_str()];
        let mut v: Vec<&str> = vary.to_vec();
        if name == "range" {
            v[1] = change[1];
        } else {
            v.extend(change);
        }
        args.extend(v);
        assert!(flexarm(&args).status.success());
        refused(
            &[&shards[0], &other, &shards[2], &shards[3]],
            "a shard of another sweep",
        );
    }
    let text = std::fs::read_to_string(&shards[3]).unwrap();
    let beyond = p("beyond.csv");
    let last = text.lines().last().unwrap();
    let (_, rest) = last.split_once(',').unwrap();
    std::fs::write(&beyond, format!("{text}45,{rest}\n")).unwrap();
    refused(
        &[&shards[0], &shards[1], &shards[2], &beyond],
        "beyond the sweep's 45 cases",
    );
    let cut = p("cut.csv");
    std::fs::write(&cut, format!("{}\"quoted, cut", &text[..text.len() - 1])).unwrap();
    refused(&[&shards[0], &shards[1], &shards[2], &cut], "truncated");
}

/// `flexarm design`: the LQR's JSON is what it says (the gain is
/// `R⁻¹ Bᵀ X` of its own `b`, `r` and `riccati`, its poles are stable and
/// one per state), the discrete design's poles inside the unit circle, the
/// shaper's impulses sum to 1 and cancel each shaped mode, and bad input
/// exits 2 naming the flag with nothing on stdout.
#[test]
fn design_prints_consistent_gains_and_shapers() {
    let matrix = |v: &serde_json::Value| -> nalgebra::DMatrix<f64> {
        let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
        nalgebra::DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    };
    let o = flexarm(&["design", "lqr", "--bc", "pinned-free", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (b, r, x, k) = (
        matrix(&v["b"]),
        matrix(&v["r"]),
        matrix(&v["riccati"]),
        matrix(&v["gain"]),
    );
    let want = r.lu().solve(&(b.transpose() * x)).unwrap();
    assert!((&k - &want).amax() <= 1e-12 * want.amax());
    let poles = v["poles"].as_array().unwrap();
    assert_eq!(poles.len(), v["states"].as_array().unwrap().len());
    assert!(poles.iter().all(|p| p[0].as_f64().unwrap() < 0.0));

    let o = flexarm(&[
        "design",
        "lqr",
        "--bc",
        "clamped-free",
        "--rate-hz",
        "500",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["time"], "discrete");
    assert_eq!(v["rate_hz"], 500.0);
    assert!(v["poles"].as_array().unwrap().iter().all(|p| p[0]
        .as_f64()
        .unwrap()
        .hypot(p[1].as_f64().unwrap())
        < 1.0));

    let o = flexarm(&[
        "design",
        "shaper",
        "--bc",
        "clamped-free",
        "--kind",
        "zvd",
        "--modes",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let impulses = v["impulses"].as_array().unwrap();
    assert_eq!(impulses.len(), 9);
    let sum: f64 = impulses.iter().map(|i| i[1].as_f64().unwrap()).sum();
    assert!((sum - 1.0).abs() < 1e-14);
    for m in v["modes"].as_array().unwrap() {
        let at_design = &m["residual"][2];
        assert_eq!(at_design[0], 1.0);
        assert!(at_design[1].as_f64().unwrap() < 1e-12, "{m}");
    }

    for (args, needle) in [
        (&["design", "lqr", "--bc", "pinned-free", "--r", "0"][..], "--r"),
        (
            &["design", "lqr", "--bc", "pinned-free", "--rate-hz", "300"][..],
            "whole number",
        ),
        (
            &["design", "kalman", "--bc", "pinned-free", "--sensor", "tip=1"][..],
            "no output column",
        ),
        (
            &["design", "kalman", "--bc", "pinned-free", "--sensor", "y3=0"][..],
            "--sensor y3: its noise 0 is a standard deviation",
        ),
        (
            &["design", "shaper", "--bc", "pinned-free", "--modes", "0"][..],
            "--modes 0",
        ),
        (
            &[
                "design",
                "lqr",
                "--bc",
                "clamped-free",
                "--set",
                "model=nonlinear",
            ][..],
            "prescribed",
        ),
    ] {
        let o = flexarm(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
}

/// `completions` into a pipe closed after a few bytes (`| head -c 10`)
/// ends quietly, every time; into a full device it says so and fails,
/// never with a panic (clap_complete panics on a write error, so the
/// script is generated in memory first). Issue 31, item 14.
#[test]
fn completions_survive_a_closed_pipe_and_a_full_disk() {
    use std::io::Read;
    for _ in 0..20 {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"))
            .args(["completions", "bash"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut head = [0u8; 10];
        child.stdout.take().unwrap().read_exact(&mut head).unwrap();
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(o.status.code(), Some(0), "{err}");
    }
    if let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"))
            .args(["completions", "zsh"])
            .stdout(full)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("stdout"), "{err}");
    }
}
