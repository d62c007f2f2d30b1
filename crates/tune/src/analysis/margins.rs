//! Stability margins of a SISO loop L(jw) broken at the plant input: phase
//! margin and crossover, upper and lower gain margins (PID loops around a
//! double integrator are conditionally stable, so the gain may neither grow
//! nor shrink too far), delay margin, and the peak sensitivities
//! Ms = max |1/(1+L)| and Mt = max |L/(1+L)|. Computed on a log frequency grid,
//! with every crossing and peak refined on the exact L.

use nalgebra::Complex;
use quadtune_sim::{CascadeLoopGains, Derivative, PidGains};

/// A log-spaced frequency grid [rad/s].
#[derive(Debug, Clone, PartialEq)]
pub struct FrequencyGrid {
    /// The frequencies, increasing.
    pub w: Vec<f64>,
}

impl FrequencyGrid {
    /// `per_decade` points a decade from `lo` to `hi` rad/s, both included.
    pub fn log(lo: f64, hi: f64, per_decade: usize) -> Self {
        let decades = (hi / lo).log10();
        let n = (decades * per_decade as f64).ceil() as usize + 1;
        let w = (0..n)
            .map(|i| lo * 10f64.powf(decades * i as f64 / (n - 1) as f64))
            .collect();
        Self { w }
    }

    /// The default grid for the loops of a quadrotor: 1e-3 to 1e4 rad/s,
    /// 50 points a decade (the paper's loops cross over at 1-20 rad/s and
    /// their filters sit at 100 rad/s).
    pub fn standard() -> Self {
        Self::log(1e-3, 1e4, 50)
    }
}

/// The margins of one loop. `None` where a margin does not exist (no gain
/// crossover, no phase crossover on that side).
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct Margins {
    /// Smallest phase margin over the gain crossovers [deg].
    pub phase_margin_deg: Option<f64>,
    /// The gain crossover |L| = 1 where that phase margin is [rad/s].
    pub crossover_rad_s: Option<f64>,
    /// Smallest added loop delay that reaches instability [s].
    pub delay_margin_s: Option<f64>,
    /// Factor by which the loop gain may grow before instability.
    pub gain_margin_upper: Option<f64>,
    /// Its phase crossover [rad/s].
    pub gain_margin_upper_freq_rad_s: Option<f64>,
    /// Factor (< 1) to which the loop gain may shrink before instability.
    pub gain_margin_lower: Option<f64>,
    /// Its phase crossover [rad/s].
    pub gain_margin_lower_freq_rad_s: Option<f64>,
    /// Peak sensitivity max |1/(1+L)|.
    #[serde(deserialize_with = "crate::output::gain_file::nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub ms: f64,
    /// Where it peaks [rad/s].
    #[serde(deserialize_with = "crate::output::gain_file::nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub ms_freq_rad_s: f64,
    /// Peak complementary sensitivity max |L/(1+L)|.
    #[serde(deserialize_with = "crate::output::gain_file::nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub mt: f64,
    /// Where it peaks [rad/s].
    #[serde(deserialize_with = "crate::output::gain_file::nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub mt_freq_rad_s: f64,
}

/// The continuous-time PID of spec section 4b, C(jw) = Kp + Ki/(jw) + Kd N jw/(jw + N)
/// (the setpoint weights do not enter the loop).
pub fn pid_response(g: &PidGains, w: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w);
    let derivative = match g.derivative {
        Derivative::Filtered => g.kd * g.n * s / (s + g.n),
        // The loop broken at the plant input sees -Kd y' as Kd s on y.
        Derivative::MeasuredRate => g.kd * s,
    };
    Complex::new(g.kp, 0.0) + g.ki / s + derivative
}

/// The cascade of `docs/cascade.md` as one controller from -y to the plant
/// input, so that its loop broken at the plant input is C(jw) P(jw): with
/// r = 0 the rate setpoint is -P_out y, the rate s y, and
/// `C = A [(K P + K I/s)(P_out + s) + K D s^2 F(s) + FF P_out]`, F the
/// derivative's first-order low-pass (1 when off), A the loop's output unit
/// ([`quadtune_sim::authority`]). The rate limit is left out (a linear model).
pub fn cascade_response(g: &CascadeLoopGains, authority: f64, w: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w);
    let filter = if g.d_cutoff_hz > 0.0 {
        let wc = 2.0 * std::f64::consts::PI * g.d_cutoff_hz;
        wc / (s + wc)
    } else {
        Complex::new(1.0, 0.0)
    };
    let rate = g.k * g.p + g.k * g.i / s;
    authority * (rate * (g.outer_p + s) + g.k * g.d * s * s * filter + g.ff * g.outer_p)
}

/// Phase of `z` plus 180 deg, wrapped to (-180, 180]: the angle from -1 to z.
fn angle_from_minus_one_deg(z: Complex<f64>) -> f64 {
    let mut a = z.arg().to_degrees() + 180.0;
    if a > 180.0 {
        a -= 360.0;
    }
    a
}

/// Bisection on log w for a root of `f` between `lo` and `hi` (f(lo), f(hi) of opposite sign).
fn refine_root(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let (mut a, mut b) = (lo.ln(), hi.ln());
    let fa = f(lo);
    for _ in 0..40 {
        let m = 0.5 * (a + b);
        if (f(m.exp()) > 0.0) == (fa > 0.0) {
            a = m;
        } else {
            b = m;
        }
        if b - a < 1e-11 {
            break;
        }
    }
    (0.5 * (a + b)).exp()
}

/// Golden-section search on log w for the maximum of `f` in [lo, hi].
fn refine_max(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (lo.ln(), hi.ln());
    let mut c = b - r * (b - a);
    let mut d = a + r * (b - a);
    let (mut fc, mut fd) = (f(c.exp()), f(d.exp()));
    for _ in 0..80 {
        if b - a < 1e-8 {
            break;
        }
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c.exp());
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d.exp());
        }
    }
    let (w, v) = if fc > fd {
        (c.exp(), fc)
    } else {
        (d.exp(), fd)
    };
    (w, v)
}

/// The peak of `mag(L)` over the grid, refined around the three highest local maxima.
fn peak(
    grid: &[f64],
    values: &[Complex<f64>],
    l: &dyn Fn(f64) -> Complex<f64>,
    mag: fn(Complex<f64>) -> f64,
) -> (f64, f64) {
    let m: Vec<f64> = values.iter().map(|&z| mag(z)).collect();
    let mut maxima: Vec<usize> = (0..m.len())
        .filter(|&i| (i == 0 || m[i] >= m[i - 1]) && (i + 1 == m.len() || m[i] >= m[i + 1]))
        .collect();
    maxima.sort_by(|&i, &j| m[j].total_cmp(&m[i]));
    let mut best = (grid[0], f64::NEG_INFINITY);
    for &i in maxima.iter().take(3) {
        let (w, v) = if i == 0 || i + 1 == m.len() {
            (grid[i], m[i])
        } else {
            refine_max(grid[i - 1], grid[i + 1], |w| mag(l(w)))
        };
        let (w, v) = if v >= m[i] { (w, v) } else { (grid[i], m[i]) };
        if v > best.1 {
            best = (w, v);
        }
    }
    best
}

/// The margins of the loop `l` evaluated on `grid` (with `values` = L on the
/// grid, so a caller may reuse a cached plant response), refined on `l`.
pub fn margins_on(
    grid: &[f64],
    values: &[Complex<f64>],
    l: &dyn Fn(f64) -> Complex<f64>,
) -> Margins {
    assert_eq!(grid.len(), values.len());
    let mut worst_pm: Option<(f64, f64)> = None;
    let mut delay: Option<f64> = None;
    let mut upper: Option<(f64, f64)> = None;
    let mut lower: Option<(f64, f64)> = None;
    for i in 1..grid.len() {
        let (z0, z1) = (values[i - 1], values[i]);
        let (g0, g1) = (z0.norm().ln(), z1.norm().ln());
        if g0.is_finite() && g1.is_finite() && (g0 > 0.0) != (g1 > 0.0) {
            let wc = refine_root(grid[i - 1], grid[i], |w| l(w).norm().ln());
            let pm = angle_from_minus_one_deg(l(wc));
            if worst_pm.is_none_or(|(p, _)| pm < p) {
                worst_pm = Some((pm, wc));
            }
            let dm = pm.to_radians().rem_euclid(std::f64::consts::TAU) / wc;
            delay = Some(delay.map_or(dm, |d: f64| d.min(dm)));
        }
        if (z0.im > 0.0) != (z1.im > 0.0) && (z0.re < 0.0 || z1.re < 0.0) {
            let w180 = refine_root(grid[i - 1], grid[i], |w| l(w).im);
            let z = l(w180);
            if z.re < 0.0 {
                let k = 1.0 / z.norm();
                if k > 1.0 && upper.is_none_or(|(u, _)| k < u) {
                    upper = Some((k, w180));
                } else if k < 1.0 && lower.is_none_or(|(lo, _)| k > lo) {
                    lower = Some((k, w180));
                }
            }
        }
    }
    let (ms_freq_rad_s, ms) = sensitivity_peak(grid, values, l);
    let (mt_freq_rad_s, mt) = peak(grid, values, l, |z| {
        (z / (Complex::new(1.0, 0.0) + z)).norm()
    });
    Margins {
        phase_margin_deg: worst_pm.map(|p| p.0),
        crossover_rad_s: worst_pm.map(|p| p.1),
        delay_margin_s: delay,
        gain_margin_upper: upper.map(|u| u.0),
        gain_margin_upper_freq_rad_s: upper.map(|u| u.1),
        gain_margin_lower: lower.map(|u| u.0),
        gain_margin_lower_freq_rad_s: lower.map(|u| u.1),
        ms,
        ms_freq_rad_s,
        mt,
        mt_freq_rad_s,
    }
}

/// Ms = max |1/(1 + L)| and where it is, from L on `grid` (`values`),
/// refined on `l`: the same number [`margins_on`] gives, without the rest.
pub fn sensitivity_peak(
    grid: &[f64],
    values: &[Complex<f64>],
    l: &dyn Fn(f64) -> Complex<f64>,
) -> (f64, f64) {
    peak(grid, values, l, |z| {
        1.0 / (Complex::new(1.0, 0.0) + z).norm()
    })
}

/// The margins of `l` on `grid`.
pub fn margins(grid: &FrequencyGrid, l: impl Fn(f64) -> Complex<f64>) -> Margins {
    let values: Vec<Complex<f64>> = grid.w.iter().map(|&w| l(w)).collect();
    margins_on(&grid.w, &values, &l)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn third_order(k: f64) -> impl Fn(f64) -> Complex<f64> {
        move |w| {
            let s = Complex::new(0.0, w);
            k / (s * (s + 1.0) * (s + 2.0))
        }
    }

    #[test]
    fn textbook_third_order_loop() {
        // L = K / (s (s+1) (s+2)): phase -180 deg at w = sqrt(2), where |L| = K/6.
        let grid = FrequencyGrid::log(1e-3, 1e3, 50);
        let m = margins(&grid, third_order(1.0));
        assert!((m.gain_margin_upper.unwrap() - 6.0).abs() < 1e-8);
        assert!((m.gain_margin_upper_freq_rad_s.unwrap() - 2f64.sqrt()).abs() < 1e-8);
        assert_eq!(m.gain_margin_lower, None);
        // K = 1: |L| = 1 at w^2 (w^2 + 1)(w^2 + 4) = 1, w = 0.4457; PM = 53.4 deg.
        let wc = m.crossover_rad_s.unwrap();
        assert!((wc * wc * (wc * wc + 1.0) * (wc * wc + 4.0) - 1.0).abs() < 1e-9);
        let pm = 180.0 - 90.0 - wc.atan().to_degrees() - (wc / 2.0).atan().to_degrees();
        assert!((m.phase_margin_deg.unwrap() - pm).abs() < 1e-8);
        assert!((pm - 53.4).abs() < 0.05, "{pm}");
        assert!((m.delay_margin_s.unwrap() - pm.to_radians() / wc).abs() < 1e-8);
        let m3 = margins(&grid, third_order(3.0));
        assert!((m3.gain_margin_upper.unwrap() - 2.0).abs() < 1e-8);
    }

    #[test]
    fn first_order_loop_has_closed_form_peaks() {
        // L = k/(s + a): S = (s + a)/(s + a + k) peaks at w -> inf with |S| -> 1,
        // T = k/(s + a + k) peaks at w = 0 with |T| = k/(a + k); no crossing of -1 ever.
        let (k, a) = (4.0, 1.0);
        let m = margins(&FrequencyGrid::log(1e-3, 1e5, 50), |w| {
            k / (Complex::new(a, w))
        });
        assert!((m.mt - k / (a + k)).abs() < 1e-6);
        assert!((m.ms - 1.0).abs() < 1e-6);
        assert_eq!((m.gain_margin_upper, m.gain_margin_lower), (None, None));
        // Crossover where k^2 = a^2 + w^2, phase -atan(w/a).
        let wc = (k * k - a * a).sqrt();
        assert!((m.crossover_rad_s.unwrap() - wc).abs() < 1e-8);
        assert!(
            (m.phase_margin_deg.unwrap() - (180.0 - (wc / a).atan().to_degrees())).abs() < 1e-8
        );
    }

    #[test]
    fn integrator_with_lag_ms_matches_its_closed_form() {
        // L = 1/(s (s + 1)): S = s (s + 1)/(s^2 + s + 1), T = 1/(s^2 + s + 1),
        // a second-order with zeta = 0.5: max |T| = 1/(2 zeta sqrt(1 - zeta^2)) = 2/sqrt(3).
        let m = margins(&FrequencyGrid::log(1e-3, 1e3, 50), |w| {
            let s = Complex::new(0.0, w);
            1.0 / (s * (s + 1.0))
        });
        assert!((m.mt - 2.0 / 3f64.sqrt()).abs() < 1e-9, "{}", m.mt);
        // T peaks at w = wn sqrt(1 - 2 zeta^2) = 1/sqrt(2).
        assert!(
            (m.mt_freq_rad_s - 0.5f64.sqrt()).abs() < 1e-5,
            "{}",
            m.mt_freq_rad_s
        );
        // |S|^2 = x (1 + x) / ((1 - x)^2 + x) with x = w^2; its derivative
        // vanishes where 1 + 2x - 2x^2 = 0, x = (1 + sqrt 3)/2.
        let w2: f64 = 0.5 * (1.0 + 3f64.sqrt());
        let ms = (w2 * (1.0 + w2) / ((1.0 - w2).powi(2) + w2)).sqrt();
        assert!((m.ms - ms).abs() < 1e-9, "{} vs {ms}", m.ms);
    }
}
