//! The fit of one axis (spec 8). Each window is cut into segments of
//! [`SEGMENT_S`], dealt in turn into three folds. For a delay d and a
//! motor constant tau the logged rate is linear in E, the bias beta and
//! one initial rate per segment ([`crate::model::regressors`]), so those
//! come from least squares (the initial rates by taking each segment's
//! mean out) and only (d, tau) are searched: every whole delay up to
//! [`MAX_DELAY_S`], tau on a log grid and then by golden section. The
//! held-out segments are then simulated free-running from the logged
//! torque, each from its own initial rate (as MATLAB's `compare`
//! estimates initial conditions), and scored by the NRMSE fit.
//!
//! The model reported is fitted on folds 0 and 1 and judged on fold 2;
//! the same fit is made twice more, holding out fold 0 and then fold 1
//! ([`AxisFit::folds`]): three-fold cross-validation. Three fits on
//! disjoint thirds of the data that agree, each predicting the third it
//! never saw, are the evidence that the data determine the plant.

use crate::model::{GyroFilter, RateModel, regressors};

/// Segment length [s].
pub const SEGMENT_S: f64 = 2.0;

/// Longest delay searched [s].
pub const MAX_DELAY_S: f64 = 0.1;

/// Most delays searched [periods]: [`MAX_DELAY_S`] up to an 8 kHz log;
/// above that rate a delay past this is at the edge, and untrusted. With
/// [`MAX_FIT_SAMPLES`] it bounds a fit's work whatever the log claims.
pub const MAX_DELAY_PERIODS: usize = 800;

/// Most samples an axis is fitted on: the windows' first this many (25 s
/// at 8 kHz, 500 s at 400 Hz); the rest of a longer log adds little.
pub const MAX_FIT_SAMPLES: usize = 200_000;

/// `windows` cut to their first [`MAX_FIT_SAMPLES`] samples.
pub fn at_most_fit_samples(windows: &[(usize, usize)]) -> Vec<(usize, usize)> {
    let mut left = MAX_FIT_SAMPLES;
    let mut out = Vec::new();
    for &(a, b) in windows {
        if left == 0 {
            break;
        }
        let end = b.min(a + left);
        left -= end - a;
        out.push((a, end));
    }
    out
}

/// The tau grid's bounds [s].
pub const TAU_RANGE_S: (f64, f64) = (0.002, 0.4);

/// Samples before a window that the model runs over first, so that its
/// motor and delay line hold the torque's history.
const WARM_UP_S: f64 = 0.25;

/// One fitted axis.
#[derive(Debug, Clone)]
pub struct AxisFit {
    /// The model (fitted on folds 0 and 1).
    pub model: RateModel,
    /// NRMSE fit on the held-out segments (fold 2) [%]; NaN where the
    /// data held a non-finite value.
    pub fit_pct: f64,
    /// NRMSE fit on the segments it was fitted on [%].
    pub train_fit_pct: f64,
    /// The held-out segments: (sample index, logged rate, model rate).
    pub held_out: Vec<Vec<(usize, f64, f64)>>,
    /// Samples fitted on and held out.
    pub samples: (usize, usize),
    /// tau came out at an end of its range.
    pub tau_at_bound: bool,
    /// The delay came out at the longest searched ([`MAX_DELAY_S`]).
    pub delay_at_bound: bool,
    /// The longest delay searched [periods].
    pub max_delay: usize,
    /// The three cross-validation fits, by held-out fold (the third is
    /// [`AxisFit::model`]'s own).
    pub folds: [FoldFit; 3],
}

/// One cross-validation fit: the model fitted with fold `held_out`
/// left out, and its NRMSE fit on that fold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoldFit {
    /// The fold held out.
    pub held_out: usize,
    /// The model fitted on the other two.
    pub model: RateModel,
    /// Its fit on the fold held out [%].
    pub fit_pct: f64,
}

/// A stretch of samples: the model runs over `run`, the data are `data`.
#[derive(Debug, Clone, Copy)]
struct Segment {
    run_start: usize,
    data: (usize, usize),
    held_out: bool,
}

/// The segments of `windows`, each with its warm-up: up to [`WARM_UP_S`]
/// before it, but never over a non-finite torque sample (the windows
/// themselves hold none; the warm-up may reach outside them).
fn segments(u: &[f64], windows: &[(usize, usize)], fs: f64) -> Vec<Segment> {
    let total: usize = windows.iter().map(|w| w.1 - w.0).sum();
    // At least three segments, so that one is held out.
    let len = ((SEGMENT_S * fs) as usize).min(total / 3).max(1);
    let warm = (WARM_UP_S * fs) as usize;
    let mut out = Vec::new();
    for &(a, b) in windows {
        let count = ((b - a) / len).max(1);
        for j in 0..count {
            let s = a + j * len;
            let e = if j + 1 == count { b } else { s + len };
            let mut run_start = s;
            while run_start > 0 && s - run_start < warm && u[run_start - 1].is_finite() {
                run_start -= 1;
            }
            out.push(Segment {
                run_start,
                data: (s, e),
                held_out: false,
            });
        }
    }
    out
}

/// Marks fold `fold` (every third segment from the `fold`-th) held out.
fn hold_out(segs: &mut [Segment], fold: usize) {
    for (j, s) in segs.iter_mut().enumerate() {
        s.held_out = j % FOLDS == fold;
    }
}

/// The folds of the cross-validation.
pub const FOLDS: usize = 3;

/// Sums over the fit segments of the demeaned products of y, z and r.
#[derive(Debug, Default, Clone, Copy)]
struct Normal {
    zz: f64,
    zr: f64,
    rr: f64,
    zy: f64,
    ry: f64,
    yy: f64,
}

impl Normal {
    fn add(&mut self, y: &[f64], z: &[f64], r: &[f64]) {
        let n = y.len() as f64;
        let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
        let (my, mz, mr) = (mean(y), mean(z), mean(r));
        for k in 0..y.len() {
            let (yy, zz, rr) = (y[k] - my, z[k] - mz, r[k] - mr);
            self.zz += zz * zz;
            self.zr += zz * rr;
            self.rr += rr * rr;
            self.zy += zz * yy;
            self.ry += rr * yy;
            self.yy += yy * yy;
        }
    }

    /// (E, beta, residual sum of squares).
    fn solve(&self) -> (f64, f64, f64) {
        let det = self.zz * self.rr - self.zr * self.zr;
        let (e, b) = if det.abs() > 1e-12 * (self.zz * self.rr).max(f64::MIN_POSITIVE) {
            (
                (self.zy * self.rr - self.ry * self.zr) / det,
                (self.ry * self.zz - self.zy * self.zr) / det,
            )
        } else if self.zz > 0.0 {
            (self.zy / self.zz, 0.0)
        } else {
            (0.0, 0.0)
        };
        // A NaN stays NaN (f64::max would make it a perfect fit).
        let sse = self.yy - e * self.zy - b * self.ry;
        (e, b, if sse < 0.0 { 0.0 } else { sse })
    }
}

/// The regressors of every segment for one tau, delay 0.
struct Responses {
    z: Vec<Vec<f64>>,
    r: Vec<Vec<f64>>,
}

fn responses(u: &[f64], segs: &[Segment], ts: f64, tau: f64, gyro: GyroFilter) -> Responses {
    let mut z = Vec::with_capacity(segs.len());
    let mut r = Vec::with_capacity(segs.len());
    for s in segs {
        let (zs, rs) = regressors(&u[s.run_start..s.data.1], ts, tau, 0, gyro);
        z.push(zs);
        r.push(rs);
    }
    Responses { z, r }
}

/// The normal equations of the segments chosen by `held_out` for delay
/// `d`: the delay-0 responses moved by d samples (the model is linear and
/// starts from rest, so a delay is a shift).
fn normal(y: &[f64], segs: &[Segment], resp: &Responses, d: usize, held_out: bool) -> Normal {
    let mut n = Normal::default();
    let mut zbuf = Vec::new();
    for (j, s) in segs
        .iter()
        .enumerate()
        .filter(|(_, s)| s.held_out == held_out)
    {
        let off = s.data.0 - s.run_start;
        let len = s.data.1 - s.data.0;
        zbuf.clear();
        zbuf.extend((0..len).map(|k| {
            let i = off + k;
            if i >= d { resp.z[j][i - d] } else { 0.0 }
        }));
        n.add(&y[s.data.0..s.data.1], &zbuf, &resp.r[j][off..]);
    }
    n
}

/// Fits the axis whose torque is `u` and logged rate `y` over `windows`
/// at `fs` Hz through the gyro filter `gyro`; None where the windows hold
/// too few samples to split.
pub fn fit_axis(
    u: &[f64],
    y: &[f64],
    windows: &[(usize, usize)],
    fs: f64,
    gyro: GyroFilter,
) -> Option<AxisFit> {
    let mut segs = segments(u, windows, fs);
    if segs.len() < FOLDS || segs.iter().any(|s| s.data.1 - s.data.0 < 4) {
        return None;
    }
    // Every whole delay up to MAX_DELAY_S, whatever the log's rate.
    let max_d = ((MAX_DELAY_S * fs).round() as usize).min(MAX_DELAY_PERIODS);
    let mut fold = |held: usize| {
        hold_out(&mut segs, held);
        fit_fold(u, y, &segs, fs, gyro, max_d)
    };
    let (f0, f1, main) = (fold(0), fold(1), fold(2));
    let folds = [(0, &f0), (1, &f1), (2, &main)].map(|(held_out, f)| FoldFit {
        held_out,
        model: f.model,
        fit_pct: f.fit_pct,
    });
    let tau = main.model.tau_s;
    Some(AxisFit {
        model: main.model,
        fit_pct: main.fit_pct,
        train_fit_pct: main.train_fit_pct,
        held_out: main.held_out,
        samples: main.samples,
        tau_at_bound: tau <= TAU_RANGE_S.0 * 1.05 || tau >= TAU_RANGE_S.1 / 1.05,
        delay_at_bound: main.model.delay >= max_d,
        max_delay: max_d,
        folds,
    })
}

/// One fit: on the segments not held out, judged on those held out.
struct Fold {
    model: RateModel,
    fit_pct: f64,
    train_fit_pct: f64,
    held_out: Vec<Vec<(usize, f64, f64)>>,
    samples: (usize, usize),
}

fn fit_fold(
    u: &[f64],
    y: &[f64],
    segs: &[Segment],
    fs: f64,
    gyro: GyroFilter,
    max_d: usize,
) -> Fold {
    let ts = 1.0 / fs;
    let (lo, hi) = (TAU_RANGE_S.0.ln(), TAU_RANGE_S.1.ln());
    const GRID: usize = 24;
    let grid: Vec<f64> = (0..GRID)
        .map(|i| lo + (hi - lo) * i as f64 / (GRID - 1) as f64)
        .collect();
    // sse[i][d]: every delay at every grid point (one response per tau;
    // a delay is a shift of it).
    let sse: Vec<Vec<f64>> = grid
        .iter()
        .map(|&ln_tau| {
            let resp = responses(u, segs, ts, ln_tau.exp(), gyro);
            (0..=max_d)
                .map(|d| normal(y, segs, &resp, d, false).solve().2)
                .collect()
        })
        .collect();
    let at = |ln_tau: f64, d: usize| {
        let resp = responses(u, segs, ts, ln_tau.exp(), gyro);
        normal(y, segs, &resp, d, false).solve().2
    };
    // The three delays whose best grid point is lowest, each refined by
    // golden section on ln tau between that point's neighbours (with the
    // delay held, the error is smooth in tau).
    let mut by_delay: Vec<(f64, usize, usize)> = (0..=max_d)
        .map(|d| {
            let i = (0..GRID)
                .min_by(|&a, &b| sse[a][d].total_cmp(&sse[b][d]))
                .expect("a grid");
            (sse[i][d], d, i)
        })
        .collect();
    by_delay.sort_by(|a, b| a.0.total_cmp(&b.0));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut best_sse, mut tau, mut delay) = (f64::INFINITY, grid[0].exp(), 0);
    for &(grid_sse, d, i) in by_delay.iter().take(3) {
        if grid_sse < best_sse {
            (best_sse, tau, delay) = (grid_sse, grid[i].exp(), d);
        }
        let (mut a, mut b) = (grid[i.saturating_sub(1)], grid[(i + 1).min(GRID - 1)]);
        let (mut c, mut e) = (b - phi * (b - a), a + phi * (b - a));
        let (mut fc, mut fe) = (at(c, d), at(e, d));
        for _ in 0..40 {
            if fc < fe {
                (b, e, fe) = (e, c, fc);
                c = b - phi * (b - a);
                fc = at(c, d);
            } else {
                (a, c, fc) = (c, e, fe);
                e = a + phi * (b - a);
                fe = at(e, d);
            }
        }
        let (x, fx) = if fc < fe { (c, fc) } else { (e, fe) };
        if fx < best_sse {
            (best_sse, tau, delay) = (fx, x.exp(), d);
        }
    }
    let resp = responses(u, segs, ts, tau, gyro);
    let train = normal(y, segs, &resp, delay, false);
    let (e, beta, sse) = train.solve();
    let model = RateModel {
        effectiveness: e,
        tau_s: tau,
        delay,
        bias: beta,
    };
    // Held out: each segment free-running from its own initial rate.
    let mut held_out = Vec::new();
    let (mut num, mut den, mut held_samples, mut train_samples) = (0.0, 0.0, 0, 0);
    for (j, s) in segs.iter().enumerate() {
        let len = s.data.1 - s.data.0;
        if !s.held_out {
            train_samples += len;
            continue;
        }
        held_samples += len;
        let off = s.data.0 - s.run_start;
        let raw: Vec<f64> = (0..len)
            .map(|k| {
                let i = off + k;
                let z = if i >= delay {
                    resp.z[j][i - delay]
                } else {
                    0.0
                };
                e * z + beta * resp.r[j][i]
            })
            .collect();
        let ys = &y[s.data.0..s.data.1];
        let c = ys.iter().zip(&raw).map(|(y, m)| y - m).sum::<f64>() / len as f64;
        let my = ys.iter().sum::<f64>() / len as f64;
        let mut trace = Vec::with_capacity(len);
        for k in 0..len {
            let m = raw[k] + c;
            num += (ys[k] - m).powi(2);
            den += (ys[k] - my).powi(2);
            trace.push((s.data.0 + k, ys[k], m));
        }
        held_out.push(trace);
    }
    Fold {
        model,
        fit_pct: nrmse_fit(num, den),
        train_fit_pct: nrmse_fit(sse, train.yy),
        held_out,
        samples: (train_samples, held_samples),
    }
}

/// `100 (1 - ||y - y_hat|| / ||y - mean(y)||)` from the two sums of
/// squares; 0 where the data do not vary, NaN where either sum is not a
/// number (a non-finite sample reached it: no score at all, not a
/// perfect one).
pub fn nrmse_fit(residual_ss: f64, spread_ss: f64) -> f64 {
    if !(residual_ss.is_finite() && spread_ss.is_finite()) {
        f64::NAN
    } else if spread_ss > 0.0 {
        100.0 * (1.0 - (residual_ss / spread_ss).sqrt())
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fitted samples are bounded: windows past the bound are cut at
    /// it, windows within it kept whole.
    #[test]
    fn an_axis_is_fitted_on_at_most_max_fit_samples() {
        let short = [(10, 2_010), (5_000, 9_000)];
        assert_eq!(at_most_fit_samples(&short), short);
        let long = [(0, 150_000), (200_000, 300_000), (400_000, 500_000)];
        let cut = at_most_fit_samples(&long);
        assert_eq!(cut, [(0, 150_000), (200_000, 250_000)]);
        assert_eq!(
            cut.iter().map(|w| w.1 - w.0).sum::<usize>(),
            MAX_FIT_SAMPLES
        );
    }

    /// Data the model itself makes (a known E, tau, delay, bias and an
    /// offset, no noise) are fitted back: tau by the search, the rest by
    /// least squares, and the held-out fit is perfect.
    #[test]
    fn the_models_own_response_is_fitted_back() {
        let fs = 400.0;
        let gyro = GyroFilter::new(fs, 40.0);
        let u: Vec<f64> = (0..4800)
            .map(|k| {
                let t = k as f64 / fs;
                0.1 * (3.0 * t).sin() + 0.05 * (17.0 * t).sin().signum()
            })
            .collect();
        let (z, r) = regressors(&u, 1.0 / fs, 0.031, 0, gyro);
        let d = 3;
        let y: Vec<f64> = (0..u.len())
            .map(|k| {
                let zk = if k >= d { z[k - d] } else { 0.0 };
                120.0 * zk - 0.4 * r[k] + 0.2
            })
            .collect();
        let f = fit_axis(&u, &y, &[(200, 4800)], fs, gyro).unwrap();
        assert_eq!(f.model.delay, d);
        assert!(
            (f.model.tau_s / 0.031 - 1.0).abs() < 1e-4,
            "{}",
            f.model.tau_s
        );
        assert!((f.model.effectiveness / 120.0 - 1.0).abs() < 1e-4);
        assert!((f.model.bias + 0.4).abs() < 1e-3, "{}", f.model.bias);
        assert!(f.fit_pct > 99.9, "{}", f.fit_pct);
    }
}
