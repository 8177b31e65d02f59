//! Procedural models of the 12 Pascal3D+ categories, written as ShapeNet v2 layout.
