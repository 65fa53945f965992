//! A labelled person corpus for the multitask term α·E_SM (paper §3.3): images of other people with
//! identity labels — `<person_id>/<image>` folders, or Market-1501's flat `<pid>_c<cam>s<seq>_…jpg`
//! names (pid −1 "junk" and 0000 "distractor" skipped, as its protocol says) — and their features
//! through the same backbone as the scene's descriptors.

use crate::descriptor::{builtin, reid};
use crate::job::{Cancelled, Job};
use crate::scene::{Detection, Keypoint, Layout};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub struct Corpus {
    pub dir: PathBuf,
    pub images: Vec<PathBuf>,
    /// Class of each image (index into `classes`).
    pub labels: Vec<u32>,
    pub classes: Vec<String>,
}

/// The corpus's features: one row per image that could be described.
pub struct LabelledFeatures {
    pub data: Vec<f32>,
    pub labels: Vec<u32>,
    pub classes: usize,
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("jpg" | "jpeg" | "png" | "bmp")
    )
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut v: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    v.sort();
    Ok(v)
}

/// Reads the corpus's file list (not the pixels). Errors name the folder and say what was expected.
pub fn read_corpus(dir: &Path) -> Result<Corpus, String> {
    let mut by_class: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for entry in sorted_entries(dir)? {
        if entry.is_dir() {
            let name = entry.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let images: Vec<PathBuf> = sorted_entries(&entry)?.into_iter().filter(|p| is_image(p)).collect();
            if !images.is_empty() {
                by_class.entry(name).or_default().extend(images);
            }
        } else if is_image(&entry) {
            // Market-1501: 0002_c1s1_000451_03.jpg → person 0002; -1_… junk, 0000_… distractors
            let stem = entry.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let pid = stem.split('_').next().unwrap_or("");
            if pid.parse::<i64>().is_ok_and(|p| p > 0) {
                by_class.entry(pid.to_string()).or_default().push(entry);
            }
        }
    }
    by_class.retain(|_, v| !v.is_empty());
    if by_class.len() < 2 {
        return Err(format!(
            "{}: a labelled corpus needs images of at least two people, as <person_id>/<image> folders or \
             Market-1501 names <pid>_c<cam>s<seq>_<frame>_<box>.jpg; found {} labelled people",
            dir.display(),
            by_class.len()
        ));
    }
    let (mut images, mut labels, mut classes) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (name, list)) in by_class.into_iter().enumerate() {
        labels.extend(std::iter::repeat_n(k as u32, list.len()));
        images.extend(list);
        classes.push(name);
    }
    Ok(Corpus { dir: dir.to_path_buf(), images, labels, classes })
}

impl Corpus {
    /// A content fingerprint (names, labels, sizes, modification times) for the adapt stage's cache key.
    pub fn fingerprint(&self) -> String {
        let mut parts: Vec<String> = Vec::with_capacity(self.images.len());
        for (p, l) in self.images.iter().zip(&self.labels) {
            let meta = std::fs::metadata(p).ok();
            let mtime = meta
                .as_ref()
                .and_then(|m| m.modified().ok())
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok());
            parts.push(format!(
                "{}:{l}:{}:{}",
                p.strip_prefix(&self.dir).unwrap_or(p).display(),
                meta.map_or(0, |m| m.len()),
                mtime.map_or(0, |t| t.as_nanos())
            ));
        }
        crate::store::hash_parts(parts.iter().map(|s| s.as_bytes()))
    }
}

/// Where an upright person's joints sit in a ReID crop (fractions of the crop: the crops of
/// `reid::crop_box` leave 15 % of the body's width each side, 12 % of its height above, 8 % below).
/// The built-in descriptor pools over body parts, and a corpus image has no keypoints.
const UPRIGHT: [(&str, f32, f32); 18] = [
    ("Nose", 0.5, 0.12),
    ("Neck", 0.5, 0.21),
    ("RShoulder", 0.33, 0.23),
    ("RElbow", 0.27, 0.38),
    ("RWrist", 0.24, 0.5),
    ("LShoulder", 0.67, 0.23),
    ("LElbow", 0.73, 0.38),
    ("LWrist", 0.76, 0.5),
    ("RHip", 0.41, 0.52),
    ("RKnee", 0.41, 0.72),
    ("RAnkle", 0.41, 0.91),
    ("LHip", 0.59, 0.52),
    ("LKnee", 0.59, 0.72),
    ("LAnkle", 0.59, 0.91),
    ("REye", 0.47, 0.11),
    ("LEye", 0.53, 0.11),
    ("REar", 0.44, 0.12),
    ("LEar", 0.56, 0.12),
];

/// The built-in descriptor of a person crop, through the upright template.
pub fn describe_crop(layout: Layout, rgb: &[u8], w: usize, h: usize) -> Option<Vec<f32>> {
    let mut keypoints = vec![Keypoint { x: 0.0, y: 0.0, c: 0.0 }; layout.joint_count()];
    for (name, u, v) in UPRIGHT {
        // (layouts without a joint skip it: COCO-17 has no Neck, the descriptor uses mid-shoulders)
        if let Some(i) = layout.joint_index(name) {
            keypoints[i] = Keypoint { x: u * w as f32, y: v * h as f32, c: 1.0 };
        }
    }
    builtin::describe(layout, &Detection { frame: 0, index: 0, keypoints }, rgb, w, h)
}

/// Features of every corpus image through the scene's backbone (the ONNX model of `card`, else the
/// built-in descriptor). An unreadable image is an error naming it.
pub fn corpus_features(
    corpus: &Corpus,
    layout: Layout,
    card: Option<&reid::ReidCard>,
    job: &Job,
) -> Result<Result<LabelledFeatures, String>, Cancelled> {
    let mut model = match card.map(|c| reid::ReidModel::open(c, rayon::current_num_threads())) {
        Some(Ok(m)) => Some(m),
        Some(Err(e)) => return Ok(Err(e.to_string())),
        None => None,
    };
    let (mut data, mut labels) = (Vec::new(), Vec::new());
    let n = corpus.images.len();
    for (start, chunk) in corpus.images.chunks(64).enumerate().map(|(i, c)| (i * 64, c)) {
        job.check()?;
        let frames: Vec<_> = match chunk.iter().map(|p| crate::io::images::read_image(p, 0)).collect() {
            Ok(f) => f,
            Err(e) => return Ok(Err(e.to_string())),
        };
        let feats: Vec<Option<Vec<f32>>> = match model.as_mut() {
            Some(m) => {
                let crops: Vec<Vec<u8>> = frames
                    .iter()
                    .map(|f| {
                        let b = [0.0, 0.0, f.width as f32, f.height as f32];
                        reid::crop_resize(&f.data, (f.width, f.height), b, m.input)
                    })
                    .collect();
                match m.features(&crops) {
                    Ok(v) => v.into_iter().map(Some).collect(),
                    Err(e) => return Ok(Err(e.to_string())),
                }
            }
            None => {
                frames.iter().map(|f| describe_crop(layout, &f.data, f.width as usize, f.height as usize)).collect()
            }
        };
        for (k, f) in feats.into_iter().enumerate() {
            if let Some(f) = f {
                data.extend(f);
                labels.push(corpus.labels[start + k]);
            }
        }
        job.progress(
            (start + chunk.len()) as f64 / n as f64,
            &format!("{} / {n} labelled images", start + chunk.len()),
        );
    }
    if labels.is_empty() {
        return Ok(Err(format!("{}: no corpus image could be described", corpus.dir.display())));
    }
    Ok(Ok(LabelledFeatures { data, labels, classes: corpus.classes.len() }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(path: &Path, rgb: [u8; 3]) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        image::RgbImage::from_pixel(32, 64, image::Rgb(rgb)).save(path).unwrap();
    }

    #[test]
    fn reads_folders_and_market_names() {
        let d = tempfile::tempdir().unwrap();
        png(&d.path().join("7/a.png"), [200, 0, 0]);
        png(&d.path().join("7/b.png"), [200, 0, 0]);
        png(&d.path().join("12/a.png"), [0, 0, 200]);
        png(&d.path().join("0002_c1s1_000451_03.png"), [0, 200, 0]);
        png(&d.path().join("-1_c1s1_000001_00.png"), [0, 0, 0]); // junk
        png(&d.path().join("0000_c1s1_000002_00.png"), [0, 0, 0]); // distractor
        let c = read_corpus(d.path()).unwrap();
        assert_eq!(c.classes, vec!["0002", "12", "7"]);
        assert_eq!(c.labels, vec![0, 1, 2, 2]);
        let f = corpus_features(&c, Layout::Coco18, None, &Job::default()).unwrap().unwrap();
        assert_eq!(f.labels.len(), 4);
        assert_eq!(f.data.len(), 4 * builtin::DIMS);
        let row = |i: usize| &f.data[i * builtin::DIMS..(i + 1) * builtin::DIMS];
        let cos = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
        assert!(cos(row(2), row(3)) > 0.999, "same person's images describe alike");
        assert!(cos(row(0), row(2)) < cos(row(2), row(3)) - 0.05, "different colours differ");
    }

    #[test]
    fn one_person_or_an_empty_folder_is_an_error_naming_it() {
        let d = tempfile::tempdir().unwrap();
        let e = read_corpus(d.path()).err().unwrap();
        assert!(e.contains(&d.path().display().to_string()) && e.contains("at least two people"), "{e}");
        png(&d.path().join("3/a.png"), [1, 2, 3]);
        assert!(read_corpus(d.path()).is_err());
        assert!(read_corpus(&d.path().join("missing")).err().unwrap().contains("missing"));
    }
}
