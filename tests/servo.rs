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

/// The poles a mode list stands for: each underdamped mode's pole from its
/// damping ratio and damped frequency, each overdamped mode's two real
/// poles from its time constants (rigid modes left out).
fn poles_of_modes(modes: &serde_json::Value) -> Vec<nalgebra::Complex<f64>> {
    let mut out = Vec::new();
    for m in modes.as_array().unwrap() {
        if m["rigid"] == true {
            continue;
        }
        if let Some(tau) = m["time_constants_s"].as_array() {
            assert_eq!(m["damping_ratio"].as_f64(), Some(1.0), "{m}");
            assert_eq!(m["damped_frequency_hz"].as_f64(), Some(0.0), "{m}");
            out.extend(
                tau.iter()
                    .map(|t| nalgebra::Complex::new(-1.0 / t.as_f64().unwrap(), 0.0)),
            );
        } else {
            let zeta = m["damping_ratio"].as_f64().unwrap();
            let wd = m["damped_frequency_hz"].as_f64().unwrap() * std::f64::consts::TAU;
            assert!(zeta < 1.0, "an underdamped mode: {m}");
            let wn = wd / (1.0 - zeta * zeta).sqrt();
            out.push(nalgebra::Complex::new(-zeta * wn, wd));
        }
    }
    out
}

/// `D^-1 A D` with `D` a diagonal of powers of two that makes each row and
/// column of similar size (Parlett and Reinsch's balancing, as LAPACK's
/// `dgebal` does before an eigensolve): the same eigenvalues, found by a
/// dense solver to `eps` of the balanced matrix's norm instead of the
/// original's (the exported `A` mixes 1 and `omega_max^2 ~ 1e10`).
fn balanced(mut a: nalgebra::DMatrix<f64>) -> nalgebra::DMatrix<f64> {
    let n = a.nrows();
    loop {
        let mut changed = false;
        for i in 0..n {
            let c: f64 = (0..n).filter(|&k| k != i).map(|k| a[(k, i)].abs()).sum();
            let r: f64 = (0..n).filter(|&k| k != i).map(|k| a[(i, k)].abs()).sum();
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            let (mut cc, rr) = (c, r);
            while cc < rr / 2.0 {
                cc *= 4.0;
                f *= 2.0;
            }
            while cc > rr * 2.0 {
                cc /= 4.0;
                f /= 2.0;
            }
            if (c * f + r / f) < 0.95 * (c + r) {
                changed = true;
                for k in 0..n {
                    a[(i, k)] /= f;
                    a[(k, i)] *= f;
                }
            }
        }
        if !changed {
            return a;
        }
    }
}

/// `sum a_i b_i` to about an ulp of the result however much the terms
/// cancel: each product split exactly (`fma`) and summed with its error
/// (Knuth's two-sum), the errors summed apart.
fn accurate_dot(terms: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut hi, mut lo) = (0.0f64, 0.0f64);
    for (a, b) in terms {
        let p = a * b;
        let e = a.mul_add(b, -p);
        let t = hi + p;
        let z = t - hi;
        lo += (hi - (t - z)) + (p - z) + e;
        hi = t;
    }
    hi + lo
}

/// The eigenvalue of `a` nearest `s`, refined to the working precision of
/// `a` itself: Newton's method on `(A - s I) x = 0`, `x_k = 1`, from
/// inverse iteration's vector, with each residual `A x - s x` summed
/// exactly (`accurate_dot`) and the correction solved in f64 (mixed
/// precision iterative refinement: the correction's own error only slows
/// the convergence). A dense solver alone is good to `eps |A|`, 1e-9 of a
/// small pole of the exported `A`; a 30-digit solve of that `A` (mpmath)
/// agrees with this to 1e-14.
fn refined_eigenvalue(a: &nalgebra::DMatrix<f64>, s: nalgebra::Complex<f64>) -> nalgebra::Complex<f64> {
    type C = nalgebra::Complex<f64>;
    let n = a.nrows();
    let ac = a.map(|v| C::new(v, 0.0));
    let shifted = |s: C| &ac - nalgebra::DMatrix::<C>::identity(n, n) * s;
    let mut x = nalgebra::DVector::from_element(n, C::new(1.0, 0.0));
    let lu = shifted(s * (1.0 + 1e-13)).lu();
    for _ in 0..2 {
        x = lu.solve(&x).unwrap();
        let norm = x.norm();
        x /= C::new(norm, 0.0);
    }
    let k = x.icamax();
    x /= x[k];
    let mut s = s;
    for _ in 0..6 {
        let r = nalgebra::DVector::from_fn(n, |i, _| {
            let row = (0..n).map(|j| a[(i, j)]);
            let re = accurate_dot(
                row.clone()
                    .zip(x.iter())
                    .map(|(v, xj)| (v, xj.re))
                    .chain([(-s.re, x[i].re), (s.im, x[i].im)]),
            );
            let im = accurate_dot(
                row.zip(x.iter())
                    .map(|(v, xj)| (v, xj.im))
                    .chain([(-s.re, x[i].im), (-s.im, x[i].re)]),
            );
            C::new(re, im)
        });
        let mut j = shifted(s);
        j.set_column(k, &(-&x));
        let d = j.lu().solve(&(-r)).unwrap();
        let ds = d[k];
        for i in (0..n).filter(|&i| i != k) {
            x[i] += d[i];
        }
        s += ds;
        if ds.norm() <= 1e-16 * s.norm() {
            break;
        }
    }
    s
}

/// Issue 26, defects 1 and 4: the servo condition's reported modes are
/// the eigenvalues of the very state matrix `statespace --bc servo`
/// exports, for rate gains on any joint (the first-order modal estimate
/// `phi^T C phi / 2 omega` they were reported with is off by 1.4 % on the
/// third mode of the first case below, 5.295 against 5.370 Hz), and an
/// overdamped mode is reported by its two real poles.
///
/// Reference: the eigenvalues of the exported `A` (102 x 102), by
/// nalgebra's dense eigensolver on the balanced matrix, each refined on
/// `A` itself (`refined_eigenvalue`, which a 30-digit solve of the same
/// `A` confirms). Tolerance 1e-9 of each pole's modulus; measured worst
/// 2.9e-10 (the fourth case's first pole, 1.1 rad/s). That floor is the
/// exported matrix's own: its stiffness block is the stored `K`, entries of
/// size `EI / h^3` with an ulp of error each, which moves a pole of 1 rad/s
/// by a few 1e-10 of itself, while the modes come from the exact
/// flexibility (`modal::servo_basis`; on one link they meet the continuum
/// to 1e-15, `flexarm-core/tests/servo.rs`). Rebuilding `K` from the modes
/// instead does not help: the product's entries are as large and round
/// alike (tried: 1.6e-10).
#[test]
fn servo_modes_are_the_eigenvalues_of_the_exported_state_matrix() {
    let cases: [[(f64, f64); 3]; 4] = [
        [(30.0, 0.5), (7.0, 0.1), (1.0, 0.02)],
        [(1073.0, 2.0), (1073.0, 0.6), (1073.0, 0.3)],
        [(5.0, 0.0), (2.0, 0.4), (0.5, 0.0)],
        [(0.3, 0.0), (40.0, 0.0), (3.0, 0.25)],
    ];
    let mut overdamped = 0;
    for case in cases {
        let mut args: Vec<String> = Vec::new();
        for (j, (kp, kd)) in case.iter().enumerate() {
            args.extend([
                "--set".into(),
                format!("joint.{}.servo_kp={kp}", j + 1),
                "--set".into(),
                format!("joint.{}.servo_kd={kd}", j + 1),
            ]);
        }
        let run = |cmd: &[&str]| {
            let mut all: Vec<&str> = cmd.to_vec();
            all.extend(args.iter().map(String::as_str));
            let o = flexarm(&all);
            assert!(o.status.success(), "{}", stderr(&o));
            serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
        };
        let modes = run(&["modes", "--bc", "servo", "--json"]);
        let ss = run(&["statespace", "--bc", "servo", "--json"]);
        let n = ss["states"].as_array().unwrap().len();
        let a: Vec<f64> = ss["a"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let a = nalgebra::DMatrix::from_row_slice(n, n, &a);
        let mut exact: Vec<nalgebra::Complex<f64>> = balanced(a.clone())
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im >= 0.0)
            .map(|l| refined_eigenvalue(&a, *l))
            .collect();
        let reported = poles_of_modes(&modes["servo"]["modes"]);
        overdamped += modes["servo"]["modes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["time_constants_s"].is_array())
            .count();
        // One reported pole per eigenvalue: match each and remove it.
        assert_eq!(reported.len(), exact.len(), "{case:?}");
        for p in &reported {
            let (i, d) = exact
                .iter()
                .map(|l| (l - p).norm())
                .enumerate()
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap();
            assert!(
                d <= 1e-9 * p.norm(),
                "{case:?}: {p} is {:e} from {}",
                d / p.norm(),
                exact[i]
            );
            exact.swap_remove(i);
        }
    }
    assert!(overdamped > 0, "the cases include an overdamped mode");
}

/// Issue 26, defect 7: at release from the tip-deflection shape every
/// condition starts from the same strain energy (the shape is the
/// cantilever chain's static deflection, joint angles zero, so no spring
/// is stretched and nothing moves): at 200 elements per link the servo
/// condition's first energy sample equals pinned-free's and clamped-free's
/// to 1e-10 (it was 8.9e-7 high on the default arm, 2e-8 on the strip,
/// from the stored `K`'s round-off in its modes; seen now: 4e-14 and
/// 2.5e-11).
#[test]
fn servo_starts_from_the_same_energy_as_the_other_conditions() {
    for config in [None, Some("configs/single-link.toml")] {
        let d = tempfile::tempdir().unwrap();
        let mut args = vec!["run", "--bc", "all", "--out", d.path().to_str().unwrap()];
        if let Some(c) = config {
            args.extend(["--config", c]);
        }
        let links = if config.is_some() { 1 } else { 3 };
        let sets: Vec<String> = (1..=links)
            .map(|l| format!("link.{l}.elements=200"))
            .chain((1..=links).map(|j| format!("joint.{j}.servo_kp={}", 30.0 / j as f64)))
            .chain(["simulation.duration=0.002".to_string()])
            .collect();
        for s in &sets {
            args.extend(["--set", s.as_str()]);
        }
        let o = flexarm(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let energy = |bc: &str| {
            let mut r = csv::Reader::from_path(d.path().join(format!("{bc}.csv"))).unwrap();
            let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
            let e = h.iter().position(|c| c == "energy").unwrap();
            r.records().next().unwrap().unwrap()[e].parse::<f64>().unwrap()
        };
        let servo = energy("servo");
        for other in ["pinned-free", "clamped-free"] {
            let e = energy(other);
            assert!(
                ((servo - e) / e).abs() < 1e-10,
                "{config:?}: servo {servo} vs {other} {e}"
            );
        }
    }
}
