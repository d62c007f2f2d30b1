//! PID design by convex-concave optimisation (Hast, Astrom, Bernhardsson and
//! Boyd, "PID design by convex-concave optimization", ECC 2013): on a
//! frequency grid, maximise the integral gain ki (the integrated error after
//! a load step is 1/ki) subject to |S| <= Ms, |T| <= Mt and |C S| <= Mks. The
//! loop L = P C is affine in (kp, ki, kd) for a fixed derivative filter N;
//! each iteration replaces the non-convex "stay outside a circle" constraints
//! by their tangent half-planes at the previous iterate (an inner
//! approximation, so every iterate stays feasible) and solves the resulting
//! SOCP with Clarabel, accepting only a `Solved` answer.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::Complex;
use quadtune_sim::PidGains;

/// The limits a design must meet.
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct ConvexLimits {
    /// max |S| ([`Self::DEFAULT_MS`] unless asked).
    pub ms: f64,
    /// max |T| ([`Self::DEFAULT_MT`] unless asked; must exceed 1).
    pub mt: f64,
    /// max |C S|, the gain from measurement noise to the actuator.
    pub mks: f64,
}

impl ConvexLimits {
    /// The |S| limit of a design when none is asked for (a modulus margin
    /// of 1/1.4 = 0.71, well inside the 2.0 that the tuning enforces).
    pub const DEFAULT_MS: f64 = 1.4;
    /// The |T| limit of a design when none is asked for.
    pub const DEFAULT_MT: f64 = 1.3;
}

/// Why a design could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConvexError {
    /// Neither the start gains, scaled down, nor any point of the fallback grid meet the limits.
    #[error(
        "no feasible start: the seed gains scaled down to 1e-3, and a grid of Kp, Kd from 1e-4 to 1e3, all violate Ms/Mt/Mks or are unstable"
    )]
    NoFeasibleStart,
    /// The limits themselves are impossible.
    #[error("{0}")]
    BadLimits(String),
}

/// A finished design.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexDesign {
    /// The designed gains (b, c and N as the start's).
    pub gains: PidGains,
    /// The feasible start it iterated from.
    pub start: PidGains,
    /// The factor the seed gains were scaled by to make the start feasible
    /// (0 when the start came from the fallback grid).
    pub start_scale: f64,
    /// Iterations accepted.
    pub iterations: usize,
    /// Clarabel solves (accepted or not).
    pub solves: usize,
    /// Why it stopped.
    pub termination: String,
    /// Wall time [s].
    pub elapsed_s: f64,
}

/// What a gain file records of a convex design (no wall time: files are
/// reproducible byte for byte).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ConvexReport {
    /// The limits designed for.
    pub limits: ConvexLimits,
    /// The designed integral gain.
    pub ki: f64,
    /// The start's scale factor on the seed gains.
    pub start_scale: f64,
    /// Iterations accepted.
    pub iterations: usize,
    /// Clarabel solves.
    pub solves: usize,
    /// Why it stopped.
    pub termination: String,
    /// Wall time [s] (not written to files).
    #[serde(skip)]
    pub elapsed_s: f64,
}

impl ConvexDesign {
    /// The record of this design under `limits`.
    pub fn report(&self, limits: ConvexLimits) -> ConvexReport {
        ConvexReport {
            limits,
            ki: self.gains.ki,
            start_scale: self.start_scale,
            iterations: self.iterations,
            solves: self.solves,
            termination: self.termination.clone(),
            elapsed_s: self.elapsed_s,
        }
    }
}

/// The default |C S| limit of an axis: the actuator's range about hover
/// divided by 0.01 (rad or m), so that a measurement disturbance of that size
/// asks for at most the whole range.
pub fn default_mks(vehicle: &quadtune_sim::Vehicle, axis: quadtune_sim::Axis) -> f64 {
    use quadtune_sim::Axis;
    let w0 = vehicle.hover_omega_rad_s().powi(2);
    let headroom = (w0 - vehicle.omega_min_rad_s.powi(2)).min(vehicle.omega_max_rad_s.powi(2) - w0);
    let per_unit = match axis {
        Axis::Roll | Axis::Pitch => vehicle.thrust_coeff * vehicle.arm_length_m,
        Axis::Yaw => vehicle.drag_coeff,
        Axis::Altitude => vehicle.thrust_coeff,
    };
    4.0 * per_unit * headroom / 0.01
}

/// One grid point: P(jw) and the coefficient vectors of C and L in (kp, ki, kd).
struct Point {
    c: [Complex<f64>; 3],
    l: [Complex<f64>; 3],
}

fn dot(a: &[Complex<f64>; 3], x: &[f64; 3]) -> Complex<f64> {
    a[0] * x[0] + a[1] * x[1] + a[2] * x[2]
}

/// The design problem on a grid.
pub struct ConvexProblem<'a> {
    points: Vec<Point>,
    n: f64,
    limits: ConvexLimits,
    /// Upper bounds on (kp, ki, kd); 0 removes a term.
    upper: [f64; 3],
    stable: &'a dyn Fn(&PidGains) -> bool,
}

/// Each iteration may grow a gain at most this many times (the trust region).
const TRUST: f64 = 4.0;

/// Relative slack allowed when checking a limit, for solver rounding.
const CHECK_SLACK: f64 = 1e-7;

impl<'a> ConvexProblem<'a> {
    /// The problem for plant `plant` on frequencies `grid`, filter `n`, with
    /// `stable` the closed-loop check the frequency constraints cannot make.
    pub fn new(
        plant: &dyn Fn(f64) -> Complex<f64>,
        n: f64,
        grid: &[f64],
        limits: ConvexLimits,
        upper: [f64; 3],
        stable: &'a dyn Fn(&PidGains) -> bool,
    ) -> Result<Self, ConvexError> {
        if !(limits.ms > 1.0 && limits.mt > 1.0 && limits.mks > 0.0) {
            return Err(ConvexError::BadLimits(format!(
                "need Ms > 1, Mt > 1 and Mks > 0, got Ms {}, Mt {}, Mks {}",
                limits.ms, limits.mt, limits.mks
            )));
        }
        let points = grid
            .iter()
            .map(|&w| {
                let s = Complex::new(0.0, w);
                let c = [Complex::new(1.0, 0.0), 1.0 / s, n * s / (s + n)];
                let p = plant(w);
                Point {
                    l: c.map(|ci| ci * p),
                    c,
                }
            })
            .collect();
        Ok(Self {
            points,
            n,
            limits,
            upper,
            stable,
        })
    }

    fn gains(&self, x: &[f64; 3], like: &PidGains) -> PidGains {
        PidGains {
            kp: x[0],
            ki: x[1],
            kd: x[2],
            n: self.n,
            ..*like
        }
    }

    /// Whether `x` meets every limit on the grid and the loop is stable.
    pub fn feasible(&self, x: &[f64; 3], like: &PidGains) -> bool {
        let (rt, ct) = t_circle(self.limits.mt);
        x.iter()
            .zip(&self.upper)
            .all(|(v, u)| *v >= 0.0 && *v <= *u * (1.0 + CHECK_SLACK))
            && self.points.iter().all(|p| {
                let l = dot(&p.l, x);
                let one_plus = (1.0 + l).norm();
                one_plus * self.limits.ms >= 1.0 - CHECK_SLACK
                    && (l - ct).norm() >= rt * (1.0 - CHECK_SLACK)
                    && dot(&p.c, x).norm() <= self.limits.mks * one_plus * (1.0 + CHECK_SLACK)
            })
            && (self.stable)(&self.gains(x, like))
    }

    /// Designs from `seed` (scaled down until feasible), at most `max_iterations`.
    pub fn design(
        &self,
        seed: &PidGains,
        max_iterations: usize,
    ) -> Result<ConvexDesign, ConvexError> {
        let clock = Instant::now();
        let clip = |x: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| x[i].min(self.upper[i])) };
        let (x0, scale) = self
            .feasible_start(seed)
            .ok_or(ConvexError::NoFeasibleStart)?;
        let mut x = x0;
        let start = self.gains(&x, seed);
        let (mut iterations, mut solves) = (0, 0);
        let mut termination = format!("iteration limit ({max_iterations})");
        while iterations < max_iterations {
            solves += 1;
            let (status, next) = self.solve_linearised(&x);
            if status != SolverStatus::Solved {
                termination = format!("clarabel: {status:?}; kept the last solved iterate");
                break;
            }
            let next = clip(next.map(|v| v.max(0.0)));
            if !self.feasible(&next, seed) {
                termination =
                    "the new iterate failed the grid or stability check; kept the last".into();
                break;
            }
            let gain = next[1] - x[1];
            x = next;
            iterations += 1;
            if gain <= 1e-7 * x[1].abs().max(1e-12) {
                termination = "converged: ki stopped growing".into();
                break;
            }
        }
        Ok(ConvexDesign {
            gains: self.gains(&x, seed),
            start,
            start_scale: scale,
            iterations,
            solves,
            termination,
            elapsed_s: clock.elapsed().as_secs_f64(),
        })
    }

    /// The seed gains if they meet the limits, else the seed scaled down (by
    /// 0.8^k, to 1e-3), else the feasible point of a log grid over Kp and Kd
    /// (1e-4 .. 1e3, with Ki = 1e-3 Kp) with the largest Ki; and the scale.
    fn feasible_start(&self, seed: &PidGains) -> Option<([f64; 3], f64)> {
        let clip = |x: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| x[i].min(self.upper[i])) };
        let mut scale = 1.0;
        while scale > 1e-3 {
            let x = clip([seed.kp * scale, seed.ki * scale, seed.kd * scale]);
            if self.feasible(&x, seed) {
                return Some((x, scale));
            }
            scale *= 0.8;
        }
        let steps = 36;
        let at = |i: usize| 10f64.powf(-4.0 + 7.0 * i as f64 / (steps - 1) as f64);
        let mut best: Option<[f64; 3]> = None;
        for i in 0..steps {
            for j in 0..steps {
                let (kp, kd) = (at(i), at(j));
                let x = clip([kp, 1e-3 * kp, kd]);
                if best.is_none_or(|b| x[1] > b[1]) && self.feasible(&x, seed) {
                    best = Some(x);
                }
            }
        }
        best.map(|x| (x, 0.0))
    }

    /// One SOCP: maximise ki with the circle constraints replaced by their
    /// tangents at `xk`. Rows (A x + s = b): per point, |S| and |T| half-planes
    /// (nonnegative cone) and |C S| as a 3-dimensional second-order cone; then
    /// the bounds 0 <= x <= upper.
    fn solve_linearised(&self, xk: &[f64; 3]) -> (SolverStatus, [f64; 3]) {
        let (rt, ct) = t_circle(self.limits.mt);
        // Solve in y = x / scale, each variable near 1, inside a trust region
        // 0 <= y <= TRUST: the gains span decades, and Clarabel stalls on
        // the unscaled problem.
        let biggest = xk.iter().fold(0.0f64, |m, v| m.max(*v)).max(1e-9);
        let scale: [f64; 3] = std::array::from_fn(|j| xk[j].max(1e-6 * biggest));
        let scaled = |a: [Complex<f64>; 3]| -> [Complex<f64>; 3] {
            std::array::from_fn(|j| a[j] * scale[j])
        };
        // Each block of rows (one half-plane, or one cone's three rows) is
        // divided by its largest coefficient: at low frequency |L| reaches 1e6
        // and more, and Clarabel wants rows of similar size.
        let mut half_planes: Vec<([f64; 3], f64)> = Vec::new();
        let mut socs: Vec<[([f64; 3], f64); 3]> = Vec::new();
        for p in &self.points {
            let z = 1.0 + dot(&p.l, xk);
            let u = z.conj() / z.norm();
            let (l, c) = (scaled(p.l), scaled(p.c));
            // Re(u (1 + L)) >= 1/Ms  <=>  -Re(u a) y <= Re(u) - 1/Ms
            half_planes.push((l.map(|a| -(u * a).re), u.re - 1.0 / self.limits.ms));
            // Re(v (L - cT)) >= rT  <=>  -Re(v a) y <= -rT - Re(v) cT
            let w = dot(&p.l, xk) - ct;
            let v = w.conj() / w.norm();
            half_planes.push((l.map(|a| -(v * a).re), -rt - v.re * ct));
            // (Mks Re(u (1 + L)), Re C, Im C) in the second-order cone.
            socs.push([
                (
                    l.map(|a| -self.limits.mks * (u * a).re),
                    self.limits.mks * u.re,
                ),
                (c.map(|c| -c.re), 0.0),
                (c.map(|c| -c.im), 0.0),
            ]);
        }
        // Gains bounded to 0 are not variables: an equality squeezed between
        // two inequalities leaves an interior-point method no interior.
        let active: Vec<usize> = (0..3).filter(|&j| self.upper[j] > 0.0).collect();
        for &j in &active {
            let mut e = [0.0; 3];
            e[j] = -1.0;
            half_planes.push((e, 0.0)); // y_j >= 0
            e[j] = 1.0;
            half_planes.push((e, (self.upper[j] / scale[j]).min(TRUST))); // upper bound and trust region
        }
        let size = |r: &[f64; 3]| r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let (mut rows, mut cols, mut vals, mut b) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut push = |coef: [f64; 3], rhs: f64, by: f64| {
            let r = b.len();
            for (k, &j) in active.iter().enumerate() {
                if coef[j] != 0.0 {
                    rows.push(r);
                    cols.push(k);
                    vals.push(coef[j] / by);
                }
            }
            b.push(rhs / by);
        };
        for (coef, rhs) in &half_planes {
            let by = size(coef).max(1e-300);
            push(*coef, *rhs, by);
        }
        let mut cones = vec![SupportedConeT::NonnegativeConeT(half_planes.len())];
        for block in &socs {
            let by = block
                .iter()
                .map(|(r, _)| size(r))
                .fold(0.0f64, f64::max)
                .max(1e-300);
            for (coef, rhs) in block {
                push(*coef, *rhs, by);
            }
            cones.push(SupportedConeT::SecondOrderConeT(3));
        }
        let row = b.len();
        let nv = active.len();
        if !active.contains(&1) {
            return (SolverStatus::Solved, *xk); // nothing to maximise
        }
        let a = CscMatrix::new_from_triplets(row, nv, rows, cols, vals);
        let p = CscMatrix::new(nv, nv, vec![0; nv + 1], vec![], vec![]);
        let q: Vec<f64> = active
            .iter()
            .map(|&j| if j == 1 { -1.0 } else { 0.0 })
            .collect();
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .expect("valid clarabel settings");
        match DefaultSolver::new(&p, &q, &a, &b, &cones, settings) {
            Ok(mut solver) => {
                solver.solve();
                let y = &solver.solution.x;
                let mut x = [0.0; 3];
                for (k, &j) in active.iter().enumerate() {
                    x[j] = y[k] * scale[j];
                }
                (solver.solution.status, x)
            }
            Err(_) => (SolverStatus::NumericalError, *xk),
        }
    }
}

/// The |T| <= Mt circle, |L - cT| >= rT: radius Mt/(Mt^2 - 1), centre -Mt^2/(Mt^2 - 1).
fn t_circle(mt: f64) -> (f64, f64) {
    let d = mt * mt - 1.0;
    (mt / d, -mt * mt / d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::margins::{FrequencyGrid, margins};

    fn first_order(w: f64) -> Complex<f64> {
        1.0 / Complex::new(1.0, w)
    }

    /// Ms of I control k/s on 1/(s+1), on a dense grid.
    fn ms_of_integral(k: f64) -> f64 {
        margins(&FrequencyGrid::log(1e-3, 1e3, 2000), |w| {
            let s = Complex::new(0.0, w);
            k / (s * (s + 1.0))
        })
        .ms
    }

    #[test]
    fn integral_control_of_a_first_order_plant_lands_on_the_ms_circle() {
        // Independent answer: the largest k with Ms(k) <= 1.4, by bisection.
        let (mut lo, mut hi) = (0.01, 10.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if ms_of_integral(mid) <= 1.4 {
                lo = mid
            } else {
                hi = mid
            }
        }
        let stable = |_: &PidGains| true;
        let grid = FrequencyGrid::log(1e-3, 1e3, 200).w;
        let limits = ConvexLimits {
            ms: 1.4,
            mt: 10.0,
            mks: 1e6,
        };
        let problem =
            ConvexProblem::new(&first_order, 100.0, &grid, limits, [0.0, 1e6, 0.0], &stable)
                .unwrap();
        let d = problem.design(&PidGains::new(0.0, 0.05, 0.0), 200).unwrap();
        assert!(
            (d.gains.ki - lo).abs() < 2e-3 * lo,
            "{} vs {lo} ({})",
            d.gains.ki,
            d.termination
        );
        assert!(d.solves >= 2 && d.gains.kp == 0.0 && d.gains.kd == 0.0);
    }

    #[test]
    fn pi_design_meets_its_limits_on_a_ten_times_finer_grid() {
        let stable = |_: &PidGains| true;
        let grid = FrequencyGrid::log(1e-2, 1e2, 25).w;
        let limits = ConvexLimits {
            ms: 1.4,
            mt: 1.3,
            mks: 3.0,
        };
        let problem =
            ConvexProblem::new(&first_order, 100.0, &grid, limits, [1e6, 1e6, 0.0], &stable)
                .unwrap();
        let d = problem.design(&PidGains::new(0.2, 0.2, 0.0), 200).unwrap();
        let g = d.gains;
        let fine = FrequencyGrid::log(1e-2, 1e2, 250);
        let l = |w: f64| {
            let s = Complex::new(0.0, w);
            (g.kp + g.ki / s) * first_order(w)
        };
        let m = margins(&fine, l);
        assert!(
            m.ms <= 1.4 * 1.002 && m.mt <= 1.3 * 1.002,
            "Ms {} Mt {}",
            m.ms,
            m.mt
        );
        let ks = fine.w.iter().map(|&w| {
            let s = Complex::new(0.0, w);
            ((g.kp + g.ki / s) / (1.0 + l(w))).norm()
        });
        assert!(ks.fold(0.0, f64::max) <= 3.0 * 1.002);
        assert!(g.ki > 0.2, "improved on the start: {}", g.ki);
    }

    #[test]
    fn impossible_limits_are_refused() {
        let stable = |_: &PidGains| true;
        let limits = ConvexLimits {
            ms: 0.9,
            mt: 1.3,
            mks: 3.0,
        };
        assert!(
            ConvexProblem::new(&first_order, 100.0, &[1.0], limits, [1.0; 3], &stable).is_err()
        );
    }
}
