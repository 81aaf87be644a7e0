//! OpenCV `cv::FileStorage` XML, the format OpenCV's calibration tutorial writes by default
//! (`out_camera_data.xml`): a root `<opencv_storage>` whose child elements are the keys; a matrix is
//! `<key type_id="opencv-matrix">` with `<rows>`, `<cols>`, `<dt>` and `<data>` (numbers separated by
//! white space), a sequence is the numbers as the element's text, a scalar its text (strings may be
//! quoted). Well-formedness is `roxmltree`'s; messages name the key and its line.

use std::path::Path;

use roxmltree::{Document, Node};

use super::yaml::{number, whole_number};
use crate::error::{quoted, Error, Result};

/// The root element of a `FileStorage` XML file.
const ROOT: &str = "opencv_storage";

/// A parsed `FileStorage` XML document.
pub(super) struct Storage<'a> {
    doc: Document<'a>,
    file: &'a Path,
}

/// One top-level key of a [`Storage`].
pub(super) struct Key<'a, 'input> {
    node: Node<'a, 'input>,
    line: u32,
    file: &'a Path,
}

impl<'a> Storage<'a> {
    /// Parses `text`; anything but well-formed XML with an `<opencv_storage>` root is refused.
    pub(super) fn parse(text: &'a str, file: &'a Path) -> Result<Self> {
        let doc = Document::parse(text)
            .map_err(|e| Error::parse(file, format!("is not well-formed XML: {e}")))?;
        let root = doc.root_element().tag_name().name();
        if root != ROOT {
            return Err(Error::parse(
                file,
                format!("the root element is <{root}>, not <{ROOT}> (OpenCV FileStorage XML)"),
            ));
        }
        Ok(Storage { doc, file })
    }

    /// The top-level key `name`, if given; given twice it is refused.
    pub(super) fn get(&self, name: &str) -> Result<Option<Key<'_, 'a>>> {
        let mut found = self
            .doc
            .root_element()
            .children()
            .filter(|n| n.is_element() && n.tag_name().name() == name);
        let Some(node) = found.next() else {
            return Ok(None);
        };
        let key = Key {
            node,
            line: self.doc.text_pos_at(node.range().start).row,
            file: self.file,
        };
        if let Some(again) = found.next() {
            let line = self.doc.text_pos_at(again.range().start).row;
            return Err(key.error(format!("given twice (again on line {line})")));
        }
        Ok(Some(key))
    }

    /// The top-level key `name`; missing, it is named.
    pub(super) fn require(&self, name: &str) -> Result<Key<'_, 'a>> {
        self.get(name)?.ok_or_else(|| {
            let all: Vec<&str> = self
                .doc
                .root_element()
                .children()
                .filter(|n| n.is_element())
                .map(|n| n.tag_name().name())
                .collect();
            Error::parse(
                self.file,
                format!("missing key `{name}`{}", super::held_names(&all)),
            )
        })
    }
}

impl Key<'_, '_> {
    fn error(&self, msg: impl std::fmt::Display) -> Error {
        Error::parse(
            self.file,
            format!(
                "line {}: key `{}`: {msg}",
                self.line,
                self.node.tag_name().name()
            ),
        )
    }

    /// The text of the element (its direct text children, joined), trimmed.
    fn text_of(node: Node<'_, '_>) -> String {
        node.children()
            .filter(|n| n.is_text())
            .filter_map(|n| n.text())
            .collect::<String>()
            .trim()
            .to_string()
    }

    /// A scalar's text, without the quotes `FileStorage` puts around some strings.
    pub(super) fn text(&self) -> Result<String> {
        if self.node.children().any(|n| n.is_element()) {
            return Err(self.error("expected a value, got nested elements"));
        }
        let t = Self::text_of(self.node);
        let unquoted = t
            .strip_prefix('"')
            .and_then(|s| s.strip_suffix('"'))
            .unwrap_or(&t);
        Ok(unquoted.to_string())
    }

    /// A whole number (`640`, `640.`).
    pub(super) fn whole(&self) -> Result<u32> {
        let t = self.text()?;
        whole_number(&t).ok_or_else(|| {
            self.error(format!(
                "expected a whole number (0 or more), got {}",
                quoted(&t)
            ))
        })
    }

    /// The numbers of an `opencv-matrix` (its `<data>`, checked against `<rows>` x `<cols>`) or of a
    /// sequence (the element's text).
    pub(super) fn numbers(&self) -> Result<Vec<f64>> {
        let child = |name: &str| {
            self.node
                .children()
                .find(|n| n.is_element() && n.tag_name().name() == name)
        };
        let text = match child("data") {
            Some(data) => Self::text_of(data),
            None if self.node.children().any(|n| n.is_element()) => {
                return Err(self.error("expected an opencv-matrix (with <data>) or numbers"))
            }
            None => Self::text_of(self.node),
        };
        let values = text
            .split_whitespace()
            .map(number)
            .collect::<std::result::Result<Vec<f64>, String>>()
            .map_err(|m| self.error(m))?;
        let dim = |name: &str| -> Result<Option<u64>> {
            child(name)
                .map(|n| {
                    let t = Self::text_of(n);
                    whole_number(&t).map(u64::from).ok_or_else(|| {
                        self.error(format!(
                            "<{name}> must be a whole number, got {}",
                            quoted(&t)
                        ))
                    })
                })
                .transpose()
        };
        if let (Some(rows), Some(cols)) = (dim("rows")?, dim("cols")?) {
            super::matrix_shape(rows, cols, values.len(), "<data>").map_err(|m| self.error(m))?;
        }
        let dt = child("dt").map(Self::text_of);
        super::matrix_type(dt.as_deref(), &values).map_err(|m| self.error(m))?;
        Ok(values)
    }
}
