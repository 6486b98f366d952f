//! Commanded joint trajectories: rest-to-rest moves with smooth profiles.

use crate::error::ModelError;
use crate::sim::Excitation;

/// Shape of a rest-to-rest move, `p(tau)` from 0 to 1 on `tau in [0, 1]`
/// with zero rate at both ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// `tau - sin(2 pi tau) / (2 pi)`: zero rate and acceleration at both ends.
    Cycloidal,
    /// `10 tau^3 - 15 tau^4 + 6 tau^5`: the minimum-jerk polynomial.
    Quintic,
}

/// Accepted names of the move profiles.
pub const PROFILES: [&str; 2] = ["cycloidal", "quintic"];

impl std::fmt::Display for Profile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Profile::Cycloidal => PROFILES[0],
            Profile::Quintic => PROFILES[1],
        })
    }
}

impl Profile {
    /// `(p, dp/dtau, d2p/dtau2)`.
    fn eval(self, tau: f64) -> (f64, f64, f64) {
        let two_pi = 2.0 * std::f64::consts::PI;
        match self {
            Profile::Cycloidal => {
                let (s, c) = (two_pi * tau).sin_cos();
                (tau - s / two_pi, 1.0 - c, two_pi * s)
            }
            Profile::Quintic => {
                let t2 = tau * tau;
                (
                    t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
                    30.0 * t2 * (1.0 - 2.0 * tau + t2),
                    60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
                )
            }
        }
    }
}

/// One commanded move of one joint (0-based), angles in rad, times in s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// Joint, 0-based.
    pub joint: usize,
    /// Commanded angle at the start, rad.
    pub from: f64,
    /// Commanded angle at the end, rad.
    pub to: f64,
    /// Start time, s.
    pub start: f64,
    /// Duration, s (> 0).
    pub duration: f64,
    /// Shape of the move.
    pub profile: Profile,
}

/// A smooth change of a joint's rate by `delta` (rad/s) over `duration`
/// from `start` (cycloidal in the rate): the spin-up of a rotating beam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spin {
    /// Joint, 0-based.
    pub joint: usize,
    /// Change of rate, rad/s.
    pub delta: f64,
    /// Start time, s.
    pub start: f64,
    /// Duration, s.
    pub duration: f64,
}

/// The commanded angle of every joint over time: the initial angle, a
/// constant initial rate, the moves in order, and any spins.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    initial: Vec<f64>,
    rate: Vec<f64>,
    moves: Vec<Vec<Move>>,
    spins: Vec<Spin>,
}

impl Command {
    /// Validates `moves` against `initial` angles (rad) and rates (rad/s):
    /// positive durations, non-negative starts, no overlap per joint, and
    /// each move starting from where the previous one ended. The error names
    /// the move by its position in `moves` (1-based).
    pub fn new(initial: Vec<f64>, rate: Vec<f64>, moves: &[Move]) -> Result<Self, ModelError> {
        let k = initial.len();
        let mut per: Vec<Vec<(usize, Move)>> = vec![Vec::new(); k];
        for (i, m) in moves.iter().enumerate() {
            let index = i + 1;
            if m.joint >= k {
                return Err(ModelError::MoveJoint {
                    index,
                    joint: m.joint + 1,
                    joints: k,
                });
            }
            for (what, v) in [("from", m.from), ("to", m.to)] {
                if !v.is_finite() {
                    return Err(ModelError::Move {
                        index,
                        key: what,
                        value: v,
                        allowed: "a finite angle (rad)",
                    });
                }
            }
            if !(m.start.is_finite() && m.start >= 0.0) {
                return Err(ModelError::Move {
                    index,
                    key: "start",
                    value: m.start,
                    allowed: "a time >= 0 s",
                });
            }
            if !(m.duration.is_finite() && m.duration > 0.0) {
                return Err(ModelError::Move {
                    index,
                    key: "duration",
                    value: m.duration,
                    allowed: "a time > 0 s",
                });
            }
            per[m.joint].push((index, *m));
        }
        for (j, list) in per.iter_mut().enumerate() {
            list.sort_by(|a, b| a.1.start.total_cmp(&b.1.start));
            let mut at = initial[j];
            let mut free_from = 0.0;
            for (index, m) in list.iter() {
                if m.start < free_from - 1e-12 {
                    return Err(ModelError::Move {
                        index: *index,
                        key: "start",
                        value: m.start,
                        allowed: "after the previous move of the same joint has ended",
                    });
                }
                if (m.from - at).abs() > 1e-9 {
                    return Err(ModelError::Move {
                        index: *index,
                        key: "from",
                        value: m.from,
                        allowed: "the joint's commanded angle when the move starts",
                    });
                }
                at = m.to;
                free_from = m.start + m.duration;
            }
        }
        Ok(Command {
            initial,
            rate,
            moves: per
                .into_iter()
                .map(|l| l.into_iter().map(|(_, m)| m).collect())
                .collect(),
            spins: Vec::new(),
        })
    }

    /// Adds a rate change (see [`Spin`]).
    pub fn with_spin(mut self, spin: Spin) -> Result<Self, ModelError> {
        if spin.joint >= self.initial.len() {
            return Err(ModelError::MoveJoint {
                index: 1,
                joint: spin.joint + 1,
                joints: self.initial.len(),
            });
        }
        if !(spin.duration.is_finite() && spin.duration > 0.0 && spin.start >= 0.0 && spin.delta.is_finite())
        {
            return Err(ModelError::Move {
                index: 1,
                key: "duration",
                value: spin.duration,
                allowed: "a spin with start >= 0 s and duration > 0 s",
            });
        }
        self.spins.push(spin);
        Ok(self)
    }

    /// The command of a scenario: the initial pose and rates of an
    /// `initial-state` excitation, else each joint at the `from` of its
    /// first move (or 0), then the moves.
    pub fn for_excitation(
        joints: usize,
        excitation: &Excitation,
        moves: &[Move],
    ) -> Result<Self, ModelError> {
        let (initial, rate) = if let Excitation::InitialState { angles, velocities } = *excitation {
            (angles[..joints].to_vec(), velocities[..joints].to_vec())
        } else {
            let first = |j: usize| {
                moves
                    .iter()
                    .filter(|m| m.joint == j)
                    .min_by(|a, b| a.start.total_cmp(&b.start))
                    .map_or(0.0, |m| m.from)
            };
            ((0..joints).map(first).collect(), vec![0.0; joints])
        };
        for (j, x) in initial.iter().chain(&rate).enumerate() {
            if !x.is_finite() {
                return Err(ModelError::OutOfRange {
                    what: if j < joints {
                        "initial joint angle"
                    } else {
                        "initial joint velocity"
                    },
                    index: j % joints + 1,
                    value: *x,
                    allowed: "a finite number",
                });
            }
        }
        Command::new(initial, rate, moves)
    }

    /// The command with every move convolved with `shaper` (input
    /// shaping): each move becomes one copy per impulse, its increment
    /// scaled by the impulse's amplitude and its start delayed by the
    /// impulse's time. A command is the sum of its moves' increments, so
    /// this is the convolution of the command with the impulses; it ends
    /// later by the shaper's duration.
    #[must_use]
    pub fn shaped(&self, shaper: &crate::control::shaper::Shaper) -> Command {
        let moves = self
            .moves
            .iter()
            .map(|list| {
                let mut out: Vec<Move> = list
                    .iter()
                    .flat_map(|m| {
                        shaper.impulses.iter().map(move |&(t, a)| Move {
                            start: m.start + t,
                            from: 0.0,
                            to: a * (m.to - m.from),
                            ..*m
                        })
                    })
                    .collect();
                out.sort_by(|a, b| a.start.total_cmp(&b.start));
                out
            })
            .collect();
        Command {
            moves,
            ..self.clone()
        }
    }

    /// Joint angles held where they are, no moves.
    pub fn hold(initial: Vec<f64>) -> Self {
        let k = initial.len();
        Command {
            initial,
            rate: vec![0.0; k],
            moves: vec![Vec::new(); k],
            spins: Vec::new(),
        }
    }

    /// Commanded angles at `t = 0`, rad.
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }

    /// Commanded rates at `t = 0`, rad/s.
    pub fn rate(&self) -> &[f64] {
        &self.rate
    }

    /// End of the last move (0 without moves), s.
    pub fn end(&self) -> f64 {
        self.moves
            .iter()
            .flatten()
            .map(|m| m.start + m.duration)
            .fold(0.0, f64::max)
    }

    /// Commanded `(angle, rate, acceleration)` of joint `j` at `t`.
    pub fn eval(&self, j: usize, t: f64) -> (f64, f64, f64) {
        let mut theta = self.initial[j] + self.rate[j] * t;
        let (mut rate, mut acc) = (self.rate[j], 0.0);
        for m in &self.moves[j] {
            if t <= m.start {
                break;
            }
            let delta = m.to - m.from;
            if t >= m.start + m.duration {
                theta += delta;
                continue;
            }
            let (p, dp, ddp) = m.profile.eval((t - m.start) / m.duration);
            theta += delta * p;
            rate += delta * dp / m.duration;
            acc += delta * ddp / (m.duration * m.duration);
        }
        for s in self.spins.iter().filter(|s| s.joint == j && t > s.start) {
            // Rate delta * p(tau), p cycloidal; angle its integral.
            let tau = ((t - s.start) / s.duration).min(1.0);
            let (p, dp, _) = Profile::Cycloidal.eval(tau);
            let two_pi = 2.0 * std::f64::consts::PI;
            let integral = tau * tau / 2.0 + ((two_pi * tau).cos() - 1.0) / (two_pi * two_pi);
            let after = (t - s.start - s.duration).max(0.0);
            theta += s.delta * (s.duration * integral + after);
            rate += s.delta * p;
            if tau < 1.0 {
                acc += s.delta * dp / s.duration;
            }
        }
        (theta, rate, acc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The profiles' rates and accelerations are the derivatives of their
    /// positions (central differences, h = 1e-5: error O(h^2) ~ 1e-9).
    #[test]
    fn profile_derivatives_are_consistent() {
        for p in [Profile::Cycloidal, Profile::Quintic] {
            assert_eq!(p.eval(0.0).0, 0.0);
            assert!((p.eval(1.0).0 - 1.0).abs() < 1e-15);
            assert!(p.eval(0.0).1.abs() < 1e-15 && p.eval(1.0).1.abs() < 1e-12);
            let h = 1e-5;
            for tau in [0.1, 0.37, 0.5, 0.81] {
                let d = (p.eval(tau + h).0 - p.eval(tau - h).0) / (2.0 * h);
                let dd = (p.eval(tau + h).1 - p.eval(tau - h).1) / (2.0 * h);
                assert!((d - p.eval(tau).1).abs() < 1e-8, "{p:?} rate at {tau}");
                assert!((dd - p.eval(tau).2).abs() < 1e-6, "{p:?} acceleration at {tau}");
            }
        }
    }

    #[test]
    fn moves_chain_and_hold() {
        let mv = |from, to, start| Move {
            joint: 0,
            from,
            to,
            start,
            duration: 1.0,
            profile: Profile::Cycloidal,
        };
        let c = Command::new(vec![0.2], vec![0.0], &[mv(0.2, 1.2, 1.0), mv(1.2, 0.0, 3.0)]).unwrap();
        assert_eq!(c.eval(0, 0.5), (0.2, 0.0, 0.0));
        assert!((c.eval(0, 1.5).0 - 0.7).abs() < 1e-12);
        assert!((c.eval(0, 2.5).0 - 1.2).abs() < 1e-12);
        assert!((c.eval(0, 9.0).0 - 0.0).abs() < 1e-12);
        assert_eq!(c.end(), 4.0);
        let bad_from = Command::new(vec![0.0], vec![0.0], &[mv(0.5, 1.0, 0.0)]);
        assert!(matches!(
            bad_from,
            Err(ModelError::Move {
                key: "from",
                index: 1,
                ..
            })
        ));
        let overlap = Command::new(vec![0.0], vec![0.0], &[mv(0.0, 1.0, 0.0), mv(1.0, 2.0, 0.5)]);
        assert!(matches!(
            overlap,
            Err(ModelError::Move {
                key: "start",
                index: 2,
                ..
            })
        ));
        let zero = Command::new(
            vec![0.0],
            vec![0.0],
            &[Move {
                duration: 0.0,
                ..mv(0.0, 1.0, 0.0)
            }],
        );
        assert!(matches!(zero, Err(ModelError::Move { key: "duration", .. })));
    }
}
