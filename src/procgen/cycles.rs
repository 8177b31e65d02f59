//! Bicycles and motorbikes. Front (riding direction) is −Y.

use super::geom::*;
use super::vehicles::wheel;
use super::Builder;

/// A spoked bicycle wheel turning about x at `c`.
#[allow(clippy::too_many_arguments)]
fn spoked_wheel(
    b: &mut Builder,
    name: &str,
    c: V3,
    r: f64,
    tyre_r: f64,
    spokes: usize,
    tyre: u32,
    rim: u32,
) {
    let ax = [1.0, 0.0, 0.0];
    let nm = b.seg(24);
    let nn = b.seg(6);
    b.add(
        &format!("{name}_tyre"),
        tyre,
        torus(c, ax, r - tyre_r, tyre_r, nm, nn),
    );
    let rim_r = r - 2.0 * tyre_r - 0.008;
    b.add(
        &format!("{name}_rim"),
        rim,
        torus(c, ax, rim_r, 0.011, nm, b.seg(4)),
    );
    b.add(
        &format!("{name}_hub"),
        rim,
        cylinder(
            sub(c, [0.05, 0.0, 0.0]),
            add(c, [0.05, 0.0, 0.0]),
            0.022,
            b.seg(8),
        ),
    );
    for k in 0..spokes {
        let a = std::f64::consts::TAU * k as f64 / spokes as f64;
        let side = if k % 2 == 0 { 0.035 } else { -0.035 };
        let p0 = add(c, [side, 0.0, 0.0]);
        let p1 = add(c, [0.0, rim_r * a.cos(), rim_r * a.sin()]);
        b.add(
            &format!("{name}_spoke_{k}"),
            rim,
            tube(&[p0, p1], 0.0035, 3),
        );
    }
}

pub fn bicycle(b: &mut Builder) {
    let kind = b.kind(&["road", "mountain", "city", "bmx", "touring"]);
    b.variant = kind.to_string();
    let frame_c = b.pick(&[
        [0.8, 0.1, 0.1],
        [0.1, 0.2, 0.7],
        [0.1, 0.1, 0.1],
        [0.9, 0.9, 0.9],
        [0.1, 0.6, 0.3],
        [0.95, 0.6, 0.1],
        [0.55, 0.55, 0.58],
    ]);
    let paint = b.jitter(frame_c, 0.05);
    let frame = b.mat("frame", paint);
    let tyre = b.mat("tyre", [0.05, 0.05, 0.05]);
    let rim = b.mat("chrome", [0.75, 0.75, 0.78]);
    let saddle_c = if b.chance(0.7) {
        [0.08, 0.08, 0.08]
    } else {
        [0.45, 0.28, 0.15]
    };
    let saddle_m = b.mat("saddle", saddle_c);
    let grip = b.mat("grip", [0.12, 0.12, 0.12]);

    let (r, tr, wb) = match kind {
        "bmx" => (b.r(0.24, 0.26), b.r(0.025, 0.03), b.r(0.85, 0.95)),
        "mountain" => (b.r(0.34, 0.37), b.r(0.026, 0.034), b.r(1.05, 1.15)),
        "road" => (b.r(0.33, 0.35), b.r(0.012, 0.016), b.r(0.96, 1.02)),
        _ => (b.r(0.33, 0.36), b.r(0.018, 0.024), b.r(1.02, 1.12)),
    };
    let tube_r = match kind {
        "mountain" | "bmx" => b.r(0.018, 0.024),
        _ => b.r(0.012, 0.017),
    };
    let fa = [0.0, -wb / 2.0, r];
    let ra = [0.0, wb / 2.0, r];
    let cs = match kind {
        "bmx" => 0.36,
        "road" => b.r(0.4, 0.42),
        _ => b.r(0.43, 0.46),
    };
    let bb = [0.0, ra[1] - (cs * cs - 0.07f64 * 0.07).sqrt(), r - 0.07];
    let sa = b.r(71.0, 74.0).to_radians();
    let st_len = match kind {
        "bmx" => b.r(0.22, 0.28),
        "mountain" => b.r(0.42, 0.5),
        _ => b.r(0.5, 0.58),
    };
    let st_dir = [0.0, sa.cos(), sa.sin()];
    let st = add(bb, scale(st_dir, st_len));
    let ha = b.r(69.0, 74.0).to_radians();
    let h_dir = [0.0, ha.cos(), ha.sin()];
    let fork_len = r + b.r(0.03, 0.08);
    let ht_bot = add(fa, scale(h_dir, fork_len));
    let ht_len = b.r(0.1, 0.2);
    let ht_top = add(ht_bot, scale(h_dir, ht_len));
    let n = b.seg(6);
    b.add("head_tube", frame, tube(&[ht_bot, ht_top], tube_r * 1.3, n));
    b.add("seat_tube", frame, tube(&[bb, st], tube_r, n));
    let step_through = kind == "city" && b.chance(0.6);
    if step_through {
        let ctrl = [0.0, bb[1] - 0.05, bb[2] + 0.05];
        b.add(
            "down_tube",
            frame,
            tube(
                &bezier(add(bb, [0.0, 0.0, 0.02]), ctrl, ht_bot, 6),
                tube_r * 1.2,
                n,
            ),
        );
        let mid = add(scale(st, 0.5), scale(bb, 0.5));
        let ctrl2 = [0.0, bb[1] - 0.1, mid[2] + 0.05];
        b.add(
            "top_tube",
            frame,
            tube(&bezier(mid, ctrl2, lerp(ht_bot, ht_top, 0.5), 6), tube_r, n),
        );
    } else {
        b.add("down_tube", frame, tube(&[bb, ht_bot], tube_r * 1.2, n));
        let slope: f64 = if kind == "mountain" || kind == "bmx" {
            0.4
        } else {
            0.9
        };
        let tt0 = lerp(bb, st, slope.max(0.85));
        let tt1 = lerp(ht_bot, ht_top, slope);
        b.add("top_tube", frame, tube(&[tt0, tt1], tube_r, n));
    }
    for (side, x) in [("r", 0.055), ("l", -0.055)] {
        let rax = [x, ra[1], ra[2]];
        b.add(
            &format!("chain_stay_{side}"),
            frame,
            tube(&[add(bb, [x * 0.4, 0.0, 0.0]), rax], tube_r * 0.7, n),
        );
        b.add(
            &format!("seat_stay_{side}"),
            frame,
            tube(
                &[add(lerp(bb, st, 0.9), [x * 0.3, 0.0, 0.0]), rax],
                tube_r * 0.6,
                n,
            ),
        );
        let fax = [x * 0.9, fa[1], fa[2]];
        b.add(
            &format!("fork_{side}"),
            frame,
            tube(
                &[
                    add(ht_bot, [x * 0.6, 0.0, 0.0]),
                    add(lerp(ht_bot, fa, 0.6), [x * 0.9, -0.01, 0.0]),
                    fax,
                ],
                tube_r * 0.8,
                n,
            ),
        );
    }
    // Seat post and saddle.
    let post = b.r(0.08, 0.2);
    let sp = add(st, scale(st_dir, post));
    b.add("seat_post", rim, tube(&[st, sp], tube_r * 0.8, n));
    b.add(
        "saddle",
        saddle_m,
        ellipsoid(
            add(sp, [0.0, -0.03, 0.02]),
            [0.07, 0.13, 0.03],
            b.seg(10),
            b.seg(5),
        ),
    );
    // Stem and handlebar.
    let stem_top = add(ht_top, [0.0, -b.r(0.04, 0.12), b.r(0.03, 0.12)]);
    b.add("stem", rim, tube(&[ht_top, stem_top], tube_r * 0.9, n));
    let bar = match kind {
        "road" => "drop",
        "touring" => b.pick(&["drop", "flat"]),
        "bmx" => "riser",
        "mountain" => b.pick(&["flat", "riser"]),
        _ => b.pick(&["flat", "swept"]),
    };
    let bw = match bar {
        "drop" => b.r(0.2, 0.22),
        _ => b.r(0.28, 0.36),
    };
    let c = stem_top;
    let br = 0.012;
    let nb = b.seg(5);
    match bar {
        "drop" => {
            b.add(
                "bar",
                rim,
                tube(&[[-bw, c[1], c[2]], [bw, c[1], c[2]]], br, nb),
            );
            for s in [1.0, -1.0] {
                let x = s * bw;
                let path = [
                    [x, c[1], c[2]],
                    [x, c[1] - 0.07, c[2] - 0.02],
                    [x, c[1] - 0.09, c[2] - 0.08],
                    [x, c[1] - 0.06, c[2] - 0.14],
                    [x, c[1] + 0.04, c[2] - 0.15],
                ];
                b.add(
                    if s > 0.0 { "drop_r" } else { "drop_l" },
                    grip,
                    tube(&path, br, nb),
                );
            }
        }
        "riser" => {
            let path = [
                [-bw, c[1] + 0.02, c[2] + 0.08],
                [-bw * 0.4, c[1], c[2] + 0.06],
                [-0.04, c[1], c[2]],
                [0.04, c[1], c[2]],
                [bw * 0.4, c[1], c[2] + 0.06],
                [bw, c[1] + 0.02, c[2] + 0.08],
            ];
            b.add("bar", rim, tube(&path, br, nb));
            b.add_pair(
                "grip",
                grip,
                cylinder(
                    [bw * 0.75, c[1] + 0.015, c[2] + 0.075],
                    [bw + 0.01, c[1] + 0.02, c[2] + 0.08],
                    br * 1.6,
                    nb,
                ),
            );
        }
        "swept" => {
            let path = [
                [-bw, c[1] + 0.12, c[2] + 0.03],
                [-bw * 0.6, c[1], c[2] + 0.02],
                [0.0, c[1] - 0.03, c[2]],
                [bw * 0.6, c[1], c[2] + 0.02],
                [bw, c[1] + 0.12, c[2] + 0.03],
            ];
            b.add("bar", rim, tube(&path, br, nb));
            b.add_pair(
                "grip",
                grip,
                cylinder(
                    [bw * 0.85, c[1] + 0.09, c[2] + 0.03],
                    [bw + 0.01, c[1] + 0.125, c[2] + 0.03],
                    br * 1.6,
                    nb,
                ),
            );
        }
        _ => {
            b.add(
                "bar",
                rim,
                tube(&[[-bw, c[1], c[2]], [bw, c[1], c[2]]], br, nb),
            );
            b.add_pair(
                "grip",
                grip,
                cylinder(
                    [bw * 0.75, c[1], c[2]],
                    [bw + 0.01, c[1], c[2]],
                    br * 1.6,
                    nb,
                ),
            );
        }
    }
    // Drive train.
    let ring_r = b.r(0.08, 0.11);
    b.add(
        "chainring",
        rim,
        cylinder(
            add(bb, [0.06, 0.0, 0.0]),
            add(bb, [0.07, 0.0, 0.0]),
            ring_r,
            b.seg(14),
        ),
    );
    let ca = b.r(0.0, std::f64::consts::PI);
    let crank = [0.0, 0.17 * ca.cos(), 0.17 * ca.sin()];
    for (side, x, s) in [("r", 0.08, 1.0), ("l", -0.08, -1.0)] {
        let end = add(add(bb, [x, 0.0, 0.0]), scale(crank, s));
        b.add(
            &format!("crank_{side}"),
            rim,
            tube(&[add(bb, [x, 0.0, 0.0]), end], 0.01, 4),
        );
        b.add(
            &format!("pedal_{side}"),
            grip,
            cuboid(add(end, [x * 0.5, 0.0, 0.0]), [0.09, 0.06, 0.02]),
        );
    }
    b.add(
        "chain",
        grip,
        tube(
            &[
                add(bb, [0.065, 0.0, 0.09]),
                add(ra, [0.065, 0.0, 0.04]),
                add(ra, [0.065, 0.0, -0.04]),
                add(bb, [0.065, 0.0, -0.09]),
            ],
            0.005,
            3,
        ),
    );
    if kind == "city" || kind == "touring" {
        if b.chance(0.6) {
            let top = r * 2.0 + 0.05;
            b.add(
                "rack",
                rim,
                cuboid_between(
                    [-0.07, ra[1] - 0.1, top - 0.01],
                    [0.07, ra[1] + 0.2, top + 0.01],
                ),
            );
            b.add_pair(
                "rack_leg",
                rim,
                tube(&[[0.07, ra[1] + 0.15, top], [0.06, ra[1], ra[2]]], 0.005, 3),
            );
        }
        if b.chance(0.5) {
            let fm = frame;
            b.add(
                "fender_rear",
                fm,
                tube(&arc([0.0, ra[1], ra[2]], r + 0.03, 0.3, 2.4, 8), 0.022, 4),
            );
            b.add(
                "fender_front",
                fm,
                tube(&arc([0.0, fa[1], fa[2]], r + 0.03, 0.8, 2.9, 8), 0.022, 4),
            );
        }
    }
    let spokes = if kind == "bmx" {
        12
    } else {
        b.pick(&[16, 18, 20])
    };
    spoked_wheel(b, "wheel_front", fa, r, tr, spokes, tyre, rim);
    spoked_wheel(b, "wheel_rear", ra, r, tr, spokes, tyre, rim);
}

fn lerp(a: V3, b: V3, t: f64) -> V3 {
    add(scale(a, 1.0 - t), scale(b, t))
}

/// Points on a circle arc in the y–z plane (angles from +y towards +z).
fn arc(c: V3, r: f64, a0: f64, a1: f64, n: usize) -> Vec<V3> {
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            add(c, [0.0, r * a.cos(), r * a.sin()])
        })
        .collect()
}

pub fn motorbike(b: &mut Builder) {
    let kind = b.kind(&["sport", "cruiser", "naked", "dirt", "scooter"]);
    b.variant = kind.to_string();
    let pc = b.pick(&[
        [0.8, 0.05, 0.05],
        [0.05, 0.15, 0.6],
        [0.08, 0.08, 0.08],
        [0.95, 0.6, 0.05],
        [0.1, 0.55, 0.2],
        [0.9, 0.9, 0.9],
    ]);
    let paint_c = b.jitter(pc, 0.05);
    let paint = b.mat("paint", paint_c);
    let tyre = b.mat("tyre", [0.04, 0.04, 0.04]);
    let chrome = b.mat("chrome", [0.78, 0.78, 0.8]);
    let black = b.mat("frame", [0.1, 0.1, 0.1]);
    let seat_m = b.mat("seat", [0.06, 0.06, 0.06]);
    let glass = b.mat("windscreen", [0.15, 0.2, 0.3]);
    let light = b.mat("headlight", [0.95, 0.95, 0.8]);

    let (r, tw, wb, rake) = match kind {
        "sport" => (
            b.r(0.3, 0.32),
            b.r(0.16, 0.2),
            b.r(1.38, 1.45),
            b.r(22.0, 26.0),
        ),
        "cruiser" => (
            b.r(0.32, 0.35),
            b.r(0.13, 0.18),
            b.r(1.6, 1.75),
            b.r(30.0, 36.0),
        ),
        "dirt" => (
            b.r(0.36, 0.4),
            b.r(0.1, 0.12),
            b.r(1.42, 1.5),
            b.r(26.0, 28.0),
        ),
        "scooter" => (
            b.r(0.2, 0.25),
            b.r(0.1, 0.13),
            b.r(1.25, 1.4),
            b.r(25.0, 28.0),
        ),
        _ => (
            b.r(0.3, 0.33),
            b.r(0.14, 0.18),
            b.r(1.4, 1.5),
            b.r(24.0, 27.0),
        ),
    };
    let fa = [0.0, -wb / 2.0, r];
    let ra = [0.0, wb / 2.0, r];
    let rake = rake.to_radians();
    let fork_dir = [0.0, rake.sin(), rake.cos()];
    let fork_len = match kind {
        "dirt" => b.r(0.85, 0.95),
        "cruiser" => b.r(0.75, 0.9),
        "scooter" => b.r(0.55, 0.65),
        _ => b.r(0.62, 0.7),
    };
    let head = add(fa, scale(fork_dir, fork_len));
    let n = b.seg(8);
    for (side, x) in [("r", 0.09), ("l", -0.09)] {
        b.add(
            &format!("fork_{side}"),
            chrome,
            tube(&[[x, fa[1], fa[2]], [x, head[1], head[2]]], 0.028, n),
        );
    }
    b.add("triple_clamp", black, cuboid(head, [0.24, 0.08, 0.05]));
    // Handlebar.
    let (bw, rise, back) = match kind {
        "cruiser" => (b.r(0.38, 0.45), b.r(0.15, 0.3), b.r(0.15, 0.25)),
        "sport" => (b.r(0.3, 0.34), -0.02, 0.05),
        "dirt" => (b.r(0.4, 0.45), b.r(0.1, 0.15), 0.05),
        _ => (b.r(0.34, 0.4), b.r(0.06, 0.12), b.r(0.05, 0.12)),
    };
    let bc = add(head, [0.0, back * 0.3, rise * 0.5]);
    let bar = [
        [-bw, head[1] + back, head[2] + rise],
        [-bw * 0.4, bc[1], bc[2]],
        [bw * 0.4, bc[1], bc[2]],
        [bw, head[1] + back, head[2] + rise],
    ];
    b.add("handlebar", chrome, tube(&bar, 0.014, b.seg(6)));
    b.add_pair(
        "grip",
        black,
        cylinder(
            [bw * 0.8, head[1] + back * 0.9, head[2] + rise * 0.95],
            [bw + 0.02, head[1] + back, head[2] + rise],
            0.02,
            b.seg(6),
        ),
    );
    // Swing arm.
    let pivot = [0.0, ra[1] - wb * 0.42, r + 0.05];
    for (side, x) in [("r", 0.1), ("l", -0.1)] {
        b.add(
            &format!("swingarm_{side}"),
            black,
            tube(&[[x, pivot[1], pivot[2]], [x, ra[1], ra[2]]], 0.025, n),
        );
    }
    if kind == "scooter" {
        // Step-through body: floor board, front shield, rear body.
        let floor_z = r * 0.9;
        b.add(
            "floorboard",
            paint,
            cuboid_between(
                [-0.17, fa[1] + 0.3, floor_z - 0.06],
                [0.17, pivot[1] + 0.05, floor_z],
            ),
        );
        let shield = [
            [head[1] - 0.02, r + 0.1],
            [head[1] + 0.15, floor_z - 0.05],
            [fa[1] + 0.5, floor_z - 0.05],
            [head[1] + 0.08, head[2] - 0.05],
        ];
        b.add("leg_shield", paint, extrude_yz(&shield, -0.22, 0.22));
        let rc = [0.0, (pivot[1] + ra[1]) / 2.0 + 0.05, r + 0.32];
        b.add(
            "rear_body",
            paint,
            ellipsoid(
                rc,
                [0.19, (ra[1] - pivot[1]) / 2.0 + 0.25, 0.24],
                b.seg(14),
                b.seg(7),
            ),
        );
        b.add(
            "seat",
            seat_m,
            cuboid_between(
                [-0.16, pivot[1] - 0.12, r + 0.55],
                [0.16, ra[1] + 0.15, r + 0.64],
            ),
        );
        b.add(
            "headlight",
            light,
            cylinder(
                add(head, [0.0, -0.1, 0.0]),
                add(head, [0.0, -0.02, 0.0]),
                0.07,
                b.seg(10),
            ),
        );
        b.add(
            "front_fender",
            paint,
            cuboid_between(
                [-0.08, fa[1] - 0.1, 2.0 * r + 0.02],
                [0.08, fa[1] + 0.15, 2.0 * r + 0.07],
            ),
        );
    } else {
        // Frame rails from the steering head to the pivot and the seat.
        let seat_y = pivot[1] + b.r(0.05, 0.15);
        let seat_z = match kind {
            "cruiser" => r + b.r(0.3, 0.4),
            "dirt" => r + b.r(0.55, 0.65),
            "sport" => r + b.r(0.45, 0.52),
            _ => r + b.r(0.42, 0.5),
        };
        b.add(
            "frame_main",
            black,
            tube(
                &[
                    head,
                    [
                        0.0,
                        (head[1] + seat_y) / 2.0,
                        (head[2] + seat_z) / 2.0 - 0.05,
                    ],
                    [0.0, seat_y, seat_z - 0.05],
                ],
                0.03,
                n,
            ),
        );
        b.add(
            "frame_down",
            black,
            tube(
                &[
                    add(head, [0.0, 0.0, -0.08]),
                    [0.0, fa[1] + wb * 0.3, r - 0.05],
                    [0.0, pivot[1], pivot[2] - 0.05],
                ],
                0.025,
                n,
            ),
        );
        b.add(
            "subframe",
            black,
            tube(
                &[
                    [0.0, seat_y, seat_z - 0.05],
                    [0.0, ra[1] + 0.1, seat_z + 0.02],
                ],
                0.02,
                n,
            ),
        );
        // Engine block and cylinders.
        let ey = (fa[1] + wb * 0.3 + pivot[1]) / 2.0;
        let ez = r + 0.05;
        b.add(
            "engine",
            black,
            cuboid_between([-0.16, ey - 0.2, ez - 0.18], [0.16, ey + 0.18, ez + 0.12]),
        );
        if kind == "cruiser" {
            for (ci, a) in [(0, -0.5f64), (1, 0.5f64)] {
                let base = [0.0, ey + a * 0.1, ez + 0.1];
                let top = add(base, [0.0, a.sin() * 0.3, a.cos() * 0.3]);
                b.add(
                    &format!("cylinder_{ci}"),
                    chrome,
                    cylinder(base, top, 0.075, b.seg(10)),
                );
            }
        } else {
            b.add(
                "cylinder_head",
                chrome,
                cuboid_between([-0.14, ey - 0.22, ez + 0.1], [0.14, ey + 0.05, ez + 0.28]),
            );
        }
        // Tank and seat.
        let tank_len = match kind {
            "cruiser" => b.r(0.4, 0.5),
            "dirt" => b.r(0.3, 0.36),
            _ => b.r(0.45, 0.55),
        };
        let tank_c = [0.0, seat_y - tank_len * 0.55 - 0.05, seat_z + 0.05];
        let tank_r = [b.r(0.14, 0.19), tank_len * 0.5, b.r(0.1, 0.14)];
        b.add(
            "tank",
            paint,
            ellipsoid(tank_c, tank_r, b.seg(12), b.seg(6)),
        );
        let seat_len = match kind {
            "cruiser" => b.r(0.35, 0.45),
            "dirt" => b.r(0.6, 0.75),
            _ => b.r(0.45, 0.6),
        };
        let sy0 = seat_y - 0.1;
        let prof = [
            [sy0, seat_z - 0.02],
            [sy0 + seat_len, seat_z + 0.02],
            [sy0 + seat_len, seat_z + 0.08],
            [sy0 + 0.05, seat_z + 0.07],
        ];
        b.add("seat", seat_m, extrude_yz(&prof, -0.14, 0.14));
        // Exhaust.
        let ex_x = 0.16;
        let ex_end = [
            ex_x,
            ra[1] + b.r(0.0, 0.2),
            if kind == "dirt" {
                seat_z - 0.05
            } else {
                r + b.r(0.0, 0.15)
            },
        ];
        b.add(
            "exhaust",
            chrome,
            tube(
                &[
                    [ex_x, ey - 0.15, ez + 0.1],
                    [ex_x, ey - 0.1, r - 0.18],
                    [ex_x, pivot[1], r - 0.15],
                    [ex_x, ra[1] - 0.3, ex_end[2] - 0.05],
                    ex_end,
                ],
                0.04,
                n,
            ),
        );
        // Fenders.
        let fz = if kind == "dirt" {
            head[2] - 0.2
        } else {
            2.0 * r + 0.03
        };
        let ff = [
            [fa[1] - 0.22, fz - 0.02],
            [fa[1] + 0.25, fz - 0.02],
            [fa[1] + 0.2, fz + 0.02],
            [fa[1] - 0.18, fz + 0.03],
        ];
        b.add("front_fender", paint, extrude_yz(&ff, -0.08, 0.08));
        match kind {
            "sport" => {
                // Fairing around the head, screen on top, tail cowl.
                let fc = add(head, [0.0, -0.15, -0.12]);
                b.add(
                    "fairing",
                    paint,
                    ellipsoid(fc, [0.24, 0.38, 0.26], b.seg(14), b.seg(7)),
                );
                b.add(
                    "lower_fairing",
                    paint,
                    ellipsoid(
                        [0.0, ey - 0.05, ez - 0.02],
                        [0.2, 0.4, 0.2],
                        b.seg(12),
                        b.seg(6),
                    ),
                );
                let scr = [
                    [fc[1] - 0.15, fc[2] + 0.18],
                    [fc[1] + 0.2, fc[2] + 0.2],
                    [fc[1] + 0.15, fc[2] + 0.36],
                ];
                b.add("windscreen", glass, extrude_yz(&scr, -0.14, 0.14));
                b.add(
                    "headlight",
                    light,
                    cuboid_between(
                        [-0.12, fc[1] - 0.39, fc[2] - 0.02],
                        [0.12, fc[1] - 0.3, fc[2] + 0.08],
                    ),
                );
                let tail = [
                    [seat_y + seat_len * 0.5, seat_z],
                    [ra[1] + 0.2, seat_z + 0.15],
                    [ra[1] + 0.15, seat_z + 0.22],
                    [seat_y + seat_len * 0.4, seat_z + 0.1],
                ];
                b.add("tail", paint, extrude_yz(&tail, -0.1, 0.1));
            }
            "dirt" => {
                b.add(
                    "number_plate",
                    paint,
                    cuboid_between(
                        [-0.12, head[1] - 0.08, head[2] - 0.15],
                        [0.12, head[1] - 0.04, head[2] + 0.1],
                    ),
                );
                let rf = [
                    [ra[1] - 0.3, seat_z + 0.02],
                    [ra[1] + 0.45, seat_z + 0.12],
                    [ra[1] + 0.45, seat_z + 0.16],
                    [ra[1] - 0.3, seat_z + 0.06],
                ];
                b.add("rear_fender", paint, extrude_yz(&rf, -0.09, 0.09));
            }
            _ => {
                let lr = b.r(0.08, 0.11);
                b.add(
                    "headlight",
                    light,
                    cylinder(
                        add(head, [0.0, -0.12, -0.05]),
                        add(head, [0.0, -0.2, -0.05]),
                        lr,
                        b.seg(12),
                    ),
                );
                b.add(
                    "headlight_shell",
                    chrome,
                    cylinder(
                        add(head, [0.0, -0.02, -0.05]),
                        add(head, [0.0, -0.12, -0.05]),
                        0.1,
                        b.seg(12),
                    ),
                );
                if kind == "cruiser" && b.chance(0.5) {
                    let scr = [
                        [head[1] - 0.18, head[2] - 0.05],
                        [head[1] - 0.12, head[2] - 0.05],
                        [head[1] - 0.05, head[2] + 0.4],
                        [head[1] - 0.12, head[2] + 0.4],
                    ];
                    b.add("windscreen", glass, extrude_yz(&scr, -0.2, 0.2));
                }
                let rf = [
                    [ra[1] - 0.25, 2.0 * r + 0.03],
                    [ra[1] + 0.35, 2.0 * r - 0.05],
                    [ra[1] + 0.33, 2.0 * r - 0.0],
                    [ra[1] - 0.25, 2.0 * r + 0.07],
                ];
                b.add("rear_fender", paint, extrude_yz(&rf, -0.1, 0.1));
            }
        }
    }
    let tail_light = b.mat("taillight", [0.8, 0.05, 0.05]);
    b.add(
        "taillight",
        tail_light,
        cuboid(add(ra, [0.0, 0.3, r + 0.25]), [0.1, 0.04, 0.05]),
    );
    let hub = if kind == "cruiser" {
        chrome
    } else {
        let hc = b.pick(&[[0.25, 0.25, 0.27], [0.55, 0.55, 0.58], [0.1, 0.1, 0.1]]);
        b.mat("wheel", hc)
    };
    wheel(b, "wheel_front", fa, r, tw * 0.85, 0.68, tyre, hub);
    wheel(b, "wheel_rear", ra, r, tw, 0.68, tyre, hub);
}
