use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Troupe: who is who in multi-camera footage of group activities — person association across
/// cameras and time, 3D skeletons, and multi-angle cuts that follow one person.
///
/// A scene is a folder in Pose2Sim layout: calibration/ (Pose2Sim TOML, Qualisys .qca.txt,
/// OpenCV XML, Panoptic JSON), videos/<cam>.mp4 or images/<cam>/, pose/<cam>_json/ (OpenPose
/// JSON), and an optional troupe.toml. Outputs go to <scene>/troupe/ unless --out says otherwise.
#[derive(Parser)]
#[command(name = "troupe", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Print a scene's cameras (size, fps, frames, footage, calibration), layout, detections and warnings.
    Info {
        /// The scene folder.
        scene: PathBuf,
        /// Print one JSON object (with a `cameras` array) instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Run the demo: open the bundled sample scene and show what Troupe reads from it.
    Demo {
        /// Where to put the demo scene (default: a fresh temporary folder).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => {
            // the GUI opens here once it exists; until then, the help
            use clap::CommandFactory;
            let _ = Cli::command().print_help();
            Ok(())
        }
        Some(Command::Info { scene, json }) => cmd_info(&scene, json),
        Some(Command::Demo { dir }) => cmd_demo(dir),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn cmd_info(scene: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(scene)?;
    let report = troupe::info::report(&scene);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

fn cmd_demo(dir: Option<PathBuf>) -> anyhow::Result<()> {
    let _ = dir;
    anyhow::bail!("demo comes with the synthetic scenes")
}
