//! `troupe tsne`: the t-SNE embedding of raw vectors (research use, benchmarks).

use std::path::PathBuf;
use std::sync::Arc;

#[derive(clap::Args)]
pub struct TsneArgs {
    /// Points, float32 N×D numpy `.npy`.
    #[arg(long)]
    descriptors: PathBuf,
    /// The embedding, float32 N×2 `.npy`.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 30.0)]
    perplexity: f64,
    /// Barnes-Hut accuracy (0 = exact repulsion).
    #[arg(long, default_value_t = 0.5)]
    theta: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Iterations after the early exaggeration.
    #[arg(long, default_value_t = 500)]
    iterations: usize,
}

pub fn tsne(a: TsneArgs) -> anyhow::Result<()> {
    use troupe::io::npy::{npy_bytes, read_npy, Matrix};
    let x = read_npy(&a.descriptors)?;
    let params = troupe::tsne::TsneParams {
        perplexity: a.perplexity,
        theta: a.theta,
        seed: a.seed,
        iterations: a.iterations,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new(1000).with_style(
        indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {msg} [{elapsed}]").expect("a valid template"),
    );
    let b = bar.clone();
    let job = troupe::job::Job::new(
        super::cancel_flag(),
        Arc::new(move |f, m: &str| {
            b.set_position((f * 1000.0) as u64);
            b.set_message(m.to_string());
        }),
    );
    let t = std::time::Instant::now();
    let e = troupe::tsne::tsne(&x, &params, &job).map_err(|e| anyhow::anyhow!("{}: {e}", a.descriptors.display()))?;
    bar.finish_and_clear();
    let y = Matrix { rows: x.rows, cols: 2, data: e.points.iter().flat_map(|p| [p[0] as f32, p[1] as f32]).collect() };
    troupe::store::write_atomic(&a.out, &npy_bytes(&y))?;
    println!(
        "{} points × {} dims → 2 in {:.2} s ({} threads); KL divergence {:.4} → {}",
        x.rows,
        x.cols,
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        e.kl,
        a.out.display()
    );
    Ok(())
}
