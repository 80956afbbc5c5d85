//! Number parsers for command-line options, in one place: each refuses what is not a
//! number, a non-finite value (`inf`, `NaN`) and a value outside its domain, with the reason
//! in words. They have the shape `fn(&str) -> Result<T, String>` that clap takes as a
//! `value_parser`, so clap names the option in the error
//! (`invalid value 'NaN' for '--guide-weight <GUIDE_WEIGHT>': not a finite number`).

/// The four float parsers of one float type: any finite value, ≥ 0, > 0, and in `[0, 1]`.
macro_rules! float_parsers {
    ($t:ty, $finite:ident, $non_negative:ident, $positive:ident, $unit:ident) => {
        /// A float of any sign, refusing `inf` and `NaN`.
        pub fn $finite(s: &str) -> Result<$t, String> {
            let v: $t = s
                .trim()
                .parse()
                .map_err(|_| format!("'{s}' is not a number"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err("not a finite number".into())
            }
        }

        /// A finite float ≥ 0.
        pub fn $non_negative(s: &str) -> Result<$t, String> {
            let v = $finite(s)?;
            if v >= 0.0 {
                Ok(v)
            } else {
                Err("must be 0 or more".into())
            }
        }

        /// A finite float > 0.
        pub fn $positive(s: &str) -> Result<$t, String> {
            let v = $finite(s)?;
            if v > 0.0 {
                Ok(v)
            } else {
                Err("must be more than 0".into())
            }
        }

        /// A finite float in `[0, 1]` (a probability, a belief).
        pub fn $unit(s: &str) -> Result<$t, String> {
            let v = $finite(s)?;
            if (0.0..=1.0).contains(&v) {
                Ok(v)
            } else {
                Err("must lie in 0..=1".into())
            }
        }
    };
}

float_parsers!(f32, finite_f32, non_negative_f32, positive_f32, unit_f32);
float_parsers!(f64, finite_f64, non_negative_f64, positive_f64, unit_f64);

/// A whole number ≥ 1 (a count of things that must not be empty).
pub fn positive_usize(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number ≥ 1"))?;
    if v >= 1 {
        Ok(v)
    } else {
        Err("must be 1 or more".into())
    }
}

/// A whole number ≥ 1, as `u32`.
pub fn positive_u32(s: &str) -> Result<u32, String> {
    let v: u32 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number ≥ 1"))?;
    if v >= 1 {
        Ok(v)
    } else {
        Err("must be 1 or more".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_and_out_of_range_values_are_refused_in_words() {
        for bad in ["inf", "-inf", "NaN", "nan", "x", ""] {
            assert!(finite_f32(bad).is_err(), "{bad}");
            assert!(finite_f64(bad).is_err(), "{bad}");
        }
        assert_eq!(finite_f32("-1.5"), Ok(-1.5));
        assert_eq!(positive_f64("-1").unwrap_err(), "must be more than 0");
        assert!(positive_f32("0").is_err() && positive_f32("1e-3").is_ok());
        assert!(non_negative_f64("0").is_ok() && non_negative_f64("-0.1").is_err());
        assert!(unit_f32("1").is_ok() && unit_f32("1.01").is_err() && unit_f64("-0").is_ok());
        assert!(positive_usize("0").is_err() && positive_usize("-1").is_err());
        assert_eq!(positive_u32("3"), Ok(3));
    }
}
