//! The flight stacks' cascade, in PX4's form (`docs/cascade.md` gives each
//! line's source). Per axis, an outer P loop turns the error into a rate
//! setpoint, limited; an inner PID acts on the rate error, with K scaling
//! P, I and D, its derivative on the measured rate's backward difference
//! through a first-order low-pass, a feed-forward on the setpoint, an
//! integrator limit and clamping anti-windup. Its output is normalised: a
//! torque in [-1, 1] of the axis's authority ([`authority`]) for roll,
//! pitch and yaw, and for altitude an acceleration [m/s^2], times the mass.
//! Discretised at the control rate as the stacks run it.

use serde::{Deserialize, Serialize};

use crate::Axis;
use crate::lanes::{self, Lanes};
use crate::validate::Problems;
use crate::vehicle::Vehicle;

/// The gains of one cascaded loop: `w_sp = clamp(P_out e, ±rate_max)`,
/// `u = K (P e_w + I int(e_w) - D w_dot_f) + FF w_sp`, `e_w = w_sp - w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CascadeLoopGains {
    /// Outer P: rate setpoint per unit error [1/s] (MC_ROLL_P, MPC_Z_P).
    pub outer_p: f64,
    /// Rate setpoint limit [rad/s or m/s] (MC_ROLLRATE_MAX in rad/s).
    pub rate_max: f64,
    /// Rate P [normalised per rad/s] (MC_ROLLRATE_P, MPC_Z_VEL_P_ACC).
    pub p: f64,
    /// Rate I [normalised per rad] (MC_ROLLRATE_I, MPC_Z_VEL_I_ACC).
    pub i: f64,
    /// Rate D on the measured rate's derivative [normalised per rad/s^2].
    pub d: f64,
    /// K, scaling P, I and D (MC_ROLLRATE_K; 1 for altitude).
    pub k: f64,
    /// Feed-forward on the rate setpoint (MC_ROLLRATE_FF; 0 for altitude).
    pub ff: f64,
    /// Integrator limit, in output units (MC_RR_INT_LIM; g for altitude).
    pub int_lim: f64,
    /// Cutoff of the rate derivative's first-order low-pass [Hz]
    /// (IMU_DGYRO_CUTOFF); 0 switches it off.
    pub d_cutoff_hz: f64,
}

impl CascadeLoopGains {
    /// The derivative low-pass's coefficient at sample period `ts`, as PX4's
    /// AlphaFilter: `y += alpha (x - y)`, `alpha = ts / (ts + 1/(2 pi fc))`;
    /// 1 (no filter) when the cutoff is 0 or at or past the Nyquist rate.
    pub fn derivative_alpha(&self, ts: f64) -> f64 {
        crate::filter::alpha(self.d_cutoff_hz, ts)
    }

    /// Adds every problem of these gains to `problems`, below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        for (name, v) in [
            ("outer_p", self.outer_p),
            ("p", self.p),
            ("i", self.i),
            ("d", self.d),
            ("ff", self.ff),
            ("int_lim", self.int_lim),
            ("d_cutoff_hz", self.d_cutoff_hz),
        ] {
            problems.non_negative(&format!("{path}.{name}"), v);
        }
        problems.positive(&format!("{path}.rate_max"), self.rate_max);
        problems.positive(&format!("{path}.k"), self.k);
    }
}

/// The four cascaded loops' gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CascadeGains {
    /// Roll: angle -> body rate -> normalised roll torque.
    pub roll: CascadeLoopGains,
    /// Pitch.
    pub pitch: CascadeLoopGains,
    /// Yaw.
    pub yaw: CascadeLoopGains,
    /// Altitude: height -> climb rate -> acceleration.
    pub altitude: CascadeLoopGains,
}

impl CascadeGains {
    /// The gains of one axis.
    pub fn axis(&self, axis: Axis) -> &CascadeLoopGains {
        match axis {
            Axis::Roll => &self.roll,
            Axis::Pitch => &self.pitch,
            Axis::Yaw => &self.yaw,
            Axis::Altitude => &self.altitude,
        }
    }

    /// The gains of one axis, to change.
    pub fn axis_mut(&mut self, axis: Axis) -> &mut CascadeLoopGains {
        match axis {
            Axis::Roll => &mut self.roll,
            Axis::Pitch => &mut self.pitch,
            Axis::Yaw => &mut self.yaw,
            Axis::Altitude => &mut self.altitude,
        }
    }

    /// Adds every problem of the four loops' gains to `problems`, below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        for axis in Axis::ALL {
            self.axis(axis)
                .validate(&format!("{path}.{}", axis.name()), problems);
        }
    }

    /// The axes of `pid` that [`Self::mapped_pid`] cannot map, each with
    /// why: outer P = Kp/Kd must be finite and > 0, so a PI, a P or a PD
    /// without P has no cascade counterpart.
    pub fn unmappable(pid: &crate::Gains) -> Vec<(Axis, String)> {
        Axis::ALL
            .into_iter()
            .filter_map(|axis| {
                let g = pid.axis(axis);
                let outer_p = g.kp / g.kd;
                (!(outer_p.is_finite() && outer_p > 0.0)).then(|| {
                    let why = format!(
                        "the cascade's outer P is kp/kd = {}/{}, which needs kp > 0 and kd > 0",
                        g.kp, g.kd
                    );
                    (axis, why)
                })
            })
            .collect()
    }

    /// One-loop PIDs mapped onto the cascade flown by a controller built on
    /// `vehicle` (`docs/cascade.md` section 4): outer P = Kp/Kd, rate P =
    /// Kd/A, rate I = Ki/(A outer P), K = 1, no D or FF, and PX4's defaults
    /// for what the paper has no counterpart of: rate limits of 220, 220 and
    /// 200 deg/s and 3 m/s (MC_*RATE_MAX, MPC_Z_VEL_MAX_UP), integrator
    /// limits 0.3 (MC_*_INT_LIM; g for altitude), a 20 Hz derivative cutoff
    /// (IMU_DGYRO_CUTOFF). Exact for a PD with b = 1, c = 0 and a
    /// measured-rate derivative while no rate limit is reached (the paper's
    /// steps ask under a tenth of them); with integral action the cascade's
    /// integral adds a proportional term, -(Ki/P_out) y.
    pub fn mapped_pid(pid: &crate::Gains, vehicle: &Vehicle) -> Self {
        let a = authority(vehicle);
        let map = |axis: Axis| {
            let g = pid.axis(axis);
            let outer_p = g.kp / g.kd;
            let unit = a[axis.index()];
            let (rate_max, int_lim) = match axis {
                Axis::Roll | Axis::Pitch => (220f64.to_radians(), 0.3),
                Axis::Yaw => (200f64.to_radians(), 0.3),
                Axis::Altitude => (3.0, vehicle.gravity_m_s2),
            };
            CascadeLoopGains {
                outer_p,
                rate_max,
                p: g.kd / unit,
                i: g.ki / (unit * outer_p),
                d: 0.0,
                k: 1.0,
                ff: 0.0,
                int_lim,
                d_cutoff_hz: 20.0,
            }
        };
        CascadeGains {
            roll: map(Axis::Roll),
            pitch: map(Axis::Pitch),
            yaw: map(Axis::Yaw),
            altitude: map(Axis::Altitude),
        }
    }
}

/// What one unit of each loop's normalised output is, indexed by
/// [`Axis::index`]: for roll, pitch and yaw the torque authority [N m], the
/// largest torque the mixer makes about hover without changing the thrust
/// (two rotors' squared speeds up by delta, two down:
/// `U2 = 4 b l delta`, `U4 = 4 d delta`,
/// `delta = min(Omega_max^2 - W0, W0 - Omega_min^2)`, `W0 = m g / (4 b)`,
/// paper eqs. 23-26); for altitude the mass [kg], the output being an
/// acceleration.
pub fn authority(v: &Vehicle) -> [f64; 4] {
    let w0 = v.mass_kg * v.gravity_m_s2 / (4.0 * v.thrust_coeff);
    let delta = (v.omega_max_rad_s.powi(2) - w0).min(w0 - v.omega_min_rad_s.powi(2));
    let roll = 4.0 * v.thrust_coeff * v.arm_length_m * delta;
    [roll, roll, 4.0 * v.drag_coeff * delta, v.mass_kg]
}

/// The normalised collective thrust of hover on `v`, for a thrust linear in
/// the command up to `4 b Omega_max^2`: `m g / (4 b Omega_max^2)` (PX4's
/// MPC_THR_HOVER, ArduPilot's MOT_THST_HOVER).
pub fn hover_thrust(v: &Vehicle) -> f64 {
    v.mass_kg * v.gravity_m_s2 / (4.0 * v.thrust_coeff * v.omega_max_rad_s.powi(2))
}

/// One cascaded loop's discrete-time state, for each of `L` rollouts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeLoop<const L: usize = 1> {
    outer_p: Lanes<L>,
    rate_max: Lanes<L>,
    kp: Lanes<L>,
    ki: Lanes<L>,
    kd: Lanes<L>,
    ff: Lanes<L>,
    int_lim: Lanes<L>,
    alpha: Lanes<L>,
    scale: f64,
    ts: f64,
    anti_windup: bool,
    /// The rate error at which PX4's integrator factor reaches 0
    /// ([`CascadeLoop::with_integrator_factor`]; infinite: no factor).
    i_zero: f64,
    /// The integrator I, in output units.
    integral: Lanes<L>,
    /// The filtered rate derivative.
    rate_dot: Lanes<L>,
    /// The rate of the previous sample (None before the first).
    last_rate: Option<Lanes<L>>,
}

/// A cascaded loop's output at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeOutput<const L: usize> {
    /// The force or torque it commands [N, N m].
    pub u: Lanes<L>,
    /// The rate error e_w the integrator takes.
    pub rate_error: Lanes<L>,
}

impl<const L: usize> CascadeLoop<L> {
    /// Lane i with `gains[i]`, its output unit `scale`, sampled every `ts` s.
    pub fn lanes(gains: &[CascadeLoopGains; L], scale: f64, ts: f64, anti_windup: bool) -> Self {
        let lane = |f: fn(&CascadeLoopGains) -> f64| Lanes::from_fn(|i| f(&gains[i]));
        Self {
            outer_p: lane(|g| g.outer_p),
            rate_max: lane(|g| g.rate_max),
            kp: lane(|g| g.k * g.p),
            ki: lane(|g| g.k * g.i),
            kd: lane(|g| g.k * g.d),
            ff: lane(|g| g.ff),
            int_lim: lane(|g| g.int_lim),
            alpha: Lanes::from_fn(|i| gains[i].derivative_alpha(ts)),
            scale,
            ts,
            anti_windup,
            i_zero: f64::INFINITY,
            integral: Lanes::splat(0.0),
            rate_dot: Lanes::splat(0.0),
            last_rate: None,
        }
    }

    /// The loop with PX4's integrator factor, as `RateControl::updateIntegral`
    /// applies it on the rate loops: the integration is scaled by
    /// `i(e) = max(0, 1 - (e / zero_at)^2)`, `zero_at` = radians(400) there,
    /// so that a large rate error (a flip) winds the integrator up less.
    /// At e = 0 the factor is 1: the loop's linearisation at hover is the
    /// same with it or without.
    pub fn with_integrator_factor(mut self, zero_at: f64) -> Self {
        self.i_zero = zero_at;
        self
    }

    /// The loop with its rate integrator at `integral` (normalised
    /// output units before `scale`): a loop taken over mid-flight, as a
    /// replay of a log starts it.
    pub fn with_integral(mut self, integral: Lanes<L>) -> Self {
        self.integral = integral;
        self
    }

    /// Lane i is lane `from[i]` of `self`, states and all.
    pub fn gathered<const M: usize>(&self, from: &[usize; M]) -> CascadeLoop<M> {
        CascadeLoop {
            outer_p: self.outer_p.gather(from),
            rate_max: self.rate_max.gather(from),
            kp: self.kp.gather(from),
            ki: self.ki.gather(from),
            kd: self.kd.gather(from),
            ff: self.ff.gather(from),
            int_lim: self.int_lim.gather(from),
            alpha: self.alpha.gather(from),
            scale: self.scale,
            ts: self.ts,
            anti_windup: self.anti_windup,
            i_zero: self.i_zero,
            integral: self.integral.gather(from),
            rate_dot: self.rate_dot.gather(from),
            last_rate: self.last_rate.map(|r| r.gather(from)),
        }
    }

    /// The output for reference `r`, measurement `y` and its rate `w`,
    /// with the integrator of the previous sample; advances the derivative.
    #[inline(always)]
    pub fn output_lanes(&mut self, r: Lanes<L>, y: Lanes<L>, w: Lanes<L>) -> CascadeOutput<L> {
        self.output_offset_lanes(r, y, w, None)
    }

    /// [`CascadeLoop::output_lanes`] with `offset` [rad/s] added to the
    /// attitude loop's rate setpoint after its rate limit, where PX4's
    /// autotune adds its signal (an identification flight's
    /// [`crate::Excitation::rate_offset`]); None adds nothing, not even 0.
    #[inline(always)]
    pub fn output_offset_lanes(
        &mut self,
        r: Lanes<L>,
        y: Lanes<L>,
        w: Lanes<L>,
        offset: Option<Lanes<L>>,
    ) -> CascadeOutput<L> {
        let mut w_sp = (self.outer_p * (r - y))
            .min(self.rate_max)
            .max(-self.rate_max);
        if let Some(offset) = offset {
            w_sp += offset;
        }
        let e_w = w_sp - w;
        let raw = match self.last_rate {
            Some(last) => (w - last) * (1.0 / self.ts),
            None => Lanes::splat(0.0),
        };
        self.last_rate = Some(w);
        self.rate_dot += self.alpha * (raw - self.rate_dot);
        let u = self.kp * e_w + self.integral - self.kd * self.rate_dot + self.ff * w_sp;
        CascadeOutput {
            u: self.scale * u,
            rate_error: e_w,
        }
    }

    /// Advances the integrator by `i(e_w) K I e_w Ts` (i = 1 without the
    /// integrator factor), clamped to its limit, unless anti-windup is on
    /// and the actuator falls short by `shortfall` [N, N m] in the
    /// direction the error pushes.
    #[inline(always)]
    pub fn advance_integral_lanes(&mut self, rate_error: Lanes<L>, shortfall: Lanes<L>) {
        let mut push = self.ki * rate_error;
        if self.i_zero.is_finite() {
            let r = rate_error * (1.0 / self.i_zero);
            let factor = (Lanes::splat(1.0) - r * r).max(Lanes::splat(0.0));
            push = factor * push;
        }
        let held = lanes::windup_held(push, shortfall, self.anti_windup);
        let next = (self.integral + self.ts * push)
            .min(self.int_lim)
            .max(-self.int_lim);
        self.integral = Lanes::select(held, self.integral, next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_vehicle_has_the_authority_docs_cascade_derives() {
        // docs/cascade.md section 3: m g l and 4 d W0 (the falling rotors
        // reach zero first), and the mass.
        let a = authority(&Vehicle::PAPER);
        assert!((a[0] - 1.34 * 9.81 * 0.275).abs() < 1e-12, "{}", a[0]);
        assert_eq!(a[0], a[1]);
        assert!((a[2] - 4.0 * 7.5e-6 * 1.34 * 9.81 / (4.0 * 3.1e-6)).abs() < 1e-9);
        assert_eq!(a[3], 1.34);
    }

    fn gains() -> CascadeLoopGains {
        CascadeLoopGains {
            outer_p: 4.0,
            rate_max: 2.0,
            p: 0.2,
            i: 0.5,
            d: 0.01,
            k: 1.5,
            ff: 0.1,
            int_lim: 0.3,
            d_cutoff_hz: 0.0,
        }
    }

    #[test]
    fn one_sample_by_hand() {
        let ts = 0.01;
        let mut c = CascadeLoop::lanes(&[gains()], 2.0, ts, true);
        let one = |x| Lanes([x]);
        // w_sp = clamp(4 * 0.25, 2) = 1; e_w = 1 - 0.5; no derivative yet.
        let out = c.output_lanes(one(0.25), one(0.0), one(0.5));
        let u = 1.5 * 0.2 * 0.5 + 0.1 * 1.0;
        assert!((out.u.0[0] - 2.0 * u).abs() < 1e-15);
        c.advance_integral_lanes(out.rate_error, one(0.0));
        // Second sample: w' = (0.7 - 0.5)/ts = 20; the setpoint saturates at 2.
        let out = c.output_lanes(one(1.0), one(0.0), one(0.7));
        let integral = 1.5 * 0.5 * 0.5 * ts;
        let u = 1.5 * 0.2 * (2.0 - 0.7) + integral - 1.5 * 0.01 * 20.0 + 0.1 * 2.0;
        assert!(
            (out.u.0[0] - 2.0 * u).abs() < 1e-12,
            "{} vs {}",
            out.u.0[0],
            2.0 * u
        );
        // The integrator stops at its limit, and holds against saturation.
        for _ in 0..1000 {
            c.advance_integral_lanes(one(1.0), one(0.0));
        }
        assert_eq!(c.integral.0[0], 0.3);
        c.advance_integral_lanes(one(-1.0), one(-1.0));
        assert_eq!(
            c.integral.0[0], 0.3,
            "held: the error pushes into the shortfall"
        );
    }

    #[test]
    fn px4s_integrator_factor_scales_the_integration_by_one_minus_the_squared_error_ratio() {
        // updateIntegral: i = max(0, 1 - (e / radians(400))^2). At 200 deg/s
        // of rate error 3/4 of K I e Ts is integrated; past 400 deg/s none.
        let ts = 0.01;
        let g = CascadeLoopGains {
            int_lim: 10.0,
            ..gains()
        };
        let zero_at = 400f64.to_radians();
        for (e, factor) in [
            (200f64.to_radians(), 0.75),
            (-200f64.to_radians(), 0.75),
            (0.5, 1.0 - (0.5 / zero_at).powi(2)),
            (500f64.to_radians(), 0.0),
        ] {
            let mut c = CascadeLoop::lanes(&[g], 1.0, ts, true).with_integrator_factor(zero_at);
            c.advance_integral_lanes(Lanes([e]), Lanes([0.0]));
            let want = factor * 1.5 * 0.5 * e * ts;
            assert!(
                (c.integral.0[0] - want).abs() < 1e-15,
                "e {e}: {} vs {want}",
                c.integral.0[0]
            );
        }
        // Without it (the altitude loop), the whole of K I e Ts.
        let mut c = CascadeLoop::lanes(&[g], 1.0, ts, true);
        c.advance_integral_lanes(Lanes([3.0]), Lanes([0.0]));
        assert_eq!(c.integral.0[0], ts * (1.5 * 0.5 * 3.0));
    }

    #[test]
    fn bad_gains_are_named_by_their_paths() {
        let mut c = CascadeGains {
            roll: gains(),
            pitch: gains(),
            yaw: gains(),
            altitude: gains(),
        };
        c.pitch.p = -0.1;
        c.yaw.k = 0.0;
        c.altitude.rate_max = f64::NAN;
        let mut p = Problems::default();
        c.validate("cascade", &mut p);
        let paths: Vec<&str> = p.0.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "cascade.pitch.p",
                "cascade.yaw.k",
                "cascade.altitude.rate_max"
            ]
        );
    }

    #[test]
    fn the_derivative_filter_is_first_order_with_its_cutoff() {
        // A rate ramp of 1 rad/s^2 from the second sample: the filtered
        // derivative approaches 1 as 1 - (1 - alpha)^k.
        let ts = 1e-3;
        let g = CascadeLoopGains {
            d_cutoff_hz: 20.0,
            ..gains()
        };
        let mut c = CascadeLoop::lanes(&[g], 1.0, ts, true);
        let alpha = ts / (ts + 1.0 / (2.0 * std::f64::consts::PI * 20.0));
        c.output_lanes(Lanes([0.0]), Lanes([0.0]), Lanes([0.0]));
        for k in 1..=50 {
            c.output_lanes(Lanes([0.0]), Lanes([0.0]), Lanes([k as f64 * ts]));
            let want = 1.0 - (1.0 - alpha).powi(k);
            assert!((c.rate_dot.0[0] - want).abs() < 1e-9, "k {k}");
        }
    }
}
