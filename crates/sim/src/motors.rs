//! Rotors and motors: the generalised forces that four rotor speeds produce
//! (paper eqs. 23-26) and the first-order motor lag (eq. 9 as a lag with time
//! constant tau_m).

use crate::vehicle::Vehicle;

/// The rotor geometry and coefficients that turn squared rotor speeds into
/// the generalised forces U1..U4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotors {
    /// Thrust coefficient b [N s^2/rad^2].
    pub b: f64,
    /// b l [N m s^2/rad^2].
    pub bl: f64,
    /// Drag coefficient d [N m s^2/rad^2].
    pub d: f64,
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

    /// Eqs. 23-26: `[U1, U2, U3, U4]` (N, N m, N m, N m) from the squared rotor
    /// speeds `w = [Omega_1^2, .., Omega_4^2]`.
    #[inline]
    pub fn generalised_forces(&self, w: &[f64; 4]) -> [f64; 4] {
        [
            self.b * (w[0] + w[1] + w[2] + w[3]),
            self.bl * (w[0] - w[1] - w[2] + w[3]),
            self.bl * (w[0] + w[1] - w[2] - w[3]),
            self.d * (w[1] + w[3] - w[0] - w[2]),
        ]
    }
}

/// Motor speed rate of the first-order lag, `(Omega_cmd - Omega) / tau_m` [rad/s^2].
#[inline]
pub fn motor_rate(omega: f64, omega_cmd: f64, inv_tau_m: f64) -> f64 {
    (omega_cmd - omega) * inv_tau_m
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
