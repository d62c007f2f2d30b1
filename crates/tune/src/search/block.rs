//! The joint pass: block-coordinate descent over the loops (Gauss-Seidel).
//! The loops are not independent (a tilt costs thrust, all four share the
//! rotors), so after each loop is tuned alone, Nelder-Mead polishes one
//! block at a time with the others at their latest gains. On a suite with
//! draws it flies the widened draws ([`Suite::widened`]) and minimises the
//! mean plus the worst, so that the optimum is not fitted to the draws it
//! was found on (the worst alone cannot tell one vehicle over a knife edge
//! from all; the mean alone, or the worst quarter, let a few stay over).
//! Then the loops of a kind share what they found ([`BlockCoordinate::share`]).
//! A block is a loop today; a cascade's angle and rate loops are two blocks.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use quadtune_sim::{Axis, LoopGains};

use super::{
    AxisTuning, Method, Progress, SearchSettings, StageEnd, TuningStatus, append, combined, draws,
    first_least, tune_axis,
};
use crate::error::Result;
use crate::objective::{Aggregate, Breakdown};
use crate::request::TuningRequest;
use crate::suite::Suite;

/// One pass of Nelder-Mead over the blocks, each with `budget` rollouts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockCoordinate {
    /// Seed of the searches' random numbers.
    pub seed: u64,
    /// Rollouts of each block's polish.
    pub budget: usize,
    /// Keep each loop's Kp, Ki and Kd and polish only b and c (a designed loop).
    pub hold_loops: bool,
}

impl BlockCoordinate {
    /// Polishes each of `tunings` in turn on `suite` widened; altitude first,
    /// since the thrust it commands sets the rotor speeds every attitude loop
    /// works through, while the attitude loops barely move the altitude case.
    /// A polish that breaks a limit the start held on the suite's own draws
    /// is dropped (the wider set can be out of reach of a short polish).
    pub fn run(
        &self,
        request: &TuningRequest,
        suite: &Suite,
        tunings: &mut [AxisTuning],
        progress: Arc<dyn Progress>,
        stop: Arc<AtomicBool>,
    ) -> Result<()> {
        let widened = suite.widened();
        let mut order: Vec<usize> = (0..tunings.len()).collect();
        order.sort_by_key(|&i| tunings[i].axis != Axis::Altitude);
        for i in order {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            if tunings[i].status != TuningStatus::Searched {
                continue;
            }
            let current = combined(&request.seed_gains, tunings);
            let t = &mut tunings[i];
            let mut o = request.objective(t.axis, &current, &widened);
            if widened.draws.len() > suite.draws.len() {
                o.settings.aggregate = Aggregate::MeanPlusWorst;
            }
            if let (true, LoopGains::Pid(g)) = (self.hold_loops, &t.gains) {
                o.space = super::convex_tuning::setpoint_space(request, g);
            }
            o.space.start = t.gains;
            let search = SearchSettings::new(Method::NelderMead, self.seed, self.budget);
            let p = tune_axis(o, &search, progress.clone(), stop.clone())?;
            let stage = format!(
                "joint pass on {} from {:.4}",
                draws(widened.draws.len()),
                p.seed_objective
            );
            let on_suite = request.objective(t.axis, &current, suite);
            let penalty =
                |g: &LoopGains| on_suite.breakdown_of(&on_suite.with_loop(g), 0.0).penalty;
            if penalty(&p.gains) > penalty(&t.gains) {
                let kept = t.gains;
                let objective = t.objective;
                append(t, stage, p);
                t.termination.push(StageEnd::Note(
                    "joint pass dropped: it broke a limit the start held".into(),
                ));
                t.gains = kept;
                t.objective = objective;
            } else {
                append(t, stage, p);
            }
        }
        if !self.hold_loops && !stop.load(Ordering::Relaxed) {
            Self::share(request, suite, tunings);
        }
        Ok(())
    }

    /// Each searched loop takes the gains of another axis of its kind
    /// ([`Axis::is_rotation`]), mapped into its box, where they score
    /// better on the suite's own objective (the one its gain file states)
    /// and break no limit its own gains hold. Searched alone, a symmetric
    /// frame's roll and pitch can end a percent or ten apart in one basin
    /// (their boxes are centred on different seeds, so the searches take
    /// different paths, and the joint pass trades the suite's mean for the
    /// widened draws' worst); the better of the two then serves both. The
    /// few rollouts this flies count in the axis's search.
    pub fn share(request: &TuningRequest, suite: &Suite, tunings: &mut [AxisTuning]) {
        let finals: Vec<(Axis, LoopGains)> = tunings
            .iter()
            .filter(|t| t.status == TuningStatus::Searched)
            .map(|t| (t.axis, t.gains))
            .collect();
        for i in 0..tunings.len() {
            let axis = tunings[i].axis;
            let alike: Vec<&(Axis, LoopGains)> = finals
                .iter()
                .filter(|(a, _)| *a != axis && a.same_kind(axis))
                .collect();
            if tunings[i].status != TuningStatus::Searched || alike.is_empty() {
                continue;
            }
            let current = combined(&request.seed_gains, tunings);
            let t = &mut tunings[i];
            let o = request.objective(axis, &current, suite);
            let points: Vec<Vec<f64>> = std::iter::once(&t.gains)
                .chain(alike.iter().map(|(_, g)| g))
                .map(|g| o.space.coordinates(g))
                .collect();
            let scored: Vec<Breakdown> = points
                .iter()
                .map(|u| {
                    let (g, outside) = o.candidate(u);
                    o.breakdown_of(&g, outside)
                })
                .collect();
            t.rollouts += points.len() * o.rollouts_per_candidate();
            // The first of the least: the loop's own gains before the others'.
            let own = &scored[0];
            let (best, _) = first_least(
                std::iter::once((0, own.total())).chain(
                    (1..scored.len())
                        .filter(|&k| scored[k].penalty <= own.penalty)
                        .map(|k| (k, scored[k].total())),
                ),
            );
            if best == 0 {
                continue;
            }
            t.termination.push(StageEnd::Note(format!(
                "took {}'s gains: {:.4} on the suite's draws against its own {:.4}",
                alike[best - 1].0,
                scored[best].total(),
                own.total()
            )));
            t.gains = o.space.gains(&points[best]).0;
            t.objective = scored[best].total();
        }
    }
}
