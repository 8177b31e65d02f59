//! Model cards: the JSON beside each shipped ONNX file that says what the
//! network expects and returns. Preprocessing is defined here, once, and
//! `tools/` implements the same formulas (tested against each other).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::EmbedError;
use crate::render::{DepthImage, RgbImage};

/// How depth values become network inputs: `background` where there is no
/// surface, else `(z − offset) / scale`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthEncoding {
    pub offset: f32,
    pub scale: f32,
    pub background: f32,
}

/// What a model card says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// "pose" (RGB crop → corners, dims, descriptor) or "depth" (depth → descriptor).
    pub kind: String,
    /// Square input side in pixels.
    pub input_size: u32,
    /// Input channels: "rgb" (3) or "depth" (1).
    pub channels: String,
    /// Per-channel mean and std applied to [0,1] RGB values.
    #[serde(default)]
    pub mean: Vec<f32>,
    #[serde(default)]
    pub std: Vec<f32>,
    #[serde(default)]
    pub depth: Option<DepthEncoding>,
    pub descriptor_dim: usize,
    /// Category order of the category-specific heads (pose model).
    #[serde(default)]
    pub categories: Vec<String>,
    /// Free-form description of outputs, training data and validation figures.
    #[serde(default)]
    pub outputs: serde_json::Value,
    #[serde(default)]
    pub training: serde_json::Value,
    #[serde(default)]
    pub validation: serde_json::Value,
    /// Pose model: the depth network exported with it, whose descriptors its
    /// descriptor layer was trained to meet; an index must have been embedded
    /// by exactly that network (`build-index` records the same checksum).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paired_depth: Option<PairedNet>,
    /// Pose model: the silhouette output, when the network has one (cards
    /// written before it have none, and their networks keep working).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<MaskOutput>,
}

/// The pose network's silhouette output: logits of the object's visible
/// silhouette over the whole crop, `size`×`size`, object where > 0.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MaskOutput {
    /// The ONNX output's name.
    pub output: String,
    pub size: u32,
}

/// A network file named by its checksum (`crc32:<hex>:<bytes>`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairedNet {
    pub file: String,
    pub checksum: String,
}

impl ModelCard {
    /// The model card beside an ONNX file (`x.onnx` → `x.json`).
    pub fn path_for(model: &Path) -> PathBuf {
        model.with_extension("json")
    }

    pub fn load(path: &Path) -> Result<Self, EmbedError> {
        let bytes = std::fs::read(path).map_err(|e| EmbedError::Card {
            path: path.to_path_buf(),
            message: format!("cannot read model card: {e}"),
        })?;
        serde_json::from_slice(&bytes).map_err(|e| EmbedError::Card {
            path: path.to_path_buf(),
            message: format!("invalid model card: {e}"),
        })
    }

    /// CHW float input for an RGB crop already resized to `input_size`.
    pub fn encode_rgb(&self, img: &RgbImage, out: &mut Vec<f32>) {
        let hw = (img.width * img.height) as usize;
        let base = out.len();
        out.resize(base + 3 * hw, 0.0);
        for c in 0..3 {
            let (m, s) = (
                self.mean.get(c).copied().unwrap_or(0.0),
                self.std.get(c).copied().unwrap_or(1.0),
            );
            for i in 0..hw {
                out[base + c * hw + i] = (img.data[3 * i + c] as f32 / 255.0 - m) / s;
            }
        }
    }

    /// One-channel float input for a depth image of `input_size`.
    pub fn encode_depth(&self, img: &DepthImage, out: &mut Vec<f32>) {
        let enc = self.depth.clone().unwrap_or(DepthEncoding {
            offset: 0.0,
            scale: 1.0,
            background: 0.0,
        });
        out.extend(img.data.iter().map(|&z| {
            if z > 0.0 {
                (z - enc.offset) / enc.scale
            } else {
                enc.background
            }
        }));
    }
}
