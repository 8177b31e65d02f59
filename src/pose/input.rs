//! What the pose path accepts: an object's box in an image, and the image's
//! camera, checked against the image before anything is cropped or solved.
//!
//! Every caller goes through these checks: `PoseNet::infer` refuses a box
//! ([`CropBox::new`]) and `Inference::solve` a camera
//! ([`checked_intrinsics`]) outside them, so `viewdex pose`, `query`,
//! `eval`, `demo` and `viewdex serve` all refuse the same input with the
//! same message. The limits keep far from anything a real photo or crop
//! needs, and far from where the crop's and PnP's arithmetic degenerates
//! (sub-pixel boxes scale the crop by ~1e300, and PnP's normal equations
//! then overflow).

use super::pnp::Intrinsics;

/// How far outside the image (in image sizes, its longer side) a box's
/// corners may lie.
pub const BOX_REACH: f64 = 10.0;

/// Focal lengths accepted, in multiples of the image's longer side (the
/// CLI's and the server's default is 1.2).
pub const FOCAL_RANGE: (f64, f64) = (0.01, 1000.0);

/// A box or camera the pose path refuses, and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("the image is empty ({width}×{height} pixels)")]
    EmptyImage { width: u32, height: u32 },
    #[error("box {}: expected four finite numbers x0,y0,x1,y1 (pixels)", show(.0))]
    BoxNotFinite([f64; 4]),
    #[error("box {}: sides must be at least 1 pixel", show(.0))]
    BoxTooSmall([f64; 4]),
    #[error("box {}: does not overlap the {width}×{height} image", show(.b))]
    BoxOutside {
        b: [f64; 4],
        width: u32,
        height: u32,
    },
    #[error(
        "box {}: reaches more than {BOX_REACH} image sizes beyond the {width}×{height} image",
        show(.b)
    )]
    BoxTooFar {
        b: [f64; 4],
        width: u32,
        height: u32,
    },
    #[error(
        "{name}={value:?}: expected a focal length from {lo} to {hi} pixels for this {width}×{height} image"
    )]
    Focal {
        name: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
        width: u32,
        height: u32,
    },
    #[error(
        "{name}={value:?}: the principal point lies more than {reach} pixels ({BOX_REACH} image sizes, or the focal length if longer) beyond the {width}×{height} image"
    )]
    Principal {
        name: &'static str,
        value: f64,
        reach: f64,
        width: u32,
        height: u32,
    },
}

impl InputError {
    /// Whether this is about the box (else the image or its camera).
    pub fn is_box(&self) -> bool {
        matches!(
            self,
            InputError::BoxNotFinite(_)
                | InputError::BoxTooSmall(_)
                | InputError::BoxOutside { .. }
                | InputError::BoxTooFar { .. }
        )
    }
}

fn show(b: &[f64; 4]) -> String {
    format!("{:?},{:?},{:?},{:?}", b[0], b[1], b[2], b[3])
}

fn non_empty(width: u32, height: u32) -> Result<f64, InputError> {
    if width == 0 || height == 0 {
        return Err(InputError::EmptyImage { width, height });
    }
    Ok(width.max(height) as f64)
}

/// An object's box `x0,y0,x1,y1` (source pixels) that can be cropped from
/// its image: finite, sides of at least one pixel, overlapping the image,
/// corners at most [`BOX_REACH`] image sizes beyond it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropBox([f64; 4]);

impl CropBox {
    /// Checks `px` against an image of `width` × `height`.
    pub fn new(px: [f64; 4], width: u32, height: u32) -> Result<Self, InputError> {
        let long = non_empty(width, height)?;
        let (w, h) = (width as f64, height as f64);
        if px.iter().any(|x| !x.is_finite()) {
            return Err(InputError::BoxNotFinite(px));
        }
        if px[2] - px[0] < 1.0 || px[3] - px[1] < 1.0 {
            return Err(InputError::BoxTooSmall(px));
        }
        if px[2] <= 0.0 || px[3] <= 0.0 || px[0] >= w || px[1] >= h {
            return Err(InputError::BoxOutside {
                b: px,
                width,
                height,
            });
        }
        let reach = BOX_REACH * long;
        if px.iter().any(|&x| x < -reach || x > reach + long) {
            return Err(InputError::BoxTooFar {
                b: px,
                width,
                height,
            });
        }
        Ok(CropBox(px))
    }

    /// The box, source pixels.
    pub fn px(self) -> [f64; 4] {
        self.0
    }
}

/// `k` if it is a camera this `width` × `height` image can have had: focal
/// lengths within [`FOCAL_RANGE`] times its longer side, and a principal
/// point at most [`BOX_REACH`] image sizes (or, if longer, that axis's focal
/// length) beyond it. The second allowance is for crops of large photos: a
/// small object far from the photo's centre puts the crop's principal point
/// many crop sizes away, but never more than a focal length or so.
pub fn checked_intrinsics(
    k: Intrinsics,
    width: u32,
    height: u32,
) -> Result<Intrinsics, InputError> {
    let long = non_empty(width, height)?;
    let (lo, hi) = (FOCAL_RANGE.0 * long, FOCAL_RANGE.1 * long);
    for (name, f) in [("fx", k.fx), ("fy", k.fy)] {
        if !(lo..=hi).contains(&f) {
            return Err(InputError::Focal {
                name,
                value: f,
                lo,
                hi,
                width,
                height,
            });
        }
    }
    for (name, c, f) in [("cx", k.cx, k.fx), ("cy", k.cy, k.fy)] {
        let reach = (BOX_REACH * long).max(f);
        if !(-reach..=reach + long).contains(&c) {
            return Err(InputError::Principal {
                name,
                value: c,
                reach,
                width,
                height,
            });
        }
    }
    Ok(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(fx: f64, fy: f64, cx: f64, cy: f64) -> Intrinsics {
        Intrinsics { fx, fy, cx, cy }
    }

    #[test]
    fn boxes_are_refused_with_the_reason() {
        let ok = [
            [0.0, 0.0, 64.0, 48.0],
            [-5.0, -5.0, 70.0, 50.0],
            [10.0, 10.0, 11.0, 11.0],
        ];
        for b in ok {
            assert_eq!(CropBox::new(b, 64, 48).unwrap().px(), b);
        }
        // Corners up to 10 image sizes (640 px) beyond the image.
        assert!(CropBox::new([-640.0, 0.0, 704.0, 5.0], 64, 48).is_ok());
        for (b, want) in [
            ([0.0, 0.0, 1e-300, 1e-300], "sides must be at least 1 pixel"),
            ([0.0, 0.0, 0.5, 10.0], "sides must be at least 1 pixel"),
            ([0.0, 0.0, 10.0, 0.99], "sides must be at least 1 pixel"),
            ([5.0, 5.0, 1.0, 1.0], "sides must be at least 1 pixel"),
            (
                [100.0, 100.0, 200.0, 200.0],
                "does not overlap the 64×48 image",
            ),
            (
                [-10.0, -10.0, 0.0, 20.0],
                "does not overlap the 64×48 image",
            ),
            ([10.0, 48.0, 20.0, 60.0], "does not overlap the 64×48 image"),
            ([-1e300, 0.0, 1e300, 5.0], "image sizes beyond"),
            ([-641.0, 0.0, 10.0, 5.0], "image sizes beyond"),
            ([0.0, 0.0, 10.0, 705.0], "image sizes beyond"),
            ([0.0, f64::NAN, 10.0, 5.0], "finite"),
            ([0.0, 0.0, f64::INFINITY, 5.0], "finite"),
        ] {
            let e = CropBox::new(b, 64, 48).unwrap_err();
            assert!(e.is_box(), "{b:?}");
            assert!(e.to_string().contains(want), "{b:?}: {e}");
        }
        let e = CropBox::new([0.0, 0.0, 1e-300, 1e-300], 64, 48).unwrap_err();
        assert_eq!(
            e.to_string(),
            "box 0.0,0.0,1e-300,1e-300: sides must be at least 1 pixel"
        );
        let e = CropBox::new([0.0, 0.0, 1.0, 1.0], 0, 48).unwrap_err();
        assert_eq!(
            e,
            InputError::EmptyImage {
                width: 0,
                height: 48
            }
        );
        assert!(!e.is_box());
    }

    #[test]
    fn cameras_are_refused_with_the_parameter_named() {
        // 64×48: focal lengths 0.64..=64000 px.
        for good in [
            k(76.8, 76.8, 32.0, 24.0),
            k(0.64, 0.64, 32.0, 24.0),
            k(64000.0, 64000.0, -640.0, 704.0),
            // A principal point a focal length away (a crop of a large photo).
            k(6400.0, 6400.0, -6400.0, 6448.0),
        ] {
            assert_eq!(checked_intrinsics(good, 64, 48), Ok(good));
        }
        for (cam, want) in [
            (
                k(1e300, 1e300, 32.0, 24.0),
                "fx=1e300: expected a focal length from 0.64 to 64000 pixels for this 64×48 image",
            ),
            (k(76.8, 0.5, 32.0, 24.0), "fy=0.5"),
            (k(0.0, 76.8, 32.0, 24.0), "fx=0.0"),
            (k(-76.8, 76.8, 32.0, 24.0), "fx=-76.8"),
            (k(f64::NAN, 76.8, 32.0, 24.0), "fx=NaN"),
            (k(76.8, 76.8, 1e300, 24.0), "cx=1e300: the principal point"),
            (k(76.8, 76.8, 32.0, -700.0), "cy=-700.0"),
            (k(76.8, 76.8, 32.0, f64::INFINITY), "cy=inf"),
            (k(6400.0, 6400.0, -6401.0, 24.0), "cx=-6401.0"),
        ] {
            let e = checked_intrinsics(cam, 64, 48).unwrap_err();
            assert!(!e.is_box());
            assert!(e.to_string().contains(want), "{cam:?}: {e}");
        }
        assert!(checked_intrinsics(k(1.0, 1.0, 0.0, 0.0), 64, 0).is_err());
    }
}
