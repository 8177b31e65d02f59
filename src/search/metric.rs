//! The distance a search ranks by.

/// Distance of a shard. L2 is squared Euclidean; cosine is `1 − cos` over
/// rows the writer stored unit-normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    L2,
    Cosine,
}
