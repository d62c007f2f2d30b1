//! One `optimize` run from request to gain file: builds each tuned axis's
//! objective (the cases that step it, the scenario's draws), runs the search
//! on every axis in parallel, scores the joint gains and the seed gains on the
//! whole suite, assesses the result, and writes it all as a gain file
//! (spec section 6) with provenance and the convergence log.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize};

use quadtune_sim::{Axis, Draw, Gains, Scenario};
use serde_json::{Map, Value, json};

use quadtune_sim::PidGains;

use crate::assess::{Assessment, LoopModel, margins_json};
use crate::convex::{ConvexLimits, ConvexProblem, default_mks};
use crate::gains::GAINS_SCHEMA;
use crate::margins::FrequencyGrid;
use crate::metrics::StepMetrics;
use crate::objective::{AxisObjective, Param, SearchSpace, TuningSettings};
use crate::optimize::{
    AxisTuning, Method, Progress, SearchSettings, combined, tune_axes, tune_axis,
};

/// Rollouts per tuned axis and draw when neither flag nor scenario sets a budget.
pub const DEFAULT_ROLLOUTS_PER_AXIS: usize = 8000;

/// What to tune, and how.
#[derive(Debug, Clone)]
pub struct TuningRequest {
    /// The suite.
    pub scenario: Arc<Scenario>,
    /// Where it came from, for provenance.
    pub scenario_source: String,
    /// The loops to tune; the others keep their seed gains.
    pub axes: Vec<Axis>,
    /// Where the search starts, and the gains of untuned loops.
    pub seed_gains: Gains,
    /// Where the seed gains came from.
    pub seed_gains_source: String,
    /// Objective settings (the scenario's, with flags applied).
    pub settings: TuningSettings,
    /// Parameters held fixed on every tuned axis.
    pub fixed: Vec<(Param, f64)>,
    /// The search.
    pub method: Method,
    /// Seed of the search's random numbers.
    pub seed: u64,
    /// Rollouts for the whole run (split evenly across the tuned axes).
    pub budget: Option<usize>,
    /// The convex design's |S| limit (default 1.4).
    pub convex_ms: f64,
    /// The convex design's |T| limit (default 1.3).
    pub convex_mt: f64,
    /// The convex design's |C S| limit (default: [`default_mks`] per axis).
    pub convex_mks: Option<f64>,
}

/// Candidates the short search for b and c after a convex design gets.
const SETPOINT_SEARCH_CANDIDATES: usize = 100;

/// The design grid of the convex method: 1e-2 .. 1e3 rad/s, 100 a decade
/// (the loops cross over at 1-20 rad/s; their lower gain margins sit near 0.1).
pub fn convex_grid() -> Vec<f64> {
    FrequencyGrid::log(1e-2, 1e3, 100).w
}

/// The limits are tightened by this fraction for the design, so that the
/// peaks between grid points stay within the limits asked for.
const GRID_MARGIN: f64 = 2e-3;

impl TuningRequest {
    /// `optimize --axis all` with every default (pso+nm, seed 7, the default
    /// budget), tuning each axis some case of `scenario` steps.
    pub fn defaults(scenario: Arc<Scenario>, source: &str, settings: TuningSettings) -> Self {
        let axes = Axis::ALL
            .into_iter()
            .filter(|&a| scenario.cases.iter().any(|c| c.step(a).is_some()))
            .collect();
        Self {
            seed_gains: scenario.gains,
            scenario,
            scenario_source: source.to_string(),
            axes,
            seed_gains_source: "the scenario's seed gains".into(),
            settings,
            fixed: Vec::new(),
            method: Method::SwarmThenNelderMead,
            seed: 7,
            budget: None,
            convex_ms: 1.4,
            convex_mt: 1.3,
            convex_mks: None,
        }
    }

    /// The Monte Carlo draws every candidate flies.
    pub fn draws(&self) -> Vec<Draw> {
        let mc = &self.scenario.monte_carlo;
        if mc.uncertainty.is_active() {
            (0..mc.samples).map(Draw::Sample).collect()
        } else {
            vec![Draw::Nominal]
        }
    }

    /// The whole run's rollout budget.
    pub fn budget(&self) -> usize {
        self.budget
            .or(self.settings.budget)
            .unwrap_or(DEFAULT_ROLLOUTS_PER_AXIS * self.axes.len() * self.draws().len())
    }

    /// The objective of tuning `axis` with the other loops at `gains`.
    pub fn objective(&self, axis: Axis, gains: &Gains, loops: &Arc<LoopModel>) -> AxisObjective {
        let cases = self
            .scenario
            .cases
            .iter()
            .enumerate()
            .filter(|(_, c)| c.step(axis).is_some())
            .map(|(i, _)| i)
            .collect();
        AxisObjective {
            scenario: self.scenario.clone(),
            axis,
            base: *gains,
            cases,
            draws: self.draws(),
            draw_seed: self.scenario.monte_carlo.seed,
            settings: self.settings,
            space: SearchSpace::new(
                *self.seed_gains.axis(axis),
                &self.fixed,
                self.settings.bounds_decades,
            ),
            loops: loops.clone(),
            rollouts: Arc::new(AtomicUsize::new(0)),
        }
    }
}

/// One axis scored on the suite.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisScore {
    /// The axis.
    pub axis: Axis,
    /// Aggregated step cost (spec 4b with the scenario's settings).
    pub cost: f64,
    /// Cost plus robustness penalties: what the tuner minimised.
    pub objective: f64,
    /// Ms of the loop.
    pub ms: f64,
    /// Phase margin [deg].
    pub phase_margin_deg: Option<f64>,
    /// Metrics of the first rollout that steps this axis (first case, first draw).
    pub metrics: Option<StepMetrics>,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct TuningOutcome {
    /// The joint gains: tuned axes replaced, the others the seed's.
    pub gains: Gains,
    /// Each tuned axis's search.
    pub tunings: Vec<AxisTuning>,
    /// The joint gains scored, for every axis some case steps.
    pub scores: Vec<AxisScore>,
    /// The seed gains scored the same way.
    pub seed_scores: Vec<AxisScore>,
    /// Stability and margins of the joint gains.
    pub assessment: Assessment,
    /// The run's budget.
    pub budget: usize,
    /// Stopped early on request.
    pub interrupted: bool,
}

/// The convex-method tuning of one axis: the design, the short search for b
/// and c on the step cost with the loop fixed, and for `convex+nm` Nelder-Mead
/// on all parameters from there.
fn convex_axis(
    request: &TuningRequest,
    axis: Axis,
    loops: &Arc<LoopModel>,
    budget: usize,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<AxisTuning, argmin::core::Error> {
    let seed = *request.seed_gains.axis(axis);
    let limits = ConvexLimits {
        ms: request.convex_ms,
        mt: request.convex_mt,
        mks: request
            .convex_mks
            .unwrap_or_else(|| default_mks(&request.scenario.vehicle, axis)),
    };
    let stable = |g: &PidGains| {
        let mut gains = request.seed_gains;
        *gains.axis_mut(axis) = *g;
        loops.axis_stable(&gains, axis)
    };
    let plant = |w: f64| loops.plant_response(axis, w);
    let tightened = ConvexLimits {
        ms: limits.ms * (1.0 - GRID_MARGIN),
        mt: limits.mt * (1.0 - GRID_MARGIN),
        mks: limits.mks * (1.0 - GRID_MARGIN),
    };
    let problem = ConvexProblem::new(&plant, seed.n, &convex_grid(), tightened, [1e6; 3], &stable)?;
    let design = problem.design(&seed, 100)?;
    let mut o = request.objective(axis, &request.seed_gains, loops);
    let per = o.rollouts_per_candidate();
    o.space = setpoint_space(request, &design.gains);
    let short = if request.method == Method::Convex {
        budget
    } else {
        budget.min(SETPOINT_SEARCH_CANDIDATES * per)
    };
    let mut t = tune_axis(
        o,
        &SearchSettings::new(Method::NelderMead, request.seed, short),
        progress.clone(),
        stop.clone(),
    )?;
    if request.method == Method::ConvexThenNelderMead && !t.interrupted {
        let mut o = request.objective(axis, &request.seed_gains, loops);
        o.space = SearchSpace::new(t.gains, &request.fixed, request.settings.bounds_decades);
        let rest = budget.saturating_sub(t.rollouts);
        let p = tune_axis(
            o,
            &SearchSettings::new(Method::NelderMead, request.seed, rest),
            progress,
            stop,
        )?;
        t.termination.push(format!(
            "nm from the convex design at {:.4}:",
            p.seed_objective
        ));
        append(&mut t, p);
    }
    t.termination
        .insert(0, format!("convex: {}", design.termination));
    t.convex = Some(design.report(limits));
    Ok(t)
}

/// The search space of b and c alone, the loop held at `g` (and any b or c
/// the request fixes held too): the convex methods keep their designed loop.
fn setpoint_space(request: &TuningRequest, g: &PidGains) -> SearchSpace {
    let mut fixed = vec![(Param::Kp, g.kp), (Param::Ki, g.ki), (Param::Kd, g.kd)];
    fixed.extend(
        request
            .fixed
            .iter()
            .filter(|(p, _)| matches!(p, Param::B | Param::C)),
    );
    SearchSpace::new(*g, &fixed, request.settings.bounds_decades)
}

/// Folds a later stage's search into `t`: its gains and log, rollouts added.
fn append(t: &mut AxisTuning, p: AxisTuning) {
    t.gains = p.gains;
    t.objective = p.objective;
    t.rollouts += p.rollouts;
    t.interrupted |= p.interrupted;
    t.termination.extend(p.termination);
    let offset = t.convergence.last().map_or(0, |c| c.0);
    t.convergence
        .extend(p.convergence.into_iter().map(|(r, c)| (r + offset, c)));
}

/// Runs the searches and scores the result.
pub fn run(
    request: &TuningRequest,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<TuningOutcome, argmin::core::Error> {
    let loops = Arc::new(LoopModel::new(&request.scenario));
    let budget = request.budget();
    let n = request.axes.len().max(1);
    // The loops are not independent (a tilt costs thrust, all four share the
    // rotors), so with several axes a second, Nelder-Mead pass polishes each
    // with the others at their latest gains.
    let joint = n > 1;
    let first = if joint { budget * 8 / 10 } else { budget } / n;
    let convex = matches!(
        request.method,
        Method::Convex | Method::ConvexThenNelderMead
    );
    let mut tunings = if convex {
        use rayon::prelude::*;
        request
            .axes
            .par_iter()
            .map(|&a| convex_axis(request, a, &loops, first, progress.clone(), stop.clone()))
            .collect::<Result<Vec<_>, _>>()?
    } else {
        let objectives: Vec<AxisObjective> = request
            .axes
            .iter()
            .map(|&a| request.objective(a, &request.seed_gains, &loops))
            .collect();
        let searches: Vec<SearchSettings> = objectives
            .iter()
            .map(|o| {
                let mut s = SearchSettings::new(request.method, request.seed, first);
                // Many small swarms, each with some 40 iterations, each polished
                // by Nelder-Mead: on this rugged cost, more reliable than one
                // large swarm (measured on pitch: 6 seeds within 0.7 % of the
                // best known at 8000 rollouts, where 4 swarms of 20 were 2-28 %).
                let candidates = first / o.rollouts_per_candidate().max(1);
                let swarm_candidates = (candidates as f64 * s.swarm_share) as usize;
                s.swarms = (swarm_candidates / (s.particles * 40)).clamp(1, 12);
                s.nm_starts = s.swarms;
                s
            })
            .collect();
        tune_axes(objectives, &searches, progress.clone(), stop.clone())?
    };
    if joint && !tunings.iter().any(|t| t.interrupted) {
        // Gauss-Seidel: one axis at a time, each with the others at their
        // latest gains; altitude first, since the thrust it commands sets the
        // rotor speeds every attitude loop works through, while the attitude
        // loops barely move the altitude case.
        let second = budget / n - first;
        let mut order: Vec<usize> = (0..tunings.len()).collect();
        order.sort_by_key(|&i| tunings[i].axis != Axis::Altitude);
        for i in order {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            let current = combined(&request.seed_gains, &tunings);
            let t = &mut tunings[i];
            let mut o = request.objective(t.axis, &current, &loops);
            if request.method == Method::Convex {
                // The designed loop stays; only b and c follow the others.
                o.space = setpoint_space(request, &t.gains);
            }
            o.space.start = t.gains;
            let search = SearchSettings::new(Method::NelderMead, request.seed, second);
            let p = tune_axis(o, &search, progress.clone(), stop.clone())?;
            t.termination
                .push(format!("joint pass from {:.4}:", p.seed_objective));
            append(t, p);
        }
    }
    let gains = combined(&request.seed_gains, &tunings);
    let score = |g: &Gains| -> Vec<AxisScore> {
        Axis::ALL
            .into_iter()
            .filter(|&a| request.scenario.cases.iter().any(|c| c.step(a).is_some()))
            .map(|a| {
                let o = request.objective(a, g, &loops);
                let b = o.breakdown_of(g, 0.0);
                AxisScore {
                    axis: a,
                    cost: b.step_cost,
                    objective: b.total(),
                    ms: b.ms,
                    phase_margin_deg: b.phase_margin_deg,
                    metrics: b
                        .outcomes
                        .iter()
                        .find_map(|c| c.axis(a))
                        .map(|x| x.metrics.clone()),
                }
            })
            .collect()
    };
    Ok(TuningOutcome {
        scores: score(&gains),
        seed_scores: score(&request.seed_gains),
        assessment: loops.assess(&gains),
        interrupted: tunings.iter().any(|t| t.interrupted),
        gains,
        tunings,
        budget,
    })
}

impl TuningOutcome {
    /// The gain file of spec section 6.
    pub fn gain_file(&self, request: &TuningRequest) -> Value {
        let mut axes = Map::new();
        for axis in Axis::ALL {
            let g = self.gains.axis(axis);
            axes.insert(
                axis.name().into(),
                json!({ "kp": g.kp, "ki": g.ki, "kd": g.kd, "n": g.n, "b": g.b, "c": g.c }),
            );
        }
        let mut score_axes = Map::new();
        for (t, p) in self.scores.iter().zip(&self.seed_scores) {
            score_axes.insert(
                t.axis.name().into(),
                json!({
                    "tuned": request.axes.contains(&t.axis),
                    "cost": t.cost,
                    "paper_cost": p.cost,
                    "ratio": t.cost / p.cost,
                    "objective": t.objective,
                    "paper_objective": p.objective,
                    "ms": t.ms,
                    "paper_ms": p.ms,
                    "phase_margin_deg": t.phase_margin_deg,
                    "metrics": t.metrics.as_ref().map(StepMetrics::to_json),
                    "paper_metrics": p.metrics.as_ref().map(StepMetrics::to_json),
                }),
            );
        }
        let mut assessment_axes = Map::new();
        for axis in Axis::ALL {
            assessment_axes.insert(
                axis.name().into(),
                margins_json(&self.assessment.margins[axis.index()]),
            );
        }
        let convergence: Map<String, Value> = self
            .tunings
            .iter()
            .map(|t| (t.axis.name().to_string(), json!(t.convergence)))
            .collect();
        let searches: Map<String, Value> = self
            .tunings
            .iter()
            .map(|t| {
                (
                    t.axis.name().to_string(),
                    json!({
                        "rollouts": t.rollouts,
                        "termination": t.termination,
                        "interrupted": t.interrupted,
                        "convex": t.convex,
                    }),
                )
            })
            .collect();
        let fixed: Map<String, Value> = request
            .fixed
            .iter()
            .map(|(p, v)| (p.name().to_string(), json!(v)))
            .collect();
        json!({
            "schema": GAINS_SCHEMA,
            "axes": axes,
            "tuned": request.axes.iter().map(|a| a.name()).collect::<Vec<_>>(),
            "provenance": {
                "tool": concat!("quadtune ", env!("CARGO_PKG_VERSION")),
                "method": request.method.name(),
                "seed": request.seed,
                "scenario": request.scenario_source,
                "scenario_name": request.scenario.name,
                "seed_gains": request.seed_gains_source,
                "budget": self.budget,
                "evaluations": self.tunings.iter().map(|t| t.rollouts).sum::<usize>(),
                "interrupted": self.interrupted,
                "settings": request.settings,
                "fixed": fixed,
                "searches": searches,
            },
            "score": {
                "cost": self.scores.iter().map(|s| s.cost).sum::<f64>(),
                "paper_cost": self.seed_scores.iter().map(|s| s.cost).sum::<f64>(),
                "axes": score_axes,
            },
            "assessment": {
                "stable": self.assessment.is_stable(),
                "continuous_stable": self.assessment.stable,
                "discrete_stable": self.assessment.discrete_stable,
                "axes": assessment_axes,
            },
            "convergence": convergence,
        })
    }
}
