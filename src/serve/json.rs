//! The JSON documents `viewdex serve` answers with, and `viewdex query
//! --json` / `viewdex pose --json` print (one object per image; the CLI adds
//! the image's path as `"image"`).

use serde_json::{json, Value};

use crate::index::Index;
use crate::pose::estimate::PoseEstimate;
use crate::query::QueryResult;

/// A rotation as three rows (JSON readers expect row-major).
pub fn rows(r: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]))
}

/// One query's answer: viewpoint, pose, box dimensions, the grid viewpoints
/// searched, the ranked models, the refined pose and mask area when there
/// are any, and the timings per stage.
pub fn query(r: &QueryResult) -> Value {
    let e = &r.estimate;
    json!({
        "viewpoint": {"azimuth": e.viewpoint_deg[0], "elevation": e.viewpoint_deg[1], "theta": e.viewpoint_deg[2], "distance": e.distance},
        "R": rows(&e.pose.rotation),
        "t": [e.pose.translation.x, e.pose.translation.y, e.pose.translation.z],
        "dims": e.dims,
        "grid_viewpoints": r.viewpoints,
        "results": r.results,
        "refined": r.refined,
        "mask_area": r.mask_area,
        "timings_ms": r.timings,
    })
}

/// One pose estimate (`viewdex pose --json`'s object, less the image).
pub fn pose(e: &PoseEstimate) -> Value {
    let norm = e.descriptor.iter().map(|x| x * x).sum::<f32>().sqrt();
    json!({
        "head": e.head,
        "R": rows(&e.pose.rotation),
        "t": e.pose.translation.iter().collect::<Vec<_>>(),
        "dims": e.dims,
        "viewpoint": {"azimuth": e.viewpoint_deg[0], "elevation": e.viewpoint_deg[1], "theta": e.viewpoint_deg[2], "distance": e.distance},
        "corners_px": e.corners_px,
        "reprojection_rms_px": e.reprojection_rms_px,
        "outlier_corner": e.outlier_corner,
        "descriptor_norm": norm,
    })
}

/// The summary of an index's manifest that `GET /v1/info` reports.
pub fn index_summary(index: &Index) -> Value {
    let m = &index.manifest;
    let p = &m.params;
    json!({
        "dir": index.dir,
        "models": index.n_models(),
        "segments": index.segments.len(),
        "skipped": m.skipped.len(),
        "viewpoints": m.n_viewpoints,
        "grid": p.grid,
        "dim": p.dim,
        "dtype": p.dtype.name(),
        "metric": p.metric,
        "render_size": p.render_size,
        "embedding": {"name": p.embedding.name, "checksum": p.embedding.checksum},
        "hnsw": m.hnsw.is_some(),
        "silhouettes": index.has_silhouettes(),
        "categories": index.categories().iter().map(|c| json!({"name": c.name, "models": c.end - c.start})).collect::<Vec<_>>(),
    })
}
