//! What the tuner minimises for one axis (spec 4d): the 4b step cost of the
//! cases that step it plus the 4c regulation cost of the cases that push it,
//! over draws common to every candidate (the suite's Monte Carlo draws, or
//! the tuning neighbourhood of a suite without them), each aggregated by
//! mean, worst case or CVaR, plus the optional extra terms (time in
//! saturation, an overshoot limit) and the robustness limits (Ms and phase
//! margin worst over the draws' own loops, closed-loop stability) as
//! penalties. It implements argmin's `CostFunction` with a parallel
//! `bulk_cost`, and [`AxisObjective::evaluate_capped`], which stops a
//! candidate's rollouts once they are known to cost more than its cap; every
//! rollout of a batch runs on rayon's pool, and the result never depends on
//! the number of threads, and is always finite.

use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use argmin::core::{CostFunction, Error as ArgminError};
use quadtune_sim::{Axis, ControlGains, Draw, LoopGains, RolloutStatus, Scenario, Structure};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::analysis::assess::LoopModel;
use crate::analysis::noise::loop_noise_pct;
use crate::evaluate::{
    AxisOutcome, CaseOutcome, GiveUp, Job, Response, evaluate_jobs, evaluate_jobs_cut,
    evaluate_jobs_until,
};
use crate::metrics::cost::CostWeights;

/// How the costs of an axis's rollouts (cases x draws) combine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Aggregate {
    /// The mean (spec 4b's default).
    Mean,
    /// The largest.
    Worst,
    /// Conditional value at risk: the mean of the worst (1 - level) fraction.
    Cvar(f64),
    /// The mean plus the largest: every draw counts, and one over a knife
    /// edge costs as much as all of them (the final pass's choice).
    MeanPlusWorst,
}

impl Aggregate {
    /// Combines `costs` (non-empty).
    pub fn apply(&self, costs: &[f64]) -> f64 {
        match *self {
            Aggregate::Mean => costs.iter().sum::<f64>() / costs.len() as f64,
            Aggregate::Worst => costs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Aggregate::MeanPlusWorst => {
                Aggregate::Mean.apply(costs) + Aggregate::Worst.apply(costs)
            }
            Aggregate::Cvar(level) => {
                let mut v = costs.to_vec();
                v.sort_by(|a, b| b.total_cmp(a));
                let tail = ((1.0 - level) * v.len() as f64).ceil().max(1.0) as usize;
                v[..tail].iter().sum::<f64>() / tail as f64
            }
        }
    }

    /// A floor of [`Self::apply`] on `n` non-negative costs of which
    /// `known` are floors of some (at most 64) and the others are unknown.
    pub fn floor(&self, known: &[f64], n: usize) -> f64 {
        let n = n.max(known.len()).max(1);
        let sum: f64 = known.iter().sum();
        let worst = known.iter().copied().fold(0.0, f64::max);
        match *self {
            Aggregate::Mean => sum / n as f64,
            Aggregate::Worst => worst,
            Aggregate::MeanPlusWorst => sum / n as f64 + worst,
            Aggregate::Cvar(level) => {
                let tail = ((1.0 - level) * n as f64).ceil().max(1.0) as usize;
                let mut top = [0.0f64; 64];
                let k = known.len().min(64);
                top[..k].copy_from_slice(&known[..k]);
                top[..k].sort_by(|a, b| b.total_cmp(a));
                top[..k.min(tail)].iter().sum::<f64>() / tail as f64
            }
        }
    }
}

impl FromStr for Aggregate {
    type Err = String;

    /// `mean`, `worst`, or `cvar:LEVEL` with LEVEL in [0, 1).
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mean" => Ok(Aggregate::Mean),
            "worst" => Ok(Aggregate::Worst),
            "mean+worst" => Ok(Aggregate::MeanPlusWorst),
            _ => match s.strip_prefix("cvar:").map(str::parse::<f64>) {
                Some(Ok(level)) if (0.0..1.0).contains(&level) => Ok(Aggregate::Cvar(level)),
                _ => Err(format!(
                    "expected mean, worst, mean+worst or cvar:LEVEL with LEVEL in [0, 1), got {s:?}"
                )),
            },
        }
    }
}

impl std::fmt::Display for Aggregate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Aggregate::Mean => f.write_str("mean"),
            Aggregate::Worst => f.write_str("worst"),
            Aggregate::MeanPlusWorst => f.write_str("mean+worst"),
            Aggregate::Cvar(level) => write!(f, "cvar:{level}"),
        }
    }
}

impl schemars::JsonSchema for Aggregate {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Aggregate".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "How an axis's rollouts combine: mean, worst, mean+worst, or cvar:LEVEL with LEVEL in [0, 1).",
            "type": "string",
            "pattern": "^(mean|worst|mean\\+worst|cvar:(0|0?\\.[0-9]+)([eE]-?[0-9]+)?)$"
        })
    }
}

impl Serialize for Aggregate {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Aggregate {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The tuning objective's settings: a scenario's `tuning` block, overridable
/// by flags. Every field is optional in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TuningSettings {
    /// Weights of the step cost (spec 4b defaults).
    pub weights: CostWeights,
    /// Cost per second the mixer spends clamped (default 0).
    pub saturation_weight_per_s: f64,
    /// Overshoot limit [%]: beyond it, 100 (OS/limit - 1) is added (default none).
    pub max_overshoot_pct: Option<f64>,
    /// How an axis's rollouts combine (default mean).
    pub aggregate: Aggregate,
    /// Robustness limit on Ms (default 2.0; null switches it off).
    pub max_ms: Option<f64>,
    /// Robustness limit on the phase margin [deg] (default none).
    pub min_phase_margin_deg: Option<f64>,
    /// Limit on the slowest closed-loop mode of each tuned loop, as a time
    /// constant -1/Re [s], worst over the draws' loops (default none): a
    /// loop whose integral action takes longer than this to remove a trim
    /// offset is refused however it scores on the cases' horizon.
    pub max_time_constant_s: Option<f64>,
    /// Limit on each tuned loop's motor noise [% of full scale] (spec 7f):
    /// beyond it, 100 (noise / limit - 1) and the limits' step are added, as
    /// for Ms. Default: on a suite with gyro noise, the baseline gains' own
    /// noise (a tune may not run the motors hotter than the gains it
    /// replaces); elsewhere none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_noise_pct: Option<f64>,
    /// Hold each tuned loop's J_step and J_reg, apart, at or below the
    /// suite's baseline gains' ([`quadtune_sim::Scenario::baseline`]):
    /// beyond, 100 (J / J_baseline - 1) is added for each (default off). A
    /// tune then beats the gains it replaces on tracking and on gusts, not
    /// on their sum.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub beat_baseline: bool,
    /// Limit on the damping ratio -Re/|lambda| of each tuned loop's least
    /// damped closed-loop mode, worst over the draws' loops (default none):
    /// a lightly damped loop rings, and a response that rings parks its
    /// lobes on the 2 % band, where a few percent of model error moves
    /// them across it.
    pub min_damping_ratio: Option<f64>,
    /// Each searched gain ranges this many decades either side of its seed (default 2).
    pub bounds_decades: f64,
    /// Rollouts for a whole `optimize` run (default
    /// [`crate::request::DEFAULT_ROLLOUTS_PER_AXIS`] per tuned axis and draw).
    pub budget: Option<usize>,
    /// The draws a suite without Monte Carlo draws is tuned on (spec 4d:
    /// the nominal vehicle and 7 draws of +/-5 % by default; null: the
    /// nominal vehicle alone). Reports of such a suite stay nominal.
    pub neighbourhood: Option<Neighbourhood>,
}

/// A box of +/- `fraction` on m, Ix, Iy, Iz, the thrust and drag
/// coefficients and tau_m, `draws` draws with the nominal vehicle first.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Neighbourhood {
    /// Relative half-width of the box (default 0.05).
    pub fraction: f64,
    /// Draws, the nominal vehicle included (default 8).
    pub draws: usize,
}

impl Default for Neighbourhood {
    fn default() -> Self {
        Self {
            fraction: 0.05,
            draws: 8,
        }
    }
}

impl FromStr for Neighbourhood {
    type Err = String;

    /// `FRACTION:DRAWS`, e.g. `0.05:8`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("expected FRACTION:DRAWS (e.g. 0.05:8) or off, got {s:?}");
        let (f, d) = s.split_once(':').ok_or_else(bad)?;
        let n = Neighbourhood {
            fraction: f.trim().parse().map_err(|_| bad())?,
            draws: d.trim().parse().map_err(|_| bad())?,
        };
        let mut p = quadtune_sim::Problems::default();
        n.validate("neighbourhood", &mut p);
        match p.is_empty() {
            true => Ok(n),
            false => Err(p.to_string()),
        }
    }
}

impl Neighbourhood {
    /// Most draws a neighbourhood may have.
    pub const MAX_DRAWS: usize = 10_000;

    fn validate(&self, path: &str, p: &mut quadtune_sim::Problems) {
        p.within(&format!("{path}.fraction"), self.fraction, 1e-6, 0.5);
        if !(1..=Self::MAX_DRAWS).contains(&self.draws) {
            p.push(
                format!("{path}.draws"),
                format!(
                    "must be in [1, {}] (the nominal vehicle included), got {}",
                    Self::MAX_DRAWS,
                    self.draws
                ),
            );
        }
    }
}

impl Default for TuningSettings {
    fn default() -> Self {
        Self {
            weights: CostWeights::default(),
            saturation_weight_per_s: 0.0,
            max_overshoot_pct: None,
            aggregate: Aggregate::Mean,
            max_ms: Some(2.0),
            min_phase_margin_deg: None,
            max_time_constant_s: None,
            min_damping_ratio: None,
            max_noise_pct: None,
            beat_baseline: false,
            bounds_decades: 2.0,
            budget: None,
            neighbourhood: Some(Neighbourhood::default()),
        }
    }
}

impl TuningSettings {
    /// The `tuning` block of `scenario` (defaults where absent), validated.
    pub fn of(scenario: &Scenario, origin: &std::path::Path) -> Result<Self, quadtune_sim::Error> {
        let settings: TuningSettings = match &scenario.tuning {
            None => TuningSettings::default(),
            Some(v) => serde_path_to_error::deserialize(v.clone()).map_err(|e| {
                quadtune_sim::Error::Parse {
                    path: origin.to_path_buf(),
                    field: format!("tuning.{}", e.path()),
                    message: e.inner().to_string(),
                    line: 0,
                    column: 0,
                }
            })?,
        };
        let problems = settings.problems();
        quadtune_sim::validated(settings, origin, problems)
    }

    /// Every problem of these settings, with paths below `tuning`.
    pub fn problems(&self) -> quadtune_sim::Problems {
        let mut p = quadtune_sim::Problems::default();
        let w = &self.weights;
        for (name, v) in [
            ("rise", w.rise),
            ("settling", w.settling),
            ("overshoot", w.overshoot),
            ("itae", w.itae),
            ("effort", w.effort),
        ] {
            p.non_negative(&format!("tuning.weights.{name}"), v);
        }
        p.non_negative(
            "tuning.saturation_weight_per_s",
            self.saturation_weight_per_s,
        );
        if let Some(os) = self.max_overshoot_pct {
            p.positive("tuning.max_overshoot_pct", os);
        }
        if let Some(ms) = self.max_ms
            && p.finite("tuning.max_ms", ms)
            && ms <= 1.0
        {
            p.push(
                "tuning.max_ms",
                format!("must be > 1 (|S| >= 1 somewhere for any loop), got {ms}"),
            );
        }
        if let Some(pm) = self.min_phase_margin_deg {
            p.within("tuning.min_phase_margin_deg", pm, 0.0, 90.0);
        }
        if let Some(t) = self.max_time_constant_s {
            p.positive("tuning.max_time_constant_s", t);
        }
        if let Some(z) = self.min_damping_ratio {
            p.within("tuning.min_damping_ratio", z, 0.0, 1.0);
        }
        if let Some(n) = self.max_noise_pct {
            p.positive("tuning.max_noise_pct", n);
        }
        p.within("tuning.bounds_decades", self.bounds_decades, 0.1, 6.0);
        if self.budget == Some(0) {
            p.push("tuning.budget", "must be at least 1 rollout");
        }
        if let Some(n) = &self.neighbourhood {
            n.validate("tuning.neighbourhood", &mut p);
        }
        p
    }
}

/// A searched parameter of one loop: a one-loop PID's, or a cascaded
/// loop's (named as its gain-file fields).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Kp, searched in log10.
    Kp,
    /// Ki, searched in log10.
    Ki,
    /// Kd, searched in log10.
    Kd,
    /// Setpoint weight b in [0, 1].
    B,
    /// Setpoint weight c in [0, 1].
    C,
    /// The cascade's outer P, in log10.
    OuterP,
    /// The cascade's rate P, in log10.
    P,
    /// The cascade's rate I, in log10.
    I,
    /// The cascade's rate D, in log10.
    D,
    /// The cascade's feed-forward, in log10.
    Ff,
}

impl Param {
    /// The one-loop PID's, in search order.
    pub const PID: [Param; 5] = [Param::Kp, Param::Ki, Param::Kd, Param::B, Param::C];

    /// The cascade's, in search order (K, the limits and the derivative
    /// cutoff keep their seed values: K only rescales P, I and D).
    pub const CASCADE: [Param; 5] = [Param::OuterP, Param::P, Param::I, Param::D, Param::Ff];

    /// Every parameter.
    pub const ALL: [Param; 10] = [
        Param::Kp,
        Param::Ki,
        Param::Kd,
        Param::B,
        Param::C,
        Param::OuterP,
        Param::P,
        Param::I,
        Param::D,
        Param::Ff,
    ];

    /// The parameters of `structure`'s loops.
    pub fn of(structure: Structure) -> &'static [Param; 5] {
        match structure {
            Structure::Pid => &Param::PID,
            Structure::Cascade => &Param::CASCADE,
        }
    }

    /// The structure whose loops have this parameter.
    pub fn structure(self) -> Structure {
        match Param::PID.contains(&self) {
            true => Structure::Pid,
            false => Structure::Cascade,
        }
    }

    /// The name of flags and files.
    pub fn name(self) -> &'static str {
        match self {
            Param::Kp => "kp",
            Param::Ki => "ki",
            Param::Kd => "kd",
            Param::B => "b",
            Param::C => "c",
            Param::OuterP => "outer_p",
            Param::P => "p",
            Param::I => "i",
            Param::D => "d",
            Param::Ff => "ff",
        }
    }

    /// Parses a name.
    pub fn from_name(s: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == s)
    }

    /// Searched on a log scale (the gains), else linearly in [0, 1] (b, c).
    pub fn is_log(self) -> bool {
        !matches!(self, Param::B | Param::C)
    }

    /// Its value in `g`, `None` for a parameter of the other structure.
    fn get(self, g: &LoopGains) -> Option<f64> {
        Some(match (self, g) {
            (Param::Kp, LoopGains::Pid(g)) => g.kp,
            (Param::Ki, LoopGains::Pid(g)) => g.ki,
            (Param::Kd, LoopGains::Pid(g)) => g.kd,
            (Param::B, LoopGains::Pid(g)) => g.b,
            (Param::C, LoopGains::Pid(g)) => g.c,
            (Param::OuterP, LoopGains::Cascade(g)) => g.outer_p,
            (Param::P, LoopGains::Cascade(g)) => g.p,
            (Param::I, LoopGains::Cascade(g)) => g.i,
            (Param::D, LoopGains::Cascade(g)) => g.d,
            (Param::Ff, LoopGains::Cascade(g)) => g.ff,
            _ => return None,
        })
    }

    /// Sets it in `g`; a parameter of the other structure changes nothing.
    fn set(self, g: &mut LoopGains, v: f64) {
        let slot = match (self, g) {
            (Param::Kp, LoopGains::Pid(g)) => &mut g.kp,
            (Param::Ki, LoopGains::Pid(g)) => &mut g.ki,
            (Param::Kd, LoopGains::Pid(g)) => &mut g.kd,
            (Param::B, LoopGains::Pid(g)) => &mut g.b,
            (Param::C, LoopGains::Pid(g)) => &mut g.c,
            (Param::OuterP, LoopGains::Cascade(g)) => &mut g.outer_p,
            (Param::P, LoopGains::Cascade(g)) => &mut g.p,
            (Param::I, LoopGains::Cascade(g)) => &mut g.i,
            (Param::D, LoopGains::Cascade(g)) => &mut g.d,
            (Param::Ff, LoopGains::Cascade(g)) => &mut g.ff,
            _ => return,
        };
        *slot = v;
    }

    /// The gain a seed of 0 of this parameter is widened from, relative to
    /// the loop's main gain (Kp, or the rate P): 1e-3 for the PID's, 0.1
    /// for the cascade's rate D and feed-forward, whose useful values reach
    /// the rate P's size (D on the angular acceleration is what offsets the
    /// motors' lag), so that the box reaches them.
    fn zero_floor(self) -> f64 {
        match self {
            Param::D | Param::Ff => 0.1,
            _ => ZERO_SEED_FLOOR,
        }
    }
}

/// The map between search coordinates u in [0, 1]^d and one loop's gains:
/// the gains log-uniform within `bounds_decades` of the seed (gains span
/// decades, and a log map makes "twice as large" the same step everywhere),
/// b and c linear in [0, 1]; fixed parameters are not searched.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchSpace {
    /// The seed gains: the box is centred on them, and the parameters not
    /// searched (N, K, the cascade's limits) come from them.
    pub seed: LoopGains,
    /// Where a search starts (the seed, unless refining an earlier result).
    pub start: LoopGains,
    /// Searched parameters with their (lo, hi) in log10 for gains, linear for weights.
    pub params: Vec<(Param, f64, f64)>,
}

/// Smallest gain a seed of 0 is widened from: log10 needs a positive centre.
const ZERO_SEED_FLOOR: f64 = 1e-3;

impl SearchSpace {
    /// The space around `seed` with `fixed` parameters held at their values
    /// (those of the other structure are ignored).
    pub fn new(seed: impl Into<LoopGains>, fixed: &[(Param, f64)], decades: f64) -> Self {
        let mut seed = seed.into();
        for &(p, v) in fixed {
            p.set(&mut seed, v);
        }
        let main = match seed {
            LoopGains::Pid(g) => g.kp,
            LoopGains::Cascade(g) => g.p,
        }
        .max(ZERO_SEED_FLOOR);
        let params = Param::of(seed.structure())
            .iter()
            .copied()
            .filter(|p| !fixed.iter().any(|(f, _)| f == p))
            .map(|p| match p.is_log() {
                false => (p, 0.0, 1.0),
                true => {
                    let value = p.get(&seed).expect("a parameter of the seed's structure");
                    let centre = value.max(p.zero_floor() * main).log10();
                    (p, centre - decades, centre + decades)
                }
            })
            .collect();
        Self {
            seed,
            start: seed,
            params,
        }
    }

    /// This space with each searched gain of a cascaded loop of `axis` kept
    /// inside PX4's documented range for it ([`px4_range`]), and a gain PX4
    /// has no parameter for (the altitude feed-forward) left at its seed:
    /// the cascade is PX4's form, and a gain outside that range is one
    /// QGroundControl flags and no pilot is handed. A box past a limit
    /// slides inside it, keeping its width where it can.
    pub fn within_px4_ranges(mut self, axis: Axis) -> Self {
        self.params
            .retain(|(p, _, _)| px4_range(axis, *p).is_some());
        for (p, lo, hi) in &mut self.params {
            let (min, max) = px4_range(axis, *p).expect("kept above");
            let width = *hi - *lo;
            // log10 and back can round past a limit: step inside it.
            let (top, bottom) = (max.map(log10_at_most), log10_at_least(min));
            if let Some(top) = top {
                *hi = hi.min(top);
                *lo = lo.min(*hi - width);
            }
            if let Some(bottom) = bottom {
                *lo = lo.max(bottom);
                *hi = hi.max(*lo + width).min(top.unwrap_or(f64::INFINITY));
            }
        }
        self
    }

    /// Number of searched coordinates.
    pub fn dim(&self) -> usize {
        self.params.len()
    }

    /// The gains at `u` (clamped into [0, 1]) and how far outside the box `u` was.
    pub fn gains(&self, u: &[f64]) -> (LoopGains, f64) {
        let mut g = self.seed;
        let mut outside = 0.0;
        for (&(p, lo, hi), &x) in self.params.iter().zip(u) {
            let x = if x.is_nan() { 0.5 } else { x };
            let c = x.clamp(0.0, 1.0);
            outside += (x - c).abs();
            // Clamped again: lo + (hi - lo) can round past hi.
            let v = (lo + c * (hi - lo)).clamp(lo, hi);
            p.set(&mut g, if p.is_log() { 10f64.powf(v) } else { v });
        }
        (g, outside)
    }

    /// The coordinates of `g` (clamped into the box).
    pub fn coordinates(&self, g: &LoopGains) -> Vec<f64> {
        self.params
            .iter()
            .map(|&(p, lo, hi)| {
                let v = p.get(g).unwrap_or(f64::NAN);
                let v = if p.is_log() { v.max(1e-300).log10() } else { v };
                ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
            })
            .collect()
    }
}

/// The range PX4 documents for a cascaded loop's gain (`None` for no
/// maximum), `None` if PX4 has no parameter for it. Roll and pitch share
/// the narrower of their two: PX4 gives them the same defaults, but caps
/// MC_ROLLRATE_P at 0.5 and MC_PITCHRATE_P at 0.6, and MC_ROLLRATE_D at
/// 0.01 and MC_PITCHRATE_D not at all, and a symmetric frame flies the
/// same gains on both. (ArduPilot's ranges are narrower still, e.g.
/// PSC_VELZ_P <= 8 and ATC_RAT_*_I >= 0.01; its export warns of a value
/// outside them.)
pub fn px4_range(axis: Axis, p: Param) -> Option<(f64, Option<f64>)> {
    let axes: &[Axis] = match axis {
        Axis::Roll | Axis::Pitch => &[Axis::Roll, Axis::Pitch],
        _ => std::slice::from_ref(&axis),
    };
    let mut range = (0.0f64, None::<f64>);
    for &a in axes {
        let def = quadtune_px4::gain_param(a, p.name())?;
        range.0 = range.0.max(def.min);
        range.1 = match (range.1, def.max) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        };
    }
    Some(range)
}

/// The largest x with 10^x <= v (v > 0).
fn log10_at_most(v: f64) -> f64 {
    let mut x = v.log10();
    while 10f64.powf(x) > v {
        x = x.next_down();
    }
    x
}

/// The smallest x with 10^x >= v, `None` for v <= 0 (no bound in log10).
fn log10_at_least(v: f64) -> Option<f64> {
    (v > 0.0).then(|| {
        let mut x = v.log10();
        while 10f64.powf(x) < v {
            x = x.next_up();
        }
        x
    })
}

/// Penalty per unit of relative violation of a robustness limit (spec 4b: 100).
const LIMIT_PENALTY: f64 = 100.0;
/// Added on top of any violated limit: more than the paper gains cost on
/// any axis of the shipped suites and the fleet (at most 42.8, robust
/// altitude), so that near them a candidate inside the limits beats one
/// outside, and the slope-100 part still leads a search from outside back
/// in. Not a lexicographic order: a sluggish loop can cost over 100. The
/// overshoot limit's penalty is per step rollout, aggregated over the draws
/// as the cost is (one draw in 8 beyond it adds 12.5 under the mean). A
/// limit is a limit: with a step of 1, the altitude loop stayed 3 % over
/// Ms 1.4, where holding it cost more than 4 in J.
const LIMIT_STEP: f64 = 100.0;
/// Added when the axis's linear closed loop is unstable.
const UNSTABLE_PENALTY: f64 = 1000.0;
/// Per unit of distance outside the search box (Nelder-Mead is unbounded).
const OUTSIDE_PENALTY: f64 = 10.0;

/// The pieces of one candidate's objective.
#[derive(Debug, Clone, PartialEq)]
pub struct Breakdown {
    /// The aggregated step cost J_step (with the extra terms), no penalty.
    pub step_cost: f64,
    /// The aggregated regulation cost J_reg; `None` without regulation cases.
    pub regulation_cost: Option<f64>,
    /// The robustness and box penalties.
    pub penalty: f64,
    /// Ms, the worst over the draws' loops.
    pub ms: f64,
    /// Phase margin [deg], the worst over the draws' loops; `None` if some
    /// loop has no crossover.
    pub phase_margin_deg: Option<f64>,
    /// Motor noise of this loop [% of full scale] ([`loop_noise_pct`]: the other loops at the baseline).
    pub noise_pct: f64,
    /// The linear closed loop of this axis is stable on every draw.
    pub stable: bool,
    /// Every rollout, case-major.
    pub outcomes: Vec<CaseOutcome>,
}

impl Breakdown {
    /// J_step + J_reg: the cost, penalties left out (what comparisons use).
    pub fn cost(&self) -> f64 {
        self.step_cost + self.regulation_cost.unwrap_or(0.0)
    }

    /// What the optimiser sees: the cost plus the penalties.
    pub fn total(&self) -> f64 {
        self.cost() + self.penalty
    }
}

/// One axis's tuning problem.
pub struct AxisObjective {
    /// The scenario flown.
    pub scenario: Arc<Scenario>,
    /// The loop being tuned.
    pub axis: Axis,
    /// The other loops' gains (and this one's seed), of the structure tuned.
    pub base: ControlGains,
    /// Indices of the cases that step this axis or regulate it.
    pub cases: Vec<usize>,
    /// The draws every candidate flies (common random numbers).
    pub draws: Vec<Draw>,
    /// Seed of draws and noise.
    pub draw_seed: u64,
    /// Weights, limits, aggregation.
    pub settings: TuningSettings,
    /// The search box.
    pub space: SearchSpace,
    /// The linear model of each draw's own vehicle: the margins and
    /// stability are the worst over them.
    pub loops: Arc<Vec<LoopModel>>,
    /// Rollouts asked for so far (the budget's count).
    pub rollouts: Arc<AtomicUsize>,
    /// Of those, rollouts cut short or never flown because their candidate
    /// was already known to be worse than its cap.
    pub spared: Arc<AtomicUsize>,
    /// Set, every rollout still flying ends at its next check, its
    /// candidate valued `+inf` (a search's cancel, [`crate::search::tune_axis`]).
    pub stop: Option<Arc<AtomicBool>>,
    /// The motor-noise limit of this axis [%], resolved
    /// ([`TuningSettings::max_noise_pct`]); `None`: noise is not limited.
    pub noise_limit: Option<f64>,
    /// The baseline's (J_step, J_reg) on this axis that each part may not
    /// exceed ([`TuningSettings::beat_baseline`]); `None`: not held.
    pub baseline_parts: Option<(f64, Option<f64>)>,
}

impl AxisObjective {
    /// This objective holding each of J_step and J_reg at or below those of
    /// `baseline` where [`TuningSettings::beat_baseline`] asks for it
    /// (scored on the same cases and draws, without counting against the
    /// budget).
    pub fn holding_baseline(mut self, baseline: &ControlGains) -> Self {
        if self.settings.beat_baseline {
            let b = self.breakdown_of(baseline, 0.0);
            self.baseline_parts = Some((b.step_cost, b.regulation_cost));
        }
        self
    }

    /// Rollouts per candidate.
    pub fn rollouts_per_candidate(&self) -> usize {
        self.cases.len() * self.draws.len()
    }

    /// The full gains of a candidate at coordinates `u`.
    pub fn candidate(&self, u: &[f64]) -> (ControlGains, f64) {
        let (g, outside) = self.space.gains(u);
        (self.with_loop(&g), outside)
    }

    /// The other loops' gains with this axis's loop at `g`, which is of the
    /// base's structure (the search space is built on it).
    pub fn with_loop(&self, g: &LoopGains) -> ControlGains {
        self.base
            .with_axis(self.axis, *g)
            .expect("the search space has the base's structure")
    }

    /// The cost of one rollout's axis outcome with the extra terms.
    fn rollout_cost(&self, outcome: &CaseOutcome, axis: &AxisOutcome) -> f64 {
        let ts = self.scenario.simulation.control_period_s();
        axis.cost
            + self.settings.saturation_weight_per_s * outcome.report.saturated_samples as f64 * ts
    }

    /// The overshoot limit's penalty on one step rollout (0 for a regulation).
    fn overshoot_penalty(&self, axis: &AxisOutcome) -> f64 {
        match (axis.metrics.overshoot_pct, axis.response) {
            (Ok(os), Response::Step) => self.overshoot_limit_penalty(os),
            _ => 0.0,
        }
    }

    /// The overshoot limit's penalty on an overshoot of `os` [%].
    fn overshoot_limit_penalty(&self, os: f64) -> f64 {
        match self.settings.max_overshoot_pct {
            Some(limit) if os > limit => LIMIT_PENALTY * (os / limit - 1.0) + LIMIT_STEP,
            _ => 0.0,
        }
    }

    /// The robustness penalty of `gains` and what it was computed from: Ms
    /// and phase margin worst over the draws' loops, stability on all.
    /// With `full` false and no phase-margin limit, only Ms is computed (the
    /// same number; the phase margin is then `None`): what a search needs.
    fn robustness(&self, gains: &ControlGains, full: bool) -> Robustness {
        let mut ms = f64::NEG_INFINITY;
        let mut phase_margin: Option<f64> = Some(f64::INFINITY);
        let mut stable = true;
        let mut slowest = 0.0f64;
        let mut damping = f64::INFINITY;
        let full = full || self.settings.min_phase_margin_deg.is_some();
        for l in self.loops.iter() {
            let this_ms = if full {
                let m = l.margins(gains, self.axis);
                phase_margin = phase_margin.zip(m.phase_margin_deg).map(|(a, b)| a.min(b));
                m.ms
            } else {
                phase_margin = None;
                l.ms(gains, self.axis)
            };
            ms = if this_ms.is_nan() {
                f64::NAN
            } else {
                ms.max(this_ms)
            };
            let modes = l.axis_modes(gains, self.axis);
            stable &= modes.stable;
            slowest = slowest.max(modes.slowest_time_constant_s);
            damping = damping.min(modes.least_damping_ratio);
        }
        let phase_margin_deg = phase_margin.filter(|p| p.is_finite());
        let mut penalty = 0.0;
        if !stable {
            penalty += UNSTABLE_PENALTY;
        }
        if let Some(max) = self.settings.max_ms {
            // NaN (no answer) counts as violating the limit.
            if ms.is_nan() || ms > max {
                penalty += LIMIT_PENALTY * (ms / max - 1.0).min(1e3) + LIMIT_STEP;
            }
        }
        if let Some(max) = self.settings.max_time_constant_s
            && (slowest.is_nan() || slowest > max)
        {
            penalty += LIMIT_PENALTY * (slowest / max - 1.0).min(1e3) + LIMIT_STEP;
        }
        if let Some(min) = self.settings.min_damping_ratio
            && (damping.is_nan() || damping < min)
        {
            penalty += LIMIT_PENALTY * (1.0 - damping / min).clamp(0.0, 1e3) + LIMIT_STEP;
        }
        if let Some(min) = self.settings.min_phase_margin_deg {
            let pm = phase_margin_deg.unwrap_or(-180.0);
            if pm < min {
                penalty += LIMIT_PENALTY * (1.0 - pm / min).min(1e3) + LIMIT_STEP;
            }
        }
        let noise = loop_noise_pct(&self.scenario, gains, self.axis);
        if let Some(limit) = self.noise_limit
            && (noise.is_nan() || noise > limit)
        {
            // Spec 7f: like Ms's, with the step. Without it, a loop that can
            // beat the baseline's J_reg only by running hotter than the
            // baseline traded one for the other at par (the x500's yaw ran
            // 11 % hotter for 0.7 % of J_reg): the limit is the motors'.
            penalty += LIMIT_PENALTY * (noise / limit - 1.0).min(1e3) + LIMIT_STEP;
        }
        (penalty, ms, phase_margin_deg, noise, stable)
    }

    /// Scores complete gains (e.g. the seed's) in full, without counting
    /// rollouts against the budget.
    pub fn breakdown_of(&self, gains: &ControlGains, outside: f64) -> Breakdown {
        let outcomes = self.fly(&[*gains]);
        let mut b = self.summarise(self.robustness(gains, true), outside, &outcomes);
        b.outcomes = outcomes;
        b
    }

    fn jobs(&self) -> Vec<(usize, Draw)> {
        self.cases
            .iter()
            .flat_map(|&c| self.draws.iter().map(move |&d| (c, d)))
            .collect()
    }

    /// Every rollout of each of `candidates`, candidate-major.
    fn fly(&self, candidates: &[ControlGains]) -> Vec<CaseOutcome> {
        evaluate_jobs(
            &self.scenario,
            &self.jobs_of(candidates),
            self.draw_seed,
            &self.settings.weights,
        )
    }

    /// The jobs of each of `candidates`, candidate-major.
    fn jobs_of<'a>(&self, candidates: impl IntoIterator<Item = &'a ControlGains>) -> Vec<Job> {
        let each = self.jobs();
        candidates
            .into_iter()
            .flat_map(|gains| {
                each.iter().map(|&(case_index, draw)| Job {
                    case_index,
                    gains: *gains,
                    draw,
                })
            })
            .collect()
    }

    /// The objective of a candidate from its robustness and rollouts
    /// (`outcomes` left empty).
    fn summarise(
        &self,
        (robust_penalty, ms, phase_margin_deg, noise_pct, stable): Robustness,
        outside: f64,
        outcomes: &[CaseOutcome],
    ) -> Breakdown {
        let aggregate = |response: Response| {
            let costs: Vec<f64> = outcomes
                .iter()
                .filter_map(|o| {
                    o.measured(self.axis, response)
                        .map(|a| self.rollout_cost(o, a))
                })
                .collect();
            (!costs.is_empty()).then(|| {
                let c = self.settings.aggregate.apply(&costs);
                if c.is_finite() { c } else { 2000.0 }
            })
        };
        let step_cost = aggregate(Response::Step).unwrap_or(0.0);
        let regulation_cost = aggregate(Response::Regulation);
        let mut penalty = robust_penalty + OUTSIDE_PENALTY * outside;
        if let Some((step, regulation)) = self.baseline_parts {
            let over = |part: f64, base: f64| LIMIT_PENALTY * (part / base - 1.0).clamp(0.0, 1e3);
            penalty += over(step_cost, step);
            if let (Some(r), Some(b)) = (regulation_cost, regulation) {
                penalty += over(r, b);
            }
        }
        if self.settings.max_overshoot_pct.is_some() {
            let overshoot: Vec<f64> = outcomes
                .iter()
                .filter_map(|o| o.axis(self.axis).map(|a| self.overshoot_penalty(a)))
                .collect();
            if !overshoot.is_empty() {
                penalty += self.settings.aggregate.apply(&overshoot);
            }
        }
        Breakdown {
            step_cost,
            regulation_cost,
            penalty: if penalty.is_finite() { penalty } else { 1e6 },
            ms,
            phase_margin_deg,
            noise_pct,
            stable,
            outcomes: Vec::new(),
        }
    }

    /// Objective values of many candidates: every rollout of the batch in one
    /// parallel map, then each candidate's margins, all in a fixed order.
    pub fn evaluate_batch(&self, us: &[&Vec<f64>]) -> Vec<f64> {
        let us: Vec<&[f64]> = us.iter().map(|u| u.as_slice()).collect();
        self.evaluate_capped(&us, &vec![f64::INFINITY; us.len()])
    }

    /// Objective values of many candidates, candidate i's reported as
    /// `+inf` where it exceeds `caps[i]` (a search's comparison point, above
    /// which the value changes nothing): exactly the values of
    /// [`Self::evaluate_batch`] otherwise. A candidate whose penalties
    /// alone exceed its cap flies no rollout, and one whose rollouts'
    /// cost floors do stops them there ([`GiveUp`]). The budget counts
    /// every rollout asked for, flown or not, so that a search's course does
    /// not depend on the caps; [`Self::spared`] counts those not flown.
    pub fn evaluate_capped(&self, us: &[&[f64]], caps: &[f64]) -> Vec<f64> {
        assert_eq!(us.len(), caps.len(), "a cap for every candidate");
        let candidates: Vec<(ControlGains, f64)> = us.iter().map(|u| self.candidate(u)).collect();
        let robust: Vec<Robustness> = candidates
            .par_iter()
            .map(|(g, _)| self.robustness(g, false))
            .collect();
        // The penalty a candidate has at least whatever its rollouts do (the
        // overshoot limit's only adds to it; 1e6 stands in for a non-finite one).
        let penalty_floor: Vec<f64> = robust
            .iter()
            .zip(&candidates)
            .map(|(r, (_, outside))| {
                let p = r.0 + OUTSIDE_PENALTY * outside;
                if p.is_finite() { p.min(1e6) } else { 1e6 }
            })
            .collect();
        let flies: Vec<usize> = (0..us.len())
            .filter(|&c| !above(penalty_floor[c], caps[c]))
            .collect();
        let per = self.rollouts_per_candidate();
        let jobs = self.jobs_of(flies.iter().map(|&c| &candidates[c].0));
        let groups: Vec<usize> = flies
            .iter()
            .flat_map(|&c| std::iter::repeat_n(c, per))
            .collect();
        let counts = self.rollouts_by_response();
        let give_up = Caps {
            objective: self,
            caps,
            penalty_floor: &penalty_floor,
            counts,
        };
        let (seed, weights) = (self.draw_seed, &self.settings.weights);
        let uncapped = caps.iter().all(|c| *c == f64::INFINITY);
        let outcomes = match self.stop.as_deref() {
            Some(stop) if uncapped => {
                evaluate_jobs_until(&self.scenario, &jobs, stop, seed, weights)
            }
            None if uncapped => evaluate_jobs(&self.scenario, &jobs, seed, weights),
            stop => evaluate_jobs_cut(
                &self.scenario,
                &jobs,
                &groups,
                &give_up,
                stop,
                seed,
                weights,
            ),
        };
        self.rollouts.fetch_add(us.len() * per, Ordering::Relaxed);
        let cut_short = outcomes
            .iter()
            .filter(|o| matches!(o.report.status, RolloutStatus::CutShort { .. }))
            .count();
        self.spared.fetch_add(
            (us.len() - flies.len()) * per + cut_short,
            Ordering::Relaxed,
        );
        let mut values = vec![f64::INFINITY; us.len()];
        let flown: Vec<(usize, f64)> = flies
            .par_iter()
            .zip(outcomes.par_chunks(per.max(1)))
            .map(|(&c, mine)| {
                if mine
                    .iter()
                    .any(|o| matches!(o.report.status, RolloutStatus::CutShort { .. }))
                {
                    return (c, f64::INFINITY);
                }
                let total = self.summarise(robust[c], candidates[c].1, mine).total();
                (
                    c,
                    if above(total, caps[c]) {
                        f64::INFINITY
                    } else {
                        total
                    },
                )
            })
            .collect();
        for (c, v) in flown {
            values[c] = v;
        }
        values
    }

    /// Rollouts of each candidate that measure this axis's step, and its
    /// regulation.
    fn rollouts_by_response(&self) -> [usize; 2] {
        let mut counts = [0, 0];
        for &c in &self.cases {
            let regulation = self.scenario.cases[c].regulates(self.axis).is_some();
            counts[usize::from(regulation)] += self.draws.len();
        }
        counts
    }
}

/// Whether `value` is above `cap` by more than rounding could account for
/// (floors are summed in another order than the objective).
fn above(value: f64, cap: f64) -> bool {
    value > cap + 1e-9 * cap.abs()
}

/// The robustness penalty and what it was computed from: Ms and phase
/// margin worst over the draws' loops, stability on all.
type Robustness = (f64, f64, Option<f64>, f64, bool);

/// [`GiveUp`] for [`AxisObjective::evaluate_capped`]: candidate `group`'s
/// objective is at least its penalty floor plus each response's aggregate
/// of the floors known, the unknown rollouts taken at 0.
struct Caps<'a> {
    objective: &'a AxisObjective,
    caps: &'a [f64],
    penalty_floor: &'a [f64],
    counts: [usize; 2],
}

impl GiveUp for Caps<'_> {
    fn axis(&self) -> Axis {
        self.objective.axis
    }

    fn per_saturated(&self) -> f64 {
        self.objective.settings.saturation_weight_per_s
            * self.objective.scenario.simulation.control_period_s()
    }

    fn overshoot_penalty(&self, overshoot_pct: f64) -> f64 {
        self.objective.overshoot_limit_penalty(overshoot_pct)
    }

    fn hopeless(&self, group: usize, response: Response, floors: &[f64]) -> bool {
        let n = self.counts[usize::from(response == Response::Regulation)];
        let floor = self.objective.settings.aggregate.floor(floors, n);
        above(self.penalty_floor[group] + floor, self.caps[group])
    }
}

impl CostFunction for AxisObjective {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, ArgminError> {
        Ok(self.evaluate_batch(&[u])[0])
    }

    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<f64>, ArgminError>
    where
        P: std::borrow::Borrow<Vec<f64>> + argmin::core::SyncAlias,
    {
        let us: Vec<&Vec<f64>> = params.iter().map(|p| p.borrow()).collect();
        Ok(self.evaluate_batch(&us))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregates_of_a_known_set() {
        let c = [1.0, 5.0, 2.0, 4.0];
        assert_eq!(Aggregate::Mean.apply(&c), 3.0);
        assert_eq!(Aggregate::Worst.apply(&c), 5.0);
        assert_eq!(Aggregate::Cvar(0.5).apply(&c), 4.5);
        assert_eq!(Aggregate::Cvar(0.0).apply(&c), 3.0);
        assert_eq!(Aggregate::MeanPlusWorst.apply(&c), 8.0);
        assert_eq!(
            "mean+worst".parse::<Aggregate>(),
            Ok(Aggregate::MeanPlusWorst)
        );
        assert_eq!("cvar:0.9".parse::<Aggregate>(), Ok(Aggregate::Cvar(0.9)));
        assert!("cvar:1.5".parse::<Aggregate>().is_err());
    }

    /// Every gain a cascade search can reach is inside PX4's documented
    /// range, the box's corners included, and the altitude feed-forward
    /// (no PX4 parameter) is not searched.
    #[test]
    fn a_cascade_search_stays_inside_px4s_ranges() {
        let s = quadtune_sim::flight_scenario();
        let seed = quadtune_sim::CascadeGains::mapped_pid(&s.gains, &s.vehicle);
        for axis in Axis::ALL {
            let space = SearchSpace::new(*seed.axis(axis), &[], 2.0).within_px4_ranges(axis);
            let searched: Vec<Param> = space.params.iter().map(|p| p.0).collect();
            let want: &[Param] = match axis {
                Axis::Altitude => &Param::CASCADE[..4],
                _ => &Param::CASCADE,
            };
            assert_eq!(searched, want, "{axis}");
            for corner in [0.0, 1.0] {
                let (LoopGains::Cascade(g), _) = space.gains(&vec![corner; space.dim()]) else {
                    panic!("a cascade space gives cascades")
                };
                for (name, v) in [
                    ("outer_p", g.outer_p),
                    ("p", g.p),
                    ("i", g.i),
                    ("d", g.d),
                    ("ff", g.ff),
                ] {
                    let Some(def) = quadtune_px4::gain_param(axis, name) else {
                        assert_eq!(v, 0.0, "{axis} {name}");
                        continue;
                    };
                    assert!(
                        v >= def.min && def.max.is_none_or(|m| v <= m),
                        "{axis} {name} = {v} outside {} [{}, {:?}]",
                        def.name,
                        def.min,
                        def.max
                    );
                    // Roll's and pitch's, both: the same box for a symmetric frame.
                    if axis == Axis::Pitch {
                        let roll = quadtune_px4::gain_param(Axis::Roll, name).unwrap();
                        assert!(roll.max.is_none_or(|m| v <= m), "pitch {name} = {v}");
                    }
                }
            }
        }
    }

    #[test]
    fn search_space_round_trips_and_clamps() {
        let seed = quadtune_sim::PidGains::new(1.0, 0.01, 1.2);
        let space = SearchSpace::new(seed, &[(Param::B, 1.0)], 2.0);
        assert_eq!(space.dim(), 4);
        let u = space.coordinates(&LoopGains::Pid(seed));
        let (g, outside) = space.gains(&u);
        let LoopGains::Pid(g) = g else {
            panic!("a PID space gives PIDs")
        };
        assert!(
            (g.kp - 1.0).abs() < 1e-12 && (g.ki - 0.01).abs() < 1e-14 && (g.kd - 1.2).abs() < 1e-12
        );
        assert_eq!((g.b, g.c, outside), (1.0, 1.0, 0.0));
        let (LoopGains::Pid(g), outside) = space.gains(&[1.5, 0.5, 0.5, -0.25]) else {
            panic!("a PID space gives PIDs")
        };
        assert!((g.kp - 100.0).abs() < 1e-9 && g.c == 0.0 && (outside - 0.75).abs() < 1e-12);
    }
}
