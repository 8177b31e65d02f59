//! The flag values the subcommands share: `clap::ValueEnum`s of the CLI's
//! own, each mapped onto its library type with `From`, so that library types
//! know nothing of command lines. A variant's doc comment is its help text.

use viewdex::bench::Clock;
use viewdex::embed::BackendChoice;
use viewdex::eval::Setup;
use viewdex::index::{Dtype, Method, Metric};
use viewdex::render::RendererChoice;
use viewdex::rerank::Framing;

/// `--backend`: which inference engine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum BackendArg {
    /// ONNX Runtime when its library is found, else tract.
    #[default]
    Auto,
    /// ONNX Runtime or an error.
    Onnxruntime,
    /// Pure-Rust tract.
    Tract,
}

impl From<BackendArg> for BackendChoice {
    fn from(b: BackendArg) -> Self {
        match b {
            BackendArg::Auto => BackendChoice::Auto,
            BackendArg::Onnxruntime => BackendChoice::Onnxruntime,
            BackendArg::Tract => BackendChoice::Tract,
        }
    }
}

/// `--renderer`: which renderer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RendererArg {
    /// A hardware GPU if present, else whichever of GPU (software) and CPU is faster here.
    #[default]
    Auto,
    /// The wgpu renderer; an error when no adapter is found.
    Gpu,
    /// The CPU rasterizer.
    Cpu,
}

impl From<RendererArg> for RendererChoice {
    fn from(r: RendererArg) -> Self {
        match r {
            RendererArg::Auto => RendererChoice::Auto,
            RendererArg::Gpu => RendererChoice::Gpu,
            RendererArg::Cpu => RendererChoice::Cpu,
        }
    }
}

/// `--pred-framing`: how an online render is framed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum FramingArg {
    /// Each candidate's own projected box under the predicted rotation, fitted
    /// with the crop margin (as the index's renders and the crops themselves are
    /// framed): insensitive to errors of the predicted distance and offset.
    #[default]
    Fit,
    /// The crop's camera and the full predicted pose, R and t (exact when t is
    /// right; a wrong distance changes the object's size in the render).
    Crop,
}

impl From<FramingArg> for Framing {
    fn from(f: FramingArg) -> Self {
        match f {
            FramingArg::Fit => Framing::Fit,
            FramingArg::Crop => Framing::Crop,
        }
    }
}

/// `eval --setups`: a retrieval setup of the paper's Table 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SetupArg {
    Gt,
    Pred,
    Off,
    Cano,
    Rand,
    /// Off, then the best candidates re-scored by silhouette around the
    /// predicted pose (`crate::verify`).
    OffSil,
    /// GT's candidates re-scored by silhouette around the true pose (the
    /// ceiling of verification with this mask).
    GtSil,
    /// The candidates verified again around the pose refined by silhouettes
    /// (needs --refine; `query --reverify`).
    RefSil,
}

impl From<SetupArg> for Setup {
    fn from(s: SetupArg) -> Self {
        match s {
            SetupArg::Gt => Setup::Gt,
            SetupArg::Pred => Setup::Pred,
            SetupArg::Off => Setup::Off,
            SetupArg::Cano => Setup::Cano,
            SetupArg::Rand => Setup::Rand,
            SetupArg::OffSil => Setup::OffSil,
            SetupArg::GtSil => Setup::GtSil,
            SetupArg::RefSil => Setup::RefSil,
        }
    }
}

/// `--search`: the search method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SearchArg {
    Exact,
    Hnsw,
}

impl SearchArg {
    /// The method, HNSW searching with beam width `ef`.
    pub fn method(self, ef: usize) -> Method {
        match self {
            SearchArg::Exact => Method::Exact,
            SearchArg::Hnsw => Method::Hnsw { ef },
        }
    }
}

/// `--metric`: the distance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MetricArg {
    L2,
    Cosine,
}

impl From<MetricArg> for Metric {
    fn from(m: MetricArg) -> Self {
        match m {
            MetricArg::L2 => Metric::L2,
            MetricArg::Cosine => Metric::Cosine,
        }
    }
}

/// `bench --clock`: the latency clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    Cpu,
    Wall,
}

impl From<ClockArg> for Clock {
    fn from(c: ClockArg) -> Self {
        match c {
            ClockArg::Cpu => Clock::ThreadCpu,
            ClockArg::Wall => Clock::Wall,
        }
    }
}

/// `--dtype`: the element type of stored descriptors (`i8` is `i8-row`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DtypeArg {
    F32,
    F16,
    #[value(name = "i8-row", alias = "i8")]
    I8Row,
    I8Shard,
}

impl From<DtypeArg> for Dtype {
    fn from(d: DtypeArg) -> Self {
        match d {
            DtypeArg::F32 => Dtype::F32,
            DtypeArg::F16 => Dtype::F16,
            DtypeArg::I8Row => Dtype::I8Row,
            DtypeArg::I8Shard => Dtype::I8Shard,
        }
    }
}
