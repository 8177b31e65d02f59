//! Rust inference against onnxruntime-in-Python golden outputs
//! (`tests/data/tiny_cnn_golden.json`, made by `tools/make_test_onnx.py`).
//!
//! tract always runs. ONNX Runtime runs when its library is found (see
//! `viewdex::embed::find_onnxruntime`); with `VIEWDEX_REQUIRE_REAL_DATA=1`
//! (CI) not finding it is a failure.

use viewdex::embed::{find_onnxruntime, BackendChoice, BackendKind, OnnxModel};

fn data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn golden() -> (Vec<f32>, [usize; 4], Vec<f32>, Vec<f32>) {
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data("tiny_cnn_golden.json")).unwrap()).unwrap();
    let shape: Vec<usize> = g["input_shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let shape = [shape[0], shape[1], shape[2], shape[3]];
    let n: usize = shape.iter().product();
    // The same input formula as tools/make_test_onnx.py, in float64 then cast.
    let input: Vec<f32> = (0..n)
        .map(|i| ((i as f64 * 0.37).sin() * 0.8) as f32)
        .collect();
    let f = |k: &str| {
        g[k].as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect::<Vec<f32>>()
    };
    (input, shape, f("features"), f("output"))
}

fn check(model: &OnnxModel, tol: f32) {
    let (input, shape, features, output) = golden();
    let outs = model.run(&input, shape).unwrap();
    let get = |name: &str| outs.iter().find(|o| o.name == name).unwrap();
    assert_eq!(get("features").shape, vec![3, 8]);
    assert_eq!(get("output").shape, vec![3, 5]);
    for (want, got) in [
        (&features, &get("features").data),
        (&output, &get("output").data),
    ] {
        let max = want
            .iter()
            .zip(got.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        println!(
            "{}: max |Δ| vs onnxruntime-python = {max:e}",
            model.backend()
        );
        assert!(max <= tol, "{}: max difference {max}", model.backend());
    }
    // A batch of one equals the first row of the batch of three.
    let one = model
        .run(&input[..input.len() / 3], [1, 3, 16, 16])
        .unwrap();
    let o = one.iter().find(|o| o.name == "output").unwrap();
    for (got, want) in o.data.iter().zip(&output[..5]) {
        assert!((got - want).abs() <= tol);
    }
}

#[test]
fn tract_matches_onnxruntime_python() {
    let m = OnnxModel::load(&data("tiny_cnn.onnx"), BackendChoice::Tract, 2).unwrap();
    assert_eq!(m.backend(), BackendKind::Tract);
    check(&m, 1e-5);
}

#[test]
fn onnxruntime_matches_onnxruntime_python() {
    if find_onnxruntime().is_none() {
        assert!(
            std::env::var("VIEWDEX_REQUIRE_REAL_DATA").map_or(true, |v| v != "1"),
            "ONNX Runtime library not found (set ORT_DYLIB_PATH or VIEWDEX_PYTHON)"
        );
        eprintln!("SKIP onnxruntime golden test: libonnxruntime.so not found");
        return;
    }
    let m = OnnxModel::load(&data("tiny_cnn.onnx"), BackendChoice::Onnxruntime, 2).unwrap();
    assert_eq!(m.backend(), BackendKind::OnnxRuntime);
    check(&m, 1e-6);
}

#[test]
fn broken_model_file_is_a_named_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.onnx");
    std::fs::write(&p, b"this is not a protobuf").unwrap();
    let e = OnnxModel::load(&p, BackendChoice::Tract, 1)
        .err()
        .expect("must fail");
    assert!(e.to_string().contains("broken.onnx"), "{e}");
    let m = OnnxModel::load(&data("tiny_cnn.onnx"), BackendChoice::Tract, 1).unwrap();
    let e = m.run(&[0.0; 10], [1, 3, 16, 16]).unwrap_err();
    assert!(e.to_string().contains("768"), "{e}");
}
