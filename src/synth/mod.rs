//! Synthetic query crops: renders of collection models that look like
//! detector crops of objects in photos, with full pose annotations, for
//! training and evaluating the networks (`viewdex gen-queries`).
//!
//! One sample is a pure function of (config, collection, index): the index
//! picks the category (round-robin), a per-index RNG (`Rng::derive(seed,
//! index)`, split into independent streams for pose, appearance, occluders,
//! photo effects and negatives) draws everything else, so a set is identical
//! whatever the thread count and can be resumed sample by sample.
//!
//! * Viewpoints: `ViewpointDist` (Pascal3D+-like; see its fields).
//! * Framing: the tight projected box of the object, jittered (`Jitter`),
//!   fitted by `render::framing::fit_box` with the index renders' margin.
//! * Appearance: `appearance` (backgrounds, clutter, lighting, colour
//!   jitter, occluders, low resolution, blur, tone, noise).
//! * Output: `writer` (PNG files, `annotations.jsonl`, `meta.json`, resume).

pub mod appearance;
pub mod background;
pub mod collection;
pub mod image;
pub mod jpeg;
pub mod lighting;
pub mod symmetry;
pub mod writer;

use std::path::PathBuf;
use std::sync::Arc;

pub use collection::{Collection, CollectionModel, SkippedModel};
pub use writer::{generate, generate_with, read_annotations, GenOptions, GenReport};

use crate::camera::{pascal, PinholeCamera, Viewpoint};
use crate::mesh::Mesh;
use crate::render::framing::{self, Box2, CropTransform};
use crate::render::{image_io, CpuRenderer, DepthImage, Renderer, RgbImage};
use crate::rng::Rng;

/// Largest half-diagonal of a normalised model (longest side 1, box ≤ 1³).
const MAX_RADIUS: f64 = 0.8661;

/// Why a query set or sample could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{}: {source}", root.display())]
    Dataset {
        root: PathBuf,
        source: crate::dataset::DatasetError,
    },
    #[error("{}: no usable models ({skipped} skipped)", root.display())]
    NoModels { root: PathBuf, skipped: usize },
    #[error("invalid query config: {0}")]
    Config(String),
    #[error("sample {index}: no framing of model {} succeeded: {reason}", model.display())]
    Framing {
        index: usize,
        model: PathBuf,
        reason: String,
    },
    #[error("sample {index}: render of {} failed: {reason}", model.display())]
    Render {
        index: usize,
        model: PathBuf,
        reason: String,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Image(#[from] image_io::ImageIoError),
    #[error("{}: {message}", path.display())]
    Meta { path: PathBuf, message: String },
}

/// The viewpoint distribution (degrees, object units).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewpointDist {
    /// Azimuth is uniform over [0, 360).
    pub elevation_mean_deg: f64,
    pub elevation_sd_deg: f64,
    /// The normal is truncated (redrawn) to [min, max].
    pub elevation_min_deg: f64,
    pub elevation_max_deg: f64,
    /// In-plane rotation θ ~ N(0, sd).
    pub theta_sd_deg: f64,
    /// Camera distance uniform in [min, max] (perspective varies; framing
    /// normalises scale). max + 0.87 must stay below the depth PNG range.
    pub distance_min: f64,
    pub distance_max: f64,
}

impl Default for ViewpointDist {
    fn default() -> Self {
        ViewpointDist {
            elevation_mean_deg: 10.0,
            elevation_sd_deg: 12.0,
            elevation_min_deg: -20.0,
            elevation_max_deg: 60.0,
            theta_sd_deg: 5.0,
            distance_min: 2.0,
            distance_max: 5.5,
        }
    }
}

impl ViewpointDist {
    /// Draws one viewpoint (radians).
    pub fn sample(&self, rng: &mut Rng) -> Viewpoint {
        let az = rng.range(0.0, 360.0);
        let mut el = self.elevation_mean_deg;
        for _ in 0..64 {
            el = self.elevation_mean_deg + self.elevation_sd_deg * rng.normal();
            if (self.elevation_min_deg..=self.elevation_max_deg).contains(&el) {
                break;
            }
        }
        let el = el.clamp(self.elevation_min_deg, self.elevation_max_deg);
        let th = (self.theta_sd_deg * rng.normal()).clamp(-179.0, 179.0);
        Viewpoint {
            azimuth: az.to_radians(),
            elevation: el.to_radians(),
            theta: th.to_radians(),
            distance: rng.range(self.distance_min, self.distance_max),
        }
    }
}

/// Detector-like jitter of the crop box, as in the paper's training.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Jitter {
    /// Box centre shift, uniform in ±shift × the box's width (x) / height (y).
    pub shift: f64,
    /// Box side scale, uniform in [scale_min, scale_max].
    pub scale_min: f64,
    pub scale_max: f64,
}

impl Default for Jitter {
    fn default() -> Self {
        Jitter {
            shift: 0.1,
            scale_min: 0.9,
            scale_max: 1.1,
        }
    }
}

/// How `gen-queries` lights the object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightingMode {
    /// One Lambert light per face over ambient, the material colours
    /// jittered (the look of every crop before `rich`; the default, so old
    /// seeds give the same files).
    Flat,
    /// Per-pixel normals (flat or smoothed), one to three coloured lights
    /// with specular highlights, and a third of the objects in greys.
    Rich,
}

impl LightingMode {
    fn is_flat(&self) -> bool {
        *self == LightingMode::Flat
    }
}

fn is_zero(p: &f64) -> bool {
    *p == 0.0
}

impl std::str::FromStr for LightingMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "flat" => Ok(LightingMode::Flat),
            "rich" => Ok(LightingMode::Rich),
            _ => Err(format!("lighting {s:?}: choose flat or rich")),
        }
    }
}

/// Everything that decides a query set.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QueryConfig {
    pub seed: u64,
    /// Crop side S in pixels.
    pub size: u32,
    /// Margin of the framing rule (`render::framing`), as the index renders.
    pub margin: f64,
    /// RGB is rendered at supersample × S and box-filtered (anti-aliased edges).
    pub supersample: u32,
    pub viewpoints: ViewpointDist,
    pub jitter: Jitter,
    /// Probability of 1..=clutter_max other models behind the object.
    pub clutter_prob: f64,
    pub clutter_max: u32,
    /// Probability of a surface pattern (stripes, checks, noise) on the object.
    pub pattern_prob: f64,
    /// Probability of an occluder (shape or model) in front of the object.
    pub occluder_prob: f64,
    /// Largest fraction of the object's pixels an occluder may cover.
    pub max_occlusion: f64,
    /// Probability of simulated low resolution (down- then up-sampling).
    pub lowres_prob: f64,
    /// Probability of an extra Gaussian blur.
    pub blur_prob: f64,
    /// Sensor noise standard deviation is uniform in [0, noise_max] (0..1 units).
    pub noise_max: f64,
    /// Probability of a photo background when `backgrounds` is not empty.
    pub photo_prob: f64,
    /// How the object is lit: flat Lambert per face (what the shipped
    /// networks saw) or per-pixel rich lighting (`lighting.rs`). Left out
    /// of `meta.json` at its default, so sets written before it resume.
    #[serde(skip_serializing_if = "LightingMode::is_flat")]
    pub lighting: LightingMode,
    /// Probability of JPEG compression artefacts (quality 25–95); left out
    /// of `meta.json` at 0, as `lighting`.
    #[serde(skip_serializing_if = "is_zero")]
    pub jpeg_prob: f64,
    /// Also render another model of the same category under the same camera.
    pub negatives: bool,
    /// Draw the azimuth of a symmetric model in its canonical range
    /// (`symmetry::canonical_azimuth_deg`), so that labels are unique.
    pub canonical_symmetry: bool,
    pub split: String,
    /// False renders the sample without its object (everything else equal):
    /// only for checking masks.
    pub draw_object: bool,
    /// Where `backgrounds` came from (recorded in meta.json).
    pub backgrounds_dir: Option<PathBuf>,
    #[serde(skip)]
    pub backgrounds: Arc<Vec<image::Img>>,
}

impl Default for QueryConfig {
    fn default() -> Self {
        QueryConfig {
            seed: 0,
            size: 64,
            margin: framing::DEFAULT_MARGIN,
            supersample: 2,
            viewpoints: ViewpointDist::default(),
            jitter: Jitter::default(),
            clutter_prob: 0.6,
            clutter_max: 3,
            pattern_prob: 0.25,
            occluder_prob: 0.0,
            max_occlusion: 0.3,
            lowres_prob: 0.3,
            blur_prob: 0.25,
            noise_max: 0.025,
            photo_prob: 0.7,
            lighting: LightingMode::Flat,
            jpeg_prob: 0.0,
            negatives: false,
            canonical_symmetry: true,
            split: "train".into(),
            draw_object: true,
            backgrounds_dir: None,
            backgrounds: Arc::new(Vec::new()),
        }
    }
}

impl QueryConfig {
    /// Checks ranges; every `sample` call does this first.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |m: String| Err(SynthError::Config(m));
        let v = &self.viewpoints;
        if !(8..=1024).contains(&self.size) {
            return bad(format!("size {} must be in 8..=1024", self.size));
        }
        if !(1..=4).contains(&self.supersample) {
            return bad(format!("supersample {} must be in 1..=4", self.supersample));
        }
        if !(0.0..0.5).contains(&self.margin) {
            return bad(format!("margin {} must be in [0, 0.5)", self.margin));
        }
        if !(v.distance_min > MAX_RADIUS + 0.05 && v.distance_min <= v.distance_max) {
            return bad(format!(
                "distance range [{}, {}] must start above {:.2} (the model's half-diagonal)",
                v.distance_min,
                v.distance_max,
                MAX_RADIUS + 0.05
            ));
        }
        let max_z = v.distance_max + MAX_RADIUS;
        if max_z * image_io::DEPTH_PNG_SCALE > 65535.0 {
            return bad(format!(
                "distance_max {} lets depth reach {max_z:.2}, beyond the depth PNG range {:.4}",
                v.distance_max,
                65535.0 / image_io::DEPTH_PNG_SCALE
            ));
        }
        if !(v.elevation_min_deg <= v.elevation_max_deg && v.elevation_sd_deg >= 0.0) {
            return bad("elevation range is empty or sd negative".into());
        }
        let j = &self.jitter;
        if !(j.shift >= 0.0 && j.shift < 0.5 && j.scale_min > 0.0 && j.scale_min <= j.scale_max) {
            return bad(format!("jitter {j:?} out of range"));
        }
        for (name, p) in [
            ("clutter_prob", self.clutter_prob),
            ("occluder_prob", self.occluder_prob),
            ("pattern_prob", self.pattern_prob),
            ("max_occlusion", self.max_occlusion),
            ("lowres_prob", self.lowres_prob),
            ("blur_prob", self.blur_prob),
            ("photo_prob", self.photo_prob),
            ("jpeg_prob", self.jpeg_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(format!("{name} {p} must be in [0, 1]"));
            }
        }
        if !(0.0..=0.5).contains(&self.noise_max) {
            return bad(format!("noise_max {} must be in [0, 0.5]", self.noise_max));
        }
        Ok(())
    }
}

/// Viewpoint in degrees, Pascal3D+ convention.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewpointDeg {
    pub azimuth: f64,
    pub elevation: f64,
    pub theta: f64,
    pub distance: f64,
}

/// One line of `annotations.jsonl` (field order = the documented contract).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Annotation {
    pub image: String,
    pub depth: String,
    pub depth_scale: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub negative_depth: Option<String>,
    pub category: String,
    pub model_id: String,
    pub model_path: String,
    pub viewpoint: ViewpointDeg,
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    pub image_size: u32,
    #[serde(rename = "box")]
    pub bbox: [f64; 4],
    pub corners_2d: [[f64; 2]; 8],
    pub dims: [f64; 3],
    pub split: String,
    /// Sample index (also the file stem).
    pub index: usize,
    /// Fraction of the object's pixels hidden by an occluder (0 when none).
    pub occlusion: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub negative_model_id: Option<String>,
    /// The model's symmetry order about +Z (1 = none, 0 = continuous); with
    /// `canonical_symmetry` the azimuth lies in that order's canonical range.
    #[serde(default = "one")]
    pub symmetry: u32,
}

fn one() -> u32 {
    1
}

/// One generated sample, in memory.
#[derive(Clone, Debug)]
pub struct Sample {
    pub rgb: RgbImage,
    pub depth: DepthImage,
    pub negative_depth: Option<DepthImage>,
    pub camera: PinholeCamera,
    pub annotation: Annotation,
}

/// The file stem of sample `index`.
pub fn stem(index: usize) -> String {
    format!("{index:06}")
}

/// Crop camera for a pose: the tight projected box, jittered, fitted into S×S.
/// Returns the camera, the crop frame and the tight box in crop pixels.
pub fn frame_query(
    mesh: &Mesh,
    v: &Viewpoint,
    cfg: &QueryConfig,
    rng: &mut Rng,
) -> Result<(PinholeCamera, CropTransform, Box2), framing::FramingError> {
    let pose = pascal::pose(v);
    let b = framing::projected_box(mesh, &pose, 1e-6)?;
    let j = &cfg.jitter;
    let (w, h) = (b.width().max(1e-9), b.height().max(1e-9));
    let c = b.centre();
    let cx = c[0] + rng.range(-j.shift, j.shift) * w;
    let cy = c[1] + rng.range(-j.shift, j.shift) * h;
    let k = rng.range(j.scale_min, j.scale_max);
    let jb = Box2 {
        x0: cx - 0.5 * k * w,
        x1: cx + 0.5 * k * w,
        y0: cy - 0.5 * k * h,
        y1: cy + 0.5 * k * h,
    };
    let f = framing::fit_box(&jb, cfg.size, cfg.margin)?;
    let cam = PinholeCamera {
        pose,
        fx: f.scale,
        fy: f.scale,
        cx: f.offset[0],
        cy: f.offset[1],
        width: cfg.size,
        height: cfg.size,
    };
    let p0 = f.apply([b.x0, b.y0]);
    let p1 = f.apply([b.x1, b.y1]);
    Ok((
        cam,
        f,
        Box2 {
            x0: p0[0],
            y0: p0[1],
            x1: p1[0],
            y1: p1[1],
        },
    ))
}

/// Independent RNG streams of one sample.
struct Streams {
    pose: Rng,
    appearance: Rng,
    occluder: Rng,
    post: Rng,
    negative: Rng,
}

impl Streams {
    fn new(seed: u64, index: usize) -> Streams {
        let base = Rng::derive(seed, index as u64).next_u64();
        Streams {
            pose: Rng::derive(base, 1),
            appearance: Rng::derive(base, 2),
            occluder: Rng::derive(base, 3),
            post: Rng::derive(base, 4),
            negative: Rng::derive(base, 5),
        }
    }
}

/// Makes sample `index` of the set described by `cfg` from `coll`.
pub fn sample(cfg: &QueryConfig, coll: &Collection, index: usize) -> Result<Sample, SynthError> {
    cfg.validate()?;
    if coll.categories.is_empty() {
        return Err(SynthError::NoModels {
            root: coll.root.clone(),
            skipped: coll.skipped.len(),
        });
    }
    let mut st = Streams::new(cfg.seed, index);
    let (category, members) = &coll.categories[index % coll.categories.len()];
    let renderer = CpuRenderer::default();

    let mut chosen = None;
    let mut last = (PathBuf::new(), String::new());
    for _ in 0..8 {
        let mi = members[st.pose.below(members.len() as u64) as usize];
        let m = &coll.models[mi];
        let mut v = cfg.viewpoints.sample(&mut st.pose);
        if cfg.canonical_symmetry {
            v.azimuth =
                symmetry::canonical_azimuth_deg(v.azimuth.to_degrees(), m.symmetry).to_radians();
        }
        match frame_query(&m.mesh, &v, cfg, &mut st.pose) {
            Ok((cam, _f, b)) => {
                chosen = Some((mi, v, cam, b));
                break;
            }
            Err(e) => last = (m.path.clone(), e.to_string()),
        }
    }
    let Some((mi, v, cam, bbox)) = chosen else {
        return Err(SynthError::Framing {
            index,
            model: last.0,
            reason: last.1,
        });
    };
    let model = &coll.models[mi];
    let render_err = |e: crate::render::RenderError| SynthError::Render {
        index,
        model: model.path.clone(),
        reason: e.to_string(),
    };
    let depth = renderer
        .depth(&model.mesh, &[cam])
        .map_err(render_err)?
        .remove(0);

    let (rgb, occlusion) =
        appearance::compose(cfg, coll, mi, &cam, &renderer, &mut st).map_err(render_err)?;

    let mut negative = None;
    if cfg.negatives && members.len() > 1 {
        let mut j = st.negative.below(members.len() as u64 - 1) as usize;
        if members[j] == mi {
            j = members.len() - 1;
        }
        let nm = &coll.models[members[j]];
        let d = renderer
            .depth(&nm.mesh, &[cam])
            .map_err(|e| SynthError::Render {
                index,
                model: nm.path.clone(),
                reason: e.to_string(),
            })?
            .remove(0);
        negative = Some((d, nm.id.clone()));
    }

    let dims = [
        model.dims[0] as f64,
        model.dims[1] as f64,
        model.dims[2] as f64,
    ];
    let mut corners = [[0.0; 2]; 8];
    for (i, c) in corners.iter_mut().enumerate() {
        let p = cam.pose.transform(&crate::pose::box_corner(dims, i));
        *c = [cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy];
    }
    let r = cam.pose.rotation;
    let k = cam.k();
    let s = stem(index);
    let annotation = Annotation {
        image: format!("images/{s}.png"),
        depth: format!("depth/{s}.png"),
        depth_scale: image_io::DEPTH_PNG_SCALE,
        negative_depth: negative.as_ref().map(|_| format!("depth/{s}_neg.png")),
        category: category.clone(),
        model_id: model.id.clone(),
        model_path: model.path.to_string_lossy().into_owned(),
        viewpoint: ViewpointDeg {
            azimuth: v.azimuth.to_degrees(),
            elevation: v.elevation.to_degrees(),
            theta: v.theta.to_degrees(),
            distance: v.distance,
        },
        r: [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ],
        t: [
            cam.pose.translation.x,
            cam.pose.translation.y,
            cam.pose.translation.z,
        ],
        k: [
            [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
            [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
            [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
        ],
        image_size: cfg.size,
        bbox: [bbox.x0, bbox.y0, bbox.x1, bbox.y1],
        corners_2d: corners,
        dims,
        split: cfg.split.clone(),
        index,
        occlusion,
        negative_model_id: negative.as_ref().map(|n| n.1.clone()),
        symmetry: model.symmetry,
    };
    Ok(Sample {
        rgb,
        depth,
        negative_depth: negative.map(|n| n.0),
        camera: cam,
        annotation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viewpoints_follow_the_documented_distribution() {
        let d = ViewpointDist::default();
        let mut rng = Rng::new(3);
        let n = 20000;
        let (mut el, mut el2, mut th2, mut az_hi) = (0.0, 0.0, 0.0, 0);
        for _ in 0..n {
            let v = d.sample(&mut rng);
            let (a, e, t) = (
                v.azimuth.to_degrees(),
                v.elevation.to_degrees(),
                v.theta.to_degrees(),
            );
            assert!((0.0..360.0).contains(&a) && (-20.0..=60.0).contains(&e));
            assert!((2.0..5.5).contains(&v.distance));
            el += e;
            el2 += e * e;
            th2 += t * t;
            az_hi += (a >= 180.0) as usize;
        }
        let nf = n as f64;
        let mean = el / nf;
        let sd = (el2 / nf - mean * mean).sqrt();
        // N(10, 12) truncated to [-20, 60]: mean 10.2, sd 11.7.
        assert!((mean - 10.2).abs() < 0.4, "elevation mean {mean}");
        assert!((sd - 11.7).abs() < 0.3, "elevation sd {sd}");
        assert!(((th2 / nf).sqrt() - 5.0).abs() < 0.2);
        assert!((az_hi as f64 / nf - 0.5).abs() < 0.02);
    }

    #[test]
    fn config_ranges_are_checked() {
        assert!(QueryConfig::default().validate().is_ok());
        let far = QueryConfig {
            viewpoints: ViewpointDist {
                distance_max: 6.0,
                ..ViewpointDist::default()
            },
            ..QueryConfig::default()
        };
        assert!(far
            .validate()
            .unwrap_err()
            .to_string()
            .contains("depth PNG"));
        for bad in [
            QueryConfig {
                size: 4,
                ..QueryConfig::default()
            },
            QueryConfig {
                occluder_prob: 1.5,
                ..QueryConfig::default()
            },
            QueryConfig {
                supersample: 0,
                ..QueryConfig::default()
            },
        ] {
            assert!(bad.validate().is_err());
        }
    }
}
