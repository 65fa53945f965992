//! `troupe bench --gui`: the review window's UI thread, headless, on 6 rendered 1080p cameras
//! playing from proxies — first idle, then with the whole pipeline running in the background.
//! Measures the UI frame time (egui layout + tessellation: everything the UI thread does except
//! the GPU's drawing) and the frames each camera presents per second.

use std::time::{Duration, Instant};
use troupe::gui::{act_on, Action, AppOptions, ReviewApp};
use troupe::synth::SynthParams;

const SCREEN: [f32; 2] = [1600.0, 1000.0];

pub fn gui(quick: bool) -> anyhow::Result<()> {
    viewport_cost()?;
    let dir = tempfile::tempdir()?;
    let (w, h, frames, seconds) = if quick { (640, 360, 90, 3.0) } else { (1920, 1080, 300, 8.0) };
    let p = SynthParams { cameras: 6, frames, width: w, height: h, render: true, seed: 3, ..Default::default() };
    println!("gui: 6 cameras × {frames} frames at {w}×{h}, rendering the footage …");
    troupe::synth::write_scene(&troupe::synth::generate(&p), dir.path())?;
    let scene = troupe::ingest::open_scene(dir.path())?;
    let out = troupe::store::default_out_dir(dir.path());
    let t = Instant::now();
    for (c, cam) in scene.cameras.iter().enumerate() {
        let job = troupe::job::Job::new(Default::default(), std::sync::Arc::new(|_, _: &str| {}));
        let src = scene.media[c].clone().expect("rendered");
        troupe::proxy::build_proxy(&out, &cam.name, &src, &job)
            .map_err(|_| anyhow::anyhow!("cancelled"))?
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "{:<58} {:>8.1} frames/s",
        &format!("proxies made (decode {w}×{h} + scale + JPEG)"),
        (6 * frames) as f64 / s
    );

    let ctx = egui::Context::default();
    let mut app = ReviewApp::new(&ctx, None, AppOptions { make_proxies: false, remember_recent: false });
    app.open_now(&ctx, dir.path()).map_err(|e| anyhow::anyhow!(e))?;
    let start = Instant::now();
    let frame = |app: &mut ReviewApp| -> f64 {
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, SCREEN.into())),
            time: Some(start.elapsed().as_secs_f64()),
            predicted_dt: 1.0 / 60.0,
            ..Default::default()
        };
        let t = Instant::now();
        let out = ctx.run_ui(input, |ui| app.show(ui));
        let _ = ctx.tessellate(out.shapes, out.pixels_per_point);
        t.elapsed().as_secs_f64() * 1000.0
    };
    // warm up: first frames decoded
    for _ in 0..30 {
        frame(&mut app);
        std::thread::sleep(Duration::from_millis(16));
    }
    for pipeline in [false, true] {
        let s = app.session.as_mut().expect("open");
        s.play.t = s.play.first;
        if pipeline {
            s.run_stages(troupe::pipeline::Stage::ALL.to_vec());
        }
        act_on(s, Action::PlayPause);
        let presented0: u64 = s.presented.iter().sum();
        let mut times = Vec::new();
        let t0 = Instant::now();
        // a 60 Hz display: one frame every 16.7 ms, the time left over is idle
        while t0.elapsed().as_secs_f64() < seconds {
            let tick = Instant::now();
            times.push(frame(&mut app));
            if let Some(rest) = Duration::from_micros(16_667).checked_sub(tick.elapsed()) {
                std::thread::sleep(rest);
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        let s = app.session.as_mut().expect("open");
        let presented: u64 = s.presented.iter().sum::<u64>() - presented0;
        let stage = s.pipeline.as_ref().and_then(|r| r.stage).map_or("finished", |st| st.name());
        act_on(s, Action::Pause);
        if pipeline {
            s.cancel_work();
        }
        times.sort_by(f64::total_cmp);
        let q = |x: f64| times[((times.len() - 1) as f64 * x).round() as usize];
        let what = if pipeline { format!("pipeline running (at the end: {stage})") } else { "idle".into() };
        println!(
            "UI frame, 6 cameras playing, {what:<34} p50 {:.2} ms  p95 {:.2} ms  max {:.2} ms  ({} frames)",
            q(0.5),
            q(0.95),
            q(1.0),
            times.len()
        );
        println!(
            "{:<58} {:>8.1} frames/s per camera (footage at {} fps)",
            format!("playback, {}", if pipeline { "pipeline running" } else { "idle" }),
            presented as f64 / wall / 6.0,
            scene.cameras[0].fps.unwrap_or(30.0)
        );
    }
    // let the cancelled pipeline wind down, then cluster for the review queue
    let wind_down = |app: &mut ReviewApp, limit: u64| {
        let t = Instant::now();
        while app.session.as_ref().is_some_and(|s| s.pipeline.is_some()) && t.elapsed().as_secs() < limit {
            frame(app);
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    wind_down(&mut app, 60);
    app.session.as_mut().expect("open").run_stages(troupe::pipeline::Stage::ALL.to_vec());
    wind_down(&mut app, 1800);
    // the review queue tab, an answer a second (each rebuilds the queue and re-clusters in the background)
    let s = app.session.as_mut().expect("open");
    s.tab = troupe::gui::Tab::Queue;
    let mut times = Vec::new();
    let t0 = Instant::now();
    let mut answered = 0;
    while t0.elapsed().as_secs_f64() < seconds {
        let tick = Instant::now();
        times.push(frame(&mut app));
        let s = app.session.as_mut().expect("open");
        if t0.elapsed().as_secs_f64() > answered as f64 + 1.0 && s.queue.current().is_some() {
            act_on(s, Action::QueueAccept);
            answered += 1;
        }
        if let Some(rest) = Duration::from_micros(16_667).checked_sub(tick.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    times.sort_by(f64::total_cmp);
    let q = |x: f64| times[((times.len() - 1) as f64 * x).round() as usize];
    let s = app.session.as_ref().expect("open");
    println!(
        "UI frame, review queue tab, an answer a second ({answered} answers, {} decisions) p50 {:.2} ms  p95 {:.2} ms  max {:.2} ms  ({} frames)",
        s.queue.decisions.len(),
        q(0.5),
        q(0.95),
        q(1.0),
        times.len()
    );
    app.session.as_ref().expect("open").cancel_work();
    wind_down(&mut app, 60);
    Ok(())
}

/// The 3D viewport's per-frame CPU work (instances + lines, flattened for the one upload) for 6 and
/// for 60 people with 10 cameras: the GPU then draws them in 3 instanced draws either way.
fn viewport_cost() -> anyhow::Result<()> {
    use troupe::view3d::{scene_lines, skeleton_instances, Skeletons};
    for people in [6, 60] {
        let dir = tempfile::tempdir()?;
        let p = SynthParams { people, bystanders: 0, cameras: 10, frames: 60, seed: 4, ..Default::default() };
        troupe::synth::write_scene(&troupe::synth::generate(&p), dir.path())?;
        let scene = troupe::ingest::open_scene(dir.path())?;
        let layout = scene.layout.expect("poses");
        let rows = troupe::io::truth_csv::read_skeletons(&dir.path().join("gt/skeletons3d.csv"))?;
        let sk = Skeletons::from_rows(&rows, layout);
        let colour = |p: i64| [((p * 37) % 255) as f32 / 255.0, 0.5, 0.5, 1.0];
        let t = Instant::now();
        let mut n = (0, 0, 0);
        let mut bytes = 0;
        for f in 0..60 {
            let now = sk.at(f as f64);
            let (bones, joints) = skeleton_instances(now, layout, &colour, &[1], &|p, j| sk.is_unsure(f as f64, p, j));
            let lines = scene_lines(&scene, 10.0, 0.4, &|_| [1.0; 4]);
            let flat: Vec<f32> =
                bones.iter().chain(&joints).flat_map(|i| i.model.iter().flatten().copied().chain(i.colour)).collect();
            let line_data: Vec<f32> = lines.iter().flat_map(|l| l.pos.into_iter().chain(l.colour)).collect();
            bytes = 4 * (flat.len() + line_data.len());
            n = (bones.len(), joints.len(), lines.len() / 2);
        }
        let us = t.elapsed().as_secs_f64() * 1e6 / 60.0;
        println!(
            "3D viewport, {people:>2} people × 10 cameras: {:>5} bones {:>5} joints {:>4} lines, {:>7} bytes uploaded, 3 draws, {us:>7.1} µs CPU per frame",
            n.0, n.1, n.2, bytes
        );
    }
    Ok(())
}
