//! `troupe cut`: the multi-angle cut of one person from what `troupe run` wrote.

use std::path::PathBuf;
use troupe::cluster::edits::{effective, read_edit_log, Edit, EDIT_LOG};
use troupe::cut::{cut_csv, lost_ranges, CutParams, Pin, Sightings};

#[derive(clap::Args)]
pub struct CutArgs {
    scene: PathBuf,
    /// The person (an id of identities.csv).
    #[arg(long)]
    person: i64,
    /// The pipeline's output folder (default: <scene>/troupe).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Switch penalty γ (the authors' code: 0.7); higher means fewer cuts.
    #[arg(long, default_value_t = 0.7)]
    switch: f64,
    /// Shortest shot in seconds (shorter only where the camera loses the person or a pin ends).
    #[arg(long, default_value_t = 2.0)]
    min_shot: f64,
    /// Also render the cut to this MP4 (H.264 where the system FFmpeg has libx264, else MPEG-4).
    #[arg(long)]
    render: Option<PathBuf>,
    /// With --render: draw the person's skeleton, box, name and the camera over the footage.
    #[arg(long)]
    overlay: bool,
    /// With --render: the output size (default: the largest camera's, at most 1920 wide).
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}`: expected WxH, e.g. 1280x720"))?;
    let n = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("`{s}`: expected WxH, e.g. 1280x720"));
    let (w, h) = (n(w)?, n(h)?);
    if w < 2 || h < 2 || w % 2 == 1 || h % 2 == 1 {
        return Err(format!("`{s}`: width and height must be even and at least 2"));
    }
    Ok((w, h))
}

/// The cut of the person with the most 3D frames, with the default parameters (for the demos).
pub fn cut_main_person(scene: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    let rows = troupe::io::truth_csv::read_skeletons(&out.join("skeletons3d.csv"))?;
    let mut frames: std::collections::BTreeMap<i64, std::collections::BTreeSet<i64>> = Default::default();
    for r in &rows {
        frames.entry(r.person).or_default().insert(r.frame);
    }
    let Some((&person, _)) = frames.iter().max_by_key(|(p, f)| (f.len(), -**p)) else {
        println!("cut: nobody has a 3D skeleton, so there is no one to follow");
        return Ok(());
    };
    cut(CutArgs {
        scene: scene.to_path_buf(),
        person,
        out: Some(out.to_path_buf()),
        switch: 0.7,
        min_shot: CutParams::default().min_shot_s,
        render: None,
        overlay: false,
        size: None,
    })
}

pub fn cut(a: CutArgs) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let out = a.out.unwrap_or_else(|| troupe::store::default_out_dir(&a.scene));
    let mut scene = troupe::ingest::open_scene_with_detections(&a.scene, &out)?;
    let layout = scene.layout.context("the scene has no poses")?;
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let sync = troupe::io::truth_csv::read_offsets(&out.join("sync.json")).context("run `troupe run` first (sync)")?;
    for (c, n) in names.iter().enumerate() {
        scene.timeline.offsets[c] = sync.get(n).copied().flatten();
    }
    let rows = troupe::io::truth_csv::read_skeletons(&out.join("skeletons3d.csv"))
        .context("run `troupe run` first (reconstruct)")?;
    let people = troupe::recon3d::tracks_from_rows(&rows, layout);
    anyhow::ensure!(
        people.contains_key(&a.person),
        "person {} has no 3D skeleton (people: {:?})",
        a.person,
        people.keys().collect::<Vec<_>>()
    );
    // pins of this person from the edit log (people named by anchor tracklets → ids via identities.csv)
    let mut pins = Vec::new();
    let log = read_edit_log(&out.join(EDIT_LOG))?;
    if log.iter().any(|e| matches!(e, Edit::Pin { .. })) {
        let ids = troupe::io::truth_csv::read_identities(&out.join("identities.csv"), &names)?;
        let tracklets = troupe::io::truth_csv::read_tracklets(&out.join("tracklets.csv"), &names)?;
        let who: std::collections::HashMap<(usize, usize, usize), i64> =
            ids.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
        for e in effective(&log) {
            if let Edit::Pin { person, from, to, camera } = e {
                let anchor = tracklets.iter().find(|t| names[t.camera] == person.camera && t.id == person.tracklet);
                let pid = anchor.and_then(|t| who.get(&(t.camera, t.members[0].0, t.members[0].1)).copied());
                let cam = names.iter().position(|n| *n == camera);
                if let (Some(pid), Some(cam)) = (pid, cam) {
                    if pid == a.person {
                        pins.push(Pin { from, to, camera: cam });
                    }
                }
            }
        }
    }
    anyhow::ensure!(a.min_shot >= 0.0 && a.min_shot.is_finite(), "--min-shot {}: expected seconds ≥ 0", a.min_shot);
    let p = CutParams { switch: a.switch, min_shot_s: a.min_shot, ..Default::default() };
    // the person's own detections: a camera that never detected them there does not see them
    let ids_path = out.join("identities.csv");
    let sightings = if ids_path.exists() {
        let ids = troupe::io::truth_csv::read_identities(&ids_path, &names)?;
        Some(Sightings::of_person(&scene, &ids, a.person))
    } else {
        None
    };
    let nodes = troupe::cut::node_costs(&scene, a.person, &people, sightings.as_ref(), &p);
    anyhow::ensure!(
        nodes.iter().any(|(_, costs)| costs.iter().any(|c| c.1)),
        "person {} is never visible: over their {} frames no camera sees them (outside every frame, behind \
         nearer people, or never detected){}; there is no cut to make",
        a.person,
        nodes.len(),
        if sightings.is_none() { "" } else { " — check identities.csv, or follow someone else" }
    );
    for pin in &pins {
        let blind: Vec<i64> = nodes
            .iter()
            .filter(|(t, costs)| (pin.from..=pin.to).contains(t) && !costs[pin.camera].1)
            .map(|(t, _)| *t)
            .collect();
        if !blind.is_empty() {
            println!(
                "warning: the pin of frames {}–{} on {} keeps a camera that does not see person {} on {} of its frames \
                 (the cut obeys the pin)",
                pin.from,
                pin.to,
                names[pin.camera],
                a.person,
                blind.len()
            );
        }
    }
    let c = troupe::cut::solve(&nodes, &people[&a.person], &pins, &p, scene.timeline.reference_fps);
    let rel = format!("cut/person_{}.csv", a.person);
    troupe::store::write_atomic(&out.join(&rel), cut_csv(&scene, &c).as_bytes())?;
    let shots = troupe::cut::shots(&scene, &c);
    let title = format!("person_{}", a.person);
    let exports = [
        ("edl", troupe::cut::edl(&scene, &title, &shots)),
        ("otio", troupe::cut::otio(&scene, &title, &shots)),
        ("fcpxml", troupe::cut::fcpxml(&scene, &title, &shots)),
        ("xml", troupe::cut::xmeml(&scene, &title, &shots)),
    ];
    for (ext, text) in &exports {
        troupe::store::write_atomic(&out.join(format!("cut/{title}.{ext}")), text.as_bytes())?;
    }
    let switches = c.windows(2).filter(|w| w[0].camera != w[1].camera).count();
    let visible = c.iter().filter(|f| f.visible).count();
    let fps = scene.timeline.reference_fps;
    let mut lengths: Vec<f64> = shots.iter().map(|s| (s.end - s.start + 1) as f64 / fps).collect();
    lengths.sort_by(f64::total_cmp);
    let median = lengths.get(lengths.len() / 2).copied().unwrap_or(0.0);
    println!(
        "person {}: {} frames, {} shots (median {median:.1} s), {switches} switches, visible on the chosen camera \
         {:.1} % → {} (+ .edl .otio .fcpxml .xml)",
        a.person,
        c.len(),
        shots.len(),
        100.0 * visible as f64 / c.len().max(1) as f64,
        out.join(rel).display()
    );
    let lost = lost_ranges(&c);
    if !lost.is_empty() {
        let list: Vec<String> =
            lost.iter().take(8).map(|(x, y)| if x == y { format!("{x}") } else { format!("{x}–{y}") }).collect();
        println!(
            "could not follow person {} on {} frames (no camera sees them there; the cut holds its camera): frames {}{}",
            a.person,
            c.len() - visible,
            list.join(", "),
            if lost.len() > 8 { format!(" and {} more ranges", lost.len() - 8) } else { String::new() }
        );
    }
    let mc = troupe::cut::multicam(&scene);
    if !mc.unplaced.is_empty() {
        println!("multicam: {} left out (not synchronised: no offset to place them at)", mc.unplaced.join(", "));
    }
    let no_footage: Vec<&str> =
        (0..names.len()).filter(|c| scene.media[*c].is_none()).map(|c| names[c].as_str()).collect();
    if !no_footage.is_empty() {
        println!(
            "no footage in the scene folder for {}: the exports name <camera>.mp4 for the editor to relink{}",
            no_footage.join(", "),
            if a.render.is_some() { "; the render shows those shots black" } else { "" }
        );
    }
    if let Some(path) = &a.render {
        let ids = troupe::io::truth_csv::read_identities(&out.join("identities.csv"), &names)?;
        let who: std::collections::HashMap<(usize, usize, usize), i64> =
            ids.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
        let colour = troupe::gui::person_colour(a.person).to_array();
        let opts = troupe::cut::RenderOptions {
            size: a.size,
            overlay: a.overlay.then_some((a.person, [colour[0], colour[1], colour[2]])),
            label: a.overlay.then(|| format!("person {}", a.person)),
        };
        let bar = indicatif::ProgressBar::new(c.len() as u64).with_style(
            indicatif::ProgressStyle::with_template("render {bar:40} {pos}/{len} frames [{elapsed}<{eta}]")
                .expect("a valid template"),
        );
        let (b, n) = (bar.clone(), c.len() as f64);
        let job = troupe::job::Job::new(
            super::cancel_flag(),
            std::sync::Arc::new(move |f, _: &str| b.set_position((f * n) as u64)),
        );
        let t = std::time::Instant::now();
        let lookup = |cam: usize, f: usize, d: usize| who.get(&(cam, f, d)).copied().unwrap_or(-1);
        let stats = troupe::cut::render_cut(&scene, &c, &lookup, path, &opts, &job)
            .map_err(|_| anyhow::anyhow!("cancelled: {} was not written", path.display()))??;
        bar.finish_and_clear();
        let s = t.elapsed().as_secs_f64();
        println!(
            "rendered {} frames {}×{} ({}) in {s:.1} s = {:.1} frames/s{}, {} → {}",
            stats.frames,
            stats.width,
            stats.height,
            stats.codec,
            stats.frames as f64 / s,
            if stats.missing > 0 { format!(", {} black (no footage)", stats.missing) } else { String::new() },
            match &stats.audio {
                Ok(cam) => format!("sound from {cam}"),
                Err(why) => format!("no sound ({why})"),
            },
            path.display()
        );
    }
    Ok(())
}
