//! The OpenCV adapter: reads a document with `cv::FileStorage` (the class
//! that writes calibration files) and hands back plain values. Nothing of
//! OpenCV leaves this module.

use opencv::core::{
    CV_64F, FileNode, FileNodeTraitConst, FileStorage, FileStorage_FORMAT_JSON,
    FileStorage_FORMAT_XML, FileStorage_FORMAT_YAML, FileStorage_MEMORY, FileStorage_READ,
    FileStorageTraitConst, Mat, MatTraitConst,
};
use opencv::prelude::VectorToVec;

/// Deepest nesting converted; calibration files nest two levels.
const MAX_DEPTH: usize = 16;

/// A node of a FileStorage document, as plain data.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Value {
    /// The key is not there.
    Missing,
    /// An integer.
    Int(i64),
    /// A real number (NaN and infinities as written).
    Real(f64),
    /// A string.
    Str(String),
    /// A sequence.
    Seq(Vec<Value>),
    /// A map without an OpenCV type (a ROS matrix is one).
    Map(Vec<(String, Value)>),
    /// An `opencv-matrix` typed map, read with `FileNode::mat`, as `f64`
    /// row by row.
    Matrix {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// The elements, row-major.
        data: Vec<f64>,
    },
}

/// The syntax of a FileStorage document.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Syntax {
    /// YAML (`%YAML:1.0` first).
    Yaml,
    /// XML (`<?xml` first).
    Xml,
    /// JSON (`{` first).
    Json,
}

/// An open document.
pub(crate) struct Document {
    storage: FileStorage,
}

/// An OpenCV error message without OpenCV's source location, with the
/// line number (when it gives one) moved back by `added_lines` (lines we
/// put before the user's text).
fn message(e: &opencv::Error, added_lines: i64) -> String {
    let text = e.message.trim();
    if let Some(at) = text.find("in function '(") {
        let rest = &text[at + "in function '(".len()..];
        if let Some((line, what)) = rest.split_once("): ") {
            if let Ok(line) = line.parse::<i64>() {
                let what = what.trim_end_matches('\'');
                return format!("line {}: {what}", (line - added_lines).max(1));
            }
        }
    }
    match text.find("error: (") {
        Some(at) => {
            let rest = &text[at..];
            rest.find(") ")
                .map_or(rest, |close| &rest[close + 2..])
                .to_string()
        }
        None => text.to_string(),
    }
}

impl Document {
    /// Parses `text` with FileStorage. `added_lines`: lines put before the
    /// user's text (a `%YAML:1.0` header), for the line numbers of errors.
    pub(crate) fn parse(text: &str, syntax: Syntax, added_lines: i64) -> Result<Self, String> {
        let format = match syntax {
            Syntax::Yaml => FileStorage_FORMAT_YAML,
            Syntax::Xml => FileStorage_FORMAT_XML,
            Syntax::Json => FileStorage_FORMAT_JSON,
        };
        let storage = FileStorage::new(text, FileStorage_READ | FileStorage_MEMORY | format, "")
            .map_err(|e| message(&e, added_lines))?;
        match storage.is_opened() {
            Ok(true) => Ok(Document { storage }),
            Ok(false) => Err("OpenCV could not open it".into()),
            Err(e) => Err(message(&e, added_lines)),
        }
    }

    /// The top-level node `key`.
    pub(crate) fn get(&self, key: &str) -> Result<Value, String> {
        convert(&cv(self.storage.get(key))?, 0)
    }
}

/// An OpenCV result with its error as our message.
fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| message(&e, 0))
}

fn convert(node: &FileNode, depth: usize) -> Result<Value, String> {
    if cv(node.is_none())? || depth > MAX_DEPTH {
        return Ok(Value::Missing);
    }
    if cv(node.is_int())? {
        return Ok(Value::Int(cv(node.real())? as i64));
    }
    if cv(node.is_real())? {
        return Ok(Value::Real(cv(node.real())?));
    }
    if cv(node.is_string())? {
        return Ok(Value::Str(cv(node.string())?));
    }
    if cv(node.is_seq())? {
        let n = i32::try_from(cv(node.size())?).unwrap_or(i32::MAX);
        return (0..n)
            .map(|i| convert(&cv(node.at(i))?, depth + 1))
            .collect::<Result<Vec<_>, String>>()
            .map(Value::Seq);
    }
    if cv(node.is_map())? {
        let keys = cv(node.keys())?.to_vec();
        if keys.iter().any(|k| k == "dt") {
            check_matrix_node(node)?;
            return matrix(&cv(node.mat())?);
        }
        let mut entries = Vec::with_capacity(keys.len());
        for key in keys {
            let value = convert(&cv(node.get(&key))?, depth + 1)?;
            entries.push((key, value));
        }
        return Ok(Value::Map(entries));
    }
    Ok(Value::Missing)
}

/// Largest matrix read from a calibration file, elements (a camera file's
/// matrices have at most a few dozen).
const MAX_MATRIX_ELEMENTS: i64 = 1 << 20;

/// Checks an `!!opencv-matrix` node's `rows`, `cols` and `data` against
/// each other before OpenCV reads it (OpenCV's own check is an assertion
/// text such as `nelems == m.total()*m.channels()`).
fn check_matrix_node(node: &FileNode) -> Result<(), String> {
    let whole = |key: &str| -> Result<Option<i64>, String> {
        let n = cv(node.get(key))?;
        Ok(if cv(n.is_int())? {
            Some(cv(n.real())? as i64)
        } else {
            None
        })
    };
    let (Some(rows), Some(cols)) = (whole("rows")?, whole("cols")?) else {
        return Err("a matrix with whole numbers `rows` and `cols`".into());
    };
    if rows < 0 || cols < 0 || rows.saturating_mul(cols) > MAX_MATRIX_ELEMENTS {
        return Err(format!(
            "a matrix of at most {MAX_MATRIX_ELEMENTS} elements with `rows` and `cols` 0 or more, found {rows}x{cols}"
        ));
    }
    let dt = cv(node.get("dt"))?;
    let dt = if cv(dt.is_string())? {
        cv(dt.string())?
    } else {
        String::new()
    };
    let digits: String = dt.chars().take_while(char::is_ascii_digit).collect();
    let channels: i64 = digits.parse().unwrap_or(1).max(1);
    let data = cv(node.get("data"))?;
    let found = if cv(data.is_seq())? {
        i64::try_from(cv(data.size())?).unwrap_or(i64::MAX)
    } else if cv(data.is_none())? {
        0
    } else {
        1
    };
    let expected = rows * cols * channels;
    if found != expected {
        return Err(format!(
            "a {rows}x{cols} matrix whose `data` holds {expected} numbers, found {found}"
        ));
    }
    Ok(())
}

/// A single-channel matrix as `f64`, row by row.
fn matrix(m: &Mat) -> Result<Value, String> {
    if m.channels() != 1 {
        return Err(format!(
            "a one-channel matrix, found {} channels",
            m.channels()
        ));
    }
    let mut d = Mat::default();
    cv(m.convert_to(&mut d, CV_64F, 1.0, 0.0))?;
    let (rows, cols) = (d.rows().max(0) as usize, d.cols().max(0) as usize);
    let mut data = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            data.push(*cv(d.at_2d::<f64>(r as i32, c as i32))?);
        }
    }
    Ok(Value::Matrix { rows, cols, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_errors_lose_the_source_location_and_count_the_users_lines() {
        let e = opencv::Error::new(
            -212,
            "OpenCV(4.6.0) ./modules/core/src/persistence_yml.cpp:674: error: (-212:Parsing error) parseValue in function '(10): Missing , between the elements'\n",
        );
        assert_eq!(message(&e, 1), "line 9: Missing , between the elements");
        let e = opencv::Error::new(
            -5,
            "OpenCV(4.6.0) ./modules/core/src/persistence.cpp:694: error: (-5:Bad argument) Unsupported file storage format in function 'open'\n",
        );
        assert_eq!(
            message(&e, 0),
            "Unsupported file storage format in function 'open'"
        );
    }
}
