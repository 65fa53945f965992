//! `troupe review`: the review queue headless — the pipeline's most doubtful decisions, and
//! answers to them recorded in the edit log (the GUI's queue panel does the same with one key).

use std::path::PathBuf;
use troupe::queue::{self, Answer};

#[derive(clap::Args)]
pub struct ReviewArgs {
    scene: PathBuf,
    /// The pipeline's output folder (default: <scene>/troupe).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the queue, most urgent first (the default when nothing is answered).
    #[arg(long)]
    list: bool,
    /// How many decisions to print.
    #[arg(long, default_value_t = 20)]
    top: usize,
    /// Print JSON lines (decisions.jsonl's format) instead of the table.
    #[arg(long)]
    json: bool,
    /// Answer a decision: `--answer ID accept|reject` (IDs as --list prints them).
    #[arg(long, num_args = 2, value_names = ["ID", "ANSWER"])]
    answer: Option<Vec<String>>,
}

pub fn review(a: ReviewArgs) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let out = a.out.unwrap_or_else(|| troupe::store::default_out_dir(&a.scene));
    let mut scene = troupe::ingest::open_scene_with_detections(&a.scene, &out)?;
    anyhow::ensure!(
        out.join("identities.csv").exists(),
        "{}: no identities.csv yet — run `troupe run {}` first; the queue is about its decisions",
        out.display(),
        a.scene.display()
    );
    let (mut review, _notes) = troupe::review::open_review(&scene, &out)?;
    let reentries = queue::read_reentries(&out)?;
    // clustering's multi-view evidence, on sync's offsets (the cameras it placed)
    let t0 = std::time::Instant::now();
    let edges = {
        let own = std::mem::replace(&mut scene.timeline, review.timeline.clone());
        let e = troupe::cluster::multiview_edges(&scene, &review.tracklets, &troupe::cluster::GraphParams::default());
        scene.timeline = own;
        e
    };
    let t1 = std::time::Instant::now();
    let decisions = queue::build(&scene, &review, Some(&edges), reentries.as_ref());
    let timing =
        format!("multi-view evidence {:.2} s, the queue {:.2} s", (t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64());
    if let Some(answer) = a.answer {
        let _lock = super::lock_output(&out, false)?;
        let (id, said) = (&answer[0], answer[1].to_lowercase());
        let said = match said.as_str() {
            "accept" | "yes" => Answer::Accept,
            "reject" | "no" | "split" => Answer::Reject,
            other => anyhow::bail!("`{other}`: answer accept or reject"),
        };
        let d = decisions.iter().find(|d| d.id == *id).with_context(|| {
            format!("{id}: no such decision in the queue (answered already, or not one of its ids: see --list)")
        })?;
        let edit = queue::edit_for(&review, d, said)?;
        let line = serde_json::to_string(&edit)?;
        review.apply(edit)?;
        println!("recorded in {}: {line}", review.log_path().map_or(String::new(), |p| p.display().to_string()));
        println!("`troupe run {}` re-clusters with it (the cluster stage is stale now)", a.scene.display());
        return Ok(());
    }
    if a.json {
        print!("{}", queue::to_jsonl(&decisions[..a.top.min(decisions.len())]));
        return Ok(());
    }
    let expected: f64 = decisions.iter().map(|d| d.urgency()).sum();
    println!(
        "{} decisions; estimated {:.0} wrongly associated detections among them (Σ p × detections); {timing}",
        decisions.len(),
        expected
    );
    println!("{:<34} {:>7} {:>6}  {:>6}  question", "id", "p wrong", "dets", "frame");
    for d in decisions.iter().take(a.top) {
        let frame = d.frame.map_or("-".to_string(), |f| f.to_string());
        println!("{:<34} {:>7.3} {:>6}  {:>6}  {}", d.id, d.p_wrong, d.impact, frame, d.question);
    }
    Ok(())
}
