//! The PID loop of spec section 3: parallel form, derivative filtered by
//! N s/(s + N), setpoint weights b and c (Astrom and Hagglund's 2-DOF PID, as
//! Simulink's PID block), clamping anti-windup, discretised as the spec pins
//! it (forward-Euler integral, backward-Euler derivative filter).

use serde::{Deserialize, Serialize};

use crate::lanes::{self, Lanes};
use crate::validate::Problems;

/// Gains of one loop: `u = Kp (b r - y) + Ki int(e) + Kd N s/(s+N) (c r - y)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
    /// What the derivative term differentiates (default: the filtered
    /// `c r - y`).
    #[serde(default, skip_serializing_if = "Derivative::is_filtered")]
    pub derivative: Derivative,
}

/// What a PID's derivative term acts on.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Derivative {
    /// `N s/(s + N)` applied to `c r - y` (the paper's, Simulink's).
    #[default]
    Filtered,
    /// The measured rate of y, `-Kd y'`: the `N -> infinity` limit with
    /// c = 0, as the flight stacks' rate loops take their derivative (on the
    /// measured rate, not on the error). N and c are unused; c must be 0.
    MeasuredRate,
}

impl Derivative {
    fn is_filtered(&self) -> bool {
        *self == Derivative::Filtered
    }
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
            derivative: Derivative::Filtered,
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
        if self.derivative == Derivative::MeasuredRate && self.c != 0.0 {
            problems.push(
                format!("{path}.c"),
                format!(
                    "must be 0 with a measured-rate derivative (which has no reference term), got {}",
                    self.c
                ),
            );
        }
    }
}

/// One loop's discrete-time state, for each of `L` rollouts flown together
/// (one, by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid<const L: usize = 1> {
    kp: Lanes<L>,
    ki: Lanes<L>,
    kd: Lanes<L>,
    b: Lanes<L>,
    c: Lanes<L>,
    d_scale: Lanes<L>,
    /// Lanes whose derivative is the measured rate.
    on_rate: crate::lanes::Mask<L>,
    ts: f64,
    anti_windup: bool,
    /// `Ts sum_{j<k} e_j`.
    integral: Lanes<L>,
    /// Derivative filter state f_{k-1}.
    filter: Lanes<L>,
}

/// The output of one sample and the error it was computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidOutput<T = f64> {
    /// Loop output u_k.
    pub u: T,
    /// Error e_k = r_k - y_k.
    pub error: T,
}

impl Pid {
    /// A loop sampled every `ts` seconds, starting from zero states.
    pub fn new(gains: PidGains, ts: f64, anti_windup: bool) -> Self {
        Pid::lanes(&[gains], ts, anti_windup)
    }

    /// Integrator state `Ts sum e` and derivative filter state f.
    pub fn states(&self) -> (f64, f64) {
        (self.integral.0[0], self.filter.0[0])
    }

    /// Computes u_k for reference `r`, measurement `y` and its measured rate
    /// `rate` (used by a measured-rate derivative only), advancing the
    /// derivative filter; the integral advances in [`Pid::advance_integral`]
    /// once the mixer has said whether the output saturated.
    #[inline]
    pub fn output(&mut self, r: f64, y: f64, rate: f64) -> PidOutput {
        let out = self.output_lanes(Lanes([r]), Lanes([y]), Lanes([rate]));
        PidOutput {
            u: out.u.0[0],
            error: out.error.0[0],
        }
    }

    /// Advances the integral by `Ts e`, unless anti-windup is on and the
    /// actuator falls short by `shortfall = U_cmd - U_delivered` in the
    /// direction the error would push further.
    #[inline]
    pub fn advance_integral(&mut self, error: f64, shortfall: f64) {
        self.advance_integral_lanes(Lanes([error]), Lanes([shortfall]));
    }
}

impl<const L: usize> Pid<L> {
    /// One loop per lane, lane i with `gains[i]`, all sampled every `ts` seconds.
    pub fn lanes(gains: &[PidGains; L], ts: f64, anti_windup: bool) -> Self {
        let lane = |f: fn(&PidGains) -> f64| Lanes::from_fn(|i| f(&gains[i]));
        Self {
            kp: lane(|g| g.kp),
            ki: lane(|g| g.ki),
            kd: lane(|g| g.kd),
            b: lane(|g| g.b),
            c: lane(|g| g.c),
            d_scale: Lanes::from_fn(|i| gains[i].n / (1.0 + gains[i].n * ts)),
            on_rate: std::array::from_fn(|i| gains[i].derivative == Derivative::MeasuredRate),
            ts,
            anti_windup,
            integral: Lanes::splat(0.0),
            filter: Lanes::splat(0.0),
        }
    }

    /// Lane i is lane `from[i]` of `self`, states and all.
    pub fn gathered<const M: usize>(&self, from: &[usize; M]) -> Pid<M> {
        Pid {
            kp: self.kp.gather(from),
            ki: self.ki.gather(from),
            kd: self.kd.gather(from),
            b: self.b.gather(from),
            c: self.c.gather(from),
            d_scale: self.d_scale.gather(from),
            on_rate: crate::lanes::gather(&self.on_rate, from),
            ts: self.ts,
            anti_windup: self.anti_windup,
            integral: self.integral.gather(from),
            filter: self.filter.gather(from),
        }
    }

    /// [`Pid::output`] of every lane.
    #[inline(always)]
    pub fn output_lanes(
        &mut self,
        r: Lanes<L>,
        y: Lanes<L>,
        rate: Lanes<L>,
    ) -> PidOutput<Lanes<L>> {
        let filtered = self.d_scale * (self.c * r - y - self.filter);
        self.filter += self.ts * filtered;
        let d = Lanes::select(self.on_rate, -rate, filtered);
        let error = r - y;
        let u = self.kp * (self.b * r - y) + self.ki * self.integral + self.kd * d;
        PidOutput { u, error }
    }

    /// [`Pid::advance_integral`] of every lane.
    #[inline(always)]
    pub fn advance_integral_lanes(&mut self, error: Lanes<L>, shortfall: Lanes<L>) {
        let held = lanes::windup_held(self.ki * error, shortfall, self.anti_windup);
        self.integral = Lanes::select(held, self.integral, self.integral + self.ts * error);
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
            let u = pid.output(0.0, -1.0, 0.0).u;
            let expected = n / (1.0f64 + n * ts).powi(k + 1);
            assert!((u - expected).abs() < 1e-9, "k {k}: {u} vs {expected}");
        }
    }

    #[test]
    fn a_measured_rate_derivative_is_minus_kd_times_the_rate() {
        let mut g = PidGains::new(2.0, 0.0, 0.5);
        g.c = 0.0;
        g.derivative = Derivative::MeasuredRate;
        let mut pid = Pid::new(g, 1e-3, true);
        // u = Kp (r - y) - Kd y' whatever came before: no filter state.
        for (r, y, rate) in [(1.0, 0.0, 0.0), (1.0, 0.2, 3.0), (0.0, 0.5, -1.0)] {
            let u = pid.output(r, y, rate).u;
            assert!((u - (2.0 * (r - y) - 0.5 * rate)).abs() < 1e-15, "{u}");
        }
        let mut p = Problems::default();
        PidGains { c: 1.0, ..g }.validate("roll", &mut p);
        assert_eq!(p.0[0].path, "roll.c");
    }

    #[test]
    fn integral_is_forward_euler() {
        let mut pid = Pid::new(PidGains::new(0.0, 2.0, 0.0), 0.01, true);
        let mut outputs = Vec::new();
        for _ in 0..3 {
            let out = pid.output(1.0, 0.0, 0.0);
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
