//! `troupe fuzz`: the seeded, stable-toolchain mutation run over every fuzz target (the same
//! targets libFuzzer runs from `fuzz/`), and the seed corpora for libFuzzer.

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use troupe::fuzzing::{run_campaign, save_finding, seeds, target, TARGETS};

#[derive(clap::Args, Debug)]
pub struct FuzzArgs {
    /// Targets to run (default: all). `--list` names them.
    pub targets: Vec<String>,
    /// Mutated inputs per target.
    #[arg(long, default_value_t = 10_000)]
    pub execs: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Real files to seed from (a folder laid out like `TROUPE_TEST_DATA`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Write the seed corpora (one folder per target) here instead of fuzzing — libFuzzer's input.
    #[arg(long)]
    pub write_corpus: Option<PathBuf>,
    /// Where inputs that crash, hang or misbehave are saved.
    #[arg(long, default_value = "fuzz/findings")]
    pub findings: PathBuf,
    #[arg(long)]
    pub list: bool,
}

pub fn fuzz(a: FuzzArgs) -> Result<()> {
    if a.list {
        for t in TARGETS {
            println!("{:<16} {}", t.name, t.what);
        }
        return Ok(());
    }
    let chosen: Vec<_> = if a.targets.is_empty() {
        TARGETS.iter().collect()
    } else {
        a.targets
            .iter()
            .map(|n| target(n).with_context(|| format!("no fuzz target `{n}` (troupe fuzz --list)")))
            .collect::<Result<_>>()?
    };
    if let Some(dir) = &a.write_corpus {
        for t in &chosen {
            let d = dir.join(t.name);
            std::fs::create_dir_all(&d).with_context(|| d.display().to_string())?;
            let corpus = seeds::corpus(t.name, a.data.as_deref()).map_err(anyhow::Error::msg)?;
            for (i, s) in corpus.iter().enumerate() {
                std::fs::write(d.join(format!("seed-{i:03}")), s)?;
            }
            println!("{:<16} {} seeds → {}", t.name, corpus.len(), d.display());
        }
        return Ok(());
    }
    let scratch = tempfile::tempdir()?;
    println!(
        "{:<16} {:>6} {:>9} {:>9} {:>9} {:>10} {:>8}  findings",
        "target", "seeds", "execs", "accepted", "rejected", "slowest", "exec/s"
    );
    let mut total = 0;
    for t in &chosen {
        let corpus = seeds::corpus(t.name, a.data.as_deref()).map_err(anyhow::Error::msg)?;
        let rep = run_campaign(t, &corpus, a.execs, a.seed, scratch.path());
        println!(
            "{:<16} {:>6} {:>9} {:>9} {:>9} {:>8.1}ms {:>8.0}  {}",
            t.name,
            rep.seeds,
            rep.executions,
            rep.accepted,
            rep.rejected,
            rep.slowest.as_secs_f64() * 1e3,
            rep.executions as f64 / rep.elapsed.as_secs_f64().max(1e-9),
            rep.findings.len()
        );
        for f in &rep.findings {
            let p = save_finding(f, &a.findings)?;
            println!("  {} {}: {}  ({})", f.kind, f.target, f.message, p.display());
        }
        total += rep.findings.len();
    }
    if total > 0 {
        bail!("{total} findings (inputs saved under {})", a.findings.display());
    }
    Ok(())
}
