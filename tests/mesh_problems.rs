//! Every error kind of the loader, each from a small file under
//! `tests/data/bad/` (or made in a tempdir when it cannot be committed).

use std::path::{Path, PathBuf};

use viewdex::mesh::{load, LoadOptions, ProblemKind};

fn bad(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/bad")
        .join(name)
}

fn kind_of(path: &Path, opts: &LoadOptions) -> ProblemKind {
    match load(path, opts) {
        Ok(m) => panic!(
            "{} loaded ({} triangles)",
            path.display(),
            m.mesh.triangles.len()
        ),
        Err(e) => {
            // Every message names its file.
            assert!(
                e.to_string().contains(&*path.to_string_lossy()),
                "message without path: {e}"
            );
            assert_eq!(e.path(), path);
            e.kind()
        }
    }
}

#[test]
fn each_bad_file_gives_its_named_kind() {
    let opts = LoadOptions::default();
    let cases = [
        ("no_triangles.obj", ProblemKind::NoTriangles),
        ("non_finite_vertices.obj", ProblemKind::NonFiniteVertices),
        ("index_out_of_range.obj", ProblemKind::IndexOutOfRange),
        ("index_out_of_range.gltf", ProblemKind::IndexOutOfRange),
        ("degenerate_geometry.obj", ProblemKind::DegenerateGeometry),
        ("zero_byte_file.obj", ProblemKind::ZeroByteFile),
        ("truncated_file.obj", ProblemKind::TruncatedFile),
        ("truncated_file.gltf", ProblemKind::TruncatedFile),
        ("unsupported_format.ply", ProblemKind::UnsupportedFormat),
        ("unsupported_gltf1.gltf", ProblemKind::UnsupportedFormat),
        ("parse_error.obj", ProblemKind::ParseError),
        ("missing_buffer.gltf", ProblemKind::MissingBuffer),
    ];
    for (file, want) in cases {
        let got = kind_of(&bad(file), &opts);
        assert_eq!(got, want, "{file}");
        assert!(got.is_error());
    }
}

#[test]
fn gltf1_message_says_so() {
    let e = load(&bad("unsupported_gltf1.gltf"), &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("unsupported: glTF 1.0"), "{e}");
}

#[test]
fn file_over_the_size_limit() {
    let opts = LoadOptions {
        max_file_bytes: 10,
        ..Default::default()
    };
    assert_eq!(
        kind_of(&bad("parse_error.obj"), &opts),
        ProblemKind::FileTooLarge
    );
}

#[test]
fn unreadable_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("locked.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o000)).unwrap();
    }
    if std::fs::read(&p).is_ok() {
        // Running as root: chmod 000 still reads. A directory named like a
        // model is unreadable as a file for everyone.
        std::fs::remove_file(&p).unwrap();
        std::fs::create_dir(&p).unwrap();
    }
    assert_eq!(
        kind_of(&p, &LoadOptions::default()),
        ProblemKind::UnreadableFile
    );
    let missing = dir.path().join("nope.obj");
    assert_eq!(
        kind_of(&missing, &LoadOptions::default()),
        ProblemKind::UnreadableFile
    );
}

/// A minimal GLB container around `json` and `bin`.
fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

fn triangle_glb() -> Vec<u8> {
    let pos: Vec<u8> = [0f32, 0., 0., 1., 0., 0., 0., 1., 0.]
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    let json = r#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":36}],
      "bufferViews":[{"buffer":0,"byteLength":36}],
      "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}],
      "meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],
      "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}],"scene":0}"#;
    glb(json, &pos)
}

#[test]
fn truncated_and_binary_gltf1_glb() {
    let dir = tempfile::tempdir().unwrap();
    let whole = triangle_glb();
    let ok = dir.path().join("ok.glb");
    std::fs::write(&ok, &whole).unwrap();
    let m = load(&ok, &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 1);

    let cut = dir.path().join("cut.glb");
    std::fs::write(&cut, &whole[..whole.len() - 20]).unwrap();
    assert_eq!(
        kind_of(&cut, &LoadOptions::default()),
        ProblemKind::TruncatedFile
    );

    let header_only = dir.path().join("header.glb");
    std::fs::write(&header_only, &whole[..6]).unwrap();
    assert_eq!(
        kind_of(&header_only, &LoadOptions::default()),
        ProblemKind::TruncatedFile
    );

    let mut v1 = whole.clone();
    v1[4] = 1;
    let v1p = dir.path().join("v1.glb");
    std::fs::write(&v1p, &v1).unwrap();
    assert_eq!(
        kind_of(&v1p, &LoadOptions::default()),
        ProblemKind::UnsupportedFormat
    );
}

#[test]
fn garbage_bytes_never_panic() {
    // Deterministic junk in every supported extension: a named error, no panic.
    let dir = tempfile::tempdir().unwrap();
    let mut rng = viewdex::rng::Rng::new(7);
    let base = triangle_glb();
    for i in 0..60 {
        let mut bytes = base.clone();
        for _ in 0..(1 + i % 8) {
            let at = (rng.next_u64() as usize) % bytes.len();
            bytes[at] = rng.next_u64() as u8;
        }
        let ext = ["glb", "gltf", "obj"][i % 3];
        let p = dir.path().join(format!("junk{i}.{ext}"));
        std::fs::write(&p, &bytes).unwrap();
        if let Err(e) = load(&p, &LoadOptions::default()) {
            assert!(e.kind().is_error());
            assert_ne!(e.kind(), ProblemKind::LoaderPanic, "{e}");
        }
    }
}
