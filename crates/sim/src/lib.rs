//! quadtune-sim: the quadrotor of "Quadcopter prototype stability assessment
//! with PID controller and Euler-Lagrange approach" (Table 1, eqs. 17-30), its
//! four PID loops (Table 2) and the scenario files that describe what to fly.
//! It knows nothing of tuning: it flies gains and reports samples. Its
//! modules are private; everything a user needs is re-exported here, flat,
//! and the hooks that tests and benchmarks hold the fast code to sit in a
//! hidden `testing` module.
//!
//! ```
//! use quadtune_sim::{Draw, RolloutSpec, RolloutStatus, Trajectory, paper_scenario, run};
//!
//! let scenario = paper_scenario();
//! let spec = RolloutSpec::new(&scenario, 0, &scenario.gains, Draw::Nominal, 0);
//! let mut trajectory = Trajectory::default();
//! let report = run(&spec, &mut trajectory);
//! assert_eq!(report.status, RolloutStatus::Completed);
//! let last = trajectory.rows.last().unwrap();
//! assert!((last.state[quadtune_sim::idx::PHI] - 0.2).abs() < 0.01); // roll-step reached 0.2 rad
//! ```

#![deny(missing_docs)]

mod allocation;
mod axis;
mod cascade;
mod controller;
mod dynamics;
mod error;
mod filter;
mod integrator;
mod lanes;
mod linearise;
mod mixer;
mod motors;
mod pid;
mod plant_file;
mod rollout;
mod scenario;
mod structure;
mod trig;
mod validate;
mod vehicle;

pub use allocation::{Allocation, AllocationRotor, Px4Allocation};
pub use axis::Axis;
pub use cascade::{
    CascadeGains, CascadeLoop, CascadeLoopGains, CascadeOutput, authority, hover_thrust,
};
pub use controller::{
    ControlOutput, ControllerSettings, FlightController, Gains, MAX_DELAY_PERIODS, MAX_DELAY_S,
    MotorMap, PX4_INTEGRATOR_ZERO_RAD_S,
};
pub use dynamics::{
    External, Plant, PlantLanes, STATE_LEN, State, StateLanes, idx, rotation_matrix,
};
pub use error::{Error, MAX_INPUT_BYTES, NamedBy, parse_json, read_text, validated};
pub use filter::{LowPass2p, LowPass2pState, alpha, alpha_response};
pub use lanes::{Lanes, Mask};
pub use linearise::{
    AxisPlant, CLOSED_LOOP_LEN, ClosedLoopState, HoverModel, UNCONTROLLED, eigenvalues,
    spectral_radius,
};
pub use mixer::{Mixer, MixerOutput, invertible};
pub use motors::{ForceMap, Rotors, motor_rate};
pub use pid::{Derivative, Pid, PidGains, PidOutput};
pub use plant_file::{
    IdentifiedAxis, LoggedFilters, MAX_LOGGED_GAINS, MAX_WINDOWS, PLANT_SCHEMA, PlantFile,
    PlantSource, RateAxes, RatePlant,
};
pub use rollout::{
    BatchObserver, BatchSample, Cutoff, DIVERGED_DISTANCE_M, Divergence, EachLane, Fast, Flown,
    NoCutoff, Observer, Paused, RolloutReport, RolloutSpec, RolloutStatus, Sample, Stepper,
    Straightforward, Trajectory, TrajectoryRow, run, run_batch, run_batch_narrowing,
    run_batch_observed, run_batch_with,
};
pub use scenario::{
    Case, Disturbance, DisturbanceAxis, DisturbanceKind, Draw, Excitation, ExcitationKind,
    FLIGHT_SCENARIO_JSON, GyroTone, MAX_CONTROL_HZ, MAX_DURATION_S, MAX_GYRO_NOISE, MAX_GYRO_TONES,
    MAX_SAMPLES, MAX_SUBSTEPS, MonteCarlo, PAPER_SCENARIO_JSON, ROBUST_SCENARIO_JSON,
    ReferenceStep, Regulation, SCENARIO_SCHEMA, Scenario, SensorNoise, Sensors, SimSettings,
    Source, Uncertainty, X500_SCENARIO_JSON, flight_scenario, mix_seed, paper_scenario,
    x500_scenario,
};
pub use structure::{ControlGains, LoopGains, Structure};
pub use validate::{Problem, Problems};
pub use vehicle::{GyroModel, Rotor, Vehicle};

/// Hooks for tests and benchmarks that hold the fast code to the reference:
/// not part of the API.
#[doc(hidden)]
pub mod testing {
    use crate::{Axis, Derivative, Gains};

    /// `gains` as PDs (no integral action) with c = 0 and the derivative on
    /// the measured rate: what [`crate::CascadeGains::mapped_pid`] maps
    /// onto the cascade exactly.
    pub fn measured_rate_pd(gains: &Gains) -> Gains {
        let mut g = *gains;
        for axis in Axis::ALL {
            let p = g.axis_mut(axis);
            p.ki = 0.0;
            p.c = 0.0;
            p.derivative = Derivative::MeasuredRate;
        }
        g
    }

    pub use crate::integrator::rk4_step;
    pub use crate::rollout::run_batch_portable;
    pub use crate::trig::sin_cos;
}
