//! Which controller flies, and its gains: the paper's one-loop PIDs or the
//! flight stacks' cascade (`docs/cascade.md`). [`ControlGains`] is what a
//! rollout, a gain file and the tuner carry; [`LoopGains`] is one axis of
//! it, what a search moves.

use serde::{Deserialize, Serialize};

use crate::Axis;
use crate::cascade::{CascadeGains, CascadeLoopGains};
use crate::controller::Gains;
use crate::pid::PidGains;
use crate::validate::Problems;

/// The controller's structure (a scenario's `controller.structure`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// One PID per axis on the angle or height (the paper's).
    #[default]
    Pid,
    /// An outer P to a rate setpoint, then a rate PID (PX4's and ArduPilot's).
    Cascade,
}

impl Structure {
    /// The name of files and flags.
    pub fn name(self) -> &'static str {
        match self {
            Structure::Pid => "pid",
            Structure::Cascade => "cascade",
        }
    }

    /// Parses a name.
    pub fn from_name(s: &str) -> Option<Structure> {
        [Structure::Pid, Structure::Cascade]
            .into_iter()
            .find(|st| st.name() == s)
    }
}

impl std::fmt::Display for Structure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The four loops' gains of either structure. Written as the structure's
/// own gains; read as the PIDs if they are PIDs (unknown fields refused),
/// else as the cascade's. A gain file says which in `structure`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum ControlGains {
    /// The paper's one-loop PIDs.
    Pid(Gains),
    /// The cascade.
    Cascade(CascadeGains),
}

/// One axis's gains of either structure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum LoopGains {
    /// A one-loop PID.
    Pid(PidGains),
    /// A cascaded loop.
    Cascade(CascadeLoopGains),
}

impl From<Gains> for ControlGains {
    fn from(g: Gains) -> Self {
        ControlGains::Pid(g)
    }
}

impl From<&Gains> for ControlGains {
    fn from(g: &Gains) -> Self {
        ControlGains::Pid(*g)
    }
}

impl From<CascadeGains> for ControlGains {
    fn from(g: CascadeGains) -> Self {
        ControlGains::Cascade(g)
    }
}

impl From<&CascadeGains> for ControlGains {
    fn from(g: &CascadeGains) -> Self {
        ControlGains::Cascade(*g)
    }
}

impl From<PidGains> for LoopGains {
    fn from(g: PidGains) -> Self {
        LoopGains::Pid(g)
    }
}

impl From<CascadeLoopGains> for LoopGains {
    fn from(g: CascadeLoopGains) -> Self {
        LoopGains::Cascade(g)
    }
}

impl From<&ControlGains> for ControlGains {
    fn from(g: &ControlGains) -> Self {
        *g
    }
}

impl ControlGains {
    /// Which structure these gains fly.
    pub fn structure(&self) -> Structure {
        match self {
            ControlGains::Pid(_) => Structure::Pid,
            ControlGains::Cascade(_) => Structure::Cascade,
        }
    }

    /// The one-loop PIDs, if that is the structure.
    pub fn pid(&self) -> Option<&Gains> {
        match self {
            ControlGains::Pid(g) => Some(g),
            ControlGains::Cascade(_) => None,
        }
    }

    /// The cascade's gains, if that is the structure.
    pub fn cascade(&self) -> Option<&CascadeGains> {
        match self {
            ControlGains::Cascade(g) => Some(g),
            ControlGains::Pid(_) => None,
        }
    }

    /// The gains of one axis.
    pub fn axis(&self, axis: Axis) -> LoopGains {
        match self {
            ControlGains::Pid(g) => LoopGains::Pid(*g.axis(axis)),
            ControlGains::Cascade(g) => LoopGains::Cascade(*g.axis(axis)),
        }
    }

    /// These gains with one axis's loop replaced by `gains`, of the same
    /// structure (`None` if it is not).
    pub fn with_axis(&self, axis: Axis, gains: LoopGains) -> Option<ControlGains> {
        let mut out = *self;
        match (&mut out, gains) {
            (ControlGains::Pid(g), LoopGains::Pid(l)) => *g.axis_mut(axis) = l,
            (ControlGains::Cascade(g), LoopGains::Cascade(l)) => *g.axis_mut(axis) = l,
            _ => return None,
        }
        Some(out)
    }

    /// Adds every problem of the four loops' gains to `problems`, below `path`.
    pub fn validate(&self, path: &str, problems: &mut Problems) {
        match self {
            ControlGains::Pid(g) => g.validate(path, problems),
            ControlGains::Cascade(g) => g.validate(path, problems),
        }
    }
}

impl LoopGains {
    /// Which structure this loop belongs to.
    pub fn structure(&self) -> Structure {
        match self {
            LoopGains::Pid(_) => Structure::Pid,
            LoopGains::Cascade(_) => Structure::Cascade,
        }
    }
}
