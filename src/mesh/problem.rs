//! Named problem kinds found while loading or discovering models, so that a
//! batch can count, print and serialise them instead of stopping.

use std::fmt;
use std::path::{Path, PathBuf};

/// Whether a problem stops a model from being used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    /// The model loaded; something about it is worth knowing.
    Warning,
    /// The model cannot be used.
    Error,
}

/// Every kind of problem; `kind()` is a stable snake_case name for
/// summaries and JSON.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProblemKind {
    // --- errors ---
    NoTriangles,
    NonFiniteVertices,
    IndexOutOfRange,
    DegenerateGeometry,
    ZeroByteFile,
    TruncatedFile,
    UnreadableFile,
    FileTooLarge,
    UnsupportedFormat,
    ParseError,
    MissingBuffer,
    LoaderPanic,
    /// The model asks for more than a loader limit allows (vertices or
    /// triangles over its node tree, node depth, buffer bytes).
    LimitExceeded,
    MissingModelsFolder,
    MissingModelFile,
    // --- warnings ---
    MissingMtl,
    BrokenMtl,
    MissingTexture,
    UndecodableTexture,
    DegenerateTrianglesDropped,
    UvOutOfRange,
    SkippedPrimitives,
    /// OBJ text in UTF-16 or Latin-1, read after re-encoding.
    LegacyTextEncoding,
}

impl ProblemKind {
    pub const ALL: [ProblemKind; 23] = [
        ProblemKind::NoTriangles,
        ProblemKind::NonFiniteVertices,
        ProblemKind::IndexOutOfRange,
        ProblemKind::DegenerateGeometry,
        ProblemKind::ZeroByteFile,
        ProblemKind::TruncatedFile,
        ProblemKind::UnreadableFile,
        ProblemKind::FileTooLarge,
        ProblemKind::UnsupportedFormat,
        ProblemKind::ParseError,
        ProblemKind::MissingBuffer,
        ProblemKind::LoaderPanic,
        ProblemKind::LimitExceeded,
        ProblemKind::MissingModelsFolder,
        ProblemKind::MissingModelFile,
        ProblemKind::MissingMtl,
        ProblemKind::BrokenMtl,
        ProblemKind::MissingTexture,
        ProblemKind::UndecodableTexture,
        ProblemKind::DegenerateTrianglesDropped,
        ProblemKind::UvOutOfRange,
        ProblemKind::SkippedPrimitives,
        ProblemKind::LegacyTextEncoding,
    ];

    /// Stable snake_case name (also the serde name).
    pub fn kind(self) -> &'static str {
        match self {
            ProblemKind::NoTriangles => "no_triangles",
            ProblemKind::NonFiniteVertices => "non_finite_vertices",
            ProblemKind::IndexOutOfRange => "index_out_of_range",
            ProblemKind::DegenerateGeometry => "degenerate_geometry",
            ProblemKind::ZeroByteFile => "zero_byte_file",
            ProblemKind::TruncatedFile => "truncated_file",
            ProblemKind::UnreadableFile => "unreadable_file",
            ProblemKind::FileTooLarge => "file_too_large",
            ProblemKind::UnsupportedFormat => "unsupported_format",
            ProblemKind::ParseError => "parse_error",
            ProblemKind::MissingBuffer => "missing_buffer",
            ProblemKind::LoaderPanic => "loader_panic",
            ProblemKind::LimitExceeded => "limit_exceeded",
            ProblemKind::MissingModelsFolder => "missing_models_folder",
            ProblemKind::MissingModelFile => "missing_model_file",
            ProblemKind::MissingMtl => "missing_mtl",
            ProblemKind::BrokenMtl => "broken_mtl",
            ProblemKind::MissingTexture => "missing_texture",
            ProblemKind::UndecodableTexture => "undecodable_texture",
            ProblemKind::DegenerateTrianglesDropped => "degenerate_triangles_dropped",
            ProblemKind::UvOutOfRange => "uv_out_of_range",
            ProblemKind::SkippedPrimitives => "skipped_primitives",
            ProblemKind::LegacyTextEncoding => "legacy_text_encoding",
        }
    }

    pub fn severity(self) -> Severity {
        match self {
            ProblemKind::MissingMtl
            | ProblemKind::BrokenMtl
            | ProblemKind::MissingTexture
            | ProblemKind::UndecodableTexture
            | ProblemKind::DegenerateTrianglesDropped
            | ProblemKind::UvOutOfRange
            | ProblemKind::SkippedPrimitives
            | ProblemKind::LegacyTextEncoding => Severity::Warning,
            _ => Severity::Error,
        }
    }

    pub fn is_error(self) -> bool {
        self.severity() == Severity::Error
    }
}

impl fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind())
    }
}

/// One problem about one file.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Problem {
    pub kind: ProblemKind,
    pub severity: Severity,
    /// The file (or model folder) the problem is about.
    #[serde(serialize_with = "serialize_path_lossy")]
    pub path: PathBuf,
    /// Human-readable detail, without the path.
    pub message: String,
}

/// Paths in JSON reports: lossy UTF-8 rather than an error on odd names.
pub fn serialize_path_lossy<S: serde::Serializer>(p: &Path, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&p.to_string_lossy())
}

impl Problem {
    pub fn new(kind: ProblemKind, path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Problem {
            kind,
            severity: kind.severity(),
            path: path.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {}: {}",
            self.path.display(),
            self.kind.kind(),
            self.message
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_names_are_unique_snake_case_and_match_serde() {
        let mut seen = std::collections::HashSet::new();
        for k in ProblemKind::ALL {
            let name = k.kind();
            assert!(seen.insert(name), "duplicate {name}");
            assert!(name.chars().all(|c| c.is_ascii_lowercase() || c == '_'));
            assert_eq!(serde_json::to_value(k).unwrap(), name);
        }
        assert!(ProblemKind::NoTriangles.is_error());
        assert!(!ProblemKind::UvOutOfRange.is_error());
    }
}
