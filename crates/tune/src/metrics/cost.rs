//! The default tuning costs: spec 4b's weighted sum of rise time, settling
//! time, overshoot and ITAE (and optionally control effort) of one stepped
//! axis of one rollout, and spec 4c's regulation cost of recovery time, peak
//! deviation and ITAE, each with finite fallbacks for missing metrics and a
//! penalty for diverged rollouts, so that every rollout has a finite cost.

use crate::metrics::{BAND, MetricFloor, Missing, RegulationMetrics, StepMetrics};

/// Base of the diverged penalty: J = DIVERGED_BASE + DIVERGED_BASE (1 - f).
pub const DIVERGED_BASE: f64 = 1000.0;
/// Cap of the settling-time fallback's error factor.
const SETTLE_CAP: f64 = 10.0;

/// Weights of the default cost J = w_rise t_r + w_settle t_s + w_overshoot OS + w_itae ITAE/|A| (+ w_effort * effort), spec 4b.
/// The regulation cost of 4c weighs its recovery time by `settling`, its
/// peak deviation [% of A] by `overshoot` and ITAE/A by `itae`.
///
/// Deserialises strictly (unknown fields refused); absent fields take their
/// default. A zero weight drops its term, missing metric or not.
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct CostWeights {
    /// Weight of the rise time t_r (1/s); default 1.
    pub rise: f64,
    /// Weight of the settling time t_s (1/s); default 1.
    pub settling: f64,
    /// Weight of the overshoot in percent; default 1/20 = 0.05.
    pub overshoot: f64,
    /// Weight of ITAE/|A| (1/s^2); default 1.
    pub itae: f64,
    /// Weight of the control effort (integral of u^2 dt); default 0.
    pub effort: f64,
}

impl Default for CostWeights {
    /// The spec 4b defaults: J = t_r + t_s + OS/20 + ITAE/|A|.
    fn default() -> Self {
        Self {
            rise: 1.0,
            settling: 1.0,
            overshoot: 0.05,
            itae: 1.0,
            effort: 0.0,
        }
    }
}

/// The diverged penalty 1000 + 1000 (1 - clamp((t_div - t0)/T_w, 0, 1)):
/// between 1000 (diverged at the end of the window) and 2000 (at the step);
/// 2000 if the fraction is NaN (e.g. t_div = t0 with T_w = 0).
pub fn diverged_cost(t_div_s: f64, t0: f64, window_s: f64) -> f64 {
    let f = (t_div_s - t0) / window_s;
    let f = if f.is_nan() { 0.0 } else { f.clamp(0.0, 1.0) };
    DIVERGED_BASE + DIVERGED_BASE * (1.0 - f)
}

/// The default cost of one stepped axis of one rollout (spec 4b), always finite.
///
/// Fallbacks: a rise time never reached costs T_w (2 - p) with p =
/// `rise_progress`; a settling time not reached by T costs
/// T_w (1 + min(10, max(0, final_error/0.02 - 1))). A diverged rollout (or any
/// metric missing because of a divergence) costs [`diverged_cost`]; a cost
/// that would otherwise be non-finite (non-finite weights, a weighted metric
/// missing for another reason, overflow) costs the largest penalty, 2000.
pub fn step_cost(m: &StepMetrics, w: &CostWeights) -> f64 {
    if let Some(t_div) = diverged_at(m) {
        return diverged_cost(t_div, m.t0, m.window_s);
    }
    let tw = m.window_s;
    let t_r = match m.rise_time_s {
        Ok(v) => v,
        Err(Missing::NeverReached { .. }) => tw * (2.0 - m.rise_progress.clamp(0.0, 1.0)),
        Err(_) => f64::NAN,
    };
    let t_s = match m.settling_time_s {
        Ok(v) => v,
        Err(Missing::NeverSettled { .. }) => unsettled_time(tw, m.final_error),
        Err(_) => f64::NAN,
    };
    let value = |x: &crate::metrics::Metric| x.unwrap_or(f64::NAN);
    let terms = [
        (w.rise, t_r),
        (w.settling, t_s),
        (w.overshoot, value(&m.overshoot_pct)),
        (w.itae, value(&m.itae) / m.amplitude.abs()),
        (w.effort, value(&m.effort)),
    ];
    weighted_sum(&terms)
}

/// The time-to-band fallback of 4b and 4c for a response still outside the
/// 2 % band at the end: T_w (1 + min(10, max(0, final_error/0.02 - 1))).
fn unsettled_time(window_s: f64, final_error: f64) -> f64 {
    window_s * (1.0 + (final_error / BAND - 1.0).clamp(0.0, SETTLE_CAP))
}

/// The regulation cost of one rollout (spec 4c), always finite:
/// J_reg = t_rec + peak_pct/20 + ITAE/A with the default weights, t_rec
/// falling back as 4b's settling time when the loop has not recovered at T,
/// and a diverged rollout scored as in 4b.
pub fn regulation_cost(m: &RegulationMetrics, w: &CostWeights) -> f64 {
    if let Some(t_div) = m.diverged_at_s {
        return diverged_cost(t_div, m.t_d, m.window_s);
    }
    let t_rec = match m.recovery_time_s {
        Ok(v) => v,
        Err(Missing::NeverRecovered { final_error }) => unsettled_time(m.window_s, final_error),
        Err(_) => f64::NAN,
    };
    let value = |x: &crate::metrics::Metric| x.unwrap_or(f64::NAN);
    let terms = [
        (w.settling, t_rec),
        (w.overshoot, value(&m.peak_deviation_pct)),
        (w.itae, value(&m.itae) / m.scale),
    ];
    weighted_sum(&terms)
}

/// A floor of [`step_cost`] for a rollout still flying, from its metric
/// floors: its terms are the cost's, each at its floor and summed in the
/// same order (so rounding cannot lift it past the final cost), and never
/// above the diverged penalty's least value, for a rollout that may yet
/// diverge.
pub fn step_cost_floor(f: &MetricFloor, w: &CostWeights) -> f64 {
    if f.diverged {
        return DIVERGED_BASE;
    }
    let terms = [
        (w.rise, f.rise_s),
        (w.settling, f.settling_s),
        (w.overshoot, f.overshoot_pct),
        (w.itae, f.itae / f.amplitude.abs()),
        (w.effort, f.effort),
    ];
    weighted_sum(&terms).min(DIVERGED_BASE)
}

/// A floor of [`regulation_cost`] for a rollout still flying, as
/// [`step_cost_floor`] is of the step cost.
pub fn regulation_cost_floor(f: &MetricFloor, w: &CostWeights) -> f64 {
    if f.diverged {
        return DIVERGED_BASE;
    }
    let scale = f.amplitude.abs();
    let terms = [
        (w.settling, f.settling_s),
        (w.overshoot, 100.0 * f.peak / scale),
        (w.itae, f.itae / scale),
    ];
    weighted_sum(&terms).min(DIVERGED_BASE)
}

/// The sum of the weighted terms with a non-zero weight; the largest
/// penalty, 2000, if it is not finite.
fn weighted_sum(terms: &[(f64, f64)]) -> f64 {
    let j: f64 = terms
        .iter()
        .filter(|(wt, _)| *wt != 0.0)
        .map(|(wt, x)| wt * x)
        .sum();
    if j.is_finite() {
        j
    } else {
        2.0 * DIVERGED_BASE
    }
}

/// When the rollout diverged: `diverged_at_s`, or the time of a
/// [`Missing::Diverged`] reason on any metric.
fn diverged_at(m: &StepMetrics) -> Option<f64> {
    m.diverged_at_s.or_else(|| {
        m.named().iter().find_map(|(_, x)| match x {
            Err(Missing::Diverged { t_s }) => Some(*t_s),
            _ => None,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_strict_deserialisation() {
        let w: CostWeights = serde_json::from_str(r#"{"effort": 0.5}"#).unwrap();
        assert_eq!(
            w,
            CostWeights {
                effort: 0.5,
                ..CostWeights::default()
            }
        );
        assert_eq!(CostWeights::default().overshoot, 1.0 / 20.0);
        assert!(serde_json::from_str::<CostWeights>(r#"{"rize": 1}"#).is_err());
    }

    #[test]
    fn diverged_penalty_range() {
        assert_eq!(diverged_cost(0.5, 0.5, 10.0), 2000.0);
        assert_eq!(diverged_cost(10.5, 0.5, 10.0), 1000.0);
        assert_eq!(diverged_cost(5.5, 0.5, 10.0), 1500.0);
        assert_eq!(diverged_cost(0.0, 0.5, 10.0), 2000.0);
        assert_eq!(diverged_cost(1.0, 0.5, 0.0), 1000.0);
        assert_eq!(diverged_cost(0.5, 0.5, 0.0), 2000.0);
        assert_eq!(diverged_cost(f64::NAN, 0.5, 10.0), 2000.0);
    }
}

#[cfg(test)]
mod overshoot_tests {
    use super::*;
    use crate::metrics::{StepSpec, step_metrics};

    #[test]
    fn more_overshoot_costs_more_all_else_equal() {
        // Two responses alike but for a bump above r between 2 and 3 s that
        // stays inside the 2 % band: the larger bump has more overshoot only.
        let t: Vec<f64> = (0..=5000).map(|k| k as f64 * 1e-3).collect();
        let response = |bump: f64| -> Vec<f64> {
            t.iter()
                .map(|&t| {
                    let base = 1.0 - (-t / 0.2f64).exp();
                    base + if (2.0..3.0).contains(&t) {
                        bump * (std::f64::consts::PI * (t - 2.0)).sin()
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let u = vec![0.0; t.len()];
        let spec = StepSpec {
            t0: 0.0,
            y0: 0.0,
            r: 1.0,
        };
        let (small, large) = (
            step_metrics(spec, &t, &response(0.005), &u),
            step_metrics(spec, &t, &response(0.015), &u),
        );
        assert!(large.overshoot_pct.unwrap() > small.overshoot_pct.unwrap());
        assert_eq!(large.rise_time_s, small.rise_time_s);
        assert_eq!(large.settling_time_s, small.settling_time_s);
        let w = CostWeights::default();
        assert!(step_cost(&large, &w) > step_cost(&small, &w));
        assert!(step_cost(&large, &w).is_finite());
    }
}
