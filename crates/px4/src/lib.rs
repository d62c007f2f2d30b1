//! quadtune-px4: PX4's multicopter cascade as parameters. [`PARAMS`] lists
//! the parameters quadtune's cascade models, each with its unit, default
//! and range as PX4 defines them (the YAML files of `mc_att_control`,
//! `mc_rate_control`, the gyro filters and `mc_pos_control`, cited per
//! entry); [`ParamFile`] reads and writes the QGroundControl parameter file
//! (`.params`: a `#` header, then one TAB-separated row per parameter:
//! vehicle id, component id, name, value, MAVLink type); [`export`] and
//! [`import`] map quadtune's cascade gains to PX4's parameters and back,
//! one to one, since the cascade is PX4's form. Errors name the file, the
//! line and the parameter. The forms the parameters enter are in
//! `docs/cascade.md`.

#![deny(missing_docs)]

use std::fmt::Write as _;
use std::path::Path;

pub use quadtune_params::{Error, Export, ParamDef};

use ParamDef as D;

const ATT: &str = "src/modules/mc_att_control/mc_att_control_params.yaml";
const RATE: &str = "src/modules/mc_rate_control/mc_rate_control_params.yaml";
const GYRO: &str = "src/modules/sensors/vehicle_angular_velocity/imu_gyro_parameters.yaml";
const GAIN: &str = "src/modules/mc_pos_control/multicopter_position_control_gain_params.yaml";
const POS: &str = "src/modules/mc_pos_control/multicopter_position_control_params.yaml";
const LIMITS: &str = "src/modules/mc_pos_control/multicopter_position_control_limits_params.yaml";

/// The parameters of PX4's cascade that quadtune models: the attitude P
/// loops, the rate PIDs (P, I, D, the gain K that scales P, I and D, the
/// feed-forward FF, the integrator limits, the rate limits), the rate
/// derivative's low-pass, and the altitude position-velocity cascade.
pub const PARAMS: [ParamDef; 34] = [
    D::new("MC_ROLL_P", "(rad/s)/rad", 4.0, 0.0, Some(12.0), ATT),
    D::new("MC_PITCH_P", "(rad/s)/rad", 4.0, 0.0, Some(12.0), ATT),
    D::new("MC_YAW_P", "(rad/s)/rad", 2.8, 0.0, Some(5.0), ATT),
    D::new("MC_ROLLRATE_P", "1/(rad/s)", 0.15, 0.01, Some(0.5), RATE),
    D::new("MC_ROLLRATE_I", "1/rad", 0.2, 0.0, None, RATE),
    D::new("MC_ROLLRATE_D", "1/(rad/s^2)", 0.003, 0.0, Some(0.01), RATE),
    D::new("MC_ROLLRATE_K", "", 1.0, 0.01, Some(5.0), RATE),
    D::new("MC_ROLLRATE_FF", "1/(rad/s)", 0.0, 0.0, None, RATE),
    D::new("MC_RR_INT_LIM", "normalised torque", 0.3, 0.0, None, RATE),
    D::new("MC_PITCHRATE_P", "1/(rad/s)", 0.15, 0.01, Some(0.6), RATE),
    D::new("MC_PITCHRATE_I", "1/rad", 0.2, 0.0, None, RATE),
    D::new("MC_PITCHRATE_D", "1/(rad/s^2)", 0.003, 0.0, None, RATE),
    D::new("MC_PITCHRATE_K", "", 1.0, 0.01, Some(5.0), RATE),
    D::new("MC_PITCHRATE_FF", "1/(rad/s)", 0.0, 0.0, None, RATE),
    D::new("MC_PR_INT_LIM", "normalised torque", 0.3, 0.0, None, RATE),
    D::new("MC_YAWRATE_P", "1/(rad/s)", 0.2, 0.0, Some(0.6), RATE),
    D::new("MC_YAWRATE_I", "1/rad", 0.1, 0.0, None, RATE),
    D::new("MC_YAWRATE_D", "1/(rad/s^2)", 0.0, 0.0, None, RATE),
    D::new("MC_YAWRATE_K", "", 1.0, 0.01, Some(5.0), RATE),
    D::new("MC_YAWRATE_FF", "1/(rad/s)", 0.0, 0.0, None, RATE),
    D::new("MC_YR_INT_LIM", "normalised torque", 0.3, 0.0, None, RATE),
    // The yaw torque's low-pass: the scenario's (controller.yaw_torque_cutoff_hz,
    // 0 = off where it has none), warned of on import where it differs.
    D::new("MC_YAW_TQ_CUTOFF", "Hz", 2.0, 0.0, Some(10.0), RATE),
    D::new("IMU_GYRO_CUTOFF", "Hz", 40.0, 0.0, Some(1000.0), GYRO),
    D::new("MC_ROLLRATE_MAX", "deg/s", 220.0, 0.0, Some(1800.0), ATT),
    D::new("MC_PITCHRATE_MAX", "deg/s", 220.0, 0.0, Some(1800.0), ATT),
    D::new("MC_YAWRATE_MAX", "deg/s", 200.0, 0.0, Some(1800.0), ATT),
    D::new("IMU_DGYRO_CUTOFF", "Hz", 20.0, 0.0, Some(1000.0), GYRO),
    D::new("MPC_Z_P", "(m/s)/m", 1.0, 0.1, Some(1.5), GAIN),
    D::new(
        "MPC_Z_VEL_P_ACC",
        "(m/s^2)/(m/s)",
        4.0,
        2.0,
        Some(15.0),
        GAIN,
    ),
    D::new("MPC_Z_VEL_I_ACC", "(m/s^2)/m", 2.0, 0.2, Some(3.0), GAIN),
    D::new(
        "MPC_Z_VEL_D_ACC",
        "(m/s^2)/(m/s^2)",
        0.0,
        0.0,
        Some(2.0),
        GAIN,
    ),
    D::new("MPC_Z_VEL_MAX_UP", "m/s", 3.0, 0.5, Some(8.0), LIMITS),
    D::new("MPC_Z_VEL_MAX_DN", "m/s", 1.5, 0.5, Some(4.0), LIMITS),
    D::new(
        "MPC_THR_HOVER",
        "normalised thrust",
        0.5,
        0.1,
        Some(0.8),
        POS,
    ),
];

/// The definition of `name`, if quadtune models it.
pub fn param(name: &str) -> Option<&'static ParamDef> {
    quadtune_params::find(&PARAMS, name)
}

/// The PX4 parameters of one cascaded loop's gains, by
/// [`quadtune_sim::CascadeLoopGains`] field; `None` where PX4 has none
/// (altitude's K, FF and integrator limit, fixed by PX4's velocity loop).
struct LoopNames {
    outer_p: &'static str,
    p: &'static str,
    i: &'static str,
    d: &'static str,
    k: Option<&'static str>,
    ff: Option<&'static str>,
    int_lim: Option<&'static str>,
    rate_max: &'static str,
}

/// Roll, pitch, yaw and altitude, by [`quadtune_sim::Axis::index`]: the
/// one table [`export`], [`import`] and [`gain_param`] read.
const LOOPS: [LoopNames; 4] = [
    LoopNames {
        outer_p: "MC_ROLL_P",
        p: "MC_ROLLRATE_P",
        i: "MC_ROLLRATE_I",
        d: "MC_ROLLRATE_D",
        k: Some("MC_ROLLRATE_K"),
        ff: Some("MC_ROLLRATE_FF"),
        int_lim: Some("MC_RR_INT_LIM"),
        rate_max: "MC_ROLLRATE_MAX",
    },
    LoopNames {
        outer_p: "MC_PITCH_P",
        p: "MC_PITCHRATE_P",
        i: "MC_PITCHRATE_I",
        d: "MC_PITCHRATE_D",
        k: Some("MC_PITCHRATE_K"),
        ff: Some("MC_PITCHRATE_FF"),
        int_lim: Some("MC_PR_INT_LIM"),
        rate_max: "MC_PITCHRATE_MAX",
    },
    LoopNames {
        outer_p: "MC_YAW_P",
        p: "MC_YAWRATE_P",
        i: "MC_YAWRATE_I",
        d: "MC_YAWRATE_D",
        k: Some("MC_YAWRATE_K"),
        ff: Some("MC_YAWRATE_FF"),
        int_lim: Some("MC_YR_INT_LIM"),
        rate_max: "MC_YAWRATE_MAX",
    },
    LoopNames {
        outer_p: "MPC_Z_P",
        p: "MPC_Z_VEL_P_ACC",
        i: "MPC_Z_VEL_I_ACC",
        d: "MPC_Z_VEL_D_ACC",
        k: None,
        ff: None,
        int_lim: None,
        rate_max: "MPC_Z_VEL_MAX_UP",
    },
];

/// The PX4 parameter that carries one searched gain of a cascaded loop:
/// `field` is a [`quadtune_sim::CascadeLoopGains`] field (`outer_p`, `p`,
/// `i`, `d`, `ff`); `None` where PX4 has none (the altitude feed-forward).
pub fn gain_param(axis: quadtune_sim::Axis, field: &str) -> Option<&'static ParamDef> {
    let names = &LOOPS[axis.index()];
    let name = match field {
        "outer_p" => names.outer_p,
        "p" => names.p,
        "i" => names.i,
        "d" => names.d,
        "ff" => names.ff?,
        _ => return None,
    };
    param(name)
}

/// MAVLink's `MAV_PARAM_TYPE` of a value: PX4's gains are REAL32 (9),
/// its integer parameters INT32 (6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// `MAV_PARAM_TYPE_REAL32` = 9.
    Real32,
    /// `MAV_PARAM_TYPE_INT32` = 6.
    Int32,
}

impl ParamType {
    /// The MAVLink code.
    pub fn code(self) -> u8 {
        match self {
            ParamType::Real32 => 9,
            ParamType::Int32 => 6,
        }
    }

    fn of_code(code: &str) -> Option<Self> {
        match code {
            "9" => Some(ParamType::Real32),
            "6" => Some(ParamType::Int32),
            _ => None,
        }
    }
}

/// One row of a parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// The MAVLink component id (1 for the autopilot).
    pub component: u8,
    /// The name.
    pub name: String,
    /// The value.
    pub value: f64,
    /// Its MAVLink type.
    pub kind: ParamType,
}

/// A QGroundControl parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamFile {
    /// The vehicle (MAVLink system) id every row names.
    pub vehicle: u8,
    /// The rows, in file order.
    pub params: Vec<Param>,
}

impl ParamFile {
    /// A file of `params` (each REAL32) for vehicle 1, autopilot component 1.
    pub fn of(params: &[(&str, f64)]) -> Self {
        ParamFile {
            vehicle: 1,
            params: params
                .iter()
                .map(|&(name, value)| Param {
                    component: 1,
                    name: name.to_string(),
                    value,
                    kind: ParamType::Real32,
                })
                .collect(),
        }
    }

    /// The file QGroundControl loads: its header with `comment` as comment
    /// lines (escaped by [`quadtune_params::comment_lines`]), then one
    /// TAB-separated row per parameter, floats with 18 decimals as QGC
    /// writes them.
    pub fn to_text(&self, comment: &str) -> String {
        let mut s = format!("# Onboard parameters for Vehicle {}\n#\n", self.vehicle);
        for line in quadtune_params::comment_lines(comment) {
            let _ = writeln!(s, "{line}");
        }
        s.push_str("#\n# Vehicle-Id Component-Id Name Value Type\n");
        for p in &self.params {
            let value = match p.kind {
                ParamType::Real32 => format!("{:.18}", p.value),
                ParamType::Int32 => format!("{}", p.value as i64),
            };
            let _ = writeln!(
                s,
                "{}\t{}\t{}\t{value}\t{}",
                self.vehicle,
                p.component,
                p.name,
                p.kind.code()
            );
        }
        s
    }

    /// Reads a parameter file as QGroundControl does: `#` lines skipped,
    /// every other line five TAB-separated fields, one vehicle id
    /// throughout. `origin` names the file in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<ParamFile, Error> {
        let err = |line: usize, reason: String| Error::Line {
            path: origin.to_path_buf(),
            line,
            reason,
        };
        let mut vehicle = None;
        let mut params = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let row = raw.trim_end_matches('\r');
            if row.trim().is_empty() || row.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = row.split('\t').collect();
            if fields.len() != 5 {
                let looks_ardupilot = fields.len() == 1
                    && row.split([',', ' ']).filter(|f| !f.is_empty()).count() == 2;
                return Err(err(
                    line,
                    if looks_ardupilot {
                        format!(
                            "{row:?} is a NAME,VALUE line of an ArduPilot .parm file, not a PX4 parameter file; use --format ardupilot"
                        )
                    } else {
                        format!(
                            "expected 5 TAB-separated fields (vehicle id, component id, name, value, type), got {}",
                            fields.len()
                        )
                    },
                ));
            }
            let name = fields[2].trim();
            let id = |f: &str, what: &str| {
                f.trim()
                    .parse::<u8>()
                    .map_err(|_| err(line, format!("{name}: {what} {f:?} is not a number 0..255")))
            };
            let (v, component) = (id(fields[0], "vehicle id")?, id(fields[1], "component id")?);
            if *vehicle.get_or_insert(v) != v {
                return Err(err(
                    line,
                    format!(
                        "{name}: vehicle id {v}, where the file's first row says {}",
                        vehicle.unwrap_or(v)
                    ),
                ));
            }
            let value: f64 = fields[3]
                .trim()
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .ok_or_else(|| {
                    err(
                        line,
                        format!("{name}: value {:?} is not a number", fields[3]),
                    )
                })?;
            let kind = ParamType::of_code(fields[4].trim()).ok_or_else(|| {
                err(
                    line,
                    format!(
                        "{name}: type {:?} is not 9 (REAL32) or 6 (INT32)",
                        fields[4]
                    ),
                )
            })?;
            params.push(Param {
                component,
                name: name.to_string(),
                value,
                kind,
            });
        }
        Ok(ParamFile {
            vehicle: vehicle.unwrap_or(1),
            params,
        })
    }

    /// The value of `name`, if the file sets it.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.params.iter().find(|p| p.name == name).map(|p| p.value)
    }

    /// The value of `name`, or an error naming the file and the parameter.
    pub fn require(&self, name: &'static str, origin: &Path) -> Result<f64, Error> {
        self.get(name).ok_or_else(|| Error::Missing {
            path: origin.to_path_buf(),
            name,
            stack: "a PX4",
        })
    }

    /// The rows quadtune does not model (a whole vehicle dump has hundreds).
    pub fn unmodelled(&self) -> usize {
        self.params
            .iter()
            .filter(|p| param(&p.name).is_none())
            .count()
    }
}

/// Warnings for values outside PX4's documented ranges, each naming the
/// parameter, its value and the range.
pub fn range_warnings(params: &[(&str, f64)]) -> Vec<String> {
    quadtune_params::range_warnings(&PARAMS, "PX4", params)
}

/// The PX4 parameters of cascade gains flown by `vehicle`, with warnings for
/// values outside PX4's ranges. The cascade is PX4's form
/// (`docs/cascade.md`), so the map is one to one: the attitude gains as
/// they are, rate limits in deg/s, one derivative cutoff for all three axes
/// (IMU_DGYRO_CUTOFF), the altitude loop's gains in PX4's acceleration units
/// (its output is an acceleration), MPC_THR_HOVER the hover thrust of the
/// scenario's `controller` ([`quadtune_sim::ControllerSettings::hover_thrust`]),
/// and the filters it flies: MC_YAW_TQ_CUTOFF (0, off, where it has none)
/// and, where it has one, IMU_GYRO_CUTOFF.
/// Refused (naming the field): cascades PX4 cannot fly, with different
/// derivative cutoffs per axis, or an altitude K other than 1, FF other
/// than 0 or integrator limit other than g.
pub fn export(
    gains: &quadtune_sim::CascadeGains,
    vehicle: &quadtune_sim::Vehicle,
    controller: &quadtune_sim::ControllerSettings,
) -> Result<Export, String> {
    let (r, p, y, z) = (&gains.roll, &gains.pitch, &gains.yaw, &gains.altitude);
    if r.d_cutoff_hz != p.d_cutoff_hz || r.d_cutoff_hz != y.d_cutoff_hz {
        return Err(format!(
            "cascade.roll/pitch/yaw.d_cutoff_hz: PX4 has one IMU_DGYRO_CUTOFF, got {}, {} and {}",
            r.d_cutoff_hz, p.d_cutoff_hz, y.d_cutoff_hz
        ));
    }
    let g = vehicle.gravity_m_s2;
    if z.k != 1.0 || z.ff != 0.0 || (z.int_lim - g).abs() > 1e-12 * g {
        return Err(format!(
            "cascade.altitude: PX4's velocity loop has K = 1, no feed-forward and its integrator limited to g = {g}; got k {}, ff {}, int_lim {}",
            z.k, z.ff, z.int_lim
        ));
    }
    let deg = f64::to_degrees;
    let attitude = [r, p, y];
    let (names, z_names) = (&LOOPS[..3], &LOOPS[3]);
    let mut params: Vec<(&'static str, f64)> = names
        .iter()
        .zip(attitude)
        .map(|(n, g)| (n.outer_p, g.outer_p))
        .collect();
    for (n, g) in names.iter().zip(attitude) {
        let fixed = |name: Option<&'static str>| name.expect("an attitude loop has it");
        params.extend([
            (n.p, g.p),
            (n.i, g.i),
            (n.d, g.d),
            (fixed(n.k), g.k),
            (fixed(n.ff), g.ff),
            (fixed(n.int_lim), g.int_lim),
        ]);
    }
    params.push(("MC_YAW_TQ_CUTOFF", controller.yaw_torque_cutoff_hz));
    params.extend(
        names
            .iter()
            .zip(attitude)
            .map(|(n, g)| (n.rate_max, deg(g.rate_max))),
    );
    params.extend([
        ("IMU_DGYRO_CUTOFF", r.d_cutoff_hz),
        (z_names.outer_p, z.outer_p),
        (z_names.p, z.p),
        (z_names.i, z.i),
        (z_names.d, z.d),
        (z_names.rate_max, z.rate_max),
        ("MPC_Z_VEL_MAX_DN", z.rate_max),
        ("MPC_THR_HOVER", controller.hover_thrust(vehicle)),
    ]);
    if controller.gyro_cutoff_hz > 0.0 {
        params.push(("IMU_GYRO_CUTOFF", controller.gyro_cutoff_hz));
    }
    let warnings = range_warnings(&params);
    Ok(Export { params, warnings })
}

/// What a PX4 parameter file sets that the scenario's cascade does not
/// fly, one warning each: a yaw torque low-pass (MC_YAW_TQ_CUTOFF) other
/// than the scenario's `yaw_cutoff_hz` (controller.yaw_torque_cutoff_hz),
/// which the imported yaw loop is then scored with instead.
pub fn import_warnings(file: &ParamFile, origin: &Path, yaw_cutoff_hz: f64) -> Vec<String> {
    match file.get("MC_YAW_TQ_CUTOFF") {
        Some(f) if f != yaw_cutoff_hz => vec![format!(
            "{}: MC_YAW_TQ_CUTOFF = {f} Hz, but the scenario's yaw torque low-pass is {yaw_cutoff_hz} Hz (controller.yaw_torque_cutoff_hz; 0: none), so the yaw loop is scored with the scenario's",
            origin.display()
        )],
        _ => Vec::new(),
    }
}

/// The cascade gains a PX4 parameter file sets, for a vehicle with gravity
/// `g` (the altitude integrator's limit). Every parameter [`export`] writes
/// is required, but MPC_THR_HOVER (the vehicle's, not a gain),
/// MPC_Z_VEL_MAX_DN (the model takes one climb-rate limit, MPC_Z_VEL_MAX_UP)
/// and MC_YAW_TQ_CUTOFF ([`import_warnings`]).
pub fn import(
    file: &ParamFile,
    origin: &Path,
    g: f64,
) -> Result<quadtune_sim::CascadeGains, Error> {
    let v = |name: &'static str| file.require(name, origin);
    let cutoff = v("IMU_DGYRO_CUTOFF")?;
    let read = |axis: quadtune_sim::Axis| -> Result<quadtune_sim::CascadeLoopGains, Error> {
        let n = &LOOPS[axis.index()];
        let or = |name: Option<&'static str>, fixed: f64| name.map_or(Ok(fixed), v);
        Ok(quadtune_sim::CascadeLoopGains {
            outer_p: v(n.outer_p)?,
            // Attitude limits are in deg/s, the climb rate in m/s.
            rate_max: match axis {
                quadtune_sim::Axis::Altitude => v(n.rate_max)?,
                _ => v(n.rate_max)?.to_radians(),
            },
            p: v(n.p)?,
            i: v(n.i)?,
            d: v(n.d)?,
            k: or(n.k, 1.0)?,
            ff: or(n.ff, 0.0)?,
            int_lim: or(n.int_lim, g)?,
            d_cutoff_hz: cutoff,
        })
    };
    use quadtune_sim::Axis;
    Ok(quadtune_sim::CascadeGains {
        roll: read(Axis::Roll)?,
        pitch: read(Axis::Pitch)?,
        yaw: read(Axis::Yaw)?,
        altitude: read(Axis::Altitude)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_x500s_defaults_export_with_its_filters_and_hover_thrust_and_no_warning() {
        // PX4's own defaults on the x500 suite come back as PX4 has them,
        // with the scenario's filters, and MPC_THR_HOVER the motor command
        // that holds 2.0 kg: (sqrt(m g / (4 b)) - 150) / 850, by hand.
        let s = quadtune_sim::x500_scenario();
        let quadtune_sim::ControlGains::Cascade(g) = s.baseline() else {
            panic!("the x500's baseline is a cascade");
        };
        let e = export(&g, &s.vehicle, &s.controller).unwrap();
        assert!(e.warnings.is_empty(), "{:?}", e.warnings);
        let get = |n: &str| e.params.iter().find(|p| p.0 == n).map(|p| p.1);
        assert_eq!(get("MC_YAW_TQ_CUTOFF"), Some(2.0));
        assert_eq!(get("IMU_GYRO_CUTOFF"), Some(40.0));
        assert_eq!(get("IMU_DGYRO_CUTOFF"), Some(20.0));
        let omega0 = (2.0f64 * 9.80665 / (4.0 * 8.54858e-6)).sqrt();
        let hover = get("MPC_THR_HOVER").unwrap();
        assert!((hover - (omega0 - 150.0) / 850.0).abs() < 1e-9, "{hover}");
        for (name, want) in [
            ("MC_ROLLRATE_P", 0.15),
            ("MC_YAWRATE_I", 0.1),
            ("MC_ROLL_P", 6.5),
        ] {
            assert_eq!(get(name), Some(want), "{name}");
        }
    }

    /// The names, exactly as PX4 spells them; each from the YAML file given
    /// beside its definition (PX4-Autopilot main, 2026-08).
    #[test]
    fn the_parameter_names_are_px4s_own() {
        let names: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        assert_eq!(
            names,
            [
                // mc_att_control_params.yaml
                "MC_ROLL_P",
                "MC_PITCH_P",
                "MC_YAW_P",
                // mc_rate_control_params.yaml
                "MC_ROLLRATE_P",
                "MC_ROLLRATE_I",
                "MC_ROLLRATE_D",
                "MC_ROLLRATE_K",
                "MC_ROLLRATE_FF",
                "MC_RR_INT_LIM",
                "MC_PITCHRATE_P",
                "MC_PITCHRATE_I",
                "MC_PITCHRATE_D",
                "MC_PITCHRATE_K",
                "MC_PITCHRATE_FF",
                "MC_PR_INT_LIM",
                "MC_YAWRATE_P",
                "MC_YAWRATE_I",
                "MC_YAWRATE_D",
                "MC_YAWRATE_K",
                "MC_YAWRATE_FF",
                "MC_YR_INT_LIM",
                "MC_YAW_TQ_CUTOFF",
                // imu_gyro_parameters.c
                "IMU_GYRO_CUTOFF",
                // mc_att_control_params.yaml
                "MC_ROLLRATE_MAX",
                "MC_PITCHRATE_MAX",
                "MC_YAWRATE_MAX",
                // imu_gyro_parameters.yaml
                "IMU_DGYRO_CUTOFF",
                // multicopter_position_control_gain_params.yaml
                "MPC_Z_P",
                "MPC_Z_VEL_P_ACC",
                "MPC_Z_VEL_I_ACC",
                "MPC_Z_VEL_D_ACC",
                // multicopter_position_control_limits_params.yaml
                "MPC_Z_VEL_MAX_UP",
                "MPC_Z_VEL_MAX_DN",
                // multicopter_position_control_params.yaml
                "MPC_THR_HOVER",
            ]
        );
        // PX4's names are at most 16 characters (MAVLink's param_id).
        assert!(PARAMS.iter().all(|p| p.name.len() <= 16));
        // The defaults lie inside their own ranges.
        let defaults: Vec<(&str, f64)> = PARAMS.iter().map(|p| (p.name, p.default)).collect();
        assert!(range_warnings(&defaults).is_empty());
    }

    fn a_cascade() -> quadtune_sim::CascadeGains {
        let l = |outer_p, p, i, d| quadtune_sim::CascadeLoopGains {
            outer_p,
            rate_max: 3.5,
            p,
            i,
            d,
            k: 1.2,
            ff: 0.01,
            int_lim: 0.3,
            d_cutoff_hz: 25.0,
        };
        quadtune_sim::CascadeGains {
            roll: l(6.5, 0.14, 0.21, 0.0031),
            pitch: l(6.0, 0.15, 0.2, 0.003),
            yaw: l(2.8, 0.2, 0.1, 0.0),
            altitude: quadtune_sim::CascadeLoopGains {
                outer_p: 1.0,
                rate_max: 3.0,
                p: 4.0,
                i: 2.0,
                d: 0.0,
                k: 1.0,
                ff: 0.0,
                int_lim: 9.81,
                d_cutoff_hz: 25.0,
            },
        }
    }

    /// export, write, read, import: the same gains to the last bit but the
    /// A comment that carries a row (a scenario named so, served by the
    /// service's export) stays a comment: the file reads back as exactly
    /// the parameters written.
    #[test]
    fn a_comment_cannot_inject_a_parameter() {
        let values = [("MC_ROLL_P", 6.5)];
        for hostile in ["x\n1\t1\tMC_ROLL_P\t9\t9", "x\r1\t1\tMC_PITCH_P\t9\t9"] {
            let text = ParamFile::of(&values).to_text(hostile);
            let back = ParamFile::parse(&text, Path::new("v.params")).unwrap();
            assert_eq!(back.params.len(), 1, "{text}");
            assert_eq!(back.params[0].value, 6.5, "{text}");
            assert!(!text.contains('\r'), "{text:?}");
        }
    }

    /// degrees round trip of the rate limits (1e-15).
    #[test]
    fn export_then_import_gives_back_the_same_gains() {
        let v = quadtune_sim::Vehicle::PAPER;
        let gains = a_cascade();
        let Export { params, warnings } = export(&gains, &v, &Default::default()).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        let text = ParamFile::of(&params).to_text("quadtune export");
        let file = ParamFile::parse(&text, Path::new("v.params")).unwrap();
        let back = import(&file, Path::new("v.params"), v.gravity_m_s2).unwrap();
        for axis in quadtune_sim::Axis::ALL {
            let (a, b) = (gains.axis(axis), back.axis(axis));
            assert!(
                (a.rate_max - b.rate_max).abs() < 1e-15 * a.rate_max,
                "{axis}"
            );
            let same = quadtune_sim::CascadeLoopGains {
                rate_max: a.rate_max,
                ..*b
            };
            assert_eq!(*a, same, "{axis}");
        }
        // Every name written is PX4's.
        assert!(params.iter().all(|(n, _)| param(n).is_some()));
        // Table 1's hover thrust: 0.162 (docs/cascade.md section 3).
        assert!((quadtune_sim::hover_thrust(&v) - 0.16214).abs() < 1e-5);
    }

    /// The cascade a one-loop PID maps onto takes PX4's own defaults for
    /// what the PID has no counterpart of: the simulator's copies of them
    /// (`CascadeGains::mapped_pid`, which cannot read this table) agree.
    #[test]
    fn a_mapped_pid_takes_px4s_defaults() {
        let v = quadtune_sim::Vehicle::PAPER;
        let g = quadtune_sim::CascadeGains::mapped_pid(&quadtune_sim::Gains::PAPER, &v);
        let default = |name: &str| param(name).expect("a PX4 parameter").default;
        for (l, rate_max, int_lim) in [
            (&g.roll, "MC_ROLLRATE_MAX", "MC_RR_INT_LIM"),
            (&g.pitch, "MC_PITCHRATE_MAX", "MC_PR_INT_LIM"),
            (&g.yaw, "MC_YAWRATE_MAX", "MC_YR_INT_LIM"),
        ] {
            assert_eq!(l.rate_max, default(rate_max).to_radians(), "{rate_max}");
            assert_eq!(l.int_lim, default(int_lim), "{int_lim}");
            assert_eq!(l.d_cutoff_hz, default("IMU_DGYRO_CUTOFF"));
        }
        assert_eq!(g.altitude.rate_max, default("MPC_Z_VEL_MAX_UP"));
    }

    #[test]
    fn cascades_px4_cannot_fly_are_refused_naming_the_field() {
        let v = quadtune_sim::Vehicle::PAPER;
        let mut g = a_cascade();
        g.yaw.d_cutoff_hz = 30.0;
        assert!(
            export(&g, &v, &Default::default())
                .unwrap_err()
                .starts_with("cascade.roll/pitch/yaw.d_cutoff_hz")
        );
        let mut g = a_cascade();
        g.altitude.ff = 0.1;
        assert!(
            export(&g, &v, &Default::default())
                .unwrap_err()
                .starts_with("cascade.altitude:")
        );
        let mut g = a_cascade();
        g.roll.p = 0.9;
        let warnings = export(&g, &v, &Default::default()).unwrap().warnings;
        assert!(
            warnings[0].starts_with("MC_ROLLRATE_P = 0.9"),
            "{warnings:?}"
        );
    }

    #[test]
    fn a_written_file_reads_back_as_the_same_values() {
        let values = [
            ("MC_ROLL_P", 6.5),
            ("MC_ROLLRATE_P", 0.123456789),
            ("MPC_THR_HOVER", 0.42),
        ];
        let text = ParamFile::of(&values).to_text("quadtune test");
        assert!(text.starts_with("# Onboard parameters for Vehicle 1\n"));
        assert!(
            text.contains("1\t1\tMC_ROLL_P\t6.500000000000000000\t9\n"),
            "{text}"
        );
        let back = ParamFile::parse(&text, Path::new("v.params")).unwrap();
        for (name, v) in values {
            assert_eq!(back.get(name), Some(v), "{name}");
        }
        assert_eq!(back.unmodelled(), 0);
    }

    #[test]
    fn bad_lines_are_named_with_their_line_and_parameter() {
        let at = |text: &str| {
            ParamFile::parse(text, Path::new("v.params"))
                .unwrap_err()
                .to_string()
        };
        let head = "# Onboard parameters for Vehicle 1\n";
        assert_eq!(
            at(&format!("{head}1\t1\tMC_ROLL_P\tfast\t9\n")),
            "v.params:2: MC_ROLL_P: value \"fast\" is not a number"
        );
        assert!(at(&format!("{head}1\t1\tMC_ROLL_P\t6.5\n")).starts_with("v.params:2: expected 5"));
        assert!(at(&format!("{head}1\t1\tMC_ROLL_P\t6.5\t4\n")).contains("MC_ROLL_P: type \"4\""));
        assert!(
            at(&format!(
                "{head}1\t1\tMC_ROLL_P\t6.5\t9\n2\t1\tMC_PITCH_P\t6.5\t9\n"
            ))
            .starts_with("v.params:3: MC_PITCH_P: vehicle id 2")
        );
        assert!(at("ATC_ANG_RLL_P,4.5\n").contains("ArduPilot .parm file"));
        let file = ParamFile::parse(head, Path::new("v.params")).unwrap();
        assert_eq!(
            file.require("MC_ROLL_P", Path::new("v.params"))
                .unwrap_err()
                .to_string(),
            "v.params: MC_ROLL_P: missing; a PX4 parameter file for quadtune sets it"
        );
    }

    #[test]
    fn a_value_outside_px4s_range_is_a_warning_naming_it() {
        let w = range_warnings(&[
            ("MC_ROLLRATE_P", 0.9),
            ("MC_ROLL_P", 6.0),
            ("NOT_OURS", 1e9),
        ]);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("MC_ROLLRATE_P = 0.9 is outside PX4's range [0.01, 0.5]"));
    }

    /// A whole dump as QGroundControl saves it: integer parameters, other
    /// components, hundreds of rows quadtune does not model.
    #[test]
    fn a_whole_vehicle_dump_reads_and_counts_what_is_not_modelled() {
        let mut text = String::from(
            "# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n#\n# Vehicle-Id Component-Id Name Value Type\n",
        );
        for p in PARAMS {
            text += &format!("1\t1\t{}\t{:.18}\t9\n", p.name, p.default);
        }
        for k in 0..300 {
            text += &format!("1\t1\tCAL_ACC{k}_ID\t{k}\t6\n");
        }
        text += "1\t100\tCAM_CAP_FBACK\t0\t6\n";
        let file = ParamFile::parse(&text, Path::new("dump.params")).unwrap();
        assert_eq!(file.unmodelled(), 301);
        assert_eq!(file.get("MC_YAW_P"), Some(2.8));
    }
}
