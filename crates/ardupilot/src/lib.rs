//! quadtune-ardupilot: ArduPilot Copter's attitude and altitude controllers
//! as parameters. [`PARAMS`] lists the parameters quadtune's cascade models,
//! each with its unit, default and range from ArduPilot's `@Param`
//! documentation (AC_AttitudeControl, AC_PID, AC_PosControl, AP_Motors;
//! Copter 4.6 names, centimetre units); [`ParmFile`] reads and writes the
//! `.parm` file that Mission Planner and MAVProxy load: one `NAME,VALUE`
//! per line, `#` comment lines; [`export`] and [`import`] map quadtune's
//! cascade gains to ArduPilot's parameters and back (ArduPilot has no K,
//! and its acceleration stage becomes a feed-forward about the hover
//! throttle). Errors name the file, the line and the parameter. The forms
//! the parameters enter are in `docs/cascade.md`.

#![deny(missing_docs)]

use std::fmt::Write as _;
use std::path::Path;

pub use quadtune_params::{Error, Export, ParamDef};

const ATT: &str = "libraries/AC_AttitudeControl/AC_AttitudeControl.cpp";
const MULTI: &str = "libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp";
const POS: &str = "libraries/AC_AttitudeControl/AC_PosControl.cpp";
const MOT: &str = "libraries/AP_Motors/AP_MotorsMulticopter.cpp";
const COPTER: &str = "ArduCopter/Parameters.cpp";

const fn def(
    name: &'static str,
    unit: &'static str,
    default: f64,
    min: f64,
    max: f64,
    source: &'static str,
) -> ParamDef {
    ParamDef::new(name, unit, default, min, Some(max), source)
}

/// The parameters of ArduPilot's cascade that quadtune models: the angle P
/// loops, the rate PIDs with their filters (target FLTT, error FLTE,
/// derivative FLTD) and integrator limits, the rate limits, and the
/// altitude cascade of position P, velocity PID and acceleration PID about
/// the hover throttle.
pub const PARAMS: [ParamDef; 45] = [
    def("ATC_ANG_RLL_P", "1/s", 4.5, 3.0, 12.0, ATT),
    def("ATC_ANG_PIT_P", "1/s", 4.5, 3.0, 12.0, ATT),
    def("ATC_ANG_YAW_P", "1/s", 4.5, 3.0, 12.0, ATT),
    def("ATC_ACCEL_R_MAX", "cdeg/s/s", 110000.0, 0.0, 180000.0, ATT),
    def("ATC_ACCEL_P_MAX", "cdeg/s/s", 110000.0, 0.0, 180000.0, ATT),
    def("ATC_ACCEL_Y_MAX", "cdeg/s/s", 27000.0, 0.0, 72000.0, ATT),
    def("ATC_RATE_R_MAX", "deg/s", 0.0, 0.0, 1080.0, ATT),
    def("ATC_RATE_P_MAX", "deg/s", 0.0, 0.0, 1080.0, ATT),
    def("ATC_RATE_Y_MAX", "deg/s", 0.0, 0.0, 1080.0, ATT),
    def("ATC_RAT_RLL_P", "s/rad", 0.135, 0.01, 0.5, MULTI),
    def("ATC_RAT_RLL_I", "1/rad", 0.135, 0.01, 2.0, MULTI),
    def("ATC_RAT_RLL_D", "s^2/rad", 0.0036, 0.0, 0.05, MULTI),
    def("ATC_RAT_RLL_FF", "s/rad", 0.0, 0.0, 0.5, MULTI),
    def("ATC_RAT_RLL_IMAX", "normalised", 0.5, 0.0, 1.0, MULTI),
    def("ATC_RAT_RLL_FLTT", "Hz", 20.0, 5.0, 100.0, MULTI),
    def("ATC_RAT_RLL_FLTE", "Hz", 0.0, 0.0, 100.0, MULTI),
    def("ATC_RAT_RLL_FLTD", "Hz", 20.0, 5.0, 100.0, MULTI),
    def("ATC_RAT_PIT_P", "s/rad", 0.135, 0.01, 0.5, MULTI),
    def("ATC_RAT_PIT_I", "1/rad", 0.135, 0.01, 2.0, MULTI),
    def("ATC_RAT_PIT_D", "s^2/rad", 0.0036, 0.0, 0.05, MULTI),
    def("ATC_RAT_PIT_FF", "s/rad", 0.0, 0.0, 0.5, MULTI),
    def("ATC_RAT_PIT_IMAX", "normalised", 0.5, 0.0, 1.0, MULTI),
    def("ATC_RAT_PIT_FLTT", "Hz", 20.0, 5.0, 100.0, MULTI),
    def("ATC_RAT_PIT_FLTE", "Hz", 0.0, 0.0, 100.0, MULTI),
    def("ATC_RAT_PIT_FLTD", "Hz", 20.0, 5.0, 100.0, MULTI),
    def("ATC_RAT_YAW_P", "s/rad", 0.18, 0.1, 2.5, MULTI),
    def("ATC_RAT_YAW_I", "1/rad", 0.018, 0.01, 1.0, MULTI),
    def("ATC_RAT_YAW_D", "s^2/rad", 0.0, 0.0, 0.02, MULTI),
    def("ATC_RAT_YAW_FF", "s/rad", 0.0, 0.0, 0.5, MULTI),
    def("ATC_RAT_YAW_IMAX", "normalised", 0.5, 0.0, 1.0, MULTI),
    def("ATC_RAT_YAW_FLTT", "Hz", 20.0, 1.0, 50.0, MULTI),
    def("ATC_RAT_YAW_FLTE", "Hz", 2.5, 0.0, 20.0, MULTI),
    def("ATC_RAT_YAW_FLTD", "Hz", 20.0, 5.0, 50.0, MULTI),
    def("PSC_POSZ_P", "(cm/s)/cm", 1.0, 1.0, 3.0, POS),
    def("PSC_VELZ_P", "(cm/s^2)/(cm/s)", 5.0, 1.0, 8.0, POS),
    def("PSC_VELZ_I", "(cm/s^2)/cm", 0.0, 0.02, 1.0, POS),
    def("PSC_VELZ_D", "(cm/s^2)/(cm/s^2)", 0.0, 0.0, 1.0, POS),
    def("PSC_VELZ_IMAX", "cm/s^2", 1000.0, 1.0, 8.0, POS),
    def("PSC_VELZ_FLTD", "Hz", 5.0, 0.0, 100.0, POS),
    def("PSC_ACCZ_P", "d%/(cm/s^2)", 0.5, 0.2, 1.5, POS),
    def("PSC_ACCZ_I", "d%/(cm/s)", 1.0, 0.0, 3.0, POS),
    def("PSC_ACCZ_D", "d%/(cm/s^3)", 0.0, 0.0, 0.4, POS),
    def("PSC_ACCZ_FF", "d%/(cm/s^2)", 0.0, 0.0, 0.5, POS),
    def("MOT_THST_HOVER", "throttle 0..1", 0.35, 0.2, 0.8, MOT),
    // The climb-rate limit AltHold gives the position controller
    // (`set_max_speed_accel_z`); PILOT_SPEED_DN = 0, its default, means the
    // same limit descending (`Copter::get_pilot_speed_dn`).
    def("PILOT_SPEED_UP", "cm/s", 250.0, 50.0, 500.0, COPTER),
];

/// The definition of `name`, if quadtune models it.
pub fn param(name: &str) -> Option<&'static ParamDef> {
    quadtune_params::find(&PARAMS, name)
}

/// A `.parm` file: names and values in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct ParmFile {
    /// (name, value), in file order.
    pub params: Vec<(String, f64)>,
}

/// ArduPilot's longest parameter name (`AP_MAX_NAME_SIZE`).
const MAX_NAME: usize = 16;

impl ParmFile {
    /// A file of `params`.
    pub fn of(params: &[(&str, f64)]) -> Self {
        ParmFile {
            params: params.iter().map(|&(n, v)| (n.to_string(), v)).collect(),
        }
    }

    /// The file as Mission Planner saves it: `#` comment lines, then
    /// `NAME,VALUE` per line (the shortest decimal that reads back exactly).
    pub fn to_text(&self, comment: &str) -> String {
        let mut s = String::new();
        for line in quadtune_params::comment_lines(comment) {
            let _ = writeln!(s, "{line}");
        }
        for (name, v) in &self.params {
            let _ = writeln!(s, "{name},{v}");
        }
        s
    }

    /// Reads a `.parm` file as MAVProxy and Mission Planner do: blank and
    /// `#` lines skipped, every other line exactly two fields separated by
    /// a comma or white space, a name of at most 16 characters, a number.
    pub fn parse(text: &str, origin: &Path) -> Result<ParmFile, Error> {
        let err = |line: usize, reason: String| Error::Line {
            path: origin.to_path_buf(),
            line,
            reason,
        };
        let mut params = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let row = raw.trim();
            if row.is_empty() || row.starts_with('#') {
                continue;
            }
            if row.split('\t').count() == 5 {
                return Err(err(
                    line,
                    "a five-field TAB-separated row of a PX4 (QGroundControl) parameter file, not an ArduPilot .parm line; use --format px4".into(),
                ));
            }
            let fields: Vec<&str> = row
                .split([',', ' ', '\t'])
                .filter(|f| !f.is_empty())
                .collect();
            let [name, value] = fields[..] else {
                return Err(err(
                    line,
                    format!(
                        "expected NAME,VALUE (two fields), got {} in {row:?}",
                        fields.len()
                    ),
                ));
            };
            if name.len() > MAX_NAME
                || !name
                    .chars()
                    .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
            {
                return Err(err(
                    line,
                    format!(
                        "{name:?} is not an ArduPilot parameter name (A-Z, 0-9, _; at most 16)"
                    ),
                ));
            }
            let v: f64 = value
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .ok_or_else(|| err(line, format!("{name}: value {value:?} is not a number")))?;
            params.push((name.to_string(), v));
        }
        Ok(ParmFile { params })
    }

    /// The value of `name`, if the file sets it (the last, if several).
    pub fn get(&self, name: &str) -> Option<f64> {
        self.params
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|p| p.1)
    }

    /// The value of `name`, or an error naming the file and the parameter.
    pub fn require(&self, name: &'static str, origin: &Path) -> Result<f64, Error> {
        self.get(name).ok_or_else(|| Error::Missing {
            path: origin.to_path_buf(),
            name,
            stack: "an ArduPilot",
        })
    }

    /// The rows quadtune does not model.
    pub fn unmodelled(&self) -> usize {
        self.params
            .iter()
            .filter(|(n, _)| param(n).is_none())
            .count()
    }
}

/// Warnings for values outside ArduPilot's documented `@Range`, each naming
/// the parameter, its value and the range.
pub fn range_warnings(params: &[(&str, f64)]) -> Vec<String> {
    quadtune_params::range_warnings(&PARAMS, "ArduPilot", params)
}

/// The ArduPilot parameters of one attitude axis: its angle P, acceleration
/// and rate limits, and its rate PID's terms and filters.
struct AxisNames {
    angle_p: &'static str,
    accel_max: &'static str,
    rate_max: &'static str,
    p: &'static str,
    i: &'static str,
    d: &'static str,
    ff: &'static str,
    imax: &'static str,
    fltt: &'static str,
    flte: &'static str,
    fltd: &'static str,
}

/// Roll, pitch and yaw: the one table [`export`] and [`import`] read.
const ATTITUDE: [AxisNames; 3] = [
    AxisNames {
        angle_p: "ATC_ANG_RLL_P",
        accel_max: "ATC_ACCEL_R_MAX",
        rate_max: "ATC_RATE_R_MAX",
        p: "ATC_RAT_RLL_P",
        i: "ATC_RAT_RLL_I",
        d: "ATC_RAT_RLL_D",
        ff: "ATC_RAT_RLL_FF",
        imax: "ATC_RAT_RLL_IMAX",
        fltt: "ATC_RAT_RLL_FLTT",
        flte: "ATC_RAT_RLL_FLTE",
        fltd: "ATC_RAT_RLL_FLTD",
    },
    AxisNames {
        angle_p: "ATC_ANG_PIT_P",
        accel_max: "ATC_ACCEL_P_MAX",
        rate_max: "ATC_RATE_P_MAX",
        p: "ATC_RAT_PIT_P",
        i: "ATC_RAT_PIT_I",
        d: "ATC_RAT_PIT_D",
        ff: "ATC_RAT_PIT_FF",
        imax: "ATC_RAT_PIT_IMAX",
        fltt: "ATC_RAT_PIT_FLTT",
        flte: "ATC_RAT_PIT_FLTE",
        fltd: "ATC_RAT_PIT_FLTD",
    },
    AxisNames {
        angle_p: "ATC_ANG_YAW_P",
        accel_max: "ATC_ACCEL_Y_MAX",
        rate_max: "ATC_RATE_Y_MAX",
        p: "ATC_RAT_YAW_P",
        i: "ATC_RAT_YAW_I",
        d: "ATC_RAT_YAW_D",
        ff: "ATC_RAT_YAW_FF",
        imax: "ATC_RAT_YAW_IMAX",
        fltt: "ATC_RAT_YAW_FLTT",
        flte: "ATC_RAT_YAW_FLTE",
        fltd: "ATC_RAT_YAW_FLTD",
    },
];

/// Centimetres per metre: ArduPilot's altitude loop works in cm.
const CM: f64 = 100.0;

/// The ArduPilot parameters of cascade gains flown by `vehicle`, with a
/// warning for each value outside ArduPilot's documented range. The map
/// (`docs/cascade.md`):
/// - angle P as it is, the acceleration limits 0 (ArduPilot's angle loop is
///   then a pure P), rate limits in deg/s;
/// - ArduPilot has no K: its rate P, I and D are K P, K I and K D; FF, the
///   integrator limit and the derivative cutoff (FLTD) as they are, no
///   target or error filter (FLTT = FLTE = 0: off, below the documented
///   range, so warned). One difference remains: ArduPilot's D acts on the
///   error's derivative, quadtune's (PX4's) on the measured rate's, which
///   agree while the rate setpoint is steady;
/// - altitude in centimetres: position P, velocity P, I, D and the
///   integrator limit (cm/s^2); the acceleration stage a pure feed-forward,
///   throttle = MOT_THST_HOVER (1 + a/g), so PSC_ACCZ_P = I = D = 0 and
///   PSC_ACCZ_FF = 10 MOT_THST_HOVER / g per cm/s^2 (its output is in d%, a
///   thousandth of the throttle), with MOT_THST_HOVER = m g / (4 b
///   Omega_max^2).
pub fn export(
    gains: &quadtune_sim::CascadeGains,
    vehicle: &quadtune_sim::Vehicle,
    controller: &quadtune_sim::ControllerSettings,
) -> Result<Export, String> {
    let z = &gains.altitude;
    if z.k != 1.0 || z.ff != 0.0 {
        return Err(format!(
            "cascade.altitude: ArduPilot's velocity loop has no K or feed-forward of its own; got k {}, ff {}",
            z.k, z.ff
        ));
    }
    let hover = controller.hover_thrust(vehicle);
    let deg = f64::to_degrees;
    let mut params = Vec::new();
    for (n, g) in ATTITUDE.iter().zip([&gains.roll, &gains.pitch, &gains.yaw]) {
        params.extend([
            (n.angle_p, g.outer_p),
            (n.accel_max, 0.0),
            (n.rate_max, deg(g.rate_max)),
            (n.p, g.k * g.p),
            (n.i, g.k * g.i),
            (n.d, g.k * g.d),
            (n.ff, g.ff),
            (n.imax, g.int_lim),
            (n.fltt, 0.0),
            (n.flte, 0.0),
            (n.fltd, g.d_cutoff_hz),
        ]);
    }
    params.extend([
        ("PSC_POSZ_P", z.outer_p),
        ("PSC_VELZ_P", z.p),
        ("PSC_VELZ_I", z.i),
        ("PSC_VELZ_D", z.d),
        ("PSC_VELZ_IMAX", z.int_lim * CM),
        ("PSC_VELZ_FLTD", z.d_cutoff_hz),
        ("PSC_ACCZ_P", 0.0),
        ("PSC_ACCZ_I", 0.0),
        ("PSC_ACCZ_D", 0.0),
        ("PSC_ACCZ_FF", 1000.0 * hover / (CM * vehicle.gravity_m_s2)),
        ("MOT_THST_HOVER", hover),
        ("PILOT_SPEED_UP", z.rate_max * CM),
    ]);
    let warnings = range_warnings(&params);
    Ok(Export { params, warnings })
}

/// The cascade gains a `.parm` file sets (K = 1: ArduPilot's gains are
/// K P, K I, K D). Every parameter [`export`] writes is required but the
/// acceleration stage, the acceleration limits and the hover throttle,
/// which the model does not take from a file; the climb-rate limit is
/// PILOT_SPEED_UP, the one AltHold flies.
pub fn import(file: &ParmFile, origin: &Path) -> Result<quadtune_sim::CascadeGains, Error> {
    let v = |name: &'static str| file.require(name, origin);
    let attitude = |n: &AxisNames| -> Result<quadtune_sim::CascadeLoopGains, Error> {
        Ok(quadtune_sim::CascadeLoopGains {
            outer_p: v(n.angle_p)?,
            rate_max: v(n.rate_max)?.to_radians(),
            p: v(n.p)?,
            i: v(n.i)?,
            d: v(n.d)?,
            k: 1.0,
            ff: v(n.ff)?,
            int_lim: v(n.imax)?,
            d_cutoff_hz: v(n.fltd)?,
        })
    };
    let [roll, pitch, yaw] = &ATTITUDE;
    Ok(quadtune_sim::CascadeGains {
        roll: attitude(roll)?,
        pitch: attitude(pitch)?,
        yaw: attitude(yaw)?,
        altitude: quadtune_sim::CascadeLoopGains {
            outer_p: v("PSC_POSZ_P")?,
            rate_max: v("PILOT_SPEED_UP")? / CM,
            p: v("PSC_VELZ_P")?,
            i: v("PSC_VELZ_I")?,
            d: v("PSC_VELZ_D")?,
            k: 1.0,
            ff: 0.0,
            int_lim: v("PSC_VELZ_IMAX")? / CM,
            d_cutoff_hz: v("PSC_VELZ_FLTD")?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names, exactly as ArduPilot spells them (Copter 4.6; master
    /// renames the PSC_*Z gains to PSC_D_* in metres).
    #[test]
    fn the_parameter_names_are_ardupilots_own() {
        let names: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        let mut want: Vec<String> = Vec::new();
        // AC_AttitudeControl.cpp: the angle P gains and the rate limits.
        want.extend(["ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P"].map(String::from));
        want.extend(["ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"].map(String::from));
        want.extend(["ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"].map(String::from));
        // AC_AttitudeControl_Multi.cpp: each axis's AC_PID, prefix ATC_RAT_{RLL,PIT,YAW}_.
        for axis in ["RLL", "PIT", "YAW"] {
            for term in ["P", "I", "D", "FF", "IMAX", "FLTT", "FLTE", "FLTD"] {
                want.push(format!("ATC_RAT_{axis}_{term}"));
            }
        }
        // AC_PosControl.cpp (Copter 4.6): the z position P, velocity and acceleration PIDs.
        want.extend(
            [
                "PSC_POSZ_P",
                "PSC_VELZ_P",
                "PSC_VELZ_I",
                "PSC_VELZ_D",
                "PSC_VELZ_IMAX",
                "PSC_VELZ_FLTD",
                "PSC_ACCZ_P",
                "PSC_ACCZ_I",
                "PSC_ACCZ_D",
                "PSC_ACCZ_FF",
            ]
            .map(String::from),
        );
        // AP_MotorsMulticopter.cpp.
        want.push("MOT_THST_HOVER".into());
        // ArduCopter/Parameters.cpp.
        want.push("PILOT_SPEED_UP".into());
        assert_eq!(names, want);
        assert!(PARAMS.iter().all(|p| p.name.len() <= MAX_NAME));
        // Every default inside its own documented range but two, as
        // ArduPilot documents them: PSC_VELZ_I defaults to 0, below its
        // @Range of 0.02-1.00, and PSC_VELZ_IMAX to 1000, above 1-8.
        let defaults: Vec<(&str, f64)> = PARAMS.iter().map(|p| (p.name, p.default)).collect();
        let w = range_warnings(&defaults);
        assert!(
            w.len() == 2
                && w[0].starts_with("PSC_VELZ_I = 0 ")
                && w[1].starts_with("PSC_VELZ_IMAX = 1000 "),
            "{w:?}"
        );
    }

    fn a_cascade(k: f64) -> quadtune_sim::CascadeGains {
        let l = |outer_p, p, i, d| quadtune_sim::CascadeLoopGains {
            outer_p,
            rate_max: 3.5,
            p,
            i,
            d,
            k,
            ff: 0.01,
            int_lim: 0.3,
            d_cutoff_hz: 25.0,
        };
        quadtune_sim::CascadeGains {
            roll: l(6.5, 0.14, 0.21, 0.0031),
            pitch: l(6.0, 0.15, 0.2, 0.003),
            yaw: l(4.5, 0.2, 0.1, 0.0),
            altitude: quadtune_sim::CascadeLoopGains {
                outer_p: 1.5,
                rate_max: 2.5,
                p: 5.0,
                i: 0.5,
                d: 0.0,
                k: 1.0,
                ff: 0.0,
                int_lim: 9.81,
                d_cutoff_hz: 5.0,
            },
        }
    }

    /// export, write, read, import: the same gains (K folded into P, I and
    /// D, as ArduPilot has no K), but the degrees round trip (1e-15).
    #[test]
    fn export_then_import_gives_back_the_same_gains() {
        let v = quadtune_sim::Vehicle::PAPER;
        for k in [1.0, 1.25] {
            let gains = a_cascade(k);
            let out = export(&gains, &v, &Default::default()).unwrap();
            let text = ParmFile::of(&out.params).to_text("quadtune export");
            let back = import(
                &ParmFile::parse(&text, Path::new("v.parm")).unwrap(),
                Path::new("v.parm"),
            )
            .unwrap();
            for axis in quadtune_sim::Axis::ALL {
                let (a, b) = (gains.axis(axis), back.axis(axis));
                assert!(
                    (a.rate_max - b.rate_max).abs() < 1e-15 * a.rate_max,
                    "{axis}"
                );
                let folded = quadtune_sim::CascadeLoopGains {
                    p: a.k * a.p,
                    i: a.k * a.i,
                    d: a.k * a.d,
                    k: 1.0,
                    rate_max: b.rate_max,
                    ..*a
                };
                assert_eq!(folded, *b, "{axis}, K {k}");
            }
            assert!(
                out.params.iter().all(|(n, _)| param(n).is_some()),
                "every name ArduPilot's"
            );
        }
    }

    /// Table 1's vehicle: the hover throttle 0.162 is below ArduPilot's
    /// MOT_THST_HOVER range, and the pure-feed-forward acceleration stage
    /// below PSC_ACCZ_P's; both are named, and the throttle map holds:
    /// 0.001 PSC_ACCZ_FF a [cm/s^2] = MOT_THST_HOVER a / g.
    #[test]
    fn the_hover_throttle_and_the_acceleration_stage_are_named_when_out_of_range() {
        let v = quadtune_sim::Vehicle::PAPER;
        let out = export(&a_cascade(1.0), &v, &Default::default()).unwrap();
        let get = |n: &str| out.params.iter().find(|(m, _)| *m == n).unwrap().1;
        let hover = get("MOT_THST_HOVER");
        assert!((hover - 0.16214).abs() < 1e-5);
        assert!((0.001 * get("PSC_ACCZ_FF") * 100.0 - hover / v.gravity_m_s2).abs() < 1e-15);
        let warned: Vec<&str> = out
            .warnings
            .iter()
            .map(|w| w.split(' ').next().unwrap())
            .collect();
        for name in ["MOT_THST_HOVER", "PSC_ACCZ_P", "ATC_RAT_RLL_FLTT"] {
            assert!(warned.contains(&name), "{name}: {:?}", out.warnings);
        }
        let mut g = a_cascade(1.0);
        g.altitude.ff = 0.2;
        assert!(
            export(&g, &v, &Default::default())
                .unwrap_err()
                .starts_with("cascade.altitude:")
        );
    }

    #[test]
    fn a_written_file_reads_back_as_the_same_values() {
        let values = [
            ("ATC_ANG_RLL_P", 6.5),
            ("ATC_RAT_RLL_P", 0.123456789),
            ("MOT_THST_HOVER", 0.42),
        ];
        let text = ParmFile::of(&values).to_text("written by quadtune\nfor a test");
        assert!(
            text.starts_with("# written by quadtune\n# for a test\nATC_ANG_RLL_P,6.5\n"),
            "{text}"
        );
        let back = ParmFile::parse(&text, Path::new("v.parm")).unwrap();
        for (name, v) in values {
            assert_eq!(back.get(name), Some(v), "{name}");
        }
        // A comment that carries a row stays a comment.
        let text = ParmFile::of(&values[..1]).to_text("x\nATC_RAT_RLL_P,9\rATC_RAT_PIT_P,9");
        let back = ParmFile::parse(&text, Path::new("v.parm")).unwrap();
        assert_eq!(back.params, [("ATC_ANG_RLL_P".to_string(), 6.5)], "{text}");
        assert!(!text.contains('\r'), "{text:?}");
        // MAVProxy writes NAME VALUE with spaces; that reads too.
        let spaced = ParmFile::parse("ATC_ANG_RLL_P    6.500000\n", Path::new("v.parm")).unwrap();
        assert_eq!(spaced.get("ATC_ANG_RLL_P"), Some(6.5));
    }

    #[test]
    fn bad_lines_are_named_with_their_line_and_parameter() {
        let at = |text: &str| {
            ParmFile::parse(text, Path::new("v.parm"))
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            at("# head\nATC_ANG_RLL_P,fast\n"),
            "v.parm:2: ATC_ANG_RLL_P: value \"fast\" is not a number"
        );
        assert!(at("ATC_ANG_RLL_P,4.5 # inline\n").starts_with("v.parm:1: expected NAME,VALUE"));
        assert!(at("atc_ang_rll_p,4.5\n").contains("not an ArduPilot parameter name"));
        assert!(at("1\t1\tMC_ROLL_P\t6.5\t9\n").contains("PX4 (QGroundControl) parameter file"));
        let file = ParmFile::parse("", Path::new("v.parm")).unwrap();
        assert_eq!(
            file.require("PSC_POSZ_P", Path::new("v.parm"))
                .unwrap_err()
                .to_string(),
            "v.parm: PSC_POSZ_P: missing; an ArduPilot parameter file for quadtune sets it"
        );
    }

    #[test]
    fn a_value_outside_the_documented_range_is_a_warning_naming_it() {
        let w = range_warnings(&[
            ("ATC_RAT_RLL_P", 0.9),
            ("ATC_ANG_RLL_P", 6.0),
            ("NOT_OURS", 1e9),
        ]);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("ATC_RAT_RLL_P = 0.9 is outside ArduPilot's range [0.01, 0.5]"));
    }

    #[test]
    fn a_whole_vehicle_dump_reads_and_counts_what_is_not_modelled() {
        let mut text = String::from("# Mission Planner dump\n");
        for p in PARAMS {
            text += &format!("{},{}\n", p.name, p.default);
        }
        for k in 0..500 {
            text += &format!("SERVO{}_FUNCTION,{k}\n", k % 16);
        }
        let file = ParmFile::parse(&text, Path::new("dump.parm")).unwrap();
        assert_eq!(file.unmodelled(), 500);
        assert_eq!(file.get("MOT_THST_HOVER"), Some(0.35));
    }
}
