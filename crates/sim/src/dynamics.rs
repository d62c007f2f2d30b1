//! The rigid-body dynamics of the paper's Euler-Lagrange model (eqs. 17-22),
//! driven by the rotor speeds through eqs. 23-26, with first-order motors and
//! external forces and torques. The state has 16 components (see [`idx`]).
//! The equations are written once, lane by lane ([`PlantLanes`]):
//! [`PlantLanes::derivative`] is the straightforward form, and
//! [`PlantLanes::rk4_step`] takes the same arithmetic rearranged for speed;
//! [`Plant`] is the one-lane case, and tests hold the two steps together.

use nalgebra::Matrix3;

use crate::lanes::Lanes;
use crate::motors::{ForceMap, Rotors, motor_rate};
use crate::trig;
use crate::vehicle::{GyroModel, Vehicle};

/// Indices into the 16-component [`State`].
pub mod idx {
    /// Position x, y, z [m] (world frame, z up).
    pub const X: usize = 0;
    /// Position y [m].
    pub const Y: usize = 1;
    /// Altitude z [m].
    pub const Z: usize = 2;
    /// Velocity x [m/s].
    pub const VX: usize = 3;
    /// Velocity y [m/s].
    pub const VY: usize = 4;
    /// Velocity z [m/s].
    pub const VZ: usize = 5;
    /// Roll phi [rad].
    pub const PHI: usize = 6;
    /// Pitch theta [rad].
    pub const THETA: usize = 7;
    /// Yaw psi [rad].
    pub const PSI: usize = 8;
    /// Roll rate phi' [rad/s].
    pub const PHI_RATE: usize = 9;
    /// Pitch rate theta' [rad/s].
    pub const THETA_RATE: usize = 10;
    /// Yaw rate psi' [rad/s].
    pub const PSI_RATE: usize = 11;
    /// First of the four rotor speeds Omega_1..4 [rad/s].
    pub const OMEGA: usize = 12;
}

/// Number of plant states.
pub const STATE_LEN: usize = 16;

/// The plant state: position, velocity, Euler angles, their rates, rotor speeds.
pub type State = [f64; STATE_LEN];

/// Forces and torques from outside (wind, payload), held piecewise constant:
/// of one rollout (`T = f64`), or lane by lane of a batch (`T = Lanes<L>`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct External<T = f64> {
    /// Force on the centre of mass, world frame [N].
    pub force_n: [T; 3],
    /// Torque about the roll, pitch and yaw axes [N m], added to U2, U3, U4.
    pub torque_n_m: [T; 3],
}

impl External {
    /// These loads on every lane of a batch.
    #[inline(always)]
    pub fn splat<const L: usize>(&self) -> External<Lanes<L>> {
        External {
            force_n: self.force_n.map(Lanes::splat),
            torque_n_m: self.torque_n_m.map(Lanes::splat),
        }
    }
}

impl<const L: usize> External<Lanes<L>> {
    /// The loads on lane `l`.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> External {
        External {
            force_n: self.force_n.map(|f| f.0[l]),
            torque_n_m: self.torque_n_m.map(|t| t.0[l]),
        }
    }
}

/// An RK4 stage's state: `x + c k`, component by component.
#[inline(always)]
fn offset<const L: usize, const N: usize>(
    x: &[Lanes<L>; N],
    k: &[Lanes<L>; N],
    c: f64,
) -> [Lanes<L>; N] {
    let mut s = *x;
    for i in 0..N {
        s[i] = x[i] + c * k[i];
    }
    s
}

/// The vehicle's equations of motion with its constants folded in: the
/// one-lane case of [`PlantLanes`], so that the scalar derivative (the
/// reference stepper, the linearisation) and the fast batch step share one
/// copy of the equations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant(PlantLanes<1>);

impl Plant {
    /// The plant of `vehicle`.
    pub fn new(vehicle: &Vehicle) -> Self {
        Self(PlantLanes::of(&[vehicle]))
    }

    /// The state of hover at the origin with all rotors at `omega` [rad/s].
    pub fn hover_state(omega: f64) -> State {
        let mut x = [0.0; STATE_LEN];
        x[idx::OMEGA..].fill(omega);
        x
    }

    /// The time derivative of `x` with rotor commands `omega_cmd` held.
    #[inline]
    pub fn derivative(&self, x: &State, omega_cmd: &[f64; 4], ext: &External) -> State {
        let dx = self.0.derivative(
            &x.map(|v| Lanes([v])),
            &omega_cmd.map(|w| Lanes([w])),
            &ext.splat(),
        );
        dx.map(|d| d.0[0])
    }
}

/// The plants of `L` rollouts flown together (Monte Carlo draws, say), their
/// constants lane by lane, and the fast RK4 step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantLanes<const L: usize> {
    rotors: ForceMap<Lanes<L>>,
    inv_mass: Lanes<L>,
    gravity: Lanes<L>,
    inv_ix: Lanes<L>,
    inv_iy: Lanes<L>,
    inv_iz: Lanes<L>,
    iy_minus_iz_over_ix: Lanes<L>,
    iz_minus_ix_over_iy: Lanes<L>,
    ix_minus_iy_over_iz: Lanes<L>,
    i_rotor: Lanes<L>,
    inv_tau_up: Lanes<L>,
    inv_tau_down: Lanes<L>,
    gyro: GyroModel,
}

/// A batch's state: component i of every lane in `x[i]`.
pub type StateLanes<const L: usize> = [Lanes<L>; STATE_LEN];

/// The attitude block of the state: angles, rates and rotor speeds, from
/// [`idx::PHI`] on.
const ATTITUDE_LEN: usize = STATE_LEN - idx::PHI;
type Attitude<const L: usize> = [Lanes<L>; ATTITUDE_LEN];

impl<const L: usize> PlantLanes<L> {
    /// Lane i flies `vehicles[i]`; all must share one gyroscopic model.
    pub fn of(vehicles: &[&Vehicle; L]) -> Self {
        let gyro = vehicles[0].gyro;
        assert!(
            vehicles.iter().all(|v| v.gyro == gyro),
            "the plants of a batch share one gyroscopic model"
        );
        let lane = |f: fn(&Vehicle) -> f64| Lanes::from_fn(|i| f(vehicles[i]));
        let rotors = match vehicles[0].rotors {
            None => ForceMap::Paper(Rotors {
                b: lane(|v| v.thrust_coeff),
                bl: lane(|v| v.thrust_coeff * v.arm_length_m),
                d: lane(|v| v.drag_coeff),
            }),
            Some(_) => {
                let maps = vehicles.map(|v| ForceMap::of(v).matrix());
                ForceMap::General(std::array::from_fn(|j| {
                    std::array::from_fn(|i| Lanes::from_fn(|l| maps[l][j][i]))
                }))
            }
        };
        assert!(
            vehicles
                .iter()
                .all(|v| v.rotors.is_some() == vehicles[0].rotors.is_some()),
            "the plants of a batch share one rotor layout"
        );
        Self {
            rotors,
            inv_mass: lane(|v| 1.0 / v.mass_kg),
            gravity: lane(|v| v.gravity_m_s2),
            inv_ix: lane(|v| 1.0 / v.ix_kg_m2),
            inv_iy: lane(|v| 1.0 / v.iy_kg_m2),
            inv_iz: lane(|v| 1.0 / v.iz_kg_m2),
            iy_minus_iz_over_ix: lane(|v| (v.iy_kg_m2 - v.iz_kg_m2) / v.ix_kg_m2),
            iz_minus_ix_over_iy: lane(|v| (v.iz_kg_m2 - v.ix_kg_m2) / v.iy_kg_m2),
            ix_minus_iy_over_iz: lane(|v| (v.ix_kg_m2 - v.iy_kg_m2) / v.iz_kg_m2),
            i_rotor: lane(|v| v.i_rotor_kg_m2),
            inv_tau_up: lane(|v| 1.0 / v.motor_time_constants().0),
            inv_tau_down: lane(|v| 1.0 / v.motor_time_constants().1),
            gyro,
        }
    }

    /// The time derivative of the whole state, lane by lane, with libm's
    /// sines and cosines: the function that [`Self::rk4_step`] integrates.
    #[inline]
    pub fn derivative(
        &self,
        x: &StateLanes<L>,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    ) -> StateLanes<L> {
        let mut att = [Lanes::splat(0.0); ATTITUDE_LEN];
        att.copy_from_slice(&x[idx::PHI..]);
        let (d_att, thrust_acc) = self.attitude_derivative(&att, omega_cmd, ext);
        let (mut s, mut c) = ([[0.0; L]; 3], [[0.0; L]; 3]);
        for i in 0..3 {
            for l in 0..L {
                (s[i][l], c[i][l]) = x[idx::PHI + i].0[l].sin_cos();
            }
        }
        let a = self.acceleration(&s, &c, thrust_acc, ext);
        let mut dx = [Lanes::splat(0.0); STATE_LEN];
        dx[..3].copy_from_slice(&x[idx::VX..idx::PHI]);
        dx[idx::VX..idx::PHI].copy_from_slice(&a);
        dx[idx::PHI..].copy_from_slice(&d_att);
        dx
    }

    /// One RK4 step of length `h`, lane by lane the step that
    /// [`crate::integrator::rk4_step`] over [`Plant::derivative`] takes, in
    /// two passes. Position and velocity feed nothing back, so the attitude,
    /// rates and rotors (eqs. 17-19, the motors) are stepped first; their four
    /// stage values then give all twelve sines and cosines in one vectorised
    /// call ([`trig::sin_cos`]), and the translation (eqs. 20-22) is stepped
    /// with them. Each component sees the one-pass step's operations in the
    /// same order, so only the sines and cosines (within a few ulp of libm's)
    /// can differ.
    #[inline(always)]
    pub fn rk4_step(
        &self,
        x: &mut StateLanes<L>,
        h: f64,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    ) {
        let half = 0.5 * h;
        let mut att = [Lanes::splat(0.0); ATTITUDE_LEN];
        att.copy_from_slice(&x[idx::PHI..]);
        let (k1, t1) = self.attitude_derivative(&att, omega_cmd, ext);
        let s2 = offset(&att, &k1, half);
        let (k2, t2) = self.attitude_derivative(&s2, omega_cmd, ext);
        let s3 = offset(&att, &k2, half);
        let (k3, t3) = self.attitude_derivative(&s3, omega_cmd, ext);
        let s4 = offset(&att, &k3, h);
        let (k4, t4) = self.attitude_derivative(&s4, omega_cmd, ext);

        // The Euler angles of the four stages, then their sines and cosines.
        let mut angles = [[0.0; L]; 12];
        for (j, st) in [&att, &s2, &s3, &s4].into_iter().enumerate() {
            for i in 0..3 {
                angles[3 * j + i] = st[i].0;
            }
        }
        let (mut sin, mut cos) = ([[0.0; L]; 12], [[0.0; L]; 12]);
        trig::sin_cos(&angles, &mut sin, &mut cos);

        // Translation: (position, velocity), stage derivatives (velocity, acceleration).
        let mut tr = [Lanes::splat(0.0); 6];
        tr.copy_from_slice(&x[..idx::PHI]);
        let l1 = self.translation_derivative(&tr, &sin[..3], &cos[..3], t1, ext);
        let l2 =
            self.translation_derivative(&offset(&tr, &l1, half), &sin[3..6], &cos[3..6], t2, ext);
        let l3 =
            self.translation_derivative(&offset(&tr, &l2, half), &sin[6..9], &cos[6..9], t3, ext);
        let l4 = self.translation_derivative(&offset(&tr, &l3, h), &sin[9..], &cos[9..], t4, ext);

        let sixth = h / 6.0;
        for i in 0..idx::PHI {
            x[i] += sixth * (l1[i] + 2.0 * (l2[i] + l3[i]) + l4[i]);
        }
        for i in 0..ATTITUDE_LEN {
            x[idx::PHI + i] += sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }

    /// The translation's derivative (velocity, acceleration) at `t`, from
    /// its stage's sines and cosines and U1 / m.
    #[inline(always)]
    fn translation_derivative(
        &self,
        t: &[Lanes<L>; 6],
        sin: &[[f64; L]],
        cos: &[[f64; L]],
        thrust_acc: Lanes<L>,
        ext: &External<Lanes<L>>,
    ) -> [Lanes<L>; 6] {
        let a = self.acceleration(sin, cos, thrust_acc, ext);
        [t[3], t[4], t[5], a[0], a[1], a[2]]
    }

    /// The derivative of the attitude block (angles, rates, rotor speeds;
    /// eqs. 17-19 and the motor lag) and the thrust acceleration U1 / m.
    #[inline(always)]
    fn attitude_derivative(
        &self,
        a: &Attitude<L>,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    ) -> (Attitude<L>, Lanes<L>) {
        const RATE: usize = idx::PHI_RATE - idx::PHI;
        const OMEGA: usize = idx::OMEGA - idx::PHI;
        let o = [a[OMEGA], a[OMEGA + 1], a[OMEGA + 2], a[OMEGA + 3]];
        let u =
            self.rotors
                .generalised_forces(&[o[0] * o[0], o[1] * o[1], o[2] * o[2], o[3] * o[3]]);
        let (p, q, r) = (a[RATE], a[RATE + 1], a[RATE + 2]);

        let (gyro_x, gyro_y) = match self.gyro {
            GyroModel::Paper => (
                self.i_rotor * q * (o[0] + o[3] - o[1] - o[2]) * self.inv_ix,
                self.i_rotor * p * (o[0] + o[1] - o[2] - o[3]) * self.inv_iy,
            ),
            GyroModel::Standard => {
                let omega_r = o[1] + o[3] - o[0] - o[2];
                (
                    -self.i_rotor * q * omega_r * self.inv_ix,
                    self.i_rotor * p * omega_r * self.inv_iy,
                )
            }
            GyroModel::Off => (Lanes::splat(0.0), Lanes::splat(0.0)),
        };

        let mut d = [Lanes::splat(0.0); ATTITUDE_LEN];
        d[0] = p;
        d[1] = q;
        d[2] = r;
        d[RATE] =
            (u[1] + ext.torque_n_m[0]) * self.inv_ix + self.iy_minus_iz_over_ix * q * r + gyro_x;
        d[RATE + 1] =
            (u[2] + ext.torque_n_m[1]) * self.inv_iy + self.iz_minus_ix_over_iy * r * p + gyro_y;
        d[RATE + 2] = (u[3] + ext.torque_n_m[2]) * self.inv_iz + self.ix_minus_iy_over_iz * q * p;
        for i in 0..4 {
            d[OMEGA + i] = motor_rate(o[i], omega_cmd[i], self.inv_tau_up, self.inv_tau_down);
        }
        (d, u[0] * self.inv_mass)
    }

    /// Eqs. 20-22 from the sines and cosines of (phi, theta, psi), the
    /// first three of `s` and `c`, and U1 / m.
    #[inline(always)]
    fn acceleration(
        &self,
        s: &[[f64; L]],
        c: &[[f64; L]],
        thrust_acc: Lanes<L>,
        ext: &External<Lanes<L>>,
    ) -> [Lanes<L>; 3] {
        let (s_phi, s_theta, s_psi) = (Lanes(s[0]), Lanes(s[1]), Lanes(s[2]));
        let (c_phi, c_theta, c_psi) = (Lanes(c[0]), Lanes(c[1]), Lanes(c[2]));
        [
            (c_phi * c_psi * s_theta + s_phi * s_psi) * thrust_acc + ext.force_n[0] * self.inv_mass,
            (c_phi * s_psi * s_theta - s_phi * c_psi) * thrust_acc + ext.force_n[1] * self.inv_mass,
            c_phi * c_theta * thrust_acc - self.gravity + ext.force_n[2] * self.inv_mass,
        ]
    }
}

/// The rotation matrix of eq. 1, R = Rz(psi) Ry(theta) Rx(phi) (ZYX), from the
/// body frame to the world frame.
pub fn rotation_matrix(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    Matrix3::new(
        ct * cp,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        ct * sp,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn rotation_matrix_is_zyx_euler() {
        let (phi, theta, psi) = (0.3, -0.7, 2.1);
        let expected = Rotation3::from_euler_angles(phi, theta, psi);
        assert!((rotation_matrix(phi, theta, psi) - expected.matrix()).norm() < 1e-14);
    }

    #[test]
    fn gyro_terms_follow_their_formulas() {
        let mut x = Plant::hover_state(0.0);
        x[idx::OMEGA..].copy_from_slice(&[1000.0, 1040.0, 1010.0, 1020.0]);
        x[idx::PHI_RATE] = 0.3;
        x[idx::THETA_RATE] = 0.5;
        let rates = |gyro| {
            let v = Vehicle {
                gyro,
                ..Vehicle::PAPER
            };
            let dx = Plant::new(&v).derivative(&x, &[0.0; 4], &External::default());
            (dx[idx::PHI_RATE], dx[idx::THETA_RATE])
        };
        let off = rates(GyroModel::Off);
        let (ir, ix, iy) = (3.1e-5, 4.8e-2, 4.8e-2);
        // Paper eqs. 17-18: (W1 + W4 - W2 - W3) = -30, (W1 + W2 - W3 - W4) = 10.
        let paper = rates(GyroModel::Paper);
        assert!((paper.0 - off.0 - ir * 0.5 * -30.0 / ix).abs() < 1e-12);
        assert!((paper.1 - off.1 - ir * 0.3 * 10.0 / iy).abs() < 1e-12);
        // Bouabdallah: Omega_r = W2 + W4 - W1 - W3 = 50.
        let standard = rates(GyroModel::Standard);
        assert!((standard.0 - off.0 + ir * 0.5 * 50.0 / ix).abs() < 1e-12);
        assert!((standard.1 - off.1 - ir * 0.3 * 50.0 / iy).abs() < 1e-12);
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let v = Vehicle::PAPER;
        let w0 = v.hover_omega_rad_s();
        let x = Plant::hover_state(w0);
        let dx = Plant::new(&v).derivative(&x, &[w0; 4], &External::default());
        assert!(dx.iter().all(|d| d.abs() < 1e-12), "{dx:?}");
    }
}
