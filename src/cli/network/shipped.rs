//! The shipped networks built into the binary (`include_bytes!` of
//! `fixtures/models`), so that an installed `viewdex` answers away from the
//! repository with nothing beside it.
//!
//! Everything downstream opens a network by path (`PoseNet::load`,
//! `Reranker::load`, `build-index`, `serve`'s reload) and finds its model card
//! beside it, so the copies are unpacked once into a private cache folder and
//! used from there, rather than loaded from memory. They are the files' bytes,
//! so their checksums are the files' and indexes built with either pair with
//! the other.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

macro_rules! shipped {
    ($name:literal) => {
        (
            $name,
            include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/fixtures/models/",
                $name
            )) as &[u8],
        )
    };
}

/// The networks and their cards, by file name.
pub const FILES: [(&str, &[u8]); 4] = [
    shipped!("pose.onnx"),
    shipped!("pose.json"),
    shipped!("depth.onnx"),
    shipped!("depth.json"),
];

/// The folder the copies were unpacked to (once per process).
pub fn dir() -> Result<&'static Path, String> {
    static DIR: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    DIR.get_or_init(unpack)
        .as_ref()
        .map(PathBuf::as_path)
        .map_err(Clone::clone)
}

/// Names the unpacked folder after the bytes, so that a binary with other
/// networks never uses (or overwrites) another one's copies.
fn folder_name() -> String {
    let mut h = crc32fast::Hasher::new();
    for (name, bytes) in FILES {
        h.update(name.as_bytes());
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    }
    format!("models-{:08x}", h.finalize())
}

/// Where the cache may be: `$XDG_CACHE_HOME/viewdex`, `~/.cache/viewdex`,
/// then a folder of this user's in the temporary directory.
fn roots() -> Vec<PathBuf> {
    let mut roots = Vec::new();
    let absolute = |v: std::ffi::OsString| Some(PathBuf::from(v)).filter(|p| p.is_absolute());
    if let Some(p) = std::env::var_os("XDG_CACHE_HOME").and_then(absolute) {
        roots.push(p.join("viewdex"));
    }
    if let Some(p) = std::env::var_os("HOME").and_then(absolute) {
        roots.push(p.join(".cache").join("viewdex"));
    }
    #[cfg(unix)]
    let user = format!("viewdex-{}", unsafe { libc::geteuid() });
    #[cfg(not(unix))]
    let user = "viewdex".to_string();
    roots.push(std::env::temp_dir().join(user));
    roots
}

fn unpack() -> Result<PathBuf, String> {
    let mut tried = Vec::new();
    for root in roots() {
        let dir = root.join(folder_name());
        match unpack_into(&root, &dir) {
            Ok(()) => return Ok(dir),
            Err(e) => tried.push(format!("{}: {e}", dir.display())),
        }
    }
    Err(format!(
        "cannot unpack the networks built into viewdex ({})",
        tried.join("; ")
    ))
}

/// Writes each file into `dir` (under `root`) unless it already holds
/// exactly those bytes: written beside it and renamed, so that processes
/// unpacking at once never see half a file.
fn unpack_into(root: &Path, dir: &Path) -> std::io::Result<()> {
    let mut b = std::fs::DirBuilder::new();
    b.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut b, 0o700);
    b.create(dir)?;
    private(root)?;
    private(dir)?;
    for (name, bytes) in FILES {
        let path = dir.join(name);
        if std::fs::read(&path).is_ok_and(|have| have == bytes) {
            continue;
        }
        let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .inspect_err(|_| {
                let _ = std::fs::remove_file(&tmp);
            })?;
    }
    Ok(())
}

/// Refuses a folder that another user owns or may write in: they could swap
/// the networks between the check of their bytes and their loading.
fn private(dir: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(dir)?;
        let me = unsafe { libc::geteuid() };
        if !m.is_dir() || m.uid() != me || m.mode() & 0o022 != 0 {
            return Err(std::io::Error::other(format!(
                "{} is not a folder of this user's that only it may write in",
                dir.display()
            )));
        }
    }
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unpacking_writes_them_once_and_repairs_a_changed_one() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("viewdex");
        let dir = root.join(folder_name());
        unpack_into(&root, &dir).unwrap();
        for (name, bytes) in FILES {
            assert!(std::fs::read(dir.join(name)).unwrap() == bytes, "{name}");
        }
        std::fs::write(dir.join("depth.onnx"), b"not a network").unwrap();
        unpack_into(&root, &dir).unwrap();
        assert!(std::fs::read(dir.join("depth.onnx")).unwrap() == FILES[2].1);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(
            names.len(),
            FILES.len(),
            "no temporary files left: {names:?}"
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_folder_others_may_write_in_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("viewdex");
        let dir = root.join(folder_name());
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = unpack_into(&root, &dir).unwrap_err();
        assert!(e.to_string().contains("only it may write"), "{e}");
        assert!(!dir.join("pose.onnx").exists());
    }
}
