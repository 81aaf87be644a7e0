//! A small walker over parsed JSON that names the file and key path in every error.
//!
//! [`parse_json`] accepts a leading UTF-8 byte order mark and refuses an object that names a key twice
//! (serde_json alone would keep the last silently), naming the key's path.

use std::fmt;
use std::path::Path;

use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

use crate::error::{Error, Result};
use crate::geometry::parse_angle_deg;

/// The non-finite numbers other writers put in JSON, which JSON has no way to write: OpenCV's
/// `cv::FileStorage` (`.Nan`, `.Inf`, `-.Inf`) and Python's `json.dump` (`NaN`, `Infinity`,
/// `-Infinity`, its default for a float that is not finite). A longer token before its tail.
const NON_FINITE_TOKENS: [&str; 7] = [
    "-Infinity",
    "Infinity",
    "NaN",
    ".Nan",
    "-.Inf",
    "+.Inf",
    ".Inf",
];

/// Whether a string is one of the non-finite number tokens [`standard_json`] turns into strings.
fn is_non_finite_token(text: &str) -> bool {
    NON_FINITE_TOKENS.contains(&text)
}

/// `text` as standard JSON where other writers put what JSON has no way to write: the non-finite
/// number tokens ([`NON_FINITE_TOKENS`]) outside strings become strings (so the number reader
/// names the key that holds one, where serde_json named only a line and column), and with
/// `comments`, `//` comment lines (OpenCV's `writeComment`) become blanks, keeping line numbers.
pub(crate) fn standard_json(text: &str, comments: bool) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    let mut in_string = false;
    while let Some(c) = rest.chars().next() {
        if in_string {
            let len = if c == '\\' {
                rest.chars().take(2).map(char::len_utf8).sum()
            } else {
                c.len_utf8()
            };
            in_string = c != '"';
            out.push_str(&rest[..len]);
            rest = &rest[len..];
            continue;
        }
        if comments && rest.starts_with("//") {
            let end = rest.find('\n').unwrap_or(rest.len());
            out.extend(std::iter::repeat_n(' ', end));
            rest = &rest[end..];
            continue;
        }
        if let Some(token) = NON_FINITE_TOKENS.into_iter().find(|t| rest.starts_with(t)) {
            out.push('"');
            out.push_str(token);
            out.push('"');
            rest = &rest[token.len()..];
            continue;
        }
        in_string = c == '"';
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// Parses JSON text (a leading byte order mark is skipped); syntax errors and duplicated keys name the
/// file, line and column. A non-finite number another writer put there ([`standard_json`]) is read
/// as a string, so the key that holds it is named where a number is read.
pub(crate) fn parse_json(text: &str, file: &Path) -> Result<Value> {
    parse_standard(text, file, false)
}

/// [`parse_json`] of JSON with `//` comment lines (OpenCV's `cv::FileStorage` writes them).
pub(crate) fn parse_json_with_comments(text: &str, file: &Path) -> Result<Value> {
    parse_standard(text, file, true)
}

/// [`parse_json`], with `//` comment lines read as blanks where `comments`.
fn parse_standard(text: &str, file: &Path, comments: bool) -> Result<Value> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let text = standard_json(text, comments);
    let mut de = serde_json::Deserializer::from_str(&text);
    let value = Unique { at: &Seg::Root }
        .deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v))
        .map_err(|e| {
            let message = if e.classify() == serde_json::error::Category::Data {
                e.to_string()
            } else {
                format!("invalid JSON: {e}")
            };
            Error::parse(file, message)
        })?;
    Ok(value)
}

/// Where a value sits, for the message about a duplicated key (built only on error).
enum Seg<'a> {
    Root,
    Key(&'a Seg<'a>, &'a str),
    Index(&'a Seg<'a>, usize),
}

impl fmt::Display for Seg<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Seg::Root => Ok(()),
            Seg::Key(Seg::Root, k) => write!(f, "{k}"),
            Seg::Key(parent, k) => write!(f, "{parent}.{k}"),
            Seg::Index(parent, i) => write!(f, "{parent}[{i}]"),
        }
    }
}

/// A JSON value whose objects name each key once.
struct Unique<'a> {
    at: &'a Seg<'a>,
}

impl<'de> DeserializeSeed<'de> for Unique<'_> {
    type Value = Value;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Unique<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> std::result::Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> std::result::Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_u64<E>(self, v: u64) -> std::result::Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_f64<E>(self, v: f64) -> std::result::Result<Value, E> {
        Ok(Number::from_f64(v).map_or(Value::Null, Value::Number))
    }

    fn visit_str<E>(self, v: &str) -> std::result::Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }

    fn visit_string<E>(self, v: String) -> std::result::Result<Value, E> {
        Ok(Value::String(v))
    }

    fn visit_unit<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_none<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> std::result::Result<Value, D::Error> {
        d.deserialize_any(self)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Value, A::Error> {
        let mut items = Vec::new();
        loop {
            let at = Seg::Index(self.at, items.len());
            match seq.next_element_seed(Unique { at: &at })? {
                Some(v) => items.push(v),
                None => return Ok(Value::Array(items)),
            }
        }
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let at = Seg::Key(self.at, &key);
            if out.contains_key(&key) {
                return Err(de::Error::custom(format_args!("key `{at}` appears twice")));
            }
            let value = map.next_value_seed(Unique { at: &at })?;
            out.insert(key, value);
        }
        Ok(Value::Object(out))
    }
}

/// A JSON value with its file and key path (built as we descend).
pub(crate) struct Node<'a> {
    pub(crate) value: &'a Value,
    pub(crate) file: &'a Path,
    pub(crate) path: String,
}

impl<'a> Node<'a> {
    pub(crate) fn root(value: &'a Value, file: &'a Path) -> Self {
        Node {
            value,
            file,
            path: String::new(),
        }
    }

    fn err(&self, message: impl fmt::Display) -> Error {
        let loc = if self.path.is_empty() {
            "top level".to_string()
        } else {
            format!("key `{}`", self.path)
        };
        Error::parse(self.file, format!("{loc}: {message}"))
    }

    fn child_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// A required key of an object.
    pub(crate) fn field(&self, key: &str) -> Result<Node<'a>> {
        let obj = self
            .value
            .as_object()
            .ok_or_else(|| self.err(format!("expected an object, got {}", kind(self.value))))?;
        let value = obj.get(key).ok_or_else(|| {
            Error::parse(
                self.file,
                format!("missing required key `{}`", self.child_path(key)),
            )
        })?;
        Ok(Node {
            value,
            file: self.file,
            path: self.child_path(key),
        })
    }

    /// An optional key of an object (`null` counts as absent).
    pub(crate) fn opt_field(&self, key: &str) -> Result<Option<Node<'a>>> {
        let obj = self
            .value
            .as_object()
            .ok_or_else(|| self.err(format!("expected an object, got {}", kind(self.value))))?;
        Ok(obj.get(key).filter(|v| !v.is_null()).map(|value| Node {
            value,
            file: self.file,
            path: self.child_path(key),
        }))
    }

    /// The elements of an array.
    pub(crate) fn items(&self) -> Result<Vec<Node<'a>>> {
        let arr = self
            .value
            .as_array()
            .ok_or_else(|| self.err(format!("expected an array, got {}", kind(self.value))))?;
        Ok(arr
            .iter()
            .enumerate()
            .map(|(i, value)| Node {
                value,
                file: self.file,
                path: format!("{}[{i}]", self.path),
            })
            .collect())
    }

    /// A finite number.
    pub(crate) fn f64(&self) -> Result<f64> {
        if let Some(t) = self.value.as_str().filter(|t| is_non_finite_token(t)) {
            return Err(self.err(format!("{t} is not a finite number")));
        }
        let v = self
            .value
            .as_f64()
            .ok_or_else(|| self.err(format!("expected a number, got {}", kind(self.value))))?;
        if !v.is_finite() {
            return Err(self.err("number is not finite"));
        }
        Ok(v)
    }

    /// A non-negative integer that fits in u32, written as an integer (`1024`) or as a float that is
    /// exactly one (`1024.0`, `1.024e3`).
    pub(crate) fn u32(&self) -> Result<u32> {
        let whole = match self.value {
            Value::Number(n) => n.as_u64().or_else(|| {
                n.as_f64()
                    .filter(|v| v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(v))
                    .map(|v| v as u64)
            }),
            _ => None,
        };
        whole.and_then(|v| u32::try_from(v).ok()).ok_or_else(|| {
            self.err(format!(
                "expected a whole number of pixels, got {}",
                short(self.value)
            ))
        })
    }

    /// A string.
    pub(crate) fn str(&self) -> Result<&'a str> {
        self.value
            .as_str()
            .ok_or_else(|| self.err(format!("expected a string, got {}", kind(self.value))))
    }

    /// An angle in degrees: a number, or a decimal / degrees-minutes-seconds string.
    pub(super) fn angle_deg(&self) -> Result<f64> {
        match self.value {
            Value::String(s) => parse_angle_deg(s).map_err(|e| self.err(e)),
            _ => self.f64(),
        }
    }

    /// A fixed-length array of finite numbers.
    pub(super) fn numbers<const N: usize>(&self, what: &str) -> Result<[f64; N]> {
        let items = self.items()?;
        if items.len() != N {
            return Err(self.err(format!(
                "expected {N} numbers {what}, got {} value(s)",
                items.len()
            )));
        }
        let mut out = [0.0; N];
        for (o, item) in out.iter_mut().zip(&items) {
            *o = item.f64()?;
        }
        Ok(out)
    }

    /// A 3x3 matrix as row-major nested arrays.
    pub(super) fn matrix3(&self) -> Result<nalgebra::Matrix3<f64>> {
        let rows = self.items()?;
        if rows.len() != 3 {
            return Err(self.err(format!("expected 3 rows, got {}", rows.len())));
        }
        let mut m = nalgebra::Matrix3::zeros();
        for (i, row) in rows.iter().enumerate() {
            let r: [f64; 3] = row.numbers("per row")?;
            for (j, v) in r.iter().enumerate() {
                m[(i, j)] = *v;
            }
        }
        Ok(m)
    }

    /// An error at this node.
    pub(crate) fn error(&self, message: impl fmt::Display) -> Error {
        self.err(message)
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

/// A matrix as row-major nested arrays.
pub(crate) fn matrix_json(m: &nalgebra::Matrix3<f64>) -> Value {
    Value::Array(
        (0..3)
            .map(|i| Value::Array((0..3).map(|j| m[(i, j)].into()).collect()))
            .collect(),
    )
}
