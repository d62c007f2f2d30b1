//! The searches through the code path the tuner uses ([`minimise`]), on a
//! function with a known minimum, and a real tuning run: budget, stop,
//! determinism across thread counts, and a gain file that reads back.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use argmin::core::{CostFunction, Error};
use quadtune_sim::{Axis, paper_scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::output::gain_file::GainFile;
use quadtune_tune::request::{Search, SearchPlan, TuningRequest};
use quadtune_tune::search::{
    Method, SearchProblem, SearchSettings, Silent, StageEnd, StopReason, minimise,
};
use quadtune_tune::tuning;

/// Rosenbrock in log-space: x_i = log10 of a gain spanning 1e-2 .. 1e2, mapped
/// from u in [0, 1]; minimum 0 at x = (1, 1, 1), i.e. u = 0.75.
struct LogRosenbrock {
    evaluations: Arc<AtomicUsize>,
}

impl CostFunction for LogRosenbrock {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, Error> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let x: Vec<f64> = u.iter().map(|v| -2.0 + 4.0 * v).collect();
        Ok(x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum())
    }
}

impl SearchProblem for LogRosenbrock {
    fn dim(&self) -> usize {
        3
    }
    fn start(&self) -> Vec<f64> {
        vec![0.25, 0.25, 0.25] // x = -1: a long way round the valley
    }
    fn evaluations_per_candidate(&self) -> usize {
        1
    }
    fn evaluations(&self) -> Arc<AtomicUsize> {
        self.evaluations.clone()
    }
}

fn search(method: Method, budget: usize, stop: bool) -> quadtune_tune::search::Found {
    let problem = LogRosenbrock {
        evaluations: Arc::new(AtomicUsize::new(0)),
    };
    let mut s = SearchSettings::new(method, 3, budget);
    s.swarms = 4;
    s.nm_starts = 4;
    s.nm_sd_tolerance = 1e-12;
    minimise(
        problem,
        Axis::Roll,
        &s,
        Arc::new(Silent),
        Arc::new(AtomicBool::new(stop)),
    )
    .unwrap()
    .0
}

#[test]
fn every_method_finds_the_minimum_of_log_rosenbrock() {
    for (method, tolerance) in [
        (Method::NelderMead, 1e-8),
        (Method::SwarmThenNelderMead, 1e-8),
        (Method::ParticleSwarm, 1e-2),
        (Method::CmaesThenNelderMead, 1e-8),
        (Method::Cmaes, 1e-6),
    ] {
        let found = search(method, 6000, false);
        assert!(
            found.objective < tolerance,
            "{method:?}: {}",
            found.objective
        );
        for u in &found.best {
            assert!((u - 0.75).abs() < 0.01, "{method:?}: {:?}", found.best);
        }
        assert!(
            found.evaluations <= 6000,
            "{method:?} used {}",
            found.evaluations
        );
        // The log is monotone and ends at the result.
        assert!(
            found
                .convergence
                .windows(2)
                .all(|w| w[1].1 <= w[0].1 && w[1].0 >= w[0].0)
        );
        assert_eq!(found.convergence.last().unwrap().1, found.objective);
    }
}

#[test]
fn a_search_keeps_within_its_budget_and_stops_when_asked() {
    for method in [
        Method::NelderMead,
        Method::ParticleSwarm,
        Method::SwarmThenNelderMead,
        Method::Cmaes,
        Method::CmaesThenNelderMead,
    ] {
        for budget in [37, 250] {
            let found = search(method, budget, false);
            assert!(
                found.evaluations <= budget,
                "{method:?}: {} > {budget}",
                found.evaluations
            );
        }
        let stopped = search(method, 6000, true);
        assert!(stopped.interrupted, "{method:?}");
        assert!(
            stopped.evaluations < 100,
            "{method:?}: {}",
            stopped.evaluations
        );
    }
}

/// The Nelder-Mead runs in the order they were started: the polishes from
/// the listed starts, then the restarts around the best.
fn nelder_mead_runs(found: &quadtune_tune::search::Found) -> Vec<String> {
    found
        .termination
        .iter()
        .filter_map(|t| match t {
            StageEnd::Run { run, .. } if run.starts_with("nm ") => Some(run.clone()),
            _ => None,
        })
        .collect()
}

/// Regression: the start's kind was read after the start was taken from the
/// list, so the last listed start (the only one, for plain Nelder-Mead) was
/// counted, stepped and labelled as a restart.
#[test]
fn every_listed_start_is_polished_before_the_first_restart() {
    let runs = nelder_mead_runs(&search(Method::NelderMead, 6000, false));
    assert_eq!(runs[0], "nm polish 1", "{runs:?}");
    assert!(
        runs[1..].iter().all(|r| r.starts_with("nm restart")),
        "{runs:?}"
    );
    assert!(runs.len() >= 3, "two stale restarts end the run: {runs:?}");
    // pso+nm: the best point and the other three swarms' bests (4 swarms,
    // nm_starts 4) are all polished first.
    let runs = nelder_mead_runs(&search(Method::SwarmThenNelderMead, 6000, false));
    let polishes: Vec<String> = (1..=4).map(|k| format!("nm polish {k}")).collect();
    assert_eq!(runs[..4], polishes[..], "{runs:?}");
    assert!(
        runs[4..].iter().all(|r| r.starts_with("nm restart")),
        "{runs:?}"
    );
}

/// A search the budget ends says so in its log's last run, whatever the
/// run before it did (the service's "budget spent" is read from there):
/// Nelder-Mead without the rollouts for one simplex flies none, and
/// IPOP-CMA-ES ends only when its next run no longer fits, even after a
/// run that met its own stopping test.
#[test]
fn the_log_says_so_when_the_budget_ended_the_search() {
    let last = |found: &quadtune_tune::search::Found| {
        found.termination.iter().rev().find_map(|e| match e {
            StageEnd::Run { reason, .. } => Some(reason.clone()),
            _ => None,
        })
    };
    // dim + 1 = 4 points make the first simplex.
    let found = search(Method::NelderMead, 3, false);
    assert_eq!(
        last(&found),
        Some(StopReason::Budget),
        "{:?}",
        found.termination
    );
    for budget in [250, 6000] {
        let found = search(Method::Cmaes, budget, false);
        assert_eq!(
            last(&found),
            Some(StopReason::Budget),
            "{:?}",
            found.termination
        );
    }
}

fn roll_request(budget: usize) -> TuningRequest {
    let scenario = paper_scenario();
    TuningRequest {
        seed_gains: scenario.gains.into(),
        scenario: Arc::new(scenario),
        scenario_source: "built-in".into(),
        axes: vec![Axis::Roll],
        seed_gains_source: "Table 2".into(),
        plant_source: None,
        settings: TuningSettings::default(),
        fixed: Vec::new(),
        plan: SearchPlan {
            budget: Some(budget),
            ..SearchPlan::default()
        },
    }
}

#[test]
fn tuned_roll_beats_table_2_within_the_robustness_limit_on_every_draw() {
    let request = roll_request(4000);
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    let roll = outcome
        .scores
        .iter()
        .find(|s| s.axis == Axis::Roll)
        .unwrap();
    let paper = outcome
        .paper_scores
        .iter()
        .find(|s| s.axis == Axis::Roll)
        .unwrap();
    // Spec 4b: Table 2 costs 4.741 on the nominal roll step, with Ms 3.46
    // there; the neighbourhood's worst draw is worse still.
    let nominal = paper.step.as_ref().unwrap().nominal.cost;
    assert!((nominal - 4.74051800).abs() < 1e-6, "{nominal}");
    assert!(paper.ms > 3.46, "{}", paper.ms);
    assert!(outcome.seed_scores.is_none(), "the seed is the paper's");
    // The paper suite is tuned on the neighbourhood: 8 draws, nominal first.
    assert_eq!(outcome.tuning_draws, 8);
    assert!(
        roll.cost < 0.7 * paper.cost,
        "{} vs {}",
        roll.cost,
        paper.cost
    );
    assert!(roll.ms <= 2.0, "Ms {} on the worst draw", roll.ms);
    assert_eq!(roll.penalty, 0.0, "inside the limit, no penalty");
    assert!(outcome.assessment.is_stable());
    assert!(outcome.tunings[0].rollouts <= 4000);
    // Only roll changed.
    assert_eq!(
        outcome.gains.axis(Axis::Pitch),
        request.seed_gains.axis(Axis::Pitch)
    );
    assert_ne!(
        outcome.gains.axis(Axis::Roll),
        request.seed_gains.axis(Axis::Roll)
    );
}

#[test]
fn the_same_seed_gives_the_same_gain_file_on_one_thread_and_two() {
    let file = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let request = roll_request(300);
            let o =
                tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
            serde_json::to_string(&o.gain_file(&request)).unwrap()
        })
    };
    assert_eq!(file(1), file(2));
}

#[test]
fn a_written_gain_file_reads_back_as_the_same_gains() {
    let request = roll_request(100);
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    let text = serde_json::to_string_pretty(&outcome.gain_file(&request)).unwrap();
    let read = GainFile::from_json(&text, Path::new("g.json")).unwrap();
    let expected = outcome.gains;
    assert_eq!(read.axes, expected);
    assert_eq!(read.tuned, vec![Axis::Roll]);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["schema"], "quadtune.gains/1");
    assert_eq!(v["provenance"]["seed"], 7);
    assert_eq!(v["provenance"]["method"], "cmaes+nm");
    assert!(v["assessment"]["axes"]["roll"]["ms"].is_f64());
    // The log: one named phase per stage, its best never rising within it.
    let phases = v["convergence"]["roll"].as_array().unwrap();
    assert!(!phases.is_empty());
    for phase in phases {
        assert!(phase["stage"].is_string(), "{phase}");
        let best: Vec<f64> = phase["best"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[1].as_f64().unwrap())
            .collect();
        assert!(best.windows(2).all(|w| w[1] <= w[0]), "{phase}");
    }
}

/// The cascade is tuned as the PID is: seeded with the paper's gains mapped,
/// the tuned roll beats that seed and the paper on the same draws inside the
/// Ms limit, stays inside PX4's documented ranges, the other loops keep
/// their mapped seed, the gain file says `cascade` and reads back, and the
/// paper gains it is scored beside are the paper's one-loop PIDs.
#[test]
fn a_tuned_cascade_beats_its_mapped_seed_inside_px4s_ranges() {
    let mut request = roll_request(3000);
    let scenario = request.scenario.clone();
    request.seed_gains = scenario.seed_gains_of(quadtune_sim::Structure::Cascade);
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    let score = |s: &[quadtune_tune::suite::AxisScore]| {
        s.iter().find(|s| s.axis == Axis::Roll).unwrap().clone()
    };
    let (tuned, paper) = (score(&outcome.scores), score(&outcome.paper_scores));
    let seed = score(outcome.seed_scores.as_deref().unwrap());
    let paper_nominal = paper.step.as_ref().unwrap().nominal.cost;
    assert!((paper_nominal - 4.74051800).abs() < 1e-6, "{paper_nominal}");
    assert!(
        tuned.cost < 0.5 * seed.cost,
        "{} vs {}",
        tuned.cost,
        seed.cost
    );
    assert!(tuned.cost < paper.cost, "{} vs {}", tuned.cost, paper.cost);
    assert!(tuned.ms <= 2.0 && tuned.penalty == 0.0, "{tuned:?}");
    assert!(outcome.assessment.is_stable());
    let quadtune_sim::LoopGains::Cascade(roll) = outcome.gains.axis(Axis::Roll) else {
        panic!("a cascade run gives cascade gains")
    };
    for (name, v) in [("outer_p", roll.outer_p), ("p", roll.p), ("d", roll.d)] {
        let def = quadtune_px4::gain_param(Axis::Roll, name).unwrap();
        assert!(v >= def.min && def.max.is_none_or(|m| v <= m), "{name} {v}");
    }
    assert_eq!(
        outcome.gains.axis(Axis::Pitch),
        request.seed_gains.axis(Axis::Pitch)
    );
    let text = outcome.gain_file(&request).to_text();
    assert!(text.contains("\"structure\": \"cascade\""));
    let read = GainFile::from_json(&text, Path::new("c.json")).unwrap();
    assert_eq!(read.axes, outcome.gains);
}

/// What the cascade cannot be asked: a convex design (of one-loop PIDs),
/// or a PID parameter held fixed; both named at once.
#[test]
fn a_cascade_request_refuses_convex_and_pid_parameters() {
    let mut request = roll_request(100);
    request.seed_gains = request
        .scenario
        .seed_gains_of(quadtune_sim::Structure::Cascade);
    request.plan.search = Search::Convex(Default::default());
    request.fixed = vec![(quadtune_tune::objective::Param::Kp, 1.0)];
    let problems = request.problems().to_string();
    assert!(
        problems.contains(
            "fixed: kp is not a parameter of the cascade loops being tuned (outer_p, p, i, d, ff)"
        ),
        "{problems}"
    );
    assert!(
        problems.contains(
            "search: convex designs one-loop PIDs; tune the cascade with nm, pso, pso+nm, cmaes or cmaes+nm"
        ),
        "{problems}"
    );
}

/// [`LogRosenbrock`] noting every point it scores.
struct Noting {
    inner: LogRosenbrock,
    points: std::sync::Mutex<Vec<Vec<f64>>>,
}

impl CostFunction for Noting {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, Error> {
        self.points.lock().unwrap().push(u.clone());
        self.inner.cost(u)
    }
}

impl SearchProblem for Noting {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn start(&self) -> Vec<f64> {
        self.inner.start()
    }
    fn evaluations_per_candidate(&self) -> usize {
        1
    }
    fn evaluations(&self) -> Arc<AtomicUsize> {
        self.inner.evaluations()
    }
}

/// Restarts end after two in a row find nothing, and the second starts
/// from the simplex of the first: its course is taken again, counted
/// against the budget as if flown, but scored no more. (A run's first
/// vertex, the best point so far, is scored again as a vertex of its
/// simplex: one point a run.)
#[test]
fn a_restart_from_a_simplex_already_flown_scores_nothing_again() {
    let problem = Noting {
        inner: LogRosenbrock {
            evaluations: Arc::new(AtomicUsize::new(0)),
        },
        points: Default::default(),
    };
    let s = SearchSettings::new(Method::NelderMead, 3, 100_000);
    let (found, problem) = minimise(
        problem,
        Axis::Roll,
        &s,
        Arc::new(Silent),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    let runs: Vec<String> = found.termination.iter().map(|t| t.to_string()).collect();
    let last = runs.last().unwrap();
    assert!(
        last.starts_with("nm restart") && last.ends_with("Solver converged"),
        "{runs:?}"
    );
    let points = problem.points.into_inner().unwrap();
    let mut distinct = points.clone();
    distinct.sort_by(|a, b| a.partial_cmp(b).unwrap());
    distinct.dedup();
    assert!(
        points.len() - distinct.len() <= runs.len(),
        "{} points scored again in {} runs",
        points.len() - distinct.len(),
        runs.len()
    );
    // The last restart's rollouts are counted, not flown (the start's one
    // is flown, not counted).
    assert!(
        found.evaluations + 1 > points.len(),
        "{} counted, {} flown",
        found.evaluations,
        points.len()
    );
}
