//! One shard: which slice of a plan's items it flies (`--shard i/n`, or the
//! array-job engine's environment), flying it, and its file: a header line
//! (the plan's hash, the item range and what a merge needs of the plan)
//! then one JSON line per item, in item order. A shard is a pure function
//! of (plan, i, n): its bytes do not depend on the machine's threads, on
//! when it runs or on which other shards exist.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, RolloutStatus, Vehicle};
use quadtune_tune::evaluate::{Job, evaluate_jobs};
use quadtune_tune::search::Silent;
use quadtune_tune::suite::AxisScore;
use quadtune_tune::tuning;
use serde::{Deserialize, Serialize};

use crate::plan::{Item, Kind, Plan, Work};

/// The `schema` of a shard file's header.
pub const SHARD_SCHEMA: &str = "quadtune.shard/2";

/// Evaluate items flown in one call: enough to fill the lanes and both
/// cores, few enough to keep a long shard's memory flat.
const EVALUATE_CHUNK: u64 = 2048;

/// Shard `index` of `count`, 0-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// Which shard.
    pub index: u64,
    /// Of how many.
    pub count: u64,
}

impl ShardSpec {
    /// `I/N` with 0 <= I < N.
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("expected I/N with 0 <= I < N (e.g. 0/4), got {s:?}");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index = i.trim().parse().map_err(|_| bad())?;
        let count = n.trim().parse().map_err(|_| bad())?;
        Self::new(index, count).map_err(|_| bad())
    }

    /// Shard `index` of `count`, if `index < count`.
    pub fn new(index: u64, count: u64) -> Result<Self, String> {
        if index < count {
            Ok(Self { index, count })
        } else {
            Err(format!(
                "shard index {index} is not below the shard count {count}"
            ))
        }
    }

    /// The shard an array-job engine says this task is, from `env`: Slurm
    /// (`SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, over
    /// `SLURM_ARRAY_TASK_STEP`, of `SLURM_ARRAY_TASK_COUNT`), a Kubernetes Indexed Job
    /// (`JOB_COMPLETION_INDEX`) or AWS Batch (`AWS_BATCH_JOB_ARRAY_INDEX`,
    /// of `AWS_BATCH_JOB_ARRAY_SIZE`); the count from `shards` (`--shards`)
    /// or `QUADTUNE_SHARDS` where the engine does not say it.
    pub fn from_env(
        env: impl Fn(&str) -> Option<String>,
        shards: Option<u64>,
    ) -> Result<Self, String> {
        let number = |name: &str| -> Result<Option<u64>, String> {
            match env(name) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| format!("{name}={v:?} is not a whole number")),
            }
        };
        let given = || -> Result<Option<u64>, String> { Ok(shards.or(number("QUADTUNE_SHARDS")?)) };
        let (engine, index, count) = if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
            let offset = id.checked_sub(min).ok_or_else(|| {
                format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}")
            })?;
            if step == 0 || offset % step != 0 {
                return Err(format!(
                    "SLURM_ARRAY_TASK_ID {id} is not SLURM_ARRAY_TASK_MIN {min} plus a whole number of SLURM_ARRAY_TASK_STEP {step}"
                ));
            }
            let index = offset / step;
            (
                "Slurm",
                index,
                given()?.or(number("SLURM_ARRAY_TASK_COUNT")?),
            )
        } else if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            ("a Kubernetes Indexed Job", index, given()?)
        } else if let Some(index) = number("AWS_BATCH_JOB_ARRAY_INDEX")? {
            (
                "AWS Batch",
                index,
                given()?.or(number("AWS_BATCH_JOB_ARRAY_SIZE")?),
            )
        } else {
            return Err(
                "no shard: give --shard I/N, or run as an array task (SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX or AWS_BATCH_JOB_ARRAY_INDEX set)"
                    .into(),
            );
        };
        let count = count.ok_or_else(|| {
            format!("{engine} gives this task's index ({index}) but not the number of shards: give --shards N or set QUADTUNE_SHARDS")
        })?;
        Self::new(index, count).map_err(|e| format!("{engine}: {e}"))
    }

    /// The items it flies of `items`: the contiguous `[i N / n, (i + 1) N / n)`.
    pub fn range(&self, items: u64) -> Range<u64> {
        let at = |i: u64| (u128::from(i) * u128::from(items) / u128::from(self.count)) as u64;
        at(self.index)..at(self.index + 1)
    }
}

/// The first line of a shard file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardHeader {
    /// `quadtune.shard/1`.
    pub schema: String,
    /// The plan's name.
    pub plan: String,
    /// The plan's hash ([`Plan::hash`]).
    pub plan_hash: String,
    /// The plan's kind.
    pub kind: Kind,
    /// The plan's item count.
    pub items: u64,
    /// This shard's index.
    pub shard: u64,
    /// Of how many.
    pub shards: u64,
    /// Its first item.
    pub first: u64,
    /// One past its last item.
    pub end: u64,
    /// What the merge reports of the plan (its variants, gain sets, axes):
    /// written once, by the shard that holds item 0 (shard 0 of a plan
    /// without items), so that a header does not grow with the plan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<PlanSummary>,
}

impl ShardHeader {
    /// Whether this shard's header carries the plan's summary.
    pub fn carries_summary(&self) -> bool {
        self.first == 0 && (self.end > 0 || (self.items == 0 && self.shard == 0))
    }
}

/// The plan as a merge reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSummary {
    /// The scenario's name.
    pub scenario: String,
    /// The vehicles, in plan order.
    pub variants: Vec<VariantRecord>,
    /// Kind evaluate: the gain sets' labels.
    pub candidates: Vec<String>,
    /// Kind evaluate: draws per variant and gain set.
    pub draws: usize,
    /// Kind evaluate: the CVaR level.
    pub cvar: f64,
    /// Kinds tune and restarts: restarts per variant.
    pub restarts: usize,
    /// Kinds tune and restarts: the loops tuned.
    pub axes: Vec<Axis>,
}

/// A variant as reported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantRecord {
    /// Its name.
    pub name: String,
    /// Its vehicle.
    pub vehicle: Vehicle,
}

/// One scored item of an `evaluate` plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateRecord {
    /// Item number.
    pub k: u64,
    /// Index of the variant.
    pub variant: usize,
    /// Index of the gain set.
    pub candidate: usize,
    /// Index of the draw.
    pub draw: usize,
    /// The sum of `case_costs`.
    pub cost: f64,
    /// Whether some case diverged (its cost then holds the diverged penalty).
    pub diverged: bool,
    /// Each case's cost (spec 3: J_step or J_reg of its measured axes), in
    /// scenario order.
    pub case_costs: Vec<f64>,
}

/// One tuning of a `tune` or `restarts` plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneRecord {
    /// Item number.
    pub k: u64,
    /// Index of the variant.
    pub variant: usize,
    /// The restart.
    pub restart: usize,
    /// Its search seed.
    pub seed: u64,
    /// Cost plus penalties over the tuned axes: what the search minimised,
    /// and what picks a variant's best restart.
    pub objective: f64,
    /// The tuned axes' costs (penalties left out).
    pub cost: f64,
    /// Their penalties.
    pub penalty: f64,
    /// The seed gains' cost on the same axes, cases and draws.
    pub seed_cost: f64,
    /// Their penalties.
    pub seed_penalty: f64,
    /// Each tuned axis.
    pub axes: BTreeMap<Axis, AxisRecord>,
    /// The joint gains are stable (continuous and sampled).
    pub stable: bool,
    /// The gain file, as `optimize` writes it.
    pub gain_file: String,
}

/// One tuned axis of a [`TuneRecord`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisRecord {
    /// Tuned cost.
    pub cost: f64,
    /// Tuned penalty.
    pub penalty: f64,
    /// Ms, worst over the tuning draws (null where the loop has none: a
    /// NaN would not survive JSON).
    pub ms: Option<f64>,
    /// The seed gains' cost.
    pub seed_cost: f64,
    /// The seed gains' penalty.
    pub seed_penalty: f64,
}

/// What a shard reports as it flies.
pub trait ShardProgress: Sync {
    /// Item `k` starts; `label` says what it is.
    fn started(&self, k: u64, label: &str);
    /// Items up to `k` are done.
    fn done(&self, k: u64);
}

/// No progress reporting.
pub struct Quiet;

impl ShardProgress for Quiet {
    fn started(&self, _: u64, _: &str) {}
    fn done(&self, _: u64) {}
}

/// Flies `spec`'s slice of `plan` and writes its shard file to `out`,
/// header first, each item's line as soon as it is flown (a long shard's
/// memory stays flat).
pub fn fly(
    plan: &Plan,
    spec: ShardSpec,
    progress: &dyn ShardProgress,
    out: &mut dyn Write,
) -> io::Result<()> {
    let range = spec.range(plan.items());
    let mut header = ShardHeader {
        schema: SHARD_SCHEMA.into(),
        plan: plan.name.clone(),
        plan_hash: plan.hash.clone(),
        kind: plan.kind,
        items: plan.items(),
        shard: spec.index,
        shards: spec.count,
        first: range.start,
        end: range.end,
        summary: None,
    };
    if header.carries_summary() {
        header.summary = Some(summary(plan));
    }
    out.write_all(line(&header).as_bytes())?;
    match &plan.work {
        Work::Evaluate { .. } => {
            let mut at = range.start;
            while at < range.end {
                let end = (at + EVALUATE_CHUNK).min(range.end);
                for record in evaluate(plan, at..end, progress) {
                    out.write_all(line(&record).as_bytes())?;
                }
                progress.done(end);
                at = end;
            }
        }
        Work::Tune { .. } => {
            for k in range {
                let record = tune(plan, k, progress).map_err(io::Error::other)?;
                out.write_all(line(&record).as_bytes())?;
                progress.done(k + 1);
            }
        }
    }
    Ok(())
}

fn line(value: &impl Serialize) -> String {
    serde_json::to_string(value).expect("a shard line serialises") + "\n"
}

fn summary(plan: &Plan) -> PlanSummary {
    let mut s = PlanSummary {
        scenario: plan.scenario.name.clone(),
        variants: plan
            .variants
            .iter()
            .map(|v| VariantRecord {
                name: v.name.clone(),
                vehicle: v.vehicle,
            })
            .collect(),
        candidates: Vec::new(),
        draws: 0,
        cvar: 0.0,
        restarts: 0,
        axes: Vec::new(),
    };
    match &plan.work {
        Work::Evaluate {
            candidates,
            draws,
            cvar,
            ..
        } => {
            s.candidates = candidates.iter().map(|c| c.label.clone()).collect();
            s.draws = draws.len();
            s.cvar = *cvar;
        }
        Work::Tune { request, restarts } => {
            s.restarts = *restarts;
            s.axes = request.axes.clone();
        }
    }
    s
}

/// Scores the evaluate items `range`: each run of items of one (variant,
/// gain set) is one call of [`evaluate_jobs`], its cases and draws filling
/// the lanes.
fn evaluate(plan: &Plan, range: Range<u64>, progress: &dyn ShardProgress) -> Vec<EvaluateRecord> {
    let Work::Evaluate {
        candidates,
        draws,
        weights,
        ..
    } = &plan.work
    else {
        unreachable!("evaluate items belong to an evaluate plan")
    };
    // (k, (variant, gain set), draw) of each item.
    let items: Vec<(u64, (usize, usize), usize)> = range
        .map(|k| match plan.item(k) {
            Item::Evaluate {
                variant,
                candidate,
                draw,
            } => (k, (variant, candidate), draw),
            Item::Tune { .. } => unreachable!("an evaluate plan numbers evaluate items"),
        })
        .collect();
    let mut records = Vec::with_capacity(items.len());
    for run in items.chunk_by(|a, b| a.1 == b.1) {
        let (variant, candidate) = run[0].1;
        progress.started(
            run[0].0,
            &format!(
                "{} on {}",
                candidates[candidate].label, plan.variants[variant].name
            ),
        );
        let scenario = plan.scenario_of(variant);
        let cases = scenario.cases.len();
        let jobs: Vec<Job> = run
            .iter()
            .flat_map(|&(_, _, draw)| {
                (0..cases).map(move |case_index| Job {
                    case_index,
                    gains: candidates[candidate].gains,
                    draw: draws[draw],
                })
            })
            .collect();
        let outcomes = evaluate_jobs(&scenario, &jobs, scenario.monte_carlo.seed, weights);
        for (&(k, _, draw), flown) in run.iter().zip(outcomes.chunks(cases)) {
            let case_costs: Vec<f64> = flown.iter().map(|o| o.cost()).collect();
            records.push(EvaluateRecord {
                k,
                variant,
                candidate,
                draw,
                cost: case_costs.iter().sum(),
                diverged: flown
                    .iter()
                    .any(|o| matches!(o.report.status, RolloutStatus::Diverged { .. })),
                case_costs,
            });
        }
    }
    records
}

/// Tunes item `k` as `optimize` would.
fn tune(plan: &Plan, k: u64, progress: &dyn ShardProgress) -> Result<TuneRecord, String> {
    let Item::Tune { variant, restart } = plan.item(k) else {
        unreachable!("tune items belong to a tune plan")
    };
    let request = plan.request(variant, restart).expect("a tune plan");
    progress.started(
        k,
        &format!("{} restart {restart}", plan.variants[variant].name),
    );
    let outcome = tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false)))
        .map_err(|e| format!("item {k} ({}): {e}", plan.variants[variant].name))?;
    // The seed gains are scored beside the paper's only when they differ.
    let seed_scores = outcome
        .seed_scores
        .as_ref()
        .unwrap_or(&outcome.paper_scores);
    let tuned = |scores: &'_ [AxisScore], a: Axis| -> AxisScore {
        scores
            .iter()
            .find(|s| s.axis == a)
            .expect("every tuned axis is scored")
            .clone()
    };
    let mut axes = BTreeMap::new();
    for &a in &request.axes {
        let (t, s) = (tuned(&outcome.scores, a), tuned(seed_scores, a));
        axes.insert(
            a,
            AxisRecord {
                cost: t.cost,
                penalty: t.penalty,
                ms: Some(t.ms).filter(|m| m.is_finite()),
                seed_cost: s.cost,
                seed_penalty: s.penalty,
            },
        );
    }
    let sum = |f: fn(&AxisRecord) -> f64| axes.values().map(f).sum::<f64>();
    Ok(TuneRecord {
        k,
        variant,
        restart,
        seed: request.plan.seed,
        objective: sum(|a| a.cost + a.penalty),
        cost: sum(|a| a.cost),
        penalty: sum(|a| a.penalty),
        seed_cost: sum(|a| a.seed_cost),
        seed_penalty: sum(|a| a.seed_penalty),
        stable: outcome.assessment.is_stable(),
        gain_file: outcome.gain_file(&request).to_text(),
        axes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shards_of_a_cut_partition_the_items_evenly() {
        for items in [0, 1, 5, 24, 1000, u64::MAX / 3] {
            for count in [1, 2, 3, 7, 13, 100] {
                let ranges: Vec<Range<u64>> = (0..count)
                    .map(|i| ShardSpec::new(i, count).unwrap().range(items))
                    .collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[count as usize - 1].end, items);
                for w in ranges.windows(2) {
                    assert_eq!(w[0].end, w[1].start, "{items} items in {count}");
                }
                let sizes: Vec<u64> = ranges.iter().map(|r| r.end - r.start).collect();
                let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(hi - lo <= 1, "{items} items in {count}: {sizes:?}");
            }
        }
    }

    #[test]
    fn a_shard_is_written_i_of_n() {
        assert_eq!(
            ShardSpec::parse("2/7"),
            Ok(ShardSpec { index: 2, count: 7 })
        );
        for bad in ["7/7", "1", "-1/3", "a/b", "0/0", "1/2/3"] {
            assert!(ShardSpec::parse(bad).unwrap_err().contains("I/N"), "{bad}");
        }
    }

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn the_engine_environment_names_the_shard() {
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(ShardSpec::from_env(env(&slurm), None), ShardSpec::new(2, 4));
        // --array=10-40:10 is ids 10, 20, 30, 40, and its task 30 is shard 2 of 4.
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "30"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_STEP", "10"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(
            ShardSpec::from_env(env(&stepped), None),
            ShardSpec::new(2, 4)
        );
        let mut off = stepped;
        off[0].1 = "25";
        let e = ShardSpec::from_env(env(&off), None).unwrap_err();
        assert!(
            e.contains("not SLURM_ARRAY_TASK_MIN 10 plus a whole number"),
            "{e}"
        );
        let k8s = [("JOB_COMPLETION_INDEX", "5")];
        let e = ShardSpec::from_env(env(&k8s), None).unwrap_err();
        assert!(e.contains("Kubernetes") && e.contains("--shards"), "{e}");
        assert_eq!(
            ShardSpec::from_env(env(&k8s), Some(8)),
            ShardSpec::new(5, 8)
        );
        let k8s_env = [("JOB_COMPLETION_INDEX", "5"), ("QUADTUNE_SHARDS", "6")];
        assert_eq!(
            ShardSpec::from_env(env(&k8s_env), None),
            ShardSpec::new(5, 6)
        );
        let aws = [
            ("AWS_BATCH_JOB_ARRAY_INDEX", "0"),
            ("AWS_BATCH_JOB_ARRAY_SIZE", "10"),
        ];
        assert_eq!(ShardSpec::from_env(env(&aws), None), ShardSpec::new(0, 10));
        let e = ShardSpec::from_env(env(&[]), None).unwrap_err();
        assert!(e.contains("--shard I/N"), "{e}");
        let e = ShardSpec::from_env(env(&k8s), Some(5)).unwrap_err();
        assert!(e.contains("not below the shard count 5"), "{e}");
        let e = ShardSpec::from_env(env(&[("SLURM_ARRAY_TASK_ID", "x")]), None).unwrap_err();
        assert!(e.contains("SLURM_ARRAY_TASK_ID=\"x\""), "{e}");
    }
}
