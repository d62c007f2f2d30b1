//! The mixer (paper eqs. 27-30): turns the commanded generalised forces
//! U1c..U4c into rotor speed commands, clamped to the motors' range, and
//! reports what the clamped speeds deliver so the loops can stop winding
//! up. On a flight stack's allocator (spec 7a) it is PX4's instead: the
//! normalised commands through [`Allocation`] and the motor map.

use std::ops::{Add, Mul, Sub};

use crate::allocation::Allocation;
use crate::controller::ControllerSettings;
use crate::lanes::{self, Lanes, Mask};
use crate::motors::ForceMap;
use crate::structure::Structure;
use crate::vehicle::Vehicle;

/// How the commanded forces become rotor speed commands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// Eqs. 27-30 as printed: the inverse of eqs. 23-26.
    Paper {
        inv_4b: f64,
        inv_4bl: f64,
        inv_4d: f64,
    },
    /// The inverse of a general force map, `W_i = sum_j inv[i][j] U_j`.
    General { inv: [[f64; 4]; 4] },
    /// PX4's allocator on normalised commands, then its motor map.
    Px4 {
        allocation: Allocation,
        omega_min: f64,
        omega_span: f64,
    },
}

/// Inverts the nominal vehicle's force map (eqs. 27-30, or its rotors')
/// and clamps to [Omega_min, Omega_max]; or, for a cascade on a flight
/// stack's allocator, mixes normalised commands as PX4 does (spec 7a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    kind: Kind,
    forces: ForceMap,
    w_min: f64,
    w_max: f64,
    /// [`Mixer::hover_command`].
    hover: f64,
}

/// What the mixer commands and what that delivers (`T` is `f64`, or
/// [`Lanes`] for a batch).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MixerOutput<T = f64, M = bool> {
    /// Rotor speed commands Omega_i,cmd [rad/s].
    pub omega_cmd: [T; 4],
    /// What the clamped commands give back, in the units of the command
    /// (generalised forces by eqs. 23-26, or PX4's normalised controls).
    pub delivered: [T; 4],
    /// Whether any rotor command was clamped.
    pub clamped: M,
}

impl Mixer {
    /// The mixer of `vehicle` (the controller's nominal model) on
    /// generalised forces: the inverse of its force map (for a singular
    /// one, which a scenario refuses, the least-squares pseudo-inverse).
    pub fn new(vehicle: &Vehicle) -> Self {
        let forces = ForceMap::of(vehicle);
        let kind = match forces {
            ForceMap::Paper(r) => Kind::Paper {
                inv_4b: 1.0 / (4.0 * r.b),
                inv_4bl: 1.0 / (4.0 * r.bl),
                inv_4d: 1.0 / (4.0 * r.d),
            },
            ForceMap::General(g) => Kind::General { inv: inverse(&g) },
        };
        Self {
            kind,
            forces,
            w_min: vehicle.omega_min_rad_s.powi(2),
            w_max: vehicle.omega_max_rad_s.powi(2),
            hover: vehicle.mass_kg * vehicle.gravity_m_s2,
        }
    }

    /// The mixer a controller of `structure` flies on `vehicle` with
    /// `settings`: PX4's allocation and motor map for a cascade on a suite
    /// that gives `controller.allocation`, else [`Mixer::new`]'s (the
    /// one-loop PID outputs generalised forces, which the vehicle's own
    /// rotors invert).
    pub fn of(vehicle: &Vehicle, settings: &ControllerSettings, structure: Structure) -> Self {
        let mut mixer = Self::new(vehicle);
        if let (Structure::Cascade, Some(a)) = (structure, &settings.allocation) {
            let (lo, hi) = settings.motor_range(vehicle);
            mixer.kind = Kind::Px4 {
                allocation: *a.allocation(),
                omega_min: lo,
                omega_span: hi - lo,
            };
            mixer.hover = mixer.px4_hover(mixer.hover);
        }
        mixer
    }

    /// Whether this mixer takes PX4's normalised controls.
    pub fn is_normalised(&self) -> bool {
        matches!(self.kind, Kind::Px4 { .. })
    }

    /// The collective command that holds the vehicle the mixer was built
    /// on (the nominal one) in hover: its weight m g [N], or for PX4's
    /// allocation the normalised thrust at which the rotors, all commanded
    /// alike by the thrust column, carry it (what PX4's hover thrust
    /// estimator converges to).
    pub fn hover_command(&self) -> f64 {
        self.hover
    }

    /// The collective command under which this mixer's rotors, commanded
    /// with no torque, carry `plant` (another vehicle than the one it was
    /// built on: a Monte Carlo draw), by bisection up to twice the
    /// nominal's; what a hover thrust estimator converges to on it.
    pub fn hover_command_on(&self, plant: &Vehicle) -> f64 {
        let forces = ForceMap::of(plant);
        let weight = plant.mass_kg * plant.gravity_m_s2;
        let thrust = |t: f64| {
            let w = self.mix(&[t, 0.0, 0.0, 0.0]).omega_cmd.map(|o| o * o);
            forces.generalised_forces(&w)[0]
        };
        // The thrust does not fall as the collective grows.
        bisect_rising(thrust, weight, 2.0 * self.hover)
    }

    /// The normalised thrust of [`Mixer::hover_command`] on PX4's
    /// allocation, by bisection (`weight` itself for a force mixer).
    fn px4_hover(&self, weight: f64) -> f64 {
        let Kind::Px4 {
            allocation,
            omega_min,
            omega_span,
        } = &self.kind
        else {
            return weight;
        };
        let column = allocation.matrix().map(|row| row[3]);
        let thrust = |t: f64| {
            let w = column.map(|m| (omega_min + omega_span * t * m).powi(2));
            self.forces.generalised_forces(&w)[0]
        };
        // The thrust grows with t on [0, 1] (omega_min >= 0).
        bisect_rising(thrust, weight, 1.0)
    }

    /// Squared rotor speeds before clamping, for commanded
    /// `u = [U1c, U2c, U3c, U4c]` (eqs. 27-30, or the general inverse; for
    /// PX4's allocation the pseudo-inverse's actuator setpoints).
    #[inline(always)]
    pub fn unclamped<T>(&self, u: &[T; 4]) -> [T; 4]
    where
        T: Copy + Add<Output = T> + Sub<Output = T> + Mul<f64, Output = T>,
    {
        match &self.kind {
            Kind::Paper {
                inv_4b,
                inv_4bl,
                inv_4d,
            } => {
                let t = u[0] * *inv_4b;
                let r = u[1] * *inv_4bl;
                let p = u[2] * *inv_4bl;
                let y = u[3] * *inv_4d;
                [t + r + p - y, t - r + p + y, t - r - p - y, t + r - p + y]
            }
            Kind::General { inv } => {
                inv.map(|row| u[0] * row[0] + u[1] * row[1] + u[2] * row[2] + u[3] * row[3])
            }
            Kind::Px4 { allocation, .. } => {
                let m = allocation.matrix();
                m.map(|row| u[1] * row[0] + u[2] * row[1] + u[3] * row[2] + u[0] * row[3])
            }
        }
    }

    /// Mixes, clamps and reports the delivered generalised forces.
    #[inline]
    pub fn mix(&self, u: &[f64; 4]) -> MixerOutput {
        let out = self.mix_lanes(&u.map(|v| Lanes([v])));
        MixerOutput {
            omega_cmd: out.omega_cmd.map(|w| w.0[0]),
            delivered: out.delivered.map(|d| d.0[0]),
            clamped: out.clamped[0],
        }
    }

    /// [`Mixer::mix`] of each lane.
    #[inline(always)]
    pub fn mix_lanes<const L: usize>(&self, u: &[Lanes<L>; 4]) -> MixerOutput<Lanes<L>, Mask<L>> {
        if let Kind::Px4 {
            allocation,
            omega_min,
            omega_span,
        } = &self.kind
        {
            return px4_mix(allocation, *omega_min, *omega_span, u);
        }
        let mut w = self.unclamped(u);
        let mut clamped = [false; L];
        for wi in &mut w {
            // `clamp` would pass a NaN through; max/min map it to the bounds.
            let c = wi
                .max(Lanes::splat(self.w_min))
                .min(Lanes::splat(self.w_max));
            clamped = lanes::or(clamped, c.test(*wi, |a, b| a != b));
            *wi = c;
        }
        let forces = self.forces.generalised_forces(&w);
        let mut delivered = *u;
        for g in 0..4 {
            delivered[g] = Lanes::select(clamped, forces[g], u[g]);
        }
        MixerOutput {
            omega_cmd: [w[0].sqrt(), w[1].sqrt(), w[2].sqrt(), w[3].sqrt()],
            delivered,
            clamped,
        }
    }
}

/// PX4's allocation of normalised `[thrust, roll, pitch, yaw]`, its motor
/// map `omega_min + omega_span u`, and what the allocated setpoints deliver.
#[inline(always)]
fn px4_mix<const L: usize>(
    allocation: &Allocation,
    omega_min: f64,
    omega_span: f64,
    u: &[Lanes<L>; 4],
) -> MixerOutput<Lanes<L>, Mask<L>> {
    let c = [u[1], u[2], u[3], u[0]];
    let raw = allocation.unclamped(&c);
    let mut clamped = [false; L];
    for r in &raw {
        let inside = r.max(Lanes::splat(0.0)).min(Lanes::splat(1.0));
        clamped = lanes::or(clamped, inside.test(*r, |a, b| a != b));
    }
    let set = allocation.allocate(&c);
    let back = allocation.delivered(&set);
    let delivered = [back[3], back[0], back[1], back[2]];
    MixerOutput {
        omega_cmd: set.map(|s| s * omega_span + Lanes::splat(omega_min)),
        delivered: std::array::from_fn(|g| Lanes::select(clamped, delivered[g], u[g])),
        clamped,
    }
}

/// The inverse of a force map: the closed form `1 / (4 g_ji)` when every
/// row's entries are equal in magnitude and the rows are orthogonal (a
/// symmetric frame, the paper's among them, whose mixer is then eqs. 27-30
/// bit for bit), else by LU, else (singular) the pseudo-inverse.
fn inverse(g: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let even = g
        .iter()
        .all(|row| row.iter().all(|v| v.abs() == row[0].abs() && *v != 0.0));
    let orthogonal =
        (0..4).all(|a| (a + 1..4).all(|b| (0..4).map(|i| g[a][i] * g[b][i]).sum::<f64>() == 0.0));
    if even && orthogonal {
        return std::array::from_fn(|i| std::array::from_fn(|j| 1.0 / (4.0 * g[j][i])));
    }
    let m = nalgebra::Matrix4::from_fn(|j, i| g[j][i]);
    let inv = invertible(g)
        .then(|| m.try_inverse())
        .flatten()
        .unwrap_or_else(|| {
            m.pseudo_inverse(1e-12)
                .unwrap_or_else(|_| nalgebra::Matrix4::zeros())
        });
    std::array::from_fn(|i| std::array::from_fn(|j| inv[(i, j)]))
}

/// Whether a force map has an inverse worth flying: its smallest singular
/// value above 1e-9 of its largest (rotors that can thrust, roll, pitch and
/// yaw apart).
pub fn invertible(g: &[[f64; 4]; 4]) -> bool {
    let m = nalgebra::Matrix4::from_fn(|j, i| g[j][i]);
    if !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    // Rows differ in scale (b against b l), so compare the row-normalised map.
    let scaled = nalgebra::Matrix4::from_fn(|j, i| {
        let norm = (0..4).map(|k| m[(j, k)].powi(2)).sum::<f64>().sqrt();
        if norm > 0.0 { m[(j, i)] / norm } else { 0.0 }
    });
    let sv = scaled.singular_values();
    let (lo, hi) = (sv.min(), sv.max());
    hi > 0.0 && lo > 1e-9 * hi
}

/// The t in [0, `hi`] where `f`, not falling, reaches `target`, by 60
/// bisections (`hi` where it never does).
fn bisect_rising(f: impl Fn(f64) -> f64, target: f64, hi: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, hi);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motors::Rotors;

    #[test]
    fn one_inversion_returns_the_command() {
        let v = Vehicle::PAPER;
        let mixer = Mixer::new(&v);
        let u = [13.0, 0.3, -0.2, 0.05];
        let w = mixer.unclamped(&u);
        let back = Rotors::of(&v).generalised_forces(&w);
        for (a, b) in u.iter().zip(back) {
            assert!((a - b).abs() < 1e-12 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn a_large_roll_command_is_clamped_and_delivers_less() {
        let v = Vehicle::PAPER;
        let out = Mixer::new(&v).mix(&[v.mass_kg * v.gravity_m_s2, 10.0, 0.0, 0.0]);
        assert!(out.clamped);
        assert!(out.delivered[1] < 10.0 && out.delivered[1] > 0.0);
        assert!(
            out.omega_cmd
                .iter()
                .all(|w| (0.0..=2557.0 + 1e-9).contains(w))
        );
    }
}
