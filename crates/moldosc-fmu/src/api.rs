//! The `fmi2*` C functions of FMI 2.0 for co-simulation: argument checks,
//! logging through the importer's callback, panics caught at the border.
//! The physics is in `moldosc-core`, the instance logic in `instance.rs`.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::config::{FmuConfig, RANGES_RESOURCE, SPEC_RESOURCE};
use crate::error::FmuError;
use crate::refused;
use crate::instance::{Instance, Phase, SavedState};
use crate::registry;

pub type Fmi2Status = c_int;
pub const OK: Fmi2Status = 0;
pub const DISCARD: Fmi2Status = 2;
pub const ERROR: Fmi2Status = 3;
pub const FATAL: Fmi2Status = 4;

const CO_SIMULATION: c_int = 1;

/// `void logger(env, instanceName, status, category, message, ...)`.
pub type Logger = unsafe extern "C" fn(*mut c_void, *const c_char, Fmi2Status, *const c_char, *const c_char, ...);

#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<Logger>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, Fmi2Status)>,
    pub component_environment: *mut c_void,
}

/// An instance with what it needs to talk back to the importer.
pub struct Component {
    name: CString,
    logger: Option<Logger>,
    environment: *mut c_void,
    logging_on: bool,
    instance: Instance,
}

impl Component {
    fn log(&self, status: Fmi2Status, category: &str, message: &str) {
        if let Some(logger) = self.logger {
            if status == OK && !self.logging_on {
                return;
            }
            let category = CString::new(category).unwrap_or_default();
            // The message goes through "%s": it may contain '%'.
            let message = CString::new(message.replace('\0', " ")).unwrap_or_default();
            unsafe {
                logger(self.environment, self.name.as_ptr(), status, category.as_ptr(), c"%s".as_ptr(), message.as_ptr());
            }
        }
    }

    fn report(&self, result: Result<(), FmuError>) -> Fmi2Status {
        match result {
            Ok(()) => OK,
            Err(message) => {
                self.log(ERROR, "logStatusError", &message.to_string());
                ERROR
            }
        }
    }
}

/// Runs `body` on the component, turning a pointer that is no live instance (null, freed, never one) or a
/// panic into an error status. Such a pointer is not dereferenced: there is no logger to tell.
unsafe fn with(c: *mut c_void, body: impl FnOnce(&mut Component) -> Fmi2Status) -> Fmi2Status {
    if c.is_null() || !registry::is_instance(c as usize) {
        return ERROR;
    }
    let ptr = c as *mut Component;
    match catch_unwind(AssertUnwindSafe(|| body(&mut *ptr))) {
        Ok(status) => status,
        Err(_) => {
            let component = &mut *ptr;
            component.instance.phase = Phase::Failed;
            component.log(FATAL, "logStatusError", "internal error (panic) in the moldosc FMU");
            FATAL
        }
    }
}

/// The saved state behind `state`, if it is one this library made and has not freed.
unsafe fn live_state<'a>(state: *mut c_void, call: &str) -> Result<&'a SavedState, FmuError> {
    if state.is_null() {
        return Err(refused!("{call}: null state"));
    }
    if !registry::is_state(state as usize) {
        return Err(refused!("{call}: {state:p} is not a live FMU state of this FMU (freed, or never one)"));
    }
    Ok(&*(state as *const SavedState))
}

/// Hands `saved` to the importer as a state of instance `owner`.
fn new_state(saved: SavedState, owner: *mut c_void) -> *mut c_void {
    let state = Box::into_raw(Box::new(saved)) as *mut c_void;
    registry::add_state(state as usize, owner as usize);
    state
}

unsafe fn slice<'a, T>(ptr: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if ptr.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts(ptr, n))
    }
}

unsafe fn text(ptr: *const c_char) -> Option<String> {
    (!ptr.is_null()).then(|| CStr::from_ptr(ptr).to_string_lossy().into_owned())
}

/// `file:///a/b%20c` → `/a/b c`.
fn uri_to_path(uri: &str) -> Result<std::path::PathBuf, String> {
    let rest = uri
        .strip_prefix("file://")
        .map(|r| r.strip_prefix("localhost").unwrap_or(r))
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("resource location {uri:?} is not a file: URI"))?;
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).map_err(|_| "bad %-escape".to_string())?;
            out.push(u8::from_str_radix(hex, 16).map_err(|_| format!("bad %-escape %{hex} in {uri:?}"))?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    let path = String::from_utf8(out).map_err(|_| "resource path is not UTF-8".to_string())?;
    Ok(std::path::PathBuf::from(drive_path(&path, cfg!(windows))))
}

/// On Windows a URI's path `/C:/dir` names the drive path `C:/dir` (RFC 8089): the slash before the
/// drive letter is the URI's, not the file system's (`file:///C:/…` is what importers pass).
fn drive_path(path: &str, windows: bool) -> &str {
    match path.as_bytes() {
        [b'/', letter, b':', ..] if windows && letter.is_ascii_alphabetic() => &path[1..],
        _ => path,
    }
}

static TYPES_PLATFORM: &CStr = c"default";
static VERSION: &CStr = c"2.0";

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    TYPES_PLATFORM.as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    VERSION.as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let outcome = catch_unwind(|| {
        let (logger, environment) = match functions.as_ref() {
            Some(f) => (f.logger, f.component_environment),
            None => (None, std::ptr::null_mut()),
        };
        let name = text(instance_name).unwrap_or_else(|| "moldosc".into());
        let fail = |message: String| {
            if let Some(logger) = logger {
                let (n, m) = (CString::new(name.clone()).unwrap_or_default(), CString::new(message).unwrap_or_default());
                logger(environment, n.as_ptr(), ERROR, c"logStatusError".as_ptr(), c"%s".as_ptr(), m.as_ptr());
            }
            std::ptr::null_mut()
        };
        if fmu_type != CO_SIMULATION {
            return fail("this FMU supports co-simulation only (fmuType must be fmi2CoSimulation)".into());
        }
        let Some(location) = text(resource_location) else {
            return fail("fmuResourceLocation is null: the FMU needs its resources folder".into());
        };
        let folder = match uri_to_path(&location) {
            Ok(p) => p,
            Err(e) => return fail(e),
        };
        let read = |name: &str| {
            let path = folder.join(name);
            std::fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))
        };
        let config = match read(SPEC_RESOURCE).and_then(|spec| {
            let ranges = read(RANGES_RESOURCE)?;
            let parsed = FmuConfig::parse(&spec).and_then(|c| c.with_ranges(&ranges));
            parsed.map_err(|e| format!("{}: {e}", folder.display()))
        }) {
            Ok(c) => c,
            Err(e) => return fail(e),
        };
        let expected = config.guid();
        // Without a GUID the importer could have loaded any description against this binary.
        let Some(given) = text(guid) else {
            return fail(format!("fmuGUID is null: it must be this FMU's {expected} (modelDescription.xml)"));
        };
        if given != expected {
            return fail(format!("GUID {given} does not match this FMU's {expected}"));
        }
        let component = Box::new(Component {
            name: CString::new(name).unwrap_or_default(),
            logger,
            environment,
            logging_on: logging_on != 0,
            instance: Instance::new(config),
        });
        let c = Box::into_raw(component) as *mut c_void;
        registry::add_instance(c as usize);
        c
    });
    outcome.unwrap_or(std::ptr::null_mut())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    // Only a live instance is freed (a second free, or a pointer never returned, is ignored: the call
    // has no status to answer with), and with it the states the importer did not free.
    if let Some(states) = registry::remove_instance(c as usize) {
        let _ = catch_unwind(|| {
            states.into_iter().for_each(|s| drop(Box::from_raw(s as *mut SavedState)));
            drop(Box::from_raw(c as *mut Component))
        });
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(c: *mut c_void, logging_on: c_int, _n: usize, _categories: *const *const c_char) -> Fmi2Status {
    with(c, |comp| {
        comp.logging_on = logging_on != 0;
        OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start_time: f64,
    stop_time_defined: c_int,
    stop_time: f64,
) -> Fmi2Status {
    with(c, |comp| {
        let r = comp.instance.setup(start_time, (stop_time_defined != 0).then_some(stop_time));
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        let r = comp.instance.enter_initialization();
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        let r = comp.instance.exit_initialization();
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        let r = comp.instance.terminate();
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        comp.instance.reset();
        OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *mut f64) -> Fmi2Status {
    with(c, |comp| {
        let (Some(refs), false) = (slice(vr, nvr), nvr > 0 && value.is_null()) else {
            return comp.report(Err("fmi2GetReal: null array".into()));
        };
        let out = if nvr == 0 { &mut [][..] } else { std::slice::from_raw_parts_mut(value, nvr) };
        for (r, o) in refs.iter().zip(out.iter_mut()) {
            match comp.instance.get_real(*r) {
                Ok(v) => *o = v,
                Err(e) => return comp.report(Err(refused!("fmi2GetReal: {e}"))),
            }
        }
        OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *const f64) -> Fmi2Status {
    with(c, |comp| {
        let (Some(refs), Some(values)) = (slice(vr, nvr), slice(value, nvr)) else {
            return comp.report(Err("fmi2SetReal: null array".into()));
        };
        for (r, v) in refs.iter().zip(values) {
            if let Err(e) = comp.instance.set_real(*r, *v) {
                return comp.report(Err(refused!("fmi2SetReal: {e}")));
            }
        }
        OK
    })
}

/// Integer, Boolean and String variables: this FMU has none.
unsafe fn no_variables(c: *mut c_void, what: &str, nvr: usize) -> Fmi2Status {
    with(c, |comp| {
        if nvr == 0 {
            OK
        } else {
            comp.report(Err(refused!("{what}: this FMU has no such variables")))
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Fmi2Status {
    no_variables(c, "fmi2GetInteger", nvr)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *const c_int) -> Fmi2Status {
    no_variables(c, "fmi2SetInteger", nvr)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Fmi2Status {
    no_variables(c, "fmi2GetBoolean", nvr)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *const c_int) -> Fmi2Status {
    no_variables(c, "fmi2SetBoolean", nvr)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut *const c_char) -> Fmi2Status {
    no_variables(c, "fmi2GetString", nvr)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *const *const c_char) -> Fmi2Status {
    no_variables(c, "fmi2SetString", nvr)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        if state.is_null() {
            return comp.report(Err("fmi2GetFMUstate: null pointer".into()));
        }
        // A non-null *state must be one this FMU returned before (FMI 2.0 §2.1.8): it is overwritten.
        if !(*state).is_null() {
            if let Err(e) = live_state(*state, "fmi2GetFMUstate") {
                return comp.report(Err(e));
            }
        }
        match comp.instance.save() {
            Ok(saved) => {
                if !(*state).is_null() && registry::remove_state(*state as usize) {
                    drop(Box::from_raw(*state as *mut SavedState));
                }
                *state = new_state(saved, c);
                OK
            }
            Err(e) => comp.report(Err(refused!("fmi2GetFMUstate: {e}"))),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, state: *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        let r = live_state(state, "fmi2SetFMUstate").and_then(|saved| comp.instance.restore(saved));
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        if state.is_null() || (*state).is_null() {
            return OK; // nothing to free (FMI 2.0: a null state is ignored)
        }
        if !registry::remove_state(*state as usize) {
            return comp.report(Err(refused!("fmi2FreeFMUstate: {:p} is not a live FMU state of this FMU (freed, or \
                                             never one)", *state)));
        }
        drop(Box::from_raw(*state as *mut SavedState));
        *state = std::ptr::null_mut();
        OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(c: *mut c_void, state: *mut c_void, size: *mut usize) -> Fmi2Status {
    with(c, |comp| {
        if size.is_null() {
            return comp.report(Err("fmi2SerializedFMUstateSize: null pointer".into()));
        }
        match live_state(state, "fmi2SerializedFMUstateSize") {
            Ok(saved) => {
                *size = saved.to_bytes().len();
                OK
            }
            Err(e) => comp.report(Err(e)),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(c: *mut c_void, state: *mut c_void, bytes: *mut c_char, size: usize) -> Fmi2Status {
    with(c, |comp| {
        if bytes.is_null() {
            return comp.report(Err("fmi2SerializeFMUstate: null pointer".into()));
        }
        let data = match live_state(state, "fmi2SerializeFMUstate") {
            Ok(saved) => saved.to_bytes(),
            Err(e) => return comp.report(Err(e)),
        };
        if data.len() != size {
            return comp.report(Err(refused!("fmi2SerializeFMUstate: buffer of {size} bytes, state needs {}", data.len())));
        }
        std::ptr::copy_nonoverlapping(data.as_ptr(), bytes as *mut u8, size);
        OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(c: *mut c_void, bytes: *const c_char, size: usize, state: *mut *mut c_void) -> Fmi2Status {
    with(c, |comp| {
        let (Some(data), false) = (slice(bytes as *const u8, size), state.is_null()) else {
            return comp.report(Err("fmi2DeSerializeFMUstate: null pointer".into()));
        };
        match SavedState::from_bytes(data) {
            Ok(saved) => {
                *state = new_state(saved, c);
                OK
            }
            Err(e) => comp.report(Err(refused!("fmi2DeSerializeFMUstate: {e}"))),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: *mut c_void,
    _unknown: *const c_uint,
    _nu: usize,
    _known: *const c_uint,
    _nk: usize,
    _dv_known: *const f64,
    _dv_unknown: *mut f64,
) -> Fmi2Status {
    with(c, |comp| comp.report(Err("fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)".into())))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _value: *const f64,
) -> Fmi2Status {
    with(c, |comp| comp.report(Err("fmi2SetRealInputDerivatives: inputs are not interpolated (canInterpolateInputs=false)".into())))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _value: *mut f64,
) -> Fmi2Status {
    with(c, |comp| comp.report(Err("fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)".into())))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(c: *mut c_void, t: f64, h: f64, _no_set_prior: c_int) -> Fmi2Status {
    with(c, |comp| {
        let r = comp.instance.do_step(t, h);
        comp.report(r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> Fmi2Status {
    with(c, |comp| comp.report(Err("fmi2CancelStep: steps are never asynchronous here".into())))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: *mut c_void, _kind: c_int, _value: *mut c_int) -> Fmi2Status {
    with(c, |_| DISCARD)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: *mut c_void, kind: c_int, value: *mut f64) -> Fmi2Status {
    // fmi2LastSuccessfulTime (2): the time reached.
    with(c, |comp| {
        if kind == 2 && !value.is_null() {
            *value = comp.instance.time();
            OK
        } else {
            DISCARD
        }
    })
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(c: *mut c_void, _kind: c_int, _value: *mut c_int) -> Fmi2Status {
    with(c, |_| DISCARD)
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(c: *mut c_void, kind: c_int, value: *mut c_int) -> Fmi2Status {
    // fmi2Terminated (3): whether the FMU wants to stop (after a failed step).
    with(c, |comp| {
        if kind == 3 && !value.is_null() {
            *value = c_int::from(comp.instance.phase == Phase::Failed);
            OK
        } else {
            DISCARD
        }
    })
}
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(c: *mut c_void, _kind: c_int, _value: *mut *const c_char) -> Fmi2Status {
    with(c, |_| DISCARD)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resource_uri_names_the_folder_on_either_system() {
        assert_eq!(uri_to_path("file:///tmp/a%20b/resources").unwrap(), std::path::PathBuf::from("/tmp/a b/resources"));
        assert_eq!(uri_to_path("file://localhost/tmp/x").unwrap(), std::path::PathBuf::from("/tmp/x"));
        assert!(uri_to_path("http://host/x").is_err());
        // Windows importers pass file:///C:/…; the slash before the drive is the URI's.
        assert_eq!(drive_path("/C:/Users/me/resources", true), "C:/Users/me/resources");
        assert_eq!(drive_path("/z:/x", true), "z:/x");
        assert_eq!(drive_path("/C:/x", false), "/C:/x");
        assert_eq!(drive_path("/tmp/C:", true), "/tmp/C:");
        assert_eq!(drive_path("/1:/x", true), "/1:/x");
    }
}
