//! Neural-network inference over ONNX files.
//!
//! Two backends behind one type, so a fresh machine runs with nothing
//! installed and a prepared one runs fast:
//! * **ONNX Runtime** through `ort` (`load-dynamic`): used when its shared
//!   library is found — `ORT_DYLIB_PATH`, or the copy inside the
//!   `onnxruntime` Python package (`onnxruntime/capi/libonnxruntime.so.*`).
//! * **tract** (pure Rust): the fallback; one optimised plan per batch size
//!   (a fixed input shape runs ~1.7× faster than a symbolic batch here).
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

enum Engine {
    Ort(Mutex<ort::session::Session>),
    Tract {
        model: InferenceModel,
        plans: Mutex<HashMap<[usize; 4], TractPlan>>,
        executor: tract_linalg::multithread::Executor,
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
        log::info!(
            "{}: inference with tract (pure Rust, {threads} threads)",
            path.display()
        );
        Ok(OnnxModel {
            path: path.to_path_buf(),
            engine: Engine::Tract {
                model,
                plans: Mutex::new(HashMap::new()),
                executor,
            },
            output_names,
        })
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
            } => {
                let plan = {
                    let mut plans = plans
                        .lock()
                        .map_err(|_| fail("plan cache lock poisoned".into()))?;
                    match plans.get(&shape) {
                        Some(p) => p.clone(),
                        None => {
                            let p = model
                                .clone()
                                .with_input_fact(0, f32::fact(shape).into())
                                .and_then(|m| m.into_optimized())
                                .and_then(|m| m.into_runnable())
                                .map_err(|e| fail(format!("{e:#}")))?;
                            plans.insert(shape, p.clone());
                            p
                        }
                    }
                };
                let tensor = tract_ndarray::Array4::from_shape_vec(shape, input.to_vec())
                    .map_err(|e| fail(e.to_string()))?;
                let outs =
                    tract_linalg::multithread::multithread_tract_scope(executor.clone(), || {
                        plan.run(tvec!(Tensor::from(tensor).into()))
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
