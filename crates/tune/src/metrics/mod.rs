//! Step-response metrics of spec section 4 (rise time, overshoot, settling time,
//! ITAE, IAE, ISE, peak, steady-state error and control effort) and the
//! regulation metrics of section 4c (peak deviation, IAE, ITAE, recovery
//! time, final error), computed streaming by [`StepAccumulator`] so that a
//! rollout need not store its trajectory; [`step_metrics`] is the same
//! computation over stored arrays. Regulation is the same accumulator with
//! y0 = r (the hover reference) and the scale A given: its settling band is
//! the recovery band, its peak the peak deviation, its ITAE the same integral.
//! A metric that does not exist is a [`Missing`] reason, never a NaN: a
//! non-finite sample, or one that would make a running quantity non-finite,
//! counts as a divergence of the rollout at that sample's time.

pub mod cost;
pub mod lanes;
mod regulation;

pub use regulation::RegulationMetrics;

use serde_json::{Map, Value};

/// Rise-time limits as fractions of the step (10-90 %).
const RISE_LO: f64 = 0.1;
const RISE_HI: f64 = 0.9;
/// Half-width of the settling band as a fraction of |A| (spec 4 and 4c):
/// metrics, costs and plots all use this one.
pub const BAND: f64 = 0.02;

/// Why a metric has no value.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Missing {
    /// The response never reached the threshold; `reached` = largest fraction (0..1) of the way to it.
    NeverReached {
        /// The threshold, in percent of the step (90 for the rise time).
        threshold_pct: f64,
        /// Largest fraction (0..1) of the way from y0 to the threshold reached.
        reached: f64,
    },
    /// Still outside the 2 % band at the end; `final_error` = |r - y(T)|/|A|.
    NeverSettled {
        /// |r - y(T)| / |A|.
        final_error: f64,
    },
    /// Still outside the 2 % band of a regulation case at the end.
    NeverRecovered {
        /// |e(T)| / A.
        final_error: f64,
    },
    /// The rollout diverged at `t_s` (absolute simulation time).
    Diverged {
        /// Absolute simulation time of the divergence (s).
        t_s: f64,
    },
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Missing::NeverReached {
                threshold_pct,
                reached,
            } => write!(
                f,
                "never reached {threshold_pct} % of the step (best {:.1} % of the way there)",
                100.0 * reached
            ),
            Missing::NeverSettled { final_error } => write!(
                f,
                "still outside the 2 % band at the end (final error {:.1} % of the step)",
                100.0 * final_error
            ),
            Missing::NeverRecovered { final_error } => write!(
                f,
                "not back within 2 % of the scale at the end (final error {:.1} %)",
                100.0 * final_error
            ),
            Missing::Diverged { t_s } => write!(f, "the rollout diverged at t = {t_s:.4} s"),
        }
    }
}

/// A metric's value, or why it has none.
pub type Metric = Result<f64, Missing>;

/// A step of the reference from `y0` to `r` at time `t0` (s); the amplitude
/// A = r - y0 must be finite and non-zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSpec {
    /// Absolute time of the step (s).
    pub t0: f64,
    /// Output (and reference) before the step.
    pub y0: f64,
    /// Reference after the step.
    pub r: f64,
}

/// One accepted sample at or after t0, with its normalised values.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    u: f64,
    /// Progress (y - y0)/A: 0 before the step, 1 at the reference.
    s: f64,
    /// Signed error (y - r)/A = s - 1, computed from y directly.
    d: f64,
    /// |r - y|.
    e: f64,
}

/// Streaming accumulator of step-response metrics: push samples in time
/// order; samples with t < t0 are ignored (except that a non-finite one still
/// counts as a divergence). Holds a fixed set of scalars, no heap allocation.
#[derive(Debug, Clone)]
pub struct StepAccumulator {
    spec: StepSpec,
    amp: f64,
    /// Planned end of the rollout, used as T for a diverged rollout.
    window_end: Option<f64>,
    /// Largest finite time pushed so far (any sample, also after a divergence).
    latest_t: Option<f64>,
    /// Last accepted sample (t >= t0, before any divergence).
    prev: Option<Sample>,
    t_lo: Option<f64>,
    t_hi: Option<f64>,
    /// Largest progress s seen (may be negative).
    max_s: f64,
    /// Largest (y - r)/A seen.
    max_d: f64,
    peak: f64,
    peak_t: f64,
    /// Time of the last crossing back into the settling band.
    settle_t: Option<f64>,
    itae: f64,
    iae: f64,
    ise: f64,
    effort: f64,
    diverged_at: Option<f64>,
}

impl StepAccumulator {
    /// An empty accumulator for the step `spec`.
    ///
    /// # Panics
    /// If `spec.t0` is not finite or A = r - y0 is zero or not finite.
    pub fn new(spec: StepSpec) -> Self {
        Self::with_amplitude(spec, spec.r - spec.y0)
    }

    /// An accumulator of the regulation metrics of spec 4c: the output held
    /// at `r` from `t_d` on, deviations measured in units of `scale` (A).
    ///
    /// # Panics
    /// If `t_d` is not finite or `scale` is zero or not finite.
    pub fn regulation(t_d: f64, r: f64, scale: f64) -> Self {
        Self::with_amplitude(StepSpec { t0: t_d, y0: r, r }, scale.abs())
    }

    fn with_amplitude(spec: StepSpec, amp: f64) -> Self {
        assert!(
            spec.t0.is_finite() && amp.is_finite() && amp != 0.0,
            "StepSpec needs a finite t0 and a finite non-zero amplitude, got {spec:?}, A = {amp}"
        );
        Self {
            spec,
            amp,
            window_end: None,
            latest_t: None,
            prev: None,
            t_lo: None,
            t_hi: None,
            max_s: f64::NEG_INFINITY,
            max_d: f64::NEG_INFINITY,
            peak: 0.0,
            peak_t: 0.0,
            settle_t: None,
            itae: 0.0,
            iae: 0.0,
            ise: 0.0,
            effort: 0.0,
            diverged_at: None,
        }
    }

    /// Sets the planned end time T of the rollout (absolute, s). A diverged
    /// rollout then gets `window_s` = T - t0 (so that the cost's diverged
    /// penalty grades how early it diverged) even if its samples stop at the
    /// divergence; a rollout that runs to its end still uses its last sample.
    pub fn with_window_end(mut self, t_end_s: f64) -> Self {
        self.window_end = t_end_s.is_finite().then_some(t_end_s);
        self
    }

    /// The step this accumulator measures.
    pub fn spec(&self) -> StepSpec {
        self.spec
    }

    /// Whether a non-finite (or overflowing) sample has been pushed; its time
    /// if so.
    pub fn diverged_at(&self) -> Option<f64> {
        self.diverged_at
    }

    /// One sample: time t (s), the axis output y, and the axis loop output u held constant (zero-order hold) from t to the next sample.
    ///
    /// Times must be non-decreasing: a sample earlier than the last accepted
    /// one is ignored. A non-finite t, y or u, or a sample that would make a
    /// running quantity non-finite, marks the rollout diverged at t (at the
    /// latest finite time pushed if t itself is not finite); later samples
    /// only extend the window.
    #[inline(always)]
    pub fn push(&mut self, t: f64, y: f64, u: f64) {
        if !t.is_finite() {
            self.diverge(self.latest_t.unwrap_or(self.spec.t0));
            return;
        }
        self.latest_t = Some(self.latest_t.map_or(t, |l| l.max(t)));
        if self.diverged_at.is_some() {
            return;
        }
        if !(y.is_finite() && u.is_finite()) {
            self.diverge(t);
            return;
        }
        if t < self.spec.t0 || self.prev.is_some_and(|p| t < p.t) {
            return;
        }
        let s = (y - self.spec.y0) / self.amp;
        let d = (y - self.spec.r) / self.amp;
        if !(s.is_finite() && d.is_finite()) {
            self.diverge(t);
            return;
        }
        let cur = Sample {
            t,
            u,
            s,
            d,
            e: (self.spec.r - y).abs(),
        };
        if !self.accept(cur, (y - self.spec.y0).abs()) {
            self.diverge(t);
        }
    }

    fn diverge(&mut self, t: f64) {
        if self.diverged_at.is_none() {
            self.diverged_at = Some(t);
        }
    }

    /// Folds `cur` into the running quantities; false (and nothing changed)
    /// if any of them would become non-finite.
    /// `dev` = |y - y0|.
    #[inline(always)]
    fn accept(&mut self, cur: Sample, dev: f64) -> bool {
        let t0 = self.spec.t0;
        let e = cur.e;
        let (mut itae, mut iae, mut ise, mut effort) = (self.itae, self.iae, self.ise, self.effort);
        let (mut t_lo, mut t_hi, mut settle_t) = (self.t_lo, self.t_hi, self.settle_t);
        match self.prev {
            None => {
                // First sample at/after t0: a threshold already passed is crossed here.
                if cur.s >= RISE_LO {
                    t_lo = Some(cur.t);
                }
                if cur.s >= RISE_HI {
                    t_hi = Some(cur.t);
                }
            }
            Some(p) => {
                let dt = cur.t - p.t;
                let ep = p.e;
                itae += 0.5 * dt * ((p.t - t0) * ep + (cur.t - t0) * e);
                iae += 0.5 * dt * (ep + e);
                ise += 0.5 * dt * (ep * ep + e * e);
                effort += p.u * p.u * dt;
                if t_lo.is_none() && cur.s >= RISE_LO {
                    t_lo = Some(crossing(p.t, p.s, cur.t, cur.s, RISE_LO));
                }
                if t_hi.is_none() && cur.s >= RISE_HI {
                    t_hi = Some(crossing(p.t, p.s, cur.t, cur.s, RISE_HI));
                }
                if p.d.abs() > BAND && cur.d.abs() <= BAND {
                    let edge = BAND.copysign(p.d);
                    settle_t = Some(crossing(p.t, p.d, cur.t, cur.d, edge));
                }
            }
        }
        // `&`, not `&&`: one branch for all of them.
        let finite = itae.is_finite()
            & iae.is_finite()
            & ise.is_finite()
            & effort.is_finite()
            & (cur.t - t0).is_finite()
            & t_lo.is_none_or(f64::is_finite)
            & t_hi.is_none_or(f64::is_finite)
            & settle_t.is_none_or(f64::is_finite)
            & dev.is_finite()
            & e.is_finite();
        if !finite {
            return false;
        }
        (self.itae, self.iae, self.ise, self.effort) = (itae, iae, ise, effort);
        (self.t_lo, self.t_hi, self.settle_t) = (t_lo, t_hi, settle_t);
        self.max_s = self.max_s.max(cur.s);
        self.max_d = self.max_d.max(cur.d);
        if self.prev.is_none() || dev > self.peak {
            self.peak = dev;
            self.peak_t = cur.t - t0;
        }
        self.prev = Some(cur);
        true
    }

    fn rise_progress(&self) -> f64 {
        if self.max_s.is_finite() {
            (self.max_s / RISE_HI).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// |r - y| / |A| of the last accepted sample; 1 (y taken as y0) if there is none.
    fn final_error(&self) -> f64 {
        self.prev.map_or(1.0, |p| p.d.abs())
    }

    /// Floors of the metrics the costs weigh, from the samples so far: however
    /// the rollout goes on, each final value (or the cost's fallback for it)
    /// is at least its floor ([`cost::step_cost_floor`] and
    /// [`cost::regulation_cost_floor`] turn them into cost floors).
    pub fn floor(&self) -> MetricFloor {
        let t0 = self.spec.t0;
        let Some(last) = self.prev.filter(|_| self.diverged_at.is_none()) else {
            return MetricFloor {
                diverged: self.diverged_at.is_some(),
                amplitude: self.amp,
                ..MetricFloor::default()
            };
        };
        // A threshold not yet crossed is crossed at or after the last
        // sample, or never (and its fallback is at least the window).
        let rise_s = match (self.t_lo, self.t_hi) {
            (Some(lo), Some(hi)) => hi - lo,
            (Some(lo), None) => (last.t - lo).max(0.0),
            _ => 0.0,
        };
        let settling_s = if last.d.abs() > BAND {
            last.t - t0
        } else {
            self.settle_t.map_or(0.0, |ts| ts - t0)
        };
        MetricFloor {
            diverged: false,
            amplitude: self.amp,
            rise_s,
            settling_s,
            overshoot_pct: 100.0 * self.max_d.max(0.0),
            peak: self.peak,
            itae: self.itae,
            effort: self.effort,
        }
    }

    /// Metrics of a rollout that ran to its end (the last pushed sample is y(T)).
    ///
    /// If a non-finite sample was pushed this is [`Self::finish_diverged`] at
    /// its time; if no sample at or after t0 was pushed there is nothing to
    /// measure and the rollout counts as diverged at t0.
    pub fn finish(&self) -> StepMetrics {
        let Some(last) = self.prev else {
            return self.finish_diverged(self.diverged_at.unwrap_or(self.spec.t0));
        };
        if let Some(t_div) = self.diverged_at {
            return self.finish_diverged(t_div);
        }
        let final_error = self.final_error();
        let rise_progress = self.rise_progress();
        let rise_time_s = match (self.t_lo, self.t_hi) {
            (Some(lo), Some(hi)) => Ok(hi - lo),
            _ => Err(Missing::NeverReached {
                threshold_pct: 100.0 * RISE_HI,
                reached: rise_progress,
            }),
        };
        let settling_time_s = if last.d.abs() > BAND {
            Err(Missing::NeverSettled { final_error })
        } else {
            Ok(self.settle_t.map_or(0.0, |ts| ts - self.spec.t0))
        };
        StepMetrics {
            t0: self.spec.t0,
            amplitude: self.amp,
            window_s: last.t - self.spec.t0,
            diverged_at_s: None,
            rise_time_s,
            overshoot_pct: Ok(100.0 * self.max_d.max(0.0)),
            settling_time_s,
            itae: Ok(self.itae),
            iae: Ok(self.iae),
            ise: Ok(self.ise),
            peak: Ok(self.peak),
            peak_time_s: Ok(self.peak_t),
            steady_state_error: Ok(final_error),
            effort: Ok(self.effort),
            rise_progress,
            final_error,
        }
    }

    /// Metrics of a rollout that diverged at absolute time t_div_s: every metric Err(Missing::Diverged), status diverged.
    ///
    /// If a non-finite sample was pushed earlier than `t_div_s`, its time is
    /// used instead. `window_s` is T - t0 with T the planned end if
    /// [`Self::with_window_end`] set one, else the latest time pushed (at
    /// least 0). `rise_progress` and `final_error` describe the samples before
    /// the divergence.
    pub fn finish_diverged(&self, t_div_s: f64) -> StepMetrics {
        let t_s = match self.diverged_at {
            Some(t) => t.min(t_div_s),
            None => t_div_s,
        };
        let end = self.window_end.or(self.latest_t).unwrap_or(self.spec.t0);
        let miss = Err(Missing::Diverged { t_s });
        StepMetrics {
            t0: self.spec.t0,
            amplitude: self.amp,
            window_s: (end - self.spec.t0).max(0.0),
            diverged_at_s: Some(t_s),
            rise_time_s: miss,
            overshoot_pct: miss,
            settling_time_s: miss,
            itae: miss,
            iae: miss,
            ise: miss,
            peak: miss,
            peak_time_s: miss,
            steady_state_error: miss,
            effort: miss,
            rise_progress: self.rise_progress(),
            final_error: self.final_error(),
        }
    }
}

/// What [`StepAccumulator::floor`] knows of a rollout still flying: each
/// field at most the final metric it bounds (`diverged`: it already has).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MetricFloor {
    /// A non-finite sample was pushed: the rollout's cost is the diverged one.
    pub diverged: bool,
    /// |A|, or the regulation's scale.
    pub amplitude: f64,
    /// Floor of the 10-90 % rise time [s].
    pub rise_s: f64,
    /// Floor of the settling (recovery) time [s].
    pub settling_s: f64,
    /// Overshoot so far [% of |A|].
    pub overshoot_pct: f64,
    /// Largest |y - y0| so far.
    pub peak: f64,
    /// ITAE so far.
    pub itae: f64,
    /// Effort so far.
    pub effort: f64,
}

/// Time at which the linear interpolation between (ta, va) and (tb, vb)
/// reaches `level`, for `va` on one side of it and `vb` at or past it.
fn crossing(ta: f64, va: f64, tb: f64, vb: f64, level: f64) -> f64 {
    let frac = ((level - va) / (vb - va)).clamp(0.0, 1.0);
    if frac.is_finite() {
        ta + frac * (tb - ta)
    } else {
        tb
    }
}

/// Step-response metrics of one stepped axis of one rollout (spec section 4).
/// Times are relative to t0 unless named absolute.
#[derive(Debug, Clone, PartialEq)]
pub struct StepMetrics {
    /// Absolute time of the step (s).
    pub t0: f64,
    /// A = r - y0.
    pub amplitude: f64,
    /// T_w = T - t0 (s), T the time of the last pushed sample (for a diverged
    /// rollout the planned end if one was set).
    pub window_s: f64,
    /// Absolute time of the divergence (s), if the rollout diverged.
    pub diverged_at_s: Option<f64>,
    /// 10-90 % rise time (s).
    pub rise_time_s: Metric,
    /// Overshoot past r, percent of |A|.
    pub overshoot_pct: Metric,
    /// Time after t0 from which y stays within r +/- 2 % |A| (s).
    pub settling_time_s: Metric,
    /// Integral of (t - t0)|r - y| dt.
    pub itae: Metric,
    /// Integral of |r - y| dt.
    pub iae: Metric,
    /// Integral of (r - y)^2 dt.
    pub ise: Metric,
    /// max |y - y0|.
    pub peak: Metric,
    /// Time after t0 at which the peak first occurs (s).
    pub peak_time_s: Metric,
    /// |r - y(T)| / |A|.
    pub steady_state_error: Metric,
    /// Integral of u^2 dt over [t0, T] (zero-order hold).
    pub effort: Metric,
    /// largest fraction (0..1) of the way to 0.9 A reached (for the cost's rise-time fallback)
    pub rise_progress: f64,
    /// |r - y(T)| / |A|
    pub final_error: f64,
}

impl StepMetrics {
    /// The metric JSON object of spec section 6: keys rise_time_s, overshoot_pct, settling_time_s, itae, iae, ise, peak, peak_time_s, steady_state_error, effort (null when missing) plus "missing": {key: reason string} for the missing ones (omit "missing" when none) and "diverged_at_s" when diverged.
    pub fn to_json(&self) -> Value {
        metrics_json(&self.named(), self.diverged_at_s)
    }

    /// The ten metrics with their JSON keys, in the order of spec section 6.
    pub fn named(&self) -> [(&'static str, &Metric); 10] {
        [
            ("rise_time_s", &self.rise_time_s),
            ("overshoot_pct", &self.overshoot_pct),
            ("settling_time_s", &self.settling_time_s),
            ("itae", &self.itae),
            ("iae", &self.iae),
            ("ise", &self.ise),
            ("peak", &self.peak),
            ("peak_time_s", &self.peak_time_s),
            ("steady_state_error", &self.steady_state_error),
            ("effort", &self.effort),
        ]
    }
}

pub(crate) fn metrics_json(named: &[(&'static str, &Metric)], diverged_at_s: Option<f64>) -> Value {
    let mut obj = Map::new();
    let mut missing = Map::new();
    for &(key, metric) in named {
        match metric {
            Ok(v) => obj.insert(key.to_owned(), Value::from(*v)),
            Err(why) => {
                missing.insert(key.to_owned(), Value::String(why.to_string()));
                obj.insert(key.to_owned(), Value::Null)
            }
        };
    }
    if !missing.is_empty() {
        obj.insert("missing".to_owned(), Value::Object(missing));
    }
    if let Some(t) = diverged_at_s {
        obj.insert("diverged_at_s".to_owned(), Value::from(t));
    }
    Value::Object(obj)
}

/// Batch helper over arrays (same results as the accumulator): t, y, u same length.
///
/// # Panics
/// If the lengths differ, or as [`StepAccumulator::new`].
pub fn step_metrics(spec: StepSpec, t: &[f64], y: &[f64], u: &[f64]) -> StepMetrics {
    assert!(
        t.len() == y.len() && t.len() == u.len(),
        "step_metrics: t, y, u lengths differ ({}, {}, {})",
        t.len(),
        y.len(),
        u.len()
    );
    let mut acc = StepAccumulator::new(spec);
    for ((&t, &y), &u) in t.iter().zip(y).zip(u) {
        acc.push(t, y, u);
    }
    acc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    const UNIT: StepSpec = StepSpec {
        t0: 0.0,
        y0: 0.0,
        r: 1.0,
    };

    #[test]
    fn crossing_interpolates_linearly() {
        assert_eq!(crossing(1.0, 0.0, 2.0, 1.0, 0.25), 1.25);
        assert_eq!(crossing(0.0, 0.5, 1.0, 0.0, 0.1), 0.8);
        // Degenerate interval: the later sample.
        assert_eq!(crossing(1.0, 0.2, 1.0, 0.2, 0.2), 1.0);
    }

    #[test]
    fn rise_crossings_between_samples() {
        // y goes 0 -> 1 linearly over [0, 1] in two samples: 10 % at 0.1, 90 % at 0.9.
        let m = step_metrics(UNIT, &[0.0, 1.0], &[0.0, 1.0], &[0.0, 0.0]);
        assert!((m.rise_time_s.unwrap() - 0.8).abs() < 1e-12);
        // Band crossing of the falling edge from above: y 1.5 -> 1.0, band edge 1.02 at 0.96.
        let m = step_metrics(UNIT, &[0.0, 1.0, 2.0], &[0.0, 1.5, 1.0], &[0.0; 3]);
        assert!((m.settling_time_s.unwrap() - 1.96).abs() < 1e-12);
    }

    #[test]
    fn first_sample_past_threshold_crosses_there() {
        let spec = StepSpec { t0: 1.0, ..UNIT };
        // The sample before t0 is ignored: no interpolation from it.
        let m = step_metrics(spec, &[0.5, 1.5, 2.0], &[0.0, 0.95, 1.0], &[0.0; 3]);
        assert_eq!(m.rise_time_s, Ok(0.0));
        assert_eq!(m.peak_time_s, Ok(1.0));
        // Leaves the band upward at 1.5 (y = 0.95 is outside) and re-enters at 0.5 + 0.5 * 0.6.
        assert!((m.settling_time_s.unwrap() - 0.8).abs() < 1e-12);
    }

    #[test]
    fn never_outside_band_settles_at_zero() {
        let m = step_metrics(UNIT, &[0.0, 1.0], &[1.0, 1.01], &[0.0; 2]);
        assert_eq!(m.settling_time_s, Ok(0.0));
    }

    #[test]
    fn empty_is_diverged_at_t0() {
        let acc = StepAccumulator::new(StepSpec { t0: 2.0, ..UNIT });
        let m = acc.finish();
        assert_eq!(m.diverged_at_s, Some(2.0));
        assert_eq!(m.window_s, 0.0);
    }

    #[test]
    fn overflow_counts_as_divergence() {
        let mut acc = StepAccumulator::new(UNIT);
        acc.push(0.0, 0.0, 0.0);
        acc.push(1.0, 1e200, 0.0); // ISE overflows
        acc.push(2.0, 1.0, 0.0);
        let m = acc.finish();
        assert_eq!(m.diverged_at_s, Some(1.0));
        assert_eq!(m.window_s, 2.0);
    }

    #[test]
    fn json_has_nulls_and_reasons() {
        let m = step_metrics(UNIT, &[0.0, 1.0], &[0.0, 0.5], &[1.0, 1.0]);
        let j = m.to_json();
        assert!(j["rise_time_s"].is_null());
        assert!(j["settling_time_s"].is_null());
        assert_eq!(j["effort"], 1.0);
        let reason = j["missing"]["rise_time_s"].as_str().unwrap();
        assert!(
            reason.starts_with("never reached 90 % of the step"),
            "{reason}"
        );
        assert!(j.get("diverged_at_s").is_none());
        let j = StepAccumulator::new(UNIT).finish_diverged(0.25).to_json();
        assert_eq!(j["diverged_at_s"], 0.25);
        assert_eq!(j["missing"].as_object().unwrap().len(), 10);
        let ok = step_metrics(UNIT, &[0.0, 1.0], &[1.0, 1.0], &[0.0; 2]).to_json();
        assert!(ok.get("missing").is_none());
    }
}
