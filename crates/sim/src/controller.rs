//! The flight controller: four PID loops (roll, pitch, yaw, altitude) whose
//! outputs are the commanded generalised forces, the hover feed-forward, and
//! the mixer. Sampled at `control_hz`; the rollout holds its output (ZOH).

use serde::{Deserialize, Serialize};

use crate::Axis;
use crate::allocation::Px4Allocation;
use crate::cascade::{CascadeGains, CascadeLoop, CascadeLoopGains, authority};
use crate::lanes::{Lanes, Mask, and};
use crate::mixer::Mixer;
use crate::pid::{Pid, PidGains};
use crate::structure::Structure;
use crate::validate::Problems;
use crate::vehicle::Vehicle;

/// The gains of the four loops (a scenario's seed gains, or a gain file's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Roll loop: phi -> U2c [N m].
    pub roll: PidGains,
    /// Pitch loop: theta -> U3c [N m].
    pub pitch: PidGains,
    /// Yaw loop: psi -> U4c [N m].
    pub yaw: PidGains,
    /// Altitude loop: z -> U1c - m g [N].
    pub altitude: PidGains,
}

impl Gains {
    /// Paper Table 2, with N = 100 rad/s and b = c = 1.
    pub const PAPER: Gains = Gains {
        roll: PidGains::new(1.0, 0.01, 1.2),
        pitch: PidGains::new(1.0, 0.01, 1.0),
        yaw: PidGains::new(0.8, 0.01, 1.1),
        altitude: PidGains::new(3.0, 0.85, 3.0),
    };

    /// The gains of one axis.
    pub fn axis(&self, axis: Axis) -> &PidGains {
        match axis {
            Axis::Roll => &self.roll,
            Axis::Pitch => &self.pitch,
            Axis::Yaw => &self.yaw,
            Axis::Altitude => &self.altitude,
        }
    }

    /// The gains of one axis, to change.
    pub fn axis_mut(&mut self, axis: Axis) -> &mut PidGains {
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
}

/// Controller options that are readings of the paper, not gains, and what
/// a flight stack puts between the loops and the motors (spec section 7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSettings {
    /// What `optimize` tunes and a scenario's seed gains fly: `pid` (the
    /// paper's, the default) or `cascade`. A gain file flies its own.
    pub structure: Structure,
    /// Clamping anti-windup on all four integrators (default: on).
    pub anti_windup: bool,
    /// Divide the thrust command by cos(phi) cos(theta) (default: off, as the paper).
    pub tilt_compensation: bool,
    /// Transport delay from the controller's output to the motor commands
    /// [s] (ESC, allocation), flown as whole control periods, rounded up
    /// ([`ControllerSettings::delay_periods`]); default 0 (spec 7c).
    #[serde(skip_serializing_if = "crate::scenario::is_zero")]
    pub delay_s: f64,
    /// Cutoff [Hz] of the gyro's second-order Butterworth low-pass on the
    /// body rates the loops read (PX4's IMU_GYRO_CUTOFF, `LowPassFilter2p`);
    /// 0, the default, is no filter.
    #[serde(skip_serializing_if = "crate::scenario::is_zero")]
    pub gyro_cutoff_hz: f64,
    /// Cutoff [Hz] of the first-order low-pass on the yaw loop's output
    /// (PX4's MC_YAW_TQ_CUTOFF); 0, the default, is no filter.
    #[serde(skip_serializing_if = "crate::scenario::is_zero")]
    pub yaw_torque_cutoff_hz: f64,
    /// The rotors the flight stack's allocator assumes, in PX4's terms
    /// (CA_ROTORn_PX, _PY, _KM, _CT; spec 7a): the cascade's normalised
    /// outputs are then mixed by PX4's normalised pseudo-inverse and
    /// desaturation. Absent, the default: the vehicle's own force map is
    /// inverted, and the cascade's outputs are scaled by [`authority`].
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<[crate::allocation::AllocationRotor; 4]>")]
    pub allocation: Option<Px4Allocation>,
    /// With `allocation`, the rotor speeds [rad/s] of a motor command of 0
    /// and of 1 (PX4's SIM_GZ_EC_MIN and _MAX); default the vehicle's
    /// Omega_min and Omega_max.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_map: Option<MotorMap>,
    /// The hover feed-forward is the flown vehicle's, not the nominal one's:
    /// PX4's hover thrust estimator (MPC_USE_HTE, on by default) has
    /// converged in the hover before the case, so a vehicle a few percent
    /// off its model starts trimmed, as it would in flight, and each
    /// rollout starts at its own vehicle's hover. Off, the default: the
    /// paper's nominal m g, the nominal vehicle's rotor speeds.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub hover_estimator: bool,
}

/// How a normalised motor command u in [0, 1] becomes a rotor speed
/// command: `omega_min + (omega_max - omega_min) u`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MotorMap {
    /// The speed commanded at u = 0 [rad/s].
    pub omega_min_rad_s: f64,
    /// The speed commanded at u = 1 [rad/s].
    pub omega_max_rad_s: f64,
}

impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            structure: Structure::Pid,
            anti_windup: true,
            tilt_compensation: false,
            delay_s: 0.0,
            gyro_cutoff_hz: 0.0,
            yaw_torque_cutoff_hz: 0.0,
            allocation: None,
            motor_map: None,
            hover_estimator: false,
        }
    }
}

/// The rate error at which PX4's rate integrator stops integrating:
/// radians(400) (`RateControl::updateIntegral`, docs/cascade.md section 1).
pub const PX4_INTEGRATOR_ZERO_RAD_S: f64 = 400.0 * std::f64::consts::PI / 180.0;

/// The most control periods a transport delay may take: the delay line
/// holds one rotor command per period and lane.
pub const MAX_DELAY_PERIODS: usize = 1000;

/// The longest transport delay a scenario may give [s].
pub const MAX_DELAY_S: f64 = 0.5;

impl ControllerSettings {
    /// The delay in whole periods of a loop at `control_hz`, rounded up
    /// (4 ms at 400 Hz is 2 periods); the tolerance keeps an exact multiple
    /// of the period from rounding up past itself.
    pub fn delay_periods(&self, control_hz: f64) -> usize {
        (self.delay_s * control_hz - 1e-9).ceil().max(0.0) as usize
    }

    /// The rotor speeds [rad/s] of a motor command of 0 and 1 on `vehicle`.
    pub fn motor_range(&self, vehicle: &Vehicle) -> (f64, f64) {
        match &self.motor_map {
            Some(m) => (m.omega_min_rad_s, m.omega_max_rad_s),
            None => (vehicle.omega_min_rad_s, vehicle.omega_max_rad_s),
        }
    }

    /// The normalised collective thrust of hover of the cascade on
    /// `vehicle` (PX4's MPC_THR_HOVER, ArduPilot's MOT_THST_HOVER): on
    /// PX4's allocation the motor command that holds it
    /// ([`Mixer::hover_command`]), else [`crate::hover_thrust`], for a
    /// thrust linear in the command.
    pub fn hover_thrust(&self, vehicle: &Vehicle) -> f64 {
        let mixer = Mixer::of(vehicle, self, Structure::Cascade);
        if mixer.is_normalised() {
            mixer.hover_command()
        } else {
            crate::cascade::hover_thrust(vehicle)
        }
    }

    /// What one unit of each cascaded loop's output is, indexed by
    /// [`Axis::index`]: on PX4's allocation the normalised torque itself
    /// (1) and, for altitude, an acceleration of g moving the normalised
    /// thrust by the hover thrust Th (PX4: thrust = Th (1 + a / g)); else
    /// [`authority`] in N m and kg.
    pub fn output_scale(&self, mixer: &Mixer, vehicle: &Vehicle) -> [f64; 4] {
        if mixer.is_normalised() {
            let th = mixer.hover_command();
            [1.0, 1.0, 1.0, th / vehicle.gravity_m_s2]
        } else {
            authority(vehicle)
        }
    }

    /// Adds every problem of these settings to `problems`, below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        if let Some(m) = &self.motor_map {
            let at = format!("{path}.motor_map");
            problems.non_negative(&format!("{at}.omega_min_rad_s"), m.omega_min_rad_s);
            problems.positive(&format!("{at}.omega_max_rad_s"), m.omega_max_rad_s);
            if m.omega_max_rad_s <= m.omega_min_rad_s {
                problems.push(
                    format!("{at}.omega_max_rad_s"),
                    format!(
                        "must be above omega_min_rad_s ({}), got {}",
                        m.omega_min_rad_s, m.omega_max_rad_s
                    ),
                );
            }
        }
        for (name, v) in [
            ("gyro_cutoff_hz", self.gyro_cutoff_hz),
            ("yaw_torque_cutoff_hz", self.yaw_torque_cutoff_hz),
        ] {
            problems.non_negative(&format!("{path}.{name}"), v);
        }
        let field = format!("{path}.delay_s");
        if problems.finite(&field, self.delay_s) && !(0.0..=MAX_DELAY_S).contains(&self.delay_s) {
            problems.push(
                field,
                format!("must be in [0, {MAX_DELAY_S}] s, got {}", self.delay_s),
            );
        }
    }
}

/// Below this cos(phi) cos(theta), tilt compensation stops growing the thrust
/// command (about 84 deg of combined tilt). Fixed, not a setting: it only
/// keeps 1/cos finite near the flip, where the rollout is about to be
/// declared diverged (|phi| or |theta| > pi/2) anyway; at the tilts any case
/// flies (under 30 deg, cos > 0.87) it is never reached.
const MIN_TILT_COSINE: f64 = 0.1;

/// What the controller outputs at one sample (`T` is `f64`, or [`Lanes`]
/// for a batch, with one saturation flag per lane in `M`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput<T = f64, M = bool> {
    /// PID outputs u_roll, u_pitch, u_yaw, u_alt (indexed by [`Axis::index`]).
    pub loop_output: [T; 4],
    /// Commanded generalised forces U1c, U2c, U3c, U4c [N, N m].
    pub commanded: [T; 4],
    /// Rotor speed commands after clamping [rad/s].
    pub omega_cmd: [T; 4],
    /// Whether the mixer clamped any rotor.
    pub saturated: M,
    /// The rates the loops read, after the gyro (roll, pitch, yaw [rad/s]
    /// and the climb rate [m/s]): what PX4 logs as its angular velocity.
    pub rates: [T; 4],
    /// The error each loop's integrator takes: the angle error of a one-loop
    /// PID, the rate error e_w of the cascade (its rate setpoint is
    /// `rates + loop_error`).
    pub loop_error: [T; 4],
}

/// The four loops: the paper's PIDs, or the flight stacks' cascade.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Loops<const L: usize> {
    Pid([Pid<L>; 4]),
    Cascade([CascadeLoop<L>; 4]),
}

/// Four PID loops (or cascaded loops) and a mixer, built on the controller's (nominal) vehicle,
/// for each of `L` rollouts flown together (one, by default) that share the
/// nominal vehicle and settings but not the gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightController<const L: usize = 1> {
    loops: Loops<L>,
    mixer: Mixer,
    /// Each lane's collective command of hover: m g [N], or PX4's
    /// normalised thrust, of the nominal vehicle unless estimated
    /// ([`FlightController::with_hover_of`]).
    hover_thrust_n: Lanes<L>,
    tilt_compensation: bool,
    /// The yaw torque low-pass's coefficient (None: off) and its output.
    yaw_alpha: Option<f64>,
    yaw_torque: Lanes<L>,
}

impl FlightController {
    /// A controller sampled every `ts` seconds, with zero loop states.
    pub fn new(vehicle: &Vehicle, gains: &Gains, settings: &ControllerSettings, ts: f64) -> Self {
        FlightController::lanes(vehicle, &[*gains], settings, ts)
    }

    /// One sample: references, measurements and measured rates indexed by
    /// [`Axis::index`] (roll, pitch, yaw [rad], altitude [m]; their rates).
    #[inline]
    pub fn update(
        &mut self,
        reference: &[f64; 4],
        measured: &[f64; 4],
        rates: &[f64; 4],
    ) -> ControlOutput {
        let one = |v: &[f64; 4]| v.map(|x| Lanes([x]));
        let out = self.update_lanes(&one(reference), &one(measured), &one(rates));
        let scalar = |v: [Lanes<1>; 4]| v.map(|x| x.0[0]);
        ControlOutput {
            loop_output: scalar(out.loop_output),
            commanded: scalar(out.commanded),
            omega_cmd: scalar(out.omega_cmd),
            saturated: out.saturated[0],
            rates: scalar(out.rates),
            loop_error: scalar(out.loop_error),
        }
    }
}

impl<const L: usize> FlightController<L> {
    /// One controller per lane, lane i with `gains[i]`.
    pub fn lanes(
        vehicle: &Vehicle,
        gains: &[Gains; L],
        settings: &ControllerSettings,
        ts: f64,
    ) -> Self {
        let pid = |axis| {
            let g: [PidGains; L] = std::array::from_fn(|i| *gains[i].axis(axis));
            Pid::lanes(&g, ts, settings.anti_windup)
        };
        let mixer = Mixer::of(vehicle, settings, Structure::Pid);
        Self::with_loops(Loops::Pid(Axis::ALL.map(pid)), mixer, settings, ts)
    }

    /// The loops with `mixer` and its hover feed-forward.
    fn with_loops(loops: Loops<L>, mixer: Mixer, settings: &ControllerSettings, ts: f64) -> Self {
        let yaw_alpha = crate::filter::alpha(settings.yaw_torque_cutoff_hz, ts);
        Self {
            loops,
            hover_thrust_n: Lanes::splat(mixer.hover_command()),
            mixer,
            tilt_compensation: settings.tilt_compensation,
            yaw_alpha: (yaw_alpha < 1.0).then_some(yaw_alpha),
            yaw_torque: Lanes::splat(0.0),
        }
    }

    /// One cascade per lane, lane i with `gains[i]` (`docs/cascade.md`), its
    /// normalised outputs scaled by the vehicle's [`authority`].
    pub fn cascade_lanes(
        vehicle: &Vehicle,
        gains: &[CascadeGains; L],
        settings: &ControllerSettings,
        ts: f64,
    ) -> Self {
        let mixer = Mixer::of(vehicle, settings, Structure::Cascade);
        let scale = settings.output_scale(&mixer, vehicle);
        let cascade = |axis: Axis| {
            let g: [CascadeLoopGains; L] = std::array::from_fn(|i| *gains[i].axis(axis));
            let rate_loop = CascadeLoop::lanes(&g, scale[axis.index()], ts, settings.anti_windup);
            match axis {
                Axis::Altitude => rate_loop,
                _ => rate_loop.with_integrator_factor(PX4_INTEGRATOR_ZERO_RAD_S),
            }
        };
        Self::with_loops(Loops::Cascade(Axis::ALL.map(cascade)), mixer, settings, ts)
    }

    /// This controller with lane i's hover feed-forward the command under
    /// which its rotors carry `plants[i]` ([`Mixer::hover_command_on`]; the
    /// nominal vehicle's own where it is that one): a hover thrust
    /// estimator converged on each lane's vehicle.
    pub fn with_hover_of(mut self, plants: &[&Vehicle; L], nominal: &Vehicle) -> Self {
        for (h, plant) in self.hover_thrust_n.0.iter_mut().zip(plants) {
            if *plant != nominal {
                *h = self.mixer.hover_command_on(plant);
            }
        }
        self
    }

    /// Lane i is lane `from[i]` of `self`, loop states and all.
    pub fn gathered<const M: usize>(&self, from: &[usize; M]) -> FlightController<M> {
        FlightController {
            loops: match &self.loops {
                Loops::Pid(loops) => Loops::Pid(loops.each_ref().map(|p| p.gathered(from))),
                Loops::Cascade(loops) => Loops::Cascade(loops.each_ref().map(|c| c.gathered(from))),
            },
            mixer: self.mixer,
            hover_thrust_n: self.hover_thrust_n.gather(from),
            tilt_compensation: self.tilt_compensation,
            yaw_alpha: self.yaw_alpha,
            yaw_torque: self.yaw_torque.gather(from),
        }
    }

    /// [`FlightController::update`] of every lane.
    #[inline(always)]
    pub fn update_lanes(
        &mut self,
        reference: &[Lanes<L>; 4],
        measured: &[Lanes<L>; 4],
        rates: &[Lanes<L>; 4],
    ) -> ControlOutput<Lanes<L>, Mask<L>> {
        self.update_offset_lanes(reference, measured, rates, None)
    }

    /// [`FlightController::update_lanes`] with `rate_offset` (roll, pitch,
    /// yaw [rad/s]) added to the cascade's rate setpoints after the
    /// attitude loops ([`CascadeLoop::output_offset_lanes`]): an
    /// identification flight's rate excitation. The one-loop PID has no
    /// rate setpoint and takes none (a scenario that asks for it is
    /// refused).
    #[inline(always)]
    pub fn update_offset_lanes(
        &mut self,
        reference: &[Lanes<L>; 4],
        measured: &[Lanes<L>; 4],
        rates: &[Lanes<L>; 4],
        rate_offset: Option<&[Lanes<L>; 3]>,
    ) -> ControlOutput<Lanes<L>, Mask<L>> {
        let mut loop_output = [Lanes::splat(0.0); 4];
        let mut errors = [Lanes::splat(0.0); 4];
        for i in 0..4 {
            (loop_output[i], errors[i]) = match &mut self.loops {
                Loops::Pid(pids) => {
                    let out = pids[i].output_lanes(reference[i], measured[i], rates[i]);
                    (out.u, out.error)
                }
                Loops::Cascade(loops) => {
                    let offset = rate_offset.and_then(|o| o.get(i).copied());
                    let out =
                        loops[i].output_offset_lanes(reference[i], measured[i], rates[i], offset);
                    (out.u, out.rate_error)
                }
            };
        }
        if let Some(alpha) = self.yaw_alpha {
            // PX4's MC_YAW_TQ_CUTOFF: y += alpha (x - y) on the yaw output.
            let yaw = &mut loop_output[Axis::Yaw.index()];
            self.yaw_torque += alpha * (*yaw - self.yaw_torque);
            *yaw = self.yaw_torque;
        }
        let mut thrust = self.hover_thrust_n + loop_output[Axis::Altitude.index()];
        if self.tilt_compensation {
            let tilt = measured[Axis::Roll.index()].cos() * measured[Axis::Pitch.index()].cos();
            thrust = thrust / tilt.max(Lanes::splat(MIN_TILT_COSINE));
        }
        let commanded = [
            thrust,
            loop_output[Axis::Roll.index()],
            loop_output[Axis::Pitch.index()],
            loop_output[Axis::Yaw.index()],
        ];
        let mixed = self.mixer.mix_lanes(&commanded);
        for axis in Axis::ALL {
            let g = axis.generalised_force();
            let s = commanded[g] - mixed.delivered[g];
            // Rounding in eqs. 23-26 is not saturation.
            let real = s
                .abs()
                .test(1e-9 * (1.0 + commanded[g].abs()), |a, b| a > b);
            let shortfall = Lanes::select(and(mixed.clamped, real), s, Lanes::splat(0.0));
            let i = axis.index();
            match &mut self.loops {
                Loops::Pid(pids) => pids[i].advance_integral_lanes(errors[i], shortfall),
                Loops::Cascade(loops) => loops[i].advance_integral_lanes(errors[i], shortfall),
            }
        }
        ControlOutput {
            loop_output,
            commanded,
            omega_cmd: mixed.omega_cmd,
            saturated: mixed.clamped,
            rates: *rates,
            loop_error: errors,
        }
    }
}
