//! CMA-ES (the covariance matrix adaptation evolution strategy), asked and
//! told like the other lock-step searches, and IPOP's restarts of it.
//! [`Cmaes`] is Hansen's (μ/μ_w, λ) strategy with cumulative step-size
//! adaptation and the rank-one and rank-μ covariance updates, with the
//! default constants and stopping tests of his tutorial ("The CMA Evolution
//! Strategy: A Tutorial", arXiv:1604.00772, Table 1 and appendix B.3). A
//! generation's λ candidates are one round, so they fly in full lanes.
//! [`Ipop`] restarts it with the population doubled each time (Auger and
//! Hansen, CEC 2005), each run from the next best point of a Latin
//! hypercube design: a larger population smooths a rugged cost and finds
//! the better basin more often, which is what the restarts are for.
//!
//! Written here rather than taken from the `cmaes` crate: that crate calls
//! the cost function itself, so its population cannot be scored with other
//! runs' candidates in one capped batch, nor stopped between rounds.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use quadtune_sim::mix_seed;

/// One CMA-ES run in [0, 1]^n (its candidates may step outside the box;
/// the search space clamps them and charges the distance).
#[derive(Debug, Clone)]
pub struct Cmaes {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    /// E||N(0, I)||.
    chi_n: f64,
    mean: DVector<f64>,
    sigma: f64,
    sigma0: f64,
    cov: DMatrix<f64>,
    /// C = B D^2 B^T.
    b: DMatrix<f64>,
    d: DVector<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    generation: usize,
    rng: Xoshiro256PlusPlus,
    /// The generation asked for: each candidate's standard-normal draw z
    /// and its point m + σ B D z.
    asked: Vec<(DVector<f64>, Vec<f64>)>,
    /// Each generation's best cost (for the stagnation tests).
    history: Vec<f64>,
    best: Option<(Vec<f64>, f64)>,
    stopped: Option<CmaesStop>,
    /// The next generation's cap ([`Self::ask`]).
    cap: f64,
}

/// Why a CMA-ES run ended by its own tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmaesStop {
    /// The generation's costs and the recent bests span less than the tolerance.
    TolFun,
    /// The recent generations' bests span less than the relative tolerance.
    TolHistFun,
    /// The distribution is smaller than the tolerance in every coordinate.
    TolX,
    /// The covariance matrix's condition number passed 1e14.
    Condition,
    /// Adding 0.1 σ along an axis, or 0.2 σ to a coordinate, moves the mean no more than rounding.
    NoEffect,
    /// The median of the last bests is no better than that of the ones before.
    Stagnation,
}

impl CmaesStop {
    /// The name Hansen's tutorial gives the test.
    pub fn name(self) -> &'static str {
        match self {
            CmaesStop::TolFun => "TolFun",
            CmaesStop::TolHistFun => "TolHistFun",
            CmaesStop::TolX => "TolX",
            CmaesStop::Condition => "ConditionCov",
            CmaesStop::NoEffect => "NoEffectAxis",
            CmaesStop::Stagnation => "Stagnation",
        }
    }
}

/// The stopping tolerances of a run, in the costs' units and the box's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// TolFun: range of costs below which a run has converged.
    pub fun: f64,
    /// TolX: σ times the distribution's widest coordinate below which it has.
    pub x: f64,
    /// TolHistFun, relative: the recent bests span less than this times
    /// their least magnitude (at least 1). On a rugged cost a run's
    /// generations never agree to TolFun, yet its best stops moving: then
    /// the budget is better spent on a restart.
    pub hist_fun: f64,
}

impl Cmaes {
    /// A run with `lambda` candidates a generation (at least 4), its mean at
    /// `mean`, step `sigma`, isotropic, drawing from `rng`.
    pub fn new(mean: &[f64], sigma: f64, lambda: usize, rng: Xoshiro256PlusPlus) -> Self {
        let n = mean.len();
        let nf = n as f64;
        let lambda = lambda.max(4);
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        Self {
            n,
            lambda,
            weights,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n: nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf)),
            mean: DVector::from_column_slice(mean),
            sigma,
            sigma0: sigma,
            cov: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            rng,
            asked: Vec::new(),
            history: Vec::new(),
            best: None,
            stopped: None,
            cap: f64::INFINITY,
        }
    }

    /// Candidates a generation.
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    /// The next generation's points, each with its cap: twice the μ-th
    /// best cost of the generation before (`+inf` for the first). Only the
    /// better half's ranks move the distribution, and a candidate over
    /// twice what the last generation's half reached is all but never in
    /// it; if fewer than μ come in under their caps, the weights go to
    /// those that did ([`Self::tell`]). A candidate that breaks a limit
    /// then flies few rollouts or none.
    pub fn ask(&mut self) -> Vec<(Vec<f64>, f64)> {
        if self.asked.is_empty() {
            let bd = &self.b * DMatrix::from_diagonal(&self.d);
            for _ in 0..self.lambda {
                let z = DVector::from_fn(self.n, |_, _| self.rng.sample::<f64, _>(StandardNormal));
                let x = &self.mean + self.sigma * (&bd * &z);
                self.asked.push((z, x.iter().copied().collect()));
            }
        }
        self.asked
            .iter()
            .map(|(_, x)| (x.clone(), self.cap))
            .collect()
    }

    /// Updates the distribution with the costs of the points [`Self::ask`]
    /// gave, in its order, then runs the stopping tests with `tolerances`.
    pub fn tell(&mut self, costs: &[f64], tolerances: Tolerances) {
        let asked = std::mem::take(&mut self.asked);
        assert_eq!(costs.len(), asked.len(), "one cost a candidate");
        let (n, nf) = (self.n, self.n as f64);
        let mut order: Vec<usize> = (0..asked.len()).collect();
        // NaN last, ties in the order asked: the same costs give the same update.
        order.sort_by(|&i, &j| {
            let key = |c: f64| if c.is_nan() { f64::INFINITY } else { c };
            key(costs[i]).total_cmp(&key(costs[j]))
        });
        let best = order[0];
        if self.best.as_ref().is_none_or(|b| costs[best] < b.1) {
            self.best = Some((asked[best].1.clone(), costs[best]));
        }
        self.history.push(costs[best]);
        self.generation += 1;

        // The weights of the better half, over those that came in under
        // their caps (all of them, but for a generation far worse than the last).
        let mu = self.weights.len();
        let scored = order[..mu]
            .iter()
            .filter(|&&i| costs[i].is_finite())
            .count();
        let weights: Vec<f64> = if scored == mu || scored == 0 {
            self.weights.clone()
        } else {
            let sum: f64 = self.weights[..scored].iter().sum();
            self.weights[..scored].iter().map(|w| w / sum).collect()
        };
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        self.cap = match costs[order[mu - 1]] {
            c if c.is_finite() => 2.0 * c.abs().max(1e-12),
            _ => f64::INFINITY,
        };

        // Weighted recombination, in z (for p_σ) and in y = B D z (for m, p_c, C).
        let mut z_w = DVector::zeros(n);
        for (w, &i) in weights.iter().zip(&order) {
            z_w += *w * &asked[i].0;
        }
        let bd = &self.b * DMatrix::from_diagonal(&self.d);
        let y_w = &bd * &z_w;
        self.mean += self.sigma * &y_w;

        let cs = self.c_sigma;
        self.p_sigma =
            (1.0 - cs) * &self.p_sigma + (cs * (2.0 - cs) * mu_eff).sqrt() * (&self.b * &z_w);
        let norm_ps = self.p_sigma.norm();
        let h_sigma = norm_ps / (1.0 - (1.0 - cs).powi(2 * self.generation as i32)).sqrt()
            < (1.4 + 2.0 / (nf + 1.0)) * self.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let cc = self.c_c;
        self.p_c = (1.0 - cc) * &self.p_c + h * (cc * (2.0 - cc) * mu_eff).sqrt() * &y_w;

        let mut rank_mu = DMatrix::zeros(n, n);
        for (w, &i) in weights.iter().zip(&order) {
            let y = &bd * &asked[i].0;
            rank_mu += *w * &y * y.transpose();
        }
        let decay = 1.0 - self.c_1 - self.c_mu + (1.0 - h) * self.c_1 * cc * (2.0 - cc);
        self.cov =
            decay * &self.cov + self.c_1 * &self.p_c * self.p_c.transpose() + self.c_mu * rank_mu;
        // Symmetric by construction; rounding is taken out before the decomposition.
        self.cov = 0.5 * (&self.cov + self.cov.transpose());

        self.sigma *= ((cs / self.d_sigma) * (norm_ps / self.chi_n - 1.0)).exp();
        // A flat generation: the better 70 % cost the same, so σ says nothing; widen it.
        let k = (0.7 * self.lambda as f64).ceil() as usize - 1;
        if costs[order[0]] == costs[order[k.min(order.len() - 1)]] {
            self.sigma *= (0.2 + cs / self.d_sigma).exp();
        }
        self.decompose();
        self.stopped = self.test(costs, &order, tolerances);
    }

    /// B and D from C; a matrix that is no longer positive definite (only
    /// by rounding) is put back to its diagonal.
    fn decompose(&mut self) {
        let eigen = SymmetricEigen::new(self.cov.clone());
        if eigen.eigenvalues.iter().all(|&e| e > 0.0 && e.is_finite()) {
            self.d = eigen.eigenvalues.map(f64::sqrt);
            self.b = eigen.eigenvectors;
        } else {
            let diag = self.cov.diagonal().map(|v| v.abs().max(1e-300));
            self.cov = DMatrix::from_diagonal(&diag);
            self.d = diag.map(f64::sqrt);
            self.b = DMatrix::identity(self.n, self.n);
        }
    }

    /// Hansen's stopping tests (tutorial, appendix B.3) after a generation.
    fn test(&self, costs: &[f64], order: &[usize], tol: Tolerances) -> Option<CmaesStop> {
        let (n, lambda) = (self.n as f64, self.lambda as f64);
        let window = 10 + (30.0 * n / lambda).ceil() as usize;
        let recent = &self.history[self.history.len().saturating_sub(window)..];
        let finite = |c: f64| if c.is_finite() { c } else { f64::MAX };
        let span = |costs: &mut dyn Iterator<Item = f64>| {
            costs
                .map(finite)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                    (lo.min(c), hi.max(c))
                })
        };
        if self.history.len() >= window {
            let (hlo, hhi) = span(&mut recent.iter().copied());
            let (glo, ghi) = span(&mut order.iter().map(|&i| costs[i]));
            if ghi.max(hhi) - glo.min(hlo) < tol.fun {
                return Some(CmaesStop::TolFun);
            }
            if hhi - hlo < tol.hist_fun * hlo.abs().max(1.0) {
                return Some(CmaesStop::TolHistFun);
            }
        }
        let widest = (0..self.n)
            .map(|i| self.cov[(i, i)].sqrt().max(self.p_c[i].abs()))
            .fold(0.0, f64::max);
        if self.sigma * widest < tol.x {
            return Some(CmaesStop::TolX);
        }
        let (dmax, dmin) = (self.d.max(), self.d.min());
        if dmin <= 0.0 || (dmax / dmin).powi(2) > 1e14 {
            return Some(CmaesStop::Condition);
        }
        let axis = self.generation % self.n;
        let along = 0.1 * self.sigma * self.d[axis] * self.b.column(axis);
        let coordinate = (0..self.n).any(|i| {
            let step = 0.2 * self.sigma * self.cov[(i, i)].sqrt();
            self.mean[i] + step == self.mean[i]
        });
        if (&self.mean + along) == self.mean || coordinate {
            return Some(CmaesStop::NoEffect);
        }
        // Stagnation: the median of the last 20 % of the bests (at least
        // 120 + 30 n / λ generations in) no better than the first 20 %'s.
        let least = 120 + (30.0 * n / lambda).ceil() as usize;
        let h = &self.history;
        if h.len() >= least {
            let span = (h.len() / 5).max(1);
            let median = |s: &[f64]| {
                let mut s = s.to_vec();
                s.sort_by(f64::total_cmp);
                s[s.len() / 2]
            };
            if median(&h[h.len() - span..]) >= median(&h[..span]) {
                return Some(CmaesStop::Stagnation);
            }
        }
        None
    }

    /// Why the run has stopped by its own tests, if it has.
    pub fn stopped(&self) -> Option<CmaesStop> {
        self.stopped
    }

    /// The best point and cost so far (replaced only by a strictly lower cost).
    pub fn best(&self) -> Option<&(Vec<f64>, f64)> {
        self.best.as_ref()
    }

    /// The current step size, relative to the start's.
    pub fn sigma_ratio(&self) -> f64 {
        self.sigma / self.sigma0
    }
}

/// IPOP-CMA-ES: runs of CMA-ES, each with twice the population of the one
/// before, from the best points of a Latin hypercube design of the box
/// (the best first, then the next best, ...), each drawing from its own
/// stream of `seed`. Starting from a design rather than the seed gains or
/// one uniform point: where the seed breaks a limit, the penalty's slope
/// leads a run along the limit's edge for hundreds of generations, while a
/// design of a few dozen points lands inside it at once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ipop {
    /// Seed of every run's random numbers.
    pub seed: u64,
    /// Stream of this search (an axis's own), so that axes draw apart.
    pub stream: u64,
    /// The first run's population.
    pub lambda0: usize,
    /// The runs' starting step, in the box's units.
    pub sigma0: f64,
    /// Points of the design the runs start from.
    pub design: usize,
    /// Stopping tolerances.
    pub tolerances: Tolerances,
}

impl Ipop {
    /// The defaults for a problem of `dim` coordinates: λ0 four times
    /// Hansen's 4 + 3 ln n (32 for five gains: at 8, or 16, runs on the
    /// flight suite's roll loop crept along a limit's edge and ended 5-10x
    /// over the best known from 3 seeds in 5; at 32 all five ended within
    /// 0.4 % of one another), σ0 = 0.3 of the box, a design of 12 n
    /// points, TolFun 1e-4, TolX 1e-5, TolHistFun 1e-3.
    pub fn new(seed: u64, stream: u64, dim: usize) -> Self {
        Self {
            seed,
            stream,
            lambda0: 4 * (4 + (3.0 * (dim.max(1) as f64).ln()).floor() as usize),
            sigma0: 0.3,
            design: 12 * dim.max(1),
            tolerances: Tolerances {
                fun: 1e-4,
                x: 1e-5,
                hist_fun: 1e-3,
            },
        }
    }

    /// The design: `self.design` points of [0, 1]^dim, one in each of as
    /// many equal strata of every coordinate (a Latin hypercube).
    pub fn design(&self, dim: usize) -> Vec<Vec<f64>> {
        let mut rng =
            Xoshiro256PlusPlus::seed_from_u64(mix_seed(self.seed, 0x6c68_7364 + self.stream, 0));
        let n = self.design;
        let mut points = vec![vec![0.0; dim]; n];
        for i in 0..dim {
            let mut strata: Vec<usize> = (0..n).collect();
            // Fisher-Yates, so that the design is the seed's alone.
            for k in (1..n).rev() {
                strata.swap(k, rng.random_range(0..=k));
            }
            for (p, s) in points.iter_mut().zip(strata) {
                p[i] = (s as f64 + rng.random_range(0.0..1.0)) / n as f64;
            }
        }
        points
    }

    /// Run `restart` (0 the first), from `mean`, with λ0 2^restart.
    pub fn run(&self, restart: usize, mean: &[f64]) -> Cmaes {
        let rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(
            self.seed,
            0x6970_6f70 + self.stream,
            restart as u64,
        ));
        let lambda = self.lambda0 << restart.min(16);
        Cmaes::new(mean, self.sigma0, lambda, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_to_end(mut es: Cmaes, f: impl Fn(&[f64]) -> f64, generations: usize) -> Cmaes {
        let tol = Tolerances {
            fun: 1e-12,
            x: 1e-12,
            hist_fun: 0.0,
        };
        for _ in 0..generations {
            let costs: Vec<f64> = es.ask().iter().map(|(x, _)| f(x)).collect();
            es.tell(&costs, tol);
            if es.stopped().is_some() {
                break;
            }
        }
        es
    }

    /// On an ill-conditioned rotated ellipsoid (condition 1e6), CMA-ES
    /// learns the covariance and reaches the optimum to 1e-10, which a
    /// fixed isotropic step could not in the same generations.
    #[test]
    fn cmaes_solves_a_rotated_ellipsoid() {
        let n = 5;
        let target = [0.3, 0.7, 0.5, 0.2, 0.6];
        let f = |x: &[f64]| {
            // Rotate by a fixed mixing (sums of neighbours), then weight 10^(6 i/(n-1)).
            (0..n)
                .map(|i| {
                    let r = (x[i] - target[i]) + 0.5 * (x[(i + 1) % n] - target[(i + 1) % n]);
                    10f64.powf(6.0 * i as f64 / (n - 1) as f64) * r * r
                })
                .sum::<f64>()
        };
        let rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let es = run_to_end(Cmaes::new(&[0.5; 5], 0.3, 10, rng), f, 2000);
        let (x, c) = es.best().unwrap().clone();
        assert!(c < 1e-10, "cost {c} at {x:?}");
        for (a, b) in x.iter().zip(target) {
            assert!((a - b).abs() < 1e-5, "{x:?}");
        }
        // The learned axes' lengths span the problem's conditioning (1e3 in D).
        assert!(es.d.max() / es.d.min() > 100.0, "{}", es.d);
    }

    /// The same seed and costs give the same run; another seed another.
    #[test]
    fn a_run_is_its_seed() {
        let f = |x: &[f64]| x.iter().map(|v| (v - 0.4).powi(2)).sum::<f64>();
        let make = |s| Cmaes::new(&[0.5; 3], 0.2, 8, Xoshiro256PlusPlus::seed_from_u64(s));
        let a = run_to_end(make(1), f, 30);
        let b = run_to_end(make(1), f, 30);
        let c = run_to_end(make(2), f, 30);
        assert_eq!(a.best(), b.best());
        assert_ne!(a.best(), c.best());
    }

    /// A flat cost stops the run by TolFun once its window has passed, not before.
    #[test]
    fn a_flat_cost_stops_by_tolfun() {
        let mut es = Cmaes::new(&[0.5; 5], 0.3, 12, Xoshiro256PlusPlus::seed_from_u64(9));
        let tol = Tolerances {
            fun: 1e-4,
            x: 0.0,
            hist_fun: 0.0,
        };
        let window = 10 + (30.0 * 5.0 / 12.0f64).ceil() as usize;
        for g in 1..=window {
            let k = es.ask().len();
            es.tell(&vec![1.0; k], tol);
            let expect = (g >= window).then_some(CmaesStop::TolFun);
            assert_eq!(es.stopped(), expect, "generation {g}");
        }
    }

    /// A run whose best has stopped moving while its generations still
    /// spread (a rugged cost) stops by TolHistFun once its window has
    /// passed; TolFun, which the spread keeps off, does not fire.
    #[test]
    fn a_best_that_stopped_moving_stops_by_tolhistfun() {
        let mut es = Cmaes::new(&[0.5; 5], 0.3, 12, Xoshiro256PlusPlus::seed_from_u64(4));
        let tol = Tolerances {
            fun: 1e-4,
            x: 0.0,
            hist_fun: 1e-3,
        };
        let window = 10 + (30.0 * 5.0 / 12.0f64).ceil() as usize;
        for g in 1..=window {
            let k = es.ask().len();
            let costs: Vec<f64> = (0..k).map(|i| 5.0 + i as f64).collect();
            es.tell(&costs, tol);
            let expect = (g >= window).then_some(CmaesStop::TolHistFun);
            assert_eq!(es.stopped(), expect, "generation {g}");
        }
    }

    /// IPOP doubles the population each restart, each run from the mean
    /// it is given; its design has one point in each stratum of every
    /// coordinate.
    #[test]
    fn ipop_doubles_its_population_and_its_design_is_a_latin_hypercube() {
        let ipop = Ipop::new(5, 0, 5);
        assert_eq!(ipop.lambda0, 4 * (4 + 4));
        let start = [0.1, 0.2, 0.3, 0.4, 0.5];
        let runs: Vec<Cmaes> = (0..4).map(|r| ipop.run(r, &start)).collect();
        let lambdas: Vec<usize> = runs.iter().map(Cmaes::lambda).collect();
        assert_eq!(lambdas, [32, 64, 128, 256]);
        assert!(runs.iter().all(|r| r.mean.as_slice() == start));
        let design = ipop.design(5);
        assert_eq!(design.len(), 60);
        for i in 0..5 {
            let mut strata: Vec<usize> = design.iter().map(|p| (p[i] * 60.0) as usize).collect();
            strata.sort_unstable();
            assert_eq!(strata, (0..60).collect::<Vec<_>>(), "coordinate {i}");
        }
        assert_eq!(design, ipop.design(5));
        assert_ne!(design, Ipop::new(6, 0, 5).design(5));
    }
}
