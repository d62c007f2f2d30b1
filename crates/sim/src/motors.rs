//! Rotors and motors: the generalised forces that four rotor speeds produce
//! (paper eqs. 23-26) and the first-order motor lag (eq. 9 as a lag with time
//! constant tau_m, or separate spin-up and spin-down ones: spec 7b).

use std::ops::{Add, Mul, Sub};

use crate::lanes::Lanes;
use crate::vehicle::Vehicle;

/// The rotor geometry and coefficients that turn squared rotor speeds into
/// the generalised forces U1..U4.
/// `T` is `f64`, or [`crate::lanes::Lanes`] for a batch of vehicles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotors<T = f64> {
    /// Thrust coefficient b [N s^2/rad^2].
    pub b: T,
    /// b l [N m s^2/rad^2].
    pub bl: T,
    /// Drag coefficient d [N m s^2/rad^2].
    pub d: T,
}

impl Rotors {
    /// The rotors of `vehicle`.
    pub fn of(vehicle: &Vehicle) -> Self {
        Self {
            b: vehicle.thrust_coeff,
            bl: vehicle.thrust_coeff * vehicle.arm_length_m,
            d: vehicle.drag_coeff,
        }
    }
}

impl<T: Copy> Rotors<T> {
    /// Eqs. 23-26: `[U1, U2, U3, U4]` (N, N m, N m, N m) from the squared rotor
    /// speeds `w = [Omega_1^2, .., Omega_4^2]`.
    #[inline(always)]
    pub fn generalised_forces<W>(&self, w: &[W; 4]) -> [W; 4]
    where
        W: Copy + Add<Output = W> + Sub<Output = W>,
        T: Mul<W, Output = W>,
    {
        [
            self.b * (w[0] + w[1] + w[2] + w[3]),
            self.bl * (w[0] - w[1] - w[2] + w[3]),
            self.bl * (w[0] + w[1] - w[2] - w[3]),
            self.d * (w[1] + w[3] - w[0] - w[2]),
        ]
    }
}

/// The generalised forces U1..U4 as linear maps of the squared rotor
/// speeds: paper eqs. 23-26 as printed ([`Rotors`], bit for bit the
/// paper's rounding), or any four rotors (`vehicle.rotors`, spec 7a) as a
/// matrix, row U_j, column rotor i.
/// `T` is `f64`, or [`crate::lanes::Lanes`] for a batch of vehicles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ForceMap<T = f64> {
    /// Eqs. 23-26.
    Paper(Rotors<T>),
    /// `U_j = sum_i g[j][i] W_i`: thrust b, roll -y b, pitch x b, yaw spin d.
    General([[T; 4]; 4]),
}

impl ForceMap {
    /// The force map of `vehicle`: its rotors, else the paper's equations.
    pub fn of(vehicle: &Vehicle) -> Self {
        let (b, d) = (vehicle.thrust_coeff, vehicle.drag_coeff);
        match &vehicle.rotors {
            None => ForceMap::Paper(Rotors::of(vehicle)),
            Some(r) => ForceMap::General([
                [b; 4],
                r.map(|r| -r.y_m * b),
                r.map(|r| r.x_m * b),
                r.map(|r| r.spin * d),
            ]),
        }
    }

    /// The map as a matrix (the paper's written out).
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        match self {
            ForceMap::Paper(r) => [
                [r.b; 4],
                [r.bl, -r.bl, -r.bl, r.bl],
                [r.bl, r.bl, -r.bl, -r.bl],
                [-r.d, r.d, -r.d, r.d],
            ],
            ForceMap::General(g) => *g,
        }
    }
}

impl<T: Copy> ForceMap<T> {
    /// `[U1, U2, U3, U4]` (N, N m, N m, N m) from the squared rotor speeds
    /// `w = [Omega_1^2, .., Omega_4^2]`.
    #[inline(always)]
    pub fn generalised_forces<W>(&self, w: &[W; 4]) -> [W; 4]
    where
        W: Copy + Add<Output = W> + Sub<Output = W>,
        T: Mul<W, Output = W>,
    {
        match self {
            ForceMap::Paper(r) => r.generalised_forces(w),
            ForceMap::General(g) => {
                g.map(|row| row[0] * w[0] + row[1] * w[1] + row[2] * w[2] + row[3] * w[3])
            }
        }
    }
}

/// Motor speed rate of the first-order lag, `(Omega_cmd - Omega) / tau`
/// [rad/s^2], with `tau` the spin-up time constant where the command is
/// above the speed and the spin-down one elsewhere (given as their
/// reciprocals); one time constant when the two are equal.
#[inline(always)]
pub fn motor_rate<const L: usize>(
    omega: Lanes<L>,
    omega_cmd: Lanes<L>,
    inv_tau_up: Lanes<L>,
    inv_tau_down: Lanes<L>,
) -> Lanes<L> {
    let gap = omega_cmd - omega;
    let rising = gap.test(Lanes::splat(0.0), |a, b| a > b);
    gap * Lanes::select(rising, inv_tau_up, inv_tau_down)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_rotor_speeds_give_pure_thrust() {
        let r = Rotors::of(&Vehicle::PAPER);
        let w0 = Vehicle::PAPER.hover_omega_rad_s().powi(2);
        let u = r.generalised_forces(&[w0; 4]);
        assert!((u[0] - 1.34 * 9.81).abs() < 1e-9);
        assert_eq!(&u[1..], &[0.0, 0.0, 0.0]);
    }
}
