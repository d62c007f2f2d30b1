//! Criterion benchmark of identification (`cargo bench --bench identify`):
//! a 34 s log at 400 Hz (the x500 hovering 2 s, flying 10 s of doublets on
//! each of roll, pitch and yaw, and hovering 2 s), from its bytes to the
//! plant file, every axis with its windows, fit, held-out fit, replay and
//! frequency response. Spec 8 asks for under 2 s for a 30 s log; this one
//! took 96 ms on the 2-core host, and `quadtune identify` on it 0.24 s
//! with the file read and the three pictures written.

use criterion::{Criterion, criterion_group, criterion_main};
use quadtune_identify::{Settings, flight_log, identify};
use quadtune_sim::{Axis, x500_scenario};

fn identification(c: &mut Criterion) {
    let log = flight_log::sysid_log(
        &x500_scenario(),
        &[Axis::Roll, Axis::Pitch, Axis::Yaw],
        10.0,
    )
    .expect("the x500 flies its doublets");
    let mut g = c.benchmark_group("identify");
    g.sample_size(10);
    g.bench_function("x500 34 s at 400 Hz", |b| {
        b.iter(|| identify(std::hint::black_box(&log), "x500.ulg", &Settings::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, identification);
criterion_main!(benches);
