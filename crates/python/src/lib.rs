//! quadtune-python: the engine as the Python module `quadtune` (PyO3,
//! built by maturin as one abi3 wheel for CPython 3.9 and later). It adds
//! no tuning logic of its own: it reads Python's arguments into the types
//! the command line reads (a suite into a checked [`Scenario`], options into
//! [`TuneOptions`], a gain file into [`GainFile`]), calls the same engine,
//! and hands back what the command line would print or write, as Python
//! dicts and numpy arrays.
//!
//! - [`objective::Objective`]: one loop's tuning objective, the function
//!   `optimize` minimises, for any optimiser to call (singly or in batches
//!   on every core);
//! - [`calls`]: `simulate`, `optimize`, `assess` and `identify`.
//!
//! Every call's work (rollouts, a log's reading and identification, a
//! linearisation) runs on a thread of its own with the GIL released
//! ([`interruptible`]): Python's other threads go on, and Ctrl-C raises
//! `KeyboardInterrupt` within [`POLL`], stopping the call's work (and
//! only that call's: each has its own stop flag) at its next check, or
//! leaving it to end unseen where it has none ([`Stop`]). A panic in the
//! engine becomes a `RuntimeError`, bad input a `ValueError` naming the
//! field, an unreadable file an `OSError`.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use quadtune_sim::{ControlGains, Scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::output::gain_file::GainFile;
use quadtune_tune::request::TuneOptions;

pub mod calls;
pub mod objective;

/// The module `quadtune`.
#[pymodule]
#[pyo3(name = "quadtune")]
fn quadtune_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<objective::Objective>()?;
    m.add_function(wrap_pyfunction!(calls::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(calls::optimize, m)?)?;
    m.add_function(wrap_pyfunction!(calls::assess, m)?)?;
    m.add_function(wrap_pyfunction!(calls::identify, m)?)?;
    m.add_function(wrap_pyfunction!(calls::flight_log, m)?)?;
    #[cfg(feature = "test-hooks")]
    m.add_function(wrap_pyfunction!(panic, m)?)?;
    Ok(())
}

/// For the tests (built only with the `test-hooks` feature, which the
/// public wheel leaves out): a panic on the engine's thread, which arrives
/// as a `RuntimeError` like any panic of the engine's would.
#[cfg(feature = "test-hooks")]
#[pyfunction]
#[pyo3(name = "_panic")]
fn panic(py: Python<'_>, message: String) -> PyResult<()> {
    interruptible(
        py,
        Stop::Abandons(None),
        |_| Ok(()),
        move || panic!("{message}"),
    )
}

/// How often a waiting call looks at Python's signals and its progress.
const POLL: Duration = Duration::from_millis(50);

/// What a call's interrupt does to its work. Each call has a stop flag of
/// its own: an interrupt of one call (Ctrl-C reaches the main thread's)
/// never cuts another's.
#[derive(Clone, Copy)]
pub(crate) enum Stop<'a> {
    /// The work checks the flag within a rollout's time (the objective's
    /// rollouts, a search): it is set and the call waits for the work to
    /// end, so that nothing of the call outlives it.
    Waits(&'a AtomicBool),
    /// The work has no check of its own to wait for (identify, assess, a
    /// flight log), or may not look at it for long (simulate, between
    /// cases): the call raises at once and leaves the work to end on its
    /// thread, its result dropped; the flag, if any, is set so that it ends
    /// at its next check.
    Abandons(Option<&'a AtomicBool>),
}

/// Runs `work` on a thread of its own with the GIL released, and waits
/// for it, every [`POLL`] checking Python's signals and calling `tick`
/// (with the GIL: a progress callback). A signal's exception (Ctrl-C's
/// `KeyboardInterrupt`), or `tick`'s, ends the call as `stop` says and is
/// raised: a call that was cut never returns what its work made. A panic
/// in the work is a `RuntimeError`.
///
/// The work owns what it uses (`'static`): a call may return before it
/// ends ([`Stop::Abandons`]).
pub(crate) fn interruptible<T: Send + 'static>(
    py: Python<'_>,
    stop: Stop<'_>,
    mut tick: impl FnMut(Python<'_>) -> PyResult<()>,
    work: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    let (tx, mut rx) = mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("quadtune".into())
        .spawn(move || {
            // The receiver is gone when the call was abandoned.
            let _ = tx.send(catch_unwind(AssertUnwindSafe(work)));
        })
        .map_err(|e| PyRuntimeError::new_err(format!("quadtune: cannot start a thread: {e}")))?;
    loop {
        let (back, got) = py.detach(move || {
            let got = rx.recv_timeout(POLL);
            (rx, got)
        });
        rx = back;
        match got {
            Ok(Ok(value)) => return Ok(value),
            Ok(Err(panic)) => return Err(panicked(panic)),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "quadtune: the engine's thread ended without a result",
                ));
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if let Err(e) = py.check_signals().and_then(|()| tick(py)) {
                    match stop {
                        Stop::Waits(flag) => {
                            flag.store(true, Ordering::SeqCst);
                            // The work ends at its next check of the flag;
                            // what it made, cut short, is dropped.
                            let _ = py.detach(move || rx.recv());
                        }
                        Stop::Abandons(flag) => {
                            if let Some(flag) = flag {
                                flag.store(true, Ordering::SeqCst);
                            }
                        }
                    }
                    return Err(e);
                }
            }
        }
    }
}

/// A panic's payload as a `RuntimeError`.
fn panicked(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    PyRuntimeError::new_err(format!("quadtune: internal error (a bug): {what}"))
}

/// A tuning error as Python's: an unreadable file is an `OSError`
/// (`FileNotFoundError` where it is missing), anything else a `ValueError`:
/// the input was bad, and the message names the file, field and reason.
pub(crate) fn tune_error(e: quadtune_tune::Error) -> PyErr {
    match e {
        quadtune_tune::Error::Input(e) => sim_error(e),
        quadtune_tune::Error::Search(_) | quadtune_tune::Error::Plot(_) => {
            PyRuntimeError::new_err(e.to_string())
        }
        e => PyValueError::new_err(e.to_string()),
    }
}

/// [`tune_error`] for an input error.
pub(crate) fn sim_error(e: quadtune_sim::Error) -> PyErr {
    match &e {
        quadtune_sim::Error::Io { cause, .. } if cause.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        quadtune_sim::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A suite and where it came from, as the command line loads one.
pub(crate) struct Loaded {
    /// The scenario, checked.
    pub scenario: Scenario,
    /// What provenance records: a built-in suite's name as the command
    /// line records it (so that `quadtune report` reads the gain file), or
    /// the file's path.
    pub source: String,
    /// What error messages and relative paths are read against.
    pub origin: PathBuf,
}

impl Loaded {
    /// The suite's `tuning` block, checked.
    pub fn settings(&self) -> PyResult<TuningSettings> {
        TuningSettings::of(&self.scenario, &self.origin).map_err(sim_error)
    }
}

/// The built-in suites, by the name Python gives them.
const BUILT_IN: [(&str, &str, &str); 3] = [
    ("paper", "built-in paper suite", "scenarios/paper.json"),
    ("flight", "built-in flight suite", "scenarios/flight.json"),
    ("x500", "scenarios/x500.json", "scenarios/x500.json"),
];

/// `suite` read: `"paper"`, `"flight"` or `"x500"` (the suites compiled
/// in), a path (`str` or `os.PathLike`) to a scenario file, or a scenario
/// as a dict (which cannot name a plant file: there is no file to find it
/// beside).
pub(crate) fn load_suite(suite: &Bound<'_, PyAny>) -> PyResult<Loaded> {
    if let Ok(name) = suite.extract::<String>()
        && let Some(&(_, source, path)) = BUILT_IN.iter().find(|(n, _, _)| *n == name)
    {
        let scenario = match name.as_str() {
            "paper" => quadtune_sim::paper_scenario(),
            "flight" => quadtune_sim::flight_scenario(),
            _ => quadtune_sim::x500_scenario(),
        };
        return Ok(Loaded {
            scenario,
            source: source.into(),
            origin: PathBuf::from(path),
        });
    }
    if suite.is_instance_of::<pyo3::types::PyDict>() {
        let text = json_text(suite, "suite")?;
        let origin = PathBuf::from("suite (a dict)");
        return Ok(Loaded {
            scenario: Scenario::from_json(&text, &origin).map_err(sim_error)?,
            source: "a scenario given as a Python dict".into(),
            origin,
        });
    }
    let Ok(path) = suite.extract::<PathBuf>() else {
        return Err(PyValueError::new_err(format!(
            "suite: expected \"paper\", \"flight\", \"x500\", a scenario file's path or a scenario dict, got {}",
            suite.repr()?
        )));
    };
    Ok(Loaded {
        scenario: Scenario::from_file(&path).map_err(sim_error)?,
        source: path.display().to_string(),
        origin: path,
    })
}

/// `gains` read: `None` (the suite's seed gains), a gain file's path or a
/// gain file as a dict; and how output names them.
pub(crate) fn load_gains(
    gains: Option<&Bound<'_, PyAny>>,
    scenario: &Scenario,
) -> PyResult<(ControlGains, String)> {
    let Some(gains) = gains.filter(|g| !g.is_none()) else {
        return Ok((scenario.seed_gains(), "the scenario's seed gains".into()));
    };
    Ok((gain_file(gains, "gains")?.axes, gain_label(gains)?))
}

/// The gain file `file` (a dict, or a path) names, checked.
pub(crate) fn gain_file(file: &Bound<'_, PyAny>, argument: &str) -> PyResult<GainFile> {
    if file.is_instance_of::<pyo3::types::PyDict>() {
        let text = json_text(file, argument)?;
        return GainFile::from_json(&text, Path::new(&format!("{argument} (a dict)")))
            .map_err(sim_error);
    }
    let path: PathBuf = file.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "{argument}: expected a gain file as a dict or its path, got {}",
            file.repr().map_or_else(|_| "?".into(), |r| r.to_string())
        ))
    })?;
    GainFile::from_file(&path).map_err(sim_error)
}

fn gain_label(gains: &Bound<'_, PyAny>) -> PyResult<String> {
    Ok(match gains.extract::<PathBuf>() {
        Ok(path) => path.display().to_string(),
        Err(_) => "a gain file given as a Python dict".into(),
    })
}

/// Most bytes of JSON a dict argument may make (a scenario, a gain file):
/// far above any real one (the x500 suite is 6 KB).
const MAX_JSON_BYTES: usize = 16 << 20;

/// A JSON-shaped Python value (dicts, lists, str, numbers, bool, None) as
/// JSON text, for the serde readers that check it; `argument` names it in
/// the error. Python's own `json.dumps` writes it: it refuses a value that
/// contains itself and NaN (no JSON number), where a walk of our own would
/// recurse without end.
pub(crate) fn json_text(value: &Bound<'_, PyAny>, argument: &str) -> PyResult<String> {
    let py = value.py();
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("allow_nan", false)?;
    let text: String = py
        .import("json")?
        .call_method("dumps", (value,), Some(&kwargs))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "{argument}: not JSON-shaped data (dicts with str keys, lists, str, finite numbers, bool, None): {e}"
            ))
        })?
        .extract()?;
    if text.len() > MAX_JSON_BYTES {
        return Err(PyValueError::new_err(format!(
            "{argument}: {} bytes of JSON, more than the {MAX_JSON_BYTES} one argument may hold",
            text.len()
        )));
    }
    Ok(text)
}

/// A serde value as the Python value of its JSON (dicts, lists, floats).
pub(crate) fn to_python<'py>(
    py: Python<'py>,
    value: &impl serde::Serialize,
) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value)
        .map_err(|e| PyRuntimeError::new_err(format!("quadtune: cannot convert a result: {e}")))
}

/// `optimize`'s options (`TuneOptions`' fields: method, seed, budget,
/// neighbourhood, max_ms, structure) with `axis`, checked by the code that
/// checks the command line's flags; an unknown option is named.
pub(crate) fn tune_options(
    axis: &str,
    options: Option<&Bound<'_, pyo3::types::PyDict>>,
) -> PyResult<TuneOptions> {
    let mut map = serde_json::Map::new();
    for (key, value) in options.into_iter().flat_map(|d| d.iter()) {
        let key: String = key.extract()?;
        // None for an option is its default, as when it is left out.
        if let Some(v) = option_value(&key, &value)? {
            map.insert(key, v);
        }
    }
    // (Python itself refuses an `axis` among them: it is an argument.)
    map.insert("axis".into(), axis.into());
    serde_json::from_value::<TuneOptions>(serde_json::Value::Object(map)).map_err(|e| {
        PyValueError::new_err(format!(
            "options: {e} (optimize's options: method, seed, budget, neighbourhood, max_ms, structure)"
        ))
    })
}

/// One option's value as JSON: a bool, an integer (numpy's too), a finite
/// float, a str; `None` for Python's None.
fn option_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Option<serde_json::Value>> {
    use serde_json::Value;
    if v.is_none() {
        return Ok(None);
    }
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Some(Value::Bool(b.is_true())));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(Some(s.into()));
    }
    if let Ok(i) = v.extract::<i64>() {
        return Ok(Some(i.into()));
    }
    if let Ok(f) = v.extract::<f64>() {
        return serde_json::Number::from_f64(f)
            .map(|n| Some(Value::Number(n)))
            .ok_or_else(|| PyValueError::new_err(format!("{key}: must be finite, got {f}")));
    }
    Err(PyValueError::new_err(format!(
        "{key}: expected a number, a str, a bool or None, got {}",
        v.repr()?
    )))
}

/// Every problem of a request, one `option: reason` line each, as a
/// `ValueError`.
pub(crate) fn problems_error(p: quadtune_sim::Problems) -> PyErr {
    let lines: Vec<String> =
        p.0.iter()
            .map(|q| format!("{}: {}", q.path, q.reason))
            .collect();
    PyValueError::new_err(lines.join("\n"))
}
