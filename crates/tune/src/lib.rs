//! quadtune-tune: what makes gains good, and finding them. It knows nothing
//! of the command line: a shell builds a [`request::TuningRequest`] (the
//! loops, the seed gains, the objective's [`objective::TuningSettings`] and a
//! [`request::SearchPlan`], each serde with a `problems()` that names every
//! bad field at once), and gets back an outcome and a typed
//! [`output::gain_file::GainFile`].
//!
//! - [`metrics`]: the step and regulation metrics of spec sections 4 and 4c,
//!   streaming, and their costs (4b, 4c);
//! - [`evaluate`]: rollouts scored in parallel over cases and draws;
//! - [`suite`]: the cases, draws and loop models gains are judged on, and
//!   [`suite::Suite::score`], the one way they are scored;
//! - [`objective`]: the flight objective of 4d on one axis;
//! - [`analysis`]: margins, eigenvalues, modes;
//! - [`search`]: [`search::minimise`] on argmin and one module per strategy
//!   (`pso+nm`, the joint block-coordinate pass, the convex design);
//! - [`tuning`]: one run, from request to gain file; [`front`]: the
//!   robustness/performance front;
//! - [`output`]: the gain file, the pictures, the report, simulate's report;
//! - [`error`]: the one error type.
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
