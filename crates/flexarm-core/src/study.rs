//! Whole scenarios through the model interface: both conditions solved (in
//! parallel), and the mesh-convergence study of the finite element model.

use crate::engine::{self, Engine, ModeShape};
use crate::error::ModelError;
use crate::modal::{modal_basis, Mode};
use crate::model::{second_order, Arm, BoundaryCondition};
use crate::scenario::Scenario;
use crate::sim::Response;

/// One boundary condition solved.
#[derive(Debug, Clone)]
pub struct Solved {
    /// The condition.
    pub bc: BoundaryCondition,
    /// Its modes.
    pub modes: Vec<Mode>,
    /// The whole run, `scenario.samples()` samples from `t = 0`.
    pub response: Response,
    /// First flexible mode shapes (empty for a model without them).
    pub shapes: Vec<ModeShape>,
    /// Whether lengths are in m ([`Engine::si_units`]).
    pub si_units: bool,
    /// What a controller in the loop measured of itself, if there is one.
    pub control: Option<crate::control::closed::Metrics>,
    /// The vibration left after the commanded moves, if there are any.
    pub residual: Option<crate::analysis::Residual>,
    /// The steps of a model integrated step by step (the nonlinear one).
    pub integration: Option<crate::nonlinear::StepCount>,
}

/// Runs `bcs` of `s`, one thread per condition.
pub fn solve(s: &Scenario, bcs: &[BoundaryCondition]) -> Result<Vec<Solved>, ModelError> {
    solve_with(s, bcs, true)
}

/// As [`solve`]; `parallel` runs the conditions on their own threads (off
/// when the caller already runs cases in parallel).
pub fn solve_with(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    parallel: bool,
) -> Result<Vec<Solved>, ModelError> {
    solve_until(s, bcs, parallel, &std::sync::atomic::AtomicBool::new(false))
}

/// Samples run between two looks at a stop flag ([`solve_until`]): a
/// few milliseconds of the default arm, tens at 200 elements per link.
pub const STOP_CHUNK: usize = 4096;

/// As [`solve_with`], looking at `stop` every [`STOP_CHUNK`] samples: once
/// it is set, every condition ends with [`ModelError::Interrupted`]. (The
/// chunks change nothing of the response: an engine continues a run where
/// it stopped, to the bit.)
pub fn solve_until(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    parallel: bool,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<Solved>, ModelError> {
    let one = |bc| {
        let mut e = engine::build(s, bc)?;
        let total = s.samples();
        let mut response = e.new_response(0);
        response.try_reserve(total)?;
        while response.len() < total {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(ModelError::Interrupted);
            }
            e.advance(STOP_CHUNK.min(total - response.len()), &mut response)?;
        }
        let residual = engine::move_end(s, bc)?.map(|end| {
            let mut r = crate::analysis::Residual::new(e.joints(), end);
            r.push(&response);
            r
        });
        Ok(Solved {
            bc,
            modes: e.modes().to_vec(),
            shapes: e.mode_shapes().to_vec(),
            si_units: e.si_units(),
            control: e.control_metrics(),
            integration: e.step_count(),
            residual,
            response,
        })
    };
    per_condition(bcs, parallel, one)
}

/// One boundary condition run to its end a chunk at a time, keeping only
/// what a summary needs: memory that does not grow with the run (the
/// [`Summarizer`](crate::analysis::Summarizer)'s segment, a chunk), where
/// [`Solved`] holds every sample. What `flexarm sweep`, `report` and
/// `run`'s summary.json report.
#[derive(Debug, Clone)]
pub struct Summarised {
    /// The condition.
    pub bc: BoundaryCondition,
    /// Its modes.
    pub modes: Vec<Mode>,
    /// First flexible mode shapes (empty for a model without them).
    pub shapes: Vec<ModeShape>,
    /// Whether lengths are in m ([`Engine::si_units`]).
    pub si_units: bool,
    /// The run's summary so far (every sample taken).
    pub summary: crate::analysis::Summarizer,
    /// Per joint: the RMS of the absolute tip displacement `y` over the
    /// run, m.
    pub rms_y: Vec<f64>,
    /// See [`Solved::control`].
    pub control: Option<crate::control::closed::Metrics>,
    /// See [`Solved::residual`].
    pub residual: Option<crate::analysis::Residual>,
    /// See [`Solved::integration`].
    pub integration: Option<crate::nonlinear::StepCount>,
}

/// Runs `bc` of `s` to the end, [`STOP_CHUNK`] samples at a time, giving
/// each chunk (and the samples before it) to `each`; [`ModelError::Interrupted`]
/// once `stop` is set (looked at between chunks).
pub fn summarise(
    s: &Scenario,
    bc: BoundaryCondition,
    stop: &std::sync::atomic::AtomicBool,
    each: &mut dyn FnMut(&Response, usize),
) -> Result<Summarised, ModelError> {
    use crate::schema::{Derivative, Quantity};
    let mut e = engine::build(s, bc)?;
    let total = s.samples();
    let joints = e.joints();
    let mut summary = crate::analysis::Summarizer::new(joints, total, s.sample_interval);
    let mut residual = engine::move_end(s, bc)?.map(|end| crate::analysis::Residual::new(joints, end));
    let mut squares = vec![0.0; joints];
    let mut chunk = e.new_response(STOP_CHUNK.min(total));
    let mut done = 0;
    while done < total {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(ModelError::Interrupted);
        }
        chunk.clear();
        e.advance(STOP_CHUNK.min(total - done), &mut chunk)?;
        summary.push(&chunk);
        if let Some(r) = &mut residual {
            r.push(&chunk);
        }
        for (j, sum) in squares.iter_mut().enumerate() {
            for v in chunk.signal(j, Quantity::AbsoluteDisplacement, Derivative::Position) {
                *sum += v * v;
            }
        }
        each(&chunk, done);
        done += chunk.len();
    }
    Ok(Summarised {
        bc,
        modes: e.modes().to_vec(),
        shapes: e.mode_shapes().to_vec(),
        si_units: e.si_units(),
        summary,
        rms_y: squares.iter().map(|q| (q / total.max(1) as f64).sqrt()).collect(),
        control: e.control_metrics(),
        residual,
        integration: e.step_count(),
    })
}

/// [`summarise`] of every condition of `bcs` (on their own threads when
/// `parallel`).
pub fn summarise_all(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    parallel: bool,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<Summarised>, ModelError> {
    per_condition(bcs, parallel, |bc| summarise(s, bc, stop, &mut |_, _| {}))
}

/// The engines of `bcs`, built in parallel.
pub fn engines(s: &Scenario, bcs: &[BoundaryCondition]) -> Result<Vec<Box<dyn Engine>>, ModelError> {
    per_condition(bcs, true, |bc| engine::build(s, bc))
}

/// As [`engines`], and ready to run: what an engine prepares on its first
/// [`Engine::advance`] (the discretisation of the linear model) is done
/// here, on the building threads, so that the first step of a dashboard
/// frame does not do it.
pub fn ready_engines(s: &Scenario, bcs: &[BoundaryCondition]) -> Result<Vec<Box<dyn Engine>>, ModelError> {
    per_condition(bcs, true, |bc| {
        let mut e = engine::build(s, bc)?;
        let mut none = e.new_response(0);
        e.advance(0, &mut none)?;
        Ok(e)
    })
}

fn per_condition<T: Send>(
    bcs: &[BoundaryCondition],
    parallel: bool,
    f: impl Fn(BoundaryCondition) -> Result<T, ModelError> + Sync,
) -> Result<Vec<T>, ModelError> {
    if !parallel || bcs.len() < 2 {
        return bcs.iter().map(|&bc| f(bc)).collect();
    }
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = bcs.iter().map(|&bc| scope.spawn(move || f(bc))).collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("solver thread"))
            .collect()
    })
}

/// Elements per link of the convergence study; the reference is the finest
/// mesh of the list times two.
pub const CONVERGENCE_ELEMENTS: [usize; 7] = [1, 2, 3, 4, 6, 8, 16];

/// Relative frequency error of one mode against the mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Convergence {
    /// The condition.
    pub bc: BoundaryCondition,
    /// Flexible mode number, 0 for the first.
    pub mode: usize,
    /// `(elements per link, |f_n / f_ref - 1|)`.
    pub points: Vec<(f64, f64)>,
}

/// Elements per link of the reference mesh of [`convergence`].
pub fn convergence_reference() -> usize {
    2 * CONVERGENCE_ELEMENTS[CONVERGENCE_ELEMENTS.len() - 1]
}

/// First three flexible natural frequencies (rad/s) of `bc` at `n` elements per link.
fn flexible(arm: &Arm, n: usize, bc: BoundaryCondition) -> Result<Vec<f64>, ModelError> {
    let b = modal_basis(&second_order(&arm.with_elements(n)?, bc))?;
    Ok(b.omega[b.rigid..].iter().take(3).copied().collect())
}

/// The convergence of the first three flexible frequencies of both
/// conditions over [`CONVERGENCE_ELEMENTS`] against [`convergence_reference`].
pub fn convergence(arm: &Arm) -> Result<Vec<Convergence>, ModelError> {
    let mut out = Vec::new();
    for bc in BoundaryCondition::BOTH {
        let exact = flexible(arm, convergence_reference(), bc)?;
        let mut per_mode: Vec<Vec<(f64, f64)>> = vec![Vec::new(); exact.len()];
        for n in CONVERGENCE_ELEMENTS {
            let w = flexible(arm, n, bc)?;
            for (k, (a, e)) in w.iter().zip(&exact).enumerate() {
                per_mode[k].push((n as f64, (a / e - 1.0).abs()));
            }
        }
        out.extend(
            per_mode
                .into_iter()
                .enumerate()
                .map(|(mode, points)| Convergence { bc, mode, points }),
        );
    }
    Ok(out)
}
