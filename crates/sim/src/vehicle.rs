//! The vehicle: the physical constants of paper Table 1 and the modelling
//! readings the paper leaves open (motor time constant, rotor speed limits,
//! gyroscopic terms), each kept as a parameter. See spec section 1.

use serde::{Deserialize, Serialize};

use crate::validate::Problems;

/// Which gyroscopic rotor terms enter the roll and pitch equations (spec section 2).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum GyroModel {
    /// Eqs. 17-18 as printed: `I_rotor theta' (W1 + W4 - W2 - W3) / Ix` and
    /// `I_rotor phi' (W1 + W2 - W3 - W4) / Iy`, with W the rotor speeds.
    #[default]
    Paper,
    /// Bouabdallah's form with `Omega_r = Omega2 + Omega4 - Omega1 - Omega3`:
    /// `-I_rotor theta' Omega_r / Ix` and `+I_rotor phi' Omega_r / Iy`.
    Standard,
    /// No gyroscopic rotor terms.
    Off,
}

/// One rotor of the airframe (spec 7a), in the body frame (x forward, y
/// right, z down): its thrust F = b Omega^2 gives a roll moment -y F, a
/// pitch moment x F and a yaw moment spin (d / b) F.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Rotor {
    /// Forward of the centre of mass [m].
    pub x_m: f64,
    /// Right of the centre of mass [m].
    pub y_m: f64,
    /// +1 for a rotor turning counter-clockwise seen from above (its
    /// reaction yaws the body nose right), -1 for clockwise.
    pub spin: f64,
}

impl Rotor {
    /// The rotors that paper eqs. 23-26 describe, with arm length `l`:
    /// U2 = b l (W1 - W2 - W3 + W4), U3 = b l (W1 + W2 - W3 - W4),
    /// U4 = d (W2 + W4 - W1 - W3).
    pub fn paper(l: f64) -> [Rotor; 4] {
        [
            Rotor {
                x_m: l,
                y_m: -l,
                spin: -1.0,
            },
            Rotor {
                x_m: l,
                y_m: l,
                spin: 1.0,
            },
            Rotor {
                x_m: -l,
                y_m: l,
                spin: -1.0,
            },
            Rotor {
                x_m: -l,
                y_m: -l,
                spin: 1.0,
            },
        ]
    }
}

/// A quadrotor in the "+" layout of the paper, with first-order motors.
///
/// Defaults are paper Table 1 plus the spec's readings where the paper is
/// silent (`omega_max_rad_s`, `omega_min_rad_s`).
///
/// In a scenario file every field is required except `motor_kv_rad_s_per_v`,
/// `omega_min_rad_s` and `gyro`, so that no constant of the user's vehicle is
/// silently taken from the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Mass m [kg] (Table 1: 1.34).
    pub mass_kg: f64,
    /// Roll inertia I_x [kg m^2] (Table 1: 4.8e-2).
    pub ix_kg_m2: f64,
    /// Pitch inertia I_y [kg m^2] (Table 1: 4.8e-2).
    pub iy_kg_m2: f64,
    /// Yaw inertia I_z [kg m^2] (Table 1: 8.5e-2).
    pub iz_kg_m2: f64,
    /// Rotor and propeller inertia I_rotor [kg m^2] (Table 1: 3.1e-5).
    pub i_rotor_kg_m2: f64,
    /// Arm length l [m] (Table 1: 0.275).
    pub arm_length_m: f64,
    /// Thrust coefficient b [N s^2/rad^2], F = b Omega^2 (Table 1: 3.1e-6).
    pub thrust_coeff: f64,
    /// Drag (yaw-moment) coefficient d [N m s^2/rad^2] (Table 1: 7.5e-6).
    pub drag_coeff: f64,
    /// Motor velocity constant K [rad/s per V] (Table 1: 230.36). Informative:
    /// the model takes rotor speeds, not voltages.
    #[serde(default = "paper_kv")]
    pub motor_kv_rad_s_per_v: f64,
    /// Motor time constant tau_m [s] (Table 1's "t", read as in the
    /// nomenclature; spec section 1: 0.15).
    pub tau_m_s: f64,
    /// Spin-up time constant [s] (Gazebo's MulticopterMotorModel
    /// timeConstantUp), where the commanded speed is above the rotor's;
    /// default `tau_m_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_up_s: Option<f64>,
    /// Spin-down time constant [s] (timeConstantDown); default `tau_m_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_down_s: Option<f64>,
    /// Lowest rotor speed Omega_min [rad/s] (spec reading: 0, no reversing).
    #[serde(default)]
    pub omega_min_rad_s: f64,
    /// Highest rotor speed Omega_max [rad/s] (spec reading: K x 11.1 V = 2557).
    pub omega_max_rad_s: f64,
    /// Gravitational acceleration g [m/s^2] (9.81).
    pub gravity_m_s2: f64,
    /// Gyroscopic rotor terms (default: as printed in the paper).
    #[serde(default)]
    pub gyro: GyroModel,
    /// The rotors as they sit on the airframe (spec 7a); absent, the
    /// paper's eqs. 23-26 with `arm_length_m` (then not used).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotors: Option<[Rotor; 4]>,
}

fn paper_kv() -> f64 {
    Vehicle::PAPER.motor_kv_rad_s_per_v
}

impl Default for Vehicle {
    fn default() -> Self {
        Self::PAPER
    }
}

impl Vehicle {
    /// The prototype of paper Table 1 with the spec's readings.
    pub const PAPER: Vehicle = Vehicle {
        mass_kg: 1.34,
        ix_kg_m2: 4.8e-2,
        iy_kg_m2: 4.8e-2,
        iz_kg_m2: 8.5e-2,
        i_rotor_kg_m2: 3.1e-5,
        arm_length_m: 0.275,
        thrust_coeff: 3.1e-6,
        drag_coeff: 7.5e-6,
        motor_kv_rad_s_per_v: 230.36,
        tau_m_s: 0.15,
        tau_up_s: None,
        tau_down_s: None,
        omega_min_rad_s: 0.0,
        omega_max_rad_s: 2557.0,
        gravity_m_s2: 9.81,
        gyro: GyroModel::Paper,
        rotors: None,
    };

    /// Rotor speed at hover, Omega_0 = sqrt(m g / (4 b)) [rad/s].
    pub fn hover_omega_rad_s(&self) -> f64 {
        (self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff)).sqrt()
    }

    /// The spin-up and spin-down time constants [s]: `tau_up_s` and
    /// `tau_down_s`, each `tau_m_s` when absent.
    pub fn motor_time_constants(&self) -> (f64, f64) {
        (
            self.tau_up_s.unwrap_or(self.tau_m_s),
            self.tau_down_s.unwrap_or(self.tau_m_s),
        )
    }

    /// Scales every motor time constant (tau_m and, where given, the
    /// spin-up and spin-down ones) by `factor`: a faster or slower motor.
    pub fn scale_motor_time(&mut self, factor: f64) {
        self.tau_m_s *= factor;
        if let Some(t) = &mut self.tau_up_s {
            *t *= factor;
        }
        if let Some(t) = &mut self.tau_down_s {
            *t *= factor;
        }
    }

    /// The inertia J of an axis's generalised-force-to-output plant:
    /// I_x, I_y, I_z or m.
    pub fn axis_inertia(&self, axis: crate::Axis) -> f64 {
        match axis {
            crate::Axis::Roll => self.ix_kg_m2,
            crate::Axis::Pitch => self.iy_kg_m2,
            crate::Axis::Yaw => self.iz_kg_m2,
            crate::Axis::Altitude => self.mass_kg,
        }
    }

    /// Adds every physical problem of this vehicle to `problems`, with field
    /// paths below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("ix_kg_m2", self.ix_kg_m2),
            ("iy_kg_m2", self.iy_kg_m2),
            ("iz_kg_m2", self.iz_kg_m2),
            ("arm_length_m", self.arm_length_m),
            ("thrust_coeff", self.thrust_coeff),
            ("drag_coeff", self.drag_coeff),
            ("motor_kv_rad_s_per_v", self.motor_kv_rad_s_per_v),
            ("tau_m_s", self.tau_m_s),
            ("omega_max_rad_s", self.omega_max_rad_s),
            ("gravity_m_s2", self.gravity_m_s2),
        ];
        for (field, value) in positive {
            problems.positive(&format!("{path}.{field}"), value);
        }
        for (field, value) in [("tau_up_s", self.tau_up_s), ("tau_down_s", self.tau_down_s)] {
            if let Some(v) = value {
                problems.positive(&format!("{path}.{field}"), v);
            }
        }
        problems.non_negative(&format!("{path}.i_rotor_kg_m2"), self.i_rotor_kg_m2);
        problems.non_negative(&format!("{path}.omega_min_rad_s"), self.omega_min_rad_s);
        if let Some(rotors) = &self.rotors {
            for (i, r) in rotors.iter().enumerate() {
                let at = format!("{path}.rotors[{i}]");
                problems.within(&format!("{at}.x_m"), r.x_m, -100.0, 100.0);
                problems.within(&format!("{at}.y_m"), r.y_m, -100.0, 100.0);
                if r.spin != 1.0 && r.spin != -1.0 {
                    problems.push(
                        format!("{at}.spin"),
                        format!("must be 1 or -1, got {}", r.spin),
                    );
                }
            }
        }
        if !problems.is_empty() {
            return;
        }
        if !crate::mixer::invertible(&crate::motors::ForceMap::of(self).matrix()) {
            problems.push(
                format!("{path}.rotors"),
                "these rotors cannot make thrust, roll, pitch and yaw independently \
                 (their force map is singular)",
            );
            return;
        }
        let hover = self.hover_omega_rad_s();
        if self.omega_max_rad_s <= hover {
            problems.push(
                format!("{path}.omega_max_rad_s"),
                format!(
                    "the vehicle cannot hover: Omega_max = {} rad/s is not above the hover speed \
                     sqrt(m g / (4 b)) = {hover:.2} rad/s",
                    self.omega_max_rad_s
                ),
            );
        }
        if self.omega_min_rad_s >= hover {
            problems.push(
                format!("{path}.omega_min_rad_s"),
                format!(
                    "the vehicle cannot hover: Omega_min = {} rad/s is not below the hover speed \
                     {hover:.2} rad/s",
                    self.omega_min_rad_s
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_hover_speed_is_1029_6_rad_s() {
        // sqrt(1.34 * 9.81 / (4 * 3.1e-6)) computed by hand: 1029.62.
        assert!((Vehicle::PAPER.hover_omega_rad_s() - 1029.62).abs() < 0.01);
    }

    #[test]
    fn a_vehicle_too_heavy_to_hover_is_refused() {
        let v = Vehicle {
            mass_kg: 10.0,
            ..Vehicle::PAPER
        };
        let mut p = Problems::default();
        v.validate("vehicle", &mut p);
        let text = p.to_string();
        assert!(text.contains("vehicle.omega_max_rad_s"), "{text}");
        assert!(text.contains("cannot hover"), "{text}");
    }
}
