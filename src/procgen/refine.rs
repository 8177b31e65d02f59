//! Meshes of a chosen triangle count (render benchmarks at 1k/10k/100k):
//! tessellate round parts finer, then split longest edges to hit the count.

use std::collections::{BinaryHeap, HashMap};

use super::{generate_with_detail, Category};
use crate::mesh::Mesh;

fn edge_len(m: &Mesh, a: u32, b: u32) -> u32 {
    let p = m.positions[a as usize];
    let q = m.positions[b as usize];
    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
    // Non-negative floats order like their bit patterns.
    d.to_bits()
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// Splits the longest edges (and both triangles beside each) until the mesh
/// has at least `target` triangles. The surface, its closedness, its winding
/// and each triangle's material are kept; the count ends at `target` or
/// `target + 1`.
pub fn refine_to(mesh: &mut Mesh, target: usize) {
    if mesh.triangles.len() >= target || mesh.triangles.is_empty() {
        return;
    }
    let has_mat = mesh.material_ids.len() == mesh.triangles.len();
    let has_uv = mesh.uvs.len() == mesh.positions.len();
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    let mut heap = BinaryHeap::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let e = edges.entry(key(a, b)).or_default();
            if e.is_empty() {
                heap.push((edge_len(mesh, a, b), key(a, b)));
            }
            e.push(t);
        }
    }
    while mesh.triangles.len() < target {
        let Some((_, (a, b))) = heap.pop() else { break };
        let Some(ts) = edges.remove(&(a, b)) else {
            continue;
        };
        let pa = mesh.positions[a as usize];
        let pb = mesh.positions[b as usize];
        let m = mesh.positions.len() as u32;
        mesh.positions.push([
            0.5 * (pa[0] + pb[0]),
            0.5 * (pa[1] + pb[1]),
            0.5 * (pa[2] + pb[2]),
        ]);
        if has_uv {
            let (ua, ub) = (mesh.uvs[a as usize], mesh.uvs[b as usize]);
            mesh.uvs
                .push([0.5 * (ua[0] + ub[0]), 0.5 * (ua[1] + ub[1])]);
        }
        for t in ts {
            let tri = mesh.triangles[t];
            let Some(i) = (0..3).find(|&i| key(tri[i], tri[(i + 1) % 3]) == (a, b)) else {
                continue;
            };
            let (x, y, z) = (tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]);
            let t2 = mesh.triangles.len();
            mesh.triangles[t] = [x, m, z];
            mesh.triangles.push([m, y, z]);
            if has_mat {
                let id = mesh.material_ids[t];
                mesh.material_ids.push(id);
            }
            if let Some(e) = edges.get_mut(&key(y, z)) {
                for s in e.iter_mut() {
                    if *s == t {
                        *s = t2;
                    }
                }
            }
            for (e, owners) in [((x, m), vec![t]), ((m, y), vec![t2]), ((m, z), vec![t, t2])] {
                let k = key(e.0, e.1);
                let entry = edges.entry(k).or_default();
                if entry.is_empty() {
                    heap.push((edge_len(mesh, e.0, e.1), k));
                }
                entry.extend(owners);
            }
        }
    }
}

/// Model `index` of `category` with (about) `target` triangles: the finest
/// tessellation that stays at or under `target`, then edge splits up to it.
/// Models whose coarsest tessellation already exceeds `target` come back as
/// that coarsest tessellation. Tessellation stops at detail 64 (memory);
/// edge splits do the rest.
pub fn mesh_with_triangles(category: Category, seed: u64, index: u64, target: usize) -> Mesh {
    let count = |d: f64| {
        generate_with_detail(category, seed, index, d)
            .mesh
            .triangles
            .len()
    };
    let (mut lo, mut hi) = (0.05f64, 1.0f64);
    while count(hi) <= target && hi < 64.0 {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        if count(mid) <= target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut mesh = generate_with_detail(category, seed, index, lo).mesh;
    refine_to(&mut mesh, target);
    mesh
}
