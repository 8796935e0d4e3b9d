//! Validation helpers of every section: the error that names the field, the value and what is
//! allowed, and the line/column text of a TOML parse error.

/// A value outside its allowed range: names the field, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is invalid: {allowed}")]
pub struct InvalidValue {
    pub field: String,
    pub value: String,
    pub allowed: String,
}

/// Checks that `value` is finite and > 0.
pub fn positive(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number > 0"))
    }
}

/// Checks that `value` is finite and >= 0.
pub fn non_negative(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number >= 0"))
    }
}

/// Checks that `value` is finite.
pub fn finite(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number"))
    }
}

/// Builds an [`InvalidValue`].
pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> InvalidValue {
    InvalidValue {
        field: field.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

pub(crate) fn finite_array(field: &str, values: &[f64]) -> Result<(), InvalidValue> {
    for (i, v) in values.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *v)?;
    }
    Ok(())
}

/// A toml error as "line L, column C: message" (toml's own text carries a source excerpt; the
/// message names an unknown or missing key). Used for every TOML file quadsim reads.
pub fn toml_error_text(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().to_string();
    match e.span() {
        Some(span) => {
            let before = text.get(..span.start.min(text.len())).unwrap_or("");
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}
