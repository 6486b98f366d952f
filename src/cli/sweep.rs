//! `flexarm sweep`: the cartesian product of `--vary` values, run in
//! parallel (rayon, all cores), one CSV row per case.
//!
//! Progress: a bar (indicatif) when stderr is a terminal, a plain line per
//! tenth of the cases otherwise, nothing with `--quiet`. A case that fails
//! (bad value, diverged run) is reported in its row's `error` column and the
//! sweep goes on. The file is written to a temporary name and renamed when
//! every case is done; SIGINT stops the sweep and leaves no file.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use rayon::prelude::*;

use super::AppError;
use crate::export::{self, Batch};
use crate::model::BoundaryCondition;
pub use flexarm_setup::sweep::*;

/// A sweep: `--vary` over the scenario of `config` and `base_set`, the
/// cases of `shard` (all without), of the conditions `bcs`, into `out`.
pub fn run(
    config: &Option<PathBuf>,
    base_set: &[String],
    vary_args: &[String],
    out: &Path,
    force: bool,
    quiet: bool,
    shard: Option<(usize, usize)>,
    bcs: Vec<BoundaryCondition>,
) -> Result<(), AppError> {
    let (text, source) = crate::config::read_scenario(config.as_deref())?;
    let plan = Plan::new(&text, &source, base_set, vary_args)?.with_conditions(bcs)?;
    let (total, joints) = (plan.total, plan.joints);
    let vary = &plan.vary;
    if out.is_dir() {
        return Err(AppError::Usage(format!(
            "--out {} is a directory; name the CSV file to write",
            out.display()
        )));
    }
    let dir = export::parent_dir(out);
    export::prepare_dir(dir).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    // One writer per folder (the lock of a sweep killed by a signal is
    // stale and taken over by the next run).
    let _lock = export::DirLock::acquire_file(out).map_err(AppError::Usage)?;
    if out.exists() && !force {
        return Err(AppError::Usage(format!(
            "{} exists; use --force to overwrite",
            out.display()
        )));
    }

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))
        .map_err(|e| AppError::Io(format!("signal handler: {e}")))?;
    let done = AtomicUsize::new(0);
    let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(total as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "sweep {bar:40} {pos}/{len} cases, {elapsed} elapsed, eta {eta}",
            )
            .expect("progress template"),
        );
        b
    });
    let plain = !quiet && bar.is_none();
    let cases = shard.map_or(0..total, |s| shard_range(total, s));
    let all = total;
    let total = cases.len();
    if let Some(b) = &bar {
        b.set_length(total as u64);
    }
    let step = (total / 10).max(1);
    let rows: Vec<Option<Vec<String>>> = cases
        .into_par_iter()
        .map(|i| {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let mut row = plan.row(i);
            if shard.is_some() {
                row.insert(0, i.to_string());
            }
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(b) = &bar {
                b.inc(1);
            } else if plain && (n % step == 0 || n == total) {
                super::say!("sweep: {n}/{total} cases");
            }
            Some(row)
        })
        .collect();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if stop.load(Ordering::Relaxed) || rows.iter().any(std::option::Option::is_none) {
        return Err(AppError::Interrupted);
    }
    let failed = rows
        .iter()
        .flatten()
        .filter(|r| r.last().is_some_and(|e| !e.is_empty()))
        .count();
    let mut batch = Batch::new();
    let mut h = header(vary, joints, &plan.conditions);
    if shard.is_some() {
        h.insert(0, format!("{CASE_COLUMN}{all}"));
    }
    batch.stage(out, |w| write_rows(w, &h, rows.iter().flatten()).map(drop))?;
    batch.commit()?;
    if !quiet {
        if let Some((i, n)) = shard {
            super::say!(
                "wrote {} (shard {i}/{n}: {total} of {all} cases, {failed} failed)",
                out.display()
            );
        } else {
            super::say!("wrote {} ({total} cases, {failed} failed)", out.display());
        }
    }
    Ok(())
}

/// `sweep merge`: the shard files of one sweep (any order) into the file
/// the whole sweep writes, byte for byte. Every case must be there once.
pub fn merge(files: &[PathBuf], out: &Path, force: bool) -> Result<(), AppError> {
    let usage = |m: String| AppError::Usage(m);
    if out.exists() && !force {
        return Err(usage(format!(
            "{} exists; use --force to overwrite",
            out.display()
        )));
    }
    let mut header: Option<csv::StringRecord> = None;
    let mut rows: Vec<(usize, csv::StringRecord)> = Vec::new();
    for f in files {
        let text = crate::config::read_text(f).map_err(|e| usage(format!("{}: {e}", f.display())))?;
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let h = r
            .headers()
            .map_err(|e| usage(format!("{}: {e}", f.display())))?
            .clone();
        if !h.get(0).is_some_and(|c| {
            c.strip_prefix(CASE_COLUMN)
                .is_some_and(|n| n.parse::<usize>().is_ok())
        }) {
            return Err(usage(format!(
                "{}: not a shard file (its first column is not `{CASE_COLUMN}N`; write shards with --shard I/N)",
                f.display()
            )));
        }
        match &header {
            None => header = Some(h),
            Some(first) if *first != h => {
                return Err(usage(format!(
                    "{}: its columns differ from {}'s: shards of different sweeps",
                    f.display(),
                    files[0].display()
                )))
            }
            Some(_) => {}
        }
        for rec in r.records() {
            let rec = rec.map_err(|e| usage(format!("{}: {e}", f.display())))?;
            let case = rec
                .get(0)
                .and_then(|c| c.parse::<usize>().ok())
                .ok_or_else(|| usage(format!("{}: a row without a case number", f.display())))?;
            rows.push((case, rec));
        }
    }
    let header = header.ok_or_else(|| usage("sweep merge needs shard files".into()))?;
    let total: usize = header[0][CASE_COLUMN.len()..].parse().expect("checked above");
    rows.sort_by_key(|(c, _)| *c);
    if rows.len() < total {
        // The first gap says which shard is missing.
        let missing = (0..total)
            .find(|k| rows.get(*k).is_none_or(|(c, _)| c != k))
            .unwrap_or(rows.len());
        return Err(usage(format!(
            "{} of the sweep's {total} cases are given; case {missing} is missing (a shard not given?)",
            rows.len()
        )));
    }
    for (k, (c, _)) in rows.iter().enumerate() {
        if *c != k {
            return Err(usage(if *c > k {
                format!("case {k} is missing (a shard not given?)")
            } else {
                format!("case {c} is given twice (a shard given twice?)")
            }));
        }
    }
    export::prepare_dir(export::parent_dir(out)).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    let mut batch = Batch::new();
    batch.stage(out, |w| {
        let body = rows.iter().map(|(_, r)| r.iter().skip(1));
        write_rows(w, header.iter().skip(1), body).map(drop)
    })?;
    batch.commit()?;
    super::say!(
        "wrote {} ({} cases from {} shards)",
        out.display(),
        rows.len(),
        files.len()
    );
    Ok(())
}
