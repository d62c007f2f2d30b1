//! Step-response metrics and the default cost against closed-form values.
//!
//! Signals are sampled densely (dt = 1e-4 s unless said otherwise); each
//! tolerance is a few times the discretisation error bound given beside it:
//! - a threshold crossing found by linear interpolation between samples is off
//!   by at most dt^2 max|y''| / (8 |y'|) near the crossing;
//! - a trapezoid integral of a smooth f is off by about dt^2 (f'(T) - f'(0)) / 12;
//! - a sampled maximum is off by at most max|y''| (dt/2)^2 / 2 in value and
//!   dt/2 in time.

use proptest::prelude::*;
use quadtune_tune::metrics::cost::*;
use quadtune_tune::metrics::*;

const DT: f64 = 1e-4;
const TAU: f64 = 0.2;
const WN: f64 = 5.0;

/// Samples of a step response y = y0 + A f(t - t0) at t0 + k dt for
/// k = -pre..=n, with y = y0 (and u = 0) before t0; u = g(t - t0) after.
struct Signal {
    t: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
}

fn sample(
    spec: StepSpec,
    dt: f64,
    window: f64,
    pre: usize,
    f: impl Fn(f64) -> f64,
    g: impl Fn(f64) -> f64,
) -> Signal {
    let a = spec.r - spec.y0;
    let n = (window / dt).round() as i64;
    let (mut t, mut y, mut u) = (Vec::new(), Vec::new(), Vec::new());
    for k in -(pre as i64)..=n {
        let rel = k as f64 * dt;
        t.push(spec.t0 + rel);
        if k < 0 {
            y.push(spec.y0);
            u.push(0.0);
        } else {
            y.push(spec.y0 + a * f(rel));
            u.push(g(rel));
        }
    }
    Signal { t, y, u }
}

fn metrics_of(spec: StepSpec, s: &Signal) -> StepMetrics {
    step_metrics(spec, &s.t, &s.y, &s.u)
}

fn first_order(t: f64) -> f64 {
    1.0 - (-t / TAU).exp()
}

/// Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2).
fn second_order(zeta: f64) -> impl Fn(f64) -> f64 {
    move |t: f64| {
        let wd = WN * (1.0 - zeta * zeta).sqrt();
        let k = zeta / (1.0 - zeta * zeta).sqrt();
        1.0 - (-zeta * WN * t).exp() * ((wd * t).cos() + k * (wd * t).sin())
    }
}

fn zero(_: f64) -> f64 {
    0.0
}

#[track_caller]
fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want}, error {:e} > {tol:e}",
        (got - want).abs()
    );
}

fn ok(m: &Metric) -> f64 {
    match m {
        Ok(v) => *v,
        Err(why) => panic!("metric missing: {why}"),
    }
}

const UNIT: StepSpec = StepSpec {
    t0: 0.0,
    y0: 0.0,
    r: 1.0,
};
const SHIFTED: StepSpec = StepSpec {
    t0: 0.5,
    y0: 0.3,
    r: 0.1,
};

/// Checks y0 + A (1 - exp(-t/tau)) over 30 tau against the closed forms.
fn check_first_order(spec: StepSpec, pre: usize) {
    let a = (spec.r - spec.y0).abs();
    let m = metrics_of(spec, &sample(spec, DT, 30.0 * TAU, pre, first_order, zero));
    // Crossings: |y''|/|y'| = 1/tau, so error <= dt^2 / (8 tau) ~ 6e-9 s.
    close(ok(&m.rise_time_s), TAU * 9f64.ln(), 5e-8, "rise time");
    close(
        ok(&m.settling_time_s),
        TAU * 50f64.ln(),
        5e-8,
        "settling time",
    );
    assert_eq!(m.overshoot_pct, Ok(0.0));
    // Trapezoid: |f'(0)| = |A| (ITAE), |A|/tau (IAE), 2 A^2/tau (ISE), times dt^2/12;
    // the tail past 30 tau is ~ e^-30 tau^2, negligible.
    close(ok(&m.itae), a * TAU * TAU, 1e-8, "ITAE");
    close(ok(&m.iae), a * TAU, 2e-8, "IAE");
    close(ok(&m.ise), a * a * TAU / 2.0, 2e-8, "ISE");
    close(
        ok(&m.steady_state_error),
        (-30f64).exp(),
        1e-12,
        "steady-state error",
    );
    close(m.window_s, 30.0 * TAU, 1e-9, "window");
    assert_eq!(m.rise_progress, 1.0);
    assert_eq!(m.diverged_at_s, None);
}

#[test]
fn first_order_unit_step() {
    check_first_order(UNIT, 0);
}

#[test]
fn first_order_shifted_and_scaled() {
    check_first_order(SHIFTED, 5000);
}

/// Checks the underdamped second-order step against the closed forms.
fn check_second_order(spec: StepSpec, pre: usize, zeta: f64) {
    let a = (spec.r - spec.y0).abs();
    let m = metrics_of(spec, &sample(spec, DT, 8.0, pre, second_order(zeta), zero));
    let os = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    let tp = std::f64::consts::PI / (WN * (1.0 - zeta * zeta).sqrt());
    // Sampled maximum: |y''| <= wn^2 (1 + os), value error <= 25 * 1.4 * dt^2 / 8 ~ 4e-8
    // (4e-6 in percent), time error <= dt/2.
    close(ok(&m.overshoot_pct), 100.0 * os, 1e-5, "overshoot");
    close(ok(&m.peak), a * (1.0 + os), 1e-7 * a, "peak");
    close(ok(&m.peak_time_s), tp, DT / 2.0 + 1e-12, "peak time");
    assert!(m.settling_time_s.is_ok(), "{:?}", m.settling_time_s);
}

#[test]
fn second_order_overshoot_and_peak_time() {
    for zeta in [0.3, 0.6] {
        check_second_order(UNIT, 0, zeta);
    }
}

#[test]
fn second_order_shifted_and_scaled() {
    for zeta in [0.3, 0.6] {
        check_second_order(SHIFTED, 5000, zeta);
    }
}

#[test]
fn shift_and_scale_keep_times_and_scale_itae() {
    let a = (SHIFTED.r - SHIFTED.y0).abs();
    for f in [&first_order as &dyn Fn(f64) -> f64, &second_order(0.3)] {
        let m1 = metrics_of(UNIT, &sample(UNIT, DT, 6.0, 0, f, zero));
        let m2 = metrics_of(SHIFTED, &sample(SHIFTED, DT, 6.0, 5000, f, zero));
        // Only the rounding of t0 + k dt and of y0 + A f differ.
        for (name, x1, x2) in [
            ("rise", &m1.rise_time_s, &m2.rise_time_s),
            ("settling", &m1.settling_time_s, &m2.settling_time_s),
            ("peak time", &m1.peak_time_s, &m2.peak_time_s),
        ] {
            close(ok(x2), ok(x1), 1e-9, name);
        }
        close(
            ok(&m2.overshoot_pct),
            ok(&m1.overshoot_pct),
            1e-9,
            "overshoot",
        );
        close(ok(&m2.itae), a * ok(&m1.itae), 1e-10, "ITAE");
        close(ok(&m2.iae), a * ok(&m1.iae), 1e-10, "IAE");
        close(ok(&m2.ise), a * a * ok(&m1.ise), 1e-10, "ISE");
        close(m2.window_s, m1.window_s, 1e-9, "window");
    }
}

#[test]
fn ramp_never_reaching_ninety_percent() {
    // y rises linearly to y0 + A/2 over the window: p = 0.5/0.9 = 5/9.
    let spec = StepSpec {
        t0: 1.0,
        y0: 0.0,
        r: 2.0,
    };
    let tw = 4.0;
    let m = metrics_of(spec, &sample(spec, 1e-3, tw, 100, |t| 0.5 * t / tw, zero));
    let p = 5.0 / 9.0;
    match m.rise_time_s {
        Err(Missing::NeverReached {
            threshold_pct,
            reached,
        }) => {
            assert_eq!(threshold_pct, 90.0);
            close(reached, p, 1e-12, "reached");
        }
        other => panic!("expected NeverReached, got {other:?}"),
    }
    close(m.rise_progress, p, 1e-12, "rise progress");
    let only_rise = CostWeights {
        rise: 1.0,
        settling: 0.0,
        overshoot: 0.0,
        itae: 0.0,
        effort: 0.0,
    };
    close(
        step_cost(&m, &only_rise),
        tw * (2.0 - p),
        1e-9,
        "rise fallback",
    );
    // The settling fallback is capped: final error 0.5 -> 1 + min(10, 24) = 11.
    let only_settle = CostWeights {
        rise: 0.0,
        settling: 1.0,
        ..only_rise
    };
    close(step_cost(&m, &only_settle), 11.0 * tw, 1e-9, "settling cap");
    // Default cost: ITAE/|A| = integral of t (1 - t/(2 Tw)) = Tw^2/3 (trapezoid
    // error dt^2 |f'(T) - f'(0)|/12 ~ 1e-7).
    let want = tw * (2.0 - p) + 11.0 * tw + tw * tw / 3.0;
    close(
        step_cost(&m, &CostWeights::default()),
        want,
        1e-6,
        "default cost",
    );
    assert!(m.to_json()["missing"]["rise_time_s"].is_string());
}

#[test]
fn stuck_outside_the_band() {
    // y -> y0 + 0.95 A: final error 0.05, never inside the 2 % band.
    let spec = SHIFTED;
    let a = (spec.r - spec.y0).abs();
    let tw = 30.0 * TAU;
    let f = |t: f64| 0.95 * first_order(t);
    let m = metrics_of(spec, &sample(spec, DT, tw, 1000, f, zero));
    match m.settling_time_s {
        Err(Missing::NeverSettled { final_error }) => close(final_error, 0.05, 1e-12, "final"),
        other => panic!("expected NeverSettled, got {other:?}"),
    }
    let only_settle = CostWeights {
        rise: 0.0,
        settling: 1.0,
        overshoot: 0.0,
        itae: 0.0,
        effort: 0.0,
    };
    // T_w (1 + min(10, max(0, 0.05/0.02 - 1))) = 2.5 T_w.
    close(
        step_cost(&m, &only_settle),
        2.5 * tw,
        1e-9,
        "settling fallback",
    );
    // By hand: t_r = tau ln((1 - 0.1/0.95)/(1 - 0.9/0.95)) = tau ln 17;
    // ITAE/|A| = 0.05 Tw^2/2 + 0.95 tau^2 (trapezoid error ~ dt^2/12).
    close(ok(&m.rise_time_s), TAU * 17f64.ln(), 5e-8, "rise time");
    close(
        ok(&m.itae) / a,
        0.05 * tw * tw / 2.0 + 0.95 * TAU * TAU,
        1e-8,
        "ITAE",
    );
    let want = TAU * 17f64.ln() + 2.5 * tw + 0.05 * tw * tw / 2.0 + 0.95 * TAU * TAU;
    close(
        step_cost(&m, &CostWeights::default()),
        want,
        1e-7,
        "default cost",
    );
}

#[test]
fn diverged_cost_grades_how_early() {
    let spec = SHIFTED;
    let s = sample(spec, 1e-3, 10.0, 500, first_order, zero); // T = 10.5, T_w = 10
    let want = 1000.0 + 1000.0 * (1.0 - (3.0 - 0.5) / 10.0);
    let w = CostWeights::default();

    // All samples pushed, divergence reported by the caller.
    let mut acc = StepAccumulator::new(spec);
    for i in 0..s.t.len() {
        acc.push(s.t[i], s.y[i], s.u[i]);
    }
    let m = acc.finish_diverged(3.0);
    assert_eq!(m.diverged_at_s, Some(3.0));
    assert_eq!(m.rise_time_s, Err(Missing::Diverged { t_s: 3.0 }));
    close(m.window_s, 10.0, 1e-9, "window");
    close(step_cost(&m, &w), want, 1e-6, "diverged cost");

    // A rollout that stops at the divergence, with its planned end given.
    let mut acc = StepAccumulator::new(spec).with_window_end(10.5);
    for i in 0..s.t.len() {
        if s.t[i] > 3.0 {
            break;
        }
        acc.push(s.t[i], s.y[i], s.u[i]);
    }
    close(
        step_cost(&acc.finish_diverged(3.0), &w),
        want,
        1e-9,
        "planned end",
    );
    // Without it, T is the last sample (~ t_div): the minimum penalty.
    let mut short = StepAccumulator::new(spec);
    for i in 0..s.t.len() {
        if s.t[i] > 3.0 {
            break;
        }
        short.push(s.t[i], s.y[i], s.u[i]);
    }
    close(
        step_cost(&short.finish_diverged(3.0), &w),
        1000.0,
        1e-6,
        "no end",
    );
}

#[test]
fn nan_sample_is_a_divergence() {
    let spec = SHIFTED;
    let mut s = sample(spec, 1e-3, 10.0, 500, first_order, zero);
    let i = s.t.iter().position(|&t| t >= 3.0 - 1e-9).unwrap();
    let t_div = s.t[i];
    for (k, y) in s.y.iter_mut().enumerate().skip(i) {
        *y = if k % 2 == 0 { f64::NAN } else { f64::INFINITY };
    }
    let m = metrics_of(spec, &s);
    assert_eq!(m.diverged_at_s, Some(t_div));
    for (key, x) in m.named() {
        assert_eq!(*x, Err(Missing::Diverged { t_s: t_div }), "{key}");
    }
    let c = step_cost(&m, &CostWeights::default());
    assert!(c.is_finite());
    close(
        c,
        1000.0 + 1000.0 * (1.0 - (t_div - 0.5) / 10.0),
        1e-6,
        "cost",
    );
    let j = m.to_json();
    assert!(j["itae"].is_null());
    assert_eq!(j["diverged_at_s"], t_div);
    // A NaN control output alone also diverges.
    let mut acc = StepAccumulator::new(UNIT);
    acc.push(0.0, 0.0, 1.0);
    acc.push(0.1, 0.5, f64::NAN);
    acc.push(0.2, 1.0, 1.0);
    let m = acc.finish();
    assert_eq!(m.diverged_at_s, Some(0.1));
    assert!(step_cost(&m, &CostWeights::default()).is_finite());
}

#[test]
fn effort_of_constant_u() {
    // u = 2 for 3 s after t0: 4 * 3 = 12; u = 5 before t0 is ignored.
    let spec = SHIFTED;
    let mut s = sample(spec, 1e-3, 3.0, 500, first_order, |_| 2.0);
    for (t, u) in s.t.iter().zip(s.u.iter_mut()) {
        if *t < spec.t0 {
            *u = 5.0;
        }
    }
    let m = metrics_of(spec, &s);
    // Rounding only: 3000 terms of 4 dt.
    close(ok(&m.effort), 12.0, 1e-9, "effort");
    let with_effort = CostWeights {
        effort: 0.5,
        ..CostWeights::default()
    };
    close(
        step_cost(&m, &with_effort) - step_cost(&m, &CostWeights::default()),
        6.0,
        1e-9,
        "effort term",
    );
}

/// Five samples, every metric worked by hand (linear interpolation for the
/// crossings, trapezoids for the integrals, zero-order hold for the effort),
/// through both the streaming accumulator and the stored-array form.
#[test]
fn five_samples_by_hand() {
    let t = [0.0, 1.0, 2.0, 3.0, 4.0];
    let y = [0.0, 0.5, 1.1, 0.99, 1.0];
    let u = [2.0, 1.0, -1.0, 0.5, 0.0];
    let mut acc = StepAccumulator::new(UNIT);
    for i in 0..t.len() {
        acc.push(t[i], y[i], u[i]);
    }
    for m in [acc.finish(), step_metrics(UNIT, &t, &y, &u)] {
        // 10 % at 0 + 0.1/0.5 = 0.2 s; 90 % at 1 + 0.4/0.6 s.
        close(
            ok(&m.rise_time_s),
            1.0 + 0.4 / 0.6 - 0.2,
            1e-15,
            "rise time",
        );
        close(ok(&m.overshoot_pct), 10.0, 1e-12, "overshoot");
        close(ok(&m.peak), 1.1, 1e-15, "peak");
        close(ok(&m.peak_time_s), 2.0, 0.0, "peak time");
        // Into the band at y = 1.02, between 1.1 (t = 2) and 0.99 (t = 3).
        close(ok(&m.settling_time_s), 2.0 + 0.08 / 0.11, 1e-14, "settling");
        // |e| = 1, 0.5, 0.1, 0.01, 0 at t = 0..4.
        close(ok(&m.iae), 0.75 + 0.3 + 0.055 + 0.005, 1e-15, "IAE");
        close(ok(&m.ise), 0.625 + 0.13 + 0.00505 + 0.00005, 1e-15, "ISE");
        close(ok(&m.itae), 0.25 + 0.35 + 0.115 + 0.015, 1e-15, "ITAE");
        close(ok(&m.effort), 4.0 + 1.0 + 1.0 + 0.25, 1e-15, "effort");
        close(ok(&m.steady_state_error), 0.0, 0.0, "final error");
        let j = step_cost(&m, &CostWeights::default());
        close(
            j,
            1.0 + 0.4 / 0.6 - 0.2 + 2.0 + 0.08 / 0.11 + 0.5 + 0.73,
            1e-14,
            "cost",
        );
    }
}

/// Any finite f64, mostly of moderate size.
fn any_finite() -> BoxedStrategy<f64> {
    prop_oneof![
        4 => -5.0..5.0f64,
        1 => prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL,
    ]
    .boxed()
}

/// A step and samples (t, y, u) in increasing time, starting up to 2 s before t0.
fn signal() -> impl Strategy<Value = (StepSpec, Vec<(f64, f64, f64)>)> {
    signal_of(any_finite())
}

fn signal_of(value: BoxedStrategy<f64>) -> impl Strategy<Value = (StepSpec, Vec<(f64, f64, f64)>)> {
    let spec = (-10.0..10.0f64, -5.0..5.0f64, 1e-3..10.0f64, any::<bool>()).prop_map(
        |(t0, y0, a, neg)| StepSpec {
            t0,
            y0,
            r: y0 + if neg { -a } else { a },
        },
    );
    let samples = prop::collection::vec((1e-3..0.5f64, value.clone(), value), 1..200);
    (spec, samples, -2.0..2.0f64).prop_map(|(spec, steps, lead)| {
        let mut t = spec.t0 - lead.max(0.0);
        let v = steps
            .into_iter()
            .map(|(dt, y, u)| {
                t += dt;
                (t, y, u)
            })
            .collect();
        (spec, v)
    })
}

/// Spec 4b's default cost written out from its text: the diverged penalty
/// 1000 + 1000 (1 - f), else t_r + t_s + OS/20 + ITAE/|A| with the rise
/// fallback T_w (2 - p) and the settling fallback T_w (1 + min(10, max(0,
/// e/0.02 - 1))); the catch-all 2000 where a term is not a number.
fn spec_4b_cost(m: &StepMetrics) -> f64 {
    let tw = m.window_s;
    if let Some(t_div) = m.diverged_at_s {
        let f = ((t_div - m.t0) / tw).clamp(0.0, 1.0);
        return if f.is_nan() {
            2000.0
        } else {
            1000.0 + 1000.0 * (1.0 - f)
        };
    }
    let t_r = match m.rise_time_s {
        Ok(v) => v,
        Err(Missing::NeverReached { reached, .. }) => tw * (2.0 - reached),
        Err(_) => f64::NAN,
    };
    let t_s = match m.settling_time_s {
        Ok(v) => v,
        Err(Missing::NeverSettled { final_error }) => {
            tw * (1.0 + (final_error / 0.02 - 1.0).clamp(0.0, 10.0))
        }
        Err(_) => f64::NAN,
    };
    let os = m.overshoot_pct.unwrap_or(f64::NAN);
    let itae = m.itae.unwrap_or(f64::NAN) / m.amplitude.abs();
    let j = t_r + t_s + os / 20.0 + itae;
    if j.is_finite() { j } else { 2000.0 }
}

fn check_no_nan(m: &StepMetrics) {
    for (key, x) in m.named() {
        if let Ok(v) = x {
            assert!(v.is_finite(), "{key} = {v}");
        }
    }
    assert!(m.window_s.is_finite() && m.window_s >= 0.0);
    assert!(m.rise_progress.is_finite() && (0.0..=1.0).contains(&m.rise_progress));
    assert!(!m.final_error.is_nan());
    let c = step_cost(m, &CostWeights::default());
    let want = spec_4b_cost(m);
    assert!(
        (c - want).abs() <= 1e-12 * want.abs(),
        "{c} vs {want}: {m:?}"
    );
    let j = m.to_json();
    for (key, x) in m.named() {
        assert_eq!(j[key].is_number(), x.is_ok(), "{key}");
    }
}

proptest! {
    #[test]
    fn random_finite_signals_give_no_nan((spec, v) in signal()) {
        let t: Vec<f64> = v.iter().map(|s| s.0).collect();
        let y: Vec<f64> = v.iter().map(|s| s.1).collect();
        let u: Vec<f64> = v.iter().map(|s| s.2).collect();
        check_no_nan(&step_metrics(spec, &t, &y, &u));
    }

    #[test]
    fn non_finite_samples_give_divergence_not_nan(
        (spec, v) in signal(),
        bad in prop::collection::vec((any::<prop::sample::Index>(), prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]), 1..4),
        in_u in any::<bool>(),
    ) {
        let t: Vec<f64> = v.iter().map(|s| s.0).collect();
        let mut y: Vec<f64> = v.iter().map(|s| s.1).collect();
        let mut u: Vec<f64> = v.iter().map(|s| s.2).collect();
        for (idx, x) in &bad {
            let i = idx.index(t.len());
            if in_u { u[i] = *x } else { y[i] = *x }
        }
        let m = step_metrics(spec, &t, &y, &u);
        prop_assert!(m.diverged_at_s.is_some());
        check_no_nan(&m);
    }

    #[test]
    fn metrics_invariant_under_time_shift(
        (spec, v) in signal_of((-5.0..5.0f64).boxed()),
        shift in -100.0..100.0f64,
    ) {
        let t: Vec<f64> = v.iter().map(|s| s.0).collect();
        let y: Vec<f64> = v.iter().map(|s| s.1).collect();
        let u: Vec<f64> = v.iter().map(|s| s.2).collect();
        let ts: Vec<f64> = t.iter().map(|t| t + shift).collect();
        let shifted = StepSpec { t0: spec.t0 + shift, ..spec };
        let a = step_metrics(spec, &t, &y, &u);
        let b = step_metrics(shifted, &ts, &y, &u);
        // Only the rounding of t + shift differs (|t| < 250, dt >= 1e-3):
        // ~1e-13 s per time, ~1e-10 relative per interval.
        for ((key, x), (_, z)) in a.named().into_iter().zip(b.named()) {
            match (x, z) {
                (Ok(p), Ok(q)) => prop_assert!(
                    (p - q).abs() <= 1e-9 + 1e-8 * p.abs(), "{key}: {p} vs {q}"),
                // No sample at/after t0 at all: "diverged" at t0.
                (Err(Missing::Diverged { t_s: p }), Err(Missing::Diverged { t_s: q })) => {
                    prop_assert!(((p - spec.t0) - (q - shifted.t0)).abs() <= 1e-9)
                }
                (p, q) => prop_assert_eq!(p, q, "{}", key),
            }
        }
        prop_assert!((a.window_s - b.window_s).abs() <= 1e-9);
        prop_assert_eq!(a.rise_progress, b.rise_progress);
        prop_assert_eq!(a.final_error, b.final_error);
        prop_assert_eq!(a.diverged_at_s.is_some(), b.diverged_at_s.is_some());
    }
}

/// A deviation pulse e(t) = c (t/tau) exp(1 - t/tau) from t_d: peak c at
/// tau, IAE c e tau, ITAE 2 c e tau^2 (integrals over [0, inf), the tail
/// beyond the window below 1e-12), recovery where e falls back to 0.02 A.
#[test]
fn regulation_metrics_of_a_known_deviation() {
    let (t_d, c, tau, a, window) = (0.5, 0.05, 0.3, 0.2, 30.0);
    let e = |t: f64| c * (t / tau) * (1.0 - t / tau).exp();
    let mut acc = StepAccumulator::regulation(t_d, 0.0, a).with_window_end(t_d + window);
    let n = (window / DT).round() as usize;
    // Samples before t_d are not measured.
    acc.push(0.0, 0.0, 0.0);
    for k in 0..=n {
        let t = k as f64 * DT;
        acc.push(t_d + t, e(t), 0.0);
    }
    let m = RegulationMetrics::of(&acc.finish());
    let expect = |got: Metric, want: f64, tol: f64, what: &str| {
        let got = got.unwrap();
        assert!((got - want).abs() <= tol, "{what}: {got} vs {want}");
    };
    let euler = std::f64::consts::E;
    expect(m.peak_deviation, c, 1e-9, "peak");
    expect(m.peak_deviation_pct, 100.0 * c / a, 1e-6, "peak %");
    expect(m.peak_time_s, tau, DT / 2.0, "peak time");
    expect(m.iae, c * euler * tau, 1e-8, "IAE");
    expect(m.itae, 2.0 * c * euler * tau * tau, 1e-8, "ITAE");
    // The falling crossing of 0.02 A, by bisection on the closed form.
    let level = 0.02 * a;
    let (mut lo, mut hi) = (tau, 20.0 * tau);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if e(mid) > level { lo = mid } else { hi = mid }
    }
    expect(m.recovery_time_s, lo, 1e-7, "recovery");
    expect(m.final_error, e(window) / a, 1e-12, "final error");
    // 4c: J_reg = t_rec + peak %/20 + ITAE/A.
    let j = regulation_cost(&m, &CostWeights::default());
    let want = lo + 100.0 * c / a / 20.0 + 2.0 * c * euler * tau * tau / a;
    assert!((j - want).abs() < 1e-6, "{j} vs {want}");
}

/// Never outside the band: recovered at once; outside at the end: the 4c
/// fallback T_w (1 + min(10, final/0.02 - 1)); diverged: as in 4b.
#[test]
fn regulation_fallbacks() {
    let w = CostWeights::default();
    let run = |e: &dyn Fn(f64) -> f64| {
        let mut acc = StepAccumulator::regulation(1.0, 0.0, 0.5).with_window_end(9.0);
        for k in 0..=8000 {
            let t = k as f64 * 1e-3;
            acc.push(1.0 + t, e(t), 0.0);
        }
        acc
    };
    let inside = RegulationMetrics::of(&run(&|t| 0.005 * (-t).exp()).finish());
    assert_eq!(inside.recovery_time_s, Ok(0.0));
    // A sustained 10 % offset: final error 0.1, never recovered.
    let offset = RegulationMetrics::of(&run(&|t| 0.05 * (1.0 - (-10.0 * t).exp())).finish());
    let final_error = offset.final_error.unwrap();
    assert!(matches!(
        offset.recovery_time_s,
        Err(Missing::NeverRecovered { .. })
    ));
    let itae = offset.itae.unwrap();
    let want = 8.0 * (1.0 + (final_error / 0.02 - 1.0)) + 10.0 / 20.0 + itae / 0.5;
    assert!((regulation_cost(&offset, &w) - want).abs() < 1e-9);
    // Diverged half-way through the 8 s window: 1000 + 1000 (1 - 0.5).
    let diverged = RegulationMetrics::of(&run(&|t| 0.01 * t).finish_diverged(5.0));
    assert_eq!(regulation_cost(&diverged, &w), 1500.0);
}
