//! Rollouts scored: a [`CaseObserver`] accumulates the step metrics of every
//! stepped axis, or the regulation metrics of a regulation case's axis,
//! while a case flies (no trajectory kept), and [`evaluate_jobs`]
//! (under [`evaluate_suite`] and the tuner's objective) flies many rollouts in
//! lock-step batches of one case, the batches in parallel with rayon; a
//! batch whose cut lanes leave half of it or less flying goes on in a
//! narrower one. The result does not depend on the batching or the number
//! of threads.

use quadtune_sim::{
    Axis, BatchObserver, BatchSample, Case, ControlGains, Cutoff, Draw, Flown, NoCutoff, Observer,
    Paused, RolloutReport, RolloutSpec, RolloutStatus, Sample, Scenario, SimSettings, Trajectory,
    run, run_batch_narrowing, run_batch_observed,
};
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use crate::metrics::cost::{
    CostWeights, DIVERGED_BASE, regulation_cost, regulation_cost_floor, step_cost, step_cost_floor,
};
use crate::metrics::lanes::StepLanes;
use crate::metrics::{Metric, RegulationMetrics, StepAccumulator, StepMetrics, StepSpec};

/// What an axis outcome measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    /// A reference step (spec 4, cost 4b).
    Step,
    /// Holding the reference against disturbances (spec 4c).
    Regulation,
}

/// Accumulates the metrics of each axis a case steps, or of the axis a
/// regulation case pushes.
#[derive(Debug, Clone)]
pub struct CaseObserver {
    accumulators: [Option<StepAccumulator>; 4],
    response: Response,
    /// Samples at which the mixer clamped a rotor, so far.
    saturated: usize,
}

impl CaseObserver {
    /// An observer for `case` under `sim`: one accumulator per stepped axis,
    /// the step measured from the first control sample that applies it; for
    /// a regulation case one for its axis, from the first control sample at
    /// or after the first disturbance.
    pub fn new(case: &Case, sim: &SimSettings) -> Self {
        let mut accumulators = [None, None, None, None];
        let at_sample = |t: f64| sim.first_sample_at(t) as f64 / sim.control_hz;
        if let Some(reg) = &case.regulation {
            let t_d = at_sample(case.first_disturbance_s().unwrap_or(0.0));
            accumulators[reg.axis.index()] = Some(
                StepAccumulator::regulation(t_d, 0.0, reg.scale()).with_window_end(case.duration_s),
            );
            return Self {
                accumulators,
                response: Response::Regulation,
                saturated: 0,
            };
        }
        for step in &case.steps {
            let spec = StepSpec {
                t0: at_sample(step.time_s),
                y0: 0.0,
                r: step.value,
            };
            accumulators[step.axis.index()] =
                Some(StepAccumulator::new(spec).with_window_end(case.duration_s));
        }
        Self {
            accumulators,
            response: Response::Step,
            saturated: 0,
        }
    }

    /// Whether the case measures steps or a regulation.
    pub fn response(&self) -> Response {
        self.response
    }

    /// A floor of the cost `axis` will have (its step or regulation cost,
    /// as [`scored`] gives it) whatever the rest of the rollout does, plus
    /// `per_saturated` for each sample the mixer clamped so far and, for a
    /// step, `overshoot_penalty` of its overshoot so far [% of |A|]; 0 if
    /// this case does not measure `axis`.
    pub fn cost_floor(
        &self,
        axis: Axis,
        weights: &CostWeights,
        per_saturated: f64,
        overshoot_penalty: impl Fn(f64) -> f64,
    ) -> f64 {
        self.accumulators[axis.index()].as_ref().map_or(0.0, |acc| {
            let clamped = (self.saturated, per_saturated);
            cost_floor(self.response, acc, clamped, weights, overshoot_penalty)
        })
    }

    /// The metrics of each stepped axis, given how the rollout ended.
    pub fn finish(&self, status: RolloutStatus) -> impl Iterator<Item = (Axis, StepMetrics)> + '_ {
        Axis::ALL.into_iter().filter_map(move |axis| {
            let acc = self.accumulators[axis.index()].as_ref()?;
            let metrics = match status {
                RolloutStatus::Completed | RolloutStatus::CutShort { .. } => acc.finish(),
                RolloutStatus::Diverged { t_s, .. } => acc.finish_diverged(t_s),
            };
            Some((axis, metrics))
        })
    }
}

/// [`CaseObserver::cost_floor`] of a `response` measured by `acc`, the
/// mixer having clamped at `clamped.0` samples so far, each costing
/// `clamped.1`.
fn cost_floor(
    response: Response,
    acc: &StepAccumulator,
    clamped: (usize, f64),
    weights: &CostWeights,
    overshoot_penalty: impl Fn(f64) -> f64,
) -> f64 {
    let floor = acc.floor();
    let saturated = clamped.1 * clamped.0 as f64;
    match response {
        // A rollout that diverges has no overshoot penalty, but costs at
        // least the diverged base.
        Response::Step => {
            (step_cost_floor(&floor, weights) + saturated + overshoot_penalty(floor.overshoot_pct))
                .min(DIVERGED_BASE)
        }
        Response::Regulation => regulation_cost_floor(&floor, weights) + saturated,
    }
}

impl Observer for CaseObserver {
    #[inline]
    fn observe(&mut self, s: &Sample<'_>) {
        self.saturated += usize::from(s.control.saturated);
        for axis in Axis::ALL {
            if let Some(acc) = &mut self.accumulators[axis.index()] {
                acc.push(s.t, s.output(axis), s.control.loop_output[axis.index()]);
            }
        }
    }
}

/// The [`CaseObserver`]s of a lock-step batch's lanes, their accumulators
/// as [`StepLanes`], fed straight from the batch's lanes. (The samples at
/// which a lane's mixer clamped are the rollout's count, which a cutoff is
/// given: they are not counted twice.)
#[derive(Debug, Clone)]
pub struct CaseLanes<const L: usize> {
    accumulators: [Option<StepLanes<L>>; 4],
    response: Response,
}

impl<const L: usize> CaseLanes<L> {
    /// [`CaseObserver::new`] for every lane.
    pub fn new(case: &Case, sim: &SimSettings) -> Self {
        let one = CaseObserver::new(case, sim);
        Self {
            accumulators: one
                .accumulators
                .each_ref()
                .map(|a| a.as_ref().map(StepLanes::splat)),
            response: one.response,
        }
    }

    /// Lane `l`'s observer, the mixer having clamped at `saturated` of its
    /// samples (its rollout's count).
    pub fn lane(&self, l: usize, saturated: usize) -> CaseObserver {
        CaseObserver {
            accumulators: self
                .accumulators
                .each_ref()
                .map(|a| a.as_ref().map(|a| a.lane(l))),
            response: self.response,
            saturated,
        }
    }

    /// Lane i is lane `from[i]` of `self`.
    fn gathered<const M: usize>(&self, from: &[usize; M]) -> CaseLanes<M> {
        CaseLanes {
            accumulators: self
                .accumulators
                .each_ref()
                .map(|a| a.as_ref().map(|a| a.gathered(from))),
            response: self.response,
        }
    }

    /// [`CaseObserver::cost_floor`] of lane `l`, the mixer having clamped
    /// at `saturated` of its samples so far.
    fn cost_floor(
        &self,
        l: usize,
        saturated: usize,
        axis: Axis,
        weights: &CostWeights,
        per_saturated: f64,
        overshoot_penalty: impl Fn(f64) -> f64,
    ) -> f64 {
        self.accumulators[axis.index()].as_ref().map_or(0.0, |acc| {
            let clamped = (saturated, per_saturated);
            cost_floor(
                self.response,
                &acc.lane(l),
                clamped,
                weights,
                overshoot_penalty,
            )
        })
    }

    /// Whether the case measures steps or a regulation.
    fn response(&self) -> Response {
        self.response
    }
}

impl<const L: usize> BatchObserver<L> for CaseLanes<L> {
    #[inline(always)]
    fn observe(&mut self, s: &BatchSample<'_, L>) {
        for axis in Axis::ALL {
            if let Some(acc) = &mut self.accumulators[axis.index()] {
                let y = &s.state[axis.state_index()];
                acc.push(s.t, y, &s.control.loop_output[axis.index()], s.flying);
            }
        }
    }
}

/// One measured axis of one rollout: a stepped axis, or a regulation
/// case's axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisOutcome {
    /// Which axis.
    pub axis: Axis,
    /// A step or a regulation.
    pub response: Response,
    /// Its metrics as accumulated (for a regulation, read them through
    /// [`AxisOutcome::regulation_metrics`]).
    pub metrics: StepMetrics,
    /// Its cost (spec 4b for a step, 4c for a regulation).
    pub cost: f64,
}

impl AxisOutcome {
    /// The regulation metrics of spec 4c (meaningful for a regulation).
    pub fn regulation_metrics(&self) -> RegulationMetrics {
        RegulationMetrics::of(&self.metrics)
    }

    /// Its metrics by their spec-6 keys: the step keys, or the regulation keys.
    pub fn named_metrics(&self) -> Vec<(&'static str, Metric)> {
        match self.response {
            Response::Step => self.metrics.named().map(|(k, m)| (k, *m)).to_vec(),
            Response::Regulation => self
                .regulation_metrics()
                .named()
                .map(|(k, m)| (k, *m))
                .to_vec(),
        }
    }

    /// The metric of spec-6 key `key`, if it has it and it could be measured.
    pub fn metric(&self, key: &str) -> Option<f64> {
        self.named_metrics()
            .into_iter()
            .find(|(k, _)| *k == key)
            .and_then(|(_, v)| v.ok())
    }

    /// The metrics JSON of spec section 6: the step keys, or the regulation
    /// keys with `cost`.
    pub fn metrics_json(&self) -> serde_json::Value {
        match self.response {
            Response::Step => self.metrics.to_json(),
            Response::Regulation => {
                let mut j = self.regulation_metrics().to_json();
                j["cost"] = serde_json::json!(self.cost);
                j
            }
        }
    }
}

/// One rollout of one case, scored.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseOutcome {
    /// Index of the case in the scenario.
    pub case_index: usize,
    /// Which plant flew.
    pub draw: Draw,
    /// How the rollout ended.
    pub report: RolloutReport,
    /// The stepped axes, in axis order.
    pub axes: Vec<AxisOutcome>,
}

impl CaseOutcome {
    /// The case's cost: the sum over its measured axes.
    pub fn cost(&self) -> f64 {
        self.axes.iter().map(|a| a.cost).sum()
    }

    /// The step outcome of `axis`, if the case steps it.
    pub fn axis(&self, axis: Axis) -> Option<&AxisOutcome> {
        self.measured(axis, Response::Step)
    }

    /// The regulation outcome of `axis`, if this is a regulation case of it.
    pub fn regulation(&self, axis: Axis) -> Option<&AxisOutcome> {
        self.measured(axis, Response::Regulation)
    }

    /// The outcome of `axis` for `response`.
    pub fn measured(&self, axis: Axis, response: Response) -> Option<&AxisOutcome> {
        self.axes
            .iter()
            .find(|a| a.axis == axis && a.response == response)
    }
}

/// Flies case `case_index` on `draw` and scores it; with `trajectory`, also
/// records every sample there.
pub fn evaluate_case(
    scenario: &Scenario,
    case_index: usize,
    gains: impl Into<ControlGains>,
    draw: Draw,
    seed: u64,
    weights: &CostWeights,
    trajectory: Option<&mut Trajectory>,
) -> CaseOutcome {
    let spec = RolloutSpec::new(scenario, case_index, gains, draw, seed);
    let mut observer = CaseObserver::new(spec.case, &spec.sim);
    let report = match trajectory {
        Some(tr) => {
            tr.reset(spec.sim.periods(spec.case.duration_s) + 1);
            run(&spec, &mut (&mut observer, tr))
        }
        None => run(&spec, &mut observer),
    };
    scored(case_index, draw, report, &observer, weights)
}

/// Flies case `case_index` with `plant` as the vehicle that flies (the
/// controller keeps the scenario's nominal vehicle, as under a draw) and
/// scores it; the outcome is labelled [`Draw::Nominal`].
pub fn evaluate_plant(
    scenario: &Scenario,
    case_index: usize,
    gains: impl Into<ControlGains>,
    plant: &quadtune_sim::Vehicle,
    weights: &CostWeights,
) -> CaseOutcome {
    let mut spec = RolloutSpec::new(scenario, case_index, gains, Draw::Nominal, 0);
    spec.plant = *plant;
    let mut observer = CaseObserver::new(spec.case, &spec.sim);
    let report = run(&spec, &mut observer);
    scored(case_index, Draw::Nominal, report, &observer, weights)
}

fn scored(
    case_index: usize,
    draw: Draw,
    report: RolloutReport,
    observer: &CaseObserver,
    weights: &CostWeights,
) -> CaseOutcome {
    let response = observer.response;
    let axes = observer
        .finish(report.status)
        .map(|(axis, metrics)| AxisOutcome {
            axis,
            response,
            cost: match response {
                Response::Step => step_cost(&metrics, weights),
                Response::Regulation => regulation_cost(&RegulationMetrics::of(&metrics), weights),
            },
            metrics,
        })
        .collect();
    CaseOutcome {
        case_index,
        draw,
        report,
        axes,
    }
}

/// Rollouts flown together in one [`run_batch`]: as many as AVX-512's
/// registers hold (two AVX2 registers; where neither is available the
/// batch is flown in SSE2's pairs).
pub const LANES: usize = 8;

/// One rollout to fly and score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Job {
    /// Index of the case in the scenario.
    pub case_index: usize,
    /// The gains that fly it, of either structure.
    pub gains: ControlGains,
    /// Which plant flies.
    pub draw: Draw,
}

/// Flies and scores every job, in parallel on rayon's pool: jobs of one case
/// fly [`LANES`] at a time in lock-step (a shorter last batch flown in 1, 2
/// or 4 lanes, padded with copies of its last job). Outcomes come back in job order and do not
/// depend on the batching or the number of threads (a lane is bit for bit
/// the rollout flown alone).
pub fn evaluate_jobs(
    scenario: &Scenario,
    jobs: &[Job],
    seed: u64,
    weights: &CostWeights,
) -> Vec<CaseOutcome> {
    evaluate(scenario, jobs, None, None, seed, weights)
}

/// [`evaluate_jobs`] that `stop` ends: once it is set, every rollout still
/// flying ends at its batch's next check (every [`Cutoff::EVERY`] samples)
/// as [`RolloutStatus::CutShort`], and a batch started after it flies
/// only to its first. Until then the outcomes are those of
/// [`evaluate_jobs`], bit for bit. A cancel reaches a search inside one
/// long rollout this way, not only between its iterations.
pub fn evaluate_jobs_until(
    scenario: &Scenario,
    jobs: &[Job],
    stop: &AtomicBool,
    seed: u64,
    weights: &CostWeights,
) -> Vec<CaseOutcome> {
    evaluate(scenario, jobs, None, Some(stop), seed, weights)
}

/// Gives up on a candidate part-way through its rollouts: jobs of one
/// candidate share a group, and once the cost floors of some of them
/// ([`CaseObserver::cost_floor`]) settle that its objective is worse than
/// its caller needs, the others of its batch stop too
/// ([`RolloutStatus::CutShort`]).
pub trait GiveUp: Sync {
    /// The axis whose cost the floors bound.
    fn axis(&self) -> Axis;
    /// What each sample the mixer clamps adds to a rollout's cost.
    fn per_saturated(&self) -> f64;
    /// The penalty a step rollout of `overshoot_pct` (its overshoot so far)
    /// has at least, if it completes (default none).
    fn overshoot_penalty(&self, overshoot_pct: f64) -> f64 {
        let _ = overshoot_pct;
        0.0
    }
    /// Whether `group`'s objective is known to be too high from `floors`,
    /// the cost floors of some of its rollouts of one `response` (its other
    /// rollouts may cost anything from 0 up).
    fn hopeless(&self, group: usize, response: Response, floors: &[f64]) -> bool;
}

/// [`evaluate_jobs`] where job i belongs to candidate `groups[i]` and
/// `give_up` may cut a candidate's rollouts short, and a set `stop` cuts
/// every rollout as [`evaluate_jobs_until`] does. The outcomes of a
/// candidate it never cut are those of [`evaluate_jobs`], bit for bit.
pub fn evaluate_jobs_cut(
    scenario: &Scenario,
    jobs: &[Job],
    groups: &[usize],
    give_up: &dyn GiveUp,
    stop: Option<&AtomicBool>,
    seed: u64,
    weights: &CostWeights,
) -> Vec<CaseOutcome> {
    assert_eq!(jobs.len(), groups.len(), "a group for every job");
    evaluate(scenario, jobs, Some((groups, give_up)), stop, seed, weights)
}

type Groups<'a> = Option<(&'a [usize], &'a dyn GiveUp)>;

fn evaluate(
    scenario: &Scenario,
    jobs: &[Job],
    groups: Groups<'_>,
    stop: Option<&AtomicBool>,
    seed: u64,
    weights: &CostWeights,
) -> Vec<CaseOutcome> {
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    let key = |j: usize| (jobs[j].case_index, jobs[j].gains.structure() as u8);
    order.sort_by_key(|&j| key(j));
    let batches: Vec<&[usize]> = order
        .chunk_by(|&a, &b| key(a) == key(b))
        .flat_map(|same_case| same_case.chunks(LANES))
        .collect();
    let flown: Vec<Vec<(usize, CaseOutcome)>> = batches
        .par_iter()
        .map(|batch| {
            let fly = Batch {
                scenario,
                jobs,
                batch,
                groups,
                stop,
                seed,
                weights,
            };
            match batch.len() {
                1 => fly.fly::<1>(),
                2 => fly.fly::<2>(),
                3 | 4 => fly.fly::<4>(),
                _ => fly.fly::<LANES>(),
            }
        })
        .collect();
    let mut outcomes: Vec<Option<CaseOutcome>> = vec![None; jobs.len()];
    for (j, outcome) in flown.into_iter().flatten() {
        outcomes[j] = Some(outcome);
    }
    outcomes
        .into_iter()
        .map(|o| o.expect("every job flies"))
        .collect()
}

/// The draws of an evaluation: the nominal plant, or Monte Carlo samples 0..n.
pub fn draws(samples: Option<usize>) -> Vec<Draw> {
    match samples {
        None => vec![Draw::Nominal],
        Some(n) => (0..n).map(Draw::Sample).collect(),
    }
}

/// Every (case, draw) rollout of `cases` (indices into the scenario), scored,
/// case-major in a fixed order; run in parallel on rayon's pool.
pub fn evaluate_suite(
    scenario: &Scenario,
    cases: &[usize],
    gains: impl Into<ControlGains>,
    draws: &[Draw],
    seed: u64,
    weights: &CostWeights,
) -> Vec<CaseOutcome> {
    let gains = gains.into();
    let jobs: Vec<Job> = cases
        .iter()
        .flat_map(|&case_index| {
            draws.iter().map(move |&draw| Job {
                case_index,
                gains,
                draw,
            })
        })
        .collect();
    evaluate_jobs(scenario, &jobs, seed, weights)
}

/// The jobs `batch` (at most `L`, all of one case), to fly in one batch of
/// `L` lanes, padded with copies of the last job.
struct Batch<'a> {
    scenario: &'a Scenario,
    jobs: &'a [Job],
    batch: &'a [usize],
    groups: Groups<'a>,
    stop: Option<&'a AtomicBool>,
    seed: u64,
    weights: &'a CostWeights,
}

impl<'a> Batch<'a> {
    fn fly<const L: usize>(&self) -> Vec<(usize, CaseOutcome)> {
        let (jobs, batch) = (self.jobs, self.batch);
        // Lane l's job: a pad lane flies a copy of the last.
        let lanes: [usize; L] = std::array::from_fn(|l| batch[l.min(batch.len() - 1)]);
        let specs: [RolloutSpec<'_>; L] = lanes.map(|j| {
            let j = &jobs[j];
            RolloutSpec::new(self.scenario, j.case_index, j.gains, j.draw, self.seed)
        });
        let mut observer = CaseLanes::<L>::new(specs[0].case, &specs[0].sim);
        let mut out = Vec::with_capacity(batch.len());
        match self.groups {
            None => {
                let reports = match self.stop {
                    Some(stop) => run_batch_observed(&specs, &mut observer, &mut Stop(stop)),
                    None => run_batch_observed(&specs, &mut observer, &mut NoCutoff),
                };
                for l in 0..batch.len() {
                    out.push(self.scored(lanes[l], reports[l], &observer, l));
                }
            }
            Some((groups, give_up)) => {
                let mut cut = GroupCut {
                    groups: lanes.map(|j| groups[j]),
                    real: batch.len(),
                    give_up,
                    stop: self.stop,
                    weights: self.weights,
                };
                let flown = run_batch_narrowing(&specs, &mut observer, &mut cut);
                self.land(flown, lanes, observer, cut, &mut out);
            }
        }
        out
    }

    /// Job `j`'s outcome from its report and lane `l` of `observer`.
    fn scored<const L: usize>(
        &self,
        j: usize,
        report: RolloutReport,
        observer: &CaseLanes<L>,
        l: usize,
    ) -> (usize, CaseOutcome) {
        let job = &self.jobs[j];
        let observer = observer.lane(l, report.saturated_samples);
        let outcome = scored(job.case_index, job.draw, report, &observer, self.weights);
        (j, outcome)
    }

    /// Scores a cut batch's lanes (lane l flies job `lanes[l]`) as they
    /// end: all of them if it landed; else those ended so far, the others
    /// flown on in the narrowest batch of 1, 2 or 4 lanes that holds them.
    fn land<const L: usize>(
        &self,
        flown: Flown<'_, L>,
        lanes: [usize; L],
        observer: CaseLanes<L>,
        cut: GroupCut<'a, L>,
        out: &mut Vec<(usize, CaseOutcome)>,
    ) {
        let paused = match flown {
            Flown::Landed(reports) => {
                for l in 0..cut.real {
                    out.push(self.scored(lanes[l], reports[l], &observer, l));
                }
                return;
            }
            Flown::Paused(paused) => paused,
        };
        let mut flying = [0; L];
        let mut n = 0;
        for (l, ended) in paused.ended().iter().enumerate().take(cut.real) {
            match ended {
                Some(report) => out.push(self.scored(lanes[l], *report, &observer, l)),
                None => {
                    flying[n] = l;
                    n += 1;
                }
            }
        }
        let flying = &flying[..n];
        let narrow = Narrow {
            paused: &paused,
            flying,
            lanes: &lanes,
            observer: &observer,
            cut: &cut,
        };
        match n {
            0 => {}
            1 => self.land_narrowed::<L, 1>(narrow, out),
            2 => self.land_narrowed::<L, 2>(narrow, out),
            _ => self.land_narrowed::<L, 4>(narrow, out),
        }
    }

    /// [`Self::land`] of a paused batch's flying lanes in `M` lanes, the
    /// last one copied into any spare.
    fn land_narrowed<const L: usize, const M: usize>(
        &self,
        n: Narrow<'_, '_, 'a, L>,
        out: &mut Vec<(usize, CaseOutcome)>,
    ) {
        let from: [usize; M] = std::array::from_fn(|i| n.flying[i.min(n.flying.len() - 1)]);
        let mut observer = n.observer.gathered(&from);
        let mut cut = GroupCut {
            groups: from.map(|l| n.cut.groups[l]),
            real: n.flying.len(),
            give_up: n.cut.give_up,
            stop: n.cut.stop,
            weights: n.cut.weights,
        };
        let flown = n.paused.narrowed(&from).resume(&mut observer, &mut cut);
        self.land(flown, from.map(|l| n.lanes[l]), observer, cut, out);
    }
}

/// A paused batch and what [`Batch::land_narrowed`] takes of it: which
/// lanes still fly, their jobs, observers and groups.
struct Narrow<'p, 'f, 'a, const L: usize> {
    paused: &'p Paused<'f, L>,
    flying: &'p [usize],
    lanes: &'p [usize; L],
    observer: &'p CaseLanes<L>,
    cut: &'p GroupCut<'a, L>,
}

/// The [`Cutoff`] that cuts every lane once its flag is set.
struct Stop<'a>(&'a AtomicBool);

impl<B, const L: usize> Cutoff<B, L> for Stop<'_> {
    fn cut(&mut self, _: &B, _: &[bool; L], _: &[usize; L]) -> [bool; L] {
        [self.0.load(Ordering::Relaxed); L]
    }
}

/// The [`Cutoff`] of a batch whose lanes belong to candidates (`groups`):
/// a candidate [`GiveUp::hopeless`] on its lanes' floors has all of them
/// cut. Lanes from `real` on pad the batch (copies of lane `real - 1`):
/// they follow it and their floors are not counted again. A set `stop`
/// cuts every lane. The batch narrows once half its lanes or fewer are
/// real and still flying.
struct GroupCut<'a, const L: usize> {
    groups: [usize; L],
    real: usize,
    give_up: &'a dyn GiveUp,
    stop: Option<&'a AtomicBool>,
    weights: &'a CostWeights,
}

impl<const L: usize> Cutoff<CaseLanes<L>, L> for GroupCut<'_, L> {
    fn narrows(&self, flying: &[bool; L]) -> bool {
        L > 1 && 2 * flying[..self.real].iter().filter(|&&f| f).count() <= L
    }

    fn cut(
        &mut self,
        observer: &CaseLanes<L>,
        flying: &[bool; L],
        saturated: &[usize; L],
    ) -> [bool; L] {
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return [true; L];
        }
        let mut cut = [false; L];
        let mut decided = [false; L];
        let axis = self.give_up.axis();
        let per_saturated = self.give_up.per_saturated();
        for l in 0..self.real {
            if decided[l] || !flying[l] {
                continue;
            }
            let group = self.groups[l];
            let mut floors = [0.0; L];
            let mut n = 0;
            for m in (l..self.real).filter(|&m| self.groups[m] == group) {
                decided[m] = true;
                floors[n] =
                    observer.cost_floor(m, saturated[m], axis, self.weights, per_saturated, |os| {
                        self.give_up.overshoot_penalty(os)
                    });
                n += 1;
            }
            let response = observer.response();
            if self.give_up.hopeless(group, response, &floors[..n]) {
                for m in (l..self.real).filter(|&m| self.groups[m] == group) {
                    cut[m] = true;
                }
            }
        }
        for l in self.real..L {
            cut[l] = cut[self.real - 1];
        }
        cut
    }
}

/// An axis's step cost on a suite: the mean over the outcomes that step it
/// (spec 4b); `None` if none does.
pub fn axis_cost(outcomes: &[CaseOutcome], axis: Axis) -> Option<f64> {
    mean_cost(outcomes, axis, Response::Step)
}

/// The mean cost of `axis`'s `response` outcomes; `None` if there are none.
pub fn mean_cost(outcomes: &[CaseOutcome], axis: Axis, response: Response) -> Option<f64> {
    let costs: Vec<f64> = outcomes
        .iter()
        .filter_map(|o| o.measured(axis, response))
        .map(|a| a.cost)
        .collect();
    (!costs.is_empty()).then(|| costs.iter().sum::<f64>() / costs.len() as f64)
}

/// The suite's cost: the sum over axes of the mean step cost and the mean
/// regulation cost (spec 4d without draws' weighting or penalties).
pub fn suite_cost(outcomes: &[CaseOutcome]) -> f64 {
    Axis::ALL
        .into_iter()
        .flat_map(|a| [Response::Step, Response::Regulation].map(|r| mean_cost(outcomes, a, r)))
        .flatten()
        .sum()
}

/// Median and worst of a set of values (worst = largest).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// The median (mean of the middle two for an even count).
    pub median: f64,
    /// The largest.
    pub worst: f64,
    /// The mean.
    pub mean: f64,
    /// How many values.
    pub count: usize,
}

impl Spread {
    /// The spread of `values`; `None` if empty.
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Spread {
            median,
            worst: v[n - 1],
            mean: v.iter().sum::<f64>() / n as f64,
            count: n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_a_known_set() {
        let s = Spread::of(&[3.0, 1.0, 4.0, 2.0]).unwrap();
        assert_eq!((s.median, s.worst, s.mean, s.count), (2.5, 4.0, 2.5, 4));
        assert_eq!(Spread::of(&[]), None);
    }
}
