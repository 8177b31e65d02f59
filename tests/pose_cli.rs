//! `viewdex pose` end to end with a real (untrained, fixed-seed) ONNX pose
//! network: the machinery (crop, inference, decoding, PnP, output) on a
//! rendered crop of a fixture model. Pose *accuracy* needs trained networks.

use crate::support::{fixture_index, render_crop, root, viewdex, CAR, TINY_POSE};

#[test]
fn pose_json_has_a_rotation_dims_and_viewpoint() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("car.png");
    render_crop(CAR, 96, &img);
    let o = viewdex()
        .arg("pose")
        .arg(&img)
        .arg(&img)
        .args([
            "--category",
            "car",
            "--bbox",
            "8,8,88,88",
            "--json",
            "--backend",
            "tract",
            "--pose-model",
        ])
        .arg(root().join(TINY_POSE))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let arr = v.as_array().unwrap();
    assert_eq!(arr.len(), 2);
    assert_eq!(arr[0], arr[1], "same image, same answer");
    let r: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| arr[0]["R"][i][j].as_f64().unwrap())
                .collect()
        })
        .collect();
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            assert!(
                (dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9,
                "R not orthonormal"
            );
        }
    }
    assert_eq!(arr[0]["head"], "car");
    assert_eq!(arr[0]["corners_px"].as_array().unwrap().len(), 8);
    assert!(arr[0]["viewpoint"]["azimuth"].as_f64().unwrap().is_finite());
    assert!(arr[0]["descriptor_norm"].as_f64().unwrap() > 0.0);
}

#[test]
fn pose_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("x.png");
    std::fs::write(&img, b"not a png").unwrap();
    let model = root().join(TINY_POSE);
    let cases: [(&[&str], &str); 4] = [
        (
            &["--pose-model", "/nonexistent/pose.onnx"],
            "/nonexistent/pose.onnx",
        ),
        (&["--bbox", "1,2,3"], "--bbox"),
        (&["--category", "unicorn"], "unicorn"),
        (&[], "x.png"),
    ];
    for (extra, want) in cases {
        let mut c = viewdex();
        c.arg("pose").arg(&img).args(["--backend", "tract"]);
        if !extra.contains(&"--pose-model") {
            c.arg("--pose-model").arg(&model);
        }
        let o = c.args(extra).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
    }
}

#[test]
fn jpeg_photos_are_read_like_pngs_and_bad_files_are_named() {
    use viewdex::render::image_io::{read_photo, read_rgb_png};
    let data = root().join("tests/data");
    let png = read_rgb_png(&root().join("fixtures/queries/images/000005.png")).unwrap();
    // The same crop saved as JPEG (PIL, quality 92) in colour and in grey.
    let jpg = read_photo(&data.join("crop-000005.jpg")).unwrap();
    assert_eq!((jpg.width, jpg.height), (png.width, png.height));
    let diff: f64 = jpg
        .data
        .iter()
        .zip(&png.data)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum::<f64>()
        / png.data.len() as f64;
    assert!(diff < 6.0, "mean |JPEG − PNG| = {diff}");
    let grey = read_photo(&data.join("crop-000005-grey.jpg")).unwrap();
    assert_eq!(grey.data.len(), png.data.len());
    assert!(grey.data.chunks(3).all(|p| p[0] == p[1] && p[1] == p[2]));
    // PNGs go through the PNG reader.
    let p2 = read_photo(&root().join("fixtures/queries/images/000005.png")).unwrap();
    assert_eq!(p2.data, png.data);
    // Neither PNG nor JPEG, and a truncated JPEG: errors that name the file.
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("notes.jpg");
    std::fs::write(&bad, b"hello").unwrap();
    let e = read_photo(&bad).unwrap_err().to_string();
    assert!(
        e.contains("notes.jpg") && e.contains("not a PNG or JPEG"),
        "{e}"
    );
    let cut = tmp.path().join("cut.jpg");
    let bytes = std::fs::read(data.join("crop-000005.jpg")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let e = read_photo(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.jpg"), "{e}");
    // A JPEG crop through `viewdex pose`.
    let o = viewdex()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("pose")
        .arg(data.join("crop-000005.jpg"))
        .args([
            "--framed",
            "--category",
            "car",
            "--json",
            "--backend",
            "tract",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn pose_honours_the_principal_point() {
    let crop = root().join("fixtures/queries/images/000005.png");
    let t = |extra: &[&str]| -> Vec<f64> {
        let o = viewdex()
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg("pose")
            .arg(&crop)
            .args([
                "--framed",
                "--category",
                "car",
                "--json",
                "--backend",
                "tract",
            ])
            .args(["--focal", "200"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v[0]["t"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let centred = t(&[]);
    let same = t(&["--principal", "32,32"]);
    let moved = t(&["--principal", "10,50"]);
    // The default principal point is the image centre (64 px crop).
    for (a, b) in centred.iter().zip(&same) {
        assert!((a - b).abs() < 1e-9, "{centred:?} vs {same:?}");
    }
    // Moving it 22 px left and 18 px down moves the object right (+x) and up (−y) in the camera.
    assert!(moved[0] > centred[0] + 1e-3, "{moved:?} vs {centred:?}");
    assert!(moved[1] < centred[1] - 1e-3, "{moved:?} vs {centred:?}");
}

#[test]
fn extreme_boxes_and_cameras_are_refused_naming_the_flag() {
    // Each of these once ran for minutes (a sub-pixel box scales the crop by
    // ~1e300 and PnP's sums overflow into an endless decomposition) or
    // panicked (a box reaching 1e300 px overflowed the crop's pixel index).
    let crop = root().join("fixtures/queries/images/000005.png");
    let cases: [(&[&str], &[&str]); 7] = [
        (
            &["--bbox", "0,0,1e-300,1e-300"],
            &["--bbox for", "000005.png", "sides must be at least 1 pixel"],
        ),
        (
            &["--bbox=-1e300,0,1e300,5"],
            &[
                "--bbox for",
                "reaches more than 10 image sizes beyond the 64×64 image",
            ],
        ),
        (
            &["--bbox", "100,100,200,200"],
            &["--bbox for", "does not overlap the 64×64 image"],
        ),
        (
            &["--focal", "1e300"],
            &[
                "--focal for",
                "fx=1e300: expected a focal length from 0.64 to 64000 pixels",
            ],
        ),
        (&["--focal", "1e-300"], &["--focal for", "fx=1e-300"]),
        (
            &["--principal", "1e300,32"],
            &[
                "--principal for",
                "cx=1e300: the principal point lies more than",
            ],
        ),
        (
            &["--principal", "32,-1e300"],
            &["--principal for", "cy=-1e300"],
        ),
    ];
    // A small index for `query` (one category, 4 viewpoints, the untrained
    // test networks).
    let dir = tempfile::tempdir().unwrap();
    let idx = dir.path().join("idx");
    fixture_index(&idx, "az=90,el=0", "car");
    for (extra, want) in cases {
        for sub in ["pose", "query"] {
            let mut c = viewdex();
            c.current_dir(root()).arg(sub).arg(&crop);
            if sub == "query" {
                c.arg("-i").arg(&idx);
            }
            let o = c
                .args(["--backend", "tract", "--pose-model"])
                .arg(root().join(TINY_POSE))
                .args(extra)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{sub} {extra:?}: {err}");
            assert!(!err.contains("panicked"), "{sub} {extra:?}: {err}");
            for w in want {
                assert!(err.contains(w), "{sub} {extra:?}: want {w:?} in {err}");
            }
        }
    }
}
