//! The log a simulated flight would leave (spec 8's accuracy tests and
//! the workflow's example): a scenario flown with its baseline cascade,
//! written through [`quadtune_ulog::Writer`] with the topics and
//! parameters PX4 logs. `vehicle_angular_velocity` is the rate the loops
//! read (after the gyro's noise and low-pass), `vehicle_torque_setpoint`
//! the normalised torque they command (yaw after its low-pass),
//! `control_allocator_status` whether the mixer delivered it,
//! `vehicle_rates_setpoint` the rate setpoint (the attitude loop's, plus
//! a rate excitation's signal, as PX4 logs it), and the parameters are
//! PX4's export of the gains and filters flown, so the plant behind the
//! log is known exactly.
//!
//! A system-identification flight ([`SysidFlight`], [`sysid_flight_log`])
//! hovers [`HOVER_S`], excites each axis in turn with one
//! [`ExcitationKind`] (attitude doublets, PX4 autotune's rate-setpoint
//! steps, or a logarithmic sweep on the rate setpoint), and hovers again.

use quadtune_sim::{
    Axis, Case, ControlGains, Draw, Excitation, ExcitationKind, Mixer, Observer, RolloutSpec,
    RolloutStatus, Sample, Scenario, SensorNoise, Structure,
};
use quadtune_ulog::Writer;

/// A heavier-framed x500 on a 250 Hz loop: inertias 1.6 times, motors
/// twice as slow, 8 ms of delay, a 30 Hz gyro filter and a rougher gyro
/// (a known plant of the accuracy tests and the trust table).
pub fn slow_x500() -> Scenario {
    let mut s = quadtune_sim::x500_scenario();
    s.simulation.control_hz = 250.0;
    s.controller.delay_s = 0.008;
    s.controller.gyro_cutoff_hz = 30.0;
    s.sensors.gyro_noise_rad_s_sqrt_hz = 0.005;
    s.vehicle.ix_kg_m2 *= 1.6;
    s.vehicle.iy_kg_m2 *= 1.6;
    s.vehicle.scale_motor_time(2.0);
    s
}

/// An uneven frame: the x500 with its axes' inertias apart (0.7, 0.9, 1.3
/// times), symmetric 30 ms motors, no delay and a 60 Hz gyro filter (a
/// known plant of the accuracy tests and the trust table).
pub fn uneven_frame() -> Scenario {
    let mut s = quadtune_sim::x500_scenario();
    s.controller.delay_s = 0.0;
    s.controller.gyro_cutoff_hz = 60.0;
    s.sensors.gyro_noise_rad_s_sqrt_hz = 0.002;
    s.vehicle.ix_kg_m2 *= 0.7;
    s.vehicle.iy_kg_m2 *= 0.9;
    s.vehicle.iz_kg_m2 *= 1.3;
    s.vehicle.tau_m_s = 0.03;
    s.vehicle.tau_up_s = Some(0.03);
    s.vehicle.tau_down_s = Some(0.03);
    s
}

/// Hover before the first axis's excitation and after the last [s].
pub const HOVER_S: f64 = 2.0;

/// The attitude doublets' default size [rad].
pub const AMPLITUDE_RAD: f64 = 0.15;

/// The rate excitations' default size [rad/s]: PX4's `MC_AT_SYSID_AMP`
/// default.
pub const AMPLITUDE_RAD_S: f64 = 0.7;

/// A system-identification flight: what excites each axis, how hard and
/// how long, and how its log is written.
#[derive(Debug, Clone, PartialEq)]
pub struct SysidFlight {
    /// The axes excited, in turn.
    pub axes: Vec<Axis>,
    /// What excites them (default: doublets).
    pub kind: ExcitationKind,
    /// The excitation's size in its kind's unit: the doublets' attitude
    /// [rad] (default [`AMPLITUDE_RAD`]), the rate excitations' rate
    /// [rad/s] (default [`AMPLITUDE_RAD_S`]).
    pub amplitude: f64,
    /// Seconds of excitation per axis (default 10).
    pub axis_s: f64,
    /// A chirp's band [Hz] (None: [`Excitation::CHIRP_HZ`]).
    pub chirp_hz: Option<[f64; 2]>,
    /// The topics' rate [Hz] (None, the default: every control sample).
    pub log_hz: Option<f64>,
    /// The seed of the rollout, as `simulate --seed` gives it: the gyro's
    /// and the case's sensor noise come from it (default 0, the seed every
    /// log was written with before it could be chosen).
    pub seed: u64,
}

impl SysidFlight {
    /// `kind` on `axes` with its default size, 10 s per axis, every
    /// sample logged, seed 0.
    pub fn new(axes: &[Axis], kind: ExcitationKind) -> Self {
        Self {
            axes: axes.to_vec(),
            kind,
            amplitude: if kind.sets_rate() {
                AMPLITUDE_RAD_S
            } else {
                AMPLITUDE_RAD
            },
            axis_s: 10.0,
            chirp_hz: None,
            log_hz: None,
            seed: 0,
        }
    }

    /// The excitation it flies, from [`HOVER_S`].
    pub fn excitation(&self) -> Excitation {
        let rate = self.kind.sets_rate();
        Excitation {
            axes: self.axes.clone(),
            start_s: HOVER_S,
            axis_s: self.axis_s,
            kind: self.kind,
            amplitude_rad: (!rate).then_some(self.amplitude),
            amplitude_rad_s: rate.then_some(self.amplitude),
            chirp_hz: self.chirp_hz,
        }
    }

    /// `scenario` with its cases replaced by this flight's one case,
    /// [`excitation_case`] at the scenario's loop rate.
    pub fn scenario(&self, scenario: &Scenario) -> Scenario {
        let mut s = scenario.clone();
        s.cases = vec![excitation_case(self.excitation(), s.simulation.control_hz)];
        s
    }
}

/// A system-identification flight: hover, then `excitation` (which starts
/// at [`HOVER_S`]), then hover; `control_hz` makes its length a whole
/// number of periods.
pub fn excitation_case(excitation: Excitation, control_hz: f64) -> Case {
    let duration = 2.0 * HOVER_S + excitation.axis_s * excitation.axes.len() as f64;
    Case {
        name: "sysid".into(),
        duration_s: (duration * control_hz).round() / control_hz,
        steps: Vec::new(),
        disturbances: Vec::new(),
        noise: SensorNoise::default(),
        regulation: None,
        excitation: Some(excitation),
    }
}

/// A system-identification flight: hover, then doublets of
/// `amplitude_rad` on each of `axes` for `axis_s`, then hover;
/// `control_hz` makes its length a whole number of periods.
pub fn sysid_case(axes: &[Axis], axis_s: f64, amplitude_rad: f64, control_hz: f64) -> Case {
    let mut flight = SysidFlight::new(axes, ExcitationKind::Doublets);
    flight.axis_s = axis_s;
    flight.amplitude = amplitude_rad;
    excitation_case(flight.excitation(), control_hz)
}

/// `scenario` with its cases replaced by [`sysid_case`] of doublets of
/// `amplitude_rad`.
pub fn sysid_scenario(
    scenario: &Scenario,
    axes: &[Axis],
    axis_s: f64,
    amplitude_rad: f64,
) -> Scenario {
    let mut s = scenario.clone();
    s.cases = vec![sysid_case(
        axes,
        axis_s,
        amplitude_rad,
        s.simulation.control_hz,
    )];
    s
}

/// The log of `flight` flown on `scenario` (its vehicle, loop rate,
/// filters, delay, gyro noise and baseline cascade; its cases replaced by
/// the flight's): an error naming the field where the flight or the
/// scenario is invalid, or where the flight does not complete.
pub fn sysid_flight_log(scenario: &Scenario, flight: &SysidFlight) -> Result<Vec<u8>, String> {
    let s = flight.scenario(scenario);
    let problems = s.problems();
    if !problems.0.is_empty() {
        return Err(problems.to_string());
    }
    write_log_seeded(&s, 0, flight.log_hz, flight.seed)
}

/// What one control sample leaves in the log.
#[derive(Debug, Clone, Copy)]
struct Row {
    t: f64,
    rates: [f64; 3],
    setpoint: [f64; 3],
    torque: [f64; 3],
    achieved: bool,
}

struct Recorder {
    rows: Vec<Row>,
    scale: [f64; 4],
}

impl Observer for Recorder {
    fn observe(&mut self, s: &Sample<'_>) {
        let c = s.control;
        self.rows.push(Row {
            t: s.t,
            rates: [c.rates[0], c.rates[1], c.rates[2]],
            setpoint: std::array::from_fn(|i| c.rates[i] + c.loop_error[i]),
            torque: std::array::from_fn(|i| c.loop_output[i] / self.scale[i]),
            achieved: !c.saturated,
        });
    }
}

/// Flies case `case` of `scenario` (a cascade) with its baseline gains and
/// returns the ULog of it, its topics at `log_hz` (None: every control
/// sample), its noise from seed 0 ([`write_log_seeded`]); an error where
/// the scenario is not a cascade or the flight diverges.
pub fn write_log(scenario: &Scenario, case: usize, log_hz: Option<f64>) -> Result<Vec<u8>, String> {
    write_log_seeded(scenario, case, log_hz, 0)
}

/// [`write_log`] with the rollout seeded by `seed` (the nominal vehicle
/// flies whatever the seed; the gyro's noise and the case's sensor noise
/// are drawn from it, as [`RolloutSpec::new`] seeds them).
pub fn write_log_seeded(
    scenario: &Scenario,
    case: usize,
    log_hz: Option<f64>,
    seed: u64,
) -> Result<Vec<u8>, String> {
    if scenario.controller.structure != Structure::Cascade {
        return Err(
            "a flight log is written for the cascade (controller.structure \"cascade\")".into(),
        );
    }
    let ControlGains::Cascade(gains) = scenario.baseline() else {
        return Err("the scenario has no cascade gains to fly".into());
    };
    let hz = scenario.simulation.control_hz;
    let stride = match log_hz {
        Some(f) if f.is_finite() && f > 0.0 => (hz / f).round().max(1.0) as usize,
        Some(f) => return Err(format!("the log rate must be > 0 Hz, got {f}")),
        None => 1,
    };
    let mixer = Mixer::of(&scenario.vehicle, &scenario.controller, Structure::Cascade);
    let spec = RolloutSpec::new(scenario, case, scenario.baseline(), Draw::Nominal, seed);
    let mut rec = Recorder {
        rows: Vec::with_capacity(scenario.simulation.periods(scenario.cases[case].duration_s) + 1),
        scale: scenario.controller.output_scale(&mixer, &scenario.vehicle),
    };
    let report = quadtune_sim::run(&spec, &mut rec);
    if report.status != RolloutStatus::Completed {
        return Err(format!("the flight did not complete: {:?}", report.status));
    }
    let export = quadtune_px4::export(&gains, &scenario.vehicle, &scenario.controller)?;
    let start_us = 1_000_000u64;
    let mut w = Writer::new(start_us);
    w.info("sys_name", "PX4");
    w.info("ver_hw", "QUADTUNE_SIM");
    w.info("sys_uuid", &format!("quadtune:{}", scenario.name));
    for (name, value) in &export.params {
        w.param_f32(name, *value as f32);
    }
    if !export.params.iter().any(|p| p.0 == "IMU_GYRO_CUTOFF") {
        w.param_f32("IMU_GYRO_CUTOFF", scenario.controller.gyro_cutoff_hz as f32);
    }
    w.param_i32("IMU_GYRO_RATEMAX", hz.round() as i32);
    // SDLOG_PROFILE: bit 0 the default set, bit 3 system identification.
    w.param_i32("SDLOG_PROFILE", if stride == 1 { 1 | 8 } else { 1 });
    let err = |e: quadtune_ulog::Error| e.to_string();
    w.format(
        "vehicle_angular_velocity",
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative",
    )
    .map_err(err)?;
    w.format(
        "vehicle_torque_setpoint",
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz",
    )
    .map_err(err)?;
    w.format(
        "vehicle_rates_setpoint",
        "uint64_t timestamp;float roll;float pitch;float yaw;float[3] thrust_body;bool reset_integral;uint8_t[7] _padding0",
    )
    .map_err(err)?;
    w.format(
        "vehicle_land_detected",
        "uint64_t timestamp;bool freefall;bool ground_contact;bool maybe_landed;bool landed;uint8_t[4] _padding0",
    )
    .map_err(err)?;
    w.format(
        "control_allocator_status",
        "uint64_t timestamp;bool torque_setpoint_achieved;bool thrust_setpoint_achieved;uint8_t[6] _padding0",
    )
    .map_err(err)?;
    let allocator = w.add_topic("control_allocator_status", 0).map_err(err)?;
    let rate = w.add_topic("vehicle_angular_velocity", 0).map_err(err)?;
    let torque = w.add_topic("vehicle_torque_setpoint", 0).map_err(err)?;
    let setpoint = w.add_topic("vehicle_rates_setpoint", 0).map_err(err)?;
    let land = w.add_topic("vehicle_land_detected", 0).map_err(err)?;
    let land_every = (hz.round() as usize).max(1);
    for (k, r) in rec.rows.iter().enumerate() {
        let us = (start_us + (r.t * 1e6).round() as u64) as f64;
        if k % land_every == 0 {
            w.data(land, &[us, 0.0, 0.0, 0.0, 0.0]).map_err(err)?;
        }
        if k % stride != 0 {
            continue;
        }
        let [p, q, y] = r.rates;
        w.data(rate, &[us, us, p, q, y, 0.0, 0.0, 0.0])
            .map_err(err)?;
        let [tp, tq, ty] = r.torque;
        w.data(torque, &[us, us, tp, tq, ty]).map_err(err)?;
        let [sp, sq, sy] = r.setpoint;
        w.data(setpoint, &[us, sp, sq, sy, 0.0, 0.0, 0.0, 0.0])
            .map_err(err)?;
        let achieved = f64::from(u8::from(r.achieved));
        w.data(allocator, &[us, achieved, achieved]).map_err(err)?;
    }
    Ok(w.finish())
}

/// The log of [`sysid_scenario`]'s flight (doublets of
/// [`AMPLITUDE_RAD`]), at the loop rate.
pub fn sysid_log(scenario: &Scenario, axes: &[Axis], axis_s: f64) -> Result<Vec<u8>, String> {
    write_log(
        &sysid_scenario(scenario, axes, axis_s, AMPLITUDE_RAD),
        0,
        None,
    )
}
