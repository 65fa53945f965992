//! The options a scene was last run with (`run_options.json` beside the artifacts), so that the
//! GUI and later runs use the same models, methods and parameters unless told otherwise — a window
//! opened with defaults would see every stage as stale and "Run all" would silently recompute with
//! other models.
//!
//! ```text
//! {"people":null,"cluster":"auto","baseline_3d":false,"labelled":null,
//!  "reid":{"model":"/models/osnet.onnx","input":null,"mean":[…],"std":[…],"output":null}}
//! ```

use super::Params;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const RUN_OPTIONS: &str = "run_options.json";

/// The user-facing choices of a run (the rest of `Params` is the defaults).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunOptions {
    /// `--people N`: k-means with the number of people known.
    #[serde(default)]
    pub people: Option<usize>,
    #[serde(default)]
    pub cluster: crate::cluster::Method,
    /// `--baseline-3d`: the paper's per-frame solve.
    #[serde(default)]
    pub baseline_3d: bool,
    /// `--labelled DIR`: the adaptation's labelled corpus.
    #[serde(default)]
    pub labelled: Option<PathBuf>,
    /// `--reid-model` (or troupe.toml's `[reid]`).
    #[serde(default)]
    pub reid: Option<crate::descriptor::reid::ReidCard>,
}

impl RunOptions {
    /// The pipeline's parameters for these options.
    pub fn params(&self) -> Params {
        let mut p = Params { people: self.people, reid: self.reid.clone(), ..Default::default() };
        p.cluster.method = self.cluster;
        p.reconstruct.baseline_only = self.baseline_3d;
        p.adapt.labelled = self.labelled.clone();
        p
    }

    /// The options behind `params` (what `params()` gives back).
    pub fn of(params: &Params) -> RunOptions {
        RunOptions {
            people: params.people,
            cluster: params.cluster.method,
            baseline_3d: params.reconstruct.baseline_only,
            labelled: params.adapt.labelled.clone(),
            reid: params.reid.clone(),
        }
    }

    /// One line for a panel or the terminal.
    pub fn describe(&self) -> String {
        let mut parts = vec![format!(
            "cluster {}",
            serde_json::to_value(self.cluster).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
        )];
        if let Some(n) = self.people {
            parts.push(format!("{n} people (k-means)"));
        }
        parts.push(match &self.reid {
            Some(r) => format!("ReID {}", r.model.display()),
            None => "built-in descriptor".into(),
        });
        if self.baseline_3d {
            parts.push("per-frame 3D baseline".into());
        }
        if let Some(l) = &self.labelled {
            parts.push(format!("labelled {}", l.display()));
        }
        parts.join(", ")
    }
}

/// The options the output folder `out` was last run with (None: never run, or before they were kept).
pub fn read_run_options(out: &Path) -> crate::io::error::Result<Option<RunOptions>> {
    crate::io::error::read_json_if_exists(&out.join(RUN_OPTIONS))
}

/// Keeps `options` with the outputs (atomically).
pub fn write_run_options(out: &Path, options: &RunOptions) -> std::io::Result<()> {
    std::fs::create_dir_all(out)?;
    let text = serde_json::to_string_pretty(options).expect("options serialise") + "\n";
    crate::store::write_atomic(&out.join(RUN_OPTIONS), text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_round_trip_through_params_and_the_file() {
        let o = RunOptions {
            people: Some(4),
            cluster: crate::cluster::Method::Rcc,
            baseline_3d: true,
            labelled: Some("/data/market".into()),
            reid: Some(crate::descriptor::reid::ReidCard::new("/models/osnet.onnx".into())),
        };
        assert_eq!(RunOptions::of(&o.params()), o);
        let d = tempfile::tempdir().unwrap();
        assert_eq!(read_run_options(d.path()).unwrap(), None);
        write_run_options(d.path(), &o).unwrap();
        assert_eq!(read_run_options(d.path()).unwrap(), Some(o));
        std::fs::write(d.path().join(RUN_OPTIONS), "{\"cluster\":\"fast\"}").unwrap();
        let e = read_run_options(d.path()).unwrap_err().to_string();
        assert!(e.contains(RUN_OPTIONS), "{e}");
    }
}
