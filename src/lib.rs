//! Troupe: multi-view person association (Vo et al., "Self-supervised Multi-view Person Association
//! and Its Applications", TPAMI), 3D skeleton tracking and multi-angle cuts. See ARCHITECTURE.md.

// numeric code indexes several parallel arrays by one index: clearer than zipped iterators
#![allow(clippy::needless_range_loop)]

/// The program's version and a hash of the code that computes the artifacts (build.rs): part of
/// every cache key, since another build may compute another answer.
pub const BUILD: &str = concat!(env!("CARGO_PKG_VERSION"), "+", env!("TROUPE_SOURCE_HASH"));

pub mod adapt;
pub mod cluster;
pub mod cut;
pub mod descriptor;
pub mod detect;
pub mod eval;
pub mod fuzzing;
pub mod geometry;
pub mod gui;
pub mod info;
pub mod ingest;
pub mod io;
pub mod job;
pub mod onnx;
pub mod pipeline;
pub mod proxy;
pub mod queue;
pub mod recon3d;
pub mod review;
pub mod scene;
pub mod selfcal;
pub mod shard;
pub mod store;
pub mod sync;
pub mod synth;
pub mod track2d;
pub mod tsne;
pub mod view3d;
