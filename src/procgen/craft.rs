//! Aeroplanes and boats. Front (nose, bow) is −Y.

use super::geom::*;
use super::Builder;

/// An aerofoil-like lens section: leading edge at `le`, chord along `cd`,
/// thickness along `td`.
fn foil(le: V3, cd: V3, td: V3, chord: f64, thick: f64) -> Vec<V3> {
    let pts = [
        (0.0, 0.0),
        (0.08, 0.38),
        (0.3, 0.5),
        (0.65, 0.3),
        (1.0, 0.03),
        (1.0, -0.03),
        (0.65, -0.18),
        (0.3, -0.3),
        (0.08, -0.25),
    ];
    pts.iter()
        .map(|&(a, t)| add(le, add(scale(cd, a * chord), scale(td, t * thick))))
        .collect()
}

/// A tapered, swept surface between a root and a tip section (wings, fins).
fn wing(root_le: V3, root_c: f64, tip_le: V3, tip_c: f64, thick: f64, vertical: bool) -> Solid {
    let cd = [0.0, 1.0, 0.0];
    let td = if vertical {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    loft(
        vec![
            foil(root_le, cd, td, root_c, thick * root_c),
            foil(tip_le, cd, td, tip_c, thick * tip_c),
        ],
        Cap::Flat,
        Cap::Flat,
    )
}

/// A fuselage of revolution along y from `y0` (nose) to `y1` (tail) with radius
/// `r(t)` and centre height `z(t)`, t in [0, 1].
fn fuselage(
    b: &Builder,
    y0: f64,
    y1: f64,
    r: impl Fn(f64) -> f64,
    z: impl Fn(f64) -> f64,
    squash: f64,
) -> Solid {
    let ns = b.seg(14);
    let n = b.seg(14);
    let mut rings = Vec::new();
    for i in 1..ns {
        let t = i as f64 / ns as f64;
        let t = t * t * (3.0 - 2.0 * t) * 0.5 + t * 0.5; // denser at the ends
        let y = y0 + (y1 - y0) * t;
        rings.push(ellipse(
            [0.0, y, z(t)],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            r(t),
            r(t) * squash,
            n,
        ));
    }
    loft(
        rings,
        Cap::Apex([0.0, y0, z(0.0)]),
        Cap::Apex([0.0, y1, z(1.0)]),
    )
}

pub fn aeroplane(b: &mut Builder) {
    const KINDS: [&str; 8] = [
        "airliner",
        "airliner",
        "fighter",
        "propeller",
        "twinprop",
        "bizjet",
        "glider",
        "flyingwing",
    ];
    // Version 1 of the generator had the first six.
    let kind = b.kind(&KINDS[..if b.generator >= 2 { 8 } else { 6 }]);
    b.variant = kind.to_string();
    let livery = b.pick(&[
        [0.92, 0.92, 0.94],
        [0.85, 0.86, 0.9],
        [0.95, 0.95, 0.95],
        [0.8, 0.15, 0.1],
        [0.9, 0.8, 0.1],
    ]);
    let paint = if kind == "fighter" {
        b.jitter([0.45, 0.48, 0.5], 0.05)
    } else if matches!(kind, "glider" | "flyingwing") && b.chance(0.5) {
        // Models and sailplanes: white, or loud colours.
        let c = b.pick(&[
            [0.95, 0.3, 0.1],
            [0.95, 0.85, 0.1],
            [0.2, 0.4, 0.9],
            [0.9, 0.2, 0.5],
        ]);
        b.jitter(c, 0.05)
    } else {
        b.jitter(livery, 0.03)
    };
    let body = b.mat("fuselage", paint);
    let accent_c = b.pick(&[
        [0.1, 0.2, 0.6],
        [0.8, 0.1, 0.1],
        [0.1, 0.5, 0.3],
        [0.95, 0.6, 0.1],
    ]);
    let accent = b.mat("tail", accent_c);
    let glass = b.mat("window", [0.06, 0.1, 0.2]);
    let metal = b.mat("engine", [0.6, 0.6, 0.63]);
    let dark = b.mat("intake", [0.08, 0.08, 0.08]);

    let l = match kind {
        "airliner" => b.r(30.0, 60.0),
        "fighter" => b.r(14.0, 20.0),
        "propeller" => b.r(7.0, 10.0),
        "twinprop" => b.r(14.0, 24.0),
        "glider" => b.r(6.0, 9.0),
        "flyingwing" => b.r(1.0, 1.6),
        _ => b.r(14.0, 22.0),
    };
    let rr = l * match kind {
        "airliner" => b.r(0.045, 0.06),
        "fighter" => b.r(0.05, 0.065),
        "propeller" => b.r(0.07, 0.09),
        "glider" => b.r(0.045, 0.06),
        "flyingwing" => b.r(0.06, 0.09),
        _ => b.r(0.055, 0.07),
    };
    let (y0, y1) = (-l / 2.0, l / 2.0);
    let nose = match kind {
        "fighter" => b.r(0.25, 0.35),
        "propeller" => 0.12,
        "flyingwing" => b.r(0.25, 0.35),
        _ => b.r(0.1, 0.16),
    };
    let tail_up = match kind {
        "fighter" => 0.1,
        "glider" => 0.3,
        _ => 0.6,
    };
    // A sailplane's pod narrows to a thin boom from a third of its length.
    let tail_start = match kind {
        "glider" => b.r(0.3, 0.38),
        "flyingwing" => b.r(0.55, 0.65),
        _ => b.r(0.62, 0.72),
    };
    let r_of = move |t: f64| {
        if t < nose {
            let s = t / nose;
            rr * (1.0 - (1.0 - s).powi(2)).sqrt().max(0.02)
        } else if t > tail_start {
            let s = (t - tail_start) / (1.0 - tail_start);
            rr * (1.0 - 0.85 * s.powf(1.3))
        } else {
            rr
        }
    };
    let z_of = move |t: f64| {
        if t > tail_start {
            rr * tail_up * (t - tail_start) / (1.0 - tail_start)
        } else {
            0.0
        }
    };
    let squash = if kind == "fighter" { 0.8 } else { 1.0 };
    b.add("fuselage", body, fuselage(b, y0, y1, r_of, z_of, squash));

    // Main wings.
    let span = l * match kind {
        "airliner" => b.r(0.85, 1.1),
        "fighter" => b.r(0.6, 0.8),
        "propeller" => b.r(1.1, 1.4),
        "twinprop" => b.r(1.0, 1.25),
        "glider" => b.r(1.9, 2.6),
        "flyingwing" => b.r(2.2, 3.2),
        _ => b.r(0.8, 1.0),
    };
    let sweep: f64 = match kind {
        "airliner" => b.r(25.0, 35.0),
        "fighter" => b.r(35.0, 55.0),
        "bizjet" => b.r(20.0, 30.0),
        "glider" => b.r(0.0, 3.0),
        "flyingwing" => b.r(22.0, 40.0),
        _ => b.r(0.0, 6.0),
    }
    .to_radians();
    let root_c = l * match kind {
        "fighter" => b.r(0.35, 0.45),
        "airliner" => b.r(0.16, 0.2),
        "glider" => b.r(0.08, 0.11),
        "flyingwing" => b.r(0.55, 0.75),
        _ => b.r(0.13, 0.17),
    };
    let taper = match kind {
        "fighter" => b.r(0.1, 0.3),
        "propeller" => b.r(0.6, 0.9),
        "glider" => b.r(0.35, 0.55),
        "flyingwing" => b.r(0.3, 0.5),
        _ => b.r(0.25, 0.4),
    };
    let high_wing = kind == "glider" || (matches!(kind, "propeller" | "twinprop") && b.chance(0.5));
    let wz = match kind {
        "glider" => rr * 0.55,
        "flyingwing" => 0.0,
        _ if high_wing => rr * 0.8,
        _ => -rr * 0.45,
    };
    let dihedral = match kind {
        "glider" => b.r(0.03, 0.08),
        _ if high_wing => 0.0,
        _ => b.r(0.02, 0.1),
    };
    let wy = if kind == "flyingwing" {
        y0 + l * b.r(0.1, 0.2)
    } else {
        y0 + l * b.r(0.38, 0.48) - root_c * 0.3
    };
    let semi = span / 2.0;
    let tip_le = [
        semi,
        wy + (semi - rr * 0.5) * sweep.tan(),
        wz + semi * dihedral,
    ];
    b.add_pair(
        "wing",
        body,
        wing(
            [rr * 0.5, wy, wz],
            root_c,
            tip_le,
            root_c * taper,
            0.1,
            false,
        ),
    );

    if kind == "flyingwing" {
        flying_wing_parts(
            b,
            body,
            accent,
            glass,
            dark,
            [semi, tip_le[1], tip_le[2]],
            root_c * taper,
            rr,
            y0,
            y1,
            l,
        );
        return;
    }

    // Tail: horizontal stabilisers and fin(s); T-tail sometimes.
    let fin_c = l * b.r(0.12, 0.17);
    let fin_h = if kind == "fighter" {
        rr * b.r(2.0, 2.8)
    } else {
        rr * b.r(2.2, 3.2)
    };
    let fin_sweep = b.r(0.4, 0.9);
    let fz = z_of(0.92) + r_of(0.92) * 0.5;
    let fy = y1 - fin_c * 1.05;
    let twin_fin = kind == "fighter" && b.chance(0.6);
    let fin = |x: f64, cant: f64| {
        wing(
            [x, fy, fz],
            fin_c,
            [x + cant * fin_h, fy + fin_h * fin_sweep, fz + fin_h],
            fin_c * 0.45,
            0.1,
            true,
        )
    };
    if twin_fin {
        b.add_pair("fin", body, fin(rr * 0.5, 0.25));
    } else {
        b.add("fin", accent, fin(0.0, 0.0));
    }
    let t_tail = (kind == "glider" && b.chance(0.6))
        || (matches!(kind, "bizjet" | "twinprop" | "airliner") && b.chance(0.35) && !twin_fin);
    let stab_span = span
        * if kind == "glider" {
            b.r(0.13, 0.19)
        } else {
            b.r(0.28, 0.38)
        };
    let stab_c = fin_c * b.r(0.7, 0.95);
    let (sy, sz) = if t_tail {
        (fy + fin_h * fin_sweep * 0.95, fz + fin_h * 0.95)
    } else {
        (y1 - stab_c * 1.1, z_of(0.9))
    };
    b.add_pair(
        "stabiliser",
        body,
        wing(
            [0.0, sy, sz],
            stab_c,
            [
                stab_span / 2.0,
                sy + stab_span / 2.0 * sweep.tan() * 0.8 + stab_c * 0.2,
                sz + 0.02 * stab_span,
            ],
            stab_c * 0.45,
            0.09,
            false,
        ),
    );

    match kind {
        "airliner" => {
            let four = b.chance(0.3) && l > 40.0;
            let er = rr * b.r(0.4, 0.55);
            let xs: Vec<f64> = if four { vec![0.33, 0.62] } else { vec![0.36] };
            for (i, f) in xs.iter().enumerate() {
                let x = semi * f;
                let yle = wy + (x - rr * 0.5) * sweep.tan();
                let zc = wz + x * dihedral - er * 1.25;
                let n = b.seg(12);
                b.add_pair(
                    &format!("engine_{i}"),
                    metal,
                    frustum(
                        [x, yle - er * 2.2, zc],
                        [x, yle + er * 1.6, zc],
                        er,
                        er * 0.8,
                        n,
                    ),
                );
                b.add_pair(
                    &format!("intake_{i}"),
                    dark,
                    cylinder(
                        [x, yle - er * 2.25, zc],
                        [x, yle - er * 2.1, zc],
                        er * 0.85,
                        n,
                    ),
                );
                b.add_pair(
                    &format!("pylon_{i}"),
                    body,
                    cuboid_between(
                        [x - 0.08 * er, yle - er * 0.5, zc],
                        [x + 0.08 * er, yle + er * 1.2, zc + er * 1.2],
                    ),
                );
            }
            // Cabin window strip and cockpit.
            b.add_pair(
                "window_strip",
                glass,
                cuboid_between(
                    [rr * 0.9, y0 + l * 0.16, rr * 0.2],
                    [rr * 1.01, y0 + l * tail_start, rr * 0.32],
                ),
            );
            b.add(
                "cockpit",
                glass,
                cuboid_between(
                    [-rr * 0.55, y0 + l * nose * 0.55, rr * 0.3],
                    [rr * 0.55, y0 + l * nose * 0.8, rr * 0.62],
                ),
            );
        }
        "bizjet" => {
            let er = rr * 0.45;
            let ey = y1 - l * 0.3;
            b.add_pair(
                "engine",
                metal,
                frustum(
                    [rr * 1.55, ey, rr * 0.5],
                    [rr * 1.55, ey + er * 4.0, rr * 0.5],
                    er,
                    er * 0.75,
                    b.seg(12),
                ),
            );
            b.add_pair(
                "pylon",
                body,
                cuboid_between(
                    [rr * 0.7, ey + er, rr * 0.4],
                    [rr * 1.2, ey + er * 2.5, rr * 0.6],
                ),
            );
            b.add_pair(
                "window_strip",
                glass,
                cuboid_between(
                    [rr * 0.9, y0 + l * 0.2, rr * 0.15],
                    [rr * 1.01, y0 + l * 0.55, rr * 0.35],
                ),
            );
            b.add(
                "cockpit",
                glass,
                cuboid_between(
                    [-rr * 0.55, y0 + l * nose * 0.5, rr * 0.3],
                    [rr * 0.55, y0 + l * nose * 0.85, rr * 0.62],
                ),
            );
        }
        "glider" => {
            b.add(
                "canopy",
                glass,
                ellipsoid(
                    [0.0, y0 + l * (nose + 0.06), rr * 0.55],
                    [rr * 0.6, l * 0.12, rr * 0.55],
                    b.seg(12),
                    b.seg(6),
                ),
            );
            if b.chance(0.4) {
                // A self-launching sailplane's or an electric model's nose propeller.
                let hub = [0.0, y0 - rr * 0.05, 0.0];
                two_blade_propeller(b, dark, hub, -1.0, rr, (1.8, 2.4));
            }
        }
        "fighter" => {
            b.add(
                "canopy",
                glass,
                ellipsoid(
                    [0.0, y0 + l * (nose + 0.02), rr * 0.75],
                    [rr * 0.45, l * 0.09, rr * 0.5],
                    b.seg(12),
                    b.seg(6),
                ),
            );
            b.add_pair(
                "intake",
                dark,
                cuboid_between(
                    [rr * 0.7, y0 + l * 0.35, -rr * 0.5],
                    [rr * 1.3, y0 + l * 0.6, rr * 0.3],
                ),
            );
            b.add(
                "nozzle",
                dark,
                frustum(
                    [0.0, y1 - 0.3, z_of(0.98)],
                    [0.0, y1 + 0.6, z_of(1.0)],
                    rr * 0.5,
                    rr * 0.45,
                    b.seg(12),
                ),
            );
            if b.chance(0.5) {
                b.add_pair(
                    "missile",
                    metal,
                    cylinder(
                        [semi * 0.95, tip_le[1] - 1.0, tip_le[2] - 0.15],
                        [semi * 0.95, tip_le[1] + 2.0, tip_le[2] - 0.15],
                        0.09,
                        b.seg(6),
                    ),
                );
            }
        }
        _ => {
            // Propellers: at the nose, or on two wing nacelles.
            let blades = b.int(2, 4);
            let pr = if kind == "propeller" {
                rr * b.r(1.6, 2.0)
            } else {
                rr * b.r(1.1, 1.4)
            };
            let mut hubs = Vec::new();
            if kind == "propeller" {
                hubs.push([0.0, y0 - rr * 0.1, 0.0]);
            } else {
                let x = semi * b.r(0.28, 0.36);
                let yle = wy + (x - rr * 0.5) * sweep.tan();
                let zc = wz + x * dihedral;
                let nr = rr * 0.45;
                b.add_pair(
                    "nacelle",
                    metal,
                    frustum(
                        [x, yle - nr * 1.5, zc],
                        [x, yle + root_c * 1.1, zc],
                        nr,
                        nr * 0.5,
                        b.seg(12),
                    ),
                );
                hubs.push([x, yle - nr * 1.5, zc]);
                hubs.push([-x, yle - nr * 1.5, zc]);
            }
            for (hi, hpos) in hubs.iter().enumerate() {
                let sp = add(*hpos, [0.0, -rr * 0.45, 0.0]);
                b.add(
                    &format!("spinner_{hi}"),
                    dark,
                    cone(*hpos, sp, rr * 0.28, b.seg(10)),
                );
                for k in 0..blades {
                    let a = std::f64::consts::TAU * k as f64 / blades as f64 + 0.3;
                    let blade = cuboid([0.0, 0.0, pr * 0.5], [pr * 0.16, rr * 0.05, pr])
                        .rotate([0.0; 3], [0.0, 0.0, 1.0], 0.35)
                        .rotate([0.0; 3], [0.0, 1.0, 0.0], a)
                        .translate(add(*hpos, [0.0, -rr * 0.2, 0.0]));
                    b.add(&format!("blade_{hi}_{k}"), dark, blade);
                }
            }
            b.add(
                "cockpit",
                glass,
                cuboid_between(
                    [-rr * 0.7, y0 + l * 0.14, rr * 0.35],
                    [rr * 0.7, y0 + l * 0.3, rr * 0.85],
                ),
            );
            // Fixed landing gear.
            let gz = -rr * 1.0 - rr * 0.6;
            for (gi, x, y) in [
                (0, rr * 1.6, wy + root_c * 0.6),
                (1, -rr * 1.6, wy + root_c * 0.6),
                (2, 0.0, y0 + l * 0.08),
            ] {
                let wr = rr * 0.35;
                b.add(
                    &format!("gear_leg_{gi}"),
                    dark,
                    cylinder([x * 0.7, y, -rr * 0.5], [x, y, gz], rr * 0.06, b.seg(5)),
                );
                b.add(
                    &format!("gear_wheel_{gi}"),
                    dark,
                    cylinder([x - wr * 0.4, y, gz], [x + wr * 0.4, y, gz], wr, b.seg(10)),
                );
            }
        }
    }
}

pub fn boat(b: &mut Builder) {
    const KINDS: [&str; 6] = [
        "sailboat",
        "motorboat",
        "ship",
        "fishing",
        "rowboat",
        "galley",
    ];
    // Version 1 of the generator had the first five.
    let kind = b.kind(&KINDS[..if b.generator >= 2 { 6 } else { 5 }]);
    b.variant = kind.to_string();
    let (l, beam, depth, freeboard) = match kind {
        "ship" => {
            let l = b.r(60.0, 120.0);
            (l, l * b.r(0.13, 0.17), l * 0.05, l * b.r(0.05, 0.08))
        }
        "sailboat" => {
            let l = b.r(7.0, 14.0);
            (l, l * b.r(0.28, 0.34), l * 0.07, l * 0.06)
        }
        "rowboat" => {
            let l = b.r(3.0, 5.0);
            (l, l * b.r(0.3, 0.38), l * 0.07, l * 0.07)
        }
        "fishing" => {
            let l = b.r(10.0, 20.0);
            (l, l * b.r(0.3, 0.36), l * 0.08, l * 0.08)
        }
        "galley" => {
            // Oared warships are long and narrow, sailing merchantmen beamier.
            let l = b.r(18.0, 45.0);
            (l, l * b.r(0.12, 0.24), l * 0.05, l * b.r(0.04, 0.065))
        }
        _ => {
            let l = b.r(6.0, 12.0);
            (l, l * b.r(0.32, 0.38), l * 0.05, l * 0.06)
        }
    };
    let hull_c = b.pick(&[
        [0.95, 0.95, 0.95],
        [0.1, 0.15, 0.4],
        [0.7, 0.1, 0.1],
        [0.12, 0.12, 0.12],
        [0.2, 0.5, 0.3],
    ]);
    let hull_c = if kind == "galley" {
        // Tarred or oiled wood.
        b.pick(&[
            [0.35, 0.22, 0.12],
            [0.12, 0.1, 0.08],
            [0.5, 0.35, 0.2],
            [0.25, 0.2, 0.18],
        ])
    } else {
        hull_c
    };
    let hull_paint = b.jitter(hull_c, 0.04);
    let hull_m = b.mat("hull", hull_paint);
    let deck_c = b.jitter([0.65, 0.5, 0.32], 0.05);
    let deck_m = b.mat("deck", deck_c);
    let house = b.mat("cabin", [0.93, 0.93, 0.9]);
    let glass = b.mat("window", [0.06, 0.1, 0.2]);
    let metal = b.mat("mast", [0.7, 0.7, 0.72]);

    let (y0, y1) = (-l / 2.0, l / 2.0);
    let transom = match kind {
        "sailboat" => b.r(0.45, 0.7),
        "rowboat" => b.r(0.35, 0.6),
        "galley" => b.r(0.15, 0.35),
        _ => b.r(0.75, 0.9),
    };
    let vee = match kind {
        "motorboat" => b.r(0.4, 0.6),
        "ship" => b.r(0.85, 0.95),
        "galley" => b.r(0.6, 0.8),
        _ => b.r(0.5, 0.75),
    };
    let sheer_rise = b.r(0.1, 0.4) * freeboard;
    // Stations from the stern (t = 0) to just behind the bow (t ≈ 1).
    let ns = b.seg(16);
    let half_beam = |t: f64| {
        let f = (1.0 - t.powf(2.2)).max(0.0).sqrt();
        let s = transom + (1.0 - transom) * (t * 3.0).min(1.0).sqrt();
        0.5 * beam * f * s
    };
    let sheer = |t: f64| freeboard + sheer_rise * t * t;
    let keel = |t: f64| -depth * (1.0 - t.powi(3) * 0.8);
    let mut rings = Vec::new();
    let mut deck_rings = Vec::new();
    for i in 0..ns {
        let t = 0.97 * i as f64 / (ns - 1) as f64;
        let y = y1 - l * t;
        let hb = half_beam(t).max(0.01 * beam);
        let (zs, zk) = (sheer(t), keel(t));
        let sec = [
            (1.0, 1.0),
            (0.98, 0.55),
            (0.85, 0.2),
            (0.55 * vee + 0.2, 0.04),
            (0.0, 0.0),
        ];
        let mut ring = Vec::new();
        for &(fx, fz) in sec.iter() {
            ring.push([hb * fx, y, zk + (zs - zk) * fz]);
        }
        for &(fx, fz) in sec.iter().rev().skip(1) {
            ring.push([-hb * fx, y, zk + (zs - zk) * fz]);
        }
        rings.push(ring);
        let dh = l * 0.004 + 0.01;
        deck_rings.push(vec![
            [hb * 0.96, y, zs - dh],
            [hb * 0.96, y, zs + dh],
            [-hb * 0.96, y, zs + dh],
            [-hb * 0.96, y, zs - dh],
        ]);
    }
    let bow = [0.0, y0, sheer(1.0) + 0.02 * l];
    b.add("hull", hull_m, loft(rings, Cap::Flat, Cap::Apex(bow)));
    b.add(
        "deck",
        deck_m,
        loft(
            deck_rings,
            Cap::Flat,
            Cap::Apex([0.0, y0 + 0.02 * l, sheer(1.0) + 0.005 * l]),
        ),
    );
    let zd = freeboard;

    match kind {
        "sailboat" => {
            let mh = l * b.r(1.1, 1.5);
            let my = y0 + l * b.r(0.35, 0.45);
            let n = b.seg(6);
            b.add(
                "mast",
                metal,
                cylinder([0.0, my, zd], [0.0, my, zd + mh], l * 0.008, n),
            );
            let boom_l = l * b.r(0.35, 0.45);
            let bz = zd + l * 0.12;
            b.add(
                "boom",
                metal,
                cylinder([0.0, my, bz], [0.0, my + boom_l, bz], l * 0.006, n),
            );
            let sail = b.mat("sail", [0.97, 0.97, 0.95]);
            let main = [
                [my + 0.05, bz + 0.05],
                [my + boom_l, bz + 0.05],
                [my + 0.05, zd + mh * 0.95],
            ];
            b.add("mainsail", sail, extrude_yz(&main, -0.015, 0.015));
            if b.chance(0.7) {
                let jib = [
                    [my - 0.05, zd + mh * 0.85],
                    [my - 0.05, zd + 0.15],
                    [y0 + l * 0.06, zd + 0.1],
                ];
                b.add("jib", sail, extrude_yz(&jib, -0.015, 0.015));
            }
            b.add(
                "keel_fin",
                hull_m,
                wing(
                    [0.0, my - l * 0.02, keel(0.4)],
                    l * 0.18,
                    [0.0, my + l * 0.04, keel(0.4) - l * 0.12],
                    l * 0.12,
                    0.12,
                    true,
                ),
            );
            let ch = l * 0.05;
            b.add(
                "cabin",
                house,
                cuboid_between(
                    [-beam * 0.25, my + 0.2, zd - 0.02],
                    [beam * 0.25, my + l * 0.25, zd + ch],
                ),
            );
            b.add_pair(
                "porthole",
                glass,
                cuboid_between(
                    [beam * 0.25 - 0.01, my + 0.4, zd + ch * 0.4],
                    [beam * 0.25 + 0.01, my + l * 0.2, zd + ch * 0.75],
                ),
            );
        }
        "motorboat" => {
            let cy0 = y0 + l * b.r(0.3, 0.4);
            let cy1 = cy0 + l * b.r(0.2, 0.35);
            let ch = l * b.r(0.08, 0.12);
            let prof = [
                [cy0, zd - 0.02],
                [cy1, zd - 0.02],
                [cy1, zd + ch],
                [cy0 + ch * 1.3, zd + ch],
            ];
            b.add("cabin", house, extrude_yz(&prof, -beam * 0.38, beam * 0.38));
            let ws = [
                [cy0 + 0.05, zd + ch * 0.2],
                [cy0 + 0.12, zd + ch * 0.2],
                [cy0 + ch * 1.3 + 0.05, zd + ch * 0.9],
                [cy0 + ch * 1.3 - 0.03, zd + ch * 0.9],
            ];
            b.add(
                "windshield",
                glass,
                extrude_yz(&ws, -beam * 0.34, beam * 0.34),
            );
            b.add_pair(
                "side_window",
                glass,
                cuboid_between(
                    [beam * 0.38 - 0.01, cy0 + ch * 1.4, zd + ch * 0.45],
                    [beam * 0.38 + 0.015, cy1 - 0.15, zd + ch * 0.85],
                ),
            );
            if b.chance(0.6) {
                let motor = b.mat("motor", [0.1, 0.1, 0.1]);
                b.add(
                    "outboard",
                    motor,
                    cuboid_between([-0.2, y1, zd - 0.6], [0.2, y1 + 0.45, zd + 0.4]),
                );
            }
            if b.chance(0.5) {
                b.add_pair(
                    "rail",
                    metal,
                    tube(
                        &[
                            [beam * 0.42, cy1 + 0.2, zd + 0.4],
                            [beam * 0.3, y0 + l * 0.2, zd + 0.4],
                            [0.0, y0 + l * 0.04, zd + 0.4 + sheer_rise],
                        ],
                        0.025,
                        b.seg(5),
                    ),
                );
            }
        }
        "ship" => {
            let sh = b.mat("superstructure", [0.93, 0.93, 0.93]);
            let levels = b.int(2, 5);
            let sy0 = y1 - l * b.r(0.2, 0.32);
            let sy1 = y1 - l * 0.06;
            let lh = l * 0.028;
            for k in 0..levels {
                let shrink = k as f64 * l * 0.012;
                let wdt = beam * (0.8 - 0.06 * k as f64);
                let z0 = zd + k as f64 * lh;
                b.add(
                    &format!("deckhouse_{k}"),
                    sh,
                    cuboid_between(
                        [-wdt / 2.0, sy0 + shrink, z0 - 0.01],
                        [wdt / 2.0, sy1 - shrink * 0.5, z0 + lh],
                    ),
                );
                b.add_pair(
                    &format!("windows_{k}"),
                    glass,
                    cuboid_between(
                        [wdt / 2.0 - 0.02, sy0 + shrink + lh * 0.5, z0 + lh * 0.4],
                        [
                            wdt / 2.0 + 0.05,
                            sy1 - shrink * 0.5 - lh * 0.5,
                            z0 + lh * 0.7,
                        ],
                    ),
                );
            }
            let top = zd + levels as f64 * lh;
            b.add(
                "bridge_window",
                glass,
                cuboid_between(
                    [
                        -beam * 0.35,
                        sy0 + (levels - 1) as f64 * l * 0.012 - 0.05,
                        top - lh * 0.6,
                    ],
                    [
                        beam * 0.35,
                        sy0 + (levels - 1) as f64 * l * 0.012 + 0.05,
                        top - lh * 0.25,
                    ],
                ),
            );
            let funnels = b.int(1, 2);
            let fun_c = b.jitter([0.8, 0.2, 0.1], 0.1);
            let fun = b.mat("funnel", fun_c);
            for f in 0..funnels {
                let fy = sy0 - l * 0.04 - f as f64 * l * 0.08;
                b.add(
                    &format!("funnel_{f}"),
                    fun,
                    frustum(
                        [0.0, fy, zd],
                        [0.0, fy + l * 0.01, top + l * 0.05],
                        beam * 0.12,
                        beam * 0.1,
                        b.seg(12),
                    ),
                );
            }
            b.add(
                "mast",
                metal,
                cylinder(
                    [0.0, sy0 + l * 0.05, top],
                    [0.0, sy0 + l * 0.05, top + l * 0.1],
                    l * 0.003,
                    b.seg(6),
                ),
            );
            if b.chance(0.6) {
                // Cargo: rows of containers on the foredeck.
                let cc = b.pick(&[[0.7, 0.2, 0.1], [0.1, 0.3, 0.6], [0.2, 0.5, 0.2]]);
                let cont = b.mat("containers", cc);
                let rows = b.int(2, 5);
                let cl = (sy0 - l * 0.15 - (y0 + l * 0.15)) / rows as f64;
                for rix in 0..rows {
                    let ya = y0 + l * 0.15 + rix as f64 * cl;
                    let hh = l * 0.02 * b.int(1, 3) as f64;
                    b.add(
                        &format!("containers_{rix}"),
                        cont,
                        cuboid_between(
                            [-beam * 0.38, ya + 0.3, zd - 0.01],
                            [beam * 0.38, ya + cl - 0.3, zd + hh],
                        ),
                    );
                }
            }
        }
        "fishing" => {
            let wy0 = y0 + l * b.r(0.3, 0.45);
            let wh = l * b.r(0.1, 0.14);
            let wl = l * b.r(0.15, 0.22);
            b.add(
                "wheelhouse",
                house,
                cuboid_between(
                    [-beam * 0.3, wy0, zd - 0.02],
                    [beam * 0.3, wy0 + wl, zd + wh],
                ),
            );
            b.add(
                "wheelhouse_roof",
                hull_m,
                cuboid_between(
                    [-beam * 0.33, wy0 - 0.1, zd + wh],
                    [beam * 0.33, wy0 + wl + 0.1, zd + wh + 0.1],
                ),
            );
            b.add(
                "front_window",
                glass,
                cuboid_between(
                    [-beam * 0.25, wy0 - 0.03, zd + wh * 0.6],
                    [beam * 0.25, wy0 + 0.02, zd + wh * 0.9],
                ),
            );
            b.add_pair(
                "side_window",
                glass,
                cuboid_between(
                    [beam * 0.3 - 0.01, wy0 + 0.2, zd + wh * 0.6],
                    [beam * 0.3 + 0.02, wy0 + wl - 0.2, zd + wh * 0.9],
                ),
            );
            let my = wy0 - l * 0.12;
            let mh = l * b.r(0.4, 0.6);
            b.add(
                "mast",
                metal,
                cylinder([0.0, my, zd], [0.0, my, zd + mh], l * 0.008, b.seg(6)),
            );
            b.add(
                "boom",
                metal,
                cylinder(
                    [0.0, my, zd + mh * 0.6],
                    [0.0, y1 - l * 0.1, zd + mh * 0.2],
                    l * 0.006,
                    b.seg(6),
                ),
            );
        }
        "galley" => galley_parts(b, hull_m, deck_m, l, beam, zd, keel(0.0), &half_beam),
        _ => {
            // Rowboat: benches and a pair of oars.
            let wood = b.mat("bench", [0.55, 0.38, 0.2]);
            let nb = b.int(1, 3);
            for k in 0..nb {
                let y = y0 + l * (0.3 + 0.45 * k as f64 / nb.max(1) as f64);
                b.add(
                    &format!("bench_{k}"),
                    wood,
                    cuboid_between(
                        [-beam * 0.42, y, zd + 0.01],
                        [beam * 0.42, y + 0.25, zd + 0.06],
                    ),
                );
            }
            if b.chance(0.7) {
                let oy = y0 + l * 0.5;
                b.add_pair(
                    "oar",
                    wood,
                    tube(
                        &[
                            [beam * 0.45, oy, zd + 0.1],
                            [beam * 1.3, oy + 0.3, zd - 0.1],
                        ],
                        0.03,
                        b.seg(5),
                    ),
                );
            }
        }
    }
}

/// A tailless flying wing (RC models, UAVs): a short pod, a swept wing, fins
/// at the tips and often a pusher propeller. `tip` is the right tip's leading
/// edge, `tip_c` its chord.
#[allow(clippy::too_many_arguments)]
fn flying_wing_parts(
    b: &mut Builder,
    body: u32,
    accent: u32,
    glass: u32,
    dark: u32,
    tip: V3,
    tip_c: f64,
    rr: f64,
    y0: f64,
    y1: f64,
    l: f64,
) {
    let fin_h = tip_c * b.r(0.8, 1.4);
    let fin_c = tip_c * b.r(0.8, 1.0);
    b.add_pair(
        "fin",
        accent,
        wing(
            [tip[0], tip[1] + tip_c - fin_c, tip[2]],
            fin_c,
            [
                tip[0] + fin_h * 0.1,
                tip[1] + tip_c - fin_c * 0.5 + fin_h * 0.5,
                tip[2] + fin_h,
            ],
            fin_c * 0.5,
            0.08,
            true,
        ),
    );
    b.add(
        "canopy",
        glass,
        ellipsoid(
            [0.0, y0 + l * 0.25, rr * 0.6],
            [rr * 0.55, l * 0.12, rr * 0.5],
            b.seg(12),
            b.seg(6),
        ),
    );
    if b.chance(0.6) {
        let hub = [0.0, y1 + rr * 0.05, 0.0];
        two_blade_propeller(b, dark, hub, 1.0, rr, (2.0, 3.0));
    } else {
        b.add(
            "fin_centre",
            body,
            wing(
                [0.0, y1 - l * 0.3, rr * 0.5],
                l * 0.28,
                [0.0, y1 - l * 0.08, rr * 0.5 + tip_c],
                l * 0.12,
                0.08,
                true,
            ),
        );
    }
}

/// An ancient or medieval ship: upswept stem and stern posts, one mast with
/// a square sail on a yard (set or furled), and rows of oars or a stern
/// cabin. `half_beam(t)` is the hull's half width from the stern (t = 0) to
/// the bow (t = 1).
#[allow(clippy::too_many_arguments)]
fn galley_parts(
    b: &mut Builder,
    hull_m: u32,
    deck_m: u32,
    l: f64,
    beam: f64,
    zd: f64,
    zk: f64,
    half_beam: &dyn Fn(f64) -> f64,
) {
    let (y0, y1) = (-l / 2.0, l / 2.0);
    let n = b.seg(6);
    let post_r = l * 0.008;
    // Stern post curling up and forward; stem post rising at the bow.
    let rise = l * b.r(0.08, 0.16);
    let stern = bezier(
        [0.0, y1 - l * 0.02, zd],
        [0.0, y1 + l * 0.06, zd + rise * 0.4],
        [0.0, y1 + l * 0.01, zd + rise],
        6,
    );
    b.add("sternpost", hull_m, tube(&stern, post_r, n));
    let bow_rise = rise * b.r(0.4, 1.0);
    let stem = bezier(
        [0.0, y0 + l * 0.03, zd],
        [0.0, y0 - l * 0.02, zd + bow_rise * 0.5],
        [0.0, y0 - l * 0.01, zd + bow_rise],
        6,
    );
    b.add("stempost", hull_m, tube(&stem, post_r, n));
    let oared = beam < l * 0.18 || b.chance(0.3);
    if oared && b.chance(0.7) {
        // A bronze ram at the waterline.
        let metal = b.mat("ram", [0.45, 0.35, 0.2]);
        b.add(
            "ram",
            metal,
            cone(
                [0.0, y0 + l * 0.04, zk * 0.3],
                [0.0, y0 - l * 0.05, zk * 0.3],
                l * 0.012,
                b.seg(8),
            ),
        );
    }
    let mh = l * b.r(0.35, 0.6);
    let my = y0 + l * b.r(0.4, 0.5);
    // Its own name: "mast" is the grey metal of the modern boats, made above.
    let wood = b.mat("spar", [0.45, 0.32, 0.18]);
    b.add(
        "mast",
        wood,
        cylinder([0.0, my, zd], [0.0, my, zd + mh], l * 0.007, n),
    );
    let yard_w = beam * b.r(1.4, 2.4);
    let top = zd + mh * 0.95;
    b.add(
        "yard",
        wood,
        cylinder(
            [-yard_w / 2.0, my - l * 0.01, top],
            [yard_w / 2.0, my - l * 0.01, top],
            l * 0.005,
            n,
        ),
    );
    if b.chance(0.8) {
        // The square sail, plain or striped, hanging from the yard in front of the mast.
        let drop = mh * b.r(0.45, 0.7);
        let c0 = b.pick(&[
            [0.9, 0.85, 0.7],
            [0.75, 0.2, 0.15],
            [0.85, 0.8, 0.75],
            [0.2, 0.25, 0.5],
        ]);
        let c0 = b.jitter(c0, 0.05);
        let sail = b.mat("sail", c0);
        let stripes = if b.chance(0.5) { b.int(3, 7) } else { 1 };
        let other = if stripes > 1 {
            let c = b.pick(&[[0.8, 0.15, 0.1], [0.95, 0.95, 0.9], [0.15, 0.2, 0.45]]);
            b.mat("sail_stripe", c)
        } else {
            sail
        };
        let w = yard_w * 0.95;
        for k in 0..stripes {
            let x0 = -w / 2.0 + w * k as f64 / stripes as f64;
            let x1 = -w / 2.0 + w * (k + 1) as f64 / stripes as f64;
            let m = if k % 2 == 0 { sail } else { other };
            b.add(
                &format!("sail_{k}"),
                m,
                cuboid_between(
                    [x0, my - l * 0.02, top - drop],
                    [x1, my - l * 0.012, top - l * 0.004],
                ),
            );
        }
    }
    if oared {
        let oars = b.int(6, 18);
        let reach = beam * b.r(0.7, 1.1);
        for k in 0..oars {
            let t = 0.2 + 0.6 * k as f64 / (oars - 1).max(1) as f64;
            let y = y1 - l * t;
            let x = half_beam(t);
            b.add_pair(
                &format!("oar_{k}"),
                wood,
                tube(
                    &[
                        [x * 0.8, y, zd + l * 0.01],
                        [x + reach, y - l * 0.01, zk * 0.5],
                    ],
                    l * 0.003,
                    b.seg(4),
                ),
            );
        }
        if b.chance(0.3) {
            // Shields along the gunwale.
            let shield = b.mat("shield", [0.7, 0.6, 0.2]);
            for k in 0..oars {
                let t = 0.2 + 0.6 * (k as f64 + 0.5) / oars as f64;
                let y = y1 - l * t;
                let x = half_beam(t);
                b.add_pair(
                    &format!("shield_{k}"),
                    shield,
                    ellipsoid(
                        [x * 1.01, y, zd + l * 0.008],
                        [l * 0.004, l * 0.015, l * 0.015],
                        b.seg(8),
                        b.seg(4),
                    ),
                );
            }
        }
    } else {
        // A merchantman's cabin at the stern.
        let cl = l * b.r(0.1, 0.18);
        let ch = l * b.r(0.03, 0.05);
        b.add(
            "cabin",
            deck_m,
            cuboid_between(
                [-beam * 0.3, y1 - l * 0.12 - cl, zd - 0.01],
                [beam * 0.3, y1 - l * 0.12, zd + ch],
            ),
        );
    }
}

/// A spinner and two blades at `hub`, pointing `ahead` along y (−1: a nose
/// propeller, +1: a pusher), the blade radius `radius` (a range, in fuselage
/// radii `rr`) drawn after the spinner.
fn two_blade_propeller(
    b: &mut Builder,
    dark: u32,
    hub: V3,
    ahead: f64,
    rr: f64,
    radius: (f64, f64),
) {
    b.add(
        "spinner",
        dark,
        cone(
            hub,
            add(hub, [0.0, ahead * rr * 0.5, 0.0]),
            rr * 0.3,
            b.seg(10),
        ),
    );
    let pr = rr * b.r(radius.0, radius.1);
    for k in 0..2 {
        let a = std::f64::consts::PI * k as f64 + 0.4;
        let blade = cuboid([0.0, 0.0, pr * 0.5], [pr * 0.14, rr * 0.05, pr])
            .rotate([0.0; 3], [0.0, 1.0, 0.0], a)
            .translate(add(hub, [0.0, ahead * rr * 0.2, 0.0]));
        b.add(&format!("blade_{k}"), dark, blade);
    }
}
