use quadtune_sim::{Draw, Fast, RolloutSpec, flight_scenario, run_batch_with};
use std::time::Instant;

fn main() {
    let s = flight_scenario();
    let spec = RolloutSpec::new(&s, 0, s.gains, Draw::Nominal, 0);
    for round in 0..3 {
        let t = Instant::now();
        let mut n = 0;
        for _ in 0..40 {
            let mut obs = quadtune_tune::evaluate::CaseLanes::<8>::new(spec.case, &spec.sim);
            let r =
                quadtune_sim::run_batch_observed(&[spec; 8], &mut obs, &mut quadtune_sim::NoCutoff);
            n += r[0].samples;
        }
        let a = t.elapsed().as_secs_f64() / (n as f64 * 8.0) * 1e9;
        let t = Instant::now();
        let mut n = 0;
        for _ in 0..40 {
            let mut obs: [(); 8] = [(); 8];
            let r = run_batch_with::<Fast, 8, _>(&[spec; 8], &mut obs);
            n += r[0].samples;
        }
        let b = t.elapsed().as_secs_f64() / (n as f64 * 8.0) * 1e9;
        let t = Instant::now();
        let mut n = 0;
        for _ in 0..40 {
            let mut obs: [(); 16] = [(); 16];
            let r = run_batch_with::<Fast, 16, _>(&[spec; 16], &mut obs);
            n += r[0].samples;
        }
        let c = t.elapsed().as_secs_f64() / (n as f64 * 16.0) * 1e9;
        let t = Instant::now();
        let mut n = 0;
        for _ in 0..80 {
            let mut obs: [(); 4] = [(); 4];
            let r = run_batch_with::<Fast, 4, _>(&[spec; 4], &mut obs);
            n += r[0].samples;
        }
        let d = t.elapsed().as_secs_f64() / (n as f64 * 4.0) * 1e9;
        println!(
            "round {round}: 8 lanes metrics {a:.1} ns/step, no observer {b:.1}, 16 lanes no observer {c:.1}, 4 lanes {d:.1}"
        );
    }
}
