//! quadtune-sim: the quadrotor of "Quadcopter prototype stability assessment
//! with PID controller and Euler-Lagrange approach" (Table 1, eqs. 17-30), its
//! four PID loops (Table 2) and the scenario files that describe what to fly.
//! It knows nothing of tuning: it flies gains and reports samples.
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

pub mod axis;
pub mod controller;
pub mod dynamics;
pub mod error;
pub mod integrator;
pub mod lanes;
pub mod linearise;
pub mod mixer;
pub mod motors;
pub mod pid;
pub mod rollout;
pub mod scenario;
pub mod trig;
pub mod validate;
pub mod vehicle;

pub use axis::Axis;
pub use controller::{ControlOutput, ControllerSettings, FlightController, Gains};
pub use dynamics::{
    External, Plant, PlantLanes, STATE_LEN, State, StateLanes, idx, rotation_matrix,
};
pub use error::Error;
pub use linearise::{AxisPlant, CLOSED_LOOP_LEN, ClosedLoopState, HoverModel};
pub use mixer::{Mixer, MixerOutput};
pub use pid::{Pid, PidGains};
pub use rollout::{
    Divergence, Fast, Observer, RolloutReport, RolloutSpec, RolloutStatus, Sample, Stepper,
    Straightforward, Trajectory, TrajectoryRow, run, run_batch, run_batch_portable, run_batch_with,
};
pub use scenario::{
    Case, Draw, FLIGHT_SCENARIO_JSON, MonteCarlo, PAPER_SCENARIO_JSON, ROBUST_SCENARIO_JSON,
    Regulation, SCENARIO_SCHEMA, Scenario, SimSettings, flight_scenario, paper_scenario,
};
pub use validate::{Problem, Problems};
pub use vehicle::{GyroModel, Vehicle};
