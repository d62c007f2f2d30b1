//! Rollouts scored: a [`CaseObserver`] accumulates the step metrics of every
//! stepped axis, or the regulation metrics of a regulation case's axis,
//! while a case flies (no trajectory kept), and [`evaluate_jobs`]
//! (under [`evaluate_suite`] and the tuner's objective) flies many rollouts in
//! lock-step batches of one case, the batches in parallel with rayon; the
//! result does not depend on the batching or the number of threads.

use quadtune_sim::{
    Axis, Case, ControlGains, Draw, Observer, RolloutReport, RolloutSpec, RolloutStatus, Sample,
    Scenario, SimSettings, Trajectory, run, run_batch,
};
use rayon::prelude::*;

use crate::metrics::cost::{CostWeights, regulation_cost, step_cost};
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
        }
    }

    /// The metrics of each stepped axis, given how the rollout ended.
    pub fn finish(&self, status: RolloutStatus) -> impl Iterator<Item = (Axis, StepMetrics)> + '_ {
        Axis::ALL.into_iter().filter_map(move |axis| {
            let acc = self.accumulators[axis.index()].as_ref()?;
            let metrics = match status {
                RolloutStatus::Completed => acc.finish(),
                RolloutStatus::Diverged { t_s, .. } => acc.finish_diverged(t_s),
            };
            Some((axis, metrics))
        })
    }
}

impl Observer for CaseObserver {
    #[inline]
    fn observe(&mut self, s: &Sample<'_>) {
        for axis in Axis::ALL {
            if let Some(acc) = &mut self.accumulators[axis.index()] {
                acc.push(s.t, s.output(axis), s.control.loop_output[axis.index()]);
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
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    let key = |j: usize| (jobs[j].case_index, jobs[j].gains.structure() as u8);
    order.sort_by_key(|&j| key(j));
    let batches: Vec<&[usize]> = order
        .chunk_by(|&a, &b| key(a) == key(b))
        .flat_map(|same_case| same_case.chunks(LANES))
        .collect();
    let flown: Vec<Vec<(usize, CaseOutcome)>> = batches
        .par_iter()
        .map(|batch| match batch.len() {
            1 => fly_batch::<1>(scenario, jobs, batch, seed, weights),
            2 => fly_batch::<2>(scenario, jobs, batch, seed, weights),
            3 | 4 => fly_batch::<4>(scenario, jobs, batch, seed, weights),
            _ => fly_batch::<LANES>(scenario, jobs, batch, seed, weights),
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

/// Flies the jobs `batch` (at most `L`, all of one case) in one batch of `L`
/// lanes, padded with copies of the last job.
fn fly_batch<const L: usize>(
    scenario: &Scenario,
    jobs: &[Job],
    batch: &[usize],
    seed: u64,
    weights: &CostWeights,
) -> Vec<(usize, CaseOutcome)> {
    let job = |l: usize| &jobs[batch[l.min(batch.len() - 1)]];
    let specs: [RolloutSpec<'_>; L] = std::array::from_fn(|l| {
        let j = job(l);
        RolloutSpec::new(scenario, j.case_index, j.gains, j.draw, seed)
    });
    let mut observers: [CaseObserver; L] =
        std::array::from_fn(|l| CaseObserver::new(specs[l].case, &specs[l].sim));
    let reports = run_batch(&specs, &mut observers);
    batch
        .iter()
        .enumerate()
        .map(|(l, &j)| {
            let outcome = scored(
                jobs[j].case_index,
                jobs[j].draw,
                reports[l],
                &observers[l],
                weights,
            );
            (j, outcome)
        })
        .collect()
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
