//! The searches. [`minimise`] runs Nelder-Mead, particle swarms, IPOP-CMA-ES
//! ([`cmaes`]), or either global search then Nelder-Mead on an
//! [`AxisObjective`]: runs that do not depend on each
//! other advance in lock-step ([`lockstep`]), their candidates scored in
//! one capped batch a round, and are then taken in order as if run one
//! after another, each stopped at its rollout budget, its own test, or on
//! request (Ctrl-C); the convergence log and progress come from the rounds.
//! The strategies built on it are one file each: [`staged`] (the default
//! `cmaes+nm`, and `pso+nm`: a global stage on one draw, then Nelder-Mead
//! on all of them from the best start any axis of the kind found), [`block`] (the joint
//! block-coordinate pass over the loops), [`convex_tuning`] (the
//! frequency-domain design of [`convex`], then b and c). Every run ends
//! with a typed [`StageEnd`]; nothing in here prints.

pub mod block;
pub mod cmaes;
pub mod convex;
pub mod convex_tuning;
pub mod lockstep;
pub mod staged;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use argmin::core::{CostFunction, Error as ArgminError, TerminationReason};
use argmin::solver::particleswarm::Particle;
use quadtune_sim::mix_seed;
use quadtune_sim::{Axis, ControlGains, LoopGains};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use serde::Serialize;

use crate::objective::AxisObjective;

/// Which search, by name ([`crate::request::Search`] carries each with its
/// settings and says what each does).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// `nm`.
    NelderMead,
    /// `pso`.
    ParticleSwarm,
    /// `pso+nm`.
    SwarmThenNelderMead,
    /// `cmaes`: IPOP-CMA-ES.
    Cmaes,
    /// `cmaes+nm`: IPOP-CMA-ES, then Nelder-Mead (the default).
    CmaesThenNelderMead,
    /// `convex`.
    Convex,
    /// `convex+nm`.
    ConvexThenNelderMead,
}

impl Method {
    /// The name of flags and files.
    pub fn name(self) -> &'static str {
        match self {
            Method::NelderMead => "nm",
            Method::ParticleSwarm => "pso",
            Method::SwarmThenNelderMead => "pso+nm",
            Method::Cmaes => "cmaes",
            Method::CmaesThenNelderMead => "cmaes+nm",
            Method::Convex => "convex",
            Method::ConvexThenNelderMead => "convex+nm",
        }
    }

    /// Parses a name.
    pub fn from_name(s: &str) -> Option<Method> {
        [
            Method::NelderMead,
            Method::ParticleSwarm,
            Method::SwarmThenNelderMead,
            Method::Cmaes,
            Method::CmaesThenNelderMead,
            Method::Convex,
            Method::ConvexThenNelderMead,
        ]
        .into_iter()
        .find(|m| m.name() == s)
    }
}

/// Search settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// Which search.
    pub method: Method,
    /// Seed of the swarm's random numbers.
    pub seed: u64,
    /// Rollouts this axis's search may fly (the seed's scoring not included).
    pub budget: usize,
    /// Particles in each swarm (default 10).
    pub particles: usize,
    /// Fraction of the budget `pso+nm` gives the swarms (default 0.6).
    pub swarm_share: f64,
    /// Nelder-Mead stops when the spread of its simplex's costs falls below this (default 1e-4).
    pub nm_sd_tolerance: f64,
    /// Initial simplex edge in normalised coordinates (default 0.05; 0.02 after the swarm).
    pub nm_initial_step: f64,
    /// Nelder-Mead runs started from the swarms' best points (default 12).
    pub nm_starts: usize,
    /// Independent swarms sharing the swarm budget (default 12).
    pub swarms: usize,
}

impl SearchSettings {
    /// The defaults for `method`, `seed` and `budget`.
    pub fn new(method: Method, seed: u64, budget: usize) -> Self {
        Self {
            method,
            seed,
            budget,
            particles: 10,
            swarm_share: 0.6,
            nm_sd_tolerance: 1e-4,
            nm_initial_step: 0.05,
            nm_starts: 12,
            swarms: 12,
        }
    }
}

/// Why one run of a search (a swarm, a Nelder-Mead polish) stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// The next iteration could have flown past the rollout budget.
    Budget,
    /// The solver's own test: Nelder-Mead's simplex collapsed.
    Converged,
    /// One of CMA-ES's stopping tests, by its name.
    Criterion(&'static str),
    /// Stopped on request (Ctrl-C).
    Interrupted,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Budget => f.write_str(BUDGET_SPENT),
            StopReason::Converged => f.write_str(TerminationReason::SolverConverged.text()),
            StopReason::Criterion(name) => write!(f, "stopped by {name}"),
            StopReason::Interrupted => f.write_str(TerminationReason::Interrupt.text()),
        }
    }
}

/// How a gain file's log says a run stopped at its rollout budget.
const BUDGET_SPENT: &str = "rollout budget spent";

/// One line of an axis's search log: how each run ended, where a stage on
/// another objective began, what the tuning decided. A gain file states
/// each as one string (its `Display`).
#[derive(Debug, Clone, PartialEq)]
pub enum StageEnd {
    /// Run `run` ("pso 3", "nm polish 1") stopped for `reason`.
    Run {
        /// Which run.
        run: String,
        /// Why it stopped.
        reason: StopReason,
    },
    /// A stage on another objective began ("nm on all 8 draws from 12.5628").
    Stage(String),
    /// A decision or a design's end ("joint pass dropped: …", "convex: …").
    Note(String),
}

impl std::fmt::Display for StageEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StageEnd::Run { run, reason } => write!(f, "{run}: {reason}"),
            StageEnd::Stage(s) => write!(f, "{s}:"),
            StageEnd::Note(s) => f.write_str(s),
        }
    }
}

impl Serialize for StageEnd {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Told after every iteration of a search.
pub trait Progress: Send + Sync {
    /// `axis` has flown `rollouts` of its budget and its best objective is `best`.
    fn update(&self, axis: Axis, rollouts: usize, best: f64);
}

/// No progress reporting.
pub struct Silent;

impl Progress for Silent {
    fn update(&self, _: Axis, _: usize, _: f64) {}
}

/// One axis's search result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisTuning {
    /// The axis.
    pub axis: Axis,
    /// The best gains found (the seed's if nothing beat them).
    #[serde(skip)]
    pub gains: LoopGains,
    /// Their objective value (step cost + penalties).
    pub objective: f64,
    /// The seed gains' objective value.
    pub seed_objective: f64,
    /// Rollouts the search flew.
    pub rollouts: usize,
    /// How each stage and run ended.
    pub termination: Vec<StageEnd>,
    /// Stopped by a request (Ctrl-C) before its budget.
    pub interrupted: bool,
    /// The search's stages in order, each on its own objective.
    pub convergence: Vec<Phase>,
    /// Searched, or why not.
    #[serde(skip_serializing_if = "TuningStatus::is_searched")]
    pub status: TuningStatus,
    /// The convex design this search started from, if any.
    pub convex: Option<crate::search::convex::ConvexReport>,
    /// The global stage's other bests (each swarm's, each CMA-ES run's),
    /// best first: on another objective (more draws) one of them can win.
    #[serde(skip)]
    pub alternatives: Vec<LoopGains>,
}

impl AxisTuning {
    /// Why the search ended: the reason its last run stopped (`None` when
    /// no run was flown, as for a loop that was not searched).
    pub fn stop(&self) -> Option<&StopReason> {
        last_stop(&self.termination)
    }
}

/// The reason the last run of a search log stopped (`None`: no run).
fn last_stop(termination: &[StageEnd]) -> Option<&StopReason> {
    termination.iter().rev().find_map(|e| match e {
        StageEnd::Run { reason, .. } => Some(reason),
        _ => None,
    })
}

/// One stage of an axis's search, on one objective: the best value so far
/// against the rollouts flown (counted from the start of the whole search).
/// Within a stage the best never rises; the next stage scores another
/// objective (more draws, another aggregate) and starts a new line.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Phase {
    /// What the stage minimised, e.g. "pso on the nominal draw".
    pub stage: String,
    /// (rollouts, best objective): the stage's first point, its
    /// improvements and its last point, at most [`PHASE_POINTS`] of them.
    pub best: Vec<(usize, f64)>,
}

/// Points a [`Phase`] keeps at most: a gain file carries 24 numbers that
/// tools read, and its log should not outweigh them a thousandfold.
pub const PHASE_POINTS: usize = 64;

impl Phase {
    /// The stage `stage` from its per-iteration log, thinned by [`thin`].
    pub fn new(stage: impl Into<String>, log: &[(usize, f64)]) -> Self {
        Self {
            stage: stage.into(),
            best: thin(log, PHASE_POINTS),
        }
    }
}

/// A best-so-far log (values non-increasing) cut to what its staircase
/// shows: the first point, every point that improves on the one before, and
/// the last point; if that is more than `max` (at least 2), `max` of them
/// evenly spread, the first and last kept.
pub fn thin(log: &[(usize, f64)], max: usize) -> Vec<(usize, f64)> {
    let mut kept: Vec<(usize, f64)> = Vec::new();
    for (i, &p) in log.iter().enumerate() {
        let improves = kept.last().is_none_or(|last| p.1 < last.1);
        if improves || i + 1 == log.len() {
            kept.push(p);
        }
    }
    let max = max.max(2);
    if kept.len() <= max {
        return kept;
    }
    let last = kept.len() - 1;
    (0..max).map(|k| kept[k * last / (max - 1)]).collect()
}

/// Whether an axis was searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TuningStatus {
    /// The search ran (to its budget, its own end, or a stop).
    Searched,
    /// No start meets the convex design's limits: the seed gains are kept.
    NoFeasibleStart,
}

impl TuningStatus {
    fn is_searched(&self) -> bool {
        *self == TuningStatus::Searched
    }
}

/// Tunes one axis.
pub fn tune_axis(
    objective: AxisObjective,
    search: &SearchSettings,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<AxisTuning, ArgminError> {
    let axis = objective.axis;
    // The stop reaches the rollouts, not only the iterations between them.
    let objective = AxisObjective {
        stop: Some(stop.clone()),
        ..objective
    };
    let (found, objective) = minimise(objective, axis, search, progress, stop)?;
    let (gains, _) = objective.space.gains(&found.best);
    let alternatives = found
        .alternatives
        .iter()
        .map(|u| objective.space.gains(u).0)
        .collect();
    Ok(AxisTuning {
        axis,
        gains,
        objective: found.objective,
        seed_objective: found.seed_objective,
        rollouts: found.evaluations,
        termination: found.termination,
        interrupted: found.interrupted,
        convergence: vec![Phase::new(search.method.name(), &found.convergence)],
        status: TuningStatus::Searched,
        convex: None,
        alternatives,
    })
}

/// What a search needs of its problem beyond its cost: coordinates in
/// [0, 1]^dim, a start, and a shared count of the evaluations (rollouts)
/// its costs take.
pub trait SearchProblem:
    CostFunction<Param = Vec<f64>, Output = f64> + argmin::core::SyncAlias
{
    /// Number of coordinates.
    fn dim(&self) -> usize;
    /// The start (the seed gains' coordinates).
    fn start(&self) -> Vec<f64>;
    /// Evaluations one cost takes (rollouts per candidate).
    fn evaluations_per_candidate(&self) -> usize;
    /// The running count of evaluations.
    fn evaluations(&self) -> Arc<AtomicUsize>;

    /// The costs of many candidates, candidate i's `+inf` where it is
    /// above `caps[i]` (the search's comparison point for it); exact where
    /// the cap is `+inf`. By default every cost is exact.
    fn costs_capped(&self, us: &[&[f64]], caps: &[f64]) -> Result<Vec<f64>, ArgminError> {
        let _ = caps;
        let owned: Vec<Vec<f64>> = us.iter().map(|u| u.to_vec()).collect();
        self.bulk_cost(&owned)
    }
}

impl SearchProblem for AxisObjective {
    fn dim(&self) -> usize {
        self.space.dim()
    }

    fn start(&self) -> Vec<f64> {
        self.space.coordinates(&self.space.start)
    }

    fn evaluations_per_candidate(&self) -> usize {
        self.rollouts_per_candidate()
    }

    fn evaluations(&self) -> Arc<AtomicUsize> {
        self.rollouts.clone()
    }

    fn costs_capped(&self, us: &[&[f64]], caps: &[f64]) -> Result<Vec<f64>, ArgminError> {
        Ok(self.evaluate_capped(us, caps))
    }
}

/// The result of [`minimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    /// Best coordinates.
    pub best: Vec<f64>,
    /// Their cost.
    pub objective: f64,
    /// The start's cost.
    pub seed_objective: f64,
    /// Evaluations the search made (the start's not included).
    pub evaluations: usize,
    /// How each run ended.
    pub termination: Vec<StageEnd>,
    /// Stopped on request.
    pub interrupted: bool,
    /// (evaluations, best) after each iteration, the start's first.
    pub convergence: Vec<(usize, f64)>,
    /// The global stage's bests other than the best, best first.
    pub alternatives: Vec<Vec<f64>>,
}

/// Minimises `problem` with `search`'s method and budget; `label` names it to
/// `progress`. Returns the problem too.
pub fn minimise<P: SearchProblem>(
    problem: P,
    label: Axis,
    search: &SearchSettings,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<(Found, P), ArgminError> {
    let mut run = Run::new(problem, label, search, progress, stop)?;
    let share = |f: f64| (search.budget as f64 * f) as usize;
    let global_budget = match search.method {
        Method::NelderMead | Method::Convex | Method::ConvexThenNelderMead => 0,
        Method::ParticleSwarm | Method::Cmaes => search.budget,
        Method::SwarmThenNelderMead | Method::CmaesThenNelderMead => share(search.swarm_share),
    };
    let global_starts = match search.method {
        Method::Cmaes | Method::CmaesThenNelderMead => run.ipop(global_budget)?,
        _ => run.swarms(global_budget)?,
    };
    if !matches!(search.method, Method::ParticleSwarm | Method::Cmaes) {
        // A polish starts from a global stage's point with a small simplex;
        // a restart with the full one, to step over the kink it stopped at.
        let polish_step = if global_budget > 0 {
            0.4 * search.nm_initial_step
        } else {
            search.nm_initial_step
        };
        run.nelder_mead(&global_starts, polish_step)?;
    }
    Ok(run.finish(global_starts))
}

/// One search's state across its runs: the problem, the best point so
/// far, the log, how each run ended. Runs that do not depend on each other
/// (the swarms, the polishes) advance in lock-step, and are then taken in
/// order as if each had run after the one before: the budget, the log and
/// the result are those of running them one after another.
struct Run<'s, P> {
    problem: P,
    axis: Axis,
    search: &'s SearchSettings,
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
    rollouts: Arc<AtomicUsize>,
    /// Rollouts used so far by the runs taken in order (the budget's count).
    used: usize,
    per: usize,
    dim: usize,
    seed_u: Vec<f64>,
    seed_objective: f64,
    seed_rollouts: usize,
    budget_end: usize,
    log: Vec<(usize, f64)>,
    best: (Vec<f64>, f64),
    termination: Vec<StageEnd>,
    interrupted: bool,
}

/// A Nelder-Mead run's course, one point per iteration boundary (the first
/// after its simplex is scored): the rollouts it had used, its best, and
/// whether its simplex had collapsed.
#[derive(Debug, Default)]
struct Course {
    boundaries: Vec<(usize, (Vec<f64>, f64), bool)>,
    /// Stopped by a request at its last boundary.
    interrupted: bool,
}

impl<'s, P: SearchProblem> Run<'s, P> {
    /// Scores the start (not counted against the budget).
    fn new(
        problem: P,
        axis: Axis,
        search: &'s SearchSettings,
        progress: Arc<dyn Progress>,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, ArgminError> {
        let rollouts = problem.evaluations();
        let seed_u = problem.start();
        let seed_objective = problem.cost(&seed_u)?;
        let seed_rollouts = rollouts.load(Ordering::Relaxed);
        Ok(Self {
            per: problem.evaluations_per_candidate(),
            dim: problem.dim(),
            problem,
            axis,
            search,
            progress,
            stop,
            budget_end: seed_rollouts + search.budget,
            used: seed_rollouts,
            rollouts,
            best: (seed_u.clone(), seed_objective),
            seed_u,
            seed_objective,
            seed_rollouts,
            log: vec![(0, seed_objective)],
            termination: Vec::new(),
            interrupted: false,
        })
    }

    /// Logs (rollouts, best so far) after an iteration.
    fn record(&mut self, n: usize, best: f64) {
        let best = self.log.last().map_or(best, |&(_, b)| b.min(best));
        self.log.push((n, best));
    }

    /// Tells the progress reporter how far the lock-step rounds are.
    fn report(&self, best: f64) {
        let n = self.rollouts.load(Ordering::Relaxed);
        self.progress.update(self.axis, n, best.min(self.best.1));
    }

    /// Independent swarms sharing `budget`, each with its own random stream
    /// and the start as one particle: one swarm often settles in one basin
    /// of this rugged cost, several rarely all pick a poor one. Swarm k
    /// stops where the rollouts of swarms 1..=k would pass k/n of the
    /// budget, so each one's iterations are known before any flies and
    /// all of them fly in lock-step. Returns the other swarms' bests, best
    /// first, as starts for Nelder-Mead.
    fn swarms(&mut self, budget: usize) -> Result<Vec<Vec<f64>>, ArgminError> {
        let search = self.search;
        let swarms = if budget > 0 { search.swarms.max(1) } else { 0 };
        if swarms == 0 || self.interrupted {
            return Ok(Vec::new());
        }
        let particles = search.particles.max(2);
        let (dim, per) = (self.dim, self.per);
        let mut starts = Vec::with_capacity(swarms);
        for k in 0..swarms {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(
                search.seed,
                0x7475_6e65 + self.axis.index() as u64,
                k as u64,
            ));
            let (positions, velocities) = initial_swarm(dim, particles, &mut rng);
            starts.push((rng, positions, velocities));
        }
        let asks: Vec<Vec<(Vec<f64>, f64)>> = starts
            .iter()
            .map(|(_, x, _)| x.iter().map(|x| (x.clone(), f64::INFINITY)).collect())
            .collect();
        let costs = lockstep::score_round(&self.problem, &asks)?;
        // Each swarm's iterations, as if run one after another.
        let mut iterations = Vec::with_capacity(swarms);
        let mut used = self.used;
        for k in 0..swarms {
            used += (particles - 1) * per;
            let limit = self.seed_rollouts + budget * (k + 1) / swarms;
            let n = limit.saturating_sub(used) / (particles * per);
            used += n * particles * per;
            iterations.push(n);
        }
        let mut runs = Vec::with_capacity(swarms);
        for ((rng, positions, velocities), costs) in starts.into_iter().zip(costs) {
            let mut population = vec![Particle::new(
                self.seed_u.clone(),
                self.seed_objective,
                velocities[0].clone(),
            )];
            for ((x, c), v) in positions
                .into_iter()
                .zip(costs)
                .zip(velocities.into_iter().skip(1))
            {
                population.push(Particle::new(x, c, v));
            }
            let bounds = (vec![0.0; dim], vec![1.0; dim]);
            runs.push(lockstep::Swarm::new(bounds, population, rng)?);
        }
        let mut traces: Vec<Vec<f64>> = vec![Vec::new(); swarms];
        loop {
            let active: Vec<usize> = (0..swarms)
                .filter(|&k| traces[k].len() < iterations[k])
                .collect();
            if active.is_empty() {
                break;
            }
            if self.stop.load(Ordering::Relaxed) {
                self.interrupted = true;
                break;
            }
            let asks: Vec<_> = active.iter().map(|&k| runs[k].ask()).collect();
            let costs = lockstep::score_round(&self.problem, &asks)?;
            let mut best = f64::INFINITY;
            for (&k, c) in active.iter().zip(costs) {
                runs[k].tell(c)?;
                let b = runs[k].best().map_or(f64::INFINITY, |b| b.1);
                traces[k].push(b);
                best = best.min(b);
            }
            self.report(best);
        }
        let mut bests: Vec<(Vec<f64>, f64)> = Vec::new();
        for (k, run) in runs.iter().enumerate() {
            self.used += (particles - 1) * per;
            for &b in &traces[k] {
                self.used += particles * per;
                self.record(self.used, b);
            }
            if let Some(b) = run.best() {
                if b.1 < self.best.1 {
                    self.best = b.clone();
                }
                bests.push(b);
            }
            let reason = if traces[k].len() < iterations[k] {
                StopReason::Interrupted
            } else {
                StopReason::Budget
            };
            self.termination.push(StageEnd::Run {
                run: format!("pso {}", k + 1),
                reason,
            });
        }
        Ok(self.ended_global(bests))
    }

    /// IPOP-CMA-ES ([`cmaes::Ipop`]) on `budget` rollouts: its design
    /// scored in one round, then runs one after another, each with twice
    /// the population of the last, from the best of the design and the
    /// start, then the next best, until a run's next generation would pass
    /// the budget. A generation is one round, flown in full lanes. Returns
    /// the runs' bests other than the best, best first, as starts for
    /// Nelder-Mead.
    fn ipop(&mut self, budget: usize) -> Result<Vec<Vec<f64>>, ArgminError> {
        if budget == 0 || self.interrupted {
            return Ok(Vec::new());
        }
        let ipop = cmaes::Ipop::new(self.search.seed, self.axis.index() as u64, self.dim);
        let end = self.used + budget;
        let per = self.per;
        let design = ipop.design(self.dim);
        if self.used + design.len() * per > end {
            self.cut_by_budget("cmaes design".into());
            return Ok(Vec::new());
        }
        let asks = [design
            .iter()
            .map(|u| (u.clone(), f64::INFINITY))
            .collect::<Vec<_>>()];
        let costs = lockstep::score_round(&self.problem, &asks)?.remove(0);
        self.used += design.len() * per;
        let mut means: Vec<(Vec<f64>, f64)> = design.into_iter().zip(costs).collect();
        means.push(self.best.clone());
        means.sort_by(|a, b| a.1.total_cmp(&b.1));
        if means[0].1 < self.best.1 {
            self.best = means[0].clone();
        }
        self.record(self.used, self.best.1);
        self.rollouts.store(self.used, Ordering::Relaxed);
        self.report(self.best.1);
        self.termination.push(StageEnd::Note(format!(
            "cmaes design of {} points: best {:.4}",
            means.len() - 1,
            means[0].1
        )));
        let mut bests: Vec<(Vec<f64>, f64)> = Vec::new();
        for (restart, (mean, _)) in means.iter().enumerate() {
            let mut es = ipop.run(restart, mean);
            if self.used + es.lambda() * per > end {
                self.cut_by_budget(format!(
                    "cmaes {} (population {})",
                    restart + 1,
                    es.lambda()
                ));
                break;
            }
            let reason = loop {
                if self.stop.load(Ordering::Relaxed) {
                    self.interrupted = true;
                    break StopReason::Interrupted;
                }
                if self.used + es.lambda() * per > end {
                    break StopReason::Budget;
                }
                let asks = [es.ask()];
                let costs = lockstep::score_round(&self.problem, &asks)?.remove(0);
                es.tell(&costs, ipop.tolerances);
                self.used += costs.len() * per;
                let best = es.best().map_or(f64::INFINITY, |b| b.1);
                self.record(self.used, best);
                self.rollouts.store(self.used, Ordering::Relaxed);
                self.report(best);
                if let Some(test) = es.stopped() {
                    break StopReason::Criterion(test.name());
                }
            };
            if let Some(b) = es.best() {
                if b.1 < self.best.1 {
                    self.best = b.clone();
                }
                bests.push(b.clone());
            }
            let ended = matches!(reason, StopReason::Interrupted | StopReason::Budget);
            self.termination.push(StageEnd::Run {
                run: format!("cmaes {} (population {})", restart + 1, es.lambda()),
                reason,
            });
            if ended {
                break;
            }
        }
        Ok(self.ended_global(bests))
    }

    /// Ends a global stage whose runs found `bests`: the rollouts it used
    /// are told to the count, and its runs' bests other than the best are
    /// returned, best first, as starts for Nelder-Mead.
    fn ended_global(&self, mut bests: Vec<(Vec<f64>, f64)>) -> Vec<Vec<f64>> {
        self.rollouts.store(self.used, Ordering::Relaxed);
        bests.sort_by(|a, b| a.1.total_cmp(&b.1));
        bests
            .into_iter()
            .map(|b| b.0)
            .filter(|x| *x != self.best.0)
            .collect()
    }

    /// Polish from the best point, then from the swarms' next-best points,
    /// then restart around the best while the budget lasts, until two
    /// restarts in a row find nothing: the step cost is rugged (settling
    /// time jumps where a ripple crosses the 2 % band), and a fresh simplex
    /// escapes the kinks one run stops at. The polishes fly in lock-step. A
    /// run from the simplex of one already flown (a restart after one that
    /// found nothing starts where it did) takes that run's course again
    /// without flying it: Nelder-Mead and the rollouts are deterministic,
    /// so it would fly the very same candidates.
    fn nelder_mead(
        &mut self,
        swarm_starts: &[Vec<f64>],
        polish_step: f64,
    ) -> Result<(), ArgminError> {
        let search = self.search;
        let mut starts: Vec<Vec<f64>> = vec![self.best.0.clone()];
        starts.extend(
            swarm_starts
                .iter()
                .take(search.nm_starts.saturating_sub(1))
                .cloned(),
        );
        let (dim, per) = (self.dim, self.per);
        let fits = |run: &Self| run.used + (dim + 1) * per <= run.budget_end;
        if self.interrupted || !fits(self) {
            self.cut_by_budget("nm polish 1".into());
            return Ok(());
        }
        let simplices: Vec<Vec<Vec<f64>>> = starts
            .iter()
            .map(|s| initial_simplex(s, polish_step))
            .collect();
        let courses = self.lockstep(simplices.clone())?;
        let mut flown: Vec<(Vec<Vec<f64>>, Course)> = Vec::new();
        for (i, (simplex, course)) in simplices.into_iter().zip(courses).enumerate() {
            if self.interrupted || !fits(self) {
                self.cut_by_budget(format!("nm polish {}", i + 1));
                return Ok(());
            }
            self.follow(&course, format!("nm polish {}", i + 1));
            flown.push((simplex, course));
        }
        let (mut restarts, mut stale_restarts) = (0, 0);
        while !self.interrupted && fits(self) && stale_restarts < 2 {
            restarts += 1;
            let simplex = initial_simplex(&self.best.0, search.nm_initial_step);
            let course = match flown.iter().position(|(s, _)| *s == simplex) {
                Some(i) => flown.swap_remove(i).1,
                None => self.lockstep(vec![simplex.clone()])?.remove(0),
            };
            let improved = self.follow(&course, format!("nm restart {restarts}"));
            stale_restarts = if improved { 0 } else { stale_restarts + 1 };
            flown.push((simplex, course));
        }
        if stale_restarts < 2 {
            self.cut_by_budget(format!("nm restart {}", restarts + 1));
        }
        Ok(())
    }

    /// Logs that run `run` was not started because its first iteration
    /// would have passed the budget, unless the search was stopped or its
    /// last run already ended at the budget: the search ended at its
    /// budget, not at its own test, and the log's last run says so.
    fn cut_by_budget(&mut self, run: String) {
        if !self.interrupted && last_stop(&self.termination) != Some(&StopReason::Budget) {
            let reason = StopReason::Budget;
            self.termination.push(StageEnd::Run { run, reason });
        }
    }

    /// Runs Nelder-Mead from each simplex in lock-step, run j as if it
    /// started when runs 0..j had ended. A run stops at its own convergence
    /// test, or once the budget would have stopped it even had the runs
    /// before it used no more than they have so far.
    fn lockstep(&mut self, simplices: Vec<Vec<Vec<f64>>>) -> Result<Vec<Course>, ArgminError> {
        let per = self.per;
        let tolerance = self.search.nm_sd_tolerance;
        let mut runs: Vec<lockstep::NelderMead> = simplices
            .into_iter()
            .map(|s| lockstep::NelderMead::new(s, tolerance))
            .collect();
        let mut courses: Vec<Course> = runs.iter().map(|_| Course::default()).collect();
        let mut used = vec![0usize; runs.len()];
        let mut done = vec![false; runs.len()];
        while done.iter().any(|d| !d) {
            let active: Vec<usize> = (0..runs.len()).filter(|&j| !done[j]).collect();
            if self.stop.load(Ordering::Relaxed) {
                for j in active {
                    courses[j].interrupted = true;
                }
                break;
            }
            let asks: Vec<_> = active.iter().map(|&j| runs[j].ask()).collect();
            let costs = lockstep::score_round(&self.problem, &asks)?;
            let mut best = f64::INFINITY;
            for (&j, c) in active.iter().zip(costs) {
                used[j] += c.len() * per;
                if !runs[j].tell(&c)? {
                    continue;
                }
                let b = runs[j].best().cloned().expect("scored");
                best = best.min(b.1);
                let converged = runs[j].converged();
                courses[j].boundaries.push((used[j], b, converged));
                let least_start = self.used + used[..j].iter().sum::<usize>();
                done[j] = converged || self.nm_budget_spent(least_start + used[j]);
            }
            self.report(best);
        }
        Ok(courses)
    }

    /// Whether a Nelder-Mead run that has reached `rollouts` (counted from
    /// the search's start) stops at the budget: its next iteration could
    /// fly past it (a reflection, and at worst a shrink of the others).
    fn nm_budget_spent(&self, rollouts: usize) -> bool {
        rollouts + (self.dim + 2) * self.per > self.budget_end
    }

    /// Takes a run's course as if it had started now: its iterations up to
    /// where it would have stopped (on request, the budget, or convergence,
    /// tested in that order), logged and counted. Returns whether it
    /// improved on the best so far.
    fn follow(&mut self, course: &Course, run: String) -> bool {
        let start = self.used;
        let last = course.boundaries.len().saturating_sub(1);
        let mut end = None;
        for (b, (used, best, converged)) in course.boundaries.iter().enumerate() {
            if b > 0 {
                self.record(start + used, best.1);
            }
            let reason = if course.interrupted && b == last {
                Some(StopReason::Interrupted)
            } else if self.nm_budget_spent(start + used) {
                Some(StopReason::Budget)
            } else if *converged {
                Some(StopReason::Converged)
            } else {
                None
            };
            if let Some(reason) = reason {
                end = Some((b, reason));
                break;
            }
        }
        let (b, reason) = end.unwrap_or((last, StopReason::Interrupted));
        self.interrupted |= reason == StopReason::Interrupted;
        let improved = match course.boundaries.get(b) {
            Some((used, best, _)) => {
                self.used = start + used;
                let improved = best.1 < self.best.1;
                if improved {
                    self.best = best.clone();
                }
                improved
            }
            None => false,
        };
        self.rollouts.store(self.used, Ordering::Relaxed);
        self.termination.push(StageEnd::Run { run, reason });
        improved
    }

    /// The result, with the global stage's other bests `alternatives`.
    fn finish(self, alternatives: Vec<Vec<f64>>) -> (Found, P) {
        let found = Found {
            objective: self.best.1,
            best: self.best.0,
            seed_objective: self.seed_objective,
            evaluations: self.used - self.seed_rollouts,
            termination: self.termination,
            interrupted: self.interrupted,
            convergence: self.log,
            alternatives,
        };
        (found, self.problem)
    }
}

/// A swarm's starting positions (the seed point takes the first particle's
/// place, so `particles - 1` uniform points of the box) and velocities
/// (uniform in [-1/2, 1/2] of the box), drawn in that order.
fn initial_swarm(
    dim: usize,
    particles: usize,
    rng: &mut impl Rng,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let positions: Vec<Vec<f64>> = (1..particles)
        .map(|_| (0..dim).map(|_| rng.random_range(0.0..1.0)).collect())
        .collect();
    let velocities: Vec<Vec<f64>> = (0..particles)
        .map(|_| (0..dim).map(|_| rng.random_range(-0.5..0.5)).collect())
        .collect();
    (positions, velocities)
}

/// `start` and `start + step e_i` for each coordinate, stepping inward at the box's edge.
fn initial_simplex(start: &[f64], step: f64) -> Vec<Vec<f64>> {
    let mut simplex = vec![start.to_vec()];
    for i in 0..start.len() {
        let mut v = start.to_vec();
        v[i] += if v[i] + step <= 1.0 { step } else { -step };
        simplex.push(v);
    }
    simplex
}

/// Folds a later stage's search, `stage`, into `t`: its gains, its
/// terminations under the stage's name, its log as a phase of its own, its
/// rollouts added.
pub(crate) fn append(t: &mut AxisTuning, stage: String, p: AxisTuning) {
    t.gains = p.gains;
    t.objective = p.objective;
    t.rollouts += p.rollouts;
    t.interrupted |= p.interrupted;
    t.termination.push(StageEnd::Stage(stage.clone()));
    t.termination.extend(p.termination);
    let offset = t
        .convergence
        .last()
        .and_then(|phase| phase.best.last())
        .map_or(0, |c| c.0);
    t.convergence.extend(p.convergence.into_iter().map(|phase| {
        Phase {
            stage: stage.clone(),
            best: phase
                .best
                .into_iter()
                .map(|(r, c)| (r + offset, c))
                .collect(),
        }
    }));
}

/// The first of the least of (index, value) pairs, in their order: a
/// later value must be strictly less to win (`(0, inf)` if none is finite
/// and less than infinity).
pub(crate) fn first_least(values: impl IntoIterator<Item = (usize, f64)>) -> (usize, f64) {
    values.into_iter().fold(
        (0, f64::INFINITY),
        |b, (i, c)| if c < b.1 { (i, c) } else { b },
    )
}

/// "1 draw", "8 draws".
pub(crate) fn draws(n: usize) -> String {
    if n == 1 {
        "1 draw".into()
    } else {
        format!("{n} draws")
    }
}

/// Names the first stage of each of `tunings`.
pub(crate) fn name_first_stage(tunings: &mut [AxisTuning], stage: &str) {
    for phase in tunings.iter_mut().filter_map(|t| t.convergence.first_mut()) {
        phase.stage = stage.to_string();
    }
}

/// Tunes several axes, each on its own objective, in parallel.
pub fn tune_axes(
    objectives: Vec<AxisObjective>,
    search: &[SearchSettings],
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
) -> Result<Vec<AxisTuning>, ArgminError> {
    objectives
        .into_par_iter()
        .zip(search.par_iter())
        .map(|(o, s)| tune_axis(o, s, progress.clone(), stop.clone()))
        .collect()
}

/// `base` with each tuned axis's gains put in.
pub fn combined(base: &ControlGains, tuned: &[AxisTuning]) -> ControlGains {
    let mut g = *base;
    for t in tuned {
        g = g
            .with_axis(t.axis, t.gains)
            .expect("an axis is tuned in its base's structure");
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The staircase of a best-so-far log is its first point, its drops and
    /// its last point; a long one is cut to `max` points, the ends kept.
    #[test]
    fn thinning_keeps_the_staircase_of_a_log() {
        let log = [
            (0, 9.0),
            (10, 9.0),
            (20, 5.0),
            (30, 5.0),
            (40, 5.0),
            (50, 2.0),
            (60, 2.0),
        ];
        assert_eq!(
            thin(&log, 10),
            vec![(0, 9.0), (20, 5.0), (50, 2.0), (60, 2.0)]
        );
        assert_eq!(thin(&log[..1], 10), vec![(0, 9.0)]);
        assert!(thin(&[], 10).is_empty());
        // 1000 drops: 64 points, evenly spread over them, first and last kept.
        let long: Vec<(usize, f64)> = (0..1000).map(|k| (k, 1000.0 - k as f64)).collect();
        let cut = thin(&long, PHASE_POINTS);
        assert_eq!(cut.len(), PHASE_POINTS);
        assert_eq!((cut[0], cut[PHASE_POINTS - 1]), (long[0], long[999]));
        assert!(cut.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 > w[1].1));
        let gaps: Vec<usize> = cut.windows(2).map(|w| w[1].0 - w[0].0).collect();
        assert!(gaps.iter().all(|&g| (15..=16).contains(&g)), "{gaps:?}");
    }
}
