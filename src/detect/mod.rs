//! 2D pose detection on raw footage with ONNX Runtime (stage `detect`): a model card, decoders
//! for the one-stage multi-person families, aspect-keeping pre-processing, a pipelined runner that
//! writes OpenPose JSON so that later stages read detected and imported poses the same way.

pub mod bundled;
pub mod cached;
pub mod check;
pub mod decode;
pub mod letterbox;
pub mod model;
pub mod run;

pub use model::{Family, ModelCard, PoseModel};
pub use run::{detect_scene, CameraSummary, DetectError, DetectOptions};
