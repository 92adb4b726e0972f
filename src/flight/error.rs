use thiserror::Error;

/// Why a flight document was refused. Every variant names the offending field as an
/// RFC 6901 JSON pointer (`/observations/17/xy_mm`), empty for the document as a whole.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum FlightError {
    /// The body is not JSON, or a field has the wrong type, or a field is unknown.
    #[error("{pointer}: {message}")]
    Malformed { pointer: String, message: String },
    /// The document parses but breaks a rule of `flight-v1.md`.
    #[error("{pointer}: {message}")]
    Invalid { pointer: String, message: String },
}

impl FlightError {
    pub fn invalid(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            pointer: pointer.into(),
            message: message.into(),
        }
    }

    /// The JSON pointer of the offending input.
    pub fn pointer(&self) -> &str {
        match self {
            Self::Malformed { pointer, .. } | Self::Invalid { pointer, .. } => pointer,
        }
    }

    /// The reason, without the pointer.
    pub fn message(&self) -> &str {
        match self {
            Self::Malformed { message, .. } | Self::Invalid { message, .. } => message,
        }
    }
}
