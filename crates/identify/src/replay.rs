//! The replay of spec 8: the identified plant closed by the log's own
//! rate loop (PX4's rate PID as quadtune's cascade flies it,
//! [`CascadeLoop`], with the D path's and the yaw torque's low-passes and
//! the integrator factor), driven by the logged rate setpoint, the rate
//! passing the logged gyro filter. Each window starts from the logged
//! rate, with the motor and the delay line holding the logged torque and
//! the integrator at the torque the log held at the window's start.

use quadtune_sim::{CascadeLoop, CascadeLoopGains, Lanes, PX4_INTEGRATOR_ZERO_RAD_S};

use crate::fit::nrmse_fit;
use crate::model::{GyroFilter, RateModel};

/// What the replay's loop is made of.
#[derive(Debug, Clone, Copy)]
pub struct ReplayLoop {
    /// The axis's logged rate gains (`outer_p` and `rate_max` unused).
    pub gains: CascadeLoopGains,
    /// The yaw torque's low-pass [Hz] (0: none; roll and pitch have none).
    pub torque_cutoff_hz: f64,
    /// IMU_GYRO_CUTOFF [Hz].
    pub gyro_cutoff_hz: f64,
}

/// The replayed rate over `windows` of the logged setpoint `sp`, logged
/// rate `y` and torque `u`, and its NRMSE fit against `y` [%] (each
/// window's mean taken out of both norms).
pub fn replay(
    model: &RateModel,
    lp: &ReplayLoop,
    fs: f64,
    sp: &[f64],
    y: &[f64],
    u: &[f64],
    windows: &[(usize, usize)],
) -> (f64, Vec<Vec<(usize, f64)>>) {
    let ts = 1.0 / fs;
    let mut gains = lp.gains;
    // The setpoint is logged: the attitude loop is not flown.
    gains.outer_p = 1.0;
    gains.rate_max = f64::MAX;
    let a = (-ts / model.tau_s).exp();
    let lag = model.tau_s * (1.0 - a);
    let alpha = quadtune_sim::alpha(lp.torque_cutoff_hz, ts);
    let (mut num, mut den) = (0.0, 0.0);
    let mut traces = Vec::new();
    let mut ring = vec![0.0; model.delay];
    for &(start, end) in windows {
        let u0 = u[start];
        let mut omega = y[start];
        let mut gyro = GyroFilter::new(fs, lp.gyro_cutoff_hz);
        // The filter at rest on the starting rate (a second of it, at
        // most 10,000 samples: far longer than it takes to settle).
        for _ in 0..(fs as usize).clamp(10, 10_000) {
            gyro.apply(omega);
        }
        let mut m = u0;
        for (i, slot) in ring.iter_mut().enumerate() {
            // ring[i] is the command of i + 1 periods before.
            // (A sample before the window may be non-finite: the window
            // starts after it.)
            *slot = start
                .checked_sub(i + 1)
                .map(|k| u[k])
                .filter(|v| v.is_finite())
                .unwrap_or(u0);
        }
        let mut control = CascadeLoop::lanes(&[gains], 1.0, ts, false)
            .with_integrator_factor(PX4_INTEGRATOR_ZERO_RAD_S)
            .with_integral(Lanes([u0]));
        let mut torque = u0;
        let mean = y[start..end].iter().sum::<f64>() / (end - start) as f64;
        let mut trace = Vec::with_capacity(end - start);
        let mut m_err = 0.0;
        let mut m_spread = 0.0;
        for k in start..end {
            let measured = gyro.apply(omega);
            let out = control.output_lanes(Lanes([sp[k]]), Lanes([0.0]), Lanes([measured]));
            control.advance_integral_lanes(out.rate_error, Lanes([0.0]));
            torque += alpha * (out.u.0[0] - torque);
            let v = if ring.is_empty() {
                torque
            } else {
                let v = ring[ring.len() - 1];
                ring.rotate_right(1);
                ring[0] = torque;
                v
            };
            omega += model.effectiveness * (v * ts + (m - v) * lag) + model.bias * ts;
            m = a * m + (1.0 - a) * v;
            trace.push((k, measured));
            m_err += (y[k] - measured).powi(2);
            m_spread += (y[k] - mean).powi(2);
        }
        num += m_err;
        den += m_spread;
        traces.push(trace);
    }
    (nrmse_fit(num, den), traces)
}
