//! `flexarm fit` against data whose truth is known: a hidden arm's
//! simulated response, with and without noise.

use std::sync::atomic::AtomicBool;

use flexarm_core::model::BoundaryCondition;
use flexarm_setup::config;
use flexarm_setup::fit::{fit, Measured, Offset, Problem, Report, Target};

/// The hidden arm: the default arm (link 3's EI 0.576 N m^2, damping
/// ratio 0.01, payload 0.05 kg) with each of the three keys 25 % to 30 %
/// away, as a real arm differs from its drawings.
const HIDDEN: [&str; 3] = [
    "link.3.flexural_rigidity=0.73",
    "damping.ratio=0.013",
    "payload.mass=0.064",
];
const FREE: [&str; 3] = ["link.3.flexural_rigidity", "damping.ratio", "payload.mass"];

/// The hidden arm's response on `bc`: the columns `signals`, every
/// `every`-th sample, over `duration` s.
fn hidden_data(bc: BoundaryCondition, signals: &[&str], duration: f64, every: usize) -> Measured {
    let mut set: Vec<String> = HIDDEN.iter().map(ToString::to_string).collect();
    set.push(format!("simulation.duration={duration}"));
    let s = config::load(None, &set).unwrap();
    let r = flexarm_core::engine::build(&s, bc)
        .unwrap()
        .run(s.samples())
        .unwrap();
    let pick: Vec<usize> = signals
        .iter()
        .map(|n| r.names.iter().position(|m| m == n).unwrap())
        .collect();
    let rows: Vec<usize> = (0..r.len()).step_by(every).collect();
    let mut header = vec!["t".to_string()];
    header.extend(signals.iter().map(ToString::to_string));
    Measured::new(
        "<hidden arm>".into(),
        &header,
        rows.iter().map(|&i| r.time[i]).collect(),
        pick.iter()
            .map(|&c| rows.iter().map(|&i| r.columns[c][i]).collect())
            .collect(),
    )
    .unwrap()
}

fn run_fit(data: Measured, signals: &[&str], free: &[&str], bc: BoundaryCondition) -> Report {
    let duration = data.times[data.times.len() - 1];
    let problem = Problem::new(
        config::DEFAULT_SCENARIO,
        config::DEFAULT_SOURCE,
        &[format!("simulation.duration={duration}")],
        bc,
        &free.iter().map(ToString::to_string).collect::<Vec<_>>(),
        Target::Time {
            data,
            signals: signals.iter().map(ToString::to_string).collect(),
            offset: Offset::Given(0.0),
        },
    )
    .unwrap();
    fit(&problem, &AtomicBool::new(false), &mut |_| {}).unwrap()
}

#[test]
fn noise_free_data_give_the_hidden_arm_back() {
    // Started from the default arm. Measured: within 6e-14 of the truth.
    let data = hidden_data(BoundaryCondition::ClampedFree, &["y3", "y2"], 2.0, 1);
    let r = run_fit(data, &["y3", "y2"], &FREE, BoundaryCondition::ClampedFree);
    for (e, truth) in r.estimates.iter().zip(TRUTH) {
        eprintln!("{}: {:e} relative", e.key, (e.value - truth).abs() / truth);
        assert!(
            (e.value - truth).abs() <= 1e-6 * truth,
            "{}: {} against {truth}",
            e.key,
            e.value
        );
        assert!(e.identifiable && e.start != truth, "{e:?}");
    }
    assert!(r.cost < 1e-12 * r.cost_start, "{} from {}", r.cost, r.cost_start);
    assert!(r.warnings.is_empty() && !r.interrupted, "{r:?}");
}

const TRUTH: [f64; 3] = [0.73, 0.013, 0.064];

/// Gaussian noise from a seed: splitmix64 into Box-Muller (a test's own
/// reproducible source; the fit never draws numbers).
fn gaussian(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    move || {
        let (u, v) = (next().max(1e-300), next());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// `data` with white noise of 1 % of each signal's RMS.
fn noisy(mut data: Measured, seed: u64) -> Measured {
    let mut g = gaussian(seed);
    for c in &mut data.columns {
        let rms = (c.iter().map(|x| x * x).sum::<f64>() / c.len() as f64).sqrt();
        for x in c.iter_mut() {
            *x += 0.01 * rms * g();
        }
    }
    data
}

/// With 1 % white noise over 20 seeds the true value of each key lies in
/// its reported 95 % interval in at least 17 fits of 20 (the binomial
/// chance of fewer than 17 when the coverage is 95 % is 1.6 %; measured:
/// 20 of 20 for each key here, and 189, 191 and 190 of 200 over the seeds
/// of `coverage_over_many_seeds`), and the intervals shrink as 1/sqrt(samples): four
/// times the samples (every millisecond against every fourth), half the
/// width, within 15 % (measured 0.50, 0.50, 0.50).
#[test]
fn noisy_data_give_honest_intervals() {
    let bc = BoundaryCondition::ClampedFree;
    let fine = hidden_data(bc, &["y3", "y2"], 2.0, 1);
    let coarse = hidden_data(bc, &["y3", "y2"], 2.0, 4);
    let mut inside = [0usize; 3];
    let mut widths = [[0.0f64; 2]; 3];
    for seed in 0..20u64 {
        let r = run_fit(noisy(fine.clone(), seed), &["y3", "y2"], &FREE, bc);
        for (k, (e, truth)) in r.estimates.iter().zip(TRUTH).enumerate() {
            let (lo, hi) = e.interval_95.expect("an interval");
            if (lo..=hi).contains(&truth) {
                inside[k] += 1;
            }
            widths[k][0] += hi - lo;
        }
        if seed < 5 {
            let r = run_fit(noisy(coarse.clone(), 100 + seed), &["y3", "y2"], &FREE, bc);
            for (k, e) in r.estimates.iter().enumerate() {
                let (lo, hi) = e.interval_95.unwrap();
                widths[k][1] += (hi - lo) * 4.0; // 20 fine fits, 5 coarse
            }
        }
    }
    eprintln!("inside: {inside:?}; widths (fine, coarse): {widths:?}");
    for (k, n) in inside.iter().enumerate() {
        assert!(*n >= 17, "{}: the truth in {n} intervals of 20", FREE[k]);
    }
    for (k, [fine, coarse]) in widths.iter().enumerate() {
        let ratio = fine / coarse;
        assert!((ratio - 0.5).abs() < 0.075, "{}: width ratio {ratio}", FREE[k]);
    }
}

/// Clamped-free holds the hubs: a joint's hub inertia loads only the
/// servo, never the deflections, so the data cannot see it. It is
/// reported as unidentifiable, kept at its start value with no interval,
/// by name, while the stiffness beside it is still recovered.
#[test]
fn a_key_the_data_cannot_see_is_reported_not_guessed() {
    let data = hidden_data(BoundaryCondition::ClampedFree, &["y3"], 1.0, 1);
    let r = run_fit(
        data,
        &["y3"],
        &["link.3.flexural_rigidity", "joint.1.hub_inertia"],
        BoundaryCondition::ClampedFree,
    );
    let (ei, hub) = (&r.estimates[0], &r.estimates[1]);
    assert!(ei.identifiable && ei.interval_95.is_some(), "{ei:?}");
    assert!(
        !hub.identifiable && hub.interval_95.is_none() && hub.std_error.is_none(),
        "{hub:?}"
    );
    assert_eq!(hub.value, hub.start);
    assert!(
        r.warnings.iter().any(|w| w.contains("joint.1.hub_inertia")),
        "{:?}",
        r.warnings
    );
}

/// Link 3's flexural rigidity from the first two clamped-free frequencies
/// of an arm whose link 3 is 4.5 times stiffer, given as numbers:
/// recovered to 1e-6 (measured 1.5e-14).
#[test]
fn the_stiffness_from_two_measured_frequencies() {
    let hidden = config::load(None, &["link.3.flexural_rigidity=2.6".into()]).unwrap();
    let e = flexarm_core::engine::build(&hidden, BoundaryCondition::ClampedFree).unwrap();
    let hz: Vec<f64> = e
        .modes()
        .iter()
        .filter(|m| !m.rigid)
        .take(2)
        .map(|m| m.frequency_hz)
        .collect();
    let problem = Problem::new(
        config::DEFAULT_SCENARIO,
        config::DEFAULT_SOURCE,
        &[],
        BoundaryCondition::ClampedFree,
        &["link.3.flexural_rigidity".into()],
        Target::Frequencies { hz, damping: None },
    )
    .unwrap();
    let r = fit(&problem, &AtomicBool::new(false), &mut |_| {}).unwrap();
    let v = r.estimates[0].value;
    assert!((v - 2.6).abs() <= 1e-6 * 2.6, "{v}");
}

/// A stop asked for before the fit starts ends it at once with the start
/// as the best estimate, marked interrupted, without intervals.
#[test]
fn a_stopped_fit_returns_the_best_so_far() {
    let data = hidden_data(BoundaryCondition::ClampedFree, &["y3"], 0.5, 1);
    let problem = Problem::new(
        config::DEFAULT_SCENARIO,
        config::DEFAULT_SOURCE,
        &["simulation.duration=0.5".into()],
        BoundaryCondition::ClampedFree,
        &["payload.mass".into()],
        Target::Time {
            data,
            signals: vec!["y3".into()],
            offset: Offset::Given(0.0),
        },
    )
    .unwrap();
    let r = fit(&problem, &AtomicBool::new(true), &mut |_| {}).unwrap();
    assert!(r.interrupted && r.estimates[0].interval_95.is_none(), "{r:?}");
}

#[test]
#[ignore = "a longer measurement of the coverage, for the docs"]
fn coverage_over_many_seeds() {
    let bc = BoundaryCondition::ClampedFree;
    let fine = hidden_data(bc, &["y3", "y2"], 2.0, 1);
    let mut inside = [0usize; 3];
    for seed in 1000..1200u64 {
        let r = run_fit(noisy(fine.clone(), seed), &["y3", "y2"], &FREE, bc);
        for (k, (e, truth)) in r.estimates.iter().zip(TRUTH).enumerate() {
            let (lo, hi) = e.interval_95.unwrap();
            if (lo..=hi).contains(&truth) {
                inside[k] += 1;
            }
        }
    }
    eprintln!("coverage over 200 seeds: {inside:?}");
}
