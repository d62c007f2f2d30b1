//! `quadtune.Objective`: one loop's tuning objective, exactly the function
//! `optimize` minimises on that loop (the cost of spec 4b and 4c over the
//! tuning draws plus the penalties of its limits), over the search box the
//! tuner itself uses: coordinates in [0, 1]^d, the gains log-uniform within
//! `bounds_decades` of the seed (b and c linear), PX4's ranges on a
//! cascade. Any optimiser can call it on a vector, or on the rows of a
//! matrix in one parallel batch; the result of either is the same, bit for
//! bit.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use quadtune_sim::{Axis, ControlGains, LoopGains};
use quadtune_tune::objective::AxisObjective;
use quadtune_tune::request::TuningRequest;
use quadtune_tune::suite::Suite;
use quadtune_tune::tuning::score_record;

use crate::{
    Stop, gain_file, interruptible, json_text, load_suite, problems_error, to_python, tune_options,
};

/// Most rows one `batch` call may score: its rollouts are held in memory
/// together (a million rows of a 16-rollout loop would be some 2 GB).
const MAX_BATCH_ROWS: usize = 100_000;

/// Rows a batch scores between looks at its stop flag: enough rollouts
/// to keep many cores busy (4,096 on the flight suite), few enough
/// margins to work out that Ctrl-C waits a fraction of a second for them.
const SLICE_ROWS: usize = 256;

/// One loop's tuning objective: `Objective(suite, axis, **options)`.
///
/// `suite` is "paper", "flight", "x500", a scenario file's path or a
/// scenario dict; `axis` is "roll", "pitch", "yaw" or "altitude"; `gains`
/// (a gain file, dict or path; default the suite's seed gains) are the
/// other loops' gains and the centre of the box, as optimize's seed;
/// options are optimize's (structure, neighbourhood, max_ms, method; seed
/// and budget do not change the objective, and are accepted so that one
/// dict of options serves both).
///
/// Calling it on a vector x of length `len(names)` inside `bounds` returns
/// the objective optimize minimises (cost plus penalties; for the default
/// staged search its Nelder-Mead stage's, the limits held on the widened
/// draws' loops too: [`TuningRequest::search_objective`]); `batch(X)`
/// scores the rows of a 2-D array on every core. `gains(x)` gives the
/// loop's gains at x, `evaluate(gain_file)` the score block a gain file
/// holds for this loop.
#[pyclass(frozen, module = "quadtune")]
pub struct Objective {
    /// The objective; each call flies a copy with a stop flag of its own
    /// ([`Objective::run`]).
    objective: AxisObjective,
    request: TuningRequest,
    suite: Arc<Suite>,
    budget: usize,
}

#[pymethods]
impl Objective {
    #[new]
    #[pyo3(signature = (suite, axis, gains=None, **options))]
    fn new(
        py: Python<'_>,
        suite: &Bound<'_, PyAny>,
        axis: &str,
        gains: Option<&Bound<'_, PyAny>>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let Some(axis_of) = Axis::from_name(axis) else {
            return Err(PyValueError::new_err(format!(
                "axis: expected roll, pitch, yaw or altitude (an objective scores one loop), got {axis:?}"
            )));
        };
        let loaded = load_suite(suite)?;
        let settings = loaded.settings()?;
        let options = tune_options(axis, options)?;
        let source = loaded.source.clone();
        let mut request = options
            .request(Arc::new(loaded.scenario), &source, settings)
            .map_err(problems_error)?;
        if let Some(g) = gains.filter(|g| !g.is_none()) {
            let given = gain_file(g, "gains")?.axes;
            let tuned = request.seed_gains.structure();
            if given.structure() != tuned {
                return Err(PyValueError::new_err(format!(
                    "gains: the file holds {} gains, and the objective tunes the {tuned} structure; pass structure=\"{}\"",
                    given.structure(),
                    given.structure()
                )));
            }
            request.seed_gains = given;
            request.seed_gains_source = "the gains given".into();
            let problems = request.problems();
            if !problems.is_empty() {
                return Err(problems_error(problems));
            }
        }
        // The suite's draws' loop models and the baseline's score (which
        // the objective holds each part to, where the suite asks) take a
        // moment: without the GIL.
        let (request, suite, objective) = interruptible(
            py,
            Stop::Abandons(None),
            |_| Ok(()),
            move || {
                let suite = request.suite();
                let objective = request.search_objective(axis_of, &suite);
                (request, suite, objective)
            },
        )?;
        let budget = request.budget();
        Ok(Objective {
            objective,
            request,
            suite: Arc::new(suite),
            budget,
        })
    }

    /// The searched parameters, in the order of a vector's coordinates.
    #[getter]
    fn names(&self) -> Vec<&'static str> {
        self.objective
            .space
            .params
            .iter()
            .map(|(p, _, _)| p.name())
            .collect()
    }

    /// (lower, upper): the search box, a list of zeros and a list of ones.
    #[getter]
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let d = self.objective.space.dim();
        (vec![0.0; d], vec![1.0; d])
    }

    /// Each searched parameter's range in gain units, {name: (low, high)}:
    /// what coordinates 0 and 1 mean.
    #[getter]
    fn gain_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for &(p, lo, hi) in &self.objective.space.params {
            let (lo, hi) = if p.is_log() {
                (10f64.powf(lo), 10f64.powf(hi))
            } else {
                (lo, hi)
            };
            d.set_item(p.name(), (lo, hi))?;
        }
        Ok(d)
    }

    /// Where optimize starts: the seed gains' coordinates.
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let space = &self.objective.space;
        PyArray1::from_vec(py, space.coordinates(&space.start))
    }

    /// Rollouts one call flies: cases that step or push this loop, times
    /// the tuning draws.
    #[getter]
    fn rollouts_per_call(&self) -> usize {
        self.objective.rollouts_per_candidate()
    }

    /// Rollouts `optimize(suite, axis, **options)` spends on this loop:
    /// the suite's budget (`tuning.budget`), else the default. On the
    /// flight suite `optimize --axis all` gives each loop a quarter of it.
    #[getter]
    fn budget(&self) -> usize {
        self.budget
    }

    /// Rollouts this objective has been asked for so far.
    #[getter]
    fn rollouts(&self) -> usize {
        self.objective.rollouts.load(Ordering::Relaxed)
    }

    /// The loop ("roll", ...).
    #[getter]
    fn axis(&self) -> &'static str {
        self.objective.axis.name()
    }

    /// The structure tuned ("pid" or "cascade").
    #[getter]
    fn structure(&self) -> String {
        self.request.seed_gains.structure().to_string()
    }

    /// The objective at `x`: cost plus penalties, as optimize sees it.
    fn __call__(&self, py: Python<'_>, x: PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<f64> {
        let x = self.checked(x.as_array().iter().copied().collect(), None)?;
        let values = self.run(py, vec![x])?;
        Ok(values[0])
    }

    /// The objective at each row of the 2-D array `X`, every rollout of
    /// the batch flown in parallel: equal to calling it on each row.
    fn batch<'py>(
        &self,
        py: Python<'py>,
        xs: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xs = xs.as_array();
        if xs.nrows() > MAX_BATCH_ROWS {
            return Err(PyValueError::new_err(format!(
                "X: {} rows, more than the {MAX_BATCH_ROWS} one batch may score; split it",
                xs.nrows()
            )));
        }
        let rows = xs
            .rows()
            .into_iter()
            .enumerate()
            .map(|(i, row)| self.checked(row.iter().copied().collect(), Some(i)))
            .collect::<PyResult<Vec<_>>>()?;
        Ok(PyArray1::from_vec(py, self.run(py, rows)?))
    }

    /// This loop's gains at `x`, as a gain file holds them.
    fn gains<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = self.checked(x.as_array().iter().copied().collect(), None)?;
        let (gains, _) = self.objective.space.gains(&x);
        to_python(py, &gains)
    }

    /// The coordinates of one loop's gains (a dict as `gains(x)` returns
    /// it, or a gain file's `axes[axis]`): the inverse of `gains`, so that
    /// `f(f.coordinates(g))` is the objective at `g`. A gain outside the
    /// box, one of the other structure, or one the objective holds (N, a
    /// parameter `fixed`) at another value raises `ValueError`.
    fn coordinates<'py>(
        &self,
        py: Python<'py>,
        gains: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let text = json_text(gains, "gains")?;
        let g: LoopGains = serde_json::from_str(&text)
            .map_err(|e| PyValueError::new_err(format!("gains: not one loop's gains: {e}")))?;
        let space = &self.objective.space;
        let kind = |g: &LoopGains| match g {
            LoopGains::Pid(_) => "pid",
            LoopGains::Cascade(_) => "cascade",
        };
        if kind(&g) != kind(&space.seed) {
            return Err(PyValueError::new_err(format!(
                "gains: a {} loop's, but this objective tunes a {} loop",
                kind(&g),
                kind(&space.seed)
            )));
        }
        let x = space.coordinates(&g);
        // The gains at x are g's, to the rounding of log10 and back, or x
        // was clamped into the box (a searched gain) or g's value is not
        // the one the objective holds (the others).
        let (want, got) = (gain_fields(&g), gain_fields(&space.gains(&x).0));
        for name in want
            .keys()
            .chain(got.keys().filter(|k| !want.contains_key(*k)))
        {
            let (v, held) = (&want.get(name), &got.get(name));
            let same = match (v.and_then(|v| v.as_f64()), held.and_then(|h| h.as_f64())) {
                (Some(v), Some(h)) => (v - h).abs() <= 1e-12 * v.abs().max(h.abs()),
                _ => v == held,
            };
            if same {
                continue;
            }
            let show =
                |v: &Option<&serde_json::Value>| v.map_or("absent".into(), |v| v.to_string());
            let why = match space.params.iter().find(|(p, _, _)| p.name() == name) {
                Some(&(p, lo, hi)) => {
                    let (lo, hi) = if p.is_log() {
                        (10f64.powf(lo), 10f64.powf(hi))
                    } else {
                        (lo, hi)
                    };
                    format!("{name} = {} is outside the box [{lo}, {hi}]", show(v))
                }
                None => format!(
                    "{name} = {}, but this objective holds it at {}",
                    show(v),
                    show(held)
                ),
            };
            return Err(PyValueError::new_err(format!("gains: {why}")));
        }
        Ok(PyArray1::from_vec(py, x))
    }

    /// The score block of this loop (`score.axes.<axis>`) of a gain file
    /// (a dict, or its path) scored on this objective's suite, the
    /// baseline's and the seed's beside it: exactly what optimize writes
    /// there, and `report --check` recomputes.
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        gain_file_: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let file = gain_file(gain_file_, "gain_file")?;
        let scenario = &self.request.scenario;
        let baseline = scenario.baseline();
        let seed = (self.request.seed_gains != baseline).then_some(self.request.seed_gains);
        let axis = self.objective.axis;
        let gains: ControlGains = file.axes;
        let suite = self.suite.clone();
        let (mine, paper, seed) = interruptible(
            py,
            Stop::Abandons(None),
            |_| Ok(()),
            move || {
                (
                    suite.score_axis(axis, &gains),
                    suite.score_axis(axis, &baseline),
                    seed.map(|s| suite.score_axis(axis, &s)),
                )
            },
        )?;
        let record = score_record(
            &file.tuned,
            self.suite.draws.len(),
            !scenario.sensors.is_perfect(),
            &[mine],
            &[paper],
            seed.as_ref().map(std::slice::from_ref),
        );
        let block = record.axes.get(&axis).ok_or_else(|| {
            pyo3::exceptions::PyRuntimeError::new_err(
                "quadtune: the score has no block of the axis",
            )
        })?;
        to_python(py, block)
    }

    fn __repr__(&self) -> String {
        format!(
            "Objective({:?}, {:?}, structure={:?}): {} parameters {:?}, {} rollouts a call",
            self.request.scenario_source,
            self.objective.axis.name(),
            self.request.seed_gains.structure().to_string(),
            self.objective.space.dim(),
            self.names(),
            self.rollouts_per_call()
        )
    }

    /// Pickling is refused: the objective holds the suite's loop models.
    fn __reduce__(&self) -> PyResult<Bound<'_, PyTuple>> {
        Err(pyo3::exceptions::PyTypeError::new_err(
            "an Objective cannot be pickled; build one in each process from its suite and axis",
        ))
    }
}

/// One loop's fields by name, as its JSON has them.
fn gain_fields(g: &LoopGains) -> serde_json::Map<String, serde_json::Value> {
    match serde_json::to_value(g) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    }
}

impl Objective {
    /// `x` if it is a point of the box: of the box's dimension, finite,
    /// inside [0, 1]; else a `ValueError` naming the coordinate (and the
    /// row of a batch).
    fn checked(&self, x: Vec<f64>, row: Option<usize>) -> PyResult<Vec<f64>> {
        let d = self.objective.space.dim();
        let at = row.map_or(String::new(), |r| format!("X[{r}]: "));
        if x.len() != d {
            return Err(PyValueError::new_err(format!(
                "{at}expected {d} coordinates ({}), got {}",
                self.names().join(", "),
                x.len()
            )));
        }
        for (i, &v) in x.iter().enumerate() {
            if !(0.0..=1.0).contains(&v) {
                let what = if v.is_nan() {
                    "is NaN".to_string()
                } else {
                    format!("= {v} is outside the box [0, 1]")
                };
                return Err(PyValueError::new_err(format!(
                    "{at}x[{i}] ({}) {what}",
                    self.names()[i]
                )));
            }
        }
        Ok(x)
    }

    /// The objective at each of `xs`, without the GIL. Ctrl-C stops it
    /// and raises: its rollouts cut short (valued `+inf` by the engine)
    /// are never returned. The call flies a copy of the objective with a
    /// stop flag of its own, so that one thread's interrupt cuts no other
    /// thread's call; the copies share the rollout count.
    fn run(&self, py: Python<'_>, xs: Vec<Vec<f64>>) -> PyResult<Vec<f64>> {
        let stop = Arc::new(AtomicBool::new(false));
        let objective = with_stop(&self.objective, stop.clone());
        interruptible(
            py,
            Stop::Waits(&stop),
            |_| Ok(()),
            move || {
                // In slices, the flag looked at between them: a batch's
                // margins, worked out before its rollouts fly, do not
                // look at it (20,000 rows' took 17 s on 2 cores). Each
                // value is its row's alone, so the slices change none.
                let stop = objective.stop.clone();
                let mut values = Vec::with_capacity(xs.len());
                for rows in xs.chunks(SLICE_ROWS) {
                    if stop.as_deref().is_some_and(|s| s.load(Ordering::SeqCst)) {
                        break;
                    }
                    let refs: Vec<&Vec<f64>> = rows.iter().collect();
                    values.extend(objective.evaluate_batch(&refs));
                }
                values
            },
        )
    }
}

/// `objective` with the stop flag `stop`: the same problem, the same
/// rollout counts (shared). Every field is named, so that a field the
/// engine adds is a compile error here rather than a copy that leaves it
/// out.
fn with_stop(objective: &AxisObjective, stop: Arc<AtomicBool>) -> AxisObjective {
    let AxisObjective {
        scenario,
        axis,
        base,
        cases,
        draws,
        draw_seed,
        settings,
        space,
        loops,
        rollouts,
        spared,
        stop: _,
        noise_limit,
        baseline_parts,
    } = objective;
    AxisObjective {
        scenario: scenario.clone(),
        axis: *axis,
        base: *base,
        cases: cases.clone(),
        draws: draws.clone(),
        draw_seed: *draw_seed,
        settings: *settings,
        space: space.clone(),
        loops: loops.clone(),
        rollouts: rollouts.clone(),
        spared: spared.clone(),
        stop: Some(stop),
        noise_limit: *noise_limit,
        baseline_parts: *baseline_parts,
    }
}
