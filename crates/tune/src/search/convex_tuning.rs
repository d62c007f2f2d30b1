//! `convex` and `convex+nm`: the frequency-domain design of
//! [`super::convex`] on the nominal loop, then a short Nelder-Mead search
//! for b and c with the designed loop held (`convex`), or Nelder-Mead on
//! every parameter from the design (`convex+nm`). A design with no feasible
//! start is a status of its axis (the seed gains kept, the reason logged),
//! not an error of the run.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, LoopGains, PidGains};

use super::convex::{ConvexError, ConvexLimits, ConvexProblem, default_mks};
use super::{
    AxisTuning, Method, Progress, SearchSettings, StageEnd, TuningStatus, append, name_first_stage,
    tune_axis,
};
use crate::analysis::margins::FrequencyGrid;
use crate::error::{Error, Result};
use crate::objective::{Param, SearchSpace};
use crate::request::{Search, TuningRequest};
use crate::suite::Suite;

/// Candidates the short search for b and c after a convex design gets.
const SETPOINT_SEARCH_CANDIDATES: usize = 100;

/// The design grid of the convex method: 1e-2 .. 1e3 rad/s, 100 a decade
/// (the loops cross over at 1-20 rad/s; their lower gain margins sit near 0.1).
pub fn convex_grid() -> Vec<f64> {
    FrequencyGrid::log(1e-2, 1e3, 100).w
}

/// The limits are tightened by this fraction for the design, so that the
/// peaks between grid points stay within the limits asked for.
const GRID_MARGIN: f64 = 2e-3;

/// The convex-method tuning of one axis: the design, the short search for b
/// and c on the step cost with the loop fixed, and for `convex+nm` Nelder-Mead
/// on all parameters from there.
pub fn tune_convex(
    request: &TuningRequest,
    axis: Axis,
    suite: &Suite,
    budget: usize,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<AxisTuning> {
    // `TuningRequest::problems` refuses a convex search of the cascade.
    let pid_seed = *request
        .seed_gains
        .pid()
        .expect("convex searches tune one-loop PIDs");
    let seed = *pid_seed.axis(axis);
    let asked = request.plan.search.convex().copied().unwrap_or_default();
    let then_nm = matches!(request.plan.search, Search::ConvexThenNelderMead(_));
    let limits = ConvexLimits {
        ms: asked.ms,
        mt: asked.mt,
        mks: asked
            .mks
            .unwrap_or_else(|| default_mks(&request.scenario.vehicle, axis)),
    };
    let stable = |g: &PidGains| {
        let mut gains = pid_seed;
        *gains.axis_mut(axis) = *g;
        suite.nominal.axis_stable(gains, axis)
    };
    let plant = |w: f64| suite.nominal.plant_response(axis, w);
    let tightened = ConvexLimits {
        ms: limits.ms * (1.0 - GRID_MARGIN),
        mt: limits.mt * (1.0 - GRID_MARGIN),
        mks: limits.mks * (1.0 - GRID_MARGIN),
    };
    let design =
        match ConvexProblem::new(&plant, seed.n, &convex_grid(), tightened, [1e6; 3], &stable)
            .and_then(|problem| problem.design(&seed, 100))
        {
            Ok(design) => design,
            Err(ConvexError::NoFeasibleStart) => {
                return Ok(no_feasible_start(request, axis, suite, limits));
            }
            Err(e) => return Err(Error::Search(e.to_string()).on_axis(axis)),
        };
    let mut o = request.objective(axis, &request.seed_gains, suite);
    let per = o.rollouts_per_candidate();
    o.space = setpoint_space(request, &design.gains);
    let short = if !then_nm {
        budget
    } else {
        budget.min(SETPOINT_SEARCH_CANDIDATES * per)
    };
    let mut t = tune_axis(
        o,
        &SearchSettings::new(Method::NelderMead, request.plan.seed, short),
        progress.clone(),
        stop.clone(),
    )?;
    name_first_stage(
        std::slice::from_mut(&mut t),
        "nm on b and c of the convex design",
    );
    if then_nm && !t.interrupted {
        let mut o = request.objective(axis, &request.seed_gains, suite);
        o.space = SearchSpace::new(t.gains, &request.fixed, request.settings.bounds_decades);
        let rest = budget.saturating_sub(t.rollouts);
        let p = tune_axis(
            o,
            &SearchSettings::new(Method::NelderMead, request.plan.seed, rest),
            progress,
            stop,
        )?;
        let stage = format!("nm from the convex design at {:.4}", p.seed_objective);
        append(&mut t, stage, p);
    }
    t.termination
        .insert(0, StageEnd::Note(format!("convex: {}", design.termination)));
    t.convex = Some(design.report(limits));
    Ok(t)
}

/// The search space of b and c alone, the loop held at `g` (and any b or c
/// the request fixes held too): the convex methods keep their designed loop.
pub(crate) fn setpoint_space(request: &TuningRequest, g: &PidGains) -> SearchSpace {
    let mut fixed = vec![(Param::Kp, g.kp), (Param::Ki, g.ki), (Param::Kd, g.kd)];
    fixed.extend(
        request
            .fixed
            .iter()
            .filter(|(p, _)| matches!(p, Param::B | Param::C)),
    );
    SearchSpace::new(*g, &fixed, request.settings.bounds_decades)
}

/// The axis's outcome when no start meets the limits: the seed gains, scored,
/// and why.
fn no_feasible_start(
    request: &TuningRequest,
    axis: Axis,
    suite: &Suite,
    limits: ConvexLimits,
) -> AxisTuning {
    let o = request.objective(axis, &request.seed_gains, suite);
    // `TuningRequest::problems` refuses a convex search of the cascade.
    let pid_seed = *request
        .seed_gains
        .pid()
        .expect("convex searches tune one-loop PIDs");
    let seed = LoopGains::Pid(*pid_seed.axis(axis));
    let objective = o.breakdown_of(&o.with_loop(&seed), 0.0).total();
    AxisTuning {
        axis,
        gains: seed,
        objective,
        seed_objective: objective,
        rollouts: 0,
        termination: vec![StageEnd::Note(format!(
            "convex: {} (Ms {}, Mt {}, Mks {}); the seed gains kept",
            ConvexError::NoFeasibleStart,
            limits.ms,
            limits.mt,
            limits.mks
        ))],
        interrupted: false,
        convergence: Vec::new(),
        convex: None,
        alternatives: Vec::new(),
        status: TuningStatus::NoFeasibleStart,
    }
}
