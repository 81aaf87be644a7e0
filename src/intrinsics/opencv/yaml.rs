//! The subset of YAML that calibration files are written in: OpenCV's `cv::FileStorage` (with its
//! `%YAML:1.0` header and `!!opencv-matrix` tags), ROS `camera_info` files and Kalibr camchains.
//!
//! What it reads: block mappings (`key: value`, nested by indentation, each key once), scalars
//! (numbers, plain or quoted strings), flow lists (`[a, b, ...]`, nested, over several lines) and block
//! sequences (`- item` lines, at the key's indentation or deeper, as PyYAML writes Kalibr's
//! matrices), and a matrix written as a flow mapping (`{rows: 3, cols: 3, data: [...]}`). Comments, directives (`%YAML`), document markers and tags are skipped. Values are
//! parsed when asked for, so a part of the file nobody reads (a ROS `projection_matrix`, a Kalibr
//! `T_cn_cnm1`) may hold anything that keeps to the indentation; a scalar that is read with lines
//! indented under it, and a line indented less than its mapping's first, are refused naming the line.
//!
//! Every error names the file, the line or the key path (`cam0.intrinsics`) at fault.

use std::path::Path;

use crate::error::{quoted, Error, Result};

/// One line of the document: its number (from 1) and its text.
pub(super) type Line<'a> = (usize, &'a str);

/// One `key: value` entry of a block mapping: its key path (`parent.key`), the text after
/// the colon (tag and comment removed) and the lines below it that belong to it.
pub(super) struct Entry<'a> {
    /// The key.
    pub(super) key: String,
    /// The key path from the top of the document, for messages.
    pub(super) path: String,
    /// The value's text on the key's line.
    pub(super) inline: String,
    /// The lines below the key that belong to its value.
    pub(super) children: Vec<Line<'a>>,
}

/// A block mapping: its entries in file order.
pub(super) struct Mapping<'a> {
    /// The entries, each key once.
    pub(super) entries: Vec<Entry<'a>>,
}

/// The lines of a YAML document that carry content (blank lines, comment lines, directives and
/// document markers dropped), numbered from 1.
pub(super) fn document_lines(text: &str) -> Vec<Line<'_>> {
    text.split('\n')
        .flat_map(|l| l.strip_suffix('\r').unwrap_or(l).split('\r'))
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| {
            let t = l.trim();
            !(t.is_empty()
                || t.starts_with('#')
                || l.starts_with('%')
                || t == "---"
                || t == "..."
                || t.starts_with("--- "))
        })
        .collect()
}

fn indentation(line: &str) -> usize {
    line.len() - line.trim_start_matches([' ', '\t']).len()
}

/// Whether a line is an item of a block sequence (`- x`, or `-` alone).
fn is_sequence_item(line: &str) -> bool {
    let t = line.trim_start();
    t == "-" || t.starts_with("- ")
}

/// Unclosed `[` and `{` in `text` (flow lists and mappings that go on to the next lines).
fn open_brackets(text: &str) -> i64 {
    text.chars().fold(0, |n, c| match c {
        '[' | '{' => n + 1,
        ']' | '}' => n - 1,
        _ => n,
    })
}

/// `text` without a trailing ` # comment`.
fn strip_comment(text: &str) -> &str {
    if text.starts_with('#') {
        return "";
    }
    text.split_once(" #").map_or(text, |(v, _)| v).trim_end()
}

/// The block mapping made of `lines`, each key once; `parent` is the key path above it.
pub(super) fn mapping<'a>(lines: &[Line<'a>], parent: &str, file: &Path) -> Result<Mapping<'a>> {
    let path = |key: &str| {
        if parent.is_empty() {
            key.to_string()
        } else {
            format!("{parent}.{key}")
        }
    };
    let indent = lines.iter().map(|(_, l)| indentation(l)).min().unwrap_or(0);
    // A line indented less than the mapping's first (`   rows: 1` then `  cols: 9`) would take
    // the lines after it as its value and hide them.
    if let Some(&(lineno, line)) = lines
        .first()
        .filter(|(_, l)| indentation(l) > indent)
        .and_then(|_| lines.iter().find(|(_, l)| indentation(l) == indent))
    {
        let under = if parent.is_empty() {
            "the lines above it".to_string()
        } else {
            format!("the other lines of `{parent}`")
        };
        return Err(Error::parse(
            file,
            format!(
                "line {lineno}: {} is indented less than {under}",
                quoted(line.trim())
            ),
        ));
    }
    let mut entries: Vec<Entry<'a>> = Vec::new();
    // Each key's line, for the duplicate check (a scan of the entries per key made a file of
    // many keys quadratic: 60 000 took 6.6 s).
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    let mut open = 0;
    for &(lineno, line) in lines {
        if let Some(last) = entries.last_mut() {
            let sequence = last.inline.is_empty() && is_sequence_item(line);
            if open > 0 || indentation(line) > indent || sequence {
                open += open_brackets(strip_comment(line));
                last.children.push((lineno, line));
                continue;
            }
        }
        let text = line.trim();
        let colon = text.char_indices().find(|&(i, c)| {
            c == ':' && text[i + 1..].chars().next().is_none_or(char::is_whitespace)
        });
        let Some((key, rest)) = colon.map(|(i, _)| (&text[..i], &text[i + 1..])) else {
            let what = if parent.is_empty() {
                String::new()
            } else {
                format!(" (in `{parent}`)")
            };
            return Err(Error::parse(
                file,
                format!(
                    "line {lineno}: expected `key: value`{what}, got {}",
                    quoted(text)
                ),
            ));
        };
        let key = key.trim().trim_matches(['"', '\'']).to_string();
        if let Some(first) = seen.insert(key.clone(), lineno) {
            return Err(Error::parse(
                file,
                format!(
                    "line {lineno}: key `{}` appears twice (first on line {first})",
                    path(&key),
                ),
            ));
        }
        let mut inline = rest.trim();
        if inline.starts_with('!') {
            inline = inline.split_once(' ').map_or("", |(_, v)| v.trim());
        }
        let inline = strip_comment(inline);
        open = open_brackets(inline);
        entries.push(Entry {
            path: path(&key),
            key,
            inline: inline.to_string(),
            children: Vec::new(),
        });
    }
    Ok(Mapping { entries })
}

impl<'a> Mapping<'a> {
    /// The entry of `key`, if the mapping has it.
    pub(super) fn get(&self, key: &str) -> Option<&Entry<'a>> {
        self.entries.iter().find(|e| e.key == key)
    }

    /// The entry of `key`, or an error naming its path (`parent.key`) and the file.
    pub(super) fn require(&self, key: &str, parent: &str, file: &Path) -> Result<&Entry<'a>> {
        self.get(key).ok_or_else(|| {
            let path = if parent.is_empty() {
                key.to_string()
            } else {
                format!("{parent}.{key}")
            };
            Error::parse(file, format!("missing key `{path}`"))
        })
    }
}

/// A number in YAML: anything Rust reads as a finite `f64`; `.nan`, `.inf` and their kin are named
/// as not finite.
pub(super) fn number(token: &str) -> std::result::Result<f64, String> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{token} is not a finite number")),
        Err(_) => {
            let bare = token
                .trim_start_matches(['+', '-'])
                .trim_start_matches('.')
                .to_ascii_lowercase();
            if ["nan", "inf", "infinity"].contains(&bare.as_str()) {
                Err(format!("{token} is not a finite number"))
            } else {
                Err(format!("{} is not a number", quoted(token)))
            }
        }
    }
}

/// A whole number written as an integer or as a float that is exactly one (`640`, `640.`).
pub(super) fn whole_number(text: &str) -> Option<u32> {
    let text = text.trim();
    text.parse::<u32>().ok().or_else(|| {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(v))
            .map(|v| v as u32)
    })
}

/// The numbers of flow lists (`[a, [b, c], ...]`, brackets balanced, nothing outside them) in the
/// given lines, flattened; `key` names them in errors.
fn flow_numbers(lines: &[&str], key: &str, file: &Path) -> Result<Vec<f64>> {
    let at = |m: String| Error::parse(file, format!("key `{key}`: {m}"));
    let mut depth = 0usize;
    let mut seen_list = false;
    let mut out = Vec::new();
    // Where each open list began in `out`, and each closed list's depth and count of numbers:
    // lists side by side (a matrix's rows, a block sequence's items) must hold as many numbers,
    // or every number after a short row would shift into the wrong place.
    let mut open: Vec<usize> = Vec::new();
    let mut closed: Vec<(usize, usize)> = Vec::new();
    for line in lines {
        let mut token = String::new();
        let flush = |token: &mut String, out: &mut Vec<f64>| -> Result<()> {
            if !token.is_empty() {
                out.push(number(token).map_err(&at)?);
                token.clear();
            }
            Ok(())
        };
        for c in strip_comment(line).chars() {
            match c {
                '[' => {
                    flush(&mut token, &mut out)?;
                    depth += 1;
                    seen_list = true;
                    open.push(out.len());
                }
                ']' => {
                    flush(&mut token, &mut out)?;
                    depth = depth
                        .checked_sub(1)
                        .ok_or_else(|| at("`]` without its `[`".into()))?;
                    let start = open.pop().unwrap_or_default();
                    closed.push((depth, out.len() - start));
                }
                ',' | ' ' | '\t' => flush(&mut token, &mut out)?,
                c if depth == 0 => {
                    return Err(at(format!(
                        "unexpected {c:?} outside the list [...] of numbers"
                    )))
                }
                c => token.push(c),
            }
        }
        flush(&mut token, &mut out)?;
    }
    if !seen_list {
        return Err(at("expected a list [...] of numbers".into()));
    }
    if depth > 0 {
        return Err(at("unclosed list: a `[` has no `]`".into()));
    }
    for level in 0..closed.iter().map(|c| c.0).max().unwrap_or(0) + 1 {
        let mut counts = closed.iter().filter(|c| c.0 == level).map(|c| c.1);
        if let Some(first) = counts.next() {
            if let Some(other) = counts.find(|&n| n != first) {
                return Err(at(format!(
                    "a ragged matrix: a row holds {other} number(s) but the first holds {first}"
                )));
            }
        }
    }
    Ok(out)
}

impl Entry<'_> {
    /// The numbers of a list value: a flow list (`[a, b, ...]`, possibly nested or over several
    /// lines) or a block sequence of numbers or flow lists, flattened.
    pub(super) fn numbers(&self, file: &Path) -> Result<Vec<f64>> {
        if self.inline.is_empty()
            && self
                .children
                .first()
                .is_some_and(|(_, l)| is_sequence_item(l))
        {
            let items = self.children.iter().map(|(lineno, line)| {
                let t = line.trim_start();
                match t.strip_prefix('-') {
                    Some(rest) if is_sequence_item(t) => {
                        let rest = rest.trim();
                        Ok(if rest.starts_with('[') {
                            rest.to_string()
                        } else {
                            format!("[{}]", strip_comment(rest))
                        })
                    }
                    // A continuation of a flow list begun on an item's line.
                    _ if !t.is_empty() => Ok(t.to_string()),
                    _ => Err(Error::parse(
                        file,
                        format!("line {lineno}: key `{}`: expected `- item`", self.path),
                    )),
                }
            });
            let items = items.collect::<Result<Vec<String>>>()?;
            let items: Vec<&str> = items.iter().map(String::as_str).collect();
            return flow_numbers(&items, &self.path, file);
        }
        if !self.inline.starts_with('[') {
            return Err(Error::parse(
                file,
                format!(
                    "key `{}`: expected a list [...] of numbers, got {}",
                    self.path,
                    quoted(&self.inline)
                ),
            ));
        }
        let lines: Vec<&str> = std::iter::once(self.inline.as_str())
            .chain(self.children.iter().map(|(_, l)| *l))
            .collect();
        flow_numbers(&lines, &self.path, file)
    }

    /// The nested block mapping of the value.
    pub(super) fn mapping(&self, file: &Path) -> Result<Mapping<'_>> {
        if !self.inline.is_empty() || self.children.is_empty() {
            return Err(Error::parse(
                file,
                format!(
                    "key `{}`: expected a nested mapping (`key: value` lines below it), got {}",
                    self.path,
                    quoted(&self.inline)
                ),
            ));
        }
        mapping(&self.children, &self.path, file)
    }

    /// Whether the value is a nested block mapping (not a scalar, list or sequence).
    pub(super) fn is_mapping(&self) -> bool {
        self.inline.is_empty()
            && self
                .children
                .first()
                .is_some_and(|(_, l)| !is_sequence_item(l))
    }

    /// The numbers of a matrix value: a `!!opencv-matrix` (or ROS) mapping with `rows`, `cols` and
    /// `data` (the counts must agree), in block style or in flow style on the key's line
    /// (`{rows: 3, cols: 3, data: [...]}`, as PyYAML's `default_flow_style` writes it), or a bare
    /// list.
    pub(super) fn matrix(&self, file: &Path) -> Result<Vec<f64>> {
        if self.inline.starts_with('{') {
            return self.flow_matrix(file);
        }
        if !self.is_mapping() {
            return self.numbers(file);
        }
        let fields = self.mapping(file)?;
        let numbers = fields.require("data", &self.path, file)?.numbers(file)?;
        let dim = |name: &str| -> Result<Option<u32>> {
            fields.get(name).map(|e| e.whole(file)).transpose()
        };
        if let (Some(rows), Some(cols)) = (dim("rows")?, dim("cols")?) {
            super::matrix_shape(rows.into(), cols.into(), numbers.len(), "`data`")
                .map_err(|m| Error::parse(file, format!("key `{}`: {m}", self.path)))?;
        }
        let dt = fields.get("dt").map(|e| e.scalar(file)).transpose()?;
        super::matrix_type(dt, &numbers)
            .map_err(|m| Error::parse(file, format!("key `{}`: {m}", self.path)))?;
        Ok(numbers)
    }

    /// [`Entry::matrix`] of a flow mapping, `{key: value, ...}` over the key's line and the lines
    /// below it: `data` a flow list, `rows` and `cols` whole numbers, `dt` checked against the numbers, other keys skipped.
    fn flow_matrix(&self, file: &Path) -> Result<Vec<f64>> {
        let at = |m: String| Error::parse(file, format!("key `{}`: {m}", self.path));
        let text: String = std::iter::once(self.inline.as_str())
            .chain(self.children.iter().map(|(_, l)| strip_comment(l)))
            .collect::<Vec<_>>()
            .join(" ");
        let body = text
            .trim()
            .strip_prefix('{')
            .and_then(|t| t.strip_suffix('}'))
            .ok_or_else(|| at("a flow mapping `{...}` has no closing `}`".into()))?;
        // Split at the commas outside brackets.
        let (mut fields, mut depth, mut start) = (Vec::new(), 0i64, 0);
        for (i, c) in body.char_indices() {
            match c {
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ',' if depth == 0 => {
                    fields.push(&body[start..i]);
                    start = i + 1;
                }
                _ => {}
            }
        }
        fields.push(&body[start..]);
        let (mut data, mut rows, mut cols, mut dt) = (None, None, None, None);
        for field in fields.iter().map(|f| f.trim()).filter(|f| !f.is_empty()) {
            let (key, value) = field.split_once(':').ok_or_else(|| {
                at(format!(
                    "expected `key: value` in the flow mapping, got {}",
                    quoted(field)
                ))
            })?;
            let (key, value) = (key.trim().trim_matches(['"', '\'']), value.trim());
            let whole = || {
                whole_number(value).ok_or_else(|| {
                    at(format!(
                        "`{key}`: expected a whole number (0 or more), got {}",
                        quoted(value)
                    ))
                })
            };
            match key {
                "data" => {
                    data = Some(flow_numbers(
                        &[value],
                        &format!("{}.data", self.path),
                        file,
                    )?)
                }
                "rows" => rows = Some(whole()?),
                "cols" => cols = Some(whole()?),
                "dt" => dt = Some(value),
                _ => {}
            }
        }
        let numbers = data.ok_or_else(|| at("the flow mapping has no `data`".into()))?;
        if let (Some(rows), Some(cols)) = (rows, cols) {
            super::matrix_shape(rows.into(), cols.into(), numbers.len(), "`data`").map_err(at)?;
        }
        super::matrix_type(dt, &numbers).map_err(at)?;
        Ok(numbers)
    }

    /// The value's text on the key's line, where it is all of a scalar value: lines indented
    /// under a scalar (`image_width: 640` then `  stray: 5`, which YAML refuses, or a plain
    /// scalar going on to the next line) are refused naming the first, not skipped.
    fn scalar(&self, file: &Path) -> Result<&str> {
        match self.children.first() {
            Some((lineno, line)) if !self.inline.is_empty() => Err(Error::parse(
                file,
                format!(
                    "line {lineno}: {} is indented under `{}: {}`, whose value is on its line \
                     (outdent it, or remove it)",
                    quoted(line.trim()),
                    self.path,
                    self.inline
                ),
            )),
            _ => Ok(&self.inline),
        }
    }

    /// The value as a whole number.
    pub(super) fn whole(&self, file: &Path) -> Result<u32> {
        whole_number(self.scalar(file)?).ok_or_else(|| {
            Error::parse(
                file,
                format!(
                    "key `{}`: expected a whole number (0 or more), got {}",
                    self.path,
                    quoted(&self.inline)
                ),
            )
        })
    }

    /// The value as a string (quotes removed).
    pub(super) fn text(&self, file: &Path) -> Result<String> {
        let t = self.scalar(file)?.trim();
        let unquoted = ['"', '\'']
            .iter()
            .find_map(|&q| t.strip_prefix(q).and_then(|s| s.strip_suffix(q)));
        match unquoted {
            Some(s) => Ok(s.to_string()),
            None if !t.is_empty() && self.children.is_empty() => Ok(t.to_string()),
            None => Err(Error::parse(
                file,
                format!("key `{}`: expected a name, got {}", self.path, quoted(t)),
            )),
        }
    }
}
