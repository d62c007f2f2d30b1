//! Throughput of the hot path, measured the same way by `cargo bench` and
//! `quadtune bench`: one rollout (the fast step beside the straightforward
//! one, and batched), batches across threads (parallel efficiency), one
//! candidate of a Monte Carlo suite, a whole tuning run, and peak memory
//! against rollout length. Each timing is the fastest of a few repetitions,
//! which is the least disturbed by whatever else the machine does.

use std::time::{Duration, Instant};

use quadtune_sim::{
    Axis, Draw, Fast, Gains, NoCutoff, RolloutSpec, Scenario, Stepper, Straightforward,
    run_batch_observed, run_batch_with,
};
use rayon::ThreadPoolBuilder;
use serde::Serialize;

use crate::evaluate::{CaseLanes, CaseObserver, Job, LANES, evaluate_jobs};
use crate::metrics::cost::CostWeights;

/// Single-rollout timings of one case, all in one run so they compare.
#[derive(Debug, Clone, Serialize)]
pub struct RolloutBench {
    /// The case flown.
    pub case: String,
    /// Control samples per rollout.
    pub steps: usize,
    /// Seconds per rollout, straightforward step (libm at every RK4 stage).
    pub straightforward_s: f64,
    /// Seconds per rollout, fast step, one rollout at a time.
    pub fast_s: f64,
    /// Seconds per rollout, fast step, [`LANES`] rollouts in lock-step.
    pub batched_s: f64,
    /// `straightforward_s / fast_s`.
    pub speedup: f64,
    /// `straightforward_s / batched_s`.
    pub batched_speedup: f64,
    /// Nanoseconds per control step (controller, mixer, motors, RK4 and
    /// metrics), batched.
    pub ns_per_step: f64,
    /// Plant steps per second on one core, batched.
    pub steps_per_s_per_core: f64,
}

/// Times case `case_index` of `scenario` flown by `gains`: `reps` blocks of
/// `n` rollouts of each kind, interleaved, the fastest block of each kind.
pub fn rollout(
    scenario: &Scenario,
    case_index: usize,
    gains: &Gains,
    n: usize,
    reps: usize,
) -> RolloutBench {
    let spec = RolloutSpec::new(scenario, case_index, gains, Draw::Nominal, 0);
    let mut best = [f64::INFINITY; 3];
    for _ in 0..reps.max(1) {
        best[0] = best[0].min(per_rollout(n, || fly::<Straightforward, 1>(&spec)));
        best[1] = best[1].min(per_rollout(n, || fly::<Fast, 1>(&spec)));
        best[2] = best[2]
            .min(per_rollout(n.div_ceil(LANES), || fly_scored::<LANES>(&spec)) / LANES as f64);
    }
    let steps = spec.sim.periods(spec.case.duration_s) + 1;
    RolloutBench {
        case: spec.case.name.clone(),
        steps,
        straightforward_s: best[0],
        fast_s: best[1],
        batched_s: best[2],
        speedup: best[0] / best[1],
        batched_speedup: best[0] / best[2],
        ns_per_step: best[2] * 1e9 / steps as f64,
        steps_per_s_per_core: steps as f64 / best[2],
    }
}

/// Flies `L` copies of `spec` in one batch stepped by `S`, scored by the
/// metric observer; returns the samples flown, so that the work is used.
pub fn fly<S: Stepper, const L: usize>(spec: &RolloutSpec<'_>) -> usize {
    let mut observers: [CaseObserver; L] =
        std::array::from_fn(|_| CaseObserver::new(spec.case, &spec.sim));
    let reports = run_batch_with::<S, L, _>(&[*spec; L], &mut observers);
    reports.iter().map(|r| r.samples).sum()
}

/// Flies `L` copies of `spec` in one batch as the tuner does (the fast
/// step, the metrics read straight from the lanes); returns the samples.
pub fn fly_scored<const L: usize>(spec: &RolloutSpec<'_>) -> usize {
    let mut observer = CaseLanes::<L>::new(spec.case, &spec.sim);
    let reports = run_batch_observed(&[*spec; L], &mut observer, &mut NoCutoff);
    reports.iter().map(|r| r.samples).sum()
}

/// Mean seconds per call of `f` over `n` calls.
fn per_rollout(n: usize, mut f: impl FnMut() -> usize) -> f64 {
    let n = n.max(1);
    let start = Instant::now();
    let mut work = 0;
    for _ in 0..n {
        work += f();
    }
    std::hint::black_box(work);
    start.elapsed().as_secs_f64() / n as f64
}

/// What spec 7's flight stack costs a plant step, measured in one run:
/// the same case and cascade flown batched with the gyro's noise, its
/// Butterworth, the yaw torque low-pass and a delay of two periods on, and
/// with them off.
#[derive(Debug, Clone, Serialize)]
pub struct FlightStackBench {
    /// The case flown.
    pub case: String,
    /// Nanoseconds per control step without the flight stack, batched.
    pub off_ns_per_step: f64,
    /// With gyro noise, filters and delay on.
    pub on_ns_per_step: f64,
    /// `on / off`.
    pub ratio: f64,
}

/// Times case `case_index` of `scenario` under its seed cascade, with the
/// flight stack off (as the scenario has it, its noise and filters and
/// delay removed) and on (PX4's x500 figures: 0.003 rad/s/sqrt(Hz), 40 Hz
/// gyro cutoff, 2 Hz yaw torque cutoff, two periods of delay).
pub fn flight_stack(
    scenario: &Scenario,
    case_index: usize,
    n: usize,
    reps: usize,
) -> FlightStackBench {
    let mut off = scenario.clone();
    off.sensors = Default::default();
    off.controller.delay_s = 0.0;
    off.controller.gyro_cutoff_hz = 0.0;
    off.controller.yaw_torque_cutoff_hz = 0.0;
    let mut on = off.clone();
    on.sensors.gyro_noise_rad_s_sqrt_hz = 0.003;
    on.controller.gyro_cutoff_hz = 40f64.min(0.2 * scenario.simulation.control_hz);
    on.controller.yaw_torque_cutoff_hz = 2.0;
    on.controller.delay_s = 2.0 * scenario.simulation.control_period_s();
    let gains = scenario.seed_gains_of(quadtune_sim::Structure::Cascade);
    let off_spec = RolloutSpec::new(&off, case_index, gains, Draw::Nominal, 0);
    let on_spec = RolloutSpec::new(&on, case_index, gains, Draw::Nominal, 0);
    let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
    let blocks = n.div_ceil(LANES);
    for _ in 0..reps.max(1) {
        a = a.min(per_rollout(blocks, || fly_scored::<LANES>(&off_spec)) / LANES as f64);
        b = b.min(per_rollout(blocks, || fly_scored::<LANES>(&on_spec)) / LANES as f64);
    }
    let steps = scenario
        .simulation
        .periods(scenario.cases[case_index].duration_s) as f64;
    FlightStackBench {
        case: scenario.cases[case_index].name.clone(),
        off_ns_per_step: 1e9 * a / steps,
        on_ns_per_step: 1e9 * b / steps,
        ratio: b / a,
    }
}

/// `rollouts` jobs: the scenario's cases in turn, its seed gains, the
/// nominal plant.
pub fn cycling_jobs(scenario: &Scenario, rollouts: usize) -> Vec<Job> {
    (0..rollouts)
        .map(|k| Job {
            case_index: k % scenario.cases.len(),
            gains: scenario.gains.into(),
            draw: Draw::Nominal,
        })
        .collect()
}

/// The jobs of one candidate (the seed gains) on the whole suite: every case
/// on every Monte Carlo draw (the nominal plant if nothing is uncertain),
/// and the draws' seed.
pub fn suite_jobs(scenario: &Scenario) -> (Vec<Job>, u64) {
    let mc = &scenario.monte_carlo;
    let jobs = (0..scenario.cases.len())
        .flat_map(|case_index| {
            mc.draws().into_iter().map(move |draw| Job {
                case_index,
                gains: scenario.gains.into(),
                draw,
            })
        })
        .collect();
    (jobs, mc.seed)
}

/// A batch flown on one thread and on `threads`.
#[derive(Debug, Clone, Serialize)]
pub struct ParallelBench {
    /// Rollouts in the batch.
    pub rollouts: usize,
    /// Threads of the parallel run.
    pub threads: usize,
    /// Wall seconds on one thread.
    pub one_thread_s: f64,
    /// Wall seconds on `threads`.
    pub parallel_s: f64,
    /// `one_thread_s / parallel_s`.
    pub speedup: f64,
    /// `speedup / threads`.
    pub efficiency: f64,
    /// Rollouts per second on `threads`.
    pub rollouts_per_s: f64,
}

/// Flies `rollouts` jobs (the scenario's cases in turn, its seed gains, the
/// nominal plant) through [`evaluate_jobs`] on one thread and on `threads`.
pub fn parallel(
    scenario: &Scenario,
    rollouts: usize,
    threads: usize,
    reps: usize,
) -> ParallelBench {
    let jobs: Vec<Job> = (0..rollouts)
        .map(|k| Job {
            case_index: k % scenario.cases.len(),
            gains: scenario.gains.into(),
            draw: Draw::Nominal,
        })
        .collect();
    let weights = CostWeights::default();
    let pool = |t: usize| {
        ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("a thread pool")
    };
    let (single, many) = (pool(1), pool(threads));
    let time_on = |pool: &rayon::ThreadPool| {
        let start = Instant::now();
        std::hint::black_box(pool.install(|| evaluate_jobs(scenario, &jobs, 0, &weights)));
        start.elapsed().as_secs_f64()
    };
    // One untimed run each (the threads start and touch their stacks), then
    // the two alternate, so that a drift of the machine's speed hits both.
    time_on(&single);
    time_on(&many);
    let (mut one, mut par) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps.max(1) {
        one = one.min(time_on(&single));
        par = par.min(time_on(&many));
    }
    ParallelBench {
        rollouts,
        threads,
        one_thread_s: one,
        parallel_s: par,
        speedup: one / par,
        efficiency: one / par / threads as f64,
        rollouts_per_s: rollouts as f64 / par,
    }
}

/// One candidate scored on a whole suite: every case on every draw.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateBench {
    /// Rollouts per candidate (cases x draws).
    pub rollouts: usize,
    /// Wall seconds per candidate, on the global pool.
    pub seconds: f64,
    /// Rollouts per second.
    pub rollouts_per_s: f64,
}

/// Scores the scenario's seed gains on all cases x all its Monte Carlo
/// samples (the nominal plant if it has none).
pub fn candidate(scenario: &Scenario, reps: usize) -> CandidateBench {
    let (jobs, seed) = suite_jobs(scenario);
    let weights = CostWeights::default();
    let seconds = (0..reps.max(1))
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(evaluate_jobs(scenario, &jobs, seed, &weights));
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    CandidateBench {
        rollouts: jobs.len(),
        seconds,
        rollouts_per_s: jobs.len() as f64 / seconds,
    }
}

/// Peak resident memory of one rollout of each length, metrics only.
#[derive(Debug, Clone, Serialize)]
pub struct MemoryBench {
    /// The short rollout's duration [s].
    pub short_s: f64,
    /// Peak resident set while it flew [KiB].
    pub short_peak_kib: u64,
    /// The long rollout's duration [s].
    pub long_s: f64,
    /// Peak resident set while it flew [KiB].
    pub long_peak_kib: u64,
}

/// Flies case `case_index` for its own duration and for `long_s`, resetting
/// the kernel's peak-RSS mark before each (Linux: /proc/self/clear_refs);
/// `None` where /proc does not offer that.
pub fn memory(scenario: &Scenario, case_index: usize, long_s: f64) -> Option<MemoryBench> {
    let mut long = scenario.clone();
    long.cases[case_index].duration_s = long_s;
    let peak = |s: &Scenario| -> Option<u64> {
        std::fs::write("/proc/self/clear_refs", "5").ok()?;
        let spec = RolloutSpec::new(s, case_index, s.gains, Draw::Nominal, 0);
        let mut observer = CaseObserver::new(spec.case, &spec.sim);
        std::hint::black_box(quadtune_sim::run(&spec, &mut observer));
        peak_rss_kib()
    };
    Some(MemoryBench {
        short_s: scenario.cases[case_index].duration_s,
        short_peak_kib: peak(scenario)?,
        long_s,
        long_peak_kib: peak(&long)?,
    })
}

/// The process's peak resident set since the last reset [KiB] (Linux).
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// How long a closure took, with its result.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, Duration) {
    let start = Instant::now();
    let out = f();
    (out, start.elapsed())
}

/// The instruction set a batch of [`LANES`] runs in on this CPU.
pub fn instruction_set() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86-64 + AVX-512F";
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return "x86-64 + AVX2";
        }
    }
    std::env::consts::ARCH
}

/// The whole default tuning run.
#[derive(Debug, Clone, Serialize)]
pub struct OptimizeBench {
    /// The search's method.
    pub method: &'static str,
    /// Its rollout budget.
    pub budget: usize,
    /// Rollouts it flew.
    pub rollouts: usize,
    /// Wall seconds.
    pub seconds: f64,
    /// Rollouts per second.
    pub rollouts_per_s: f64,
    /// The sum of the tuned axes' costs (penalties left out).
    pub cost: f64,
    /// Each axis's time to quality.
    pub axes: Vec<AxisQuality>,
}

/// When an axis's search was as good as it would get: from `seconds` on,
/// the best objective its search reported stayed within 1 % of the one it
/// ended with (a stage on another objective, more draws or the joint pass,
/// starts a new best, so this is in the last stage whose value rose).
#[derive(Debug, Clone, Serialize)]
pub struct AxisQuality {
    /// The axis.
    pub axis: Axis,
    /// Wall seconds from the start of the run.
    pub seconds: f64,
    /// Rollouts the stage it was then in had asked for (each stage of a
    /// search, on its own objective, counts from its start).
    pub rollouts: usize,
    /// The objective it ended with.
    pub objective: f64,
}

/// Every progress report of a run, with its time.
struct Timeline {
    start: std::time::Instant,
    reports: std::sync::Mutex<Vec<(Axis, f64, usize, f64)>>,
}

impl crate::search::Progress for Timeline {
    fn update(&self, axis: Axis, rollouts: usize, best: f64) {
        let t = self.start.elapsed().as_secs_f64();
        let mut r = self.reports.lock().unwrap_or_else(|e| e.into_inner());
        r.push((axis, t, rollouts, best));
    }
}

impl Timeline {
    /// Each axis's time to quality (within `tolerance` of its last best).
    fn quality(&self, tolerance: f64) -> Vec<AxisQuality> {
        let r = self.reports.lock().unwrap_or_else(|e| e.into_inner());
        Axis::ALL
            .into_iter()
            .filter_map(|axis| {
                let mine: Vec<_> = r.iter().filter(|x| x.0 == axis).collect();
                let last = mine.last()?.3;
                let within = |b: f64| b <= last + tolerance * last.abs();
                let from = mine.iter().rposition(|x| !within(x.3)).map_or(0, |i| i + 1);
                let at = mine.get(from).unwrap_or(mine.last()?);
                Some(AxisQuality {
                    axis,
                    seconds: at.1,
                    rollouts: at.2,
                    objective: last,
                })
            })
            .collect()
    }
}

/// Times `optimize --axis all --method METHOD` with every other default on
/// `scenario`.
pub fn optimize(
    scenario: &Scenario,
    source: &str,
    settings: crate::objective::TuningSettings,
    method: crate::search::Method,
) -> crate::Result<OptimizeBench> {
    let mut request = crate::request::TuningRequest::defaults(
        std::sync::Arc::new(scenario.clone()),
        source,
        settings,
    );
    request.plan.search = crate::request::Search::of(method, Default::default());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let timeline = std::sync::Arc::new(Timeline {
        start: std::time::Instant::now(),
        reports: std::sync::Mutex::new(Vec::new()),
    });
    let (outcome, took) = timed(|| crate::tuning::run(&request, timeline.clone(), stop));
    let outcome = outcome?;
    let rollouts: usize = outcome.tunings.iter().map(|t| t.rollouts).sum();
    let seconds = took.as_secs_f64();
    Ok(OptimizeBench {
        method: method.name(),
        budget: outcome.budget,
        rollouts,
        seconds,
        rollouts_per_s: rollouts as f64 / seconds,
        cost: outcome.scores.iter().map(|s| s.cost).sum(),
        axes: timeline.quality(0.01),
    })
}

/// Every figure of `quadtune bench` (`quadtune.bench/1`).
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// `quadtune.bench/1`.
    pub schema: &'static str,
    /// The scenario's name.
    pub scenario: String,
    /// What the batch code was compiled for ([`instruction_set`]).
    pub instruction_set: &'static str,
    /// Threads of the parallel figures.
    pub threads: usize,
    /// One rollout.
    pub rollout: RolloutBench,
    /// A plant step with the flight stack's noise, filters and delay on
    /// and off.
    pub flight_stack: FlightStackBench,
    /// Batches on one thread and on all.
    pub parallel: Vec<ParallelBench>,
    /// One candidate on every case and draw.
    pub candidate: CandidateBench,
    /// Peak memory (None where /proc cannot tell).
    pub memory: Option<MemoryBench>,
    /// The whole default run, then the same with the previous default
    /// search (`pso+nm`), in one run so that their times compare (None
    /// when skipped).
    pub optimize: Option<Vec<OptimizeBench>>,
}
