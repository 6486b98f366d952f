//! Headless export: formats, figures, the paper's modal model, sweeps,
//! the report, and the command-line conventions.

use std::path::Path;
mod common;
use common::{flexarm, stderr};
use std::process::{Command, Stdio};

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| rec.unwrap().iter().map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

fn python_with_numpy_and_pandas() -> bool {
    common::python_with("numpy, pandas")
}

/// numpy.load and pandas.read_csv read the exports as they are, and agree
/// with the CSV values exactly (CSV floats are shortest round-trip).
#[test]
fn numpy_and_pandas_load_the_exports() {
    if !python_with_numpy_and_pandas() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("r");
    let o = flexarm(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--format",
        "csv,json,npy",
        "--set",
        "simulation.duration=1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for bc in ["pinned-free", "clamped-free"] {
        for ext in ["csv", "json", "npy"] {
            assert!(out.join(format!("{bc}.{ext}")).exists());
        }
    }
    let script = r#"
import json, sys
import numpy as np, pandas as pd
d = sys.argv[1]
for bc in ["pinned-free", "clamped-free"]:
    df = pd.read_csv(f"{d}/{bc}.csv")
    a = np.load(f"{d}/{bc}.npy")
    assert a.dtype == np.float64, a.dtype
    assert a.shape == df.shape, (a.shape, df.shape)
    assert (a == df.to_numpy()).all(), "npy differs from csv"
    j = json.load(open(f"{d}/{bc}.json"))
    assert list(j.keys()) == list(df.columns), "json columns"
    assert all((np.array(j[c]) == df[c].to_numpy()).all() for c in df.columns), "json differs from csv"
    assert df.columns[0] == "t" and df.columns[-1] == "energy"
    assert len(df) == 1001
print("ok")
"#;
    let py = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&out)
        .output()
        .expect("python3");
    assert!(
        py.status.success(),
        "python check failed (numpy and pandas are installed by .ci/run):\n{}{}",
        String::from_utf8_lossy(&py.stdout),
        String::from_utf8_lossy(&py.stderr)
    );
}

#[test]
fn json_and_npy_agree_with_csv_in_rust_too() {
    let d = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "run",
        "--out",
        d.path().to_str().unwrap(),
        "--format",
        "csv,npy",
        "--bc",
        "clamped-free",
        "--set",
        "simulation.duration=0.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (header, rows) = read_csv(&d.path().join("clamped-free.csv"));
    let bytes = std::fs::read(d.path().join("clamped-free.npy")).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.shape(), &[rows.len() as u64, header.len() as u64]);
    let data: Vec<f64> = npy.into_vec().unwrap();
    let flat: Vec<f64> = rows.into_iter().flatten().collect();
    assert_eq!(data, flat);
}

#[test]
fn out_dash_pipes_one_csv() {
    let o = flexarm(&[
        "run",
        "--out",
        "-",
        "--bc",
        "clamped-free",
        "--set",
        "simulation.duration=0.01",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.starts_with("t,theta1,"));
    assert_eq!(text.lines().count(), 12);
    let o = flexarm(&["run", "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--bc"), "{}", stderr(&o));
}

#[test]
fn existing_files_need_force_and_no_temporaries_are_left() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().to_str().unwrap();
    let args = [
        "run",
        "--out",
        out,
        "--set",
        "simulation.duration=0.1",
        "--plots",
        "svg",
    ];
    assert!(flexarm(&args).status.success());
    let before = names(d.path());
    let o = flexarm(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(flexarm(&forced).status.success());
    assert_eq!(names(d.path()), before);
    assert!(before.iter().all(|n| !n.starts_with(".flexarm")), "{before:?}");
}

fn png_size_and_colours(path: &Path) -> ((u32, u32), usize) {
    let img = image::open(path).unwrap().to_rgb8();
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    (img.dimensions(), colours.len())
}

/// The paper's figure set plus mode shapes and convergence, as PNG and SVG
/// of the documented size, with something drawn on them.
#[test]
fn figures_exist_are_valid_and_not_blank() {
    let d = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "run",
        "--out",
        d.path().to_str().unwrap(),
        "--plots",
        "png,svg",
        "--set",
        "simulation.duration=3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stems = [
        "fig4-displacement",
        "fig5-velocity-joint1",
        "fig6-acceleration-joint1",
        "fig7-phase-joint1",
        "fig8-spectrum-joint1",
        "mode-shapes",
        "convergence",
    ];
    for stem in stems {
        let (size, colours) = png_size_and_colours(&d.path().join(format!("{stem}.png")));
        assert_eq!(size, (1000, 600), "{stem}");
        assert!(colours > 20, "{stem}.png looks blank ({colours} colours)");
        let svg = std::fs::read_to_string(d.path().join(format!("{stem}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("width=\"1000\"") && svg.contains("height=\"600\""),
            "{stem}.svg"
        );
        assert!(
            svg.matches("<polyline").count() + svg.matches("<path").count() + svg.matches("<line").count()
                > 3,
            "{stem}.svg has no curves"
        );
        assert!(svg.contains("<text"), "{stem}.svg has no text");
    }
}

/// The same figure twice is the same bytes: rendering uses only the
/// embedded font, nothing from the machine.
#[test]
fn png_figures_are_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    for d in [&a, &b] {
        let o = flexarm(&[
            "run",
            "--config",
            "configs/paper-tables.toml",
            "--out",
            d.path().to_str().unwrap(),
            "--plots",
            "png",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for stem in ["fig4-displacement", "fig8-spectrum-joint1"] {
        let x = std::fs::read(a.path().join(format!("{stem}.png"))).unwrap();
        let y = std::fs::read(b.path().join(format!("{stem}.png"))).unwrap();
        assert_eq!(x, y, "{stem}");
    }
}

/// docs/physics.md §5: the modal model's exported curves give back, per joint,
/// the table's angular frequency (spectral peak) and damping rate (log
/// decrement) to 1 %.
#[test]
fn modal_model_curves_give_back_the_tables() {
    let d = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "run",
        "--config",
        "configs/paper-tables.toml",
        "--out",
        d.path().to_str().unwrap(),
        "--set",
        "simulation.duration=400",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tables = [
        ("pinned-free", [(1.4, 0.08), (1.1, 0.10), (0.9, 0.12)]),
        ("clamped-free", [(3.2, 0.22), (2.7, 0.27), (2.2, 0.32)]),
    ];
    for (bc, rows) in tables {
        let (header, data) = read_csv(&d.path().join(format!("{bc}.csv")));
        for (j, (omega, eta)) in rows.iter().enumerate() {
            let col = header.iter().position(|h| *h == format!("y{}", j + 1)).unwrap();
            let y: Vec<f64> = data.iter().map(|r| r[col]).collect();
            let s = flexarm::signal::amplitude_spectrum(&y, 0.01).unwrap();
            let f = s.peaks(1, 0.0)[0].frequency_hz;
            let w = f * std::f64::consts::TAU;
            assert!(
                (w - omega).abs() < 0.01 * omega,
                "{bc} joint {}: omega {w} vs {omega}",
                j + 1
            );
            let decay = flexarm::signal::decay(&y, 0.01).unwrap();
            assert!(
                (decay.rate_per_s - eta).abs() < 0.01 * eta,
                "{bc} joint {}: eta {} vs {eta}",
                j + 1,
                decay.rate_per_s
            );
        }
    }
}

#[test]
fn sweep_rows_failures_and_header() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("s.csv");
    let o = flexarm(&[
        "sweep",
        "--vary",
        "payload.mass=0:0.1:3",
        "--vary",
        "link.3.length=-0.1:0.3:2",
        "--set",
        "simulation.duration=1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("6 cases, 3 failed"), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(&out).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(&h[..3], ["payload.mass", "link.3.length", "pinned_free_f1_hz"]);
    assert_eq!(h.last().unwrap(), "error");
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    assert_eq!(rows.len(), 6);
    for row in &rows {
        let err = row.get(h.len() - 1).unwrap();
        if row.get(1).unwrap().starts_with('-') {
            assert!(err.contains("link[3].length"), "{err}");
        } else {
            assert!(err.is_empty(), "{err}");
            let f1: f64 = row.get(2).unwrap().parse().unwrap();
            assert!(f1 > 0.0);
        }
    }
    // Heavier payload, lower clamped-free f1 (a physics check on the rows).
    let f = |i: usize| -> f64 { rows[i].get(5).unwrap().parse().unwrap() };
    assert!(f(1) > f(3) && f(3) > f(5), "{} {} {}", f(1), f(3), f(5));
    // A key that does not exist is a usage error, before any case runs.
    let o = flexarm(&[
        "sweep",
        "--vary",
        "paylod.mass=0:1:2",
        "--out",
        d.path().join("x.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("paylod"), "{}", stderr(&o));
    assert!(!d.path().join("x.csv").exists());
    // A list is those values, in order (issue 29), the bracketed key of
    // the messages as good as the dotted one.
    let list = d.path().join("list.csv");
    let o = flexarm(&[
        "sweep",
        "--vary",
        "link[1].elements=4,16,8",
        "--set",
        "simulation.duration=0.2",
        "--out",
        list.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(&list).unwrap();
    let values: Vec<String> = r
        .records()
        .map(|x| x.unwrap().get(0).unwrap().to_string())
        .collect();
    assert_eq!(values, ["4", "16", "8"]);
}

#[test]
fn interrupted_sweep_leaves_no_file() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("big.csv");
    let child = Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args([
            "sweep",
            "--quiet",
            "--vary",
            "payload.mass=0:1:100000",
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(names(d.path()).is_empty(), "{:?}", names(d.path()));
}

#[test]
fn report_has_tables_verdicts_and_figures() {
    let d = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "report",
        "--out",
        d.path().to_str().unwrap(),
        "--set",
        "simulation.duration=4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(d.path().join("report.md")).unwrap();
    for needle in [
        "## What the paper's tables say",
        "## The paper's claims",
        "pinned-free has lower natural frequencies",
        "| 0.85 | 1.4 |",
    ] {
        assert!(md.contains(needle), "{needle}");
    }
    assert!(md.matches("**holds**").count() + md.matches("**does not hold**").count() >= 3);
    for line in md.lines().filter(|l| l.starts_with("![")) {
        let file = &line[line.find("](").unwrap() + 2..line.len() - 1];
        assert!(d.path().join(file).exists(), "{file}");
    }
}

#[test]
fn modal_model_refuses_what_it_cannot_do() {
    let o = flexarm(&[
        "statespace",
        "--config",
        "configs/paper-tables.toml",
        "--bc",
        "pinned-free",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("finite element model"), "{}", stderr(&o));
    let o = flexarm(&["modes", "--config", "configs/paper-tables.toml", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = v["pinned_free"]["modes"][0]["damped_frequency_hz"]
        .as_f64()
        .unwrap();
    assert!((f - 1.4 / std::f64::consts::TAU).abs() < 1e-12);
}

#[test]
fn help_and_completions_snapshots() {
    for cmd in [
        &["--help"][..],
        &["run", "--help"],
        &["sweep", "--help"],
        &["tui", "--help"],
        &["report", "--help"],
        &["modes", "--help"],
    ] {
        let o = flexarm(cmd);
        assert!(o.status.success());
        let name = if cmd[0] == "--help" {
            "help_flexarm".to_string()
        } else {
            format!("help_{}", cmd[0])
        };
        insta::assert_snapshot!(name, String::from_utf8(o.stdout).unwrap());
    }
    for shell in ["bash", "zsh", "fish"] {
        let o = flexarm(&["completions", shell]);
        assert!(o.status.success());
        insta::assert_snapshot!(
            format!("completions_{shell}"),
            String::from_utf8(o.stdout).unwrap()
        );
    }
    let o = flexarm(&["man"]);
    assert!(o.status.success());
    assert!(String::from_utf8(o.stdout).unwrap().contains(".TH flexarm"));
}
