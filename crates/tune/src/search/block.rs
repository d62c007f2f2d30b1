//! The joint pass: block-coordinate descent over the loops (Gauss-Seidel).
//! The loops are not independent (a tilt costs thrust, all four share the
//! rotors), so after each loop is tuned alone, Nelder-Mead polishes one
//! block at a time with the others at their latest gains. On a suite with
//! draws it flies the widened draws ([`Suite::widened`]) and minimises the
//! mean plus the worst, so that the optimum is not fitted to the draws it
//! was found on (the worst alone cannot tell one vehicle over a knife edge
//! from all; the mean alone, or the worst quarter, let a few stay over). A
//! block is a loop today; a cascade's angle and rate loops are two blocks.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use quadtune_sim::{Axis, LoopGains};

use super::{
    AxisTuning, Method, Progress, SearchSettings, StageEnd, TuningStatus, append, combined, draws,
    tune_axis,
};
use crate::error::Result;
use crate::objective::Aggregate;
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
        Ok(())
    }
}
