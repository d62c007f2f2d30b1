//! One `optimize` run from request to gain file: builds each tuned axis's
//! objective (the cases that step or push it, on the tuning draws: the
//! suite's Monte Carlo draws or the neighbourhood of spec 4d), runs the
//! search on every axis in parallel, scores the joint gains, the paper
//! gains (the scenario's `gains`) and the seed on the same cases and draws,
//! assesses the result, and writes it all as a gain file (spec section 6)
//! with provenance and the convergence log.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use std::collections::BTreeMap;

use quadtune_sim::{Axis, ControlGains};

use crate::analysis::assess::Assessment;
use crate::error::{Error, Result};
use crate::output::gain_file::{
    AssessmentRecord, AxisScoreRecord, GAINS_SCHEMA, GainFile, Provenance, ScoreRecord,
    SearchRecord,
};
use crate::request::{Search, TuningRequest};
use crate::search::block::BlockCoordinate;
use crate::search::convex_tuning::tune_convex;
use crate::search::staged::{Staged, search_settings};
use crate::search::{
    AxisTuning, Method, Progress, SearchSettings, StopReason, TuningStatus, combined, draws,
    name_first_stage, tune_axes,
};
use crate::suite::{AxisScore, ResponseScore};

/// What a run produced.
#[derive(Debug, Clone)]
pub struct TuningOutcome {
    /// The joint gains: tuned axes replaced, the others the seed's.
    pub gains: ControlGains,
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

/// Why a whole run ended, as a person asks it of a finished job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// Stopped on request; the gains are the best so far.
    Cancelled,
    /// Some loop's search flew its share of the rollout budget.
    Budget,
    /// Every loop's search ended at its own stopping test (a collapsed
    /// simplex, two stale restarts) before its budget: a search whose next
    /// run would not fit logs that run as ended at the budget.
    Converged,
}

impl Ended {
    /// `cancelled`, `budget` or `converged`.
    pub fn name(self) -> &'static str {
        match self {
            Ended::Cancelled => "cancelled",
            Ended::Budget => "budget",
            Ended::Converged => "converged",
        }
    }

    /// Why a run ended whose loops' searches each last stopped for `stops`
    /// (`None`: a loop that flew no run).
    pub fn of<'a>(
        interrupted: bool,
        mut stops: impl Iterator<Item = Option<&'a StopReason>>,
    ) -> Ended {
        if interrupted {
            Ended::Cancelled
        } else if stops.any(|s| matches!(s, Some(StopReason::Budget))) {
            Ended::Budget
        } else {
            Ended::Converged
        }
    }
}

impl TuningOutcome {
    /// Why the run ended.
    pub fn ended(&self) -> Ended {
        Ended::of(self.interrupted, self.tunings.iter().map(AxisTuning::stop))
    }
}

/// Runs the searches and scores the result. The request's problems are
/// refused first, every one of them ([`Error::Invalid`]).
pub fn run(
    request: &TuningRequest,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<TuningOutcome> {
    let problems = request.problems();
    if !problems.is_empty() {
        return Err(Error::Invalid(problems));
    }
    let suite = request.suite();
    let budget = request.budget();
    let n = request.axes.len().max(1);
    let seed = request.plan.seed;
    // Each loop alone first, then (with several loops or draws) a joint
    // block-coordinate pass on a fifth of the budget.
    let joint = n > 1 || suite.draws.len() > 1;
    let first = if joint { budget * 8 / 10 } else { budget } / n;
    let method = request.plan.search.method();
    let mut tunings = match request.plan.search {
        Search::Convex(_) | Search::ConvexThenNelderMead(_) => {
            use rayon::prelude::*;
            request
                .axes
                .par_iter()
                .map(|&a| tune_convex(request, a, &suite, first, progress.clone(), stop.clone()))
                .collect::<Result<Vec<_>>>()?
        }
        _ if request.is_staged(&suite) => {
            let global = match method {
                Method::SwarmThenNelderMead => Method::ParticleSwarm,
                _ => Method::Cmaes,
            };
            Staged::new(global, seed).tune(
                request,
                &suite,
                first,
                progress.clone(),
                stop.clone(),
            )?
        }
        _ => {
            let objectives = request.objectives(&suite);
            let searches: Vec<SearchSettings> = objectives
                .iter()
                .map(|o| search_settings(method, seed, first, o.rollouts_per_candidate(), None))
                .collect();
            let mut tunings = tune_axes(objectives, &searches, progress.clone(), stop.clone())?;
            let stage = format!("{} on {}", method.name(), draws(suite.draws.len()));
            name_first_stage(&mut tunings, &stage);
            tunings
        }
    };
    if joint && !tunings.iter().any(|t| t.interrupted) {
        BlockCoordinate {
            seed,
            budget: budget / n - first,
            hold_loops: matches!(request.plan.search, Search::Convex(_)),
        }
        .run(request, &suite, &mut tunings, progress, stop)?;
    }
    let gains = combined(&request.seed_gains, &tunings);
    let paper = request.scenario.baseline();
    Ok(TuningOutcome {
        scores: suite.score(gains).0,
        paper_scores: suite.score(paper).0,
        seed_scores: (request.seed_gains != paper).then(|| suite.score(request.seed_gains).0),
        assessment: suite.nominal.assess(gains),
        interrupted: tunings.iter().any(|t| t.interrupted),
        gains,
        tunings,
        budget,
        tuning_draws: suite.draws.len(),
    })
}

impl TuningOutcome {
    /// The gain file of spec section 6.
    pub fn gain_file(&self, request: &TuningRequest) -> GainFile {
        let searches = self
            .tunings
            .iter()
            .map(|t| {
                let record = SearchRecord {
                    rollouts: t.rollouts,
                    termination: t.termination.iter().map(ToString::to_string).collect(),
                    interrupted: t.interrupted,
                    convex: t.convex.clone(),
                    status: (t.status != TuningStatus::Searched)
                        .then(|| "no feasible start for the convex design".to_string()),
                };
                (t.axis, record)
            })
            .collect();
        GainFile {
            schema: GAINS_SCHEMA.into(),
            structure: self.gains.structure(),
            axes: self.gains,
            tuned: request.axes.clone(),
            provenance: Some(Provenance {
                tool: concat!("quadtune ", env!("CARGO_PKG_VERSION")).into(),
                method: request.plan.search.method().name().into(),
                seed: request.plan.seed,
                scenario: request.scenario_source.clone(),
                scenario_name: request.scenario.name.clone(),
                seed_gains: request.seed_gains_source.clone(),
                plant: request.plant_source.clone(),
                budget: self.budget,
                evaluations: self.tunings.iter().map(|t| t.rollouts).sum(),
                interrupted: self.interrupted,
                settings: request.settings,
                fixed: request.fixed.clone(),
                searches,
            }),
            score: Some(score_record(
                &request.axes,
                self.tuning_draws,
                !request.scenario.sensors.is_perfect(),
                &self.scores,
                &self.paper_scores,
                self.seed_scores.as_deref(),
            )),
            assessment: Some(assessment_record(&self.assessment)),
            convergence: Some(
                self.tunings
                    .iter()
                    .map(|t| (t.axis, t.convergence.clone()))
                    .collect(),
            ),
        }
    }
}

/// The gain file's score section: per axis the gains' `scores` beside the
/// paper gains' (`paper`) and the seed gains' (`seed`, where they are not
/// the paper's), on the same `draws` per case; `tuned` the axes searched.
/// What `optimize` writes and `report --check` recomputes.
pub fn score_record(
    tuned: &[Axis],
    draws: usize,
    noisy: bool,
    scores: &[AxisScore],
    paper: &[AxisScore],
    seed: Option<&[AxisScore]>,
) -> ScoreRecord {
    let mut axes = BTreeMap::new();
    for (i, (t, p)) in scores.iter().zip(paper).enumerate() {
        let seed = seed.map(|s| &s[i]);
        axes.insert(
            t.axis,
            AxisScoreRecord {
                tuned: tuned.contains(&t.axis),
                cost: t.cost,
                paper_cost: p.cost,
                ratio: t.cost / p.cost,
                step_cost: t.step_cost,
                paper_step_cost: p.step_cost,
                regulation_cost: t.regulation_cost,
                paper_regulation_cost: p.regulation_cost,
                penalty: t.penalty,
                paper_penalty: p.penalty,
                ms: t.ms,
                paper_ms: p.ms,
                phase_margin_deg: t.phase_margin_deg,
                paper_phase_margin_deg: p.phase_margin_deg,
                noise_pct: noisy.then_some(t.noise_pct),
                paper_noise_pct: noisy.then_some(p.noise_pct),
                step: t.step.as_ref().map(ResponseScore::record),
                paper_step: p.step.as_ref().map(ResponseScore::record),
                regulation: t.regulation.as_ref().map(ResponseScore::record),
                paper_regulation: p.regulation.as_ref().map(ResponseScore::record),
                seed_cost: seed.map(|s| s.cost),
                seed_penalty: seed.map(|s| s.penalty),
            },
        );
    }
    let sum = |scores: &[AxisScore], f: fn(&AxisScore) -> f64| scores.iter().map(f).sum();
    ScoreRecord {
        draws,
        cost: sum(scores, |s| s.cost),
        paper_cost: sum(paper, |s| s.cost),
        penalty: sum(scores, |s| s.penalty),
        paper_penalty: sum(paper, |s| s.penalty),
        axes,
    }
}

/// The gain file's assessment section: stability and each loop's margins.
pub fn assessment_record(a: &Assessment) -> AssessmentRecord {
    AssessmentRecord {
        stable: a.is_stable(),
        continuous_stable: a.stable,
        discrete_stable: a.discrete_stable,
        axes: Axis::ALL
            .into_iter()
            .map(|x| (x, a.margins[x.index()]))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_ended_by_its_budget_says_so_whatever_the_other_loops_did() {
        let (budget, converged) = (StopReason::Budget, StopReason::Converged);
        let criterion = StopReason::Criterion("TolHistFun");
        let ended = |interrupted, stops: &[Option<&StopReason>]| {
            Ended::of(interrupted, stops.iter().copied()).name()
        };
        assert_eq!(
            ended(false, &[Some(&converged), Some(&criterion)]),
            "converged"
        );
        assert_eq!(ended(false, &[Some(&converged), Some(&budget)]), "budget");
        assert_eq!(ended(false, &[None, Some(&converged)]), "converged");
        // A cancel wins: its gains are the best so far, whatever ran out.
        assert_eq!(ended(true, &[Some(&budget)]), "cancelled");
    }
}
