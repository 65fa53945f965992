//! `troupe demo`: the synthetic demo (a rendered scene with ground truth, the whole pipeline, the
//! evaluation, the cut of one person) or, with `--real`, the Pose2Sim demo footage shipped in
//! `assets/pose2sim_demo/` (real lab footage, Qualisys calibration): detection with the bundled
//! MoveNet, then every stage and the cut. Either then opens the review window when there is a display.

use std::path::{Path, PathBuf};
use std::time::Instant;

/// The Pose2Sim demo, embedded (3 MB; BSD-3-Clause, assets/pose2sim_demo/LICENSE).
const REAL_DEMO: [(&str, &[u8]); 7] = [
    ("calibration/Calib.qca.txt", include_bytes!("../../assets/pose2sim_demo/calibration/Calib.qca.txt")),
    ("videos/cam01.mp4", include_bytes!("../../assets/pose2sim_demo/videos/cam01.mp4")),
    ("videos/cam02.mp4", include_bytes!("../../assets/pose2sim_demo/videos/cam02.mp4")),
    ("videos/cam03.mp4", include_bytes!("../../assets/pose2sim_demo/videos/cam03.mp4")),
    ("videos/cam04.mp4", include_bytes!("../../assets/pose2sim_demo/videos/cam04.mp4")),
    ("LICENSE", include_bytes!("../../assets/pose2sim_demo/LICENSE")),
    ("README.md", include_bytes!("../../assets/pose2sim_demo/README.md")),
];

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Where to put the demo scene (default: a fresh temporary folder).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Do not open the review window afterwards.
    #[arg(long)]
    no_gui: bool,
    /// The real-footage demo: Pose2Sim's 4-camera clip (shipped), detected with the bundled MoveNet.
    #[arg(long)]
    real: bool,
}

pub fn demo(a: DemoArgs) -> anyhow::Result<()> {
    let dir = a.dir.unwrap_or_else(|| {
        let kind = if a.real { "real" } else { "demo" };
        std::env::temp_dir().join(format!("troupe-{kind}-{}", std::process::id()))
    });
    if dir.exists() && std::fs::read_dir(&dir)?.next().is_some() {
        anyhow::bail!("{} is not empty: give --dir an empty or new folder", dir.display());
    }
    let t = Instant::now();
    if a.real {
        real(&dir)?;
    } else {
        synthetic(&dir)?;
    }
    println!(
        "\ndemo done in {:.0} s; scene in {}, outputs in {}",
        t.elapsed().as_secs_f64(),
        dir.display(),
        troupe::store::default_out_dir(&dir).display()
    );
    let display = ["DISPLAY", "WAYLAND_DISPLAY"].iter().any(|v| std::env::var_os(v).is_some_and(|x| !x.is_empty()));
    if !a.no_gui && display {
        println!("opening the review window (troupe gui {})", dir.display());
        troupe::gui::run(Some(dir), troupe::gui::Tab::Cameras)?;
    }
    Ok(())
}

/// A synthetic scene with ground truth (10 people, 2 bystanders, 6 unsynchronised cameras), every
/// stage, the evaluation against the truth and the cut of the person seen longest.
fn synthetic(dir: &Path) -> anyhow::Result<()> {
    let params = troupe::synth::SynthParams { max_offset: 30, render: true, ..Default::default() };
    println!(
        "demo scene: {} people + {} bystanders, {} cameras × {} frames, unsynchronised (up to {} frames)",
        params.people, params.bystanders, params.cameras, params.frames, params.max_offset
    );
    troupe::synth::write_scene(&troupe::synth::generate(&params), dir)?;
    let scene = troupe::ingest::open_scene(dir)?;
    let out = troupe::store::default_out_dir(dir);
    super::run::run_with_progress(scene, &out, troupe::pipeline::Stage::ALL.to_vec(), Default::default())?;
    super::cut::cut_main_person(dir, &out)?;
    let scene = troupe::ingest::open_scene(dir)?;
    println!("\nagainst the ground truth (troupe eval {}):", dir.display());
    print!("{}", troupe::eval::evaluate(&scene, &out)?.to_text());
    Ok(())
}

/// The Pose2Sim demo footage: detection (bundled MoveNet), every stage, the cut.
fn real(dir: &Path) -> anyhow::Result<()> {
    for (rel, bytes) in REAL_DEMO {
        troupe::store::write_atomic(&dir.join(rel), bytes)?;
    }
    println!("real demo: Pose2Sim's Demo_MultiPerson (4 cameras × 100 frames, 1088 × 1920, Qualisys calibration; BSD-3-Clause)");
    let scene = troupe::ingest::open_scene(dir)?;
    let out = troupe::store::default_out_dir(dir);
    let card = troupe::detect::bundled::movenet_card().map_err(anyhow::Error::msg)?;
    println!("{:>10} detecting with {}", "detect", troupe::detect::bundled::MOVENET_NAME);
    let (scene, summary) = super::detect::detect_into(scene, &card, &Default::default(), &out)?;
    eprintln!("{:>10} {}", "detect", summary.trim_start_matches("detect: "));
    super::run::run_with_progress(scene, &out, troupe::pipeline::Stage::ALL.to_vec(), Default::default())?;
    super::cut::cut_main_person(dir, &out)
}
