//! ArduPilot .parm files (`NAME VALUE` or `NAME,VALUE`, `#` comments), as Mission Planner and
//! MAVProxy write them. Errors name the file, the line and the parameter.

use super::HostError;

/// Parses ArduPilot .parm text into (name, value) pairs.
pub fn parse_parm(path: &str, text: &str) -> Result<Vec<(String, f32)>, HostError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty());
        let (Some(name), Some(value), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(HostError::Parm {
                path: path.into(),
                line: i + 1,
                message: format!("expected `NAME VALUE`, got `{line}`"),
            });
        };
        if name.len() > 16
            || !name
                .chars()
                .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
        {
            return Err(HostError::Parm {
                path: path.into(),
                line: i + 1,
                message: format!("`{name}` is not an ArduPilot parameter name"),
            });
        }
        let v: f32 = value.parse().map_err(|_| HostError::Parm {
            path: path.into(),
            line: i + 1,
            message: format!("value of {name}: expected a number, got `{value}`"),
        })?;
        if !v.is_finite() {
            return Err(HostError::Parm {
                path: path.into(),
                line: i + 1,
                message: format!("value of {name} is not finite"),
            });
        }
        out.push((name.to_string(), v));
    }
    Ok(out)
}
