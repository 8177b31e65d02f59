//! Procedural meshes for the renderer tests and benchmark (CCW outward).
#![allow(dead_code)]

use viewdex::mesh::{Material, Mesh};

/// Appends an axis-aligned box; each face gets its own 4 vertices and, when
/// `materials` is given, material `materials[face]` in the order
/// +X, −X, +Y, −Y, +Z, −Z.
pub fn add_box(m: &mut Mesh, min: [f32; 3], max: [f32; 3], materials: Option<[u32; 6]>) {
    let c = |x: usize, y: usize, z: usize| {
        [
            if x == 1 { max[0] } else { min[0] },
            if y == 1 { max[1] } else { min[1] },
            if z == 1 { max[2] } else { min[2] },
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
    for (f, q) in faces.iter().enumerate() {
        let b = m.positions.len() as u32;
        m.positions.extend_from_slice(q);
        m.triangles.push([b, b + 1, b + 2]);
        m.triangles.push([b, b + 2, b + 3]);
        if let Some(mats) = materials {
            m.material_ids.push(mats[f]);
            m.material_ids.push(mats[f]);
        }
    }
}

pub fn cube(half: f32) -> Mesh {
    let mut m = Mesh::default();
    add_box(&mut m, [-half; 3], [half; 3], None);
    m
}

/// A cube whose six faces have distinct flat materials (+X, −X, +Y, −Y, +Z, −Z).
pub fn coloured_cube(half: f32) -> Mesh {
    let mut m = Mesh::default();
    add_box(&mut m, [-half; 3], [half; 3], Some([0, 1, 2, 3, 4, 5]));
    let cols = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 0.0],
        [1.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
    ];
    m.materials = cols
        .iter()
        .enumerate()
        .map(|(i, c)| Material {
            name: format!("face{i}"),
            diffuse: *c,
            texture: None,
        })
        .collect();
    m
}

/// A UV sphere with `rings` × `segments` quads (2·rings·segments triangles).
pub fn sphere(radius: f32, centre: [f32; 3], rings: usize, segments: usize) -> Mesh {
    let mut m = Mesh::default();
    add_sphere(&mut m, radius, centre, rings, segments);
    m
}

pub fn add_sphere(m: &mut Mesh, radius: f32, centre: [f32; 3], rings: usize, segments: usize) {
    let b = m.positions.len() as u32;
    for i in 0..=rings {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..=segments {
            let ph = std::f32::consts::TAU * j as f32 / segments as f32;
            m.positions.push([
                centre[0] + radius * th.sin() * ph.cos(),
                centre[1] + radius * th.sin() * ph.sin(),
                centre[2] + radius * th.cos(),
            ]);
        }
    }
    let v = |i: usize, j: usize| b + (i * (segments + 1) + j) as u32;
    for i in 0..rings {
        for j in 0..segments {
            let (a, bb, c, d) = (v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
            m.triangles.push([a, bb, c]);
            m.triangles.push([a, c, d]);
        }
    }
}

/// Sphere tessellated to about `n` triangles, inside the unit cube.
pub fn sphere_with_triangles(n: usize) -> Mesh {
    let rings = ((n as f64 / 4.0).sqrt().round() as usize).max(2);
    sphere(0.5, [0.0; 3], rings, 2 * rings)
}

/// A box with a bump on its −Y (front) face, a bump on +X (right) and one
/// on +Z (top): the orientation marker.
pub fn marked_box() -> Mesh {
    let mut m = Mesh::default();
    add_box(&mut m, [-0.4, -0.3, -0.3], [0.4, 0.3, 0.3], None);
    add_box(&mut m, [-0.1, -0.5, -0.1], [0.1, -0.3, 0.1], None); // front
    add_box(&mut m, [0.4, -0.05, -0.05], [0.5, 0.05, 0.05], None); // right
    add_box(&mut m, [-0.05, -0.05, 0.3], [0.05, 0.05, 0.5], None); // top
    m
}
