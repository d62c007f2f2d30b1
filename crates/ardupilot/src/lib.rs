//! quadtune-ardupilot: ArduPilot Copter's attitude and altitude controllers
//! as parameters. [`PARAMS`] lists the parameters quadtune's cascade models,
//! each with its unit, default and range from ArduPilot's `@Param`
//! documentation (AC_AttitudeControl, AC_PID, AC_PosControl, AP_Motors;
//! Copter 4.6 names, centimetre units); [`ParmFile`] reads and writes the
//! `.parm` file that Mission Planner and MAVProxy load: one `NAME,VALUE`
//! per line, `#` comment lines. Errors name the file, the line and the
//! parameter. The forms the parameters enter are in `docs/cascade.md`.

#![deny(missing_docs)]

use std::fmt::Write as _;
use std::path::Path;

pub use quadtune_params::{Error, ParamDef};

const ATT: &str = "libraries/AC_AttitudeControl/AC_AttitudeControl.cpp";
const MULTI: &str = "libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp";
const POS: &str = "libraries/AC_AttitudeControl/AC_PosControl.cpp";
const MOT: &str = "libraries/AP_Motors/AP_MotorsMulticopter.cpp";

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
pub const PARAMS: [ParamDef; 38] = [
    def("ATC_ANG_RLL_P", "1/s", 4.5, 3.0, 12.0, ATT),
    def("ATC_ANG_PIT_P", "1/s", 4.5, 3.0, 12.0, ATT),
    def("ATC_ANG_YAW_P", "1/s", 4.5, 3.0, 12.0, ATT),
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
    def("PSC_ACCZ_P", "d%/(cm/s^2)", 0.5, 0.2, 1.5, POS),
    def("PSC_ACCZ_I", "d%/(cm/s)", 1.0, 0.0, 3.0, POS),
    def("PSC_ACCZ_D", "d%/(cm/s^3)", 0.0, 0.0, 0.4, POS),
    def("MOT_THST_HOVER", "throttle 0..1", 0.35, 0.2, 0.8, MOT),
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
        for line in comment.lines() {
            let _ = writeln!(s, "# {line}");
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
                "PSC_ACCZ_P",
                "PSC_ACCZ_I",
                "PSC_ACCZ_D",
            ]
            .map(String::from),
        );
        // AP_MotorsMulticopter.cpp.
        want.push("MOT_THST_HOVER".into());
        assert_eq!(names, want);
        assert!(PARAMS.iter().all(|p| p.name.len() <= MAX_NAME));
        // Every default inside its own documented range but one: ArduPilot's
        // PSC_VELZ_I defaults to 0, below its @Range of 0.02-1.00.
        let defaults: Vec<(&str, f64)> = PARAMS.iter().map(|p| (p.name, p.default)).collect();
        let w = range_warnings(&defaults);
        assert!(w.len() == 1 && w[0].starts_with("PSC_VELZ_I = 0 "), "{w:?}");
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
