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

/// 1-based line where the dotted field `table.key` (`neural_fly.p0`) is written, or 0 when it
/// is absent (a default). The table headers are followed, so a key of the same name in another
/// table (`[effectiveness] p0`) is not taken for it.
pub fn line_of_field(text: &str, dotted: &str) -> usize {
    let mut table = String::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') {
            table = line
                .trim_start_matches('[')
                .trim_end_matches(']')
                .trim()
                .replace(' ', "");
            continue;
        }
        let Some(eq) = line.find('=') else { continue };
        let key: String = line[..eq]
            .split('.')
            .map(|part| part.trim().trim_matches('"'))
            .collect::<Vec<_>>()
            .join(".");
        let full = if table.is_empty() {
            key
        } else {
            format!("{table}.{key}")
        };
        if full == dotted {
            return i + 1;
        }
    }
    0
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

    #[test]
    fn a_field_is_found_in_its_own_table() {
        let t = "[effectiveness]\np0 = 1\n\n[neural_fly]\nq = 2 # p0 = 3\np0 = 9\n";
        assert_eq!(line_of_field(t, "neural_fly.p0"), 6);
        assert_eq!(line_of_field(t, "effectiveness.p0"), 2);
        assert_eq!(line_of_field(t, "rpm.p0"), 0);
        assert_eq!(line_of_field("a.b = 1\n", "a.b"), 1);
    }
}
