//! `pso+nm`, the default search, with its heuristic: many small particle
//! swarms (their count from the budget, [`swarm_settings`]), each polished
//! by Nelder-Mead. On a suite with draws the swarms fly one draw and
//! Nelder-Mead all of them ([`SwarmThenNelderMead::tune`]).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Draw, LoopGains};

use super::{
    AxisTuning, Method, Progress, SearchSettings, append, draws, name_first_stage, tune_axes,
};
use crate::error::{Error, Result};
use crate::objective::AxisObjective;
use crate::request::TuningRequest;
use crate::suite::Suite;

/// The search settings of `method` with `seed` for an axis with `budget` rollouts of
/// `per` rollouts a candidate: many small swarms, each with some 40
/// iterations, each polished by Nelder-Mead: on this rugged cost, more
/// reliable than one large swarm (measured on pitch: 6 seeds within 0.7 % of
/// the best known at 8000 rollouts, where 4 swarms of 20 were 2-28 %). The
/// swarms are counted on `share` of the budget (the default swarm share
/// where `None`).
pub fn swarm_settings(
    method: Method,
    seed: u64,
    budget: usize,
    per: usize,
    share: Option<f64>,
) -> SearchSettings {
    let mut s = SearchSettings::new(method, seed, budget);
    let candidates = budget / per.max(1);
    let swarm_candidates = (candidates as f64 * share.unwrap_or(s.swarm_share)) as usize;
    s.swarms = (swarm_candidates / (s.particles * 40)).clamp(1, 12);
    s.nm_starts = s.swarms;
    s
}

/// Share of an axis's budget the coarse swarms fly, by default.
pub const COARSE_SHARE: f64 = 0.3;

/// `pso+nm` on a suite with draws: the swarms fly the first draw alone (the
/// nominal vehicle where it is one), so that they explore with as many
/// candidates as there are draws for each full one, and hold Ms on every
/// draw's loop; then Nelder-Mead on every draw from their best, which moves
/// it off any knife edge of the one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwarmThenNelderMead {
    seed: u64,
    coarse_share: f64,
}

impl SwarmThenNelderMead {
    /// The search with `seed` and the default coarse share ([`COARSE_SHARE`]).
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            coarse_share: COARSE_SHARE,
        }
    }

    /// The share of an axis's budget the coarse swarms fly, in (0, 1).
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
    /// each: swarms on one draw with every draw's loops, then Nelder-Mead
    /// on every draw from the better of their best and the seed.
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
        // rollouts, and a swarm that held Ms on the nominal loop alone would
        // hand Nelder-Mead a start outside the limit on the others.
        let coarse = Suite {
            draws: vec![suite.draws[one]],
            ..suite.clone()
        };
        let coarse_budget = (budget as f64 * self.coarse_share) as usize;
        let objectives: Vec<AxisObjective> = request
            .axes
            .iter()
            .map(|&a| request.objective(a, &request.seed_gains, &coarse))
            .collect();
        let searches: Vec<SearchSettings> = objectives
            .iter()
            .map(|o| {
                swarm_settings(
                    Method::ParticleSwarm,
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
            &format!("pso on draw {one} alone, every draw's loops"),
        );
        if tunings.iter().any(|t| t.interrupted) {
            return Ok(tunings);
        }
        // Nelder-Mead starts from the swarms' best or from the seed, whichever
        // is better on every draw: the one vehicle can hide what the others need
        // (the paper suite's altitude loop needs integral action only where the
        // mass or thrust is off).
        let objectives: Vec<AxisObjective> = tunings
            .iter()
            .map(|t| {
                let mut o = request.objective(t.axis, &request.seed_gains, suite);
                let total = |g: &LoopGains| o.breakdown_of(&o.with_loop(g), 0.0).total();
                let seed = request.seed_gains.axis(t.axis);
                o.space.start = if total(&seed) < total(&t.gains) {
                    seed
                } else {
                    t.gains
                };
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
        for (t, p) in tunings.iter_mut().zip(fine) {
            let stage = format!(
                "nm on all {} from {:.4}",
                draws(suite.draws.len()),
                p.seed_objective
            );
            append(t, stage, p);
        }
        Ok(tunings)
    }
}
