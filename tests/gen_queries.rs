//! `viewdex gen-queries` and `viewdex::synth`: annotation consistency,
//! masks, determinism, resume, CLI end to end, bad models.

#![allow(clippy::needless_range_loop)]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{pascal, PinholeCamera, Pose, Viewpoint};
use viewdex::mesh::LoadOptions;
use viewdex::render::{image_io, CpuRenderer, Renderer};
use viewdex::synth::{self, Annotation, Collection, GenOptions, QueryConfig};

use crate::support::run as viewdex;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/shapenet")
}

fn collection() -> Collection {
    let load = LoadOptions {
        load_textures: true,
        ..LoadOptions::default()
    };
    Collection::load(&fixtures(), &[], &load).unwrap()
}

pub(crate) fn m3(a: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        a[0][0], a[0][1], a[0][2], a[1][0], a[1][1], a[1][2], a[2][0], a[2][1], a[2][2],
    )
}

/// The crop camera an annotation describes (also used by `blender_crops`).
pub(crate) fn camera_of(a: &Annotation) -> PinholeCamera {
    PinholeCamera {
        pose: Pose::new(m3(&a.r), Vector3::new(a.t[0], a.t[1], a.t[2])),
        fx: a.k[0][0],
        fy: a.k[1][1],
        cx: a.k[0][2],
        cy: a.k[1][2],
        width: a.image_size,
        height: a.image_size,
    }
}

#[test]
fn annotations_are_consistent() {
    let coll = collection();
    assert_eq!(coll.categories.len(), 12);
    let cfg = QueryConfig {
        seed: 11,
        occluder_prob: 0.5,
        negatives: true,
        ..QueryConfig::default()
    };
    let r = CpuRenderer::default();
    let mut elevations = Vec::new();
    for index in 0..36 {
        let s = synth::sample(&cfg, &coll, index).unwrap();
        let a = &s.annotation;
        let n = a.image_size as usize;
        assert_eq!((s.rgb.width, s.rgb.height), (64, 64));
        assert_eq!(a.category, coll.categories[index % 12].0, "round-robin");
        let model = coll.models.iter().find(|m| m.id == a.model_id).unwrap();
        assert_eq!(a.category, model.category);

        // R is a rotation; t is on the optical axis at the distance.
        let rm = m3(&a.r);
        assert!((rm.transpose() * rm - Matrix3::identity()).norm() < 1e-9);
        assert!((rm.determinant() - 1.0).abs() < 1e-9);
        assert_eq!(a.t, [0.0, 0.0, a.viewpoint.distance]);
        assert_eq!(a.k[2], [0.0, 0.0, 1.0]);
        assert_eq!(a.k[0][0], a.k[1][1]);

        // Viewpoint <-> R through camera::pascal.
        let vp = &a.viewpoint;
        let v = Viewpoint {
            azimuth: vp.azimuth.to_radians(),
            elevation: vp.elevation.to_radians(),
            theta: vp.theta.to_radians(),
            distance: vp.distance,
        };
        assert!((pascal::opencv_rotation(&v) - rm).norm() < 1e-9);
        let back = pascal::viewpoint_from_opencv_rotation(&rm, vp.distance);
        assert!((back.azimuth.to_degrees() - vp.azimuth).abs() < 1e-6);
        assert!((back.elevation.to_degrees() - vp.elevation).abs() < 1e-6);
        assert!((back.theta.to_degrees() - vp.theta).abs() < 1e-6);
        assert!((0.0..360.0).contains(&vp.azimuth));
        assert!((-20.0..=60.0).contains(&vp.elevation));
        assert!((2.0..=5.5).contains(&vp.distance));
        elevations.push(vp.elevation);

        // dims are the normalised model's box.
        let d = model.mesh.dims();
        for k in 0..3 {
            assert!((a.dims[k] - d[k] as f64).abs() < 1e-6);
        }
        assert!((a.dims.iter().cloned().fold(0.0, f64::max) - 1.0).abs() < 1e-5);

        // corners_2d = K (R X + t), corner i = (±dx/2, ±dy/2, ±dz/2), x fastest.
        let kk = m3(&a.k);
        for i in 0..8 {
            let sgn = |bit: usize| if i & bit != 0 { 0.5 } else { -0.5 };
            let x = Vector3::new(sgn(1) * a.dims[0], sgn(2) * a.dims[1], sgn(4) * a.dims[2]);
            let p = kk * (rm * x + Vector3::from(a.t));
            let (u, w) = (p.x / p.z, p.y / p.z);
            assert!((u - a.corners_2d[i][0]).abs() < 1e-9 && (w - a.corners_2d[i][1]).abs() < 1e-9);
        }

        // The depth is the model under the annotated camera, nothing else.
        let cam = camera_of(a);
        let again = r.depth(&model.mesh, &[cam]).unwrap().remove(0);
        assert_eq!(again, s.depth, "sample {index}: depth vs annotated camera");
        let neg = s.negative_depth.as_ref().unwrap();
        let nid = a.negative_model_id.as_ref().unwrap();
        assert_ne!(nid, &a.model_id);
        let nm = coll.models.iter().find(|m| &m.id == nid).unwrap();
        assert_eq!(nm.category, a.category);
        assert_eq!(&r.depth(&nm.mesh, &[cam]).unwrap().remove(0), neg);

        // The box contains the object's pixels and is tight to them.
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let mut any = false;
        for (p, &z) in s.depth.data.iter().enumerate() {
            if z > 0.0 {
                let (x, y) = ((p % n) as f64 + 0.5, (p / n) as f64 + 0.5);
                assert!(
                    x >= a.bbox[0] && x <= a.bbox[2] && y >= a.bbox[1] && y <= a.bbox[3],
                    "sample {index}: pixel ({x}, {y}) outside box {:?}",
                    a.bbox
                );
                assert!((z as f64 - vp.distance).abs() < 0.87);
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
                any = true;
            }
        }
        assert!(any, "sample {index}: empty depth");
        // Tight: against the silhouette at 8x resolution (thin parts can
        // miss every pixel centre at 1x).
        let sz = n as f64;
        let hi = PinholeCamera {
            fx: cam.fx * 8.0,
            fy: cam.fy * 8.0,
            cx: cam.cx * 8.0,
            cy: cam.cy * 8.0,
            width: a.image_size * 8,
            height: a.image_size * 8,
            ..cam
        };
        let dh = r.depth(&model.mesh, &[hi]).unwrap().remove(0);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (p, &z) in dh.data.iter().enumerate() {
            if z > 0.0 {
                let (x, y) = (
                    ((p % (8 * n)) as f64 + 0.5) / 8.0,
                    ((p / (8 * n)) as f64 + 0.5) / 8.0,
                );
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
        let tight = [
            x0 - a.bbox[0],
            y0 - a.bbox[1],
            a.bbox[2] - x1,
            a.bbox[3] - y1,
        ];
        // Sides the crop cuts off are not checked (the box is the object's, unclipped).
        let inside = [
            a.bbox[0] > 0.0,
            a.bbox[1] > 0.0,
            a.bbox[2] < sz,
            a.bbox[3] < sz,
        ];
        for k in 0..4 {
            assert!(
                !inside[k] || (-0.07..=1.0).contains(&tight[k]),
                "{index}: {tight:?} {:?}",
                a.bbox
            );
        }
        // Jitter: the object is framed with the margin, give or take the jitter.
        let long = (a.bbox[2] - a.bbox[0]).max(a.bbox[3] - a.bbox[1]);
        assert!(long > 0.9 * 0.9 / 1.1 * sz - 1e-6 && long < 0.9 / 0.9 * sz + 1e-6);
        assert!((0.0..=0.3).contains(&a.occlusion));
    }
    // Jitter moves the box off centre, elevations spread.
    let mean: f64 = elevations.iter().sum::<f64>() / elevations.len() as f64;
    assert!((0.0..20.0).contains(&mean), "mean elevation {mean}");
}

#[test]
fn depth_is_nonzero_exactly_where_the_object_is() {
    let coll = collection();
    let clean = QueryConfig {
        seed: 5,
        supersample: 1,
        lowres_prob: 0.0,
        blur_prob: 0.0,
        noise_max: 0.0,
        occluder_prob: 0.0,
        ..QueryConfig::default()
    };
    let without = QueryConfig {
        draw_object: false,
        ..clean.clone()
    };
    let mut occluded = 0;
    for index in 0..24 {
        let s = synth::sample(&clean, &coll, index).unwrap();
        let b = synth::sample(&without, &coll, index).unwrap();
        assert_eq!(s.annotation, b.annotation);
        assert_eq!(s.depth, b.depth);
        let (mut obj, mut differ_in) = (0, 0);
        for (p, &z) in s.depth.data.iter().enumerate() {
            let differs = s.rgb.data[p * 3..p * 3 + 3] != b.rgb.data[p * 3..p * 3 + 3];
            if z > 0.0 {
                obj += 1;
                differ_in += differs as usize;
            } else {
                assert!(
                    !differs,
                    "sample {index}: pixel {p} changed outside the object"
                );
            }
        }
        assert!(
            differ_in as f64 >= 0.95 * obj as f64,
            "sample {index}: only {differ_in} of {obj} object pixels differ"
        );
        // With occluders the RGB is covered in places but the depth is not.
        let occ = QueryConfig {
            occluder_prob: 1.0,
            ..clean.clone()
        };
        let o = synth::sample(&occ, &coll, index).unwrap();
        assert_eq!(o.depth, s.depth);
        assert!(o.annotation.occlusion <= 0.3);
        occluded += (o.annotation.occlusion > 0.0) as usize;
    }
    assert!(occluded >= 12, "only {occluded} of 24 samples occluded");
}

#[test]
fn supersampled_rgb_is_aligned_with_the_depth() {
    // At 2x supersampling a crop pixel changes when any of its 2x2
    // sub-pixels is covered under the annotated camera scaled by 2: a
    // half-pixel misalignment of the 2x camera would break this.
    let coll = collection();
    let r = CpuRenderer::default();
    let cfg = QueryConfig {
        seed: 6,
        supersample: 2,
        lowres_prob: 0.0,
        blur_prob: 0.0,
        noise_max: 0.0,
        ..QueryConfig::default()
    };
    let without = QueryConfig {
        draw_object: false,
        ..cfg.clone()
    };
    for index in 0..12 {
        let s = synth::sample(&cfg, &coll, index).unwrap();
        let b = synth::sample(&without, &coll, index).unwrap();
        let a = &s.annotation;
        let cam = camera_of(a);
        let hi = PinholeCamera {
            fx: cam.fx * 2.0,
            fy: cam.fy * 2.0,
            cx: cam.cx * 2.0,
            cy: cam.cy * 2.0,
            width: a.image_size * 2,
            height: a.image_size * 2,
            ..cam
        };
        let model = coll.models.iter().find(|m| m.id == a.model_id).unwrap();
        let dh = r.depth(&model.mesh, &[hi]).unwrap().remove(0);
        let n = a.image_size as usize;
        let (mut covered, mut agree) = (0, 0);
        for p in 0..n * n {
            let (x, y) = (p % n, p / n);
            let any = (0..4).any(|k| dh.data[(2 * y + k / 2) * 2 * n + 2 * x + k % 2] > 0.0);
            let differs = s.rgb.data[p * 3..p * 3 + 3] != b.rgb.data[p * 3..p * 3 + 3];
            assert!(
                any || !differs,
                "sample {index}: pixel ({x}, {y}) changed off the object"
            );
            covered += any as usize;
            agree += (any && differs) as usize;
        }
        assert!(
            agree as f64 >= 0.95 * covered as f64,
            "sample {index}: {agree} of {covered}"
        );
    }
}

fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    for sub in ["images", "depth"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        for p in names {
            v.push((
                format!("{sub}/{}", p.file_name().unwrap().to_string_lossy()),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    v.push((
        "annotations.jsonl".into(),
        std::fs::read(dir.join("annotations.jsonl")).unwrap(),
    ));
    v
}

fn gen(
    coll: &Collection,
    cfg: &QueryConfig,
    out: &Path,
    count: usize,
    threads: usize,
) -> synth::GenReport {
    synth::generate(
        cfg,
        coll,
        &GenOptions {
            out: out.to_path_buf(),
            count,
            threads,
            progress: false,
            command_line: vec!["test".into()],
        },
    )
    .unwrap()
}

#[test]
fn same_seed_same_bytes_at_any_thread_count() {
    let coll = collection();
    let cfg = QueryConfig {
        seed: 77,
        occluder_prob: 0.4,
        negatives: true,
        ..QueryConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    gen(&coll, &cfg, &a, 18, 1);
    gen(&coll, &cfg, &b, 18, 2);
    let (fa, fb) = (files_of(&a), files_of(&b));
    assert_eq!(fa.len(), 18 * 3 + 1);
    assert!(fa == fb, "thread counts gave different files");
    // Another seed gives other images.
    let c = dir.path().join("c");
    gen(&coll, &QueryConfig { seed: 78, ..cfg }, &c, 18, 2);
    assert_ne!(files_of(&c)[0].1, fa[0].1);
}

#[test]
fn resume_after_a_kill_equals_a_clean_run() {
    let coll = collection();
    let cfg = QueryConfig {
        seed: 9,
        occluder_prob: 0.3,
        ..QueryConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let (clean, torn) = (dir.path().join("clean"), dir.path().join("torn"));
    gen(&coll, &cfg, &clean, 40, 2);
    gen(&coll, &cfg, &torn, 40, 2);
    // Kill simulation: the JSONL torn in the middle of line 31, three
    // images and one depth file of earlier lines gone, a temp file left.
    let jl = torn.join("annotations.jsonl");
    let text = std::fs::read_to_string(&jl).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let keep: usize = lines[..30].iter().map(|l| l.len() + 1).sum::<usize>() + lines[30].len() / 2;
    std::fs::write(&jl, &text.as_bytes()[..keep]).unwrap();
    for i in [3, 17, 25] {
        std::fs::remove_file(torn.join(format!("images/{i:06}.png"))).unwrap();
    }
    std::fs::remove_file(torn.join("depth/000008.png")).unwrap();
    for i in 31..40 {
        std::fs::remove_file(torn.join(format!("images/{i:06}.png"))).unwrap();
    }
    std::fs::write(torn.join("images/000035.png.tmp"), b"partial").unwrap();
    let (anns, dropped) = synth::read_annotations(&jl).unwrap();
    assert_eq!((anns.len(), dropped), (30, 1));

    let rep = gen(&coll, &cfg, &torn, 40, 2);
    assert_eq!(
        rep.resumed, 26,
        "30 complete lines minus 4 with missing files"
    );
    assert_eq!(rep.generated, 14);
    let (anns, dropped) = synth::read_annotations(&jl).unwrap();
    assert_eq!(dropped, 0);
    let idx: BTreeSet<usize> = anns.iter().map(|a| a.index).collect();
    assert_eq!(idx, (0..40).collect());
    assert_eq!(anns.len(), 40);
    assert!(
        !torn.join("images/000035.png.tmp").exists(),
        "stale temp file kept"
    );
    let (fc, ft) = (files_of(&clean), files_of(&torn));
    assert_eq!(
        fc.iter().map(|f| &f.0).collect::<Vec<_>>(),
        ft.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (c, t) in fc.iter().zip(&ft) {
        assert!(c.1 == t.1, "{} differs after resume", c.0);
    }

    // Rerunning a finished set does nothing; other settings are refused.
    let rep = gen(&coll, &cfg, &torn, 40, 1);
    assert_eq!((rep.resumed, rep.generated), (40, 0));
    let other = QueryConfig { seed: 10, ..cfg };
    let err = synth::generate(
        &other,
        &coll,
        &GenOptions {
            out: torn.clone(),
            count: 40,
            threads: 1,
            progress: false,
            command_line: vec![],
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("meta.json"), "{err}");
}

#[test]
fn cli_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let bgs = dir.path().join("bgs");
    std::fs::create_dir_all(&bgs).unwrap();
    for k in 0..2u8 {
        let img = viewdex::render::RgbImage {
            width: 50,
            height: 40,
            data: (0..50 * 40 * 3)
                .map(|i| (i as u8).wrapping_mul(k + 3))
                .collect(),
        };
        image_io::write_rgb_png(&bgs.join(format!("bg{k}.png")), &img).unwrap();
    }
    std::fs::write(bgs.join("broken.png"), b"not a png").unwrap();
    let out = dir.path().join("q");
    let root = fixtures();
    let args = [
        "gen-queries",
        root.to_str().unwrap(),
        out.to_str().unwrap(),
        "--count",
        "24",
        "--seed",
        "4",
        "--size",
        "96",
        "--categories",
        "chair,car,aeroplane",
        "--backgrounds",
        bgs.to_str().unwrap(),
        "--occluders",
        "0.5",
        "--negatives",
        "--split",
        "val",
        "--threads",
        "2",
        "--quiet",
    ];
    let o = viewdex(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("24 new"), "{stdout}");
    let text = std::fs::read_to_string(out.join("annotations.jsonl")).unwrap();
    let keys = [
        "image",
        "depth",
        "depth_scale",
        "negative_depth",
        "category",
        "model_id",
        "model_path",
        "viewpoint",
        "R",
        "t",
        "K",
        "image_size",
        "box",
        "corners_2d",
        "dims",
        "split",
    ];
    let mut per_cat = std::collections::BTreeMap::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        for k in keys {
            assert!(v.get(k).is_some(), "missing {k} in {line}");
        }
        assert_eq!(v["split"], "val");
        assert_eq!(v["image_size"], 96);
        assert_eq!(v["depth_scale"], 10000.0);
        assert_eq!(v["corners_2d"].as_array().unwrap().len(), 8);
        for k in ["azimuth", "elevation", "theta", "distance"] {
            assert!(v["viewpoint"][k].is_f64());
        }
        let img = image_io::read_rgb_png(&out.join(v["image"].as_str().unwrap())).unwrap();
        assert_eq!((img.width, img.height), (96, 96));
        let (d, scale) = image_io::read_depth_png(&out.join(v["depth"].as_str().unwrap())).unwrap();
        assert_eq!((d.width, scale), (96, 10000.0));
        assert!(out.join(v["negative_depth"].as_str().unwrap()).is_file());
        *per_cat
            .entry(v["category"].as_str().unwrap().to_string())
            .or_insert(0) += 1;
    }
    assert_eq!(per_cat.values().cloned().collect::<Vec<_>>(), vec![8, 8, 8]);
    // The consumers' typed reader (eval, demo, bench --e2e) takes every
    // record gen-queries writes, with the same values.
    let typed = viewdex::annotation::Annotations::read(&out, None).unwrap();
    assert_eq!(typed.records.len(), 24);
    for ((_, r), line) in typed.records.iter().zip(text.lines()) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(r.model_id, v["model_id"].as_str().unwrap());
        assert_eq!(r.depth.as_deref(), v["depth"].as_str());
        assert_eq!(r.intrinsics().fx, v["K"][0][0].as_f64().unwrap());
        assert_eq!(r.translation().unwrap().z, v["t"][2].as_f64().unwrap());
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["complete"], true);
    assert_eq!(meta["seed"], 4);
    assert_eq!(meta["report"]["per_category"]["chair"], 8);
    assert_eq!(meta["config"]["viewpoints"]["elevation_mean_deg"], 10.0);
    assert_eq!(meta["config"]["backgrounds_loaded"], 2);
    assert!(meta["command_line"].as_array().unwrap().len() > 5);

    // The same command again resumes (nothing to do); other flags are refused.
    let o = viewdex(&args);
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 new, 24 resumed"));
    let mut other = args.to_vec();
    other[6] = "5";
    let o = viewdex(&other);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("different settings"));
    // Bad flags exit 2.
    let o = viewdex(&[
        "gen-queries",
        root.to_str().unwrap(),
        out.to_str().unwrap(),
        "--count",
        "3",
        "--size",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let o = viewdex(&[
        "gen-queries",
        "/nonexistent/collection",
        out.to_str().unwrap(),
        "--count",
        "3",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/collection"));
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        let d = dst.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &d);
        } else {
            std::fs::copy(&p, &d).unwrap();
        }
    }
}

#[test]
fn bad_models_are_skipped_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("coll");
    copy_dir(&fixtures().join("03001627"), &root.join("03001627"));
    copy_dir(&fixtures().join("02958343"), &root.join("02958343"));
    let bad = root.join("03001627/badbad00/models");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("model_normalized.obj"), b"").unwrap();
    let worse = root.join("02958343/garbage1/models");
    std::fs::create_dir_all(&worse).unwrap();
    std::fs::write(
        worse.join("model_normalized.obj"),
        b"v 0 0 0\nv nan 1 0\nf 1 2 3\n",
    )
    .unwrap();

    let coll = Collection::load(&root, &[], &LoadOptions::default()).unwrap();
    let skipped: BTreeSet<&str> = coll.skipped.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(skipped, ["badbad00", "garbage1"].into_iter().collect());
    assert!(coll
        .skipped
        .iter()
        .all(|s| s.message.contains("model_normalized.obj")));

    let out = dir.path().join("q");
    let o = viewdex(&[
        "gen-queries",
        root.to_str().unwrap(),
        out.to_str().unwrap(),
        "--count",
        "20",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("skipped model badbad00"), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 models skipped"));
    let text = std::fs::read_to_string(out.join("annotations.jsonl")).unwrap();
    assert_eq!(text.lines().count(), 20);
    assert!(!text.contains("badbad00") && !text.contains("garbage1"));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["skipped_models"].as_array().unwrap().len(), 2);
}

/// `--lighting rich` and `--jpeg` change the look only: the same seed gives
/// the same poses, annotations and depth images as the flat look, other
/// object pixels, and the same bytes again on a second run; the default
/// stays the flat look (old seeds keep their files).
#[test]
fn rich_lighting_and_jpeg_change_the_look_not_the_labels() {
    let coll = collection();
    let flat = QueryConfig {
        seed: 91,
        negatives: true,
        ..QueryConfig::default()
    };
    assert_eq!(flat.lighting, synth::LightingMode::Flat);
    assert_eq!(flat.jpeg_prob, 0.0);
    // At their defaults the new settings stay out of meta.json, so a set
    // written before they existed still resumes (its settings compare equal).
    let meta = serde_json::to_value(&flat).unwrap();
    assert!(
        meta.get("lighting").is_none() && meta.get("jpeg_prob").is_none(),
        "{meta}"
    );
    let rich = QueryConfig {
        lighting: synth::LightingMode::Rich,
        jpeg_prob: 1.0,
        ..flat.clone()
    };
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    gen(&coll, &flat, &a, 12, 2);
    gen(&coll, &rich, &b, 12, 2);
    gen(&coll, &rich, &c, 12, 1);
    let (fa, fb) = (files_of(&a), files_of(&b));
    assert!(fb == files_of(&c), "rich look is not deterministic");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["config"]["lighting"], "rich", "{meta}");
    assert_eq!(meta["config"]["jpeg_prob"], 1.0);
    let ann = |d: &Path| {
        synth::read_annotations(&d.join("annotations.jsonl"))
            .unwrap()
            .0
    };
    let (aa, ab) = (ann(&a), ann(&b));
    let mut changed = 0;
    for (i, (x, y)) in aa.iter().zip(&ab).enumerate() {
        assert_eq!(
            (x.r, x.t, x.k, x.corners_2d),
            (y.r, y.t, y.k, y.corners_2d),
            "sample {i}"
        );
        // Depth images (the labels of the mask head and descriptor) are equal.
        let depth = |d: &Path, s: &Annotation| std::fs::read(d.join(&s.depth)).unwrap();
        assert_eq!(depth(&a, x), depth(&b, y), "sample {i} depth");
        // The object's pixels differ.
        let img = |d: &Path, s: &Annotation| image_io::read_rgb_png(&d.join(&s.image)).unwrap();
        let (z, _) = image_io::read_depth_png(&a.join(&x.depth)).unwrap();
        let (ia, ib) = (img(&a, x), img(&b, y));
        let diff: u64 = (0..z.data.len())
            .filter(|&p| z.data[p] > 0.0)
            .map(|p| {
                (0..3)
                    .map(|ch| ia.data[3 * p + ch].abs_diff(ib.data[3 * p + ch]) as u64)
                    .sum::<u64>()
            })
            .sum();
        changed += (diff > 0) as usize;
    }
    assert!(changed >= 10, "only {changed} of 12 crops look different");
    assert_ne!(fa, fb);
}

/// `--backgrounds` reads JPEG photos as well as PNG ones.
#[test]
fn jpeg_backgrounds_are_read() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/crop-000005.jpg"),
        dir.path().join("photo.jpg"),
    )
    .unwrap();
    std::fs::write(dir.path().join("broken.jpg"), b"\xff\xd8 not a jpeg").unwrap();
    let (photos, bad) = synth::background::load_photos(dir.path()).unwrap();
    assert_eq!(photos.len(), 1);
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(bad[0].contains("broken.jpg"), "{bad:?}");
}

/// The flat look's bytes are pinned: `tools/train-shipped.sh` depends on
/// its seeds giving the crops the shipped networks were trained on, so a
/// change of the default look, or of the random numbers it draws, must be
/// deliberate (update the checksum and say why in the commit).
#[test]
fn the_default_look_keeps_its_bytes() {
    let coll = collection();
    let cfg = QueryConfig {
        seed: 2026,
        occluder_prob: 0.4,
        negatives: true,
        ..QueryConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    gen(&coll, &cfg, dir.path(), 8, 2);
    let mut h = crc32fast::Hasher::new();
    // Images and depth only: the annotations name the models by absolute path.
    for (name, bytes) in files_of(dir.path()) {
        if name.starts_with("images/") || name.starts_with("depth/") {
            h.update(name.as_bytes());
            h.update(&bytes);
        }
    }
    // 00ca7a54 until the fixture models were regenerated by version 2 of the
    // generator (2026-12-18: other aeroplanes and boats); the look is unchanged.
    assert_eq!(format!("{:08x}", h.finalize()), "325807ae");
}
