//! Parsers for the numbers the command lines take (`value_parser = bus::args::seconds, allow_negative_numbers = true`), so
//! that every tool refuses the same nonsense the same way: a clap usage error (exit 2) naming
//! the option, instead of a NaN that never compares true (`--patrol nan` would never end a
//! run) or a negative time that means nothing.

/// The longest duration any option takes, 10⁷ s (about 115 days): longer than any run, and far
/// enough from `Duration`'s and `Instant`'s limits that adding it to now cannot overflow
/// (`Duration::from_secs_f64(1e300)` panics).
pub const MAX_SECONDS: f64 = 1e7;

fn number(text: &str) -> Result<f64, String> {
    let x: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("{text} is not a finite number"))
    }
}

/// A duration in seconds: finite, zero or more, at most [`MAX_SECONDS`].
pub fn seconds(text: &str) -> Result<f64, String> {
    match number(text)? {
        x if x < 0.0 => Err(format!("{x} s: a duration cannot be negative")),
        x if x > MAX_SECONDS => Err(format!("{x} s: at most {MAX_SECONDS:e} s")),
        x => Ok(x),
    }
}

/// A duration in seconds that must be more than zero (a period, a time step), at most
/// [`MAX_SECONDS`].
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    match seconds(text)? {
        x if x <= 0.0 => Err(format!("{x} s: expected more than 0 seconds")),
        x => Ok(x),
    }
}

/// A rate, speed or factor: finite and more than zero.
pub fn positive(text: &str) -> Result<f64, String> {
    match number(text)? {
        x if x > 0.0 => Ok(x),
        x => Err(format!("{x}: expected a number more than 0")),
    }
}

/// A magnitude (a noise level, a speed bound): finite, zero or more.
pub fn non_negative(text: &str) -> Result<f64, String> {
    match number(text)? {
        x if x >= 0.0 => Ok(x),
        x => Err(format!("{x}: expected 0 or more")),
    }
}

/// A probability: 0 to 1.
pub fn probability(text: &str) -> Result<f64, String> {
    match number(text)? {
        x if (0.0..=1.0).contains(&x) => Ok(x),
        x => Err(format!("{x}: expected a probability from 0 to 1")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinite_and_negative_numbers_are_refused() {
        for bad in [
            "nan", "NaN", "inf", "-inf", "infinity", "-1", "-0.001", "x", "",
        ] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
        assert_eq!(seconds("0"), Ok(0.0));
        assert_eq!(seconds(" 2.5 "), Ok(2.5));
        assert!(positive_seconds("0").is_err());
        assert_eq!(positive_seconds("1e-3"), Ok(1e-3));
        assert!(positive("0").is_err() && positive("nan").is_err());
        assert_eq!(non_negative("0"), Ok(0.0));
        assert!(non_negative("-2").is_err());
        assert!(probability("1.01").is_err() && probability("-0.1").is_err());
        assert_eq!(probability("1"), Ok(1.0));
        assert!(seconds("-1").unwrap_err().contains("negative"));
        assert!(seconds("1e300").is_err() && positive_seconds("1e8").is_err());
        assert_eq!(seconds("1e7"), Ok(MAX_SECONDS));
    }
}
