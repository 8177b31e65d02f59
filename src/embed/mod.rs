//! Neural-network inference over ONNX files.
//!
//! Two backends behind one type, so a fresh machine runs with nothing
//! installed and a prepared one runs fast:
//! * **ONNX Runtime** through `ort` (`load-dynamic`): used when its shared
//!   library is found — `ORT_DYLIB_PATH`, or the copy inside the
//!   `onnxruntime` Python package (`onnxruntime/capi/libonnxruntime.so.*`).
//! * **tract** (pure Rust): the fallback. A batch is cut into pieces of
//!   [`TractLayout::piece`] images (one image by default) that
//!   [`TractLayout::workers`] threads (one per inference thread) take in
//!   turn, each running tract's single-thread executor; the outputs are
//!   concatenated in order (for the shipped depth network bit for bit those
//!   of one whole-batch run, which a test checks). A batch
//!   of one piece (a query's one crop) runs with intra-op threads instead.
//!   One optimised plan per piece shape, shared by the workers (a fixed input
//!   shape runs ~1.7× faster than a symbolic batch here). Why pieces of one:
//!   tract convolves a single image by lazy im2col, any larger batch by
//!   materialising the patches, which costs more than it saves on these
//!   small convolutions; and one worker per core keeps every core busy
//!   through all of each op, where intra-op threads share only its matrix
//!   product.
//!
//! Which backend ran is logged once per model and reported by
//! [`OnnxModel::backend`]. Preprocessing lives with the model card
//! (`card`), so Rust feeds the networks exactly what training fed them.

pub mod card;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use tract_onnx::prelude::*;

/// Which inference engine executes a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum BackendKind {
    OnnxRuntime,
    Tract,
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BackendKind::OnnxRuntime => "onnxruntime",
            BackendKind::Tract => "tract",
        })
    }
}

/// What the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// ONNX Runtime when its library is found, else tract.
    #[default]
    Auto,
    /// ONNX Runtime or an error.
    Onnxruntime,
    /// Pure-Rust tract.
    Tract,
}

/// Why inference failed.
#[derive(Debug, thiserror::Error)]
pub enum EmbedError {
    #[error("{path}: cannot load ONNX model with {backend}: {message}")]
    Load {
        path: PathBuf,
        backend: BackendKind,
        message: String,
    },
    #[error("{path}: inference failed ({backend}): {message}")]
    Run {
        path: PathBuf,
        backend: BackendKind,
        message: String,
    },
    #[error("{path}: input has {got} values, shape {shape:?} needs {need}")]
    InputShape {
        path: PathBuf,
        shape: [usize; 4],
        got: usize,
        need: usize,
    },
    #[error(
        "ONNX Runtime was requested but not found ({0}); set ORT_DYLIB_PATH to libonnxruntime.so"
    )]
    NoOnnxRuntime(String),
    #[error("{path}: {message}")]
    Card { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("{path}: {got} descriptor values for {n} inputs of dimension {dim}")]
    Descriptors {
        path: PathBuf,
        got: usize,
        n: usize,
        dim: usize,
    },
}

/// A network file's identity as an index and a pose card record it
/// (`params.embedding.checksum`, `paired_depth.checksum`):
/// `crc32:<hex>:<bytes>`.
pub fn file_checksum(path: &Path) -> Result<String, EmbedError> {
    let bytes = std::fs::read(path).map_err(|e| EmbedError::Read {
        path: path.to_path_buf(),
        message: format!("cannot read depth network: {e}"),
    })?;
    Ok(format!(
        "crc32:{:08x}:{}",
        crc32fast::hash(&bytes),
        bytes.len()
    ))
}

/// One output tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

type TractPlan = Arc<TypedRunnableModel>;

/// How the tract backend spreads a batch over cores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct TractLayout {
    /// Threads running pieces at once, each with tract's single-thread executor.
    pub workers: usize,
    /// Images per piece (the batch size of the plan each piece runs); a batch
    /// of at most this many runs whole, with intra-op threads.
    pub piece: usize,
}

impl TractLayout {
    /// Images per piece by default, measured with `bench --networks` on the
    /// shipped depth network (2-core x86-64, batch 108, two workers): pieces
    /// of 1 ran 601 images/s, of 2 to 54 256–429, the whole batch on two
    /// intra-op threads 297 (one run, the machine busy with builds).
    pub const PIECE: usize = 1;

    /// The default layout for `threads` threads.
    pub fn for_threads(threads: usize) -> Self {
        TractLayout {
            workers: threads.max(1),
            piece: Self::PIECE,
        }
    }

    /// The old layout: the whole batch as one piece, intra-op threads.
    pub fn whole_batch() -> Self {
        TractLayout {
            workers: 1,
            piece: usize::MAX,
        }
    }
}

enum Engine {
    Ort(Mutex<ort::session::Session>),
    Tract {
        model: InferenceModel,
        plans: Mutex<HashMap<[usize; 4], TractPlan>>,
        /// Intra-op executor for a batch that is one piece.
        executor: tract_linalg::multithread::Executor,
        layout: TractLayout,
    },
}

/// A loaded ONNX model with one 4-D f32 input.
pub struct OnnxModel {
    path: PathBuf,
    engine: Engine,
    output_names: Vec<String>,
}

static ORT_ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Where ONNX Runtime's shared library is, if anywhere.
pub fn find_onnxruntime() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return p.is_file().then_some(p);
    }
    let mut dirs: Vec<PathBuf> = Vec::new();
    // The `onnxruntime` wheel of whichever Python the user points us at.
    for py in [
        std::env::var("VIEWDEX_PYTHON").ok(),
        Some("python3".to_string()),
    ]
    .into_iter()
    .flatten()
    {
        let out = std::process::Command::new(&py)
            .args([
                "-c",
                "import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))",
            ])
            .stderr(std::process::Stdio::null())
            .output();
        if let Ok(o) = out {
            if o.status.success() {
                dirs.push(PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
            }
        }
    }
    dirs.extend(
        ["/usr/lib/x86_64-linux-gnu", "/usr/local/lib", "/usr/lib"]
            .iter()
            .map(PathBuf::from),
    );
    for d in dirs {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut found: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("libonnxruntime.so"))
            })
            .collect();
        found.sort();
        if let Some(p) = found.pop() {
            return Some(p);
        }
    }
    None
}

fn ort_env() -> Result<&'static ort::environment::Environment, String> {
    ORT_ENV
        .get_or_init(|| {
            let lib =
                find_onnxruntime().ok_or_else(|| "libonnxruntime.so not found".to_string())?;
            let builder = ort::init_from(&lib).map_err(|e| format!("{}: {e}", lib.display()))?;
            let env = builder
                .with_name("viewdex")
                .build()
                .map_err(|e| format!("{}: {e}", lib.display()))?;
            log::debug!("ONNX Runtime loaded from {}", lib.display());
            Ok(env)
        })
        .as_ref()
        .map_err(|e| e.clone())
}

impl OnnxModel {
    /// Loads `path` with the chosen backend; `threads` bounds intra-op threads.
    pub fn load(path: &Path, choice: BackendChoice, threads: usize) -> Result<Self, EmbedError> {
        let threads = threads.max(1);
        if choice != BackendChoice::Tract {
            match ort_env() {
                Ok(env) => return Self::load_ort(path, env, threads),
                Err(why) if choice == BackendChoice::Onnxruntime => {
                    return Err(EmbedError::NoOnnxRuntime(why));
                }
                Err(why) => log::debug!("ONNX Runtime unavailable ({why}); using tract"),
            }
        }
        Self::load_tract(path, threads)
    }

    fn load_ort(
        path: &Path,
        env: &ort::environment::Environment,
        threads: usize,
    ) -> Result<Self, EmbedError> {
        let err = |e: ort::Error| EmbedError::Load {
            path: path.to_path_buf(),
            backend: BackendKind::OnnxRuntime,
            message: e.to_string(),
        };
        let session = ort::session::Session::builder(env)
            .map_err(err)?
            .with_intra_threads(threads)
            .map_err(|e| err(e.into()))?
            .with_inter_threads(1)
            .map_err(|e| err(e.into()))?
            // Spinning threads starve everything else on a small shared machine.
            .with_intra_op_spinning(false)
            .map_err(|e| err(e.into()))?
            .commit_from_file(path)
            .map_err(err)?;
        let output_names = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        log::info!(
            "{}: inference with ONNX Runtime ({threads} threads)",
            path.display()
        );
        Ok(OnnxModel {
            path: path.to_path_buf(),
            engine: Engine::Ort(Mutex::new(session)),
            output_names,
        })
    }

    fn load_tract(path: &Path, threads: usize) -> Result<Self, EmbedError> {
        let model = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(|e| EmbedError::Load {
                path: path.to_path_buf(),
                backend: BackendKind::Tract,
                message: format!("{e:#}"),
            })?;
        let output_names = model
            .output_outlets()
            .map_err(|e| EmbedError::Load {
                path: path.to_path_buf(),
                backend: BackendKind::Tract,
                message: format!("{e:#}"),
            })?
            .iter()
            // The ONNX output's tensor name (an outlet label); the node's own
            // name differs for exporters that name nodes by op ("/descriptor/Gemm").
            .map(|o| {
                model
                    .outlet_label(*o)
                    .map(str::to_string)
                    .unwrap_or_else(|| model.node(o.node).name.clone())
            })
            .collect();
        let executor = if threads > 1 {
            tract_linalg::multithread::Executor::multithread(threads)
        } else {
            tract_linalg::multithread::Executor::SingleThread
        };
        let layout = TractLayout::for_threads(threads);
        log::info!(
            "{}: inference with tract (pure Rust, {threads} threads; batches in pieces of {} on {} workers)",
            path.display(),
            layout.piece,
            layout.workers
        );
        Ok(OnnxModel {
            path: path.to_path_buf(),
            engine: Engine::Tract {
                model,
                plans: Mutex::new(HashMap::new()),
                executor,
                layout,
            },
            output_names,
        })
    }

    /// The tract backend's layout (`None` on ONNX Runtime).
    pub fn tract_layout(&self) -> Option<TractLayout> {
        match &self.engine {
            Engine::Tract { layout, .. } => Some(*layout),
            Engine::Ort(_) => None,
        }
    }

    /// Sets the tract backend's layout (`bench --networks` compares them);
    /// nothing on ONNX Runtime. Zero workers or piece count as one.
    pub fn set_tract_layout(&mut self, l: TractLayout) {
        if let Engine::Tract { layout, .. } = &mut self.engine {
            *layout = TractLayout {
                workers: l.workers.max(1),
                piece: l.piece.max(1),
            };
        }
    }

    /// The engine this model runs on.
    pub fn backend(&self) -> BackendKind {
        match self.engine {
            Engine::Ort(_) => BackendKind::OnnxRuntime,
            Engine::Tract { .. } => BackendKind::Tract,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Output names in the model's order.
    pub fn output_names(&self) -> &[String] {
        &self.output_names
    }

    /// Runs a batch `input` of shape `[n, c, h, w]` (row-major) and returns
    /// every output of the model.
    pub fn run(&self, input: &[f32], shape: [usize; 4]) -> Result<Vec<Output>, EmbedError> {
        let need = shape.iter().product::<usize>();
        if input.len() != need {
            return Err(EmbedError::InputShape {
                path: self.path.clone(),
                shape,
                got: input.len(),
                need,
            });
        }
        let backend = self.backend();
        let fail = |message: String| EmbedError::Run {
            path: self.path.clone(),
            backend,
            message,
        };
        match &self.engine {
            Engine::Ort(session) => {
                let mut session = session
                    .lock()
                    .map_err(|_| fail("session lock poisoned".into()))?;
                let tensor = ort::value::TensorRef::from_array_view((shape, input))
                    .map_err(|e| fail(e.to_string()))?;
                let outputs = session
                    .run(ort::inputs![tensor])
                    .map_err(|e| fail(e.to_string()))?;
                let mut result = Vec::with_capacity(self.output_names.len());
                for name in &self.output_names {
                    let (s, data) = outputs[name.as_str()]
                        .try_extract_tensor::<f32>()
                        .map_err(|e| fail(format!("output {name}: {e}")))?;
                    result.push(Output {
                        name: name.clone(),
                        shape: s.iter().map(|&d| d as usize).collect(),
                        data: data.to_vec(),
                    });
                }
                Ok(result)
            }
            Engine::Tract {
                model,
                plans,
                executor,
                layout,
            } => {
                let plan_for = |shape: [usize; 4]| -> Result<TractPlan, EmbedError> {
                    let mut plans = plans
                        .lock()
                        .map_err(|_| fail("plan cache lock poisoned".into()))?;
                    if let Some(p) = plans.get(&shape) {
                        return Ok(p.clone());
                    }
                    let p = model
                        .clone()
                        .with_input_fact(0, f32::fact(shape).into())
                        .and_then(|m| m.into_optimized())
                        .and_then(|m| m.into_runnable())
                        .map_err(|e| fail(format!("{e:#}")))?;
                    plans.insert(shape, p.clone());
                    Ok(p)
                };
                let run_piece = |lo: usize,
                                 hi: usize,
                                 exec: &tract_linalg::multithread::Executor|
                 -> Result<Vec<Output>, EmbedError> {
                    let piece_shape = [hi - lo, shape[1], shape[2], shape[3]];
                    let plan = plan_for(piece_shape)?;
                    let per = shape[1] * shape[2] * shape[3];
                    let tensor = Tensor::from_shape(&piece_shape, &input[lo * per..hi * per])
                        .map_err(|e| fail(format!("{e:#}")))?;
                    let outs =
                        tract_linalg::multithread::multithread_tract_scope(exec.clone(), || {
                            plan.run(tvec!(tensor.into()))
                        })
                        .map_err(|e| fail(format!("{e:#}")))?;
                    let mut result = Vec::with_capacity(outs.len());
                    for (name, t) in self.output_names.iter().zip(outs.iter()) {
                        let view = t
                            .to_plain_array_view::<f32>()
                            .map_err(|e| fail(format!("output {name}: {e:#}")))?;
                        result.push(Output {
                            name: name.clone(),
                            shape: view.shape().to_vec(),
                            data: view.iter().copied().collect(),
                        });
                    }
                    Ok(result)
                };
                let n = shape[0];
                let piece = layout.piece.max(1);
                if n <= piece {
                    return run_piece(0, n, executor);
                }
                let ranges: Vec<(usize, usize)> = (0..n)
                    .step_by(piece)
                    .map(|lo| (lo, (lo + piece).min(n)))
                    .collect();
                let single = tract_linalg::multithread::Executor::SingleThread;
                let next = std::sync::atomic::AtomicUsize::new(0);
                let take = || next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                // Each worker takes the next piece until none is left (or one
                // failed: then the rest are skipped).
                let work = || -> Result<Vec<(usize, Vec<Output>)>, EmbedError> {
                    let mut done = Vec::new();
                    loop {
                        let i = take();
                        let Some(&(lo, hi)) = ranges.get(i) else {
                            return Ok(done);
                        };
                        match run_piece(lo, hi, &single) {
                            Ok(o) => done.push((i, o)),
                            Err(e) => {
                                next.store(ranges.len(), std::sync::atomic::Ordering::Relaxed);
                                return Err(e);
                            }
                        }
                    }
                };
                let workers = layout.workers.clamp(1, ranges.len());
                let mut pieces: Vec<(usize, Vec<Output>)> = Vec::with_capacity(ranges.len());
                if workers == 1 {
                    pieces = work()?;
                } else {
                    std::thread::scope(|s| -> Result<(), EmbedError> {
                        let handles: Vec<_> = (1..workers).map(|_| s.spawn(work)).collect();
                        let mine = work();
                        let mut first_err = mine.map(|d| pieces.extend(d)).err();
                        for h in handles {
                            match h.join() {
                                Ok(Ok(d)) => pieces.extend(d),
                                Ok(Err(e)) => {
                                    first_err.get_or_insert(e);
                                }
                                Err(_) => {
                                    first_err
                                        .get_or_insert(fail("inference worker panicked".into()));
                                }
                            }
                        }
                        first_err.map_or(Ok(()), Err)
                    })?;
                }
                pieces.sort_by_key(|(i, _)| *i);
                concat_pieces(pieces.into_iter().map(|(_, o)| o), &ranges, n).map_err(fail)
            }
        }
    }

    /// Descriptors of `n` depth images of side `side`, encoded into `input`
    /// (`ModelCard::encode_depth`): the `descriptor` output of one batch run,
    /// checked to hold `n × dim` values (`EmbedError::Descriptors` if not).
    pub fn depth_descriptors(
        &self,
        input: &[f32],
        n: usize,
        side: usize,
        dim: usize,
    ) -> Result<Vec<f32>, EmbedError> {
        let o = self.run_named(input, [n, 1, side, side], "descriptor")?;
        if o.data.len() != n * dim {
            return Err(EmbedError::Descriptors {
                path: self.path.clone(),
                got: o.data.len(),
                n,
                dim,
            });
        }
        Ok(o.data)
    }

    /// The named output of a batch run.
    pub fn run_named(
        &self,
        input: &[f32],
        shape: [usize; 4],
        name: &str,
    ) -> Result<Output, EmbedError> {
        let outs = self.run(input, shape)?;
        outs.into_iter()
            .find(|o| o.name == name)
            .ok_or_else(|| EmbedError::Run {
                path: self.path.clone(),
                backend: self.backend(),
                message: format!("model has no output named {name:?}"),
            })
    }
}

/// The outputs of consecutive pieces (`ranges`, covering `n` inputs) as one
/// batch's: every output's leading dimension must be its piece's length, and
/// the data are concatenated along it.
fn concat_pieces(
    pieces: impl Iterator<Item = Vec<Output>>,
    ranges: &[(usize, usize)],
    n: usize,
) -> Result<Vec<Output>, String> {
    let mut result: Vec<Output> = Vec::new();
    for (k, (outs, &(lo, hi))) in pieces.zip(ranges).enumerate() {
        if k > 0 && outs.len() != result.len() {
            return Err("pieces of one batch returned different outputs".into());
        }
        for (j, o) in outs.into_iter().enumerate() {
            let batch_major = o.shape.first() == Some(&(hi - lo))
                && (k == 0 || o.shape[1..] == result[j].shape[1..]);
            if !batch_major {
                return Err(format!(
                    "output {}: shape {:?} for a piece of {} inputs is not batch-major",
                    o.name,
                    o.shape,
                    hi - lo
                ));
            }
            if k == 0 {
                let mut shape = o.shape;
                shape[0] = n;
                let mut data = Vec::with_capacity(o.data.len() / (hi - lo) * n);
                data.extend_from_slice(&o.data);
                result.push(Output {
                    name: o.name,
                    shape,
                    data,
                });
            } else {
                result[j].data.extend_from_slice(&o.data);
            }
        }
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_net(threads: usize) -> OnnxModel {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models/depth.onnx");
        OnnxModel::load(&p, BackendChoice::Tract, threads).unwrap()
    }

    fn input(n: usize, side: usize) -> Vec<f32> {
        (0..n * side * side)
            .map(|i| ((i as f64 * 0.0137).sin() * 1.5) as f32)
            .collect()
    }

    /// Data-parallel pieces give the bytes of one whole-batch run (what
    /// indexes were built with), in order, whatever the piece size.
    #[test]
    fn tract_pieces_are_bit_identical_to_the_whole_batch() {
        let mut net = depth_net(2);
        let side = 64;
        let n = 11;
        let x = input(n, side);
        net.set_tract_layout(TractLayout::whole_batch());
        let whole = net.run(&x, [n, 1, side, side]).unwrap();
        for l in [
            TractLayout::for_threads(2),
            TractLayout {
                workers: 2,
                piece: 3,
            },
            TractLayout {
                workers: 3,
                piece: 4,
            },
            TractLayout {
                workers: 1,
                piece: 2,
            },
        ] {
            net.set_tract_layout(l);
            let got = net.run(&x, [n, 1, side, side]).unwrap();
            assert_eq!(got.len(), whole.len());
            for (g, w) in got.iter().zip(&whole) {
                assert_eq!((&g.name, &g.shape), (&w.name, &w.shape), "{l:?}");
                let same = g
                    .data
                    .iter()
                    .zip(&w.data)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{l:?}: output {} differs", g.name);
            }
        }
    }

    #[test]
    fn outputs_that_are_not_batch_major_are_refused() {
        let o = |shape: Vec<usize>| Output {
            name: "x".into(),
            data: vec![0.0; shape.iter().product()],
            shape,
        };
        let ranges = [(0, 2), (2, 3)];
        let ok = concat_pieces(
            [vec![o(vec![2, 5])], vec![o(vec![1, 5])]].into_iter(),
            &ranges,
            3,
        )
        .unwrap();
        assert_eq!(ok[0].shape, vec![3, 5]);
        assert_eq!(ok[0].data.len(), 15);
        let bad = concat_pieces(
            [vec![o(vec![1, 5])], vec![o(vec![1, 5])]].into_iter(),
            &ranges,
            3,
        );
        assert!(bad.unwrap_err().contains("not batch-major"));
    }
}
