//! The fast rollout against the straightforward one. The fast step (two-pass
//! RK4, polynomial sines and cosines, lanes flown in lock-step, code compiled
//! for AVX2 or AVX-512) must fly the trajectories of the straightforward step
//! (one-pass RK4 over the whole derivative, libm at every stage) to 1e-9,
//! and a lane of a batch must be bit for bit the rollout flown alone.

use std::path::Path;

use quadtune_sim::ROBUST_SCENARIO_JSON;
use quadtune_sim::testing::run_batch_portable;
use quadtune_sim::*;

fn robust_scenario() -> Scenario {
    Scenario::from_json(ROBUST_SCENARIO_JSON, Path::new("scenarios/robust.json")).unwrap()
}

/// Gains that saturate the mixer on a roll or pitch step (the clamping and
/// anti-windup paths), far from the seed gains.
fn aggressive() -> Gains {
    let mut g = Gains::PAPER;
    g.roll = PidGains::new(6.0, 2.0, 0.8);
    g.pitch = PidGains::new(4.0, 0.5, 1.5);
    g.altitude = PidGains::new(20.0, 8.0, 9.0);
    g
}

fn trajectory<S: Stepper>(spec: &RolloutSpec<'_>) -> (RolloutReport, Trajectory) {
    let mut tr = Trajectory::default();
    let [report] = run_batch_with::<S, 1, _>(&[*spec], &mut [&mut tr]);
    (report, tr)
}

/// Largest |fast - straightforward| over every state of every sample,
/// relative to max(1, |value|) (rotor speeds are ~1e3 rad/s).
fn deviation(a: &Trajectory, b: &Trajectory) -> f64 {
    assert_eq!(a.rows.len(), b.rows.len());
    let mut worst: f64 = 0.0;
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        for (x, y) in ra.state.iter().zip(&rb.state) {
            worst = worst.max((x - y).abs() / y.abs().max(1.0));
        }
        for (x, y) in ra.loop_output.iter().zip(&rb.loop_output) {
            worst = worst.max((x - y).abs() / y.abs().max(1.0));
        }
    }
    worst
}

#[test]
fn fast_trajectories_match_the_straightforward_ones_to_1e_9() {
    let paper = paper_scenario();
    let robust = robust_scenario();
    let mut worst: f64 = 0.0;
    let mut saturated = 0;
    for (scenario, draws) in [
        (&paper, vec![Draw::Nominal]),
        // Noise, gusts and perturbed plants.
        (&robust, vec![Draw::Sample(0), Draw::Sample(7)]),
    ] {
        for gains in [scenario.gains, aggressive()] {
            for case in 0..scenario.cases.len() {
                for &draw in &draws {
                    let spec = RolloutSpec::new(scenario, case, gains, draw, 1);
                    let (rs, ts) = trajectory::<Straightforward>(&spec);
                    let (rf, tf) = trajectory::<Fast>(&spec);
                    assert_eq!(rf.status, rs.status, "{}", spec.case.name);
                    assert_eq!(rf.saturated_samples, rs.saturated_samples);
                    saturated += rf.saturated_samples;
                    worst = worst.max(deviation(&tf, &ts));
                }
            }
        }
    }
    assert!(
        saturated > 100,
        "the mixer saturates somewhere ({saturated} samples)"
    );
    assert!(worst <= 1e-9, "worst relative deviation {worst:e}");
    // The two differ only in the sines and cosines (a few ulp): far below 1e-9.
    assert!(worst > 0.0, "the fast step is really taken");
    println!("worst relative deviation {worst:e}");
}

#[test]
fn a_lane_of_a_batch_is_the_rollout_flown_alone() {
    let robust = robust_scenario();
    let case = 0;
    // Eight lanes: different gains, draws and noise; lane 5 diverges.
    let mut unstable = robust.gains;
    unstable.roll = PidGains::new(40.0, 0.0, 0.0);
    let gains: [Gains; 8] = std::array::from_fn(|l| match l {
        5 => unstable,
        l if l % 2 == 0 => robust.gains,
        _ => aggressive(),
    });
    let specs: [RolloutSpec<'_>; 8] =
        std::array::from_fn(|l| RolloutSpec::new(&robust, case, gains[l], Draw::Sample(l), 3));
    let mut batch: [Trajectory; 8] = Default::default();
    let reports = run_batch(&specs, &mut batch);
    let mut portable: [Trajectory; 8] = Default::default();
    let portable_reports = run_batch_portable::<Fast, 8, _>(&specs, &mut portable);
    assert!(matches!(reports[5].status, RolloutStatus::Diverged { .. }));
    for l in 0..8 {
        let (alone_report, alone) = trajectory::<Fast>(&specs[l]);
        assert_eq!(reports[l], alone_report, "lane {l}");
        assert_eq!(
            portable_reports[l], alone_report,
            "lane {l}, portable build"
        );
        for (tr, what) in [(&batch[l], "batch"), (&portable[l], "portable batch")] {
            assert_eq!(tr.rows.len(), alone.rows.len());
            for (a, b) in tr.rows.iter().zip(&alone.rows) {
                let bits = |r: &TrajectoryRow| -> Vec<u64> {
                    r.state
                        .iter()
                        .chain(&r.loop_output)
                        .chain(&r.commanded)
                        .map(|v| v.to_bits())
                        .collect()
                };
                assert_eq!(bits(a), bits(b), "lane {l}, {what}, t = {}", a.t);
            }
        }
    }
}

#[test]
fn the_dispatched_single_rollout_matches_the_portable_build() {
    let paper = paper_scenario();
    for case in 0..paper.cases.len() {
        let spec = RolloutSpec::new(&paper, case, aggressive(), Draw::Nominal, 0);
        let (r1, t1) = trajectory::<Fast>(&spec);
        let mut t2 = Trajectory::default();
        let [r2] = run_batch_portable::<Fast, 1, _>(&[spec], &mut [&mut t2]);
        assert_eq!(r1, r2);
        assert!(t1.rows.iter().zip(&t2.rows).all(|(a, b)| a == b));
    }
}

#[test]
fn lanes_whose_gusts_come_at_different_times_fly_as_they_would_alone() {
    // The flight suite's roll gust on eight draws: each moves the offset by
    // its own shift, so the batch's loads differ lane by lane.
    let flight = flight_scenario();
    let case = flight
        .cases
        .iter()
        .position(|c| c.name == "roll-gust")
        .unwrap();
    let specs: [RolloutSpec<'_>; 8] = std::array::from_fn(|l| {
        let draw = if l == 0 {
            Draw::Nominal
        } else {
            Draw::Sample(l - 1)
        };
        RolloutSpec::new(&flight, case, aggressive(), draw, flight.monte_carlo.seed)
    });
    let shifts: Vec<f64> = specs.iter().map(|s| s.disturbance_shift_s).collect();
    assert!(shifts[1..].iter().all(|&s| s != shifts[0]), "{shifts:?}");
    let mut batch: [Trajectory; 8] = Default::default();
    let reports = run_batch(&specs, &mut batch);
    let mut portable: [Trajectory; 8] = Default::default();
    let portable_reports = run_batch_portable::<Fast, 8, _>(&specs, &mut portable);
    for l in 0..8 {
        let (alone_report, alone) = trajectory::<Fast>(&specs[l]);
        assert_eq!(reports[l], alone_report, "lane {l}");
        assert_eq!(portable_reports[l], alone_report, "lane {l}, portable");
        assert!(batch[l].rows == alone.rows, "lane {l}");
        assert!(portable[l].rows == alone.rows, "lane {l}, portable");
        let (_, straight) = trajectory::<Straightforward>(&specs[l]);
        assert!(deviation(&alone, &straight) < 1e-9, "lane {l}");
    }
}

/// A strided trajectory keeps sample 0, every n-th after it and the last,
/// each exactly the row the full trajectory has there (a picture of a long
/// case in bounded memory, issue 28).
#[test]
fn a_strided_trajectory_keeps_every_nth_sample_and_the_last() {
    let s = paper_scenario();
    let spec = RolloutSpec::new(&s, 0, s.gains, Draw::Nominal, 1);
    let samples = s.simulation.periods(s.cases[0].duration_s) + 1;
    let mut full = Trajectory::default();
    full.reset(samples);
    run(&spec, &mut full);
    assert_eq!(full.rows.len(), samples);
    let stride = Trajectory::stride_for(samples, 1000);
    assert_eq!(stride, samples.div_ceil(1000));
    let mut kept = Trajectory::every(stride);
    for _ in 0..2 {
        // Reused: the second flight keeps the same rows.
        kept.reset(samples);
        run(&spec, &mut kept);
        let expected: Vec<usize> = (0..samples)
            .filter(|k| k % stride == 0 || *k == samples - 1)
            .collect();
        assert!(kept.rows.len() <= 1001, "{}", kept.rows.len());
        assert_eq!(kept.rows.len(), expected.len());
        for (row, &k) in kept.rows.iter().zip(&expected) {
            assert_eq!(
                format!("{row:?}"),
                format!("{:?}", full.rows[k]),
                "sample {k}"
            );
        }
    }
    assert_eq!(Trajectory::stride_for(samples, samples), 1);
    assert_eq!(Trajectory::stride_for(samples, 0), samples);
}
