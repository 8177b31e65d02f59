//! Closed, outward-wound part primitives (boxes, lofts, revolves, tubes).
//!
//! Every primitive returns a closed 2-manifold whose triangles are
//! counter-clockwise seen from outside, because the renderer back-face culls.
//! Coordinates are in the design frame (+Z up, front −Y, metres).

use std::f64::consts::TAU;

pub type V3 = [f64; 3];

pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// Two unit vectors spanning the plane orthogonal to `d`, with `u × v = d`.
pub fn basis(d: V3) -> (V3, V3) {
    let d = normalize(d);
    let h = if d[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let u = normalize(cross(h, d));
    let v = cross(d, u);
    (u, v)
}

/// One closed triangle mesh (a part before it gets a material).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Solid {
    pub positions: Vec<V3>,
    pub triangles: Vec<[u32; 3]>,
}

impl Solid {
    /// Signed volume (positive when outward-wound).
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let a = self.positions[t[0] as usize];
                let b = self.positions[t[1] as usize];
                let c = self.positions[t[2] as usize];
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    pub fn map(mut self, f: impl Fn(V3) -> V3) -> Solid {
        for p in &mut self.positions {
            *p = f(*p);
        }
        self
    }

    pub fn translate(self, t: V3) -> Solid {
        self.map(|p| add(p, t))
    }

    /// Rotation about the axis through `pivot` along `axis` (right-hand rule).
    pub fn rotate(self, pivot: V3, axis: V3, angle: f64) -> Solid {
        let k = normalize(axis);
        let (s, c) = angle.sin_cos();
        self.map(|p| {
            let v = sub(p, pivot);
            // Rodrigues' formula.
            let r = add(
                add(scale(v, c), scale(cross(k, v), s)),
                scale(k, dot(k, v) * (1.0 - c)),
            );
            add(r, pivot)
        })
    }

    /// Mirror image in the plane x = 0; the triangles are reversed so the
    /// part stays outward-wound.
    pub fn mirror_x(mut self) -> Solid {
        for p in &mut self.positions {
            p[0] = -p[0];
        }
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
        self
    }
}

/// Axis-aligned box from its centre and size.
pub fn cuboid(c: V3, s: V3) -> Solid {
    let h = scale(s, 0.5);
    let mut positions = Vec::with_capacity(8);
    for i in 0..8 {
        let sx = if i & 1 == 0 { -1.0 } else { 1.0 };
        let sy = if i & 2 == 0 { -1.0 } else { 1.0 };
        let sz = if i & 4 == 0 { -1.0 } else { 1.0 };
        positions.push([c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]]);
    }
    let quads = [
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
    ];
    let mut triangles = Vec::with_capacity(12);
    for q in quads {
        triangles.push([q[0], q[1], q[2]]);
        triangles.push([q[0], q[2], q[3]]);
    }
    Solid {
        positions,
        triangles,
    }
}

/// Box spanning two corners.
pub fn cuboid_between(a: V3, b: V3) -> Solid {
    let c = scale(add(a, b), 0.5);
    let s = [
        (b[0] - a[0]).abs(),
        (b[1] - a[1]).abs(),
        (b[2] - a[2]).abs(),
    ];
    cuboid(c, s)
}

/// Box spanning two corners with its edges along x rounded by `r`
/// (`k` points per rounded corner): cushions, soft arms.
pub fn soft_box(a: V3, b: V3, r: f64, k: usize) -> Solid {
    let (lo, hi) = (
        [a[0].min(b[0]), a[1].min(b[1]), a[2].min(b[2])],
        [a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2])],
    );
    let prof: Vec<[f64; 2]> = rounded_rect(hi[1] - lo[1], hi[2] - lo[2], r, k)
        .into_iter()
        .map(|p| [p[0] + 0.5 * (lo[1] + hi[1]), p[1] + 0.5 * (lo[2] + hi[2])])
        .collect();
    extrude_yz(&prof, lo[0], hi[0])
}

/// How a loft is closed at one end.
#[derive(Clone, Copy, Debug)]
pub enum Cap {
    /// Triangulate the (planar) end ring itself by ear clipping.
    Flat,
    /// Fan to a point (a nose, a pole).
    Apex(V3),
}

fn centroid(ring: &[V3]) -> V3 {
    let mut c = [0.0; 3];
    for p in ring {
        c = add(c, *p);
    }
    scale(c, 1.0 / ring.len() as f64)
}

/// Newell normal: its direction follows the ring's winding, its length is twice the area.
fn newell(ring: &[V3]) -> V3 {
    let mut n = [0.0; 3];
    for i in 0..ring.len() {
        let a = ring[i];
        let b = ring[(i + 1) % ring.len()];
        n[0] += (a[1] - b[1]) * (a[2] + b[2]);
        n[1] += (a[2] - b[2]) * (a[0] + b[0]);
        n[2] += (a[0] - b[0]) * (a[1] + b[1]);
    }
    scale(n, 0.5)
}

/// Ear clipping of a planar simple polygon; triangles wind like the polygon.
fn ear_clip(ring: &[V3]) -> Vec<[usize; 3]> {
    let n = ring.len();
    let nrm = newell(ring);
    let (u, v) = basis(nrm);
    let p2: Vec<[f64; 2]> = ring.iter().map(|p| [dot(*p, u), dot(*p, v)]).collect();
    let cross2 = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    let mut idx: Vec<usize> = (0..n).collect();
    let mut out = Vec::with_capacity(n.saturating_sub(2));
    let mut guard = 0;
    while idx.len() > 3 && guard < 10 * n * n {
        guard += 1;
        let m = idx.len();
        let mut clipped = false;
        for k in 0..m {
            let (ia, ib, ic) = (idx[(k + m - 1) % m], idx[k], idx[(k + 1) % m]);
            let (a, b, c) = (p2[ia], p2[ib], p2[ic]);
            if cross2(a, b, c) <= 1e-12 {
                continue;
            }
            let inside = idx.iter().any(|&j| {
                if j == ia || j == ib || j == ic {
                    return false;
                }
                let p = p2[j];
                cross2(a, b, p) >= 0.0 && cross2(b, c, p) >= 0.0 && cross2(c, a, p) >= 0.0
            });
            if inside {
                continue;
            }
            out.push([ia, ib, ic]);
            idx.remove(k);
            clipped = true;
            break;
        }
        if !clipped {
            break;
        }
    }
    // Whatever is left (degenerate remainder) is fanned so the cap stays closed.
    for k in 1..idx.len().saturating_sub(1) {
        out.push([idx[0], idx[k], idx[k + 1]]);
    }
    out
}

/// Skins a sequence of rings (all with the same vertex count) and caps both
/// ends. Ring winding is normalised so the result is always outward-wound.
pub fn loft(mut rings: Vec<Vec<V3>>, start: Cap, end: Cap) -> Solid {
    assert!(rings.len() >= 2 && rings[0].len() >= 3);
    let m = rings[0].len();
    let d = sub(centroid(&rings[rings.len() - 1]), centroid(&rings[0]));
    let mut wind = [0.0; 3];
    for r in &rings {
        wind = add(wind, newell(r));
    }
    if dot(wind, d) < 0.0 {
        for r in &mut rings {
            r.reverse();
        }
    }
    let mut s = Solid::default();
    for r in &rings {
        s.positions.extend_from_slice(r);
    }
    let at = |i: usize, j: usize| (i * m + (j % m)) as u32;
    for i in 0..rings.len() - 1 {
        for j in 0..m {
            s.triangles.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
            s.triangles.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
        }
    }
    let last = rings.len() - 1;
    for (ring_i, cap, forward) in [(0, start, false), (last, end, true)] {
        match cap {
            Cap::Flat => {
                for t in ear_clip(&rings[ring_i]) {
                    let (a, b, c) = (at(ring_i, t[0]), at(ring_i, t[1]), at(ring_i, t[2]));
                    s.triangles
                        .push(if forward { [a, b, c] } else { [a, c, b] });
                }
            }
            Cap::Apex(p) => {
                let k = s.positions.len() as u32;
                s.positions.push(p);
                for j in 0..m {
                    let (a, b) = (at(ring_i, j), at(ring_i, j + 1));
                    s.triangles
                        .push(if forward { [a, b, k] } else { [b, a, k] });
                }
            }
        }
    }
    s
}

/// Ellipse of `n` points around `c` in the plane spanned by `u`, `v`.
pub fn ellipse(c: V3, u: V3, v: V3, ru: f64, rv: f64, n: usize) -> Vec<V3> {
    (0..n)
        .map(|k| {
            let a = TAU * k as f64 / n as f64;
            add(c, add(scale(u, ru * a.cos()), scale(v, rv * a.sin())))
        })
        .collect()
}

/// Frustum (cylinder when `r0 == r1`) from `p0` to `p1`.
pub fn frustum(p0: V3, p1: V3, r0: f64, r1: f64, n: usize) -> Solid {
    let (u, v) = basis(sub(p1, p0));
    loft(
        vec![ellipse(p0, u, v, r0, r0, n), ellipse(p1, u, v, r1, r1, n)],
        Cap::Flat,
        Cap::Flat,
    )
}

pub fn cylinder(p0: V3, p1: V3, r: f64, n: usize) -> Solid {
    frustum(p0, p1, r, r, n)
}

/// Cone with its base disc at `base` and tip at `tip`.
pub fn cone(base: V3, tip: V3, r: f64, n: usize) -> Solid {
    let (u, v) = basis(sub(tip, base));
    // A loft needs two rings: the second one halfway up, on the cone's surface.
    let mid = scale(add(base, tip), 0.5);
    loft(
        vec![
            ellipse(base, u, v, r, r, n),
            ellipse(mid, u, v, 0.5 * r, 0.5 * r, n),
        ],
        Cap::Flat,
        Cap::Apex(tip),
    )
}

/// Ellipsoid with semi-axes `r` along x, y, z.
pub fn ellipsoid(c: V3, r: V3, n_around: usize, n_rings: usize) -> Solid {
    let n_rings = n_rings.max(2);
    let rings: Vec<Vec<V3>> = (1..n_rings)
        .map(|i| {
            let t = std::f64::consts::PI * i as f64 / n_rings as f64;
            let z = -t.cos();
            let s = t.sin();
            ellipse(
                [c[0], c[1], c[2] + r[2] * z],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                r[0] * s,
                r[1] * s,
                n_around,
            )
        })
        .collect();
    if rings.len() < 2 {
        return cuboid(c, scale(r, 2.0));
    }
    loft(
        rings,
        Cap::Apex([c[0], c[1], c[2] - r[2]]),
        Cap::Apex([c[0], c[1], c[2] + r[2]]),
    )
}

/// Closed polygon `profile` (points `[x, y]`) in the plane spanned by `u`, `v`
/// at `origin`, extruded by `depth` along `u × v`.
pub fn extrude(profile: &[[f64; 2]], origin: V3, u: V3, v: V3, depth: f64) -> Solid {
    let w = normalize(cross(u, v));
    let ring: Vec<V3> = profile
        .iter()
        .map(|p| add(origin, add(scale(u, p[0]), scale(v, p[1]))))
        .collect();
    let ring2: Vec<V3> = ring.iter().map(|p| add(*p, scale(w, depth))).collect();
    loft(vec![ring, ring2], Cap::Flat, Cap::Flat)
}

/// A side profile in the (y, z) plane extruded across x from `x0` to `x1`
/// (car bodies, hulls' superstructures, seats).
pub fn extrude_yz(profile: &[[f64; 2]], x0: f64, x1: f64) -> Solid {
    extrude(
        profile,
        [x0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        x1 - x0,
    )
}

/// A cross-section in the (x, z) plane extruded along y from `y0` to `y1`.
pub fn extrude_xz(profile: &[[f64; 2]], y0: f64, y1: f64) -> Solid {
    // u × v must be +y: (z) × (x) = +y, so profile coords are (z, x) swapped.
    let swapped: Vec<[f64; 2]> = profile.iter().map(|p| [p[1], p[0]]).collect();
    extrude(
        &swapped,
        [0.0, y0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0],
        y1 - y0,
    )
}

/// Rectangle with rounded corners, centred at the origin, `k` points per corner.
pub fn rounded_rect(w: f64, h: f64, r: f64, k: usize) -> Vec<[f64; 2]> {
    let r = r.min(0.5 * w.min(h) * 0.999).max(0.0);
    let k = k.max(1);
    let mut out = Vec::with_capacity(4 * k);
    let centres = [
        [w / 2.0 - r, h / 2.0 - r],
        [-w / 2.0 + r, h / 2.0 - r],
        [-w / 2.0 + r, -h / 2.0 + r],
        [w / 2.0 - r, -h / 2.0 + r],
    ];
    for (q, c) in centres.iter().enumerate() {
        for i in 0..k {
            let a = (q as f64 + i as f64 / (k - 1).max(1) as f64) * std::f64::consts::FRAC_PI_2;
            out.push([c[0] + r * a.cos(), c[1] + r * a.sin()]);
        }
    }
    if r == 0.0 || k == 1 {
        out.dedup();
    }
    out
}

/// Surface of revolution of a closed profile (`[radius, axial]` points, all
/// radii > 0) around the axis through `c` along `axis`: a torus-like solid
/// (tyres, rims, rings).
pub fn revolve(profile: &[[f64; 2]], c: V3, axis: V3, n: usize) -> Solid {
    let a = normalize(axis);
    let (u, v) = basis(a);
    let m = profile.len();
    let mut s = Solid::default();
    for k in 0..n {
        let t = TAU * k as f64 / n as f64;
        let radial = add(scale(u, t.cos()), scale(v, t.sin()));
        for p in profile {
            s.positions
                .push(add(c, add(scale(radial, p[0]), scale(a, p[1]))));
        }
    }
    let at = |k: usize, j: usize| ((k % n) * m + (j % m)) as u32;
    for k in 0..n {
        for j in 0..m {
            s.triangles.push([at(k, j), at(k + 1, j), at(k + 1, j + 1)]);
            s.triangles.push([at(k, j), at(k + 1, j + 1), at(k, j + 1)]);
        }
    }
    // The winding depends on the profile's orientation; fix it once here.
    if s.signed_volume() < 0.0 {
        for t in &mut s.triangles {
            t.swap(1, 2);
        }
    }
    s
}

/// Torus around `axis` through `c`.
pub fn torus(c: V3, axis: V3, major: f64, minor: f64, n_major: usize, n_minor: usize) -> Solid {
    let prof: Vec<[f64; 2]> = (0..n_minor)
        .map(|k| {
            let t = TAU * k as f64 / n_minor as f64;
            [major + minor * t.cos(), minor * t.sin()]
        })
        .collect();
    revolve(&prof, c, axis, n_major)
}

/// A round tube of radius `r` swept along a polyline, with flat end caps.
/// Frames are parallel-transported so the tube does not twist.
pub fn tube(path: &[V3], r: f64, n: usize) -> Solid {
    assert!(path.len() >= 2);
    let tangents: Vec<V3> = (0..path.len())
        .map(|i| {
            let a = path[i.saturating_sub(1)];
            let b = path[(i + 1).min(path.len() - 1)];
            normalize(sub(b, a))
        })
        .collect();
    let (mut u, _) = basis(tangents[0]);
    let mut rings = Vec::with_capacity(path.len());
    for i in 0..path.len() {
        let t = tangents[i];
        u = normalize(sub(u, scale(t, dot(u, t))));
        let v = cross(t, u);
        rings.push(ellipse(path[i], u, v, r, r, n));
    }
    loft(rings, Cap::Flat, Cap::Flat)
}

/// Points on a quadratic Bézier curve (smooth bends for tubes and profiles).
pub fn bezier(a: V3, ctrl: V3, b: V3, n: usize) -> Vec<V3> {
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let s = 1.0 - t;
            add(
                add(scale(a, s * s), scale(ctrl, 2.0 * s * t)),
                scale(b, t * t),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Every directed edge once and its reverse once: closed and consistently wound.
    fn closed_and_consistent(s: &Solid) -> bool {
        let mut e: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &s.triangles {
            for k in 0..3 {
                *e.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        e.iter()
            .all(|(&(a, b), &c)| c == 1 && e.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn primitives_are_closed_and_outward() {
        let solids = [
            cuboid([1.0, 2.0, 3.0], [1.0, 2.0, 0.5]),
            cylinder([0.0, 0.0, 0.0], [0.3, 0.2, 1.0], 0.2, 12),
            cone([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.3, 9),
            ellipsoid([0.5, 0.0, 0.0], [1.0, 0.5, 0.3], 10, 6),
            torus([0.0; 3], [1.0, 0.0, 0.0], 1.0, 0.2, 12, 6),
            tube(&[[0.0; 3], [0.0, 1.0, 0.0], [0.5, 1.5, 0.5]], 0.05, 6),
            extrude_yz(
                &[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 0.4], [0.0, 1.0]],
                -0.5,
                0.5,
            ),
            extrude_xz(&rounded_rect(1.0, 0.5, 0.1, 3), 0.0, 2.0),
        ];
        for (i, s) in solids.iter().enumerate() {
            assert!(closed_and_consistent(s), "solid {i} not closed");
            assert!(s.signed_volume() > 0.0, "solid {i} inward");
            let m = s.clone().mirror_x();
            assert!(m.signed_volume() > 0.0, "mirrored solid {i} inward");
        }
        let b = cuboid([0.0; 3], [1.0, 2.0, 3.0]);
        assert!((b.signed_volume() - 6.0).abs() < 1e-9);
        // A non-convex extrusion keeps its exact area × depth volume.
        let l = extrude_yz(
            &[
                [0.0, 0.0],
                [2.0, 0.0],
                [2.0, 1.0],
                [1.0, 1.0],
                [1.0, 2.0],
                [0.0, 2.0],
            ],
            0.0,
            1.0,
        );
        assert!(
            (l.signed_volume() - 3.0).abs() < 1e-9,
            "{}",
            l.signed_volume()
        );
    }
}
