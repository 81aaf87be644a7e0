//! A small walker over parsed JSON that names the file and key path in every error.

use std::path::Path;

use serde_json::Value;

use crate::error::{Error, Result};
use crate::geometry::parse_angle_deg;

/// Parses JSON text; syntax errors name the file, line and column.
pub(crate) fn parse_json(text: &str, file: &Path) -> Result<Value> {
    serde_json::from_str(text).map_err(|e| Error::parse(file, format!("invalid JSON: {e}")))
}

/// A JSON value with its file and key path (built as we descend).
pub(crate) struct Node<'a> {
    pub value: &'a Value,
    pub file: &'a Path,
    pub path: String,
}

impl<'a> Node<'a> {
    pub(super) fn root(value: &'a Value, file: &'a Path) -> Self {
        Node {
            value,
            file,
            path: String::new(),
        }
    }

    fn err(&self, message: impl std::fmt::Display) -> Error {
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
    pub(super) fn field(&self, key: &str) -> Result<Node<'a>> {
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
    pub(super) fn opt_field(&self, key: &str) -> Result<Option<Node<'a>>> {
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
    pub(super) fn items(&self) -> Result<Vec<Node<'a>>> {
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
    pub(super) fn f64(&self) -> Result<f64> {
        let v = self
            .value
            .as_f64()
            .ok_or_else(|| self.err(format!("expected a number, got {}", kind(self.value))))?;
        if !v.is_finite() {
            return Err(self.err("number is not finite"));
        }
        Ok(v)
    }

    /// A non-negative integer that fits in u32.
    pub(super) fn u32(&self) -> Result<u32> {
        self.value
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| {
                self.err(format!(
                    "expected a whole number of pixels, got {}",
                    short(self.value)
                ))
            })
    }

    /// A string.
    pub(super) fn str(&self) -> Result<&'a str> {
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
    pub(super) fn error(&self, message: impl std::fmt::Display) -> Error {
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
