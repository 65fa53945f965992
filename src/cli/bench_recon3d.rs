//! `troupe bench --scipy DIR`: the reconstruct stage's problem for one synthetic scene, written per
//! person (float64 `.npy` + JSON) for `benches/recon3d_scipy.py`, which solves the same problems
//! with scipy's `least_squares`; troupe's own solve of each is timed here, one thread per person
//! (as scipy runs), and all people in parallel (as the stage runs).

use std::path::Path;
use std::time::Instant;
use troupe::io::npy::npy_f64_bytes;
use troupe::recon3d::{person_problem, triangulate_people, ReconParams};
use troupe::synth::{generate, write_scene, SynthParams};

pub fn recon3d_vs_scipy(out: &Path, people: usize, frames: usize, cameras: usize) -> anyhow::Result<()> {
    let p = SynthParams { seed: 1, people, bystanders: 0, cameras, frames, max_offset: 0, ..Default::default() };
    let synth = generate(&p);
    let dir = tempfile::tempdir()?;
    write_scene(&synth, dir.path())?;
    let mut scene = troupe::ingest::open_scene(dir.path())?;
    for (c, o) in synth.offsets.iter().enumerate() {
        scene.timeline.offsets[c] = Some(*o as f64);
    }
    // the true identities, so that both solvers get the same, clean problem
    let ids = synth.truth_identities();
    let rp = ReconParams::default();
    let init = triangulate_people(&scene, &ids, &rp);
    std::fs::create_dir_all(out)?;
    let layout = scene.layout.ok_or_else(|| anyhow::anyhow!("the synthetic scene has a layout"))?;
    let spec = layout.spec();
    let cams: Vec<f64> = scene
        .cameras
        .iter()
        .flat_map(|c| {
            let pose = c.pose(0);
            let mut v: Vec<f64> = (0..3).flat_map(|i| (0..3).map(move |j| c.k[(i, j)])).collect();
            v.extend(c.distortion.coeffs);
            v.extend((0..3).flat_map(|i| (0..3).map(move |j| pose.r[(i, j)])));
            v.extend(pose.t.iter());
            v
        })
        .collect();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut rows = Vec::new();
    let mut total = 0.0;
    for (person, track) in &init {
        let Some((mut prob, _)) = person_problem(&scene, &ids, *person, track, &rp) else { continue };
        // the SciPy reference (benches/recon3d_scipy.py) has the paper's E_L over limbs only
        prob.rigid.clear();
        let pdir = out.join(format!("person_{person}"));
        std::fs::create_dir_all(&pdir)?;
        let cam_index = |c: &troupe::scene::Camera| scene.cameras.iter().position(|x| std::ptr::eq(x, c)).unwrap();
        let obs: Vec<f64> = prob
            .observations
            .iter()
            .flat_map(|o| [o.var as f64, cam_index(o.camera) as f64, o.pixel.x, o.pixel.y, o.weight])
            .collect();
        let mut vars = vec![[0.0; 2]; prob.x.len()];
        for (&(t, j), &v) in &prob.vars {
            vars[v] = [t as f64, j as f64];
        }
        let write = |name: &str, rows: usize, cols: usize, data: &[f64]| {
            troupe::store::write_atomic(&pdir.join(name), &npy_f64_bytes(rows, cols, data))
        };
        write("observations.npy", prob.observations.len(), 5, &obs)?;
        write("vars.npy", vars.len(), 2, &vars.concat())?;
        write("x0.npy", prob.x.len(), 3, &prob.x.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<_>>())?;
        write("lengths0.npy", prob.lengths.len(), 1, &prob.lengths)?;
        write("cameras.npy", scene.cameras.len(), 26, &cams)?;
        let limbs: Vec<f64> = spec.limbs.iter().flat_map(|&(a, b)| [a as f64, b as f64]).collect();
        write("limbs.npy", spec.limbs.len(), 2, &limbs)?;
        let mirror: Vec<f64> = spec.mirror_limbs.iter().flat_map(|&(a, b)| [a as f64, b as f64]).collect();
        write("mirror.npy", spec.mirror_limbs.len(), 2, &mirror)?;
        let sp = &rp.solve;
        let t = Instant::now();
        let history = one.install(|| prob.solve(sp));
        let seconds = t.elapsed().as_secs_f64();
        total += seconds;
        write("x_troupe.npy", prob.x.len(), 3, &prob.x.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<_>>())?;
        write("lengths_troupe.npy", prob.lengths.len(), 1, &prob.lengths)?;
        let info = serde_json::json!({
            "person": person,
            "params": sp,
            "fps": prob.fps,
            "joint_variables": prob.x.len(),
            "observations": prob.observations.len(),
            "troupe": { "seconds": seconds, "initial_cost": history[0], "final_cost": history.last(),
                        "iterations": history.len() - 1 },
        });
        troupe::store::write_atomic(&pdir.join("problem.json"), serde_json::to_string_pretty(&info)?.as_bytes())?;
        println!(
            "person {person:>3}: {:>6} joints, {:>7} observations, cost {:.6e} → {:.6e} in {} steps, {seconds:.3} s",
            prob.x.len(),
            prob.observations.len(),
            history[0],
            history.last().unwrap(),
            history.len() - 1
        );
        rows.push(person);
    }
    println!("{:<58} {total:>8.3} s", format!("troupe, one thread, {} people", rows.len()));
    let t = Instant::now();
    let solved = troupe::recon3d::solve_people(&scene, &ids, &init, &rp);
    println!(
        "{:<58} {:>8.3} s",
        format!("troupe, all people in parallel ({} threads)", rayon::current_num_threads()),
        t.elapsed().as_secs_f64()
    );
    println!("{} people solved; problems in {}", solved.len(), out.display());
    Ok(())
}
