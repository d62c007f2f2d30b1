//! A job as the API takes it: the scenario (a built-in suite's name, or a
//! scenario inline) and `optimize`'s options under their flags' names,
//! checked by the same code as the command line's, so that a bad request
//! is refused with the same `FIELD.PATH: reason` messages.

use std::path::Path;
use std::sync::Arc;

use quadtune_sim::{Scenario, flight_scenario, paper_scenario, x500_scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::{TuneOptions, TuningRequest};
use quadtune_tune::suite::Suite;

/// Most rollouts one job may fly: about two minutes of this 2-core machine.
/// A larger tuning belongs to `quadtune sweep`, across machines.
pub const MAX_JOB_BUDGET: usize = 400_000;

/// Most draws each candidate of one job may fly.
pub const MAX_JOB_DRAWS: usize = 1000;

/// Integration steps of the rollout [`MAX_JOB_BUDGET`] counts in: the
/// paper's 10 s at 1 kHz, one RK4 step a sample. A job's rollouts times
/// its longest case's samples times its substeps must stay within the
/// two's product.
const REFERENCE_STEPS: f64 = 10_001.0;

/// `POST /v1/jobs`'s body: the scenario, and the other fields
/// [`TuneOptions`], read as the sweep's plans read them (unknown fields
/// refused there).
#[derive(Debug, Clone, PartialEq)]
pub struct JobRequest {
    /// `paper`, `flight` or `x500`, or a scenario (`quadtune.scenario/1`) inline.
    pub scenario: serde_json::Value,
    /// What `optimize`'s flags would say.
    pub options: TuneOptions,
}

impl JobRequest {
    /// Parses a request body: unknown fields and wrong types are refused,
    /// naming the field.
    pub fn parse(body: &[u8]) -> Result<JobRequest, Vec<String>> {
        let value =
            serde_json::from_slice(body).map_err(|e| vec![format!("body: not JSON: {e}")])?;
        JobRequest::from_value(value)
    }

    /// A request from its JSON (as [`Self::to_value`] stores it).
    pub fn from_value(value: serde_json::Value) -> Result<JobRequest, Vec<String>> {
        let serde_json::Value::Object(mut fields) = value else {
            return Err(vec![format!("body: expected a JSON object, got {value}")]);
        };
        let scenario = fields
            .remove("scenario")
            .ok_or_else(|| vec!["missing field `scenario`".to_string()])?;
        let options = serde_path_to_error::deserialize(serde_json::Value::Object(fields)).map_err(
            |e: serde_path_to_error::Error<serde_json::Error>| {
                let path = e.path().to_string();
                let message = e.into_inner().to_string();
                vec![match path.as_str() {
                    "." | "" => message,
                    p => format!("{p}: {message}"),
                }]
            },
        )?;
        Ok(JobRequest { scenario, options })
    }

    /// The request as JSON: the scenario first, then the options.
    pub fn to_value(&self) -> serde_json::Value {
        let mut v = serde_json::Map::new();
        v.insert("scenario".into(), self.scenario.clone());
        if let serde_json::Value::Object(options) =
            serde_json::to_value(&self.options).expect("options serialise")
        {
            v.extend(options);
        }
        serde_json::Value::Object(v)
    }

    /// The tuning this asks for, or every problem (`FIELD.PATH: reason`).
    pub fn tuning(&self) -> Result<TuningRequest, Vec<String>> {
        let (scenario, source, origin) = match &self.scenario {
            serde_json::Value::String(s) if s == "paper" => (
                paper_scenario(),
                "built-in paper suite",
                "scenarios/paper.json",
            ),
            serde_json::Value::String(s) if s == "flight" => (
                flight_scenario(),
                "built-in flight suite",
                "scenarios/flight.json",
            ),
            // As the Python module names it: `quadtune report` finds the
            // suite by that path.
            serde_json::Value::String(s) if s == "x500" => (
                x500_scenario(),
                "scenarios/x500.json",
                "scenarios/x500.json",
            ),
            serde_json::Value::Object(_) => {
                let scenario =
                    Scenario::from_json(&self.scenario.to_string(), Path::new("scenario"))
                        .map_err(|e| e.to_string().lines().map(String::from).collect::<Vec<_>>())?;
                (scenario, "the request's scenario", "scenario")
            }
            other => {
                return Err(vec![format!(
                    "scenario: expected \"paper\", \"flight\", \"x500\" or a scenario object, got {other}"
                )]);
            }
        };
        let settings =
            TuningSettings::of(&scenario, Path::new(origin)).map_err(|e| vec![e.to_string()])?;
        let request = self
            .options
            .request(Arc::new(scenario), source, settings)
            .map_err(|p| {
                p.0.iter()
                    .map(|q| format!("{}: {}", q.path, q.reason))
                    .collect::<Vec<_>>()
            })?;
        let budget = request.budget();
        let sweep = "a tuning this large belongs on several machines: quadtune sweep with a plan of kind restarts";
        if budget > MAX_JOB_BUDGET {
            return Err(vec![format!(
                "budget: {budget} rollouts is more than one job may fly here ({MAX_JOB_BUDGET}); {sweep}"
            )]);
        }
        // The work, not only the search's count: each draw's loop model is
        // held in memory, and the tuned, paper and seed gains are scored on
        // every case and draw besides the budget.
        let scenario = &request.scenario;
        let draws = Suite::tuning_draws(scenario, &request.settings).len();
        if draws > MAX_JOB_DRAWS {
            return Err(vec![format!(
                "scenario: {draws} draws per candidate is more than one job may fly here ({MAX_JOB_DRAWS}); {sweep}"
            )]);
        }
        let substeps = scenario.simulation.substeps;
        let steps = scenario
            .cases
            .iter()
            .map(|c| (scenario.simulation.periods(c.duration_s) + 1) as f64 * f64::from(substeps))
            .fold(0.0, f64::max);
        let rollouts = budget + 3 * scenario.cases.len() * draws;
        let limit = MAX_JOB_BUDGET as f64 * REFERENCE_STEPS;
        if rollouts as f64 * steps > limit {
            return Err(vec![format!(
                "scenario: {rollouts} rollouts of up to {steps} integration steps (samples x {substeps} substeps) is more than one job may fly here ({MAX_JOB_BUDGET} of {REFERENCE_STEPS}); {sweep}"
            )]);
        }
        Ok(request)
    }
}
