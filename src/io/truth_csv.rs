//! The contract files other tools read, shared by the pipeline's outputs and `troupe synth`'s `gt/`:
//! `identities.csv` (`camera,frame,detection,person`), `skeletons3d.csv` (`person,frame,joint,x,y,z`),
//! `offsets.json` / `sync.json` (`{"offsets": {cam: frames}}`), `tracklets.csv` (`camera,tracklet,frame,detection`).

use super::error::{read_text, FormatError, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// One row of `identities.csv`: person −1 = unassigned or spurious.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct IdentityRow {
    pub camera: usize,
    pub frame: usize,
    pub detection: usize,
    pub person: i64,
}

pub const IDENTITIES_HEADER: &str = "camera,frame,detection,person";

/// Writes identities; `cameras` names the camera indices.
pub fn identities_csv(cameras: &[String], rows: &[IdentityRow]) -> String {
    let mut s = String::with_capacity(rows.len() * 16);
    s.push_str(IDENTITIES_HEADER);
    s.push('\n');
    for r in rows {
        let _ = writeln!(s, "{},{},{},{}", cameras[r.camera], r.frame, r.detection, r.person);
    }
    s
}

/// Reads identities, mapping camera names to indices of `cameras`.
pub fn read_identities(path: &Path, cameras: &[String]) -> Result<Vec<IdentityRow>> {
    let text = read_text(path)?;
    let mut rows = Vec::new();
    for (i, line) in data_lines(&text, IDENTITIES_HEADER) {
        let err = |m: String| FormatError::at(path, format!("line {}", i + 1), m);
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != 4 {
            return Err(err(format!("{} fields, expected 4 ({IDENTITIES_HEADER})", f.len())));
        }
        let camera = cameras.iter().position(|c| c == f[0]).ok_or_else(|| err(format!("unknown camera `{}`", f[0])))?;
        let num = |s: &str, what: &str| s.parse::<i64>().map_err(|_| err(format!("{what} `{s}` is not an integer")));
        let (frame, det, person) = (num(f[1], "frame")?, num(f[2], "detection")?, num(f[3], "person")?);
        if frame < 0 || det < 0 || person < -1 {
            return Err(err("negative frame or detection, or person below −1".into()));
        }
        rows.push(IdentityRow { camera, frame: frame as usize, detection: det as usize, person });
    }
    Ok(rows)
}

fn data_lines<'a>(text: &'a str, header: &str) -> impl Iterator<Item = (usize, &'a str)> {
    let header = header.to_string();
    text.lines().enumerate().filter(move |(i, l)| {
        let l = l.trim();
        !(l.is_empty() || *i == 0 && l == header)
    })
}

/// One joint of one person at one reference frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonRow {
    pub person: i64,
    pub frame: i64,
    pub joint: String,
    pub xyz: [f64; 3],
    /// The pipeline's own: how many cameras support the joint (0 = inferred from the priors) and
    /// its confidence; `None` in ground truth and in files of six columns.
    pub support: Option<(u32, f64)>,
}

pub const SKELETONS_HEADER: &str = "person,frame,joint,x,y,z";
/// The header of the pipeline's skeletons: the six columns, then each joint's support.
pub const SKELETONS_SUPPORT_HEADER: &str = "person,frame,joint,x,y,z,views,confidence";

/// `skeletons3d.csv`: six columns, and `views,confidence` after them when the rows have support.
pub fn skeletons_csv(rows: &[SkeletonRow]) -> String {
    let mut s = String::with_capacity(rows.len() * 48);
    let with_support = rows.iter().any(|r| r.support.is_some());
    s.push_str(if with_support { SKELETONS_SUPPORT_HEADER } else { SKELETONS_HEADER });
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{},{},{},{:.5},{:.5},{:.5}", r.person, r.frame, r.joint, r.xyz[0], r.xyz[1], r.xyz[2]);
        match (with_support, r.support) {
            (true, Some((v, c))) => {
                let _ = write!(s, ",{v},{c:.3}");
            }
            (true, None) => s.push_str(",,"),
            _ => {}
        }
        s.push('\n');
    }
    s
}

/// Reads `skeletons3d.csv`: six columns (ground truth, older outputs) or eight (with support).
pub fn read_skeletons(path: &Path) -> Result<Vec<SkeletonRow>> {
    let text = read_text(path)?;
    let header = if text.starts_with(SKELETONS_SUPPORT_HEADER) { SKELETONS_SUPPORT_HEADER } else { SKELETONS_HEADER };
    let columns = header.split(',').count();
    let mut rows = Vec::new();
    for (i, line) in data_lines(&text, header) {
        let err = |m: String| FormatError::at(path, format!("line {}", i + 1), m);
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != columns {
            return Err(err(format!("{} fields, expected {columns} ({header})", f.len())));
        }
        let int = |s: &str| s.parse::<i64>().map_err(|_| err(format!("`{s}` is not an integer")));
        let flt = |s: &str| match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(err(format!("`{s}` is not a finite number"))),
        };
        let support = match (f.get(6), f.get(7)) {
            (Some(v), Some(c)) if !v.is_empty() || !c.is_empty() => {
                let views = v.parse::<u32>().map_err(|_| err(format!("views `{v}` is not a count")))?;
                let c = flt(c)?;
                if !(0.0..=1.0).contains(&c) {
                    return Err(err(format!("confidence {c} is outside [0, 1]")));
                }
                Some((views, c))
            }
            _ => None,
        };
        rows.push(SkeletonRow {
            person: int(f[0])?,
            frame: int(f[1])?,
            joint: f[2].to_string(),
            xyz: [flt(f[3])?, flt(f[4])?, flt(f[5])?],
            support,
        });
    }
    Ok(rows)
}

/// `{"offsets": {cam: frames}}` (extra keys allowed: `sync.json` has more). `None` = unknown.
pub fn read_offsets(path: &Path) -> Result<BTreeMap<String, Option<f64>>> {
    let text = read_text(path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| FormatError::at(path, format!("line {}", e.line()), e.to_string()))?;
    let obj = v
        .get("offsets")
        .and_then(|o| o.as_object())
        .ok_or_else(|| FormatError::new(path, "no `offsets` object (expected {\"offsets\": {camera: frames}})"))?;
    obj.iter()
        .map(|(k, v)| match v {
            serde_json::Value::Null => Ok((k.clone(), None)),
            v => v
                .as_f64()
                .map(|f| (k.clone(), Some(f)))
                .ok_or_else(|| FormatError::at(path, format!("offsets.{k}"), "not a number or null")),
        })
        .collect()
}

/// A tracklet: its camera and its (frame, detection) list in frame order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracklet {
    pub camera: usize,
    pub id: usize,
    pub members: Vec<(usize, usize)>,
}

pub const TRACKLETS_HEADER: &str = "camera,tracklet,frame,detection";

pub fn tracklets_csv(cameras: &[String], tracklets: &[Tracklet]) -> String {
    let mut s = String::from(TRACKLETS_HEADER);
    s.push('\n');
    for t in tracklets {
        for (f, d) in &t.members {
            let _ = writeln!(s, "{},{},{},{}", cameras[t.camera], t.id, f, d);
        }
    }
    s
}

pub fn read_tracklets(path: &Path, cameras: &[String]) -> Result<Vec<Tracklet>> {
    let text = read_text(path)?;
    let mut map: BTreeMap<(usize, usize), Vec<(usize, usize)>> = BTreeMap::new();
    for (i, line) in data_lines(&text, TRACKLETS_HEADER) {
        let err = |m: String| FormatError::at(path, format!("line {}", i + 1), m);
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != 4 {
            return Err(err(format!("{} fields, expected 4 ({TRACKLETS_HEADER})", f.len())));
        }
        let camera = cameras.iter().position(|c| c == f[0]).ok_or_else(|| err(format!("unknown camera `{}`", f[0])))?;
        let n = |s: &str| s.parse::<usize>().map_err(|_| err(format!("`{s}` is not a count")));
        map.entry((camera, n(f[1])?)).or_default().push((n(f[2])?, n(f[3])?));
    }
    Ok(map
        .into_iter()
        .map(|((camera, id), mut members)| {
            members.sort();
            Tracklet { camera, id, members }
        })
        .collect())
}
