//! Decoders from the output tensors of one-stage multi-person pose models to people in input pixels.
//!
//! - MoveNet MultiPose: one output [1, P, 3K+5]: per person K × (y, x, score) normalised to the
//!   input, then ymin, xmin, ymax, xmax (normalised), person score. No NMS needed.
//! - YOLO-pose (Ultralytics export): one output [1, 5+3K, N] (or transposed [1, N, 5+3K]): per
//!   anchor cx, cy, w, h, person score, then K × (x, y, visibility) in input pixels; sigmoids are
//!   applied inside the exported graph. Needs NMS.
//! - RTMO (MMPose end-to-end export, as rtmlib runs it): `dets` [1, N, 5] = x1, y1, x2, y2, score
//!   and `keypoints` [1, N, K, 3] = x, y, score in input pixels; NMS is inside the graph.

use crate::onnx::Output;

/// One person found in a model input: box and keypoints in input pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// x0, y0, x1, y1.
    pub bbox: [f32; 4],
    pub score: f32,
    /// (x, y, score) per joint.
    pub keypoints: Vec<[f32; 3]>,
}

/// MoveNet MultiPose: `out` [1, P, 3K+5]; `input` (w, h) of the model input.
pub fn movenet(out: &Output, input: (u32, u32), min_score: f32) -> Vec<Person> {
    let (p, stride) = (out.shape[1], out.shape[2]);
    let k = (stride - 5) / 3;
    let (w, h) = (input.0 as f32, input.1 as f32);
    (0..p)
        .filter_map(|i| {
            let r = &out.data[i * stride..(i + 1) * stride];
            let score = r[3 * k + 4];
            (score >= min_score).then(|| Person {
                bbox: [r[3 * k + 1] * w, r[3 * k] * h, r[3 * k + 3] * w, r[3 * k + 2] * h],
                score,
                keypoints: (0..k).map(|j| [r[3 * j + 1] * w, r[3 * j] * h, r[3 * j + 2]]).collect(),
            })
        })
        .collect()
}

/// YOLO-pose: `out` [1, 5+3K, N] or [1, N, 5+3K] (`k` joints tells which), then NMS.
pub fn yolo_pose(out: &Output, k: usize, min_score: f32, iou: f32) -> Vec<Person> {
    let c = 5 + 3 * k;
    let (a, b) = (out.shape[1], out.shape[2]);
    // channels-first unless only the last dimension can be the channels
    let channels_first = a == c;
    let n = if channels_first { b } else { a };
    let at = |ch: usize, i: usize| if channels_first { out.data[ch * n + i] } else { out.data[i * c + ch] };
    let mut people: Vec<Person> = (0..n)
        .filter(|&i| at(4, i) >= min_score)
        .map(|i| {
            let (cx, cy, w, h) = (at(0, i), at(1, i), at(2, i), at(3, i));
            Person {
                bbox: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
                score: at(4, i),
                keypoints: (0..k).map(|j| [at(5 + 3 * j, i), at(6 + 3 * j, i), at(7 + 3 * j, i)]).collect(),
            }
        })
        .collect();
    people.sort_by(|p, q| q.score.total_cmp(&p.score));
    nms(people, iou)
}

/// RTMO: `dets` [1, N, 5] and `keypoints` [1, N, K, 3].
pub fn rtmo(dets: &Output, keypoints: &Output, min_score: f32) -> Vec<Person> {
    let n = dets.shape[1];
    let k = keypoints.shape[2];
    (0..n)
        .filter_map(|i| {
            let d = &dets.data[i * 5..i * 5 + 5];
            let kp = &keypoints.data[i * k * 3..(i + 1) * k * 3];
            (d[4] >= min_score).then(|| Person {
                bbox: [d[0], d[1], d[2], d[3]],
                score: d[4],
                keypoints: kp.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            })
        })
        .collect()
}

/// Intersection over union of two boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Greedy non-maximum suppression; `people` sorted by falling score.
pub fn nms(people: Vec<Person>, threshold: f32) -> Vec<Person> {
    let mut kept: Vec<Person> = Vec::new();
    for p in people {
        if kept.iter().all(|q| iou(&p.bbox, &q.bbox) < threshold) {
            kept.push(p);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    fn output(shape: Vec<usize>, data: Vec<f32>) -> Output {
        assert_eq!(shape.iter().product::<usize>(), data.len());
        Output { shape, data }
    }

    #[test]
    fn movenet_rows_become_people_in_input_pixels() {
        // two rows: one above the score threshold, one below
        let mut data = vec![0.0f32; 2 * 56];
        for j in 0..17 {
            data[3 * j] = 0.5; // y
            data[3 * j + 1] = 0.25; // x
            data[3 * j + 2] = 0.9;
        }
        data[51..56].copy_from_slice(&[0.1, 0.2, 0.9, 0.3, 0.8]);
        data[56 + 55] = 0.05;
        let people = movenet(&output(vec![1, 2, 56], data), (256, 448), 0.2);
        assert_eq!(people.len(), 1);
        assert_eq!(people[0].keypoints[3], [64.0, 224.0, 0.9]);
        assert_eq!(people[0].bbox, [0.2 * 256.0, 0.1 * 448.0, 0.3 * 256.0, 0.9 * 448.0]);
    }

    /// An Ultralytics-layout output with two overlapping anchors on one person and one on another.
    fn yolo_output(channels_first: bool) -> Output {
        let k = 17;
        let c = 5 + 3 * k;
        let anchors =
            [[100.0, 100.0, 50.0, 100.0, 0.9], [102.0, 101.0, 50.0, 98.0, 0.8], [300.0, 200.0, 40.0, 80.0, 0.7]];
        let n = 5; // two anchors below threshold
        let mut rows = vec![vec![0.0f32; c]; n];
        for (i, a) in anchors.iter().enumerate() {
            rows[i][..5].copy_from_slice(a);
            for j in 0..k {
                rows[i][5 + 3 * j] = a[0] + j as f32;
                rows[i][6 + 3 * j] = a[1];
                rows[i][7 + 3 * j] = 0.5;
            }
        }
        rows[3][4] = 0.1;
        let data: Vec<f32> = if channels_first {
            (0..c).flat_map(|ch| rows.iter().map(move |r| r[ch])).collect()
        } else {
            rows.concat()
        };
        output(if channels_first { vec![1, c, n] } else { vec![1, n, c] }, data)
    }

    #[test]
    fn yolo_pose_thresholds_and_suppresses_either_layout() {
        for cf in [true, false] {
            let people = yolo_pose(&yolo_output(cf), 17, 0.25, 0.65);
            assert_eq!(people.len(), 2, "the duplicate anchor is suppressed");
            assert_eq!(people[0].bbox, [75.0, 50.0, 125.0, 150.0]);
            assert_eq!(people[0].keypoints[2], [102.0, 100.0, 0.5]);
            assert_eq!(people[1].score, 0.7);
        }
    }

    #[test]
    fn rtmo_pairs_boxes_with_keypoints() {
        let dets = output(vec![1, 2, 5], vec![10.0, 20.0, 30.0, 60.0, 0.9, 0.0, 0.0, 5.0, 5.0, 0.1]);
        let kp: Vec<f32> = (0..2 * 17).flat_map(|i| [i as f32, 2.0 * i as f32, 0.7]).collect();
        let people = rtmo(&dets, &output(vec![1, 2, 17, 3], kp), 0.3);
        assert_eq!(people.len(), 1);
        assert_eq!(people[0].bbox, [10.0, 20.0, 30.0, 60.0]);
        assert_eq!(people[0].keypoints[16], [16.0, 32.0, 0.7]);
    }

    #[test]
    fn iou_of_boxes() {
        assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]), 2.0 / 6.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
    }
}
