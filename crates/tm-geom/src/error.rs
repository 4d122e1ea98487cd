//! Error types of the geometry crate.
use std::path::PathBuf;

/// Errors while reading or writing a shape file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The file could not be opened, read or written.
    #[error("{path}: {cause}")]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        cause: std::io::Error,
    },
    /// The content is malformed at a known line (1-based) of a text file or header.
    #[error("{path}: line {line}: {reason}")]
    Parse {
        /// File concerned.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The content is malformed, with no line to point at (binary payloads, whole-file checks).
    #[error("{path}: {reason}")]
    Invalid {
        /// File concerned.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The extension names no format we know.
    #[error("{path}: unsupported file extension (expected .ply, .obj, .off, .xyz, .txt, .csv or .npy)")]
    UnknownFormat {
        /// File concerned.
        path: PathBuf,
    },
}

/// Longest reason an error carries; longer ones (a quoted megabyte token) are cut.
pub const MAX_REASON_CHARS: usize = 200;

/// `text` when it has at most `max` characters, else its first `max` and a count of the rest.
pub fn clip(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text.to_string(),
        Some((cut, _)) => format!("{}… ({} more characters)", &text[..cut], text[cut..].chars().count()),
    }
}

/// A token of a file quoted for an error message: at most 40 characters.
pub fn quote(token: &str) -> String {
    match token.char_indices().nth(40) {
        None => format!("{token:?}"),
        Some((cut, _)) => format!("{:?}… ({} characters)", &token[..cut], token.chars().count()),
    }
}

impl IoError {
    pub(crate) fn parse(path: &std::path::Path, line: usize, reason: impl Into<String>) -> Self {
        IoError::Parse { path: path.to_path_buf(), line, reason: clip(&reason.into(), MAX_REASON_CHARS) }
    }
    pub(crate) fn invalid(path: &std::path::Path, reason: impl Into<String>) -> Self {
        IoError::Invalid { path: path.to_path_buf(), reason: clip(&reason.into(), MAX_REASON_CHARS) }
    }
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        IoError::Io { path: path.to_path_buf(), cause: source }
    }
}

/// Errors of geometry kernels given unusable input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeomError {
    /// The cloud has no points, or fewer than an operation needs.
    #[error("need at least {needed} points, got {got}")]
    TooFewPoints {
        /// Points required.
        needed: usize,
        /// Points given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first offending point.
        index: usize,
    },
    /// All points coincide (zero extent), so no scale can be defined.
    #[error("all points coincide: the shape has zero extent")]
    Degenerate,
    /// The points have no extent along the up axis (a flat or planar shape lying in it).
    #[error("the shape is flat along the up axis ({axis}): it has no height to scale to a body's; give --up with the axis the shape stands along")]
    Flat {
        /// The up axis, `x`, `y` or `z`.
        axis: char,
    },
    /// The points do not span a surface: all on a line or in a plane, or only a handful of
    /// distinct positions.
    #[error("the points {what}: not a surface that can be registered")]
    NotASurface {
        /// What they do ("lie on a line", "lie in a plane", "take only 2 distinct positions").
        what: String,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {vertex}, but there are only {n_vertices} vertices")]
    FaceOutOfRange {
        /// Face index.
        face: usize,
        /// Offending vertex index.
        vertex: usize,
        /// Vertex count.
        n_vertices: usize,
    },
    /// Some argument is out of its valid range.
    #[error("{0}")]
    InvalidArgument(String),
}
