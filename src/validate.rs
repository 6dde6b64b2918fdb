//! Range checks for parameters, shared by every options struct (the
//! localizer's [`Params`](crate::params::Params), the simulator's, the
//! particle filter's, the map builder's, alignment's), so that one kind of
//! mistake reads the same everywhere: `invalid parameter: lambda must be a
//! positive number, got -1`.

use crate::error::{Error, Result};

/// `v` is finite and above zero.
pub fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be a positive number, got {v}"),
        ))
    }
}

/// `v` is finite and not below zero.
pub fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be a non-negative number, got {v}"),
        ))
    }
}

/// `v` is finite and in `[lo, hi]`.
pub fn within(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be within [{lo}, {hi}], got {v}"),
        ))
    }
}

/// `v` is a fraction, in `[0, 1]`.
pub fn fraction(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be between 0 and 1, got {v}"),
        ))
    }
}

/// A count `n` is at least `min`.
pub fn at_least(field: &str, n: usize, min: usize) -> Result<()> {
    if n >= min {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be at least {min}, got {n}"),
        ))
    }
}

/// A count `n` is between `min` and `max`: a bound on work and memory
/// that gives the number instead of an allocation failure.
pub fn count_within(field: &str, n: usize, min: usize, max: usize) -> Result<()> {
    if (min..=max).contains(&n) {
        Ok(())
    } else {
        Err(Error::param(
            field,
            format!("must be between {min} and {max}, got {n}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_the_field_and_the_value() {
        assert!(positive("lambda", 0.5).is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(positive("lambda", bad).is_err());
        }
        let e = positive("yaw_scale", -2.0).unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid parameter: yaw_scale must be a positive number, got -2"
        );
        assert!(non_negative("alpha", 0.0).is_ok());
        assert!(non_negative("alpha", -0.1).is_err());
        assert!(within("rate", 1000.0, 0.0, 1000.0).is_ok());
        assert!(within("rate", 1000.1, 0.0, 1000.0).is_err());
        assert!(fraction("min_confidence", 1.0).is_ok());
        assert!(fraction("min_confidence", 1.5).is_err());
        assert!(at_least("particles", 2, 2).is_ok());
        assert_eq!(
            at_least("particles", 1, 2).unwrap_err().to_string(),
            "invalid parameter: particles must be at least 2, got 1"
        );
    }
}
