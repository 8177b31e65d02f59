//! Hostile model files (issue 17): side files that point outside the
//! model's folder (absolute, `../`, percent-encoded, symbolic links),
//! non-regular files (FIFOs, `/dev/zero`) as model or side files, and
//! allocation bombs (a shared-child node tree, a sparse accessor of 3·10⁹
//! items, image headers of 60000² and 65535² pixels). Each must come back
//! as a named problem, quickly: every load runs under a watchdog, so a load
//! that would block on a FIFO fails instead of hanging the test binary.
//!
//! The hostile files are written into a temporary directory at run time.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use base64::Engine as _;
use viewdex::mesh::{load, load_bytes, LoadOptions, LoadedModel, MeshError, ProblemKind, Severity};

/// Runs `f` on a thread and fails the test if it takes over 20 s (the old
/// loader blocked forever reading a FIFO).
fn within<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(20))
        .expect("the load did not finish within 20 s (blocked on a FIFO or device?)")
}

fn load_w(path: &Path, opts: &LoadOptions) -> Result<LoadedModel, MeshError> {
    let (path, opts) = (path.to_path_buf(), opts.clone());
    within(move || load(&path, &opts))
}

fn textured() -> LoadOptions {
    LoadOptions {
        load_textures: true,
        ..Default::default()
    }
}

fn b64(b: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(b)
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|f| f.to_le_bytes()).collect()
}

/// One triangle's positions (36 bytes).
fn tri_bin() -> Vec<u8> {
    f32s(&[0., 0., 0., 1., 0., 0., 0., 1., 0.])
}

fn data_uri(b: &[u8]) -> String {
    format!("data:application/octet-stream;base64,{}", b64(b))
}

/// A one-triangle glTF whose buffer is `buffer_uri` (36 bytes) and whose
/// material's base colour texture is the image `image` (a JSON object).
fn tri_gltf(buffer_uri: &str, image: &str) -> String {
    format!(
        r#"{{
  "asset": {{"version": "2.0"}},
  "buffers": [{{"uri": "{buffer_uri}", "byteLength": 36}}],
  "bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 36}}],
  "accessors": [{{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}}],
  "images": [{image}],
  "textures": [{{"source": 0}}],
  "materials": [{{"pbrMetallicRoughness": {{"baseColorTexture": {{"index": 0}}}}}}],
  "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "material": 0}}]}}],
  "nodes": [{{"mesh": 0}}],
  "scenes": [{{"nodes": [0]}}],
  "scene": 0
}}"#
    )
}

fn image_uri(uri: &str) -> String {
    format!(r#"{{"uri": "{uri}"}}"#)
}

fn png_rgb(w: u32, h: u32, rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().unwrap();
    wr.write_image_data(rgb).unwrap();
    wr.finish().unwrap();
    out
}

/// A PNG whose header claims `w` × `h` RGB pixels, with almost no data:
/// 100 bytes that asked the old decoder for a `w·h·3`-byte buffer.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut c = kind.to_vec();
        c.extend_from_slice(data);
        out.extend_from_slice(&c);
        out.extend_from_slice(&crc32fast::hash(&c).to_be_bytes());
    }
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    // An empty zlib stream.
    chunk(
        &mut out,
        b"IDAT",
        &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    );
    chunk(&mut out, b"IEND", &[]);
    out
}

/// The committed test JPEG with its frame header patched to 65535 × 65535.
fn jpeg_65535() -> Vec<u8> {
    let mut d =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/crop-000005.jpg"))
            .unwrap();
    let sof = d
        .windows(2)
        .position(|w| w[0] == 0xFF && (0xC0..=0xC2).contains(&w[1]))
        .expect("a SOF marker");
    // FF Cx, length (2), precision (1), height (2), width (2).
    d[sof + 5..sof + 9].copy_from_slice(&[0xFF, 0xFF, 0xFF, 0xFF]);
    d
}

fn write(path: &Path, bytes: impl AsRef<[u8]>) -> PathBuf {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).unwrap();
    }
    std::fs::write(path, bytes).unwrap();
    path.to_path_buf()
}

fn mkfifo(path: &Path) {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo");
}

/// A collection of one model folder `<tmp>/model/` and, beside it, an
/// `outside/` folder with a valid triangle buffer, MTL and texture that the
/// model must not be able to read.
struct Setup {
    _tmp: tempfile::TempDir,
    model: PathBuf,
    outside: PathBuf,
}

fn setup() -> Setup {
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("model");
    let outside = tmp.path().join("outside");
    std::fs::create_dir_all(&model).unwrap();
    write(&outside.join("secret.bin"), tri_bin());
    write(&outside.join("evil.mtl"), "newmtl evil\nKd 1 0 0\n");
    write(&outside.join("secret.png"), png_rgb(1, 1, &[1, 2, 3]));
    Setup {
        _tmp: tmp,
        model,
        outside,
    }
}

fn kinds(m: &LoadedModel) -> Vec<ProblemKind> {
    m.warnings.iter().map(|p| p.kind).collect()
}

/// The load fails with a missing (refused) buffer naming the URI and why.
fn assert_buffer_refused(r: Result<LoadedModel, MeshError>, uri: &str, why: &str) {
    let e = match r {
        Ok(m) => panic!("loaded a model whose buffer is {uri}: {:?}", m.raw_bounds),
        Err(e) => e,
    };
    assert_eq!(e.kind(), ProblemKind::MissingBuffer, "{e}");
    let msg = e.to_string();
    assert!(msg.contains(uri), "{msg}");
    assert!(msg.contains(why), "{msg}");
}

#[test]
fn gltf_buffer_with_an_absolute_uri_is_refused() {
    let s = setup();
    let secret = s.outside.join("secret.bin");
    let uri = secret.to_str().unwrap();
    let p = write(&s.model.join("a.gltf"), tri_gltf(uri, &image_uri("t.png")));
    assert_buffer_refused(load_w(&p, &Default::default()), uri, "refused");
    // The issue's example.
    if Path::new("/etc/passwd").exists() {
        let p = write(
            &s.model.join("b.gltf"),
            tri_gltf("/etc/passwd", &image_uri("t.png")),
        );
        assert_buffer_refused(load_w(&p, &Default::default()), "/etc/passwd", "refused");
    }
    // A file: URI is not followed either.
    let file_uri = format!("file://{uri}");
    let p = write(
        &s.model.join("c.gltf"),
        tri_gltf(&file_uri, &image_uri("t.png")),
    );
    assert_buffer_refused(load_w(&p, &Default::default()), &file_uri, "refused");
}

#[test]
fn gltf_buffer_escaping_with_dot_dot_is_refused() {
    let s = setup();
    let p = write(
        &s.model.join("a.gltf"),
        tri_gltf("../outside/secret.bin", &image_uri("t.png")),
    );
    assert_buffer_refused(
        load_w(&p, &Default::default()),
        "../outside/secret.bin",
        "outside the model's folder",
    );
    // Deep escapes to a system file.
    let p = write(
        &s.model.join("b.gltf"),
        tri_gltf("../../../../../../../../etc/passwd", &image_uri("t.png")),
    );
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::MissingBuffer, "{e}");
}

#[test]
fn gltf_buffer_escaping_percent_encoded_is_refused() {
    let s = setup();
    for uri in ["..%2Foutside%2Fsecret.bin", "%2E%2E/outside/secret.bin"] {
        let p = write(&s.model.join("a.gltf"), tri_gltf(uri, &image_uri("t.png")));
        assert_buffer_refused(load_w(&p, &Default::default()), uri, "refused");
    }
}

#[test]
fn gltf_image_outside_the_model_folder_is_a_refused_texture() {
    let s = setup();
    let buf = data_uri(&tri_bin());
    let abs = s.outside.join("secret.png");
    for img in [
        "../outside/secret.png".to_string(),
        "..%2Foutside%2Fsecret.png".to_string(),
        abs.to_str().unwrap().to_string(),
    ] {
        let p = write(&s.model.join("a.gltf"), tri_gltf(&buf, &image_uri(&img)));
        let m = load_w(&p, &textured()).unwrap();
        assert!(m.textures_found.is_empty(), "{img}: {:?}", m.textures_found);
        assert_eq!(m.textures_missing.len(), 1, "{img}");
        assert_eq!(kinds(&m), [ProblemKind::MissingTexture], "{img}");
        assert!(
            m.warnings[0].message.contains("refused: "),
            "{}",
            m.warnings[0].message
        );
        assert!(m.mesh.materials.iter().all(|x| x.texture.is_none()));
    }
}

#[test]
fn obj_mtllib_outside_the_model_folder_is_refused() {
    let s = setup();
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl evil\nf 1 2 3\n";
    let abs = s.outside.join("evil.mtl");
    for lib in ["../outside/evil.mtl", abs.to_str().unwrap()] {
        let p = write(&s.model.join("a.obj"), format!("mtllib {lib}\n{tri}"));
        let m = load_w(&p, &Default::default()).unwrap();
        assert_eq!(kinds(&m), [ProblemKind::MissingMtl], "{lib}");
        assert!(
            m.warnings[0].message.contains("refused"),
            "{}",
            m.warnings[0].message
        );
        assert!(
            m.mesh.materials.iter().all(|x| x.name != "evil"),
            "{lib}: the outside MTL was read"
        );
    }
}

#[test]
fn obj_map_kd_outside_the_model_folder_is_refused() {
    let s = setup();
    let abs = s.outside.join("secret.png");
    write(
        &s.model.join("a.mtl"),
        format!(
            "newmtl up\nmap_Kd ../outside/secret.png\nnewmtl abs\nmap_Kd {}\n",
            abs.display()
        ),
    );
    let p = write(
        &s.model.join("a.obj"),
        "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl up\nf 1 2 3\nusemtl abs\nf 1 2 4\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.textures_found.is_empty(), "{:?}", m.textures_found);
    assert_eq!(m.textures_missing.len(), 2);
    assert_eq!(
        kinds(&m),
        [ProblemKind::MissingTexture, ProblemKind::MissingTexture]
    );
    for w in &m.warnings {
        assert!(w.message.contains("refused"), "{}", w.message);
    }
    assert!(m.mesh.materials.iter().all(|x| x.texture.is_none()));
}

#[test]
fn symbolic_links_out_of_the_model_folder_are_refused() {
    let s = setup();
    let link = |name: &str, to: &Path| std::os::unix::fs::symlink(to, s.model.join(name)).unwrap();
    link("buf.bin", &s.outside.join("secret.bin"));
    link("tex.png", &s.outside.join("secret.png"));
    link("lib.mtl", &s.outside.join("evil.mtl"));
    link("zero.bin", Path::new("/dev/zero"));
    // A buffer through a link.
    let p = write(
        &s.model.join("a.gltf"),
        tri_gltf("buf.bin", &image_uri("t.png")),
    );
    assert_buffer_refused(load_w(&p, &Default::default()), "buf.bin", "symbolic link");
    let p = write(
        &s.model.join("z.gltf"),
        tri_gltf("zero.bin", &image_uri("t.png")),
    );
    assert_buffer_refused(load_w(&p, &Default::default()), "zero.bin", "refused");
    // A texture and an MTL through links.
    let buf = data_uri(&tri_bin());
    let p = write(
        &s.model.join("b.gltf"),
        tri_gltf(&buf, &image_uri("tex.png")),
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.textures_found.is_empty());
    assert!(
        m.warnings[0].message.contains("symbolic link"),
        "{:?}",
        m.warnings
    );
    write(&s.model.join("c.mtl"), "newmtl a\nmap_Kd tex.png\n");
    let p = write(
        &s.model.join("c.obj"),
        "mtllib lib.mtl\nmtllib c.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert_eq!(
        kinds(&m),
        [ProblemKind::MissingMtl, ProblemKind::MissingTexture]
    );
    assert!(m.mesh.materials.iter().all(|x| x.name != "evil"));
    assert!(m.textures_found.is_empty());
    // A link that stays inside is fine.
    write(&s.model.join("real.png"), png_rgb(1, 1, &[4, 5, 6]));
    link("inside.png", &s.model.join("real.png"));
    let p = write(
        &s.model.join("d.gltf"),
        tri_gltf(&buf, &image_uri("inside.png")),
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(m.textures_found, vec![s.model.join("inside.png")]);
}

#[test]
fn dev_zero_as_a_buffer_uri_is_refused_without_reading() {
    let s = setup();
    for uri in ["/dev/zero", "../../../../../../../../../dev/zero"] {
        let p = write(&s.model.join("a.gltf"), tri_gltf(uri, &image_uri("t.png")));
        let e = load_w(&p, &Default::default()).unwrap_err();
        assert_eq!(e.kind(), ProblemKind::MissingBuffer, "{e}");
        assert!(e.to_string().contains("refused"), "{e}");
    }
}

#[test]
fn a_fifo_as_a_side_file_is_refused_not_read() {
    let s = setup();
    mkfifo(&s.model.join("pipe.bin"));
    mkfifo(&s.model.join("pipe.png"));
    mkfifo(&s.model.join("pipe.mtl"));
    let p = write(
        &s.model.join("a.gltf"),
        tri_gltf("pipe.bin", &image_uri("t.png")),
    );
    assert_buffer_refused(load_w(&p, &Default::default()), "pipe.bin", "FIFO");
    let buf = data_uri(&tri_bin());
    let p = write(
        &s.model.join("b.gltf"),
        tri_gltf(&buf, &image_uri("pipe.png")),
    );
    let m = load_w(&p, &textured()).unwrap();
    assert_eq!(kinds(&m), [ProblemKind::MissingTexture]);
    assert!(m.warnings[0].message.contains("FIFO"), "{:?}", m.warnings);
    write(&s.model.join("c.mtl"), "newmtl a\nmap_Kd pipe.png\n");
    let p = write(
        &s.model.join("c.obj"),
        "mtllib pipe.mtl\nmtllib c.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert_eq!(
        kinds(&m),
        [ProblemKind::MissingMtl, ProblemKind::MissingTexture]
    );
    assert!(
        m.warnings.iter().all(|w| w.message.contains("FIFO")),
        "{:?}",
        m.warnings
    );
}

#[test]
fn a_fifo_as_the_model_file_is_an_unreadable_file() {
    let s = setup();
    for name in ["m.obj", "m.gltf"] {
        let p = s.model.join(name);
        mkfifo(&p);
        let e = load_w(&p, &Default::default()).unwrap_err();
        assert_eq!(e.kind(), ProblemKind::UnreadableFile, "{e}");
        assert!(e.to_string().contains("FIFO"), "{e}");
    }
}

/// A glTF whose only mesh has `verts` vertices (a sparse accessor of
/// zeros but one), instanced by a node tree `levels` deep in which every
/// node's children are the node below, `fan` times over: `fan^levels`
/// instances from a few hundred bytes of JSON.
fn shared_child_bomb(verts: u64, fan: usize, levels: usize) -> String {
    // Sparse index 0 (u32) and its value (vec3).
    let mut bin = 0u32.to_le_bytes().to_vec();
    bin.extend(f32s(&[1., 0., 0.]));
    let mut nodes = vec![r#"{"mesh": 0}"#.to_string()];
    for level in 1..=levels {
        let kids = vec![(level - 1).to_string(); fan].join(",");
        nodes.push(format!(r#"{{"children": [{kids}]}}"#));
    }
    format!(
        r#"{{
  "asset": {{"version": "2.0"}},
  "buffers": [{{"uri": "{}", "byteLength": 16}}],
  "bufferViews": [
    {{"buffer": 0, "byteOffset": 0, "byteLength": 4}},
    {{"buffer": 0, "byteOffset": 4, "byteLength": 12}}
  ],
  "accessors": [{{"componentType": 5126, "count": {verts}, "type": "VEC3",
    "sparse": {{"count": 1, "indices": {{"bufferView": 0, "componentType": 5125}}, "values": {{"bufferView": 1}}}}}}],
  "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}}}]}}],
  "nodes": [{}],
  "scenes": [{{"nodes": [{levels}]}}],
  "scene": 0
}}"#,
        data_uri(&bin),
        nodes.join(",\n    ")
    )
}

#[test]
fn a_shared_child_node_tree_bomb_is_over_the_vertex_limit() {
    let s = setup();
    // 100³ = 10⁶ instances (under the old 2²⁰ node-visit cap) of 2000
    // vertices: 2·10⁹ vertices, 24 GB of positions.
    let json = shared_child_bomb(2000, 100, 3);
    assert!(json.len() < 4000, "{} bytes", json.len());
    let p = write(&s.model.join("bomb.gltf"), &json);
    let t = std::time::Instant::now();
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
    assert!(e.to_string().contains("vertices"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    // A tree of empty nodes that expands past the node-instance cap.
    let json = shared_child_bomb(3, 64, 4).replace(r#"{"mesh": 0}"#, "{}");
    let p = write(&s.model.join("visits.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
    assert!(e.to_string().contains("node instances"), "{e}");
    // The problem is an error, with a stable name.
    let p = e.to_problem();
    assert_eq!(p.kind.kind(), "limit_exceeded");
    assert_eq!(p.severity, Severity::Error);
}

#[test]
fn deep_and_cyclic_node_trees_are_refused() {
    let s = setup();
    // A chain 300 deep.
    let json = shared_child_bomb(3, 1, 300);
    let p = write(&s.model.join("deep.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
    assert!(e.to_string().contains("deeper than 256"), "{e}");
    // A node that is its own grandchild.
    let json =
        shared_child_bomb(3, 1, 2).replace(r#"{"mesh": 0}"#, r#"{"mesh": 0, "children": [2]}"#);
    let p = write(&s.model.join("cycle.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::ParseError, "{e}");
    assert!(e.to_string().contains("cycle"), "{e}");
}

#[test]
fn a_sparse_accessor_of_three_billion_items_is_over_the_limit() {
    let s = setup();
    let json = shared_child_bomb(3_000_000_000, 1, 0);
    let p = write(&s.model.join("sparse.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
    assert!(e.to_string().contains("3000000000 items"), "{e}");
    // Sparse parts must fit: more sparse items than the accessor has,
    // and sparse views too short for their count.
    let json =
        shared_child_bomb(3, 1, 0).replace(r#""sparse": {"count": 1"#, r#""sparse": {"count": 5"#);
    let p = write(&s.model.join("sparse2.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::ParseError, "{e}");
    assert!(e.to_string().contains("5 sparse items for 3 items"), "{e}");
    let json = shared_child_bomb(300, 1, 0)
        .replace(r#""sparse": {"count": 1"#, r#""sparse": {"count": 200"#);
    let p = write(&s.model.join("sparse3.gltf"), &json);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::ParseError, "{e}");
    assert!(
        e.to_string().contains("sparse indices: needs 800 bytes"),
        "{e}"
    );
    // A plain accessor whose count × stride overruns its view.
    let bomb = tri_gltf(&data_uri(&tri_bin()), &image_uri("t.png"))
        .replace(r#""count": 3,"#, r#""count": 1000000,"#);
    let p = write(&s.model.join("count.gltf"), bomb);
    let e = load_w(&p, &Default::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::ParseError, "{e}");
    assert!(
        e.to_string()
            .contains("needs 12000000 bytes of buffer view 0, which has 36"),
        "{e}"
    );
}

#[test]
fn huge_texture_headers_are_refused_before_decoding() {
    let s = setup();
    let huge_png = png_header_only(60000, 60000);
    let huge_jpeg = jpeg_65535();
    let buf = data_uri(&tri_bin());
    // glTF: embedded (data URI), in a buffer view of a GLB-less glTF, and a file beside it.
    write(&s.model.join("huge.png"), &huge_png);
    write(&s.model.join("huge.jpg"), &huge_jpeg);
    for (what, image) in [
        (
            "png data uri",
            image_uri(&format!("data:image/png;base64,{}", b64(&huge_png))),
        ),
        (
            "jpeg data uri",
            image_uri(&format!("data:image/jpeg;base64,{}", b64(&huge_jpeg))),
        ),
        ("png file", image_uri("huge.png")),
        ("jpeg file", image_uri("huge.jpg")),
    ] {
        let p = write(&s.model.join("a.gltf"), tri_gltf(&buf, &image));
        let m = load_w(&p, &textured()).unwrap();
        assert_eq!(kinds(&m), [ProblemKind::UndecodableTexture], "{what}");
        let msg = &m.warnings[0].message;
        assert!(
            msg.contains("over the limit of 100000000 pixels"),
            "{what}: {msg}"
        );
        assert!(m.mesh.materials.iter().all(|x| x.texture.is_none()));
    }
    // An image in a buffer view.
    let mut bin = tri_bin();
    bin.extend_from_slice(&huge_png);
    let json = tri_gltf(&data_uri(&bin), r#"{"bufferView": 1, "mimeType": "image/png"}"#)
        .replace(
            r#""bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}]"#,
            &format!(
                r#""bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 36}}, {{"buffer": 0, "byteOffset": 36, "byteLength": {}}}]"#,
                huge_png.len()
            ),
        )
        .replace(r#""byteLength": 36}],"#, &format!(r#""byteLength": {}}}],"#, bin.len()));
    let p = write(&s.model.join("view.gltf"), json);
    let m = load_w(&p, &textured()).unwrap();
    assert_eq!(kinds(&m), [ProblemKind::UndecodableTexture]);
    assert!(
        m.warnings[0].message.contains("over the limit"),
        "{:?}",
        m.warnings
    );
    // OBJ + MTL.
    write(
        &s.model.join("t.mtl"),
        "newmtl p\nmap_Kd huge.png\nnewmtl j\nmap_Kd huge.jpg\n",
    );
    let p = write(
        &s.model.join("t.obj"),
        "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl p\nf 1 2 3\nusemtl j\nf 1 2 4\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert_eq!(
        kinds(&m),
        [
            ProblemKind::UndecodableTexture,
            ProblemKind::UndecodableTexture
        ]
    );
    for w in &m.warnings {
        assert!(w.message.contains("over the limit"), "{}", w.message);
    }
}

#[test]
fn textures_share_one_pixel_budget_per_model() {
    let s = setup();
    write(&s.model.join("a.png"), png_rgb(2, 1, &[1; 6]));
    write(&s.model.join("b.png"), png_rgb(2, 1, &[2; 6]));
    write(
        &s.model.join("t.mtl"),
        "newmtl a\nmap_Kd a.png\nnewmtl b\nmap_Kd b.png\n",
    );
    let p = write(
        &s.model.join("t.obj"),
        "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl a\nf 1 2 3\nusemtl b\nf 1 2 4\n",
    );
    let mut opts = textured();
    opts.limits.max_texture_pixels = 3;
    let m = load_w(&p, &opts).unwrap();
    assert!(m.mesh.materials[0].texture.is_some());
    assert!(m.mesh.materials[1].texture.is_none());
    assert_eq!(kinds(&m), [ProblemKind::UndecodableTexture]);
    assert!(
        m.warnings[0].message.contains("over the limit of 1 pixels"),
        "{:?}",
        m.warnings
    );
}

#[test]
fn shapenet_v2_textures_under_images_still_load() {
    let tmp = tempfile::tempdir().unwrap();
    let id = tmp.path().join("02958343/abc");
    write(
        &id.join("images/texture0.png"),
        png_rgb(2, 1, &[9, 9, 9, 7, 7, 7]),
    );
    write(
        &id.join("models/model_normalized.mtl"),
        "newmtl a\nmap_Kd ../images/texture0.png\n",
    );
    let p = write(
        &id.join("models/model_normalized.obj"),
        "mtllib model_normalized.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl a\nf 1/1 2/2 3/3\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(
        m.textures_found,
        vec![id.join("models/../images/texture0.png")]
    );
    let t = m.mesh.materials[0].texture.as_ref().unwrap();
    assert_eq!((t.width, t.height), (2, 1));
    // But not a sibling model's folder.
    write(
        &tmp.path().join("02958343/other/images/x.png"),
        png_rgb(1, 1, &[1, 1, 1]),
    );
    write(
        &id.join("models/model_normalized.mtl"),
        "newmtl a\nmap_Kd ../../other/images/x.png\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.textures_found.is_empty(), "{:?}", m.textures_found);
    assert!(
        m.warnings[0].message.contains("refused"),
        "{:?}",
        m.warnings
    );
}

#[test]
fn the_collection_root_widens_what_side_files_may_name() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("collection");
    write(&root.join("shared/tex.png"), png_rgb(1, 1, &[5, 6, 7]));
    write(&tmp.path().join("secret.png"), png_rgb(1, 1, &[0, 0, 0]));
    let dir = root.join("cars/c1");
    write(
        &dir.join("m.mtl"),
        "newmtl a\nmap_Kd ../../shared/tex.png\nnewmtl b\nmap_Kd ../../../secret.png\n",
    );
    let p = write(
        &dir.join("m.obj"),
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl a\nf 1 2 3\nusemtl b\nf 1 2 4\n",
    );
    let m = load_w(&p, &textured()).unwrap();
    assert!(m.textures_found.is_empty(), "{:?}", m.textures_found);
    let opts = LoadOptions {
        root: Some(root.clone()),
        ..textured()
    };
    let m = load_w(&p, &opts).unwrap();
    assert_eq!(m.textures_found, vec![dir.join("../../shared/tex.png")]);
    assert_eq!(kinds(&m), [ProblemKind::MissingTexture], "outside the root");
    assert!(
        m.warnings[0].message.contains("refused"),
        "{:?}",
        m.warnings
    );
}

#[test]
fn load_bytes_loads_in_memory_models_under_the_same_checks() {
    let s = setup();
    let path = s.model.join("mem.gltf");
    let json = tri_gltf(&data_uri(&tri_bin()), &image_uri("t.png"));
    let m = within({
        let (path, json) = (path.clone(), json.clone());
        move || load_bytes(&path, json.as_bytes(), &LoadOptions::default())
    })
    .unwrap();
    assert_eq!(m.mesh.triangles.len(), 1);
    assert_eq!(m.file_bytes, json.len() as u64);
    assert!(!path.exists(), "nothing written");
    // Side files resolve beside `path`, confined the same way.
    let bad = tri_gltf("../outside/secret.bin", &image_uri("t.png"));
    let e = load_bytes(&path, bad.as_bytes(), &LoadOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::MissingBuffer, "{e}");
    let bomb = shared_child_bomb(3_000_000_000, 1, 0);
    let e = load_bytes(&path, bomb.as_bytes(), &LoadOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
    // Format from the name; empty and oversized input.
    let e = load_bytes(&s.model.join("m.ply"), b"ply", &LoadOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::UnsupportedFormat);
    let e = load_bytes(&s.model.join("m.obj"), b"", &LoadOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::ZeroByteFile);
    let small = LoadOptions {
        max_file_bytes: 4,
        ..Default::default()
    };
    let e = load_bytes(&s.model.join("m.obj"), b"v 0 0 0\n", &small).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::FileTooLarge);
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let m = load_bytes(&s.model.join("m.obj"), obj, &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 1);
}

#[test]
fn many_buffers_naming_one_file_are_read_once_and_capped_together() {
    let s = setup();
    write(&s.model.join("tri.bin"), tri_bin());
    let buffers = vec![r#"{"uri": "tri.bin", "byteLength": 36}"#; 2000].join(",");
    let json = tri_gltf("tri.bin", &image_uri("t.png")).replace(
        r#""buffers": [{"uri": "tri.bin", "byteLength": 36}]"#,
        &format!(r#""buffers": [{buffers}]"#),
    );
    let p = write(&s.model.join("a.gltf"), &json);
    let m = load_w(&p, &Default::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 1);
    // Distinct data: URIs add up.
    let one = format!(r#"{{"uri": "{}", "byteLength": 36}}"#, data_uri(&tri_bin()));
    let json = tri_gltf("tri.bin", &image_uri("t.png")).replace(
        r#""buffers": [{"uri": "tri.bin", "byteLength": 36}]"#,
        &format!(r#""buffers": [{}]"#, vec![one; 10].join(",")),
    );
    let p = write(&s.model.join("b.gltf"), &json);
    let mut opts = LoadOptions::default();
    opts.limits.max_buffer_bytes = 100;
    let e = load_w(&p, &opts).unwrap_err();
    assert_eq!(e.kind(), ProblemKind::LimitExceeded, "{e}");
}
