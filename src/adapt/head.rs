//! The trainable head on the frozen backbone's features, trained with the paper's L_S + L_T
//! (§3.2, margin m = 2) on unit-norm descriptors. candle (candle-core/candle-nn) does the autodiff
//! and Adam: pure Rust, CPU-only, small to build beside this stack, and its tensors save as
//! safetensors that Python reads.
//!
//! u = normalise(x·W + b + relu(x·A)·B): W starts as the identity and B as zero, so the adapted
//! descriptor starts equal to the pretrained one and training only moves it where triplets say.

use super::mining::{Rng, Triplet};
use crate::job::{Cancelled, Job};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct TrainParams {
    pub hidden: usize,
    /// The paper's margin between squared distances of unit descriptors.
    pub margin: f64,
    pub learning_rate: f64,
    pub batch: usize,
    pub epochs: usize,
    pub seed: u64,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams { hidden: 128, margin: 2.0, learning_rate: 1e-2, batch: 256, epochs: 6, seed: 7 }
    }
}

pub struct Head {
    w: Var,
    b: Var,
    a: Var,
    bb: Var,
    dims: usize,
}

fn ce(e: candle_core::Error) -> String {
    format!("training: {e}")
}

impl Head {
    /// The identity-initialised head for `dims`-dimensional features (seeded).
    pub fn new(dims: usize, hidden: usize, seed: u64) -> Result<Head, String> {
        let dev = Device::Cpu;
        let mut rng = Rng::new(seed);
        // He-style init of the hidden branch from the seeded generator (Box–Muller)
        let scale = (2.0 / dims as f64).sqrt();
        let normal: Vec<f32> = (0..dims * hidden)
            .map(|_| {
                let (u, v) = (rng.unit().max(1e-12), rng.unit());
                ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos() * scale) as f32
            })
            .collect();
        let w = Var::from_tensor(&Tensor::eye(dims, DType::F32, &dev).map_err(ce)?).map_err(ce)?;
        let b = Var::from_tensor(&Tensor::zeros((1, dims), DType::F32, &dev).map_err(ce)?).map_err(ce)?;
        let a = Var::from_tensor(&Tensor::from_vec(normal, (dims, hidden), &dev).map_err(ce)?).map_err(ce)?;
        let bb = Var::from_tensor(&Tensor::zeros((hidden, dims), DType::F32, &dev).map_err(ce)?).map_err(ce)?;
        Ok(Head { w, b, a, bb, dims })
    }

    fn vars(&self) -> Vec<Var> {
        vec![self.w.clone(), self.b.clone(), self.a.clone(), self.bb.clone()]
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let lin = x.matmul(self.w.as_tensor())?.broadcast_add(self.b.as_tensor())?;
        let res = x.matmul(self.a.as_tensor())?.relu()?.matmul(self.bb.as_tensor())?;
        let y = (lin + res)?;
        let norm = y.sqr()?.sum_keepdim(1)?.sqrt()?.clamp(1e-6f32, f32::MAX)?;
        y.broadcast_div(&norm)
    }

    /// Adapted descriptors of `rows` × dims features (row-major).
    pub fn apply(&self, features: &[f32], rows: usize) -> Result<Vec<f32>, String> {
        let mut out = Vec::with_capacity(features.len());
        for start in (0..rows).step_by(4096) {
            let n = (rows - start).min(4096);
            let x =
                Tensor::from_slice(&features[start * self.dims..(start + n) * self.dims], (n, self.dims), &Device::Cpu)
                    .map_err(ce)?;
            let y = self.forward(&x).map_err(ce)?;
            out.extend(y.flatten_all().map_err(ce)?.to_vec1::<f32>().map_err(ce)?);
        }
        Ok(out)
    }

    /// Trains on triplets of feature rows; returns the mean loss of each epoch.
    pub fn train(
        &self,
        features: &[f32],
        triplets: &[Triplet],
        p: &TrainParams,
        rng: &mut Rng,
        job: &Job,
    ) -> Result<Result<Vec<f32>, String>, Cancelled> {
        let mut opt =
            match AdamW::new(self.vars(), ParamsAdamW { lr: p.learning_rate, weight_decay: 0.0, ..Default::default() })
            {
                Ok(o) => o,
                Err(e) => return Ok(Err(ce(e))),
            };
        let mut order: Vec<usize> = (0..triplets.len()).collect();
        let mut losses = Vec::new();
        for epoch in 0..p.epochs {
            // Fisher–Yates with the seeded generator: deterministic for a seed
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i + 1));
            }
            let (mut sum, mut batches) = (0.0f32, 0usize);
            for chunk in order.chunks(p.batch.max(1)) {
                job.check()?;
                match self.step(features, triplets, chunk, p.margin, &mut opt) {
                    Ok(l) => sum += l,
                    Err(e) => return Ok(Err(ce(e))),
                }
                batches += 1;
            }
            let mean = sum / batches.max(1) as f32;
            losses.push(mean);
            job.progress((epoch + 1) as f64 / p.epochs as f64, &format!("epoch {} loss {mean:.3}", epoch + 1));
        }
        Ok(Ok(losses))
    }

    fn step(
        &self,
        features: &[f32],
        triplets: &[Triplet],
        chunk: &[usize],
        margin: f64,
        opt: &mut AdamW,
    ) -> candle_core::Result<f32> {
        let n = chunk.len();
        let gather = |k: usize| -> candle_core::Result<Tensor> {
            let mut v = Vec::with_capacity(n * self.dims);
            for &i in chunk {
                let r = triplets[i][k];
                v.extend_from_slice(&features[r * self.dims..(r + 1) * self.dims]);
            }
            Tensor::from_vec(v, (n, self.dims), &Device::Cpu)
        };
        let (a, pos, neg) = (self.forward(&gather(0)?)?, self.forward(&gather(1)?)?, self.forward(&gather(2)?)?);
        let d2 = |x: &Tensor, y: &Tensor| (x - y)?.sqr()?.sum_keepdim(1);
        let (dp, dn, dpn) = (d2(&a, &pos)?, d2(&a, &neg)?, d2(&pos, &neg)?);
        // L_S: pull positives together, push negatives beyond the margin (the paper prints
        // max(0, d − m), which would pull negatives in: the contrastive loss it cites is max(0, m − d))
        let l_s = (&dp + dn.affine(-1.0, margin)?.relu()? + dpn.affine(-1.0, margin)?.relu()?)?;
        // L_T: the positive closer than the negative by the margin
        let l_t = (&dp - &dn)?.affine(1.0, margin)?.relu()?;
        let loss = (l_s + l_t)?.mean_all()?;
        opt.backward_step(&loss)?;
        loss.to_scalar::<f32>()
    }

    /// Writes the head as safetensors (W, b, A, B), atomically.
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let mut m: HashMap<String, Tensor> = HashMap::new();
        for (k, v) in [("W", &self.w), ("b", &self.b), ("A", &self.a), ("B", &self.bb)] {
            m.insert(k.to_string(), v.as_tensor().clone());
        }
        let tmp = path.with_extension("safetensors.tmp");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        candle_core::safetensors::save(&m, &tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two "people" whose pretrained features are mixed up along one nuisance direction: training
    /// on their triplets separates them.
    #[test]
    fn training_separates_people_the_triplets_describe() {
        let dims = 8;
        let mut rng = Rng::new(3);
        let mut feats = Vec::new();
        let mut person = Vec::new();
        for i in 0..200 {
            let p = i % 2;
            let nuisance = rng.unit() as f32 * 4.0 - 2.0;
            let mut v = vec![0.0f32; dims];
            v[0] = nuisance; // large, shared by both people
            v[1] = if p == 0 { 0.15 } else { -0.15 }; // small identity signal
            for x in v.iter_mut().skip(2) {
                *x = rng.unit() as f32 * 1.5; // noise that swamps it
            }
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            feats.extend(v.iter().map(|x| x / n));
            person.push(p);
        }
        let rows: Vec<usize> = (0..200).collect();
        let mut triplets = Vec::new();
        for _ in 0..2000 {
            let a = rows[rng.below(200)];
            let same: Vec<usize> = rows.iter().copied().filter(|&r| person[r] == person[a] && r != a).collect();
            let other: Vec<usize> = rows.iter().copied().filter(|&r| person[r] != person[a]).collect();
            triplets.push([a, same[rng.below(same.len())], other[rng.below(other.len())]]);
        }
        let nn = |d: &[f32]| {
            let mut right = 0;
            for q in 0..200 {
                let best = (0..200)
                    .filter(|&g| g != q)
                    .max_by(|&x, &y| {
                        let s = |g: usize| (0..dims).map(|k| d[q * dims + k] * d[g * dims + k]).sum::<f32>();
                        s(x).total_cmp(&s(y))
                    })
                    .unwrap();
                right += (person[best] == person[q]) as usize;
            }
            right as f64 / 200.0
        };
        let head = Head::new(dims, 16, 1).unwrap();
        let before = nn(&head.apply(&feats, 200).unwrap());
        let p = TrainParams { epochs: 20, batch: 64, learning_rate: 1e-2, ..Default::default() };
        let losses = head.train(&feats, &triplets, &p, &mut Rng::new(5), &Job::default()).unwrap().unwrap();
        let after = nn(&head.apply(&feats, 200).unwrap());
        assert!(losses.last() < losses.first(), "{losses:?}");
        assert!(after > before + 0.2 && after > 0.9, "1-NN {before} → {after}");
    }
}
