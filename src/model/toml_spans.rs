//! Turning byte spans from the `toml` crate into the line and field a user can find.

/// 1-based line number of byte offset `at` in `text`.
pub fn line_of(text: &str, at: usize) -> usize {
    let at = at.min(text.len());
    text.as_bytes()[..at]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The key written on the line that holds byte offset `at` (the text before `=`), or the table
/// header (`[name]`, `[[name]]`) when that line is one. Empty when the line has neither.
pub fn key_on_line(text: &str, at: usize) -> String {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |p| p + 1);
    let end = text[at..].find('\n').map_or(text.len(), |p| at + p);
    let line = text[start..end].trim();
    if let Some(eq) = line.find('=') {
        return line[..eq].trim().trim_matches('"').to_string();
    }
    line.trim_start_matches('[')
        .trim_end_matches(']')
        .trim()
        .to_string()
}

/// The field a serde message names (``missing field `mass_kg` ``, ``unknown field `x` ``), if any.
pub fn field_in_message(message: &str) -> Option<String> {
    let start = message.find('`')? + 1;
    let len = message[start..].find('`')?;
    Some(message[start..start + len].to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_keys_are_found() {
        let t = "a = 1\n[output]\npwm_min = 9\n";
        assert_eq!(line_of(t, 0), 1);
        let at = t.find("9").unwrap();
        assert_eq!(line_of(t, at), 3);
        assert_eq!(key_on_line(t, at), "pwm_min");
        assert_eq!(key_on_line(t, t.find("output").unwrap()), "output");
        assert_eq!(
            field_in_message("missing field `mass_kg`").as_deref(),
            Some("mass_kg")
        );
        assert_eq!(field_in_message("no backticks"), None);
    }
}
