//! `troupe bench --appearance N`: the appearance path over a fresh random matrix of JSON-only
//! scenes — 3–8 cameras, 6–14 actors in 2–6 shared uniforms and 1–2 bystanders, detections that
//! err as OpenPose does, up to two occluders, offsets up to 30 frames — with descriptors made
//! from the truth and degraded in steps: the **oracle curve**, cluster quality as a function of
//! descriptor quality (cross-view 1-NN). Per scene and step: the 1-NN, the appearance method's
//! ARI / clusters / assigned share (through the same path as `troupe run --cluster rcc`, sync's
//! real matches included), and the paper's k-means baseline told the number of people; per scene
//! once, geometry. The seeds come from the clock unless `--seed` fixes the first.
//!
//! The degraded descriptors (64-d, unit): person p looks like `A_p = unit(0.8 K_u + 0.6 I_p)` —
//! `K_u` their uniform's, `I_p` their own — and each detection is
//! `A_p + s (0.6 V_pc + 0.5 B_pcb + 0.6 ε)`: a per-camera view term, a term that changes every
//! two seconds (pose, light) and per-detection noise, each N(0, 1/64) per dimension; a box that
//! covers another person's takes in half the covered share of their look (a neighbour's limbs). s
//! is the step. Real descriptors are also measured where footage exists (`--render`).

use std::collections::{HashMap, HashSet};
use troupe::descriptor::Descriptors;
use troupe::io::truth_csv::IdentityRow;
use troupe::synth::{generate, NoiseModel, Rng, SynthParams, SynthScene};

/// The degradation steps s.
const STEPS: [f64; 7] = [0.3, 0.5, 0.7, 0.9, 1.1, 1.4, 1.8];
const DIMS: usize = 64;

fn random_unit(rng: &mut Rng) -> Vec<f64> {
    let v: Vec<f64> = (0..DIMS).map(|_| rng.normal()).collect();
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
    v.into_iter().map(|x| x / n).collect()
}

/// Descriptors made from the truth at step `s` (module comment), for every detection.
pub fn oracle_descriptors(synth: &SynthScene, s: f64, seed: u64) -> Descriptors {
    let mut rng = Rng::new(seed);
    let persons = synth.looks.len();
    let kits: HashMap<usize, Vec<f64>> = synth
        .looks
        .iter()
        .map(|l| l.uniform)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .map(|u| (u, random_unit(&mut rng)))
        .collect();
    let looks: Vec<Vec<f64>> = (0..persons)
        .map(|p| {
            let own = random_unit(&mut rng);
            kits[&synth.looks[p].uniform].iter().zip(own).map(|(k, o)| 0.8 * k + 0.6 * o).collect()
        })
        .collect();
    let scale = 1.0 / (DIMS as f64).sqrt();
    let noise = |rng: &mut Rng| -> Vec<f64> { (0..DIMS).map(|_| scale * rng.normal()).collect() };
    let mut view: HashMap<(usize, i64), Vec<f64>> = HashMap::new();
    let mut block: HashMap<(usize, i64, usize), Vec<f64>> = HashMap::new();
    let (mut index, mut data) = (Vec::new(), Vec::new());
    for (c, track) in synth.detections.iter().enumerate() {
        let fps = synth.params.fps[c.min(synth.params.fps.len() - 1)];
        for (f, dets) in track.frames.iter().enumerate() {
            let boxes: Vec<Option<troupe::scene::BBox>> = dets.iter().map(|d| d.bbox()).collect();
            for (d, _) in dets.iter().enumerate() {
                let p = synth.truth[c][f][d];
                let mut v: Vec<f64> = if p < 0 {
                    random_unit(&mut rng)
                } else {
                    let vpc = view.entry((c, p)).or_insert_with(|| noise(&mut rng)).clone();
                    let b = (f as f64 / (2.0 * fps)) as usize;
                    let bpc = block.entry((c, p, b)).or_insert_with(|| noise(&mut rng)).clone();
                    let e = noise(&mut rng);
                    (0..DIMS).map(|i| looks[p as usize][i] + s * (0.6 * vpc[i] + 0.5 * bpc[i] + 0.6 * e[i])).collect()
                };
                if let Some(own) = boxes[d] {
                    let area = (own.right - own.left).max(1.0) * (own.bottom - own.top).max(1.0);
                    for (o, other) in boxes.iter().enumerate() {
                        let (Some(ob), q) = (other, synth.truth[c][f][o]) else { continue };
                        if o == d || q < 0 {
                            continue;
                        }
                        let share = (own.intersection(ob) / area) as f64;
                        if share > 0.0 {
                            v.iter_mut().zip(&looks[q as usize]).for_each(|(x, l)| *x += 0.5 * share * l);
                        }
                    }
                }
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
                index.push((c, f, d));
                data.extend(v.iter().map(|x| (x / n) as f32));
            }
        }
    }
    Descriptors { index, dims: DIMS, data }
}

/// Cross-view 1-NN (%) of descriptors against the truth (at most 3 000 queries).
pub fn one_nn(d: &Descriptors, truth: &HashMap<(usize, usize, usize), i64>) -> f64 {
    let m = troupe::io::npy::Matrix { rows: d.index.len(), cols: d.dims, data: d.data.clone() };
    let people: Vec<i64> = d.index.iter().map(|k| truth.get(k).copied().unwrap_or(-1)).collect();
    let cams: Vec<usize> = d.index.iter().map(|k| k.0).collect();
    troupe::eval::descriptor_metrics("", &m, &people, &cams, 3000).nn_accuracy
}

struct Point {
    step: f64,
    nn: f64,
    ari: f64,
    means_ari: f64,
    auto: f64,
    geometry: f64,
    clusters_over: i64,
    assigned: f64,
    kmeans: f64,
}

pub fn appearance(n: usize, seed: Option<u64>, noise: NoiseModel, max_occluders: usize) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>9} {:>4} {:>6} {:>4} {:>4} {:>5} {:>9} {:>6} {:>8} {:>9} {:>7} {:>8} {:>8} {:>6} {:>6}",
        "seed",
        "cams",
        "people",
        "uni",
        "occl",
        "step",
        "1-NN %",
        "ARI",
        "clusters",
        "assigned",
        "no RCC",
        "k-means",
        "geometry",
        "auto",
        "s"
    );
    let mut points = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let cams = 3 + pick.below(6);
        let people = 6 + pick.below(9);
        let uniforms = (2 + pick.below(5)).min(people);
        let bystanders = 1 + pick.below(2);
        let occluders = pick.below(max_occluders + 1);
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames: 300,
            max_offset: 30,
            uniforms,
            occluders,
            noise: noise.clone(),
            ..Default::default()
        };
        let synth = generate(&p);
        let super::bench::Synced { dir: _dir, scene, tracklets, sync } = super::bench::synced(&synth)?;
        let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        let links = sync.tracklet_links(&names, &tracklets);
        let synced = scene;
        let truth_rows = synth.truth_identities();
        let truth: HashMap<(usize, usize, usize), i64> =
            truth_rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
        let present = truth_rows.iter().filter(|r| r.person >= 0).map(|r| r.person).collect::<HashSet<_>>().len();
        let score = |rows: &[IdentityRow]| troupe::eval::association(&truth_rows, rows);
        let job = troupe::job::Job::default();
        let cp = troupe::cluster::ClusterParams::default();
        let geometry =
            troupe::cluster::identities_from_geometry(&synced, &tracklets, None, &cp, &Default::default(), &job)?;
        let geometry = score(&geometry.rows).ari;
        // the ceiling of any tracklet-level method: each tracklet its majority true person
        let ceiling = {
            let mut rows: Vec<IdentityRow> = truth_rows.iter().map(|r| IdentityRow { person: -1, ..*r }).collect();
            let at: HashMap<(usize, usize, usize), usize> =
                rows.iter().enumerate().map(|(i, r)| ((r.camera, r.frame, r.detection), i)).collect();
            for t in &tracklets {
                let mut count: HashMap<i64, usize> = HashMap::new();
                for &(f, d) in &t.members {
                    *count.entry(truth[&(t.camera, f, d)]).or_default() += 1;
                }
                let who = count.into_iter().max_by_key(|&(p, n)| (n, -p)).map_or(-1, |(p, _)| p);
                for &(f, d) in &t.members {
                    rows[at[&(t.camera, f, d)]].person = who;
                }
            }
            score(&rows).ari
        };
        println!("{seed:>9}  tracklet ceiling ARI {ceiling:.3} ({} tracklets)", tracklets.len());
        for (k, &step) in STEPS.iter().enumerate() {
            let d = oracle_descriptors(&synth, step, seed * 31 + k as u64);
            let nn = one_nn(&d, &truth);
            let t = std::time::Instant::now();
            let rows = troupe::cluster::identities_from_appearance(
                &synced,
                &tracklets,
                &d,
                &links,
                &cp,
                &Default::default(),
                &job,
            )?;
            let secs = t.elapsed().as_secs_f64();
            let a = score(&rows);
            if std::env::var_os("TROUPE_DEBUG").is_some() && k == 0 {
                // each predicted person: size, cameras, its truth composition
                let mut by: HashMap<i64, HashMap<i64, usize>> = HashMap::new();
                let mut cams_of: HashMap<i64, HashSet<usize>> = HashMap::new();
                for r in &rows {
                    if r.person >= 0 {
                        *by.entry(r.person)
                            .or_default()
                            .entry(truth[&(r.camera, r.frame, r.detection)])
                            .or_default() += 1;
                        cams_of.entry(r.person).or_default().insert(r.camera);
                    }
                }
                let mut ids: Vec<&i64> = by.keys().collect();
                ids.sort();
                for id in ids {
                    let mut parts: Vec<(i64, usize)> = by[id].iter().map(|(p, n)| (*p, *n)).collect();
                    parts.sort_by_key(|x| std::cmp::Reverse(x.1));
                    eprintln!("  person {id}: cams {} {:?}", cams_of[id].len(), &parts[..parts.len().min(4)]);
                }
            }
            let mut plain = cp.clone();
            plain.appearance.rcc_refine = false;
            let means_ari = score(&troupe::cluster::identities_from_appearance(
                &synced,
                &tracklets,
                &d,
                &links,
                &plain,
                &Default::default(),
                &job,
            )?)
            .ari;
            let joined = troupe::cluster::ClusterParams { appearance_joins: true, ..cp.clone() };
            let auto = score(
                &troupe::cluster::identities_from_geometry(
                    &synced,
                    &tracklets,
                    Some(&d),
                    &joined,
                    &Default::default(),
                    &job,
                )?
                .rows,
            )
            .ari;
            let km = score(&troupe::cluster::identities_from_kmeans(&synced, &d, present)).ari;
            println!(
                "{seed:>9} {cams:>4} {people:>4}+{bystanders} {uniforms:>4} {occluders:>4} {step:>5.1} {nn:>9.1} {:>6.3} {:>4} / {:<3} {:>8.1}% {means_ari:>7.3} {km:>8.3} {geometry:>8.3} {auto:>6.3} {secs:>6.2}",
                a.ari, a.clusters, a.people, a.assigned_pct
            );
            points.push(Point {
                step,
                nn,
                ari: a.ari,
                means_ari,
                auto,
                geometry,
                clusters_over: a.clusters as i64 - a.people as i64,
                assigned: a.assigned_pct,
                kmeans: km,
            });
        }
    }
    println!("\noracle curve over {n} scenes (first seed {first}): median / worst per step");
    println!(
        "{:>5} {:>16} {:>16} {:>18} {:>16} {:>16} {:>16} {:>16} {:>16}",
        "step", "1-NN %", "ARI", "clusters − people", "assigned %", "no RCC ARI", "k-means ARI", "geometry", "auto"
    );
    let stat = super::bench::median_worst;
    for &step in &STEPS {
        let at: Vec<&Point> = points.iter().filter(|p| p.step == step).collect();
        if at.is_empty() {
            continue;
        }
        let nn = stat(at.iter().map(|p| p.nn).collect(), true);
        let ari = stat(at.iter().map(|p| p.ari).collect(), true);
        let over = stat(at.iter().map(|p| p.clusters_over as f64).collect(), false);
        let asg = stat(at.iter().map(|p| p.assigned).collect(), true);
        let km = stat(at.iter().map(|p| p.kmeans).collect(), true);
        let plain = stat(at.iter().map(|p| p.means_ari).collect(), true);
        let geo = stat(at.iter().map(|p| p.geometry).collect(), true);
        let auto = stat(at.iter().map(|p| p.auto).collect(), true);
        println!(
            "{step:>5.1} {:>7.1} / {:<6.1} {:>7.3} / {:<6.3} {:>8} / {:<7} {:>7.1} / {:<6.1} {:>7.3} / {:<6.3} {:>7.3} / {:<6.3} {:>7.3} / {:<6.3} {:>7.3} / {:<6.3}",
            nn.0, nn.1, ari.0, ari.1, over.0, over.1, asg.0, asg.1, plain.0, plain.1, km.0, km.1, geo.0, geo.1, auto.0, auto.1
        );
    }
    let below = points.iter().filter(|p| p.auto + 1e-9 < p.geometry.max(p.ari)).count();
    println!("auto below max(geometry, appearance) on {below} of {} points", points.len());
    let good: Vec<&Point> = points.iter().filter(|p| p.nn >= 95.0).collect();
    if !good.is_empty() {
        let ari = stat(good.iter().map(|p| p.ari).collect(), true);
        let over = stat(good.iter().map(|p| p.clusters_over as f64).collect(), false);
        let asg = stat(good.iter().map(|p| p.assigned).collect(), true);
        println!(
            "where 1-NN ≥ 95 % ({} points): ARI {:.3} / {:.3}, clusters − people {} / {}, assigned {:.1} / {:.1} %",
            good.len(),
            ari.0,
            ari.1,
            over.0,
            over.1,
            asg.0,
            asg.1
        );
    }
    Ok(())
}
