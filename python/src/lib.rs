//! `flexarm._flexarm`: the native part of the Python package. It binds the
//! core's model interface (`flexarm_core::study`, `flexarm_core::engine`)
//! and the library layer's scenario files (`flexarm_setup::config`) and
//! sweep plans (`flexarm_setup::sweep::Plan`); it links no terminal code.
//! The Python API (`flexarm/__init__.py`) wraps it. Long computations run
//! with the GIL released.

// PyO3 extracts a function's arguments as owned values (`Vec<String>`,
// `PathBuf`): taking them by value is the binding's shape, not a copy.
#![allow(clippy::needless_pass_by_value)]

use flexarm_core::error::ModelError;
use flexarm_core::model::BoundaryCondition;
use flexarm_core::{control, engine, modal, scenario, study};
use flexarm_setup::config::{self, ConfigError};
use flexarm_setup::design;
use flexarm_setup::summary::BcSummary;
use flexarm_setup::sweep::{Plan, PlanError};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The Python exceptions, named as the package exports them
/// (`flexarm.ConfigError`, `flexarm.ModelError`) so that tracebacks show
/// those names.
mod exc {
    use pyo3::exceptions::{PyRuntimeError, PyValueError};
    pyo3::create_exception!(
        flexarm,
        ConfigError,
        PyValueError,
        "A scenario that is not valid: `args` is `(message, key)`, `key` the scenario key at fault (or None)."
    );
    pyo3::create_exception!(flexarm, ModelError, PyRuntimeError, "A model that cannot be built or run (a mass matrix that is not positive definite, a run that diverged, ...).");
}

/// The scenario key a config error names, when it names one.
fn error_key(e: &ConfigError) -> Option<String> {
    match e {
        ConfigError::Invalid { key, .. } => Some(key.clone()),
        ConfigError::Override { arg, .. } => Some(
            arg.split_once('=')
                .map_or(arg.as_str(), |(k, _)| k)
                .trim()
                .to_string(),
        ),
        ConfigError::Read { .. } | ConfigError::Syntax { .. } => None,
    }
}

fn config_err(e: &ConfigError) -> PyErr {
    exc::ConfigError::new_err((e.to_string(), error_key(e)))
}

fn model_err(e: &ModelError) -> PyErr {
    match e {
        // A run too large to hold is Python's MemoryError, raised before
        // it starts (the interpreter is not aborted).
        ModelError::OutOfMemory(_) => pyo3::exceptions::PyMemoryError::new_err(e.to_string()),
        _ => exc::ModelError::new_err(e.to_string()),
    }
}

/// A refused design: a bad argument is a ValueError, a condition with no
/// design model the model's error, an unsolvable Riccati equation a
/// RuntimeError.
fn design_err(e: &design::DesignError) -> PyErr {
    match e {
        design::DesignError::Argument(m) => PyValueError::new_err(m.clone()),
        design::DesignError::Model(m) => model_err(m),
        design::DesignError::Unsolvable(m) => PyRuntimeError::new_err(m.clone()),
    }
}

fn plan_err(e: &PlanError) -> PyErr {
    match e {
        PlanError::Config(c) => config_err(c),
        PlanError::Model(m) => model_err(m),
        PlanError::Usage(u) => PyValueError::new_err(u.clone()),
    }
}

/// A validated scenario: the TOML text it came from, where from, and the
/// `--set` overrides applied to it.
#[pyclass(module = "flexarm._flexarm", frozen)]
#[derive(Clone)]
struct Scenario {
    text: String,
    source: String,
    overrides: Vec<String>,
    inner: scenario::Scenario,
}

impl Scenario {
    fn parse(text: String, source: String, overrides: Vec<String>) -> PyResult<Scenario> {
        let inner = config::parse(&text, &source, &overrides).map_err(|e| config_err(&e))?;
        Ok(Scenario {
            text,
            source,
            overrides,
            inner,
        })
    }
}

#[pymethods]
impl Scenario {
    /// Reads a scenario file (TOML), as `flexarm --config FILE` does.
    #[staticmethod]
    fn from_toml(path: std::path::PathBuf) -> PyResult<Scenario> {
        let (text, source) = config::read_scenario(Some(&path)).map_err(|e| config_err(&e))?;
        Scenario::parse(text, source, Vec::new())
    }

    /// The built-in default scenario (the three-link lab arm).
    #[staticmethod]
    fn default() -> PyResult<Scenario> {
        Scenario::parse(
            config::DEFAULT_SCENARIO.into(),
            config::DEFAULT_SOURCE.into(),
            Vec::new(),
        )
    }

    /// A scenario shipped with flexarm (configs/NAME.toml): `default`,
    /// `single-link`, `nonlinear-move`, `large-deflection`, `paper-tables`.
    #[staticmethod]
    fn example(name: &str) -> PyResult<Scenario> {
        let text = match name {
            "default" => config::DEFAULT_SCENARIO,
            "single-link" => include_str!("../../configs/single-link.toml"),
            "nonlinear-move" => include_str!("../../configs/nonlinear-move.toml"),
            "large-deflection" => include_str!("../../configs/large-deflection.toml"),
            "paper-tables" => include_str!("../../configs/paper-tables.toml"),
            other => {
                return Err(PyValueError::new_err(format!(
                    "example {other:?}: one of \"default\", \"single-link\", \"nonlinear-move\", \"large-deflection\", \"paper-tables\""
                )))
            }
        };
        Scenario::parse(text.into(), format!("configs/{name}.toml"), Vec::new())
    }

    /// The scenario as a TOML file, its overrides applied (what
    /// `flexarm run --config` reads back to the same scenario).
    fn to_toml(&self) -> PyResult<String> {
        config::scenario_file(&self.text, &self.source, &self.overrides).map_err(|e| config_err(&e))
    }

    /// The scenario's tables as Python dicts and lists (the keys the file
    /// sets, overrides applied; what is not set keeps its default).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = self.to_toml()?;
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| PyValueError::new_err(e.to_string()))?;
        toml_to_py(py, &toml::Value::Table(table))
    }

    /// A scenario from dicts and lists of the file's tables (as `to_dict`
    /// gives them), checked as a file is.
    #[staticmethod]
    #[pyo3(signature = (tables, source = "<dict>"))]
    fn from_dict(tables: &Bound<'_, PyAny>, source: &str) -> PyResult<Scenario> {
        let toml::Value::Table(table) = py_to_toml(tables, "")? else {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "from_dict takes a dict of the scenario's tables",
            ));
        };
        let text = toml::to_string(&table).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Scenario::parse(text, source.into(), Vec::new())
    }

    /// Scenario text from a string; `source` names it in messages.
    #[staticmethod]
    #[pyo3(signature = (text, source = "<string>"))]
    fn from_str(text: String, source: &str) -> PyResult<Scenario> {
        Scenario::parse(text, source.into(), Vec::new())
    }

    /// The same scenario with `KEY=VALUE` overrides (the `--set` keys and
    /// values as TOML text), checked as the command line checks them.
    fn with_overrides(&self, overrides: Vec<String>) -> PyResult<Scenario> {
        let mut all = self.overrides.clone();
        all.extend(overrides);
        Scenario::parse(self.text.clone(), self.source.clone(), all)
    }

    /// Its title.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// Where it came from (with its overrides).
    #[getter]
    fn source(&self) -> String {
        self.inner.source.clone()
    }
    /// The `--set` overrides applied.
    #[getter]
    fn overrides(&self) -> Vec<String> {
        self.overrides.clone()
    }
    /// The scenario text (TOML) before the overrides.
    #[getter]
    fn text(&self) -> String {
        self.text.clone()
    }
    /// Number of joints (= links).
    #[getter]
    fn joints(&self) -> usize {
        self.inner.arm.joint_count()
    }
    /// Simulated time, s.
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration
    }
    /// Sample interval, s.
    #[getter]
    fn sample_interval(&self) -> f64 {
        self.inner.sample_interval
    }
    /// Samples of a run, `t = 0` included.
    #[getter]
    fn samples(&self) -> usize {
        self.inner.samples()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}, {} joint(s), {} s at {} s)",
            self.inner.name,
            self.joints(),
            self.inner.duration,
            self.inner.sample_interval
        )
    }

    /// Pickled as its text, source and overrides (for worker processes).
    fn __reduce__(slf: &Bound<'_, Self>) -> PyResult<(Py<PyAny>, Parts)> {
        let py = slf.py();
        let s = slf.get();
        let rebuild = py.import("flexarm._flexarm")?.getattr("_scenario")?.unbind();
        Ok((rebuild, (s.text.clone(), s.source.clone(), s.overrides.clone())))
    }
}

/// A scenario as `(text, source, overrides)`.
type Parts = (String, String, Vec<String>);

/// Rebuilds a pickled scenario.
#[pyfunction]
fn _scenario(text: String, source: String, overrides: Vec<String>) -> PyResult<Scenario> {
    Scenario::parse(text, source, overrides)
}

/// A TOML value as a Python object (tables as dicts, arrays as lists).
fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    use pyo3::IntoPyObjectExt as _;
    Ok(match v {
        toml::Value::String(x) => x.into_bound_py_any(py)?,
        toml::Value::Integer(x) => x.into_bound_py_any(py)?,
        toml::Value::Float(x) => x.into_bound_py_any(py)?,
        toml::Value::Boolean(x) => x.into_bound_py_any(py)?,
        toml::Value::Datetime(x) => x.to_string().into_bound_py_any(py)?,
        toml::Value::Array(xs) => {
            let items = xs
                .iter()
                .map(|x| toml_to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, toml_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A Python object of a scenario's tables as a TOML value: dicts, lists
/// and tuples, str, bool, int and float (numpy scalars by their value).
fn py_to_toml(v: &Bound<'_, PyAny>, at: &str) -> PyResult<toml::Value> {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyString, PyTuple};
    let bad = || {
        pyo3::exceptions::PyTypeError::new_err(format!(
            "{}: {} is not a TOML value (a dict, list, str, bool, int or float)",
            if at.is_empty() { "the scenario" } else { at },
            v.get_type()
                .name()
                .map_or_else(|_| "?".to_string(), |n| n.to_string())
        ))
    };
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| bad())?;
            let here = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            t.insert(k, py_to_toml(&x, &here)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .enumerate()
            .map(|(i, x)| py_to_toml(&x?, &format!("{at}[{}]", i + 1)))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    // numpy scalars and other numbers: by their float value.
    if let Ok(x) = v.call_method0("__float__").and_then(|f| f.extract::<f64>()) {
        return Ok(toml::Value::Float(x));
    }
    Err(bad())
}

/// `"both"`, `"all"` (pinned-free, servo, clamped-free) or one condition
/// by name (`"pinned-free"`, `"clamped-free"`, `"servo"`; underscores for
/// dashes accepted).
fn conditions(bc: &str) -> PyResult<Vec<BoundaryCondition>> {
    match bc.replace('_', "-").as_str() {
        "both" => Ok(BoundaryCondition::BOTH.to_vec()),
        "all" => Ok(BoundaryCondition::ALL.to_vec()),
        other => BoundaryCondition::from_name(other)
            .map(|b| vec![b])
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "bc = {other:?}: one of \"both\", \"all\", \"pinned-free\", \"clamped-free\", \"servo\""
                ))
            }),
    }
}

/// The one condition a function of one condition takes.
fn one_condition(bc: &str, function: &str) -> PyResult<BoundaryCondition> {
    match conditions(bc)?[..] {
        [bc] => Ok(bc),
        _ => Err(PyValueError::new_err(format!(
            "{function} takes one condition: \"pinned-free\", \"clamped-free\" or \"servo\""
        ))),
    }
}

/// Runs `work` on another thread with the GIL released, while this one
/// (Python's main thread, where signals are seen) looks for Ctrl-C every
/// 20 ms: then `work`'s stop flag is set, and once it has returned the
/// KeyboardInterrupt is raised. A `work` that looks at its flag between
/// chunks ends within one chunk of Ctrl-C.
fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(&std::sync::atomic::AtomicBool) -> T + Send,
) -> PyResult<T> {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut interrupt = None;
    let out = py.detach(|| {
        std::thread::scope(|scope| {
            let job = scope.spawn(|| work(&stop));
            while !job.is_finished() {
                #[allow(clippy::redundant_closure_for_method_calls)]
                // (the method path is not general enough over the lifetime)
                if let Err(e) = Python::attach(|py| py.check_signals()) {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    interrupt = Some(e);
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            job.join()
        })
    });
    match (out, interrupt) {
        (_, Some(e)) => Err(e),
        (Ok(v), None) => Ok(v),
        (Err(_), None) => Err(PyRuntimeError::new_err("the computation panicked")),
    }
}

/// Poles `(re, im)` as a complex numpy array.
fn complex_poles<'py>(py: Python<'py>, poles: &[(f64, f64)]) -> Bound<'py, PyArray1<numpy::Complex64>> {
    PyArray1::from_vec(
        py,
        poles
            .iter()
            .map(|&(re, im)| numpy::Complex64::new(re, im))
            .collect(),
    )
}

fn key(bc: BoundaryCondition) -> String {
    bc.key()
}

/// Per condition (`pinned_free`, `clamped_free`) the modes: dicts of
/// `frequency_hz`, `damping_ratio`, `damped_frequency_hz`, `rigid`,
/// `retained` (kept in the time response, below `[solver]
/// max_frequency_hz`), `time_constants_s` (an overdamped mode's two real
/// poles as `-1/s`, slower first, with `damping_ratio` 1; else None) and, for
/// the first flexible ones of a finite element model, `shape` as `(x, y)`
/// arrays (m, normalised).
#[pyfunction]
#[pyo3(signature = (scenario, bc = "both"))]
fn modes<'py>(py: Python<'py>, scenario: &Scenario, bc: &str) -> PyResult<Bound<'py, PyDict>> {
    let bcs = conditions(bc)?;
    let s = &scenario.inner;
    let engines = py.detach(|| study::engines(s, &bcs)).map_err(|e| model_err(&e))?;
    let out = PyDict::new(py);
    for e in engines {
        let list = PyList::empty(py);
        let mut shapes = e.mode_shapes().iter();
        for m in e.modes() {
            let d = PyDict::new(py);
            d.set_item("frequency_hz", m.frequency_hz)?;
            d.set_item("damping_ratio", m.damping_ratio)?;
            d.set_item("damped_frequency_hz", m.damped_frequency_hz)?;
            d.set_item("rigid", m.rigid)?;
            d.set_item("retained", m.retained)?;
            d.set_item("time_constants_s", m.time_constants_s.map(|t| (t[0], t[1])))?;
            match (!m.rigid).then(|| shapes.next()).flatten() {
                Some(shape) => {
                    let x: Vec<f64> = shape.points.iter().map(|p| p.0).collect();
                    let y: Vec<f64> = shape.points.iter().map(|p| p.1).collect();
                    d.set_item("shape", (PyArray1::from_vec(py, x), PyArray1::from_vec(py, y)))?;
                }
                None => d.set_item("shape", py.None())?,
            }
            list.append(d)?;
        }
        out.set_item(key(e.bc()), list)?;
    }
    Ok(out)
}

/// A Python callable as the controller in the loop: `f(t, readings)` with
/// the readings as a numpy array, returning one torque per joint.
struct PyLaw {
    f: Py<PyAny>,
}

impl control::closed::UserController for PyLaw {
    fn update(&mut self, t: f64, readings: &[f64]) -> Result<Vec<f64>, String> {
        Python::attach(|py| {
            let r = PyArray1::from_slice(py, readings);
            self.f
                .call1(py, (t, r))
                .and_then(|u| u.extract::<Vec<f64>>(py))
                .map_err(|e| format!("at t = {t} s: {e}"))
        })
    }
}

/// `scenario` with `controller` (a callable) as its control law: the
/// scenario's `[control]` table (rate, sensors, limits, seed) around it,
/// or every sample, ideal angle and rate sensors and no limits where it
/// has none.
fn with_controller(
    py: Python<'_>,
    scenario: &scenario::Scenario,
    controller: Py<PyAny>,
) -> PyResult<scenario::Scenario> {
    use control::closed::{External, Law, Spec};
    let f = controller.bind(py);
    if !f.is_callable() {
        return Err(pyo3::exceptions::PyTypeError::new_err(format!(
            "controller: a callable f(t, readings) -> torques, not {}",
            f.get_type().name()?
        )));
    }
    let describe = f
        .getattr("__qualname__")
        .and_then(|n| n.extract::<String>())
        .unwrap_or_else(|_| "(a callable)".into());
    let shared = std::sync::Arc::new(controller);
    let law = Law::External(External {
        kind: "python",
        describe,
        make: std::sync::Arc::new(move |_: &control::closed::Interface| {
            let f = Python::attach(|py| shared.clone_ref(py));
            Ok(Box::new(PyLaw { f }) as Box<dyn control::closed::UserController>)
        }),
    });
    let mut s = scenario.clone();
    s.control = Some(match s.control.take() {
        Some(spec) => Spec { law, ..spec },
        None => Spec {
            law,
            period: 1,
            sensors: Vec::new(),
            torque_limit: f64::INFINITY,
            slew_limit: f64::INFINITY,
            seed: 0,
            max_frequency_hz: None,
            motor: None,
        },
    });
    Ok(s)
}

/// Per condition a dict of arrays keyed by the CSV column names (`t`, the
/// outputs, `energy`). The GIL is released while the model runs (and
/// taken at each tick of a Python controller).
#[pyfunction]
#[pyo3(signature = (scenario, bc = "both", controller = None, inputs = None, commands = None))]
fn run<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    bc: &str,
    controller: Option<Py<PyAny>>,
    inputs: Option<(Vec<f64>, Vec<Vec<f64>>)>,
    commands: Option<(Vec<f64>, Vec<Vec<f64>>)>,
) -> PyResult<Bound<'py, PyDict>> {
    let bcs = conditions(bc)?;
    let mut base = std::borrow::Cow::Borrowed(&scenario.inner);
    for (name, table, signal) in [
        ("inputs", inputs, config::Signal::Torque),
        ("commands", commands, config::Signal::Command),
    ] {
        if let Some((times, columns)) = table {
            let table = config::table_inputs(&base, times, columns, signal)
                .map_err(|why| PyValueError::new_err(format!("{name}: {why}")))?;
            base.to_mut().inputs.extend(table);
        }
    }
    let controlled;
    let s = match controller {
        None => base.as_ref(),
        Some(f) => {
            controlled = with_controller(py, &base, f)?;
            &controlled
        }
    };
    // numpy's C API loaded now, not after the run: a Ctrl-C pending then
    // would make its import fail, a panic instead of a KeyboardInterrupt.
    drop(PyArray1::<f64>::zeros(py, 0, false));
    let solved =
        interruptible(py, |stop| study::solve_until(s, &bcs, true, stop))?.map_err(|e| model_err(&e))?;
    let out = PyDict::new(py);
    for sv in solved {
        // The summary as `summary.json` writes it: the library layer's.
        let summary = serde_json::to_string(&BcSummary::of_solved(s, &sv))
            .map_err(|e| PyRuntimeError::new_err(format!("summary: {e}")))?;
        let r = sv.response;
        let columns = PyDict::new(py);
        columns.set_item("t", PyArray1::from_vec(py, r.time))?;
        for (name, c) in r.names.into_iter().zip(r.columns) {
            columns.set_item(name, PyArray1::from_vec(py, c))?;
        }
        columns.set_item("energy", PyArray1::from_vec(py, r.energy))?;
        out.set_item(key(sv.bc), (columns, summary))?;
    }
    Ok(out)
}

/// `(a, b, c, d, states, inputs, outputs)` of a state space.
type Matrices<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Vec<String>,
    Vec<String>,
    Vec<String>,
);

/// Every output column a run can have (of up to the most joints an arm
/// has, planar ones included) with its unit and description, from the
/// output schema: `{name: (unit, description)}`.
#[pyfunction]
fn columns_schema(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use flexarm_core::schema::{numbered, Layout, ENERGY, TIME};
    let out = PyDict::new(py);
    out.set_item(TIME.0, (TIME.1, TIME.2))?;
    for (j, c) in Layout::planar(flexarm_core::model::arm::MAX_LINKS).columns() {
        let what = c.description.replace("link i", &format!("link {}", j + 1));
        out.set_item(
            numbered(c.name, j + 1),
            (c.unit, format!("{what} (joint {})", j + 1)),
        )?;
    }
    for j in 0..flexarm_core::model::arm::MAX_LINKS {
        let (name, unit, what) = flexarm_core::schema::VOLTAGE_COLUMN;
        let name = flexarm_core::schema::sensor_column(name, j);
        out.set_item(name, (unit, format!("{what} (joint {})", j + 1)))?;
    }
    out.set_item(ENERGY.0, (ENERGY.1, ENERGY.2))?;
    Ok(out)
}

/// Writes the FMI 2.0 co-simulation unit of one condition to `path` (as
/// `flexarm fmu`), with the unit's shared library found in `dirs` (or at
/// `$FLEXARM_FMU_LIBRARY`). Returns `(inputs, outputs, parameters)`, the
/// unit's variable names.
#[pyfunction]
fn fmu(
    py: Python<'_>,
    scenario: &Scenario,
    bc: &str,
    path: std::path::PathBuf,
    dirs: Vec<std::path::PathBuf>,
) -> PyResult<(Vec<String>, Vec<String>, Vec<String>)> {
    use flexarm_fmu::describe::Causality;
    let bc = one_condition(bc, "fmu")?;
    let text = if scenario.overrides.is_empty() {
        scenario.text.clone()
    } else {
        config::scenario_file(&scenario.text, &scenario.source, &scenario.overrides)
            .map_err(|e| config_err(&e))?
    };
    flexarm_fmu::describe::describe(&scenario.inner, &text, bc).map_err(|e| PyValueError::new_err(e.0))?;
    let library =
        flexarm_fmu::archive::locate(&dirs).map_err(pyo3::exceptions::PyFileNotFoundError::new_err)?;
    let d = py
        .detach(|| flexarm_fmu::archive::write(&text, &scenario.source, bc, &library, &path))
        .map_err(pyo3::exceptions::PyOSError::new_err)?;
    let names = |c: Causality| d.of(c).map(|(_, v)| v.name.clone()).collect();
    Ok((
        names(Causality::Input),
        names(Causality::Output),
        names(Causality::Parameter),
    ))
}

/// `flexarm design lqr` from Python: the LQR gain on the design model of
/// one condition (continuous, or discrete at `rate_hz`). Returns a dict
/// of `k`, `a`, `b`, `q`, `r`, `riccati` (numpy arrays), `poles` (complex
/// array), `states`, `inputs` and `rate_hz`.
#[pyfunction]
#[pyo3(signature = (scenario, bc, q_angle, q_rate, q_modes, r, rate_hz=None, max_frequency_hz=None))]
fn lqr<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    bc: &str,
    q_angle: f64,
    q_rate: f64,
    q_modes: f64,
    r: f64,
    rate_hz: Option<f64>,
    max_frequency_hz: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let bc = one_condition(bc, "lqr")?;
    let weights = control::Weights {
        angle: q_angle,
        rate: q_rate,
        modes: q_modes,
        torque: r,
    };
    let s = &scenario.inner;
    let d = py
        .detach(|| design::lqr(s, bc, &weights, rate_hz, max_frequency_hz, design::keyword))
        .map_err(|e| design_err(&e))?;
    let (model, a, b, q, rr, period) = (
        &d.plant.model,
        &d.plant.a,
        &d.plant.b,
        &d.q,
        &d.r,
        d.plant.rate_hz.map(|r| 1.0 / r),
    );
    let d = &d.design;
    let array = |m: &nalgebra::DMatrix<f64>| matrix(py, m);
    let out = PyDict::new(py);
    out.set_item("k", array(&d.gain)?)?;
    out.set_item("a", array(a)?)?;
    out.set_item("b", array(b)?)?;
    out.set_item("q", array(q)?)?;
    out.set_item("r", array(rr)?)?;
    out.set_item("riccati", array(&d.riccati)?)?;
    out.set_item("poles", complex_poles(py, &d.poles))?;
    out.set_item("states", model.ss.states.clone())?;
    out.set_item("inputs", model.ss.inputs.clone())?;
    out.set_item("rate_hz", period.map(|p| 1.0 / p))?;
    Ok(out)
}

/// `flexarm design kalman` from Python: the steady-state Kalman gain from
/// the measured output columns `sensors` (`(name, sigma)`) and white
/// torque noise of standard deviation `torque_noise` on every joint
/// (continuous, or discrete at `rate_hz`: the predictor gain). Returns a
/// dict of `l`, `a`, `g`, `c`, `qn`, `rn`, `riccati`, `poles`, `states`,
/// `outputs` and `rate_hz`.
#[pyfunction]
#[pyo3(signature = (scenario, bc, sensors, torque_noise, rate_hz=None, max_frequency_hz=None))]
fn kalman<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    bc: &str,
    sensors: Vec<(String, f64)>,
    torque_noise: f64,
    rate_hz: Option<f64>,
    max_frequency_hz: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let bc = one_condition(bc, "kalman")?;
    let s = &scenario.inner;
    let k = py
        .detach(|| {
            design::kalman(
                s,
                bc,
                &sensors,
                torque_noise,
                rate_hz,
                max_frequency_hz,
                design::keyword,
            )
        })
        .map_err(|e| design_err(&e))?;
    let (d, a, g, c, qn, rn) = (&k.design, &k.plant.a, &k.plant.b, &k.c, &k.qn, &k.rn);
    let model = &k.plant.model;
    let period = k.plant.rate_hz.map(|r| 1.0 / r);
    let out = PyDict::new(py);
    out.set_item("l", matrix(py, &d.gain)?)?;
    out.set_item("a", matrix(py, a)?)?;
    out.set_item("g", matrix(py, g)?)?;
    out.set_item("c", matrix(py, c)?)?;
    out.set_item("qn", matrix(py, qn)?)?;
    out.set_item("rn", matrix(py, rn)?)?;
    out.set_item("riccati", matrix(py, &d.riccati)?)?;
    out.set_item("poles", complex_poles(py, &d.poles))?;
    out.set_item("states", model.ss.states.clone())?;
    out.set_item("outputs", k.outputs.clone())?;
    out.set_item("rate_hz", period.map(|p| 1.0 / p))?;
    Ok(out)
}

/// A matrix as a 2-D numpy array.
fn matrix<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    if m.ncols() == 0 || m.nrows() == 0 {
        return Ok(PyArray2::zeros(py, [m.nrows(), m.ncols()], false));
    }
    let rows: Vec<Vec<f64>> = (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect();
    PyArray2::from_vec2(py, &rows).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// `flexarm design shaper` from Python: the impulses `(time s, amplitude)`
/// of a ZV, ZVD or EI shaper of the first `modes` flexible modes of one
/// condition (convolved), and its duration.
#[pyfunction]
#[pyo3(signature = (scenario, bc, kind, modes, tolerance))]
fn shaper(
    py: Python<'_>,
    scenario: &Scenario,
    bc: &str,
    kind: &str,
    modes: usize,
    tolerance: f64,
) -> PyResult<(Vec<(f64, f64)>, f64)> {
    use control::shaper::{Kind, Shaper};
    let bc = one_condition(bc, "shaper")?;
    let kind = match kind {
        "zv" => Kind::Zv,
        "zvd" => Kind::Zvd,
        "ei" => Kind::Ei,
        other => {
            return Err(PyValueError::new_err(format!(
                "kind {other:?}: one of \"zv\", \"zvd\", \"ei\""
            )))
        }
    };
    let s = &scenario.inner;
    let total = py
        .detach(|| -> Result<Shaper, String> {
            let engine = engine::build(s, bc).map_err(|e| e.to_string())?;
            Shaper::for_modes(kind, engine.modes(), modes, tolerance)
                .map_err(|why| format!("modes = {modes}, tolerance = {tolerance}: {why}"))
        })
        .map_err(PyValueError::new_err)?;
    Ok((total.impulses.clone(), total.duration()))
}

/// The physical state space `x = [q; q']` of one condition:
/// `(a, b, c, d, states, inputs, outputs)`.
#[pyfunction]
fn statespace<'py>(py: Python<'py>, scenario: &Scenario, bc: &str) -> PyResult<Matrices<'py>> {
    let bc = one_condition(bc, "statespace")?;
    let s = &scenario.inner;
    let ss = py
        .detach(|| engine::build(s, bc).and_then(|e| e.state_space()))
        .map_err(|e| model_err(&e))?;
    let array = |m: &nalgebra::DMatrix<f64>| -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rows: Vec<Vec<f64>> = (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect())
            .collect();
        if m.ncols() == 0 {
            return Ok(PyArray2::zeros(py, [m.nrows(), 0], false));
        }
        PyArray2::from_vec2(py, &rows).map_err(|e| PyValueError::new_err(e.to_string()))
    };
    Ok((
        array(&ss.a)?,
        array(&ss.b)?,
        array(&ss.c)?,
        array(&ss.d)?,
        ss.states,
        ss.inputs,
        ss.outputs,
    ))
}

/// A checked sweep of `scenario` over `vary` (`KEY=START:STOP:COUNT`
/// strings): `(header, total)`.
#[pyfunction]
fn sweep_plan(scenario: &Scenario, vary: Vec<String>) -> PyResult<(Vec<String>, usize)> {
    let plan =
        Plan::new(&scenario.text, &scenario.source, &scenario.overrides, &vary).map_err(|e| plan_err(&e))?;
    Ok((plan.header(), plan.total))
}

/// The CSV text (header and rows) of cases `start..stop` of the sweep,
/// exactly as `flexarm sweep` writes them; computed with the GIL released
/// on every core, or on `threads` threads (one per Dask worker thread).
/// Takes plain strings so that a Dask worker can run it.
#[pyfunction]
#[pyo3(signature = (text, source, overrides, vary, start, stop, threads = None))]
#[allow(clippy::too_many_arguments)]
fn sweep_rows(
    py: Python<'_>,
    text: String,
    source: String,
    overrides: Vec<String>,
    vary: Vec<String>,
    start: usize,
    stop: usize,
    threads: Option<usize>,
) -> PyResult<String> {
    let plan = Plan::new(&text, &source, &overrides, &vary).map_err(|e| plan_err(&e))?;
    let stop = stop.min(plan.total);
    let range = start.min(stop)..stop;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    // Ctrl-C: the cases running finish, no other starts.
    let rows = interruptible(py, |stop| pool.install(|| plan.rows_until(range, stop)))?
        .ok_or_else(|| pyo3::exceptions::PyKeyboardInterrupt::new_err("sweep interrupted"))?;
    flexarm_setup::sweep::csv_text(&plan.header(), &rows).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The version of the package (and of the `flexarm` binary it matches).
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// The root locus of the servo condition (see `flexarm locus`): a dict of
/// `kp` (G gains), `kd` (G x joints), per gain the poles as `re`, `im`
/// (lists of arrays, Im >= 0, ascending |s|), `frequency_hz` and
/// `damping_ratio` (G x modes, by mode index), and the limits'
/// `pinned_free` and `clamped_free` poles as `(re, im)`.
#[pyfunction]
#[pyo3(signature = (scenario, gains = None, kd = None, kd_ratio = None))]
fn locus<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    gains: Option<Vec<f64>>,
    kd: Option<f64>,
    kd_ratio: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &scenario.inner;
    let rate = flexarm_setup::gains::rate_gain(kd, kd_ratio).map_err(PyValueError::new_err)?;
    let l = py
        .detach(|| {
            engine::build(s, BoundaryCondition::Servo)?;
            let gains = match gains {
                Some(g) => g,
                None => flexarm_core::locus::default_gains(&s.arm)?,
            };
            flexarm_core::locus::locus(
                &s.arm,
                &gains,
                rate,
                s.solver.cutoff_hz(s.sample_interval),
                &|| {},
            )
        })
        .map_err(|e| model_err(&e))?;
    let out = PyDict::new(py);
    let grid = |rows: Vec<Vec<f64>>| -> PyResult<Bound<'py, PyArray2<f64>>> {
        PyArray2::from_vec2(py, &rows).map_err(|e| PyValueError::new_err(e.to_string()))
    };
    let parts = |poles: &[nalgebra::Complex<f64>]| {
        (
            PyArray1::from_vec(py, poles.iter().map(|z| z.re).collect()),
            PyArray1::from_vec(py, poles.iter().map(|z| z.im).collect()),
        )
    };
    out.set_item(
        "kp",
        PyArray1::from_vec(py, l.points.iter().map(|p| p.kp).collect()),
    )?;
    out.set_item("kd", grid(l.points.iter().map(|p| p.kd.clone()).collect())?)?;
    let re = PyList::empty(py);
    let im = PyList::empty(py);
    for p in &l.points {
        let (r, i) = parts(&p.poles);
        re.append(r)?;
        im.append(i)?;
    }
    out.set_item("re", re)?;
    out.set_item("im", im)?;
    let by_mode = |f: fn(&modal::Mode) -> f64| -> Vec<Vec<f64>> {
        l.points.iter().map(|p| p.modes.iter().map(f).collect()).collect()
    };
    out.set_item("frequency_hz", grid(by_mode(|m| m.frequency_hz))?)?;
    out.set_item("damping_ratio", grid(by_mode(|m| m.damping_ratio))?)?;
    out.set_item("pinned_free", parts(&l.pinned_free))?;
    out.set_item("clamped_free", parts(&l.clamped_free))?;
    Ok(out)
}

/// `flexarm fit` from Python: the free keys of condition `bc` estimated
/// from measured data (a CSV file at `data_path`, or `data` as a header and
/// columns, the time first) or from measured `frequencies`. Returns the
/// report as JSON and the fitted scenario. The GIL is released while it
/// runs; Ctrl-C ends it with the best estimate so far (`interrupted`).
#[pyfunction]
#[pyo3(signature = (scenario, bc, free, data_path = None, data = None, signals = Vec::new(), offset = None, frequencies = None, damping_ratios = None))]
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    scenario: &Scenario,
    bc: &str,
    free: Vec<String>,
    data_path: Option<String>,
    data: Option<(Vec<String>, Vec<Vec<f64>>)>,
    signals: Vec<String>,
    offset: Option<f64>,
    frequencies: Option<Vec<f64>>,
    damping_ratios: Option<Vec<f64>>,
) -> PyResult<(String, Scenario)> {
    use flexarm_setup::fit::{self as f, FitError, Measured, Offset, Problem, Target};
    let bc = one_condition(bc, "fit")?;
    let fit_err = |e: FitError| match e {
        FitError::Config(c) => config_err(&c),
        FitError::Model(m) => model_err(&m),
        other => PyValueError::new_err(other.to_string()),
    };
    let measured = match (data_path, data) {
        (Some(path), None) => Some(Measured::read_csv(std::path::Path::new(&path)).map_err(fit_err)?),
        (None, Some((header, mut columns))) => {
            if columns.is_empty() {
                return Err(PyValueError::new_err(
                    "data: a time column and at least one signal",
                ));
            }
            let times = columns.remove(0);
            Some(Measured::new("<table>".into(), &header, times, columns).map_err(fit_err)?)
        }
        (None, None) => None,
        (Some(_), Some(_)) => return Err(PyValueError::new_err("data: a path or a table, not both")),
    };
    let target = match (measured, frequencies) {
        (Some(data), None) => Target::Time {
            data,
            signals,
            offset: offset.map_or(Offset::Estimate, Offset::Given),
        },
        (None, Some(hz)) => Target::Frequencies {
            hz,
            damping: damping_ratios,
        },
        _ => {
            return Err(PyValueError::new_err(
                "fit: give data (a measured response) or frequencies (measured natural frequencies, Hz), one of them",
            ))
        }
    };
    let problem = Problem::new(
        &scenario.text,
        &scenario.source,
        &scenario.overrides,
        bc,
        &free,
        target,
    )
    .map_err(fit_err)?;
    let stop = std::sync::atomic::AtomicBool::new(false);
    let report = py
        .detach(|| {
            f::fit(&problem, &stop, &mut |_| {
                // Ctrl-C: Python sees it when it holds the GIL.
                #[allow(clippy::redundant_closure_for_method_calls)]
                // (the method path is not general enough over the lifetime)
                let interrupted = Python::attach(|py| py.check_signals()).is_err();
                if interrupted {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            })
        })
        .map_err(fit_err)?;
    let fitted = Scenario::parse(
        scenario.text.clone(),
        scenario.source.clone(),
        problem.fitted_overrides(&report),
    )?;
    let json = serde_json::to_string(&report).map_err(|e| PyRuntimeError::new_err(format!("fit: {e}")))?;
    Ok((json, fitted))
}

#[pymodule]
fn _flexarm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scenario>()?;
    m.add_function(wrap_pyfunction!(_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(modes, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(statespace, m)?)?;
    m.add_function(wrap_pyfunction!(fmu, m)?)?;
    m.add_function(wrap_pyfunction!(columns_schema, m)?)?;
    m.add_function(wrap_pyfunction!(lqr, m)?)?;
    m.add_function(wrap_pyfunction!(kalman, m)?)?;
    m.add_function(wrap_pyfunction!(shaper, m)?)?;
    m.add_function(wrap_pyfunction!(locus, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_plan, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_rows, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add("ConfigError", m.py().get_type::<exc::ConfigError>())?;
    m.add("ModelError", m.py().get_type::<exc::ModelError>())?;
    Ok(())
}
