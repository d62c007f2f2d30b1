//! quadtune-params: what the flight-stack crates (`quadtune-px4`,
//! `quadtune-ardupilot`) share. A stack's parameter is a [`ParamDef`]: its
//! name, unit, default and documented range, and where the stack defines
//! it; [`range_warnings`] names every value outside its range;
//! [`comment_lines`] writes free text as comment lines no reader can take
//! for a parameter; [`Error`] is a parameter file's error, by file, line
//! and parameter.

#![deny(missing_docs)]

use std::path::PathBuf;

/// One flight-stack parameter quadtune models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// Its name, exactly as the stack spells it.
    pub name: &'static str,
    /// Its unit, as the stack documents it or its use implies.
    pub unit: &'static str,
    /// The stack's default.
    pub default: f64,
    /// The documented minimum.
    pub min: f64,
    /// The documented maximum, where there is one.
    pub max: Option<f64>,
    /// Where the stack defines it (a path in its repository).
    pub source: &'static str,
}

impl ParamDef {
    /// A definition, in table order: name, unit, default, min, max, source.
    pub const fn new(
        name: &'static str,
        unit: &'static str,
        default: f64,
        min: f64,
        max: Option<f64>,
        source: &'static str,
    ) -> Self {
        Self {
            name,
            unit,
            default,
            min,
            max,
            source,
        }
    }
}

/// The definition of `name` in `defs`.
pub fn find<'a>(defs: &'a [ParamDef], name: &str) -> Option<&'a ParamDef> {
    defs.iter().find(|p| p.name == name)
}

/// A warning for each of `params` outside its range in `defs`, naming the
/// parameter, its value, `stack`'s range and where it is defined.
pub fn range_warnings(defs: &[ParamDef], stack: &str, params: &[(&str, f64)]) -> Vec<String> {
    params
        .iter()
        .filter_map(|&(name, v)| {
            let d = find(defs, name)?;
            let above = d.max.is_some_and(|max| v > max);
            (v < d.min || above).then(|| {
                let max = d.max.map_or("no maximum".to_string(), |m| m.to_string());
                format!(
                    "{name} = {v} is outside {stack}'s range [{}, {max}] ({})",
                    d.min, d.source
                )
            })
        })
        .collect()
}

/// `text` as `#` comment lines of a parameter file, one per line of
/// `text`: every other control character, and Unicode's line and
/// paragraph separators, is written as its Rust escape (`\r`, `\u{2028}`),
/// so nothing in `text` (a scenario's name, a file name) can end a comment
/// and start a parameter row, whatever reader loads the file.
pub fn comment_lines(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split('\n').map(|line| {
        let mut s = String::with_capacity(line.len() + 2);
        s.push_str("# ");
        for c in line.chars() {
            if c.is_control() || matches!(c, '\u{2028}' | '\u{2029}') {
                s.extend(c.escape_default());
            } else {
                s.push(c);
            }
        }
        s
    })
}

/// What a stack's export gives: its parameters, and one warning per value
/// outside the stack's documented range.
#[derive(Debug, Clone, PartialEq)]
pub struct Export {
    /// (name, value), in the order the stack groups them.
    pub params: Vec<(&'static str, f64)>,
    /// One line per value outside the stack's documented range.
    pub warnings: Vec<String>,
}

/// Why a parameter file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A line that is not a row of the file's format.
    #[error("{}:{line}: {reason}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// The line (1-based).
        line: usize,
        /// What is wrong, naming the parameter where there is one.
        reason: String,
    },
    /// A parameter that must be there is not.
    #[error("{}: {name}: missing; {stack} parameter file for quadtune sets it", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// The parameter.
        name: &'static str,
        /// Whose file it is ("a PX4", "an ArduPilot .parm").
        stack: &'static str,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_outside_its_range_is_named_once() {
        let defs = [
            ParamDef::new("A_P", "", 1.0, 0.5, Some(2.0), "a.yaml"),
            ParamDef::new("B_I", "", 0.0, 0.0, None, "b.yaml"),
        ];
        let w = range_warnings(&defs, "X", &[("A_P", 2.5), ("B_I", 1e9), ("C", -1.0)]);
        assert_eq!(w, ["A_P = 2.5 is outside X's range [0.5, 2] (a.yaml)"]);
        assert!(range_warnings(&defs, "X", &[("B_I", -0.1)])[0].contains("no maximum"));
    }

    #[test]
    fn no_comment_text_can_start_a_row() {
        let hostile = "x\n1\t1\tMC_ROLL_P\t9\t9\r2\t1\tMC_ROLL_I\t9\t9\u{2028}\u{85}\u{0}end";
        let lines: Vec<String> = comment_lines(hostile).collect();
        assert_eq!(
            lines,
            [
                "# x",
                "# 1\\t1\\tMC_ROLL_P\\t9\\t9\\r2\\t1\\tMC_ROLL_I\\t9\\t9\\u{2028}\\u{85}\\u{0}end"
            ]
        );
        // Every line a reader splits the text into is a comment.
        let text = lines.join("\n");
        for line in text.split(['\n', '\r', '\u{2028}', '\u{2029}', '\u{85}']) {
            assert!(line.starts_with("# "), "{line:?}");
        }
        assert_eq!(comment_lines("plain").collect::<Vec<_>>(), ["# plain"]);
    }
}
