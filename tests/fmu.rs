//! `flexarm fmu` against an importer flexarm did not write: FMPy (from
//! PyPI) reads, validates and simulates the unit, drives it in a closed
//! loop, and misuses it. Where python3 has no fmpy the FMPy checks are
//! skipped with the reason, unless `FLEXARM_REQUIRE_PYTHON=1` (`.ci/run`,
//! which installs it) makes that a failure.

use std::path::Path;
use std::process::Command;
mod common;
use common::{flexarm, stderr, GAINS};

fn python_with_fmpy() -> bool {
    common::python_with("fmpy, numpy")
}

fn python(dir: &Path, script: &str, args: &[&str]) -> String {
    let path = dir.join("check.py");
    std::fs::write(&path, script).unwrap();
    let o = Command::new("python3")
        .arg(&path)
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python3 failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// The worst errors, relative to each column's peak, between the unit
/// under FMPy and `flexarm run`'s CSV (row k at t_k = k dt).
///
/// - `simulate_fmu`: FMPy records the outputs at t_k after the step and
///   before it sets the input of t_k, so the columns the input reaches at
///   once (the torques, and through them the accelerations) show the input
///   of t_(k-1) there: the positions and rates are compared row for row
///   (`worst`), the torques against the run's row k-1 (`shifted`: where
///   the torque is the input alone, pinned-free).
/// - FMPy's low-level interface, setting the input of t_k and then
///   reading the outputs: every column row for row (`replay`).
const SIMULATE: &str = r#"
import sys, json
import numpy as np, fmpy
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu
fmu, table, run, dt, stop = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
starts = {k: float(v) for k, v in (a.split("=") for a in sys.argv[6:])}
problems = validate_fmu(fmu)
md = read_model_description(fmu)
outputs = [v.name for v in md.modelVariables if v.causality == "output"]
inputs = [v.name for v in md.modelVariables if v.causality == "input"]
tab = np.genfromtxt(table, delimiter=",", names=True)
sig = np.zeros(len(tab), dtype=[("time", np.float64)] + [(n, np.float64) for n in inputs])
sig["time"] = tab["time"]
for j in range(1, 4):
    sig["input_torque%d" % j] = tab["tau%d" % j]
res = fmpy.simulate_fmu(fmu, stop_time=stop, step_size=dt, output_interval=dt, input=sig,
                        output=outputs, start_values=starts)
ref = np.genfromtxt(run, delimiter=",", names=True)
n = min(len(res), len(ref))
def worst_of(cols, got, shift=0):
    w, at = 0.0, ""
    for c in cols:
        peak = max(float(np.max(np.abs(ref[c]))), 1e-300)
        a = np.asarray(got[c][shift:n], dtype=float)
        e = float(np.max(np.abs(a - ref[c][:n - shift]))) / peak
        if e > w:
            w, at = e, c
    return w, at
states = [c for c in outputs if not c.startswith("torque") and not c.endswith("_acc")]
torques = [c for c in outputs if c.startswith("torque")]
worst, where = worst_of(states, res)
shifted, shifted_where = worst_of(torques, res, shift=1)
# The replay: the input of t_k set, then the outputs of t_k read.
vr = {v.name: v.valueReference for v in md.modelVariables}
f = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier, instanceName="replay")
f.instantiate()
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
for k, v in starts.items():
    f.setReal([vr[k]], [v])
f.exitInitializationMode()
ins = [vr["input_torque%d" % j] for j in (1, 2, 3)]
ov = [vr[c] for c in outputs]
rows = []
for k in range(n):
    f.setReal(ins, [float(tab["tau%d" % j][k]) for j in (1, 2, 3)])
    rows.append(f.getReal(ov))
    f.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
f.terminate()
f.freeInstance()
rows = np.array(rows)
replay, replay_where = worst_of(outputs, {c: rows[:, i] for i, c in enumerate(outputs)})
print(json.dumps({"problems": problems, "rows": int(n), "ref_rows": int(len(ref)),
                  "times": float(np.max(np.abs(np.asarray(res["time"][:n], dtype=float) - ref["t"][:n]))),
                  "worst": worst, "column": where, "shifted": shifted, "shifted_column": shifted_where,
                  "replay": replay, "replay_column": replay_where, "inputs": inputs}))
"#;

/// A smooth torque table on the sample times: FMPy adds up its steps
/// (its time drifts below the sample times by round-off) and interpolates
/// its input table there, so an input jump would land a sample late;
/// smooth inputs differ by their slope times the drift (1e-16).
fn input_table(dir: &Path, dt: f64, samples: usize) {
    use std::f64::consts::TAU;
    use std::fmt::Write as _;
    let mut csv = String::from("time,tau1,tau2,tau3\n");
    for k in 0..=samples {
        let t = k as f64 * dt;
        let u1 = 0.02 * (TAU * 1.3 * t).sin() + 0.01 * (1.0 - (TAU * 0.5 * t).cos());
        let u2 = 0.005 * (TAU * 4.1 * t).cos();
        let u3 = 0.001 * (TAU * 7.0 * t).sin().powi(3);
        writeln!(csv, "{t:?},{u1:?},{u2:?},{u3:?}").unwrap();
    }
    std::fs::write(dir.join("in.csv"), csv).unwrap();
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// FMPy reads and validates the unit of each linear condition, and its
/// simulation with a torque input table equals `flexarm run` with the same
/// table as `[[input]] kind = "csv"`, column by column, to 1e-9 of each
/// column's peak (measured: equal to the bit but for 9e-46 of one
/// column's peak; see SIMULATE for which columns are compared how).
#[test]
fn fmpy_simulates_the_unit_as_flexarm_runs_the_scenario() {
    if !python_with_fmpy() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (dt, duration) = (1e-3, 1.5);
    let samples = (duration / dt) as usize;
    input_table(d.path(), dt, samples);
    let table = "\n[[input]]\nkind = \"csv\"\nfile = \"in.csv\"\n";
    let nonlinear = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/nonlinear-move.toml"
    ))
    .unwrap();
    for (name, text) in [
        ("linear", flexarm_setup::config::DEFAULT_SCENARIO),
        ("nonlinear", nonlinear.as_str()),
    ] {
        std::fs::write(d.path().join(format!("{name}.toml")), text).unwrap();
        std::fs::write(
            d.path().join(format!("{name}-driven.toml")),
            format!("{text}{table}"),
        )
        .unwrap();
    }
    let servo: Vec<String> = GAINS.iter().map(ToString::to_string).collect();
    for (model, bc, extra) in [
        ("linear", "pinned-free", vec![]),
        ("linear", "clamped-free", vec![]),
        ("linear", "servo", servo),
        // The nonlinear model with its commanded moves, pinned-free (its
        // clamped-free joints are prescribed: no torque input).
        ("nonlinear", "pinned-free", vec![]),
    ] {
        let mut set = vec![format!("simulation.duration={duration}")];
        set.extend(extra.iter().cloned());
        let with: Vec<&str> = set.iter().flat_map(|s| ["--set", s.as_str()]).collect();
        let out = d.path().join(format!("{model}-{bc}"));
        let driven = format!("{model}-driven.toml");
        let mut args = vec![
            "run",
            "--config",
            &driven,
            "--bc",
            bc,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(&with);
        let o = Command::new(env!("CARGO_BIN_EXE_flexarm"))
            .args(&args)
            .current_dir(d.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let fmu = d.path().join(format!("{model}-{bc}.fmu"));
        let plain = d.path().join(format!("{model}.toml"));
        let mut args = vec![
            "fmu",
            "--config",
            plain.to_str().unwrap(),
            "--bc",
            bc,
            "--out",
            fmu.to_str().unwrap(),
        ];
        args.extend(&with);
        let o = flexarm(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let stop = format!("{duration:?}");
        let r = json(&python(
            d.path(),
            SIMULATE,
            &[
                fmu.to_str().unwrap(),
                "in.csv",
                out.join(format!("{bc}.csv")).to_str().unwrap(),
                &dt.to_string(),
                &stop,
            ],
        ));
        assert_eq!(
            r["problems"],
            serde_json::json!([]),
            "{model} {bc}: FMPy's validation: {r}"
        );
        assert_eq!(r["rows"], samples + 1, "{model} {bc}: {r}");
        assert_eq!(r["ref_rows"], samples + 1, "{model} {bc}: {r}");
        assert!(r["times"].as_f64().unwrap() < 1e-12, "{model} {bc}: {r}");
        eprintln!(
            "{model} {bc}: FMPy against flexarm run, worst of each column's peak: positions and rates {:e}, torques one sample on {:e}, replay {:e}",
            r["worst"].as_f64().unwrap(),
            r["shifted"].as_f64().unwrap(),
            r["replay"].as_f64().unwrap()
        );
        // Where the torque column is the input (pinned-free); elsewhere it
        // is the servo's torque, of the state too, and only the replay
        // compares it.
        let shifted = if bc == "pinned-free" && model == "linear" {
            "shifted"
        } else {
            "worst"
        };
        for (k, c) in [
            ("worst", "column"),
            (shifted, "shifted_column"),
            ("replay", "replay_column"),
        ] {
            let e = r[k].as_f64().unwrap();
            assert!(
                e < 1e-9,
                "{model} {bc}: {k}: {} differs by {e:e} of its peak: {r}",
                r[c]
            );
        }
        let inputs = r["inputs"].as_array().unwrap().len();
        assert_eq!(inputs, if bc == "servo" { 9 } else { 3 }, "{model} {bc}: {r}");
    }
}

/// A parameter set through FMPy (`start_values`) gives the run of the
/// same `--set`, and not the run without it.
#[test]
fn a_parameter_set_through_fmpy_acts_as_set_does() {
    if !python_with_fmpy() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (dt, duration) = (1e-3, 0.5);
    let samples = (duration / dt) as usize;
    input_table(d.path(), dt, samples);
    let mut text = flexarm_setup::config::DEFAULT_SCENARIO.to_string();
    text.push_str("\n[[input]]\nkind = \"csv\"\nfile = \"in.csv\"\n");
    std::fs::write(d.path().join("driven.toml"), &text).unwrap();
    let dur = format!("simulation.duration={duration}");
    let fmu = d.path().join("arm.fmu");
    let o = flexarm(&[
        "fmu",
        "--bc",
        "pinned-free",
        "--set",
        &dur,
        "--out",
        fmu.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stop = format!("{duration:?}");
    for (set, same) in [("payload.mass=0.2", true), ("payload.mass=0.05", false)] {
        let out = d.path().join("heavy");
        let o = Command::new(env!("CARGO_BIN_EXE_flexarm"))
            .args(["run", "--config", "driven.toml", "--bc", "pinned-free", "--force"])
            .args([
                "--set",
                &dur,
                "--set",
                "payload.mass=0.2",
                "--out",
                out.to_str().unwrap(),
            ])
            .current_dir(d.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let r = json(&python(
            d.path(),
            SIMULATE,
            &[
                fmu.to_str().unwrap(),
                "in.csv",
                out.join("pinned-free.csv").to_str().unwrap(),
                &dt.to_string(),
                &stop,
                set,
            ],
        ));
        let (worst, replay) = (r["worst"].as_f64().unwrap(), r["replay"].as_f64().unwrap());
        if same {
            assert!(worst < 1e-9 && replay < 1e-9, "{set}: {r}");
        } else {
            assert!(
                worst > 1e-3 && replay > 1e-3,
                "{set} should differ from payload.mass=0.2: {r}"
            );
        }
    }
}

/// FMPy's low-level interface: a PD law computed in Python at every
/// communication step, through the unit's torque inputs, equals flexarm's
/// own discrete PD at the sample rate; then bad calls each return an FMI
/// error with a message, and the importer goes on; after `fmi2Reset` the
/// same loop gives the same samples.
const LOOP: &str = r#"
import sys, json
import numpy as np
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi1 import FMICallException
from fmpy import calloc, free
fmu, run, dt, n = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
kp, kd = [30.0, 7.0, 1.0], [0.5, 0.01, 0.002]
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
outputs = [v.name for v in md.modelVariables if v.causality == "output"]
messages = []
def logger(env, name, status, category, message):
    messages.append(message.decode())
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(logger)
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
d = extract(fmu)
f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="arm")
f.instantiate(callbacks=cb)
bad = {}
def expect_error(label, call):
    before = len(messages)
    try:
        call()
        bad[label] = "no error"
    except FMICallException as e:
        bad[label] = messages[before:] and messages[-1] or "error without a message"
expect_error("step before initialisation", lambda: f.doStep(0.0, dt))
expect_error("out-of-range parameter", lambda: f.setReal([vr["payload.mass"]], [-1.0]))
expect_error("unknown value reference", lambda: f.setReal([99999], [0.0]))
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.exitInitializationMode()
ov = [vr[c] for c in outputs]
ins = [vr["input_torque%d" % j] for j in (1, 2, 3)]
rows = []
t = 0.0
for k in range(n):
    y = dict(zip(outputs, f.getReal(ov)))
    u = [-kp[j] * y["theta%d" % (j + 1)] - kd[j] * y["theta%d_vel" % (j + 1)] for j in range(3)]
    f.setReal(ins, u)
    rows.append(f.getReal(ov))
    f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
    t = (k + 1) * dt
expect_error("negative step", lambda: f.doStep(t, -dt))
expect_error("NaN input", lambda: f.setReal([ins[0]], [float("nan")]))
expect_error("step from the wrong time", lambda: f.doStep(t + 1.0, dt))
# Still running after all of that.
f.doStep(t, dt)
f.terminate()
# A reset starts the same experiment again (importers that iterate).
f.reset()
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.exitInitializationMode()
again = []
for k in range(50):
    y = dict(zip(outputs, f.getReal(ov)))
    u = [-kp[j] * y["theta%d" % (j + 1)] - kd[j] * y["theta%d_vel" % (j + 1)] for j in range(3)]
    f.setReal(ins, u)
    again.append(f.getReal(ov))
    f.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
f.terminate()
f.freeInstance()
reset_same = bool(np.array_equal(np.array(again), np.array(rows[:50])))
ref = np.genfromtxt(run, delimiter=",", names=True)
rows = np.array(rows)
worst, where = 0.0, ""
for i, c in enumerate(outputs):
    peak = max(np.max(np.abs(ref[c][:n])), 1e-300)
    e = np.max(np.abs(rows[:, i] - ref[c][:n])) / peak
    if e > worst:
        worst, where = e, c
print(json.dumps({"worst": worst, "column": where, "bad": bad, "reset_same": reset_same}))
"#;

#[test]
fn fmpy_closes_the_loop_as_the_built_in_pd_does_and_survives_bad_calls() {
    if !python_with_fmpy() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (dt, duration) = (1e-3, 1.0);
    let n = (duration / dt) as usize;
    let dur = format!("simulation.duration={duration}");
    let mut set: Vec<&str> = vec!["--set", &dur];
    for g in GAINS {
        set.extend(["--set", g]);
    }
    let out = d.path().join("pd");
    let mut args = vec![
        "run",
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=pd",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(&set);
    let o = flexarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let fmu = d.path().join("plant.fmu");
    let mut args = vec!["fmu", "--bc", "pinned-free", "--out", fmu.to_str().unwrap()];
    args.extend(&set);
    let o = flexarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = json(&python(
        d.path(),
        LOOP,
        &[
            fmu.to_str().unwrap(),
            out.join("pinned-free.csv").to_str().unwrap(),
            &dt.to_string(),
            &n.to_string(),
        ],
    ));
    let worst = r["worst"].as_f64().unwrap();
    eprintln!(
        "PD closed through FMPy against the built-in PD: worst {worst:e} of a column's peak ({})",
        r["column"]
    );
    assert!(worst < 1e-9, "{} differs by {worst:e} of its peak", r["column"]);
    assert_eq!(
        r["reset_same"], true,
        "after fmi2Reset the same loop gives the same samples: {r}"
    );
    let bad = r["bad"].as_object().unwrap();
    for (label, want) in [
        ("step before initialisation", "fmi2DoStep"),
        ("out-of-range parameter", "payload.mass"),
        ("unknown value reference", "99999"),
        ("negative step", "> 0"),
        ("NaN input", "input_torque1"),
        ("step from the wrong time", "the unit is at"),
    ] {
        let m = bad[label].as_str().unwrap();
        assert!(m.contains(want), "{label}: {m}");
    }
}

/// What cannot become a unit is refused by name, with nothing written.
#[test]
fn scenarios_the_unit_cannot_carry_are_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    let fmu = d.path().join("x.fmu");
    let f = fmu.to_str().unwrap();
    for (bc, set, want) in [
        ("clamped-free", "model=\"nonlinear\"", "prescribed"),
        ("pinned-free", "control.kind=process", "control"),
    ] {
        let o = flexarm(&["fmu", "--bc", bc, "--set", set, "--out", f]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{set}: {}", stderr(&o));
        assert!(!fmu.exists());
    }
    std::fs::write(&fmu, b"keep").unwrap();
    let o = flexarm(&["fmu", "--bc", "servo", "--out", f]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&fmu).unwrap(), b"keep");
    let o = flexarm(&["fmu", "--bc", "servo", "--out", f, "--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&fmu).unwrap()[..2], b"PK");
    let leftovers: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n != "x.fmu")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
