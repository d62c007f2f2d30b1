//! The mixer (paper eqs. 27-30): turns the commanded generalised forces
//! U1c..U4c into rotor speed commands, clamped to the motors' range, and
//! reports what the clamped speeds deliver so the PID loops can stop winding up.

use std::ops::{Add, Mul, Sub};

use crate::lanes::{self, Lanes, Mask};
use crate::motors::Rotors;
use crate::vehicle::Vehicle;

/// Inverts eqs. 23-26 for a nominal vehicle and clamps to [Omega_min, Omega_max].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    rotors: Rotors,
    inv_4b: f64,
    inv_4bl: f64,
    inv_4d: f64,
    w_min: f64,
    w_max: f64,
}

/// What the mixer commands and what that delivers (`T` is `f64`, or
/// [`Lanes`] for a batch).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MixerOutput<T = f64, M = bool> {
    /// Rotor speed commands Omega_i,cmd [rad/s].
    pub omega_cmd: [T; 4],
    /// Generalised forces the clamped commands give back by eqs. 23-26.
    pub delivered: [T; 4],
    /// Whether any rotor command was clamped.
    pub clamped: M,
}

impl Mixer {
    /// The mixer of `vehicle` (the controller's nominal model).
    pub fn new(vehicle: &Vehicle) -> Self {
        let rotors = Rotors::of(vehicle);
        Self {
            rotors,
            inv_4b: 1.0 / (4.0 * rotors.b),
            inv_4bl: 1.0 / (4.0 * rotors.bl),
            inv_4d: 1.0 / (4.0 * rotors.d),
            w_min: vehicle.omega_min_rad_s.powi(2),
            w_max: vehicle.omega_max_rad_s.powi(2),
        }
    }

    /// Squared rotor speeds of eqs. 27-30 before clamping, for commanded
    /// `u = [U1c, U2c, U3c, U4c]`.
    #[inline(always)]
    pub fn unclamped<T>(&self, u: &[T; 4]) -> [T; 4]
    where
        T: Copy + Add<Output = T> + Sub<Output = T> + Mul<f64, Output = T>,
    {
        let t = u[0] * self.inv_4b;
        let r = u[1] * self.inv_4bl;
        let p = u[2] * self.inv_4bl;
        let y = u[3] * self.inv_4d;
        [t + r + p - y, t - r + p + y, t - r - p - y, t + r - p + y]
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
        let forces = self.rotors.generalised_forces(&w);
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

#[cfg(test)]
mod tests {
    use super::*;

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
