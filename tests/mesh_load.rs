//! Loading good models: OBJ+MTL materials and textures, glTF/GLB buffers,
//! node transforms, primitive modes, the canonical frame and normalisation.

use std::path::{Path, PathBuf};

use base64::Engine as _;
use viewdex::mesh::{load, Axes, Axis, LoadOptions, ProblemKind};

fn good(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/good")
        .join(name)
}

fn approx(a: [f32; 3], b: [f32; 3]) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() < 1e-5)
}

fn kinds(w: &[viewdex::mesh::Problem]) -> Vec<ProblemKind> {
    w.iter().map(|p| p.kind).collect()
}

#[test]
fn obj_materials_textures_and_canonical_frame() {
    let m = load(&good("cube.obj"), &LoadOptions::default()).unwrap();
    // 6 quads → 12 triangles; the first two quads are textured.
    assert_eq!(m.mesh.triangles.len(), 12);
    assert_eq!(m.mesh.material_ids.len(), 12);
    let names: Vec<&str> = m.mesh.materials.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(names, ["textured", "green"]);
    assert_eq!(m.mesh.material_of(0).unwrap().name, "textured");
    assert_eq!(m.mesh.material_of(11).unwrap().diffuse, [0.1, 0.8, 0.2]);
    assert_eq!(m.textures_found, vec![good("checker.png")]);
    assert!(m.textures_missing.is_empty());
    assert!(
        m.mesh.materials[0].texture.is_none(),
        "not decoded unless asked"
    );
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(m.mesh.uvs.len(), m.mesh.positions.len());
    // Raw box 2 × 4 × 1 (ShapeNet: y up, -z front).
    assert_eq!(m.raw_bounds.min, [-1.0, -2.0, -0.5]);
    assert_eq!(m.raw_bounds.max, [1.0, 2.0, 0.5]);
    // Canonical: x = right, y = -front = source +z... longest (up) → 1.
    assert!(approx(m.dims, [0.5, 0.25, 1.0]), "{:?}", m.dims);
    let b = m.mesh.bounds().unwrap();
    assert!(approx(b.center(), [0.0; 3]));

    let with_tex = load(
        &good("cube.obj"),
        &LoadOptions {
            load_textures: true,
            ..Default::default()
        },
    )
    .unwrap();
    let t = with_tex.mesh.materials[0].texture.as_ref().unwrap();
    assert_eq!((t.width, t.height), (4, 2));
    // Top row red, bottom row blue; v = 0 is the bottom.
    assert_eq!(t.sample(0.5, 0.9), [255, 0, 0]);
    assert_eq!(t.sample(0.5, 0.1), [0, 0, 255]);
    assert!(with_tex.mesh.materials[1].texture.is_none());
}

#[test]
fn other_source_frames() {
    // Up +x, front +y: canonical z = source x, y = -source y, x = source z.
    let x_up = LoadOptions {
        axes: Axes::new(Axis::PosX, Axis::PosY).unwrap(),
        ..Default::default()
    };
    let a = load(&good("cube.obj"), &x_up).unwrap();
    assert!(approx(a.dims, [0.25, 1.0, 0.5]), "{:?}", a.dims);
    let canonical = LoadOptions {
        axes: Axes::CANONICAL,
        ..Default::default()
    };
    let b = load(&good("cube.obj"), &canonical).unwrap();
    // Already canonical: dims are the raw box scaled by 1/4.
    assert!(approx(b.dims, [0.5, 1.0, 0.25]), "{:?}", b.dims);
    // The raw box does not depend on the frame.
    assert_eq!(a.raw_bounds, b.raw_bounds);
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const TRI: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\n";

#[test]
fn obj_warnings_keep_the_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Missing MTL.
    let p = write(
        d,
        "a.obj",
        &format!("mtllib nowhere.mtl\n{TRI}f 1 2 3\nf 1 2 4\n"),
    );
    let m = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 2);
    assert_eq!(kinds(&m.warnings), [ProblemKind::MissingMtl]);
    // Broken MTL (tobj would panic on `Ks 0`).
    write(d, "broken.mtl", "newmtl x\nKs 0\n");
    let p = write(
        d,
        "b.obj",
        &format!("mtllib broken.mtl\nusemtl x\n{TRI}f 1 2 3\n"),
    );
    let m = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(kinds(&m.warnings), [ProblemKind::BrokenMtl]);
    // Missing texture; undecodable texture (only noticed when decoding).
    write(
        d,
        "t.mtl",
        "newmtl gone\nKd 1 0 0\nmap_Kd gone.png\nnewmtl junk\nmap_Kd junk.png\n",
    );
    write(d, "junk.png", "not an image");
    let p = write(
        d,
        "c.obj",
        &format!("mtllib t.mtl\n{TRI}usemtl gone\nf 1 2 3\nusemtl junk\nf 1/1 2/2 4/3\n"),
    );
    let m = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(kinds(&m.warnings), [ProblemKind::MissingTexture]);
    assert_eq!(m.textures_missing, vec![d.join("gone.png")]);
    assert_eq!(m.textures_found, vec![d.join("junk.png")]);
    assert_eq!(m.mesh.materials[0].diffuse, [1.0, 0.0, 0.0]);
    let decoded = LoadOptions {
        load_textures: true,
        ..Default::default()
    };
    let m = load(&p, &decoded).unwrap();
    assert_eq!(
        kinds(&m.warnings),
        [ProblemKind::MissingTexture, ProblemKind::UndecodableTexture]
    );
    // Some degenerate triangles, uvs outside [0,1], nameless usemtl.
    let p = write(
        d,
        "e.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nvt 0 0\nvt 3 0\nvt 0 -2\nusemtl\nf 1/1 2/2 3/3\nf 1/1 2/2 4/1\n",
    );
    let m = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 1);
    assert_eq!(
        kinds(&m.warnings),
        [
            ProblemKind::DegenerateTrianglesDropped,
            ProblemKind::UvOutOfRange
        ]
    );
    assert!(m.mesh.uvs.contains(&[3.0, 0.0]), "kept as written");
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|f| f.to_le_bytes()).collect()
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

/// A glTF with one triangle list (indexed), one non-indexed strip and one
/// fan, under a node tree: root translates by (10,0,0) and scales by 2, its
/// child translates by (0,1,0). A points primitive is skipped.
fn scene_json(buffer_uri: &str, len: usize, image: &str) -> String {
    format!(
        r#"{{
  "asset": {{"version": "2.0"}},
  "buffers": [{{"uri": "{buffer_uri}", "byteLength": {len}}}],
  "bufferViews": [
    {{"buffer": 0, "byteOffset": 0, "byteLength": 48}},
    {{"buffer": 0, "byteOffset": 48, "byteLength": 12}},
    {{"buffer": 0, "byteOffset": 60, "byteLength": 32}}
  ],
  "accessors": [
    {{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0,0,0], "max": [1,1,1]}},
    {{"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}},
    {{"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"}}
  ],
  "images": [{image}],
  "textures": [{{"source": 0}}],
  "materials": [
    {{"name": "red", "pbrMetallicRoughness": {{"baseColorFactor": [1, 0, 0, 1], "baseColorTexture": {{"index": 0}}}}}}
  ],
  "meshes": [{{"primitives": [
    {{"attributes": {{"POSITION": 0, "TEXCOORD_0": 2}}, "indices": 1, "material": 0}},
    {{"attributes": {{"POSITION": 0}}, "mode": 5}},
    {{"attributes": {{"POSITION": 0}}, "mode": 6}},
    {{"attributes": {{"POSITION": 0}}, "mode": 0}}
  ]}}],
  "nodes": [
    {{"children": [1], "translation": [10, 0, 0], "scale": [2, 2, 2]}},
    {{"mesh": 0, "translation": [0, 1, 0]}}
  ],
  "scenes": [{{"nodes": [0]}}],
  "scene": 0
}}"#
    )
}

fn scene_buffer() -> Vec<u8> {
    let mut b = f32s(&[0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0., 1.]);
    for i in [0u16, 1, 2, 0, 2, 3] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b.extend(f32s(&[0., 0., 1., 0., 0., 1., 0.5, 0.5]));
    b
}

fn check_scene(m: &viewdex::mesh::LoadedModel) {
    // 2 indexed triangles + 2 strip + 2 fan; the points primitive skipped.
    assert_eq!(m.mesh.triangles.len(), 6);
    assert_eq!(kinds(&m.warnings), [ProblemKind::SkippedPrimitives]);
    // World = T(10,0,0)·S(2)·T(0,1,0): x ∈ [10,12], y ∈ [2,4], z ∈ [0,2].
    assert_eq!(m.raw_bounds.min, [10.0, 2.0, 0.0]);
    assert_eq!(m.raw_bounds.max, [12.0, 4.0, 2.0]);
    let red = m.mesh.material_of(0).unwrap();
    assert_eq!(red.name, "red");
    assert_eq!(red.diffuse, [1.0, 0.0, 0.0]);
    assert_eq!(m.mesh.uvs.len(), m.mesh.positions.len());
    assert_eq!(m.mesh.uvs[1], [1.0, 0.0]);
}

#[test]
fn gltf_embedded_buffer_node_transforms_and_modes() {
    let dir = tempfile::tempdir().unwrap();
    let buf = scene_buffer();
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&buf)
    );
    let png = png_rgb(1, 1, &[9, 8, 7]);
    let img = format!(
        r#"{{"uri": "data:image/png;base64,{}"}}"#,
        base64::engine::general_purpose::STANDARD.encode(&png)
    );
    let p = write(dir.path(), "scene.gltf", &scene_json(&uri, buf.len(), &img));
    let m = load(&p, &LoadOptions::default()).unwrap();
    check_scene(&m);
    let m = load(
        &p,
        &LoadOptions {
            load_textures: true,
            ..Default::default()
        },
    )
    .unwrap();
    let t = m.mesh.material_of(0).unwrap().texture.as_ref().unwrap();
    assert_eq!(t.rgb, vec![9, 8, 7]);
}

#[test]
fn gltf_external_bin_and_image() {
    let dir = tempfile::tempdir().unwrap();
    let buf = scene_buffer();
    std::fs::write(dir.path().join("my data.bin"), &buf).unwrap();
    std::fs::write(
        dir.path().join("tex.png"),
        png_rgb(2, 1, &[1, 2, 3, 4, 5, 6]),
    )
    .unwrap();
    let p = write(
        dir.path(),
        "scene.gltf",
        &scene_json("my%20data.bin", buf.len(), r#"{"uri": "tex.png"}"#),
    );
    let m = load(&p, &LoadOptions::default()).unwrap();
    check_scene(&m);
    assert_eq!(m.textures_found, vec![dir.path().join("tex.png")]);
    // A missing image is a warning only.
    let p2 = write(
        dir.path(),
        "scene2.gltf",
        &scene_json("my%20data.bin", buf.len(), r#"{"uri": "gone.png"}"#),
    );
    let m = load(&p2, &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), 6);
    assert!(kinds(&m.warnings).contains(&ProblemKind::MissingTexture));
    assert_eq!(m.textures_missing, vec![dir.path().join("gone.png")]);
}

#[test]
fn glb_with_image_in_a_buffer_view() {
    let pos = f32s(&[0., 0., 0., 2., 0., 0., 0., 1., 0.]);
    let png = png_rgb(1, 1, &[200, 100, 50]);
    let mut bin = pos.clone();
    bin.extend_from_slice(&png);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{}}}],
      "bufferViews":[{{"buffer":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":{}}}],
      "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}}],
      "images":[{{"bufferView":1,"mimeType":"image/png"}}],"textures":[{{"source":0}}],
      "materials":[{{"pbrMetallicRoughness":{{"baseColorTexture":{{"index":0}}}}}}],
      "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"material":0}}]}}],
      "nodes":[{{"mesh":0,"matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 5,6,7,1]}}],"scenes":[{{"nodes":[0]}}],"scene":0}}"#,
        bin.len(),
        png.len()
    );
    let mut j = json.into_bytes();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + bin.len();
    let mut glb = b"glTF".to_vec();
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&(total as u32).to_le_bytes());
    glb.extend_from_slice(&(j.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&j);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&bin);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.GLB");
    std::fs::write(&p, &glb).unwrap();
    let m = load(
        &p,
        &LoadOptions {
            load_textures: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(m.format, viewdex::mesh::Format::Glb);
    assert_eq!(m.mesh.triangles.len(), 1);
    assert_eq!(m.raw_bounds.min, [5.0, 6.0, 7.0]);
    assert_eq!(m.raw_bounds.max, [7.0, 7.0, 7.0]);
    let t = m.mesh.material_of(0).unwrap().texture.as_ref().unwrap();
    assert_eq!(t.rgb, vec![200, 100, 50]);
    // A flat triangle: normalised longest side 1, thickness 0.
    let d = m.dims;
    assert!((d[0] - 1.0).abs() < 1e-6 && d.contains(&0.0), "{d:?}");
}

#[test]
fn mirroring_node_keeps_the_facing() {
    let pos = f32s(&[0., 0., 0., 1., 0., 0., 0., 1., 0.]);
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&pos)
    );
    let normal_z = |scale: &str| {
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"uri":"{uri}","byteLength":36}}],
          "bufferViews":[{{"buffer":0,"byteLength":36}}],
          "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}}],
          "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
          "nodes":[{{"mesh":0,"scale":{scale}}}],"scenes":[{{"nodes":[0]}}],"scene":0}}"#
        );
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "m.gltf", &json);
        let opts = LoadOptions {
            axes: Axes::CANONICAL,
            ..Default::default()
        };
        let m = load(&p, &opts).unwrap();
        let t = m.mesh.triangles[0].map(|i| m.mesh.positions[i as usize]);
        let u = [t[1][0] - t[0][0], t[1][1] - t[0][1]];
        let v = [t[2][0] - t[0][0], t[2][1] - t[0][1]];
        u[0] * v[1] - u[1] * v[0]
    };
    assert!(normal_z("[1, 1, 1]") > 0.0);
    // Mirrored in x: the triangle is flipped back so it still faces +z.
    assert!(normal_z("[-1, 1, 1]") > 0.0);
}

#[test]
fn latin1_and_utf16_obj_text_is_re_encoded_with_a_warning_kind_legacy_text_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let text = "o caf\u{e9}\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n";
    let latin1: Vec<u8> = text.chars().map(|c| c as u32 as u8).collect();
    let p1 = dir.path().join("latin1.obj");
    std::fs::write(&p1, &latin1).unwrap();
    let mut utf16 = vec![0xFE, 0xFF];
    for u in text.encode_utf16() {
        utf16.extend_from_slice(&u.to_be_bytes());
    }
    let p2 = dir.path().join("utf16.obj");
    std::fs::write(&p2, &utf16).unwrap();
    for p in [p1, p2] {
        let m = load(&p, &LoadOptions::default()).unwrap();
        assert_eq!(m.mesh.triangles.len(), 2, "{}", p.display());
        assert!(
            kinds(&m.warnings).contains(&ProblemKind::LegacyTextEncoding),
            "{}",
            p.display()
        );
    }
}
