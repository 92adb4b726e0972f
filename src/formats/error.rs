//! The one error of the formats layer: where in which file, and what was expected there.

/// Where in a file a problem is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// 1-based line and column (in characters) of a text file.
    Text { line: usize, column: usize },
    /// The XML element path, e.g. `document/chunks/chunk[1]/cameras/camera[3]/transform`,
    /// with the 1-based line and column of the element.
    Xml {
        path: String,
        line: u32,
        column: u32,
    },
    /// A binary record (0-based) and its byte offset.
    Record { record: usize, offset: usize },
    /// The file as a whole.
    File,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Text { line, column } => write!(f, "line {line}, column {column}"),
            Self::Xml { path, line, column } => {
                write!(f, "element {path} (line {line}, column {column})")
            }
            Self::Record { record, offset } => write!(f, "record {record} (byte {offset})"),
            Self::File => Ok(()),
        }
    }
}

/// A refused input file or combination of files.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormatError {
    /// One file is malformed: `file`, where, and what was expected there.
    #[error("{file}: {}{message}", location_prefix(.location))]
    Parse {
        file: String,
        location: Location,
        message: String,
    },
    /// The parts do not combine into one flight unambiguously (duplicate ids, an image
    /// measured but without exposure, no camera, …).
    #[error("{0}")]
    Combine(String),
    /// A profile, option or format name that is not known or not complete.
    #[error("{0}")]
    Usage(String),
}

fn location_prefix(location: &Location) -> String {
    match location {
        Location::File => String::new(),
        other => format!("{other}: "),
    }
}

impl FormatError {
    /// A text-file error at 1-based `line`, `column`.
    pub fn text(file: &str, line: usize, column: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            file: file.to_string(),
            location: Location::Text { line, column },
            message: message.into(),
        }
    }

    /// An error about the file as a whole.
    pub fn file(file: &str, message: impl Into<String>) -> Self {
        Self::Parse {
            file: file.to_string(),
            location: Location::File,
            message: message.into(),
        }
    }

    /// The location of a parse error, for tests and the API's problem details.
    pub fn location(&self) -> Option<&Location> {
        match self {
            Self::Parse { location, .. } => Some(location),
            _ => None,
        }
    }
}
