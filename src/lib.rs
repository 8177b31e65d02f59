//! viewdex: 3D pose estimation and 3D model retrieval for objects in the wild
//! (Grabner, Roth, Lepetit, CVPR 2018), built as a search engine over a
//! memory-mapped per-viewpoint index.
//!
//! Data moves one way (see `ARCHITECTURE.md`):
//! `dataset` → `mesh` → `render` → (embed) → `index` → `search`,
//! with `camera` supplying every convention about poses and projections.

// Index loops are clearer than iterator chains in the numeric kernels.
#![allow(clippy::needless_range_loop)]

pub mod annotation;
pub mod bench;
pub mod camera;
pub mod dataset;
pub mod embed;
pub mod eval;
pub mod index;
pub mod mesh;
pub mod overlay;
pub mod pipeline;
pub mod pose;
pub mod procgen;
pub mod query;
pub mod render;
pub mod rerank;
pub mod rng;
pub mod search;
pub mod serve;
pub mod silhouette;
pub mod stats;
pub mod synth;
pub mod verify;
