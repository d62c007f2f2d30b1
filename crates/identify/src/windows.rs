//! Where a log excites an axis (spec 8): samples where the vehicle is
//! airborne, the allocator delivered the torque setpoint (but for blips of
//! [`SATURATION_S`]) and, over a 0.5 s
//! span, the axis's rate setpoint varies by more than hover's noise moves
//! it and by at least a quarter of the log's strongest variation of it
//! (the torque, in a log without the setpoint), joined across short
//! pauses, widened by a margin, cut at the log's gaps and kept where they
//! last at least [`MIN_WINDOW_S`].

use crate::series::Series;

/// The shortest window used [s].
pub const MIN_WINDOW_S: f64 = 2.0;

/// The span the variation is measured over [s].
pub const SPAN_S: f64 = 0.5;

/// A torque standard deviation above this excites the axis (normalised
/// torque; hover on a noisy gyro stays below 0.01).
pub const TORQUE_STD: f64 = 0.02;

/// A rate-setpoint standard deviation above this excites it [rad/s].
pub const RATE_SETPOINT_STD: f64 = 0.05;

/// Excited stretches closer than this are joined, and each is widened by
/// it on both sides [s].
pub const MARGIN_S: f64 = 0.5;

/// An axis is excited where its variation is at least this fraction of
/// the log's strongest (its 99th percentile over valid samples).
pub const RELATIVE_LEVEL: f64 = 0.25;

/// The allocator may fall short of the torque setpoint this long before
/// a window is cut there [s]: a few samples of a clipped motor barely
/// move the rate, a longer stretch means the logged torque is not the
/// one the vehicle felt.
pub const SATURATION_S: f64 = 0.02;

/// Marks the samples of every run of `achieved == false` longer than
/// `longest` samples.
fn unachieved_runs(achieved: &[bool], longest: usize) -> Vec<bool> {
    let mut out = vec![false; achieved.len()];
    let mut k = 0;
    while k < achieved.len() {
        if achieved[k] {
            k += 1;
            continue;
        }
        let start = k;
        while k < achieved.len() && !achieved[k] {
            k += 1;
        }
        if k - start > longest {
            out[start..k].iter_mut().for_each(|o| *o = true);
        }
    }
    out
}

/// The 99th percentile of `x` where `valid` (0 where none is).
fn percentile_99(x: &[f64], valid: &[bool]) -> f64 {
    let mut v: Vec<f64> = x
        .iter()
        .zip(valid)
        .filter_map(|(&x, &ok)| ok.then_some(x))
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * 0.99) as usize;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// Most windows kept per axis.
pub const MAX_WINDOWS: usize = quadtune_sim::MAX_WINDOWS;

/// Centred standard deviation of `x` over `2 h + 1` samples (NaN
/// counted as 0; `valid` says where the data are whole).
fn rolling_std(x: &[f64], h: usize) -> Vec<f64> {
    let n = x.len();
    let mut s = vec![0.0; n + 1];
    let mut s2 = vec![0.0; n + 1];
    for (k, &v) in x.iter().enumerate() {
        let v = if v.is_finite() { v } else { 0.0 };
        s[k + 1] = s[k] + v;
        s2[k + 1] = s2[k] + v * v;
    }
    (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(h), (k + h + 1).min(n));
            let m = (b - a) as f64;
            let mean = (s[b] - s[a]) / m;
            ((s2[b] - s2[a]) / m - mean * mean).max(0.0).sqrt()
        })
        .collect()
}

/// The windows of axis `slot` (0 roll, 1 pitch, 2 yaw), as sample ranges
/// `[start, end)`, in time order.
pub fn windows(series: &Series, slot: usize) -> Vec<(usize, usize)> {
    let n = series.t.len();
    let fs = series.rate_hz;
    let h = ((SPAN_S * fs) / 2.0).round() as usize;
    let torque = &series.torque[slot];
    let rate = &series.rate[slot];
    let torque_std = rolling_std(torque, h);
    let setpoint_std = series
        .rate_setpoint
        .as_ref()
        .map(|sp| rolling_std(&sp[slot], h));
    let short_fall = unachieved_runs(&series.achieved, (SATURATION_S * fs).round() as usize);
    let valid: Vec<bool> = (0..n)
        .map(|k| {
            series.airborne[k]
                && !short_fall[k]
                && torque[k].is_finite()
                && rate[k].is_finite()
                && series
                    .rate_setpoint
                    .as_ref()
                    .is_none_or(|sp| sp[slot][k].is_finite())
        })
        .collect();
    // Where the setpoint is logged it says when the axis was excited on
    // purpose: torque that varies while it does not is the loop rejecting
    // a disturbance (or another axis's coupling) that the fit cannot see.
    // A stretch excited at a small fraction of the log's strongest
    // excitation of the axis is mostly its response to other axes and
    // disturbances, which the fit does not model.
    let (level, floor) = match &setpoint_std {
        Some(s) => (s, RATE_SETPOINT_STD),
        None => (&torque_std, TORQUE_STD),
    };
    let threshold = floor.max(RELATIVE_LEVEL * percentile_99(level, &valid));
    let excited: Vec<bool> = (0..n).map(|k| valid[k] && level[k] > threshold).collect();
    // Runs of excited samples, joined across short pauses.
    let margin = (MARGIN_S * fs).round() as usize;
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < n {
        if !excited[k] {
            k += 1;
            continue;
        }
        let start = k;
        while k < n && excited[k] {
            k += 1;
        }
        match runs.last_mut() {
            Some(last) if start - last.1 <= margin => last.1 = k,
            _ => runs.push((start, k)),
        }
    }
    // Widened into valid samples, cut at gaps and invalid samples.
    let mut out = Vec::new();
    for (a, b) in runs {
        let mut start = a;
        while start > 0 && a - start < margin && valid[start - 1] {
            start -= 1;
        }
        let mut end = b;
        while end < n && end - b < margin && valid[end] {
            end += 1;
        }
        let mut cuts: Vec<usize> = series
            .gaps
            .iter()
            .copied()
            .filter(|&g| g > start && g < end)
            .collect();
        cuts.extend((start..end).filter(|&i| !valid[i]));
        cuts.sort_unstable();
        let mut from = start;
        for c in cuts.into_iter().chain(std::iter::once(end)) {
            let (s, e) = (from, c);
            from = c;
            let piece_start = (s..e).find(|&i| valid[i]).unwrap_or(e);
            if e > piece_start && (e - piece_start) as f64 / fs >= MIN_WINDOW_S {
                out.push((piece_start, e));
            }
        }
    }
    // Widening can make neighbours overlap: join them.
    let mut joined: Vec<(usize, usize)> = Vec::new();
    for w in out {
        match joined.last_mut() {
            Some(last) if w.0 < last.1 => last.1 = last.1.max(w.1),
            _ => joined.push(w),
        }
    }
    joined.truncate(MAX_WINDOWS);
    joined
}
