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
    /// Weight α of the multitask softmax term E_SM when a labelled corpus is given (paper §3.3: 0.5).
    pub alpha: f64,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams { hidden: 128, margin: 2.0, learning_rate: 1e-2, batch: 256, epochs: 6, seed: 7, alpha: 0.5 }
    }
}

pub struct Head {
    w: Var,
    b: Var,
    a: Var,
    bb: Var,
    dims: usize,
    /// The identity classifier of the labelled corpus (E_SM), when there is one: logits = u·C + c.
    classifier: Option<(Var, Var)>,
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
        Ok(Head { w, b, a, bb, dims, classifier: None })
    }

    /// Adds the softmax classifier over the labelled corpus's `classes` people (zero-initialised:
    /// it starts uniform and learns from E_SM's gradient).
    pub fn with_classifier(mut self, classes: usize) -> Result<Head, String> {
        let dev = Device::Cpu;
        let c = Var::from_tensor(&Tensor::zeros((self.dims, classes), DType::F32, &dev).map_err(ce)?).map_err(ce)?;
        let bias = Var::from_tensor(&Tensor::zeros((1, classes), DType::F32, &dev).map_err(ce)?).map_err(ce)?;
        self.classifier = Some((c, bias));
        Ok(self)
    }

    fn vars(&self) -> Vec<Var> {
        let mut v = vec![self.w.clone(), self.b.clone(), self.a.clone(), self.bb.clone()];
        if let Some((c, b)) = &self.classifier {
            v.extend([c.clone(), b.clone()]);
        }
        v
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

    /// The labelled corpus's class of each feature row (argmax of the E_SM classifier); `None`
    /// without a classifier.
    pub fn classify(&self, features: &[f32], rows: usize) -> Result<Option<Vec<u32>>, String> {
        let Some((c, b)) = &self.classifier else { return Ok(None) };
        let x = Tensor::from_slice(features, (rows, self.dims), &Device::Cpu).map_err(ce)?;
        let logits =
            self.forward(&x).and_then(|u| u.matmul(c.as_tensor())?.broadcast_add(b.as_tensor())).map_err(ce)?;
        Ok(Some(logits.argmax(1).map_err(ce)?.to_vec1::<u32>().map_err(ce)?))
    }

    /// Trains on triplets of feature rows — and, with a labelled corpus (and the classifier), on
    /// α·E_SM too, each batch split evenly between triplets and labelled images as the paper does;
    /// returns the mean loss of each epoch.
    pub fn train(
        &self,
        features: &[f32],
        triplets: &[Triplet],
        labelled: Option<&super::labelled::LabelledFeatures>,
        p: &TrainParams,
        rng: &mut Rng,
        job: &Job,
    ) -> Result<Result<Vec<f32>, String>, Cancelled> {
        let labelled = labelled.filter(|_| self.classifier.is_some());
        let mut images: Vec<usize> = (0..labelled.map_or(0, |l| l.labels.len())).collect();
        let mut next_image = images.len(); // reshuffled when used up
        let batch = if labelled.is_some() { (p.batch / 2).max(1) } else { p.batch.max(1) };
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
            for chunk in order.chunks(batch) {
                job.check()?;
                let mut picked = Vec::new();
                if labelled.is_some() {
                    while picked.len() < chunk.len().min(images.len()) {
                        if next_image == images.len() {
                            for i in (1..images.len()).rev() {
                                images.swap(i, rng.below(i + 1));
                            }
                            next_image = 0;
                        }
                        picked.push(images[next_image]);
                        next_image += 1;
                    }
                }
                let corpus = labelled.map(|l| (l, picked.as_slice()));
                match self.step(features, triplets, chunk, corpus, p, &mut opt) {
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
        corpus: Option<(&super::labelled::LabelledFeatures, &[usize])>,
        p: &TrainParams,
        opt: &mut AdamW,
    ) -> candle_core::Result<f32> {
        let margin = p.margin;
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
        let mut loss = (l_s + l_t)?.mean_all()?;
        if let (Some((l, picked)), Some((c, bias))) = (corpus, &self.classifier) {
            // E_SM: softmax cross-entropy of the labelled images' identities on the adapted descriptor
            let mut x = Vec::with_capacity(picked.len() * self.dims);
            for &i in picked {
                x.extend_from_slice(&l.data[i * self.dims..(i + 1) * self.dims]);
            }
            let x = Tensor::from_vec(x, (picked.len(), self.dims), &Device::Cpu)?;
            let target = Tensor::from_vec(
                picked.iter().map(|&i| l.labels[i]).collect::<Vec<u32>>(),
                picked.len(),
                &Device::Cpu,
            )?;
            let logits = self.forward(&x)?.matmul(c.as_tensor())?.broadcast_add(bias.as_tensor())?;
            let e_sm = candle_nn::loss::cross_entropy(&logits, &target)?;
            loss = (loss + e_sm.affine(p.alpha, 0.0)?)?;
        }
        opt.backward_step(&loss)?;
        loss.to_scalar::<f32>()
    }

    /// Writes the head as safetensors (W, b, A, B), atomically.
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let mut m: HashMap<String, Tensor> = HashMap::new();
        for (k, v) in [("W", &self.w), ("b", &self.b), ("A", &self.a), ("B", &self.bb)] {
            m.insert(k.to_string(), v.as_tensor().clone());
        }
        if let Some((c, b)) = &self.classifier {
            m.insert("classifier_W".into(), c.as_tensor().clone());
            m.insert("classifier_b".into(), b.as_tensor().clone());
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

    /// Share of rows whose most similar other row (dot product) has the same label.
    fn nn_accuracy<L: PartialEq>(d: &[f32], dims: usize, labels: &[L]) -> f64 {
        let n = labels.len();
        let dot = |a: usize, b: usize| (0..dims).map(|k| d[a * dims + k] * d[b * dims + k]).sum::<f32>();
        let right = (0..n)
            .filter(|&q| {
                let best = (0..n).filter(|&g| g != q).max_by(|&x, &y| dot(q, x).total_cmp(&dot(q, y))).unwrap();
                labels[best] == labels[q]
            })
            .count();
        right as f64 / n as f64
    }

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
        let nn = |d: &[f32]| nn_accuracy(d, dims, &person);
        let head = Head::new(dims, 16, 1).unwrap();
        let before = nn(&head.apply(&feats, 200).unwrap());
        let p = TrainParams { epochs: 20, batch: 64, learning_rate: 1e-2, ..Default::default() };
        let losses = head.train(&feats, &triplets, None, &p, &mut Rng::new(5), &Job::default()).unwrap().unwrap();
        let after = nn(&head.apply(&feats, 200).unwrap());
        assert!(losses.last() < losses.first(), "{losses:?}");
        assert!(after > before + 0.2 && after > 0.9, "1-NN {before} → {after}");
    }

    /// E_SM: a labelled corpus of 4 other people whose identity hides under noise, beside the scene's
    /// triplets; the classifier learns their identities and the adapted descriptor groups them.
    #[test]
    fn the_softmax_term_learns_the_labelled_identities() {
        let dims = 8;
        let mut rng = Rng::new(11);
        let (mut corpus, mut labels) = (Vec::new(), Vec::new());
        for i in 0..160 {
            let class = (i % 4) as u32;
            let mut v: Vec<f32> = (0..dims).map(|_| rng.unit() as f32 * 1.2).collect();
            v[2 + class as usize] += 1.0; // a per-identity direction under the noise
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            corpus.extend(v.iter().map(|x| x / n));
            labels.push(class);
        }
        let labelled =
            crate::adapt::labelled::LabelledFeatures { data: corpus.clone(), labels: labels.clone(), classes: 4 };
        // the scene's own triplets: two people apart along dimension 1
        let (mut scene, mut triplets) = (Vec::new(), Vec::new());
        for i in 0..100 {
            let mut v: Vec<f32> = (0..dims).map(|_| rng.unit() as f32).collect();
            v[1] = if i % 2 == 0 { 1.0 } else { -1.0 };
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            scene.extend(v.iter().map(|x| x / n));
        }
        for a in 0..100 {
            triplets.push([a, (a + 2) % 100, (a + 1) % 100]);
        }
        let nn = |d: &[f32]| nn_accuracy(d, dims, &labels);
        let p = TrainParams { epochs: 80, batch: 64, hidden: 16, ..Default::default() };
        let head = Head::new(dims, 16, 1).unwrap().with_classifier(4).unwrap();
        let before = nn(&head.apply(&corpus, 160).unwrap());
        head.train(&scene, &triplets, Some(&labelled), &p, &mut Rng::new(5), &Job::default()).unwrap().unwrap();
        let predicted = head.classify(&corpus, 160).unwrap().unwrap();
        let accuracy = predicted.iter().zip(&labels).filter(|(a, b)| a == b).count() as f64 / 160.0;
        let after = nn(&head.apply(&corpus, 160).unwrap());
        assert!(accuracy > 0.9, "classifier accuracy {accuracy}");
        assert!(after > before + 0.05 && after > 0.95, "corpus 1-NN {before} → {after}");
        // without the corpus, nothing pulls the labelled identities together
        let plain = Head::new(dims, 16, 1).unwrap();
        plain.train(&scene, &triplets, None, &p, &mut Rng::new(5), &Job::default()).unwrap().unwrap();
        assert!(plain.classify(&corpus, 160).unwrap().is_none());
        assert!(nn(&plain.apply(&corpus, 160).unwrap()) < after, "E_SM is what grouped them");
    }
}
