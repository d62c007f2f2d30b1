//! The two-stage searches, `cmaes+nm` (the default) and `pso+nm`, and the
//! settings heuristic they share ([`search_settings`]): a global stage
//! (IPOP-CMA-ES, or many small particle swarms) then Nelder-Mead from its
//! bests. On a suite with draws the global stage flies one draw and
//! Nelder-Mead all of them, starting from the best of the seed, the axis's
//! own global best and every other axis's of the same kind
//! ([`Staged::tune`]).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, Draw, LoopGains};

use super::{
    AxisTuning, Method, Progress, SearchSettings, StageEnd, append, draws, first_least,
    name_first_stage, tune_axes,
};
use crate::error::{Error, Result};
use crate::objective::AxisObjective;
use crate::request::TuningRequest;
use crate::suite::Suite;

/// The search settings of `method` with `seed` for an axis with `budget`
/// rollouts of `per` rollouts a candidate. For the swarms: many small ones,
/// each with some 40 iterations, each polished by Nelder-Mead (on this
/// rugged cost more reliable than one large swarm). The global stage's
/// budget is `share` of the whole (the default where `None`).
pub fn search_settings(
    method: Method,
    seed: u64,
    budget: usize,
    per: usize,
    share: Option<f64>,
) -> SearchSettings {
    let mut s = SearchSettings::new(method, seed, budget);
    if let Some(share) = share {
        s.swarm_share = share;
    }
    let candidates = budget / per.max(1);
    let swarm_candidates = (candidates as f64 * s.swarm_share) as usize;
    s.swarms = (swarm_candidates / (s.particles * 40)).clamp(1, 12);
    s.nm_starts = s.swarms;
    s
}

/// The global stage's bests of each axis that are tried as the start on
/// every draw (its best and the next three).
const ALTERNATIVES: usize = 4;

/// Share of an axis's budget the coarse swarms fly, by default.
pub const COARSE_SHARE: f64 = 0.3;

/// Share of an axis's budget coarse IPOP-CMA-ES flies, by default: its
/// runs stop by their own tests and restart, so it uses a larger share
/// well (on the flight suite's yaw loop, a share of 0.3 left 2 seeds in 5
/// 3-20 % over the best known where 0.5 brought them within 1 %), and its
/// capped candidates make that share cheap.
pub const CMAES_COARSE_SHARE: f64 = 0.5;

/// A global stage then Nelder-Mead, on a suite with draws: the global
/// stage flies the first draw alone (the nominal vehicle where it is one),
/// so that it explores with as many candidates as there are draws for each
/// full one, and holds Ms on every draw's loop; then Nelder-Mead on every
/// draw from the best start it has, which moves it off any knife edge of
/// the one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Staged {
    global: Method,
    seed: u64,
    coarse_share: f64,
}

impl Staged {
    /// The search whose global stage is `global` (`cmaes` or `pso`), with
    /// `seed` and that stage's default coarse share ([`COARSE_SHARE`] for
    /// the swarms, [`CMAES_COARSE_SHARE`] for CMA-ES).
    pub fn new(global: Method, seed: u64) -> Self {
        let coarse_share = match global {
            Method::Cmaes => CMAES_COARSE_SHARE,
            _ => COARSE_SHARE,
        };
        Self {
            global,
            seed,
            coarse_share,
        }
    }

    /// The share of an axis's budget the coarse stage flies, in (0, 1).
    pub fn with_coarse_share(mut self, share: f64) -> Result<Self> {
        if !(share > 0.0 && share < 1.0) {
            let mut p = quadtune_sim::Problems::default();
            p.push("coarse_share", format!("must be in (0, 1), got {share}"));
            return Err(Error::Invalid(p));
        }
        self.coarse_share = share;
        Ok(self)
    }

    /// Tunes each of the request's axes on `suite` with `budget` rollouts
    /// each: the global stage on one draw with every draw's loops, then
    /// Nelder-Mead on every draw from the best of the starts
    /// ([`Self::start`]).
    pub fn tune(
        &self,
        request: &TuningRequest,
        suite: &Suite,
        budget: usize,
        progress: Arc<dyn Progress>,
        stop: Arc<AtomicBool>,
    ) -> Result<Vec<AxisTuning>> {
        let one = suite
            .draws
            .iter()
            .position(|&d| d == Draw::Nominal)
            .unwrap_or(0);
        // One draw's rollouts, but every draw's loops: the margins cost no
        // rollouts, and a global stage that held Ms on the nominal loop alone
        // would hand Nelder-Mead a start outside the limit on the others.
        // The limits are held on the widened draws' loops (the star of the
        // uncertainty box beside the draws) from the start, as the joint
        // pass holds them: a loop fitted to Ms 2 on the draws alone is over
        // it at a corner they leave open, and the joint pass then starts
        // outside its limits with a fifth of the budget to get back.
        let fine = suite.holding_widened();
        let suite = &fine;
        let coarse = Suite {
            draws: vec![suite.draws[one]],
            ..suite.clone()
        };
        let coarse_budget = (budget as f64 * self.coarse_share) as usize;
        let objectives = request.objectives(&coarse);
        let searches: Vec<SearchSettings> = objectives
            .iter()
            .map(|o| {
                search_settings(
                    self.global,
                    self.seed,
                    coarse_budget,
                    o.rollouts_per_candidate(),
                    Some(1.0),
                )
            })
            .collect();
        let mut tunings = tune_axes(objectives, &searches, progress.clone(), stop.clone())?;
        name_first_stage(
            &mut tunings,
            &format!(
                "{} on draw {one} alone, every draw's loops",
                self.global.name()
            ),
        );
        if tunings.iter().any(|t| t.interrupted) {
            return Ok(tunings);
        }
        let found: Vec<(Axis, Vec<LoopGains>)> = tunings
            .iter()
            .map(|t| {
                let mut g = vec![t.gains];
                g.extend(t.alternatives.iter().copied());
                (t.axis, g)
            })
            .collect();
        let mut notes = Vec::with_capacity(tunings.len());
        let objectives: Vec<AxisObjective> = tunings
            .iter()
            .map(|t| {
                let mut o = request.objective(t.axis, &request.seed_gains, suite);
                let (start, note) =
                    Self::start(&o, t.axis, request.seed_gains.axis(t.axis), &found);
                o.space.start = start;
                notes.push(note);
                o
            })
            .collect();
        let searches: Vec<SearchSettings> = tunings
            .iter()
            .map(|t| {
                SearchSettings::new(
                    Method::NelderMead,
                    self.seed,
                    budget.saturating_sub(t.rollouts),
                )
            })
            .collect();
        let fine = tune_axes(objectives, &searches, progress, stop)?;
        for ((t, p), note) in tunings.iter_mut().zip(fine).zip(notes) {
            t.termination.extend(note.map(StageEnd::Note));
            let stage = format!(
                "nm on all {} from {:.4}",
                draws(suite.draws.len()),
                p.seed_objective
            );
            append(t, stage, p);
        }
        Ok(tunings)
    }

    /// Where Nelder-Mead on every draw starts for `axis`: the best on `o`
    /// (every draw) of the seed gains, the global stage's bests of the axis
    /// (its best and each run's), and those of the other axes of its kind
    /// in `found`, mapped into its box. The one draw ranks them otherwise
    /// than all of them do: the nominal vehicle can hide what the others
    /// need (the paper suite's altitude loop needs integral action only
    /// where the mass or thrust is off), and a basin that is second on it
    /// can be first on every draw. Axes whose plants are alike (a
    /// symmetric frame's roll and pitch) share their basins, so the better
    /// of two searches is a start for both. Returns a note naming the
    /// winner when it is not the axis's own best.
    fn start(
        o: &AxisObjective,
        axis: Axis,
        seed: LoopGains,
        found: &[(Axis, Vec<LoopGains>)],
    ) -> (LoopGains, Option<String>) {
        let mut candidates: Vec<(LoopGains, String)> = Vec::new();
        for (other, gains) in found {
            if *other != axis && !other.same_kind(axis) {
                continue;
            }
            for (k, g) in gains.iter().take(ALTERNATIVES).enumerate() {
                let g = if *other == axis {
                    *g
                } else {
                    o.space.gains(&o.space.coordinates(g)).0
                };
                let name = match (k, *other == axis) {
                    (0, true) => String::new(),
                    (_, true) => format!("its global run {}", k + 1),
                    (0, false) => format!("{other}'s global best"),
                    (_, false) => format!("{other}'s global run {}", k + 1),
                };
                candidates.push((g, name));
            }
        }
        candidates.push((seed, "the seed gains".into()));
        let points: Vec<Vec<f64>> = candidates
            .iter()
            .map(|(g, _)| o.space.coordinates(g))
            .collect();
        let totals = o.evaluate_batch(&points.iter().collect::<Vec<_>>());
        // The first of the least: the axis's own best before the others.
        let (i, best) = first_least(totals.iter().copied().enumerate());
        let note = (!candidates[i].1.is_empty()).then(|| {
            format!(
                "nm started from {} ({best:.4} on every draw)",
                candidates[i].1
            )
        });
        (o.space.gains(&points[i]).0, note)
    }
}
