//! The merge: reads shard files, refuses any set that is not exactly one
//! plan's items once each (a foreign, duplicated or missing shard is named),
//! and aggregates in item order, so that the result is the same bytes
//! however the plan was cut: per variant and gain set the mean, worst and
//! CVaR of an `evaluate` plan's costs; per variant the best restart of a
//! `tune` or `restarts` plan, with its gain file.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use quadtune_sim::{Axis, Vehicle};
use serde::{Deserialize, Serialize};

use crate::plan::Kind;
use crate::shard::{EvaluateRecord, PlanSummary, SHARD_SCHEMA, ShardHeader, TuneRecord};

/// The `schema` of a merged result.
pub const RESULT_SCHEMA: &str = "quadtune.sweep-result/1";

/// A shard file that cannot be merged, or a set of them that does not
/// make one plan.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// One file: unreadable, or not a shard file of this version.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// One file that cannot be read (an I/O failure, not bad input).
    #[error("{}: cannot read: {cause}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        cause: std::io::Error,
    },
    /// The files together: foreign, overlapping or incomplete.
    #[error("{0}")]
    Set(String),
}

/// A shard file, its header read; the merge streams its records, so that
/// it holds one group of items at a time however large the shards.
#[derive(Debug, Clone)]
pub struct ShardFile {
    /// Where it is.
    pub path: PathBuf,
    /// Its header.
    pub header: ShardHeader,
}

impl ShardFile {
    /// Opens a shard file and reads its header.
    pub fn read(path: &Path) -> Result<ShardFile, MergeError> {
        let fail = |reason: String| MergeError::File {
            path: path.to_path_buf(),
            reason,
        };
        let unread = |cause| MergeError::Read {
            path: path.to_path_buf(),
            cause,
        };
        let file = File::open(path).map_err(unread)?;
        let first = BufReader::new(file)
            .lines()
            .next()
            .ok_or_else(|| fail("empty: not a shard file".into()))?
            .map_err(unread)?;
        let schema = serde_json::from_str::<serde_json::Value>(&first)
            .ok()
            .and_then(|v| v.get("schema").and_then(|s| s.as_str()).map(String::from));
        if schema.as_deref() != Some(SHARD_SCHEMA) {
            return Err(fail(format!(
                "line 1: not a shard file: expected schema {SHARD_SCHEMA:?}, got {}",
                schema.map_or("none".into(), |s| format!("{s:?}"))
            )));
        }
        let header: ShardHeader =
            serde_json::from_str(&first).map_err(|e| fail(format!("line 1: header: {e}")))?;
        valid(&header).map_err(|e| fail(format!("line 1: {e}")))?;
        if header.first > header.end || header.end > header.items {
            return Err(fail(format!(
                "line 1: item range {}..{} is not within the plan's {} items",
                header.first, header.end, header.items
            )));
        }
        Ok(ShardFile {
            path: path.to_path_buf(),
            header,
        })
    }

    /// Hands `f` each record after the header, checking that they are the
    /// items of its range, in order, every one.
    fn each<T: Numbered>(
        &self,
        summary: &PlanSummary,
        mut f: impl FnMut(T) -> Result<(), MergeError>,
    ) -> Result<(), MergeError> {
        let (h, path) = (&self.header, &self.path);
        let fail = |reason: String| MergeError::File {
            path: path.clone(),
            reason,
        };
        let file = File::open(path).map_err(|cause| MergeError::Read {
            path: path.clone(),
            cause,
        })?;
        let mut expect = h.first;
        for (i, line) in BufReader::new(file).lines().enumerate().skip(1) {
            let line = line.map_err(|e| fail(format!("line {}: cannot read: {e}", i + 1)))?;
            let r: T =
                serde_json::from_str(&line).map_err(|e| fail(format!("line {}: {e}", i + 1)))?;
            if r.k() != expect || expect >= h.end {
                return Err(fail(format!(
                    "line {}: item {} where {} was due",
                    i + 1,
                    r.k(),
                    match expect < h.end {
                        true => format!("item {expect} of {}..{}", h.first, h.end),
                        false => format!("the end of items {}..{}", h.first, h.end),
                    }
                )));
            }
            if !r.placed(summary) {
                return Err(fail(format!(
                    "item {}: its variant, gain set, draw or restart, or its axes, are not item {}'s",
                    r.k(),
                    r.k()
                )));
            }
            expect += 1;
            f(r)?;
        }
        if expect != h.end {
            return Err(fail(format!(
                "cut short: holds items {}..{expect} of {}..{} (rerun shard {}/{})",
                h.first, h.first, h.end, h.shard, h.shards
            )));
        }
        Ok(())
    }
}

/// What a merge takes from a header, checked: it names files and indexes
/// the records, and a shard may come back from anywhere.
fn valid(h: &ShardHeader) -> Result<(), String> {
    if h.plan_hash.len() != 64 || !h.plan_hash.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "plan_hash: not a SHA-256 in hex: {:?}",
            h.plan_hash
        ));
    }
    let name = |s: &str| !s.is_empty() && s.chars().all(crate::plan::file_name_char);
    if !name(&h.plan) {
        return Err(format!("plan: {:?} is not a file-name stem", h.plan));
    }
    let s = match (&h.summary, h.carries_summary()) {
        (Some(s), true) => s,
        (None, false) => return Ok(()),
        (None, true) => {
            return Err(format!(
                "summary: missing; the shard that holds item 0 carries the plan's (shard {}/{})",
                h.shard, h.shards
            ));
        }
        (Some(_), false) => {
            return Err("summary: only the shard that holds item 0 carries one".into());
        }
    };
    if let Some(v) = s.variants.iter().find(|v| !name(&v.name)) {
        return Err(format!(
            "summary: variant {:?} is not a file-name stem",
            v.name
        ));
    }
    let v = s.variants.len() as u64;
    let items = match h.kind {
        Kind::Evaluate => v
            .saturating_mul(s.candidates.len() as u64)
            .saturating_mul(s.draws as u64),
        Kind::Tune | Kind::Restarts => v.saturating_mul(s.restarts as u64),
    };
    if items != h.items {
        return Err(format!(
            "items: {} is not what its summary numbers ({items})",
            h.items
        ));
    }
    if h.kind != Kind::Evaluate && s.axes.is_empty() {
        return Err("summary: no tuned axes".into());
    }
    Ok(())
}

/// A record of a shard file: item `k`.
trait Numbered: serde::de::DeserializeOwned {
    fn k(&self) -> u64;
    /// Whether it is the item its number says, as `s` numbers them.
    fn placed(&self, s: &PlanSummary) -> bool;
}

impl Numbered for EvaluateRecord {
    fn k(&self) -> u64 {
        self.k
    }

    fn placed(&self, s: &PlanSummary) -> bool {
        let (c, d, k) = (s.candidates.len() as u64, s.draws as u64, self.k);
        (self.variant as u64, self.candidate as u64, self.draw as u64)
            == (k / (c * d), k / d % c, k % d)
    }
}

impl Numbered for TuneRecord {
    fn k(&self) -> u64 {
        self.k
    }

    fn placed(&self, s: &PlanSummary) -> bool {
        let (n, k) = (s.restarts as u64, self.k);
        (self.variant as u64, self.restart as u64) == (k / n, k % n)
            && self.axes.len() == s.axes.len()
            && s.axes.iter().all(|a| self.axes.contains_key(a))
    }
}

/// Checks that `shards` are one plan's, disjoint, and cover every item.
pub fn check(shards: &[ShardFile]) -> Result<(), MergeError> {
    let Some(first) = shards.first() else {
        return Err(MergeError::Set("no shard files to merge".into()));
    };
    let h = &first.header;
    for s in &shards[1..] {
        let o = &s.header;
        if o.plan_hash != h.plan_hash || o.items != h.items || o.kind != h.kind {
            return Err(MergeError::Set(format!(
                "{}: foreign shard: plan {:?} with hash {} ({} items), but {} is plan {:?} with hash {} ({} items)",
                s.path.display(),
                o.plan,
                o.plan_hash,
                o.items,
                first.path.display(),
                h.plan,
                h.plan_hash,
                h.items
            )));
        }
    }
    let mut order: Vec<&ShardFile> = shards
        .iter()
        .filter(|s| s.header.first < s.header.end)
        .collect();
    order.sort_by_key(|s| (s.header.first, s.header.end));
    let mut covered = 0;
    let mut gaps = Vec::new();
    let mut last: Option<&ShardFile> = None;
    for s in order {
        if s.header.first < covered {
            let prev = last.expect("a shard covered what precedes");
            return Err(MergeError::Set(format!(
                "{} and {} both hold items {}..{}: a shard is given twice, or shards of different cuts overlap",
                prev.path.display(),
                s.path.display(),
                s.header.first,
                covered.min(s.header.end)
            )));
        }
        if s.header.first > covered {
            gaps.push(covered..s.header.first);
        }
        covered = s.header.end;
        last = Some(s);
    }
    if covered < h.items {
        gaps.push(covered..h.items);
    }
    if gaps.is_empty() {
        return Ok(());
    }
    let n = h.shards;
    let same_cut = shards.iter().all(|s| s.header.shards == n);
    let missing: Vec<String> = gaps
        .iter()
        .map(|g| {
            let shards_missing = if same_cut {
                let spec = |i| crate::shard::ShardSpec { index: i, count: n };
                let ids: Vec<String> = (0..n)
                    .filter(|&i| {
                        let r = spec(i).range(h.items);
                        r.start < r.end && r.start >= g.start && r.end <= g.end
                    })
                    .map(|i| format!("{i}/{n}"))
                    .collect();
                format!(" (shard {})", ids.join(", "))
            } else {
                String::new()
            };
            format!("items {}..{}{shards_missing}", g.start, g.end)
        })
        .collect();
    Err(MergeError::Set(format!(
        "plan {:?} is not complete: no shard holds {}",
        h.plan,
        missing.join("; ")
    )))
}

/// What a merge writes.
#[derive(Debug, Clone)]
pub struct Merged {
    /// The summary, `quadtune.sweep-result/1` JSON.
    pub summary: String,
    /// Kinds tune and restarts: (file name, gain file) per variant.
    pub gain_files: Vec<(String, String)>,
    /// The summary as a Markdown table.
    pub report: String,
}

/// The merged result.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepResult {
    /// `quadtune.sweep-result/1`.
    pub schema: String,
    /// The plan's name.
    pub plan: String,
    /// Its hash.
    pub plan_hash: String,
    /// Its kind.
    pub kind: Kind,
    /// Its scenario's name.
    pub scenario: String,
    /// Items merged.
    pub items: u64,
    /// Kind evaluate: per variant and gain set.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub evaluations: Vec<EvaluationRow>,
    /// Kinds tune and restarts: per variant, its best restart.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tunings: Vec<TuningRow>,
}

/// One gain set on one variant over its draws.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluationRow {
    /// The variant.
    pub variant: String,
    /// The gain set.
    pub gains: String,
    /// Draws scored.
    pub draws: usize,
    /// Mean cost.
    pub mean: f64,
    /// Worst cost.
    pub worst: f64,
    /// The draw of the worst cost.
    pub worst_draw: usize,
    /// Mean of the worst `cvar_level` fraction of draws.
    pub cvar: f64,
    /// The CVaR level.
    pub cvar_level: f64,
    /// Draws on which some case diverged.
    pub diverged: usize,
}

/// One variant's best tuning.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TuningRow {
    /// The variant.
    pub variant: String,
    /// Its vehicle.
    pub vehicle: Vehicle,
    /// Its gain file's name.
    pub gain_file: String,
    /// The best restart, and its search seed.
    pub restart: usize,
    /// Its seed.
    pub seed: u64,
    /// Restarts flown.
    pub restarts: usize,
    /// Tuned cost over the tuned axes (penalties beside it).
    pub cost: f64,
    /// Tuned penalties.
    pub penalty: f64,
    /// The seed gains' cost on the same axes, cases and draws.
    pub seed_cost: f64,
    /// The seed gains' penalties.
    pub seed_penalty: f64,
    /// `cost / seed_cost`.
    pub ratio: f64,
    /// Per tuned axis: tuned cost / seed cost.
    pub axis_ratios: BTreeMap<Axis, f64>,
    /// Worst Ms over the tuned axes that have one.
    pub ms: f64,
    /// The joint gains are stable.
    pub stable: bool,
}

/// Checks `shards` ([`check`]) and aggregates them.
pub fn merge(mut shards: Vec<ShardFile>) -> Result<Merged, MergeError> {
    check(&shards)?;
    shards.sort_by_key(|s| s.header.first);
    let h = shards[0].header.clone();
    // Complete and disjoint, the shards hold item 0 (or shard 0 of a plan
    // without items), whose header is the one with the summary.
    let plan = shards
        .iter()
        .find_map(|s| s.header.summary.clone())
        .ok_or_else(|| {
            MergeError::Set(format!(
                "plan {:?}: no shard carries its summary (shard 0/{} of a plan without items)",
                h.plan, h.shards
            ))
        })?;
    let mut result = SweepResult {
        schema: RESULT_SCHEMA.into(),
        plan: h.plan.clone(),
        plan_hash: h.plan_hash.clone(),
        kind: h.kind,
        scenario: plan.scenario.clone(),
        items: h.items,
        evaluations: Vec::new(),
        tunings: Vec::new(),
    };
    let mut gain_files = Vec::new();
    match h.kind {
        Kind::Evaluate => {
            // One (variant, gain set)'s draws at a time.
            let mut group: Vec<EvaluateRecord> = Vec::new();
            for s in &shards {
                s.each(&plan, |r: EvaluateRecord| {
                    let same =
                        |g: &EvaluateRecord| (g.variant, g.candidate) == (r.variant, r.candidate);
                    if group.first().is_some_and(|g| !same(g)) {
                        result.evaluations.extend(evaluation_row(&group, &plan));
                        group.clear();
                    }
                    group.push(r);
                    Ok(())
                })?;
            }
            result.evaluations.extend(evaluation_row(&group, &plan));
        }
        Kind::Tune | Kind::Restarts => {
            // One variant's best restart so far, and the restarts seen.
            let mut best: Option<(TuneRecord, usize)> = None;
            let mut rows = Vec::new();
            for s in &shards {
                s.each(&plan, |r: TuneRecord| {
                    best = match best.take() {
                        // The lowest objective; the first restart of equals.
                        Some((b, n)) if b.variant == r.variant => {
                            Some((if r.objective < b.objective { r } else { b }, n + 1))
                        }
                        done => {
                            if let Some((b, n)) = done {
                                rows.push(tuning_row(b, n, &h, &plan));
                            }
                            Some((r, 1))
                        }
                    };
                    Ok(())
                })?;
            }
            if let Some((b, n)) = best {
                rows.push(tuning_row(b, n, &h, &plan));
            }
            for (row, file) in rows {
                result.tunings.push(row);
                gain_files.push(file);
            }
        }
    }
    let summary = serde_json::to_string_pretty(&result).expect("a sweep result serialises") + "\n";
    Ok(Merged {
        report: report(&result),
        summary,
        gain_files,
    })
}

/// The summary row of one (variant, gain set)'s draws, if any.
fn evaluation_row(group: &[EvaluateRecord], s: &PlanSummary) -> Option<EvaluationRow> {
    let r0 = group.first()?;
    let costs: Vec<f64> = group.iter().map(|r| r.cost).collect();
    // The first of equal worst draws.
    let worst = group
        .iter()
        .reduce(|a, b| if b.cost > a.cost { b } else { a })?;
    Some(EvaluationRow {
        variant: s.variants[r0.variant].name.clone(),
        gains: s.candidates[r0.candidate].clone(),
        draws: group.len(),
        mean: costs.iter().sum::<f64>() / costs.len() as f64,
        worst: worst.cost,
        worst_draw: worst.draw,
        cvar: cvar(&costs, s.cvar),
        cvar_level: s.cvar,
        diverged: group.iter().filter(|r| r.diverged).count(),
    })
}

/// The summary row of a variant's best of `restarts` tunings, and its gain
/// file (name, text).
fn tuning_row(
    best: TuneRecord,
    restarts: usize,
    h: &ShardHeader,
    s: &PlanSummary,
) -> (TuningRow, (String, String)) {
    let variant = &s.variants[best.variant];
    let name = match s.variants.len() == 1 && variant.name == "nominal" {
        true => format!("{}-gains.json", h.plan),
        false => format!("{}-gains.json", variant.name),
    };
    let row = TuningRow {
        variant: variant.name.clone(),
        vehicle: variant.vehicle,
        gain_file: name.clone(),
        restart: best.restart,
        seed: best.seed,
        restarts,
        cost: best.cost,
        penalty: best.penalty,
        seed_cost: best.seed_cost,
        seed_penalty: best.seed_penalty,
        ratio: best.cost / best.seed_cost,
        axis_ratios: best
            .axes
            .iter()
            .map(|(a, r)| (*a, r.cost / r.seed_cost))
            .collect(),
        ms: best.axes.values().filter_map(|a| a.ms).fold(0.0, f64::max),
        stable: best.stable,
    };
    (row, (name, best.gain_file))
}

/// The mean of the worst `level` fraction of `costs` (at least one).
pub fn cvar(costs: &[f64], level: f64) -> f64 {
    let mut sorted = costs.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let n = ((level * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len().max(1));
    sorted[..n].iter().sum::<f64>() / n as f64
}

/// The result as Markdown.
fn report(r: &SweepResult) -> String {
    let mut s = format!(
        "# Sweep `{}`: {} on scenario `{}`\n\n{} items, plan hash `{}`. Written by `quadtune merge`; the same bytes however the plan was sharded.\n\n",
        r.plan,
        r.kind.name(),
        r.scenario,
        r.items,
        r.plan_hash.get(..16).unwrap_or(&r.plan_hash)
    );
    if !r.evaluations.is_empty() {
        let level = r.evaluations[0].cvar_level;
        let _ = writeln!(
            s,
            "| variant | gains | draws | mean cost | CVaR {level} | worst | worst draw | diverged |\n|---|---|---:|---:|---:|---:|---:|---:|"
        );
        for e in &r.evaluations {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.4} | {:.4} | {:.4} | {} | {} |",
                e.variant, e.gains, e.draws, e.mean, e.cvar, e.worst, e.worst_draw, e.diverged
            );
        }
    }
    if !r.tunings.is_empty() {
        let axes: Vec<Axis> = r.tunings[0].axis_ratios.keys().copied().collect();
        let beat = r.tunings.iter().filter(|t| t.cost < t.seed_cost).count();
        let _ = writeln!(
            s,
            "Cost: the tuning objective's cost over the tuned axes (penalties beside it, never folded in); seed: the scenario's seed gains on the same cases and draws. {beat} of {} variants beat their seed.\n",
            r.tunings.len()
        );
        let axis_heads: String = axes.iter().map(|a| format!(" {a} |")).collect();
        let axis_rule: String = axes.iter().map(|_| "---:|").collect();
        let _ = writeln!(
            s,
            "| variant | m kg | Ix | Iy | Iz | l m | tau_m s | Omega_max | seed cost | tuned cost | ratio |{axis_heads} penalty | seed penalty | Ms | stable |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|{axis_rule}---:|---:|---:|---|"
        );
        for t in &r.tunings {
            let v = &t.vehicle;
            let ratios: String = axes
                .iter()
                .map(|a| match t.axis_ratios.get(a) {
                    Some(x) => format!(" {x:.3} |"),
                    None => " - |".into(),
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} | {:.3} | {:.4} | {:.4} | {:.4} | {:.3} | {:.3} | {:.0} | {:.4} | {:.4} | {:.3} |{ratios} {:.4} | {:.4} | {:.3} | {} |",
                t.variant,
                v.mass_kg,
                v.ix_kg_m2,
                v.iy_kg_m2,
                v.iz_kg_m2,
                v.arm_length_m,
                v.tau_m_s,
                v.omega_max_rad_s,
                t.seed_cost,
                t.cost,
                t.ratio,
                t.penalty,
                t.seed_penalty,
                t.ms,
                if t.stable { "yes" } else { "NO" }
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cvar_is_the_mean_of_the_worst_fraction() {
        let costs: Vec<f64> = [3.0, 10.0, 1.0, 7.0, 2.0, 9.0, 4.0, 8.0, 6.0, 5.0].to_vec();
        // ceil(0.25 * 10) = 3 worst: 10, 9, 8.
        assert_eq!(cvar(&costs, 0.25), 9.0);
        assert_eq!(cvar(&costs, 1.0), 5.5);
        assert_eq!(cvar(&costs, 1e-9), 10.0);
        assert_eq!(cvar(&[2.5], 0.1), 2.5);
    }
}
