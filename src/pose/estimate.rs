//! One crop in, a 6-DoF pose out: crop the image to the detection box with
//! the framing every render uses (`render::framing::fit_box`), run the pose
//! network, decode the chosen head (category-specific or agnostic) into
//! corner pixels and box dimensions, and solve PnP against the box of those
//! dimensions in the crop's own intrinsics.

use std::path::{Path, PathBuf};

use super::box_corners;
use super::input::{checked_intrinsics, CropBox, InputError};
use super::mask::MaskOptions;
use super::pnp::{solve, Intrinsics, PnpError, PnpOptions};
use crate::camera::{pascal, Pose, Viewpoint};
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, EmbedError, OnnxModel};
use crate::render::framing::{fit_box, Box2, CropTransform};
use crate::render::RgbImage;

/// Outputs per head: 8 corners × (u, v) normalised by the crop size, then 3 dims.
pub const HEAD_OUTPUTS: usize = 19;

/// Margin around the object's box in the network's crop (as the index renders
/// and `gen-queries` crops are framed: `render::framing::fit_box`).
pub const CROP_MARGIN: f64 = 0.05;

/// The box to pass for an image that is *already* framed like the network's
/// crops (a `gen-queries` crop): the inner box that [`crop`] maps back onto
/// the whole image, so no second margin shrinks the object.
pub fn framed_box(width: u32, height: u32) -> [f64; 4] {
    let (w, h) = (width as f64, height as f64);
    let m = CROP_MARGIN;
    [m * w, m * h, (1.0 - m) * w, (1.0 - m) * h]
}

/// Why a pose could not be estimated.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error(transparent)]
    Embed(#[from] EmbedError),
    #[error("{0}")]
    Input(String),
    /// The object's box cannot be framed as a crop.
    #[error("the object's box: {0}")]
    Box(String),
    /// The box or the camera is outside what the pose path accepts
    /// ([`super::input`]).
    #[error(transparent)]
    Refused(#[from] InputError),
    #[error("PnP failed: {0}")]
    Pnp(#[from] PnpError),
}

/// What `viewdex pose` reports for one crop.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PoseEstimate {
    /// The head used: a category name, or "agnostic".
    pub head: String,
    /// Predicted box-corner projections in *source image* pixels (corner order of `box_corners`).
    pub corners_px: [[f64; 2]; 8],
    /// Predicted box dimensions (canonical frame, longest side about 1).
    pub dims: [f64; 3],
    /// Object → camera of the source image (OpenCV convention).
    pub pose: Pose,
    /// The same rotation as a Pascal3D+ viewpoint (degrees) and the distance.
    pub viewpoint_deg: [f64; 3],
    pub distance: f64,
    pub reprojection_rms_px: f64,
    pub outlier_corner: Option<usize>,
    /// The pose network's descriptor (its penultimate layer), for retrieval.
    pub descriptor: Vec<f32>,
    /// Intrinsics of the network's crop (source camera composed with the crop
    /// frame) and its side: the camera under which renders match the crop
    /// (online re-rendering, the paper's *Pred* setting).
    #[serde(skip)]
    pub crop_k: Intrinsics,
    #[serde(skip)]
    pub crop_size: u32,
    /// Silhouette logits over the crop (`mask_size`², when the card declares a
    /// mask output): the network's, or made from them as `mask::MaskOptions`
    /// says (then at the crop's side).
    #[serde(skip)]
    pub mask: Option<Vec<f32>>,
    #[serde(skip)]
    pub mask_size: u32,
}

impl PoseEstimate {
    /// The predicted silhouette, framed and packed for verification; `None`
    /// without a mask output or when the network sees no object pixel.
    pub fn silhouette(&self) -> Option<crate::silhouette::Bits> {
        let m = self.mask.as_ref()?;
        crate::silhouette::from_logits(m, self.mask_size as usize)
    }

    /// This estimate turned to `rotation` (a refined one): the same
    /// translation and dimensions, the viewpoint recomputed and the box
    /// corners projected under the new pose with `k`, the source camera (a
    /// corner behind the camera keeps the network's).
    pub fn turned(&self, rotation: nalgebra::Matrix3<f64>, k: &Intrinsics) -> PoseEstimate {
        let pose = Pose::new(rotation, self.pose.translation);
        let mut corners_px = self.corners_px;
        for (c, x) in corners_px.iter_mut().zip(box_corners(self.dims)) {
            let p = pose.rotation * x + pose.translation;
            if p.z > 1e-9 {
                *c = [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy];
            }
        }
        // As `solve` reports it: the viewpoint of the pose as the camera sees it.
        let viewpoint_deg = pascal::viewpoint_from_pose(&pose, k.fx, k.fy)
            .map_or(self.viewpoint_deg, |(v, _)| {
                [v.azimuth, v.elevation, v.theta].map(f64::to_degrees)
            });
        PoseEstimate {
            corners_px,
            pose,
            viewpoint_deg,
            ..self.clone()
        }
    }
}

/// Decodes one sample's `pose` output ([heads × 19]) for `head` into crop
/// pixels and dimensions.
pub fn decode_head(pose: &[f32], head: usize, crop_size: u32) -> Option<([[f64; 2]; 8], [f64; 3])> {
    let h = pose.get(head * HEAD_OUTPUTS..(head + 1) * HEAD_OUTPUTS)?;
    let s = crop_size as f64;
    let corners = std::array::from_fn(|i| [h[2 * i] as f64 * s, h[2 * i + 1] as f64 * s]);
    let dims = [h[16] as f64, h[17] as f64, h[18] as f64];
    Some((corners, dims))
}

/// PnP from crop-pixel corners and predicted dims, in the crop's intrinsics.
pub fn solve_box(
    corners_crop: &[[f64; 2]; 8],
    dims: [f64; 3],
    k_crop: &Intrinsics,
) -> Result<(Pose, f64, Option<usize>), PoseError> {
    // The network can predict ~0 for a thin side: keep the box solvable.
    let dims = dims.map(|d| {
        if d.is_finite() {
            d.clamp(0.02, 2.0)
        } else {
            0.5
        }
    });
    let world = box_corners(dims);
    let sol = solve(&world, corners_crop, k_crop, &PnpOptions::default())?;
    Ok((sol.pose, sol.rms_px, sol.outlier))
}

/// The square crop of `box_px` (source pixels, x0,y0,x1,y1) framed like the
/// index renders, resampled bilinearly to `size`×`size`; outside the image
/// the edge pixels repeat.
///
/// Its bilinear sampling is not `synth::image::Img::sample`'s, on purpose:
/// this one weighs u8 pixels in f64 as `(1 − a)·p + a·q` with neighbour
/// indices clamped into the image; that one lerps f32 pixels as
/// `p + (q − p)·a` with the coordinate clamped. The two agree in exact
/// arithmetic but round differently, and each defines bytes already produced
/// (pose crops the network was validated on, the synthetic query sets), so
/// neither is rewritten in terms of the other.
///
/// Any box `fit_box` frames is cropped without overflow (sample positions
/// are clamped to ±2⁵², far outside any image, where they read the edge
/// pixels as before); [`PoseNet::infer`] refuses unreasonable boxes before
/// this ([`CropBox`]).
pub fn crop(
    image: &RgbImage,
    box_px: [f64; 4],
    size: u32,
    margin: f64,
) -> Result<(RgbImage, CropTransform), PoseError> {
    let b = Box2 {
        x0: box_px[0],
        y0: box_px[1],
        x1: box_px[2],
        y1: box_px[3],
    };
    let frame = fit_box(&b, size, margin).map_err(|e| PoseError::Box(e.to_string()))?;
    if image.width == 0 || image.height == 0 {
        return Err(PoseError::Input("empty image".into()));
    }
    let (w, h) = (image.width as i64, image.height as i64);
    // From 2⁵² on every f64 is a whole number (weight 0 to the next pixel)
    // and both neighbours clamp to the edge pixel, so clamping there changes
    // no sample and keeps `x0 + 1` far from i64's limits.
    const FAR: f64 = 4_503_599_627_370_496.0;
    let px = |x: i64, y: i64, c: usize| {
        image.data[((y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) * 3) as usize + c] as f64
    };
    let mut data = vec![0u8; (size * size * 3) as usize];
    for j in 0..size {
        for i in 0..size {
            let p = frame.invert([i as f64 + 0.5, j as f64 + 0.5]);
            let (fx, fy) = ((p[0] - 0.5).clamp(-FAR, FAR), (p[1] - 0.5).clamp(-FAR, FAR));
            let (x0, y0) = (fx.floor() as i64, fy.floor() as i64);
            let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
            for c in 0..3 {
                let v = (1.0 - ay) * ((1.0 - ax) * px(x0, y0, c) + ax * px(x0 + 1, y0, c))
                    + ay * ((1.0 - ax) * px(x0, y0 + 1, c) + ax * px(x0 + 1, y0 + 1, c));
                data[((j * size + i) * 3) as usize + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok((
        RgbImage {
            width: size,
            height: size,
            data,
        },
        frame,
    ))
}

/// The pose network with its model card.
pub struct PoseNet {
    pub model: OnnxModel,
    pub card: ModelCard,
    /// For a card without `paired_depth` (older exports): the depth network
    /// taken as its partner and that network's checksum, once
    /// `crate::query::pair_old_card` has found it.
    pub old_card_partner: Option<(PathBuf, String)>,
}

impl PoseNet {
    /// Loads `path` and the model card beside it (`.json`).
    pub fn load(path: &Path, backend: BackendChoice, threads: usize) -> Result<Self, PoseError> {
        let card = ModelCard::load(&ModelCard::path_for(path))?;
        if card.channels != "rgb" {
            return Err(PoseError::Input(format!(
                "{}: model card says channels {:?}, a pose network takes rgb",
                path.display(),
                card.channels
            )));
        }
        Ok(PoseNet {
            model: OnnxModel::load(path, backend, threads)?,
            card,
            old_card_partner: None,
        })
    }

    /// Head index for a category name (`None` = the agnostic head, last).
    pub fn head_of(&self, category: Option<&str>) -> Result<usize, PoseError> {
        match category {
            None => Ok(self.card.categories.len()),
            Some(c) => self
                .card
                .categories
                .iter()
                .position(|n| n == c)
                .ok_or_else(|| {
                    PoseError::Input(format!(
                        "unknown category {c:?}; the network knows: {}",
                        self.card.categories.join(", ")
                    ))
                }),
        }
    }

    /// Pose of the object in `box_px` of `image`, whose camera has focal
    /// length `focal_px` and its principal point at the image centre.
    pub fn estimate(
        &self,
        image: &RgbImage,
        box_px: [f64; 4],
        focal_px: f64,
        category: Option<&str>,
    ) -> Result<PoseEstimate, PoseError> {
        let k = Intrinsics {
            fx: focal_px,
            fy: focal_px,
            cx: image.width as f64 / 2.0,
            cy: image.height as f64 / 2.0,
        };
        self.estimate_with_intrinsics(image, box_px, &k, category)
    }

    /// As [`PoseNet::estimate`], with the source image's full intrinsics
    /// (e.g. a synthetic crop whose principal point is off-centre).
    pub fn estimate_with_intrinsics(
        &self,
        image: &RgbImage,
        box_px: [f64; 4],
        k: &Intrinsics,
        category: Option<&str>,
    ) -> Result<PoseEstimate, PoseError> {
        let head = self.head_of(category)?;
        self.infer(image, box_px)?.solve(head, category, k)
    }

    /// Runs the network once on the crop of `box_px`; every head can then be
    /// solved from the same outputs ([`Inference::solve`]). A box
    /// [`CropBox::new`] refuses for this image is [`PoseError::Refused`].
    pub fn infer(&self, image: &RgbImage, box_px: [f64; 4]) -> Result<Inference, PoseError> {
        self.infer_with(image, box_px, MaskOptions::default())
    }

    /// [`PoseNet::infer`], the mask made as `mask_opts` says (with a mask output):
    /// with `mirror` the network also sees the mirrored crop, in the same
    /// batch, and the mask is the mean of the two crops' logits, the second
    /// mirrored back (pose and descriptor stay the first crop's); with a
    /// colour weight the mask is refined by the crop's colours, at the crop's
    /// resolution ([`super::mask::colour_refine`]), and with a cut weight
    /// cleaned by a minimum cut ([`super::grabcut`]).
    pub fn infer_with(
        &self,
        image: &RgbImage,
        box_px: [f64; 4],
        mask_opts: MaskOptions,
    ) -> Result<Inference, PoseError> {
        let box_px = CropBox::new(box_px, image.width, image.height)?.px();
        let s = self.card.input_size;
        let (crop_img, frame) = crop(image, box_px, s, CROP_MARGIN)?;
        let side = s as usize;
        let mirror = mask_opts.mirror && self.card.mask.is_some();
        let batch = if mirror { 2 } else { 1 };
        let mut input = Vec::with_capacity(batch * 3 * side * side);
        self.card.encode_rgb(&crop_img, &mut input);
        if mirror {
            // One batch of two: 1.7–1.9× one crop on 2 threads (`bench --e2e`), not 2×.
            input.extend_from_within(..);
            for row in input[3 * side * side..].chunks_exact_mut(side) {
                row.reverse();
            }
        }
        let mut outs = self.model.run(&input, [batch, 3, side, side])?;
        let mut take = |name: &str| {
            outs.iter()
                .position(|o| o.name == name)
                .map(|i| outs.swap_remove(i).data)
        };
        // The first crop's outputs; with `mirror`, `take` gives both.
        let first = |mut v: Vec<f32>| {
            v.truncate(v.len() / batch);
            v
        };
        let pose = take("pose").ok_or_else(|| {
            PoseError::Input(format!(
                "{}: no output named \"pose\"",
                self.model.path().display()
            ))
        })?;
        let pose = first(pose);
        let descriptor = first(take("descriptor").unwrap_or_default());
        let (mask, mask_size) = match &self.card.mask {
            None => (None, 0),
            Some(m) => {
                let data = take(&m.output).ok_or_else(|| {
                    PoseError::Input(format!(
                        "{}: the card declares a mask output {:?} the network lacks",
                        self.model.path().display(),
                        m.output
                    ))
                })?;
                let n = m.size as usize;
                if Some(data.len()) != n.checked_mul(n).and_then(|a| a.checked_mul(batch)) {
                    return Err(PoseError::Input(format!(
                        "{}: mask output has {} values, the card says {}×{}",
                        self.model.path().display(),
                        data.len() / batch,
                        m.size,
                        m.size
                    )));
                }
                let mut data = data;
                let mirrored = data.split_off(n * n);
                if mirror {
                    super::mask::mirror_mean(&mut data, &mirrored, n);
                }
                let w = mask_opts.colour_weight;
                let fine = if mask_opts.cut_weight > 0.0 {
                    super::grabcut::grabcut(
                        &crop_img,
                        &data,
                        n,
                        w,
                        mask_opts.cut_weight,
                        mask_opts.cut_iterations,
                    )
                } else if w > 0.0 {
                    super::mask::colour_refine(&crop_img, &data, n, w)
                } else {
                    None
                };
                match fine {
                    Some(fine) => (Some(fine), s),
                    None => (Some(data), m.size),
                }
            }
        };
        Ok(Inference {
            pose,
            descriptor,
            transform: frame,
            crop_size: s,
            image_size: [image.width, image.height],
            mask,
            mask_size,
        })
    }
}

/// The pose network's outputs for one crop.
pub struct Inference {
    /// `[heads × 19]`.
    pub pose: Vec<f32>,
    pub descriptor: Vec<f32>,
    pub transform: CropTransform,
    pub crop_size: u32,
    /// Width and height of the source image (what its camera is checked against).
    pub image_size: [u32; 2],
    /// Silhouette logits (`mask_size`²), when the network has a mask output:
    /// its own, or made from them as `mask::MaskOptions` says.
    pub mask: Option<Vec<f32>>,
    pub mask_size: u32,
}

impl Inference {
    /// Decodes `head` (named `category`, `None` = agnostic) and solves PnP in
    /// the source image's intrinsics `k` (refused, [`PoseError::Refused`],
    /// when [`checked_intrinsics`] refuses them for the source image).
    pub fn solve(
        &self,
        head: usize,
        category: Option<&str>,
        k: &Intrinsics,
    ) -> Result<PoseEstimate, PoseError> {
        let [w, h] = self.image_size;
        let k = &checked_intrinsics(*k, w, h)?;
        let frame = &self.transform;
        let (corners_crop, dims) =
            decode_head(&self.pose, head, self.crop_size).ok_or_else(|| {
                PoseError::Input(format!(
                    "pose output has {} values, head {head} needs {}",
                    self.pose.len(),
                    (head + 1) * HEAD_OUTPUTS
                ))
            })?;
        // The crop's intrinsics follow from the source camera and the crop frame.
        let kc = k.in_crop(frame);
        let (pose, rms_crop, outlier) = solve_box(&corners_crop, dims, &kc)?;
        let distance = pose.translation.norm();
        let vp = pascal::viewpoint_from_pose(&pose, k.fx, k.fy)
            .map(|(v, _)| v)
            .unwrap_or(Viewpoint {
                azimuth: 0.0,
                elevation: 0.0,
                theta: 0.0,
                distance,
            });
        Ok(PoseEstimate {
            head: category.unwrap_or("agnostic").to_string(),
            corners_px: corners_crop.map(|q| frame.invert(q)),
            dims,
            pose,
            viewpoint_deg: [
                vp.azimuth.to_degrees(),
                vp.elevation.to_degrees(),
                vp.theta.to_degrees(),
            ],
            distance,
            reprojection_rms_px: rms_crop / frame.scale,
            outlier_corner: outlier,
            descriptor: self.descriptor.clone(),
            crop_k: kc,
            crop_size: self.crop_size,
            mask: self.mask.clone(),
            mask_size: self.mask_size,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn ground_truth_corners_decode_and_solve_to_the_true_pose() {
        let mut rng = Rng::new(5);
        for _ in 0..50 {
            let v = Viewpoint {
                azimuth: rng.range(0.0, std::f64::consts::TAU),
                elevation: rng.range(-0.3, 1.0),
                theta: rng.range(-0.1, 0.1),
                distance: rng.range(2.0, 5.0),
            };
            let truth = pascal::pose(&v);
            let dims = [rng.range(0.3, 1.0), 1.0, rng.range(0.2, 0.8)];
            let k = Intrinsics {
                fx: 300.0,
                fy: 300.0,
                cx: 32.0,
                cy: 32.0,
            };
            // A network output that is exactly right, normalised by S = 64.
            let mut out = vec![0.0f32; 13 * HEAD_OUTPUTS];
            for (i, c) in box_corners(dims).iter().enumerate() {
                let p = truth.transform(c);
                out[12 * HEAD_OUTPUTS + 2 * i] = ((k.fx * p.x / p.z + k.cx) / 64.0) as f32;
                out[12 * HEAD_OUTPUTS + 2 * i + 1] = ((k.fy * p.y / p.z + k.cy) / 64.0) as f32;
            }
            for d in 0..3 {
                out[12 * HEAD_OUTPUTS + 16 + d] = dims[d] as f32;
            }
            let (corners, got_dims) = decode_head(&out, 12, 64).unwrap();
            let (pose, rms, outlier) = solve_box(&corners, got_dims, &k).unwrap();
            let ang = crate::camera::geodesic(&pose.rotation, &truth.rotation);
            assert!(ang < 1e-4, "rotation off by {ang} rad");
            assert!((pose.translation - truth.translation).norm() < 1e-3);
            assert!(rms < 1e-2 && outlier.is_none());
        }
        assert!(decode_head(&[0.0; 19], 1, 64).is_none());
    }

    #[test]
    fn crop_of_a_box_frames_it_like_the_renders() {
        // A white square on black; its box framed at 32 px fills 90 % of the crop.
        let (w, h) = (100u32, 80u32);
        let mut data = vec![0u8; (w * h * 3) as usize];
        for y in 20..60 {
            for x in 30..70 {
                let i = ((y * w + x) * 3) as usize;
                data[i..i + 3].copy_from_slice(&[255, 255, 255]);
            }
        }
        let img = RgbImage {
            width: w,
            height: h,
            data,
        };
        let (c, frame) = crop(&img, [30.0, 20.0, 70.0, 60.0], 32, 0.05).unwrap();
        assert!((frame.scale - 32.0 * 0.9 / 40.0).abs() < 1e-12);
        let at = |x: u32, y: u32| c.data[((y * 32 + x) * 3) as usize];
        assert_eq!(at(16, 16), 255);
        assert_eq!(at(0, 0), 0);
        assert_eq!(at(31, 31), 0);
        assert_eq!(at(3, 16), 255); // inside the 0.05 margin edge (1.6 px)
        assert!(crop(&img, [1.0, 1.0, 1.0, 1.0], 32, 0.05).is_err());
    }

    /// The box and the camera of the crop tests: a 64 px crop at focal 80.
    const DIMS: [f64; 3] = [0.6, 1.0, 0.4];
    fn camera_80() -> Intrinsics {
        Intrinsics {
            fx: 80.0,
            fy: 80.0,
            cx: 32.0,
            cy: 32.0,
        }
    }

    /// A network output that is exactly right for `truth` seen by `k` in a
    /// crop of side 64 (the agnostic head of 13).
    fn exact_output(truth: &Pose, dims: [f64; 3], k: &Intrinsics) -> Vec<f32> {
        let mut out = vec![0.0f32; 13 * HEAD_OUTPUTS];
        for (i, c) in box_corners(dims).iter().enumerate() {
            let p = truth.transform(c);
            out[12 * HEAD_OUTPUTS + 2 * i] = ((k.fx * p.x / p.z + k.cx) / 64.0) as f32;
            out[12 * HEAD_OUTPUTS + 2 * i + 1] = ((k.fy * p.y / p.z + k.cy) / 64.0) as f32;
        }
        for d in 0..3 {
            out[12 * HEAD_OUTPUTS + 16 + d] = dims[d] as f32;
        }
        out
    }

    #[test]
    fn extreme_boxes_crop_without_overflow() {
        // What `PoseNet::infer` refuses (`CropBox`), `crop` itself still
        // survives: edge pixels repeat, no index overflows.
        let (w, h) = (8u32, 6u32);
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 13 % 256) as u8).collect();
        let img = RgbImage {
            width: w,
            height: h,
            data,
        };
        for b in [
            [-1e300, 0.0, 1e300, 5.0],
            [0.0, 0.0, 1e-300, 1e-300],
            [1e300, 1e300, 2e300, 2e300],
            [-3e18, -3e18, 3e18, 3e18],
        ] {
            let (c, _) = crop(&img, b, 16, CROP_MARGIN).unwrap();
            assert_eq!(c.data.len(), 16 * 16 * 3, "{b:?}");
        }
        // A box far to the right and below reads the bottom-right pixel only.
        let (c, _) = crop(&img, [1e300, 1e300, 2e300, 2e300], 4, CROP_MARGIN).unwrap();
        let last = &img.data[img.data.len() - 3..];
        assert!(c.data.chunks(3).all(|p| p == last));
        assert!(matches!(
            crop(&img, [-1e308, 0.0, 1.7e308, 5.0], 16, CROP_MARGIN),
            Err(PoseError::Box(_))
        ));
    }

    #[test]
    fn a_turned_estimate_projects_its_box_under_the_new_rotation() {
        let vp = |az: f64| Viewpoint {
            azimuth: az,
            elevation: 0.3,
            theta: 0.0,
            distance: 3.0,
        };
        let (truth, other) = (pascal::pose(&vp(0.7)), pascal::pose(&vp(2.2)));
        let (dims, k) = (DIMS, camera_80());
        let e = Inference {
            pose: exact_output(&truth, dims, &k),
            descriptor: vec![1.0; 4],
            transform: CropTransform {
                scale: 1.0,
                offset: [0.0, 0.0],
                size: 64,
            },
            crop_size: 64,
            image_size: [64, 64],
            mask: None,
            mask_size: 0,
        }
        .solve(12, None, &k)
        .unwrap();
        // Turned to its own rotation nothing moves; turned to another, the
        // corners are that pose's projections, by hand.
        let same = e.turned(e.pose.rotation, &k);
        for (a, b) in same.corners_px.iter().zip(&e.corners_px) {
            assert!((a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3);
        }
        let t = e.turned(other.rotation, &k);
        assert_eq!(t.pose.translation, e.pose.translation);
        for (c, x) in t.corners_px.iter().zip(box_corners(dims)) {
            let p = other.rotation * x + e.pose.translation;
            assert!((c[0] - (80.0 * p.x / p.z + 32.0)).abs() < 1e-4);
            assert!((c[1] - (80.0 * p.y / p.z + 32.0)).abs() < 1e-4);
        }
        assert!(
            (t.viewpoint_deg[0] - 2.2f64.to_degrees()).abs() < 0.5,
            "{:?}",
            t.viewpoint_deg
        );
        assert!(
            (e.viewpoint_deg[0] - 0.7f64.to_degrees()).abs() < 0.5,
            "{:?}",
            e.viewpoint_deg
        );
    }

    #[test]
    fn inference_refuses_a_camera_outside_the_limits_and_survives_a_degenerate_crop() {
        let truth = pascal::pose(&Viewpoint {
            azimuth: 0.7,
            elevation: 0.3,
            theta: 0.0,
            distance: 3.0,
        });
        let (dims, k) = (DIMS, camera_80());
        let inference = |transform: CropTransform| Inference {
            pose: exact_output(&truth, dims, &k),
            descriptor: vec![1.0; 4],
            transform,
            crop_size: 64,
            image_size: [64, 64],
            mask: None,
            mask_size: 0,
        };
        let identity = CropTransform {
            scale: 1.0,
            offset: [0.0, 0.0],
            size: 64,
        };
        let e = inference(identity).solve(12, None, &k).unwrap();
        assert!(crate::camera::geodesic(&e.pose.rotation, &truth.rotation) < 1e-4);
        for bad in [
            Intrinsics { fx: 1e300, ..k },
            Intrinsics { fy: 1e-300, ..k },
            Intrinsics { cx: 1e300, ..k },
            Intrinsics { cy: f64::NAN, ..k },
        ] {
            let r = inference(identity).solve(12, None, &bad);
            assert!(
                matches!(&r, Err(PoseError::Refused(e)) if !e.is_box()),
                "{bad:?}: {:?}",
                r.err()
            );
        }
        // The crop frame of a 1e-300 px box (what `CropBox` refuses): the
        // crop's camera overflows PnP's range, an error rather than a hang.
        let tiny = fit_box(
            &Box2 {
                x0: 0.0,
                y0: 0.0,
                x1: 1e-300,
                y1: 1e-300,
            },
            64,
            CROP_MARGIN,
        )
        .unwrap();
        let r = inference(tiny).solve(12, None, &k);
        assert!(
            matches!(r, Err(PoseError::Pnp(PnpError::OutOfRange { .. }))),
            "{:?}",
            r.err()
        );
    }

    #[test]
    fn a_framed_crop_passes_through_unchanged() {
        let (w, h) = (64u32, 64u32);
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let img = RgbImage {
            width: w,
            height: h,
            data,
        };
        let (c, frame) = crop(&img, framed_box(w, h), 64, CROP_MARGIN).unwrap();
        assert!((frame.scale - 1.0).abs() < 1e-12);
        assert!(frame.offset[0].abs() < 1e-9 && frame.offset[1].abs() < 1e-9);
        assert_eq!(c.data, img.data);
    }
}
