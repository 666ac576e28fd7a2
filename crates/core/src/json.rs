//! A small reader over `serde_json::Value` that remembers where it is, so that
//! every contract violation names the file and the dotted field path.
//!
//! We validate by walking the document instead of deriving `Deserialize`:
//! serde's messages name a field but not its path, and cannot say which
//! *value* broke a range rule ("`camera.fx`: expected a positive number").

use std::path::Path;

use serde_json::{Map, Value};

use crate::error::{CoreError, Result};

/// A JSON value together with the file it came from and its field path.
#[derive(Clone, Copy)]
pub(crate) struct Node<'a> {
    pub(crate) file: &'a Path,
    path: &'a str,
    value: &'a Value,
}

/// Describes a JSON value briefly for an error message.
fn describe(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("{n}"),
        Value::String(s) if s.len() <= 40 => format!("\"{s}\""),
        Value::String(_) => "a long string".into(),
        Value::Array(a) => format!("an array of {} items", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

impl<'a> Node<'a> {
    /// The document root.
    pub(crate) fn root(file: &'a Path, value: &'a Value) -> Self {
        Node {
            file,
            path: "",
            value,
        }
    }

    /// The field path, `(root)` for the document itself.
    pub(crate) fn path(&self) -> &str {
        if self.path.is_empty() {
            "(root)"
        } else {
            self.path
        }
    }

    /// An error about this node: "expected {expected}, found {what is there}".
    pub(crate) fn error(&self, expected: &str) -> CoreError {
        CoreError::invalid(
            self.file,
            self.path(),
            format!("{expected}, found {}", describe(self.value)),
        )
    }

    /// An error about this node with a free-form explanation.
    pub(crate) fn error_msg(&self, message: impl Into<String>) -> CoreError {
        CoreError::invalid(self.file, self.path(), message.into())
    }

    fn object(&self) -> Result<&'a Map<String, Value>> {
        self.value
            .as_object()
            .ok_or_else(|| self.error("an object"))
    }

    fn child_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// Calls `f` with the child `key`, which must be present.
    pub(crate) fn required<T>(
        &self,
        key: &str,
        f: impl FnOnce(Node<'_>) -> Result<T>,
    ) -> Result<T> {
        let path = self.child_path(key);
        match self.object()?.get(key) {
            Some(value) => f(Node {
                file: self.file,
                path: &path,
                value,
            }),
            None => Err(CoreError::invalid(
                self.file,
                path,
                "a value, but the field is missing",
            )),
        }
    }

    /// Calls `f` with the child `key` when present and not null.
    pub(crate) fn optional<T>(
        &self,
        key: &str,
        f: impl FnOnce(Node<'_>) -> Result<T>,
    ) -> Result<Option<T>> {
        let path = self.child_path(key);
        match self.object()?.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(value) => f(Node {
                file: self.file,
                path: &path,
                value,
            })
            .map(Some),
        }
    }

    /// Calls `f` on every element of this array.
    pub(crate) fn each<T>(
        &self,
        mut f: impl FnMut(usize, Node<'_>) -> Result<T>,
    ) -> Result<Vec<T>> {
        let items = self
            .value
            .as_array()
            .ok_or_else(|| self.error("an array"))?;
        items
            .iter()
            .enumerate()
            .map(|(i, value)| {
                let path = format!("{}[{i}]", self.path);
                f(
                    i,
                    Node {
                        file: self.file,
                        path: &path,
                        value,
                    },
                )
            })
            .collect()
    }

    /// A finite number.
    pub(crate) fn f64(&self) -> Result<f64> {
        match self.value.as_f64() {
            Some(v) if v.is_finite() => Ok(v),
            _ => Err(self.error("a finite number")),
        }
    }

    /// A finite number greater than zero.
    pub(crate) fn positive_f64(&self) -> Result<f64> {
        match self.value.as_f64() {
            Some(v) if v.is_finite() && v > 0.0 => Ok(v),
            _ => Err(self.error("a finite number greater than 0")),
        }
    }

    /// A finite number in `[lo, hi]`.
    pub(crate) fn f64_in(&self, lo: f64, hi: f64) -> Result<f64> {
        match self.value.as_f64() {
            Some(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
            _ => Err(self.error(&format!("a number from {lo} to {hi}"))),
        }
    }

    /// A positive integer that fits `u32`.
    pub(crate) fn positive_u32(&self) -> Result<u32> {
        match self.value.as_u64() {
            Some(v) if v > 0 && v <= u64::from(u32::MAX) => Ok(v as u32),
            _ => Err(self.error("a positive integer")),
        }
    }

    /// An integer (any sign) that fits `i64`.
    pub(crate) fn i64(&self) -> Result<i64> {
        self.value.as_i64().ok_or_else(|| self.error("an integer"))
    }

    /// A boolean.
    pub(crate) fn bool(&self) -> Result<bool> {
        self.value
            .as_bool()
            .ok_or_else(|| self.error("true or false"))
    }

    /// A string.
    pub(crate) fn str(&self) -> Result<&'a str> {
        self.value.as_str().ok_or_else(|| self.error("a string"))
    }

    /// An array of exactly `N` finite numbers.
    pub(crate) fn f64_array<const N: usize>(&self) -> Result<[f64; N]> {
        let expected = format!("an array of {N} finite numbers");
        let items = self.value.as_array().ok_or_else(|| self.error(&expected))?;
        if items.len() != N {
            return Err(self.error(&expected));
        }
        let mut out = [0.0; N];
        for (slot, item) in out.iter_mut().zip(items) {
            match item.as_f64() {
                Some(v) if v.is_finite() => *slot = v,
                _ => return Err(self.error(&expected)),
            }
        }
        Ok(out)
    }

    /// A `[lo, hi]` pair of finite numbers with `lo <= hi`.
    pub(crate) fn range(&self) -> Result<[f64; 2]> {
        let [lo, hi] = self.f64_array::<2>()?;
        if lo > hi {
            return Err(self.error_msg(format!(
                "a range [low, high] with low <= high, found [{lo}, {hi}] (inverted)"
            )));
        }
        Ok([lo, hi])
    }
}

/// Parses `text` (the contents of `file`) as JSON.
pub(crate) fn parse(file: &Path, text: &str) -> Result<Value> {
    serde_json::from_str(text).map_err(|source| CoreError::Json {
        path: file.to_path_buf(),
        source,
    })
}

/// Reads `file` to a string.
pub(crate) fn read_text(file: &Path) -> Result<String> {
    std::fs::read_to_string(file).map_err(|source| CoreError::Io {
        path: file.to_path_buf(),
        action: "cannot read",
        source,
    })
}
