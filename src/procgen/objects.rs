//! Bottles and TV monitors. A bottle's front is arbitrary (it is round or
//! symmetric); a monitor's front is its screen, facing −Y.

use super::geom::*;
use super::Builder;

/// Samples a smooth profile through (radius, height) key points.
fn profile(keys: &[[f64; 2]], per_span: usize) -> Vec<[f64; 2]> {
    let mut out = vec![keys[0]];
    for w in keys.windows(2) {
        let (a, b) = (w[0], w[1]);
        for i in 1..=per_span {
            let t = i as f64 / per_span as f64;
            // Smoothstep in radius makes shoulders round, heights stay monotone.
            let s = t * t * (3.0 - 2.0 * t);
            out.push([a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * t]);
        }
    }
    out
}

pub fn bottle(b: &mut Builder) {
    let kind = b.kind(&["wine", "beer", "water", "soda", "flask", "jug"]);
    b.variant = kind.to_string();
    let glass_c = match kind {
        "wine" => b.pick(&[[0.1, 0.3, 0.12], [0.25, 0.15, 0.05], [0.05, 0.15, 0.08]]),
        "beer" => b.pick(&[[0.35, 0.2, 0.05], [0.1, 0.35, 0.15]]),
        "water" | "soda" => b.pick(&[[0.6, 0.75, 0.85], [0.3, 0.5, 0.8], [0.75, 0.85, 0.9]]),
        "flask" => b.pick(&[[0.7, 0.5, 0.2], [0.8, 0.85, 0.85]]),
        _ => b.pick(&[[0.92, 0.92, 0.9], [0.9, 0.8, 0.3]]),
    };
    let gc = b.jitter(glass_c, 0.04);
    let glass = b.mat("glass", gc);
    let cap_c = b.pick(&[
        [0.8, 0.1, 0.1],
        [0.9, 0.9, 0.9],
        [0.1, 0.1, 0.5],
        [0.8, 0.7, 0.2],
        [0.1, 0.1, 0.1],
    ]);
    let cap = b.mat("cap", cap_c);
    let label_c = b.pick(&[
        [0.95, 0.93, 0.85],
        [0.85, 0.1, 0.1],
        [0.1, 0.2, 0.55],
        [0.95, 0.8, 0.2],
    ]);
    let label = b.mat("label", label_c);

    let (r, body_h, shoulder, neck_r, neck_l) = match kind {
        "wine" => (
            b.r(0.035, 0.04),
            b.r(0.17, 0.2),
            b.r(0.04, 0.07),
            b.r(0.013, 0.016),
            b.r(0.07, 0.09),
        ),
        "beer" => (
            b.r(0.028, 0.032),
            b.r(0.11, 0.13),
            b.r(0.05, 0.07),
            b.r(0.011, 0.013),
            b.r(0.04, 0.06),
        ),
        "water" => (
            b.r(0.03, 0.045),
            b.r(0.14, 0.2),
            b.r(0.03, 0.05),
            b.r(0.012, 0.015),
            b.r(0.01, 0.02),
        ),
        "soda" => (
            b.r(0.045, 0.055),
            b.r(0.18, 0.24),
            b.r(0.05, 0.07),
            b.r(0.012, 0.015),
            b.r(0.015, 0.025),
        ),
        "flask" => (
            b.r(0.04, 0.055),
            b.r(0.1, 0.15),
            b.r(0.02, 0.03),
            b.r(0.012, 0.016),
            b.r(0.015, 0.03),
        ),
        _ => (
            b.r(0.06, 0.08),
            b.r(0.14, 0.2),
            b.r(0.06, 0.08),
            b.r(0.02, 0.025),
            b.r(0.02, 0.03),
        ),
    };
    let heel = r * 0.92;
    let mut keys = vec![[heel, 0.0], [r, r * 0.12]];
    let waist = kind == "soda" || kind == "water" && b.chance(0.5);
    if waist {
        // A waist to grip.
        keys.push([r, body_h * 0.35]);
        keys.push([r * b.r(0.82, 0.9), body_h * 0.5]);
        keys.push([r, body_h * 0.65]);
    }
    keys.push([r, body_h]);
    let top = body_h + shoulder + neck_l;
    keys.push([neck_r, body_h + shoulder]);
    keys.push([neck_r, top]);
    let per_span = b.pick(&[2, 3, 4]);
    let pts = profile(&keys, b.seg(per_span).max(2));
    let flat = if kind == "flask" {
        b.r(0.45, 0.65)
    } else {
        1.0
    };
    let squareish = kind == "flask" || kind == "jug" && b.chance(0.5);
    let around = b.pick(&[16, 20, 24]);
    let n = b.seg(around);
    let ring = |rad: f64, z: f64| -> Vec<V3> {
        if squareish {
            let k = (n / 4).max(2);
            rounded_rect(2.0 * rad, 2.0 * rad * flat, rad * 0.45, k)
                .into_iter()
                .map(|p| [p[0], p[1], z])
                .collect()
        } else {
            ellipse(
                [0.0, 0.0, z],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                rad,
                rad * flat,
                n,
            )
        }
    };
    let rings: Vec<Vec<V3>> = pts.iter().map(|p| ring(p[0], p[1])).collect();
    b.add("body", glass, loft(rings, Cap::Flat, Cap::Flat));
    // Lip ring, cap, label.
    let nc = b.seg(16);
    b.add(
        "lip",
        glass,
        cylinder([0.0, 0.0, top - 0.006], [0.0, 0.0, top], neck_r * 1.15, nc),
    );
    let cap_h = match kind {
        "wine" => b.r(0.03, 0.06),
        "jug" => b.r(0.015, 0.025),
        _ => b.r(0.008, 0.02),
    };
    if cap_h > 0.005 {
        b.add(
            "cap",
            cap,
            cylinder(
                [0.0, 0.0, top - cap_h * 0.5],
                [0.0, 0.0, top + cap_h * 0.5],
                neck_r * 1.22,
                nc,
            ),
        );
    }
    // The label sits on a straight stretch of the body (above a waist).
    let (z0, z1) = if waist {
        (body_h * 0.67, body_h * 0.97)
    } else {
        let z0 = body_h * b.r(0.2, 0.4);
        (z0, (z0 + body_h * b.r(0.25, 0.45)).min(body_h * 0.95))
    };
    let lr = |z: f64| ring(r * 1.012, z);
    b.add(
        "label",
        label,
        loft(vec![lr(z0), lr(z1)], Cap::Flat, Cap::Flat),
    );
    if kind == "jug" && b.chance(0.6) {
        let hx = r * 0.9;
        let handle = [
            [hx * 0.5, 0.0, body_h * 0.95],
            [hx * 1.5, 0.0, body_h * 0.9],
            [hx * 1.55, 0.0, body_h * 0.5],
            [hx * 0.9, 0.0, body_h * 0.35],
        ];
        b.add("handle", glass, tube(&handle, r * 0.1, b.seg(6)));
    }
}

pub fn tvmonitor(b: &mut Builder) {
    let kind = b.kind(&["monitor", "tv", "monitor", "crt"]);
    let stand = match kind {
        "crt" => "plinth",
        "tv" => b.pick(&["feet", "pedestal", "pedestal"]),
        _ => b.pick(&["pedestal", "disc", "vfoot", "arm"]),
    };
    b.variant = format!("{kind}-{stand}");
    let aspect = match kind {
        "crt" => 4.0 / 3.0,
        "tv" => 16.0 / 9.0,
        _ => b.pick(&[4.0 / 3.0, 16.0 / 10.0, 16.0 / 9.0, 16.0 / 9.0, 21.0 / 9.0]),
    };
    let diag = match kind {
        "tv" => b.r(0.8, 1.4),
        "crt" => b.r(0.35, 0.55),
        _ => b.r(0.48, 0.8),
    };
    let sw = diag * aspect / (1.0 + aspect * aspect).sqrt();
    let sh = sw / aspect;
    let bezel = diag * b.r(0.006, 0.045) + if kind == "crt" { 0.03 } else { 0.0 };
    let w = sw + 2.0 * bezel;
    let h = sh + 2.0 * bezel * b.r(1.0, 1.4);
    let shell_c = b.pick(&[
        [0.08, 0.08, 0.08],
        [0.15, 0.15, 0.16],
        [0.85, 0.85, 0.85],
        [0.6, 0.6, 0.62],
        [0.8, 0.78, 0.7],
    ]);
    let sc = b.jitter(shell_c, 0.03);
    let shell = b.mat("bezel", sc);
    let screen_c = b.pick(&[[0.05, 0.07, 0.15], [0.02, 0.02, 0.03], [0.1, 0.15, 0.3]]);
    let screen = b.mat("screen", screen_c);
    let stand_m = if b.chance(0.5) {
        shell
    } else {
        b.mat("stand", [0.7, 0.7, 0.72])
    };
    let led = b.mat("led", [0.2, 0.8, 0.3]);

    let stand_h = match stand {
        "plinth" => 0.04,
        "feet" => b.r(0.06, 0.12),
        "arm" => b.r(0.12, 0.2),
        _ => b.r(0.08, 0.18),
    };
    let zc = stand_h + h / 2.0;
    let depth = match kind {
        "crt" => 0.05,
        _ => b.r(0.015, 0.05),
    };
    let round = if kind == "crt" { 0.02 } else { b.r(0.0, 0.015) };
    let panel_prof = rounded_rect(w, h, round.max(0.004), b.seg(4));
    let pp: Vec<[f64; 2]> = panel_prof.iter().map(|p| [p[0], p[1] + zc]).collect();
    b.add("panel", shell, extrude_xz(&pp, 0.0, depth));
    let scr: Vec<[f64; 2]> = rounded_rect(sw, sh, 0.004, b.seg(3))
        .iter()
        .map(|p| [p[0], p[1] + zc + (h - sh) / 2.0 - bezel])
        .collect();
    b.add("screen", screen, extrude_xz(&scr, -0.003, 0.002));
    b.add(
        "power_led",
        led,
        cuboid(
            [
                w / 2.0 - bezel * 0.5 - 0.01,
                -0.001,
                zc - h / 2.0 + bezel * 0.5,
            ],
            [0.006, 0.004, 0.004],
        ),
    );

    if kind == "monitor" {
        let nbtn = b.int(0, 5);
        for i in 0..nbtn {
            let x = w / 2.0 - bezel - 0.02 - i as f64 * 0.025;
            b.add(
                &format!("button_{i}"),
                led,
                cuboid(
                    [x, -0.001, zc - h / 2.0 + bezel * 0.5],
                    [0.012, 0.004, 0.005],
                ),
            );
        }
    }
    let back_y;
    if kind == "crt" {
        // The tube: tapering from the front frame to a narrow neck.
        let bd = h * b.r(0.8, 1.05);
        let k = 2;
        let rr = |y: f64, ww: f64, hh: f64, zz: f64| -> Vec<V3> {
            rounded_rect(ww, hh, 0.03, k)
                .into_iter()
                .map(|p| [p[0], y, zz + p[1]])
                .collect()
        };
        let rings = vec![
            rr(depth, w * 0.98, h * 0.98, zc),
            rr(depth + bd * 0.35, w * 0.9, h * 0.9, zc),
            rr(depth + bd, w * 0.45, h * 0.45, zc + h * 0.05),
        ];
        b.add("tube", shell, loft(rings, Cap::Flat, Cap::Flat));
        back_y = depth + bd * 0.5;
        b.add(
            "plinth",
            shell,
            cuboid(
                [0.0, back_y * 0.6, stand_h / 2.0],
                [w * 0.6, bd * 0.6, stand_h],
            ),
        );
        return;
    }
    // Optional bulge at the back (electronics).
    if b.chance(0.6) {
        let bw = w * b.r(0.5, 0.8);
        let bh = h * b.r(0.4, 0.7);
        let bd = b.r(0.02, 0.06);
        b.add(
            "back_bulge",
            shell,
            cuboid([0.0, depth + bd / 2.0, zc - h * 0.05], [bw, bd, bh]),
        );
        back_y = depth + bd;
    } else {
        back_y = depth;
    }
    let ny = back_y + 0.01;
    match stand {
        "feet" => {
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                let x = sx * w * b.r(0.3, 0.42);
                let path = [
                    [x, depth * 0.5, stand_h + 0.04],
                    [x, -0.08, 0.0],
                    [x, depth + 0.12, 0.0],
                ];
                b.add(&format!("foot_{i}"), stand_m, tube(&path, 0.012, b.seg(5)));
            }
        }
        "arm" => {
            // A clamp-style arm: a post from a small base, elbow into the back.
            let by = ny + b.r(0.1, 0.2);
            b.add(
                "base",
                stand_m,
                cuboid([0.0, by, 0.015], [0.12, 0.15, 0.03]),
            );
            b.add(
                "post",
                stand_m,
                cylinder([0.0, by, 0.0], [0.0, by, zc + h * 0.1], 0.018, b.seg(8)),
            );
            b.add(
                "arm",
                stand_m,
                tube(
                    &[[0.0, by, zc + h * 0.05], [0.0, ny - 0.01, zc]],
                    0.015,
                    b.seg(6),
                ),
            );
        }
        _ => {
            let neck_w = w * b.r(0.06, 0.14);
            let neck_top = zc - h * b.r(0.0, 0.2);
            let base_y = ny + b.r(0.0, 0.06);
            b.add(
                "neck",
                stand_m,
                cuboid_between(
                    [-neck_w / 2.0, ny - 0.01, 0.01],
                    [neck_w / 2.0, ny + 0.025, neck_top],
                ),
            );
            match stand {
                "disc" => {
                    let br = w * b.r(0.14, 0.22);
                    b.add(
                        "base",
                        stand_m,
                        cylinder([0.0, base_y, 0.0], [0.0, base_y, 0.015], br, b.seg(20)),
                    );
                }
                "vfoot" => {
                    for (i, a) in [0.6f64, -0.6].iter().enumerate() {
                        let len = w * b.r(0.2, 0.3);
                        let end = [len * a.sin(), base_y - len * a.cos(), 0.01];
                        b.add(
                            &format!("foot_{i}"),
                            stand_m,
                            tube(&[[0.0, base_y + 0.03, 0.01], end], 0.015, b.seg(5)),
                        );
                    }
                }
                _ => {
                    let bw = w * b.r(0.25, 0.45);
                    let bd = b.r(0.14, 0.24);
                    b.add(
                        "base",
                        stand_m,
                        cuboid([0.0, base_y - bd * 0.25, 0.008], [bw, bd, 0.016]),
                    );
                }
            }
        }
    }
}
