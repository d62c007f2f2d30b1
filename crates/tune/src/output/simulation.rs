//! What `quadtune simulate` reports: each case's metrics and cost (spec
//! sections 4-4c, 6), nominal or as the spread over Monte Carlo draws, the
//! suite's per-axis costs beside the nominal loops' margins, as a table or
//! as the JSON document of spec section 6. [`fly`] flies the cases.

use quadtune_sim::{Axis, ControlGains, Draw, RolloutStatus, Scenario, Trajectory};
use serde_json::{Map, Value, json};

use crate::analysis::assess::LoopModel;
use crate::analysis::margins::Margins;
use crate::evaluate::{
    AxisOutcome, CaseOutcome, Response, Spread, axis_cost, draws, evaluate_case, evaluate_suite,
    mean_cost,
};
use crate::metrics::cost::CostWeights;

/// Told of each nominal case flown and its trajectory (to write it out).
pub type Recorder<'a, E> = &'a mut dyn FnMut(usize, &Trajectory) -> Result<(), E>;

/// Flies `cases` of `scenario` with `gains`: nominal, each case once with
/// its trajectory handed to `record` (when given), or `samples` draws of
/// each; returns the outcomes case-major, and the nominal loops' margins.
pub fn fly<E>(
    scenario: &Scenario,
    gains: &ControlGains,
    cases: &[usize],
    samples: Option<usize>,
    seed: u64,
    mut record: Option<Recorder<'_, E>>,
) -> Result<(Vec<CaseOutcome>, [Margins; 4]), E> {
    let weights = CostWeights::default();
    let outcomes = match record.as_mut() {
        Some(record) => {
            let mut outcomes = Vec::new();
            let mut trajectory = Trajectory::default();
            for &c in cases {
                let outcome = evaluate_case(
                    scenario,
                    c,
                    gains,
                    Draw::Nominal,
                    seed,
                    &weights,
                    Some(&mut trajectory),
                );
                record(c, &trajectory)?;
                outcomes.push(outcome);
            }
            outcomes
        }
        None => evaluate_suite(scenario, cases, gains, &draws(samples), seed, &weights),
    };
    let model = LoopModel::new(scenario);
    Ok((outcomes, Axis::ALL.map(|a| model.margins(gains, a))))
}

/// A simulation's results, ready to print: the outcomes of its cases
/// (nominal, or several draws of each), the nominal loops' margins, and
/// where everything came from.
pub struct Report<'a> {
    /// Margins of the nominal loops at hover, by axis index.
    pub margins: &'a [Margins; 4],
    /// The scenario flown.
    pub scenario: &'a Scenario,
    /// Where it came from.
    pub scenario_source: &'a str,
    /// Where the gains came from.
    pub gains_source: &'a str,
    /// Seed of the draws and noise.
    pub seed: u64,
    /// Draws per case (None: the nominal vehicle once).
    pub samples: Option<usize>,
    /// Case-major: each case's draws together.
    pub outcomes: &'a [CaseOutcome],
}

/// Column headings of the regulation table, with the metric keys they show.
const REGULATION_COLUMNS: [(&str, &str); 7] = [
    ("peak_dev", "peak_deviation"),
    ("peak_%", "peak_deviation_pct"),
    ("peak_t_s", "peak_time_s"),
    ("iae", "iae"),
    ("itae", "itae"),
    ("recover_s", "recovery_time_s"),
    ("final_err", "final_error"),
];

/// Column headings of the step table, with the metric keys they show.
const COLUMNS: [(&str, &str); 10] = [
    ("rise_s", "rise_time_s"),
    ("os_%", "overshoot_pct"),
    ("settle_s", "settling_time_s"),
    ("itae", "itae"),
    ("iae", "iae"),
    ("ise", "ise"),
    ("peak", "peak"),
    ("peak_t_s", "peak_time_s"),
    ("sse", "steady_state_error"),
    ("effort", "effort"),
];

impl Report<'_> {
    /// The outcomes grouped by case, in case order.
    fn by_case(&self) -> impl Iterator<Item = &[CaseOutcome]> {
        self.outcomes.chunk_by(|a, b| a.case_index == b.case_index)
    }

    fn case_name(&self, group: &[CaseOutcome]) -> &str {
        &self.scenario.cases[group[0].case_index].name
    }

    /// The `simulate --json` document (spec section 6).
    pub fn json(&self) -> Value {
        let cases: Vec<Value> = self
            .by_case()
            .map(|group| match self.samples {
                None => self.case_json(&group[0]),
                Some(_) => self.spread_json(group),
            })
            .collect();
        let mut axes = Map::new();
        let mut total = 0.0;
        for axis in Axis::ALL {
            let step = axis_cost(self.outcomes, axis);
            let regulation = mean_cost(self.outcomes, axis, Response::Regulation);
            if step.is_none() && regulation.is_none() {
                continue;
            }
            total += step.unwrap_or(0.0) + regulation.unwrap_or(0.0);
            let margins =
                serde_json::to_value(self.margins[axis.index()]).expect("margins serialise");
            axes.insert(
                axis.name().into(),
                json!({ "cost": step, "regulation_cost": regulation, "margins": margins }),
            );
        }
        json!({
            "scenario": { "name": self.scenario.name, "source": self.scenario_source },
            "gains": self.gains_source,
            "seed": self.seed,
            "samples": self.samples,
            "cases": cases,
            "axes": axes,
            "cost": total,
        })
    }

    fn case_json(&self, o: &CaseOutcome) -> Value {
        let mut axes = Map::new();
        for a in &o.axes {
            let mut m = a.metrics_json();
            m["cost"] = json!(a.cost);
            axes.insert(a.axis.name().into(), m);
        }
        let mut case = json!({
            "name": self.scenario.cases[o.case_index].name,
            "status": status_json(&o.report.status),
            "saturated_samples": o.report.saturated_samples,
            "axes": axes,
            "cost": o.cost(),
        });
        if let RolloutStatus::Diverged { t_s, reason } = o.report.status {
            case["diverged_at_s"] = json!(t_s);
            case["diverged_because"] = json!(reason.to_string());
        }
        case
    }

    fn spread_json(&self, group: &[CaseOutcome]) -> Value {
        let mut axes = Map::new();
        for (axis, response) in measured(group) {
            let per_draw: Vec<&AxisOutcome> = group
                .iter()
                .filter_map(|o| o.measured(axis, response))
                .collect();
            let mut m = Map::new();
            let costs: Vec<f64> = per_draw.iter().map(|a| a.cost).collect();
            m.insert("cost".into(), spread_value(&costs, 0));
            for (_, key) in columns(response) {
                let values: Vec<f64> = per_draw.iter().filter_map(|a| a.metric(key)).collect();
                m.insert(
                    (*key).into(),
                    spread_value(&values, per_draw.len() - values.len()),
                );
            }
            axes.insert(axis.name().into(), Value::Object(m));
        }
        let diverged = group
            .iter()
            .filter(|o| o.report.status != RolloutStatus::Completed)
            .count();
        json!({
            "name": self.case_name(group),
            "samples": group.len(),
            "diverged": diverged,
            "axes": axes,
        })
    }

    /// The `simulate` table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "scenario {} ({}), gains: {}, ",
            self.scenario.name, self.scenario_source, self.gains_source
        );
        match self.samples {
            None => s += &format!("nominal plant, noise seed {}\n\n", self.seed),
            Some(k) => s += &format!("{k} Monte Carlo draws per case, seed {}\n\n", self.seed),
        }
        let mut notes = Vec::new();
        for response in [Response::Step, Response::Regulation] {
            let groups: Vec<&[CaseOutcome]> = self
                .by_case()
                .filter(|g| measured(g).iter().any(|m| m.1 == response))
                .collect();
            if groups.is_empty() {
                continue;
            }
            if response == Response::Regulation {
                s += "\nregulation (spec 4c; times from the first disturbance):\n";
            }
            s += &self.section(response, &groups, &mut notes);
        }
        s += "\nsuite cost:";
        let mut total = 0.0;
        for axis in Axis::ALL {
            if let Some(c) = axis_cost(self.outcomes, axis) {
                s += &format!(" {axis} {c:.3} ");
                total += c;
            }
            if let Some(c) = mean_cost(self.outcomes, axis, Response::Regulation) {
                s += &format!(" {axis}-gust {c:.3} ");
                total += c;
            }
        }
        s += &format!(" total {total:.3}\n");
        let stepped: Vec<Axis> = Axis::ALL
            .into_iter()
            .filter(|&a| {
                self.outcomes
                    .iter()
                    .any(|o| o.axes.iter().any(|x| x.axis == a))
            })
            .collect();
        s += &format!(
            "\nmargins at hover (nominal vehicle, loop broken at the plant input):\n{}",
            crate::analysis::assess::margins_table(self.margins, &stepped)
        );
        if !notes.is_empty() {
            s += "\n";
            for n in notes {
                s += &format!("note: {n}\n");
            }
        }
        s
    }

    /// The rows of every case in `groups` for `response`, under a heading.
    fn section(
        &self,
        response: Response,
        groups: &[&[CaseOutcome]],
        notes: &mut Vec<String>,
    ) -> String {
        let cols = columns(response);
        let mut s = format!("{:<16} {:<9} {:<10}", "case", "axis", "");
        for (heading, _) in cols {
            s += &format!(" {heading:>9}");
        }
        s += &format!(" {:>9}\n", "cost");
        for &group in groups {
            let name = self.case_name(group);
            for axis in Axis::ALL {
                let per_draw: Vec<_> = group
                    .iter()
                    .filter_map(|o| o.measured(axis, response))
                    .collect();
                if per_draw.is_empty() {
                    continue;
                }
                if self.samples.is_none() {
                    let a = per_draw[0];
                    let status = match group[0].report.status {
                        RolloutStatus::Completed => "completed".to_string(),
                        RolloutStatus::Diverged { t_s, .. } => format!("div@{t_s:.3}s"),
                        RolloutStatus::CutShort { t_s } => format!("cut@{t_s:.3}s"),
                    };
                    s += &format!("{name:<16} {:<9} {status:<10}", axis.name());
                    for (_, key) in cols {
                        s += &format!(" {}", cell(a.metric(key)));
                    }
                    s += &format!(" {}\n", cell(Some(a.cost)));
                    for (key, m) in a.named_metrics() {
                        if let Err(why) = m {
                            notes.push(format!("{name} {axis} {key}: {why}"));
                        }
                    }
                } else {
                    for (label, pick) in [("median", 0), ("worst", 1)] {
                        s += &format!("{name:<16} {:<9} {label:<10}", axis.name());
                        for (_, key) in cols {
                            let values: Vec<f64> =
                                per_draw.iter().filter_map(|a| a.metric(key)).collect();
                            s += &format!(" {}", cell(pick_spread(&values, pick)));
                        }
                        let costs: Vec<f64> = per_draw.iter().map(|a| a.cost).collect();
                        s += &format!(" {}\n", cell(pick_spread(&costs, pick)));
                    }
                    let missing = per_draw
                        .iter()
                        .filter(|a| a.named_metrics().iter().any(|(_, m)| m.is_err()))
                        .count();
                    if missing > 0 {
                        notes.push(format!(
                            "{name} {axis}: {missing} of {} draws lack a metric (not in the spread)",
                            per_draw.len()
                        ));
                    }
                }
            }
        }
        s
    }
}

/// The (axis, response) pairs a case's outcomes measure, in axis order.
fn measured(group: &[CaseOutcome]) -> Vec<(Axis, Response)> {
    group
        .first()
        .map(|o| o.axes.iter().map(|a| (a.axis, a.response)).collect())
        .unwrap_or_default()
}

fn columns(response: Response) -> &'static [(&'static str, &'static str)] {
    match response {
        Response::Step => &COLUMNS,
        Response::Regulation => &REGULATION_COLUMNS,
    }
}

/// The metrics of an outcome with their JSON keys (step or regulation).
fn pick_spread(values: &[f64], pick: usize) -> Option<f64> {
    Spread::of(values).map(|s| if pick == 0 { s.median } else { s.worst })
}

fn spread_value(values: &[f64], missing: usize) -> Value {
    let mut v = match Spread::of(values) {
        Some(s) => json!({ "median": s.median, "worst": s.worst, "mean": s.mean }),
        None => json!({ "median": null, "worst": null, "mean": null }),
    };
    if missing > 0 {
        v["missing"] = json!(missing);
    }
    v
}

fn status_json(status: &RolloutStatus) -> &'static str {
    match status {
        RolloutStatus::Completed => "completed",
        RolloutStatus::Diverged { .. } => "diverged",
        RolloutStatus::CutShort { .. } => "cut_short",
    }
}

/// A right-aligned number of 9 characters, `-` when missing.
fn cell(v: Option<f64>) -> String {
    match v {
        None => format!("{:>9}", "-"),
        Some(x) if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) => format!("{x:>9.2e}"),
        Some(x) => format!("{x:>9.4}"),
    }
}
