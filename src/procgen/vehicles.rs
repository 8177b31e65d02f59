//! Road and rail vehicles: car, bus, train. Front (driving direction) is −Y.

use super::geom::*;
use super::Builder;

/// A rounded-rectangle cross-section in the x–z plane at `y`.
pub(crate) fn rr_ring(y: f64, w: f64, zb: f64, zt: f64, r: f64, k: usize) -> Vec<V3> {
    let h = zt - zb;
    let zc = 0.5 * (zb + zt);
    rounded_rect(w, h, r, k)
        .into_iter()
        .map(|p| [p[0], y, zc + p[1]])
        .collect()
}

/// A wheel turning about the x axis: a tyre (revolved rounded section) and a hub disc.
#[allow(clippy::too_many_arguments)]
pub(crate) fn wheel(
    b: &mut Builder,
    name: &str,
    c: V3,
    radius: f64,
    width: f64,
    rim_frac: f64,
    tyre: u32,
    hub: u32,
) {
    let inner = radius * rim_frac;
    let rc = 0.5 * (radius + inner);
    let prof: Vec<[f64; 2]> =
        rounded_rect(radius - inner, width, 0.3 * width.min(radius - inner), 2)
            .into_iter()
            .map(|p| [rc + p[0], p[1]])
            .collect();
    let n = b.seg(16);
    b.add(
        &format!("{name}_tyre"),
        tyre,
        revolve(&prof, c, [1.0, 0.0, 0.0], n),
    );
    let hw = 0.42 * width;
    let nh = b.seg(12);
    b.add(
        &format!("{name}_hub"),
        hub,
        cylinder(
            [c[0] - hw, c[1], c[2]],
            [c[0] + hw, c[1], c[2]],
            inner * 1.02,
            nh,
        ),
    );
}

pub fn car(b: &mut Builder) {
    let kind = b.kind(&["sedan", "hatchback", "suv", "pickup", "coupe", "wagon"]);
    b.variant = kind.to_string();
    let (l, w, h, r, c) = match kind {
        "sedan" => (
            b.r(4.3, 5.0),
            b.r(1.72, 1.9),
            b.r(1.38, 1.5),
            b.r(0.3, 0.34),
            0.15,
        ),
        "hatchback" => (
            b.r(3.6, 4.3),
            b.r(1.65, 1.8),
            b.r(1.42, 1.56),
            b.r(0.29, 0.33),
            0.15,
        ),
        "suv" => (
            b.r(4.3, 4.9),
            b.r(1.82, 2.0),
            b.r(1.68, 1.9),
            b.r(0.36, 0.42),
            0.24,
        ),
        "pickup" => (
            b.r(5.0, 5.6),
            b.r(1.85, 2.0),
            b.r(1.75, 1.9),
            b.r(0.37, 0.42),
            0.26,
        ),
        "coupe" => (
            b.r(4.1, 4.6),
            b.r(1.75, 1.9),
            b.r(1.22, 1.34),
            b.r(0.31, 0.35),
            0.12,
        ),
        _ => (
            b.r(4.5, 5.0),
            b.r(1.75, 1.88),
            b.r(1.45, 1.55),
            b.r(0.31, 0.34),
            0.16,
        ),
    };
    let colours = [
        [0.75, 0.05, 0.05],
        [0.05, 0.15, 0.6],
        [0.85, 0.85, 0.85],
        [0.1, 0.1, 0.1],
        [0.55, 0.57, 0.6],
        [0.1, 0.4, 0.15],
        [0.9, 0.75, 0.1],
        [0.95, 0.95, 0.95],
    ];
    let base = b.pick(&colours);
    let paint = b.jitter(base, 0.05);
    let body = b.mat("body", paint);
    let glass = b.mat("window", [0.08, 0.12, 0.22]);
    let tyre = b.mat("tyre", [0.04, 0.04, 0.04]);
    let chrome = b.mat("chrome", [0.78, 0.78, 0.8]);
    let light = b.mat("headlight", [0.95, 0.95, 0.8]);
    let tail = b.mat("taillight", [0.8, 0.02, 0.02]);
    let trim = b.mat("trim", [0.12, 0.12, 0.12]);

    let (y0, y1) = (-l / 2.0, l / 2.0);
    let belt = c + (h - c) * b.r(0.5, 0.58);
    let hood = l * match kind {
        "coupe" => b.r(0.3, 0.36),
        "hatchback" => b.r(0.2, 0.25),
        "suv" | "pickup" => b.r(0.2, 0.25),
        _ => b.r(0.25, 0.3),
    };
    let trunk = l * match kind {
        "sedan" => b.r(0.17, 0.22),
        "coupe" => b.r(0.15, 0.2),
        "hatchback" | "suv" | "wagon" => b.r(0.01, 0.04),
        _ => 0.0,
    };
    // Lower body: side profile in (y, z), extruded across the width.
    let nose_drop = b.r(0.1, 0.2);
    let lower = [
        [y0 + 0.12, c],
        [y1 - 0.12, c],
        [y1, c + 0.15],
        [y1, belt - 0.08],
        [y1 - 0.1, belt],
        [y0 + hood, belt + 0.02],
        [y0 + 0.1, belt - nose_drop],
        [y0, belt - nose_drop - 0.08],
        [y0, c + 0.15],
    ];
    b.add("body", body, extrude_yz(&lower, -w / 2.0, w / 2.0));

    // Greenhouse (glass) with roof and pillars in body colour.
    let ws_run = (h - belt)
        * match kind {
            "coupe" => b.r(1.6, 2.0),
            "suv" | "pickup" => b.r(0.8, 1.1),
            _ => b.r(1.2, 1.6),
        };
    let yf = y0 + hood;
    let (yr, rear_run) = match kind {
        "pickup" => (yf + b.r(1.5, 2.3), b.r(0.05, 0.15)),
        "sedan" | "coupe" => (y1 - trunk, (h - belt) * b.r(1.0, 1.5)),
        "hatchback" => (y1 - trunk, (h - belt) * b.r(0.35, 0.6)),
        _ => (y1 - trunk - 0.05, (h - belt) * b.r(0.05, 0.25)),
    };
    let cw = w - b.r(0.12, 0.22);
    let ytf = yf + ws_run;
    let ytr = (yr - rear_run).max(ytf + 0.3);
    let cabin = [[yf, belt], [yr, belt], [ytr, h - 0.04], [ytf, h - 0.04]];
    b.add("cabin", glass, extrude_yz(&cabin, -cw / 2.0, cw / 2.0));
    let roof = [
        [ytf - 0.02, h - 0.06],
        [ytr + 0.02, h - 0.06],
        [ytr, h],
        [ytf, h],
    ];
    b.add(
        "roof",
        body,
        extrude_yz(&roof, -cw / 2.0 - 0.01, cw / 2.0 + 0.01),
    );
    let px = cw / 2.0 - 0.02;
    let pn = b.seg(6);
    b.add_pair(
        "a_pillar",
        body,
        tube(&[[px, yf, belt], [px, ytf, h - 0.05]], 0.045, pn),
    );
    b.add_pair(
        "c_pillar",
        body,
        tube(&[[px, yr, belt], [px, ytr, h - 0.05]], 0.06, pn),
    );
    let ym = 0.5 * (ytf + ytr);
    b.add_pair(
        "b_pillar",
        body,
        tube(&[[px, ym, belt], [px, ym, h - 0.05]], 0.05, pn),
    );
    if kind == "pickup" {
        let top = belt + b.r(0.15, 0.3);
        let t = 0.06;
        b.add_pair(
            "bed_wall",
            body,
            cuboid_between([w / 2.0 - t, yr + 0.05, belt - 0.02], [w / 2.0, y1, top]),
        );
        b.add(
            "tailgate",
            body,
            cuboid_between([-w / 2.0, y1 - t, belt - 0.02], [w / 2.0, y1, top]),
        );
        b.add(
            "bed_front",
            body,
            cuboid_between(
                [-w / 2.0, yr + 0.05, belt - 0.02],
                [w / 2.0, yr + 0.05 + t, top],
            ),
        );
    }
    if kind == "suv" && b.chance(0.5) {
        b.add_pair(
            "roof_rail",
            trim,
            cuboid_between(
                [cw / 2.0 - 0.12, ytf + 0.1, h],
                [cw / 2.0 - 0.06, ytr - 0.05, h + 0.06],
            ),
        );
    }
    // Mirrors, lights, bumpers, grille.
    b.add_pair(
        "mirror",
        body,
        cuboid_between(
            [w / 2.0 - 0.02, yf + 0.05, belt + 0.05],
            [w / 2.0 + 0.15, yf + 0.18, belt + 0.17],
        ),
    );
    let lz = belt - nose_drop - 0.2;
    b.add_pair(
        "headlight",
        light,
        cuboid_between(
            [w / 2.0 - 0.42, y0 - 0.01, lz],
            [w / 2.0 - 0.1, y0 + 0.1, lz + 0.12],
        ),
    );
    b.add_pair(
        "taillight",
        tail,
        cuboid_between(
            [w / 2.0 - 0.35, y1 - 0.08, belt - 0.3],
            [w / 2.0 - 0.06, y1 + 0.01, belt - 0.16],
        ),
    );
    b.add(
        "grille",
        trim,
        cuboid_between(
            [-w / 2.0 + 0.45, y0 - 0.01, lz - 0.05],
            [w / 2.0 - 0.45, y0 + 0.1, lz + 0.12],
        ),
    );
    let bumper = if b.chance(0.5) { chrome } else { trim };
    b.add(
        "bumper_front",
        bumper,
        cuboid_between(
            [-w / 2.0 + 0.02, y0 - 0.06, c + 0.05],
            [w / 2.0 - 0.02, y0 + 0.15, c + 0.25],
        ),
    );
    b.add(
        "bumper_rear",
        bumper,
        cuboid_between(
            [-w / 2.0 + 0.02, y1 - 0.15, c + 0.05],
            [w / 2.0 - 0.02, y1 + 0.06, c + 0.25],
        ),
    );
    if kind == "suv" && b.chance(0.4) {
        b.add(
            "spare_wheel",
            tyre,
            cylinder(
                [0.0, y1, belt - 0.05],
                [0.0, y1 + 0.22, belt - 0.05],
                r * 0.95,
                b.seg(14),
            ),
        );
    }

    if matches!(kind, "sedan" | "coupe" | "hatchback") && b.chance(0.35) {
        let sz = if kind == "hatchback" {
            h - 0.02
        } else {
            belt + 0.12
        };
        let sy = if kind == "hatchback" {
            ytr - 0.05
        } else {
            y1 - 0.2
        };
        b.add(
            "spoiler",
            body,
            cuboid_between(
                [-cw / 2.0 + 0.05, sy, sz],
                [cw / 2.0 - 0.05, sy + 0.2, sz + 0.04],
            ),
        );
        b.add_pair(
            "spoiler_post",
            trim,
            cuboid_between(
                [cw / 2.0 - 0.3, sy + 0.05, belt - 0.01],
                [cw / 2.0 - 0.25, sy + 0.12, sz],
            ),
        );
    }
    if b.chance(0.6) {
        let ex = b.r(0.0, w / 2.0 - 0.3);
        b.add(
            "exhaust",
            chrome,
            cylinder(
                [ex, y1 - 0.3, c + 0.08],
                [ex, y1 + 0.07, c + 0.08],
                0.04,
                b.seg(8),
            ),
        );
    }
    if b.chance(0.4) {
        b.add_pair(
            "fog_light",
            light,
            cuboid_between(
                [w / 2.0 - 0.45, y0 - 0.08, c + 0.1],
                [w / 2.0 - 0.3, y0 - 0.05, c + 0.18],
            ),
        );
    }
    let tw = b.r(0.19, 0.27);
    let fa = y0 + b.r(0.75, 0.95);
    let ra = y1 - b.r(0.75, 1.0);
    let hub = chrome;
    for (nm, y) in [("front", fa), ("rear", ra)] {
        for (side, x) in [
            ("r", w / 2.0 - tw / 2.0 + 0.03),
            ("l", -w / 2.0 + tw / 2.0 - 0.03),
        ] {
            wheel(
                b,
                &format!("wheel_{nm}_{side}"),
                [x, y, r],
                r,
                tw,
                0.62,
                tyre,
                hub,
            );
        }
    }
}

pub fn bus(b: &mut Builder) {
    let kind = b.kind(&["single", "double", "coach", "single", "minibus"]);
    b.variant = kind.to_string();
    let (l, h, wr) = match kind {
        "double" => (b.r(9.5, 11.5), b.r(4.2, 4.45), 0.5),
        "coach" => (b.r(11.0, 13.5), b.r(3.4, 3.75), 0.5),
        "minibus" => (b.r(5.8, 7.4), b.r(2.5, 2.9), 0.38),
        _ => (b.r(9.5, 13.0), b.r(2.95, 3.3), 0.5),
    };
    let w = if kind == "minibus" {
        b.r(2.0, 2.2)
    } else {
        b.r(2.45, 2.55)
    };
    let c = if kind == "minibus" { 0.25 } else { 0.3 };
    let colours = [
        [0.85, 0.1, 0.08],
        [0.95, 0.75, 0.05],
        [0.1, 0.35, 0.75],
        [0.9, 0.9, 0.9],
        [0.1, 0.55, 0.25],
        [0.95, 0.5, 0.1],
    ];
    let base = b.pick(&colours);
    let paint = b.jitter(base, 0.05);
    let body = b.mat("body", paint);
    let glass = b.mat("window", [0.07, 0.1, 0.2]);
    let tyre = b.mat("tyre", [0.04, 0.04, 0.04]);
    let hub = b.mat("hub", [0.6, 0.6, 0.62]);
    let light = b.mat("headlight", [0.95, 0.95, 0.8]);
    let trim = b.mat("trim", [0.12, 0.12, 0.12]);
    let sign = b.mat("sign", [0.95, 0.6, 0.05]);

    let (y0, y1) = (-l / 2.0, l / 2.0);
    let roof_r = b.r(0.08, 0.35);
    let k = 3;
    let rake = if kind == "coach" || kind == "minibus" {
        b.r(0.4, 0.9)
    } else {
        b.r(0.0, 0.15)
    };
    // Body: rounded box, its front top pulled back by the windshield rake.
    let rings = vec![
        rr_ring(y0, w, c, h * 0.45, 0.08, k),
        rr_ring(y0 + rake * 0.3, w, c, h - 0.1, roof_r.min(0.12), k),
        rr_ring(y0 + rake, w, c, h, roof_r, k),
        rr_ring(y1, w, c, h, roof_r, k),
    ];
    let rings = if rake < 0.05 {
        vec![
            rr_ring(y0, w, c, h, roof_r, k),
            rr_ring(y1, w, c, h, roof_r, k),
        ]
    } else {
        rings
    };
    b.add("body", body, loft(rings, Cap::Flat, Cap::Flat));
    // Windshield on the front face.
    let wz0 = if kind == "minibus" { 1.0 } else { 1.1 };
    let wz1 = if kind == "double" { h * 0.48 } else { h - 0.3 };
    b.add(
        "windshield",
        glass,
        extrude_yz(
            &front_face(y0, rake, wz0, wz1, h),
            -w / 2.0 + 0.12,
            w / 2.0 - 0.12,
        ),
    );
    if kind == "double" {
        b.add(
            "windshield_upper",
            glass,
            cuboid_between(
                [-w / 2.0 + 0.15, y0 - 0.02, h * 0.58],
                [w / 2.0 - 0.15, y0 + 0.03, h - 0.3],
            ),
        );
    }
    b.add(
        "sign",
        sign,
        cuboid_between(
            [-w / 2.0 + 0.4, y0 + rake * 0.97 - 0.03, wz1 + 0.04],
            [w / 2.0 - 0.4, y0 + rake + 0.04, wz1 + 0.22],
        ),
    );
    // Side windows: one or two rows of panes on both sides.
    let rows: Vec<(f64, f64)> = match kind {
        "double" => vec![(1.2, h * 0.46), (h * 0.6, h - 0.35)],
        "coach" => vec![(1.4, h - 0.3)],
        "minibus" => vec![(1.05, h - 0.3)],
        _ => vec![(1.15, h - 0.35)],
    };
    let pitch = b.r(1.0, 1.5);
    let ys = y0 + rake + 0.4;
    let ye = y1 - 0.4;
    let nw = (((ye - ys) / pitch).round() as usize).max(2);
    let gap = b.r(0.08, 0.18);
    let pw = (ye - ys) / nw as f64;
    for (ri, (z0, z1)) in rows.iter().enumerate() {
        for i in 0..nw {
            let a = ys + i as f64 * pw + gap / 2.0;
            let bb = ys + (i + 1) as f64 * pw - gap / 2.0;
            b.add_pair(
                &format!("window_{ri}_{i}"),
                glass,
                cuboid_between([w / 2.0 - 0.02, a, *z0], [w / 2.0 + 0.015, bb, *z1]),
            );
        }
    }
    b.add(
        "rear_window",
        glass,
        cuboid_between(
            [-w / 2.0 + 0.25, y1 - 0.01, rows[0].0 + 0.2],
            [w / 2.0 - 0.25, y1 + 0.02, rows[rows.len() - 1].1],
        ),
    );
    b.add(
        "door",
        glass,
        cuboid_between(
            [w / 2.0 - 0.02, y0 + rake + 0.05, c + 0.15],
            [w / 2.0 + 0.02, y0 + rake + 1.2, rows[0].1],
        ),
    );
    b.add_pair(
        "headlight",
        light,
        cuboid_between(
            [w / 2.0 - 0.45, y0 - 0.03, 0.55],
            [w / 2.0 - 0.12, y0 + 0.05, 0.72],
        ),
    );
    b.add(
        "bumper",
        trim,
        cuboid_between([-w / 2.0, y0 - 0.08, c], [w / 2.0, y0 + 0.1, c + 0.3]),
    );
    b.add(
        "rear_bumper",
        trim,
        cuboid_between([-w / 2.0, y1 - 0.1, c], [w / 2.0, y1 + 0.08, c + 0.3]),
    );
    if kind != "double" && b.chance(0.6) {
        let al = b.r(1.5, 3.0);
        b.add(
            "roof_unit",
            hub,
            cuboid_between(
                [-w / 2.0 + 0.5, -al / 2.0, h - 0.02],
                [w / 2.0 - 0.5, al / 2.0, h + 0.25],
            ),
        );
    }
    // Axles: one front, one or two rear.
    let tw = b.r(0.26, 0.34);
    let mut axles = vec![y0 + rake.max(0.3) + b.r(1.6, 2.4)];
    let rear = y1 - b.r(2.0, 3.0).min(l * 0.25);
    axles.push(rear);
    if kind == "coach" && b.chance(0.5) {
        axles.push(rear - 1.3);
    }
    for (i, y) in axles.iter().enumerate() {
        for (side, x) in [
            ("r", w / 2.0 - tw / 2.0 + 0.02),
            ("l", -w / 2.0 + tw / 2.0 - 0.02),
        ] {
            wheel(
                b,
                &format!("wheel_{i}_{side}"),
                [x, *y, wr],
                wr,
                tw,
                0.55,
                tyre,
                hub,
            );
        }
    }
}

/// Side profile of a windshield pane lying on a raked bus front.
fn front_face(y0: f64, rake: f64, z0: f64, z1: f64, h: f64) -> Vec<[f64; 2]> {
    // The body front runs from (y0, 0.45h) via (y0 + 0.3 rake, h − 0.1) to (y0 + rake, h).
    let front_y = |z: f64| {
        if rake < 0.05 || z <= 0.45 * h {
            y0
        } else {
            let t = ((z - 0.45 * h) / (0.55 * h - 0.1)).clamp(0.0, 1.0);
            y0 + rake * 0.3 * t
        }
    };
    let (a, b) = (front_y(z0), front_y(z1));
    vec![
        [a - 0.03, z0],
        [a + 0.04, z0],
        [b + 0.04, z1],
        [b - 0.03, z1],
    ]
}

pub fn train(b: &mut Builder) {
    let kind = b.kind(&["diesel", "electric", "highspeed", "commuter", "steam"]);
    b.variant = kind.to_string();
    let w = b.r(2.9, 3.2);
    let h = b.r(3.7, 4.2);
    let c = 0.9;
    let colours = [
        [0.8, 0.1, 0.1],
        [0.1, 0.25, 0.6],
        [0.9, 0.9, 0.9],
        [0.95, 0.7, 0.1],
        [0.15, 0.45, 0.2],
        [0.25, 0.25, 0.28],
    ];
    let base = b.pick(&colours);
    let paint = b.jitter(base, 0.05);
    let body = b.mat("body", paint);
    let stripe_c = b.pick(&[
        [0.95, 0.95, 0.95],
        [0.9, 0.8, 0.1],
        [0.1, 0.1, 0.5],
        [0.8, 0.1, 0.1],
    ]);
    let stripe = b.mat("stripe", stripe_c);
    let glass = b.mat("window", [0.07, 0.1, 0.2]);
    let steel = b.mat("steel", [0.25, 0.25, 0.27]);
    let wheel_m = b.mat("wheel", [0.45, 0.45, 0.47]);
    let light = b.mat("headlight", [0.95, 0.95, 0.8]);

    if kind == "steam" {
        steam_loco(b, w, body, steel, wheel_m, glass, light);
        return;
    }
    let n_cars = match kind {
        "diesel" => b.int(1, 1),
        "electric" => b.int(1, 2),
        _ => b.pick(&[1, 1, 2, 3]),
    };
    let car_l = match kind {
        "diesel" => b.r(15.0, 20.0),
        "highspeed" => b.r(17.0, 22.0),
        _ => b.r(16.0, 21.0),
    };
    let roof_r = match kind {
        "highspeed" => b.r(0.7, 1.1),
        _ => b.pick(&[0.15, 0.4, 0.8]),
    };
    let k = 3;
    let gap = 0.8;
    let mut y = -0.5 * (n_cars as f64 * car_l + (n_cars - 1) as f64 * gap);
    for ci in 0..n_cars {
        let (ya, yb) = (y, y + car_l);
        let is_front = ci == 0;
        if is_front && kind == "highspeed" {
            // Streamlined nose: sections shrink and drop towards the tip.
            let nl = b.r(4.0, 7.0);
            let ns = b.seg(6);
            let mut rings = Vec::new();
            for i in 0..=ns {
                let t = i as f64 / ns as f64; // 0 = tip, 1 = full section
                let s = (1.0 - (1.0 - t).powi(2)).sqrt().max(0.12);
                let top = c + (h - c) * (0.35 + 0.65 * s);
                let ww = w * (0.25 + 0.75 * s.sqrt());
                rings.push(rr_ring(
                    ya + nl * t,
                    ww,
                    c + 0.1 * (1.0 - t),
                    top,
                    roof_r.min(0.45 * (top - c)),
                    k,
                ));
            }
            rings.push(rr_ring(yb, w, c, h, roof_r, k));
            let tip = [0.0, ya - 0.15, c + (h - c) * 0.3];
            b.add("car_0_body", body, loft(rings, Cap::Apex(tip), Cap::Flat));
            b.add(
                "cab_window",
                glass,
                cuboid_between(
                    [-w * 0.3, ya + nl * 0.55, c + (h - c) * 0.68],
                    [w * 0.3, ya + nl * 0.8, c + (h - c) * 0.86],
                )
                .rotate(
                    [0.0, ya + nl * 0.67, c + (h - c) * 0.77],
                    [1.0, 0.0, 0.0],
                    -0.35,
                ),
            );
            b.add_pair(
                "headlight",
                light,
                cuboid_between([w * 0.12, ya + 0.4, c + 0.45], [w * 0.3, ya + 0.9, c + 0.6]),
            );
        } else {
            let cab_rake = if is_front { b.r(0.2, 1.2) } else { 0.0 };
            let rings = if cab_rake > 0.0 {
                vec![
                    rr_ring(ya, w, c, h * 0.62, 0.1, k),
                    rr_ring(ya + cab_rake, w, c, h, roof_r, k),
                    rr_ring(yb, w, c, h, roof_r, k),
                ]
            } else {
                vec![
                    rr_ring(ya, w, c, h, roof_r, k),
                    rr_ring(yb, w, c, h, roof_r, k),
                ]
            };
            b.add(
                &format!("car_{ci}_body"),
                body,
                loft(rings, Cap::Flat, Cap::Flat),
            );
            if is_front {
                let z0 = h * 0.64;
                let z1 = h - 0.35;
                let pane = [
                    [ya + cab_rake * 0.05 - 0.05, z0 - 0.1],
                    [ya + cab_rake * 0.2 + 0.05, z0 - 0.1],
                    [ya + cab_rake * 0.9 + 0.05, z1],
                    [ya + cab_rake * 0.7 - 0.05, z1],
                ];
                b.add(
                    "cab_window",
                    glass,
                    extrude_yz(&pane, -w / 2.0 + 0.25, w / 2.0 - 0.25),
                );
                b.add_pair(
                    "headlight",
                    light,
                    cuboid_between(
                        [w / 2.0 - 0.7, ya - 0.04, c + 0.5],
                        [w / 2.0 - 0.35, ya + 0.06, c + 0.75],
                    ),
                );
                b.add(
                    "coupler",
                    steel,
                    cuboid_between([-0.2, ya - 0.4, c - 0.1], [0.2, ya + 0.1, c + 0.25]),
                );
            }
        }
        // Livery stripe and window band.
        b.add_pair(
            &format!("car_{ci}_stripe"),
            stripe,
            cuboid_between(
                [w / 2.0 - 0.02, ya + 1.5, c + 0.5],
                [w / 2.0 + 0.015, yb - 0.4, c + 0.75],
            ),
        );
        let (wz0, wz1) = (c + (h - c) * 0.45, c + (h - c) * 0.78);
        if kind == "diesel" {
            b.add_pair(
                &format!("car_{ci}_grille"),
                steel,
                cuboid_between(
                    [w / 2.0 - 0.02, ya + 4.0, wz0],
                    [w / 2.0 + 0.02, yb - 2.0, wz1],
                ),
            );
            b.add_pair(
                "cab_side_window",
                glass,
                cuboid_between(
                    [w / 2.0 - 0.02, ya + 1.4, wz0],
                    [w / 2.0 + 0.02, ya + 2.6, wz1],
                ),
            );
        } else {
            let pitch = b.r(1.6, 2.6);
            let ys = ya + 2.5;
            let nw = (((yb - 1.0 - ys) / pitch) as usize).max(1);
            for i in 0..nw {
                let a = ys + i as f64 * pitch;
                b.add_pair(
                    &format!("car_{ci}_window_{i}"),
                    glass,
                    cuboid_between(
                        [w / 2.0 - 0.02, a, wz0],
                        [w / 2.0 + 0.015, a + pitch * 0.75, wz1],
                    ),
                );
            }
        }
        // Bogies with two axles each.
        for (bi, by) in [(0, ya + car_l * 0.16), (1, yb - car_l * 0.16)] {
            b.add(
                &format!("car_{ci}_bogie_{bi}"),
                steel,
                cuboid_between([-w * 0.38, by - 1.4, 0.35], [w * 0.38, by + 1.4, c]),
            );
            for (ai, ay) in [(0, by - 0.9), (1, by + 0.9)] {
                for (side, x) in [("r", 0.75), ("l", -0.75)] {
                    b.add(
                        &format!("car_{ci}_wheel_{bi}{ai}{side}"),
                        wheel_m,
                        cylinder([x - 0.07, ay, 0.45], [x + 0.07, ay, 0.45], 0.45, b.seg(12)),
                    );
                }
            }
        }
        if kind == "electric" && ci == 0 {
            pantograph(b, ya + car_l * 0.6, h, steel);
        }
        if ci + 1 < n_cars {
            b.add(
                &format!("gangway_{ci}"),
                steel,
                cuboid_between(
                    [-w * 0.35, yb - 0.05, c + 0.2],
                    [w * 0.35, yb + gap + 0.05, h - 0.4],
                ),
            );
        }
        y = yb + gap;
    }
}

fn pantograph(b: &mut Builder, y: f64, h: f64, steel: u32) {
    let top = h + b.r(0.8, 1.3);
    let n = b.seg(5);
    b.add(
        "panto_base",
        steel,
        cuboid_between([-0.6, y - 0.6, h - 0.05], [0.6, y + 0.6, h + 0.12]),
    );
    b.add(
        "panto_arm_lower",
        steel,
        tube(
            &[[0.0, y - 0.5, h + 0.1], [0.0, y + 0.4, (h + top) / 2.0]],
            0.04,
            n,
        ),
    );
    b.add(
        "panto_arm_upper",
        steel,
        tube(
            &[[0.0, y + 0.4, (h + top) / 2.0], [0.0, y - 0.3, top]],
            0.035,
            n,
        ),
    );
    b.add(
        "panto_head",
        steel,
        cuboid_between([-0.8, y - 0.38, top], [0.8, y - 0.22, top + 0.06]),
    );
}

fn steam_loco(
    b: &mut Builder,
    w: f64,
    body: u32,
    steel: u32,
    wheel_m: u32,
    glass: u32,
    light: u32,
) {
    let l = b.r(11.0, 15.0);
    let (y0, y1) = (-l / 2.0, l / 2.0);
    let c = 1.0;
    let br = b.r(0.75, 0.95);
    let bz = c + 0.3 + br;
    let cab_l = b.r(2.5, 3.5);
    let tender = b.chance(0.6);
    let cab_y1 = if tender { y1 - b.r(4.5, 6.0) } else { y1 };
    let cab_y0 = cab_y1 - cab_l;
    let n = b.seg(16);
    b.add(
        "running_board",
        steel,
        cuboid_between([-w / 2.0, y0 + 0.3, c], [w / 2.0, cab_y1, c + 0.3]),
    );
    b.add(
        "boiler",
        body,
        cylinder([0.0, y0 + 0.9, bz], [0.0, cab_y0, bz], br, n),
    );
    b.add(
        "smokebox_door",
        steel,
        cylinder([0.0, y0 + 0.7, bz], [0.0, y0 + 0.95, bz], br * 0.95, n),
    );
    b.add(
        "headlight",
        light,
        cylinder(
            [0.0, y0 + 0.55, bz + br + 0.1],
            [0.0, y0 + 0.75, bz + br + 0.1],
            0.16,
            b.seg(8),
        ),
    );
    let ch = b.r(0.6, 1.1);
    b.add(
        "chimney",
        steel,
        frustum(
            [0.0, y0 + 1.6, bz + br * 0.8],
            [0.0, y0 + 1.6, bz + br + ch],
            0.22,
            0.3,
            b.seg(10),
        ),
    );
    b.add(
        "dome",
        body,
        ellipsoid(
            [0.0, (y0 + cab_y0) * 0.5, bz + br * 0.9],
            [0.35, 0.5, 0.4],
            b.seg(10),
            b.seg(5),
        ),
    );
    let top = bz + br + b.r(0.9, 1.3);
    b.add(
        "cab",
        body,
        cuboid_between([-w / 2.0, cab_y0, c + 0.3], [w / 2.0, cab_y1, top - 0.1]),
    );
    b.add(
        "cab_roof",
        steel,
        cuboid_between(
            [-w / 2.0 - 0.1, cab_y0 - 0.15, top - 0.1],
            [w / 2.0 + 0.1, cab_y1 + 0.2, top],
        ),
    );
    b.add_pair(
        "cab_window",
        glass,
        cuboid_between(
            [w / 2.0 - 0.02, cab_y0 + 0.4, top - 1.0],
            [w / 2.0 + 0.02, cab_y1 - 0.4, top - 0.4],
        ),
    );
    if tender {
        b.add(
            "tender",
            body,
            cuboid_between(
                [-w / 2.0 + 0.05, cab_y1 + 0.3, c],
                [w / 2.0 - 0.05, y1, top - 0.6],
            ),
        );
        b.add(
            "tender_frame",
            steel,
            cuboid_between([-w * 0.35, cab_y1 + 0.4, 0.3], [w * 0.35, y1 - 0.2, c]),
        );
    }
    b.add(
        "buffer_beam",
        steel,
        cuboid_between([-w / 2.0, y0, c - 0.3], [w / 2.0, y0 + 0.3, c + 0.3]),
    );
    // Driving wheels: two to four pairs of large wheels.
    let nd = b.int(2, 4);
    let dr = b.r(0.7, 0.95);
    let span = (cab_y1 - 0.6) - (y0 + 2.2);
    let step = span / nd as f64;
    for i in 0..nd {
        let y = y0 + 2.2 + step * (i as f64 + 0.5);
        for (side, x) in [("r", w / 2.0 - 0.35), ("l", -w / 2.0 + 0.35)] {
            b.add(
                &format!("driver_{i}_{side}"),
                wheel_m,
                cylinder(
                    [x - 0.08, y, dr],
                    [x + 0.08, y, dr],
                    dr.min(step * 0.48),
                    b.seg(16),
                ),
            );
        }
    }
    b.add_pair(
        "rod",
        steel,
        cuboid_between(
            [w / 2.0 - 0.22, y0 + 2.2 + step * 0.5, dr - 0.08],
            [
                w / 2.0 - 0.16,
                y0 + 2.2 + step * (nd as f64 - 0.5),
                dr + 0.08,
            ],
        ),
    );
}
