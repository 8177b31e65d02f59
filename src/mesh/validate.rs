//! Checks that make a parsed mesh keep `Mesh`'s invariants: the errors that
//! make a model unusable and the repairs (dropped degenerate triangles,
//! sanitised uvs) that only warrant a warning.

use std::path::Path;

use super::load::MeshError;
use super::problem::{Problem, ProblemKind};
use super::Mesh;

/// Relative area below which a triangle counts as degenerate (a fraction of
/// the squared box diagonal: far below anything a renderer can show).
const DEGENERATE_REL_AREA: f64 = 1e-14;

/// Validates and repairs `mesh` in place, appending warnings; returns how
/// many degenerate triangles were dropped.
pub fn validate(
    path: &Path,
    mesh: &mut Mesh,
    warnings: &mut Vec<Problem>,
) -> Result<usize, MeshError> {
    let p = || path.to_path_buf();
    if mesh.triangles.is_empty() {
        return Err(MeshError::NoTriangles { path: p() });
    }
    let nv = mesh.positions.len();
    if let Some(bad) = mesh
        .triangles
        .iter()
        .flat_map(|t| t.iter())
        .find(|&&i| i as usize >= nv)
    {
        return Err(MeshError::IndexOutOfRange {
            path: p(),
            message: format!("vertex index {bad} with {nv} vertices"),
        });
    }
    let non_finite = mesh
        .positions
        .iter()
        .filter(|v| !v.iter().all(|c| c.is_finite()))
        .count();
    if non_finite > 0 {
        return Err(MeshError::NonFinite {
            path: p(),
            count: non_finite,
        });
    }
    let Some(b) = mesh.bounds() else {
        return Err(MeshError::NoTriangles { path: p() });
    };
    let s = b.size();
    let diag2: f64 = s.iter().map(|&x| (x as f64) * (x as f64)).sum();
    if diag2 == 0.0 {
        return Err(MeshError::Degenerate {
            path: p(),
            message: "all vertices at one point (zero-size box)".into(),
        });
    }
    let min_area = DEGENERATE_REL_AREA * diag2;
    let before = mesh.triangles.len();
    let positions = &mesh.positions;
    let keep: Vec<bool> = mesh
        .triangles
        .iter()
        .map(|t| twice_area(positions, t) > min_area)
        .collect();
    let kept = keep.iter().filter(|&&k| k).count();
    if kept == 0 {
        return Err(MeshError::Degenerate {
            path: p(),
            message: format!("all {before} triangles have zero area"),
        });
    }
    if kept < before {
        let mut i = 0;
        mesh.triangles.retain(|_| {
            i += 1;
            keep[i - 1]
        });
        if mesh.material_ids.len() == before {
            let mut i = 0;
            mesh.material_ids.retain(|_| {
                i += 1;
                keep[i - 1]
            });
        }
        warnings.push(Problem::new(
            ProblemKind::DegenerateTrianglesDropped,
            path,
            format!("dropped {} of {before} zero-area triangles", before - kept),
        ));
    }
    if mesh.material_ids.len() != mesh.triangles.len()
        || mesh
            .material_ids
            .iter()
            .any(|&m| m as usize >= mesh.materials.len())
    {
        mesh.material_ids.clear();
    }
    if !mesh.uvs.is_empty() && mesh.uvs.len() != nv {
        mesh.uvs.clear();
    }
    let mut outside = 0usize;
    for uv in &mut mesh.uvs {
        for c in uv.iter_mut() {
            if !c.is_finite() {
                *c = 0.0;
            }
        }
        if uv.iter().any(|&c| !(-1e-4..=1.0 + 1e-4).contains(&c)) {
            outside += 1;
        }
    }
    if outside > 0 {
        warnings.push(Problem::new(
            ProblemKind::UvOutOfRange,
            path,
            format!("{outside} of {nv} uvs outside [0,1] (kept; sampling wraps)"),
        ));
    }
    Ok(before - kept)
}

fn twice_area(p: &[[f32; 3]], t: &[u32; 3]) -> f64 {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return 0.0;
    }
    let a = p[t[0] as usize].map(f64::from);
    let b = p[t[1] as usize].map(f64::from);
    let c = p[t[2] as usize].map(f64::from);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let x = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(mesh: &mut Mesh) -> Result<Vec<Problem>, ProblemKind> {
        let mut w = Vec::new();
        validate(Path::new("t.obj"), mesh, &mut w).map_err(|e| e.kind())?;
        Ok(w)
    }

    #[test]
    fn drops_some_degenerate_triangles_with_a_warning() {
        let mut m = Mesh::from_triangles(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [2.0, 0.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 1, 3], [0, 0, 2]],
        );
        let mut w = Vec::new();
        assert_eq!(validate(Path::new("t.obj"), &mut m, &mut w).unwrap(), 2);
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].kind, ProblemKind::DegenerateTrianglesDropped);
    }

    #[test]
    fn error_kinds() {
        let tri = vec![[0, 1, 2]];
        let mut m = Mesh::from_triangles(vec![[0.0; 3]; 3], vec![]);
        assert_eq!(check(&mut m).unwrap_err(), ProblemKind::NoTriangles);
        let mut m = Mesh::from_triangles(vec![[0.0; 3]; 2], tri.clone());
        assert_eq!(check(&mut m).unwrap_err(), ProblemKind::IndexOutOfRange);
        let mut m = Mesh::from_triangles(
            vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, f32::NAN, 0.0]],
            tri.clone(),
        );
        assert_eq!(check(&mut m).unwrap_err(), ProblemKind::NonFiniteVertices);
        let mut m = Mesh::from_triangles(vec![[1.0; 3]; 3], tri.clone());
        assert_eq!(check(&mut m).unwrap_err(), ProblemKind::DegenerateGeometry);
        let mut m = Mesh::from_triangles(vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], tri);
        assert_eq!(check(&mut m).unwrap_err(), ProblemKind::DegenerateGeometry);
    }

    #[test]
    fn uv_outside_unit_square_is_kept_with_a_warning() {
        let mut m = Mesh::from_triangles(
            vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            vec![[0, 1, 2]],
        );
        m.uvs = vec![[0.0, 0.0], [2.5, 0.0], [f32::NAN, 1.0]];
        let w = check(&mut m).unwrap();
        assert_eq!(w[0].kind, ProblemKind::UvOutOfRange);
        assert_eq!(m.uvs, vec![[0.0, 0.0], [2.5, 0.0], [0.0, 1.0]]);
    }
}
