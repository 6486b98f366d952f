//! Command line: `main() -> cli::main() -> Result<ExitCode>`.
//!
//! Exit status: 0 ok, 1 runtime error (simulation or file output failed),
//! 2 usage or configuration error. Data goes to stdout only when asked;
//! diagnostics go to stderr.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use serde::Serialize;

use crate::config::{ConfigError, Scenario};
use crate::error::ModelError;
use crate::export::{self, Batch, ExportError};
use crate::modal::Mode;
use crate::model::BoundaryCondition;
use flexarm_setup::summary::{BcSummary, RunSummary};

mod design;
mod fit;
pub mod locus;
mod pipeline;
pub mod progress;
pub mod report;
pub mod study;
pub mod sweep;

const OVERRIDE_HELP: &str = "Override one scenario key, KEY=VALUE (repeatable). KEY is a dotted path, \
array tables take a 1-based index: --set payload.mass=0.1 --set link.2.elements=16 \
--set damping.enabled=false --set excitation.kind=torque-pulse";

#[derive(Debug, Parser)]
#[command(
    name = "flexarm",
    version,
    about = "Flexible robot arm simulator: pinned-free and clamped-free finite element models",
    long_about = "Flexible robot arm simulator: Euler-Bernoulli finite element models of a 1-3 link \
arm under pinned-free and clamped-free joint conditions, with modal analysis, exact time response \
and signal analysis.\n\nWith no command, opens the live dashboard on the built-in default scenario \
(same as `flexarm tui`). The other commands need no terminal.",
    after_help = "Examples:\n  flexarm\n  flexarm tui --config configs/single-link.toml --theme light\n  flexarm modes\n  flexarm modes --config configs/single-link.toml --json\n  \
flexarm run --out results --bc both --set damping.enabled=false\n  \
flexarm statespace --bc clamped-free --json > ss.json\n  flexarm check configs/default.toml"
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Without a command: the dashboard's scenario options.
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Without a command: the dashboard's display options.
    #[command(flatten)]
    tui: TuiArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Live dashboard: pinned-free and clamped-free side by side (needs a terminal).
    #[command(
        after_help = "Examples:\n  flexarm tui\n  flexarm tui --config configs/single-link.toml --theme light --fps 20\n  \
flexarm tui --marker dot          (fonts without braille)\n  flexarm tui --marker ascii        (terminals without Unicode)\n  flexarm tui --print-settings > ~/.config/flexarm/settings.toml\n\n\
Keys: press ? in the dashboard. NO_COLOR=1 selects the monochrome theme."
    )]
    Tui {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        tui: TuiArgs,
    },
    /// Natural frequencies and damping ratios of both boundary conditions.
    #[command(
        after_help = "Examples:\n  flexarm modes\n  flexarm modes --config configs/single-link.toml --json\n  \
flexarm modes --bc all --set joint.1.servo_kp=5 --set joint.1.servo_kd=0.1"
    )]
    Modes {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Which boundary condition(s) (servo: every joint on its PD servo, linear model;
        /// both: pinned-free and clamped-free; all: the three).
        #[arg(long, value_enum, default_value_t = BcChoice::Both)]
        bc: BcChoice,
        /// Print JSON: {"pinned_free": {"modes": [...]}, "clamped_free": {...}}.
        #[arg(long)]
        json: bool,
    },
    /// Time response: CSV per boundary condition and summary.json.
    #[command(after_help = "Examples:\n  flexarm run --out results\n  \
flexarm run --config configs/single-link.toml --out r --bc clamped-free --set excitation.kind=torque-pulse --set excitation.torque=0.05")]
    Run {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Output directory (created if missing), or `-` for one CSV on stdout.
        #[arg(long, value_name = "DIR|-")]
        out: PathBuf,
        /// Which boundary condition(s) to simulate (servo: every joint on its PD servo,
        /// servo_kp and servo_kd, linear model; both: pinned-free and clamped-free; all: the three).
        #[arg(long, value_enum, default_value_t = BcChoice::Both)]
        bc: BcChoice,
        /// Data formats, any of csv, json, npy (comma separated).
        #[arg(long, value_enum, value_delimiter = ',', default_value = "csv")]
        format: Vec<DataFormat>,
        /// Figures to write, any of png, svg (comma separated): the paper's Figs. 4-8,
        /// mode shapes and convergence.
        #[arg(long, value_enum, value_delimiter = ',')]
        plots: Vec<PlotFormat>,
        /// Overwrite existing output files.
        #[arg(long)]
        force: bool,
    },
    /// A co-simulation unit (FMI 2.0 .fmu) of one condition, for FMPy, OMSimulator, Simulink, Dymola.
    #[command(after_help = "Examples:\n  flexarm fmu --bc clamped-free --out arm.fmu\n  \
flexarm fmu --config configs/single-link.toml --bc servo --set joint.1.servo_kp=5 --out servo.fmu\n\n\
Inputs: input_torque1.. (N m, added to the scenario's own torques); on --bc servo also\n\
command_angle1.. and command_rate1.. (the servo's setpoint). Outputs: the columns of `flexarm run`.\n\
Parameters (fixed, set before initialisation): payload.mass, damping.ratio, link.N.length, ...,\n\
named as --set takes them. The unit samples every simulation.sample_interval; see README, FMU.")]
    Fmu {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[arg(long, value_enum)]
        bc: SingleBc,
        /// The .fmu file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Overwrite an existing file.
        #[arg(long)]
        force: bool,
    },
    /// State-space matrices x' = A x + B u, y = C x + D u in physical coordinates.
    #[command(after_help = "Examples:\n  flexarm statespace --bc pinned-free --json > pinned.json")]
    Statespace {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[arg(long, value_enum)]
        bc: SingleBc,
        /// Print JSON {"a","b","c","d","states","inputs","outputs"} (row-major).
        #[arg(long)]
        json: bool,
    },
    /// Parameter sweep: the cartesian product of --vary values, in parallel, one CSV row per case.
    #[command(
        after_help = "Examples:\n  flexarm sweep --vary payload.mass=0:0.2:11 --out payload.csv\n  \
flexarm sweep --vary link.3.thickness=0.0008:0.002:10 --vary damping.ratio=0.005:0.05:10 --out grid.csv\n\n\
Each case: modes of both conditions and a run of simulation.duration (use --set simulation.duration=5).\n\
Columns: the varied keys, f1..f3 of each condition (Hz, flexible modes), and per joint the peak |y| (m)\n\
and the decay rate of y (1/s) for each condition; per joint the 2 % settling time of y (s), the peak\n\
|torque| (N m) and the residual |w| after the commanded moves (m, empty without moves); each condition's\n\
closed-loop stability (empty without a controller); then `error` (empty when the case ran).\n\
--bc servo|all adds the servo condition: flexarm sweep --bc all --vary joint.1.servo_kp=0:50:11 --out kp.csv"
    )]
    #[command(subcommand_negates_reqs = true, args_conflicts_with_subcommands = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[arg(
            long,
            value_name = "KEY=VALUES",
            required = true,
            help = "KEY=START:STOP:COUNT, COUNT values evenly spaced from START to STOP, or KEY=V1,V2,..., those values (repeatable)"
        )]
        vary: Vec<String>,
        /// Output CSV file.
        #[arg(long, value_name = "FILE.csv", required = true)]
        out: Option<PathBuf>,
        /// Overwrite an existing output file.
        #[arg(long)]
        force: bool,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
        /// Only the I-th of N disjoint slices of the cases (1-based), with a
        /// leading `case` column, for one task of a batch-scheduler job
        /// array; `flexarm sweep merge` joins the slices.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Which boundary condition(s) each case computes (as `run --bc`).
        #[arg(long, value_enum, default_value_t = BcChoice::Both)]
        bc: BcChoice,
    },
    /// Estimate scenario keys from measured data (nonlinear least squares, with intervals).
    #[command(after_help = "Examples:\n  \
flexarm fit --data rig.csv --free link.3.flexural_rigidity,damping.ratio,payload.mass --signals y3 --bc clamped-free\n  \
flexarm fit --data rig.csv --free payload.mass --offset estimate --out fitted.toml\n  \
flexarm fit --frequencies 1.71,9.52 --free link.3.flexural_rigidity --bc clamped-free\n\n\
The data: a CSV whose first column is the time (t or time, s), then the measured signals named as\n\
`flexarm run`'s columns (y3, theta1, w2, ...), and optionally the measured input as input_torque1..N\n\
(N m) or command_angle1..N (rad, --bc servo), which then drives the simulation. Keys: any tunable\n\
scenario key (payload.mass, damping.ratio, link.N.flexural_rigidity, joint.N.hub_inertia, ...), kept\n\
within the bounds the config checks. See README, Calibrating to a real arm.")]
    Fit {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// The measured CSV (time column, signals, optional inputs).
        #[arg(long, value_name = "FILE.csv")]
        data: Option<PathBuf>,
        /// The scenario keys to estimate (comma separated).
        #[arg(long, value_name = "KEY,...", value_delimiter = ',', required = true)]
        free: Vec<String>,
        /// The measured columns to fit (default: every column that is a run output).
        #[arg(long, value_name = "COL,...", value_delimiter = ',')]
        signals: Vec<String>,
        /// The condition the rig is in.
        #[arg(long, value_enum, default_value_t = SingleBc::ClampedFree)]
        bc: SingleBc,
        /// Time offset of the measured signals (s; simulated at t - offset), or `estimate`.
        #[arg(long, value_name = "S|estimate", allow_hyphen_values = true)]
        offset: Option<String>,
        /// Fit to measured natural frequencies (Hz, lowest flexible modes first) instead of --data.
        #[arg(long, value_name = "HZ,...", value_delimiter = ',')]
        frequencies: Vec<f64>,
        /// With --frequencies: the measured damping ratios of the same modes.
        #[arg(long, value_name = "ZETA,...", value_delimiter = ',')]
        damping_ratios: Vec<f64>,
        /// Fit to the N lowest spectral peaks of the first --signals column of --data.
        #[arg(long, value_name = "N")]
        spectral_peaks: Option<usize>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Write the calibrated scenario (TOML, commented with the estimates).
        #[arg(long, value_name = "FILE.toml")]
        out: Option<PathBuf>,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Comparison report: the paper's claims against the finite element model.
    #[command(
        after_help = "Examples:\n  flexarm report --out report\n  flexarm report --config configs/single-link.toml --out r1"
    )]
    Report {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Output directory for report.md and its figures.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Overwrite existing files.
        #[arg(long)]
        force: bool,
    },
    /// Controller, estimator and input-shaper design on the linear model.
    Design {
        #[command(subcommand)]
        what: design::DesignWhat,
    },
    /// Root locus of the servo condition: the closed-loop poles as the servo gain
    /// goes from pinned-free to clamped-free (linear model).
    #[command(after_help = "Examples:\n  flexarm locus --out locus.csv --plots png,svg\n  \
flexarm locus --kp 0.01:1e4:200 --kd-ratio 0.5 --out locus.csv\n  \
flexarm locus --config configs/single-link.toml --kd 0.05 --out single.csv\n\n\
Every joint gets the same kp. Default range: 200 gains from 1e-6 to 1e4 times kp_ref = J1 w^2 (J1 the\n\
inertia outboard of joint 1, w the first flexible pinned-free frequency), which spans both limits.\n\
Default kd: a damping ratio of 0.7 on each joint's rigid servo mode, kd_j = 2 0.7 sqrt(kp J_j).\n\
CSV columns: condition (pinned-free, servo, clamped-free), kp (0 and inf for the limits), kd1..kdN,\n\
pole (1 = smallest |s|), re, im (1/s, Im >= 0: one of each complex pair), frequency_hz = |s|/2pi,\n\
damping_ratio = -re/|s|. Figures go beside the CSV (FILE.png, FILE.svg).")]
    Locus {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Output CSV file.
        #[arg(long, value_name = "FILE.csv")]
        out: PathBuf,
        /// Gains START:STOP:COUNT, COUNT values log-spaced (N m/rad, every joint).
        #[arg(long, value_name = "START:STOP:COUNT")]
        kp: Option<String>,
        /// A fixed rate gain on every joint, N m s/rad.
        #[arg(long, value_name = "N_M_S_PER_RAD", conflicts_with = "kd_ratio")]
        kd: Option<f64>,
        /// The rate gain as a damping ratio of each joint's rigid servo mode (default 0.7).
        #[arg(long, value_name = "ZETA")]
        kd_ratio: Option<f64>,
        /// Figures to write beside the CSV, any of png, svg (comma separated).
        #[arg(long, value_enum, value_delimiter = ',')]
        plots: Vec<PlotFormat>,
        /// Overwrite existing output files.
        #[arg(long)]
        force: bool,
    },
    /// Shell completions on stdout.
    #[command(
        after_help = "Examples:\n  flexarm completions bash > /etc/bash_completion.d/flexarm\n  flexarm completions zsh > ~/.zfunc/_flexarm\n  flexarm completions fish > ~/.config/fish/completions/flexarm.fish"
    )]
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// The man page (roff) on stdout.
    #[command(after_help = "Examples:\n  flexarm man > flexarm.1 && man ./flexarm.1")]
    Man,
    /// Validate a scenario file and print what it describes.
    #[command(
        after_help = "Examples:\n  flexarm check configs/default.toml\n  flexarm check my.toml --set payload.mass=0.2"
    )]
    Check {
        /// Scenario file (TOML), as `--config FILE` takes it too; the
        /// built-in default scenario if neither is given.
        file: Option<PathBuf>,
        #[command(flatten)]
        scenario: ScenarioArgs,
    },
}

#[derive(Debug, Subcommand)]
enum SweepAction {
    /// Joins the shard files of one sweep (written with --shard I/N) into the
    /// file the whole sweep writes.
    #[command(after_help = "Example:\n  flexarm sweep merge shard-*.csv --out all.csv")]
    Merge {
        /// The shard files, in any order.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Output CSV file.
        #[arg(long, value_name = "FILE.csv")]
        out: PathBuf,
        /// Overwrite an existing output file.
        #[arg(long)]
        force: bool,
    },
}

#[derive(Debug, Args, Default)]
struct TuiArgs {
    /// Theme: dark, light, high-contrast, mono, or a theme file.
    #[arg(long, value_name = "NAME|FILE")]
    theme: Option<String>,
    /// Frame rate cap (1-120, default 30).
    #[arg(long, value_name = "N")]
    fps: Option<u32>,
    /// Chart marker: braille (default), dot, halfblock, or ascii (every symbol ASCII;
    /// the default where TERM is a VT terminal or the locale is not UTF-8).
    #[arg(long, value_name = "MARKER")]
    marker: Option<String>,
    /// Seconds of history in the displacement charts (default 10).
    #[arg(long, value_name = "SECONDS")]
    window: Option<f64>,
    /// No mouse reporting (the wheel zooms the time window and a click on a
    /// displacement chart puts the time cursor there, otherwise).
    #[arg(long)]
    no_mouse: bool,
    /// Print a commented settings-file template and exit.
    #[arg(long)]
    print_settings: bool,
    /// A rig's CSV to draw over the simulations (as `flexarm fit --data` reads:
    /// t, signals named as the run's columns, optionally input_torque1..N, which drive the models).
    #[arg(long, value_name = "FILE.csv")]
    measured: Option<PathBuf>,
    /// Follow the --measured file as the rig appends to it (the simulations keep to its newest row).
    #[arg(long)]
    follow: bool,
}

#[derive(Debug, Args, Default)]
struct ScenarioArgs {
    /// Scenario file (TOML); the built-in default scenario if omitted.
    #[arg(long, short, value_name = "FILE")]
    config: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE", help = OVERRIDE_HELP)]
    set: Vec<String>,
}

impl ScenarioArgs {
    fn load(&self) -> Result<Scenario, AppError> {
        let s = crate::config::load(self.config.as_deref(), &self.set)?;
        if let Some(line) = dense_cost_note(&s) {
            say!("{line}");
        }
        Ok(s)
    }
}

/// Seconds the dense solve of every mode took at [`DENSE_MEASURED`]
/// free coordinates (`flexarm modes` at 3 x 100 elements with
/// `solver.max_frequency_hz = inf`, 2 cores): the cost grows as the cube.
const DENSE_SECONDS: f64 = 15.0;
const DENSE_MEASURED: f64 = 603.0;

/// What a scenario that solves every mode of a fine mesh densely will
/// cost, said before it starts (`None` for the others).
fn dense_cost_note(s: &Scenario) -> Option<String> {
    let n = BoundaryCondition::ALL
        .iter()
        .filter_map(|&bc| crate::engine::dense_coordinates(s, bc))
        .max()?;
    let seconds = DENSE_SECONDS * (n as f64 / DENSE_MEASURED).powi(3);
    Some(format!(
        "note: solver.max_frequency_hz = inf solves every mode of {n} coordinates densely: \
its cost grows as their cube, about {seconds:.0} s per condition on 2 cores (measured {DENSE_SECONDS} s \
at {DENSE_MEASURED}), and a time response's memory as their square; the default cutoff finds only \
the modes the response keeps"
    ))
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum BcChoice {
    PinnedFree,
    ClampedFree,
    Servo,
    Both,
    All,
}

impl BcChoice {
    fn list(self) -> Vec<BoundaryCondition> {
        match self {
            BcChoice::PinnedFree => vec![BoundaryCondition::PinnedFree],
            BcChoice::ClampedFree => vec![BoundaryCondition::ClampedFree],
            BcChoice::Servo => vec![BoundaryCondition::Servo],
            BcChoice::Both => BoundaryCondition::BOTH.to_vec(),
            BcChoice::All => BoundaryCondition::ALL.to_vec(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DataFormat {
    Csv,
    Json,
    Npy,
}

impl DataFormat {
    /// The data file of condition `bc` in this format in `dir`.
    fn file(self, dir: &Path, bc: BoundaryCondition) -> PathBuf {
        let ext = match self {
            DataFormat::Csv => "csv",
            DataFormat::Json => "json",
            DataFormat::Npy => "npy",
        };
        dir.join(format!("{bc}.{ext}"))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlotFormat {
    Png,
    Svg,
}

impl From<PlotFormat> for crate::export::plots::Format {
    fn from(p: PlotFormat) -> Self {
        match p {
            PlotFormat::Png => crate::export::plots::Format::Png,
            PlotFormat::Svg => crate::export::plots::Format::Svg,
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SingleBc {
    PinnedFree,
    ClampedFree,
    Servo,
}

impl From<SingleBc> for BoundaryCondition {
    fn from(b: SingleBc) -> Self {
        match b {
            SingleBc::PinnedFree => BoundaryCondition::PinnedFree,
            SingleBc::ClampedFree => BoundaryCondition::ClampedFree,
            SingleBc::Servo => BoundaryCondition::Servo,
        }
    }
}

/// Everything that ends a command early.
#[derive(Debug)]
pub enum AppError {
    Config(ConfigError),
    Usage(String),
    Model(ModelError),
    Export(ExportError),
    Io(String),
    /// Stopped by SIGINT before finishing (exit status 130).
    Interrupted,
}

impl AppError {
    pub fn exit_code(&self) -> u8 {
        match self {
            AppError::Config(_) | AppError::Usage(_) => 2,
            AppError::Model(_) | AppError::Export(_) | AppError::Io(_) => 1,
            AppError::Interrupted => 130,
        }
    }
}

impl std::fmt::Display for AppError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AppError::Config(e) => write!(f, "{e}"),
            AppError::Usage(e) | AppError::Io(e) => write!(f, "{e}"),
            AppError::Model(e) => write!(f, "{e}"),
            AppError::Export(e) => write!(f, "{e}"),
            AppError::Interrupted => write!(f, "interrupted; no output file written"),
        }
    }
}

impl From<ConfigError> for AppError {
    fn from(e: ConfigError) -> Self {
        AppError::Config(e)
    }
}
impl From<ModelError> for AppError {
    fn from(e: ModelError) -> Self {
        AppError::Model(e)
    }
}
impl From<flexarm_setup::sweep::PlanError> for AppError {
    fn from(e: flexarm_setup::sweep::PlanError) -> Self {
        use flexarm_setup::sweep::PlanError;
        match e {
            PlanError::Config(c) => AppError::Config(c),
            PlanError::Usage(u) => AppError::Usage(u),
            PlanError::Model(m) => AppError::Model(m),
        }
    }
}
impl From<ExportError> for AppError {
    fn from(e: ExportError) -> Self {
        AppError::Export(e)
    }
}

/// Writes one line to stderr. A stderr that cannot be written (closed,
/// full) loses the line; it is not worth a panic or a changed exit status.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), "{}", $crate::config::printable(&format!($($arg)*)));
    }};
}
pub(crate) use say;

/// `items` without repeats, in their first order.
fn unique<T: PartialEq + Copy>(items: &[T]) -> Vec<T> {
    let mut out = Vec::with_capacity(items.len());
    for x in items {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    // A file-size limit (`ulimit -f`) is a write error, not a kill: with
    // SIGXFSZ caught, the write that passes the limit fails with EFBIG and
    // the command's own error path removes what it staged and its lock.
    let _ = signal_hook::flag::register(
        signal_hook::consts::SIGXFSZ,
        std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
    );
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return clap_exit(&e),
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            say!("flexarm: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// clap's own outcome: help and version on stdout, a write that fails
/// (`--help >/dev/full`) an error with status 1; a usage error on stderr
/// with its control characters escaped (it echoes the arguments), status
/// 2.
fn clap_exit(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    let text = e.render().to_string();
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let mut out = std::io::stdout().lock();
            match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(err) => {
                    say!("flexarm: error: cannot write the help to standard output: {err}");
                    ExitCode::from(1)
                }
            }
        }
        _ => {
            let _ = write!(std::io::stderr(), "{}", crate::config::printable(&text));
            ExitCode::from(2)
        }
    }
}

/// `flexarm fmu`: the unit of the scenario (overrides applied) on `bc`.
fn write_fmu(
    scenario: &ScenarioArgs,
    bc: BoundaryCondition,
    out: &Path,
    force: bool,
) -> Result<(), AppError> {
    let (text, source) = crate::config::read_scenario(scenario.config.as_deref())?;
    let text = if scenario.set.is_empty() {
        text
    } else {
        crate::config::scenario_file(&text, &source, &scenario.set)?
    };
    let s = crate::config::parse(&text, &source, &[])?;
    flexarm_fmu::describe::describe(&s, &text, bc).map_err(|e| AppError::Usage(format!("fmu: {e}")))?;
    if out.is_dir() {
        return Err(AppError::Usage(format!(
            "--out {} is a directory; name the .fmu file",
            out.display()
        )));
    }
    if out.exists() && !force {
        return Err(AppError::Usage(format!(
            "{} exists; use --force to overwrite",
            out.display()
        )));
    }
    let here: Vec<PathBuf> = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
        .into_iter()
        .collect();
    let library = flexarm_fmu::archive::locate(&here).map_err(AppError::Io)?;
    let d = flexarm_fmu::archive::write(&text, &source, bc, &library, out).map_err(AppError::Io)?;
    say!(
        "wrote {} (FMI 2.0 co-simulation, {bc}: {} inputs, {} outputs, {} parameters, sampled every {} s)",
        crate::config::shown_path(out),
        d.of(flexarm_fmu::describe::Causality::Input).count(),
        d.of(flexarm_fmu::describe::Causality::Output).count(),
        d.of(flexarm_fmu::describe::Causality::Parameter).count(),
        d.dt
    );
    Ok(())
}

fn stdout_write(f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), AppError> {
    // A progress line on the same terminal goes first.
    progress::clear();
    let stdout = std::io::stdout();
    let mut lock = std::io::BufWriter::new(stdout.lock());
    match f(&mut lock).and_then(|()| lock.flush()) {
        Ok(()) => Ok(()),
        // A closed pipe (`| head`) is not an error of ours.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(AppError::Io(format!("stdout: {e}"))),
    }
}

pub fn run(cli: Cli) -> Result<(), AppError> {
    match cli.command {
        None => tui(&cli.scenario, &cli.tui),
        Some(Command::Tui { scenario, tui: args }) => tui(&scenario, &args),
        Some(Command::Modes { scenario, bc, json }) => {
            let s = scenario.load()?;
            export::clean_up_on_signals()?;
            let modes = {
                let _progress = progress::Progress::spinner("modes");
                mode_table(&s, &bc.list())?
            };
            if json {
                stdout_write(|w| export::write_json(&modes, w))
            } else {
                print_modes(&s, &modes)
            }
        }
        Some(Command::Run {
            scenario,
            out,
            bc,
            format,
            plots,
            force,
        }) => {
            // `--format csv,csv` writes each file once.
            let (format, plots) = (unique(&format), unique(&plots));
            let s = scenario.load()?;
            if out.as_os_str() == "-" {
                let bcs = bc.list();
                if bcs.len() != 1 || format != [DataFormat::Csv] || !plots.is_empty() {
                    return Err(AppError::Usage(
                        "--out - writes one CSV to stdout: give --bc pinned-free or --bc clamped-free, \
and no --plots or other --format"
                            .into(),
                    ));
                }
                // Streamed: rows go out as they are computed.
                export::clean_up_on_signals()?;
                let mut engine = crate::engine::build(&s, bcs[0])?;
                let total = s.samples();
                let mut failure = None;
                let written = stdout_write(|w| {
                    // (No bar where the rows go to the same terminal.)
                    let progress = (!std::io::IsTerminal::is_terminal(&std::io::stdout()))
                        .then(|| progress::Progress::counted("run", total as u64, "samples"));
                    let mut csv = export::stream::CsvStream::new(w, &engine.new_response(0))?;
                    let mut done = 0;
                    while done < total {
                        match engine.run(pipeline::STREAM_CHUNK.min(total - done)) {
                            Ok(chunk) => {
                                csv.push(&chunk)?;
                                done += chunk.len();
                                if let Some(p) = &progress {
                                    p.inc(chunk.len() as u64);
                                }
                            }
                            Err(e) => {
                                failure = Some(e);
                                break;
                            }
                        }
                    }
                    csv.finish().map(drop)
                });
                return match failure {
                    Some(e) => Err(e.into()),
                    None => written,
                };
            }
            let files = run_to_dir(&s, &bc.list(), &out, &format, &plots, force)?;
            for f in files {
                say!("wrote {}", crate::config::shown_path(&f));
            }
            Ok(())
        }
        Some(Command::Fmu {
            scenario,
            bc,
            out,
            force,
        }) => write_fmu(&scenario, bc.into(), &out, force),
        Some(Command::Statespace { scenario, bc, json }) => {
            let s = scenario.load()?;
            let bc: BoundaryCondition = bc.into();
            export::clean_up_on_signals()?;
            let ss = {
                let _progress = progress::Progress::spinner("statespace");
                StateSpaceJson::from(linear_state_space(&s, bc, "statespace")?)
            };
            if json {
                stdout_write(|w| export::write_json(&ss, w))
            } else {
                stdout_write(|w| {
                    writeln!(
                        w,
                        "{} state space of {}: {} states, {} inputs, {} outputs",
                        bc,
                        s.name,
                        ss.states.len(),
                        ss.inputs.len(),
                        ss.outputs.len()
                    )?;
                    writeln!(w, "states:  {}", ss.states.join(" "))?;
                    writeln!(w, "inputs:  {}", ss.inputs.join(" "))?;
                    writeln!(w, "outputs: {}", ss.outputs.join(" "))?;
                    writeln!(w, "(add --json for the matrices)")
                })
            }
        }
        Some(Command::Completions { shell }) => {
            // Generated into memory first: clap_complete panics on a write
            // error (a closed pipe, a full disk) instead of returning it.
            let mut cmd = <Cli as clap::CommandFactory>::command();
            let mut text = Vec::new();
            clap_complete::generate(shell, &mut cmd, "flexarm", &mut text);
            stdout_write(|w| w.write_all(&text))
        }
        Some(Command::Man) => stdout_write(|w| {
            let cmd = <Cli as clap::CommandFactory>::command();
            clap_mangen::Man::new(cmd).render(w)
        }),
        Some(Command::Sweep {
            action: Some(SweepAction::Merge { files, out, force }),
            ..
        }) => sweep::merge(&files, &out, force),
        Some(Command::Sweep {
            action: None,
            scenario,
            vary,
            out,
            force,
            quiet,
            shard,
            bc,
        }) => {
            let shard = shard
                .as_deref()
                .map(sweep::parse_shard)
                .transpose()
                .map_err(AppError::Usage)?;
            let out = out.ok_or_else(|| AppError::Usage("sweep needs --out FILE.csv".into()))?;
            sweep::run(
                &scenario.config,
                &scenario.set,
                &vary,
                &out,
                force,
                quiet,
                shard,
                bc.list(),
            )
        }
        Some(Command::Design { what }) => {
            export::clean_up_on_signals()?;
            let _progress = progress::Progress::spinner("design");
            design::run(what)
        }
        Some(Command::Fit {
            scenario,
            data,
            free,
            signals,
            bc,
            offset,
            frequencies,
            damping_ratios,
            spectral_peaks,
            json,
            out,
            force,
            quiet,
        }) => fit::run(&fit::Options {
            scenario: &scenario,
            bc: bc.into(),
            data: data.as_deref(),
            free: &free,
            signals: &signals,
            offset: offset.as_deref(),
            frequencies: &frequencies,
            damping_ratios: &damping_ratios,
            spectral_peaks,
            json,
            out: out.as_deref(),
            force,
            quiet,
        }),
        Some(Command::Locus {
            scenario,
            out,
            kp,
            kd,
            kd_ratio,
            plots,
            force,
        }) => {
            let s = scenario.load()?;
            let rate = locus::rate_gain(kd, kd_ratio).map_err(AppError::Usage)?;
            let formats: Vec<_> = unique(&plots).into_iter().map(Into::into).collect();
            let files = locus::run(&s, kp.as_deref(), rate, &out, &formats, force)?;
            for f in files {
                say!("wrote {}", crate::config::shown_path(&f));
            }
            Ok(())
        }
        Some(Command::Report { scenario, out, force }) => {
            let s = scenario.load()?;
            // The report compares variants of a linear arm: the models whose
            // state space exists.
            linear_state_space(&s, BoundaryCondition::PinnedFree, "report")?;
            let files = {
                let _progress = progress::Progress::spinner("report");
                report::write(&s, &out, force)?
            };
            for f in files {
                say!("wrote {}", crate::config::shown_path(&f));
            }
            Ok(())
        }
        Some(Command::Check { file, scenario }) => {
            if file.is_some() && scenario.config.is_some() {
                return Err(AppError::Usage(
                    "check takes the scenario file once: as FILE or as --config FILE".into(),
                ));
            }
            let s = crate::config::load(file.as_deref().or(scenario.config.as_deref()), &scenario.set)?;
            let mut model = crate::engine::build(&s, BoundaryCondition::PinnedFree)?.describe();
            // What differs between the conditions (the retained modes).
            if let Ok(clamped) = crate::engine::build(&s, BoundaryCondition::ClampedFree) {
                for line in clamped.describe() {
                    if !model.contains(&line) {
                        model.push(line);
                    }
                }
            }
            stdout_write(|w| describe(&s, &model, w))
        }
    }
}

fn tui(scenario: &ScenarioArgs, args: &TuiArgs) -> Result<(), AppError> {
    use std::io::IsTerminal;
    if args.print_settings {
        return stdout_write(|w| w.write_all(crate::tui::settings::TEMPLATE.as_bytes()));
    }
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        return Err(AppError::Usage(
            "the dashboard needs a terminal (stdin and stdout are not both a TTY). Without one, use the \
headless commands: `flexarm modes`, `flexarm run --out DIR`, `flexarm statespace --bc ... --json` \
(see `flexarm --help`)"
                .into(),
        ));
    }
    let (text, name) = crate::config::read_scenario(scenario.config.as_deref())?;
    // Checked here, so that a bad scenario is a config error (its exit status).
    crate::config::parse(&text, &name, &scenario.set)?;
    let source = crate::tui::params::Source {
        text,
        name,
        overrides: scenario.set.clone(),
    };
    let opts = crate::tui::Options {
        theme: args.theme.clone(),
        fps: args.fps,
        marker: args.marker.clone(),
        window: args.window,
        mouse: !args.no_mouse,
        measured: args.measured.clone(),
        follow: args.follow,
    };
    let (app, fps) = crate::tui::build_app(source, &opts).map_err(AppError::Usage)?;
    crate::tui::run(app, fps).map_err(AppError::Io)
}

#[derive(Debug, Serialize)]
pub struct ModeList {
    pub modes: Vec<Mode>,
}

/// The modes of each condition asked for, in order: a JSON object keyed
/// by [`BoundaryCondition::key`] (`{"pinned_free": {"modes": [...]}, ...}`).
pub struct ModeTable(Vec<(BoundaryCondition, ModeList)>);

impl Serialize for ModeTable {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (bc, list) in &self.0 {
            map.serialize_entry(&bc.key(), list)?;
        }
        map.end()
    }
}

fn mode_table(s: &Scenario, bcs: &[BoundaryCondition]) -> Result<ModeTable, AppError> {
    let engines = crate::study::engines(s, bcs)?;
    Ok(ModeTable(
        engines
            .iter()
            .map(|e| {
                (
                    e.bc(),
                    ModeList {
                        modes: e.modes().to_vec(),
                    },
                )
            })
            .collect(),
    ))
}

/// The physical state space of `bc`, or a usage error naming `what` for
/// a model that has none.
fn linear_state_space(
    s: &Scenario,
    bc: BoundaryCondition,
    what: &str,
) -> Result<crate::statespace::StateSpace, AppError> {
    crate::engine::build(s, bc)?.state_space().map_err(|e| match e {
        ModelError::Unsupported(why) => AppError::Usage(format!("{}: {what} {why}", s.source)),
        other => other.into(),
    })
}

/// Runs into `dir`; a folder this run created is removed again when the
/// run fails (it is then empty: nothing half-written is left).
fn run_to_dir(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    dir: &Path,
    formats: &[DataFormat],
    plots: &[PlotFormat],
    force: bool,
) -> Result<Vec<PathBuf>, AppError> {
    let created = !dir.exists();
    let result = run_into_dir(s, bcs, dir, formats, plots, force);
    if result.is_err() && created {
        // Only an empty folder goes (`remove_dir` refuses any other).
        let _ = std::fs::remove_dir(dir);
    }
    result
}

fn run_into_dir(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    dir: &Path,
    formats: &[DataFormat],
    plots: &[PlotFormat],
    force: bool,
) -> Result<Vec<PathBuf>, AppError> {
    // From here a signal removes what this run has staged.
    export::clean_up_on_signals()?;
    export::prepare_dir(dir).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    // One writer per folder.
    let _lock = export::DirLock::acquire(dir).map_err(AppError::Usage)?;
    let mut targets: Vec<PathBuf> = Vec::new();
    for bc in bcs {
        for f in formats {
            targets.push(f.file(dir, *bc));
        }
    }
    targets.push(dir.join("summary.json"));
    if !force {
        if let Some(t) = targets.iter().find(|t| t.exists()) {
            return Err(AppError::Usage(format!(
                "{} exists; use --force to overwrite",
                t.display()
            )));
        }
    }
    let mut summary = RunSummary::new(s);
    // Every condition at once, each streaming its files as it computes.
    let streamed = {
        let progress = progress::Progress::counted("run", (s.samples() * bcs.len()) as u64, "samples");
        pipeline::run(s, bcs, dir, formats, &progress)?
    };
    let mut batch = Batch::new();
    let mut traces = Vec::new();
    for c in streamed {
        for (tmp, target) in c.files {
            batch.stage_written(tmp, &target);
        }
        let bc = c.traces.bc;
        let bs = BcSummary::new(
            bc,
            c.traces.modes.clone(),
            c.joints,
            c.integration,
            c.control,
            c.residual,
        );
        for w in &bs.warnings {
            eprintln!("warning: {w}");
        }
        summary.set(bc, bs);
        traces.push(c.traces);
    }
    batch.stage(&dir.join("summary.json"), |w| export::write_json(&summary, w))?;
    if !plots.is_empty() {
        for (stem, fig) in study::figures(s, &traces) {
            for p in plots {
                let format = crate::export::plots::Format::from(*p);
                let target = dir.join(format!("{stem}.{}", format.ext()));
                if !force && target.exists() {
                    return Err(AppError::Usage(format!(
                        "{} exists; use --force to overwrite",
                        target.display()
                    )));
                }
                let tmp = crate::export::plots::render_staged(&fig, &target, format).map_err(AppError::Io)?;
                batch.stage_written(tmp, &target);
            }
        }
    }
    Ok(batch.commit()?)
}

/// A data file of a streamed run being written.
enum Sink {
    Csv(Box<export::stream::CsvStream<export::stream::Staging>>),
    /// The NPY writer owns a second handle on the staged file; the array
    /// must hold this many bytes.
    Npy(
        export::stream::Staging,
        export::stream::NpyStream<std::io::BufWriter<std::fs::File>>,
        u64,
    ),
    Json(export::stream::Staging, export::stream::JsonStream),
}

/// The data files of one condition of a streamed run, in the order of
/// `--format`.
struct RunFiles {
    sinks: Vec<(PathBuf, Sink)>,
}

impl RunFiles {
    /// Staged files of `formats` for responses shaped like `like`, `total`
    /// samples long.
    fn open(
        dir: &Path,
        bc: BoundaryCondition,
        formats: &[DataFormat],
        like: &crate::sim::Response,
        total: usize,
    ) -> Result<RunFiles, AppError> {
        use crate::export::stream::{CsvStream, JsonStream, NpyStream, Staging};
        let mut sinks = Vec::new();
        for f in formats {
            let target = f.file(dir, bc);
            let opened = || -> std::io::Result<Sink> {
                let staging = Staging::new(&target).map_err(export_io)?;
                Ok(match f {
                    DataFormat::Csv => Sink::Csv(Box::new(CsvStream::new(staging, like)?)),
                    DataFormat::Npy => {
                        let w = NpyStream::new(staging.shared()?, like, total)?;
                        let bytes = (total * (like.columns.len() + 2) * 8) as u64;
                        Sink::Npy(staging, w, bytes)
                    }
                    DataFormat::Json => Sink::Json(staging, JsonStream::new(dir, like)?),
                })
            };
            let sink = opened().map_err(|e| file_error(&target, &e))?;
            sinks.push((target, sink));
        }
        Ok(RunFiles { sinks })
    }

    /// Appends the samples of `r` to every file.
    fn push(&mut self, r: &crate::sim::Response) -> Result<(), AppError> {
        for (target, sink) in &mut self.sinks {
            match sink {
                Sink::Csv(w) => w.push(r),
                Sink::Npy(_, w, _) => w.push(r),
                Sink::Json(_, w) => w.push(r),
            }
            .map_err(|e| file_error(target, &e))?;
        }
        Ok(())
    }

    /// Ends every file, flushed and synced: `(temporary path, target)`s
    /// for [`Batch::stage_written`].
    fn close(self) -> Result<Vec<(tempfile::TempPath, PathBuf)>, AppError> {
        let mut files = Vec::new();
        for (target, sink) in self.sinks {
            let staged = match sink {
                Sink::Csv(w) => w.finish().map_err(|e| file_error(&target, &e))?.close()?,
                Sink::Npy(staging, w, bytes) => {
                    w.finish().map_err(|e| file_error(&target, &e))?;
                    staging.close_sized(bytes)?
                }
                Sink::Json(mut staging, w) => {
                    w.finish(&mut staging).map_err(|e| file_error(&target, &e))?;
                    staging.close()?
                }
            };
            files.push(staged);
        }
        Ok(files)
    }
}

/// An I/O error of the data file `path`.
fn file_error(path: &Path, e: &std::io::Error) -> AppError {
    AppError::Export(ExportError {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// An export error carried as an I/O error (its message kept) until
/// [`file_error`] names the file again.
fn export_io(e: ExportError) -> std::io::Error {
    std::io::Error::other(e.message)
}

fn print_modes(s: &Scenario, m: &ModeTable) -> Result<(), AppError> {
    stdout_write(|w| {
        writeln!(w, "{} ({})", s.name, s.source)?;
        write!(w, "{:>5}", "")?;
        for (bc, _) in &m.0 {
            write!(w, "  {:>24}", bc.name())?;
        }
        writeln!(w)?;
        write!(w, "{:>5}", "mode")?;
        for _ in &m.0 {
            write!(w, "  {:>12} {:>11}", "f [Hz]", "zeta")?;
        }
        writeln!(w)?;
        let cell = |mode: Option<&Mode>| match mode {
            None => format!("{:>24}", ""),
            Some(m) if m.rigid => format!("{:>12} {:>11}", "rigid", "-"),
            Some(m) if m.time_constants_s.is_some() => {
                format!("{:>12} {:>11}", hz_text(m.frequency_hz), "overdamped")
            }
            Some(m) => format!("{:>12} {:>11.5}", hz_text(m.frequency_hz), m.damping_ratio),
        };
        let longest = m.0.iter().map(|(_, l)| l.modes.len()).max().unwrap_or(0);
        let rows = 10.min(longest);
        for i in 0..rows {
            write!(w, "{:>5}", i + 1)?;
            for (_, l) in &m.0 {
                write!(w, "  {}", cell(l.modes.get(i)))?;
            }
            writeln!(w)?;
        }
        // An overdamped mode's two real poles, as time constants.
        for i in 0..rows {
            for (bc, l) in &m.0 {
                if let Some([slow, fast]) = l.modes.get(i).and_then(|m| m.time_constants_s) {
                    writeln!(
                        w,
                        "mode {} ({}): overdamped, two real poles, time constants {} and {}",
                        i + 1,
                        bc.name(),
                        seconds_text(slow),
                        seconds_text(fast)
                    )?;
                }
            }
        }
        let counts: Vec<String> = m.0.iter().map(|(_, l)| l.modes.len().to_string()).collect();
        let retained: Vec<usize> =
            m.0.iter()
                .map(|(_, l)| l.modes.iter().filter(|m| m.retained).count())
                .collect();
        if m.0.iter().zip(&retained).all(|((_, l), r)| *r == l.modes.len()) {
            writeln!(
                w,
                "(first {rows} of {} modes; --json for all)",
                counts.join(" / ")
            )
        } else {
            let kept: Vec<String> = retained.iter().map(ToString::to_string).collect();
            writeln!(
                w,
                "(first {rows} of {} modes found, {} retained in the time response; --json for all)",
                counts.join(" / "),
                kept.join(" / ")
            )
        }
    })
}

/// A frequency with four decimals, or four significant digits below 0.1
/// Hz (a soft servo's 1.060e-4 Hz is not `0.0001`).
fn hz_text(f: f64) -> String {
    if f == 0.0 || f.abs() >= 0.1 {
        format!("{f:.4}")
    } else {
        format!("{f:.3e}")
    }
}

/// A time constant in the unit that keeps it between 1 and 1000, four
/// significant digits (`81.27 ms`, `2.190 us`).
fn seconds_text(t: f64) -> String {
    let (value, unit) = if !t.is_finite() || t.abs() >= 1.0 {
        (t, "s")
    } else if t.abs() >= 1e-3 {
        (t * 1e3, "ms")
    } else {
        (t * 1e6, "us")
    };
    let digits = if value.abs() >= 100.0 {
        1
    } else if value.abs() >= 10.0 {
        2
    } else {
        3
    };
    format!("{value:.digits$} {unit}")
}

fn describe(s: &Scenario, model: &[String], w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(w, "{}: valid scenario \"{}\"", s.source, s.name)?;
    let arm = &s.arm;
    writeln!(
        w,
        "arm: {} link(s), {:.4} m long, moving mass {:.4} kg",
        arm.joint_count(),
        arm.length(),
        arm.total_mass()
    )?;
    for (i, l) in arm.links().iter().enumerate() {
        writeln!(
            w,
            "  link {}: L = {} m, {} elements, EI = {:.5e} N m^2, m = {:.5e} kg/m",
            i + 1,
            l.length,
            l.elements,
            l.section.flexural_rigidity,
            l.section.mass_per_length
        )?;
    }
    for (i, j) in arm.joints().iter().enumerate() {
        writeln!(
            w,
            "  joint {}: gear {}:1, J_h = {:.4e} kg m^2, b_h = {:.4e} N m s/rad, motor mass {} kg",
            i + 1,
            j.gear_ratio,
            j.reflected_inertia(),
            j.reflected_friction(),
            j.mass
        )?;
        if j.servo != crate::model::Servo::default() {
            writeln!(
                w,
                "    servo: kp = {} N m/rad, kd = {} N m s/rad (the servo condition; the nonlinear model's pinned-free joint)",
                j.servo.kp, j.servo.kd
            )?;
        }
    }
    let p = arm.payload;
    writeln!(
        w,
        "payload: {} (mass {} kg, inertia {} kg m^2)",
        if p.enabled { "on" } else { "off" },
        p.mass,
        p.inertia
    )?;
    let d = arm.damping;
    let st = match d.structural {
        crate::model::Structural::ModalRatio(z) => format!("modal ratio {z}"),
        crate::model::Structural::Rayleigh { alpha, beta } => {
            format!("Rayleigh alpha {alpha} 1/s, beta {beta} s")
        }
    };
    writeln!(
        w,
        "damping: {} ({st}, plus hub friction)",
        if d.enabled { "on" } else { "off" }
    )?;
    writeln!(w, "excitation: {}", s.excitation)?;
    for line in model {
        writeln!(w, "{line}")?;
    }
    writeln!(
        w,
        "simulation: {} s at {} s ({} samples)",
        s.duration,
        s.sample_interval,
        s.samples()
    )
}

#[derive(Debug, Serialize)]
struct StateSpaceJson {
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    c: Vec<Vec<f64>>,
    d: Vec<Vec<f64>>,
    states: Vec<String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

impl From<crate::statespace::StateSpace> for StateSpaceJson {
    fn from(s: crate::statespace::StateSpace) -> Self {
        StateSpaceJson {
            a: rows(&s.a),
            b: rows(&s.b),
            c: rows(&s.c),
            d: rows(&s.d),
            states: s.states,
            inputs: s.inputs,
            outputs: s.outputs,
        }
    }
}
