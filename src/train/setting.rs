//! How a config value reads from JSON and writes back to it: numbers,
//! switches, lists and choices held by name. `config.rs` declares which key
//! holds which.
use serde_json::Value;
use thiserror::Error;

/// Why a JSON value does not fit a key (the caller names the key and file).
#[derive(Debug, Error, PartialEq)]
#[error("{0}")]
pub struct BadValue(pub String);

/// A config value: read from JSON (a file's value, or `--set`'s parsed as
/// JSON, else as a bare string) and written back to the same JSON.
pub trait Setting: Sized {
    fn from_json(v: &Value) -> Result<Self, BadValue>;
    fn to_json(&self) -> Value;
}

fn uint(v: &Value) -> Result<u64, BadValue> {
    v.as_u64()
        .ok_or_else(|| BadValue(format!("expected a non-negative integer, got {v}")))
}

impl Setting for u64 {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        uint(v)
    }
    fn to_json(&self) -> Value {
        (*self).into()
    }
}

impl Setting for u32 {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        u32::try_from(uint(v)?).map_err(|_| BadValue(format!("{v} is too large")))
    }
    fn to_json(&self) -> Value {
        (*self).into()
    }
}

impl Setting for usize {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        usize::try_from(uint(v)?).map_err(|_| BadValue(format!("{v} is too large")))
    }
    fn to_json(&self) -> Value {
        (*self).into()
    }
}

impl Setting for f64 {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(BadValue(format!("expected a number, got {v}"))),
        }
    }
    fn to_json(&self) -> Value {
        (*self).into()
    }
}

/// true / false, or the strings on / off / true / false.
impl Setting for bool {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        match v {
            Value::Bool(b) => Ok(*b),
            Value::String(s) if s == "on" || s == "true" => Ok(true),
            Value::String(s) if s == "off" || s == "false" => Ok(false),
            _ => Err(BadValue(format!("expected true or false, got {v}"))),
        }
    }
    fn to_json(&self) -> Value {
        (*self).into()
    }
}

/// A [start, end] pair (learning-rate schedules).
impl Setting for [f64; 2] {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        match v.as_array().map(|a| a.as_slice()) {
            Some([a, b]) => Ok([f64::from_json(a)?, f64::from_json(b)?]),
            _ => Err(BadValue(format!("expected [start, end], got {v}"))),
        }
    }
    fn to_json(&self) -> Value {
        self.to_vec().into()
    }
}

impl Setting for Vec<u32> {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        v.as_array()
            .ok_or_else(|| BadValue(format!("expected a list of integers, got {v}")))?
            .iter()
            .map(u32::from_json)
            .collect()
    }
    fn to_json(&self) -> Value {
        self.clone().into()
    }
}

/// A choice held by name.
pub trait Named: Copy + PartialEq + 'static {
    const NAMES: &'static [(&'static str, Self)];

    fn name(self) -> &'static str {
        Self::NAMES.iter().find(|(_, x)| *x == self).unwrap().0
    }
}

impl<T: Named> Setting for T {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        let names: Vec<_> = T::NAMES.iter().map(|(n, _)| *n).collect();
        v.as_str()
            .and_then(|s| T::NAMES.iter().find(|(n, _)| *n == s))
            .map(|(_, x)| *x)
            .ok_or_else(|| {
                let (last, rest) = names.split_last().unwrap();
                BadValue(format!("expected {} or {last}, got {v}", rest.join(", ")))
            })
    }
    fn to_json(&self) -> Value {
        self.name().into()
    }
}
