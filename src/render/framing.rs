//! Crop framing: cameras whose image looks like a detector crop.
//!
//! One rule frames both renders and query crops: the object's 2-D box is
//! scaled uniformly (aspect kept) so that its **longer side fills
//! S·(1 − 2·margin)** pixels of an S×S image, and it is **centred**. With the
//! default margin 0.05 a 128-px render leaves 6.4 px on each side of the
//! longer dimension.
//!
//! For a perspective camera the silhouette's bounding box is exactly the
//! bounding box of the projected vertices (the silhouette is a union of
//! projected triangles whose extreme points are vertices), so `frame_mesh`
//! needs no render to frame one.

use nalgebra::Vector3;

use crate::camera::{pascal, PinholeCamera, Pose, Viewpoint};
use crate::mesh::Mesh;

/// Default margin on each side, as a fraction of the image side.
pub const DEFAULT_MARGIN: f64 = 0.05;

/// Why a camera could not be framed.
#[derive(Debug, thiserror::Error)]
pub enum FramingError {
    #[error("mesh has no triangles to frame")]
    Empty,
    #[error("camera at distance {distance} is inside or too near the mesh (a vertex has camera z {z:.4} ≤ {near})")]
    TooNear { distance: f64, z: f64, near: f64 },
    #[error("invalid framing: {0}")]
    Invalid(String),
}

/// An axis-aligned 2-D box [x0, x1] × [y0, y1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box2 {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Box2 {
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }
    pub fn centre(&self) -> [f64; 2] {
        [0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)]
    }
}

/// The similarity p' = scale·p + offset that maps a source plane (pixels of
/// an image, or normalised image coordinates) into the S×S crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropTransform {
    pub scale: f64,
    pub offset: [f64; 2],
    pub size: u32,
}

impl CropTransform {
    /// Source → crop coordinates.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.scale * p[0] + self.offset[0],
            self.scale * p[1] + self.offset[1],
        ]
    }
    /// Crop → source coordinates (to sample a query crop from its image).
    pub fn invert(&self, q: [f64; 2]) -> [f64; 2] {
        [
            (q[0] - self.offset[0]) / self.scale,
            (q[1] - self.offset[1]) / self.scale,
        ]
    }
    /// The crop's camera for a source image seen by `cam`: K' = S·K with
    /// S = [scale 0 ox; 0 scale oy; 0 0 1]; the pose is unchanged.
    pub fn crop_camera(&self, cam: &PinholeCamera) -> PinholeCamera {
        let [fx, fy, cx, cy] = self.crop_intrinsics([cam.fx, cam.fy, cam.cx, cam.cy]);
        PinholeCamera {
            pose: cam.pose,
            fx,
            fy,
            cx,
            cy,
            width: self.size,
            height: self.size,
        }
    }
    /// Source intrinsics `[fx, fy, cx, cy]` in crop pixels (K' = S·K): the one
    /// formula behind [`CropTransform::crop_camera`] and the pose side's
    /// `Intrinsics::in_crop`.
    pub fn crop_intrinsics(&self, [fx, fy, cx, cy]: [f64; 4]) -> [f64; 4] {
        [
            self.scale * fx,
            self.scale * fy,
            self.scale * cx + self.offset[0],
            self.scale * cy + self.offset[1],
        ]
    }
}

/// Fits `b` (any units) tightly and centred into an S×S crop with `margin`
/// on each side of its longer dimension. The one framing rule of viewdex:
/// use it for detection boxes (pixels) and render boxes alike.
pub fn fit_box(b: &Box2, size: u32, margin: f64) -> Result<CropTransform, FramingError> {
    if size == 0 || !(0.0..0.5).contains(&margin) {
        return Err(FramingError::Invalid(format!(
            "size {size} must be positive and margin {margin} in [0, 0.5)"
        )));
    }
    let long = b.width().max(b.height());
    if !(long.is_finite() && long > 0.0 && b.x0.is_finite() && b.y0.is_finite()) {
        return Err(FramingError::Invalid(format!(
            "box {b:?} must be finite with a positive side"
        )));
    }
    let s = size as f64;
    let scale = s * (1.0 - 2.0 * margin) / long;
    let c = b.centre();
    Ok(CropTransform {
        scale,
        offset: [0.5 * s - scale * c[0], 0.5 * s - scale * c[1]],
        size,
    })
}

/// Box of the mesh's (used) vertices in normalised image coordinates
/// (x/z, y/z) under `pose`.
pub fn projected_box(mesh: &Mesh, pose: &Pose, near: f64) -> Result<Box2, FramingError> {
    let mut b = Box2 {
        x0: f64::INFINITY,
        y0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y1: f64::NEG_INFINITY,
    };
    let mut any = false;
    for tri in &mesh.triangles {
        for &i in tri {
            let Some(p) = mesh.positions.get(i as usize) else {
                return Err(FramingError::Invalid(format!(
                    "triangle vertex {i} out of {} vertices",
                    mesh.positions.len()
                )));
            };
            let c = pose.transform(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            if c.z <= near {
                return Err(FramingError::TooNear {
                    distance: pose.translation.norm(),
                    z: c.z,
                    near,
                });
            }
            let (x, y) = (c.x / c.z, c.y / c.z);
            b.x0 = b.x0.min(x);
            b.x1 = b.x1.max(x);
            b.y0 = b.y0.min(y);
            b.y1 = b.y1.max(y);
            any = true;
        }
    }
    if !any {
        return Err(FramingError::Empty);
    }
    Ok(b)
}

/// Camera for a render of `mesh` from `pose`: fx = fy, (cx, cy) set so the
/// silhouette is fitted by `fit_box` in an S×S image.
pub fn frame_pose(
    mesh: &Mesh,
    pose: &Pose,
    size: u32,
    margin: f64,
) -> Result<PinholeCamera, FramingError> {
    let b = projected_box(mesh, pose, 1e-6)?;
    // A single point or a line seen end-on has no extent: frame a tiny box.
    let b = if b.width().max(b.height()) > 1e-12 {
        b
    } else {
        let c = b.centre();
        Box2 {
            x0: c[0] - 1e-3,
            y0: c[1] - 1e-3,
            x1: c[0] + 1e-3,
            y1: c[1] + 1e-3,
        }
    };
    let f = fit_box(&b, size, margin)?;
    Ok(PinholeCamera {
        pose: *pose,
        fx: f.scale,
        fy: f.scale,
        cx: f.offset[0],
        cy: f.offset[1],
        width: size,
        height: size,
    })
}

/// Camera for a grid render: the camera at the viewpoint's distance looking
/// at the object origin (Pascal3D+ pose), framed as a crop.
pub fn frame_viewpoint(
    mesh: &Mesh,
    v: &Viewpoint,
    size: u32,
    margin: f64,
) -> Result<PinholeCamera, FramingError> {
    frame_pose(mesh, &pascal::pose(v), size, margin)
}

/// Full-pose mode: a camera from a given pose, intrinsics and image size
/// (for overlays on the original image).
pub fn full_pose_camera(
    pose: Pose,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
) -> PinholeCamera {
    PinholeCamera {
        pose,
        fx,
        fy,
        cx,
        cy,
        width,
        height,
    }
}

/// Full-pose mode, the model side: the (normalised, centred) mesh stretched
/// per axis so that its box has the given dimensions (the pose network's
/// predicted box), ready to render under `full_pose_camera`. Axes of zero
/// extent are left as they are.
pub fn mesh_with_dims(mesh: &Mesh, dims: [f32; 3]) -> Mesh {
    let mut out = mesh.clone();
    let Some(b) = mesh.bounds() else { return out };
    let (size, c) = (b.size(), b.center());
    let s: [f32; 3] = std::array::from_fn(|k| {
        if size[k] > 0.0 && dims[k].is_finite() && dims[k] > 0.0 {
            dims[k] / size[k]
        } else {
            1.0
        }
    });
    for p in &mut out.positions {
        for k in 0..3 {
            p[k] = c[k] + (p[k] - c[k]) * s[k];
        }
    }
    out
}

#[cfg(test)]
mod full_pose_tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn full_pose_render_of_a_box_with_given_dims_projects_its_corners() {
        // A unit cube stretched to dims (0.5, 1.0, 0.25), seen along +z from 4 units.
        let mut m = Mesh::default();
        for i in 0..8u32 {
            m.positions.push([
                if i & 1 != 0 { 0.5 } else { -0.5 },
                if i & 2 != 0 { 0.5 } else { -0.5 },
                if i & 4 != 0 { 0.5 } else { -0.5 },
            ]);
        }
        m.triangles = vec![[0, 1, 2], [4, 5, 6]];
        let d = mesh_with_dims(&m, [0.5, 1.0, 0.25]);
        assert_eq!(d.dims(), [0.5, 1.0, 0.25]);
        let pose = Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 4.0));
        let cam = full_pose_camera(pose, 100.0, 100.0, 32.0, 24.0, 64, 48);
        let p = cam.project(&Vector3::new(0.25, 0.5, 0.125)).unwrap();
        let z = 4.125;
        assert!((p[0] - (32.0 + 100.0 * 0.25 / z)).abs() < 1e-9);
        assert!((p[1] - (24.0 + 100.0 * 0.5 / z)).abs() < 1e-9);
        // Degenerate requests leave the axis alone.
        assert_eq!(
            mesh_with_dims(&m, [f32::NAN, 0.0, 2.0]).dims(),
            [1.0, 1.0, 2.0]
        );
    }
}
