//! The readings CSV: header `image,theta,phi` (any column order, extra columns ignored, `#` comments and
//! blank lines skipped); `image` is a file name matched without its directory; angles are decimal
//! degrees or degrees-minutes-seconds (`-5°36'24"`), or raw signed counts when a scale is given.
//! Fields may be quoted (`"1°41'21"""`); a bare `"` inside an unquoted field is taken literally. A
//! leading byte order mark is skipped; lines may end in `\n`, `\r\n` or a lone `\r`.

use std::collections::HashMap;
use std::path::Path;

use super::read_text;
use crate::error::{Error, Result};
use crate::geometry::inclinometer::parse_counts;
use crate::geometry::{parse_angle_deg, Reading};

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

/// Parses readings CSV text; `file` names it in errors.
pub fn readings_from_str(
    text: &str,
    file: &Path,
    options: &ReadingsOptions,
) -> Result<Vec<ReadingRow>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    let mut columns: Option<(usize, usize, usize)> = None;
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (i, raw) in lines(text).enumerate() {
        let lineno = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |msg: String| Error::parse(file, format!("line {lineno}: {msg}"));
        let fields = split_record(line).map_err(|m| at(m.to_string()))?;
        let Some((ci, ct, cp)) = columns else {
            let find = |name: &str| -> Result<usize> {
                fields
                    .iter()
                    .position(|f| f.eq_ignore_ascii_case(name))
                    .ok_or_else(|| {
                        at(format!(
                            "header must name the columns image,theta,phi; column `{name}` is missing"
                        ))
                    })
            };
            columns = Some((find("image")?, find("theta")?, find("phi")?));
            continue;
        };
        let get = |c: usize, name: &str| -> Result<&str> {
            fields
                .get(c)
                .map(|s| s.as_str())
                .filter(|s| !s.is_empty())
                .ok_or_else(|| at(format!("column `{name}` is empty or missing")))
        };
        let image = image_key(get(ci, "image")?);
        if image.is_empty() {
            return Err(at("column `image` has no file name".into()));
        }
        let angle = |c: usize, name: &str| -> Result<f64> {
            let t = get(c, name)?;
            match options.degrees_per_count {
                None => parse_angle_deg(t),
                Some(scale) => parse_counts(t, scale),
            }
            .map_err(|e| at(format!("column `{name}` of {image:?}: {e}")))
        };
        let theta = angle(ct, "theta")?;
        let phi = angle(cp, "phi")?;
        let reading = Reading::new(theta, phi).map_err(|e| at(format!("{image:?}: {e}")))?;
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
    if columns.is_none() {
        return Err(Error::parse(
            file,
            "is empty; expected a header line image,theta,phi and one row per image",
        ));
    }
    Ok(rows)
}

/// Reads a readings CSV file.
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
