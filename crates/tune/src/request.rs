//! What a caller asks for, as data: the loops to tune, where the search
//! starts, the objective's settings ([`TuningSettings`]) and the search plan
//! ([`SearchPlan`]: the method with its own settings, the seed, the budget).
//! The plan is serde with unknown fields refused and one `Default`; every
//! part has a `problems()` that returns all its bad fields at once, so the
//! command line, a service or a sweep shard refuse a request with the same
//! words, because they call the same code.

use std::sync::Arc;

use quadtune_sim::{Axis, ControlGains, Problems, Scenario, Structure};
use serde::{Deserialize, Serialize};

use crate::objective::{AxisObjective, Param, SearchSpace, TuningSettings};
use crate::search::Method;
use crate::search::convex::ConvexLimits;
use crate::suite::{Suite, measured_cases};

/// The seed of a search's random numbers when none is asked for.
pub const DEFAULT_SEED: u64 = 7;

/// Rollouts per tuned axis and draw when neither the request nor the
/// scenario sets a budget.
pub const DEFAULT_ROLLOUTS_PER_AXIS: usize = 8000;

/// The convex design's limits as asked for (its |C S| limit per axis by
/// default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConvexSettings {
    /// max |S| (default [`ConvexLimits::DEFAULT_MS`]).
    pub ms: f64,
    /// max |T| (default [`ConvexLimits::DEFAULT_MT`]).
    pub mt: f64,
    /// max |C S| (default: [`crate::search::convex::default_mks`] per axis).
    pub mks: Option<f64>,
}

impl Default for ConvexSettings {
    fn default() -> Self {
        Self {
            ms: ConvexLimits::DEFAULT_MS,
            mt: ConvexLimits::DEFAULT_MT,
            mks: None,
        }
    }
}

impl ConvexSettings {
    /// Every problem of these limits, with paths below `path`.
    pub fn problems(&self, path: &str, p: &mut Problems) {
        for (name, v) in [("ms", self.ms), ("mt", self.mt)] {
            let field = format!("{path}.{name}");
            if p.finite(&field, v) && v <= 1.0 {
                p.push(field, format!("must be > 1, got {v}"));
            }
        }
        if let Some(mks) = self.mks {
            p.positive(&format!("{path}.mks"), mks);
        }
    }
}

/// A search with its own settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Search {
    /// Nelder-Mead from a simplex around the seed gains.
    #[serde(rename = "nm")]
    NelderMead,
    /// Particle swarms in the search box, the seed gains one of their particles.
    #[serde(rename = "pso")]
    ParticleSwarm,
    /// Swarms, then Nelder-Mead from their best.
    #[serde(rename = "pso+nm")]
    SwarmThenNelderMead,
    /// IPOP-CMA-ES in the search box from the seed gains.
    #[serde(rename = "cmaes")]
    Cmaes,
    /// IPOP-CMA-ES, then Nelder-Mead from its best (the default).
    #[serde(rename = "cmaes+nm")]
    CmaesThenNelderMead,
    /// The convex frequency-domain design, then b and c on the objective.
    #[serde(rename = "convex")]
    Convex(ConvexSettings),
    /// The convex design as the start of Nelder-Mead on every parameter.
    #[serde(rename = "convex+nm")]
    ConvexThenNelderMead(ConvexSettings),
}

impl Search {
    /// Its method.
    pub fn method(&self) -> Method {
        match self {
            Search::NelderMead => Method::NelderMead,
            Search::ParticleSwarm => Method::ParticleSwarm,
            Search::SwarmThenNelderMead => Method::SwarmThenNelderMead,
            Search::Cmaes => Method::Cmaes,
            Search::CmaesThenNelderMead => Method::CmaesThenNelderMead,
            Search::Convex(_) => Method::Convex,
            Search::ConvexThenNelderMead(_) => Method::ConvexThenNelderMead,
        }
    }

    /// The convex settings of a convex search.
    pub fn convex(&self) -> Option<&ConvexSettings> {
        match self {
            Search::Convex(c) | Search::ConvexThenNelderMead(c) => Some(c),
            _ => None,
        }
    }

    /// The search of `method`, a convex one with `convex`.
    pub fn of(method: Method, convex: ConvexSettings) -> Self {
        match method {
            Method::NelderMead => Search::NelderMead,
            Method::ParticleSwarm => Search::ParticleSwarm,
            Method::SwarmThenNelderMead => Search::SwarmThenNelderMead,
            Method::Cmaes => Search::Cmaes,
            Method::CmaesThenNelderMead => Search::CmaesThenNelderMead,
            Method::Convex => Search::Convex(convex),
            Method::ConvexThenNelderMead => Search::ConvexThenNelderMead(convex),
        }
    }
}

/// How to search: the method and its settings, the seed, the budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchPlan {
    /// The search (default `cmaes+nm`).
    pub search: Search,
    /// Seed of the search's random numbers (default [`DEFAULT_SEED`]).
    pub seed: u64,
    /// Rollouts for the whole run, split evenly across the tuned axes
    /// (default: the scenario's, else [`DEFAULT_ROLLOUTS_PER_AXIS`] per
    /// axis and draw).
    pub budget: Option<usize>,
}

impl Default for SearchPlan {
    fn default() -> Self {
        Self {
            search: Search::CmaesThenNelderMead,
            seed: DEFAULT_SEED,
            budget: None,
        }
    }
}

impl SearchPlan {
    /// Every problem of the plan, paths `search.convex.ms` and `budget`.
    pub fn problems(&self) -> Problems {
        let mut p = Problems::default();
        if let Some(c) = self.search.convex() {
            c.problems("search.convex", &mut p);
        }
        if self.budget == Some(0) {
            p.push("budget", "must be at least 1 rollout");
        }
        p
    }
}

/// What to tune, and how.
#[derive(Debug, Clone)]
pub struct TuningRequest {
    /// The suite.
    pub scenario: Arc<Scenario>,
    /// Where it came from, for provenance.
    pub scenario_source: String,
    /// The loops to tune; the others keep their seed gains.
    pub axes: Vec<Axis>,
    /// Where the search starts, and the gains of untuned loops: their
    /// structure is the one tuned.
    pub seed_gains: ControlGains,
    /// Where the seed gains came from.
    pub seed_gains_source: String,
    /// The plant file the scenario flies (`optimize --plant`), where
    /// the scenario file does not name it itself: the gain file records it.
    pub plant_source: Option<String>,
    /// Objective settings (the scenario's, with the caller's changes).
    pub settings: TuningSettings,
    /// Parameters held fixed on every tuned axis.
    pub fixed: Vec<(Param, f64)>,
    /// The search plan.
    pub plan: SearchPlan,
}

impl TuningRequest {
    /// `optimize --axis all` with every default (the default plan), tuning
    /// each axis some case of `scenario` steps or regulates.
    pub fn defaults(scenario: Arc<Scenario>, source: &str, settings: TuningSettings) -> Self {
        Self {
            axes: crate::suite::measured_axes(&scenario),
            seed_gains: scenario.seed_gains(),
            scenario,
            scenario_source: source.to_string(),
            seed_gains_source: "the scenario's seed gains".into(),
            plant_source: None,
            settings,
            fixed: Vec::new(),
            plan: SearchPlan::default(),
        }
    }

    /// Every problem of the request at once: its axes (each must be stepped
    /// or regulated by some case), its fixed parameters, its plan and its
    /// settings.
    pub fn problems(&self) -> Problems {
        let mut p = Problems::default();
        if self.axes.is_empty() {
            p.push("axes", "name at least one loop to tune");
        }
        for &axis in &self.axes {
            if measured_cases(&self.scenario, axis).is_empty() {
                p.push(
                    "axes",
                    format!(
                        "no case of scenario {:?} steps or regulates {axis}, so there is nothing to tune it on",
                        self.scenario.name
                    ),
                );
            }
        }
        let structure = self.seed_gains.structure();
        for &(param, v) in &self.fixed {
            if param.structure() != structure {
                let names: Vec<&str> = Param::of(structure).iter().map(|p| p.name()).collect();
                p.push(
                    "fixed",
                    format!(
                        "{} is not a parameter of the {structure} loops being tuned ({})",
                        param.name(),
                        names.join(", ")
                    ),
                );
                continue;
            }
            let ok = match param {
                Param::B | Param::C => (0.0..=1.0).contains(&v),
                _ => v.is_finite() && v > 0.0,
            };
            if !ok {
                p.push(
                    "fixed",
                    format!(
                        "{} = {v} is out of range (gains > 0, b and c in [0, 1])",
                        param.name()
                    ),
                );
            }
        }
        // Whatever their source (a mapping, a gain file): a search box is
        // built around every seed gain, and needs each finite.
        match &self.seed_gains {
            ControlGains::Cascade(c) => c.validate("seed_gains", &mut p),
            ControlGains::Pid(g) => g.validate("seed_gains", &mut p),
        }
        if structure == Structure::Cascade && self.plan.search.convex().is_some() {
            p.push(
                "search",
                format!(
                    "{} designs one-loop PIDs; tune the cascade with nm, pso, pso+nm, cmaes or cmaes+nm",
                    self.plan.search.method().name()
                ),
            );
        }
        p.0.extend(self.plan.problems().0);
        p.0.extend(self.settings.problems().0);
        p
    }

    /// What every candidate flies ([`Suite::for_tuning`]).
    pub fn suite(&self) -> Suite {
        Suite::for_tuning(self.scenario.clone(), self.settings)
    }

    /// The objective of tuning `axis` on `suite`, the other loops at `base`,
    /// in the search box around the seed gains with the fixed parameters held.
    /// A cascade's gains stay inside PX4's documented ranges
    /// ([`SearchSpace::within_px4_ranges`]).
    pub fn objective(&self, axis: Axis, base: &ControlGains, suite: &Suite) -> AxisObjective {
        let mut space = SearchSpace::new(
            self.seed_gains.axis(axis),
            &self.fixed,
            self.settings.bounds_decades,
        );
        if self.seed_gains.structure() == Structure::Cascade {
            space = space.within_px4_ranges(axis);
        }
        suite.objective(axis, base, space)
    }

    /// Whether the request's search is staged on `suite` ([`Staged`]): a
    /// global stage on one draw, then Nelder-Mead on every draw holding the
    /// limits on the widened draws' loops too ([`Suite::holding_widened`]).
    ///
    /// [`Staged`]: crate::search::staged::Staged
    pub fn is_staged(&self, suite: &Suite) -> bool {
        matches!(
            self.plan.search,
            Search::SwarmThenNelderMead | Search::CmaesThenNelderMead
        ) && suite.draws.len() > 1
    }

    /// The function the request's search minimises on `axis` of `suite`,
    /// the other loops at the seed gains: on a staged search
    /// ([`Self::is_staged`]) its Nelder-Mead stage's, the cost on the
    /// suite's draws with the limits held on the widened draws' loops too;
    /// else [`Self::objective`] on `suite`. (The joint pass that follows on
    /// a fifth of the budget polishes the mean plus the worst over the
    /// widened draws.)
    pub fn search_objective(&self, axis: Axis, suite: &Suite) -> AxisObjective {
        if self.is_staged(suite) {
            self.objective(axis, &self.seed_gains, &suite.holding_widened())
        } else {
            self.objective(axis, &self.seed_gains, suite)
        }
    }

    /// The objective of each of the request's axes on `suite`, in order,
    /// the other loops at the seed gains.
    pub fn objectives(&self, suite: &Suite) -> Vec<AxisObjective> {
        self.axes
            .iter()
            .map(|&a| self.objective(a, &self.seed_gains, suite))
            .collect()
    }

    /// The whole run's rollout budget.
    pub fn budget(&self) -> usize {
        self.plan
            .budget
            .or(self.settings.budget)
            .unwrap_or_else(|| {
                let draws = Suite::tuning_draws(&self.scenario, &self.settings).len();
                DEFAULT_ROLLOUTS_PER_AXIS * self.axes.len() * draws
            })
    }
}

/// `roll`, `roll,pitch`, `all`: the loops named, each once, in the order given.
pub fn parse_axes(s: &str) -> Result<Vec<Axis>, String> {
    if s == "all" {
        return Ok(Axis::ALL.to_vec());
    }
    if s.trim().is_empty() {
        return Err(
            "no loop named; expected roll, pitch, yaw, altitude, a comma list of them, or all"
                .into(),
        );
    }
    let mut axes = Vec::new();
    for name in s.split(',') {
        let axis = Axis::from_name(name.trim()).ok_or_else(|| {
            format!("unknown axis {name:?}; expected roll, pitch, yaw, altitude or all")
        })?;
        if !axes.contains(&axis) {
            axes.push(axis);
        }
    }
    Ok(axes)
}

/// `b=1,c=1`: parameters held fixed (their ranges are checked by
/// [`TuningRequest::problems`]).
pub fn parse_fixed(s: &str) -> Result<Vec<(Param, f64)>, String> {
    s.split(',')
        .map(|item| {
            let (name, value) = item
                .split_once('=')
                .ok_or_else(|| format!("expected NAME=VALUE, got {item:?}"))?;
            let param = Param::from_name(name.trim()).ok_or_else(|| {
                format!("unknown parameter {name:?}; expected kp, ki, kd, b or c")
            })?;
            let v: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("{name}: not a number: {value:?}"))?;
            Ok((param, v))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_plan_reads_back_from_an_empty_object() {
        let plan: SearchPlan = serde_json::from_str("{}").unwrap();
        assert_eq!(plan, SearchPlan::default());
        let convex: SearchPlan =
            serde_json::from_str(r#"{"search": {"convex": {"ms": 1.6}}, "seed": 3}"#).unwrap();
        assert_eq!(
            convex.search.convex().map(|c| (c.ms, c.mt)),
            Some((1.6, ConvexLimits::DEFAULT_MT))
        );
        assert!(serde_json::from_str::<SearchPlan>(r#"{"sead": 3}"#).is_err());
    }

    #[test]
    fn every_bad_field_of_a_request_is_named_at_once() {
        let scenario = Arc::new(quadtune_sim::paper_scenario());
        let mut r = TuningRequest::defaults(scenario, "built-in", TuningSettings::default());
        r.plan.search = Search::Convex(ConvexSettings {
            ms: 0.9,
            mt: 1.3,
            mks: Some(-1.0),
        });
        r.plan.budget = Some(0);
        r.fixed = vec![(Param::B, 2.0)];
        r.settings.max_ms = Some(0.5);
        let paths: Vec<String> = r.problems().0.into_iter().map(|p| p.path).collect();
        assert_eq!(
            paths,
            [
                "fixed",
                "search.convex.ms",
                "search.convex.mks",
                "budget",
                "tuning.max_ms"
            ]
        );
    }
}

/// A tuning asked for as data, its fields named as `optimize`'s flags: what
/// a sweep plan's `tune` section and a service's job request hold. The
/// scenario's `tuning` block gives the rest. [`TuneOptions::request`]
/// checks every field with the code that checks the command line's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TuneOptions {
    /// Loops to tune: roll, pitch, yaw, altitude, a comma list, or all (default).
    #[serde(default = "default_axis")]
    pub axis: String,
    /// nm, pso, pso+nm, cmaes, cmaes+nm (default), convex or convex+nm.
    #[serde(default = "default_method")]
    pub method: String,
    /// Seed of the search.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Rollouts for the whole run (default: the scenario's, as `optimize`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<usize>,
    /// FRACTION:DRAWS or off (default: the scenario's, as `optimize`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neighbourhood: Option<String>,
    /// The Ms limit, a number > 1, or "none" (default: the scenario's, else 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_ms: Option<serde_json::Value>,
    /// pid or cascade (default: the scenario's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure: Option<String>,
}

fn default_axis() -> String {
    "all".into()
}

fn default_method() -> String {
    "cmaes+nm".into()
}

fn default_seed() -> u64 {
    DEFAULT_SEED
}

impl Default for TuneOptions {
    fn default() -> Self {
        Self {
            axis: default_axis(),
            method: default_method(),
            seed: DEFAULT_SEED,
            budget: None,
            neighbourhood: None,
            max_ms: None,
            structure: None,
        }
    }
}

impl TuneOptions {
    /// The request these options make of `scenario` (from `source`, its
    /// `tuning` block read as `settings`), or every problem, each under the
    /// option's name (`axis`, `method`, `budget`, `neighbourhood`, `max_ms`,
    /// `structure`; another field of the request by its own path).
    pub fn request(
        &self,
        scenario: Arc<Scenario>,
        source: &str,
        mut settings: crate::objective::TuningSettings,
    ) -> Result<TuningRequest, Problems> {
        let mut p = Problems::default();
        let axes = parse_axes(&self.axis).unwrap_or_else(|e| {
            p.push("axis", e);
            Vec::new()
        });
        let method = Method::from_name(&self.method).unwrap_or_else(|| {
            p.push(
                "method",
                format!(
                    "expected nm, pso, pso+nm, cmaes, cmaes+nm, convex or convex+nm, got {:?}",
                    self.method
                ),
            );
            Method::CmaesThenNelderMead
        });
        let structure = match self.structure.as_deref() {
            None => scenario.controller.structure,
            Some(s) => Structure::from_name(s).unwrap_or_else(|| {
                p.push("structure", format!("expected pid or cascade, got {s:?}"));
                scenario.controller.structure
            }),
        };
        match self.neighbourhood.as_deref() {
            None => {}
            Some("off") => settings.neighbourhood = None,
            Some(n) => match n.parse::<crate::objective::Neighbourhood>() {
                Ok(n) => settings.neighbourhood = Some(n),
                Err(e) => p.push("neighbourhood", e),
            },
        }
        match &self.max_ms {
            None => {}
            Some(serde_json::Value::String(s)) if s == "none" => settings.max_ms = None,
            Some(serde_json::Value::Number(n)) if n.as_f64().is_some() => {
                settings.max_ms = n.as_f64();
            }
            Some(other) => p.push(
                "max_ms",
                format!("expected a number > 1 or \"none\", got {other}"),
            ),
        }
        for (axis, why) in scenario.unmappable_seed(structure) {
            p.push(
                "structure",
                format!(
                    "the cascade is seeded with the scenario's gains.{} mapped, and {why}; give the scenario cascade_gains, or tune the pid structure",
                    axis.name()
                ),
            );
        }
        let request = TuningRequest {
            seed_gains: scenario.seed_gains_of(structure),
            scenario,
            scenario_source: source.to_string(),
            axes,
            seed_gains_source: "the scenario's seed gains".into(),
            plant_source: None,
            settings,
            fixed: Vec::new(),
            plan: SearchPlan {
                search: Search::of(method, ConvexSettings::default()),
                seed: self.seed,
                budget: self.budget,
            },
        };
        if p.is_empty() {
            for q in request.problems().0 {
                p.push(option_of(&q.path), q.reason);
            }
        }
        if p.is_empty() { Ok(request) } else { Err(p) }
    }
}

/// The option that sets a request field, for messages in the caller's words.
fn option_of(path: &str) -> String {
    let option = match path {
        "axes" => "axis",
        "budget" | "tuning.budget" => "budget",
        "tuning.neighbourhood" => "neighbourhood",
        "tuning.max_ms" => "max_ms",
        p if p.starts_with("tuning.neighbourhood.") => "neighbourhood",
        p if p.starts_with("search") => "method",
        p => p,
    };
    option.to_string()
}
