//! Sweep plans: the cartesian product of `--vary` values over a scenario,
//! the CSV header and one row per case, and the shards of a sweep split
//! over machines. The CLI (`flexarm sweep`) and the Python package
//! (`flexarm.sweep`, locally or on a Dask cluster) run the same plan; this
//! module computes its rows (in parallel, rayon) and writes no file.

use rayon::prelude::*;

use crate::config::ConfigError;
use crate::error::ModelError;
use crate::model::BoundaryCondition;

/// Why a plan was refused.
#[derive(Debug)]
pub enum PlanError {
    /// The scenario or an override of it is wrong.
    Config(ConfigError),
    /// A `--vary` or `--shard` argument is wrong, or the plan is too big.
    Usage(String),
    /// The model refused a condition of the plan.
    Model(ModelError),
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanError::Config(e) => write!(f, "{e}"),
            PlanError::Usage(e) => write!(f, "{e}"),
            PlanError::Model(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for PlanError {}

impl From<ConfigError> for PlanError {
    fn from(e: ConfigError) -> Self {
        PlanError::Config(e)
    }
}

impl From<ModelError> for PlanError {
    fn from(e: ModelError) -> Self {
        PlanError::Model(e)
    }
}

/// A `csv` error as the I/O error it wraps (or carries).
pub fn csv_io(e: csv::Error) -> std::io::Error {
    if e.is_io_error() {
        if let csv::ErrorKind::Io(io) = e.into_kind() {
            return io;
        }
        unreachable!("is_io_error");
    }
    std::io::Error::other(e)
}

/// Most cases one sweep may have.
pub const MAX_CASES: usize = 1_000_000;

/// One `--vary`: `KEY=START:STOP:COUNT` (COUNT values from START to STOP)
/// or `KEY=V1,V2,...` (those values).
#[derive(Debug, Clone, PartialEq)]
pub struct Vary {
    pub key: String,
    pub values: Vec<f64>,
    /// Written as integers (element counts, joint numbers).
    pub integer: bool,
}

pub fn parse_vary(arg: &str) -> Result<Vary, String> {
    let bad = |why: &str| {
        format!(
            "--vary {arg}: {why} (expected KEY=START:STOP:COUNT, e.g. payload.mass=0:0.2:11, or KEY=V1,V2,..., e.g. link.1.elements=4,8,16)"
        )
    };
    let (key, range) = arg.split_once('=').ok_or_else(|| bad("no `=`"))?;
    let key = key.trim().to_string();
    let integer = key.ends_with("elements") || key.ends_with("joint");
    if !range.contains(':') {
        // The values themselves.
        let items: Vec<&str> = range.split(',').collect();
        if items.len() > MAX_CASES {
            return Err(bad(&format!(
                "more than {MAX_CASES} values, the most cases a sweep may have"
            )));
        }
        let values = items
            .iter()
            .map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| bad("every value must be a finite number"))?;
        if integer && values.iter().any(|v| v.fract() != 0.0) {
            return Err(bad("this key takes whole numbers"));
        }
        return Ok(Vary { key, values, integer });
    }
    let parts: Vec<&str> = range.split(':').collect();
    if parts.len() != 3 {
        return Err(bad("the range needs three fields"));
    }
    let num = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    let (start, stop) = (
        num(parts[0]).ok_or_else(|| bad("START is not a finite number"))?,
        num(parts[1]).ok_or_else(|| bad("STOP is not a finite number"))?,
    );
    // Counted before anything is allocated: a huge COUNT is a usage error.
    let count: u128 = parts[2]
        .trim()
        .parse()
        .ok()
        .filter(|c| *c >= 1)
        .ok_or_else(|| bad("COUNT must be an integer >= 1"))?;
    if count > MAX_CASES as u128 {
        return Err(bad(&format!(
            "COUNT is above {MAX_CASES}, the most cases a sweep may have"
        )));
    }
    let count = count as usize;
    let values = (0..count)
        .map(|i| {
            if count == 1 {
                return start;
            }
            // Ends exactly at START and STOP; in between, the nearest
            // 12-digit decimal (no float noise such as 0.010000000000000002).
            let t = i as f64 / (count - 1) as f64;
            let v = start * (1.0 - t) + stop * t;
            if integer {
                v.round()
            } else if i + 1 == count {
                stop
            } else {
                format!("{v:.11e}").parse().unwrap_or(v)
            }
        })
        .collect();
    Ok(Vary { key, values, integer })
}

/// A swept value as the `--set` text of its case: a whole number as an
/// integer (so that every integer key can be swept: `solver.frames_per_link`,
/// `shaper.modes`, `control.seed`, ...; a float key takes an integer as
/// its value), any other in Rust's shortest round-trip form.
fn value_text(v: f64, integer: bool) -> String {
    if integer || (v.fract() == 0.0 && v.abs() < 9.007_199_254_740_992e15) {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    }
}

/// How many values `--vary` argument `arg` asks for, read without making
/// them (`None`: not a count; [`parse_vary`] then says why).
fn vary_count(arg: &str) -> Option<u128> {
    let (_, range) = arg.split_once('=')?;
    if range.contains(':') {
        range.rsplit(':').next()?.trim().parse().ok()
    } else {
        Some(range.bytes().filter(|b| *b == b',').count() as u128 + 1)
    }
}

/// The CSV header of a sweep over `vary` for `joints` joints and the
/// conditions `bcs`.
pub fn header(vary: &[Vary], joints: usize, bcs: &[BoundaryCondition]) -> Vec<String> {
    let mut h: Vec<String> = vary.iter().map(|v| v.key.clone()).collect();
    let keys: Vec<String> = bcs.iter().map(|b| b.key()).collect();
    for bc in &keys {
        for k in 1..=3 {
            h.push(format!("{bc}_f{k}_hz"));
        }
    }
    for j in 1..=joints {
        for bc in &keys {
            h.push(format!("{bc}_peak_y{j}_m"));
            h.push(format!("{bc}_decay_y{j}_per_s"));
        }
    }
    // The control metrics (empty where the scenario has no controller,
    // no moves).
    for j in 1..=joints {
        for bc in &keys {
            h.push(format!("{bc}_settling_y{j}_s"));
            h.push(format!("{bc}_peak_torque{j}_nm"));
            h.push(format!("{bc}_residual_w{j}_m"));
        }
    }
    for bc in &keys {
        h.push(format!("{bc}_stability"));
    }
    h.push("error".into());
    h
}

/// One case: the varied values' overrides applied to the base scenario
/// (`None`: `stop` was set while it ran).
#[allow(clippy::too_many_arguments)]
fn case_row(
    text: &str,
    source: &str,
    base_set: &[String],
    vary: &[Vary],
    index: usize,
    joints: usize,
    bcs: &[BoundaryCondition],
    stop: &std::sync::atomic::AtomicBool,
) -> Option<Vec<String>> {
    let mut rest = index;
    let mut set = base_set.to_vec();
    let mut row = Vec::new();
    for v in vary.iter().rev() {
        let i = rest % v.values.len();
        rest /= v.values.len();
        set.push(format!("{}={}", v.key, value_text(v.values[i], v.integer)));
    }
    for v in vary {
        let assigned = set
            .iter()
            .rev()
            .find(|s| s.starts_with(&format!("{}=", v.key)))
            .expect("set above");
        row.push(assigned.split_once('=').expect("key=value").1.to_string());
    }
    let width = header(vary, joints, bcs).len();
    let fail = |mut row: Vec<String>, e: String| {
        row.resize(width - 1, String::new());
        row.push(e.replace(['\n', '\r'], " "));
        row
    };
    let s = match crate::config::parse(text, source, &set) {
        Ok(s) => s,
        Err(e) => return Some(fail(row, e.to_string())),
    };
    // Streamed: a case holds its summary, not its samples (a long case
    // would hold gigabytes), and it stops between chunks once `stop` is
    // set.
    let solved = match crate::study::summarise_all(&s, bcs, false, stop) {
        Ok(x) => x,
        Err(ModelError::Interrupted) => return None,
        Err(e) => return Some(fail(row, e.to_string())),
    };
    let num = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:?}"));
    for sv in &solved {
        let flex: Vec<f64> = sv
            .modes
            .iter()
            .filter(|m| !m.rigid)
            .map(|m| m.frequency_hz)
            .take(3)
            .collect();
        for k in 0..3 {
            row.push(num(flex.get(k).copied()));
        }
    }
    let summaries: Vec<Vec<flexarm_core::analysis::JointSummary>> =
        solved.iter().map(|sv| sv.summary.finish()).collect();
    for j in 0..joints {
        for js in &summaries {
            match js.get(j) {
                Some(y) => {
                    row.push(num(Some(y.peak_y_m)));
                    row.push(num(y.y_decay.as_ref().map(|d| d.rate_per_s)));
                }
                None => row.extend([String::new(), String::new()]),
            }
        }
    }
    for j in 0..joints {
        for (sv, js) in solved.iter().zip(&summaries) {
            match js.get(j) {
                Some(y) => {
                    row.push(num(y.y_settling_time_s));
                    row.push(num(Some(y.peak_torque_nm)));
                    row.push(num(sv.residual.as_ref().map(|r| r.w_m[j])));
                }
                None => row.extend([String::new(), String::new(), String::new()]),
            }
        }
    }
    for sv in &solved {
        row.push(
            sv.control
                .as_ref()
                .map_or(String::new(), |m| m.stability.to_string()),
        );
    }
    row.push(String::new());
    Some(row)
}

/// `I/N` of `--shard`: the 1-based slice and the number of slices.
pub fn parse_shard(arg: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard {arg}: expected I/N with 1 <= I <= N, e.g. 3/8");
    let (i, n) = arg.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// Cases of slice `i` of `n` (1-based) of `total`: consecutive, disjoint,
/// together every case once.
pub fn shard_range(total: usize, (i, n): (usize, usize)) -> std::ops::Range<usize> {
    let at = |k: usize| (k as u128 * total as u128 / n as u128) as usize;
    at(i - 1)..at(i)
}

/// The leading column of a shard file is `case/TOTAL` (the number of cases
/// of the whole sweep), its values each case's index in the whole sweep.
pub const CASE_COLUMN: &str = "case/";

impl Plan {
    /// The sweep's identity, 16 hex digits: a hash (FNV-1a, 64 bits) of
    /// what decides its rows: the scenario's text, the `--set` overrides,
    /// every varied key with its values, and the conditions (not where the
    /// scenario file lies: the shards of one sweep may run on many hosts).
    /// A shard's header carries it (`case/TOTAL/ID`), and `sweep merge`
    /// joins only shards of one identity.
    pub fn identity(&self) -> String {
        let mut h = crate::hash::OFFSET;
        let mut eat = |bytes: &[u8]| {
            h = crate::hash::fnv1a(crate::hash::fnv1a(h, bytes), &[0]);
        };
        eat(self.text.as_bytes());
        for o in &self.base_set {
            eat(o.as_bytes());
        }
        for v in &self.vary {
            eat(v.key.as_bytes());
            for x in &v.values {
                eat(&x.to_bits().to_le_bytes());
            }
        }
        for bc in &self.conditions {
            eat(bc.name().as_bytes());
        }
        format!("{h:016x}")
    }
}

/// A checked sweep: the scenario text, the overrides every case shares,
/// the varied keys, and the number of cases. The CLI and the Python
/// package (`flexarm.sweep`, locally or on a Dask cluster) run its cases.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Scenario text (TOML).
    pub text: String,
    /// Where it came from, for messages.
    pub source: String,
    /// `KEY=VALUE` overrides of every case.
    pub base_set: Vec<String>,
    /// The varied keys and their values.
    pub vary: Vec<Vary>,
    /// Joints of the arm.
    pub joints: usize,
    /// Number of cases (the product of the value counts).
    pub total: usize,
    /// The conditions of every case (pinned-free and clamped-free unless
    /// [`Plan::with_conditions`] says otherwise).
    pub conditions: Vec<BoundaryCondition>,
}

impl Plan {
    /// Checks the base scenario, and every varied key on its first value:
    /// a typo in a key is a usage error, not a thousand failed rows.
    pub fn new(
        text: &str,
        source: &str,
        base_set: &[String],
        vary_args: &[String],
    ) -> Result<Plan, PlanError> {
        // The number of cases first, before any value is made: sixty
        // `--vary` of a million values each are refused at once.
        let asked = vary_args
            .iter()
            .filter_map(|a| vary_count(a))
            .try_fold(1u128, u128::checked_mul);
        if asked.is_none_or(|n| n > MAX_CASES as u128) {
            return Err(PlanError::Usage(format!(
                "the sweep has more than {MAX_CASES} cases"
            )));
        }
        let vary: Vec<Vary> = vary_args
            .iter()
            .map(|a| parse_vary(a))
            .collect::<Result<_, _>>()
            .map_err(PlanError::Usage)?;
        if vary.is_empty() {
            return Err(PlanError::Usage(
                "a sweep needs at least one --vary KEY=START:STOP:COUNT".into(),
            ));
        }
        let base = crate::config::parse(text, source, base_set)?;
        let mut probe = base_set.to_vec();
        probe.extend(
            vary.iter()
                .map(|v| format!("{}={}", v.key, value_text(v.values[0], v.integer))),
        );
        if let Err(
            e @ (crate::config::ConfigError::Override { .. } | crate::config::ConfigError::Syntax { .. }),
        ) = crate::config::parse(text, source, &probe)
        {
            return Err(PlanError::Config(e));
        }
        let total = vary
            .iter()
            .try_fold(1usize, |acc, v| acc.checked_mul(v.values.len()))
            .filter(|n| *n <= MAX_CASES)
            .ok_or_else(|| PlanError::Usage(format!("the sweep has more than {MAX_CASES} cases")))?;
        Ok(Plan {
            text: text.to_string(),
            source: source.to_string(),
            base_set: base_set.to_vec(),
            vary,
            joints: base.arm.joint_count(),
            total,
            conditions: BoundaryCondition::BOTH.to_vec(),
        })
    }

    /// The same plan over the conditions `bcs` (checked on the base
    /// scenario: a condition its model has not is a usage error).
    pub fn with_conditions(mut self, bcs: Vec<BoundaryCondition>) -> Result<Plan, PlanError> {
        let base = crate::config::parse(&self.text, &self.source, &self.base_set)?;
        for bc in &bcs {
            crate::engine::build(&base, *bc)?;
        }
        self.conditions = bcs;
        Ok(self)
    }

    /// The CSV header.
    pub fn header(&self) -> Vec<String> {
        header(&self.vary, self.joints, &self.conditions)
    }

    /// The row of case `index` (0-based, below [`Plan::total`]): its
    /// varied values, results, and an `error` column (empty unless the case
    /// failed; a failed case does not stop a sweep).
    pub fn row(&self, index: usize) -> Vec<String> {
        self.row_until(index, &std::sync::atomic::AtomicBool::new(false))
            .expect("never stopped")
    }

    /// As [`Plan::row`], looking at `stop` as it runs: `None` once it is
    /// set (within [`flexarm_core::study::STOP_CHUNK`] samples of a
    /// condition).
    pub fn row_until(&self, index: usize, stop: &std::sync::atomic::AtomicBool) -> Option<Vec<String>> {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return None;
        }
        case_row(
            &self.text,
            &self.source,
            &self.base_set,
            &self.vary,
            index,
            self.joints,
            &self.conditions,
            stop,
        )
    }

    /// The rows of cases `range`, computed in parallel on every core.
    pub fn rows(&self, range: std::ops::Range<usize>) -> Vec<Vec<String>> {
        range.into_par_iter().map(|i| self.row(i)).collect()
    }

    /// As [`Plan::rows`], looking at `stop` as they run: `None` once it is
    /// set (every case running stops within a chunk; no other starts).
    pub fn rows_until(
        &self,
        range: std::ops::Range<usize>,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Option<Vec<Vec<String>>> {
        range.into_par_iter().map(|i| self.row_until(i, stop)).collect()
    }
}

/// Writes a sweep's header and rows as CSV: the one writer of the sweep
/// file, the shard files, the merged file and the Python package's text.
pub fn write_rows<W: std::io::Write, F: AsRef<[u8]>>(
    out: W,
    header: impl IntoIterator<Item = F>,
    rows: impl IntoIterator<Item = impl IntoIterator<Item = F>>,
) -> std::io::Result<W> {
    let mut csv = csv::Writer::from_writer(out);
    csv.write_record(header).map_err(csv_io)?;
    for r in rows {
        csv.write_record(r).map_err(csv_io)?;
    }
    csv.into_inner().map_err(csv::IntoInnerError::into_error)
}

/// The CSV text of a sweep's header and rows, as `flexarm sweep` writes it.
pub fn csv_text(header: &[String], rows: &[Vec<String>]) -> std::io::Result<String> {
    let bytes = write_rows(Vec::new(), header, rows)?;
    String::from_utf8(bytes).map_err(std::io::Error::other)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_case_once() {
        for total in [1, 7, 200, 1001] {
            for n in [1, 2, 3, 4, 8] {
                let mut seen = Vec::new();
                for i in 1..=n {
                    seen.extend(shard_range(total, (i, n)));
                }
                assert_eq!(seen, (0..total).collect::<Vec<_>>(), "{total} in {n}");
            }
        }
        assert_eq!(parse_shard("3/8"), Ok((3, 8)));
        for bad in ["0/4", "5/4", "1", "a/b", "1/0"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn vary_parsing() {
        let v = parse_vary("payload.mass=0:0.2:5").unwrap();
        // No float noise (was 0.15000000000000002), and the ends exact.
        assert_eq!(v.values, vec![0.0, 0.05, 0.1, 0.15, 0.2]);
        let d = parse_vary("damping.ratio=0.005:0.05:10").unwrap();
        assert_eq!(d.values[1], 0.01);
        assert_eq!(*d.values.last().unwrap(), 0.05);
        let t = parse_vary("link.3.thickness=0.001:0.0015:10").unwrap();
        // Twelve significant digits at most: the shortest text of each value.
        assert!(
            t.values
                .iter()
                .all(|x| format!("{x:.11e}").parse::<f64>() == Ok(*x)),
            "{:?}",
            t.values
        );
        assert_eq!(*t.values.last().unwrap(), 0.0015);
        // A huge COUNT is refused before anything is allocated.
        for huge in [
            "a=0:1:1000000000000",
            "a=0:1:18446744073709551615",
            "a=0:1:1000001",
        ] {
            let m = parse_vary(huge).unwrap_err();
            assert!(m.contains("1000000"), "{m}");
        }
        assert!(!v.integer);
        let e = parse_vary("link.1.elements=2:8:4").unwrap();
        assert_eq!(e.values, vec![2.0, 4.0, 6.0, 8.0]);
        assert!(e.integer);
        assert_eq!(parse_vary("x=1:2:1").unwrap().values, vec![1.0]);
        for bad in [
            "payload.mass",
            "a=1:2",
            "a=1:x:3",
            "a=1:2:0",
            "a=nan:1:2",
            "a=1,x",
            "a=",
            "link.1.elements=4,8.5",
        ] {
            let m = parse_vary(bad).unwrap_err();
            assert!(
                m.contains(bad) && m.contains("KEY=START:STOP:COUNT") && m.contains("KEY=V1,V2"),
                "{m}"
            );
        }
        // A list is those values, in that order (issue 29: [4, 8, 16] was
        // read as a range of 16 values from 4 to 8).
        let l = parse_vary("link.1.elements=4,8,16").unwrap();
        assert_eq!(l.values, vec![4.0, 8.0, 16.0]);
        assert!(l.integer);
        assert_eq!(
            parse_vary("payload.mass=0.05, 0.1 ,2").unwrap().values,
            vec![0.05, 0.1, 2.0]
        );
        assert_eq!(parse_vary("payload.mass=0.3").unwrap().values, vec![0.3]);
    }
}
