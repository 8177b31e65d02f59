//! Finding models in collections (ShapeNet v1/v2 layouts and plain folder trees).
