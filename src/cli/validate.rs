//! Value parsers (`#[arg(value_parser = ...)]`) for the numeric command-line arguments.
//!
//! Checking at parse time means a bad number never reaches the code that would misuse it
//! (`Duration::from_secs_f64` panics on NaN, a speed-up of infinity busy-loops, a zero system
//! id never sends a HEARTBEAT), and clap's error already names the argument and the value
//! ("invalid value 'nan' for '--speedup <SPEEDUP>': ..."), so each parser only says what is
//! wrong with the number. Every range is bounded above: a value nobody means (1e300) is refused
//! rather than carried into arithmetic.

/// Parses a finite number; NaN and the infinities are refused by name.
fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_nan() {
        return Err("NaN is not a value".into());
    }
    if v.is_infinite() {
        return Err("an infinite value is not allowed".into());
    }
    Ok(v)
}

/// A finite number from `lo` to `hi`, both included.
pub fn f64_in(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| {
        let v = finite(s)?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!("{v} is outside {lo}..={hi}"))
        }
    }
}

/// A finite number above `lo` (excluded: zero where zero would mean "never" or divide) and at
/// most `hi`.
pub fn f64_above(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| {
        let v = finite(s)?;
        if v > lo && v <= hi {
            Ok(v)
        } else {
            Err(format!("expected more than {lo} and at most {hi}"))
        }
    }
}

/// `f64_in` for the arguments stored as f32.
pub fn f32_in(lo: f32, hi: f32) -> impl Fn(&str) -> Result<f32, String> + Clone + Send + Sync {
    move |s| f64_in(lo as f64, hi as f64)(s).map(|v| v as f32)
}

/// A whole number from `lo` to `hi`, both included, for counts and sizes.
pub fn count_in(
    lo: usize,
    hi: usize,
) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync {
    move |s| {
        let v: usize = s
            .trim()
            .parse()
            .map_err(|_| format!("'{s}' is not a whole number from {lo} to {hi}"))?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!("{v} is outside {lo}..={hi}"))
        }
    }
}

/// A MAVLink system or component id: 0 is the broadcast address, never one's own.
pub fn mavlink_id(s: &str) -> Result<u8, String> {
    match s.trim().parse::<u8>() {
        Ok(0) => Err("0 is MAVLink's broadcast id; expected 1 to 255".into()),
        Ok(v) => Ok(v),
        Err(_) => Err(format!("'{s}' is not a MAVLink id from 1 to 255")),
    }
}

/// Highest ArduPilot motor number (MOT_1..MOT_12, functions 33-40 and 82-85).
pub const MAX_MOTOR: u8 = 12;

/// An ArduPilot motor number, 1-based; whether the vehicle has that motor is asked of the
/// vehicle itself.
pub fn motor_number(s: &str) -> Result<u8, String> {
    let bad = || format!("expected an ArduPilot motor number from 1 to {MAX_MOTOR}");
    match s.trim().parse::<u64>() {
        Ok(v) if (1..=MAX_MOTOR as u64).contains(&v) => Ok(v as u8),
        _ => Err(bad()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_refuse_what_falls_outside_and_say_so() {
        let p = f64_above(0.0, 1000.0);
        assert_eq!(p("4"), Ok(4.0));
        assert!(p("0").unwrap_err().contains("more than 0 and at most 1000"));
        assert!(p("nan").unwrap_err().contains("NaN"));
        assert!(p("inf").unwrap_err().contains("infinite"));
        assert!(p("1e300").is_err());
        assert!(p("fast").unwrap_err().contains("not a number"));
        let p = f64_in(-50.0, 50.0);
        assert_eq!(p("-3.5"), Ok(-3.5));
        assert!(p("-51").is_err());
        assert_eq!(count_in(1, 4)("4"), Ok(4));
        assert!(count_in(1, 4)("0").is_err());
        assert!(mavlink_id("0").unwrap_err().contains("broadcast"));
        assert_eq!(mavlink_id("255"), Ok(255));
        assert!(mavlink_id("256").is_err());
        assert_eq!(motor_number("12"), Ok(12));
        for bad in ["0", "13", "256", "-1", "x"] {
            assert!(motor_number(bad).unwrap_err().contains("1 to 12"), "{bad}");
        }
    }
}
