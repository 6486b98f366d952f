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

    // SIGTERM and SIGHUP end the sweep at once, removing its lock (SIGINT
    // stops every case within a chunk of samples, below, and writes
    // nothing).
    export::clean_up_on(&[signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP])?;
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
            let mut row = plan.row_until(i, &stop)?;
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
        h.insert(0, format!("{CASE_COLUMN}{all}/{}", plan.identity()));
    }
    batch.stage(out, |w| write_rows(w, &h, rows.iter().flatten()).map(drop))?;
    batch.commit()?;
    if !quiet {
        if let Some((i, n)) = shard {
            super::say!(
                "wrote {} (shard {i}/{n}: {total} of {all} cases, {failed} failed)",
                crate::config::shown_path(out)
            );
        } else {
            super::say!(
                "wrote {} ({total} cases, {failed} failed)",
                crate::config::shown_path(out)
            );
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
    // Each shard's header says its sweep: `case/TOTAL/ID`.
    let shard_of = |f: &Path, first: Option<&str>| -> Result<(usize, String), AppError> {
        let parsed = first
            .and_then(|c| c.strip_prefix(CASE_COLUMN))
            .and_then(|rest| rest.split_once('/'))
            .and_then(|(n, id)| Some((n.parse::<usize>().ok()?, id.to_string())))
            .filter(|(_, id)| id.len() == 16 && id.bytes().all(|b| b.is_ascii_hexdigit()));
        parsed.ok_or_else(|| {
            usage(format!(
                "{}: not a shard file of this flexarm (its first column is not `{CASE_COLUMN}TOTAL/ID`; write shards \
                 with --shard I/N)",
                f.display()
            ))
        })
    };
    let mut header: Option<(csv::StringRecord, usize, String, &Path)> = None;
    let mut rows: Vec<(usize, csv::StringRecord, &Path)> = Vec::new();
    for f in files {
        let text = crate::config::read_text(f).map_err(|e| usage(format!("{}: {e}", f.display())))?;
        // A shard is written whole and ends with a newline: one that does
        // not was cut short (inside a row, or inside a quoted field).
        if !text.ends_with('\n') {
            return Err(usage(format!(
                "{}: truncated (it does not end with a complete row)",
                f.display()
            )));
        }
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let h = r
            .headers()
            .map_err(|e| usage(format!("{}: {e}", f.display())))?
            .clone();
        let (total, id) = shard_of(f, h.get(0))?;
        match &header {
            None => header = Some((h.clone(), total, id, f.as_path())),
            Some((_, t0, id0, f0)) if *id0 != id || *t0 != total => {
                return Err(usage(format!(
                    "{}: a shard of another sweep (sweep {id}, {total} cases) than {} (sweep {id0}, {t0} cases): \
                     its scenario, --set or --vary differ",
                    f.display(),
                    f0.display()
                )))
            }
            Some((h0, _, _, f0)) if *h0 != h => {
                return Err(usage(format!(
                    "{}: its columns differ from {}'s",
                    f.display(),
                    f0.display()
                )))
            }
            Some(_) => {}
        }
        for (i, rec) in r.records().enumerate() {
            let row = i + 2;
            let rec = rec.map_err(|e| usage(format!("{}: row {row}: {e}", f.display())))?;
            let case = rec
                .get(0)
                .and_then(|c| c.parse::<usize>().ok())
                .ok_or_else(|| usage(format!("{}: row {row} has no case number", f.display())))?;
            if case >= total {
                return Err(usage(format!(
                    "{}: row {row} is case {case}, beyond the sweep's {total} cases (0 to {})",
                    f.display(),
                    total - 1
                )));
            }
            rows.push((case, rec, f.as_path()));
        }
    }
    let (header, total, _, _) = header.ok_or_else(|| usage("sweep merge needs shard files".into()))?;
    rows.sort_by_key(|(c, _, _)| *c);
    for w in rows.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(usage(format!(
                "case {} is given twice ({} and {}: a shard given twice?)",
                w[0].0,
                w[0].2.display(),
                w[1].2.display()
            )));
        }
    }
    if let Some(missing) = (0..total).find(|k| rows.get(*k).is_none_or(|(c, _, _)| c != k)) {
        return Err(usage(format!(
            "{} of the sweep's {total} cases are given; case {missing} is missing (a shard not given?)",
            rows.len()
        )));
    }
    export::prepare_dir(export::parent_dir(out)).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    let mut batch = Batch::new();
    batch.stage(out, |w| {
        let body = rows.iter().map(|(_, r, _)| r.iter().skip(1));
        write_rows(w, header.iter().skip(1), body).map(drop)
    })?;
    batch.commit()?;
    super::say!(
        "wrote {} ({} cases from {} shards)",
        if out.as_os_str() == "-" {
            "standard output".to_string()
        } else {
            crate::config::shown_path(out)
        },
        rows.len(),
        files.len()
    );
    Ok(())
}
