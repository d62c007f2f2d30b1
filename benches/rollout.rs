//! Criterion benchmarks of the hot path (`cargo bench`; `cargo bench --
//! rollout` for one group): one 10 s paper rollout at 1 kHz, straightforward
//! beside fast, alone and batched; 1,024 rollouts on one thread and on all;
//! one candidate of the robust suite (all cases x all 32 draws); and a whole
//! `optimize --axis all --method pso+nm` at its default budget on the paper
//! suite. `quadtune bench` prints the same figures for any scenario.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use quadtune_sim::ROBUST_SCENARIO_JSON;
use quadtune_sim::{Draw, Fast, RolloutSpec, Scenario, Straightforward, paper_scenario};
use quadtune_tune::bench;
use quadtune_tune::evaluate::{LANES, evaluate_jobs};
use quadtune_tune::metrics::cost::CostWeights;
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::TuningRequest;
use quadtune_tune::search::Silent;
use quadtune_tune::tuning;

fn rollout(c: &mut Criterion) {
    let scenario = paper_scenario();
    let spec = RolloutSpec::new(&scenario, 0, scenario.gains, Draw::Nominal, 0);
    let steps = spec.sim.periods(spec.case.duration_s) as u64 + 1;
    let mut g = c.benchmark_group("rollout");
    g.throughput(Throughput::Elements(steps));
    g.bench_function("straightforward", |b| {
        b.iter(|| bench::fly::<Straightforward, 1>(&spec))
    });
    g.bench_function("fast", |b| b.iter(|| bench::fly::<Fast, 1>(&spec)));
    // Throughput counts the steps of all lanes.
    g.throughput(Throughput::Elements(steps * LANES as u64));
    g.bench_function("fast_batched", |b| {
        b.iter(|| bench::fly::<Fast, LANES>(&spec))
    });
    g.finish();
}

fn parallel(c: &mut Criterion) {
    let scenario = paper_scenario();
    let jobs = bench::cycling_jobs(&scenario, 1024);
    let weights = CostWeights::default();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut g = c.benchmark_group("batch_1024");
    g.sample_size(10);
    g.throughput(Throughput::Elements(jobs.len() as u64));
    for threads in [1, cores] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        g.bench_function(format!("threads_{threads}"), |b| {
            b.iter(|| pool.install(|| evaluate_jobs(&scenario, &jobs, 0, &weights)))
        });
    }
    g.finish();
}

fn robust_candidate(c: &mut Criterion) {
    let robust =
        Scenario::from_json(ROBUST_SCENARIO_JSON, Path::new("scenarios/robust.json")).unwrap();
    let (jobs, seed) = bench::suite_jobs(&robust);
    let weights = CostWeights::default();
    let mut g = c.benchmark_group("robust_candidate");
    g.sample_size(10);
    g.throughput(Throughput::Elements(jobs.len() as u64));
    g.bench_function("all_cases_all_draws", |b| {
        b.iter(|| evaluate_jobs(&robust, &jobs, seed, &weights))
    });
    g.finish();
}

fn optimize(c: &mut Criterion) {
    let scenario = paper_scenario();
    let settings = TuningSettings::of(&scenario, Path::new("scenarios/paper.json")).unwrap();
    let request = TuningRequest::defaults(Arc::new(scenario), "built-in paper suite", settings);
    let mut g = c.benchmark_group("optimize");
    g.sample_size(10);
    g.measurement_time(std::time::Duration::from_secs(200));
    g.throughput(Throughput::Elements(request.budget() as u64));
    g.bench_function("paper_all_axes_pso_nm", |b| {
        b.iter_batched(
            || Arc::new(AtomicBool::new(false)),
            |stop| tuning::run(&request, Arc::new(Silent), stop).expect("tunes"),
            BatchSize::PerIteration,
        )
    });
    g.finish();
}

criterion_group!(benches, rollout, parallel, robust_candidate, optimize);
criterion_main!(benches);
