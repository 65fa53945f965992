//! ONNX Runtime through `ort` (load-dynamic): the shared library of the PyPI `onnxruntime` wheel,
//! found through `ORT_DYLIB_PATH` or by asking python3 where its wheel is (cached), loaded once per process; models opened by path, their inputs and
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

/// Where Troupe keeps what it can make again: `$XDG_CACHE_HOME/troupe`, else `~/.cache/troupe`,
/// else the temporary folder.
pub fn cache_dir() -> PathBuf {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("troupe")
}

/// The wheel's shared library in an `onnxruntime` package folder (`capi/libonnxruntime.so.<version>`,
/// `.dylib` on macOS, `onnxruntime.dll` on Windows).
fn library_in(package: &Path) -> Option<PathBuf> {
    let capi = package.join("capi");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&capi)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
            (n.starts_with("libonnxruntime.so") || n.starts_with("libonnxruntime.") && n.ends_with(".dylib"))
                && !n.contains("providers")
                || n == "onnxruntime.dll"
        })
        .collect();
    found.sort();
    found.pop()
}

/// Where the ONNX Runtime shared library is: `ORT_DYLIB_PATH` when set; else the answer cached in
/// [`cache_dir`] while that file exists; else the `onnxruntime` wheel of the `python3` on PATH,
/// asked once and cached. The error says what was tried and what to install.
pub fn library_path() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).filter(|p| !p.as_os_str().is_empty()) {
        return if p.is_file() { Ok(p) } else { Err(format!("ORT_DYLIB_PATH={} is not a file", p.display())) };
    }
    let cache = cache_dir().join("onnxruntime-library");
    if let Ok(text) = std::fs::read_to_string(&cache) {
        let p = PathBuf::from(text.trim());
        if p.is_file() {
            return Ok(p);
        }
    }
    let install = "install it with `python3 -m pip install onnxruntime==1.31.1` (scripts/setup does), \
                   or point ORT_DYLIB_PATH at a libonnxruntime.so";
    let asked = std::process::Command::new("python3")
        .args(["-c", "import onnxruntime, os; print(os.path.dirname(onnxruntime.__file__))"])
        .output();
    let package = match asked {
        Ok(o) if o.status.success() => PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()),
        Ok(_) => {
            return Err(format!(
                "ONNX Runtime not found: ORT_DYLIB_PATH is not set and python3 has no onnxruntime; {install}"
            ))
        }
        Err(_) => {
            return Err(format!(
                "ONNX Runtime not found: ORT_DYLIB_PATH is not set and there is no python3 on PATH; {install}"
            ))
        }
    };
    let lib = library_in(&package).ok_or_else(|| {
        format!(
            "ONNX Runtime not found: python3's onnxruntime at {} has no capi/libonnxruntime.*; {install}",
            package.display()
        )
    })?;
    // best effort: a cache that cannot be written only means asking again next time
    let _ = crate::store::write_atomic(&cache, lib.to_string_lossy().as_bytes());
    Ok(lib)
}

/// Loads ONNX Runtime once per process.
pub fn init() -> Result<ort::environment::Environment, OnnxError> {
    RUNTIME
        .get_or_init(|| {
            let lib = library_path()?;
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
