//! ONNX Runtime through `ort` (load-dynamic): the shared library of the PyPI `onnxruntime` wheel,
//! found through `ORT_DYLIB_PATH`, loaded once per process; models opened by path, their inputs and
//! outputs described so that callers can check a model before any work starts.

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    #[error("{path}: {message}")]
    Model { path: PathBuf, message: String },
}

/// What running a model over footage can fail with: the model, the footage, or a cancel.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Model(#[from] OnnxError),
    #[error(transparent)]
    Input(#[from] crate::io::error::FormatError),
    #[error(transparent)]
    Cancelled(#[from] crate::job::Cancelled),
}

/// The element type and shape of one model input or output (`-1` for a dynamic dimension).
#[derive(Debug, Clone, PartialEq)]
pub struct TensorSpec {
    pub name: String,
    pub element: Element,
    pub shape: Vec<i64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Element {
    F32,
    I32,
    U8,
    Other,
}

impl std::fmt::Display for TensorSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let dims: Vec<String> = self.shape.iter().map(|d| if *d < 0 { "?".into() } else { d.to_string() }).collect();
        let e = match self.element {
            Element::F32 => "f32",
            Element::I32 => "i32",
            Element::U8 => "u8",
            Element::Other => "other",
        };
        write!(f, "{} {e} [{}]", self.name, dims.join(", "))
    }
}

/// Input data for one run.
pub enum Input<'a> {
    F32(&'a [f32]),
    I32(&'a [i32]),
}

/// One output of a run: its shape and values as f32.
#[derive(Debug, Clone)]
pub struct Output {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

// kept for the process's lifetime: ONNX Runtime allows one environment per process
static RUNTIME: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Where the ONNX Runtime shared library is: `ORT_DYLIB_PATH`.
pub fn library_path() -> Option<PathBuf> {
    std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).filter(|p| !p.as_os_str().is_empty())
}

/// Loads ONNX Runtime once per process.
pub fn init() -> Result<ort::environment::Environment, OnnxError> {
    RUNTIME
        .get_or_init(|| {
            let lib = library_path().ok_or_else(|| {
                "ORT_DYLIB_PATH is not set: point it at libonnxruntime.so.* of the PyPI wheel \
                 (pip install onnxruntime; see README)"
                    .to_string()
            })?;
            if !lib.is_file() {
                return Err(format!("ORT_DYLIB_PATH={} is not a file", lib.display()));
            }
            let builder = ort::init_from(&lib).map_err(|e| format!("cannot load {}: {e}", lib.display()))?;
            builder.with_name("troupe").build().map_err(|e| format!("cannot start: {e}"))
        })
        .clone()
        .map_err(OnnxError::Runtime)
}

/// A loaded model: one session (runs take `&mut self`; workers each open their own).
pub struct Model {
    pub path: PathBuf,
    session: Session,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

fn spec(name: &str, t: &ValueType) -> TensorSpec {
    let element = match t.tensor_type() {
        Some(TensorElementType::Float32) => Element::F32,
        Some(TensorElementType::Int32) => Element::I32,
        Some(TensorElementType::Uint8) => Element::U8,
        _ => Element::Other,
    };
    TensorSpec { name: name.to_string(), element, shape: t.tensor_shape().map(|s| s.to_vec()).unwrap_or_default() }
}

impl Model {
    /// Opens a model file with `threads` intra-op threads.
    pub fn open(path: &Path, threads: usize) -> Result<Model, OnnxError> {
        let err = |message: String| OnnxError::Model { path: path.to_path_buf(), message };
        if !path.is_file() {
            return Err(err("no such model file".into()));
        }
        let env = init()?;
        let session = Session::builder(&env)
            .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
            .and_then(|b| Ok(b.with_intra_threads(threads.max(1))?))
            .and_then(|b| Ok(b.with_inter_threads(1)?))
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(|e| err(format!("not a model ONNX Runtime can load: {e}")))?;
        let inputs = session.inputs().iter().map(|o| spec(o.name(), o.dtype())).collect();
        let outputs = session.outputs().iter().map(|o| spec(o.name(), o.dtype())).collect();
        Ok(Model { path: path.to_path_buf(), session, inputs, outputs })
    }

    /// Runs the model on one input tensor; returns every output as f32.
    pub fn run(&mut self, shape: &[usize], input: Input) -> Result<Vec<Output>, OnnxError> {
        let err = |message: String| OnnxError::Model { path: self.path.clone(), message };
        let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
        let outputs = match input {
            Input::F32(d) => {
                let t = TensorRef::from_array_view((shape.clone(), d)).map_err(|e| err(e.to_string()))?;
                self.session.run(ort::inputs![t])
            }
            Input::I32(d) => {
                let t = TensorRef::from_array_view((shape.clone(), d)).map_err(|e| err(e.to_string()))?;
                self.session.run(ort::inputs![t])
            }
        }
        .map_err(|e| OnnxError::Model { path: self.path.clone(), message: format!("inference failed: {e}") })?;
        let mut out = Vec::with_capacity(outputs.len());
        for (_, v) in outputs.iter() {
            let (s, data) = v.try_extract_tensor::<f32>().map_err(|e| OnnxError::Model {
                path: self.path.clone(),
                message: format!("output is not f32: {e}"),
            })?;
            out.push(Output { shape: s.iter().map(|&d| d.max(0) as usize).collect(), data: data.to_vec() });
        }
        Ok(out)
    }
}

/// A file's SHA-256 (part of cache keys: another model, another answer).
pub fn file_hash(path: &Path) -> std::io::Result<String> {
    let bytes = std::fs::read(path)?;
    Ok(crate::store::hash_parts([bytes.as_slice()]))
}
