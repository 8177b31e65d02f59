//! Online re-rendering (the *Pred* setting) against `gen-queries`' own depth
//! renders: under the ground-truth pose and the crop's camera, the re-render
//! of the query's model must be the image `gen-queries` wrote for it, so its
//! embedding sits at distance ~0 and ranks first among its category.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use viewdex::camera::Pose;
use viewdex::embed::card::ModelCard;
use viewdex::embed::{BackendChoice, OnnxModel};
use viewdex::index::Index;
use viewdex::pose::estimate::PoseEstimate;
use viewdex::pose::pnp::Intrinsics;
use viewdex::render::image_io;
use viewdex::rerank::{Framing, Reranker};

use crate::support::{root, viewdex, TINY_DEPTH};

fn m3(v: &serde_json::Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[i][j].as_f64().unwrap())
}

#[test]
fn rerender_under_the_true_pose_reproduces_the_query_depth_and_ranks_its_model_first() {
    rerender_check(&root().join("fixtures/shapenet"), &[]);
}

/// The same on a copy of the collection with other source axes (+z up, +y front):
/// the re-ranker must reload the models with the axes the index recorded.
#[test]
fn rerender_reloads_models_with_the_index_source_axes() {
    let dir = tempfile::tempdir().unwrap();
    let src = root().join("fixtures/shapenet");
    for e in walk(&src) {
        let rel = e.strip_prefix(&src).unwrap();
        let dest = dir.path().join(rel);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        if e.extension().is_some_and(|x| x == "obj") {
            // ShapeNet (+y up, −z front) → (+z up, +y front): (x, y, z) ↦ (x, −z, y).
            let text = std::fs::read_to_string(&e).unwrap();
            let out: Vec<String> = text
                .lines()
                .map(|l| {
                    let f: Vec<&str> = l.split_whitespace().collect();
                    match f.as_slice() {
                        [k @ ("v" | "vn"), x, y, z, ..] => {
                            let n = |s: &str| s.parse::<f64>().unwrap();
                            format!("{k} {} {} {}", n(x), -n(z), n(y))
                        }
                        _ => l.to_string(),
                    }
                })
                .collect();
            std::fs::write(&dest, out.join("\n")).unwrap();
        } else {
            std::fs::copy(&e, &dest).unwrap();
        }
    }
    rerender_check(dir.path(), &["--up", "+z", "--front", "+y"]);
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

fn rerender_check(collection: &Path, axes: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let idx = dir.path().join("idx");
    let depth_net = root().join(TINY_DEPTH);
    let o = viewdex()
        .arg("build-index")
        .arg(collection)
        .arg("-o")
        .arg(&idx)
        .args(axes)
        .args([
            "--grid",
            "az=90,el=0:30:30",
            "--renderer",
            "cpu",
            "--backend",
            "tract",
            "--categories",
            "chair,car",
            "--depth-model",
        ])
        .arg(&depth_net)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let q = dir.path().join("q");
    let o = viewdex()
        .arg("gen-queries")
        .arg(collection)
        .arg(&q)
        .args(axes)
        .args(["--count", "6", "--seed", "9", "--categories", "chair,car"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let index = Index::open(&idx).unwrap();
    assert_eq!(
        index.manifest.params.source_frame.is_some(),
        !axes.is_empty(),
        "the index records non-ShapeNet source axes"
    );
    let mut r = Reranker::load(&depth_net, BackendChoice::Tract, 1).unwrap();
    // The crop's own camera: the re-render is gen-queries' depth image itself.
    r.framing = Framing::Crop;
    let net = OnnxModel::load(&depth_net, BackendChoice::Tract, 1).unwrap();
    let card = ModelCard::load(&depth_net.with_extension("json")).unwrap();
    let text = std::fs::read_to_string(q.join("annotations.jsonl")).unwrap();
    for line in text.lines() {
        let a: serde_json::Value = serde_json::from_str(line).unwrap();
        // The query's descriptor: the depth network on gen-queries' own depth render.
        let (d, _) = image_io::read_depth_png(&q.join(a["depth"].as_str().unwrap())).unwrap();
        let mut input = Vec::new();
        card.encode_depth(&d, &mut input);
        let s = card.input_size as usize;
        let desc = net
            .run_named(&input, [1, 1, s, s], "descriptor")
            .unwrap()
            .data;
        let k = m3(&a["K"]);
        let t = &a["t"];
        let e = PoseEstimate {
            head: "test".into(),
            corners_px: [[0.0; 2]; 8],
            dims: [1.0; 3],
            pose: Pose::new(
                m3(&a["R"]),
                Vector3::new(
                    t[0].as_f64().unwrap(),
                    t[1].as_f64().unwrap(),
                    t[2].as_f64().unwrap(),
                ),
            ),
            viewpoint_deg: [0.0; 3],
            distance: 0.0,
            reprojection_rms_px: 0.0,
            outlier_corner: None,
            descriptor: desc,
            crop_k: Intrinsics {
                fx: k[(0, 0)],
                fy: k[(1, 1)],
                cx: k[(0, 2)],
                cy: k[(1, 2)],
            },
            crop_size: a["image_size"].as_u64().unwrap() as u32,
            mask: None,
            mask_size: 0,
        };
        let cat = a["category"].as_str().unwrap();
        let (lo, hi) = index.category_range(cat).unwrap();
        let rows: Vec<u64> = (lo..hi).collect();
        let ranked = r.rank(&index, &rows, &e).unwrap();
        assert_eq!(ranked.len(), rows.len());
        let best = index.model(ranked[0].row).unwrap();
        assert_eq!(
            best.id.to_string(),
            a["model_id"].as_str().unwrap(),
            "{line}"
        );
        // Same image up to the depth PNG's 1e-4 quantisation.
        assert!(ranked[0].distance < 1e-3, "distance {}", ranked[0].distance);
        assert!(ranked[1].distance > ranked[0].distance);
    }
}
