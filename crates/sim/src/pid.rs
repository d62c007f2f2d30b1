//! The PID loop of spec section 3: parallel form, derivative filtered by
//! N s/(s + N), setpoint weights b and c (Astrom and Hagglund's 2-DOF PID, as
//! Simulink's PID block), clamping anti-windup, discretised as the spec pins
//! it (forward-Euler integral, backward-Euler derivative filter).

use serde::{Deserialize, Serialize};

use crate::validate::Problems;

/// Gains of one loop: `u = Kp (b r - y) + Ki int(e) + Kd N s/(s+N) (c r - y)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain Kp.
    pub kp: f64,
    /// Integral gain Ki [1/s].
    pub ki: f64,
    /// Derivative gain Kd [s].
    pub kd: f64,
    /// Derivative filter bandwidth N [rad/s] (default 100).
    #[serde(default = "default_n")]
    pub n: f64,
    /// Setpoint weight of the proportional term (default 1).
    #[serde(default = "one")]
    pub b: f64,
    /// Setpoint weight of the derivative term (default 1; 0 is derivative on measurement).
    #[serde(default = "one")]
    pub c: f64,
}

fn default_n() -> f64 {
    100.0
}

fn one() -> f64 {
    1.0
}

impl PidGains {
    /// Gains with the defaults N = 100 rad/s, b = c = 1.
    pub const fn new(kp: f64, ki: f64, kd: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            n: 100.0,
            b: 1.0,
            c: 1.0,
        }
    }

    /// Adds every problem of these gains to `problems`, below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        problems.non_negative(&format!("{path}.kp"), self.kp);
        problems.non_negative(&format!("{path}.ki"), self.ki);
        problems.non_negative(&format!("{path}.kd"), self.kd);
        problems.positive(&format!("{path}.n"), self.n);
        problems.within(&format!("{path}.b"), self.b, 0.0, 1.0);
        problems.within(&format!("{path}.c"), self.c, 0.0, 1.0);
    }
}

/// One loop's discrete-time state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    gains: PidGains,
    ts: f64,
    d_scale: f64,
    anti_windup: bool,
    /// `Ts sum_{j<k} e_j`.
    integral: f64,
    /// Derivative filter state f_{k-1}.
    filter: f64,
}

/// The output of one sample and the error it was computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidOutput {
    /// Loop output u_k.
    pub u: f64,
    /// Error e_k = r_k - y_k.
    pub error: f64,
}

impl Pid {
    /// A loop sampled every `ts` seconds, starting from zero states.
    pub fn new(gains: PidGains, ts: f64, anti_windup: bool) -> Self {
        Self {
            gains,
            ts,
            d_scale: gains.n / (1.0 + gains.n * ts),
            anti_windup,
            integral: 0.0,
            filter: 0.0,
        }
    }

    /// The gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// Integrator state `Ts sum e` and derivative filter state f.
    pub fn states(&self) -> (f64, f64) {
        (self.integral, self.filter)
    }

    /// Computes u_k for reference `r` and measurement `y`, advancing the
    /// derivative filter; the integral advances in [`Pid::advance_integral`]
    /// once the mixer has said whether the output saturated.
    #[inline]
    pub fn output(&mut self, r: f64, y: f64) -> PidOutput {
        let g = &self.gains;
        let d = self.d_scale * (g.c * r - y - self.filter);
        self.filter += self.ts * d;
        let error = r - y;
        let u = g.kp * (g.b * r - y) + g.ki * self.integral + g.kd * d;
        PidOutput { u, error }
    }

    /// Advances the integral by `Ts e`, unless anti-windup is on and the
    /// actuator falls short by `shortfall = U_cmd - U_delivered` in the
    /// direction the error would push further.
    #[inline]
    pub fn advance_integral(&mut self, error: f64, shortfall: f64) {
        let pushes_further = shortfall != 0.0
            && (self.gains.ki * error).signum() == shortfall.signum()
            && self.gains.ki * error != 0.0;
        if !(self.anti_windup && pushes_further) {
            self.integral += self.ts * error;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_filter_is_backward_euler_of_n_s_over_s_plus_n() {
        // Unit step into N s/(s+N), backward Euler: D_k = N/(1+N Ts)^(k+1).
        let (n, ts) = (100.0, 1e-3);
        let mut pid = Pid::new(PidGains::new(0.0, 0.0, 1.0), ts, true);
        for k in 0..5 {
            let u = pid.output(0.0, -1.0).u;
            let expected = n / (1.0f64 + n * ts).powi(k + 1);
            assert!((u - expected).abs() < 1e-9, "k {k}: {u} vs {expected}");
        }
    }

    #[test]
    fn integral_is_forward_euler() {
        let mut pid = Pid::new(PidGains::new(0.0, 2.0, 0.0), 0.01, true);
        let mut outputs = Vec::new();
        for _ in 0..3 {
            let out = pid.output(1.0, 0.0);
            outputs.push(out.u);
            pid.advance_integral(out.error, 0.0);
        }
        assert_eq!(outputs, vec![0.0, 2.0 * 0.01, 2.0 * 0.02]);
    }

    #[test]
    fn anti_windup_stops_only_the_direction_that_pushes_further() {
        let mut pid = Pid::new(PidGains::new(0.0, 1.0, 0.0), 0.1, true);
        pid.advance_integral(1.0, 0.5); // saturated high, error pushes up: held
        assert_eq!(pid.states().0, 0.0);
        pid.advance_integral(-1.0, 0.5); // error pulls back down: integrates
        assert!((pid.states().0 + 0.1).abs() < 1e-15);
        let mut free = Pid::new(PidGains::new(0.0, 1.0, 0.0), 0.1, false);
        free.advance_integral(1.0, 0.5); // anti-windup off: always integrates
        assert!((free.states().0 - 0.1).abs() < 1e-15);
    }
}
