use std::path::PathBuf;

/// Everything that can go wrong reading a vehicle file. Each variant names the file; parse
/// and validation errors also name the line and the field.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: cannot read vehicle file: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: field `{field}`: {message}")]
    Field {
        path: PathBuf,
        line: usize,
        field: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Vehicle { path: PathBuf, message: String },
}
