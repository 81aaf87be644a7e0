//! The readings CSV: a header naming `theta`, `phi` and exactly one key column, `image` or `t` (any
//! column order, extra columns ignored, `#` comments and blank lines skipped), then one row per frame.
//!
//! - `image`: a file name matched without its directory ([`ReadingRow`], [`Readings::ByImage`]).
//! - `t`: the time of the reading in seconds, from the first frame or from the video start
//!   ([`TimedRow`], [`Readings::ByTime`]): a decimal number (`0.04`, `1.5e-2`, `-0.02` for a reading
//!   taken before the first frame), finite; `-0` is 0. Rows must come in increasing time, each more
//!   than [`TIME_TOLERANCE_S`] after the one before: a repeated or earlier time is refused naming both
//!   lines, never sorted, since it means a clock reset or two logs run together. A frame's reading
//!   ([`TimedReadings::at`]) is the row at its time (within [`TIME_TOLERANCE_S`]) or the slerp of its
//!   two neighbours' up directions, never extrapolated; still frames take `t = index / fps`
//!   ([`frame_time`]).
//!
//! A header with both `image` and `t`, or neither, is refused naming the header. Angles are decimal
//! degrees or degrees-minutes-seconds (`-5°36'24"`), or raw signed counts when a scale is given.
//! Fields may be quoted (`"1°41'21"""`); a bare `"` inside an unquoted field is taken literally. A
//! leading byte order mark is skipped; lines may end in `\n`, `\r\n` or a lone `\r`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::read_text;
use crate::error::{Error, Result};
use crate::geometry::inclinometer::parse_counts;
use crate::geometry::{parse_angle_deg, Reading};

/// Two times closer than this (seconds) are one time: a frame this close to a row takes that row's
/// reading as it is ([`ReadingSource::Reading`]), and two rows this close are refused as a repeated
/// time. One microsecond: far below any frame interval, far above the rounding of `index / fps`.
pub const TIME_TOLERANCE_S: f64 = 1e-6;

/// Below this angle (radians) between two neighbours' up directions, the interpolation is linear
/// and normalised (the slerp's `sin(omega)` would divide by almost nothing; both agree to 1e-18).
pub const SLERP_MIN_ANGLE_RAD: f64 = 1e-9;

/// Decimal places of the times in an out-of-span message, tried in turn until the frame's time and
/// the span's end it passed print differently.
const SPAN_MESSAGE_DECIMALS: [usize; 3] = [3, 6, 9];

/// How the angle columns are read.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReadingsOptions {
    /// `None`: angles in degrees (decimal or DMS). `Some(scale)`: raw signed counts x `scale` degrees.
    pub degrees_per_count: Option<f64>,
}

/// One row of a readings file.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadingRow {
    /// The image's file name, without directory.
    pub image: String,
    /// The reading.
    pub reading: Reading,
    /// 1-based line number in the file.
    pub line: usize,
}

/// Splits one CSV record.
fn split_record(line: &str) -> std::result::Result<Vec<String>, &'static str> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut at_start = true;
    let mut quoted = false;
    while let Some(c) = chars.next() {
        if quoted {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    chars.next();
                    cur.push('"');
                } else {
                    quoted = false;
                }
            } else {
                cur.push(c);
            }
            continue;
        }
        match c {
            ',' => {
                fields.push(std::mem::take(&mut cur));
                at_start = true;
                continue;
            }
            '"' if at_start && cur.trim().is_empty() => {
                cur.clear();
                quoted = true;
            }
            _ => cur.push(c),
        }
        at_start = false;
    }
    if quoted {
        return Err("unterminated quoted field");
    }
    fields.push(cur);
    Ok(fields.into_iter().map(|f| f.trim().to_string()).collect())
}

/// The lines of `text`, each of `\r\n`, `\n` and a lone `\r` ending one.
fn lines(text: &str) -> impl Iterator<Item = &str> {
    text.split('\n')
        .flat_map(|l| l.strip_suffix('\r').unwrap_or(l).split('\r'))
}

/// The file name part of an image path.
pub fn image_key(name: &str) -> String {
    let n = name.trim().replace('\\', "/");
    n.rsplit('/').next().unwrap_or("").to_string()
}

/// One row of a time-stamped readings file (column `t`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedRow {
    /// Seconds from the first frame or from the video start; finite, never `-0`.
    pub t: f64,
    /// The reading.
    pub reading: Reading,
    /// 1-based line number in the file (0 for rows made in memory).
    pub line: usize,
}

/// Where a frame's reading came from ([`TimedReadings::at`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadingSource {
    /// A row of the file at the frame's time, to within [`TIME_TOLERANCE_S`], as it was read.
    Reading,
    /// Interpolated between the two rows either side of the frame's time.
    Interpolated,
}

impl ReadingSource {
    /// `"reading"` or `"interpolated"`, as the per-frame report writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            ReadingSource::Reading => "reading",
            ReadingSource::Interpolated => "interpolated",
        }
    }
}

/// Readings timed from this many seconds on (2001-09-09 as Unix time; over 31 years from any
/// recording's start) are taken to be a wall clock when a frame's time is not.
const UNIX_TIME_FROM_S: f64 = 1e9;

/// Time-stamped readings: at least one row, in strictly increasing time (each row more than
/// [`TIME_TOLERANCE_S`] after the one before; rows out of order are refused, not sorted), every time
/// finite. A single row serves only frames at its own time.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedReadings {
    /// Names the source in errors.
    file: PathBuf,
    /// The rows, in increasing time.
    rows: Vec<TimedRow>,
    /// Each row's up direction in the inclinometer frame ([`Reading::up_in_inclinometer`]).
    ups: Vec<Vector3<f64>>,
}

impl TimedReadings {
    /// Checks and keeps `rows`; `file` names their source in every error (a file, or a label such as
    /// `<log>`), and each row's `line` its place there. Refused: no rows, a time that is not finite, a
    /// time not more than [`TIME_TOLERANCE_S`] after the row before (repeated or decreasing).
    pub fn new(file: impl Into<PathBuf>, rows: Vec<TimedRow>) -> Result<Self> {
        let file = file.into();
        let at = |k: usize, msg: String| Error::parse(&file, format!("{}: {msg}", place(&rows, k)));
        if rows.is_empty() {
            return Err(Error::parse(
                &file,
                "holds no time-stamped readings; expected one row per reading after the header t,theta,phi",
            ));
        }
        let mut ups = Vec::with_capacity(rows.len());
        for (k, row) in rows.iter().enumerate() {
            if !row.t.is_finite() {
                return Err(at(k, format!("t = {} s is not finite", row.t)));
            }
            if let Some(before) = k.checked_sub(1).and_then(|j| rows.get(j)) {
                let gap = row.t - before.t;
                if gap.abs() <= TIME_TOLERANCE_S {
                    return Err(at(
                        k,
                        format!(
                            "t = {} s repeats the time of {} (t = {} s; rows closer than {TIME_TOLERANCE_S} s are one time)",
                            row.t,
                            place(&rows, k - 1),
                            before.t
                        ),
                    ));
                }
                if gap < 0.0 {
                    return Err(at(
                        k,
                        format!(
                            "t = {} s comes after t = {} s on {}: rows must be in increasing time",
                            row.t,
                            before.t,
                            place(&rows, k - 1)
                        ),
                    ));
                }
            }
            ups.push(
                row.reading
                    .up_in_inclinometer()
                    .map_err(|e| at(k, e.to_string()))?,
            );
        }
        Ok(TimedReadings { file, rows, ups })
    }

    /// The rows, in increasing time.
    pub fn rows(&self) -> &[TimedRow] {
        &self.rows
    }

    /// The source named in errors.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// The first and the last row's time, seconds (equal for one row).
    pub fn span(&self) -> (f64, f64) {
        let first = self.rows.first().map_or(0.0, |r| r.t);
        let last = self.rows.last().map_or(first, |r| r.t);
        (first, last)
    }

    /// Whether [`TimedReadings::at`] has a reading for time `t`: `t` lies in the span, widened by
    /// [`TIME_TOLERANCE_S`] at each end.
    pub fn covers(&self, t: f64) -> bool {
        let (first, last) = self.span();
        t >= first - TIME_TOLERANCE_S && t <= last + TIME_TOLERANCE_S
    }

    /// The reading for a frame at time `t` (seconds, on the file's clock), and where it came from: the
    /// row at `t` (within [`TIME_TOLERANCE_S`]; the nearest if two are) as it was read, or else the
    /// interpolation of the rows either side **on the sphere of up directions**: their up vectors
    /// (the third row of `R_i`, eq. 6) slerped at the time fraction, turned back into a reading by
    /// [`Reading::from_up`]. A time outside the span is an error naming it and the span, never
    /// extrapolated; so is a time that is not finite, and neighbours whose up directions are opposite
    /// (no one great circle joins them) or whose interpolated up direction lies outside the sensor's
    /// domain.
    pub fn at(&self, t: f64) -> Result<(Reading, ReadingSource)> {
        let fail = |msg: String| Error::invalid(self.file.display().to_string(), msg);
        if !t.is_finite() {
            return Err(fail(format!("frame time t = {t} s is not finite")));
        }
        let (first, last) = self.span();
        if !self.covers(t) {
            let end = if t < first { first } else { last };
            let decimals = SPAN_MESSAGE_DECIMALS
                .into_iter()
                .find(|&d| format!("{t:.d$}") != format!("{end:.d$}"))
                .unwrap_or(SPAN_MESSAGE_DECIMALS[SPAN_MESSAGE_DECIMALS.len() - 1]);
            // A logger's wall clock (seconds since 1970) instead of seconds from the start.
            let clock = if first >= UNIX_TIME_FROM_S && t < UNIX_TIME_FROM_S {
                " (the readings' times look like a wall clock, seconds since 1970: `t` counts from \
                 the first frame, so subtract the first frame's time)"
            } else {
                ""
            };
            return Err(fail(format!(
                "frame at t = {t:.decimals$} s lies outside the readings' time span {first:.decimals$}-{last:.decimals$} s{clock}"
            )));
        }
        let after = self.rows.partition_point(|r| r.t <= t);
        let before = after.checked_sub(1);
        let nearest = [before, Some(after)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.rows.get(k))
            .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()));
        if let Some(row) = nearest.filter(|r| (r.t - t).abs() <= TIME_TOLERANCE_S) {
            return Ok((row.reading, ReadingSource::Reading));
        }
        let pair = before.and_then(|k| {
            Some((
                k,
                self.rows.get(k)?,
                self.rows.get(after)?,
                self.ups.get(k)?,
                self.ups.get(after)?,
            ))
        });
        let Some((k, a, b, ua, ub)) = pair else {
            return Err(fail(format!(
                "frame at t = {t} s has no rows either side of it"
            )));
        };
        let between = || format!("{} and {}", place(&self.rows, k), place(&self.rows, after));
        let fraction = (t - a.t) / (b.t - a.t);
        let up = slerp(ua, ub, fraction).ok_or_else(|| {
            fail(format!(
                "frame at t = {t} s: the up directions of {} are opposite, so no one great circle joins them",
                between()
            ))
        })?;
        let reading = Reading::from_up(&up)
            .map_err(|e| fail(format!("frame at t = {t} s, between {}: {e}", between())))?;
        Ok((reading, ReadingSource::Interpolated))
    }

    /// The reading for still frame `index` (0-based) at `fps` frames per second: [`TimedReadings::at`]
    /// of [`frame_time`]`(index, fps)`.
    pub fn at_frame(&self, index: u64, fps: f64) -> Result<(Reading, ReadingSource)> {
        self.at(frame_time(index, fps)?)
    }
}

/// Where row `k` of `rows` is, for messages: `line N` of its file, or `row k+1` for a row made in
/// memory (line 0).
fn place(rows: &[TimedRow], k: usize) -> String {
    match rows.get(k).map(|r| r.line) {
        Some(line) if line > 0 => format!("line {line}"),
        _ => format!("row {}", k + 1),
    }
}

/// The time of still frame `index` (0-based) at `fps` frames per second, `index / fps` seconds from
/// the first frame. `fps` must be finite and > 0 (an [`Error::Setting`] for the field `fps`).
pub fn frame_time(index: u64, fps: f64) -> Result<f64> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::setting(
            "fps",
            format!("frame rate must be finite and > 0 frames per second, got {fps}"),
        ));
    }
    Ok(index as f64 / fps)
}

/// The point at `fraction` of the great-circle arc from unit vector `a` to unit vector `b`; `None`
/// where they are opposite.
fn slerp(a: &Vector3<f64>, b: &Vector3<f64>, fraction: f64) -> Option<Vector3<f64>> {
    let omega = a.cross(b).norm().atan2(a.dot(b));
    if omega < SLERP_MIN_ANGLE_RAD {
        return (a + (b - a) * fraction).try_normalize(0.0);
    }
    if omega > std::f64::consts::PI - SLERP_MIN_ANGLE_RAD {
        return None;
    }
    let s = omega.sin();
    Some(a * (((1.0 - fraction) * omega).sin() / s) + b * ((fraction * omega).sin() / s))
}

/// What a readings file holds: readings by image name or by time.
#[derive(Debug, Clone, PartialEq)]
pub enum Readings {
    /// Column `image`: one reading per image file name, in file order.
    ByImage(Vec<ReadingRow>),
    /// Column `t`: time-stamped readings.
    ByTime(TimedReadings),
}

/// The key column a header names.
#[derive(Clone, Copy)]
enum Key {
    /// `image`, at this column.
    Image(usize),
    /// `t`, at this column.
    Time(usize),
}

/// Refuses a header naming a column twice, or as `theta` and `theta_deg` both (a logger writing
/// raw radians beside degrees): which one holds the readings?
fn check_columns_once(fields: &[String], line: &str) -> std::result::Result<(), String> {
    let position = |name: &str| fields.iter().position(|f| f.eq_ignore_ascii_case(name));
    for name in ["theta", "phi"] {
        let unit = format!("{name}_deg");
        if position(name).is_some() && position(&unit).is_some() {
            return Err(format!(
                "header `{line}` names the column `{name}` twice (as `{name}` and `{unit}`); which \
                 one holds the readings, in degrees? Keep one"
            ));
        }
    }
    for (k, f) in fields.iter().enumerate() {
        let known = ["image", "t", "theta", "phi", "theta_deg", "phi_deg"];
        if known.iter().any(|n| f.eq_ignore_ascii_case(n))
            && fields[..k].iter().any(|g| g.eq_ignore_ascii_case(f))
        {
            return Err(format!(
                "header `{line}` names the column `{f}` twice; which one holds the readings?"
            ));
        }
    }
    Ok(())
}

/// Parses readings CSV text keyed by `image` or by `t`; `file` names it in errors.
pub fn parse_readings(text: &str, file: &Path, options: &ReadingsOptions) -> Result<Readings> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    let mut timed = Vec::new();
    let mut columns: Option<(Key, usize, usize)> = None;
    let mut header_fields = 0usize;
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (i, raw) in lines(text).enumerate() {
        let lineno = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |msg: String| Error::parse(file, format!("line {lineno}: {msg}"));
        let fields = split_record(line).map_err(|m| at(m.to_string()))?;
        let Some((key, ct, cp)) = columns else {
            let position = |name: &str| fields.iter().position(|f| f.eq_ignore_ascii_case(name));
            let key = match (position("image"), position("t")) {
                (Some(c), None) => Key::Image(c),
                (None, Some(c)) => Key::Time(c),
                (Some(_), Some(_)) => {
                    return Err(at(format!(
                        "header `{line}` names both `image` and `t`; a readings file matches frames by image name or by time, not both"
                    )))
                }
                (None, None) => {
                    // A spreadsheet's export in a locale with decimal commas separates by `;`.
                    let foreign = [(';', "`;`"), ('\t', "tabs")]
                        .into_iter()
                        .find(|&(sep, _)| fields.len() == 1 && line.contains(sep));
                    let hint = foreign.map_or(String::new(), |(_, name)| {
                        format!(
                            " (it is separated by {name}: readings files are comma-separated, with decimal points)"
                        )
                    });
                    return Err(at(format!(
                        "header `{line}` must name the columns image,theta,phi or t,theta,phi; it has neither `image` nor `t`{hint}"
                    )));
                }
            };
            // `theta_deg` / `phi_deg`, as the per-frame report and the observations name them.
            let find = |name: &str| -> Result<usize> {
                let unit = format!("{name}_deg");
                position(name).or_else(|| position(&unit)).ok_or_else(|| {
                    at(format!(
                        "header must name the columns image,theta,phi (or t,theta,phi); column `{name}` is missing"
                    ))
                })
            };
            check_columns_once(&fields, line).map_err(at)?;
            columns = Some((key, find("theta")?, find("phi")?));
            header_fields = fields.len();
            continue;
        };
        // More fields than the header: most often decimal commas (`1,689167`), which would
        // silently read as `1` and a stray column.
        if fields[header_fields.min(fields.len())..]
            .iter()
            .any(|f| !f.is_empty())
        {
            return Err(at(format!(
                "has {} fields but the header has {header_fields}: decimal commas? Readings files \
                 are comma-separated with decimal points (`1.689167`), or quote a field holding a comma",
                fields.len()
            )));
        }
        let get = |c: usize, name: &str| -> Result<&str> {
            fields
                .get(c)
                .map(|s| s.as_str())
                .filter(|s| !s.is_empty())
                .ok_or_else(|| at(format!("column `{name}` is empty or missing")))
        };
        let (label, image, t) = match key {
            Key::Image(ci) => {
                let image = image_key(get(ci, "image")?);
                if image.is_empty() {
                    return Err(at("column `image` has no file name".into()));
                }
                (format!("{image:?}"), Some(image), None)
            }
            Key::Time(ci) => {
                let text = get(ci, "t")?;
                let t = parse_seconds(text).map_err(|m| at(format!("column `t`: {m}")))?;
                (format!("t = {text}"), None, Some(t))
            }
        };
        let angle = |c: usize, name: &str| -> Result<f64> {
            let t = get(c, name)?;
            match options.degrees_per_count {
                None => parse_angle_deg(t),
                Some(scale) => parse_counts(t, scale),
            }
            .map_err(|e| at(format!("column `{name}` of {label}: {e}")))
        };
        let theta = angle(ct, "theta")?;
        let phi = angle(cp, "phi")?;
        let reading = Reading::new(theta, phi).map_err(|e| {
            // Counts times a scale the other way up land far outside the domain.
            let hint = options.degrees_per_count.map_or(String::new(), |scale| {
                format!(" (read as counts x {scale} degrees per count: is the scale right?)")
            });
            at(format!("{label}: {e}{hint}"))
        })?;
        if let Some(t) = t {
            timed.push(TimedRow {
                t,
                reading,
                line: lineno,
            });
        }
        if let Some(image) = image {
            if let Some(first) = seen.insert(image.clone(), lineno) {
                return Err(at(format!(
                    "image {image:?} already has a reading on line {first}"
                )));
            }
            rows.push(ReadingRow {
                image,
                reading,
                line: lineno,
            });
        }
    }
    match columns {
        None => Err(Error::parse(
            file,
            "is empty; expected a header line image,theta,phi (or t,theta,phi) and one row per frame",
        )),
        Some((Key::Image(_), ..)) if rows.is_empty() => Err(Error::parse(
            file,
            "holds a header but no readings; expected one row per frame after it",
        )),
        Some((Key::Image(_), ..)) => Ok(Readings::ByImage(rows)),
        Some((Key::Time(_), ..)) => Ok(Readings::ByTime(TimedReadings::new(file, timed)?)),
    }
}

/// A time in seconds: a decimal number, finite; `-0` is 0.
fn parse_seconds(text: &str) -> std::result::Result<f64, String> {
    let numeric = text
        .chars()
        .all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-'));
    let value: f64 = text
        .parse()
        .ok()
        .filter(|_| numeric)
        .ok_or_else(|| format!("{} is not a number of seconds", crate::error::quoted(text)))?;
    if !value.is_finite() {
        return Err(format!(
            "{} is not a finite number of seconds",
            crate::error::quoted(text)
        ));
    }
    Ok(value + 0.0) // -0 + 0 = +0
}

/// Reads a readings CSV file keyed by `image` or by `t`.
pub fn read_readings_file(path: &Path, options: &ReadingsOptions) -> Result<Readings> {
    parse_readings(&read_text(path)?, path, options)
}

/// Parses readings CSV text keyed by `image`; `file` names it in errors. A file keyed by `t` is
/// refused here (read it with [`parse_readings`]).
pub fn readings_from_str(
    text: &str,
    file: &Path,
    options: &ReadingsOptions,
) -> Result<Vec<ReadingRow>> {
    match parse_readings(text, file, options)? {
        Readings::ByImage(rows) => Ok(rows),
        Readings::ByTime(_) => Err(Error::parse(
            file,
            "holds time-stamped readings (column `t`), but readings by image name (column `image`) are needed here",
        )),
    }
}

/// Reads a readings CSV file keyed by `image` (a file keyed by `t` is refused: see
/// [`read_readings_file`]).
pub fn read_readings(path: &Path, options: &ReadingsOptions) -> Result<Vec<ReadingRow>> {
    readings_from_str(&read_text(path)?, path, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_quoted_and_bare_dms() {
        let text = "image,theta,phi\n/data/a.png,\"1°41'21\"\"\",−0°26'12\"\nb.png, 0.5 ,-0.25\n";
        let rows = readings_from_str(text, Path::new("r.csv"), &ReadingsOptions::default())
            .expect("parses");
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].image, "a.png");
        assert!((rows[0].reading.phi_deg + (26.0 / 60.0 + 12.0 / 3600.0)).abs() < 1e-12);
        assert_eq!(rows[1].reading.theta_deg, 0.5);
    }

    #[test]
    fn angle_columns_may_carry_their_unit_as_the_report_names_them() {
        let text = "image,theta_deg,phi_deg\na.png,1.5,-0.25\n";
        let rows = readings_from_str(text, Path::new("r.csv"), &ReadingsOptions::default())
            .expect("parses");
        assert_eq!(
            (rows[0].reading.theta_deg, rows[0].reading.phi_deg),
            (1.5, -0.25)
        );
        // Both names in one file: which one is in degrees? Refused, in either order.
        for text in [
            "image,theta_deg,theta,phi\na.png,9,1.5,-0.25\n",
            "t,theta,phi,theta_deg,phi_deg\n0,0.026,0.035,1.5,2\n",
        ] {
            let e = readings_from_str(text, Path::new("r.csv"), &ReadingsOptions::default())
                .expect_err(text)
                .to_string();
            assert!(
                e.contains("r.csv") && e.contains("as `theta` and `theta_deg`"),
                "{e}"
            );
        }
    }

    #[test]
    fn decimal_commas_doubled_columns_and_a_bare_header_are_refused() {
        let o = ReadingsOptions::default();
        let f = Path::new("r.csv");
        let e = readings_from_str("image,theta,phi\nview01.jpg,1,689167,-0,436667\n", f, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("decimal commas"), "{e}");
        // A trailing empty field is no extra column.
        let rows = readings_from_str("image,theta,phi\na.png,1.5,-0.25,\n", f, &o).expect("ok");
        assert_eq!(rows[0].reading.phi_deg, -0.25);
        let e = readings_from_str("image,theta,phi,theta\na.png,1,2,3\n", f, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`theta` twice"), "{e}");
        let e = readings_from_str("image,theta,phi\n\n", f, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no readings"), "{e}");
        let counts = ReadingsOptions {
            degrees_per_count: Some(3600.0),
        };
        let e = readings_from_str("image,theta,phi\na.png,6081,-1572\n", f, &counts)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("outside") && e.contains("is the scale right"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let e = readings_from_str(
            "image,theta,phi\na.png,1,abc\n",
            Path::new("r.csv"),
            &ReadingsOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("r.csv") && e.contains("line 2") && e.contains("phi"),
            "{e}"
        );
        let e = readings_from_str(
            "image,theta\n",
            Path::new("r.csv"),
            &ReadingsOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`phi`"), "{e}");
        let e = readings_from_str(
            "image,theta,phi\na.png,60,45\n",
            Path::new("r.csv"),
            &ReadingsOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("domain"), "{e}");
    }
}
