//! The FMI 2.0 co-simulation C functions of flexarm's FMU library. Each one checks its pointers,
//! runs the [`Instance`] method inside
//! `catch_unwind` (a panic must not cross into the importer: it would
//! abort the importing process), and reports a refusal as `fmi2Error`
//! with a message through the importer's logger.

#![allow(non_snake_case, non_camel_case_types, clippy::missing_safety_doc)]

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use flexarm_core::model::BoundaryCondition;

use flexarm_fmu::describe::{CONDITION_FILE, SCENARIO_FILE};
use flexarm_fmu::instance::{Fault, Instance, Phase};

pub type fmi2Component = *mut c_void;
pub type fmi2Status = c_int;
pub type fmi2Real = f64;
pub type fmi2Integer = c_int;
pub type fmi2Boolean = c_int;
pub type fmi2ValueReference = c_uint;
pub type fmi2String = *const c_char;

const OK: fmi2Status = 0;
const WARNING: fmi2Status = 1;
const DISCARD: fmi2Status = 2;
const ERROR: fmi2Status = 3;
const CO_SIMULATION: c_int = 1;
const LAST_SUCCESSFUL_TIME: c_int = 2;

/// `fmi2CallbackLogger`: a printf-like C function.
type Logger = unsafe extern "C" fn(*mut c_void, fmi2String, fmi2Status, fmi2String, fmi2String, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct fmi2CallbackFunctions {
    logger: Option<Logger>,
    allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(*mut c_void, fmi2Status)>,
    component_environment: *mut c_void,
}

struct Component {
    name: CString,
    logger: Option<Logger>,
    env: *mut c_void,
    inner: Instance,
}

/// Sends `message` to the importer's logger (a printf format: `%` is
/// written `%%`).
unsafe fn log_to(
    logger: Option<Logger>,
    env: *mut c_void,
    name: &CStr,
    status: fmi2Status,
    category: &str,
    message: &str,
) {
    let Some(logger) = logger else { return };
    let clean = |s: &str| CString::new(s.replace('\0', " ").replace('%', "%%")).expect("no NUL");
    let (category, message) = (clean(category), clean(message));
    // SAFETY: the importer gave this function for these arguments
    // (fmi2CallbackFunctions); the strings outlive the call.
    unsafe { logger(env, name.as_ptr(), status, category.as_ptr(), message.as_ptr()) };
}

impl Component {
    fn log(&self, status: fmi2Status, category: &str, message: &str) {
        // SAFETY: the logger and its environment are the importer's,
        // valid until fmi2FreeInstance.
        unsafe { log_to(self.logger, self.env, &self.name, status, category, message) }
    }
}

/// Runs `f` on the component behind `c`: its status, or `fmi2Error` with
/// the fault logged (a panic is logged as a fault of the unit, and the
/// instance can then only be reset or freed).
unsafe fn with(c: fmi2Component, f: impl FnOnce(&mut Instance) -> Result<fmi2Status, Fault>) -> fmi2Status {
    if c.is_null() {
        return ERROR;
    }
    // SAFETY: a non-null fmi2Component is one fmi2Instantiate returned and
    // fmi2FreeInstance has not freed (the importer's side of the contract).
    let comp = unsafe { &mut *c.cast::<Component>() };
    match catch_unwind(AssertUnwindSafe(|| f(&mut comp.inner))) {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => {
            comp.log(ERROR, "logStatusError", &e.0);
            ERROR
        }
        Err(p) => {
            let why = p
                .downcast_ref::<&str>()
                .map(ToString::to_string)
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            comp.inner.phase = Phase::Failed;
            comp.log(
                ERROR,
                "logStatusError",
                &format!("internal error in the flexarm unit: {why}"),
            );
            ERROR
        }
    }
}

unsafe fn text(s: fmi2String) -> Option<String> {
    if s.is_null() {
        return None;
    }
    // SAFETY: the importer passes NUL-terminated strings.
    Some(unsafe { CStr::from_ptr(s) }.to_string_lossy().into_owned())
}

/// The folder of a `file:` URI (`file:///a/b`, `file:/a/b`,
/// `file://localhost/a/b`), percent-decoded.
pub fn uri_path(uri: &str) -> Option<PathBuf> {
    let rest = uri.strip_prefix("file:")?;
    let rest = if let Some(r) = rest.strip_prefix("//") {
        if r.starts_with('/') {
            r
        } else {
            &r[r.find('/')?..]
        }
    } else {
        rest
    };
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    Some(PathBuf::from(String::from_utf8(out).ok()?))
}

fn open(resources: &str, guid: &str) -> Result<Instance, String> {
    let dir =
        uri_path(resources).ok_or_else(|| format!("fmuResourceLocation {resources}: not a file: URI"))?;
    let read =
        |f: &str| std::fs::read_to_string(dir.join(f)).map_err(|e| format!("{}: {e}", dir.join(f).display()));
    let text = read(SCENARIO_FILE)?;
    let name = read(CONDITION_FILE)?;
    let bc = BoundaryCondition::from_name(name.trim())
        .ok_or_else(|| format!("{CONDITION_FILE}: `{}` is not a condition", name.trim()))?;
    let source = dir.join(SCENARIO_FILE).display().to_string();
    Instance::new(&text, &source, bc, Some(guid)).map_err(|e| e.0)
}

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> fmi2String {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> fmi2String {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: fmi2String,
    fmu_type: c_int,
    guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    _logging_on: fmi2Boolean,
) -> fmi2Component {
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the importer's pointers (null-checked in `text`; the
        // callbacks may be null).
        let (name, guid, resources) = unsafe { (text(instance_name), text(guid), text(resource_location)) };
        let callbacks = unsafe { functions.as_ref() };
        let (logger, env) = callbacks.map_or((None, std::ptr::null_mut()), |f| {
            (f.logger, f.component_environment)
        });
        let name = CString::new(name.unwrap_or_default().replace('\0', " ")).expect("no NUL");
        let fail = |m: &str| {
            // SAFETY: as above.
            unsafe { log_to(logger, env, &name, ERROR, "logStatusError", m) };
            std::ptr::null_mut()
        };
        if fmu_type != CO_SIMULATION {
            return fail("this FMU is for co-simulation only (fmi2CoSimulation)");
        }
        let (Some(guid), Some(resources)) = (guid, resources) else {
            return fail("fmi2Instantiate needs the fmuGUID and the fmuResourceLocation");
        };
        match open(&resources, &guid) {
            Ok(inner) => Box::into_raw(Box::new(Component {
                name: name.clone(),
                logger,
                env,
                inner,
            }))
            .cast::<c_void>(),
            Err(m) => fail(&m),
        }
    }));
    result.unwrap_or(std::ptr::null_mut())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if !c.is_null() {
        // SAFETY: made by Box::into_raw in fmi2Instantiate, freed once.
        drop(unsafe { Box::from_raw(c.cast::<Component>()) });
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    _on: fmi2Boolean,
    _n: usize,
    _categories: *const fmi2String,
) -> fmi2Status {
    // The unit logs errors only; there is nothing to switch.
    unsafe { with(c, |_| Ok(OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    _tolerance_defined: fmi2Boolean,
    _tolerance: fmi2Real,
    start: fmi2Real,
    _stop_defined: fmi2Boolean,
    _stop: fmi2Real,
) -> fmi2Status {
    unsafe { with(c, |i| i.setup(start).map(|()| OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    unsafe { with(c, |i| i.enter_initialization().map(|()| OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    unsafe { with(c, |i| i.exit_initialization().map(|()| OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    unsafe { with(c, |i| i.terminate().map(|()| OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    unsafe {
        with(c, |i| {
            i.reset();
            Ok(OK)
        })
    }
}

/// The importer's arrays as slices (empty for `n = 0`, whatever the pointers).
unsafe fn slices<'a, T>(
    vr: *const fmi2ValueReference,
    n: usize,
    values: *const T,
) -> Result<(&'a [u32], &'a [T]), Fault> {
    if n == 0 {
        return Ok((&[], &[]));
    }
    if vr.is_null() || values.is_null() {
        return Err(Fault("a null value-reference or value array".into()));
    }
    // SAFETY: the importer passes arrays of `n` elements.
    Ok(unsafe {
        (
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts(values, n),
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    n: usize,
    values: *mut fmi2Real,
) -> fmi2Status {
    unsafe {
        with(c, |i| {
            let (vrs, _) = slices(vr, n, values.cast_const())?;
            if n == 0 {
                return Ok(OK);
            }
            // SAFETY: `n` writable reals (checked non-null above).
            let out = std::slice::from_raw_parts_mut(values, n);
            i.get_real(vrs, out).map(|()| OK)
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    n: usize,
    values: *const fmi2Real,
) -> fmi2Status {
    unsafe {
        with(c, |i| {
            let (vrs, xs) = slices(vr, n, values)?;
            i.set_real(vrs, xs).map(|()| OK)
        })
    }
}

/// The unit has real variables only: other types exist for no reference.
unsafe fn none_of(c: fmi2Component, n: usize, kind: &str) -> fmi2Status {
    unsafe {
        with(c, |_| {
            if n == 0 {
                Ok(OK)
            } else {
                Err(Fault(format!("this unit has no {kind} variables")))
            }
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *mut fmi2Integer,
) -> fmi2Status {
    unsafe { none_of(c, n, "integer") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *mut fmi2Boolean,
) -> fmi2Status {
    unsafe { none_of(c, n, "boolean") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *mut fmi2String,
) -> fmi2Status {
    unsafe { none_of(c, n, "string") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *const fmi2Integer,
) -> fmi2Status {
    unsafe { none_of(c, n, "integer") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *const fmi2Boolean,
) -> fmi2Status {
    unsafe { none_of(c, n, "boolean") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    n: usize,
    _v: *const fmi2String,
) -> fmi2Status {
    unsafe { none_of(c, n, "string") }
}

unsafe fn unsupported(c: fmi2Component, what: &str) -> fmi2Status {
    unsafe {
        with(c, |_| {
            Err(Fault(format!(
                "{what} is not supported by this unit (its modelDescription.xml says so)"
            )))
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, _s: *mut *mut c_void) -> fmi2Status {
    unsafe { unsupported(c, "fmi2GetFMUstate") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, _s: *mut c_void) -> fmi2Status {
    unsafe { unsupported(c, "fmi2SetFMUstate") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: fmi2Component, _s: *mut *mut c_void) -> fmi2Status {
    unsafe { unsupported(c, "fmi2FreeFMUstate") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    _s: *mut c_void,
    _n: *mut usize,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2SerializedFMUstateSize") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    _s: *mut c_void,
    _b: *mut u8,
    _n: usize,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2SerializeFMUstate") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    _b: *const u8,
    _n: usize,
    _s: *mut *mut c_void,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2DeSerializeFMUstate") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    _u: *const fmi2ValueReference,
    _nu: usize,
    _z: *const fmi2ValueReference,
    _nz: usize,
    _dv: *const fmi2Real,
    _dz: *mut fmi2Real,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2GetDirectionalDerivative") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _n: usize,
    _order: *const fmi2Integer,
    _v: *const fmi2Real,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _n: usize,
    _order: *const fmi2Integer,
    _v: *mut fmi2Real,
) -> fmi2Status {
    unsafe { unsupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)") }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    t: fmi2Real,
    h: fmi2Real,
    _no_set_prior: fmi2Boolean,
) -> fmi2Status {
    unsafe { with(c, |i| i.step(t, h).map(|()| OK)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    // Steps finish before fmi2DoStep returns: nothing to cancel.
    unsafe { with(c, |_| Ok(WARNING)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: fmi2Component, _kind: c_int, _v: *mut fmi2Status) -> fmi2Status {
    // Only for asynchronous steps (fmi2Pending), which this unit never has.
    unsafe { with(c, |_| Ok(DISCARD)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: fmi2Component, kind: c_int, v: *mut fmi2Real) -> fmi2Status {
    unsafe {
        with(c, |i| {
            if kind == LAST_SUCCESSFUL_TIME && !v.is_null() {
                // SAFETY: a writable real (non-null).
                *v = i.clock();
                Ok(OK)
            } else {
                Ok(DISCARD)
            }
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    _kind: c_int,
    _v: *mut fmi2Integer,
) -> fmi2Status {
    unsafe { with(c, |_| Ok(DISCARD)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    _kind: c_int,
    v: *mut fmi2Boolean,
) -> fmi2Status {
    // fmi2Terminated: the unit never asks to stop.
    unsafe {
        with(c, |_| {
            if !v.is_null() {
                // SAFETY: a writable boolean (non-null).
                *v = 0;
            }
            Ok(OK)
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    _kind: c_int,
    _v: *mut fmi2String,
) -> fmi2Status {
    unsafe { with(c, |_| Ok(DISCARD)) }
}

#[cfg(test)]
mod tests {
    use super::uri_path;

    #[test]
    fn resource_uris() {
        for (uri, path) in [
            ("file:///tmp/a/resources", "/tmp/a/resources"),
            ("file:/tmp/a/resources", "/tmp/a/resources"),
            ("file://localhost/tmp/a", "/tmp/a"),
            ("file:///tmp/with%20space/r", "/tmp/with space/r"),
        ] {
            assert_eq!(uri_path(uri).unwrap().to_str().unwrap(), path, "{uri}");
        }
        assert!(uri_path("http://x/y").is_none());
        assert!(uri_path("file:///bad%zz").is_none());
    }
}
