//! `troupe bench --review N`: a simulated annotator over a fresh random matrix of JSON-only scenes
//! of the two kinds where the association errs — long takes where actors leave every view and come
//! back (5–8 cameras, 900–1 800 frames, 6–12 actors, 1–2 absences of 3–8 s) and crowded crossings
//! (4–8 cameras, 600–900 frames, 12–20 actors) — with detections that err as OpenPose does, up to
//! two occluders, offsets up to 30 frames and sync for real. Per scene the annotator answers the
//! queue's top decision from the truth, the answer is replayed over the association at once and
//! the queue rebuilt; at k = 5, 10, 20, 50 the scene is also re-clustered with every answer as a
//! hard constraint (the multi-view evidence reused). ARI after k answers, against answering
//! decisions picked at random, and the times of the rebuild and the re-cluster. Every
//! decision of the first queue, with its truth, goes to the reliability table (observed error
//! rate per estimated p(wrong)); `--fit` prints the Platt parameters per kind from these scenes
//! (fit on tuning seeds, report on others). A scene is remade with `troupe synth S --seed SEED
//! --people P --bystanders B --cams C --frames F --max-offset 30 --occluders O --away K
//! --away-seconds 3..8`.

use std::collections::HashMap;
use std::time::Instant;
use troupe::cluster::edits::constraints;
use troupe::io::truth_csv::{IdentityRow, Tracklet};
use troupe::queue::{self, calibration, Answer, Decision, Kind};
use troupe::review::Review;
use troupe::scene::Scene;
use troupe::synth::{generate, Absences, NoiseModel, Rng, SynthParams};

const STEPS: [usize; 5] = [0, 5, 10, 20, 50];

/// Who each tracklet and each (current) person truly is.
struct Truth {
    rows: Vec<IdentityRow>,
    of: HashMap<(usize, usize, usize), i64>,
    offsets: Vec<i64>,
}

impl Truth {
    fn majority(&self, dets: impl Iterator<Item = (usize, usize, usize)>) -> i64 {
        let mut votes: HashMap<i64, usize> = HashMap::new();
        for k in dets {
            *votes.entry(self.of.get(&k).copied().unwrap_or(-1)).or_default() += 1;
        }
        votes.into_iter().max_by_key(|&(p, n)| (n, -p)).map_or(-1, |(p, _)| p)
    }

    /// Whether the decision's proposition is true.
    fn holds(&self, review: &Review, d: &Decision) -> bool {
        if d.kind == Kind::Sync {
            let c = review.cameras.iter().position(|n| Some(n) == d.camera.as_ref()).expect("a camera");
            let Some(reference) = (0..review.cameras.len()).find(|&r| r != c && review.timeline.offsets[r].is_some())
            else {
                return true;
            };
            let got =
                review.timeline.offsets[c].unwrap_or(f64::NAN) - review.timeline.offsets[reference].unwrap_or(0.0);
            let want = (self.offsets[c] - self.offsets[reference]) as f64;
            return (got - want).abs() <= 1.0;
        }
        let subject: Vec<usize> = d.subject.iter().filter_map(|r| review.tracklet_index(r)).collect();
        let dets = |ks: &[usize]| -> Vec<(usize, usize, usize)> {
            ks.iter()
                .flat_map(|&k| {
                    let t = &review.tracklets[k];
                    t.members.iter().map(move |&(f, d)| (t.camera, f, d))
                })
                .collect()
        };
        let who = self.majority(dets(&subject).into_iter());
        let Some(anchor) = d.candidate.as_ref().and_then(|r| review.tracklet_index(r)) else { return false };
        let person = review.association().tracklet_person[anchor];
        let theirs: Vec<usize> = (0..review.tracklets.len())
            .filter(|&k| if person >= 0 { review.association().tracklet_person[k] == person } else { k == anchor })
            .filter(|k| !subject.contains(k))
            .collect();
        let alone = [anchor];
        let them = self.majority(dets(if theirs.is_empty() { &alone[..] } else { &theirs }).into_iter());
        who >= 0 && who == them
    }
}

/// One scene's prepared state: the scene on sync's offsets, its tracklets and multi-view evidence.
struct Prepared {
    scene: Scene,
    tracklets: Vec<Tracklet>,
    edges: troupe::cluster::SignedEdges,
    status: Vec<(Option<f64>, Option<String>)>,
}

fn recluster(prep: &Prepared, review: &Review) -> anyhow::Result<(Vec<IdentityRow>, troupe::cluster::reentry::Report)> {
    let c = troupe::cluster::identities_from_edges(
        &prep.scene,
        &prep.tracklets,
        &prep.edges,
        None,
        &troupe::cluster::ClusterParams::default(),
        &constraints(review.edit_log()),
        &troupe::job::Job::default(),
    )?;
    Ok((c.rows, c.reentries))
}

/// ARI at each of STEPS answers: with the answers replayed over the clustering (what the review
/// shows at once) and after re-clustering with all of them as constraints.
struct Curve {
    replayed: Vec<f64>,
    reclustered: Vec<f64>,
}

/// Answers `steps` decisions (the queue's top one, or one at random) from the truth, each replayed
/// over the association at once and the queue rebuilt; at each of STEPS the scene is also
/// re-clustered with every answer so far as a hard constraint. Returns the curve, the seconds of
/// each re-cluster and of each queue rebuild.
fn annotate(
    prep: &mut Prepared,
    truth: &Truth,
    base: &[IdentityRow],
    base_reentries: &troupe::cluster::reentry::Report,
    steps: usize,
    random: Option<&mut Rng>,
) -> anyhow::Result<(Curve, Vec<f64>, Vec<f64>)> {
    let mut review = Review::new(&prep.scene, prep.tracklets.clone(), base, None)?;
    review.set_sync(prep.scene.timeline.offsets.clone(), prep.status.clone());
    let ari = |review: &Review| troupe::eval::association(&truth.rows, &review.identities()).ari;
    let first = ari(&review);
    let mut curve = Curve { replayed: vec![first], reclustered: vec![first] };
    let (mut recluster_s, mut queue_s) = (Vec::new(), Vec::new());
    let mut random = random;
    let debug = std::env::var_os("TROUPE_DEBUG_REVIEW").is_some();
    for k in 1..=steps {
        let t = Instant::now();
        let decisions = queue::build(&prep.scene, &review, Some(&prep.edges), Some(base_reentries));
        queue_s.push(t.elapsed().as_secs_f64());
        let d = match (decisions.is_empty(), random.as_deref_mut()) {
            (true, _) => None,
            (false, Some(rng)) => Some(decisions[rng.below(decisions.len())].clone()),
            (false, None) => Some(decisions[0].clone()),
        };
        if let Some(d) = &d {
            let answer = if truth.holds(&review, d) { Answer::Accept } else { Answer::Reject };
            match queue::edit_for(&review, d, answer) {
                Ok(edit) => review.apply(edit)?,
                Err(e) => anyhow::bail!("the simulated annotator's answer was refused: {e}"),
            }
            if debug {
                let (rows, _) = recluster(prep, &review)?;
                let mut again = Review::new(&prep.scene, prep.tracklets.clone(), &rows, None)?;
                for e in review.edit_log() {
                    again.apply(e.clone())?;
                }
                eprintln!(
                    "  {k:>3} {:<40} joined {} p {:.3} {answer:?} → ARI {:.4} (re-clustered {:.4})  {}",
                    d.id,
                    d.joined,
                    d.p_wrong,
                    ari(&review),
                    ari(&again),
                    serde_json::to_string(review.edit_log().last().expect("an edit"))?
                );
            }
        }
        if STEPS.contains(&k) {
            curve.replayed.push(ari(&review));
            let t = Instant::now();
            let (rows, _) = recluster(prep, &review)?;
            recluster_s.push(t.elapsed().as_secs_f64());
            let mut again = Review::new(&prep.scene, prep.tracklets.clone(), &rows, None)?;
            for e in review.edit_log() {
                again.apply(e.clone())?;
            }
            curve.reclustered.push(ari(&again));
        }
    }
    Ok((curve, recluster_s, queue_s))
}

pub fn review(n: usize, seed: Option<u64>, noise: NoiseModel, steps: usize, fit: bool) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    let shown: Vec<usize> = STEPS.iter().copied().filter(|&s| s <= steps).collect();
    println!(
        "{:>9} {:>6} {:>4} {:>6} {:>7} {:>4} {:>5}  {:<44} {:<44} {:<44} {:>10} {:>8}",
        "seed",
        "kind",
        "cams",
        "frames",
        "people",
        "occl",
        "away",
        format!("ARI after {shown:?} answers (queue)"),
        "(random order)",
        "(queue, then re-clustered)",
        "recluster s",
        "queue s"
    );
    let mut samples: HashMap<Kind, Vec<(calibration::Features, f64, bool)>> = HashMap::new();
    let mut gains: Vec<(f64, f64, f64, f64)> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    let mut qtimes: Vec<f64> = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let crowd = i % 2 == 1;
        let (cams, frames, people, away) = if crowd {
            (4 + pick.below(5), 600 + 300 * pick.below(2), 12 + pick.below(9), 0)
        } else {
            (5 + pick.below(4), 900 + 300 * pick.below(4), 6 + pick.below(7), 1 + pick.below(2))
        };
        let bystanders = pick.below(3);
        let occluders = pick.below(3);
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames,
            max_offset: 30,
            occluders,
            noise: noise.clone(),
            absences: Absences { per_actor: away, seconds: (3.0, 8.0) },
            ..Default::default()
        };
        let synth = generate(&p);
        let super::bench::Synced { dir: _dir, scene, tracklets, sync } = super::bench::synced(&synth)?;
        let status = scene
            .cameras
            .iter()
            .map(|c| (sync.confidence.get(&c.name).copied(), sync.unsynchronised.get(&c.name).cloned()))
            .collect();
        let edges = troupe::cluster::multiview_edges(&scene, &tracklets, &troupe::cluster::GraphParams::default());
        let mut prep = Prepared { scene, tracklets, edges, status };
        let truth_rows = synth.truth_identities();
        let truth = Truth {
            of: truth_rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect(),
            rows: truth_rows,
            offsets: synth.offsets.clone(),
        };
        let empty = Review::new(&prep.scene, prep.tracklets.clone(), &[], None)?;
        let (base, base_reentries) = recluster(&prep, &empty)?;
        // the first queue, every decision with its truth
        let mut review = Review::new(&prep.scene, prep.tracklets.clone(), &base, None)?;
        review.set_sync(prep.scene.timeline.offsets.clone(), prep.status.clone());
        for d in queue::build(&prep.scene, &review, Some(&prep.edges), Some(&base_reentries)) {
            let wrong = truth.holds(&review, &d) != d.joined;
            samples.entry(d.kind).or_default().push((d.evidence, d.p_wrong, wrong));
        }
        let (by_queue, t, q) = annotate(&mut prep, &truth, &base, &base_reentries, steps, None)?;
        times.extend(t);
        qtimes.extend(q);
        let mut rng = Rng::new(seed ^ 0x5eed);
        let (by_chance, t, _) = annotate(&mut prep, &truth, &base, &base_reentries, steps, Some(&mut rng))?;
        times.extend(t);
        let fmt = |v: &[f64]| v.iter().map(|a| format!("{a:.4}")).collect::<Vec<_>>().join(" ");
        let median = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        println!(
            "{seed:>9} {:>6} {cams:>4} {frames:>6} {people:>5}+{bystanders} {occluders:>4} {away:>5}  {:<44} {:<44} {:<44} {:>10.2} {:>8.2}",
            if crowd { "crowd" } else { "away" },
            fmt(&by_queue.replayed),
            fmt(&by_chance.replayed),
            fmt(&by_queue.reclustered),
            median(&times),
            median(&qtimes),
        );
        let at =
            |v: &[f64], s: usize| v[shown.iter().position(|&x| x == s).unwrap_or(shown.len() - 1).min(v.len() - 1)];
        gains.push((
            by_queue.replayed[0],
            at(&by_queue.replayed, 20),
            at(&by_chance.replayed, 20),
            at(&by_queue.reclustered, 20),
        ));
    }
    let stats = |v: Vec<f64>| {
        let mut v = v;
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[0])
    };
    let (b_med, b_worst) = stats(gains.iter().map(|g| g.0).collect());
    let (q_med, q_worst) = stats(gains.iter().map(|g| g.1).collect());
    let (r_med, r_worst) = stats(gains.iter().map(|g| g.2).collect());
    let (c_med, c_worst) = stats(gains.iter().map(|g| g.3).collect());
    let ratio: Vec<f64> = gains.iter().map(|g| (g.1 - g.0) / (g.2 - g.0).max(1e-4)).collect();
    let (ratio_med, ratio_worst) = stats(ratio);
    let mut t = times.clone();
    t.sort_by(f64::total_cmp);
    let mut q = qtimes.clone();
    q.sort_by(f64::total_cmp);
    println!(
        "\n{n} scenes: ARI automatic median {b_med:.4} / worst {b_worst:.4}; after 20 answers from the queue {q_med:.4} / {q_worst:.4} \
         (re-clustered with them {c_med:.4} / {c_worst:.4}), 20 at random {r_med:.4} / {r_worst:.4}; \
         gain ratio queue : random median {ratio_med:.1} / worst {ratio_worst:.1}; \
         queue rebuild after an answer median {:.2} s / slowest {:.2} s; full re-cluster median {:.2} s / slowest {:.2} s",
        q.get(q.len() / 2).copied().unwrap_or(f64::NAN),
        q.last().copied().unwrap_or(f64::NAN),
        t.get(t.len() / 2).copied().unwrap_or(f64::NAN),
        t.last().copied().unwrap_or(f64::NAN)
    );
    println!("\nreliability (first queue of every scene): estimated p(wrong) against the observed error rate");
    let edges = [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0];
    for kind in Kind::ALL {
        let Some(s) = samples.get(&kind) else { continue };
        println!("  {} ({} decisions, {} wrong)", kind.name(), s.len(), s.iter().filter(|x| x.2).count());
        for b in calibration::reliability(&s.iter().map(|x| (x.1, x.2)).collect::<Vec<_>>(), &edges) {
            if b.decisions > 0 {
                println!(
                    "    p in [{:.2}, {:.2}): {:>6} decisions, estimated {:.3}, observed {:.3}",
                    b.from, b.to, b.decisions, b.estimated, b.observed
                );
            }
        }
        if fit {
            // a pair's size is left out: the tuning scenes' large pairs that truly were one person
            // (a crowd's mixed clusters) made it stand for "large ⇒ wrong" whatever the evidence said
            let pairs: Vec<(calibration::Features, bool)> = s
                .iter()
                .map(|x| {
                    let mut f = x.0;
                    if kind == Kind::Pair {
                        f[2] = 0.0;
                    }
                    (f, x.2)
                })
                .collect();
            match calibration::fit(&pairs) {
                Some(m) => {
                    println!("    fitted: Model {{ w: [{:.4}, {:.4}, {:.4}], b: {:.4} }}", m.w[0], m.w[1], m.w[2], m.b)
                }
                None => println!("    fitted: too few or one-sided samples"),
            }
        }
    }
    Ok(())
}
