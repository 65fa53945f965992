//! k-means (k-means++ seeding, Lloyd iterations) on the detections' descriptors: the paper's
//! baseline when the number of people is known (`troupe run --people N`).

use crate::synth::Rng;

/// Labels in 0..k for the rows of `data` (row-major, `dims` wide); deterministic for a seed.
pub fn kmeans(data: &[f32], dims: usize, k: usize, iterations: usize, seed: u64) -> Vec<usize> {
    let n = data.len() / dims.max(1);
    if n == 0 || k == 0 {
        return vec![0; n];
    }
    let k = k.min(n);
    let row = |i: usize| &data[i * dims..(i + 1) * dims];
    let dist = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
    let mut rng = Rng::new(seed);
    let mut centres: Vec<Vec<f32>> = vec![row(rng.below(n)).to_vec()];
    let mut d2: Vec<f32> = (0..n).map(|i| dist(row(i), &centres[0])).collect();
    while centres.len() < k {
        // the next centre with probability ∝ squared distance to the nearest chosen one
        let total: f64 = d2.iter().map(|v| *v as f64).sum();
        let mut pick = rng.f64() * total;
        let mut next = n - 1;
        for (i, v) in d2.iter().enumerate() {
            pick -= *v as f64;
            if pick <= 0.0 {
                next = i;
                break;
            }
        }
        centres.push(row(next).to_vec());
        let c = centres.last().expect("just pushed").clone();
        for i in 0..n {
            d2[i] = d2[i].min(dist(row(i), &c));
        }
    }
    let mut labels = vec![0usize; n];
    for _ in 0..iterations {
        let mut changed = false;
        for i in 0..n {
            let best =
                (0..k).min_by(|&a, &b| dist(row(i), &centres[a]).total_cmp(&dist(row(i), &centres[b]))).expect("k ≥ 1");
            if best != labels[i] {
                labels[i] = best;
                changed = true;
            }
        }
        let mut sums = vec![vec![0.0f32; dims]; k];
        let mut counts = vec![0usize; k];
        for i in 0..n {
            counts[labels[i]] += 1;
            sums[labels[i]].iter_mut().zip(row(i)).for_each(|(s, v)| *s += v);
        }
        for c in 0..k {
            if counts[c] > 0 {
                centres[c] = sums[c].iter().map(|s| s / counts[c] as f32).collect();
            }
        }
        if !changed {
            break;
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_k_blobs() {
        let mut rng = Rng::new(1);
        let (mut data, mut truth) = (Vec::new(), Vec::new());
        for c in 0..4 {
            for _ in 0..50 {
                data.push(10.0 * c as f32 + rng.normal() as f32);
                data.push(-5.0 * c as f32 + rng.normal() as f32);
                truth.push(c as i64);
            }
        }
        let l: Vec<i64> = kmeans(&data, 2, 4, 50, 3).into_iter().map(|x| x as i64).collect();
        assert!(crate::eval::adjusted_rand_index(&l, &truth) > 0.99);
    }
}
