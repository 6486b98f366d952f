//! The conditions of a streamed `run`, computed and written by a few
//! worker threads.
//!
//! Each condition is a pipeline: its engine computes the samples a chunk
//! at a time (each chunk from the state the last one left), and its files
//! take the chunks in order. At most [`CHUNKS_IN_FLIGHT`] chunks of a
//! condition are alive (being computed, waiting, being written), so memory
//! stays bounded whatever the run's duration.
//!
//! The workers are as many as the cores, at most two per condition. Each
//! owns the files of some conditions, opened on its thread (the NPY writer
//! cannot change threads), and computes for any condition whose engine is
//! free: a worker computes when it can, taking the condition with the most
//! samples left to compute, and writes its own conditions' chunks
//! otherwise. So no core waits while there is work: with a computing and a
//! writing thread per condition, four threads on two cores, the kernel
//! left one core idle for milliseconds while two threads queued on the
//! other (`perf sched`: 1.43 of 2 cores used).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex, MutexGuard};

use super::{study, AppError, DataFormat, RunFiles};
use crate::analysis::{JointSummary, Summarizer};
use crate::config::Scenario;
use crate::engine::Engine;
use crate::model::BoundaryCondition;
use crate::sim::Response;

/// Samples computed and written at a time.
pub(super) const STREAM_CHUNK: usize = 512;

/// Chunks of a condition alive at once (computed, waiting, being written),
/// so that neither its computation nor its writing waits for the other to
/// finish a chunk: about 0.55 MB a condition on the default scenario,
/// whatever the run's duration. (Six chunks of 1024 were no faster,
/// interleaved over 100 runs, and took 3700 page faults a run against
/// 3200.)
pub(super) const CHUNKS_IN_FLIGHT: usize = 3;

/// One condition of a streamed run: its staged files, summary and traces.
pub(super) struct Streamed {
    pub files: Vec<(tempfile::TempPath, PathBuf)>,
    pub joints: Vec<JointSummary>,
    pub traces: study::Traces,
    pub integration: Option<crate::nonlinear::StepCount>,
    pub control: Option<crate::control::closed::Metrics>,
    pub residual: Option<crate::analysis::Residual>,
}

/// Runs every condition of `bcs` over the scenario, writing the files of
/// `formats` in `dir` as the chunks come; the results in the order of
/// `bcs`. The first error stops every worker (the staged files are then
/// removed as they drop).
pub(super) fn run(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    dir: &Path,
    formats: &[DataFormat],
    progress: &super::progress::Progress,
) -> Result<Vec<Streamed>, AppError> {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let workers = cores.min(2 * bcs.len()).max(1);
    let pool = Pool {
        state: Mutex::new(State {
            conditions: bcs.iter().map(|_| Condition::default()).collect(),
            error: None,
            waiting: 0,
            panicked: false,
        }),
        changed: Condvar::new(),
        total: s.samples(),
        workers,
    };
    let job = Job {
        s,
        bcs,
        dir,
        formats,
        progress,
    };
    std::thread::scope(|scope| {
        // This thread is one of the workers: it is on a core already.
        for w in 1..workers {
            let (pool, job) = (&pool, &job);
            scope.spawn(move || pool.work(w, job));
        }
        pool.work(0, &job);
    });
    let state = pool
        .state
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(e) = state.error {
        return Err(e);
    }
    state
        .conditions
        .into_iter()
        .map(|c| match (c.finished, c.files) {
            (Some(f), Some(files)) => Ok(Streamed {
                files,
                joints: f.joints,
                traces: f.traces,
                integration: f.integration,
                control: f.control,
                residual: f.residual,
            }),
            _ => unreachable!("every condition ends written or with an error"),
        })
        .collect()
}

/// What the workers are asked to do.
struct Job<'a> {
    s: &'a Scenario,
    bcs: &'a [BoundaryCondition],
    dir: &'a Path,
    formats: &'a [DataFormat],
    /// Counts the samples computed.
    progress: &'a super::progress::Progress,
}

struct Pool {
    state: Mutex<State>,
    /// Signalled whenever a task ends.
    changed: Condvar,
    /// Samples of each condition.
    total: usize,
    workers: usize,
}

struct State {
    conditions: Vec<Condition>,
    /// The first error; every worker stops on it.
    error: Option<AppError>,
    /// Workers waiting for a task.
    waiting: usize,
    /// A worker panicked: every other stops.
    panicked: bool,
}

/// A condition's engine and what follows its samples; held by the worker
/// computing it.
struct Computing {
    engine: Box<dyn Engine>,
    summary: Summarizer,
    traces: study::Traces,
    residual: Option<crate::analysis::Residual>,
}

/// What a condition has left once its samples are all computed.
struct Finished {
    joints: Vec<JointSummary>,
    traces: study::Traces,
    integration: Option<crate::nonlinear::StepCount>,
    control: Option<crate::control::closed::Metrics>,
    residual: Option<crate::analysis::Residual>,
}

#[derive(Default)]
struct Condition {
    /// The engine, when built and no worker is computing.
    idle: Option<Computing>,
    /// Samples computed.
    computed: usize,
    /// Chunks made so far (at most [`CHUNKS_IN_FLIGHT`]) and those free
    /// to be filled again.
    made: usize,
    free: Vec<Response>,
    /// Computed chunks waiting for the files, oldest first.
    ready: VecDeque<Response>,
    /// The worker that computed the last chunk (kept on it when it can).
    last: Option<usize>,
    /// Computed to the end, the summary not yet made.
    computed_all: Option<Computing>,
    finished: Option<Finished>,
    /// The staged files, once closed.
    files: Option<Vec<(tempfile::TempPath, PathBuf)>>,
}

enum Task {
    /// Condition, its engine, the chunk to fill, the samples computed so far.
    Compute(usize, Computing, Response, usize),
    /// The summary's spectra of a condition computed to the end.
    Summarise(usize, Computing),
    Write(usize, Response),
    Close(usize),
}

impl Pool {
    fn lock(&self) -> MutexGuard<'_, State> {
        // Poisoned only by a worker's panic, which the scope passes on.
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Records `e` unless an error is already recorded, and wakes every
    /// worker to stop.
    fn fail(&self, e: AppError) {
        self.lock().error.get_or_insert(e);
        self.changed.notify_all();
    }

    /// One worker: builds its own conditions and opens their files, then
    /// takes tasks until every condition is written or one has failed.
    fn work(&self, w: usize, job: &Job) {
        /// Should the worker panic, the others stop rather than wait for
        /// it for ever (the scope then passes the panic on).
        struct Stop<'a>(&'a Pool);
        impl Drop for Stop<'_> {
            fn drop(&mut self) {
                if std::thread::panicking() {
                    self.0.lock().panicked = true;
                    self.0.changed.notify_all();
                }
            }
        }
        let _stop = Stop(self);
        let mut files: Vec<(usize, RunFiles)> = Vec::new();
        // Worker `w` owns conditions `w`, `w + workers`, ...
        for i in (w..job.bcs.len()).step_by(self.workers) {
            let built = crate::engine::build(job.s, job.bcs[i])
                .and_then(|engine| Ok((crate::engine::move_end(job.s, job.bcs[i])?, engine)))
                .map_err(AppError::from)
                .and_then(|(end, engine)| {
                    let like = engine.new_response(0);
                    let f = RunFiles::open(job.dir, engine.bc(), job.formats, &like, self.total)?;
                    Ok((end, engine, f))
                });
            let (end, engine, f) = match built {
                Ok(b) => b,
                Err(e) => return self.fail(e),
            };
            files.push((i, f));
            let computing = Computing {
                residual: end.map(|t| crate::analysis::Residual::new(engine.joints(), t)),
                summary: Summarizer::new(engine.joints(), self.total, job.s.sample_interval),
                traces: study::Traces::new(engine.as_ref(), self.total),
                engine,
            };
            let mut state = self.lock();
            let c = &mut state.conditions[i];
            if self.total == 0 {
                c.finished = Some(finish(computing));
            } else {
                c.idle = Some(computing);
            }
            drop(state);
            self.changed.notify_all();
        }
        loop {
            let Some(task) = self.next_task(w, &files) else {
                return;
            };
            let outcome = match task {
                Task::Compute(i, computing, chunk, done) => {
                    let outcome = self.compute(i, computing, chunk, done);
                    job.progress.inc(STREAM_CHUNK.min(self.total - done) as u64);
                    outcome
                }
                Task::Summarise(i, computing) => {
                    let finished = finish(computing);
                    self.lock().conditions[i].finished = Some(finished);
                    Ok(())
                }
                Task::Write(i, chunk) => {
                    let f = &mut files.iter_mut().find(|(j, _)| *j == i).expect("owned").1;
                    f.push(&chunk).map(|()| {
                        self.lock().conditions[i].free.push(chunk);
                    })
                }
                Task::Close(i) => {
                    let at = files.iter().position(|(j, _)| *j == i).expect("owned");
                    let (_, f) = files.swap_remove(at);
                    f.close().map(|staged| {
                        self.lock().conditions[i].files = Some(staged);
                    })
                }
            };
            match outcome {
                Ok(()) => self.changed.notify_all(),
                Err(e) => return self.fail(e),
            }
        }
    }

    /// Waits for a task for worker `w` (`None`: all done, or stopped on an
    /// error). Computing comes first, as the longer chain (pinned-free's
    /// dense propagation; the chunks in flight bound how far it runs ahead
    /// of the files), except where another worker could take it: while one
    /// waits, this one writes its files, which only it can; a finished
    /// condition's spectra go to whichever worker comes first.
    fn next_task(&self, w: usize, files: &[(usize, RunFiles)]) -> Option<Task> {
        let mut state = self.lock();
        loop {
            if state.error.is_some() || state.panicked {
                return None;
            }
            let total = self.total;
            // Only this worker can write its files: while another waits
            // for work, write and leave the computing to that one.
            let ready = files
                .iter()
                .map(|(i, _)| *i)
                .find(|i| !state.conditions[*i].ready.is_empty());
            if let (Some(i), true) = (ready, state.waiting > 0) {
                let chunk = state.conditions[i].ready.pop_front().expect("ready");
                return Some(Task::Write(i, chunk));
            }
            // Any worker: the spectra of a condition computed to the end,
            // while its owner writes the last chunks.
            if let Some(i) = state.conditions.iter().position(|c| c.computed_all.is_some()) {
                let computing = state.conditions[i].computed_all.take().expect("found");
                return Some(Task::Summarise(i, computing));
            }
            let computable =
                |c: &Condition| c.idle.is_some() && (!c.free.is_empty() || c.made < CHUNKS_IN_FLIGHT);
            let pick = state
                .conditions
                .iter()
                .enumerate()
                .filter(|(_, c)| computable(c))
                .max_by_key(|(i, c)| (total - c.computed, c.last == Some(w), std::cmp::Reverse(*i)))
                .map(|(i, _)| i);
            if let Some(i) = pick {
                let c = &mut state.conditions[i];
                let computing = c.idle.take().expect("computable");
                let chunk = c.free.pop().unwrap_or_else(|| {
                    c.made += 1;
                    computing.engine.new_response(STREAM_CHUNK.min(total))
                });
                c.last = Some(w);
                return Some(Task::Compute(i, computing, chunk, c.computed));
            }
            if let Some(i) = ready {
                let chunk = state.conditions[i].ready.pop_front().expect("ready");
                return Some(Task::Write(i, chunk));
            }
            for (i, _) in files {
                let c = &state.conditions[*i];
                if c.computed == total && c.made == c.free.len() && c.files.is_none() {
                    return Some(Task::Close(*i));
                }
            }
            if state
                .conditions
                .iter()
                .all(|c| c.files.is_some() && c.finished.is_some())
            {
                return None;
            }
            state.waiting += 1;
            state = self
                .changed
                .wait(state)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            state.waiting -= 1;
        }
    }

    /// Computes the next chunk of condition `i`, `done` samples computed,
    /// into `chunk`.
    fn compute(&self, i: usize, mut c: Computing, mut chunk: Response, done: usize) -> Result<(), AppError> {
        chunk.clear();
        c.engine
            .advance(STREAM_CHUNK.min(self.total - done), &mut chunk)?;
        c.summary.push(&chunk);
        c.traces.push(&chunk, done);
        if let Some(r) = &mut c.residual {
            r.push(&chunk);
        }
        let mut state = self.lock();
        let cond = &mut state.conditions[i];
        cond.computed = done + chunk.len();
        cond.ready.push_back(chunk);
        if cond.computed == self.total {
            cond.computed_all = Some(c);
        } else {
            cond.idle = Some(c);
        }
        Ok(())
    }
}

/// The summary of a condition whose samples are all computed.
fn finish(mut c: Computing) -> Finished {
    c.traces.set_spectrum(c.summary.y_spectrum(0));
    Finished {
        joints: c.summary.finish(),
        traces: c.traces,
        integration: c.engine.step_count(),
        control: c.engine.control_metrics(),
        residual: c.residual,
    }
}
