//! A controller in another process (`[control] kind = "process"`), over
//! the line protocol of `flexarm::controller`: a 20-line Python PD gives
//! the built-in discrete PD's response, and a controller that dies, hangs
//! or answers nonsense stops the run with a message that says so.

mod common;
use common::{flexarm, stderr, GAINS};
use flexarm::engine;
use flexarm::model::BoundaryCondition;

/// The PD law of the built-in controller, as a user would write it: the
/// header comment names the readings (angles, then rates, of every joint).
const PD: &str = r##"import sys

kp = [float(x) for x in sys.argv[1].split(",")]
kd = [float(x) for x in sys.argv[2].split(",")]
k = len(kp)
for line in sys.stdin:
    if line.startswith("#"):
        names = line.split("readings")[1].split()
        assert names[:k] == ["theta%d" % (j + 1) for j in range(k)], names
        assert names[k:] == ["theta%d_vel" % (j + 1) for j in range(k)], names
        continue
    values = [float(x) for x in line.split()]
    t, r = values[0], values[1:]
    u = [-kp[j] * r[j] - kd[j] * r[k + j] for j in range(k)]
    print(" ".join(repr(x) for x in u), flush=True)
"##;

fn python3() -> bool {
    common::python_with("")
}

/// Noisy, quantised sensors, listed angles first then rates: both laws
/// read the same numbers (the noise is drawn by the loop, before the law).
const SENSORS: &str = "control.sensor=[\
    {kind=\"encoder\",joint=1,counts=65536,noise=1e-5},\
    {kind=\"encoder\",joint=2,counts=65536,noise=1e-5},\
    {kind=\"encoder\",joint=3,counts=65536,noise=1e-5},\
    {kind=\"rate\",joint=1,noise=1e-4},\
    {kind=\"rate\",joint=2,noise=1e-4},\
    {kind=\"rate\",joint=3,noise=1e-4}]";

fn scenario(dir: &std::path::Path, set: &[String]) -> flexarm::scenario::Scenario {
    let file = dir.join("scenario.toml");
    std::fs::write(&file, flexarm::config::DEFAULT_SCENARIO).unwrap();
    flexarm::config::load(Some(&file), set).unwrap()
}

/// The subprocess round trip: readings go out and torques come back in
/// shortest round-trip decimal, Python evaluates `-kp r - kd r'` in the
/// same IEEE operations as the built-in law, so the responses agree to
/// 1e-12 of each column's peak (measured: to the bit) over 2 s at 1 kHz
/// with noise and quantisation.
#[test]
fn a_python_pd_subprocess_equals_the_built_in_pd() {
    if !python3() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("pd.py"), PD).unwrap();
    let mut set: Vec<String> = GAINS.iter().map(|s| (*s).to_string()).collect();
    set.extend([
        "simulation.duration=2".into(),
        SENSORS.into(),
        "control.seed=7".into(),
    ]);
    let mut builtin = set.clone();
    builtin.push("control.kind=pd".into());
    let mut process = set;
    process.push("control.kind=process".into());
    process.push("control.command=[\"python3\",\"pd.py\",\"30,7,1\",\"0.5,0.01,0.002\"]".into());
    let (a, b) = (scenario(d.path(), &builtin), scenario(d.path(), &process));
    let bc = BoundaryCondition::PinnedFree;
    let mut ea = engine::build(&a, bc).unwrap();
    let ra = ea.run(a.samples()).unwrap();
    let mut eb = engine::build(&b, bc).unwrap();
    let rb = eb.run(b.samples()).unwrap();
    assert_eq!(ra.len(), 2001);
    for (i, (x, y)) in ra.columns.iter().zip(&rb.columns).enumerate() {
        let peak = x.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
        let gap = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(gap <= 1e-12 * peak, "{}: {gap} of {peak}", ra.names[i]);
    }
    let (ma, mb) = (ea.control_metrics().unwrap(), eb.control_metrics().unwrap());
    assert_eq!(ma.peak_torque, mb.peak_torque);
    assert_eq!(
        (mb.controller, mb.stability, mb.spectral_radius),
        ("process", "unknown", None)
    );
    // A restart starts the controller again: the same run.
    eb.restart().unwrap();
    let again = eb.run(b.samples()).unwrap();
    assert_eq!(again.columns, rb.columns);
}

/// A law of an accelerometer, which reads the torque held until the tick
/// (docs/physics.md §11.5): through a torque pulse's switches, the loop the
/// linear engine runs itself (`Engine::advance_ticked`) reads the pulse's
/// new torque at the sample it starts, as the loop through the sampling
/// interface does (a zero step input puts that one in the way). The same
/// readings give the same torques, so every column agrees within 1e-12 of
/// its peak (the outputs' sums are ordered differently, below 1e-12).
#[test]
fn an_accelerometer_reads_the_scheduled_torque_in_the_engines_own_loop() {
    const LAW: &str = r##"import sys
for line in sys.stdin:
    if line.startswith("#"):
        continue
    t, a = [float(x) for x in line.split()]
    print(repr(-0.01 * a), "0 0", flush=True)
"##;
    if !python3() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("law.py"), LAW).unwrap();
    let set: Vec<String> = [
        "simulation.duration=1",
        "excitation.kind=torque-pulse",
        // At joint 3, whose torque the tip of link 3 feels at once (joint
        // 1's does not move link 3's own coordinates at once).
        "excitation.joint=3",
        "control.kind=process",
        "control.command=[\"python3\",\"law.py\"]",
        "control.sensor=[{kind=\"accelerometer\",joint=3}]",
    ]
    .iter()
    .map(|s| (*s).to_string())
    .collect();
    let mut through = set.clone();
    through.push("input=[{kind=\"step\",joint=2,amplitude=0,start=0}]".into());
    let bc = BoundaryCondition::PinnedFree;
    let (a, b) = (scenario(d.path(), &set), scenario(d.path(), &through));
    let own = engine::build(&a, bc).unwrap().run(a.samples()).unwrap();
    let sampled = engine::build(&b, bc).unwrap().run(b.samples()).unwrap();
    assert_eq!(own.len(), sampled.len());
    for (i, (x, y)) in own.columns.iter().zip(&sampled.columns).enumerate() {
        let peak = y.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
        let gap = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(gap <= 1e-12 * peak, "{}: {gap:e} of {peak:e}", own.names[i]);
    }
}

/// A controller that exits, hangs, or answers nonsense stops the run with
/// a message saying which and quoting its standard error; from the
/// command line that is exit status 1 and no output left behind.
#[test]
fn a_failing_controller_stops_the_run_and_says_why() {
    if !python3() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let scripts = [
        (
            "dies.py",
            "import sys\nsys.stdin.readline()\nsys.stdin.readline()\nsys.exit('out of cheese')\n",
            "out of cheese",
        ),
        (
            "hangs.py",
            "import sys, time\nfor line in sys.stdin:\n    time.sleep(30)\n",
            "no answer at t = 0 s within 0.5 s",
        ),
        (
            "garbage.py",
            "import sys\nfor line in sys.stdin:\n    print('1 2', flush=True)\n",
            "not 3 finite torques",
        ),
        (
            "nan.py",
            "import sys\nfor line in sys.stdin:\n    print('0 nan 0', flush=True)\n",
            "not 3 finite torques",
        ),
    ];
    for (name, text, needle) in scripts {
        std::fs::write(d.path().join(name), text).unwrap();
        let set = vec![
            "control.kind=process".to_string(),
            format!("control.command=[\"python3\",\"{name}\"]"),
            "control.timeout=0.5".into(),
            "simulation.duration=1".into(),
        ];
        let s = scenario(d.path(), &set);
        let mut e = engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
        let start = std::time::Instant::now();
        let err = e.run(s.samples()).unwrap_err().to_string();
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
        assert!(
            start.elapsed().as_secs_f64() < 10.0,
            "{name}: {:?}",
            start.elapsed()
        );
        // The command line: status 1, nothing written.
        let out = d.path().join(format!("out-{name}"));
        let mut args = vec![
            "run".to_string(),
            "--config".into(),
            d.path().join("scenario.toml").display().to_string(),
        ];
        for s in &set {
            args.extend(["--set".into(), s.clone()]);
        }
        args.extend(["--out".into(), out.display().to_string()]);
        let o = flexarm(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{name}: {}", stderr(&o));
        assert!(!out.exists(), "{name}: left {}", out.display());
    }
    // A command that cannot start, and keys that need kind = "process".
    for (set, needle) in [
        ("control.command=[\"/nonexistent/controller\"]", "cannot start it"),
        ("control.command=[]", "control.command"),
        ("control.timeout=0", "control.timeout"),
    ] {
        let o = flexarm(&["check", "--set", "control.kind=process", "--set", set]);
        assert_ne!(o.status.code(), Some(0), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{set}: {}", stderr(&o));
    }
    let o = flexarm(&["check", "--set", "control.kind=pd", "--set", "control.timeout=1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("control.timeout"), "{}", stderr(&o));
}
