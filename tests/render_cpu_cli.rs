//! `viewdex render` end to end: OBJ in, PNG out, errors exit 2.

use std::path::Path;

use viewdex::render::image_io;

use crate::support::run as viewdex;

fn write_obj(path: &Path) {
    // A unit box in the canonical frame with a bump on its front (−Y).
    let mut s = String::new();
    let mut n = 0;
    for (mn, mx) in [
        ([-0.5f32, -0.3, -0.4], [0.5f32, 0.3, 0.4]),
        ([-0.1, -0.5, -0.1], [0.1, -0.3, 0.1]),
    ] {
        let c = |x: usize, y: usize, z: usize| {
            [
                if x == 1 { mx[0] } else { mn[0] },
                if y == 1 { mx[1] } else { mn[1] },
                if z == 1 { mx[2] } else { mn[2] },
            ]
        };
        let faces = [
            [c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1)],
            [c(0, 0, 0), c(0, 0, 1), c(0, 1, 1), c(0, 1, 0)],
            [c(0, 1, 0), c(0, 1, 1), c(1, 1, 1), c(1, 1, 0)],
            [c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)],
            [c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)],
            [c(0, 0, 0), c(0, 1, 0), c(1, 1, 0), c(1, 0, 0)],
        ];
        for q in faces {
            for p in q {
                s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
            }
            s += &format!(
                "f {} {} {}\nf {} {} {}\n",
                n + 1,
                n + 2,
                n + 3,
                n + 1,
                n + 3,
                n + 4
            );
            n += 4;
        }
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn renders_depth_rgb_and_grid() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("box.obj");
    write_obj(&obj);
    let o = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let objs = obj.to_str().unwrap();
    let canon = ["--up", "+z", "--front", "-y"];

    let mut a = vec![
        "render",
        objs,
        "--azimuth",
        "0",
        "--elevation",
        "0",
        "--size",
        "64",
        "-o",
    ];
    let out = o("d.png");
    a.push(&out);
    a.extend_from_slice(&canon);
    let r = viewdex(&a);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (d, scale) = image_io::read_depth_png(Path::new(&out)).unwrap();
    assert_eq!((d.width, d.height, scale), (64, 64, 10000.0));
    // Normalised: centred on its box (y −0.5..0.3), so the bump front is at
    // y = −0.4 and depth 3 − 0.4.
    let centre = d.data[32 * 64 + 32];
    assert!((centre - 2.6).abs() < 1e-3, "{centre}");

    let out = o("rgb.png");
    let r = viewdex(&[
        "render",
        objs,
        "--azimuth",
        "-30",
        "--elevation",
        "20",
        "--mode",
        "rgb",
        "--background",
        "10,20,30",
        "--up",
        "z",
        "--front",
        "-y",
        "-o",
        &out,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let img = image_io::read_rgb_png(Path::new(&out)).unwrap();
    assert_eq!((img.width, img.height), (128, 128));
    assert_eq!(&img.data[..3], &[10, 20, 30]);

    let out = o("sheet.png");
    let r = viewdex(&[
        "render",
        objs,
        "--grid",
        "--grid-spec",
        "az=90,el=0:30:30",
        "--size",
        "32",
        "--depth-vis",
        "-o",
        &out,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let sheet = image_io::read_rgb_png(Path::new(&out)).unwrap();
    assert_eq!((sheet.width, sheet.height), (4 * 32 + 3 * 2, 2 * 32 + 2));
}

#[test]
fn errors_exit_2_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("box.obj");
    write_obj(&obj);
    let out = dir.path().join("x.png");
    let (objs, outs) = (obj.to_str().unwrap(), out.to_str().unwrap());
    let cases: [(&[&str], &str); 4] = [
        (
            &["render", objs, "--grid", "--grid-spec", "az=0", "-o", outs],
            "az=0",
        ),
        (
            &[
                "render",
                "/nonexistent/m.obj",
                "--azimuth",
                "0",
                "--elevation",
                "0",
                "-o",
                outs,
            ],
            "/nonexistent/m.obj",
        ),
        (
            &[
                "render",
                objs,
                "--azimuth",
                "0",
                "--elevation",
                "0",
                "--distance",
                "0.2",
                "-o",
                outs,
            ],
            "box.obj",
        ),
        (
            &[
                "render",
                objs,
                "--azimuth",
                "0",
                "--elevation",
                "0",
                "--distance",
                "9",
                "-o",
                outs,
            ],
            "6.5535",
        ),
    ];
    for (args, want) in cases {
        let r = viewdex(args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

#[test]
fn renderer_gpu_renders_or_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("box.obj");
    write_obj(&obj);
    let out = dir.path().join("x.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args([
            "render",
            obj.to_str().unwrap(),
            "--azimuth",
            "0",
            "--elevation",
            "0",
            "--renderer",
            "gpu",
            "-o",
        ])
        .arg(&out)
        .env("NODEVICE_SELECT", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    match o.status.code() {
        Some(0) => assert!(out.is_file()),
        // No adapter on this machine: a clear message and exit 2, never a panic.
        Some(2) => {
            assert!(
                std::env::var("VIEWDEX_REQUIRE_GPU").map_or(true, |v| v != "1"),
                "{stderr}"
            );
            assert!(stderr.contains("gpu"), "{stderr}");
        }
        c => panic!("unexpected exit {c:?}: {stderr}"),
    }
}
