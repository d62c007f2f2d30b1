//! Motor noise (spec 7f): how hard the gyro's noise alone works the motors.
//! The nominal vehicle hovers for 5 s with no reference change and no
//! disturbance, once with the suite's gyro and once with a perfect one, on
//! the same seed; `noise_pct` is the RMS over the samples of the difference
//! in each axis's command to the mixer, in % of its full scale: the
//! normalised torque or thrust on a flight stack's allocator, else the
//! torque authority (`docs/cascade.md` section 3) and, for the thrust, the
//! rotors' full thrust 4 b Omega_max^2. It is what makes motors hot and what
//! bounds a real vehicle's rate D. A loop's own noise ([`loop_noise_pct`])
//! is measured with the other loops at the suite's baseline gains: the
//! loops couple (the tuned roll and pitch of the x500 move its yaw
//! command's noise by 1 %), and a limit on one loop's gains must not move
//! with what the others were tuned to.

use quadtune_sim::{
    Axis, Case, ControlGains, Draw, Mixer, Observer, RolloutSpec, Sample, Scenario, Sensors,
    authority, mix_seed, run,
};

/// How long the hover that measures motor noise lasts [s].
pub const NOISE_HOVER_S: f64 = 5.0;

/// The seed stream of that hover's gyro noise (apart from the cases').
const NOISE_STREAM: u64 = 0x6d6f_746f_726e;

/// `noise_pct` of every axis (by [`Axis::index`]) of `gains` on
/// `scenario`'s nominal vehicle: 0 for a perfect gyro, which flies nothing.
pub fn noise_pct(scenario: &Scenario, gains: &ControlGains) -> [f64; 4] {
    if scenario.sensors.is_perfect() {
        return [0.0; 4];
    }
    let noisy = hover_commands(scenario, gains, &scenario.sensors);
    let clean = hover_commands(scenario, gains, &Sensors::default());
    let scale = full_scale(scenario, gains);
    let n = noisy.len().min(clean.len()).max(1) as f64;
    Axis::ALL.map(|axis| {
        let g = axis.generalised_force();
        let sum: f64 = noisy
            .iter()
            .zip(&clean)
            .map(|(a, b)| ((a[g] - b[g]) / scale[g]).powi(2))
            .sum();
        100.0 * (sum / n).sqrt()
    })
}

/// Full scale of each mixer input, `[thrust, roll, pitch, yaw]`.
fn full_scale(scenario: &Scenario, gains: &ControlGains) -> [f64; 4] {
    let v = &scenario.vehicle;
    if Mixer::of(v, &scenario.controller, gains.structure()).is_normalised() {
        return [1.0; 4];
    }
    let a = authority(v);
    let thrust = 4.0 * v.thrust_coeff * v.omega_max_rad_s.powi(2);
    [thrust, a[0], a[1], a[2]]
}

/// `noise_pct` of `axis` with `gains`'s loop on it and the scenario's
/// baseline gains ([`Scenario::baseline`]) on the others, where they are of
/// the same structure (else `gains` as they are): what the loop's own gains
/// cost the motors, judged against the baseline's loop in the same company.
pub fn loop_noise_pct(scenario: &Scenario, gains: &ControlGains, axis: Axis) -> f64 {
    let company = scenario
        .baseline()
        .with_axis(axis, gains.axis(axis))
        .unwrap_or(*gains);
    noise_pct(scenario, &company)[axis.index()]
}

/// The commands to the mixer at every sample of the hover, with `sensors`.
fn hover_commands(scenario: &Scenario, gains: &ControlGains, sensors: &Sensors) -> Vec<[f64; 4]> {
    struct Commands(Vec<[f64; 4]>);
    impl Observer for Commands {
        fn observe(&mut self, s: &Sample<'_>) {
            self.0.push(s.control.commanded);
        }
    }
    let case = Case {
        name: "motor-noise".into(),
        duration_s: NOISE_HOVER_S,
        steps: Vec::new(),
        disturbances: Vec::new(),
        noise: Default::default(),
        regulation: None,
        excitation: None,
    };
    let mut spec = RolloutSpec::new(scenario, 0, *gains, Draw::Nominal, 0);
    spec.case = &case;
    spec.sensors = sensors;
    spec.plant = scenario.vehicle;
    spec.disturbance_shift_s = 0.0;
    spec.noise_seed = mix_seed(scenario.monte_carlo.seed, NOISE_STREAM, 0);
    let samples = scenario.simulation.periods(NOISE_HOVER_S) + 1;
    let mut commands = Commands(Vec::with_capacity(samples));
    run(&spec, &mut commands);
    commands.0
}
