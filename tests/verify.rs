//! Render-and-compare verification against the index's silhouettes: written
//! and read back, checked by `verify`, resumable, and able to turn a wrong
//! descriptor top-1 into the right model; indexes without silhouettes still
//! open and answer.

use std::path::Path;

use crate::support;
use viewdex::bench::ring_grid;
use viewdex::index::{
    search_viewpoints, verify, Dtype, EmbeddingId, Index, IndexParams, IndexWriter, Method, Metric,
    ModelEntry,
};
use viewdex::silhouette::{self, Bits};
use viewdex::verify::{Evidence, View};

use nalgebra::{Matrix3, Vector3};

const NV: usize = 4;
const DIM: usize = 4;

fn params(silhouettes: bool) -> IndexParams {
    IndexParams {
        grid: ring_grid(NV),
        render_size: 64,
        framing_margin: 0.1,
        embedding: EmbeddingId {
            name: "test".into(),
            checksum: "t".into(),
        },
        dim: DIM as u32,
        dtype: Dtype::F32,
        metric: Metric::L2,
        source_frame: None,
        silhouette_side: silhouettes.then_some(silhouette::SIDE as u32),
    }
}

fn model(id: &str) -> ModelEntry {
    ModelEntry {
        id: id.into(),
        category: "chair".into(),
        source_path: format!("{id}/model.obj"),
        box_dims: [1.0, 1.0, 1.0],
        source_sum: None,
    }
}

/// A filled rectangle [x0, y0, x1, y1) in a 64×64 image, framed and packed.
fn rect(r: [usize; 4]) -> Bits {
    let mut v = vec![0.0f32; 64 * 64];
    for y in r[1]..r[3] {
        for x in r[0]..r[2] {
            v[y * 64 + x] = 1.0;
        }
    }
    silhouette::from_coverage(&v, 64, 64, 0.5).unwrap()
}

fn tall() -> Bits {
    rect([27, 12, 37, 52])
}
fn wide() -> Bits {
    rect([12, 27, 52, 37])
}
fn square() -> Bits {
    rect([20, 20, 44, 44])
}

/// Writes "right" (tall at every view, descriptor 0.3 from the query),
/// "wrong" (wide, 0.1 from it) and "other" (square, 0.5 from it).
fn build(dir: &Path) {
    let models = vec![model("right"), model("wrong"), model("other")];
    let mut w = IndexWriter::create(dir, params(true), models).unwrap();
    let spec = [
        ("right", 0.3f32, tall()),
        ("wrong", 0.1, wide()),
        ("other", 0.5, square()),
    ];
    for row in w.pending_rows() {
        let id = w.models()[row as usize].id.clone();
        let (_, d, s) = spec.iter().find(|x| x.0 == id).unwrap();
        let desc: Vec<f32> = (0..NV)
            .flat_map(|_| [1.0 + d.sqrt(), 0.0, 0.0, 0.0])
            .collect();
        let sil: Vec<u8> = (0..NV).flat_map(|_| silhouette::to_bytes(s)).collect();
        w.put_views(row, &desc, Some(&sil)).unwrap();
    }
    w.finish(None).unwrap();
}

#[test]
fn verification_turns_a_wrong_top1_into_the_right_one() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    build(&dir);
    let index = Index::open(&dir).unwrap();
    assert!(index.info().has_silhouettes);
    let q = [1.0f32, 0.0, 0.0, 0.0];
    let hits = search_viewpoints(&index, &q, &[0], 3, Method::Exact, None).unwrap();
    let id = |row: u64| index.model(row).unwrap().id.to_string();
    assert_eq!(
        id(hits[0].row),
        "wrong",
        "the descriptor alone ranks the wrong model first"
    );
    let views = viewdex::verify::with_prior(
        &index.manifest.params.grid,
        &Matrix3::identity(),
        &(0..NV as u32).collect::<Vec<_>>(),
        0.0,
    );
    let mask = tall();
    let v = viewdex::verify::verify(&index, &hits, &mask, &views, 0.1).unwrap();
    assert_eq!(id(v[0].row), "right");
    assert_eq!(v[0].iou, 1.0);
    // Tall against wide bands (8×32 each in the 32×32 frame): 64 / 448.
    let wrong = v.iter().find(|x| id(x.row) == "wrong").unwrap();
    assert!((wrong.iou - 64.0 / 448.0).abs() < 1e-6, "{}", wrong.iou);
    // score = IoU − w · (d / d_best − 1) with d_best = 0.1: right 1 − 0.1·2.
    assert!((v[0].score - 0.8).abs() < 1e-5, "{}", v[0].score);
    // A heavy distance weight gives the descriptor's order back.
    let v = viewdex::verify::verify(&index, &hits, &mask, &views, 10.0).unwrap();
    assert_eq!(id(v[0].row), "wrong");
    // What was written reads back for every view.
    for row in 0..3 {
        let want = match id(row).as_str() {
            "right" => tall(),
            "wrong" => wide(),
            _ => square(),
        };
        for vp in 0..NV as u32 {
            assert_eq!(index.silhouette(row, vp).unwrap(), want);
        }
    }
}

#[test]
fn verify_checks_the_silhouettes_and_open_binds_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    build(&dir);
    let rep = verify(&dir).unwrap();
    assert!(rep.is_clean(), "{:?}", rep.problems);
    assert_eq!(rep.files_checked, 2 + NV + 1);
    // One flipped bit in the silhouette data is a named, located problem.
    let p = dir.join("silhouettes.vdx");
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[128 + 700] ^= 1;
    std::fs::write(&p, &bytes).unwrap();
    let rep = verify(&dir).unwrap();
    assert_eq!(rep.problems.len(), 1, "{:?}", rep.problems);
    assert_eq!(rep.problems[0].region, "silhouettes");
    assert!(rep.problems[0].file.ends_with("silhouettes.vdx"));
    // Open reads headers only (O(1)); a missing table is an error naming it.
    assert!(Index::open(&dir).is_ok());
    std::fs::remove_file(&p).unwrap();
    let e = Index::open(&dir)
        .err()
        .expect("a missing silhouette table is an error");
    assert!(e.to_string().contains("silhouettes.vdx"), "{e}");
}

#[test]
fn a_resumed_build_keeps_every_rows_silhouettes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    let models = vec![model("a"), model("b"), model("c")];
    let sil = |i: usize| -> Vec<u8> {
        (0..NV)
            .flat_map(|v| silhouette::to_bytes(&rect([10 + i, 10 + v, 40, 50])))
            .collect()
    };
    let desc = vec![0.5f32; NV * DIM];
    {
        let mut w = IndexWriter::create(&dir, params(true), models).unwrap();
        w.set_sync_every(1);
        let row = w.pending_rows()[0];
        w.put_views(row, &desc, Some(&sil(row as usize))).unwrap();
        // A put without silhouettes into an index that keeps them is refused.
        let next = w.pending_rows()[0];
        assert!(w.put(next, &desc).is_err());
        // Dropped here as a kill would leave it: row 0 journaled, the rest pending.
    }
    let mut w = IndexWriter::resume(&dir).unwrap();
    assert_eq!(w.pending_rows(), vec![1, 2]);
    for row in w.pending_rows() {
        w.put_views(row, &desc, Some(&sil(row as usize))).unwrap();
    }
    w.finish(None).unwrap();
    let index = Index::open(&dir).unwrap();
    let t = index.segments[0].silhouettes.as_ref().unwrap();
    for row in 0..3u64 {
        assert_eq!(t.row(row).unwrap(), &sil(row as usize)[..]);
    }
}

#[test]
fn an_index_without_silhouettes_opens_and_answers_as_before() {
    // The golden index of format 1 predates silhouettes.
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/v1");
    let index = Index::open(&golden).unwrap();
    assert!(!index.has_silhouettes());
    assert!(!index.info().has_silhouettes);
    let hits = search_viewpoints(&index, &[0.0; 8], &[0, 1], 3, Method::Exact, None).unwrap();
    assert_eq!(hits.len(), 3);
    // A new index without silhouettes writes no table and refuses them.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("plain");
    let mut w = IndexWriter::create(&dir, params(false), vec![model("a")]).unwrap();
    let row = w.pending_rows()[0];
    let sil = vec![0u8; NV * silhouette::BYTES];
    assert!(w.put_views(row, &[0.0; NV * DIM], Some(&sil)).is_err());
    w.put(row, &[0.0; NV * DIM]).unwrap();
    w.finish(None).unwrap();
    assert!(!dir.join("silhouettes.vdx").exists());
    let text = std::fs::read(dir.join("MANIFEST.vdx")).unwrap();
    let text = String::from_utf8_lossy(&text);
    assert!(
        !text.contains("silhouette"),
        "no silhouette fields in a plain manifest"
    );
    assert!(!Index::open(&dir).unwrap().has_silhouettes());
}

#[test]
fn a_view_far_from_the_pose_pays_the_prior() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    build(&dir);
    let index = Index::open(&dir).unwrap();
    // "right" is tall at every view: with view 0 free and the others 0.5 off,
    // its best fit is view 0 at IoU 1; with view 0 dear, another view wins.
    let row = (0..3)
        .find(|&r| index.model(r).unwrap().id == "right")
        .unwrap();
    let views = |p0: f32| -> Vec<View> {
        (0..NV as u32)
            .map(|id| View {
                id,
                penalty: if id == 0 { p0 } else { 0.5 },
            })
            .collect()
    };
    let (iou, v, fit) = viewdex::verify::best_view(&index, row, &tall(), &views(0.0)).unwrap();
    assert_eq!((iou, v, fit), (1.0, 0, 1.0));
    let (iou, v, fit) = viewdex::verify::best_view(&index, row, &tall(), &views(0.8)).unwrap();
    assert_eq!((iou, v), (1.0, 1));
    assert!((fit - 0.5).abs() < 1e-6, "{fit}");
    // The penalty of with_prior is the prior times the angle to the pose:
    // the grid's views are 90° apart on one ring.
    let grid = &index.manifest.params.grid;
    let r0 = viewdex::camera::pascal::opencv_rotation(&grid.viewpoint(0));
    let w = viewdex::verify::with_prior(grid, &r0, &[0, 1, 2], 0.01);
    assert!(w[0].penalty.abs() < 1e-4, "{:?}", w);
    assert!((w[1].penalty - 0.9).abs() < 1e-3, "{:?}", w);
    assert!((w[2].penalty - 1.8).abs() < 1e-3, "{:?}", w);
}

/// Refinement against a real fixture model's silhouettes, with the true
/// silhouette as the mask: a pose 90° off in azimuth is out of reach of a
/// ±30° search, and comes back within a few degrees when every azimuth is searched.
#[test]
fn refinement_over_every_azimuth_recovers_a_pose_turned_90_degrees() {
    use viewdex::camera::{pascal, Pose, Viewpoint};
    use viewdex::embed::BackendChoice;
    use viewdex::rerank::Reranker;
    use viewdex::verify::{refine, RefineOptions};
    let tmp = tempfile::tempdir().unwrap();
    let idx = tmp.path().join("idx");
    let depth = support::root().join(support::TINY_DEPTH);
    support::fixture_index(&idx, "az=10,el=0:40:10", "chair");
    let index = Index::open(&idx).unwrap();
    assert!(index.has_silhouettes());
    let reranker = Reranker::load(&depth, BackendChoice::Tract, 1).unwrap();
    let row = 0;
    let mesh = reranker.mesh(&index, row).unwrap();
    let p = &index.manifest.params;
    let vp = |az: f64| Viewpoint {
        azimuth: az.to_radians(),
        elevation: 20f64.to_radians(),
        theta: 0.0,
        distance: 3.0,
    };
    let truth = pascal::opencv_rotation(&vp(40.0));
    let centred = Pose::new(truth, Vector3::new(0.0, 0.0, 3.0));
    let cam = viewdex::render::framing::frame_pose(
        &mesh,
        &centred,
        p.render_size,
        p.framing_margin as f64,
    )
    .unwrap();
    let d = viewdex::render::Renderer::depth(reranker.renderer(), &mesh, &[cam])
        .unwrap()
        .remove(0);
    let mask = silhouette::from_depth(&d).unwrap();
    let start = Pose::new(
        pascal::opencv_rotation(&vp(-50.0)),
        Vector3::new(0.0, 0.0, 3.0),
    );
    let err = |r: &Matrix3<f64>| viewdex::camera::geodesic(r, &truth).to_degrees();
    assert!((err(&start.rotation) - 90.0).abs() < 1e-6);
    // Refinement of the chair drawn from against the mask, from `start`.
    let on_mask =
        |o: &RefineOptions| refine(&index, &reranker, row, &Evidence::mask(&mask), &start, o);
    let near = RefineOptions {
        azimuth_span_deg: 30.0,
        ..Default::default()
    };
    let f = on_mask(&near).unwrap();
    assert!(
        err(&f.rotation) > 45.0,
        "±30° cannot reach it: {}",
        err(&f.rotation)
    );
    let f = on_mask(&RefineOptions::default()).unwrap();
    assert!(f.moved && f.iou > 0.9, "{f:?}");
    assert!(
        err(&f.rotation) < 5.0,
        "every azimuth finds it: {}°",
        err(&f.rotation)
    );
    // The half-turn report, by a loop of its own over the stored views: the
    // best within 30° of azimuth of the answer (40°), and of its half turn
    // (220°), on the rings within 10° of its elevation (20°).
    let bytes = index.silhouette_row(row).unwrap();
    let best_near = |az: f64| {
        (0..p.grid.len())
            .filter(|&v| {
                let g = p.grid.viewpoint(v);
                let da = (g.azimuth.to_degrees() - az + 540.0).rem_euclid(360.0) - 180.0;
                da.abs() <= 30.0 + 1e-6 && (g.elevation.to_degrees() - 20.0).abs() <= 10.0 + 1e-6
            })
            .map(|v| {
                let s = v * silhouette::BYTES;
                silhouette::iou_bytes(&mask, &bytes[s..s + silhouette::BYTES])
            })
            .fold(f32::MIN, f32::max)
    };
    let (own, twin) = (best_near(40.0), best_near(220.0));
    assert!(own > 0.9 && own > twin, "{own} {twin}");
    assert_eq!(f.pose_grid_iou, Some(own), "{f:?}");
    assert_eq!(f.half_turn_grid_iou, Some(twin), "{f:?}");
    assert_eq!(
        f.front_back_unsure,
        Some(own - twin < viewdex::verify::FRONT_BACK_MARGIN)
    );
    // A prior too strong for the silhouettes to pay keeps the network's pose.
    let stiff = RefineOptions {
        prior_per_deg: 0.05,
        ..Default::default()
    };
    let f = on_mask(&stiff).unwrap();
    assert!(!f.moved);
    assert_eq!(f.rotation, start.rotation);
    // refine_any: of the six chairs, listed with the one the mask was drawn
    // from last, that one fits best and is kept; every refinement's renders
    // count; with `models` 1 only the first listed is tried.
    use viewdex::verify::refine_any;
    let rows: Vec<u64> = (1..index.n_models()).chain([row]).collect();
    assert_eq!(rows.len(), 6);
    let all = RefineOptions {
        models: rows.len(),
        ..Default::default()
    };
    let each: Vec<_> = rows
        .iter()
        .map(|&r| refine(&index, &reranker, r, &Evidence::mask(&mask), &start, &all).unwrap())
        .collect();
    let best = refine_any(
        &index,
        &reranker,
        &rows,
        &Evidence::mask(&mask),
        &start,
        &all,
    )
    .unwrap()
    .unwrap();
    assert_eq!(best.row, row);
    assert!(each.iter().all(|f| f.score <= best.score), "{each:?}");
    assert_eq!(best.renders, each.iter().map(|f| f.renders).sum::<usize>());
    assert!(err(&best.rotation) < 5.0);
    let first = refine_any(
        &index,
        &reranker,
        &rows,
        &Evidence::mask(&mask),
        &start,
        &Default::default(),
    )
    .unwrap()
    .unwrap();
    assert_eq!((first.row, first.renders), (rows[0], each[0].renders));
    assert!(
        refine_any(&index, &reranker, &[], &Evidence::mask(&mask), &start, &all)
            .unwrap()
            .is_none()
    );

    // The descriptor term: an empty mask fits no view, so silhouettes cannot
    // move the pose; a crop descriptor equal to the model's stored one at the
    // true grid view (azimuth 40°, elevation 20°) is 0 away there, and with
    // its weight refinement goes to that view.
    use viewdex::search::rows::RowSource;
    let grid = &p.grid;
    let v_true = (0..grid.len())
        .find(|&i| {
            let g = grid.viewpoint(i);
            (g.azimuth.to_degrees() - 40.0).abs() < 1e-6
                && (g.elevation.to_degrees() - 20.0).abs() < 1e-6
        })
        .unwrap();
    let stored = index.segments[0].shards[v_true].rows().unwrap();
    let mut scratch = vec![0f32; stored.dim()];
    let q = viewdex::with_rows!(stored, r => r.row(row as usize, &mut scratch).to_vec());
    let ids: Vec<u32> = (0..grid.len() as u32).collect();
    let d = viewdex::index::view_distances(&index, &q, row, &ids).unwrap();
    assert_eq!(d.len(), grid.len());
    assert!(d[v_true] < 1e-5, "{}", d[v_true]);
    assert!(
        d.iter().enumerate().any(|(i, &x)| i != v_true && x > 1e-3),
        "views differ: {d:?}"
    );
    assert!(viewdex::index::view_distances(&index, &q, 99, &ids).is_err());
    let empty: Bits = [0; silhouette::WORDS];
    let on_empty = |q: Option<&[f32]>, o: &RefineOptions| {
        let ev = Evidence {
            mask: &empty,
            descriptor: q,
        };
        refine(&index, &reranker, row, &ev, &start, o).unwrap()
    };
    let silhouettes_only = on_empty(Some(&q), &Default::default());
    assert!(!silhouettes_only.moved, "{silhouettes_only:?}");
    let with_descriptor = RefineOptions {
        descriptor_weight: 1.0,
        ..Default::default()
    };
    let f = on_empty(Some(&q), &with_descriptor);
    assert!(f.moved, "{f:?}");
    assert!(err(&f.rotation) < 10.0, "{}°", err(&f.rotation));
    // Without the crop's descriptor the weight has nothing to weigh.
    let f = on_empty(None, &with_descriptor);
    assert!(!f.moved);
}

/// Re-verification around a refined pose can undo a wrong top-1 that every
/// azimuth let through: "right" is tall only at view 1 (azimuth 90°), "wrong"
/// only at view 3 (270°) and nearer by descriptor. Over every view both fit a
/// tall mask perfectly and the descriptor picks "wrong"; around a pose refined
/// to view 1, only "right" does.
#[test]
fn reverification_around_the_refined_pose_picks_the_model_that_fits_there() {
    use viewdex::camera::{pascal, GridLookup, Pose};
    use viewdex::pose::estimate::PoseEstimate;
    use viewdex::pose::pnp::Intrinsics;
    use viewdex::query::{reverify, verify_hits};
    use viewdex::verify::{RefineOptions, VerifyOptions};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    let mut w =
        IndexWriter::create(&dir, params(true), vec![model("right"), model("wrong")]).unwrap();
    for row in w.pending_rows() {
        let right = w.models()[row as usize].id == "right";
        let (d, tall_at) = if right { (0.3f32, 1) } else { (0.1, 3) };
        let desc: Vec<f32> = (0..NV)
            .flat_map(|_| [1.0 + d.sqrt(), 0.0, 0.0, 0.0])
            .collect();
        let sil: Vec<u8> = (0..NV)
            .flat_map(|v| silhouette::to_bytes(&if v == tall_at { tall() } else { wide() }))
            .collect();
        w.put_views(row, &desc, Some(&sil)).unwrap();
    }
    w.finish(None).unwrap();
    let index = Index::open(&dir).unwrap();
    let grid = index.manifest.params.grid;
    let lookup = GridLookup::new(&grid, 4).unwrap();
    let id = |row: u64| index.model(row).unwrap().id.to_string();
    let view = |i: usize| pascal::opencv_rotation(&grid.viewpoint(i));
    let estimate = PoseEstimate {
        head: "chair".into(),
        corners_px: [[0.0; 2]; 8],
        dims: [1.0; 3],
        pose: Pose::new(view(0), Vector3::new(0.0, 0.0, 3.0)),
        viewpoint_deg: [0.0; 3],
        distance: 3.0,
        reprojection_rms_px: 0.0,
        outlier_corner: None,
        descriptor: vec![1.0, 0.0, 0.0, 0.0],
        crop_k: Intrinsics {
            fx: 64.0,
            fy: 64.0,
            cx: 32.0,
            cy: 32.0,
        },
        crop_size: 64,
        mask: None,
        mask_size: 0,
    };
    let opts = VerifyOptions {
        weight: 0.1,
        ..Default::default()
    };
    // The first verification, every azimuth around the network's pose.
    let mut hits =
        search_viewpoints(&index, &estimate.descriptor, &[0], 2, Method::Exact, None).unwrap();
    let first = verify_hits(&index, &mut hits, 2, &tall(), &view(0), &opts).unwrap();
    assert_eq!(id(first[0].row), "wrong");
    assert_eq!((first[0].iou, first[1].iou), (1.0, 1.0));
    // Again around a pose refined to view 1, ±40°: only view 1 counts.
    let refine = RefineOptions {
        reverify: true,
        ..Default::default()
    };
    let around_view_1 = |r: &RefineOptions| {
        let (n_search, n_verify, viewpoints) = (2, 2, 1);
        let (mask, range) = (tall(), None);
        reverify(
            &index,
            &lookup,
            &estimate,
            &view(1),
            &mask,
            n_search,
            n_verify,
            viewpoints,
            Method::Exact,
            range,
            &opts,
            r,
        )
        .unwrap()
    };
    let (hits, again) = around_view_1(&refine);
    assert_eq!(id(again[0].row), "right");
    assert_eq!(id(hits[0].row), "right");
    let wrong = again.iter().find(|v| id(v.row) == "wrong").unwrap();
    assert!((wrong.iou - 64.0 / 448.0).abs() < 1e-6, "{}", wrong.iou);
    // With a span of every azimuth, re-verification changes nothing.
    let wide_span = RefineOptions {
        reverify_azimuth_deg: 180.0,
        ..refine
    };
    let (_, same) = around_view_1(&wide_span);
    assert_eq!(id(same[0].row), "wrong");
}
