//! Searches advanced in lock-step, so that every candidate a round asks for
//! flies in one batch, in full lanes on every core. [`NelderMead`] is
//! argmin's Nelder-Mead turned inside out (it asks for points and is told
//! their costs, with the same arithmetic and the same decisions), so that
//! several runs can share rounds; each point it asks for carries its cap,
//! the value above which its cost changes none of those decisions (a
//! reflection's is the worst vertex, an expansion's the reflection), for
//! [`SearchProblem::costs_capped`] to stop hopeless candidates early.
//! [`Swarm`] drives argmin's own particle swarm a round at a time: an
//! iteration is tried on a copy to learn its positions, they are scored with
//! the other swarms' (capped at each particle's best), and the iteration is
//! run again on the swarm with the costs at hand.

use argmin::core::{CostFunction, Error as ArgminError, PopulationState, Problem, Solver, State};
use argmin::solver::particleswarm::{Particle, ParticleSwarm};
use argmin_math::{ArgminAdd, ArgminMul, ArgminSub};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::SearchProblem;

/// Nelder-Mead with argmin's coefficients (reflection 1, expansion 2,
/// contraction 1/2, shrink 1/2), comparisons, vertex order and convergence
/// test (the sample standard deviation of the vertices' costs below a
/// tolerance), asked and told rather than calling a cost function.
#[derive(Debug, Clone)]
pub struct NelderMead {
    /// The simplex, best first once scored.
    vertices: Vec<(Vec<f64>, f64)>,
    sd_tolerance: f64,
    phase: Phase,
    /// The best point and cost so far (replaced only by a strictly lower cost).
    best: Option<(Vec<f64>, f64)>,
}

/// Where a run is in its iteration, with the points it asks for next.
#[derive(Debug, Clone)]
enum Phase {
    /// The starting vertices are to be scored.
    Init,
    /// An iteration begins: the worst vertex reflected, `xr`, through the
    /// centroid `x0` of the others.
    Reflect { x0: Vec<f64>, xr: Vec<f64> },
    /// The reflection `xr` beat the best vertex: try the expansion `xe`.
    Expand { xe: Vec<f64>, xr: (Vec<f64>, f64) },
    /// The contraction `xc` against `cap`, outside (the reflection's cost)
    /// or inside (the worst vertex's).
    Contract {
        xc: Vec<f64>,
        cap: f64,
        outside: bool,
    },
    /// Every vertex but the best, moved halfway to it.
    Shrink { points: Vec<Vec<f64>> },
}

const ALPHA: f64 = 1.0;
const GAMMA: f64 = 2.0;
const RHO: f64 = 0.5;
const SIGMA: f64 = 0.5;

impl NelderMead {
    /// A run from the simplex `vertices` (dim + 1 points) that has
    /// converged when its costs' standard deviation is below `sd_tolerance`.
    pub fn new(vertices: Vec<Vec<f64>>, sd_tolerance: f64) -> Self {
        Self {
            vertices: vertices.into_iter().map(|v| (v, f64::NAN)).collect(),
            sd_tolerance,
            phase: Phase::Init,
            best: None,
        }
    }

    /// The points to score next, each with its cap (`+inf`: its exact cost).
    pub fn ask(&self) -> Vec<(Vec<f64>, f64)> {
        let exact = |points: &mut dyn Iterator<Item = &Vec<f64>>| {
            points.map(|v| (v.clone(), f64::INFINITY)).collect()
        };
        match &self.phase {
            Phase::Init => exact(&mut self.vertices.iter().map(|(v, _)| v)),
            // Capped at the worst vertex: past it, a reflection is
            // contracted from the worst vertex whatever its cost.
            Phase::Reflect { xr, .. } => {
                vec![(xr.clone(), self.vertices[self.vertices.len() - 1].1)]
            }
            Phase::Expand { xe, xr } => vec![(xe.clone(), xr.1)],
            Phase::Contract { xc, cap, .. } => vec![(xc.clone(), *cap)],
            Phase::Shrink { points } => exact(&mut points.iter()),
        }
    }

    /// The centroid of all vertices but the worst, and the worst reflected
    /// through it (argmin's order of operations: the first vertex plus the
    /// others, times 1/n).
    fn reflection(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.vertices.len() - 1;
        let x0 = self.vertices[1..n]
            .iter()
            .fold(self.vertices[0].0.clone(), |acc, p| acc.add(&p.0))
            .mul(&(1.0 / n as f64));
        let worst = &self.vertices[n].0;
        let xr = x0.add(&x0.sub(worst).mul(&ALPHA));
        (x0, xr)
    }

    /// The vertices but the best, moved halfway to it.
    fn shrunk(&self) -> Vec<Vec<f64>> {
        let x0 = &self.vertices[0].0;
        self.vertices[1..]
            .iter()
            .map(|(p, _)| x0.add(&p.sub(x0).mul(&SIGMA)))
            .collect()
    }

    /// The costs of the points [`Self::ask`] gave, in order (a capped one
    /// may be `+inf`). Returns whether an iteration (or the scoring of the
    /// start) is complete.
    pub fn tell(&mut self, costs: &[f64]) -> Result<bool, ArgminError> {
        let last = self.vertices.len() - 1;
        match std::mem::replace(&mut self.phase, Phase::Init) {
            Phase::Init => {
                for ((_, c), &cost) in self.vertices.iter_mut().zip(costs) {
                    *c = cost;
                }
            }
            Phase::Reflect { x0, xr } => {
                let xr_cost = costs[0];
                let best = self.vertices[0].1;
                let second_worst = self.vertices[last - 1].1;
                let worst = self.vertices[last].1;
                if xr_cost < second_worst && xr_cost >= best {
                    self.vertices[last] = (xr, xr_cost);
                } else if xr_cost < best {
                    self.phase = Phase::Expand {
                        xe: x0.add(&xr.sub(&x0).mul(&GAMMA)),
                        xr: (xr, xr_cost),
                    };
                    return Ok(false);
                } else if xr_cost >= second_worst {
                    let (from, cap, outside) = if xr_cost < worst {
                        (xr, xr_cost, true)
                    } else {
                        (self.vertices[last].0.clone(), worst, false)
                    };
                    self.phase = Phase::Contract {
                        xc: x0.add(&from.sub(&x0).mul(&RHO)),
                        cap,
                        outside,
                    };
                    return Ok(false);
                } else {
                    return Err(argmin::core::ArgminError::PotentialBug {
                        text: "Nelder-Mead: a cost compares with nothing (NaN)".into(),
                    }
                    .into());
                }
            }
            Phase::Expand { xe, xr } => {
                self.vertices[last] = if costs[0] < xr.1 { (xe, costs[0]) } else { xr };
            }
            Phase::Contract { xc, cap, outside } => {
                let accept = if outside {
                    costs[0] <= cap
                } else {
                    costs[0] < cap
                };
                if !accept {
                    self.phase = Phase::Shrink {
                        points: self.shrunk(),
                    };
                    return Ok(false);
                }
                self.vertices[last] = (xc, costs[0]);
            }
            Phase::Shrink { points } => {
                for ((v, c), (p, &cost)) in self.vertices[1..]
                    .iter_mut()
                    .zip(points.into_iter().zip(costs))
                {
                    *v = p;
                    *c = cost;
                }
            }
        }
        self.vertices
            .sort_by(|a, b| a.1.partial_cmp(&b.1).unwrap_or(std::cmp::Ordering::Equal));
        let (x, c) = &self.vertices[0];
        if self.best.as_ref().is_none_or(|b| *c < b.1) {
            self.best = Some((x.clone(), *c));
        }
        let (x0, xr) = self.reflection();
        self.phase = Phase::Reflect { x0, xr };
        Ok(true)
    }

    /// Whether the simplex has collapsed (argmin's test), after an iteration.
    pub fn converged(&self) -> bool {
        let n = self.vertices.len() as f64;
        let c0: f64 = self.vertices.iter().map(|(_, c)| *c).sum::<f64>() / n;
        let s: f64 = (1.0 / (n - 1.0)
            * self
                .vertices
                .iter()
                .map(|(_, c)| (*c - c0).powi(2))
                .sum::<f64>())
        .sqrt();
        s < self.sd_tolerance
    }

    /// The best point and cost so far (`None` before the start is scored).
    pub fn best(&self) -> Option<&(Vec<f64>, f64)> {
        self.best.as_ref()
    }
}

/// Scores the points of several runs in one call: `asks[r]` are run r's
/// points and caps; returns each run's costs in the same shape.
pub fn score_round<P: SearchProblem>(
    problem: &P,
    asks: &[Vec<(Vec<f64>, f64)>],
) -> Result<Vec<Vec<f64>>, ArgminError> {
    let points: Vec<&[f64]> = asks.iter().flatten().map(|(u, _)| u.as_slice()).collect();
    let caps: Vec<f64> = asks.iter().flatten().map(|(_, cap)| *cap).collect();
    let mut costs = problem.costs_capped(&points, &caps)?.into_iter();
    Ok(asks
        .iter()
        .map(|a| costs.by_ref().take(a.len()).collect())
        .collect())
}

/// The cost function argmin's swarm sees while it is driven a round at a
/// time: it answers from the costs at hand, or notes the positions asked
/// for and fails the iteration, which is then run again once they are
/// scored.
#[derive(Default)]
struct Replay {
    costs: std::sync::Mutex<Held>,
}

/// The costs to answer with (taken by the call that uses them), and the
/// positions the last unanswered call asked for.
type Held = (Option<Vec<f64>>, Vec<Vec<f64>>);

impl CostFunction for Replay {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, _: &Vec<f64>) -> Result<f64, ArgminError> {
        Err(argmin::core::ArgminError::NotImplemented {
            text: "a swarm's particles are scored together".into(),
        }
        .into())
    }

    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<f64>, ArgminError>
    where
        P: std::borrow::Borrow<Vec<f64>> + argmin::core::SyncAlias,
    {
        let mut held = self.costs.lock().unwrap_or_else(|e| e.into_inner());
        match held.0.take() {
            Some(costs) => Ok(costs),
            None => {
                held.1 = params.iter().map(|p| p.borrow().clone()).collect();
                Err(argmin::core::ArgminError::NotInitialized {
                    text: "positions noted".into(),
                }
                .into())
            }
        }
    }
}

type SwarmState = PopulationState<Particle<Vec<f64>, f64>, f64>;

/// One of argmin's particle swarms, driven a round at a time.
pub struct Swarm {
    solver: ParticleSwarm<Vec<f64>, f64, Xoshiro256PlusPlus>,
    state: SwarmState,
    problem: Problem<Replay>,
    /// Each particle's best cost, in the population's order: its cap.
    personal_best: Vec<f64>,
}

impl Swarm {
    /// A swarm of `particles` (already scored) in `bounds`, drawing from `rng`.
    pub fn new(
        bounds: (Vec<f64>, Vec<f64>),
        particles: Vec<Particle<Vec<f64>, f64>>,
        rng: Xoshiro256PlusPlus,
    ) -> Result<Self, ArgminError> {
        let mut solver = ParticleSwarm::new(bounds, particles.len()).with_rng_generator(rng);
        let mut problem = Problem::new(Replay::default());
        let state = PopulationState::new()
            .population(particles)
            .max_iters(u64::MAX);
        let (mut state, _) = solver.init(&mut problem, state)?;
        state.update();
        // In the order argmin's init sorted them to, best first.
        let personal_best = state
            .get_population()
            .expect("init keeps the population")
            .iter()
            .map(|p| p.cost)
            .collect();
        Ok(Self {
            solver,
            state,
            problem,
            personal_best,
        })
    }

    /// The positions of the next iteration, each capped at its particle's
    /// best (a cost at or above it changes nothing).
    pub fn ask(&self) -> Vec<(Vec<f64>, f64)> {
        let mut solver = self.solver.clone();
        let mut problem = Problem::new(Replay::default());
        // The copy fails at its cost call, having noted the positions.
        let _ = solver.next_iter(&mut problem, self.state.clone());
        let replay = problem.take_problem().expect("the problem is returned");
        let (_, positions) = replay.costs.into_inner().unwrap_or_else(|e| e.into_inner());
        positions
            .into_iter()
            .zip(self.personal_best.clone())
            .collect()
    }

    /// Runs the iteration [`Self::ask`] previewed with `costs`.
    pub fn tell(&mut self, costs: Vec<f64>) -> Result<(), ArgminError> {
        for (best, &c) in self.personal_best.iter_mut().zip(&costs) {
            if c < *best {
                *best = c;
            }
        }
        self.problem
            .problem
            .as_ref()
            .expect("the problem is present")
            .costs
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .0 = Some(costs);
        let state = std::mem::replace(&mut self.state, PopulationState::new());
        let (mut state, _) = self.solver.next_iter(&mut self.problem, state)?;
        state.update();
        state.increment_iter();
        self.state = state;
        Ok(())
    }

    /// The best position and cost so far.
    pub fn best(&self) -> Option<(Vec<f64>, f64)> {
        self.state
            .get_best_param()
            .map(|p| (p.position.clone(), self.state.get_best_cost()))
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use argmin::core::Executor;
    use rand::SeedableRng;

    use super::*;

    /// Rosenbrock on [0, 1]^3 (minimum at 0.75), noting every point asked.
    #[derive(Default)]
    struct Noted(Mutex<Vec<(Vec<f64>, f64)>>);

    fn rosenbrock(u: &[f64]) -> f64 {
        let x: Vec<f64> = u.iter().map(|v| -2.0 + 4.0 * v).collect();
        x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }

    impl CostFunction for Noted {
        type Param = Vec<f64>;
        type Output = f64;
        fn cost(&self, u: &Vec<f64>) -> Result<f64, ArgminError> {
            let c = rosenbrock(u);
            self.0.lock().unwrap().push((u.clone(), c));
            Ok(c)
        }
    }

    /// Every point argmin's Nelder-Mead scores, in order, with the same
    /// best at the end: shrinks, expansions and both contractions included.
    #[test]
    fn nelder_mead_takes_argmins_course() {
        let simplex = vec![
            vec![0.25, 0.25, 0.25],
            vec![0.35, 0.25, 0.25],
            vec![0.25, 0.35, 0.25],
            vec![0.25, 0.25, 0.35],
        ];
        let theirs = Executor::new(
            Noted::default(),
            argmin::solver::neldermead::NelderMead::new(simplex.clone())
                .with_sd_tolerance(1e-10)
                .unwrap(),
        )
        .configure(|s| s.max_iters(300))
        .run()
        .unwrap();
        let their_best = theirs.state().get_best_cost();
        let their_points = theirs.problem.problem.unwrap().0.into_inner().unwrap();

        let mut nm = NelderMead::new(simplex, 1e-10);
        let mut ours = Vec::new();
        let mut iterations = 0;
        while iterations <= 300 {
            let ask = nm.ask();
            let costs: Vec<f64> = ask.iter().map(|(u, _)| rosenbrock(u)).collect();
            ours.extend(ask.into_iter().map(|(u, _)| u).zip(costs.iter().copied()));
            if nm.tell(&costs).unwrap() {
                if nm.converged() || iterations == 300 {
                    break;
                }
                iterations += 1;
            }
        }
        assert!(their_points.len() > 200, "{} points", their_points.len());
        assert_eq!(ours, their_points);
        assert_eq!(nm.best().unwrap().1, their_best);
    }

    /// A capped point reported `+inf` (its cost above its cap) leaves the
    /// course unchanged.
    #[test]
    fn a_point_above_its_cap_changes_nothing() {
        let simplex = vec![vec![0.2, 0.6], vec![0.3, 0.6], vec![0.2, 0.7]];
        let run = |capped: bool| {
            let mut nm = NelderMead::new(simplex.clone(), 1e-12);
            let mut seen = Vec::new();
            for _ in 0..2000 {
                let ask = nm.ask();
                let costs: Vec<f64> = ask
                    .iter()
                    .map(|(u, cap)| match rosenbrock(u) {
                        c if capped && c > *cap => f64::INFINITY,
                        c => c,
                    })
                    .collect();
                seen.extend(ask.into_iter().map(|(u, _)| u));
                if nm.tell(&costs).unwrap() && nm.converged() {
                    break;
                }
            }
            (seen, nm.best().cloned())
        };
        assert_eq!(run(true), run(false));
    }

    /// Driven a round at a time, argmin's swarm flies the positions it flies
    /// under its own executor and ends at the same best.
    #[test]
    fn a_swarm_in_rounds_is_argmins_swarm() {
        let population = || {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
            let particles: Vec<Particle<Vec<f64>, f64>> = (0..6)
                .map(|_| {
                    use rand::Rng;
                    let x: Vec<f64> = (0..3).map(|_| rng.random_range(0.0..1.0)).collect();
                    let v: Vec<f64> = (0..3).map(|_| rng.random_range(-0.5..0.5)).collect();
                    let c = rosenbrock(&x);
                    Particle::new(x, c, v)
                })
                .collect();
            (particles, rng)
        };
        let bounds = (vec![0.0; 3], vec![1.0; 3]);
        let (particles, rng) = population();
        let theirs = Executor::new(
            Noted::default(),
            ParticleSwarm::new(bounds.clone(), 6).with_rng_generator(rng),
        )
        .configure(|s| s.population(particles).max_iters(40))
        .run()
        .unwrap();
        let their_best = theirs.state().get_best_cost();
        let their_points = theirs.problem.problem.unwrap().0.into_inner().unwrap();

        let (particles, rng) = population();
        let mut swarm = Swarm::new(bounds, particles, rng).unwrap();
        let mut ours = Vec::new();
        for _ in 0..40 {
            let ask = swarm.ask();
            let costs: Vec<f64> = ask.iter().map(|(u, _)| rosenbrock(u)).collect();
            ours.extend(ask.into_iter().map(|(u, _)| u).zip(costs.iter().copied()));
            swarm.tell(costs).unwrap();
        }
        assert_eq!(ours.len(), 240);
        assert_eq!(ours, their_points);
        assert_eq!(swarm.best().unwrap().1, their_best);
    }
}
