//! One `optimize` run from request to gain file: builds each tuned axis's
//! objective (the cases that step or push it, on the tuning draws: the
//! suite's Monte Carlo draws or the neighbourhood of spec 4d), runs the
//! search on every axis in parallel, scores the joint gains, the paper
//! gains (the scenario's `gains`) and the seed on the same cases and draws,
//! assesses the result, and writes it all as a gain file (spec section 6)
//! with provenance and the convergence log.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize};

use quadtune_sim::{Axis, Draw, Gains, MonteCarlo, Scenario};
use serde_json::{Map, Value, json};

use quadtune_sim::PidGains;

use crate::assess::{Assessment, LoopModel, margins_json};
use crate::convex::{ConvexLimits, ConvexProblem, default_mks};
use crate::evaluate::{AxisOutcome, Response, Spread, evaluate_suite};
use crate::gains::GAINS_SCHEMA;
use crate::margins::FrequencyGrid;
use crate::objective::{AxisObjective, Param, SearchSpace, TuningSettings};
use crate::optimize::{
    AxisTuning, Method, Phase, Progress, SearchSettings, combined, tune_axes, tune_axis,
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
    /// The convex design's |S| limit (default [`ConvexLimits::DEFAULT_MS`]).
    pub convex_ms: f64,
    /// The convex design's |T| limit (default [`ConvexLimits::DEFAULT_MT`]).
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
    /// budget), tuning each axis some case of `scenario` steps or regulates.
    pub fn defaults(scenario: Arc<Scenario>, source: &str, settings: TuningSettings) -> Self {
        let axes = measured_axes(&scenario);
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
            convex_ms: ConvexLimits::DEFAULT_MS,
            convex_mt: ConvexLimits::DEFAULT_MT,
            convex_mks: None,
        }
    }

    /// What every candidate flies: the suite with its Monte Carlo draws, or,
    /// for a suite without them, with the tuning neighbourhood as its draws
    /// (spec 4d); and the linear loops of each draw's own vehicle.
    pub fn suite(&self) -> TuningSuite {
        let scenario = match self.neighbourhood() {
            Some(mc) => {
                let mut s = (*self.scenario).clone();
                s.monte_carlo = mc;
                Arc::new(s)
            }
            None => self.scenario.clone(),
        };
        let draws = scenario.monte_carlo.draws();
        TuningSuite {
            nominal: Arc::new(LoopModel::new(&self.scenario)),
            loops: Arc::new(draw_loops(&scenario, &draws).collect()),
            draws,
            scenario,
        }
    }

    /// The tuning neighbourhood's draws, for a suite without draws of its own.
    fn neighbourhood(&self) -> Option<MonteCarlo> {
        let mc = &self.scenario.monte_carlo;
        match self.settings.neighbourhood {
            Some(n) if !mc.uncertainty.is_active() => {
                Some(MonteCarlo::neighbourhood(n.fraction, n.draws, mc.seed))
            }
            _ => None,
        }
    }

    /// The whole run's rollout budget.
    pub fn budget(&self) -> usize {
        self.budget.or(self.settings.budget).unwrap_or_else(|| {
            let mc = self.neighbourhood().unwrap_or(self.scenario.monte_carlo);
            DEFAULT_ROLLOUTS_PER_AXIS * self.axes.len() * mc.draws().len()
        })
    }

    /// The objective of tuning `axis` with the other loops at `gains`.
    pub fn objective(&self, axis: Axis, gains: &Gains, suite: &TuningSuite) -> AxisObjective {
        AxisObjective {
            scenario: suite.scenario.clone(),
            axis,
            base: *gains,
            cases: measured_cases(&self.scenario, axis),
            draws: suite.draws.clone(),
            draw_seed: suite.scenario.monte_carlo.seed,
            settings: self.settings,
            space: SearchSpace::new(
                *self.seed_gains.axis(axis),
                &self.fixed,
                self.settings.bounds_decades,
            ),
            loops: suite.loops.clone(),
            rollouts: Arc::new(AtomicUsize::new(0)),
        }
    }
}

/// The cases of `scenario` that step `axis` or regulate it.
pub fn measured_cases(scenario: &Scenario, axis: Axis) -> Vec<usize> {
    (0..scenario.cases.len())
        .filter(|&i| {
            let c = &scenario.cases[i];
            c.step(axis).is_some() || c.regulates(axis).is_some()
        })
        .collect()
}

/// The axes some case of `scenario` steps or regulates.
pub fn measured_axes(scenario: &Scenario) -> Vec<Axis> {
    Axis::ALL
        .into_iter()
        .filter(|&a| !measured_cases(scenario, a).is_empty())
        .collect()
}

impl TuningSuite {
    /// These draws and the star of the uncertainty box (each parameter alone
    /// at either end of its range), with their loops; the suite itself when
    /// it has a single draw. The final pass flies it: a handful of random
    /// vehicles in a 7-parameter box leave the directions of single
    /// parameters open, and an optimum fitted to the random draws can sit
    /// on a knife edge there (a settling time that jumps when I_x alone is
    /// 3 % low).
    pub fn widened(&self) -> TuningSuite {
        if self.draws.len() < 2 {
            return self.clone();
        }
        let star = self.scenario.monte_carlo.uncertainty.star();
        let mut loops: Vec<LoopModel> = self.loops.as_ref().clone();
        loops.extend(draw_loops(&self.scenario, &star));
        let mut draws = self.draws.clone();
        draws.extend(star);
        TuningSuite {
            draws,
            loops: Arc::new(loops),
            ..self.clone()
        }
    }
}

/// The linear loops of each of `draws`' own vehicle.
fn draw_loops<'a>(
    scenario: &'a Scenario,
    draws: &'a [Draw],
) -> impl Iterator<Item = LoopModel> + 'a {
    let seed = scenario.monte_carlo.seed;
    draws
        .iter()
        .map(move |&d| LoopModel::of_plant(scenario, &scenario.plant(d, seed)))
}

/// What a request's candidates fly, built once per run.
#[derive(Debug, Clone)]
pub struct TuningSuite {
    /// The suite, its `monte_carlo` the tuning draws.
    pub scenario: Arc<Scenario>,
    /// The tuning draws (common random numbers).
    pub draws: Vec<Draw>,
    /// Each draw's linear loops, in `draws` order (a coarse stage that flies
    /// fewer draws keeps them all: margins cost no rollouts).
    pub loops: Arc<Vec<LoopModel>>,
    /// The nominal vehicle's loops (assessment, convex design).
    pub nominal: Arc<LoopModel>,
}

/// One response (step or regulation) of one axis: its nominal rollout and,
/// on a suite with draws, the spread of its cost over them.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseScore {
    /// The nominal vehicle's rollout (its metrics and cost).
    pub nominal: AxisOutcome,
    /// The cost over the suite's draws (None on a suite without them).
    pub spread: Option<Spread>,
}

impl ResponseScore {
    /// `{"nominal", "median", "worst", "metrics"}`: the figures every gain
    /// file and report states.
    pub fn to_json(&self) -> Value {
        json!({
            "nominal": self.nominal.cost,
            "median": self.spread.map(|s| s.median),
            "worst": self.spread.map(|s| s.worst),
            "metrics": self.nominal.metrics_json(),
        })
    }
}

/// One gain set scored on one axis of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisScore {
    /// The axis.
    pub axis: Axis,
    /// The tuning objective's cost, penalties left out: J_step + J_reg
    /// aggregated over the tuning draws (spec 4d). Comparisons use this.
    pub cost: f64,
    /// Its step part J_step.
    pub step_cost: f64,
    /// Its regulation part J_reg (None without a regulation case).
    pub regulation_cost: Option<f64>,
    /// The robustness (and box) penalties, reported beside the cost.
    pub penalty: f64,
    /// Ms, the worst over the tuning draws' loops.
    pub ms: f64,
    /// Phase margin [deg], the worst over the tuning draws' loops.
    pub phase_margin_deg: Option<f64>,
    /// The step case, nominal and over the suite's draws.
    pub step: Option<ResponseScore>,
    /// The regulation case, nominal and over the suite's draws.
    pub regulation: Option<ResponseScore>,
}

impl AxisScore {
    /// Cost plus penalties: what the tuner minimised.
    pub fn objective(&self) -> f64 {
        self.cost + self.penalty
    }
}

/// Scores `gains` on `axis` the way every result states it: the objective's
/// cost and penalties over the tuning draws, and the nominal rollout and the
/// spread over the suite's own draws (none for a suite without them, whose
/// figures stay nominal) of its step and its regulation case.
pub fn score_axis(
    request: &TuningRequest,
    suite: &TuningSuite,
    axis: Axis,
    gains: &Gains,
) -> AxisScore {
    let b = request
        .objective(axis, gains, suite)
        .breakdown_of(gains, 0.0);
    let scenario = &request.scenario;
    // The objective's rollouts are the suite's draws when it has its own,
    // and hold the nominal vehicle's whenever the draws include it (a
    // neighbourhood's nominal draw is the same rollout): fly only what is
    // missing.
    let with_draws = scenario.monte_carlo.uncertainty.is_active();
    let nominal_flown = b.outcomes.iter().any(|o| o.draw == Draw::Nominal);
    let extra = if nominal_flown {
        Vec::new()
    } else {
        let cases = measured_cases(scenario, axis);
        let seed = scenario.monte_carlo.seed;
        let weights = &request.settings.weights;
        evaluate_suite(scenario, &cases, gains, &[Draw::Nominal], seed, weights)
    };
    let response = |r: Response| {
        let nominal = b
            .outcomes
            .iter()
            .chain(&extra)
            .filter(|o| o.draw == Draw::Nominal)
            .find_map(|o| o.measured(axis, r))?
            .clone();
        let costs: Vec<f64> = if with_draws {
            b.outcomes
                .iter()
                .filter_map(|o| o.measured(axis, r))
                .map(|a| a.cost)
                .collect()
        } else {
            Vec::new()
        };
        Some(ResponseScore {
            nominal,
            spread: Spread::of(&costs),
        })
    };
    AxisScore {
        axis,
        cost: b.cost(),
        step_cost: b.step_cost,
        regulation_cost: b.regulation_cost,
        penalty: b.penalty,
        ms: b.ms,
        phase_margin_deg: b.phase_margin_deg,
        step: response(Response::Step),
        regulation: response(Response::Regulation),
    }
}

/// Every measured axis of the suite scored with [`score_axis`].
pub fn score_all(request: &TuningRequest, suite: &TuningSuite, gains: &Gains) -> Vec<AxisScore> {
    measured_axes(&request.scenario)
        .into_iter()
        .map(|a| score_axis(request, suite, a, gains))
        .collect()
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct TuningOutcome {
    /// The joint gains: tuned axes replaced, the others the seed's.
    pub gains: Gains,
    /// Each tuned axis's search.
    pub tunings: Vec<AxisTuning>,
    /// The joint gains scored, for every axis some case measures.
    pub scores: Vec<AxisScore>,
    /// The paper gains (the scenario's `gains`) scored the same way.
    pub paper_scores: Vec<AxisScore>,
    /// The seed gains scored the same way, when they are not the paper's.
    pub seed_scores: Option<Vec<AxisScore>>,
    /// Stability and margins of the joint gains.
    pub assessment: Assessment,
    /// The run's budget.
    pub budget: usize,
    /// Draws each candidate flew per case.
    pub tuning_draws: usize,
    /// Stopped early on request.
    pub interrupted: bool,
}

/// The convex-method tuning of one axis: the design, the short search for b
/// and c on the step cost with the loop fixed, and for `convex+nm` Nelder-Mead
/// on all parameters from there.
fn convex_axis(
    request: &TuningRequest,
    axis: Axis,
    suite: &TuningSuite,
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
        suite.nominal.axis_stable(&gains, axis)
    };
    let plant = |w: f64| suite.nominal.plant_response(axis, w);
    let tightened = ConvexLimits {
        ms: limits.ms * (1.0 - GRID_MARGIN),
        mt: limits.mt * (1.0 - GRID_MARGIN),
        mks: limits.mks * (1.0 - GRID_MARGIN),
    };
    let problem = ConvexProblem::new(&plant, seed.n, &convex_grid(), tightened, [1e6; 3], &stable)?;
    let design = problem.design(&seed, 100)?;
    let mut o = request.objective(axis, &request.seed_gains, suite);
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
    name_first_stage(
        std::slice::from_mut(&mut t),
        "nm on b and c of the convex design",
    );
    if request.method == Method::ConvexThenNelderMead && !t.interrupted {
        let mut o = request.objective(axis, &request.seed_gains, suite);
        o.space = SearchSpace::new(t.gains, &request.fixed, request.settings.bounds_decades);
        let rest = budget.saturating_sub(t.rollouts);
        let p = tune_axis(
            o,
            &SearchSettings::new(Method::NelderMead, request.seed, rest),
            progress,
            stop,
        )?;
        let stage = format!("nm from the convex design at {:.4}", p.seed_objective);
        append(&mut t, stage, p);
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

/// Folds a later stage's search, `stage`, into `t`: its gains, its
/// terminations under the stage's name, its log as a phase of its own, its
/// rollouts added.
fn append(t: &mut AxisTuning, stage: String, p: AxisTuning) {
    t.gains = p.gains;
    t.objective = p.objective;
    t.rollouts += p.rollouts;
    t.interrupted |= p.interrupted;
    t.termination.push(format!("{stage}:"));
    t.termination.extend(p.termination);
    let offset = t
        .convergence
        .last()
        .and_then(|phase| phase.best.last())
        .map_or(0, |c| c.0);
    t.convergence.extend(p.convergence.into_iter().map(|phase| {
        Phase {
            stage: stage.clone(),
            best: phase
                .best
                .into_iter()
                .map(|(r, c)| (r + offset, c))
                .collect(),
        }
    }));
}

/// "1 draw", "8 draws".
fn draws(n: usize) -> String {
    if n == 1 {
        "1 draw".into()
    } else {
        format!("{n} draws")
    }
}

/// Names the first stage of each of `tunings`.
fn name_first_stage(tunings: &mut [AxisTuning], stage: &str) {
    for phase in tunings.iter_mut().filter_map(|t| t.convergence.first_mut()) {
        phase.stage = stage.to_string();
    }
}

/// The search settings of `request` for an axis with `budget` rollouts of
/// `per` rollouts a candidate: many small swarms, each with some 40
/// iterations, each polished by Nelder-Mead: on this rugged cost, more
/// reliable than one large swarm (measured on pitch: 6 seeds within 0.7 % of
/// the best known at 8000 rollouts, where 4 swarms of 20 were 2-28 %). The
/// swarms are counted on `share` of the budget (the default swarm share
/// where `None`).
fn swarm_settings(
    request: &TuningRequest,
    method: Method,
    budget: usize,
    per: usize,
    share: Option<f64>,
) -> SearchSettings {
    let mut s = SearchSettings::new(method, request.seed, budget);
    let candidates = budget / per.max(1);
    let swarm_candidates = (candidates as f64 * share.unwrap_or(s.swarm_share)) as usize;
    s.swarms = (swarm_candidates / (s.particles * 40)).clamp(1, 12);
    s.nm_starts = s.swarms;
    s
}

/// Share of an axis's budget the coarse swarms of [`coarse_then_fine`] fly.
const COARSE_SHARE: f64 = 0.3;

/// `pso+nm` on a suite with draws: the swarms fly the first draw alone (the
/// nominal vehicle where it is one), so that they explore with as many
/// candidates as there are draws for each full one, and hold Ms on every
/// draw's loop; then Nelder-Mead on every draw from their best, which moves
/// it off any knife edge of the one vehicle.
fn coarse_then_fine(
    request: &TuningRequest,
    suite: &TuningSuite,
    budget: usize,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<Vec<AxisTuning>, argmin::core::Error> {
    let one = suite
        .draws
        .iter()
        .position(|&d| d == Draw::Nominal)
        .unwrap_or(0);
    // One draw's rollouts, but every draw's loops: the margins cost no
    // rollouts, and a swarm that held Ms on the nominal loop alone would
    // hand Nelder-Mead a start outside the limit on the others.
    let coarse = TuningSuite {
        draws: vec![suite.draws[one]],
        ..suite.clone()
    };
    let coarse_budget = (budget as f64 * COARSE_SHARE) as usize;
    let objectives: Vec<AxisObjective> = request
        .axes
        .iter()
        .map(|&a| request.objective(a, &request.seed_gains, &coarse))
        .collect();
    let searches: Vec<SearchSettings> = objectives
        .iter()
        .map(|o| {
            swarm_settings(
                request,
                Method::ParticleSwarm,
                coarse_budget,
                o.rollouts_per_candidate(),
                Some(1.0),
            )
        })
        .collect();
    let mut tunings = tune_axes(objectives, &searches, progress.clone(), stop.clone())?;
    name_first_stage(
        &mut tunings,
        &format!("pso on draw {one} alone, every draw's loops"),
    );
    if tunings.iter().any(|t| t.interrupted) {
        return Ok(tunings);
    }
    // Nelder-Mead starts from the swarms' best or from the seed, whichever
    // is better on every draw: the one vehicle can hide what the others need
    // (the paper suite's altitude loop needs integral action only where the
    // mass or thrust is off).
    let objectives: Vec<AxisObjective> = tunings
        .iter()
        .map(|t| {
            let mut o = request.objective(t.axis, &request.seed_gains, suite);
            let total = |g: &PidGains| o.breakdown_of(&o.with_loop(g), 0.0).total();
            let seed = *request.seed_gains.axis(t.axis);
            o.space.start = if total(&seed) < total(&t.gains) {
                seed
            } else {
                t.gains
            };
            o
        })
        .collect();
    let searches: Vec<SearchSettings> = tunings
        .iter()
        .map(|t| {
            SearchSettings::new(
                Method::NelderMead,
                request.seed,
                budget.saturating_sub(t.rollouts),
            )
        })
        .collect();
    let fine = tune_axes(objectives, &searches, progress, stop)?;
    for (t, p) in tunings.iter_mut().zip(fine) {
        let stage = format!(
            "nm on all {} from {:.4}",
            draws(suite.draws.len()),
            p.seed_objective
        );
        append(t, stage, p);
    }
    Ok(tunings)
}

/// Runs the searches and scores the result.
pub fn run(
    request: &TuningRequest,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<TuningOutcome, argmin::core::Error> {
    let suite = request.suite();
    let budget = request.budget();
    let n = request.axes.len().max(1);
    // The loops are not independent (a tilt costs thrust, all four share the
    // rotors), so a second, Nelder-Mead pass polishes each with the others at
    // their latest gains; on a suite with draws it adds the star of the box
    // ([`TuningSuite::widened`]) and minimises the mean plus the worst, so
    // that the optimum is not fitted to the draws it was found on (the worst
    // alone cannot tell one vehicle over a knife edge from all; the mean
    // alone, or the worst quarter, let a few stay over).
    let joint = n > 1 || suite.draws.len() > 1;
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
            .map(|&a| convex_axis(request, a, &suite, first, progress.clone(), stop.clone()))
            .collect::<Result<Vec<_>, _>>()?
    } else if request.method == Method::SwarmThenNelderMead && suite.draws.len() > 1 {
        coarse_then_fine(request, &suite, first, progress.clone(), stop.clone())?
    } else {
        let objectives: Vec<AxisObjective> = request
            .axes
            .iter()
            .map(|&a| request.objective(a, &request.seed_gains, &suite))
            .collect();
        let searches: Vec<SearchSettings> = objectives
            .iter()
            .map(|o| {
                swarm_settings(
                    request,
                    request.method,
                    first,
                    o.rollouts_per_candidate(),
                    None,
                )
            })
            .collect();
        let mut tunings = tune_axes(objectives, &searches, progress.clone(), stop.clone())?;
        let stage = format!("{} on {}", request.method.name(), draws(suite.draws.len()));
        name_first_stage(&mut tunings, &stage);
        tunings
    };
    if joint && !tunings.iter().any(|t| t.interrupted) {
        // Gauss-Seidel: one axis at a time, each with the others at their
        // latest gains; altitude first, since the thrust it commands sets the
        // rotor speeds every attitude loop works through, while the attitude
        // loops barely move the altitude case.
        let second = budget / n - first;
        let widened = suite.widened();
        let mut order: Vec<usize> = (0..tunings.len()).collect();
        order.sort_by_key(|&i| tunings[i].axis != Axis::Altitude);
        for i in order {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            let current = combined(&request.seed_gains, &tunings);
            let t = &mut tunings[i];
            let mut o = request.objective(t.axis, &current, &widened);
            if widened.draws.len() > suite.draws.len() {
                o.settings.aggregate = crate::objective::Aggregate::MeanPlusWorst;
            }
            if request.method == Method::Convex {
                // The designed loop stays; only b and c follow the others.
                o.space = setpoint_space(request, &t.gains);
            }
            o.space.start = t.gains;
            let search = SearchSettings::new(Method::NelderMead, request.seed, second);
            let p = tune_axis(o, &search, progress.clone(), stop.clone())?;
            let stage = format!(
                "joint pass on {} from {:.4}",
                draws(widened.draws.len()),
                p.seed_objective
            );
            // The pass may not break a limit that the gains it started from
            // held on the suite's own draws (the wider set can be out of
            // reach of a short polish).
            let on_suite = request.objective(t.axis, &current, &suite);
            let penalty = |g: &PidGains| on_suite.breakdown_of(&on_suite.with_loop(g), 0.0).penalty;
            if penalty(&p.gains) > penalty(&t.gains) {
                let kept = t.gains;
                let objective = t.objective;
                append(t, stage, p);
                t.termination
                    .push("joint pass dropped: it broke a limit the start held".into());
                t.gains = kept;
                t.objective = objective;
            } else {
                append(t, stage, p);
            }
        }
    }
    let gains = combined(&request.seed_gains, &tunings);
    let paper = request.scenario.gains;
    Ok(TuningOutcome {
        scores: score_all(request, &suite, &gains),
        paper_scores: score_all(request, &suite, &paper),
        seed_scores: (request.seed_gains != paper)
            .then(|| score_all(request, &suite, &request.seed_gains)),
        assessment: suite.nominal.assess(&gains),
        interrupted: tunings.iter().any(|t| t.interrupted),
        gains,
        tunings,
        budget,
        tuning_draws: suite.draws.len(),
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
        for (i, (t, p)) in self.scores.iter().zip(&self.paper_scores).enumerate() {
            let mut axis = json!({
                "tuned": request.axes.contains(&t.axis),
                "cost": t.cost,
                "paper_cost": p.cost,
                "ratio": t.cost / p.cost,
                "step_cost": t.step_cost,
                "paper_step_cost": p.step_cost,
                "regulation_cost": t.regulation_cost,
                "paper_regulation_cost": p.regulation_cost,
                "penalty": t.penalty,
                "paper_penalty": p.penalty,
                "ms": t.ms,
                "paper_ms": p.ms,
                "phase_margin_deg": t.phase_margin_deg,
                "paper_phase_margin_deg": p.phase_margin_deg,
                "step": t.step.as_ref().map(ResponseScore::to_json),
                "paper_step": p.step.as_ref().map(ResponseScore::to_json),
                "regulation": t.regulation.as_ref().map(ResponseScore::to_json),
                "paper_regulation": p.regulation.as_ref().map(ResponseScore::to_json),
            });
            if let Some(seed) = &self.seed_scores {
                axis["seed_cost"] = json!(seed[i].cost);
                axis["seed_penalty"] = json!(seed[i].penalty);
            }
            score_axes.insert(t.axis.name().into(), axis);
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
                "draws": self.tuning_draws,
                "cost": self.scores.iter().map(|s| s.cost).sum::<f64>(),
                "paper_cost": self.paper_scores.iter().map(|s| s.cost).sum::<f64>(),
                "penalty": self.scores.iter().map(|s| s.penalty).sum::<f64>(),
                "paper_penalty": self.paper_scores.iter().map(|s| s.penalty).sum::<f64>(),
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
