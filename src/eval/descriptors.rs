//! Descriptor quality: cross-view 1-NN accuracy and the CMC curve (rank-k accuracy), with each
//! query's gallery the detections of *other* cameras — the paper's question is whether a person is
//! recognised from another viewpoint.

use crate::io::npy::Matrix;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct DescriptorMetrics {
    pub name: String,
    pub queries: usize,
    /// Rank-1 accuracy (%).
    pub nn_accuracy: f64,
    /// Rank-k accuracy (%) for k = 1..=20.
    pub cmc: Vec<f64>,
}

/// `people[i]` and `cameras[i]` belong to row i of `d`; rows of people < 0 are neither queries nor
/// gallery. At most `max_queries` queries, spread evenly.
pub fn descriptor_metrics(
    name: &str,
    d: &Matrix,
    people: &[i64],
    cameras: &[usize],
    max_queries: usize,
) -> DescriptorMetrics {
    let norm: Vec<f32> = (0..d.rows).map(|i| d.row(i).iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12)).collect();
    let valid: Vec<usize> = (0..d.rows).filter(|&i| people[i] >= 0).collect();
    let step = (valid.len() / max_queries.max(1)).max(1);
    let queries: Vec<usize> = valid.iter().copied().step_by(step).take(max_queries).collect();
    const K: usize = 20;
    let ranks: Vec<Option<usize>> = {
        use rayon::prelude::*;
        queries
            .par_iter()
            .map(|&q| {
                let qv = d.row(q);
                let sim = |g: usize| qv.iter().zip(d.row(g)).map(|(a, b)| a * b).sum::<f32>() / (norm[q] * norm[g]);
                let gallery: Vec<usize> = valid.iter().copied().filter(|&g| cameras[g] != cameras[q]).collect();
                if !gallery.iter().any(|&g| people[g] == people[q]) {
                    return None; // nobody to find in other views
                }
                // rank of the best true match = number of wrong gallery items more similar than it
                let best_true =
                    gallery.iter().filter(|&&g| people[g] == people[q]).map(|&g| sim(g)).fold(f32::MIN, f32::max);
                Some(gallery.iter().filter(|&&g| people[g] != people[q] && sim(g) > best_true).count())
            })
            .collect()
    };
    let answered: Vec<usize> = ranks.into_iter().flatten().collect();
    let n = answered.len().max(1) as f64;
    let cmc: Vec<f64> = (0..K).map(|k| 100.0 * answered.iter().filter(|&&r| r <= k).count() as f64 / n).collect();
    DescriptorMetrics { name: name.to_string(), queries: answered.len(), nn_accuracy: cmc[0], cmc }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_useless_descriptors() {
        // 3 people × 2 cameras × 4 detections; perfect: one-hot per person
        let (mut data, mut people, mut cams) = (Vec::new(), Vec::new(), Vec::new());
        for p in 0..3i64 {
            for c in 0..2 {
                for _ in 0..4 {
                    let mut v = vec![0.0f32; 3];
                    v[p as usize] = 1.0;
                    data.extend(v);
                    people.push(p);
                    cams.push(c);
                }
            }
        }
        let m = Matrix { rows: people.len(), cols: 3, data };
        let r = descriptor_metrics("perfect", &m, &people, &cams, 100);
        assert_eq!(r.nn_accuracy, 100.0);
        // misleading descriptors: in camera 0 person p looks like p+1, in camera 1 like p+2, so
        // across views p's nearest neighbour is always person p−1
        let mut bad = m.clone();
        for (i, p) in people.iter().enumerate() {
            for k in 0..3 {
                bad.data[i * 3 + k] = if k == ((*p as usize + 1) % 3) { 1.0 } else { 0.0 };
            }
            if cams[i] == 1 {
                for k in 0..3 {
                    bad.data[i * 3 + k] = if k == ((*p as usize + 2) % 3) { 1.0 } else { 0.0 };
                }
            }
        }
        let r = descriptor_metrics("bad", &bad, &people, &cams, 100);
        assert_eq!(r.nn_accuracy, 0.0);
        assert!(r.cmc[1] < r.cmc[2] + 1e-9 && r.cmc[19] == 100.0);
    }
}
