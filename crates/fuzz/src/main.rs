//! `brickcast-fuzz`: runs the mutation fuzzer over the readers and prints what it found.
#![deny(unsafe_code)]

use anyhow::Result;
use brickcast_fuzz::{Config, Report, Target};
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// Fuzz brickcast's readers of untrusted input with seeded mutations of real files.
#[derive(Parser)]
#[command(name = "brickcast-fuzz", version, about)]
struct Args {
    /// Targets to run (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    target: Vec<Target>,
    /// Inputs per target.
    #[arg(long, default_value_t = 1_000_000)]
    inputs: u64,
    /// Stop each target after this many seconds.
    #[arg(long)]
    max_seconds: Option<f64>,
    /// The run's seed (the same seed and counts give the same inputs).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    workers: Option<usize>,
    /// The real scans the seeds come from.
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// Where crashing and slowest inputs are saved.
    #[arg(long, default_value = "target/fuzz")]
    out: PathBuf,
    /// Print the reports as one JSON array.
    #[arg(long)]
    json: bool,
    /// Run one saved input of `--target` instead (a crash, the slowest or the heaviest of a run).
    #[arg(long)]
    replay: Option<PathBuf>,
}

fn main() -> ExitCode {
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("brickcast-fuzz: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Runs every target; `Ok(false)` when a crash was found or the heap bound was passed.
fn run() -> Result<bool> {
    let a = Args::parse();
    let targets = if a.target.is_empty() {
        Target::ALL.to_vec()
    } else {
        a.target.clone()
    };
    let cfg = Config {
        inputs: a.inputs,
        max_time: a.max_seconds.map(std::time::Duration::from_secs_f64),
        seed: a.seed,
        workers: a
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        data: a.data.clone(),
        out: a.out.clone(),
    };
    if let Some(f) = &a.replay {
        let t = *targets.first().expect("a target");
        let input = std::fs::read(f)?;
        let (answer, heap, s) = brickcast_fuzz::replay(t, &cfg, &input)?;
        println!(
            "{}: {} in {:.2} ms, heap raised by {} bytes",
            f.display(),
            answer.as_deref().unwrap_or("accepted"),
            s * 1e3,
            heap
        );
        return Ok(true);
    }
    let mut reports: Vec<Report> = Vec::new();
    if !a.json {
        println!("| target | seeds | inputs | seconds | inputs/s | accepted | refused | crashes | peak heap MiB | heaviest input MiB | slowest ms |");
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    }
    for t in targets {
        let r = brickcast_fuzz::run(t, &cfg)?;
        if !a.json {
            println!(
                "| {} | {} | {} | {:.1} | {:.0} | {} | {} | {} | {:.1} | {:.1} | {:.2} |",
                r.target,
                r.seeds,
                r.inputs,
                r.seconds,
                r.inputs_per_second,
                r.accepted,
                r.refused,
                r.crashes.len(),
                r.peak_heap_bytes as f64 / (1 << 20) as f64,
                r.heaviest_bytes as f64 / (1 << 20) as f64,
                r.slowest_s * 1e3
            );
            for c in &r.crashes {
                eprintln!(
                    "crash in {}: {} ({})",
                    r.target,
                    c.message,
                    c.file.display()
                );
            }
        }
        reports.push(r);
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    } else {
        for r in &reports {
            eprintln!("{}: most frequent refusals:", r.target);
            for (e, n) in r.top_errors.iter().take(6) {
                eprintln!("  {n:>8}  {e}");
            }
        }
    }
    let bound = brickcast_fuzz::PEAK_BOUND * cfg.workers;
    Ok(reports
        .iter()
        .all(|r| r.crashes.is_empty() && r.peak_heap_bytes <= bound))
}
