//! Discovery (ShapeNet v2, v1, folder trees), categories, taxonomy, the
//! library scan and the `viewdex scan` command line.

use std::path::Path;

use viewdex::dataset::{
    discover, scan, DatasetError, DiscoverOptions, Layout, ModelStatus, ScanOptions,
};
use viewdex::mesh::ProblemKind;

use crate::support::run as viewdex;

const TRI: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n";

fn put(root: &Path, rel: &str, text: &str) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

/// ShapeNet v2: two chairs (one broken), a car, a watercraft, an unknown
/// synset and a model folder missing `models/`.
fn shapenet_v2(root: &Path) {
    put(root, "03001627/bbb/models/model_normalized.obj", TRI);
    put(
        root,
        "03001627/aaa/models/model_normalized.obj",
        "v 0 0 0\n",
    );
    put(root, "02958343/c1/models/model_normalized.obj", TRI);
    put(root, "04530566/w1/models/model_normalized.obj", TRI);
    put(root, "02747177/x1/models/model_normalized.obj", TRI);
    std::fs::create_dir_all(root.join("02958343/nomodels/images")).unwrap();
    put(root, "README.txt", "not a model");
}

#[test]
fn shapenet_v2_layout_categories_and_order() {
    let dir = tempfile::tempdir().unwrap();
    shapenet_v2(dir.path());
    let d = discover(dir.path(), &DiscoverOptions::default()).unwrap();
    assert_eq!(d.layout, Layout::ShapeNetV2);
    let ids: Vec<(&str, &str)> = d
        .models
        .iter()
        .map(|m| (m.category.as_str(), m.id.as_str()))
        .collect();
    assert_eq!(
        ids,
        [
            ("02747177", "x1"),
            ("boat", "w1"),
            ("car", "c1"),
            ("car", "nomodels"),
            ("chair", "aaa"),
            ("chair", "bbb"),
        ]
    );
    let nm = &d.models[3];
    assert_eq!(
        nm.problem.as_ref().unwrap().kind,
        ProblemKind::MissingModelsFolder
    );
    assert_eq!(d.models[1].synset.as_deref(), Some("04530566"));
    assert!(d.models[5]
        .path
        .ends_with("03001627/bbb/models/model_normalized.obj"));

    // Filter by name and by synset id.
    let f = DiscoverOptions {
        categories: vec!["Chair".into(), "02958343".into()],
        ..Default::default()
    };
    let d = discover(dir.path(), &f).unwrap();
    assert_eq!(d.models.len(), 4);
    assert!(d
        .models
        .iter()
        .all(|m| m.category == "car" || m.category == "chair"));

    // A taxonomy.json at the root names the unknown synset.
    put(
        dir.path(),
        "taxonomy.json",
        r#"[{"synsetId":"02747177","name":"ashcan,trash can","children":[],"numInstances":1}]"#,
    );
    let d = discover(dir.path(), &DiscoverOptions::default()).unwrap();
    assert_eq!(d.models[0].category, "ashcan");
    // An explicit one that is broken is an error.
    put(dir.path(), "bad_tax.json", "[{");
    let bad = DiscoverOptions {
        taxonomy: Some(dir.path().join("bad_tax.json")),
        ..Default::default()
    };
    assert!(matches!(
        discover(dir.path(), &bad),
        Err(DatasetError::Taxonomy { .. })
    ));
}

#[test]
fn shapenet_v1_and_folder_trees() {
    let dir = tempfile::tempdir().unwrap();
    put(dir.path(), "02691156/p1/model.obj", TRI);
    put(dir.path(), "02691156/p2/model.obj", TRI);
    let d = discover(dir.path(), &DiscoverOptions::default()).unwrap();
    assert_eq!(d.layout, Layout::ShapeNetV1);
    assert_eq!(d.models.len(), 2);
    assert_eq!(d.models[0].category, "aeroplane");

    let t = tempfile::tempdir().unwrap();
    put(t.path(), "root.obj", TRI);
    put(t.path(), "mugs/a/mug.GLB", "x");
    put(t.path(), "mugs/b.gltf", "x");
    put(t.path(), "mugs/b.obj", TRI);
    put(t.path(), "mugs/notes.txt", "x");
    put(t.path(), ".hidden/h.obj", TRI);
    // Two symlinks back to the root: followed once, no endless walk.
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(t.path(), t.path().join("mugs/loop1")).unwrap();
        std::os::unix::fs::symlink(t.path(), t.path().join("mugs/loop2")).unwrap();
    }
    let d = discover(t.path(), &DiscoverOptions::default()).unwrap();
    assert_eq!(d.layout, Layout::Tree);
    let ids: Vec<(&str, &str)> = d
        .models
        .iter()
        .map(|m| (m.category.as_str(), m.id.as_str()))
        .collect();
    // Same stem twice: those ids keep their extension.
    assert_eq!(
        ids,
        [
            ("", "root"),
            ("mugs", "mugs/a/mug"),
            ("mugs", "mugs/b.gltf"),
            ("mugs", "mugs/b.obj")
        ]
    );
}

#[test]
fn dataset_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    assert!(matches!(
        discover(&missing, &DiscoverOptions::default()),
        Err(DatasetError::NotFound(_))
    ));
    put(dir.path(), "file.obj", TRI);
    assert!(matches!(
        discover(&dir.path().join("file.obj"), &DiscoverOptions::default()),
        Err(DatasetError::NotADirectory(_))
    ));
    let e = discover(&missing, &DiscoverOptions::default()).unwrap_err();
    assert!(e.to_string().contains("nope"), "{e}");
}

#[test]
fn scan_reports_every_model_and_sums_up() {
    let dir = tempfile::tempdir().unwrap();
    shapenet_v2(dir.path());
    let opts = ScanOptions {
        threads: 2,
        ..Default::default()
    };
    let r = scan(dir.path(), &DiscoverOptions::default(), &opts).unwrap();
    assert_eq!(r.models.len(), 6);
    let by_id = |id: &str| r.models.iter().find(|m| m.id == id).unwrap();
    let ok = by_id("bbb");
    assert_eq!(ok.status, ModelStatus::Ok);
    assert_eq!((ok.vertices, ok.triangles), (4, 2));
    assert_eq!(ok.dims, Some([1.0, 1.0, 1.0]));
    let broken = by_id("aaa");
    assert_eq!(broken.status, ModelStatus::Failed);
    assert_eq!(broken.problems[0].kind, ProblemKind::NoTriangles);
    assert_eq!(
        by_id("nomodels").problems[0].kind,
        ProblemKind::MissingModelsFolder
    );
    let s = &r.summary;
    assert_eq!((s.totals.ok, s.totals.warnings, s.totals.failed), (4, 0, 2));
    assert_eq!(s.per_category["chair"].failed, 1);
    assert_eq!(s.per_category["chair"].ok, 1);
    assert_eq!(s.per_category["car"].total(), 2);
    assert_eq!(s.problems_by_kind["no_triangles"], 1);
    assert_eq!(s.problems_by_kind["missing_models_folder"], 1);
    assert_eq!(s.total_triangles, 8);
    assert_eq!(s.threads, 2);
    assert!(s.total_bytes > 0);
}

#[test]
fn cli_json_table_and_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    shapenet_v2(dir.path());
    let root = dir.path().to_str().unwrap();
    let out = viewdex(&["scan", root, "--json", "--threads", "1"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["layout"], "shapenet_v2");
    assert_eq!(v["models"].as_array().unwrap().len(), 6);
    assert_eq!(v["summary"]["totals"]["failed"], 2);
    assert_eq!(v["summary"]["problems_by_kind"]["no_triangles"], 1);
    let failed: Vec<&str> = v["models"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["status"] == "failed")
        .map(|m| m["problems"][0]["kind"].as_str().unwrap())
        .collect();
    assert_eq!(failed, ["missing_models_folder", "no_triangles"]);

    let out = viewdex(&["scan", root, "--categories", "chair"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("2 models"), "{text}");
    assert!(text.contains("(shapenet_v2 layout)"), "{text}");
    assert!(text.contains("no_triangles"), "{text}");
    assert!(
        !text.contains("bbb"),
        "ok models only with --verbose: {text}"
    );
    let out = viewdex(&["scan", root, "--categories", "chair", "--verbose"]);
    assert!(String::from_utf8(out.stdout).unwrap().contains("bbb"));

    let out = viewdex(&["scan", "--up", "+z", "--front", "-y", root, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["summary"]["totals"]["ok"], 4);

    // Unreadable dataset and bad axes: exit 2 with a message.
    let out = viewdex(&["scan", &format!("{root}/missing")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing"));
    let out = viewdex(&["scan", root, "--up", "+y", "--front", "-y"]);
    assert_eq!(out.status.code(), Some(2));
    let out = viewdex(&["scan", "--help"]);
    let help = String::from_utf8(out.stdout).unwrap();
    for flag in [
        "--json",
        "--categories",
        "--taxonomy",
        "--up",
        "--front",
        "--max-file-mb",
        "--threads",
        "--check-textures",
        "--verbose",
    ] {
        assert!(help.contains(flag), "{flag} not in --help");
    }
}

/// ShapeNet v2 texture paths: `../images/x` relative to the MTL, and
/// absolute paths from the authoring machine, found by their file name.
#[test]
fn shapenet_texture_paths_and_check_textures() {
    let dir = tempfile::tempdir().unwrap();
    let m = "02958343/t1/models";
    put(
        dir.path(),
        &format!("{m}/model_normalized.obj"),
        "mtllib model_normalized.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n\
         usemtl a\nf 1/1 2/2 3/3\nusemtl b\nf 1/1 3/3 2/2\n",
    );
    put(
        dir.path(),
        &format!("{m}/model_normalized.mtl"),
        "newmtl a\nKd 1 1 1\nmap_Kd ../images/texture0.jpg\n\
         newmtl b\nmap_Kd C:\\Users\\someone\\textures\\texture1.jpg\n",
    );
    put(
        dir.path(),
        "02958343/t1/images/texture0.jpg",
        "not really a jpeg",
    );
    put(
        dir.path(),
        "02958343/t1/images/texture1.jpg",
        "not really a jpeg",
    );
    let root = dir.path().to_str().unwrap();
    let out = viewdex(&["scan", root, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m0 = &v["models"][0];
    assert_eq!(m0["status"], "ok", "{m0}");
    assert_eq!(m0["textures_found"], 2);
    assert_eq!(m0["textures_missing"], 0);
    // Decoding them shows they are junk: a warning, the model still loads.
    let out = viewdex(&["scan", root, "--json", "--check-textures"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m0 = &v["models"][0];
    assert_eq!(m0["status"], "warning");
    assert_eq!(m0["triangles"], 2);
    assert_eq!(v["summary"]["problems_by_kind"]["undecodable_texture"], 1);
}
