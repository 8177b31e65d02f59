//! Chairs, sofas and dining tables. Front (the side you sit from) is −Y;
//! tables have no front and are generated symmetric.

use super::geom::*;
use super::Builder;

/// A leg from the floor point `foot` up to `top`, square or round.
fn leg(b: &Builder, foot: V3, top: V3, t: f64, round: bool, taper: f64) -> Solid {
    if round {
        frustum(foot, top, t * 0.5 * taper, t * 0.5, b.seg(10))
    } else {
        let (u, v) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let sq = |c: V3, s: f64| {
            vec![
                add(c, add(scale(u, -s), scale(v, -s))),
                add(c, add(scale(u, s), scale(v, -s))),
                add(c, add(scale(u, s), scale(v, s))),
                add(c, add(scale(u, -s), scale(v, s))),
            ]
        };
        loft(
            vec![sq(foot, t * 0.5 * taper), sq(top, t * 0.5)],
            Cap::Flat,
            Cap::Flat,
        )
    }
}

/// A slab in the x–y plane (seat, table top): rect, rounded or round/oval.
fn slab(b: &Builder, c: V3, w: f64, d: f64, t: f64, shape: &str) -> Solid {
    match shape {
        "round" => loft(
            vec![
                ellipse(
                    [c[0], c[1], c[2] - t / 2.0],
                    [1.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0],
                    w / 2.0,
                    d / 2.0,
                    b.seg(24),
                ),
                ellipse(
                    [c[0], c[1], c[2] + t / 2.0],
                    [1.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0],
                    w / 2.0,
                    d / 2.0,
                    b.seg(24),
                ),
            ],
            Cap::Flat,
            Cap::Flat,
        ),
        "rounded" => extrude(
            &rounded_rect(w, d, 0.2 * w.min(d), b.seg(4)),
            [c[0], c[1], c[2] - t / 2.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            t,
        ),
        // Square slabs get softened front and back edges (x-aligned bevels).
        _ => soft_box(
            [c[0] - w / 2.0, c[1] - d / 2.0, c[2] - t / 2.0],
            [c[0] + w / 2.0, c[1] + d / 2.0, c[2] + t / 2.0],
            0.3 * t,
            b.seg(3),
        ),
    }
}

pub fn chair(b: &mut Builder) {
    let base = b.kind(&["legs", "pedestal", "legs", "sled", "legs", "pedestal"]);
    let back = b.pick(&["solid", "vertical_slats", "horizontal_slats", "padded"]);
    let seat_shape = b.pick(&["square", "square", "rounded", "round"]);
    let arms = b.chance(0.4) || base == "pedestal" && b.chance(0.5);
    b.variant = format!(
        "{base}-{back}-{seat_shape}{}",
        if arms { "-arms" } else { "" }
    );
    let wood = b.pick(&[
        [0.55, 0.35, 0.18],
        [0.35, 0.2, 0.1],
        [0.75, 0.6, 0.4],
        [0.1, 0.1, 0.1],
        [0.9, 0.9, 0.9],
    ]);
    let frame_c = b.jitter(wood, 0.04);
    let frame = b.mat("frame", frame_c);
    let fabric_c = b.pick(&[
        [0.6, 0.1, 0.1],
        [0.15, 0.2, 0.45],
        [0.2, 0.2, 0.2],
        [0.7, 0.65, 0.55],
        [0.2, 0.45, 0.3],
    ]);
    let cushion = if back == "padded" || b.chance(0.4) {
        let fc = b.jitter(fabric_c, 0.05);
        b.mat("cushion", fc)
    } else {
        let sc = b.jitter(frame_c, 0.08);
        b.mat("seat", sc)
    };
    let metal = b.mat("metal", [0.7, 0.7, 0.72]);

    let sh = b.r(0.42, 0.48);
    let sw = b.r(0.4, 0.55);
    let sd = b.r(0.4, 0.5);
    let st = b.r(0.03, 0.08);
    let seat_top = sh;
    let sc = [0.0, 0.0, seat_top - st / 2.0];
    let seat_shape = if base == "pedestal" && seat_shape == "round" {
        "rounded"
    } else {
        seat_shape
    };
    b.add("seat", cushion, slab(b, sc, sw, sd, st, seat_shape));
    let lt = b.r(0.03, 0.055);
    match base {
        "legs" => {
            let round = b.chance(0.5);
            let splay = b.r(0.0, 0.05);
            let taper = b.r(0.6, 1.0);
            let (ix, iy) = (sw / 2.0 - lt * 0.8, sd / 2.0 - lt * 0.8);
            for (i, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
                .iter()
                .enumerate()
            {
                let top = [sx * ix, sy * iy, seat_top - st];
                let foot = [sx * (ix + splay), sy * (iy + splay), 0.012];
                b.add(
                    &format!("leg_{i}"),
                    frame,
                    leg(b, foot, top, lt, round, taper),
                );
                let glide = b.mat("glide", [0.1, 0.1, 0.1]);
                b.add(
                    &format!("glide_{i}"),
                    glide,
                    cylinder([foot[0], foot[1], 0.0], foot, lt * 0.45 * taper, b.seg(6)),
                );
            }
            if b.chance(0.5) {
                let z = b.r(0.1, 0.2);
                for (i, sx) in [1.0, -1.0].iter().enumerate() {
                    b.add(
                        &format!("stretcher_{i}"),
                        frame,
                        cuboid(
                            [sx * (ix + splay * 0.6), 0.0, z],
                            [lt * 0.6, 2.0 * iy, lt * 0.6],
                        ),
                    );
                }
            }
        }
        "pedestal" => {
            let n = b.seg(10);
            let col_r = b.r(0.025, 0.04);
            b.add(
                "column",
                metal,
                cylinder([0.0, 0.0, 0.1], [0.0, 0.0, seat_top - st], col_r, n),
            );
            b.add(
                "mechanism",
                frame,
                cuboid([0.0, 0.0, seat_top - st - 0.03], [0.2, 0.2, 0.06]),
            );
            let arms_n = b.pick(&[4usize, 5, 5]);
            let reach = b.r(0.28, 0.34);
            let caster = b.mat("caster", [0.08, 0.08, 0.08]);
            for k in 0..arms_n {
                let a = std::f64::consts::TAU * k as f64 / arms_n as f64 + 0.3;
                let end = [reach * a.cos(), reach * a.sin(), 0.07];
                b.add(
                    &format!("star_{k}"),
                    frame,
                    tube(&[[0.0, 0.0, 0.1], end], 0.02, b.seg(5)),
                );
                b.add(
                    &format!("caster_{k}"),
                    caster,
                    ellipsoid(
                        [end[0], end[1], 0.03],
                        [0.025, 0.03, 0.03],
                        b.seg(8),
                        b.seg(4),
                    ),
                );
            }
        }
        _ => {
            // Sled: two bent tube runners.
            let n = b.seg(6);
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                let x = sx * (sw / 2.0 - 0.03);
                let path = [
                    [x, -sd / 2.0 + 0.02, seat_top - st],
                    [x, -sd / 2.0 - 0.02, 0.02],
                    [x, sd / 2.0 + 0.02, 0.02],
                    [x, sd / 2.0, seat_top - st],
                ];
                b.add(&format!("runner_{i}"), metal, tube(&path, 0.012, n));
            }
        }
    }
    // Back, tilted backwards about the seat's rear edge.
    let bh = b.r(0.35, 0.6);
    let tilt = -b.r(0.05, 0.25);
    let by = sd / 2.0 - 0.02;
    let bt = b.r(0.02, 0.04);
    let pivot = [0.0, by, seat_top];
    let bw = if seat_shape == "round" { sw * 0.8 } else { sw };
    let tilted = |s: Solid| s.rotate(pivot, [1.0, 0.0, 0.0], tilt);
    match back {
        "solid" | "padded" => {
            let thick = if back == "padded" { b.r(0.06, 0.1) } else { bt };
            let shape = if b.chance(0.5) { "rounded" } else { "square" };
            let panel = slab(
                b,
                [0.0, 0.0, 0.0],
                bw,
                bh * if back == "padded" { 0.9 } else { 0.6 },
                thick,
                shape,
            )
            .rotate([0.0; 3], [1.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
            let zc = seat_top
                + if back == "padded" {
                    bh * 0.5
                } else {
                    bh * 0.65
                };
            b.add("back", cushion, tilted(panel.translate([0.0, by, zc])));
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                b.add(
                    &format!("back_post_{i}"),
                    frame,
                    tilted(cuboid(
                        [sx * (bw / 2.0 - 0.02), by + 0.01, seat_top + bh * 0.5],
                        [0.035, 0.03, bh],
                    )),
                );
            }
        }
        "vertical_slats" => {
            let n = b.int(3, 6);
            let rail_h = b.r(0.05, 0.1);
            b.add(
                "top_rail",
                frame,
                tilted(cuboid(
                    [0.0, by, seat_top + bh - rail_h / 2.0],
                    [bw, bt, rail_h],
                )),
            );
            for i in 0..n {
                let x = -bw / 2.0 + bw * (i as f64 + 0.5) / n as f64;
                b.add(
                    &format!("slat_{i}"),
                    frame,
                    tilted(cuboid(
                        [x, by, seat_top + (bh - rail_h) / 2.0],
                        [bw / n as f64 * 0.4, bt * 0.8, bh - rail_h],
                    )),
                );
            }
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                b.add(
                    &format!("back_post_{i}"),
                    frame,
                    tilted(cuboid(
                        [sx * (bw / 2.0 - 0.015), by, seat_top + bh / 2.0],
                        [0.035, 0.035, bh],
                    )),
                );
            }
        }
        _ => {
            let n = b.int(2, 4);
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                b.add(
                    &format!("back_post_{i}"),
                    frame,
                    tilted(cuboid(
                        [sx * (bw / 2.0 - 0.015), by, seat_top + bh / 2.0],
                        [0.035, 0.035, bh],
                    )),
                );
            }
            let sl = b.r(0.05, 0.09);
            for i in 0..n {
                let z = seat_top + bh - sl / 2.0 - i as f64 * (bh * 0.7 / n as f64);
                b.add(
                    &format!("slat_{i}"),
                    frame,
                    tilted(cuboid([0.0, by, z], [bw - 0.03, bt, sl])),
                );
            }
        }
    }
    if arms {
        let ah = b.r(0.18, 0.26);
        let aw = b.r(0.04, 0.07);
        let ax = sw / 2.0 + aw * 0.3;
        let arm = cuboid([ax, 0.0, seat_top + ah], [aw, sd * 0.85, 0.03]);
        b.add_pair("armrest", cushion, arm);
        b.add_pair(
            "arm_support",
            frame,
            cuboid(
                [ax, -sd * 0.3, seat_top + ah / 2.0 - st / 2.0],
                [0.03, 0.03, ah + st],
            ),
        );
    }
}

pub fn sofa(b: &mut Builder) {
    let seats = b.kind(&[2usize, 3, 2, 4, 3]);
    let arms = b.pick(&["box", "box", "rolled", "none"]);
    let l_shape = b.chance(0.25);
    b.variant = format!("{seats}seat-{arms}{}", if l_shape { "-L" } else { "" });
    let fab = b.pick(&[
        [0.55, 0.5, 0.45],
        [0.2, 0.25, 0.4],
        [0.6, 0.15, 0.12],
        [0.25, 0.25, 0.25],
        [0.3, 0.45, 0.3],
        [0.8, 0.75, 0.65],
        [0.35, 0.22, 0.12],
    ]);
    let fabric_c = b.jitter(fab, 0.05);
    let fabric = b.mat("upholstery", fabric_c);
    let cc = b.jitter(fabric_c, 0.06);
    let cush = b.mat("cushion", cc);
    let wood = b.mat("legs", [0.25, 0.15, 0.08]);

    let sw = b.r(0.55, 0.72);
    let depth = b.r(0.8, 1.0);
    let arm_w = if arms == "none" { 0.0 } else { b.r(0.1, 0.25) };
    let inner = sw * seats as f64;
    let width = inner + 2.0 * arm_w;
    let leg_h = b.r(0.03, 0.15);
    let base_top = b.r(0.28, 0.34);
    let cush_t = b.r(0.1, 0.16);
    let seat_top = base_top + cush_t;
    let back_h = b.r(0.72, 0.95);
    let back_t = b.r(0.15, 0.25);
    let (y0, y1) = (-depth / 2.0, depth / 2.0);
    let k = b.seg(3);
    let soft = b.r(0.02, 0.06);
    b.add(
        "base",
        fabric,
        soft_box(
            [-width / 2.0, y0, leg_h],
            [width / 2.0, y1, base_top],
            0.02,
            k,
        ),
    );
    b.add(
        "back_frame",
        fabric,
        soft_box(
            [-width / 2.0 + arm_w * 0.5, y1 - back_t, base_top - 0.01],
            [width / 2.0 - arm_w * 0.5, y1, back_h],
            soft,
            k,
        ),
    );
    let gap = 0.01;
    for i in 0..seats {
        let xa = -inner / 2.0 + i as f64 * sw + gap;
        let xb = xa + sw - 2.0 * gap;
        b.add(
            &format!("seat_cushion_{i}"),
            cush,
            soft_box(
                [xa, y0 + 0.02, base_top],
                [xb, y1 - back_t, seat_top],
                soft,
                k,
            ),
        );
        let bt = b.r(0.1, 0.16);
        let bc = soft_box(
            [xa, y1 - back_t - bt, seat_top],
            [xb, y1 - back_t + 0.02, back_h - 0.05],
            soft * 1.5,
            k,
        )
        .rotate([0.0, y1 - back_t, seat_top], [1.0, 0.0, 0.0], -0.12);
        b.add(&format!("back_cushion_{i}"), cush, bc);
    }
    let arm_h = b.r(0.55, 0.68);
    match arms {
        "box" => b.add_pair(
            "arm",
            fabric,
            soft_box([inner / 2.0, y0, leg_h], [width / 2.0, y1, arm_h], soft, k),
        ),
        "rolled" => {
            let r = arm_w * 0.65;
            let prof = rounded_rect(arm_w, arm_h - leg_h, r, b.seg(4));
            let prof: Vec<[f64; 2]> = prof
                .into_iter()
                .map(|p| {
                    [
                        p[0] + inner / 2.0 + arm_w / 2.0,
                        p[1] + (arm_h + leg_h) / 2.0,
                    ]
                })
                .collect();
            b.add_pair("arm", fabric, extrude_xz(&prof, y0, y1));
        }
        _ => {}
    }
    if l_shape {
        // A chaise: one end's seat extends forwards.
        let ext = b.r(0.6, 0.9);
        let xa = inner / 2.0 - sw;
        b.add(
            "chaise_base",
            fabric,
            cuboid_between([xa, y0 - ext, leg_h], [width / 2.0, y0 + 0.01, base_top]),
        );
        b.add(
            "chaise_cushion",
            cush,
            soft_box(
                [xa + gap, y0 - ext + 0.02, base_top],
                [inner / 2.0 - gap, y0 + 0.02, seat_top],
                soft,
                k,
            ),
        );
        if arms != "none" {
            b.add(
                "chaise_arm",
                fabric,
                cuboid_between([inner / 2.0, y0 - ext, leg_h], [width / 2.0, y0, arm_h]),
            );
        }
        for (i, (x, y)) in [
            (xa + 0.05, y0 - ext + 0.05),
            (width / 2.0 - 0.05, y0 - ext + 0.05),
        ]
        .iter()
        .enumerate()
        {
            b.add(
                &format!("chaise_leg_{i}"),
                wood,
                leg(b, [*x, *y, 0.0], [*x, *y, leg_h + 0.01], 0.05, true, 0.8),
            );
        }
    }
    let lx = width / 2.0 - 0.06;
    let ly = depth / 2.0 - 0.06;
    let round = b.chance(0.5);
    for (i, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
        .iter()
        .enumerate()
    {
        let p = [sx * lx, sy * ly, 0.0];
        b.add(
            &format!("leg_{i}"),
            wood,
            leg(b, p, [p[0], p[1], leg_h + 0.01], 0.05, round, 0.8),
        );
    }
    if b.chance(0.5) {
        let pc = b.pick(&[[0.85, 0.8, 0.6], [0.6, 0.2, 0.2], [0.2, 0.3, 0.5]]);
        let pm = b.mat("pillow", pc);
        let x = inner / 2.0 - 0.25;
        let ph = (back_h - seat_top - 0.12).clamp(0.15, 0.34);
        let pillow = cuboid(
            [x, y1 - back_t - 0.2, seat_top + ph * 0.55],
            [ph * 1.1, 0.12, ph],
        )
        .rotate(
            [x, y1 - back_t - 0.2, seat_top + ph * 0.55],
            [0.0, 1.0, 0.0],
            0.3,
        );
        b.add_pair("pillow", pm, pillow);
    }
}

pub fn table(b: &mut Builder) {
    let top_shape = b.kind(&["rect", "round", "rect", "oval"]);
    let base = match top_shape {
        "round" => b.pick(&["legs", "pedestal", "pedestal"]),
        _ => b.pick(&["legs", "legs", "trestle", "pedestal"]),
    };
    b.variant = format!("{top_shape}-{base}");
    let wood = b.pick(&[
        [0.55, 0.35, 0.18],
        [0.35, 0.2, 0.1],
        [0.75, 0.6, 0.4],
        [0.9, 0.9, 0.88],
        [0.15, 0.15, 0.15],
    ]);
    let top_c = b.jitter(wood, 0.04);
    let top_m = b.mat("top", top_c);
    let lc = if b.chance(0.6) {
        b.jitter(top_c, 0.05)
    } else {
        b.pick(&[[0.1, 0.1, 0.1], [0.7, 0.7, 0.72]])
    };
    let leg_m = b.mat("legs", lc);

    let glide = b.mat("glide", [0.1, 0.1, 0.1]);
    let base_m = b.mat("base", [0.22, 0.22, 0.23]);
    let h = b.r(0.72, 0.77);
    let tt = b.r(0.025, 0.06);
    let (w, d) = match top_shape {
        "round" => {
            let s = b.r(0.8, 1.3);
            (s, s)
        }
        "oval" => (b.r(1.5, 2.2), b.r(0.9, 1.1)),
        _ => (b.r(1.2, 2.2), b.r(0.75, 1.0)),
    };
    let shape = match top_shape {
        "round" | "oval" => "round",
        _ => {
            if b.chance(0.3) {
                "rounded"
            } else {
                "rect"
            }
        }
    };
    b.add(
        "top",
        top_m,
        slab(b, [0.0, 0.0, h - tt / 2.0], w, d, tt, shape),
    );
    let under = h - tt;
    match base {
        "legs" => {
            let lt = b.r(0.04, 0.08);
            let round = b.chance(0.5);
            let taper = b.r(0.55, 1.0);
            let inset = if shape == "round" { 0.3 } else { 0.08 };
            let (ix, iy) = if shape == "round" {
                (w / 2.0 * 0.62, d / 2.0 * 0.62)
            } else {
                (w / 2.0 - inset - lt / 2.0, d / 2.0 - inset - lt / 2.0)
            };
            for (i, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
                .iter()
                .enumerate()
            {
                b.add(
                    &format!("leg_{i}"),
                    leg_m,
                    leg(
                        b,
                        [sx * ix, sy * iy, 0.012],
                        [sx * ix, sy * iy, under],
                        lt,
                        round,
                        taper,
                    ),
                );
                b.add(
                    &format!("glide_{i}"),
                    glide,
                    cylinder(
                        [sx * ix, sy * iy, 0.0],
                        [sx * ix, sy * iy, 0.012],
                        lt * 0.45 * taper,
                        b.seg(6),
                    ),
                );
            }
            if b.chance(0.6) {
                let ah = b.r(0.06, 0.12);
                let at = 0.02;
                b.add_pair(
                    "apron_side",
                    leg_m,
                    cuboid([ix, 0.0, under - ah / 2.0], [at, 2.0 * iy, ah]),
                );
                b.add(
                    "apron_front",
                    leg_m,
                    cuboid([0.0, -iy, under - ah / 2.0], [2.0 * ix, at, ah]),
                );
                b.add(
                    "apron_back",
                    leg_m,
                    cuboid([0.0, iy, under - ah / 2.0], [2.0 * ix, at, ah]),
                );
            }
        }
        "pedestal" => {
            let n = b.seg(12);
            let cr = b.r(0.04, 0.1);
            let style = b.pick(&["disc", "feet"]);
            if top_shape == "round" || w < 1.5 {
                let flare = cr * b.r(1.0, 1.6);
                b.add(
                    "column",
                    leg_m,
                    frustum([0.0, 0.0, 0.03], [0.0, 0.0, under], flare, cr, n),
                );
                b.add(
                    "column_cap",
                    leg_m,
                    cuboid([0.0, 0.0, under - 0.02], [w * 0.4, w * 0.4, 0.04]),
                );
                if style == "disc" {
                    let br = w * b.r(0.25, 0.35);
                    b.add(
                        "base",
                        base_m,
                        cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 0.04], br, b.seg(20)),
                    );
                } else {
                    for k in 0..4 {
                        let a =
                            std::f64::consts::FRAC_PI_2 * k as f64 + std::f64::consts::FRAC_PI_4;
                        let reach = w * 0.35;
                        let end = [reach * a.cos(), reach * a.sin(), 0.03];
                        b.add(
                            &format!("foot_{k}"),
                            leg_m,
                            tube(&[[0.0, 0.0, 0.08], end], 0.03, b.seg(5)),
                        );
                        b.add(
                            &format!("glide_{k}"),
                            glide,
                            cylinder(
                                [end[0], end[1], 0.0],
                                [end[0], end[1], 0.02],
                                0.025,
                                b.seg(6),
                            ),
                        );
                    }
                }
            } else {
                // Long tables get two pedestals.
                for (i, sx) in [1.0, -1.0].iter().enumerate() {
                    let x = sx * w * 0.3;
                    b.add(
                        &format!("column_{i}"),
                        leg_m,
                        cylinder([x, 0.0, 0.03], [x, 0.0, under], cr, n),
                    );
                    b.add(
                        &format!("base_{i}"),
                        base_m,
                        cuboid([x, 0.0, 0.03], [0.12, d * 0.7, 0.06]),
                    );
                }
            }
        }
        _ => {
            // Trestle: an end frame at each side joined by a stretcher.
            let ft = b.r(0.05, 0.09);
            let fx = w / 2.0 - b.r(0.12, 0.25);
            let panel = b.chance(0.5);
            for (i, sx) in [1.0, -1.0].iter().enumerate() {
                let x = sx * fx;
                if panel {
                    b.add(
                        &format!("end_panel_{i}"),
                        leg_m,
                        cuboid([x, 0.0, under / 2.0], [ft, d * 0.6, under]),
                    );
                } else {
                    for (j, sy) in [1.0, -1.0].iter().enumerate() {
                        b.add(
                            &format!("end_leg_{i}{j}"),
                            leg_m,
                            tube(
                                &[[x, sy * d * 0.38, 0.04], [x, sy * d * 0.08, under]],
                                ft * 0.5,
                                b.seg(6),
                            ),
                        );
                    }
                }
                b.add(
                    &format!("foot_{i}"),
                    leg_m,
                    cuboid([x, 0.0, 0.035], [ft * 1.4, d * 0.85, 0.06]),
                );
                for (j, sy) in [1.0, -1.0].iter().enumerate() {
                    b.add(
                        &format!("glide_{i}{j}"),
                        glide,
                        cuboid([x, sy * d * 0.38, 0.0025], [ft * 1.2, 0.06, 0.005]),
                    );
                }
                b.add(
                    &format!("cleat_{i}"),
                    leg_m,
                    cuboid([x, 0.0, under - 0.03], [ft * 1.2, d * 0.8, 0.06]),
                );
            }
            let sz = under * b.r(0.25, 0.6);
            b.add(
                "stretcher",
                leg_m,
                cuboid([0.0, 0.0, sz], [2.0 * fx, ft, ft * 1.5]),
            );
        }
    }
}
