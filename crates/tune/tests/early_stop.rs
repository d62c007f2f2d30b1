//! The tuner's fast path changes no result: a rollout's cost floor never
//! exceeds the cost it ends with, whatever the gains (stable, ringing,
//! saturating, diverging); a search whose hopeless candidates are cut short
//! takes the very course, and finds the very gains, of one that flies every
//! rollout whole; and a lane of the tuner's batches scores as the rollout
//! flown alone.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use argmin::core::{CostFunction, Error};
use proptest::prelude::*;
use quadtune_sim::{
    Axis, ControlGains, Draw, Observer, PidGains, RolloutSpec, Sample, Scenario, flight_scenario,
    paper_scenario, run,
};
use quadtune_tune::evaluate::{CaseObserver, Response};
use quadtune_tune::metrics::RegulationMetrics;
use quadtune_tune::metrics::cost::{CostWeights, regulation_cost, step_cost};
use quadtune_tune::objective::{AxisObjective, SearchSpace, TuningSettings};
use quadtune_tune::search::{Method, SearchProblem, SearchSettings, Silent, minimise};
use quadtune_tune::suite::Suite;

/// A case observer that notes its cost floor after every sample.
struct Floors {
    inner: CaseObserver,
    axis: Axis,
    floors: Vec<f64>,
}

impl Observer for Floors {
    fn observe(&mut self, s: &Sample<'_>) {
        self.inner.observe(s);
        let floor = self
            .inner
            .cost_floor(self.axis, &CostWeights::default(), 0.0, |_| 0.0);
        self.floors.push(floor);
    }
}

/// Flies every case of `scenario` that measures `axis` with `gains` on `axis`
/// and checks each sample's floor against the final cost.
fn floors_hold(scenario: &Scenario, axis: Axis, gains: PidGains) -> Result<(), TestCaseError> {
    let mut all = scenario.gains;
    *all.axis_mut(axis) = gains;
    for (i, case) in scenario.cases.iter().enumerate() {
        let spec = RolloutSpec::new(scenario, i, all, Draw::Sample(1), 3);
        let mut observer = Floors {
            inner: CaseObserver::new(case, &spec.sim),
            axis,
            floors: Vec::new(),
        };
        let report = run(&spec, &mut observer);
        let weights = CostWeights::default();
        let Some((_, metrics)) = observer
            .inner
            .finish(report.status)
            .find(|(a, _)| *a == axis)
        else {
            continue;
        };
        let cost = match observer.inner.response() {
            Response::Step => step_cost(&metrics, &weights),
            Response::Regulation => regulation_cost(&RegulationMetrics::of(&metrics), &weights),
        };
        for (k, floor) in observer.floors.iter().enumerate() {
            prop_assert!(
                *floor <= cost,
                "{} sample {k}: floor {floor} above the cost {cost} ({:?})",
                case.name,
                report.status
            );
        }
    }
    Ok(())
}

fn short(mut s: Scenario) -> Scenario {
    for case in &mut s.cases {
        case.duration_s = case.duration_s.min(3.0);
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Gains over six decades each: most ring, saturate or diverge.
    #[test]
    fn a_cost_floor_never_exceeds_the_cost(
        axis in 0usize..4,
        kp in -3.0f64..3.0,
        ki in -4.0f64..2.0,
        kd in -3.0f64..3.0,
        b in 0.0f64..1.0,
    ) {
        let axis = Axis::ALL[axis];
        let gains = PidGains { kp: 10f64.powf(kp), ki: 10f64.powf(ki), kd: 10f64.powf(kd), b, ..PidGains::new(1.0, 0.0, 0.0) };
        floors_hold(&short(flight_scenario()), axis, gains)?;
        floors_hold(&short(paper_scenario()), axis, gains)?;
    }
}

/// The floor is worth having: a ringing loop's floor passes its cost's half
/// well before the end (here the paper's roll loop on the flight suite, Ms
/// 3.5).
#[test]
fn a_poor_loops_floor_rises_toward_its_cost() {
    let s = flight_scenario();
    let case = s.cases.iter().position(|c| c.regulation.is_none()).unwrap();
    let spec = RolloutSpec::new(&s, case, s.gains, Draw::Nominal, 0);
    let mut observer = Floors {
        inner: CaseObserver::new(spec.case, &spec.sim),
        axis: s.cases[case].steps[0].axis,
        floors: Vec::new(),
    };
    let report = run(&spec, &mut observer);
    let (_, metrics) = observer.inner.finish(report.status).next().unwrap();
    let cost = step_cost(&metrics, &CostWeights::default());
    let half = observer.floors.iter().position(|f| *f > 0.5 * cost);
    assert!(
        half.is_some_and(|k| k < observer.floors.len() * 3 / 4),
        "floor passes half of {cost} at {half:?} of {}",
        observer.floors.len()
    );
}

/// The tuner's objective with its caps ignored: every rollout flown whole.
struct Uncapped(AxisObjective);

impl CostFunction for Uncapped {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, u: &Vec<f64>) -> Result<f64, Error> {
        self.0.cost(u)
    }
    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<f64>, Error>
    where
        P: std::borrow::Borrow<Vec<f64>> + argmin::core::SyncAlias,
    {
        self.0.bulk_cost(params)
    }
}

impl SearchProblem for Uncapped {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn start(&self) -> Vec<f64> {
        self.0.start()
    }
    fn evaluations_per_candidate(&self) -> usize {
        self.0.evaluations_per_candidate()
    }
    fn evaluations(&self) -> Arc<AtomicUsize> {
        self.0.evaluations()
    }
}

fn objective(scenario: &Scenario, axis: Axis) -> AxisObjective {
    // The scenario's own settings: the flight suite's overshoot limit too.
    let settings = TuningSettings::of(scenario, std::path::Path::new("test")).unwrap();
    let suite = Suite::for_tuning(Arc::new(scenario.clone()), settings);
    let base = ControlGains::Pid(scenario.gains);
    let space = SearchSpace::new(*scenario.gains.axis(axis), &[], 2.0);
    suite.objective(axis, &base, space)
}

/// Swarms then Nelder-Mead on the flight suite's pitch loop (8 draws, a step
/// and a gust case): the same gains, log and ends with caps as without, and
/// the caps spared rollouts.
#[test]
fn cutting_hopeless_candidates_short_changes_nothing_a_search_finds() {
    let s = short(flight_scenario());
    let mut settings = SearchSettings::new(Method::SwarmThenNelderMead, 5, 1600);
    settings.swarms = 2;
    settings.nm_starts = 2;
    fn go<P: SearchProblem>(p: P, settings: &SearchSettings) -> (quadtune_tune::search::Found, P) {
        let stop = Arc::new(AtomicBool::new(false));
        minimise(p, Axis::Pitch, settings, Arc::new(Silent), stop).unwrap()
    }
    let (capped, o) = go(objective(&s, Axis::Pitch), &settings);
    let spared = o.spared.load(Ordering::Relaxed);
    let (whole, _) = go(Uncapped(objective(&s, Axis::Pitch)), &settings);
    assert_eq!(capped, whole);
    assert!(
        spared > capped.evaluations / 10,
        "{spared} of {} rollouts spared",
        capped.evaluations
    );
}

/// The tuner's batch observer ([`quadtune_tune::evaluate::CaseLanes`], 8
/// lanes, what `evaluate_jobs` flies) scores each lane bit for bit as the
/// rollout flown and scored alone, diverging and saturating lanes among
/// them.
#[test]
fn a_batched_lane_scores_as_the_rollout_flown_alone() {
    use quadtune_tune::evaluate::{Job, evaluate_case, evaluate_jobs};
    let s = short(flight_scenario());
    let weights = CostWeights::default();
    let mut jobs = Vec::new();
    for (case_index, case) in s.cases.iter().enumerate().step_by(3) {
        let axis = case
            .steps
            .first()
            .map_or_else(|| case.regulation.as_ref().unwrap().axis, |st| st.axis);
        for k in 0..11 {
            let mut g = s.gains;
            let scale = 10f64.powf(k as f64 / 3.0 - 1.5);
            g.axis_mut(axis).kp *= scale;
            g.axis_mut(axis).kd /= scale;
            jobs.push(Job {
                case_index,
                gains: ControlGains::Pid(g),
                draw: Draw::Sample(k % 8),
            });
        }
    }
    let batched = evaluate_jobs(&s, &jobs, 9, &weights);
    assert!(
        batched
            .iter()
            .any(|o| o.report.status != quadtune_sim::RolloutStatus::Completed)
    );
    for (job, outcome) in jobs.iter().zip(&batched) {
        let alone = evaluate_case(&s, job.case_index, job.gains, job.draw, 9, &weights, None);
        assert_eq!(*outcome, alone, "{job:?}");
    }
}

/// Gives up on candidate g at its `at[g]`-th check (`usize::MAX`: never).
struct CutAt {
    at: Vec<usize>,
    checks: Vec<AtomicUsize>,
}

impl quadtune_tune::evaluate::GiveUp for CutAt {
    fn axis(&self) -> Axis {
        Axis::Roll
    }
    fn per_saturated(&self) -> f64 {
        0.0
    }
    fn hopeless(&self, group: usize, _: Response, _: &[f64]) -> bool {
        self.checks[group].fetch_add(1, Ordering::Relaxed) >= self.at[group]
    }
}

/// A batch whose cut lanes leave half of it or less flying narrows to 4, 2
/// and 1 lanes: the lanes never cut score bit for bit as flown whole (some
/// of them diverge on the way), and each cut lane stops at its own check.
#[test]
fn a_narrowed_batchs_lanes_score_as_flown_whole() {
    use quadtune_sim::RolloutStatus;
    use quadtune_tune::evaluate::{Job, evaluate_jobs, evaluate_jobs_cut};
    let s = short(paper_scenario());
    let weights = CostWeights::default();
    let case_index = s
        .cases
        .iter()
        .position(|c| c.steps.iter().any(|st| st.axis == Axis::Roll))
        .unwrap();
    // Candidate g: roll's Kp scaled over three decades, one rollout each.
    let jobs: Vec<Job> = (0..16)
        .map(|g| {
            let mut gains = s.gains;
            gains.axis_mut(Axis::Roll).kp *= 10f64.powf(g as f64 / 5.0 - 1.5);
            Job {
                case_index,
                gains: ControlGains::Pid(gains),
                draw: Draw::Nominal,
            }
        })
        .collect();
    let never = usize::MAX;
    // The first batch of 8 goes to 4 lanes at its 4th check, 2 at its 7th,
    // 1 at its 12th; the second to 2 lanes at once, then 1.
    let at = vec![
        3, 3, 3, 3, 6, 6, 11, never, //
        0, 0, 0, 0, 0, 0, 20, never,
    ];
    let groups: Vec<usize> = (0..jobs.len()).collect();
    let give_up = CutAt {
        checks: at.iter().map(|_| AtomicUsize::new(0)).collect(),
        at: at.clone(),
    };
    let whole = evaluate_jobs(&s, &jobs, 3, &weights);
    let cut = evaluate_jobs_cut(&s, &jobs, &groups, &give_up, None, 3, &weights);
    // The tuner's cutoff checks as often as the trait's default.
    let every = <quadtune_sim::NoCutoff as quadtune_sim::Cutoff<(), 1>>::EVERY;
    let ts = 1.0 / s.simulation.control_hz;
    let mut diverged = 0;
    for (g, (whole, cut)) in whole.iter().zip(&cut).enumerate() {
        match (at[g], cut.report.status) {
            (a, RolloutStatus::CutShort { t_s }) if a != never => {
                assert_eq!(t_s, (a * every) as f64 * ts, "candidate {g}");
                assert_eq!(cut.report.samples, a * every + 1, "candidate {g}");
            }
            (a, RolloutStatus::CutShort { .. }) => panic!("candidate {g} cut at {a}"),
            // Diverged before its cut, or never cut: as flown whole.
            _ => {
                assert_eq!(cut, whole, "candidate {g}");
                diverged +=
                    usize::from(matches!(cut.report.status, RolloutStatus::Diverged { .. }));
            }
        }
    }
    assert!(diverged > 0, "a lane diverges on the way");
    assert_eq!(cut[7], whole[7]);
    assert_eq!(cut[15], whole[15]);
}

/// A value of a response: mostly near the step's range, sometimes huge or
/// not finite.
fn response_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        20 => -0.5f64..1.5,
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(1e300), Just(-1e300)],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// The batch's accumulators ([`quadtune_tune::metrics::lanes::StepLanes`])
    /// hold, lane by lane, bit for bit what a [`StepAccumulator`] fed that
    /// lane's samples alone holds: through the step's start, threshold and
    /// band crossings, non-finite samples, and lanes that stop flying.
    #[test]
    fn lanes_accumulate_as_each_alone(
        lanes in proptest::collection::vec(
            proptest::collection::vec((response_value(), -2.0f64..2.0, prop::bool::weighted(0.97)), 60),
            8,
        ),
        t0 in 0.0f64..0.02,
        regulation in any::<bool>(),
    ) {
        use quadtune_tune::metrics::lanes::StepLanes;
        use quadtune_tune::metrics::{StepAccumulator, StepSpec};
        let one = if regulation {
            StepAccumulator::regulation(t0, 0.2, 0.5)
        } else {
            StepAccumulator::new(StepSpec { t0, y0: 0.0, r: 1.0 })
        }
        .with_window_end(0.06);
        let mut batch = StepLanes::<8>::splat(&one);
        let mut alone: Vec<StepAccumulator> = vec![one; 8];
        let mut flying = [true; 8];
        // (y, u, still flying) of lane l at sample k.
        let at = |l: usize, k: usize| lanes[l][k];
        for k in 0..60 {
            let t = k as f64 * 1e-3;
            for (l, f) in flying.iter_mut().enumerate() {
                *f &= at(l, k).2;
            }
            let y = quadtune_sim::Lanes::from_fn(|l| at(l, k).0);
            let u = quadtune_sim::Lanes::from_fn(|l| at(l, k).1);
            batch.push(t, &y, &u, &flying);
            for l in (0..8).filter(|&l| flying[l]) {
                alone[l].push(t, y.0[l], u.0[l]);
            }
        }
        for (l, a) in alone.iter().enumerate() {
            prop_assert_eq!(format!("{:?}", batch.lane(l)), format!("{a:?}"), "lane {}", l);
        }
    }
}

/// A cancel reaches the rollouts, not only the iterations between them
/// (issue 28): with the objective's stop set, every candidate, capped or
/// not, is valued +inf, and each rollout ends at its batch's first check
/// (25 samples into a 10 s case) instead of at the case's end. Unset, the
/// stop changes no value.
#[test]
fn a_set_stop_ends_every_rollout_at_its_first_check() {
    use quadtune_sim::RolloutStatus;
    use quadtune_tune::evaluate::{Job, evaluate_jobs_until};
    let s = flight_scenario();
    let o = objective(&s, Axis::Pitch);
    let u = o.space.coordinates(&o.space.start);
    let free = o.evaluate_batch(&[&u]);
    assert!(free[0].is_finite(), "{free:?}");
    let flag = Arc::new(AtomicBool::new(false));
    let o = AxisObjective {
        stop: Some(flag.clone()),
        ..o
    };
    assert_eq!(o.evaluate_batch(&[&u]), free);
    flag.store(true, Ordering::Relaxed);
    assert!(o.evaluate_batch(&[&u, &u]).iter().all(|v| v.is_infinite()));
    assert!(o.evaluate_capped(&[&u], &[2.0 * free[0]])[0].is_infinite());
    let jobs: Vec<Job> = (0..s.cases.len())
        .flat_map(|case_index| {
            [Draw::Nominal, Draw::Sample(0), Draw::Sample(1)].map(|draw| Job {
                case_index,
                gains: ControlGains::Pid(s.gains),
                draw,
            })
        })
        .collect();
    let outcomes = evaluate_jobs_until(&s, &jobs, &flag, 3, &CostWeights::default());
    assert_eq!(outcomes.len(), jobs.len());
    for out in &outcomes {
        let RolloutStatus::CutShort { t_s } = out.report.status else {
            panic!("case {}: {:?}", out.case_index, out.report.status);
        };
        assert!(
            t_s <= 0.025 + 1e-12 && out.report.samples <= 26,
            "{t_s} {:?}",
            out.report
        );
    }
}
