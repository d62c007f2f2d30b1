//! quadtune-tune: what makes gains good. Step-response and regulation
//! metrics and their costs (spec sections 4, 4b and 4c), rollouts scored in
//! parallel over cases and draws, the flight objective of 4d and the
//! searches on it, the robustness/performance front, the report, and the
//! gain files quadtune writes and other tools read. It knows nothing of the
//! command line.
//!
//! ```
//! use quadtune_sim::{Axis, paper_scenario};
//! use quadtune_tune::metrics::cost::CostWeights;
//! use quadtune_tune::evaluate::{axis_cost, draws, evaluate_suite};
//!
//! let scenario = paper_scenario();
//! let all: Vec<usize> = (0..scenario.cases.len()).collect();
//! let outcomes = evaluate_suite(&scenario, &all, &scenario.gains, &draws(None), 0, &CostWeights::default());
//! let roll = axis_cost(&outcomes, Axis::Roll).unwrap();
//! assert!((roll - 4.741).abs() < 5e-4); // spec 4b: the paper gains' roll cost, 4.741
//! ```

#![deny(missing_docs)]

pub mod analysis;
pub mod bench;
pub mod error;
pub mod evaluate;
pub mod front;
pub mod metrics;
pub mod objective;
pub mod output;
pub mod request;
pub mod search;
pub mod suite;
pub mod tuning;

pub use error::{Error, Result};
