//! The stability assessment against independent calculations: the closed-loop
//! eigenvalues against the roots of each axis's characteristic polynomial, the
//! margins against a brute-force frequency response of the spec's plant, and
//! the sampled verdict against the nonlinear simulation.

use nalgebra::Complex;
use quadtune_sim::ReferenceStep;
use quadtune_sim::{
    Axis, Draw, Gains, PidGains, RolloutSpec, Trajectory, idx, paper_scenario, run,
};
use quadtune_tune::analysis::assess::LoopModel;

type C = Complex<f64>;

/// Roots of the polynomial with real coefficients `c` (highest power first)
/// by Durand-Kerner (Weierstrass) iteration.
fn roots(c: &[f64]) -> Vec<C> {
    let n = c.len() - 1;
    let monic: Vec<f64> = c.iter().map(|x| x / c[0]).collect();
    let eval = |z: C| monic.iter().fold(C::new(0.0, 0.0), |acc, &k| acc * z + k);
    let radius = 1.0 + monic[1..].iter().fold(0.0f64, |m, k| m.max(k.abs()));
    let mut z: Vec<C> = (0..n)
        .map(|k| C::from_polar(radius, 0.4 + std::f64::consts::TAU * k as f64 / n as f64))
        .collect();
    for _ in 0..5000 {
        let mut change = 0.0f64;
        for i in 0..n {
            let denom = (0..n)
                .filter(|&j| j != i)
                .fold(C::new(1.0, 0.0), |acc, j| acc * (z[i] - z[j]));
            let step = eval(z[i]) / denom;
            z[i] -= step;
            change = change.max(step.norm() / (1.0 + z[i].norm()));
        }
        if change < 1e-15 {
            break;
        }
    }
    z
}

fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// J s^3 (tau s + 1)(s + N) + (Kp + Kd N) s^2 + (Kp N + Ki) s + Ki N.
fn characteristic(j: f64, tau: f64, g: &PidGains) -> Vec<f64> {
    let mut p = poly_mul(&poly_mul(&[j, 0.0, 0.0, 0.0], &[tau, 1.0]), &[1.0, g.n]);
    let n = p.len();
    p[n - 3] += g.kp + g.kd * g.n;
    p[n - 2] += g.kp * g.n + g.ki;
    p[n - 1] += g.ki * g.n;
    p
}

#[test]
fn paper_eigenvalues_are_the_roots_of_each_axis_characteristic_polynomial() {
    let s = paper_scenario();
    let a = LoopModel::new(&s).assess(s.gains);
    assert_eq!(a.eigenvalues.len(), 24);
    let zeros = a.eigenvalues.iter().filter(|z| z.norm() == 0.0).count();
    assert_eq!(zeros, 4, "x, vx, y, vy: {:?}", a.uncontrolled);
    let mut unmatched: Vec<C> = a
        .eigenvalues
        .iter()
        .copied()
        .filter(|z| z.norm() > 0.0)
        .collect();
    for axis in Axis::ALL {
        let p = characteristic(
            s.vehicle.axis_inertia(axis),
            s.vehicle.tau_m_s,
            s.gains.axis(axis),
        );
        for root in roots(&p) {
            let (k, err) = unmatched
                .iter()
                .enumerate()
                .map(|(k, z)| (k, (z - root).norm() / root.norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(
                err < 1e-6,
                "{axis}: root {root} nearest eigenvalue off by {err:e}"
            );
            let mode = a
                .modes
                .iter()
                .find(|m| m.eigenvalue == unmatched[k])
                .unwrap();
            assert_eq!(mode.axis, axis, "{root}");
            unmatched.remove(k);
        }
    }
    assert!(unmatched.is_empty(), "{unmatched:?}");
    // Spec section 3: the paper's roll loop has lightly damped poles -2.05 +/- 12.5j.
    let roll = a.least_damped(Some(Axis::Roll)).unwrap();
    assert!(
        (roll.eigenvalue.re + 2.05).abs() < 0.01 && (roll.eigenvalue.im.abs() - 12.5).abs() < 0.01
    );
    assert!(a.is_stable());
}

#[test]
fn slow_sampled_eigenvalues_are_close_to_exp_of_the_continuous_ones() {
    let s = paper_scenario();
    let a = LoopModel::new(&s).assess(s.gains);
    let ts = 1e-3;
    for m in a.modes.iter().filter(|m| m.eigenvalue.norm() * ts < 0.05) {
        let expected = (m.eigenvalue * ts).exp();
        let nearest = a
            .discrete_eigenvalues
            .iter()
            .map(|z| (z - expected).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.05 * (m.eigenvalue * ts).norm(),
            "{}: {nearest:e}",
            m.eigenvalue
        );
    }
}

/// |L(jw)| and friends of the spec's loop, L = C P, P = 1/(J s^2 (tau s + 1)),
/// written out independently of the crate.
fn spec_loop(j: f64, tau: f64, g: PidGains) -> impl Fn(f64) -> C {
    move |w| {
        let s = C::new(0.0, w);
        let c = g.kp + g.ki / s + g.kd * g.n * s / (s + g.n);
        c / (j * s * s * (tau * s + 1.0))
    }
}

#[test]
fn paper_margins_match_a_brute_force_frequency_response() {
    let s = paper_scenario();
    let model = LoopModel::new(&s);
    for axis in Axis::ALL {
        let m = model.margins(s.gains, axis);
        let l = spec_loop(
            s.vehicle.axis_inertia(axis),
            s.vehicle.tau_m_s,
            *s.gains.axis(axis),
        );
        // 200,000 points from 1e-3 to 1e4 rad/s.
        let (mut ms, mut mt) = (0.0f64, 0.0f64);
        let mut crossing = None;
        let mut prev = l(1e-3);
        for i in 1..200_000 {
            let w = 1e-3 * 10f64.powf(7.0 * i as f64 / 200_000.0);
            let z = l(w);
            ms = ms.max(1.0 / (1.0 + z).norm());
            mt = mt.max((z / (1.0 + z)).norm());
            if prev.norm() > 1.0 && z.norm() <= 1.0 {
                crossing = Some((w, 180.0 + z.arg().to_degrees()));
            }
            prev = z;
        }
        assert!((m.ms - ms).abs() < 1e-6 * ms, "{axis} Ms {} vs {ms}", m.ms);
        assert!((m.mt - mt).abs() < 1e-6 * mt, "{axis} Mt {} vs {mt}", m.mt);
        let (wc, pm) = crossing.unwrap();
        assert!(
            (m.crossover_rad_s.unwrap() - wc).abs() < 1e-4 * wc,
            "{axis}"
        );
        assert!((m.phase_margin_deg.unwrap() - pm).abs() < 0.01, "{axis}");
        // Ms bounds the margins: GM >= Ms/(Ms-1), PM >= 2 asin(1/(2 Ms)).
        assert!(m.gain_margin_upper.unwrap() >= m.ms / (m.ms - 1.0) - 1e-9);
        assert!(m.phase_margin_deg.unwrap() >= 2.0 * (0.5 / m.ms).asin().to_degrees() - 1e-9);
    }
    // Spec 4b: the paper's roll loop has Ms 3.46 and an 18 deg phase margin.
    let roll = model.margins(s.gains, Axis::Roll);
    assert!((roll.ms - 3.46).abs() < 0.005 && (roll.phase_margin_deg.unwrap() - 18.0).abs() < 0.1);
}

#[test]
fn the_sampled_verdict_is_what_the_nonlinear_rollout_does() {
    // Phase margin 0.27 deg in continuous time: the zero-order hold's half
    // sample of delay tips it over, and the simulation agrees.
    let mut s = paper_scenario();
    s.gains.roll = PidGains {
        kp: 1.85,
        ki: 0.0,
        kd: 0.3,
        ..PidGains::new(0.0, 0.0, 0.0)
    };
    let fragile: Gains = s.gains;
    let a = LoopModel::new(&s).assess(fragile);
    assert!(
        a.stable && !a.discrete_stable,
        "{} {}",
        a.stable,
        a.discrete_stable
    );
    let growth = |gains: &Gains| {
        let mut s = s.clone();
        s.gains = *gains;
        s.cases[0].steps = vec![ReferenceStep {
            axis: Axis::Roll,
            time_s: 0.5,
            value: 1e-3,
        }];
        let spec = RolloutSpec::new(&s, 0, s.gains, Draw::Nominal, 0);
        let mut tr = Trajectory::default();
        run(&spec, &mut tr);
        let swing = |from: f64, to: f64| {
            tr.rows
                .iter()
                .filter(|r| r.t >= from && r.t < to)
                .map(|r| (r.state[idx::PHI] - 1e-3).abs())
                .fold(0.0, f64::max)
        };
        swing(8.0, 10.0) / swing(2.0, 4.0)
    };
    assert!(growth(&fragile) > 1.0, "{}", growth(&fragile));
    let mut safe = fragile;
    safe.roll.kp = 1.5;
    assert!(LoopModel::new(&s).assess(safe).is_stable());
    assert!(growth(&safe) < 1.0, "{}", growth(&safe));
}

/// A draw's loop is the draw's own vehicle: with I_x 10 % lower, the roll
/// plant 1/(I_x s^2 (tau_m s + 1)) is the nominal one times 1/0.9, so its
/// margins are the nominal loop's with every roll gain divided by 0.9.
#[test]
fn a_draws_loop_is_its_own_vehicles() {
    let s = quadtune_sim::paper_scenario();
    let mut light = s.vehicle;
    light.ix_kg_m2 *= 0.9;
    let drawn = LoopModel::of_plant(&s, &light);
    let nominal = LoopModel::new(&s);
    let mut scaled = s.gains;
    scaled.roll.kp /= 0.9;
    scaled.roll.ki /= 0.9;
    scaled.roll.kd /= 0.9;
    let (a, b) = (
        drawn.margins(s.gains, Axis::Roll),
        nominal.margins(scaled, Axis::Roll),
    );
    assert!((a.ms - b.ms).abs() < 1e-9 * b.ms, "{} vs {}", a.ms, b.ms);
    let (pa, pb) = (a.phase_margin_deg.unwrap(), b.phase_margin_deg.unwrap());
    assert!((pa - pb).abs() < 1e-7, "{pa} vs {pb}");
    // A lighter vehicle with the same gains is a hotter loop: Ms grows
    // from the nominal 3.46.
    assert!(a.ms > nominal.margins(s.gains, Axis::Roll).ms);
}

/// The search's Ms is the assessment's, to the bit: the gate and the
/// tuner judge a limit by the same number.
#[test]
fn the_searchs_ms_is_the_assessments() {
    let s = quadtune_sim::paper_scenario();
    let model = LoopModel::new(&s);
    for scale in [0.05, 0.3, 1.0, 3.0] {
        let mut g = s.gains;
        for axis in Axis::ALL {
            let p = g.axis_mut(axis);
            p.kp *= scale;
            p.kd *= scale;
            assert_eq!(
                model.ms(g, axis),
                model.margins(g, axis).ms,
                "{axis} x{scale}"
            );
        }
    }
}

/// The cascade's loop, broken at the plant input: a PD mapped over
/// (`docs/cascade.md` section 4) has the one-loop measured-rate PD's margins;
/// integral action, a filtered D and feed-forward enter as the closed form
/// says, checked at one frequency by hand.
#[test]
fn the_cascade_loop_is_the_mapped_pid_loop_and_its_closed_form() {
    use quadtune_sim::{CascadeGains, CascadeLoopGains};
    use quadtune_tune::analysis::margins::cascade_response;
    let scenario = quadtune_sim::paper_scenario();
    let model = LoopModel::new(&scenario);
    let pd = quadtune_sim::testing::measured_rate_pd(&Gains::PAPER);
    let cascade = CascadeGains::mapped_pid(&pd, &scenario.vehicle);
    for axis in Axis::ALL {
        let (m, c) = (model.margins(pd, axis), model.margins(cascade, axis));
        assert!(
            (m.ms - c.ms).abs() < 1e-9 * m.ms,
            "{axis}: {} vs {}",
            m.ms,
            c.ms
        );
        let (pm, cm) = (m.phase_margin_deg.unwrap(), c.phase_margin_deg.unwrap());
        assert!((pm - cm).abs() < 1e-6, "{axis}: {pm} vs {cm}");
    }
    // By hand at w = 2 rad/s, s = 2j: P_out = 4, K = 1.5, P = 0.2, I = 0.5,
    // D = 0.01, FF = 0.1, cutoff 20 Hz (wc = 40 pi), A = 3:
    // 3 [(0.3 + 0.75/s)(4 + s) + 0.015 s^2 wc/(s + wc) + 0.4].
    let g = CascadeLoopGains {
        outer_p: 4.0,
        rate_max: 10.0,
        p: 0.2,
        i: 0.5,
        d: 0.01,
        k: 1.5,
        ff: 0.1,
        int_lim: 1.0,
        d_cutoff_hz: 20.0,
    };
    let s = Complex::new(0.0, 2.0);
    let wc = 40.0 * std::f64::consts::PI;
    let want = 3.0
        * ((Complex::new(0.3, 0.0) + 0.75 / s) * (4.0 + s)
            + 0.015 * s * s * wc / (s + wc)
            + Complex::new(0.4, 0.0));
    assert!((cascade_response(&g, 3.0, 2.0) - want).norm() < 1e-12);
}

/// The cascade's closed loop: a mapped PD's modes are the one-loop
/// measured-rate PD's (its integrator and filter states, which feed
/// nothing, aside); K scales the whole loop, so below the lower gain margin
/// the frequency response gives, the eigenvalues say unstable, and above it
/// stable.
#[test]
fn the_cascade_closed_loop_has_the_mapped_pds_modes() {
    use quadtune_sim::{CascadeGains, authority, eigenvalues};
    let scenario = quadtune_sim::paper_scenario();
    let model = LoopModel::new(&scenario);
    let a = authority(&scenario.vehicle);
    let pd = quadtune_sim::testing::measured_rate_pd(&Gains::PAPER);
    let cascade = CascadeGains::mapped_pid(&pd, &scenario.vehicle);
    let sorted = |mut l: Vec<C>| {
        l.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
        l
    };
    for axis in Axis::ALL {
        let plant = model.model().axis_plant(axis);
        let one = sorted(
            eigenvalues(&plant.closed_loop(pd.axis(axis)))
                .unwrap()
                .into_iter()
                .filter(|l| l.norm() > 1e-9 && (l.re + pd.axis(axis).n).abs() > 1e-6)
                .collect(),
        );
        // The cascade's derivative filter (D = 0) idles at -2 pi f_D.
        let idle = -2.0 * std::f64::consts::PI * cascade.axis(axis).d_cutoff_hz;
        let two = sorted(
            eigenvalues(&plant.cascade_closed_loop(cascade.axis(axis), a[axis.index()]))
                .unwrap()
                .into_iter()
                .filter(|l| (l.re - idle).abs() > 1e-6 || l.im.abs() > 1e-6)
                .collect(),
        );
        assert_eq!(one.len(), two.len(), "{axis}: {one:?} vs {two:?}");
        for (x, y) in one.iter().zip(&two) {
            assert!(
                (x - y).norm() < 1e-9 * x.norm().max(1.0),
                "{axis}: {x} vs {y}"
            );
        }
        assert!(model.axis_stable(cascade, axis), "{axis}");
    }
    // Integral action and a filtered derivative add their states and stay stable.
    let mut full = cascade;
    full.roll.i = 0.05;
    full.roll.d = 0.002;
    full.roll.d_cutoff_hz = 20.0;
    let m = model
        .model()
        .axis_plant(Axis::Roll)
        .cascade_closed_loop(&full.roll, a[0]);
    assert_eq!(
        m.nrows(),
        model.model().axis_plant(Axis::Roll).a.nrows() + 2
    );
    assert!(model.axis_stable(full, Axis::Roll));
    // With integral action the loop is conditionally stable: below its
    // lower gain margin the integrator's lag wins.
    let gm = model.margins(full, Axis::Roll).gain_margin_lower.unwrap();
    for (factor, stable) in [(1.1, true), (0.9, false)] {
        let mut scaled = full;
        scaled.roll.k = factor * gm;
        assert_eq!(
            model.axis_stable(scaled, Axis::Roll),
            stable,
            "K = {factor} x the gain margin {gm}"
        );
    }
}

/// The slowest and least damped modes the new limits read are those of the
/// roots of each axis's characteristic polynomial (the paper's gains: a
/// 100-s-scale integral on roll, pitch and yaw), and each limit costs a
/// penalty exactly when it is broken.
#[test]
fn the_mode_limits_read_the_characteristic_roots_and_penalise_when_broken() {
    use quadtune_tune::objective::{SearchSpace, TuningSettings};
    let s = paper_scenario();
    let model = LoopModel::new(&s);
    for axis in Axis::ALL {
        let g = s.gains.axis(axis);
        let r = roots(&characteristic(
            s.vehicle.axis_inertia(axis),
            s.vehicle.tau_m_s,
            g,
        ));
        // The filter's -N and the motors' -1/tau_m are roots of the
        // polynomial and modes of the loop alike.
        let slowest = r.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
        let damping = r
            .iter()
            .map(|z| -z.re / z.norm())
            .fold(f64::INFINITY, f64::min);
        let m = model.axis_modes(s.gains, axis);
        assert!(
            (m.slowest_time_constant_s * -slowest - 1.0).abs() < 1e-6,
            "{axis}: {} vs {}",
            m.slowest_time_constant_s,
            -1.0 / slowest
        );
        assert!((m.least_damping_ratio - damping).abs() < 1e-6, "{axis}");
    }
    let roll = model.axis_modes(s.gains, Axis::Roll);
    assert!(roll.slowest_time_constant_s > 50.0, "{roll:?}");
    let suite = |settings: TuningSettings| {
        let suite =
            quadtune_tune::suite::Suite::for_tuning(std::sync::Arc::new(s.clone()), settings);
        let space = SearchSpace::new(*s.gains.axis(Axis::Roll), &[], 2.0);
        let o = suite.objective(Axis::Roll, &s.gains.into(), space);
        o.breakdown_of(&s.gains.into(), 0.0).penalty
    };
    let free = TuningSettings {
        max_ms: None,
        neighbourhood: None,
        ..TuningSettings::default()
    };
    assert_eq!(suite(free), 0.0);
    let held = |t: Option<f64>, z: Option<f64>| TuningSettings {
        max_time_constant_s: t,
        min_damping_ratio: z,
        ..free
    };
    let (tau, zeta) = (roll.slowest_time_constant_s, roll.least_damping_ratio);
    assert_eq!(suite(held(Some(1.01 * tau), Some(0.99 * zeta))), 0.0);
    // Broken by half: 100 x 1 + 100 for the time constant, 100 x 0.5 + 100
    // for the damping.
    let p = suite(held(Some(0.5 * tau), None));
    assert!((p - 200.0).abs() < 1e-6, "{p}");
    let p = suite(held(None, Some(2.0 * zeta)));
    assert!((p - 150.0).abs() < 1e-6, "{p}");
}
