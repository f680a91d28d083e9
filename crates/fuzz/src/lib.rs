//! `brickcast-fuzz`: a seeded mutation fuzzer for every reader of untrusted input.
//!
//! Coverage-guided fuzzers (AFL++ through `cargo afl`, libFuzzer through `cargo fuzz`) need tools or a nightly
//! toolchain this project does not have, so this is a mutation loop: seeds taken from the real scans in
//! `../shared/data` (headers as the scanners and tools wrote them, with their voxel data cut down to a few
//! slices so that a million inputs take minutes), mutated by stacked edits biased towards the header
//! ([`mutate`]), each written to a RAM-backed folder and given to the reader exactly as the command line
//! does. Every input must end in a volume or a typed error: a panic is a crash (saved, counted, reported);
//! the time of every input and the process's peak heap are recorded.
//!
//! # Invariants
//! - A run is a function of its target, seed and input count: input `i` of worker `w` is always the same bytes.
//! - Readers run with [`LIMIT_BYTES`] as their allocation limit; the heap the run may reach is bounded by
//!   [`PEAK_BOUND`] per worker.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod alloc;
pub mod mutate;
mod seeds;
mod targets;

pub use targets::Target;

use anyhow::Context as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The allocation limit the readers get while fuzzed, bytes (a header may claim any size; what it may make
/// the reader allocate is this).
pub const LIMIT_BYTES: u64 = 64 << 20;

/// The most heap a worker may hold at once, bytes: the reader's limit, its working buffers and the
/// fuzzer's own. A run over it fails.
pub const PEAK_BOUND: usize = 3 * (LIMIT_BYTES as usize);

/// What to run.
#[derive(Clone, Debug)]
pub struct Config {
    /// Inputs in all (split over the workers).
    pub inputs: u64,
    /// Stop earlier after this long (the inputs tried so far are reported).
    pub max_time: Option<Duration>,
    /// The run's seed.
    pub seed: u64,
    /// Worker threads.
    pub workers: usize,
    /// The real scans (`../shared/data`).
    pub data: PathBuf,
    /// Where crashing and slowest inputs are saved.
    pub out: PathBuf,
}

/// A panic the fuzzer found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Crash {
    /// The panic message and location.
    pub message: String,
    /// The saved input.
    pub file: PathBuf,
}

/// One target's run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// The reader fuzzed.
    pub target: &'static str,
    /// Seeds it started from.
    pub seeds: usize,
    /// Inputs tried.
    pub inputs: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Inputs per second.
    pub inputs_per_second: f64,
    /// Inputs the reader accepted (a volume, a parsed message).
    pub accepted: u64,
    /// Inputs refused with an error.
    pub refused: u64,
    /// Panics (each input saved).
    pub crashes: Vec<Crash>,
    /// The process's peak heap during the run, bytes (all workers together).
    pub peak_heap_bytes: usize,
    /// The slowest input's time, seconds.
    pub slowest_s: f64,
    /// The slowest input, saved.
    pub slowest_file: Option<PathBuf>,
    /// The most heap one input raised the process's peak by, bytes (exact with one worker; with several,
    /// another worker's allocations may be counted in).
    pub heaviest_bytes: usize,
    /// The input that did, saved.
    pub heaviest_file: Option<PathBuf>,
    /// Which error messages came most often (the first 60 characters), with counts: what the mutations
    /// reached.
    pub top_errors: Vec<(String, u64)>,
}

/// One target set up to take inputs one at a time, for an external fuzzer's loop (AFL++ through `cargo afl`:
/// `crates/fuzz/afl`). Inputs are given to the reader as the first seed's file name (`x.dcm`, `x.nii`, …).
pub struct Harness {
    ctx: targets::Context,
    seed: seeds::Seed,
    dir: PathBuf,
}

impl Harness {
    /// Sets up `target` with the seeds from `data` (their detached files written beside the input).
    pub fn new(target: Target, data: &Path) -> anyhow::Result<Self> {
        let seeds = seeds::seeds(target, data)?;
        let dir = scratch_dir(target)?;
        write_companions(&seeds, &dir)?;
        let ctx = targets::Context::new(target, &dir)?;
        let seed = seeds.into_iter().next().context("no seeds")?;
        Ok(Self { ctx, seed, dir })
    }

    /// Gives one input to the reader: `true` when accepted. A panic propagates (the external fuzzer's crash).
    pub fn run(&mut self, input: &[u8]) -> bool {
        matches!(self.answer(input), Ok(None))
    }

    /// The reader's answer to one input: `Ok(None)` accepted, `Ok(Some(error))` refused; `Err` when the
    /// harness itself failed (its scratch folder). A panic propagates.
    pub fn answer(&mut self, input: &[u8]) -> anyhow::Result<Option<String>> {
        Ok(match self.ctx.run(&self.seed, input)? {
            Outcome::Accepted => None,
            Outcome::Refused(e) => Some(e),
        })
    }

    /// Writes the seeds of `target` whose file name is the harness's (what [`Harness::run`] reads them as)
    /// into `dir`, for the external fuzzer's starting corpus; returns how many.
    pub fn write_seeds(target: Target, data: &Path, dir: &Path) -> anyhow::Result<usize> {
        let seeds = seeds::seeds(target, data)?;
        let name = seeds.first().context("no seeds")?.name.clone();
        std::fs::create_dir_all(dir)?;
        let mut n = 0;
        for (i, s) in seeds.iter().filter(|s| s.name == name).enumerate() {
            std::fs::write(dir.join(format!("seed-{i}")), &s.bytes)?;
            n += 1;
        }
        Ok(n)
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Runs one saved input (a crash, the slowest or the heaviest of a run) as the seed named `as_seed` of its
/// target would run; returns the reader's answer (`Ok(None)` accepted, `Ok(Some(error))` refused), the heap it
/// raised the peak by, and its seconds. A panic propagates.
pub fn replay(
    target: Target,
    cfg: &Config,
    input: &[u8],
) -> anyhow::Result<(Option<String>, usize, f64)> {
    let mut h = Harness::new(target, &cfg.data)?;
    alloc::reset_peak();
    let live = alloc::live();
    let t = Instant::now();
    let answer = h.answer(input)?;
    let dt = t.elapsed().as_secs_f64();
    Ok((answer, alloc::peak().saturating_sub(live), dt))
}

/// What one input did.
pub(crate) enum Outcome {
    Accepted,
    Refused(String),
}

/// Fuzzes one target.
pub fn run(target: Target, cfg: &Config) -> anyhow::Result<Report> {
    let seeds = seeds::seeds(target, &cfg.data)?;
    anyhow::ensure!(!seeds.is_empty(), "no seeds for {}", target.name());
    std::fs::create_dir_all(&cfg.out)?;
    let scratch = scratch_dir(target)?;
    // Panics are counted, not printed; the hook keeps each one's message and location for the report.
    let quiet: Box<dyn Fn(&std::panic::PanicHookInfo<'_>) + Sync + Send> = Box::new(|info| {
        LAST_PANIC.with(|p| *p.borrow_mut() = Some(info.to_string()));
    });
    let previous = std::panic::take_hook();
    std::panic::set_hook(quiet);
    let t0 = Instant::now();
    alloc::reset_peak();
    let workers = cfg.workers.max(1);
    let per_worker = cfg.inputs.div_ceil(workers as u64);
    let results: Vec<anyhow::Result<WorkerResult>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let seeds = &seeds;
                let dir = scratch.join(format!("w{w}"));
                s.spawn(move || {
                    let n = per_worker.min(cfg.inputs.saturating_sub(w as u64 * per_worker));
                    worker(target, seeds, &dir, cfg, w, n, t0)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("worker died")))
            })
            .collect()
    });
    let seconds = t0.elapsed().as_secs_f64();
    std::panic::set_hook(previous);
    let peak = alloc::peak();
    let _ = std::fs::remove_dir_all(&scratch);
    let mut report = Report {
        target: target.name(),
        seeds: seeds.len(),
        inputs: 0,
        seconds,
        inputs_per_second: 0.0,
        accepted: 0,
        refused: 0,
        crashes: Vec::new(),
        peak_heap_bytes: peak,
        slowest_s: 0.0,
        slowest_file: None,
        heaviest_bytes: 0,
        heaviest_file: None,
        top_errors: Vec::new(),
    };
    let mut errors: std::collections::HashMap<String, u64> = Default::default();
    let mut slowest: Option<(f64, Vec<u8>)> = None;
    let mut heaviest: Option<(usize, Vec<u8>)> = None;
    for r in results {
        let r = r?;
        report.inputs += r.inputs;
        report.accepted += r.accepted;
        report.refused += r.refused;
        report.crashes.extend(r.crashes);
        for (k, v) in r.errors {
            *errors.entry(k).or_default() += v;
        }
        if slowest.as_ref().is_none_or(|(t, _)| r.slowest.0 > *t) {
            slowest = Some(r.slowest);
        }
        if heaviest.as_ref().is_none_or(|(b, _)| r.heaviest.0 > *b) {
            heaviest = Some(r.heaviest);
        }
    }
    // The run's extreme inputs, saved for `--replay`.
    let save = |kind: &str, bytes: &[u8]| -> std::io::Result<PathBuf> {
        let f = cfg
            .out
            .join(format!("{kind}-{}.{}", target.name(), target.extension()));
        std::fs::write(&f, bytes)?;
        Ok(f)
    };
    if let Some((t, bytes)) = slowest {
        report.slowest_s = t;
        report.slowest_file = Some(save("slowest", &bytes)?);
    }
    if let Some((b, bytes)) = heaviest {
        report.heaviest_bytes = b;
        report.heaviest_file = Some(save("heaviest", &bytes)?);
    }
    let mut top: Vec<(String, u64)> = errors.into_iter().collect();
    top.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    top.truncate(12);
    report.top_errors = top;
    report.inputs_per_second = report.inputs as f64 / seconds.max(1e-9);
    Ok(report)
}

struct WorkerResult {
    inputs: u64,
    accepted: u64,
    refused: u64,
    crashes: Vec<Crash>,
    errors: std::collections::HashMap<String, u64>,
    slowest: (f64, Vec<u8>),
    heaviest: (usize, Vec<u8>),
}

/// The fuzz loop of one worker: inputs `0..n` of stream `w`.
fn worker(
    target: Target,
    seeds: &[seeds::Seed],
    dir: &Path,
    cfg: &Config,
    w: usize,
    n: u64,
    t0: Instant,
) -> anyhow::Result<WorkerResult> {
    std::fs::create_dir_all(dir)?;
    let mut ctx = targets::Context::new(target, dir)?;
    write_companions(seeds, dir)?;
    let mut rng =
        mutate::Rng::new(cfg.seed ^ (0x5851_f42d_4c95_7f2d_u64.wrapping_mul(w as u64 + 1)));
    let mut input = Vec::new();
    let mut r = WorkerResult {
        inputs: 0,
        accepted: 0,
        refused: 0,
        crashes: Vec::new(),
        errors: Default::default(),
        slowest: (0.0, Vec::new()),
        heaviest: (0, Vec::new()),
    };
    for i in 0..n {
        if cfg.max_time.is_some_and(|m| t0.elapsed() > m) {
            break;
        }
        let seed = &seeds[rng.below(seeds.len())];
        // One input in 64 is the seed itself, so that the accepted path keeps being exercised.
        if i % 64 == 0 {
            input.clear();
            input.extend_from_slice(&seed.bytes);
        } else {
            mutate::mutate(&seed.bytes, seed.head, seed.layout, &mut rng, &mut input);
        }
        // The peak is process-wide: what this input raised it by over the heap live before it.
        let live_before = alloc::live();
        let peak_before = alloc::peak();
        let t = Instant::now();
        let outcome =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| ctx.run(seed, &input)));
        let dt = t.elapsed().as_secs_f64();
        r.inputs += 1;
        if dt > r.slowest.0 {
            r.slowest = (dt, input.clone());
        }
        let raised = alloc::peak().saturating_sub(peak_before.max(live_before));
        if raised > r.heaviest.0 {
            r.heaviest = (raised, input.clone());
        }
        match outcome {
            Ok(Ok(Outcome::Accepted)) => r.accepted += 1,
            Ok(Ok(Outcome::Refused(e))) => {
                r.refused += 1;
                let key: String = e.chars().take(60).collect();
                *r.errors.entry(key).or_default() += 1;
            }
            Ok(Err(e)) => return Err(e),
            Err(p) => {
                let message = LAST_PANIC
                    .with(|l| l.borrow_mut().take())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a panic without a message".into());
                let file = cfg.out.join(format!(
                    "crash-{}-w{w}-{i}.{}",
                    target.name(),
                    target.extension()
                ));
                std::fs::write(&file, &input)?;
                if r.crashes.len() < 100 {
                    r.crashes.push(Crash { message, file });
                }
            }
        }
    }
    Ok(r)
}

thread_local! {
    /// The last panic's message and location on this thread (set by the run's panic hook).
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Writes the seeds' detached files (an `.nhdr`'s slices, an `.mhd`'s data) into `dir`, beside the inputs.
fn write_companions(seeds: &[seeds::Seed], dir: &Path) -> std::io::Result<()> {
    for s in seeds {
        for (name, bytes) in &s.companions {
            std::fs::write(dir.join(name), bytes)?;
        }
    }
    Ok(())
}

/// A RAM-backed scratch folder for the inputs (`/dev/shm` when there is one).
fn scratch_dir(target: Target) -> std::io::Result<PathBuf> {
    let base = if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    // Unique per run: runs of one process (the tests) may be under way at once.
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = base.join(format!(
        "brickcast-fuzz-{}-{n}-{}",
        std::process::id(),
        target.name()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d)?;
    Ok(d)
}
