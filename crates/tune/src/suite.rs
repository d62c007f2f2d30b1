//! The suite a set of gains is judged on: the scenario's cases, the draws
//! they fly (its Monte Carlo draws, or the tuning neighbourhood for a suite
//! without them), each draw's linear loops and the objective's settings.
//! [`Suite::score`] is the one way gains are scored, for `optimize`,
//! `report`, `compare` and `front` alike: the objective's cost and
//! penalties over the tuning draws, with the nominal rollouts and the
//! spread over the suite's own draws beside them.

use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use quadtune_sim::{Axis, ControlGains, Draw, MonteCarlo, Scenario};

use crate::analysis::assess::LoopModel;
use crate::analysis::noise::loop_noise_pct;
use crate::evaluate::{AxisOutcome, Response, Spread, evaluate_suite};
use crate::objective::{AxisObjective, SearchSpace, TuningSettings};
use crate::output::gain_file::ResponseRecord;

/// What candidates fly, built once per run.
#[derive(Debug, Clone)]
pub struct Suite {
    /// The scenario as given (its own Monte Carlo draws, if any).
    pub given: Arc<Scenario>,
    /// The scenario flown, its `monte_carlo` the tuning draws.
    pub scenario: Arc<Scenario>,
    /// The tuning draws (common random numbers).
    pub draws: Vec<Draw>,
    /// Each draw's linear loops, in `draws` order (a coarse stage that flies
    /// fewer draws keeps them all: margins cost no rollouts).
    pub loops: Arc<Vec<LoopModel>>,
    /// The nominal vehicle's loops (assessment, convex design).
    pub nominal: Arc<LoopModel>,
    /// The objective's settings.
    pub settings: TuningSettings,
}

/// Every measured axis of a suite, scored by [`Suite::score`].
#[derive(Debug, Clone, PartialEq)]
pub struct Score(pub Vec<AxisScore>);

impl Score {
    /// The score of `axis`, if the suite measures it.
    pub fn axis(&self, axis: Axis) -> Option<&AxisScore> {
        self.0.iter().find(|s| s.axis == axis)
    }

    /// The sum of the axes' costs (penalties left out).
    pub fn cost(&self) -> f64 {
        self.0.iter().map(|s| s.cost).sum()
    }

    /// The sum of the axes' penalties.
    pub fn penalty(&self) -> f64 {
        self.0.iter().map(|s| s.penalty).sum()
    }
}

impl Suite {
    /// `scenario` judged with `settings`: its own draws, or, for a suite
    /// without them, the tuning neighbourhood's (spec 4d); and the linear
    /// loops of each draw's own vehicle.
    pub fn for_tuning(given: Arc<Scenario>, settings: TuningSettings) -> Self {
        let scenario = match neighbourhood(&given, &settings) {
            Some(mc) => {
                let mut s = (*given).clone();
                s.monte_carlo = mc;
                Arc::new(s)
            }
            None => given.clone(),
        };
        let draws = scenario.monte_carlo.draws();
        Suite {
            nominal: Arc::new(LoopModel::new(&given)),
            loops: Arc::new(draw_loops(&scenario, &draws).collect()),
            draws,
            scenario,
            given,
            settings,
        }
    }

    /// The draws [`Suite::for_tuning`] would fly, without building it.
    pub fn tuning_draws(given: &Scenario, settings: &TuningSettings) -> Vec<Draw> {
        neighbourhood(given, settings)
            .unwrap_or(given.monte_carlo)
            .draws()
    }

    /// The objective of tuning `axis` in `space`, the other loops at `base`.
    pub fn objective(&self, axis: Axis, base: &ControlGains, space: SearchSpace) -> AxisObjective {
        AxisObjective {
            scenario: self.scenario.clone(),
            axis,
            base: *base,
            cases: measured_cases(&self.given, axis),
            draws: self.draws.clone(),
            draw_seed: self.scenario.monte_carlo.seed,
            settings: self.settings,
            space,
            loops: self.loops.clone(),
            rollouts: Arc::new(AtomicUsize::new(0)),
            spared: Arc::new(AtomicUsize::new(0)),
            stop: None,
            noise_limit: self.noise_limit(axis),
            baseline_parts: None,
        }
        .holding_baseline(&self.given.baseline())
    }

    /// The motor-noise limit of `axis` (spec 7f): `tuning.max_noise_pct` if
    /// given, else on a suite with gyro noise the baseline gains' own noise
    /// on that loop ([`loop_noise_pct`] of [`Scenario::baseline`]); else
    /// none. The altitude loop reads no gyro, but its gains move the thrust
    /// command's noise too (on the x500, a tuned altitude loop alone ran
    /// 0.2474 % against PX4's 0.2454 %): it is held as the others are.
    pub fn noise_limit(&self, axis: Axis) -> Option<f64> {
        if let Some(limit) = self.settings.max_noise_pct {
            return Some(limit);
        }
        if self.given.sensors.is_perfect() {
            return None;
        }
        Some(loop_noise_pct(&self.given, &self.given.baseline(), axis)).filter(|n| *n > 0.0)
    }

    /// Every axis some case measures, scored with [`Suite::score_axis`],
    /// for gains of either structure.
    pub fn score(&self, gains: impl Into<ControlGains>) -> Score {
        let gains = &gains.into();
        Score(
            measured_axes(&self.given)
                .into_iter()
                .map(|a| self.score_axis(a, gains))
                .collect(),
        )
    }

    /// Scores `gains` on `axis` the way every result states it: the objective's
    /// cost and penalties over the tuning draws, and the nominal rollout and the
    /// spread over the suite's own draws (none for a suite without them, whose
    /// figures stay nominal) of its step and its regulation case.
    pub fn score_axis(&self, axis: Axis, gains: &ControlGains) -> AxisScore {
        let space = SearchSpace::new(gains.axis(axis), &[], self.settings.bounds_decades);
        let b = self.objective(axis, gains, space).breakdown_of(gains, 0.0);
        let scenario = &self.given;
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
            let weights = &self.settings.weights;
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
            noise_pct: b.noise_pct,
            step: response(Response::Step),
            regulation: response(Response::Regulation),
        }
    }
}

/// The tuning neighbourhood's draws, for a suite without draws of its own.
fn neighbourhood(given: &Scenario, settings: &TuningSettings) -> Option<MonteCarlo> {
    let mc = &given.monte_carlo;
    match settings.neighbourhood {
        Some(n) if !mc.uncertainty.is_active() => {
            Some(MonteCarlo::neighbourhood(n.fraction, n.draws, mc.seed))
        }
        _ => None,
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

impl Suite {
    /// These draws and the star of the uncertainty box (each parameter alone
    /// at either end of its range), with their loops; the suite itself when
    /// it has a single draw. The final pass flies it: a handful of random
    /// vehicles in a 7-parameter box leave the directions of single
    /// parameters open, and an optimum fitted to the random draws can sit
    /// on a knife edge there (a settling time that jumps when I_x alone is
    /// 3 % low).
    pub fn widened(&self) -> Suite {
        if self.draws.len() < 2 {
            return self.clone();
        }
        let star = self.scenario.monte_carlo.uncertainty.star();
        let mut loops: Vec<LoopModel> = self.loops.as_ref().clone();
        loops.extend(draw_loops(&self.scenario, &star));
        let mut draws = self.draws.clone();
        draws.extend(star);
        Suite {
            draws,
            loops: Arc::new(loops),
            ..self.clone()
        }
    }

    /// These draws, with the limits held on the widened draws' loops too
    /// ([`Suite::widened`]): what the staged searches' Nelder-Mead flies.
    /// The margins cost no rollouts, and a loop fitted to Ms 2 on the draws
    /// alone can be over it where they leave the uncertainty box open.
    pub fn holding_widened(&self) -> Suite {
        Suite {
            loops: self.widened().loops,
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
    /// The figures every gain file and report states of it.
    pub fn record(&self) -> ResponseRecord {
        ResponseRecord {
            nominal: self.nominal.cost,
            median: self.spread.map(|s| s.median),
            worst: self.spread.map(|s| s.worst),
            metrics: self.nominal.metrics_json(),
        }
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
    /// Motor noise [% of full scale] on the nominal vehicle (spec 7f; 0
    /// with a perfect gyro).
    pub noise_pct: f64,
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
