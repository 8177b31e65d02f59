//! Side files: the MTL libraries, textures and glTF buffers and images a
//! model file names, and the model file itself.
//!
//! A model file is untrusted input, and so are the names in it. A name may
//! only reach a file inside the model's *folder tree* (see [`model_tree`])
//! or the collection root ([`super::LoadOptions::root`]): otherwise a model
//! could make viewdex read `/etc/passwd` or `/dev/zero`, and its bytes would
//! end up in an index or a report. Names are checked twice: lexically
//! (after percent-decoding, done by the caller for URIs), which refuses
//! absolute paths, Windows drive and UNC paths and `..` escaping the tree;
//! and after canonicalisation, which refuses symbolic links that lead out.
//!
//! Every file is read by [`read_regular`]: only regular files (a FIFO would
//! block forever, a device never ends), checked before opening and again on
//! the opened handle, and never more bytes than the limit, counted while
//! reading rather than trusted from the file's metadata.

use std::io::{self, Read};
use std::path::{Component, Path, PathBuf};

/// The folder tree whose files a model at `model` may name: its directory,
/// or for ShapeNet v2 (`<synset>/<id>/models/model_normalized.obj`, whose
/// MTL names `../images/texture0.jpg`) the parent of a directory called
/// `models`.
pub fn model_tree(model: &Path) -> PathBuf {
    // `m.obj` has the parent "", which every path starts with: use ".".
    let parent = model
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let dir = lexical(parent);
    match (dir.file_name(), dir.parent()) {
        // Never widen to the file-system root (`/models/m.obj`).
        (Some(name), Some(up)) if name == "models" && up.parent().is_some() => up.to_path_buf(),
        _ => dir,
    }
}

/// `path` made absolute (against the working directory) and with `.` and
/// `..` resolved by name only, as a string would be: nothing is read from
/// the file system, symbolic links included.
fn lexical(path: &Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// A side file that passed the checks.
#[derive(Clone, Debug)]
pub(crate) struct SidePath {
    /// `base` joined with the name as written: what reports show.
    pub shown: PathBuf,
    /// The canonical path, the one to open.
    pub open: PathBuf,
}

/// Why a side file is not used.
#[derive(Debug)]
pub(crate) enum SideError {
    /// Nothing of that name (inside the allowed trees or, for a name that
    /// points outside, anywhere).
    NotFound(PathBuf),
    /// A file exists but may not be read; `reason` says why.
    Refused { shown: PathBuf, reason: String },
    /// It passed the checks and reading it failed (or it is too large).
    Io { shown: PathBuf, error: io::Error },
}

impl SideError {
    /// The path as reports show it.
    pub fn shown(&self) -> &Path {
        match self {
            SideError::NotFound(p) => p,
            SideError::Refused { shown, .. } | SideError::Io { shown, .. } => shown,
        }
    }

    /// A short description without the path: `not found`, `refused: …`.
    pub fn describe(&self) -> String {
        match self {
            SideError::NotFound(_) => "not found".into(),
            SideError::Refused { reason, .. } => format!("refused: {reason}"),
            SideError::Io { error, .. } => error.to_string(),
        }
    }
}

/// Trees (lexical, canonical) a model's side files must lie in.
#[derive(Clone, Debug)]
pub(crate) struct SideFiles {
    trees: Vec<(PathBuf, Option<PathBuf>)>,
}

impl SideFiles {
    /// For the model file at `model`, with the collection `root` if known.
    pub fn new(model: &Path, root: Option<&Path>) -> Self {
        let mut trees = vec![model_tree(model)];
        trees.extend(root.map(lexical));
        let trees = trees
            .into_iter()
            .filter(|t| !t.as_os_str().is_empty())
            .map(|t| {
                let canon = std::fs::canonicalize(&t).ok();
                (t, canon)
            })
            .collect();
        SideFiles { trees }
    }

    fn inside_lexically(&self, p: &Path) -> bool {
        self.trees.iter().any(|(t, _)| p.starts_with(t))
    }

    fn inside_canonically(&self, p: &Path) -> bool {
        self.trees
            .iter()
            .any(|(_, c)| c.as_ref().is_some_and(|c| p.starts_with(c)))
    }

    /// Checks the file `name` (relative to the directory `base`) names:
    /// inside the trees by name and after following links, and a regular
    /// file. Nothing is opened.
    pub fn check(&self, base: &Path, name: &str) -> Result<SidePath, SideError> {
        let shown = base.join(name);
        if let Some(reason) = unsafe_name(name) {
            return Err(refused_if_exists(shown, reason));
        }
        let full = lexical(&shown);
        if !self.inside_lexically(&full) {
            return Err(refused_if_exists(
                shown,
                "outside the model's folder".into(),
            ));
        }
        if std::fs::symlink_metadata(&full).is_err() {
            return Err(SideError::NotFound(shown));
        }
        let open = match std::fs::canonicalize(&full) {
            Ok(c) => c,
            Err(_) => return Err(SideError::NotFound(shown)),
        };
        if !self.inside_canonically(&open) {
            return Err(SideError::Refused {
                shown,
                reason: "outside the model's folder (through a symbolic link)".into(),
            });
        }
        match std::fs::metadata(&open) {
            Ok(m) if m.is_file() => Ok(SidePath { shown, open }),
            Ok(m) => Err(SideError::Refused {
                shown,
                reason: format!("not a regular file ({})", file_kind(&m)),
            }),
            Err(_) => Err(SideError::NotFound(shown)),
        }
    }
}

/// A refusal for a name that points outside, reported as "not found" when
/// nothing is there (a texture path from the authoring machine, say).
fn refused_if_exists(shown: PathBuf, reason: String) -> SideError {
    if std::fs::symlink_metadata(&shown).is_ok() {
        SideError::Refused { shown, reason }
    } else {
        SideError::NotFound(shown)
    }
}

/// Why `name` can never name a side file, whatever the trees: absolute,
/// a Windows drive or UNC path, or with a NUL byte.
fn unsafe_name(name: &str) -> Option<String> {
    let b = name.as_bytes();
    if name.contains('\0') {
        return Some("the name holds a NUL byte".into());
    }
    if b.starts_with(b"\\\\") || b.starts_with(b"//") {
        return Some("a network (UNC) path".into());
    }
    if b.first().is_some_and(|&c| c == b'/' || c == b'\\') || Path::new(name).is_absolute() {
        return Some("an absolute path".into());
    }
    if b.len() >= 2 && b[0].is_ascii_alphabetic() && b[1] == b':' {
        return Some("a Windows drive path".into());
    }
    None
}

/// What kind of file `m` is, for messages.
fn file_kind(m: &std::fs::Metadata) -> &'static str {
    let t = m.file_type();
    if t.is_dir() {
        return "a directory";
    }
    if t.is_symlink() {
        return "a symbolic link";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
    }
    "not a regular file"
}

/// Why [`read_regular`] gave up.
#[derive(Debug)]
pub(crate) enum ReadError {
    Io(io::Error),
    /// A FIFO, device, socket or directory (named).
    NotRegular(&'static str),
    /// More than the limit: `bytes` is the size known or at least limit + 1.
    TooLarge {
        bytes: u64,
        limit: u64,
    },
}

impl ReadError {
    pub(crate) fn into_side(self, shown: PathBuf) -> SideError {
        match self {
            ReadError::NotRegular(kind) => SideError::Refused {
                shown,
                reason: format!("not a regular file ({kind})"),
            },
            ReadError::Io(error) => SideError::Io { shown, error },
            ReadError::TooLarge { bytes, limit } => SideError::Io {
                shown,
                error: io::Error::other(format!("{bytes} bytes is over the {limit}-byte limit")),
            },
        }
    }
}

/// Reads the regular file at `path`, at most `max_bytes` of it. The file
/// type is checked before opening (opening a FIFO blocks until a writer
/// comes) and again on the opened handle (the path may have changed in
/// between); the file is opened non-blocking, and with `no_follow` refuses
/// a symbolic link as the last component. The size is counted while
/// reading: a device reports length 0 and a file may grow.
pub(crate) fn read_regular(
    path: &Path,
    max_bytes: u64,
    no_follow: bool,
) -> Result<Vec<u8>, ReadError> {
    let meta = std::fs::metadata(path).map_err(ReadError::Io)?;
    if !meta.is_file() {
        return Err(ReadError::NotRegular(file_kind(&meta)));
    }
    if meta.len() > max_bytes {
        return Err(ReadError::TooLarge {
            bytes: meta.len(),
            limit: max_bytes,
        });
    }
    let mut o = std::fs::OpenOptions::new();
    o.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        let follow = if no_follow { libc::O_NOFOLLOW } else { 0 };
        o.custom_flags(libc::O_NONBLOCK | follow);
    }
    #[cfg(not(unix))]
    let _ = no_follow;
    let file = o.open(path).map_err(ReadError::Io)?;
    let meta = file.metadata().map_err(ReadError::Io)?;
    if !meta.is_file() {
        return Err(ReadError::NotRegular(file_kind(&meta)));
    }
    let cap = meta.len().min(max_bytes) as usize;
    let mut out = Vec::with_capacity(cap);
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(ReadError::Io)?;
    if out.len() as u64 > max_bytes {
        return Err(ReadError::TooLarge {
            bytes: meta.len().max(out.len() as u64),
            limit: max_bytes,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapenet_v2_tree_is_the_model_folder_above_models() {
        let t = model_tree(Path::new("/c/02958343/abc/models/model_normalized.obj"));
        assert_eq!(t, Path::new("/c/02958343/abc"));
        let t = model_tree(Path::new("/c/chairs/a.obj"));
        assert_eq!(t, Path::new("/c/chairs"));
    }

    #[test]
    fn lexical_checks_refuse_escapes_without_touching_files() {
        assert!(unsafe_name("/etc/passwd").is_some());
        assert!(unsafe_name("\\\\server\\share\\t.png").is_some());
        assert!(unsafe_name("C:\\Users\\t.png").is_some());
        assert!(unsafe_name("c:t.png").is_some());
        assert!(unsafe_name("images/t.png").is_none());
        assert_eq!(lexical(Path::new("/a/b/../../../c/./d")), Path::new("/c/d"));
        let s = SideFiles {
            trees: vec![(PathBuf::from("/m/x"), None)],
        };
        assert!(s.inside_lexically(&lexical(Path::new("/m/x/models/../images/t.png"))));
        assert!(!s.inside_lexically(&lexical(Path::new("/m/x/../y/t.png"))));
        assert!(!s.inside_lexically(&lexical(Path::new("/m/xy/t.png"))));
    }
}
