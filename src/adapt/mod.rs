//! Self-supervised adaptation of the appearance descriptor to the scene (paper §3.2): triplets
//! mined with no labels from tracklets, cross-view tracklet matches and mutual exclusion; a head
//! on the frozen backbone trained on them; mining repeated with the adapted descriptor, hard
//! negatives only after the first round.

pub mod head;
pub mod labelled;
pub mod mining;

use crate::descriptor::Descriptors;
use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::sync::TrackletMatch;
use head::{Head, TrainParams};
use mining::{Rng, Triplet};
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct AdaptParams {
    /// Mining + training rounds.
    pub iterations: usize,
    /// Triplets sampled per tracklet (and twice that per cross-view pair) each round.
    pub per_group: usize,
    /// At most this many triplets per round (a random subset): bounds the time on long scenes.
    pub max_triplets: usize,
    pub train: TrainParams,
    /// A labelled person corpus (`--labelled DIR`) for the multitask term α·E_SM.
    pub labelled: Option<std::path::PathBuf>,
}

impl Default for AdaptParams {
    fn default() -> Self {
        // tuned on the demo scene (examples/tune_adapt.rs): more triplets and rounds help,
        // a learning rate of 3e-2 diverges
        AdaptParams {
            iterations: 4,
            per_group: 64,
            max_triplets: 100_000,
            train: TrainParams::default(),
            labelled: None,
        }
    }
}

pub struct Adapted {
    pub descriptors: Descriptors,
    /// The last round's triplets (rows of the descriptors).
    pub triplets: Vec<Triplet>,
    pub head: Head,
    /// Per round: triplets, cross-view pairs, last epoch's loss.
    pub rounds: Vec<(usize, usize, f32)>,
}

/// Adapts `pretrained` to the scene, with the labelled corpus's E_SM when given (its features from
/// the same backbone). `Ok(Err(_))`: nothing to learn from (a message why).
pub fn adapt(
    pretrained: &Descriptors,
    tracklets: &[Tracklet],
    matches: &[TrackletMatch],
    camera_names: &[String],
    labelled: Option<&labelled::LabelledFeatures>,
    p: &AdaptParams,
    job: &Job,
) -> Result<Result<Adapted, String>, Cancelled> {
    let row_of = pretrained.lookup();
    let input = mining::mining_input(tracklets, matches, camera_names, &row_of);
    let mut head = match Head::new(pretrained.dims, p.train.hidden, p.train.seed) {
        Ok(h) => h,
        Err(e) => return Ok(Err(e)),
    };
    if let Some(l) = labelled {
        if l.data.len() != l.labels.len() * pretrained.dims {
            return Ok(Err(format!(
                "the labelled corpus's features have {} dimensions, the scene's descriptors {}",
                l.data.len() / l.labels.len().max(1),
                pretrained.dims
            )));
        }
        head = match head.with_classifier(l.classes) {
            Ok(h) => h,
            Err(e) => return Ok(Err(e)),
        };
    }
    let mut rng = Rng::new(p.train.seed);
    let mut current = pretrained.data.clone();
    let mut rounds = Vec::new();
    let mut triplets = Vec::new();
    let dims = pretrained.dims;
    for it in 0..p.iterations.max(1) {
        let cur = &current;
        let similar = |a: usize, b: usize| -> f32 {
            cur[a * dims..(a + 1) * dims].iter().zip(&cur[b * dims..(b + 1) * dims]).map(|(x, y)| x * y).sum()
        };
        triplets = mining::sample_triplets(&input, p.per_group, it > 0, &similar, &mut rng);
        if triplets.len() > p.max_triplets {
            for i in 0..p.max_triplets {
                let j = i + rng.below(triplets.len() - i);
                triplets.swap(i, j);
            }
            triplets.truncate(p.max_triplets);
        }
        if triplets.is_empty() {
            return Ok(Err("no triplets: no tracklet co-occurs with another in its camera".into()));
        }
        let sub = job.part(it as f64 / p.iterations as f64, (it + 1) as f64 / p.iterations as f64);
        let losses = match head.train(&pretrained.data, &triplets, labelled, &p.train, &mut rng, &sub)? {
            Ok(l) => l,
            Err(e) => return Ok(Err(e)),
        };
        current = match head.apply(&pretrained.data, pretrained.index.len()) {
            Ok(c) => c,
            Err(e) => return Ok(Err(e)),
        };
        rounds.push((triplets.len(), input.cross_view.len(), losses.last().copied().unwrap_or(0.0)));
    }
    let descriptors = Descriptors { index: pretrained.index.clone(), dims, data: current };
    Ok(Ok(Adapted { descriptors, triplets, head, rounds }))
}
