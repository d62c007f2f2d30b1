//! The regulation metrics of spec 4c: a view of the step accumulator's
//! metrics with y0 = r (the hover reference) and the scale A given.

use serde_json::Value;

use super::{Metric, Missing, StepMetrics, metrics_json};

/// Regulation metrics of one axis of one rollout (spec 4c), relative to t_d:
/// a view of the [`StepMetrics`] of [`StepAccumulator::regulation`].
#[derive(Debug, Clone, PartialEq)]
pub struct RegulationMetrics {
    /// Absolute time of the first disturbance t_d (s).
    pub t_d: f64,
    /// The scale A.
    pub scale: f64,
    /// T_w = T - t_d (s).
    pub window_s: f64,
    /// Absolute time of the divergence (s), if the rollout diverged.
    pub diverged_at_s: Option<f64>,
    /// max |e|, e = y - r.
    pub peak_deviation: Metric,
    /// 100 max |e| / A.
    pub peak_deviation_pct: Metric,
    /// Time after t_d of the peak (s).
    pub peak_time_s: Metric,
    /// Integral of |e| dt over [t_d, T].
    pub iae: Metric,
    /// Integral of (t - t_d)|e| dt over [t_d, T].
    pub itae: Metric,
    /// Time after t_d from which |e| stays within 0.02 A (s).
    pub recovery_time_s: Metric,
    /// |e(T)| / A.
    pub final_error: Metric,
}

impl RegulationMetrics {
    /// The regulation reading of the metrics of [`StepAccumulator::regulation`].
    pub fn of(m: &StepMetrics) -> Self {
        let scale = m.amplitude.abs();
        Self {
            t_d: m.t0,
            scale,
            window_s: m.window_s,
            diverged_at_s: m.diverged_at_s,
            peak_deviation: m.peak,
            peak_deviation_pct: m.peak.map(|p| 100.0 * p / scale),
            peak_time_s: m.peak_time_s,
            iae: m.iae,
            itae: m.itae,
            recovery_time_s: m.settling_time_s.map_err(|why| match why {
                Missing::NeverSettled { final_error } => Missing::NeverRecovered { final_error },
                other => other,
            }),
            final_error: m.steady_state_error,
        }
    }

    /// The seven metrics with their JSON keys, in the order of spec section 6.
    pub fn named(&self) -> [(&'static str, &Metric); 7] {
        [
            ("peak_deviation", &self.peak_deviation),
            ("peak_deviation_pct", &self.peak_deviation_pct),
            ("peak_time_s", &self.peak_time_s),
            ("iae", &self.iae),
            ("itae", &self.itae),
            ("recovery_time_s", &self.recovery_time_s),
            ("final_error", &self.final_error),
        ]
    }

    /// The regulation JSON object of spec section 6 (null when missing, with
    /// reasons under "missing", and "diverged_at_s" when diverged); the
    /// caller adds `cost`.
    pub fn to_json(&self) -> Value {
        metrics_json(&self.named(), self.diverged_at_s)
    }
}
