//! Every convention about poses and projections, in one place.
//!
//! * **Object frame**: the canonical frame of `crate::mesh` (+Z up, front −Y).
//! * **Camera frame** (OpenCV): x right, y down, z forward (into the scene).
//!   A point maps as `x_cam = R · x_obj + t`.
//! * **Pixels**: pixel (i, j) covers [i, i+1) × [j, j+1); its centre is
//!   (i + 0.5, j + 0.5); u grows to the right, v grows downwards; row 0 is
//!   the top row of every image viewdex writes.
//! * **Angles** are radians in the library; the CLI speaks degrees.
//! * **Viewpoints** follow Pascal3D+ (azimuth, elevation, in-plane theta,
//!   distance); see `pascal` for the exact formulas and their tests.

pub mod grid;
pub mod pascal;
pub mod rotation;

pub use grid::{GridError, GridLookup, GridSpec};
pub use pascal::PascalIntrinsics;
pub use rotation::geodesic;

use nalgebra::{Matrix3, Vector3};

/// A rigid object-to-camera transform in the OpenCV camera convention.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Pose {
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    /// Object point → camera frame.
    pub fn transform(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

/// A Pascal3D+ viewpoint. Angles in radians; `distance` in object units
/// (the canonical unit cube for viewdex's own renders).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Viewpoint {
    pub azimuth: f64,
    pub elevation: f64,
    pub theta: f64,
    pub distance: f64,
}

/// A pinhole camera with its image size: everything a renderer needs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PinholeCamera {
    pub pose: Pose,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl PinholeCamera {
    /// The camera-frame point at camera depth `z` seen at pixel coordinates
    /// (u, v) (pixel centres at +0.5): the inverse of [`Self::project`] for
    /// a depth image.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// Projects an object-frame point to pixel coordinates; `None` behind
    /// (or on) the camera plane.
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        let c = self.pose.transform(p);
        if c.z <= 0.0 {
            return None;
        }
        Some([self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy])
    }

    /// The 3×3 intrinsic matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}
