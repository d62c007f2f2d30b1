//! Scenario files: a vehicle, seed gains, simulation settings and named cases
//! (reference steps, disturbances, sensor noise), with optional parameter
//! uncertainty for seeded Monte Carlo draws. Files are JSON with a `schema`
//! field, strict throughout: unknown fields are refused, and every physical
//! problem is reported at once with its field path.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::Axis;
use crate::cascade::CascadeGains;
use crate::controller::{ControllerSettings, Gains, MAX_DELAY_PERIODS, MAX_DELAY_S};
use crate::dynamics::External;
use crate::error::Error;
use crate::structure::{ControlGains, Structure};
use crate::validate::Problems;
use crate::vehicle::Vehicle;

/// The scenario schema this version reads and writes.
pub const SCENARIO_SCHEMA: &str = "quadtune.scenario/1";

/// Longest case a scenario may ask for [s]: bounds the work of one rollout.
pub const MAX_DURATION_S: f64 = 1e5;

/// Highest controller rate a scenario may ask for [Hz].
pub const MAX_CONTROL_HZ: f64 = 1e6;

/// Most Monte Carlo samples a scenario may ask for.
pub const MAX_SAMPLES: usize = 1_000_000;

/// Most RK4 steps per control period: at the paper's 1 kHz, a 10 us step,
/// far below the rotors' and the frame's time constants; more is work and
/// no accuracy.
pub const MAX_SUBSTEPS: u32 = 100;

/// Longest scenario name, in characters.
pub const MAX_NAME_CHARS: usize = 200;

/// Longest scenario description, in characters.
pub const MAX_DESCRIPTION_CHARS: usize = 10_000;

/// Refuses free text that is empty (a name), longer than `max` characters,
/// or holds a control character or a Unicode line or paragraph separator
/// (line feeds and TABs are allowed in `multiline` text): a name goes into
/// results, reports and parameter-file comments, where a line break could
/// start a row of its own.
fn validate_text(path: &str, text: &str, max: usize, multiline: bool, p: &mut Problems) {
    let allowed = |c: char| multiline && matches!(c, '\n' | '\t');
    let chars = text.chars().count();
    if !multiline && text.trim().is_empty() {
        p.push(path, "must not be empty");
    } else if chars > max {
        p.push(
            path,
            format!("must be at most {max} characters, got {chars}"),
        );
    } else if let Some(c) = text
        .chars()
        .find(|&c| !allowed(c) && (c.is_control() || matches!(c, '\u{2028}' | '\u{2029}')))
    {
        p.push(path, format!("must not hold the control character {:?}", c));
    }
}

/// A suite of cases on one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Must be `quadtune.scenario/1` ([`SCENARIO_SCHEMA`]).
    #[schemars(extend("const" = "quadtune.scenario/1"))]
    pub schema: String,
    /// Short name, written into results.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The vehicle; also the controller's nominal model under uncertainty.
    pub vehicle: Vehicle,
    /// Seed gains (the paper's Table 2 in the paper suite), and the paper
    /// gains that results are compared with.
    pub gains: Gains,
    /// The cascade's seed gains, for `controller.structure` cascade; without
    /// them the cascade is seeded with `gains` mapped
    /// ([`crate::CascadeGains::mapped_pid`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cascade_gains: Option<CascadeGains>,
    /// The structure tuned, anti-windup and tilt compensation.
    #[serde(default)]
    pub controller: ControllerSettings,
    /// Controller rate and integrator step.
    #[serde(default)]
    pub simulation: SimSettings,
    /// The cases, each run from hover at the origin.
    pub cases: Vec<Case>,
    /// The gyro's noise and tones (spec 7d; default: a perfect gyro).
    #[serde(default, skip_serializing_if = "Sensors::is_perfect")]
    pub sensors: Sensors,
    /// Parameter uncertainty and the number of draws.
    #[serde(default)]
    pub monte_carlo: MonteCarlo,
    /// What the tuner optimises (cost weights, limits, budget): read, strictly,
    /// by quadtune-tune; this crate only carries it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tuning: Option<serde_json::Value>,
    /// A plant file (spec 8, `quadtune identify`), relative to the
    /// scenario file: [`Scenario::from_file`] flies it
    /// ([`Scenario::with_plant`]) and leaves this empty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
}

/// How time is discretised (spec section 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Controller rate [Hz] (default 1000); its output is held between samples.
    pub control_hz: f64,
    /// RK4 steps per control period (default 1): dt = 1 / (control_hz substeps).
    pub substeps: u32,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            control_hz: 1000.0,
            substeps: 1,
        }
    }
}

impl SimSettings {
    /// Control period Ts [s].
    pub fn control_period_s(&self) -> f64 {
        1.0 / self.control_hz
    }

    /// The number of control periods in `duration_s`.
    pub fn periods(&self, duration_s: f64) -> usize {
        (duration_s * self.control_hz).round() as usize
    }

    /// The first sample index k with t_k = k / control_hz >= `t_s`.
    pub fn first_sample_at(&self, t_s: f64) -> usize {
        // The tolerance keeps 0.5 s at 1 kHz on sample 500 despite rounding.
        (t_s * self.control_hz - 1e-9).ceil().max(0.0) as usize
    }
}

/// One simulated manoeuvre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Name, unique in the scenario; letters, digits, `-`, `_`, `.`.
    pub name: String,
    /// Length [s], a whole number of control periods.
    pub duration_s: f64,
    /// Reference steps, at most one per axis.
    #[serde(default)]
    pub steps: Vec<ReferenceStep>,
    /// Forces and torques from outside.
    #[serde(default)]
    pub disturbances: Vec<Disturbance>,
    /// Noise on the measured angles and altitude.
    #[serde(default)]
    pub noise: SensorNoise,
    /// Present in a regulation case (spec 4c): no reference steps, every
    /// reference held at hover, the disturbances push this axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regulation: Option<Regulation>,
    /// Reference doublets that excite the rate loops for identification
    /// (spec 8): a flight to log, not a case to score.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub excitation: Option<Excitation>,
}

/// A system-identification flight's excitation: each axis of `axes` in
/// turn, for `axis_s` from `start_s`, is excited by `kind`, and is left
/// alone between and after. The rate setpoint and the torque then vary
/// over the band a rate-plant fit needs.
///
/// - [`ExcitationKind::Doublets`] (the default): the attitude reference
///   switches between +/- `amplitude_rad` after half-periods cycling
///   through [`Excitation::HALF_PERIODS_S`] (from about the rate loop's
///   bandwidth down to the attitude loop's), and is 0 between and after.
/// - [`ExcitationKind::RateSteps`]: PX4's multicopter autotune, steps of
///   `amplitude_rad_s` added to the rate setpoint after the attitude loop
///   ([`Excitation::rate_step`]).
/// - [`ExcitationKind::Chirp`]: a logarithmic sine sweep of
///   `amplitude_rad_s` over `chirp_hz` added at the same point
///   ([`Excitation::chirp`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Excitation {
    /// The axes excited, in turn: roll, pitch or yaw, each at most once.
    pub axes: Vec<Axis>,
    /// When the first axis's excitation begins [s].
    pub start_s: f64,
    /// How long each axis is excited [s].
    pub axis_s: f64,
    /// What is injected, and where (default: `doublets`).
    #[serde(default, skip_serializing_if = "ExcitationKind::is_doublets")]
    pub kind: ExcitationKind,
    /// `doublets` only, and needed there: the attitude reference's size
    /// [rad], in (0, 0.5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude_rad: Option<f64>,
    /// `rate_steps` and `chirp` only, and needed there: the size of what is
    /// added to the rate setpoint [rad/s], in (0, 6] (PX4's
    /// `MC_AT_SYSID_AMP`, default 0.7, range 0.1 to 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude_rad_s: Option<f64>,
    /// `chirp` only: the band swept [Hz], from and to, 0 < from < to <= half
    /// the loop's rate (default: [`Excitation::CHIRP_HZ`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chirp_hz: Option<[f64; 2]>,
}

/// What an [`Excitation`] injects, and where.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    /// Attitude-reference doublets of `amplitude_rad`.
    #[default]
    Doublets,
    /// PX4 autotune's steps of `amplitude_rad_s` on the rate setpoint.
    RateSteps,
    /// A logarithmic sine sweep of `amplitude_rad_s` on the rate setpoint.
    Chirp,
}

impl ExcitationKind {
    /// Every kind, in the order of their names.
    pub const ALL: [ExcitationKind; 3] = [Self::Doublets, Self::RateSteps, Self::Chirp];

    /// The name a file gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Doublets => "doublets",
            Self::RateSteps => "rate_steps",
            Self::Chirp => "chirp",
        }
    }

    /// Parses a name as written by [`ExcitationKind::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether it is the default, [`ExcitationKind::Doublets`].
    pub fn is_doublets(&self) -> bool {
        *self == Self::Doublets
    }

    /// Whether it adds to the rate setpoint (and so needs the cascade).
    pub fn sets_rate(self) -> bool {
        self != Self::Doublets
    }
}

impl std::fmt::Display for ExcitationKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Excitation {
    /// The half-periods the doublets' square wave cycles through [s].
    pub const HALF_PERIODS_S: [f64; 6] = [0.1, 0.2, 0.4, 0.15, 0.3, 0.6];

    /// The period of PX4 autotune's signal [s]: it is computed in
    /// `mc_autotune_attitude_control`'s publishing loop
    /// (`_publishing_dt_s = 100e-3f`) and held in between.
    pub const RATE_STEP_TICK_S: f64 = 0.1;

    /// The coefficient of the low-pass whose output the steps lose:
    /// `_signal_filter.setParameters(_publishing_dt_s, .2f)`, PX4's
    /// `AlphaFilter`, alpha = dt / (dt + tau) = 0.1 / (0.1 + 0.2).
    pub const RATE_STEP_ALPHA: f64 = 0.1 / (0.1 + 0.2);

    /// The chirp's default band [Hz]: PX4's `FW_AT_SYSID_F0` and
    /// `FW_AT_SYSID_F1` defaults (fixed-wing autotune, the PX4 autotune
    /// that sweeps).
    pub const CHIRP_HZ: [f64; 2] = [1.0, 20.0];

    /// The largest `amplitude_rad_s` (`MC_AT_SYSID_AMP`'s maximum) [rad/s].
    pub const MAX_AMPLITUDE_RAD_S: f64 = 6.0;

    /// The attitude reference of `axis` at `t` where the excitation sets it
    /// (doublets only).
    #[inline]
    pub fn reference(&self, axis: Axis, t: f64) -> Option<f64> {
        if self.kind != ExcitationKind::Doublets {
            return None;
        }
        let slot = self.axes.iter().position(|&a| a == axis)?;
        let from = self.start_s + slot as f64 * self.axis_s;
        let mut s = t - from;
        if s < 0.0 || s >= self.axis_s {
            return Some(0.0);
        }
        let cycle: f64 = Self::HALF_PERIODS_S.iter().sum();
        s %= cycle;
        let mut sign = 1.0;
        for half in Self::HALF_PERIODS_S {
            if s < half {
                break;
            }
            s -= half;
            sign = -sign;
        }
        Some(sign * self.amplitude_rad.unwrap_or(0.0))
    }

    /// What the excitation adds to the rate setpoint of `axis` at `t`
    /// [rad/s]: 0 for doublets, for an axis not excited, and outside the
    /// axis's `axis_s`.
    #[inline]
    pub fn rate_offset(&self, axis: Axis, t: f64) -> f64 {
        let Some(slot) = self.axes.iter().position(|&a| a == axis) else {
            return 0.0;
        };
        let s = t - (self.start_s + slot as f64 * self.axis_s);
        if s < 0.0 || s >= self.axis_s {
            return 0.0;
        }
        let a = self.amplitude_rad_s.unwrap_or(0.0);
        match self.kind {
            ExcitationKind::Doublets => 0.0,
            ExcitationKind::RateSteps => a * Self::rate_step(s),
            ExcitationKind::Chirp => {
                let [f0, f1] = self.chirp_hz.unwrap_or(Self::CHIRP_HZ);
                a * Self::chirp(f0, f1, self.axis_s, s)
            }
        }
    }

    /// PX4 multicopter autotune's signal `s` seconds into an axis, per unit
    /// of `MC_AT_SYSID_AMP`, as
    /// `McAutotuneAttitudeControl::getIdentificationSignal`
    /// (src/modules/mc_autotune_attitude_control/mc_autotune_attitude_control.cpp)
    /// computes it every [`Excitation::RATE_STEP_TICK_S`] and
    /// `MulticopterAttitudeControl::Run` (src/modules/mc_att_control/
    /// mc_att_control_main.cpp) adds it to the attitude loop's rate
    /// setpoint (`rates_sp += Vector3f(pid_autotune.rate_sp)`, after the
    /// attitude loop's own rate limit), in the states roll, pitch and yaw:
    /// a step between 0 and 1 (`_signal_sign` 1 or 0) that switches after
    /// 6, then 10, 9, ..., 2, then 6, 5, 4, 3, 2 (repeated) ticks
    /// (`_steps_counter` from 5, `_max_steps` from 10 down to 1, then from
    /// 5), less its own low-pass ([`Excitation::RATE_STEP_ALPHA`], the
    /// filter's state before the tick's update): a high-passed square
    /// wave that jumps by 1 at each switch and decays with 0.2 s.
    ///
    /// The low-pass is summed over the last 128 ticks only (the older ones
    /// weigh less than (2/3)^128, 3e-23), so the signal is a function of
    /// `s` and costs the same at any point of a long excitation.
    pub fn rate_step(s: f64) -> f64 {
        let n = (s / Self::RATE_STEP_TICK_S + 1e-9).floor() as usize;
        let first = n.saturating_sub(128);
        let (mut segment, mut left) = Self::rate_step_segment(first);
        let mut lowpass = 0.0;
        for _ in first..n {
            let level = if segment % 2 == 0 { 1.0 } else { 0.0 };
            lowpass += Self::RATE_STEP_ALPHA * (level - lowpass);
            left -= 1;
            if left == 0 {
                segment += 1;
                left = Self::rate_step_length(segment);
            }
        }
        let level = if segment % 2 == 0 { 1.0 } else { 0.0 };
        level - lowpass
    }

    /// How many ticks segment `i` of [`Excitation::rate_step`] lasts.
    fn rate_step_length(i: usize) -> usize {
        match i {
            0 => 6,
            1..=9 => 11 - i,
            _ => 6 - (i - 10) % 5,
        }
    }

    /// The segment tick `n` falls in and the ticks left in it, itself
    /// included.
    fn rate_step_segment(n: usize) -> (usize, usize) {
        // The first ten segments last 60 ticks, each later cycle of five 20.
        let (mut i, mut rest) = if n < 60 {
            (0, n)
        } else {
            (10 + 5 * ((n - 60) / 20), (n - 60) % 20)
        };
        while rest >= Self::rate_step_length(i) {
            rest -= Self::rate_step_length(i);
            i += 1;
        }
        (i, Self::rate_step_length(i) - rest)
    }

    /// PX4's logarithmic sine sweep `s` seconds into a sweep of
    /// `duration_s` from `f0_hz` to `f1_hz`, per unit of amplitude:
    /// `signal_generator::getLogSineSweep` (src/lib/system_identification/
    /// signal_generator.hpp), sin(2 pi f0 T (r^(s/T) - 1) / ln r), r =
    /// f1 / f0, the instantaneous frequency f0 r^(s/T). PX4's fixed-wing
    /// autotune injects it (`FW_AT_SYSID_TYPE` 2, its band
    /// `FW_AT_SYSID_F0`/`F1`); the multicopter autotune has only steps, so
    /// here it is added where those are, to the rate setpoint.
    pub fn chirp(f0_hz: f64, f1_hz: f64, duration_s: f64, s: f64) -> f64 {
        let ratio = f1_hz / f0_hz;
        let phase = std::f64::consts::TAU * f0_hz * duration_s * (ratio.powf(s / duration_s) - 1.0)
            / ratio.ln();
        phase.sin()
    }

    fn validate(&self, path: &str, case: &Case, sim: &SimSettings, p: &mut Problems) {
        for (j, &axis) in self.axes.iter().enumerate() {
            let ap = format!("{path}.axes[{j}]");
            if axis == Axis::Altitude {
                p.push(&ap, "only roll, pitch and yaw are excited");
            } else if self.axes[..j].contains(&axis) {
                p.push(&ap, format!("{axis} is excited twice"));
            }
            if case.step(axis).is_some() {
                p.push(&ap, format!("{axis} also has a reference step"));
            }
        }
        if self.axes.is_empty() {
            p.push(format!("{path}.axes"), "needs at least one axis");
        }
        p.non_negative(&format!("{path}.start_s"), self.start_s);
        p.positive(&format!("{path}.axis_s"), self.axis_s);
        let kind = self.kind;
        let (needed, other, max, unit) = if kind.sets_rate() {
            (
                ("amplitude_rad_s", self.amplitude_rad_s),
                ("amplitude_rad", self.amplitude_rad),
                Self::MAX_AMPLITUDE_RAD_S,
                "rad/s",
            )
        } else {
            (
                ("amplitude_rad", self.amplitude_rad),
                ("amplitude_rad_s", self.amplitude_rad_s),
                0.5,
                "rad",
            )
        };
        let field = format!("{path}.{}", needed.0);
        match needed.1 {
            None => p.push(&field, format!("{kind} needs it")),
            Some(a) => {
                if p.finite(&field, a) && !(a > 0.0 && a <= max) {
                    p.push(&field, format!("must be in (0, {max}] {unit}, got {a}"));
                }
            }
        }
        if other.1.is_some() {
            p.push(
                format!("{path}.{}", other.0),
                format!("{kind} takes {}, not {}", needed.0, other.0),
            );
        }
        match (kind, self.chirp_hz) {
            (ExcitationKind::Chirp, Some([f0, f1])) => {
                let field = format!("{path}.chirp_hz");
                let nyquist = sim.control_hz / 2.0;
                if p.finite(&field, f0)
                    && p.finite(&field, f1)
                    && !(f0 > 0.0 && f0 < f1 && f1 <= nyquist)
                {
                    p.push(
                        &field,
                        format!(
                            "must be [from, to] with 0 < from < to <= {nyquist} Hz (half the loop's rate), got [{f0}, {f1}]"
                        ),
                    );
                }
            }
            (ExcitationKind::Chirp, None) => {
                let [_, f1] = Self::CHIRP_HZ;
                if sim.control_hz.is_finite() && f1 > sim.control_hz / 2.0 {
                    p.push(
                        format!("{path}.chirp_hz"),
                        format!(
                            "the default band ends at {f1} Hz, above half the loop's rate, {} Hz: give chirp_hz",
                            sim.control_hz / 2.0
                        ),
                    );
                }
            }
            (_, Some(_)) => p.push(format!("{path}.chirp_hz"), format!("{kind} sweeps no band")),
            (_, None) => {}
        }
        if case.regulation.is_some() {
            p.push(path, "a regulation case holds every reference at hover");
        }
    }
}

/// What a regulation case measures: the deviation of `axis` from its hover
/// reference after the first disturbance, in units of `scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Regulation {
    /// The axis the disturbances push.
    pub axis: Axis,
    /// The scale A [rad, or m for altitude]; default the axis's tracking
    /// step ([`Axis::tracking_step`]: 0.2 rad roll and pitch, 0.5 rad yaw, 1 m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
}

impl Regulation {
    /// The scale A, the default where none is written.
    pub fn scale(&self) -> f64 {
        self.scale.unwrap_or_else(|| self.axis.tracking_step())
    }
}

/// The reference of `axis` steps from 0 to `value` at `time_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReferenceStep {
    /// Which loop's reference steps.
    pub axis: Axis,
    /// When [s]; applies from the first control sample at or after it.
    pub time_s: f64,
    /// The new reference [rad, or m for altitude].
    pub value: f64,
}

/// Whether a disturbance pushes the centre of mass or turns the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceKind {
    /// A force [N] along a world axis x, y or z.
    Force,
    /// A torque [N m] about the roll, pitch or yaw axis.
    Torque,
}

/// The direction of a disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceAxis {
    /// World x (forces).
    X,
    /// World y (forces).
    Y,
    /// World z, up (forces).
    Z,
    /// Roll axis (torques).
    Roll,
    /// Pitch axis (torques).
    Pitch,
    /// Yaw axis (torques).
    Yaw,
}

/// A step (no `duration_s`) or a pulse of force or torque: a wind gust, a
/// payload. It is held over each integrator step from the step's start, so its
/// edges fall on integrator steps (within dt of the times written).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Force or torque.
    pub kind: DisturbanceKind,
    /// Direction: x, y, z for forces, roll, pitch, yaw for torques.
    pub axis: DisturbanceAxis,
    /// Onset [s].
    pub start_s: f64,
    /// Length of a pulse [s]; absent for a step that lasts to the end.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Size [N or N m], signed.
    pub magnitude: f64,
}

impl Disturbance {
    /// Whether it acts at time `t` [s].
    #[inline]
    pub fn active_at(&self, t: f64) -> bool {
        t >= self.start_s && self.duration_s.is_none_or(|d| t < self.start_s + d)
    }
}

/// Standard deviations of white Gaussian noise on each measurement, sampled
/// at the controller rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// On the measured roll [rad].
    pub roll_rad: f64,
    /// On the measured pitch [rad].
    pub pitch_rad: f64,
    /// On the measured yaw [rad].
    pub yaw_rad: f64,
    /// On the measured altitude [m].
    pub altitude_m: f64,
}

impl SensorNoise {
    /// Standard deviations indexed by [`Axis::index`].
    pub fn std_devs(&self) -> [f64; 4] {
        [self.roll_rad, self.pitch_rad, self.yaw_rad, self.altitude_m]
    }

    /// Whether any measurement is noisy.
    pub fn is_active(&self) -> bool {
        self.std_devs().iter().any(|&s| s > 0.0)
    }
}

/// What the gyro adds to the body rates the loops read (spec 7d): white
/// noise and tones, the same on roll, pitch and yaw, sampled at the
/// controller rate and seeded per rollout with the cases' other noise.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// Noise density [rad/s/sqrt(Hz)]: per sample a standard deviation of
    /// density sqrt(control_hz).
    pub gyro_noise_rad_s_sqrt_hz: f64,
    /// Sinusoids on every rate axis (a frame's vibration), phase 0 at t = 0.
    pub gyro_tones: Vec<GyroTone>,
}

/// One vibration tone on the gyro.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GyroTone {
    /// Frequency [Hz], below the controller's Nyquist rate.
    pub freq_hz: f64,
    /// Amplitude [rad/s].
    pub amplitude_rad_s: f64,
}

/// The most gyro tones a scenario may give.
pub const MAX_GYRO_TONES: usize = 16;

/// The largest gyro noise density a scenario may give [rad/s/sqrt(Hz)]
/// (a gyro a hundred times noisier than a vibrating frame's).
pub const MAX_GYRO_NOISE: f64 = 1.0;

impl Sensors {
    /// Whether the gyro adds nothing.
    pub fn is_perfect(&self) -> bool {
        self.gyro_noise_rad_s_sqrt_hz == 0.0 && self.gyro_tones.is_empty()
    }

    /// The per-sample standard deviation of the gyro noise at `control_hz`.
    pub fn gyro_sigma(&self, control_hz: f64) -> f64 {
        self.gyro_noise_rad_s_sqrt_hz * control_hz.sqrt()
    }

    fn validate(&self, control_hz: f64, p: &mut Problems) {
        let density = self.gyro_noise_rad_s_sqrt_hz;
        if p.finite("sensors.gyro_noise_rad_s_sqrt_hz", density)
            && !(0.0..=MAX_GYRO_NOISE).contains(&density)
        {
            p.push(
                "sensors.gyro_noise_rad_s_sqrt_hz",
                format!("must be in [0, {MAX_GYRO_NOISE}], got {density}"),
            );
        }
        if self.gyro_tones.len() > MAX_GYRO_TONES {
            p.push(
                "sensors.gyro_tones",
                format!(
                    "at most {MAX_GYRO_TONES} tones, got {}",
                    self.gyro_tones.len()
                ),
            );
            return;
        }
        for (i, tone) in self.gyro_tones.iter().enumerate() {
            let path = format!("sensors.gyro_tones[{i}]");
            let nyquist = control_hz / 2.0;
            if p.finite(&format!("{path}.freq_hz"), tone.freq_hz)
                && !(tone.freq_hz > 0.0 && tone.freq_hz < nyquist)
            {
                p.push(
                    format!("{path}.freq_hz"),
                    format!(
                        "must be in (0, {nyquist}) Hz (below the loop's Nyquist rate), got {}",
                        tone.freq_hz
                    ),
                );
            }
            p.non_negative(&format!("{path}.amplitude_rad_s"), tone.amplitude_rad_s);
        }
    }
}

/// Seeded Monte Carlo draws of the plant's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MonteCarlo {
    /// Number of draws a robust evaluation uses (default 1).
    pub samples: usize,
    /// Seed of the parameter draws and the sensor noise (default 0).
    pub seed: u64,
    /// Relative +/- ranges of the plant's parameters.
    pub uncertainty: Uncertainty,
    /// Whether the nominal vehicle is the first of the `samples` draws
    /// (default false: every draw is random).
    pub include_nominal: bool,
    /// How far [s] each random draw moves every disturbance that starts after
    /// its case's first one, +/- (default 0). A payload shift does not wait
    /// for the response to a gust to die away: with a gust case's offset
    /// always 2.5 s after its pulse, a soft loop can win by cancelling the
    /// offset with the integral it built against the pulse. The random
    /// draws' shifts cover the range one equal stratum each; the nominal
    /// vehicle and the star corners fly their cases as written.
    #[serde(skip_serializing_if = "is_zero")]
    pub disturbance_timing_s: f64,
}

/// Whether a field is 0, its default (serde's `skip_serializing_if`).
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl Default for MonteCarlo {
    fn default() -> Self {
        Self {
            samples: 1,
            seed: 0,
            uncertainty: Uncertainty::default(),
            include_nominal: false,
            disturbance_timing_s: 0.0,
        }
    }
}

impl MonteCarlo {
    /// The draws an evaluation flies: the nominal vehicle alone without
    /// uncertainty or disturbance timing; else `samples` draws, the nominal
    /// one first if included.
    pub fn draws(&self) -> Vec<Draw> {
        if !self.uncertainty.is_active() && self.disturbance_timing_s == 0.0 {
            return vec![Draw::Nominal];
        }
        let random = self.samples - usize::from(self.include_nominal);
        let nominal = self.include_nominal.then_some(Draw::Nominal);
        nominal
            .into_iter()
            .chain((0..random).map(Draw::Sample))
            .collect()
    }

    /// A +/- `fraction` box on the parameters spec 4d names (m, Ix, Iy,
    /// Iz, the thrust and drag coefficients, tau_m), `draws` draws with
    /// the nominal vehicle first.
    pub fn neighbourhood(fraction: f64, draws: usize, seed: u64) -> Self {
        Self {
            samples: draws,
            seed,
            uncertainty: Uncertainty {
                mass: fraction,
                ix: fraction,
                iy: fraction,
                iz: fraction,
                thrust_coeff: fraction,
                drag_coeff: fraction,
                tau_m: fraction,
                i_rotor: 0.0,
            },
            include_nominal: true,
            disturbance_timing_s: 0.0,
        }
    }
}

/// Each parameter of the plant is drawn uniformly from `nominal (1 +/- f)`.
/// The controller keeps the nominal values (mixer, hover feed-forward).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Uncertainty {
    /// Mass m.
    pub mass: f64,
    /// Roll inertia I_x.
    pub ix: f64,
    /// Pitch inertia I_y.
    pub iy: f64,
    /// Yaw inertia I_z.
    pub iz: f64,
    /// Thrust coefficient b.
    pub thrust_coeff: f64,
    /// Drag coefficient d.
    pub drag_coeff: f64,
    /// Motor time constant tau_m.
    pub tau_m: f64,
    /// Rotor inertia I_rotor.
    pub i_rotor: f64,
}

impl Uncertainty {
    /// The star corners of this box: one [`Draw::Star`] per end of each
    /// parameter's range that is not zero.
    pub fn star(&self) -> Vec<Draw> {
        self.fields()
            .iter()
            .enumerate()
            .filter(|(_, (_, f))| *f > 0.0)
            .flat_map(|(p, _)| [Draw::Star(2 * p), Draw::Star(2 * p + 1)])
            .collect()
    }

    /// `nominal` with parameter `k / 2` alone at the low or high end.
    fn corner(&self, nominal: &Vehicle, k: usize) -> Vehicle {
        let f = self.fields().get(k / 2).map_or(0.0, |x| x.1);
        let scale = if k.is_multiple_of(2) {
            1.0 - f
        } else {
            1.0 + f
        };
        let mut v = *nominal;
        if k / 2 == 6 {
            v.scale_motor_time(scale);
            return v;
        }
        let field = match k / 2 {
            0 => &mut v.mass_kg,
            1 => &mut v.ix_kg_m2,
            2 => &mut v.iy_kg_m2,
            3 => &mut v.iz_kg_m2,
            4 => &mut v.thrust_coeff,
            5 => &mut v.drag_coeff,
            _ => &mut v.i_rotor_kg_m2,
        };
        *field *= scale;
        v
    }

    fn fields(&self) -> [(&'static str, f64); 8] {
        [
            ("mass", self.mass),
            ("ix", self.ix),
            ("iy", self.iy),
            ("iz", self.iz),
            ("thrust_coeff", self.thrust_coeff),
            ("drag_coeff", self.drag_coeff),
            ("tau_m", self.tau_m),
            ("i_rotor", self.i_rotor),
        ]
    }

    /// Whether any parameter is uncertain.
    pub fn is_active(&self) -> bool {
        self.fields().iter().any(|&(_, f)| f > 0.0)
    }

    /// `nominal` with every uncertain parameter scaled by `1 + f u`, `u`
    /// uniform in [-1, 1] from `rng`; all eight draws are always made, so one
    /// parameter's range never shifts another's draw.
    pub fn perturb(&self, nominal: &Vehicle, rng: &mut impl Rng) -> Vehicle {
        let mut scale = |f: f64| 1.0 + f * rng.random_range(-1.0..=1.0);
        let mut v = *nominal;
        v.mass_kg *= scale(self.mass);
        v.ix_kg_m2 *= scale(self.ix);
        v.iy_kg_m2 *= scale(self.iy);
        v.iz_kg_m2 *= scale(self.iz);
        v.thrust_coeff *= scale(self.thrust_coeff);
        v.drag_coeff *= scale(self.drag_coeff);
        v.scale_motor_time(scale(self.tau_m));
        v.i_rotor_kg_m2 *= scale(self.i_rotor);
        v
    }
}

/// Which plant a rollout flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draw {
    /// The scenario's vehicle as written.
    Nominal,
    /// Monte Carlo draw number `i` of the scenario's uncertainty.
    Sample(usize),
    /// Corner `k` of the uncertainty's star: parameter `k / 2` (in the
    /// order of [`Uncertainty`]'s fields) alone at the low (`k` even) or high
    /// (`k` odd) end of its range, the others nominal.
    Star(usize),
}

/// A 64-bit mix (SplitMix64's finaliser): independent streams from
/// (seed, stream, index) without correlation between neighbours.
pub fn mix_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let mut z = seed
        ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const PARAMETER_STREAM: u64 = 1;
const NOISE_STREAM: u64 = 2;
const TIMING_STREAM: u64 = 3;

impl Scenario {
    /// Reads, parses and validates a scenario file.
    /// A `plant` it names is read relative to the file and flown
    /// ([`Scenario::with_plant`]).
    pub fn from_file(path: &Path) -> Result<Scenario, Error> {
        let scenario = Scenario::parsed(&crate::error::read_text(path)?, path)?;
        match &scenario.plant {
            Some(named) => {
                // Absolute or out of the scenario's folder, the path is
                // the user's choice; it is read as every input is.
                let plant_path = path.parent().unwrap_or(Path::new("")).join(named);
                scenario
                    .flying_plant_at(&plant_path, path)
                    .map_err(|e| e.named_by(path, "plant"))
            }
            None => {
                let problems = scenario.problems();
                crate::error::validated(scenario, path, problems)
            }
        }
    }

    /// This scenario flying the plant file at `plant_path` (whatever its
    /// own `plant` names); `origin` names the scenario in its own errors.
    pub fn flying_plant_at(&self, plant_path: &Path, origin: &Path) -> Result<Scenario, Error> {
        let mut base = self.clone();
        base.plant = None;
        let problems = base.problems();
        let base = crate::error::validated(base, origin, problems)?;
        let plant = crate::PlantFile::from_file(plant_path)?;
        base.with_plant(&plant).map_err(|problems| Error::Invalid {
            path: plant_path.to_path_buf(),
            problems,
        })
    }

    /// Parses and validates scenario JSON; `origin` names it in errors. A
    /// `plant` is a path relative to a scenario file, so JSON that is not
    /// read from a file cannot name one.
    pub fn from_json(text: &str, origin: &Path) -> Result<Scenario, Error> {
        let scenario = Scenario::parsed(text, origin)?;
        let mut problems = scenario.problems();
        if scenario.plant.is_some() {
            problems.push(
                "plant",
                "a plant file is named relative to a scenario file; read the scenario from its file",
            );
        }
        crate::error::validated(scenario, origin, problems)
    }

    fn parsed(text: &str, origin: &Path) -> Result<Scenario, Error> {
        crate::error::parse_json(text, origin, SCENARIO_SCHEMA)
    }

    /// Every physical and structural problem of this scenario.
    pub fn problems(&self) -> Problems {
        let mut p = Problems::default();
        validate_text("name", &self.name, MAX_NAME_CHARS, false, &mut p);
        validate_text(
            "description",
            &self.description,
            MAX_DESCRIPTION_CHARS,
            true,
            &mut p,
        );
        self.vehicle.validate("vehicle", &mut p);
        self.gains.validate("gains", &mut p);
        for (axis, why) in self.unmappable_seed(self.controller.structure) {
            p.push(
                format!("gains.{}", axis.name()),
                format!("{why}; give cascade_gains to seed the cascade"),
            );
        }
        if let Some(c) = &self.cascade_gains {
            c.validate("cascade_gains", &mut p);
        }
        self.controller.validate("controller", &mut p);
        let sim = &self.simulation;
        if sim.control_hz.is_finite() && sim.control_hz > 0.0 {
            self.sensors.validate(sim.control_hz, &mut p);
            let delay = &self.controller;
            if (0.0..=MAX_DELAY_S).contains(&delay.delay_s)
                && delay.delay_periods(sim.control_hz) > MAX_DELAY_PERIODS
            {
                p.push(
                    "controller.delay_s",
                    format!(
                        "{} s at {} Hz is {} control periods, more than {MAX_DELAY_PERIODS}",
                        delay.delay_s,
                        sim.control_hz,
                        delay.delay_periods(sim.control_hz)
                    ),
                );
            }
        }
        if p.finite("simulation.control_hz", sim.control_hz)
            && !(sim.control_hz > 0.0 && sim.control_hz <= MAX_CONTROL_HZ)
        {
            p.push(
                "simulation.control_hz",
                format!("must be in (0, {MAX_CONTROL_HZ}], got {}", sim.control_hz),
            );
        }
        if !(1..=MAX_SUBSTEPS).contains(&sim.substeps) {
            p.push(
                "simulation.substeps",
                format!("must be in [1, {MAX_SUBSTEPS}], got {}", sim.substeps),
            );
        }
        if self.cases.is_empty() {
            p.push("cases", "a scenario needs at least one case");
        }
        for (i, case) in self.cases.iter().enumerate() {
            case.validate(&format!("cases[{i}]"), sim, &mut p);
            if let Some(e) = &case.excitation
                && e.kind.sets_rate()
                && self.controller.structure != Structure::Cascade
            {
                p.push(
                    format!("cases[{i}].excitation.kind"),
                    format!(
                        "{} adds to the cascade's rate setpoint; the one-loop PID (controller.structure \"pid\") has none",
                        e.kind
                    ),
                );
            }
            if self.cases[..i].iter().any(|c| c.name == case.name) {
                p.push(
                    format!("cases[{i}].name"),
                    format!("duplicate case name {:?}", case.name),
                );
            }
        }
        self.monte_carlo.validate(&self.vehicle, &mut p);
        self.validate_timing(&mut p);
        p
    }

    /// Every later disturbance, moved by up to +/- the draws' timing, must
    /// still start at or after its case's first and before the case ends.
    fn validate_timing(&self, p: &mut Problems) {
        let shift = self.monte_carlo.disturbance_timing_s;
        if !(shift > 0.0 && shift <= MAX_DURATION_S) {
            return;
        }
        for (i, case) in self.cases.iter().enumerate() {
            let Some(t_d) = case.first_disturbance_s() else {
                continue;
            };
            for (j, d) in case.disturbances.iter().enumerate() {
                if d.start_s > t_d
                    && (d.start_s - shift < t_d || d.start_s + shift >= case.duration_s)
                {
                    p.push(
                        "monte_carlo.disturbance_timing_s",
                        format!(
                            "moved by +/- {shift} s, cases[{i}].disturbances[{j}] (from {} s) \
                             would start before the case's first disturbance ({t_d} s) or \
                             after its end ({} s)",
                            d.start_s, case.duration_s
                        ),
                    );
                }
            }
        }
    }

    /// The axes whose seed gains [`Scenario::seed_gains_of`] cannot give for
    /// `structure`, each with why: for the cascade without `cascade_gains`,
    /// those of `gains` that [`CascadeGains::unmappable`] names.
    pub fn unmappable_seed(&self, structure: Structure) -> Vec<(Axis, String)> {
        match (structure, &self.cascade_gains) {
            (Structure::Cascade, None) => CascadeGains::unmappable(&self.gains),
            _ => Vec::new(),
        }
    }

    /// The gains every result of this scenario is compared with (the
    /// paper's Table 2 on the paper's suites): `cascade_gains` on a suite
    /// whose structure is the cascade and gives them (PX4's defaults on
    /// the x500), else `gains`.
    pub fn baseline(&self) -> ControlGains {
        match (self.controller.structure, &self.cascade_gains) {
            (Structure::Cascade, Some(c)) => ControlGains::Cascade(*c),
            _ => ControlGains::Pid(self.gains),
        }
    }

    /// The seed gains of the scenario's structure ([`Scenario::seed_gains_of`]).
    pub fn seed_gains(&self) -> ControlGains {
        self.seed_gains_of(self.controller.structure)
    }

    /// The seed gains of `structure`: `gains`, or for the cascade
    /// `cascade_gains`, else `gains` mapped onto it.
    pub fn seed_gains_of(&self, structure: Structure) -> ControlGains {
        match structure {
            Structure::Pid => ControlGains::Pid(self.gains),
            Structure::Cascade => ControlGains::Cascade(
                self.cascade_gains
                    .unwrap_or_else(|| CascadeGains::mapped_pid(&self.gains, &self.vehicle)),
            ),
        }
    }

    /// The case called `name`.
    pub fn case(&self, name: &str) -> Option<&Case> {
        self.cases.iter().find(|c| c.name == name)
    }

    /// The plant of a draw: the vehicle itself, or Monte Carlo sample `i` of
    /// the scenario's uncertainty under `seed` (the same for every case and
    /// every candidate gain set: common random numbers).
    pub fn plant(&self, draw: Draw, seed: u64) -> Vehicle {
        match draw {
            Draw::Nominal => self.vehicle,
            Draw::Sample(i) => {
                let mut rng =
                    Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, PARAMETER_STREAM, i as u64));
                self.monte_carlo
                    .uncertainty
                    .perturb(&self.vehicle, &mut rng)
            }
            Draw::Star(k) => self.monte_carlo.uncertainty.corner(&self.vehicle, k),
        }
    }

    /// How far [s] a draw moves the disturbances that start after its cases'
    /// first ([`MonteCarlo::disturbance_timing_s`]): random sample `i` of
    /// n falls in stratum `i mod n` of the range, at a point drawn under
    /// `seed`; the nominal vehicle and the star corners move nothing.
    pub fn disturbance_shift_s(&self, draw: Draw, seed: u64) -> f64 {
        let mc = &self.monte_carlo;
        let Draw::Sample(i) = draw else { return 0.0 };
        if mc.disturbance_timing_s == 0.0 {
            return 0.0;
        }
        let n = mc
            .samples
            .saturating_sub(usize::from(mc.include_nominal))
            .max(1);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, TIMING_STREAM, i as u64));
        let u: f64 = rand::Rng::random(&mut rng);
        let at = ((i % n) as f64 + u) / n as f64;
        mc.disturbance_timing_s * (2.0 * at - 1.0)
    }

    /// The seed of the sensor noise of case number `case_index` in a draw.
    pub fn noise_seed(&self, case_index: usize, draw: Draw, seed: u64) -> u64 {
        let sample = match draw {
            Draw::Nominal => u64::MAX,
            Draw::Sample(i) => i as u64,
            Draw::Star(k) => u64::MAX - 1 - k as u64,
        };
        mix_seed(
            mix_seed(seed, NOISE_STREAM, case_index as u64),
            NOISE_STREAM,
            sample,
        )
    }
}

impl Case {
    fn validate(&self, path: &str, sim: &SimSettings, p: &mut Problems) {
        let valid_name = !self.name.is_empty()
            && self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if !valid_name {
            p.push(
                format!("{path}.name"),
                format!(
                    "must be non-empty letters, digits, '-', '_' or '.', got {:?}",
                    self.name
                ),
            );
        }
        let d = self.duration_s;
        let duration_path = format!("{path}.duration_s");
        if p.finite(&duration_path, d) {
            if !(d > 0.0 && d <= MAX_DURATION_S) {
                p.push(
                    &duration_path,
                    format!("must be in (0, {MAX_DURATION_S}] s, got {d}"),
                );
            } else if sim.control_hz.is_finite() && sim.control_hz > 0.0 {
                let periods = d * sim.control_hz;
                if (periods - periods.round()).abs() > 1e-6 * periods.max(1.0) {
                    p.push(
                        &duration_path,
                        format!(
                            "must be a whole number of control periods (1/{} s), got {d}",
                            sim.control_hz
                        ),
                    );
                }
            }
        }
        let inside = |t: f64| t >= 0.0 && t < d;
        for (j, step) in self.steps.iter().enumerate() {
            let sp = format!("{path}.steps[{j}]");
            if p.finite(&format!("{sp}.time_s"), step.time_s) && !inside(step.time_s) {
                p.push(
                    format!("{sp}.time_s"),
                    format!("must be in [0, duration_s = {d}) s, got {}", step.time_s),
                );
            }
            if p.finite(&format!("{sp}.value"), step.value) {
                let tilt = matches!(step.axis, Axis::Roll | Axis::Pitch);
                if tilt && step.value.abs() >= std::f64::consts::FRAC_PI_2 {
                    p.push(
                        format!("{sp}.value"),
                        format!(
                            "a {} reference must be within +/- pi/2 rad, got {}",
                            step.axis, step.value
                        ),
                    );
                }
                if step.value == 0.0 {
                    p.push(format!("{sp}.value"), "a step to 0 from 0 has no size");
                }
            }
            if self.steps[..j].iter().any(|s| s.axis == step.axis) {
                p.push(
                    format!("{sp}.axis"),
                    format!("at most one step per axis, {} steps twice", step.axis),
                );
            }
        }
        for (j, dist) in self.disturbances.iter().enumerate() {
            let dp = format!("{path}.disturbances[{j}]");
            let fits = match dist.kind {
                DisturbanceKind::Force => matches!(
                    dist.axis,
                    DisturbanceAxis::X | DisturbanceAxis::Y | DisturbanceAxis::Z
                ),
                DisturbanceKind::Torque => matches!(
                    dist.axis,
                    DisturbanceAxis::Roll | DisturbanceAxis::Pitch | DisturbanceAxis::Yaw
                ),
            };
            if !fits {
                p.push(
                    format!("{dp}.axis"),
                    "a force acts along x, y or z; a torque about roll, pitch or yaw",
                );
            }
            if p.finite(&format!("{dp}.start_s"), dist.start_s) && !inside(dist.start_s) {
                p.push(
                    format!("{dp}.start_s"),
                    format!("must be in [0, duration_s = {d}) s, got {}", dist.start_s),
                );
            }
            if let Some(len) = dist.duration_s {
                p.positive(&format!("{dp}.duration_s"), len);
            }
            p.finite(&format!("{dp}.magnitude"), dist.magnitude);
        }
        if let Some(reg) = &self.regulation {
            if !self.steps.is_empty() {
                p.push(
                    format!("{path}.steps"),
                    "a regulation case holds every reference at hover: it has no steps",
                );
            }
            if self.disturbances.is_empty() {
                p.push(
                    format!("{path}.disturbances"),
                    "a regulation case needs at least one disturbance to reject",
                );
            }
            if let Some(a) = reg.scale {
                p.positive(&format!("{path}.regulation.scale"), a);
            }
        }
        if let Some(e) = &self.excitation {
            e.validate(&format!("{path}.excitation"), self, sim, p);
        }
        let n = &self.noise;
        for (field, value) in [
            ("roll_rad", n.roll_rad),
            ("pitch_rad", n.pitch_rad),
            ("yaw_rad", n.yaw_rad),
            ("altitude_m", n.altitude_m),
        ] {
            p.non_negative(&format!("{path}.noise.{field}"), value);
        }
    }

    /// The sum of the disturbances acting at time `t` [s].
    #[inline]
    pub fn external_at(&self, t: f64) -> External {
        self.external_shifted(t, f64::NEG_INFINITY, 0.0)
    }

    /// [`Case::external_at`] with every disturbance that starts after `t_d`
    /// (the first one's start) moved by `shift` [s].
    #[inline]
    pub fn external_shifted(&self, t: f64, t_d: f64, shift: f64) -> External {
        let mut ext = External::default();
        let moved = |d: &Disturbance| if d.start_s > t_d { t - shift } else { t };
        for d in self.disturbances.iter().filter(|d| d.active_at(moved(d))) {
            let slot = match d.axis {
                DisturbanceAxis::X => &mut ext.force_n[0],
                DisturbanceAxis::Y => &mut ext.force_n[1],
                DisturbanceAxis::Z => &mut ext.force_n[2],
                DisturbanceAxis::Roll => &mut ext.torque_n_m[0],
                DisturbanceAxis::Pitch => &mut ext.torque_n_m[1],
                DisturbanceAxis::Yaw => &mut ext.torque_n_m[2],
            };
            *slot += d.magnitude;
        }
        ext
    }

    /// The axes this case steps, in step order.
    pub fn stepped_axes(&self) -> impl Iterator<Item = Axis> + '_ {
        self.steps.iter().map(|s| s.axis)
    }

    /// The step of `axis`, if the case steps it.
    pub fn step(&self, axis: Axis) -> Option<&ReferenceStep> {
        self.steps.iter().find(|s| s.axis == axis)
    }

    /// The regulation of `axis`, if this is a regulation case of it.
    pub fn regulates(&self, axis: Axis) -> Option<&Regulation> {
        self.regulation.as_ref().filter(|r| r.axis == axis)
    }

    /// Start of the first disturbance t_d [s] (None without disturbances).
    pub fn first_disturbance_s(&self) -> Option<f64> {
        self.disturbances
            .iter()
            .map(|d| d.start_s)
            .min_by(f64::total_cmp)
    }
}

impl MonteCarlo {
    /// Every problem of these draws for `vehicle`, paths below `monte_carlo`.
    pub fn validate(&self, vehicle: &Vehicle, p: &mut Problems) {
        if self.samples == 0 || self.samples > MAX_SAMPLES {
            p.push(
                "monte_carlo.samples",
                format!("must be in [1, {MAX_SAMPLES}], got {}", self.samples),
            );
        }
        let u = &self.uncertainty;
        for (field, f) in u.fields() {
            p.within(&format!("monte_carlo.uncertainty.{field}"), f, 0.0, 0.9);
        }
        p.within(
            "monte_carlo.disturbance_timing_s",
            self.disturbance_timing_s,
            0.0,
            MAX_DURATION_S,
        );
        if !p.is_empty() {
            return;
        }
        // The heaviest, weakest corner of the box must still hover.
        let worst = Vehicle {
            mass_kg: vehicle.mass_kg * (1.0 + u.mass),
            thrust_coeff: vehicle.thrust_coeff * (1.0 - u.thrust_coeff),
            ..*vehicle
        };
        let hover = worst.hover_omega_rad_s();
        if worst.omega_max_rad_s <= hover {
            p.push(
                "monte_carlo.uncertainty",
                format!(
                    "the heaviest, weakest draw (m {:.4} kg, b {:.4e}) cannot hover: it needs \
                     {hover:.1} rad/s, Omega_max is {}",
                    worst.mass_kg, worst.thrust_coeff, vehicle.omega_max_rad_s
                ),
            );
        }
    }
}

/// Where a scenario came from, for provenance: a file, or the built-in paper suite.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// The paper suite compiled into the binary.
    BuiltIn,
    /// A file.
    File(PathBuf),
}

/// The paper suite, `scenarios/paper.json`, as compiled in.
pub const PAPER_SCENARIO_JSON: &str = include_str!("../../../scenarios/paper.json");

/// The robust suite, `scenarios/robust.json`, as compiled in.
pub const ROBUST_SCENARIO_JSON: &str = include_str!("../../../scenarios/robust.json");

/// The flight suite, `scenarios/flight.json`, as compiled in.
pub const FLIGHT_SCENARIO_JSON: &str = include_str!("../../../scenarios/flight.json");

/// The x500 suite, `scenarios/x500.json`, as compiled in.
pub const X500_SCENARIO_JSON: &str = include_str!("../../../scenarios/x500.json");

/// The x500 suite of spec 7g: PX4's Gazebo x500 as PX4's SITL flies it,
/// PX4's default gains its baseline.
pub fn x500_scenario() -> Scenario {
    Scenario::from_json(X500_SCENARIO_JSON, Path::new("scenarios/x500.json"))
        .expect("the built-in x500 scenario is valid (tested)")
}

/// The flight suite of spec 4d: the paper's steps and the gust cases of 4c
/// on a +/-5 % neighbourhood of 8 draws; the default of `optimize`.
pub fn flight_scenario() -> Scenario {
    Scenario::from_json(FLIGHT_SCENARIO_JSON, Path::new("scenarios/flight.json"))
        .expect("the built-in flight scenario is valid (tested)")
}

/// The paper suite: Table 1, Table 2 and the four step cases of spec section 6.
pub fn paper_scenario() -> Scenario {
    Scenario::from_json(PAPER_SCENARIO_JSON, Path::new("scenarios/paper.json"))
        .expect("the built-in paper scenario is valid (tested)")
}
