//! The rate plant of spec 8 in discrete time at the log's rate Ts:
//! `omega_dot = E m(t - T_d) + beta`, `tau_m m_dot = u - m`, the logged
//! torque u held over each period (as the flight controller holds it),
//! T_d = d Ts, beta a constant disturbance (trim) acceleration, and the
//! rate then passing the log's gyro low-pass ([`LowPass2p`] at the
//! log's rate). The discretisation is exact for the held input:
//! `m+ = a m + (1 - a) v`, `omega+ = omega + E (v Ts + (m - v) tau (1 - a))`,
//! `a = exp(-Ts / tau)`, v the torque of d periods before.

use nalgebra::Complex;
use quadtune_sim::{Lanes, LowPass2p, LowPass2pState};

/// One axis's rate plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateModel {
    /// E [rad/s^2 per unit torque].
    pub effectiveness: f64,
    /// tau_m [s].
    pub tau_s: f64,
    /// T_d in whole periods.
    pub delay: usize,
    /// beta [rad/s^2].
    pub bias: f64,
}

/// The gyro low-pass as the log's parameters name it, run at the log's
/// rate; a pass-through where it is off.
#[derive(Debug, Clone, Copy)]
pub struct GyroFilter {
    filter: Option<LowPass2p>,
    state: LowPass2pState<1>,
}

impl GyroFilter {
    /// IMU_GYRO_CUTOFF `cutoff_hz` for samples at `rate_hz`, at rest.
    pub fn new(rate_hz: f64, cutoff_hz: f64) -> Self {
        Self {
            filter: LowPass2p::new(rate_hz, cutoff_hz),
            state: LowPass2pState::default(),
        }
    }

    /// Filters one sample.
    #[inline]
    pub fn apply(&mut self, x: f64) -> f64 {
        match &self.filter {
            Some(f) => self.state.apply(f, Lanes([x])).0[0],
            None => x,
        }
    }

    /// The filter's response at `w` [rad/s] (1 where it is off).
    pub fn response(&self, w: f64, ts: f64) -> Complex<f64> {
        match &self.filter {
            Some(f) => f.response(w, ts),
            None => Complex::new(1.0, 0.0),
        }
    }
}

/// The responses of the unit plant (E = 1, no bias) to the torque `u`
/// and of a unit bias, both through the gyro filter, from rest: the
/// logged rate is `E z + beta r + c` for an initial rate c.
pub fn regressors(
    u: &[f64],
    ts: f64,
    tau_s: f64,
    delay: usize,
    gyro: GyroFilter,
) -> (Vec<f64>, Vec<f64>) {
    let mut z = vec![0.0; u.len()];
    let mut r = vec![0.0; u.len()];
    regressors_into(u, ts, tau_s, delay, gyro, &mut z, &mut r);
    (z, r)
}

/// [`regressors`] into buffers of `u`'s length.
pub fn regressors_into(
    u: &[f64],
    ts: f64,
    tau_s: f64,
    delay: usize,
    gyro: GyroFilter,
    z: &mut [f64],
    r: &mut [f64],
) {
    let a = (-ts / tau_s).exp();
    let lag = tau_s * (1.0 - a);
    let (mut fz, mut fr) = (gyro, gyro);
    let (mut m, mut omega, mut ramp) = (0.0, 0.0, 0.0);
    for k in 0..u.len() {
        z[k] = fz.apply(omega);
        r[k] = fr.apply(ramp);
        let v = if k >= delay { u[k - delay] } else { 0.0 };
        omega += v * ts + (m - v) * lag;
        m = a * m + (1.0 - a) * v;
        ramp += ts;
    }
}

/// The model's frequency response from torque to logged rate at `w`
/// [rad/s]: `E e^{-j w d Ts} / (j w (1 + j w tau))` times the filter's,
/// in continuous time (the delay whole periods).
pub fn response(model: &RateModel, gyro: &GyroFilter, w: f64, ts: f64) -> Complex<f64> {
    let jw = Complex::new(0.0, w);
    let delay = Complex::from_polar(1.0, -w * model.delay as f64 * ts);
    model.effectiveness * delay / (jw * (1.0 + jw * model.tau_s)) * gyro.response(w, ts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit torque step through the plant without filter or delay, by
    /// hand: m = 1 - e^{-t/tau}, omega = t - tau (1 - e^{-t/tau}).
    #[test]
    fn the_unit_plants_step_response_is_the_closed_form() {
        let (ts, tau) = (0.0025, 0.02);
        let u = vec![1.0; 400];
        let (z, r) = regressors(&u, ts, tau, 0, GyroFilter::new(400.0, 0.0));
        for (k, (&z, &r)) in z.iter().zip(&r).enumerate() {
            let t = k as f64 * ts;
            let want = t - tau * (1.0 - (-t / tau).exp());
            assert!((z - want).abs() < 1e-12, "t {t}: {z} vs {want}");
            assert!((r - t).abs() < 1e-12);
        }
    }

    /// A delay of d samples is the same response d samples later.
    #[test]
    fn a_delay_shifts_the_response_by_whole_samples() {
        let u: Vec<f64> = (0..300).map(|k| ((k as f64) * 0.05).sin()).collect();
        let gyro = GyroFilter::new(400.0, 40.0);
        let (z0, _) = regressors(&u, 0.0025, 0.015, 0, gyro);
        let (z3, _) = regressors(&u, 0.0025, 0.015, 3, gyro);
        for k in 3..300 {
            assert!((z3[k] - z0[k - 3]).abs() < 1e-12);
        }
        assert!(z3[..3].iter().all(|&z| z == 0.0));
    }
}
