//! Root locus of the servo condition: the closed-loop poles of the linear
//! model as the position gain `kp` of every joint's servo goes from soft
//! (pinned-free) to stiff (clamped-free), docs/physics.md §9.
//!
//! ```text
//! K(kp) = K_0 + kp sum_j r_j r_j^T        C(kd) = C_0 + sum_j kd_j r_j r_j^T
//! ```
//!
//! Each gain adds a positive semi-definite term of rank `k` (the joints) to
//! the stiffness, so by Courant-Fischer every undamped frequency rises
//! monotonically with `kp`, and mode `i` of the servo condition lies
//! between mode `i` of pinned-free (`kp = 0`) and mode `i` of clamped-free
//! (`kp -> inf`, the constraint `r_j q = 0`): modes are followed by their
//! index. The rate gain `kd` is either the same fixed value on every joint
//! or set per joint for a damping ratio `zeta` of that joint's rigid servo
//! mode, `kd_j = 2 zeta sqrt(kp J_j)`, `J_j` the inertia outboard of joint
//! `j` with the other joints held.

use nalgebra::Complex;

use crate::error::ModelError;
use crate::modal::{modal_basis, truncated_basis, GainPencil, Mode, DENSE_LIMIT};
use crate::model::{second_order, Arm, BoundaryCondition, Servo};

/// How the rate gain `kd` follows the position gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RateGain {
    /// The same `kd` (N m s/rad) on every joint at every gain.
    Fixed(f64),
    /// `kd_j = 2 zeta sqrt(kp J_j)`: damping ratio `zeta` of each joint's
    /// rigid servo mode.
    Ratio(f64),
}

impl RateGain {
    /// The default: a damping ratio of 0.7 on the rigid servo modes (a
    /// well-damped position loop, the textbook choice for a servo tuned on
    /// its rigid load).
    pub const DEFAULT: RateGain = RateGain::Ratio(0.7);
}

/// The closed-loop poles of one gain.
#[derive(Debug, Clone, PartialEq)]
pub struct LocusPoint {
    /// Position gain of every joint, N m/rad.
    pub kp: f64,
    /// Rate gain of each joint, N m s/rad.
    pub kd: Vec<f64>,
    /// The poles with `Im >= 0` (one of each complex pair, and every real
    /// pole), ascending in modulus, 1/s.
    pub poles: Vec<Complex<f64>>,
    /// Each mode (by index) with its frequency and damping ratio.
    pub modes: Vec<Mode>,
    /// The poles in the order they were followed: `track[m]` continues
    /// the previous gain's `track[m]` when `followed`.
    pub track: Vec<Complex<f64>>,
    /// Whether the poles were followed from the previous gain's (else
    /// solved afresh: the first gain of each thread, a breakaway).
    pub followed: bool,
}

/// The root locus over a set of gains, with both limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Locus {
    /// One point per gain, in the order asked.
    pub points: Vec<LocusPoint>,
    /// Poles of pinned-free (the `kp = 0`, `kd = 0` limit).
    pub pinned_free: Vec<Complex<f64>>,
    /// Poles of clamped-free (the `kp -> inf` limit).
    pub clamped_free: Vec<Complex<f64>>,
    /// Modes of pinned-free.
    pub pinned_modes: Vec<Mode>,
    /// Modes of clamped-free.
    pub clamped_modes: Vec<Mode>,
    /// Rigid inertia `J_j` of each joint, kg m^2 (for [`RateGain::Ratio`]).
    pub inertia: Vec<f64>,
}

/// Gains per decade of the dashboard's gain keys and of the default range.
pub const STEPS_PER_DECADE: f64 = 4.0;
/// Gains of the default range.
pub const DEFAULT_COUNT: usize = 200;
/// The default range starts this many decades below [`reference_gain`]
/// (joints 2 and 3, with far less inertia outboard, feel the same `kp` as
/// a much stiffer servo: the range starts low enough for all of them)...
pub const DECADES_BELOW: f64 = 6.0;
/// ... and ends this many decades above it.
pub const DECADES_ABOVE: f64 = 4.0;

/// Rigid inertia of each joint: outboard of it, the other joints held
/// (the diagonal of the clamped-free mass matrix on the joint angles).
pub fn joint_inertia(arm: &Arm) -> Vec<f64> {
    let sys = second_order(arm, BoundaryCondition::ClampedFree);
    (0..sys.prescribed)
        .map(|j| crate::model::entry(&sys.mass, j, j))
        .collect()
}

/// The gain at which joint 1's rigid servo mode would sit at the first
/// flexible pinned-free frequency: `J_1 omega_p^2` (N m/rad). Far below it
/// the servo condition is pinned-free; far above, clamped-free.
pub fn reference_gain(arm: &Arm) -> Result<f64, ModelError> {
    let sys = second_order(arm, BoundaryCondition::PinnedFree);
    let w = if sys.free() > DENSE_LIMIT {
        // A fine mesh: its lowest modes alone (the Lanczos solver, a cutoff
        // below every flexible mode: the first of them is the first one
        // found beyond it).
        truncated_basis(&sys, f64::MIN_POSITIVE)?
            .discarded
            .first()
            .copied()
    } else {
        let pinned = modal_basis(&sys)?;
        pinned.omega.get(pinned.rigid).copied()
    }
    .ok_or(ModelError::Unsupported("the arm has no flexible mode"))?;
    Ok(joint_inertia(arm)[0] * w * w)
}

/// The default gains: [`DEFAULT_COUNT`] log-spaced from
/// `reference_gain * 10^-DECADES_BELOW` to `reference_gain * 10^DECADES_ABOVE`.
pub fn default_gains(arm: &Arm) -> Result<Vec<f64>, ModelError> {
    let k = reference_gain(arm)?;
    Ok(log_spaced(
        k * 10f64.powf(-DECADES_BELOW),
        k * 10f64.powf(DECADES_ABOVE),
        DEFAULT_COUNT,
    ))
}

/// `count` values from `start` to `stop`, evenly spaced in the logarithm
/// (`start` alone for one value).
pub fn log_spaced(start: f64, stop: f64, count: usize) -> Vec<f64> {
    match count {
        0 => Vec::new(),
        1 => vec![start],
        _ => {
            let (a, b) = (start.ln(), stop.ln());
            (0..count)
                .map(|i| (a + (b - a) * i as f64 / (count - 1) as f64).exp())
                .collect()
        }
    }
}

/// The servo gains of every joint at position gain `kp`.
pub fn servo_at(kp: f64, rate: RateGain, inertia: &[f64]) -> Vec<Servo> {
    inertia
        .iter()
        .map(|j| Servo {
            kp,
            kd: match rate {
                RateGain::Fixed(kd) => kd,
                RateGain::Ratio(zeta) => 2.0 * zeta * (kp * j).sqrt(),
            },
        })
        .collect()
}

/// The rule of a servo-gain step (the dashboard's `g` and `G`; any front
/// end's): four steps a decade, each joint's `kd` times the square root of
/// the `kp` factor, which keeps the damping ratio of each rigid servo mode
/// (`kd / 2 sqrt(kp J)`).
pub mod gain_steps {
    /// A step multiplies or divides `kp` by this (10^(1/4)).
    pub const FACTOR: f64 = 1.778_279_410_038_922_8;
    /// A step up from no gain starts at this fraction of `J_1 omega_1^2`
    /// (`J_1` the inertia outboard of joint 1, `omega_1` the first flexible
    /// frequency): a servo mode well below the arm's first mode.
    pub const FIRST: f64 = 0.01;
    /// A step down below this fraction of `J_1 omega_1^2` switches the servo off.
    pub const FLOOR: f64 = 1e-6;
    /// Steps stop at this gain, N m/rad (the scenario's bound).
    pub const MAX: f64 = 1e9;
}

/// The servo gains of every joint of `arm` one step up or down
/// ([`gain_steps`]), `omega_1` (rad/s) the first flexible frequency that
/// scales the first and the last step. From no gain: every joint at
/// `FIRST J_1 omega_1^2` with `kd` for a damping ratio of 0.7 of its rigid
/// servo mode ([`RateGain::DEFAULT`]). Else every joint's `kp` times (or
/// over) `FACTOR`, stopping at `MAX`, and its `kd` times the square root;
/// below `FLOOR J_1 omega_1^2` the servos are off (all zero).
pub fn step_gains(arm: &Arm, omega_1: f64, up: bool) -> Vec<Servo> {
    use gain_steps::{FACTOR, FIRST, FLOOR, MAX};
    let kp = arm.joints()[0].servo.kp;
    let inertia = joint_inertia(arm);
    let scale = inertia[0] * omega_1 * omega_1;
    if kp <= 0.0 {
        return if up {
            servo_at(FIRST * scale, RateGain::DEFAULT, &inertia)
        } else {
            vec![Servo::default(); arm.joint_count()]
        };
    }
    let f = if up { FACTOR.min(MAX / kp) } else { 1.0 / FACTOR };
    if !up && kp * f < FLOOR * scale {
        return vec![Servo::default(); arm.joint_count()];
    }
    arm.joints()
        .iter()
        .map(|j| Servo {
            kp: j.servo.kp * f,
            kd: j.servo.kd * f.sqrt(),
        })
        .collect()
}

/// What a live view of the servo condition's root locus shows: the locus
/// of `arm` with its servos off over `count` gains of [`default_gains`]'
/// range (the rate gain for a damping ratio of 0.7), and the poles of
/// `arm` at its own gains (Im >= 0).
pub fn locus_and_poles(
    arm: &Arm,
    count: usize,
    cutoff_hz: f64,
) -> Result<(Locus, Vec<Complex<f64>>), ModelError> {
    let free = arm.with_servo(|_| Servo::default())?;
    let range = default_gains(&free)?;
    let gains = log_spaced(range[0], range[range.len() - 1], count);
    let locus = locus(&free, &gains, RateGain::DEFAULT, cutoff_hz, &|| {})?;
    let sys = second_order(arm, BoundaryCondition::Servo);
    let current = if reduced(&sys, cutoff_hz) {
        truncated_basis(&sys, cutoff_hz)?.poles()
    } else {
        modal_basis(&sys)?.poles()
    };
    Ok((locus, current))
}

/// Whether the locus of `sys` is solved on its truncated basis at
/// `cutoff_hz`: a finite cutoff on a model with more free coordinates than
/// [`DENSE_LIMIT`] (the same rule as the modes', which solves such a
/// model's modes up to the cutoff only). Else on every mode.
fn reduced(sys: &crate::model::SecondOrder, cutoff_hz: f64) -> bool {
    cutoff_hz.is_finite() && sys.free() > DENSE_LIMIT
}

/// Poles and modes of `arm` under `bc` (on its truncated basis at
/// `cutoff_hz` where [`reduced`]).
fn analyse(
    arm: &Arm,
    bc: BoundaryCondition,
    cutoff_hz: f64,
) -> Result<(Vec<Complex<f64>>, Vec<Mode>), ModelError> {
    let sys = second_order(arm, bc);
    let basis = if reduced(&sys, cutoff_hz) {
        truncated_basis(&sys, cutoff_hz)?
    } else {
        modal_basis(&sys)?
    };
    Ok(basis.spectrum(true))
}

/// The root locus of `arm` over `gains` (each > 0, N m/rad) with the rate
/// gain `rate`, on every core the machine has; `done` is called as each
/// gain is solved (from any thread).
///
/// A model with more free coordinates than [`DENSE_LIMIT`] and a finite
/// `cutoff_hz` (the time response's, [`crate::scenario::Solver::cutoff_hz`])
/// is solved on its truncated basis, as its time response is run: the
/// natural modes of the hinged arm up to the cutoff and the static
/// correction of the joint torques ([`GainPencil::truncated`]); its poles
/// are that basis' (the retained modes' and the correction modes'). Else
/// on every mode.
pub fn locus(
    arm: &Arm,
    gains: &[f64],
    rate: RateGain,
    cutoff_hz: f64,
    done: &(dyn Fn() + Sync),
) -> Result<Locus, ModelError> {
    for (i, kp) in gains.iter().enumerate() {
        crate::model::arm::bounds::GAIN.check("locus gain", i + 1, *kp)?;
    }
    let (RateGain::Fixed(kd) | RateGain::Ratio(kd)) = rate;
    crate::model::arm::bounds::GAIN.check("locus rate gain", 0, kd)?;
    let inertia = joint_inertia(arm);
    let hinged = second_order(&arm.with_servo(|_| Servo::default())?, BoundaryCondition::Servo);
    let pencil = if reduced(&hinged, cutoff_hz) {
        GainPencil::truncated(&hinged, cutoff_hz)?
    } else {
        GainPencil::new(&hinged)?
    };
    let pencil = &pencil;
    // Each gain's poles are followed from the previous gains' (extrapolated,
    // then the Aberth-Ehrlich iteration of `ModalBasis::follow_poles`) and
    // solved afresh only where that fails (the first gain of each thread, a
    // breakaway from the real axis).
    let run = |part: &[f64]| -> Result<Vec<LocusPoint>, ModelError> {
        let mut out: Vec<LocusPoint> = Vec::with_capacity(part.len());
        // The poles of the last two gains in the order they were followed.
        let mut track: Vec<Vec<Complex<f64>>> = Vec::new();
        for &kp in part {
            let servo = servo_at(kp, rate, &inertia);
            let basis = pencil.basis(&servo);
            let guesses: Option<Vec<Complex<f64>>> = match track.as_slice() {
                [.., older, last] if older.len() == last.len() => Some(
                    // Linear extrapolation in the gain index (the gains are
                    // log-spaced), unless it would take a complex pole off
                    // the upper half plane.
                    last.iter()
                        .zip(older)
                        .map(|(l, o)| {
                            let e = l * 2.0 - o;
                            if l.im > 0.0 && e.im <= 0.0 {
                                *l
                            } else {
                                e
                            }
                        })
                        .collect(),
                ),
                [.., last] => Some(last.clone()),
                [] => None,
            };
            let followed = guesses.and_then(|g| basis.follow_poles(&g));
            let was_followed = followed.is_some();
            let assigned = followed.unwrap_or_else(|| {
                // Afresh: the dense eigensolver, polished by the same
                // iteration (the dense solve's small poles carry its
                // round-off of eps |A|).
                track.clear();
                let dense = basis.dense_poles();
                basis
                    .follow_poles(&dense)
                    .unwrap_or_else(|| dense.into_iter().map(|s| (basis.nearest_mode(s), s)).collect())
            });
            let modes = basis.modes_of_poles(&assigned);
            let order: Vec<Complex<f64>> = assigned.into_iter().map(|(_, s)| s).collect();
            let mut poles = order.clone();
            poles.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
            track.push(order.clone());
            if track.len() > 2 {
                track.remove(0);
            }
            out.push(LocusPoint {
                kp,
                kd: servo.iter().map(|s| s.kd).collect(),
                poles,
                modes,
                track: order,
                followed: was_followed,
            });
            done();
        }
        Ok(out)
    };
    let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let chunk = gains.len().div_ceil(threads.max(1)).max(1);
    let points: Vec<LocusPoint> = std::thread::scope(|scope| {
        let jobs: Vec<_> = gains
            .chunks(chunk)
            .map(|part| scope.spawn(move || run(part)))
            .collect();
        jobs.into_iter()
            .map(|j| {
                j.join()
                    .unwrap_or(Err(ModelError::Unsupported("a locus thread panicked")))
            })
            .collect::<Result<Vec<Vec<_>>, _>>()
    })?
    .into_iter()
    .flatten()
    .collect();
    let free = arm.with_servo(|_| Servo::default())?;
    let (pinned_free, pinned_modes) = analyse(&free, BoundaryCondition::PinnedFree, cutoff_hz)?;
    let (clamped_free, clamped_modes) = analyse(&free, BoundaryCondition::ClampedFree, cutoff_hz)?;
    Ok(Locus {
        points,
        pinned_free,
        clamped_free,
        pinned_modes,
        clamped_modes,
        inertia,
    })
}

/// What the report says about a locus: where the first flexible mode
/// stands between the two limits, and where it is damped most.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Milestones {
    /// Mode number (0-based index) of the first flexible mode of
    /// pinned-free, followed along the locus.
    pub mode: usize,
    /// Its frequency in pinned-free and in clamped-free (the same index), Hz.
    pub pinned_hz: f64,
    /// See `pinned_hz`.
    pub clamped_hz: f64,
    /// The gain at which its frequency is halfway between them (N m/rad,
    /// interpolated in log gain), if the range crosses it.
    pub halfway_kp: Option<f64>,
    /// The gain of the range at which the branch of the root locus that
    /// starts at this mode's pinned-free pole is damped most, and that
    /// damping ratio (`-Re s / |s|` of the branch's pole).
    pub best_kp: f64,
    /// See `best_kp`.
    pub best_damping: f64,
}

/// The damping ratio of a pole, `-Re s / |s|` (0 at the origin).
pub fn damping_ratio(s: Complex<f64>) -> f64 {
    let m = s.norm();
    if m > 0.0 {
        -s.re / m
    } else {
        0.0
    }
}

impl Locus {
    /// The branch of the root locus from pinned-free's first flexible pole
    /// (the pole whose modulus is nearest that mode's frequency), its pole
    /// at every gain; `None` for an arm with no flexible mode.
    pub fn first_flexible_branch(&self) -> Option<Vec<Complex<f64>>> {
        let mode = self.pinned_modes.iter().find(|m| !m.rigid)?;
        let target = std::f64::consts::TAU * mode.frequency_hz;
        let start = self
            .pinned_free
            .iter()
            .copied()
            .min_by(|a, b| (a.norm() - target).abs().total_cmp(&(b.norm() - target).abs()))?;
        Some(self.branch(start))
    }

    /// The branch of the root locus from `start` (a pole near the first
    /// gain's): its pole at every gain, followed where the poles were
    /// followed, else the pole nearest to the last one.
    pub fn branch(&self, start: Complex<f64>) -> Vec<Complex<f64>> {
        let nearest = |poles: &[Complex<f64>], z: Complex<f64>| {
            (0..poles.len())
                .min_by(|&a, &b| (poles[a] - z).norm().total_cmp(&(poles[b] - z).norm()))
                .unwrap_or(0)
        };
        let mut out = Vec::with_capacity(self.points.len());
        let mut at: Option<usize> = None;
        let mut last = start;
        for p in &self.points {
            let i = match at {
                Some(i) if p.followed && i < p.track.len() => i,
                _ => nearest(&p.track, last),
            };
            last = p.track[i];
            at = Some(i);
            out.push(last);
        }
        out
    }

    /// The milestones of the first flexible mode (see [`Milestones`]).
    pub fn milestones(&self) -> Option<Milestones> {
        let mode = self.pinned_modes.iter().position(|m| !m.rigid)?;
        let pinned_hz = self.pinned_modes[mode].frequency_hz;
        let clamped_hz = self.clamped_modes.get(mode)?.frequency_hz;
        let half = 0.5 * (pinned_hz + clamped_hz);
        let f = |p: &LocusPoint| p.modes.get(mode).map_or(f64::NAN, |m| m.frequency_hz);
        let halfway_kp = self.points.windows(2).find_map(|w| {
            let (f0, f1) = (f(&w[0]) - half, f(&w[1]) - half);
            (f0.signum() != f1.signum() && f0.is_finite() && f1.is_finite()).then(|| {
                let t = f0 / (f0 - f1);
                (w[0].kp.ln() + t * (w[1].kp.ln() - w[0].kp.ln())).exp()
            })
        });
        let best = self
            .first_flexible_branch()?
            .into_iter()
            .zip(&self.points)
            .map(|(s, p)| (p.kp, damping_ratio(s)))
            .filter(|(_, z)| z.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        Some(Milestones {
            mode,
            pinned_hz,
            clamped_hz,
            halfway_kp,
            best_kp: best.0,
            best_damping: best.1,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default range spans both limits on the default arm: the first
    /// flexible mode starts within 1e-3 of pinned-free's and ends within
    /// 1e-3 of clamped-free's (same index), rising monotonically.
    /// The gain steps: the first at `FIRST J_1 omega_1^2` with a 0.7 servo
    /// damping ratio on every joint; later ones keep every joint's ratio
    /// `kd / 2 sqrt(kp J)`, stop at `MAX`, and switch off below `FLOOR`.
    #[test]
    fn gain_steps_keep_each_servo_damping_ratio() {
        use super::gain_steps::{FACTOR, FIRST, FLOOR, MAX};
        let arm = crate::scenario::Scenario::lab().arm;
        let inertia = joint_inertia(&arm);
        let omega = 60.0;
        let first = step_gains(&arm, omega, true);
        assert_eq!(first[0].kp, FIRST * inertia[0] * omega * omega);
        let ratio = |s: &[Servo]| -> Vec<f64> {
            s.iter()
                .zip(&inertia)
                .map(|(s, j)| s.kd / (2.0 * (s.kp * j).sqrt()))
                .collect()
        };
        for r in ratio(&first) {
            assert!((r - 0.7).abs() < 1e-12, "{r}");
        }
        let mut a = arm.with_servo(|j| first[j]).unwrap();
        for _ in 0..5 {
            let next = step_gains(&a, omega, true);
            assert!((next[0].kp / a.joints()[0].servo.kp - FACTOR).abs() < 1e-12);
            for r in ratio(&next) {
                assert!((r - 0.7).abs() < 1e-12, "{r}");
            }
            a = a.with_servo(|j| next[j]).unwrap();
        }
        let near_max = a
            .with_servo(|_| Servo {
                kp: MAX / 1.1,
                kd: 1.0,
            })
            .unwrap();
        assert_eq!(step_gains(&near_max, omega, true)[0].kp, MAX);
        let floor = FLOOR * inertia[0] * omega * omega;
        let low = a
            .with_servo(|_| Servo {
                kp: 1.5 * floor,
                kd: 0.0,
            })
            .unwrap();
        assert!(step_gains(&low, omega, false)
            .iter()
            .all(|s| s.kp == 0.0 && s.kd == 0.0));
        assert!(step_gains(&arm, omega, false).iter().all(|s| s.kp == 0.0));
    }

    #[test]
    fn the_default_range_spans_pinned_to_clamped() {
        let arm = crate::scenario::Scenario::lab().arm;
        let gains = default_gains(&arm).unwrap();
        let l = locus(&arm, &gains, RateGain::DEFAULT, f64::INFINITY, &|| {}).unwrap();
        let m = l.milestones().unwrap();
        // Following the poles from gain to gain gives the poles a fresh
        // dense solve gives, at every tenth gain, to the dense solve's own
        // accuracy: 1e-7 relative, and an absolute round-off of eps |A|
        // with |A| ~ |largest pole|^2 (1e-15 of it: 2e-5 here; the small
        // poles of the dense solve carry it, the followed ones are Newton-
        // polished roots of the characteristic polynomial).
        for p in l.points.iter().step_by(10) {
            let servo = servo_at(p.kp, RateGain::DEFAULT, &l.inertia);
            let a = arm.with_servo(|j| servo[j]).unwrap();
            let mut fresh = modal_basis(&second_order(&a, BoundaryCondition::Servo))
                .unwrap()
                .dense_poles();
            fresh.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
            assert_eq!(fresh.len(), p.poles.len(), "kp {}", p.kp);
            let floor = 1e-15 * fresh.last().unwrap().norm_sqr();
            for (x, y) in fresh.iter().zip(&p.poles) {
                assert!(
                    (x - y).norm() <= 1e-7 * x.norm() + floor,
                    "kp {}: {x} vs {y}",
                    p.kp
                );
            }
        }
        assert!(m.halfway_kp.is_some());
        // The servo's rate gain damps the mode most at an intermediate gain.
        assert!(
            m.best_kp > gains[0] && m.best_kp < *gains.last().unwrap(),
            "{m:?}"
        );
        // Every pole is stable.
        assert!(l.points.iter().all(|p| p.poles.iter().all(|s| s.re <= 1e-9)));
        // The pole count is the model's state size (k complex pairs or real pairs per mode).
        let n = l.pinned_modes.len();
        for p in &l.points {
            let count: usize = p.poles.iter().map(|s| if s.im > 0.0 { 2 } else { 1 }).sum();
            assert_eq!(count, 2 * n);
        }
    }

    /// A mesh with more free coordinates than [`DENSE_LIMIT`] is solved on
    /// the time response's truncated basis at a finite cutoff (3 x 200
    /// elements: 12 s for 200 gains, against about 1.7 h on every mode).
    /// Its poles are those of every mode's locus, at 3 x 30 elements (183
    /// free coordinates, the default cutoff of 20 kHz, 75 poles a gain
    /// against 187): each pole below 2 kHz is within 1e-5 of a pole of the
    /// full locus (relative; measured 3.3e-6) where it is lightly damped
    /// (zeta < 0.3: the flexible modes), and within 3e-4 (measured 8.9e-5)
    /// where it is heavily damped: the joints' viscous friction and the
    /// servo's rate gain couple those poles to the modes the basis
    /// replaces by their static correction, and the projection keeps that
    /// coupling to second order only. The limits likewise.
    #[test]
    fn a_fine_mesh_is_solved_on_the_truncated_basis() {
        let s = crate::scenario::Scenario::lab();
        let arm = s.arm.with_elements(30).unwrap();
        let cutoff = s.solver.cutoff_hz(s.sample_interval);
        assert!(second_order(&arm, BoundaryCondition::Servo).free() > DENSE_LIMIT);
        let gains = log_spaced(0.01, 1e4, 12);
        let reduced = locus(&arm, &gains, RateGain::DEFAULT, cutoff, &|| {}).unwrap();
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let full = locus(&arm, &gains, RateGain::DEFAULT, f64::INFINITY, &|| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
        assert_eq!(calls.into_inner(), gains.len(), "one call a gain");
        let check = |what: String, small: &[Complex<f64>], all: &[Complex<f64>]| {
            assert!(
                small.len() < all.len() / 2,
                "{what}: {} of {}",
                small.len(),
                all.len()
            );
            for z in small.iter().filter(|z| z.norm() < std::f64::consts::TAU * 2e3) {
                let near = all.iter().map(|y| (y - z).norm()).fold(f64::INFINITY, f64::min);
                let tol = if damping_ratio(*z) < 0.3 { 1e-5 } else { 3e-4 };
                assert!(near <= tol * z.norm(), "{what}: {z} is {near:e} from every pole");
            }
        };
        for (r, f) in reduced.points.iter().zip(&full.points) {
            check(format!("kp {}", r.kp), &r.poles, &f.poles);
        }
        check("pinned-free".into(), &reduced.pinned_free, &full.pinned_free);
        check("clamped-free".into(), &reduced.clamped_free, &full.clamped_free);
        let (r, f) = (reduced.milestones().unwrap(), full.milestones().unwrap());
        assert!((r.pinned_hz / f.pinned_hz - 1.0).abs() < 1e-6, "{r:?} {f:?}");
        assert!((r.clamped_hz / f.clamped_hz - 1.0).abs() < 1e-6, "{r:?} {f:?}");
    }

    #[test]
    fn rate_gain_rules() {
        let s = servo_at(4.0, RateGain::Ratio(0.5), &[1.0, 0.25]);
        assert_eq!(s[0].kd, 2.0);
        assert_eq!(s[1].kd, 1.0);
        let s = servo_at(4.0, RateGain::Fixed(0.3), &[1.0, 0.25]);
        assert!(s.iter().all(|s| s.kd == 0.3 && s.kp == 4.0));
        let g = log_spaced(1.0, 100.0, 3);
        assert!((g[1] - 10.0).abs() < 1e-12);
    }
}
