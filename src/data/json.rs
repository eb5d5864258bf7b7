//! Dataset JSON: reading with errors that name the file and the field, and
//! the matrices the layouts write.
use super::DataError;
use glam::DMat4;
use serde_json::Value;
use std::path::Path;

/// A JSON file (datasets, config files, mesh and frame listings).
pub fn read(path: &Path) -> Result<Value, DataError> {
    let text = std::fs::read_to_string(path).map_err(crate::fsutil::FileError::at(path))?;
    serde_json::from_str(&text).map_err(|e| DataError::Invalid {
        path: path.into(),
        problem: format!("not valid JSON: {e}"),
    })
}

/// Typed access to the fields of one JSON object; `context` names it in errors.
pub struct Fields<'a> {
    value: &'a Value,
    path: &'a Path,
    context: String,
}

impl<'a> Fields<'a> {
    pub fn new(value: &'a Value, path: &'a Path, context: impl Into<String>) -> Self {
        Self {
            value,
            path,
            context: context.into(),
        }
    }

    pub fn error(&self, problem: String) -> DataError {
        DataError::Invalid {
            path: self.path.into(),
            problem: format!("{}: {problem}", self.context),
        }
    }

    pub fn get(&self, key: &str) -> Result<&'a Value, DataError> {
        self.value
            .get(key)
            .ok_or_else(|| self.error(format!("missing field {key:?}")))
    }

    /// Whether the object has `key` (and it is not null).
    pub fn has(&self, key: &str) -> bool {
        self.value.get(key).is_some_and(|v| !v.is_null())
    }

    /// `key`'s number, or None when the field is absent.
    pub fn opt_f64(&self, key: &str) -> Result<Option<f64>, DataError> {
        self.has(key).then(|| self.f64(key)).transpose()
    }

    pub fn f64(&self, key: &str) -> Result<f64, DataError> {
        number(self.get(key)?)
            .ok_or_else(|| self.error(format!("field {key:?} is not a finite number")))
    }

    pub fn u32(&self, key: &str) -> Result<u32, DataError> {
        self.get(key)?
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| self.error(format!("field {key:?} is not a non-negative integer")))
    }

    pub fn str(&self, key: &str) -> Result<&'a str, DataError> {
        self.get(key)?
            .as_str()
            .ok_or_else(|| self.error(format!("field {key:?} is not a string")))
    }

    pub fn array(&self, key: &str) -> Result<&'a Vec<Value>, DataError> {
        self.get(key)?
            .as_array()
            .ok_or_else(|| self.error(format!("field {key:?} is not an array")))
    }

    /// A 4x4 matrix given as four rows.
    pub fn mat4(&self, key: &str) -> Result<DMat4, DataError> {
        matrix::<4>(self.get(key)?)
            .map(|rows| DMat4::from_cols_array_2d(&rows).transpose())
            .ok_or_else(|| self.error(format!("field {key:?} is not a 4x4 matrix of numbers")))
    }
}

pub fn number(v: &Value) -> Option<f64> {
    v.as_f64().filter(|x| x.is_finite())
}

/// An N x N matrix of numbers given as rows.
pub fn matrix<const N: usize>(v: &Value) -> Option<[[f64; N]; N]> {
    let rows = v.as_array().filter(|r| r.len() == N)?;
    let mut m = [[0.0; N]; N];
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().filter(|r| r.len() == N)?;
        for (j, x) in row.iter().enumerate() {
            m[i][j] = number(x)?;
        }
    }
    Some(m)
}

/// A 4x4 matrix as JSON text, row-major rows (as the layouts store poses).
pub fn matrix_text(m: &DMat4) -> String {
    let rows: Vec<String> = (0..4)
        .map(|r| {
            let row: Vec<String> = (0..4).map(|c| format!("{}", m.col(c)[r])).collect();
            format!("[{}]", row.join(", "))
        })
        .collect();
    format!("[{}]", rows.join(", "))
}
