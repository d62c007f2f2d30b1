//! The module's functions, each the command of the same name as data:
//! `simulate` (the report `simulate --json` prints, with each case's
//! trajectory as numpy arrays), `optimize` (the gain file optimize writes),
//! `assess` (what `assess --json` prints) and `identify` (the plant file
//! `identify --out` writes).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use numpy::PyArray1;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use quadtune_sim::{Axis, Trajectory};
use quadtune_tune::analysis::assess::LoopModel;
use quadtune_tune::output::simulation::{self, Report};
use quadtune_tune::search::Progress;
use quadtune_tune::tuning;

use crate::{
    Loaded, Stop, interruptible, load_gains, load_suite, problems_error, to_python, tune_error,
    tune_options,
};

/// `suite` read ([`load_suite`]), or the built-in suite `default` for None.
fn load_suite_or(
    py: Python<'_>,
    suite: Option<Bound<'_, PyAny>>,
    default: &str,
) -> PyResult<Loaded> {
    match suite {
        Some(s) if !s.is_none() => load_suite(&s),
        _ => load_suite(pyo3::types::PyString::new(py, default).as_any()),
    }
}

/// Flies a suite's cases with some gains (nominal vehicle), and returns
/// what `quadtune simulate --json` prints: per case its metrics, cost and
/// status, per axis the cost and margins; each case also holds its
/// `trajectory`, a dict of numpy arrays named as the trajectory CSV's
/// columns (t, x, ..., u4, r11, ..., r33).
///
/// suite: "paper" (default), "flight", "x500", a path or a scenario dict.
/// gains: a gain file (dict or path); default the suite's seed gains.
/// case: one case's name; default every case. seed: the sensor noise's.
#[pyfunction]
#[pyo3(signature = (suite=None, gains=None, case=None, seed=None),
       text_signature = "(suite='paper', gains=None, case=None, seed=None)")]
pub fn simulate<'py>(
    py: Python<'py>,
    suite: Option<Bound<'py, PyAny>>,
    gains: Option<Bound<'py, PyAny>>,
    case: Option<&str>,
    seed: Option<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let loaded = load_suite_or(py, suite, "paper")?;
    let scenario = &loaded.scenario;
    let (gains, gains_source) = load_gains(gains.as_ref(), scenario)?;
    let cases: Vec<usize> = match case {
        None => (0..scenario.cases.len()).collect(),
        Some(name) => match scenario.cases.iter().position(|c| c.name == name) {
            Some(i) => vec![i],
            None => {
                let known: Vec<&str> = scenario.cases.iter().map(|c| c.name.as_str()).collect();
                return Err(PyValueError::new_err(format!(
                    "case: no case {name:?} in scenario {:?}; it has {}",
                    scenario.name,
                    known.join(", ")
                )));
            }
        },
    };
    let seed = seed.unwrap_or(scenario.monte_carlo.seed);
    // A case is one rollout with no check of its own: an interrupt
    // abandons the flight, which ends after the case it is flying.
    let stop = Arc::new(AtomicBool::new(false));
    let stopped = stop.clone();
    let flown = interruptible(
        py,
        Stop::Abandons(Some(&stop)),
        |_| Ok(()),
        move || {
            let scenario = &loaded.scenario;
            let mut columns: Vec<Vec<Vec<f64>>> = Vec::new();
            let mut record = |_: usize, t: &Trajectory| -> Result<(), Cut> {
                if stopped.load(Ordering::SeqCst) {
                    return Err(Cut);
                }
                columns.push(trajectory_columns(t));
                Ok(())
            };
            let (outcomes, margins) =
                simulation::fly(scenario, &gains, &cases, None, seed, Some(&mut record))?;
            let report = Report {
                margins: &margins,
                scenario,
                scenario_source: &loaded.source,
                gains_source: &gains_source,
                seed,
                samples: None,
                outcomes: &outcomes,
            }
            .json();
            Ok((report, columns))
        },
    )?;
    // Only an abandoned flight is cut, and its call has raised.
    let (report, columns) =
        flown.map_err(|Cut| PyRuntimeError::new_err("quadtune: a flight cut, not abandoned"))?;
    let doc = to_python(py, &report)?.cast_into::<PyDict>()?;
    let listed = doc
        .get_item("cases")?
        .ok_or_else(|| PyRuntimeError::new_err("quadtune: the report lists no cases"))?;
    let listed = listed.cast::<PyList>()?;
    let names: Vec<&str> = Trajectory::CSV_HEADER.split(',').collect();
    for (case, columns) in listed.iter().zip(columns) {
        let trajectory = PyDict::new(py);
        for (name, column) in names.iter().zip(columns) {
            trajectory.set_item(*name, PyArray1::from_vec(py, column))?;
        }
        case.set_item("trajectory", trajectory)?;
    }
    Ok(doc)
}

/// A flight stopped between cases.
struct Cut;

/// A trajectory as the columns of its CSV (spec section 6), in order.
fn trajectory_columns(t: &Trajectory) -> Vec<Vec<f64>> {
    let width = Trajectory::CSV_HEADER.split(',').count();
    let mut columns = vec![Vec::with_capacity(t.rows.len()); width];
    for row in &t.rows {
        for (column, v) in columns.iter_mut().zip(row.csv_values()) {
            column.push(v);
        }
    }
    columns
}

/// Each axis's rollouts so far and the latest best its search reported,
/// and whether they changed since the callback last saw them: the
/// engine's threads write it, the waiting Python thread reads it. A
/// search's parallel starts report their own counts, so the count kept is
/// the largest heard.
#[derive(Default)]
struct Latest(Mutex<[Heard; 4]>);

/// An axis's (rollouts, best), if heard, and whether it is news.
type Heard = (Option<(usize, f64)>, bool);

impl Progress for Latest {
    fn update(&self, axis: Axis, rollouts: usize, best: f64) {
        let mut all = self.0.lock().unwrap_or_else(|p| p.into_inner());
        let most = all[axis.index()]
            .0
            .map_or(rollouts, |(r, _)| r.max(rollouts));
        all[axis.index()] = (Some((most, best)), true);
    }
}

/// Tunes, as `quadtune optimize` does, and returns the gain file it would
/// write, as a dict (spec section 6: the gains, provenance, the score
/// beside the baseline's, the assessment, the convergence log).
///
/// suite: "flight" (default), "paper", "x500", a path or a scenario dict.
/// axis: "roll", "pitch", "yaw", "altitude", a comma list, or "all".
/// progress: called as progress(axis, rollouts, best) as the search goes
/// (from the calling thread, about every 50 ms while something changed):
/// the rollouts the axis has asked for, and the best objective of the
/// search's current stage (the global stage flies one draw).
/// options: optimize's (method, seed, budget, neighbourhood, max_ms,
/// structure).
#[pyfunction]
#[pyo3(signature = (suite=None, axis="all", progress=None, **options),
       text_signature = "(suite='flight', axis='all', progress=None, **options)")]
pub fn optimize<'py>(
    py: Python<'py>,
    suite: Option<Bound<'py, PyAny>>,
    axis: &str,
    progress: Option<Bound<'py, PyAny>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let loaded = load_suite_or(py, suite, "flight")?;
    let settings = loaded.settings()?;
    let options = tune_options(axis, options)?;
    let request = options
        .request(Arc::new(loaded.scenario), &loaded.source, settings)
        .map_err(problems_error)?;
    if let Some(p) = &progress
        && !p.is_callable()
    {
        return Err(PyValueError::new_err(
            "progress: expected a callable progress(axis, rollouts, best), or None",
        ));
    }
    let latest = Arc::new(Latest::default());
    let stop = Arc::new(AtomicBool::new(false));
    let tick = |_: Python<'_>| -> PyResult<()> {
        let Some(callback) = &progress else {
            return Ok(());
        };
        let changed: Vec<(Axis, usize, f64)> = {
            let mut all = latest.0.lock().unwrap_or_else(|p| p.into_inner());
            Axis::ALL
                .into_iter()
                .filter_map(|a| {
                    let (seen, changed) = &mut all[a.index()];
                    let fresh = seen.filter(|_| *changed);
                    *changed = false;
                    fresh.map(|(r, b)| (a, r, b))
                })
                .collect()
        };
        for (axis, rollouts, best) in changed {
            callback.call1((axis.name(), rollouts, best))?;
        }
        Ok(())
    };
    let (searched, stop_) = (latest.clone(), stop.clone());
    let (request, outcome) = interruptible(py, Stop::Waits(&stop), tick, move || {
        let outcome = tuning::run(&request, searched, stop_);
        (request, outcome)
    })?;
    let outcome = outcome.map_err(tune_error)?;
    let text = outcome.gain_file(&request).to_text();
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        PyOSError::new_err(format!("quadtune: the gain file does not read back: {e}"))
    })?;
    to_python(py, &value)
}

/// Linearises the vehicle at hover with some gains and returns what
/// `quadtune assess --json` prints: stability (continuous and sampled),
/// the modes, and each loop's margins (Ms, gain and phase margins) as
/// flown, with the filters, delay and sampling of the suite.
///
/// suite: "paper" (default), "flight", "x500", a path or a scenario dict.
/// gains: a gain file (dict or path); default the suite's seed gains.
#[pyfunction]
#[pyo3(signature = (suite=None, gains=None), text_signature = "(suite='paper', gains=None)")]
pub fn assess<'py>(
    py: Python<'py>,
    suite: Option<Bound<'py, PyAny>>,
    gains: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let loaded = load_suite_or(py, suite, "paper")?;
    let (gains, gains_source) = load_gains(gains.as_ref(), &loaded.scenario)?;
    let Loaded {
        scenario, source, ..
    } = loaded;
    let mut doc = interruptible(
        py,
        Stop::Abandons(None),
        |_| Ok(()),
        move || LoopModel::new(&scenario).assess(gains).to_json(),
    )?;
    doc["gains"] = gains_source.into();
    doc["scenario"] = source.into();
    to_python(py, &doc)
}

/// Identifies the rate plants of a PX4 flight log (.ulg) and returns the
/// plant file `quadtune identify --out` writes, as a dict (spec 8): per
/// axis E, tau_m, T_d, the fit on held-out data, the replay of the log's
/// own loop, and whether it is trusted. What was read around (a log cut
/// short, corrupt stretches) is issued as warnings; a log that cannot be
/// identified raises ValueError with the reason and what to log instead.
///
/// axes: a list of "roll", "pitch", "yaw"; default all three.
#[pyfunction]
#[pyo3(signature = (path, axes=None))]
pub fn identify<'py>(
    py: Python<'py>,
    path: PathBuf,
    axes: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyAny>> {
    let axes = rate_axes(axes)?;
    let shown = path.display().to_string();
    // The read too is off the GIL: a log may be 2 GiB, and a path may name
    // a FIFO whose writer never comes.
    let read_as = shown.clone();
    let found = interruptible(
        py,
        Stop::Abandons(None),
        |_| Ok(()),
        move || {
            let shown = read_as;
            let bytes = quadtune_ulog::read_file_bytes(&path).map_err(|e| match e {
            quadtune_ulog::Error::FileTooLarge { size, limit, .. } => {
                PyValueError::new_err(format!(
                    "{shown}: {size} bytes, more than the {limit} a log may have; cut it to the flight"
                ))
            }
            quadtune_ulog::Error::Io { source, .. } => {
                std::io::Error::new(source.kind(), format!("{shown}: cannot read: {source}"))
                    .into()
            }
            // Names its path itself.
            e @ quadtune_ulog::Error::NotAFile { .. } => PyValueError::new_err(e.to_string()),
            e => PyValueError::new_err(format!("{shown}: {e}")),
        })?;
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            quadtune_identify::identify(&bytes, &name, &quadtune_identify::Settings { axes })
                .map_err(|refusal| {
                    PyValueError::new_err(format!("{shown}: cannot identify: {refusal}"))
                })
        },
    )??;
    if !found.warnings.is_empty() {
        let warnings = py.import("warnings")?;
        for w in &found.warnings {
            warnings.call_method1("warn", (format!("{shown}: {w}"),))?;
        }
    }
    let value = serde_json::to_value(&found.plant)
        .map_err(|e| PyOSError::new_err(format!("quadtune: the plant file: {e}")))?;
    to_python(py, &value)
}

/// The PX4 flight log (.ulg, as bytes) that a simulated
/// system-identification flight of the suite leaves, as `quadtune simulate
/// --ulog --excite` writes it: hover, attitude doublets of `amplitude_rad`
/// on each of `axes` in turn for `seconds`, hover; the suite's cascade and
/// its baseline gains, its gyro noise and filters, logged at `log_hz`
/// (default every control period). A log whose plant is known, for
/// `identify`.
#[pyfunction]
#[pyo3(signature = (suite=None, axes=None, seconds=10.0, amplitude_rad=quadtune_identify::flight_log::AMPLITUDE_RAD, log_hz=None),
       text_signature = "(suite='x500', axes=None, seconds=10.0, amplitude_rad=0.15, log_hz=None)")]
pub fn flight_log<'py>(
    py: Python<'py>,
    suite: Option<Bound<'py, PyAny>>,
    axes: Option<Vec<String>>,
    seconds: f64,
    amplitude_rad: f64,
    log_hz: Option<f64>,
) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
    let loaded = load_suite_or(py, suite, "x500")?;
    let axes = rate_axes(axes)?;
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 600.0) {
        return Err(PyValueError::new_err(format!(
            "seconds: must be in (0, 600] s per axis, got {seconds}"
        )));
    }
    let scenario = quadtune_identify::flight_log::sysid_scenario(
        &loaded.scenario,
        &axes,
        seconds,
        amplitude_rad,
    );
    let problems = scenario.problems();
    if !problems.0.is_empty() {
        return Err(problems_error(problems));
    }
    let control_hz = scenario.simulation.control_hz;
    if let Some(hz) = log_hz
        && !(hz.is_finite() && hz > 0.0 && hz <= control_hz)
    {
        return Err(PyValueError::new_err(format!(
            "log_hz: must be in (0, {control_hz}] Hz (the loop's rate), got {hz}"
        )));
    }
    // One rollout, with no check of its own.
    let bytes = interruptible(
        py,
        Stop::Abandons(None),
        |_| Ok(()),
        move || quadtune_identify::flight_log::write_log(&scenario, 0, log_hz),
    )?
    .map_err(|e| PyValueError::new_err(format!("suite: {e}")))?;
    Ok(pyo3::types::PyBytes::new(py, &bytes))
}

/// Rate axes by name (roll, pitch, yaw), each once; all three for None.
fn rate_axes(names: Option<Vec<String>>) -> PyResult<Vec<Axis>> {
    let Some(names) = names else {
        return Ok(quadtune_identify::Settings::default().axes);
    };
    let mut axes = Vec::new();
    for name in &names {
        match Axis::from_name(name) {
            Some(a) if a != Axis::Altitude => {
                if !axes.contains(&a) {
                    axes.push(a);
                }
            }
            _ => {
                return Err(PyValueError::new_err(format!(
                    "axes: expected roll, pitch or yaw, got {name:?}"
                )));
            }
        }
    }
    if axes.is_empty() {
        return Err(PyValueError::new_err(
            "axes: name at least one of roll, pitch, yaw",
        ));
    }
    Ok(axes)
}
