//! Scans of real collections (not committed): Debian's `assimp-testmodels`
//! and pybullet's 1000 random URDF meshes, plus AC3D models converted to GLB
//! by the `assimp` CLI. Each prints a loud SKIP line when its data is absent,
//! unless `VIEWDEX_REQUIRE_REAL_DATA=1`, which turns absence into a failure.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use viewdex::dataset::{scan, DiscoverOptions, ModelReport, ModelStatus, ScanOptions, ScanReport};
use viewdex::mesh::{load, LoadOptions, ProblemKind, Severity};

fn require() -> bool {
    std::env::var("VIEWDEX_REQUIRE_REAL_DATA").is_ok_and(|v| v == "1")
}

/// The data folder from `var` (or `default`), or `None` after a SKIP line.
fn data_dir(var: &str, default: &str, what: &str) -> Option<PathBuf> {
    let p = PathBuf::from(std::env::var(var).unwrap_or_else(|_| default.to_string()));
    if p.is_dir() {
        return Some(p);
    }
    if require() {
        panic!(
            "VIEWDEX_REQUIRE_REAL_DATA=1 but {what} is missing at {} (set {var})",
            p.display()
        );
    }
    eprintln!(
        "\n*** SKIP: {what} not found at {} (set {var}) ***\n",
        p.display()
    );
    None
}

fn scan_all(root: &Path) -> ScanReport {
    scan(root, &DiscoverOptions::default(), &ScanOptions::default()).unwrap()
}

/// Prints ok/failed counts and checks that every failure is a named error.
fn print_and_check(name: &str, r: &ScanReport) {
    let s = &r.summary;
    eprintln!(
        "{name}: {} models: {} ok, {} with warnings, {} failed; {:.0} models/s",
        s.models, s.totals.ok, s.totals.warnings, s.totals.failed, s.models_per_s
    );
    let mut failed_by_kind: BTreeMap<&str, usize> = BTreeMap::new();
    for m in &r.models {
        match m.status {
            ModelStatus::Failed => {
                assert_eq!(m.problems.len(), 1, "{}", m.id);
                let p = &m.problems[0];
                assert_eq!(p.severity, Severity::Error, "{}", m.id);
                assert_ne!(p.kind, ProblemKind::LoaderPanic, "{}: {}", m.id, p.message);
                assert!(!p.message.is_empty());
                *failed_by_kind.entry(p.kind.kind()).or_default() += 1;
            }
            _ => {
                assert!(m.triangles > 0, "{}", m.id);
                assert!(m.problems.iter().all(|p| p.severity == Severity::Warning));
                let d = m.dims.unwrap();
                let longest = d[0].max(d[1]).max(d[2]);
                assert!((longest - 1.0).abs() < 1e-5, "{}: dims {d:?}", m.id);
            }
        }
    }
    eprintln!("{name}: failed by kind: {failed_by_kind:?}");
    eprintln!("{name}: problems by kind: {:?}", s.problems_by_kind);
}

/// Triangles an OBJ's `f` lines make when fanned (independent of tobj).
fn obj_face_triangles(path: &Path) -> usize {
    let text = String::from_utf8_lossy(&std::fs::read(path).unwrap()).into_owned();
    text.lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|t| t.first() == Some(&"f"))
        .map(|t| t.len().saturating_sub(3))
        .sum()
}

fn model<'a>(r: &'a ScanReport, id: &str) -> &'a ModelReport {
    r.models
        .iter()
        .find(|m| m.id == id)
        .unwrap_or_else(|| panic!("{id} not discovered"))
}

fn failed_with(r: &ScanReport, id: &str, kind: ProblemKind) {
    let m = model(r, id);
    assert_eq!(m.status, ModelStatus::Failed, "{id}");
    assert_eq!(m.problems[0].kind, kind, "{id}: {}", m.problems[0].message);
}

#[test]
fn assimp_test_models() {
    let Some(root) = data_dir(
        "VIEWDEX_ASSIMP_MODELS",
        "/usr/share/assimp/models",
        "assimp-testmodels",
    ) else {
        return;
    };
    let r = scan_all(&root);
    print_and_check("assimp", &r);
    assert!(r.models.len() >= 70, "{} models", r.models.len());
    assert!(r.summary.totals.ok + r.summary.totals.warnings >= 35);

    // Known-good OBJs: every fanned `f` triangle is either kept or counted
    // as a dropped zero-area one.
    for id in [
        "OBJ/spider",
        "OBJ/WusonOBJ",
        "OBJ/box",
        "OBJ/concave_polygon",
    ] {
        let m = model(&r, id);
        assert_ne!(m.status, ModelStatus::Failed, "{id}");
        let want = obj_face_triangles(&m.path);
        assert_eq!(m.triangles + m.triangles_dropped, want, "{id}");
    }
    assert_eq!(
        model(&r, "OBJ/spider").triangles + model(&r, "OBJ/spider").triangles_dropped,
        1368
    );
    assert_eq!(model(&r, "OBJ/WusonOBJ").triangles, 3732);
    // Latin-1 (regr01: `usemtl Terraindæk`) and UTF-16 OBJs load, with a warning.
    for (id, tris) in [("OBJ/regr01", 2706), ("OBJ/box_UTF16BE", 12)] {
        let m = model(&r, id);
        assert_eq!(m.status, ModelStatus::Warning, "{id}");
        assert_eq!(m.triangles, tris, "{id}");
        assert!(
            m.problems
                .iter()
                .any(|p| p.kind == ProblemKind::LegacyTextEncoding),
            "{id}"
        );
    }
    // spider.obj references SpiderTex.jpg (present) and more.
    assert!(model(&r, "OBJ/spider").textures_found >= 1);

    // glTF 2.0 boxes: one indices accessor of 36 → 12 triangles.
    for id in [
        "glTF2/BoxTextured-glTF/BoxTextured",
        "glTF2/BoxTextured-glTF-Binary/BoxTextured",
        "glTF2/BoxTextured-glTF-Embedded/BoxTextured",
    ] {
        let m = model(&r, id);
        assert_eq!(m.triangles, 12, "{id}");
        assert_eq!(m.textures_missing, 0, "{id}");
    }
    // Node matrices up to 7 deep, instanced meshes: totals and world box
    // from an independent Python walk of the GLB (121496 triangles).
    let engine = model(&r, "glTF2/2CylinderEngine-glTF-Binary/2CylinderEngine");
    assert_eq!(engine.triangles + engine.triangles_dropped, 121_496);
    let b = engine.raw_bounds.unwrap();
    let want_min = [-371.69226, -180.97156, -140.0];
    let want_max = [371.69217, 92.04156, 128.0];
    for k in 0..3 {
        assert!((b.min[k] - want_min[k]).abs() < 1e-2, "{b:?}");
        assert!((b.max[k] - want_max[k]).abs() < 1e-2, "{b:?}");
    }
    // Triangle, strip and fan primitives (2 triangles each); points and
    // lines alone leave no triangles.
    for i in [4, 5, 6, 11, 12, 13, 14, 15] {
        let id = format!("glTF2/glTF-Asset-Generator/Mesh_PrimitiveMode/Mesh_PrimitiveMode_{i:02}");
        assert_eq!(model(&r, &id).triangles, 2, "{id}");
    }
    for i in [0, 1, 2, 3, 7, 8, 9, 10] {
        let id = format!("glTF2/glTF-Asset-Generator/Mesh_PrimitiveMode/Mesh_PrimitiveMode_{i:02}");
        failed_with(&r, &id, ProblemKind::NoTriangles);
    }

    // Known-bad files and their kinds.
    for id in [
        "glTF/BoxTextured-glTF/BoxTextured",
        "glTF/BoxTextured-glTF-Binary/BoxTextured",
        "glTF/CesiumMilkTruck/CesiumMilkTruck",
    ] {
        failed_with(&r, id, ProblemKind::UnsupportedFormat);
        assert!(model(&r, id).problems[0].message.contains("glTF 1.0"));
    }
    failed_with(&r, "invalid/empty", ProblemKind::ZeroByteFile);
    failed_with(&r, "OBJ/point_cloud", ProblemKind::NoTriangles);
    failed_with(
        &r,
        "glTF2/IndexOutOfRange/IndexOutOfRange",
        ProblemKind::IndexOutOfRange,
    );
    failed_with(
        &r,
        "glTF2/MissingBin/BoxTextured",
        ProblemKind::MissingBuffer,
    );
    failed_with(
        &r,
        "glTF2/BoxWithInfinites-glTF-Binary/BoxWithInfinites",
        ProblemKind::NonFiniteVertices,
    );
    failed_with(
        &r,
        "glTF2/RecursiveNodes/RecursiveNodes",
        ProblemKind::ParseError,
    );
}

#[test]
fn pybullet_random_urdfs() {
    let Some(data) = data_dir(
        "VIEWDEX_PYBULLET_DATA",
        "/tmp/pybullet/pybullet_data",
        "pybullet_data",
    ) else {
        return;
    };
    let root = data.join("random_urdfs");
    let r = scan_all(&root);
    print_and_check("pybullet", &r);
    assert_eq!(r.models.len(), 1000);
    // #168 is the one bad mesh: its faces use only `v nan nan nan` vertices.
    let bad: Vec<&str> = r
        .models
        .iter()
        .filter(|m| m.status == ModelStatus::Failed)
        .map(|m| m.id.as_str())
        .collect();
    assert_eq!(bad, ["168/168"]);
    failed_with(&r, "168/168", ProblemKind::NonFiniteVertices);
    for m in r.models.iter().filter(|m| m.status != ModelStatus::Failed) {
        assert_eq!(
            m.triangles + m.triangles_dropped,
            obj_face_triangles(&m.path),
            "{}",
            m.id
        );
        assert_eq!(m.category, m.id.split('/').next().unwrap());
    }
}

fn assimp_info(path: &Path) -> (usize, [f32; 3], [f32; 3]) {
    let out = Command::new("assimp")
        .arg("info")
        .arg(path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let field = |name: &str| -> &str {
        text.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} in assimp info: {text}"))[name.len()..]
            .trim()
    };
    let point = |name: &str| -> [f32; 3] {
        let v: Vec<f32> = field(name)
            .trim_matches(|c| c == '(' || c == ')')
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        [v[0], v[1], v[2]]
    };
    (
        field("Faces:").parse().unwrap(),
        point("Minimum point"),
        point("Maximum point"),
    )
}

#[test]
fn ac3d_converted_to_glb_by_assimp() {
    let Some(models) = data_dir(
        "VIEWDEX_ASSIMP_MODELS",
        "/usr/share/assimp/models",
        "assimp-testmodels",
    ) else {
        return;
    };
    if Command::new("assimp").arg("version").output().is_err() {
        if require() {
            panic!("VIEWDEX_REQUIRE_REAL_DATA=1 but the assimp CLI (assimp-utils) is missing");
        }
        eprintln!("\n*** SKIP: assimp CLI not found (apt-get install assimp-utils) ***\n");
        return;
    }
    // Mirror the folders so the textured sphere's `../LWO/...` path resolves.
    let tmp = tempfile::tempdir().unwrap();
    let ac_dir = tmp.path().join("AC");
    let tex_rel = "LWO/LWO2/MappingModes/earthSpherical.jpg";
    std::fs::create_dir_all(tmp.path().join(tex_rel).parent().unwrap()).unwrap();
    std::fs::copy(models.join(tex_rel), tmp.path().join(tex_rel)).unwrap();
    std::fs::create_dir_all(&ac_dir).unwrap();
    for (name, textured) in [("Wuson", false), ("SphereWithLight", true)] {
        let ac = ac_dir.join(format!("{name}.ac"));
        std::fs::copy(models.join(format!("AC/{name}.ac")), &ac).unwrap();
        let glb = ac_dir.join(format!("{name}.glb"));
        let st = Command::new("assimp")
            .arg("export")
            .arg(&ac)
            .arg(&glb)
            .output()
            .unwrap();
        assert!(
            st.status.success() && glb.is_file(),
            "assimp export {name} failed"
        );
        let (faces, min, max) = assimp_info(&glb);
        // Some models name textures of a sibling folder ("../LWO/…"): the
        // temp dir is their collection, so side files may come from it.
        let opts = LoadOptions {
            load_textures: true,
            root: Some(tmp.path().to_path_buf()),
            ..Default::default()
        };
        let m = load(&glb, &opts).unwrap_or_else(|e| panic!("{e}"));
        eprintln!(
            "{name}.glb: {} triangles (+{} dropped), assimp says {faces}; box {:?}",
            m.mesh.triangles.len(),
            m.triangles_dropped,
            m.raw_bounds
        );
        assert_eq!(
            m.mesh.triangles.len() + m.triangles_dropped,
            faces,
            "{name}"
        );
        for k in 0..3 {
            assert!(
                (m.raw_bounds.min[k] - min[k]).abs() < 1e-4,
                "{name} min {k}"
            );
            assert!(
                (m.raw_bounds.max[k] - max[k]).abs() < 1e-4,
                "{name} max {k}"
            );
        }
        if textured {
            assert_eq!(m.textures_missing, Vec::<PathBuf>::new());
            assert_eq!(m.textures_found.len(), 1);
            let t = m.mesh.materials[0].texture.as_ref().expect("decoded JPEG");
            assert!(t.width > 0 && t.rgb.len() == (t.width * t.height * 3) as usize);
            assert!(m
                .warnings
                .iter()
                .all(|w| w.kind != ProblemKind::UndecodableTexture));
        }
    }
    // Wuson: 3732 triangles in the AC file itself (3732 SURFs of 3 refs).
    let ac = std::fs::read_to_string(models.join("AC/Wuson.ac")).unwrap();
    let surfs = ac.lines().filter(|l| l.starts_with("refs 3")).count();
    assert_eq!(surfs, 3732);
    let m = load(&ac_dir.join("Wuson.glb"), &LoadOptions::default()).unwrap();
    assert_eq!(m.mesh.triangles.len(), surfs);
}
