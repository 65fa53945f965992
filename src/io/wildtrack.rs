//! WILDTRACK / MultiviewX identity annotations: `annotations_positions/<frame:05>.json`, a list of
//! `{personID, positionID, views: [{viewNum, xmin, ymin, xmax, ymax}]}` with −1 where not visible.

use super::error::{read_text, FormatError, Result};
use crate::scene::BBox;
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
struct RawPerson {
    #[serde(rename = "personID")]
    person: i64,
    #[serde(rename = "positionID")]
    position: i64,
    views: Vec<RawView>,
}
#[derive(Deserialize)]
struct RawView {
    #[serde(rename = "viewNum")]
    view: usize,
    xmin: f32,
    ymin: f32,
    xmax: f32,
    ymax: f32,
}

/// One annotated person of a frame.
#[derive(Debug, Clone)]
pub struct AnnotatedPerson {
    pub person: i64,
    /// Index into the dataset's ground-plane grid.
    pub position: i64,
    /// Box per view, `None` where the person is not visible.
    pub boxes: Vec<Option<BBox>>,
}

pub fn read_position_annotations(path: &Path) -> Result<Vec<AnnotatedPerson>> {
    let text = read_text(path)?;
    let raw: Vec<RawPerson> = serde_json::from_str(&text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.line()), format!("not a WILDTRACK annotation: {e}")))?;
    raw.into_iter()
        .enumerate()
        .map(|(i, p)| {
            // the data sets have 6–7 views; an index far beyond would allocate a box list that size
            if let Some(v) = p.views.iter().find(|v| v.view >= MAX_VIEWS) {
                return Err(FormatError::at(
                    path,
                    format!("person {i} (personID {})", p.person),
                    format!("viewNum {} (expected a camera index below {MAX_VIEWS})", v.view),
                ));
            }
            let n = p.views.iter().map(|v| v.view + 1).max().unwrap_or(0);
            let mut boxes = vec![None; n];
            for v in p.views {
                if v.xmin >= 0.0 && v.xmax > v.xmin {
                    boxes[v.view] = Some(BBox { left: v.xmin, top: v.ymin, right: v.xmax, bottom: v.ymax });
                }
            }
            Ok(AnnotatedPerson { person: p.person, position: p.position, boxes })
        })
        .collect()
}

/// More cameras than any multi-view data set has.
const MAX_VIEWS: usize = 1024;

/// Ground position (metres, z = 0) of a MultiviewX grid index: a 1000 × 640 grid of 2.5 cm cells
/// (MultiviewX `datasetParameters.py`: MAP_WIDTH 25 m, MAP_HEIGHT 16 m, MAP_EXPAND 40), with y
/// negated: Troupe reads MultiviewX's left-handed Unity world mirrored to a right-handed one
/// (see `opencv_xml::fix_mirrored_world`).
pub fn multiviewx_ground_position(position: i64) -> [f64; 3] {
    [(position % 1000) as f64 / 40.0, -((position / 1000) as f64) / 40.0, 0.0]
}
