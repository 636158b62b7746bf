//! Input errors of the numeric core. Every input error names the offending field (a JSON path such as
//! `joints[2].inertia`) so that the transports can hand it to the caller unchanged. The errors of a whole
//! job are [`super::solve::DomainError`].

use thiserror::Error;

/// Bad input: a document that is not what the method can compute on.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{field}: {message}")]
pub struct SpecError {
    /// JSON path of the offending value, e.g. `task.points[3][0]` or `joints[1].limits`.
    pub field: String,
    /// Why it is refused, including the limit where there is one.
    pub message: String,
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The same error seen from an enclosing document: `robot` + `joints[0].mass` → `robot.joints[0].mass`.
    pub fn within(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.field = if self.field.is_empty() {
                prefix.to_string()
            } else if self.field.starts_with('[') {
                format!("{prefix}{}", self.field)
            } else {
                format!("{prefix}.{}", self.field)
            };
        }
        self
    }
}

/// Parse a JSON document into `T`, reporting the path of the first offending value.
pub fn from_json_str<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, SpecError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(path_error)
}

/// Parse an already-decoded JSON value into `T`, reporting the path of the first offending value.
pub fn from_json_value<T: serde::de::DeserializeOwned>(value: serde_json::Value) -> Result<T, SpecError> {
    serde_path_to_error::deserialize(value).map_err(path_error)
}

fn path_error(e: serde_path_to_error::Error<serde_json::Error>) -> SpecError {
    let path = e.path().to_string();
    let message = e.into_inner().to_string();
    let field = if path == "." { String::new() } else { path };
    // A missing field is reported at the object that lacks it; name the field itself
    // (`task` + "missing field `samples`" → `task.samples`).
    match message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next())
    {
        Some(name) => SpecError::new(name, message.clone()).within(&field),
        None => SpecError::new(field, message),
    }
}
