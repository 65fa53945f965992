//! The review window driven headless by egui_kittest (wgpu on lavapipe): the main window on a
//! rendered synthetic scene, the people panel, merge → undo → redo, split, keyboard transport.
//! The scene's `troupe/` holds the ground truth as the pipeline's outputs, so the GUI is tested on
//! a known association.

mod common;
use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use troupe::gui::{AppOptions, ReviewApp};
use troupe::io::truth_csv::{read_identities, read_offsets, tracklets_csv, Tracklet};

const SIZE: [f32; 2] = [1400.0, 860.0];

/// A rendered synthetic scene of `people` people, 3 cameras × 60 frames at 480×270, nothing computed.
fn rendered(people: usize, seed: u64) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let p = troupe::synth::SynthParams {
        people,
        bystanders: 0,
        cameras: 3,
        frames: 60,
        width: 480,
        height: 270,
        render: true,
        seed,
        ..Default::default()
    };
    troupe::synth::write_scene(&troupe::synth::generate(&p), dir.path()).unwrap();
    dir
}

/// A rendered scene (4 people, 3 cameras, 60 frames) whose `troupe/` holds the truth as the
/// pipeline's outputs: each person's detections per camera in two tracklets.
fn scene() -> tempfile::TempDir {
    let dir = rendered(4, 5);
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let gt = dir.path().join("gt");
    let truth = read_identities(&gt.join("identities.csv"), &names).unwrap();
    let mut runs: BTreeMap<(usize, i64), Vec<(usize, usize)>> = BTreeMap::new();
    for r in truth.iter().filter(|r| r.person >= 0) {
        runs.entry((r.camera, r.person)).or_default().push((r.frame, r.detection));
    }
    let mut tracklets: Vec<Tracklet> = Vec::new();
    for ((camera, _), mut m) in runs {
        m.sort();
        let half = m.len() / 2;
        for part in [m[..half].to_vec(), m[half..].to_vec()] {
            let id = tracklets.iter().filter(|t| t.camera == camera).count();
            tracklets.push(Tracklet { camera, id, members: part });
        }
    }
    let out = dir.path().join("troupe");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("tracklets.csv"), tracklets_csv(&names, &tracklets)).unwrap();
    std::fs::copy(gt.join("identities.csv"), out.join("identities.csv")).unwrap();
    // descriptors that separate the people (one-hot person + noise), as the describe stage writes them
    let mut rows = Vec::new();
    let mut index = String::from("camera,frame,detection\n");
    let mut seed = 1u64;
    let mut noise = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.3
    };
    for r in truth.iter().filter(|r| r.person >= 0) {
        rows.extend((0..8).map(|k| if k == r.person as usize { 1.0 } else { 0.0 } + noise()));
        index.push_str(&format!("{},{},{}\n", names[r.camera], r.frame, r.detection));
    }
    let m = troupe::io::npy::Matrix { rows: rows.len() / 8, cols: 8, data: rows };
    std::fs::create_dir_all(out.join("descriptors")).unwrap();
    std::fs::write(out.join("descriptors/pretrained.npy"), troupe::io::npy::npy_bytes(&m)).unwrap();
    std::fs::write(out.join("descriptors/index.csv"), index).unwrap();
    let offsets = read_offsets(&gt.join("offsets.json")).unwrap();
    std::fs::write(out.join("sync.json"), serde_json::json!({ "offsets": offsets }).to_string()).unwrap();
    dir
}

struct State {
    root: PathBuf,
    app: Option<ReviewApp>,
}

fn harness(root: &Path) -> Harness<'static, State> {
    let state = State { root: root.to_path_buf(), app: None };
    Harness::builder().with_size(SIZE).wgpu().build_ui_state(
        |ui, st: &mut State| {
            if st.app.is_none() {
                let options = AppOptions { make_proxies: false, remember_recent: false };
                let mut app = ReviewApp::new(ui.ctx(), None, options);
                app.open_now(ui.ctx(), &st.root).expect("the scene opens");
                st.app = Some(app);
            }
            st.app.as_mut().unwrap().show(ui);
        },
        state,
    )
}

fn session<'a>(h: &'a Harness<'_, State>) -> &'a troupe::gui::Session {
    h.state().app.as_ref().unwrap().session.as_ref().unwrap()
}

fn session_mut<'a>(h: &'a mut Harness<'_, State>) -> &'a mut troupe::gui::Session {
    h.state_mut().app.as_mut().unwrap().session.as_mut().unwrap()
}

/// Steps until every camera shows the frame at the playhead (decoding runs on other threads).
fn settle(h: &mut Harness<'_, State>) {
    let t0 = Instant::now();
    loop {
        h.step();
        let s = session(h);
        let ready = (0..s.scene.cameras.len())
            .all(|c| s.camera_frame(c).is_none() || s.textures[c].as_ref().map(|t| t.1) == s.camera_frame(c));
        if ready {
            h.run_steps(2);
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the camera feeds did not deliver their frames");
        std::thread::sleep(Duration::from_millis(15));
    }
}

/// Steps until the selected person's thumbnails have all arrived.
fn wait_for_crops(h: &mut Harness<'_, State>) {
    let t0 = Instant::now();
    loop {
        h.step();
        let s = session(h);
        if !s.crops.items.is_empty() && s.crops.items.iter().all(|c| c.texture.is_some()) {
            h.run_steps(2);
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "crops did not arrive");
        std::thread::sleep(Duration::from_millis(15));
    }
}

fn people_count(h: &Harness<'_, State>) -> usize {
    session(h).review.people().len()
}

fn log_lines(root: &Path) -> usize {
    std::fs::read_to_string(root.join("troupe/edits.jsonl")).map(|t| t.lines().count()).unwrap_or(0)
}

fn snapshot(h: &mut Harness<'_, State>, name: &str) {
    // the status line shows the (temporary) scene path
    h.mask(egui::Rect::from_min_max(egui::pos2(0.0, SIZE[1] - 26.0), egui::pos2(SIZE[0], SIZE[1])));
    h.snapshot_options(name, &snapshot_options());
}

/// Small rendering differences between Mesa versions pass; a changed layout does not.
fn snapshot_options() -> egui_kittest::SnapshotOptions {
    egui_kittest::SnapshotOptions::new().threshold(1.5).max_failed_pixels(500)
}

#[test]
fn the_main_window_shows_every_camera_in_sync_with_its_people() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    let s = session(&h);
    assert_eq!(s.scene.cameras.len(), 3);
    // synced: every camera shows the frame its offset puts at the playhead
    for c in 0..3 {
        let expected = s.review.timeline.camera_frame(c, s.play.t).map(|f| f.round() as usize);
        assert_eq!(s.textures[c].as_ref().map(|t| t.1), expected, "camera {c}");
    }
    h.get_by_label("People (4)");
    for p in 0..4 {
        h.get_by_label(&format!("person {p}"));
    }
    snapshot(&mut h, "main_window");
}

#[test]
fn selecting_a_person_lists_their_crops_from_every_camera() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    h.get_by_label("person 2").click();
    h.run_steps(2);
    assert_eq!(session(&h).selection.people, vec![2]);
    wait_for_crops(&mut h);
    let s = session(&h);
    let cams: std::collections::BTreeSet<usize> = s.crops.items.iter().map(|c| c.camera).collect();
    assert_eq!(cams.len(), 3, "one row of crops per camera");
    assert_eq!(s.crops.items.len(), 6, "one crop per tracklet (2 per camera)");
    h.run_steps(2);
    snapshot(&mut h, "people_panel_selected");
}

#[test]
fn merge_undo_redo_each_one_step_and_logged_at_once() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    let before = session(&h).review.identities();
    h.get_by_label("person 0").click();
    h.run_steps(1);
    h.get_by_label("person 3").click_modifiers(Modifiers::COMMAND);
    h.run_steps(1);
    assert_eq!(session(&h).selection.people, vec![0, 3]);
    h.key_press(Key::M);
    h.run_steps(2);
    assert_eq!(people_count(&h), 3);
    assert_eq!(log_lines(dir.path()), 1, "the merge is on disk at once");
    h.get_by_label("People (3)");
    let merged = session(&h).review.identities();
    assert!(merged.iter().all(|r| r.person != 3));
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.run_steps(2);
    assert_eq!(people_count(&h), 4);
    assert_eq!(session(&h).review.identities(), before, "undo restores both people exactly");
    assert_eq!(log_lines(dir.path()), 2);
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run_steps(2);
    assert_eq!(session(&h).review.identities(), merged, "redo merges again");
    assert_eq!(log_lines(dir.path()), 3);
    // a reopened window replays the log to the same association
    let mut again = harness(dir.path());
    again.run_steps(2);
    assert_eq!(session(&again).review.identities(), merged);
}

#[test]
fn split_at_the_playhead_makes_a_new_person_and_undo_joins_them() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    h.get_by_label("person 1").click();
    h.run_steps(1);
    // the playhead to where person 1's later tracklets start
    let s = session(&h);
    let p = s.review.people().into_iter().find(|q| q.id == 1).unwrap();
    let at = p.tracklets.iter().map(|&k| s.review.tracklet_start(k).unwrap()).fold(f64::MIN, f64::max);
    session_mut(&mut h).play.t = at;
    h.key_press(Key::S);
    h.run_steps(2);
    assert_eq!(people_count(&h), 5);
    h.get_by_label("person 4");
    assert!(session(&h).message.as_ref().is_some_and(|m| !m.error));
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.run_steps(2);
    assert_eq!(people_count(&h), 4);
    assert!(h.query_by_label("person 4").is_none());
}

#[test]
fn the_keyboard_drives_the_transport_and_refusals_are_messages() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    let t = session(&h).play.t;
    h.key_press(Key::ArrowRight);
    h.run_steps(1);
    assert_eq!(session(&h).play.t, t + 1.0);
    h.key_press(Key::ArrowRight);
    h.key_press(Key::ArrowRight);
    h.key_press(Key::ArrowLeft);
    h.run_steps(1);
    assert_eq!(session(&h).play.t, t + 2.0);
    h.key_press(Key::End);
    h.run_steps(1);
    assert_eq!(session(&h).play.t, session(&h).play.last);
    h.key_press(Key::Home);
    h.run_steps(1);
    assert_eq!(session(&h).play.t, session(&h).play.first);
    h.key_press(Key::Space);
    h.run_steps(1);
    assert!(session(&h).play.playing);
    h.key_press(Key::K);
    h.run_steps(1);
    assert!(!session(&h).play.playing);
    h.key_press(Key::L);
    h.key_press(Key::L);
    h.run_steps(1);
    assert_eq!(session(&h).play.speed, 2.0, "L twice: forwards at 2×");
    h.key_press(Key::K);
    // a merge with nothing selected is refused with a message, and nothing is logged
    h.key_press(Key::M);
    h.run_steps(1);
    assert!(session(&h).message.as_ref().is_some_and(|m| m.error));
    assert_eq!(log_lines(dir.path()), 0);
    h.key_press(Key::F1);
    h.run_steps(2);
    h.get_by_label("Shortcuts");
    h.get_by_label("This list");
}

#[test]
fn a_lasso_in_the_tsne_panel_selects_one_person_and_assigns_them_in_one_step() {
    let dir = scene();
    let mut h = harness(dir.path());
    settle(&mut h);
    h.get_by_label("t-SNE of the descriptors").click();
    let t0 = Instant::now();
    while session(&h).tsne.embedding().is_none() || session(&h).tsne.screen.is_none() {
        h.step();
        assert!(t0.elapsed() < Duration::from_secs(120), "the embedding did not arrive");
        std::thread::sleep(Duration::from_millis(20));
    }
    h.run_steps(2);
    // a lasso (a polygon around person 2's points, with a margin)
    let s = session(&h);
    let e = s.tsne.embedding().unwrap();
    let mine: Vec<usize> = (0..e.points.len())
        .filter(|&i| {
            let (c, f, d) = e.index[i];
            s.review.person_of(c, f, d) == 2
        })
        .collect();
    let screen: Vec<egui::Pos2> = mine.iter().map(|&i| s.tsne.to_screen(e.points[i]).unwrap()).collect();
    let (mut lo, mut hi) = (egui::pos2(f32::MAX, f32::MAX), egui::pos2(f32::MIN, f32::MIN));
    for p in &screen {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let (lo, hi) = (lo - egui::vec2(6.0, 6.0), hi + egui::vec2(6.0, 6.0));
    let others_inside = (0..e.points.len()).filter(|i| !mine.contains(i)).any(|i| {
        let p = s.tsne.to_screen(e.points[i]).unwrap();
        p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y
    });
    assert!(!others_inside, "the people are well apart in the embedding");
    let path = [lo, egui::pos2(hi.x, lo.y), hi, egui::pos2(lo.x, hi.y), egui::pos2(lo.x, lo.y + 1.0)];
    h.event(egui::Event::PointerMoved(path[0]));
    h.event(egui::Event::PointerButton {
        pos: path[0],
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    h.step();
    for w in path.windows(2) {
        for k in 1..=8 {
            let p = w[0] + (w[1] - w[0]) * (k as f32 / 8.0);
            h.event(egui::Event::PointerMoved(p));
            h.step();
        }
    }
    h.event(egui::Event::PointerButton {
        pos: path[4],
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    h.run_steps(2);
    let s = session(&h);
    let mut picked = s.tsne.picked.clone();
    picked.sort();
    assert_eq!(picked, mine, "the lasso picks exactly person 2's points");
    assert_eq!(s.selection.people, vec![2]);
    assert_eq!(s.selection.tracklets.len(), 6);
    wait_for_crops(&mut h);
    snapshot(&mut h, "tsne_lasso");
    // splitting all of a person off is refused; assigning them to person 0 is one edit
    h.get_by_label("Split selection into a new person").click();
    h.run_steps(2);
    assert!(session(&h).message.as_ref().is_some_and(|m| m.error && m.text.contains("nothing to split")));
    session_mut(&mut h).tsne.assign_to = Some(0);
    h.run_steps(1);
    h.get_by_label("Assign selection").click();
    h.run_steps(2);
    assert_eq!(people_count(&h), 3);
    assert_eq!(log_lines(dir.path()), 1, "six tracklets, one edit");
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.run_steps(2);
    assert_eq!(people_count(&h), 4);
}

/// Steps until the background pipeline run has finished.
fn wait_for_pipeline(h: &mut Harness<'_, State>, limit: Duration) {
    let t0 = Instant::now();
    while session(h).pipeline.is_some() {
        h.step();
        assert!(t0.elapsed() < limit, "the pipeline did not finish");
        std::thread::sleep(Duration::from_millis(50));
    }
    h.run_steps(2);
}

#[test]
fn run_all_then_recluster_with_my_edits_in_the_background() {
    // a fresh rendered scene with nothing computed yet
    let dir = rendered(3, 8);
    let mut h = harness(dir.path());
    h.run_steps(2);
    assert_eq!(people_count(&h), 0, "nothing clustered yet");
    h.get_by_label("Run all (Ctrl+R)").click();
    h.run_steps(2);
    assert!(session(&h).pipeline.is_some(), "the run is in the background");
    wait_for_pipeline(&mut h, Duration::from_secs(300));
    let s = session(&h);
    assert!(s.stage_errors.is_empty(), "{:?}", s.stage_errors);
    // every stage done; calibrating from the people does not apply to a calibrated scene
    let applies = |stage: &troupe::pipeline::Stage| *stage != troupe::pipeline::Stage::Calibrate;
    assert!(
        s.stage_status.iter().all(|(stage, st)| *st == troupe::pipeline::StageState::Done
            || !applies(stage) && *st == troupe::pipeline::StageState::NotApplicable),
        "{:?}",
        s.stage_status
    );
    let people = s.review.people();
    assert!(people.len() >= 2, "{} people", people.len());
    // split one tracklet off the largest person, then re-cluster: the clustering itself now keeps it apart
    let big = &people[0];
    let k = *big.tracklets.iter().find(|&&k| session(&h).review.tracklet_ref(k) != big.anchor).unwrap();
    let (off, anchor) = (session(&h).review.tracklet_ref(k), big.anchor.clone());
    session_mut(&mut h).review.split_tracklets(big.id, &[k]).unwrap();
    h.get_by_label("Re-cluster with my edits").click();
    h.run_steps(2);
    assert!(session(&h).pipeline.is_some(), "re-clustering runs in the background");
    wait_for_pipeline(&mut h, Duration::from_secs(120));
    let names: Vec<String> = session(&h).scene.cameras.iter().map(|c| c.name.clone()).collect();
    let base = troupe::io::truth_csv::read_identities(&dir.path().join("troupe/identities.csv"), &names).unwrap();
    let tracklets = &session(&h).review.tracklets;
    let person_of_tracklet = |r: &troupe::cluster::edits::TrackletRef| {
        let t = tracklets.iter().find(|t| names[t.camera] == r.camera && t.id == r.tracklet).unwrap();
        let (f, d) = t.members[0];
        base.iter().find(|x| x.camera == t.camera && x.frame == f && x.detection == d).unwrap().person
    };
    assert_ne!(person_of_tracklet(&off), person_of_tracklet(&anchor), "the split is a hard constraint");
    assert_eq!(people_count(&h), people.len() + 1, "and the window still shows the split");
}

#[test]
fn the_3d_viewport_draws_every_bone_in_its_persons_colour_and_a_click_selects() {
    let dir = scene();
    std::fs::copy(dir.path().join("gt/skeletons3d.csv"), dir.path().join("troupe/skeletons3d.csv")).unwrap();
    let root = dir.path().to_path_buf();
    let mut h = Harness::builder().with_size(SIZE).wgpu().build_eframe(move |cc| {
        let options = AppOptions { make_proxies: false, remember_recent: false };
        let mut app = ReviewApp::new(&cc.egui_ctx, None, options).with_wgpu(cc.wgpu_render_state.as_ref());
        app.open_now(&cc.egui_ctx, &root).expect("the scene opens");
        app.session.as_mut().unwrap().tab = troupe::gui::Tab::View3d;
        app
    });
    h.run_steps(4);
    let s = h.state().session.as_ref().unwrap();
    let layout = s.scene.layout.unwrap();
    let now = s.view3d.skeletons.as_ref().unwrap().at(s.play.t).to_vec();
    assert_eq!(now.len(), 4, "four people at the playhead");
    let (bones, joints) = troupe::view3d::skeleton_instances(&now, layout, &|_| [1.0; 4], &[], &|_, _| false);
    assert_eq!((s.view3d.drawn.0, s.view3d.drawn.1), (bones.len(), joints.len()));
    assert_eq!(bones.len(), 4 * layout.spec().limbs.len(), "every limb of every person");
    // read the picture back: the people's colours are on screen inside the viewport
    let (rect, vp) = s.view3d.drawn_at.unwrap();
    let image = h.render().expect("a rendered frame");
    let ppp = image.width() as f32 / SIZE[0];
    let mut saturated = 0;
    for y in (rect.min.y * ppp) as u32..(rect.max.y * ppp) as u32 {
        for x in (rect.min.x * ppp) as u32..(rect.max.x * ppp) as u32 {
            let [r, g, b, _] = image.get_pixel(x, y).0;
            let (mx, mn) = (r.max(g).max(b) as i32, r.min(g).min(b) as i32);
            if mx - mn > 60 {
                saturated += 1;
            }
        }
    }
    assert!(saturated > 300, "only {saturated} coloured pixels in the viewport");
    // click on person 2's head: they are selected everywhere
    let (_, joints2) = now.iter().find(|(p, _)| *p == 2).unwrap();
    let head = joints2.iter().flatten().next().copied().unwrap();
    let clip = vp * head.extend(1.0);
    let ndc = clip.truncate() / clip.w;
    let at =
        egui::pos2(rect.min.x + (ndc.x + 1.0) / 2.0 * rect.width(), rect.min.y + (1.0 - ndc.y) / 2.0 * rect.height());
    h.event(egui::Event::PointerMoved(at));
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    h.run_steps(2);
    assert_eq!(h.state().session.as_ref().unwrap().selection.people, vec![2]);
    let t0 = Instant::now();
    while !h.state().session.as_ref().unwrap().crops.items.iter().all(|c| c.texture.is_some()) {
        h.step();
        assert!(t0.elapsed() < Duration::from_secs(60), "crops did not arrive");
        std::thread::sleep(Duration::from_millis(15));
    }
    h.run_steps(2);
    h.mask(egui::Rect::from_min_max(egui::pos2(0.0, SIZE[1] - 26.0), egui::pos2(SIZE[0], SIZE[1])));
    h.snapshot_options("viewport_3d", &snapshot_options());
}

#[test]
fn pinning_a_range_of_the_cut_resolves_around_it_and_undo_restores_the_cut() {
    let dir = scene();
    std::fs::copy(dir.path().join("gt/skeletons3d.csv"), dir.path().join("troupe/skeletons3d.csv")).unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    h.get_by_label("Cut").click();
    session_mut(&mut h).cut.person = Some(1);
    let wait = |h: &mut Harness<'_, State>| {
        let t0 = Instant::now();
        h.run_steps(2);
        while !session(h).cut.is_current() {
            h.step();
            assert!(t0.elapsed() < Duration::from_secs(60), "the cut was not solved");
            std::thread::sleep(Duration::from_millis(15));
        }
        h.run_steps(1);
    };
    wait(&mut h);
    let before = session(&h).cut.frames.clone();
    assert!(before.len() > 50, "{} frames in the cut", before.len());
    // pin frames 20–35 to a camera the cut does not show at frame 27
    let shown = before.iter().find(|f| f.frame == 27).unwrap().camera;
    let other = (shown + 1) % 3;
    session_mut(&mut h).cut.range = Some((20, 35));
    h.run_steps(1);
    let name = session(&h).scene.cameras[other].name.clone();
    h.get_by_label(&name).click();
    wait(&mut h);
    let after = session(&h).cut.frames.clone();
    assert!(after.iter().filter(|f| (20..=35).contains(&f.frame)).all(|f| f.camera == other), "the pin is obeyed");
    assert_ne!(after, before);
    assert_eq!(log_lines(dir.path()), 1, "the pin is an edit in the log");
    snapshot(&mut h, "cut_editor_pinned");
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    wait(&mut h);
    assert_eq!(session(&h).cut.frames, before, "undo restores the cut");
    // a harsher switching penalty re-solves live with no more shots than before
    session_mut(&mut h).cut.switch = 4.0;
    wait(&mut h);
    let shots = |f: &[troupe::cut::CutFrame]| f.windows(2).filter(|w| w[0].camera != w[1].camera).count();
    assert!(shots(&session(&h).cut.frames) <= shots(&before));
    // "Lock this shot" pins the shot under the playhead, camera and range, as one more edit
    let mid = {
        let f = &session(&h).cut.frames;
        f[f.len() / 2].frame
    };
    session_mut(&mut h).play.t = mid as f64;
    h.run_steps(2);
    let (a, b, c) = troupe::gui::shot_at_playhead(session(&h)).expect("a shot at the playhead");
    let lines = log_lines(dir.path());
    h.get_by_label_contains("Lock this shot").click();
    wait(&mut h);
    assert_eq!(log_lines(dir.path()), lines + 1, "the lock is an edit in the log");
    let cam = session(&h).scene.cameras[c].name.clone();
    assert!(
        session(&h).review.association().pins.iter().any(|p| *p == (1, a, b, cam.clone())),
        "pinned {a}–{b} to {cam}"
    );
    assert!(session(&h).cut.frames.iter().filter(|f| (a..=b).contains(&f.frame)).all(|f| f.camera == c));
    // the shortest shot is in seconds: a longer one makes no more shots
    let before_shots = shots(&session(&h).cut.frames);
    session_mut(&mut h).cut.min_shot_s = 4.0;
    wait(&mut h);
    assert!(shots(&session(&h).cut.frames) <= before_shots);
    // render it in the background
    let mp4 = dir.path().join("person_1.mp4");
    let ctx = h.ctx.clone();
    troupe::gui::start_render(session_mut(&mut h), 1, mp4.clone(), ctx);
    let t0 = Instant::now();
    while session(&h).cut.is_rendering() {
        h.step();
        assert!(t0.elapsed() < Duration::from_secs(60), "the render did not finish");
        std::thread::sleep(Duration::from_millis(20));
    }
    let m = session(&h).message.as_ref().unwrap();
    assert!(!m.error && m.text.starts_with("rendered"), "{}", m.text);
    let info = troupe::io::video::probe(&mp4).unwrap();
    assert_eq!(info.frames, session(&h).cut.frames.len());
}

/// Issue 28: footage without pose files in the review window — the pipeline panel says what Run
/// will do, and Run all detects with the bundled model first, then the scene shows its people.
#[test]
fn run_all_on_footage_without_poses_detects_with_the_bundled_model_first() {
    if !common::onnxruntime_installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    common::copy_footage_scene(&common::shipped_demo(), dir.path());
    let mut h = harness(dir.path());
    h.run_steps(2);
    assert!(session(&h).needs_detection());
    h.get_by_label_contains("running detects them first with MoveNet");
    h.get_by_label("Run all (Ctrl+R)").click();
    h.run_steps(2);
    wait_for_pipeline(&mut h, Duration::from_secs(400));
    let s = session(&h);
    assert!(s.stage_errors.is_empty(), "{:?}", s.stage_errors);
    assert!(!s.needs_detection(), "the scene was reopened with the detected poses");
    assert!(dir.path().join("troupe/pose/cam01_json").is_dir());
    assert!(s.review.people().len() >= 2, "{} people", s.review.people().len());
}

#[test]
fn outputs_a_terminal_run_replaces_are_reloaded_and_edits_made_during_a_recluster_are_kept() {
    let dir = rendered(3, 9);
    let troupe_run = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_troupe"))
            .arg("run")
            .arg(dir.path())
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    troupe_run(&[]);
    let mut h = harness(dir.path());
    h.run_steps(2);
    let id = session(&h).review.people()[0].id;
    session_mut(&mut h).review.rename(id, "Ada").unwrap();
    // a terminal run that re-clusters another way while the window is open
    troupe_run(&["--cluster", "rcc"]);
    let t0 = Instant::now();
    while !session(&h).message.as_ref().is_some_and(|m| m.text.contains("reloaded")) {
        h.step();
        assert!(t0.elapsed() < Duration::from_secs(20), "the window did not notice the new outputs");
        std::thread::sleep(Duration::from_millis(50));
    }
    let names: Vec<String> = session(&h).review.people().iter().map(|p| p.name.clone()).collect();
    assert!(names.iter().any(|n| n == "Ada"), "the edit made before the outside run is kept: {names:?}");
    // an edit made while the window's own re-cluster runs is kept after it
    h.get_by_label("Re-cluster with my edits").click();
    h.run_steps(1);
    assert!(session(&h).pipeline.is_some());
    let other = session(&h).review.people().iter().find(|p| p.name != "Ada").map(|p| p.id).unwrap();
    session_mut(&mut h).review.rename(other, "Grace").unwrap();
    wait_for_pipeline(&mut h, Duration::from_secs(120));
    let names: Vec<String> = session(&h).review.people().iter().map(|p| p.name.clone()).collect();
    assert!(names.iter().any(|n| n == "Grace") && names.iter().any(|n| n == "Ada"), "{names:?}");
}

/// Steps until the review queue has been built for the current edit log.
fn wait_for_queue(h: &mut Harness<'_, State>) {
    let t0 = Instant::now();
    loop {
        h.step();
        let s = session(h);
        if s.queue.current().is_some() && !s.queue.decisions.is_empty() {
            h.run_steps(2);
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the queue was not built");
        std::thread::sleep(Duration::from_millis(15));
    }
}

#[test]
fn the_review_queue_answers_with_one_key_each_and_every_answer_is_in_the_log() {
    let dir = scene();
    let mut h = harness(dir.path());
    session_mut(&mut h).tab = troupe::gui::Tab::Queue;
    wait_for_queue(&mut h);
    let first = session(&h).queue.current().cloned().unwrap();
    assert!(h.query_all_by_label_contains(&first.question).count() >= 1, "the decision shown: {}", first.question);
    // Space skips: nothing written, another decision shown, the playhead at its moment
    h.key_press(Key::Space);
    h.run_steps(2);
    assert_eq!(log_lines(dir.path()), 0);
    let second = session(&h).queue.current().cloned().unwrap();
    assert_ne!(second.id, first.id);
    if let Some(f) = second.frame {
        let s = session(&h);
        assert_eq!(s.play.t, (f as f64).clamp(s.play.first, s.play.last), "the views jump to it");
    }
    // Enter accepts: one edit on disk at once, the decision leaves the queue
    h.key_press(Key::Enter);
    h.run_steps(2);
    assert_eq!(log_lines(dir.path()), 1);
    assert_eq!(session(&h).queue.answered, 1);
    assert!(session(&h).queue.decisions.iter().all(|d| d.id != second.id));
    // X rejects the next one shown
    wait_for_queue(&mut h);
    let third = session(&h).queue.current().cloned().unwrap();
    h.key_press(Key::X);
    h.run_steps(2);
    assert_eq!(log_lines(dir.path()), 2, "{third:?}");
    // the answers re-cluster in the background; the log is what the association replays
    wait_for_pipeline(&mut h, Duration::from_secs(180));
    let log = troupe::cluster::edits::read_edit_log(&dir.path().join("troupe/edits.jsonl")).unwrap();
    assert_eq!(session(&h).review.edit_log(), &log[..]);
}

/// A JSON-only uncalibrated scene records no image size: the views take the size its keypoints
/// span, so that its detections are drawn inside them (they were drawn off-screen at 1 × 1 px).
#[test]
fn a_json_only_uncalibrated_camera_is_drawn_at_the_size_its_keypoints_span() {
    let dir = tempfile::tempdir().unwrap();
    let p = troupe::synth::SynthParams { seed: 3, people: 3, cameras: 2, frames: 30, ..Default::default() };
    troupe::synth::write_scene(&troupe::synth::generate(&p), dir.path()).unwrap();
    std::fs::remove_dir_all(dir.path().join("calibration")).unwrap();
    let mut h = harness(dir.path());
    h.run_steps(3); // (no footage: no frames to wait for)
    let s = session(&h);
    for c in 0..2 {
        assert_eq!((s.scene.cameras[c].width, s.scene.cameras[c].height), (0, 0), "no size recorded");
        let (w, h) = s.picture[c];
        let keypoints = s.scene.poses[c].frames.iter().flatten().flat_map(|d| &d.keypoints).filter(|k| k.c > 0.0);
        let (mx, my) = keypoints.fold((0.0f32, 0.0f32), |m, k| (m.0.max(k.x), m.1.max(k.y)));
        assert!(mx > 100.0 && my > 100.0 && w >= mx && h >= my && w <= mx + 1.0 && h <= my + 1.0, "{:?}", s.picture[c]);
    }
}
