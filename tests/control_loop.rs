//! A controller in the loop (`[control]`): the discrete PD tends to the
//! continuous servo condition at first order in the period, the limits
//! hold, the noise is reproducible from its seed, an unstable loop is run
//! and said to be unstable, and bad input is refused by key.

mod common;
use common::{flexarm, stderr, GAINS};
use flexarm::engine::{self, Engine};
use flexarm::model::BoundaryCondition;
use flexarm::schema::{Derivative, Quantity};
use flexarm::sim::Response;

fn scenario(set: &[&str]) -> flexarm::scenario::Scenario {
    let set: Vec<String> = set.iter().map(|s| (*s).to_string()).collect();
    flexarm::config::load(None, &set).unwrap()
}

fn run(set: &[&str], bc: BoundaryCondition) -> (Response, Box<dyn Engine>) {
    let s = scenario(set);
    let mut e = engine::build(&s, bc).unwrap();
    let r = e.run(s.samples()).unwrap();
    (r, e)
}

fn worst(a: &[f64], b: &[f64]) -> f64 {
    let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / peak
}

/// Pinned-free with the discrete PD at the sample rate against the servo
/// condition (the same PD in continuous time, `tau = -kp theta - kd
/// theta'` in the equations of motion, docs/physics.md §9): the gap is
/// the zero-order hold's, `O(h)`, so it halves with the sample interval.
/// Damping off (the servo condition's modal damping is defined on its own
/// modes, pinned-free's on pinned-free's: with damping on the two models
/// differ by that definition, not by the loop) and modes to 300 Hz (with
/// every mode to 20 kHz, undamped modes far above the controller's Nyquist
/// frequency make the sampled rate feedback unstable, which is physics of
/// the sampled loop: the next test).
#[test]
fn discrete_pd_tends_to_the_servo_condition_at_first_order() {
    let gap = |dt: &str| {
        let mut set = vec![
            "damping.enabled=false",
            "solver.max_frequency_hz=300",
            "simulation.duration=1",
        ];
        set.extend(GAINS);
        let interval = format!("simulation.sample_interval={dt}");
        set.push(&interval);
        pd_against_servo(set, BoundaryCondition::Servo)
    };
    halves(gap("1e-4"), gap("5e-5"), 5e-3);
}

/// The discrete PD (`set` plus `control.kind=pd`, pinned-free) against the
/// continuous servo (`set` on `servo`): the gap of `y3`, `theta1` and
/// `torque1`, each of its peak; the loop judged stable.
fn pd_against_servo(mut set: Vec<&str>, servo: BoundaryCondition) -> [f64; 3] {
    let (servo, _) = run(&set, servo);
    set.push("control.kind=pd");
    let (pd, e) = run(&set, BoundaryCondition::PinnedFree);
    assert_eq!(e.control_metrics().unwrap().stability, "stable");
    let y = |r: &Response, q, j| r.signal(j, q, Derivative::Position).to_vec();
    [
        worst(
            &y(&pd, Quantity::AbsoluteDisplacement, 2),
            &y(&servo, Quantity::AbsoluteDisplacement, 2),
        ),
        worst(
            &y(&pd, Quantity::JointAngle, 0),
            &y(&servo, Quantity::JointAngle, 0),
        ),
        worst(&y(&pd, Quantity::Torque, 0), &y(&servo, Quantity::Torque, 0)),
    ]
}

/// The gaps at a sample interval (`coarse`) and at half of it (`fine`):
/// each below `bound` at the finer, and halved (first order, ratio 2 +-
/// 0.15).
fn halves(coarse: [f64; 3], fine: [f64; 3], bound: f64) {
    for (c, f) in coarse.iter().zip(fine) {
        assert!(f < bound, "gap {f} at the finer interval");
        assert!((c / f - 2.0).abs() < 0.15, "ratio {} ({c} / {f})", c / f);
    }
}

/// The nonlinear model under the discrete PD (`control.kind = "pd"`, in
/// place of its joints' continuous servos, which are zeroed) against the
/// same model under those servos: as for the linear model (above), the
/// gap is the zero-order hold's, so it halves with the sample interval.
/// (Its stability is judged on the linearisation: stable.) Rate
/// feedback at joint 1 only: the nonlinear model keeps every mode of its
/// mesh (it has no modal cutoff to put them out of the way, as the linear
/// test does with modes to 300 Hz), and a sampled rate feedback at joint 2
/// or 3, whose hubs sit on the flexible links' tips, pumps the modes far
/// above the controller's Nyquist frequency (measured: kd 0.01 at joint 2
/// bends link 1 beyond the model's range in 0.19 s at 10 kHz, kd 0.002 at
/// joint 3 link 2 in 0.03 s; the continuous servos hold), the spillover
/// of the next test. Measured gaps at 100 us: 2.1e-4 (y3), 3.6e-3
/// (theta1), 5.5e-3 (torque1) of their peaks; ratios 2.01, 2.01, 1.99
/// from 200 us (2.06, 2.01, 1.98 from 400 to 200 us, 2.06-2.13 from 50 to
/// 25 us; from 100 to 50 us 2.7, 1.75, 1.8: the two runs' own integration
/// errors, which change with the sample interval too, show there).
#[test]
fn discrete_pd_on_the_nonlinear_model_tends_to_its_servos_at_first_order() {
    let gap = |dt: &str| {
        let mut set = vec!["model=nonlinear", "simulation.duration=0.2"];
        set.extend(GAINS);
        set.extend(["joint.2.servo_kd=0", "joint.3.servo_kd=0"]);
        let interval = format!("simulation.sample_interval={dt}");
        set.push(&interval);
        pd_against_servo(set, BoundaryCondition::PinnedFree)
    };
    halves(gap("2e-4"), gap("1e-4"), 1e-2);
    // Moves need the servos the PD replaces: refused by key.
    let o = flexarm(&[
        "check",
        "--set",
        "model=nonlinear",
        "--set",
        "control.kind=pd",
        "--set",
        "move=[{joint=1,from=0.0,to=0.5,start=0.0,duration=1.0}]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("move = 1 move(s) is not allowed"),
        "{}",
        stderr(&o)
    );
}

/// State feedback on the nonlinear model is designed on its linearisation
/// at the straight pose, the linear pinned-free model, and fed the
/// nonlinear state mapped to the linear model's coordinates and projected
/// on its modes (docs/physics.md §11.6). At a small tip release (0.2 mm, a
/// hundredth of the default) the two models nearly agree: the design state
/// of the released arm is the linear model's to 1e-10 of its largest entry
/// (measured 1e-13: both hold the same static deflection, the map adds
/// only round-off), and under LQR
/// the tip follows the linear model's loop to 1 % of its peak (measured
/// 0.17 %; open loop the two models drift 1.3 % apart over the same 3 s),
/// the joint angles to 5 % (measured 0.8-3.7 %). At the default 20 mm
/// release LQR settles every tip within 1.5 s, as on the linear model;
/// LQG from encoders runs and is stable on the linearisation. Prescribed
/// joints (clamped-free) have no design: refused by name.
#[test]
fn state_feedback_on_the_nonlinear_model_is_the_linear_models_at_small_motion() {
    let small = [
        "excitation.amplitude=0.0002",
        "simulation.duration=3",
        "control.kind=lqr",
    ];
    let with = |model: &str| {
        let mut set = small.to_vec();
        set.push(model);
        scenario(&set)
    };
    let (lin, nl) = (with("model=linear"), with("model=nonlinear"));
    let bc = BoundaryCondition::PinnedFree;
    let (mut el, mut en) = (engine::build(&lin, bc).unwrap(), engine::build(&nl, bc).unwrap());
    let design = el.design_model().unwrap();
    let (zl, zn) = (
        el.design_state(&design).unwrap(),
        en.design_state(&design).unwrap(),
    );
    let top = zl.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let gap = zl.iter().zip(&zn).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(
        top > 0.0 && gap <= 1e-10 * top,
        "design states {gap:e} apart of {top:e}"
    );
    // The same with each link in two floating frames.
    let mut split = small.to_vec();
    // (A split model takes no modal damping ratio; the modes, which the
    // design state is projected on, do not depend on it.)
    split.extend([
        "model=nonlinear",
        "solver.frames_per_link=2",
        "damping.enabled=false",
    ]);
    let es = engine::build(&scenario(&split), bc).unwrap();
    let zs = es.design_state(&design).unwrap();
    let gap = zl.iter().zip(&zs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(
        gap <= 1e-10 * top,
        "two frames a link: design states {gap:e} apart of {top:e}"
    );
    let (rl, rn) = (el.run(lin.samples()).unwrap(), en.run(nl.samples()).unwrap());
    let y = |r: &Response, q, j| r.signal(j, q, Derivative::Position).to_vec();
    let tip = worst(
        &y(&rn, Quantity::AbsoluteDisplacement, 2),
        &y(&rl, Quantity::AbsoluteDisplacement, 2),
    );
    assert!(tip < 1e-2, "tip {tip}");
    for j in 0..3 {
        let w = worst(&y(&rn, Quantity::JointAngle, j), &y(&rl, Quantity::JointAngle, j));
        assert!(w < 5e-2, "theta{} {w}", j + 1);
    }
    let m = en.control_metrics().unwrap();
    assert_eq!((m.controller, m.stability), ("lqr", "stable"));
    assert_eq!(en.label(), "floating-frame model, LQR in the loop");
    // The default release.
    let (r, e) = run(
        &["model=nonlinear", "control.kind=lqr", "simulation.duration=3"],
        bc,
    );
    for j in &flexarm::analysis::summarize(&r, e.dt()) {
        let t = j.y_settling_time_s.expect("settles");
        assert!(t < 1.5, "joint {}: {t}", j.joint);
    }
    // LQG from encoders.
    let (_, e) = run(
        &[
            "model=nonlinear",
            "control.kind=lqg",
            "simulation.duration=1",
            "control.sensor=[{kind=\"encoder\",joint=1,counts=4096},{kind=\"encoder\",joint=2,counts=4096},\
             {kind=\"encoder\",joint=3,counts=4096},{kind=\"deflection\",joint=3,noise=1e-5}]",
        ],
        bc,
    );
    assert_eq!(e.control_metrics().unwrap().stability, "stable");
    // Prescribed joints: no design.
    let s = scenario(&["model=nonlinear", "control.kind=lqr"]);
    let why = engine::build(&s, BoundaryCondition::ClampedFree)
        .err()
        .expect("refused")
        .to_string();
    assert!(why.contains("prescribed"), "{why}");
}

/// A delay in the loop is in the stability verdict: the PD of delayed
/// readings is judged on the stacked states `[x_k; ...; x_k-d]`. On the
/// single link (kp 5 N m/rad, kd 0.05 N m s/rad at 1 kHz) the loop is
/// stable with no delay and with 5 ticks (spectral radius 0.99936,
/// 0.99963), and unstable with 20 (1.00914); the run grows at that rate:
/// the envelope of `theta1` from 1.5-2 s to 2.5-3 s gives 1.00925 per
/// tick (within 3e-4: the envelope is a window's largest value, its
/// phase off by up to a cycle), and a 5-tick delay's run decays.
#[test]
fn a_delay_is_judged_and_the_run_grows_as_judged() {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/single-link.toml");
    let go = |delay: usize| {
        let sensors = format!(
            "control.sensor=[{{kind=\"encoder\",joint=1,delay={delay}}},{{kind=\"rate\",joint=1,delay={delay}}}]"
        );
        let set: Vec<String> = [
            "control.kind=pd",
            "joint.1.servo_kp=5",
            "joint.1.servo_kd=0.05",
            "simulation.duration=3",
            &sensors,
        ]
        .iter()
        .map(ToString::to_string)
        .collect();
        let s = flexarm::config::load(Some(&file), &set).unwrap();
        let mut e = engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
        let r = e.run(s.samples()).unwrap();
        let m = e.control_metrics().unwrap();
        (r, m.stability, m.spectral_radius.unwrap())
    };
    let envelope = |r: &Response, from: usize| {
        r.signal(0, Quantity::JointAngle, Derivative::Position)[from..from + 500]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
    };
    let (_, verdict, rho0) = go(0);
    assert_eq!(verdict, "stable", "{rho0}");
    let (r5, verdict, rho5) = go(5);
    assert_eq!(verdict, "stable", "{rho5}");
    assert!(rho5 > rho0, "a delay costs margin: {rho5} against {rho0}");
    assert!(envelope(&r5, 2500) < envelope(&r5, 1000));
    let (r20, verdict, rho20) = go(20);
    assert_eq!(verdict, "unstable", "{rho20}");
    let grown = (envelope(&r20, 2500) / envelope(&r20, 1500)).powf(1e-3);
    assert!(
        (grown - rho20).abs() < 3e-4,
        "the run grows by {grown} a tick, judged {rho20}"
    );
}

/// Rate feedback through a hold destabilises the arm's undamped-enough
/// high modes (the spillover every sampled controller of a flexible
/// structure meets): joint 2's kd = 0.1 at 1 kHz on the default arm, modes
/// to 20 kHz. The loop is run as asked, reported unstable with the spectral
/// radius of the simulated loop (1.3455, the same as python-control's
/// `eig(Φ − Γ K)` on the exported physical state space), with a warning
/// in the summary; when it diverges the error says why.
#[test]
fn an_unstable_loop_is_run_and_reported() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("r");
    let o = flexarm(&[
        "run",
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=pd",
        "--set",
        "joint.2.servo_kd=0.1",
        "--set",
        "simulation.duration=0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("closed loop is unstable"), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let c = &v["pinned_free"]["control"];
    assert_eq!(c["stability"], "unstable");
    let rho = c["spectral_radius"].as_f64().unwrap();
    assert!((rho - 1.345_488_6).abs() < 1e-6, "{rho}");
    assert!(v["pinned_free"]["warnings"][0]
        .as_str()
        .unwrap()
        .contains("unstable"));

    let o = flexarm(&[
        "run",
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=pd",
        "--set",
        "joint.2.servo_kd=0.1",
        "--out",
        d.path().join("long").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("the closed loop is unstable (spectral radius 1.3454"),
        "{}",
        stderr(&o)
    );
}

/// The torque limit is never exceeded in the outputs, the slew limit holds
/// between samples, and the time at a limit is counted.
#[test]
fn the_limits_hold() {
    let mut set = vec![
        "control.kind=lqr",
        "control.torque_limit=0.05",
        "control.slew_limit=20",
    ];
    set.push("simulation.duration=2");
    let (r, e) = run(&set, BoundaryCondition::PinnedFree);
    let m = e.control_metrics().unwrap();
    let dt = e.dt();
    for j in 0..3 {
        let tau = r.signal(j, Quantity::Torque, Derivative::Position);
        assert!(
            tau.iter().all(|t| t.abs() <= 0.05 * (1.0 + 1e-15)),
            "joint {}",
            j + 1
        );
        assert!(
            tau.windows(2)
                .all(|w| (w[1] - w[0]).abs() <= 20.0 * dt * (1.0 + 1e-12)),
            "joint {}",
            j + 1
        );
        assert!(m.peak_torque[j] <= 0.05);
    }
    assert!(m.time_saturated[0] > 0.0, "{m:?}");
    // Unlimited, the same design asks for more than 0.05 N m.
    let (free, _) = run(
        &["control.kind=lqr", "simulation.duration=2"],
        BoundaryCondition::PinnedFree,
    );
    let peak = free
        .signal(0, Quantity::Torque, Derivative::Position)
        .iter()
        .fold(0.0f64, |a, t| a.max(t.abs()));
    assert!(peak > 0.1, "{peak}");
}

/// The same seed gives the same run to the bit; another seed another run.
#[test]
fn sensor_noise_is_reproducible_from_its_seed() {
    let sensors = "control.sensor=[{kind=\"encoder\",joint=1,counts=4096,noise=1e-4},\
                   {kind=\"encoder\",joint=2,counts=4096},{kind=\"encoder\",joint=3,counts=4096},\
                   {kind=\"deflection\",joint=3,noise=1e-5}]";
    let base = ["control.kind=lqg", sensors, "simulation.duration=1"];
    let (a, ea) = run(&base, BoundaryCondition::PinnedFree);
    let (b, _) = run(&base, BoundaryCondition::PinnedFree);
    let mut other = base.to_vec();
    other.push("control.seed=2");
    let (c, _) = run(&other, BoundaryCondition::PinnedFree);
    assert_eq!(ea.control_metrics().unwrap().stability, "stable");
    let y = |r: &Response| {
        r.signal(2, Quantity::AbsoluteDisplacement, Derivative::Position)
            .to_vec()
    };
    assert_eq!(y(&a), y(&b));
    assert_ne!(y(&a), y(&c));
}

/// Each listed sensor's reading and clean value are output columns
/// (docs/physics.md §11.5), sampled at the ticks (here every 4 samples)
/// and held between them: the clean value is the model's own column at
/// the tick (to 1e-12 of its peak: a row over the state against the
/// output product, summed in another order); an ideal sensor reads it
/// exactly; an encoder reads whole counts within half a count of it; a
/// delay of 2 ticks reads the count of 2 ticks before; the noise added
/// is the noise asked for (its sample standard deviation over 1250
/// ticks within 10 %: the estimate's own spread is 2 %). The summary
/// names each column with its kind, joint and unit; the ideal sensors the
/// PD adds have none.
#[test]
fn the_sensors_readings_are_output_columns() {
    let res = std::f64::consts::TAU / 4096.0;
    let set = [
        "control.kind=pd",
        "joint.1.servo_kp=30",
        "joint.1.servo_kd=0.5",
        "control.rate_hz=250",
        "excitation.kind=torque-pulse",
        "excitation.torque=1",
        "simulation.duration=5",
        "control.sensor=[{kind=\"encoder\",joint=1},{kind=\"encoder\",joint=1,counts=4096},\
         {kind=\"encoder\",joint=1,counts=4096,delay=2},{kind=\"rate\",joint=1,noise=1e-3},\
         {kind=\"strain\",joint=1,position=0.05,thickness=2e-3},{kind=\"encoder\",joint=1,rate_hz=125}]",
    ];
    let (r, e) = run(&set, BoundaryCondition::PinnedFree);
    let sensors = e.control_metrics().unwrap().sensors;
    let kinds: Vec<_> = sensors
        .iter()
        .map(|c| (c.column.as_str(), c.kind, c.joint, c.unit))
        .collect();
    assert_eq!(
        kinds,
        [
            ("sensor1", "encoder", 1, "rad"),
            ("sensor2", "encoder", 1, "rad"),
            ("sensor3", "encoder", 1, "rad"),
            ("sensor4", "rate", 1, "rad/s"),
            ("sensor5", "strain", 1, "1"),
            ("sensor6", "encoder", 1, "rad"),
        ]
    );
    let col = |name: &str| {
        let i = r
            .names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("{name} in {:?}", r.names));
        assert_eq!(r.columns[i].len(), r.len(), "{name}");
        r.columns[i].clone()
    };
    assert_eq!(
        r.names.len(),
        3 * 10 + 2 * 6,
        "the joints' columns, then two per sensor"
    );
    let theta = r.signal(0, Quantity::JointAngle, Derivative::Position).to_vec();
    let rate = r.signal(0, Quantity::JointAngle, Derivative::Velocity).to_vec();
    let peak = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (p_theta, p_rate) = (peak(&theta), peak(&rate));
    assert!(
        p_theta > 10.0 * res,
        "the pulse moves the joint by counts: {p_theta}"
    );
    let ticks: Vec<usize> = (0..r.len()).step_by(4).collect();
    for (name, truth, p) in [("sensor1", &theta, p_theta), ("sensor4", &rate, p_rate)] {
        let clean = col(&format!("{name}_clean"));
        for (k, c) in clean.iter().enumerate() {
            let tick = k - k % 4;
            assert!(
                (c - truth[tick]).abs() <= 1e-12 * p,
                "{name}_clean at {k}: {c} vs {}",
                truth[tick]
            );
        }
    }
    // Ideal: the reading is the clean value.
    assert_eq!(col("sensor1"), col("sensor1_clean"));
    // Whole counts, within half a count.
    let (counts, clean2) = (col("sensor2"), col("sensor2_clean"));
    for (v, c) in counts.iter().zip(&clean2) {
        assert_eq!((v / res).round() * res, *v);
        assert!((v - c).abs() <= 0.5 * res * (1.0 + 1e-9), "{v} vs {c}");
    }
    // Two ticks late: the count read two ticks before (the first reading
    // until the delay has filled).
    let delayed = col("sensor3");
    for (m, &k) in ticks.iter().enumerate() {
        let from = ticks[m.saturating_sub(2)];
        assert_eq!(delayed[k], counts[from], "tick {m}");
        if k + 3 < r.len() {
            assert_eq!(delayed[k + 3], delayed[k], "held");
        }
    }
    // The noise asked for.
    let (noisy, clean4) = (col("sensor4"), col("sensor4_clean"));
    let d: Vec<f64> = ticks.iter().map(|&k| noisy[k] - clean4[k]).collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
    assert!((sd / 1e-3 - 1.0).abs() < 0.1, "noise {sd}");
    // The strain gauge: a reading, clean (no noise listed), not zero.
    assert_eq!(col("sensor5"), col("sensor5_clean"));
    assert!(peak(&col("sensor5")) > 0.0);
    // At 125 Hz, every other tick: the model's angle at every 8th sample,
    // held for 8.
    let slow = col("sensor6");
    for (k, v) in slow.iter().enumerate() {
        assert!((v - theta[k - k % 8]).abs() <= 1e-12 * p_theta, "sensor6 at {k}");
    }
    // Without listed sensors, no sensor columns.
    let (plain, _) = run(&set[..set.len() - 1], BoundaryCondition::PinnedFree);
    assert_eq!(plain.names.len(), 30);
}

/// A law that always asks for the same torques.
struct Constant(Vec<f64>);

impl flexarm::control::closed::UserController for Constant {
    fn update(&mut self, _t: f64, _readings: &[f64]) -> Result<Vec<f64>, String> {
        Ok(self.0.clone())
    }
}

/// A voltage-driven DC motor on every joint (`[control.motor]`, an SRV02's
/// constants: R 2.6 ohm, k_t = k_e 0.00768, 10 V): a law asking for more
/// torque than 10 V gives is held at 10 V, and each joint runs up to the
/// speed at which the motor's torque at that voltage balances its
/// friction and back-EMF, `theta' = (N k_t V / R) / (N^2 (b_m + k_t k_e /
/// R) + b_s)` (the joints' relative rates; at a steady speed no
/// acceleration couples them and the links only bend statically). After
/// 60 s, 25 of the slowest time constant (measured: 2.4 s), each rate is
/// within 1e-9 of it; the voltage columns read the limit, the summary the
/// peak voltage and the time saturated (the whole run).
#[test]
fn a_voltage_driven_motor_runs_up_to_its_no_load_speed() {
    use flexarm::control::closed::{External, Law};
    let mut s = scenario(&[
        "control.kind=pd",
        "control.motor={resistance=2.6,torque_constant=0.00768,voltage_limit=10}",
        "simulation.duration=60",
        "excitation.kind=none",
    ]);
    let signs = [1.0, -1.0, 1.0];
    let spec = s.control.as_mut().unwrap();
    spec.law = Law::External(External {
        kind: "constant",
        describe: "constant torques".into(),
        make: std::sync::Arc::new(move |_| {
            Ok(Box::new(Constant(signs.iter().map(|s| 100.0 * s).collect())) as Box<_>)
        }),
    });
    let mut e = engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
    let r = e.run(s.samples()).unwrap();
    let (n, kt, ohm, volts) = (70.0, 0.00768, 2.6, 10.0);
    let b = n * n * (1e-6 + kt * kt / ohm) + 4e-3;
    let speed = n * kt * volts / ohm / b;
    for (j, sign) in signs.iter().enumerate() {
        let rate = *r
            .signal(j, Quantity::JointAngle, Derivative::Velocity)
            .last()
            .unwrap();
        assert!(
            (rate / (sign * speed) - 1.0).abs() < 1e-9,
            "joint {}: {rate} rad/s against {speed}",
            j + 1
        );
        let v = &r.columns[r
            .names
            .iter()
            .position(|c| *c == format!("voltage{}", j + 1))
            .unwrap()];
        assert!(v.iter().all(|v| *v == sign * volts), "voltage{}", j + 1);
        let torque = r.torque(j);
        assert!(torque
            .iter()
            .all(|t| (t - sign * n * kt * volts / ohm).abs() < 1e-12));
    }
    let m = e.control_metrics().unwrap();
    assert_eq!(m.peak_voltage.as_deref(), Some(&[volts; 3][..]));
    assert!(
        m.time_saturated.iter().all(|t| (t - 60.001).abs() < 1e-9),
        "{:?}",
        m.time_saturated
    );
}

/// Bad `[control.motor]` tables are refused by key.
#[test]
fn a_bad_motor_is_refused_by_key() {
    for (set, key) in [
        ("control.motor={torque_constant=0.01}", "control.motor.resistance"),
        (
            "control.motor={resistance=0,torque_constant=0.01}",
            "control.motor.resistance",
        ),
        (
            "control.motor={resistance=2,torque_constant=-1}",
            "control.motor.torque_constant",
        ),
        (
            "control.motor={resistance=2,torque_constant=0.01,back_emf=-1}",
            "control.motor.back_emf",
        ),
        (
            "control.motor={resistance=2,torque_constant=0.01,voltage_limit=0}",
            "control.motor.voltage_limit",
        ),
        (
            "control.motor={resistance=2,torque_constant=0.01,volts=3}",
            "volts",
        ),
    ] {
        let o = flexarm(&["check", "--set", "control.kind=pd", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}");
        assert!(stderr(&o).contains(key), "{set}: {}", stderr(&o));
    }
}

/// LQR on the default arm after the tip release: every joint's tip within
/// 2 % of its peak by 1.5 s (the open arm rings for the whole 10 s), at a
/// peak torque below 0.31 N m.
#[test]
fn lqr_damps_the_tip_release() {
    let (r, e) = run(&["control.kind=lqr"], BoundaryCondition::PinnedFree);
    let summary = flexarm::analysis::summarize(&r, e.dt());
    for j in &summary {
        let t = j.y_settling_time_s.expect("settles");
        assert!(t < 1.5, "joint {}: {t}", j.joint);
    }
    let m = e.control_metrics().unwrap();
    assert!(m.peak_torque.iter().all(|t| *t < 0.31), "{m:?}");
    let (open, eo) = run(&[], BoundaryCondition::PinnedFree);
    let open = flexarm::analysis::summarize(&open, eo.dt());
    assert!(open[2].y_settling_time_s.is_none_or(|t| t > 5.0));
}

/// Issue 27's LQG criterion, on `configs/lqg.toml` (the default arm, its
/// joints' PD servo gains, LQG from 4096-count encoders on every joint
/// and strain gauges at the links' roots): after the tip release, the tip
/// (`y3`) settles within 2 % of its peak in at most a third of the time
/// the arm takes under the continuous servo (measured: 4.6-4.7 s against
/// 19.9 s over seeds 1-4; the discrete PD takes 30.8 s), every joint's
/// peak torque no higher than the servo's (measured: 0.029, 0.019, 0.0097
/// against 0.307, 0.095, 0.022 N m), and the same seed gives the same run
/// to the bit.
#[test]
fn lqg_settles_the_tip_in_a_third_of_the_servos_time() {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/lqg.toml");
    let load = |set: &[&str]| {
        let set: Vec<String> = set.iter().map(|s| (*s).to_string()).collect();
        flexarm::config::load(Some(&file), &set).unwrap()
    };
    let solve = |s: &flexarm::scenario::Scenario, bc| {
        let mut e = engine::build(s, bc).unwrap();
        let r = e.run(s.samples()).unwrap();
        let summary = flexarm::analysis::summarize(&r, e.dt());
        (r, summary)
    };
    let (_, servo) = solve(&load(&["control.kind=none"]), BoundaryCondition::Servo);
    let limit = servo[2].y_settling_time_s.expect("the servo settles the tip") / 3.0;
    for seed in 1..=4 {
        let seed = format!("control.seed={seed}");
        let (r, lqg) = solve(&load(&[&seed]), BoundaryCondition::PinnedFree);
        let t = lqg[2].y_settling_time_s.expect("LQG settles the tip");
        assert!(
            t <= limit,
            "{seed}: the tip settles at {t} s, a third of the servo's is {limit} s"
        );
        for (a, b) in lqg.iter().zip(&servo) {
            assert!(
                a.peak_torque_nm <= b.peak_torque_nm,
                "{seed}: joint {}'s peak torque {} above the servo's {}",
                a.joint,
                a.peak_torque_nm,
                b.peak_torque_nm
            );
        }
        if seed == "control.seed=1" {
            let (again, _) = solve(&load(&[&seed]), BoundaryCondition::PinnedFree);
            assert_eq!(again.columns, r.columns, "the same seed, the same run");
        }
    }
}

#[test]
fn bad_control_input_is_refused_by_key() {
    for (set, needle) in [
        ("control.kind=bang-bang", "control.kind"),
        ("control.rate_hz=300", "control.rate_hz"),
        ("control.torque_limit=0", "control.torque_limit"),
        (
            "control.sensor=[{kind=\"encoder\",joint=4}]",
            "control.sensor[1].joint",
        ),
        ("control.sensor=[{kind=\"sonar\"}]", "control.sensor[1].kind"),
        (
            "control.sensor=[{kind=\"rate\",counts=10}]",
            "control.sensor[1].counts",
        ),
        ("control.r=0", "control.r"),
        ("control.q_modes=-1", "control.q_modes"),
        (
            "control.sensor=[{kind=\"encoder\",rate_hz=300}]",
            "control.sensor[1].rate_hz",
        ),
        ("model=modal", "control.kind"),
    ] {
        let o = flexarm(&[
            "run",
            "--out",
            "-",
            "--bc",
            "pinned-free",
            "--set",
            "control.kind=lqr",
            "--set",
            set,
        ]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{set}");
        assert!(stderr(&o).contains(needle), "{set}: {}", stderr(&o));
    }
    // LQG without sensors, or with a perfect one.
    let o = flexarm(&["check", "--set", "control.kind=lqg"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("control.sensor"), "{}", stderr(&o));
    let o = flexarm(&[
        "run",
        "--out",
        "-",
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=lqg",
        "--set",
        "control.sensor=[{kind=\"encoder\",joint=1}]",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("control.sensor[1].noise"), "{}", stderr(&o));
    // LQG whose sensors miss a mode on the stability boundary: joint 3's
    // rigid rotation (z = 1), which a strain gauge on its link never sees.
    // The filter has no stabilising solution; the design says which mode
    // and what to add, and nothing is written.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("unseen");
    let o = flexarm(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=lqg",
        "--set",
        "control.sensor=[{kind=\"encoder\",joint=1,counts=4096},{kind=\"encoder\",joint=2,counts=4096},\
         {kind=\"strain\",joint=3,position=0.1,thickness=2e-3,noise=1e-7}]",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the sensors do not see the mode at z = 1.000000")
            && stderr(&o).contains("[[control.sensor]]"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

/// A sweep over the LQR's torque weight: every case stable, and a dearer
/// torque buys a lower peak torque and a slower settling (the regulator's
/// trade-off), in the sweep's control columns.
#[test]
fn a_sweep_reports_the_control_metrics() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("r.csv");
    let o = flexarm(&[
        "sweep",
        "-q",
        "--bc",
        "pinned-free",
        "--set",
        "control.kind=lqr",
        "--set",
        "simulation.duration=4",
        "--vary",
        "control.r=0.01:1:3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut rows = csv::Reader::from_path(&out).unwrap();
    let header = rows.headers().unwrap().clone();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    let (peak, settle, stab, resid) = (
        col("pinned_free_peak_torque1_nm"),
        col("pinned_free_settling_y3_s"),
        col("pinned_free_stability"),
        col("pinned_free_residual_w3_m"),
    );
    let rows: Vec<csv::StringRecord> = rows.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 3);
    let num = |r: &csv::StringRecord, i: usize| r[i].parse::<f64>().unwrap();
    for w in rows.windows(2) {
        assert!(
            num(&w[1], peak) < num(&w[0], peak),
            "peak torque {} then {}",
            &w[0][peak],
            &w[1][peak]
        );
        assert!(
            num(&w[1], settle) > num(&w[0], settle),
            "settling {} then {}",
            &w[0][settle],
            &w[1][settle]
        );
    }
    for r in &rows {
        assert_eq!(&r[stab], "stable");
        assert_eq!(&r[resid], "", "no moves, no residual");
    }
}

/// Strain-rate feedback for active damping: on the single link under the
/// discrete PD (kp 5, kd 0.05), a root strain-rate gauge fed back with
/// gain 1 N m s raises the first mode's measured damping ratio (0.039 to
/// 0.044, the decay of `w1`) at the same peak torque; gain 3 destabilises
/// a higher mode the 1 kHz loop cannot see (spillover: a curvature weighs
/// mode i by its wavenumber squared), and the run says so.
#[test]
fn strain_rate_feedback_damps_the_first_mode_until_spillover() {
    let run = |gain: &str| {
        let mut set = vec![
            "joint.1.servo_kp=5",
            "joint.1.servo_kd=0.05",
            "control.kind=pd",
            "simulation.duration=5",
            "control.sensor=[{kind=\"strain_rate\",joint=1}]",
        ];
        let g = format!("control.strain_rate_gain={gain}");
        set.push(&g);
        let set: Vec<String> = set.iter().map(|s| (*s).to_string()).collect();
        let s = flexarm::config::load(Some(std::path::Path::new("configs/single-link.toml")), &set).unwrap();
        let mut e = engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
        let r = e.run(s.samples()).unwrap();
        let summary = flexarm::analysis::summarize(&r, s.sample_interval);
        (
            summary[0].w_decay.unwrap().damping_ratio,
            e.control_metrics().unwrap(),
        )
    };
    let (plain, m0) = run("0");
    let (fed, m1) = run("1");
    assert_eq!((m0.stability, m1.stability), ("stable", "stable"));
    assert!(fed > plain * 1.08, "damping ratio {plain} -> {fed}");
    assert!(m1.peak_torque[0] < 1.1 * m0.peak_torque[0], "{m0:?} {m1:?}");
    let (_, m3) = run("3");
    assert_eq!(m3.stability, "unstable", "{m3:?}");
}

#[test]
fn strain_gauges_are_checked_by_key() {
    for (set, needle) in [
        ("control.strain_rate_gain=1", "control.strain_rate_gain"),
        (
            "control.sensor=[{kind=\"strain\",joint=1,position=2}]",
            "control.sensor[1].position",
        ),
        (
            "control.sensor=[{kind=\"encoder\",joint=1,position=0.1}]",
            "control.sensor[1].position",
        ),
        (
            "control.sensor=[{kind=\"strain\",joint=1,thickness=0}]",
            "control.sensor[1].thickness",
        ),
    ] {
        let o = flexarm(&["check", "--set", "control.kind=pd", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{set}: {}", stderr(&o));
    }
    let o = flexarm(&[
        "check",
        "--set",
        "control.kind=lqr",
        "--set",
        "control.strain_gain=1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("control.strain_gain"), "{}", stderr(&o));
    // A link given by its flexural rigidity has no thickness to assume.
    let o = flexarm(&[
        "check",
        "--set",
        "link=[{length=0.5,flexural_rigidity=0.33,mass_per_length=0.157}]",
        "--set",
        "joint=[{}]",
        "--set",
        "control.kind=pd",
        "--set",
        "control.sensor=[{kind=\"strain\",joint=1}]",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("control.sensor[1].thickness"),
        "{}",
        stderr(&o)
    );
}

/// The loop the linear engine runs itself (`Engine::advance_ticked`: the
/// sensors read as rows over its states, outputs made a chunk at a time)
/// is the loop through the sampling interface (`peek_outputs`,
/// `hold_torques`, one `advance` per tick), which a model with an input
/// table still takes (a zero step input puts one in the way): every
/// column within 1e-12 of its peak and the metrics within 1e-12. The
/// states and readings are the same sums in the same order; the outputs
/// are made by a matrix product in another order, so they may differ in
/// the last places (measured: 1.7e-13 of a joint acceleration's peak, the
/// rest below 3e-15). Under LQR, LQG with noisy and quantised
/// sensors, and PD with strain-rate feedback, delay, slew and
/// torque limits, through a torque pulse's switches, and at a controller
/// slower than the sampling.
#[test]
fn the_engines_own_loop_is_the_loop_through_its_sampling_interface() {
    let zero_input = "input=[{kind=\"step\",joint=2,amplitude=0,start=0}]";
    let cases: [&[&str]; 4] = [
        &["control.kind=lqr", "control.torque_limit=0.2"],
        &[
            "control.kind=lqg",
            "control.sensor=[{kind=\"encoder\",joint=1,counts=4096,noise=1e-4},\
             {kind=\"encoder\",joint=2,counts=4096},{kind=\"encoder\",joint=3,counts=4096},\
             {kind=\"deflection\",joint=3,noise=1e-5}]",
        ],
        &[
            "control.kind=pd",
            "joint.1.servo_kp=30",
            "control.strain_rate_gain=2",
            "control.sensor=[{kind=\"strain_rate\",joint=1,position=0.05,thickness=2e-3},\
             {kind=\"rate\",joint=2,delay=2}]",
            "control.slew_limit=40",
            "control.torque_limit=0.3",
            "excitation.kind=torque-pulse",
        ],
        &[
            "control.kind=lqr",
            "control.rate_hz=250",
            "excitation.kind=torque-pulse",
        ],
    ];
    for set in cases {
        let mut base = set.to_vec();
        base.push("simulation.duration=2");
        let (own, e_own) = run(&base, BoundaryCondition::PinnedFree);
        let mut through = base.clone();
        through.push(zero_input);
        let (sampled, e_sampled) = run(&through, BoundaryCondition::PinnedFree);
        assert_eq!(own.len(), sampled.len(), "{set:?}");
        for (name, (a, b)) in own.names.iter().zip(own.columns.iter().zip(&sampled.columns)) {
            let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if peak > 0.0 {
                let w = worst(a, b);
                assert!(w < 1e-12, "{set:?}: {name} differs by {w:e} of its peak");
            }
        }
        let (m, n) = (
            e_own.control_metrics().unwrap(),
            e_sampled.control_metrics().unwrap(),
        );
        assert_eq!(m.stability, n.stability, "{set:?}");
        for (a, b) in [
            (&m.peak_torque, &n.peak_torque),
            (&m.rms_torque, &n.rms_torque),
            (&m.time_saturated, &n.time_saturated),
            (&m.control_energy, &n.control_energy),
        ] {
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-12 * y.abs().max(1e-300),
                    "{set:?}: {m:?} against {n:?}"
                );
            }
        }
    }
}
