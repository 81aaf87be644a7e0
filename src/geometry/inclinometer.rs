//! The two-axis inclinometer: its rotation `R_i(theta, phi)` (eqs. 2-6) and its readings.
//!
//! `theta` is the X_i-axis reading and `phi` the Y_i-axis reading. The columns of `R_i` are the
//! inclinometer axes X_i, Y_i, Z_i written in the intermediate (heading-free) frame `O-X_oY_oZ_o`,
//! whose Z_o is up. A reading is valid only where `sin^2(phi) <= cos^2(theta)` (so that `nu` of eq. (4)
//! is real).
//!
//! Readings come as decimal degrees (`-5.6067`), as degrees-minutes-seconds exactly as the paper's
//! Table 3a prints them (`-5°36'24"`, with an ASCII hyphen or the Unicode minus sign `−`, primes `′ ″`
//! accepted for `' "`), or as raw signed counts times a scale (System 1: counts x 1/3600 = degrees).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Slack allowed on `sin^2(phi) <= cos^2(theta)` for rounding in printed readings.
pub const DOMAIN_TOLERANCE: f64 = 1e-12;

/// Smallest `cos(theta)` accepted: the X_i axis must not point (numerically) straight up or down.
pub const MIN_COS_THETA: f64 = 1e-9;

/// Shortest up vector [`Reading::from_up`] turns into a direction; shorter ones have none.
pub const MIN_UP_NORM: f64 = 1e-12;

/// One inclinometer reading, in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// X_i-axis inclination `theta`, degrees.
    pub theta_deg: f64,
    /// Y_i-axis inclination `phi`, degrees.
    pub phi_deg: f64,
}

impl Reading {
    /// A validated reading.
    pub fn new(theta_deg: f64, phi_deg: f64) -> Result<Self> {
        let r = Reading { theta_deg, phi_deg };
        r.rotation()?;
        Ok(r)
    }

    /// `R_i(theta, phi)` of eq. (6); an error outside the sensor's domain.
    pub fn rotation(&self) -> Result<Matrix3<f64>> {
        inclinometer_rotation(self.theta_deg.to_radians(), self.phi_deg.to_radians()).ok_or(
            Error::ReadingDomain {
                theta_deg: self.theta_deg,
                phi_deg: self.phi_deg,
            },
        )
    }

    /// The geodetic up direction Z_g written in the inclinometer frame, `R_i^T e_z`
    /// = `(sin theta, sin phi, nu cos theta)`.
    pub fn up_in_inclinometer(&self) -> Result<Vector3<f64>> {
        Ok(self.rotation()?.row(2).transpose())
    }

    /// The reading whose up direction ([`Reading::up_in_inclinometer`]) is `up`, the inverse of that
    /// map: `theta = asin(u_x)`, `phi = asin(u_y)` for the unit vector `u = up / |up|`, as the third row
    /// `(sin theta, sin phi, nu cos theta)` of eq. (6) defines them. An error where `up` is not finite,
    /// is (numerically) zero, points below the inclinometer's X_i-Y_i plane (`u_z < -`
    /// [`DOMAIN_TOLERANCE`]: no reading has `nu cos theta < 0`) or lies outside the sensor's domain
    /// (`|theta|` within [`MIN_COS_THETA`] of 90°).
    pub fn from_up(up: &Vector3<f64>) -> Result<Self> {
        let bad = |message: &str| {
            Error::invalid(
                format!("up direction ({}, {}, {})", up.x, up.y, up.z),
                message,
            )
        };
        let norm = up.norm();
        if !norm.is_finite() {
            return Err(bad("is not finite"));
        }
        if norm < MIN_UP_NORM {
            return Err(bad("has no direction (zero length)"));
        }
        let u = up / norm;
        if u.z < -DOMAIN_TOLERANCE {
            return Err(bad(
                "points below the inclinometer's X_i-Y_i plane, which no reading describes",
            ));
        }
        let theta = u.x.clamp(-1.0, 1.0).asin().to_degrees();
        let phi = u.y.clamp(-1.0, 1.0).asin().to_degrees();
        Reading::new(theta, phi)
    }
}

/// `R_i(theta, phi)` (eq. 6, angles in radians); `None` outside `sin^2(phi) <= cos^2(theta)`, for
/// `|theta| >= 90°`, `|phi| > 90°` or for non-finite angles. The angles are a pendulum's, each
/// within ±90°: eq. (6) alone would take `theta = 180°` or `phi = 360°` as a reading (their sines and
/// cosines are a level sensor's), so a raw count or a unit slip would level a frame as if level.
pub fn inclinometer_rotation(theta: f64, phi: f64) -> Option<Matrix3<f64>> {
    if !(theta.is_finite() && phi.is_finite()) {
        return None;
    }
    if theta.abs() >= std::f64::consts::FRAC_PI_2
        || phi.abs() > std::f64::consts::FRAC_PI_2 + DOMAIN_TOLERANCE
    {
        return None;
    }
    let (st, ct) = theta.sin_cos();
    let (sp, _) = phi.sin_cos();
    if ct <= MIN_COS_THETA {
        return None;
    }
    let ratio = sp * sp / (ct * ct);
    if ratio > 1.0 + DOMAIN_TOLERANCE {
        return None;
    }
    let nu = (1.0 - ratio).max(0.0).sqrt(); // eq. (4)
                                            // Columns: X_i (eq. 2), Y_i (eq. 3), Z_i = X_i x Y_i (eq. 5).
    Some(Matrix3::new(
        ct,
        -st / ct * sp,
        -nu * st,
        0.0,
        nu,
        -sp / ct,
        st,
        sp,
        nu * ct,
    ))
}

/// Parses an angle in degrees: decimal (`-0.03`, `7.25`) or degrees-minutes-seconds (`7°15'8"`,
/// `−0°26'12"`, `1° 41′ 21.5″`, `12°30'`). Minutes and seconds must be below 60; the result is finite.
pub fn parse_angle_deg(text: &str) -> Result<f64> {
    let err = |message: &str| Error::Angle {
        text: text.to_string(),
        message: message.to_string(),
    };
    let t = text.trim();
    let (negative, body) = if let Some(rest) = t.strip_prefix('-') {
        (true, rest)
    } else if let Some(rest) = t.strip_prefix('\u{2212}') {
        (true, rest)
    } else if let Some(rest) = t.strip_prefix('+') {
        (false, rest)
    } else {
        (false, t)
    };
    let body = body.trim_start();
    if body.is_empty() {
        return Err(err("empty angle"));
    }
    let is_deg = |c: char| c == '°' || c == 'º' || c == '˚';
    let value = if body.chars().any(is_deg) {
        parse_dms(body).map_err(|m| err(&m))?
    } else {
        parse_plain_number(body).map_err(|m| err(&m))?
    };
    Ok(if negative { -value } else { value })
}

/// A plain unsigned decimal number: digits with one optional point and an optional exponent.
fn parse_plain_number(s: &str) -> std::result::Result<f64, String> {
    let s = s.trim();
    if s.is_empty() {
        return Err("missing number".into());
    }
    if !s
        .chars()
        .all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-'))
        || !s.starts_with(|c: char| c.is_ascii_digit() || c == '.')
    {
        return Err("not a decimal number or a degrees-minutes-seconds angle".into());
    }
    let v: f64 = s
        .parse()
        .map_err(|_| "not a decimal number or a degrees-minutes-seconds angle".to_string())?;
    if !v.is_finite() {
        return Err("angle is not finite".into());
    }
    Ok(v)
}

/// `D°[M'[S"]]` without sign.
fn parse_dms(s: &str) -> std::result::Result<f64, String> {
    #[derive(PartialEq, PartialOrd, Clone, Copy)]
    enum Unit {
        Deg,
        Min,
        Sec,
    }
    let mut parts: Vec<(Unit, f64, bool)> = Vec::new(); // unit, value, has fraction
    let mut number = String::new();
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        let unit = match c {
            '0'..='9' | '.' => {
                number.push(c);
                continue;
            }
            c if c.is_whitespace() => {
                if !number.is_empty() && chars.peek().is_some_and(|n| n.is_ascii_digit()) {
                    return Err("a number is missing its unit (° ' \")".into());
                }
                continue;
            }
            '°' | 'º' | '˚' => Unit::Deg,
            '\'' | '′' | '’' => {
                if chars.peek() == Some(&'\'') {
                    chars.next();
                    Unit::Sec
                } else {
                    Unit::Min
                }
            }
            '"' | '″' | '”' => Unit::Sec,
            other => return Err(format!("unexpected character {other:?}")),
        };
        if number.is_empty() {
            return Err("a unit (° ' \") without a number before it".into());
        }
        let value = parse_plain_number(&number)?;
        let fractional = number.contains('.');
        number.clear();
        if let Some(&(last, _, last_frac)) = parts.last() {
            if unit <= last {
                return Err(
                    "degrees, minutes and seconds must come once each, in that order".into(),
                );
            }
            if last_frac {
                return Err("only the last component may have a fraction".into());
            }
        }
        parts.push((unit, value, fractional));
    }
    if !number.is_empty() {
        return Err("trailing number without a unit (° ' \")".into());
    }
    if parts.first().map(|p| p.0) != Some(Unit::Deg) {
        return Err("degrees-minutes-seconds must start with degrees (°)".into());
    }
    let mut total = 0.0;
    for (unit, value, _) in parts {
        total += match unit {
            Unit::Deg => value,
            Unit::Min | Unit::Sec if value >= 60.0 => {
                return Err("minutes and seconds must be below 60".into());
            }
            Unit::Min => value / 60.0,
            Unit::Sec => value / 3600.0,
        };
    }
    Ok(total)
}

/// An angle in degrees from a raw signed count and the sensor's scale in degrees per count.
pub fn angle_from_counts(counts: i64, degrees_per_count: f64) -> Result<f64> {
    if !(degrees_per_count.is_finite() && degrees_per_count > 0.0) {
        return Err(Error::invalid(
            "inclinometer scale",
            format!("degrees per count must be positive and finite, got {degrees_per_count}"),
        ));
    }
    let v = counts as f64 * degrees_per_count;
    if !v.is_finite() {
        return Err(Error::invalid(
            "inclinometer counts",
            format!("{counts} counts x {degrees_per_count} is not finite"),
        ));
    }
    Ok(v)
}

/// Parses a raw signed count (`-20184`, `+513`, with `−` accepted) and scales it to degrees.
pub fn parse_counts(text: &str, degrees_per_count: f64) -> Result<f64> {
    let t = text.trim().replace('\u{2212}', "-");
    let counts: i64 = t.parse().map_err(|_| Error::Angle {
        text: text.to_string(),
        message: "not a signed integer count".into(),
    })?;
    angle_from_counts(counts, degrees_per_count)
}

/// Parses a scale such as `1/3600`, `0.01` or `2.7777e-4` (degrees per count).
pub fn parse_scale(text: &str) -> Result<f64> {
    let bad = || {
        Error::invalid(
            "inclinometer scale",
            format!("{text:?} is not a positive number or fraction such as 1/3600"),
        )
    };
    let t = text.trim();
    let v = match t.split_once('/') {
        Some((a, b)) => {
            let a: f64 = a.trim().parse().map_err(|_| bad())?;
            let b: f64 = b.trim().parse().map_err(|_| bad())?;
            a / b
        }
        None => t.parse().map_err(|_| bad())?,
    };
    if !(v.is_finite() && v > 0.0) {
        return Err(bad());
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_is_orthonormal_and_matches_eq_2_to_5() {
        let (t, p) = (0.12f64, -0.08f64);
        let r = inclinometer_rotation(t, p).expect("in domain");
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-14);
        assert!((r.determinant() - 1.0).abs() < 1e-14);
        // X_i = (cos t, 0, sin t) (eq. 2); Z_i.z = nu cos t (eq. 5)
        assert!((r.column(0) - Vector3::new(t.cos(), 0.0, t.sin())).norm() < 1e-15);
        let nu = (1.0 - p.sin().powi(2) / t.cos().powi(2)).sqrt();
        assert!((r[(2, 2)] - nu * t.cos()).abs() < 1e-15);
        // The readings are the elevation of each axis: asin of the up component.
        assert!((r[(2, 0)].asin() - t).abs() < 1e-14);
        assert!((r[(2, 1)].asin() - p).abs() < 1e-14);
    }

    #[test]
    fn up_vector_round_trips_to_the_reading() {
        for (t, p) in [
            (0.0, 0.0),
            (1.7, -0.4),
            (-35.0, 20.0),
            (60.0, 29.0),
            (-5.6, -80.0),
        ] {
            let r = Reading::new(t, p).expect("in domain");
            let back = Reading::from_up(&r.up_in_inclinometer().expect("up")).expect("back");
            assert!((back.theta_deg - t).abs() < 1e-12, "{back:?}");
            assert!((back.phi_deg - p).abs() < 1e-12, "{back:?}");
        }
        assert!(Reading::from_up(&Vector3::new(0.0, 0.1, -1.0)).is_err());
        assert!(Reading::from_up(&Vector3::zeros()).is_err());
        assert!(Reading::from_up(&Vector3::new(f64::NAN, 0.0, 1.0)).is_err());
        assert!(Reading::from_up(&Vector3::new(1.0, 0.0, 0.0)).is_err());
    }

    #[test]
    fn domain_is_enforced() {
        assert!(inclinometer_rotation(0.5, 1.2).is_none());
        assert!(inclinometer_rotation(std::f64::consts::FRAC_PI_2, 0.0).is_none());
        assert!(inclinometer_rotation(f64::NAN, 0.0).is_none());
        assert!(Reading::new(60.0, 40.0).is_err());
        assert!(Reading::new(60.0, 29.0).is_ok());
    }

    #[test]
    fn angles_beyond_a_quarter_turn_are_refused_not_wrapped() {
        // Each of these has a level sensor's sines and cosines (or, for the raw counts, some
        // in-domain pair's): eq. (6) alone would take them.
        for (t, p) in [
            (0.0, 180.0),
            (360.0, 0.0),
            (180.0, 0.0),
            (0.0, -180.0),
            (0.0, 1e10),
            (6081.0, -1572.0),
            (21_891_600.0, 0.0),
        ] {
            assert!(Reading::new(t, p).is_err(), "({t}, {p}) was taken");
        }
        for (t, p) in [(0.0, 90.0), (45.0, 45.0), (-45.0, -45.0), (89.9, 0.0)] {
            assert!(Reading::new(t, p).is_ok(), "({t}, {p}) was refused");
        }
    }

    #[test]
    fn parses_decimal_and_dms() {
        assert_eq!(parse_angle_deg("-0.03").ok(), Some(-0.03));
        let v = parse_angle_deg("−5°36'24\"").expect("dms");
        assert!((v + (5.0 + 36.0 / 60.0 + 24.0 / 3600.0)).abs() < 1e-15);
        let v = parse_angle_deg(" 1° 41′ 21.5″ ").expect("dms with primes");
        assert!((v - (1.0 + 41.0 / 60.0 + 21.5 / 3600.0)).abs() < 1e-15);
        assert!((parse_angle_deg("12°30'").expect("dm") - 12.5).abs() < 1e-15);
        for bad in [
            "",
            "-",
            "abc",
            "1°61'",
            "1°2'3\"4",
            "nan",
            "inf",
            "1'2°",
            "5°5°",
            "°",
            "1e999",
        ] {
            assert!(parse_angle_deg(bad).is_err(), "{bad:?} should not parse");
        }
    }

    #[test]
    fn parses_counts() {
        let v = parse_counts("-20184", 1.0 / 3600.0).expect("counts");
        assert!((v + 20184.0 / 3600.0).abs() < 1e-15);
        assert!(parse_counts("12.5", 1.0 / 3600.0).is_err());
        assert!((parse_scale("1/3600").expect("scale") - 1.0 / 3600.0).abs() < 1e-18);
        assert!(parse_scale("0").is_err());
    }
}
