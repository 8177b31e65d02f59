//! The shipped networks (`fixtures/models`): Rust inference (tract, and ONNX
//! Runtime when its library is found) reproduces the onnxruntime-in-Python
//! outputs written at export (`*.golden.json`, input
//! x[k] = float32(2·sin(0.013·k + 0.5))), the cards match the files, and the
//! two networks fit the 20 MB budget together.

use std::path::{Path, PathBuf};

use viewdex::embed::card::ModelCard;
use viewdex::embed::{find_onnxruntime, BackendChoice, OnnxModel};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models")
}

fn check(name: &str, backend: BackendChoice, tol: f32) {
    let dir = models();
    let onnx = dir.join(format!("{name}.onnx"));
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(format!("{name}.golden.json"))).unwrap())
            .unwrap();
    let shape: Vec<usize> = g["input_shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let n: usize = shape.iter().product();
    let input: Vec<f32> = (0..n)
        .map(|k| (2.0 * (0.013 * k as f64 + 0.5).sin()) as f32)
        .collect();
    for (i, v) in g["input_first"].as_array().unwrap().iter().enumerate() {
        assert!((input[i] - v.as_f64().unwrap() as f32).abs() < 1e-6);
    }
    let model = OnnxModel::load(&onnx, backend, 2).unwrap();
    let outs = model
        .run(&input, [shape[0], shape[1], shape[2], shape[3]])
        .unwrap();
    for (oname, want) in g["outputs"].as_object().unwrap() {
        let got = outs
            .iter()
            .find(|o| &o.name == oname)
            .unwrap_or_else(|| panic!("{name}: no output {oname}"));
        let want: Vec<f32> = want["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(got.data.len(), want.len(), "{name}/{oname}");
        let worst = got
            .data
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < tol, "{name}/{oname} on {backend:?}: worst {worst}");
    }
}

#[test]
fn shipped_networks_match_their_golden_outputs_under_tract() {
    check("pose", BackendChoice::Tract, 1e-4);
    check("depth", BackendChoice::Tract, 1e-4);
}

#[test]
fn shipped_networks_match_their_golden_outputs_under_onnxruntime() {
    if find_onnxruntime().is_none() {
        assert!(
            std::env::var("VIEWDEX_REQUIRE_REAL_DATA").map_or(true, |v| v != "1"),
            "ONNX Runtime library not found (set ORT_DYLIB_PATH or VIEWDEX_PYTHON)"
        );
        eprintln!("SKIP: libonnxruntime not found");
        return;
    }
    check("pose", BackendChoice::Onnxruntime, 1e-5);
    check("depth", BackendChoice::Onnxruntime, 1e-5);
}

#[test]
fn shipped_cards_describe_the_networks_and_fit_the_budget() {
    let dir = models();
    let pose = ModelCard::load(&dir.join("pose.json")).unwrap();
    let depth = ModelCard::load(&dir.join("depth.json")).unwrap();
    assert_eq!(pose.descriptor_dim, depth.descriptor_dim);
    assert_eq!(pose.categories.len(), 12);
    assert_eq!(pose.input_size, depth.input_size);
    let total: u64 = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(total <= 20 << 20, "fixtures/models is {total} bytes");
}

/// `infer_with(.., MaskOptions)`: pose and descriptor are the crop's own; with
/// `mirror` the mask is the mean of the crop's logits and those of the mirror
/// image (crop box mirrored too), mirrored back, checked against two separate
/// one-crop runs; with a colour weight it is `colour_refine` of the crop's own.
#[test]
fn mirrored_mask_is_the_mean_of_the_crop_and_its_mirror_image() {
    use viewdex::pose::estimate::PoseNet;
    use viewdex::pose::mask::MaskOptions;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let net = PoseNet::load(&models().join("pose.onnx"), BackendChoice::Tract, 1).unwrap();
    let img =
        viewdex::render::image_io::read_photo(&root.join("fixtures/queries/images/000003.png"))
            .unwrap();
    let (w, h) = (img.width as usize, img.height as usize);
    let mut mirror = img.clone();
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (3 * (y * w + x), 3 * (y * w + w - 1 - x));
            mirror.data[a..a + 3].copy_from_slice(&img.data[b..b + 3]);
        }
    }
    // An off-centre box, so that mirroring moves it.
    let b = [3.0, 5.0, w as f64 - 9.0, h as f64 - 2.0];
    let mb = [w as f64 - b[2], b[1], w as f64 - b[0], b[3]];
    let one = net.infer(&img, b).unwrap();
    let other = net.infer(&mirror, mb).unwrap();
    let mirror = MaskOptions {
        mirror: true,
        ..MaskOptions::default()
    };
    let both = net.infer_with(&img, b, mirror).unwrap();
    assert_eq!(both.pose, one.pose);
    assert_eq!(both.descriptor, one.descriptor);
    let n = one.mask_size as usize;
    assert_eq!(n, 32);
    let (m1, m2, m) = (one.mask.unwrap(), other.mask.unwrap(), both.mask.unwrap());
    let (mut far, mut far_unmirrored) = (0.0f32, 0.0f32);
    let mut changed = 0;
    for y in 0..n {
        for x in 0..n {
            let want = 0.5 * (m1[y * n + x] + m2[y * n + n - 1 - x]);
            far = far.max((m[y * n + x] - want).abs());
            let wrong = 0.5 * (m1[y * n + x] + m2[y * n + x]);
            far_unmirrored = far_unmirrored.max((m[y * n + x] - wrong).abs());
            changed += usize::from((m[y * n + x] - m1[y * n + x]).abs() > 0.1);
        }
    }
    // The two crops are sampled from two images, the batch runs as one: a
    // few hundredths of a logit apart; not mirroring back is units apart.
    assert!(far < 0.05, "largest difference {far}");
    assert!(far_unmirrored > 1.0, "{far_unmirrored}");
    // The mirror image's mask is not the crop's mirrored: averaging does something.
    assert!(changed > 10, "{changed} logits moved");
    // With the mirror off the mask is the crop's own.
    let plain = net.infer_with(&img, b, MaskOptions::default()).unwrap();
    assert_eq!(plain.mask.as_ref(), Some(&m1));
    // With a colour weight: the crop's own mask refined by its colours, at
    // the crop's resolution, as `colour_refine` makes it from the crop.
    let colour = MaskOptions {
        colour_weight: 1.0,
        ..MaskOptions::default()
    };
    let c = net.infer_with(&img, b, colour).unwrap();
    let side = net.card.input_size;
    assert_eq!(c.mask_size, side);
    assert_eq!(c.pose, one.pose);
    let (crop, _) =
        viewdex::pose::estimate::crop(&img, b, side, viewdex::pose::estimate::CROP_MARGIN).unwrap();
    let want = viewdex::pose::mask::colour_refine(&crop, &m1, n, 1.0).unwrap();
    assert_eq!(c.mask.as_ref(), Some(&want));
    let sil = |m: &[f32], n: usize| viewdex::silhouette::from_logits(m, n).unwrap();
    assert_ne!(
        sil(&want, side as usize),
        sil(&m1, n),
        "the colours move the silhouette"
    );
    // With a cut weight: the minimum cut over the same crop and logits, as
    // `grabcut` makes it (labels ±LABEL_LOGIT at the crop's resolution).
    let cut = MaskOptions {
        colour_weight: 1.0,
        cut_weight: 2.0,
        cut_iterations: 2,
        ..MaskOptions::default()
    };
    let g = net.infer_with(&img, b, cut).unwrap();
    assert_eq!((g.mask_size, &g.pose), (side, &one.pose));
    let want = viewdex::pose::grabcut::grabcut(&crop, &m1, n, 1.0, 2.0, 2).unwrap();
    assert_eq!(g.mask.as_ref(), Some(&want));
    let l = viewdex::pose::grabcut::LABEL_LOGIT;
    assert!(want.iter().all(|v| v.abs() == l));
}
