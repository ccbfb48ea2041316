//! The simulated autopilot's parameter table, served through the MAVLink PARAM protocol.
//!
//! Names and defaults follow ArduCopter's, so a bridge reads the same parameters from the
//! embedded vehicle as from SITL or a Cube. `.parm` files (MAVProxy/Mission Planner format:
//! `NAME VALUE` or `NAME,VALUE`, `#` comments) load on top, as they do on SITL.

use std::path::Path;

/// The longest name MAVLink's PARAM messages can carry.
pub const PARAM_NAME_MAX: usize = 16;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParamError {
    #[error("{file}:{line}: expected `NAME VALUE`, found {found:?}")]
    Syntax {
        file: String,
        line: usize,
        found: String,
    },
    #[error("{file}:{line}: parameter {name}: value {value:?} is not a finite number")]
    Value {
        file: String,
        line: usize,
        name: String,
        value: String,
    },
    #[error("{file}:{line}: parameter name {name:?} is longer than {PARAM_NAME_MAX} characters")]
    NameTooLong {
        file: String,
        line: usize,
        name: String,
    },
    #[error("cannot read {file}: {reason}")]
    Io { file: String, reason: String },
}

/// Ordered table: a parameter's index is its position, as PARAM_VALUE reports it.
#[derive(Clone, Debug, Default)]
pub struct ParamTable {
    entries: Vec<(String, f32)>,
}

impl ParamTable {
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn get(&self, name: &str) -> Option<f32> {
        self.entries
            .iter()
            .find(|(n, _)| n == name)
            .map(|&(_, v)| v)
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.entries.iter().position(|(n, _)| n == name)
    }

    pub fn at(&self, index: usize) -> Option<(&str, f32)> {
        self.entries.get(index).map(|(n, v)| (n.as_str(), *v))
    }

    /// Sets or adds `name`. Returns false (and changes nothing) for a name MAVLink cannot carry
    /// or a value that is not finite.
    pub fn set(&mut self, name: &str, value: f32) -> bool {
        if name.is_empty() || name.len() > PARAM_NAME_MAX || !value.is_finite() {
            return false;
        }
        match self.entries.iter_mut().find(|(n, _)| n == name) {
            Some(entry) => entry.1 = value,
            None => self.entries.push((name.to_string(), value)),
        }
        true
    }

    /// Sets `name` only when it exists, as PARAM_SET does on ArduPilot.
    pub fn set_existing(&mut self, name: &str, value: f32) -> bool {
        self.index_of(name).is_some() && self.set(name, value)
    }

    /// Parses `.parm` text; `file` names it in errors.
    pub fn load_parm_str(&mut self, text: &str, file: &str) -> Result<usize, ParamError> {
        let mut count = 0;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let content = raw.split('#').next().unwrap_or("").trim();
            if content.is_empty() {
                continue;
            }
            let mut fields = content
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|f| !f.is_empty());
            let (Some(name), Some(value), None) = (fields.next(), fields.next(), fields.next())
            else {
                return Err(ParamError::Syntax {
                    file: file.into(),
                    line,
                    found: raw.to_string(),
                });
            };
            if name.len() > PARAM_NAME_MAX {
                return Err(ParamError::NameTooLong {
                    file: file.into(),
                    line,
                    name: name.into(),
                });
            }
            let parsed: f32 = value
                .parse()
                .ok()
                .filter(|v: &f32| v.is_finite())
                .ok_or_else(|| ParamError::Value {
                    file: file.into(),
                    line,
                    name: name.into(),
                    value: value.into(),
                })?;
            self.set(name, parsed);
            count += 1;
        }
        Ok(count)
    }

    pub fn load_parm_file(&mut self, path: &Path) -> Result<usize, ParamError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ParamError::Io {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        self.load_parm_str(&text, &file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parm_text_loads_and_bad_lines_name_file_line_and_field() {
        let mut t = ParamTable::default();
        let n = t
            .load_parm_str(
                "# octa\nFRAME_CLASS 17\nSERVO1_FUNCTION,33\n\nMOT_SPIN_MIN 0.15 # idle\n",
                "a.parm",
            )
            .unwrap();
        assert_eq!(n, 3);
        assert_eq!(t.get("FRAME_CLASS"), Some(17.0));
        assert_eq!(t.get("SERVO1_FUNCTION"), Some(33.0));
        assert_eq!(t.index_of("MOT_SPIN_MIN"), Some(2));

        let err = t
            .load_parm_str("FRAME_CLASS 17\nMOT_SPIN_MAX nan\n", "b.parm")
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "b.parm:2: parameter MOT_SPIN_MAX: value \"nan\" is not a finite number"
        );
        let err = t.load_parm_str("JUST_A_NAME\n", "c.parm").unwrap_err();
        assert!(matches!(err, ParamError::Syntax { line: 1, .. }), "{err}");
        let err = t
            .load_parm_str("A_VERY_LONG_PARAMETER_NAME 1\n", "d.parm")
            .unwrap_err();
        assert!(
            matches!(err, ParamError::NameTooLong { line: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn set_refuses_what_mavlink_cannot_carry() {
        let mut t = ParamTable::default();
        assert!(!t.set("X", f32::NAN));
        assert!(!t.set("ABCDEFGHIJKLMNOPQ", 1.0));
        assert!(!t.set_existing("MISSING", 1.0));
        assert!(t.set("MISSING", 1.0) && t.set_existing("MISSING", 2.0));
        assert_eq!(t.get("MISSING"), Some(2.0));
    }
}
