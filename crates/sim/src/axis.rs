//! The four controlled axes and how each maps to states and generalised forces.

use serde::{Deserialize, Serialize};

use crate::dynamics::idx;

/// A controlled degree of freedom.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Roll phi [rad], driven by U2.
    Roll,
    /// Pitch theta [rad], driven by U3.
    Pitch,
    /// Yaw psi [rad], driven by U4.
    Yaw,
    /// Altitude z [m], driven by U1.
    Altitude,
}

impl Axis {
    /// All four, in index order.
    pub const ALL: [Axis; 4] = [Axis::Roll, Axis::Pitch, Axis::Yaw, Axis::Altitude];

    /// Position in arrays indexed by axis (roll 0, pitch 1, yaw 2, altitude 3).
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The name used in files and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
            Axis::Yaw => "yaw",
            Axis::Altitude => "altitude",
        }
    }

    /// Parses a name as written by [`Axis::name`].
    pub fn from_name(name: &str) -> Option<Axis> {
        Axis::ALL.into_iter().find(|a| a.name() == name)
    }

    /// The state this axis controls.
    pub const fn state_index(self) -> usize {
        match self {
            Axis::Roll => idx::PHI,
            Axis::Pitch => idx::THETA,
            Axis::Yaw => idx::PSI,
            Axis::Altitude => idx::Z,
        }
    }

    /// Index of this axis's rate in the plant state: the Euler angle rate,
    /// or the climb rate.
    pub const fn rate_state_index(self) -> usize {
        match self {
            Axis::Roll => idx::PHI_RATE,
            Axis::Pitch => idx::THETA_RATE,
            Axis::Yaw => idx::PSI_RATE,
            Axis::Altitude => idx::VZ,
        }
    }

    /// The paper suite's step of this axis (spec section 6): 0.2 rad roll
    /// and pitch, 0.5 rad yaw, 1 m altitude; the default scale of a
    /// regulation case (spec 4c).
    pub const fn tracking_step(self) -> f64 {
        match self {
            Axis::Roll | Axis::Pitch => 0.2,
            Axis::Yaw => 0.5,
            Axis::Altitude => 1.0,
        }
    }

    /// Whether the axis is an angle driven by a torque (roll, pitch, yaw)
    /// rather than a position driven by a force (altitude). Loops of one
    /// kind have gains in the same units, so one loop's tuned gains are a
    /// candidate for another of its kind.
    pub const fn is_rotation(self) -> bool {
        !matches!(self, Axis::Altitude)
    }

    /// Whether `other` is of this axis's kind ([`Axis::is_rotation`]).
    pub const fn same_kind(self, other: Axis) -> bool {
        self.is_rotation() == other.is_rotation()
    }

    /// Index of the generalised force U1..U4 (0-based) this axis commands.
    pub const fn generalised_force(self) -> usize {
        match self {
            Axis::Roll => 1,
            Axis::Pitch => 2,
            Axis::Yaw => 3,
            Axis::Altitude => 0,
        }
    }
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
