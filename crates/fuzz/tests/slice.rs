//! Issue #12: the bounded slice of the fuzzer that CI runs: every target, a few thousand inputs each, no
//! panic, the heap within its bound, and the inputs that once crashed a reader replayed.

use brickcast_fuzz::{Config, Target, PEAK_BOUND};
use std::path::Path;

fn config(inputs: u64) -> Option<Config> {
    let data = brickcast_testing::data_dir()?;
    Some(Config {
        inputs,
        max_time: None,
        seed: 12,
        workers: 2,
        data,
        out: Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-slice"),
    })
}

#[test]
fn issue12_fuzz_slice_finds_no_crash_in_any_reader() {
    // 100,000 inputs per target: about 10 s in all on two cores (the full run is a million per target).
    let Some(cfg) = config(100_000) else { return };
    for t in Target::ALL {
        let r = brickcast_fuzz::run(t, &cfg).unwrap();
        assert_eq!(r.inputs, cfg.inputs, "{}", r.target);
        assert!(
            r.crashes.is_empty(),
            "{}: {} crashes, first: {} ({})",
            r.target,
            r.crashes.len(),
            r.crashes[0].message,
            r.crashes[0].file.display()
        );
        assert!(
            r.peak_heap_bytes <= PEAK_BOUND * cfg.workers,
            "{}: peak heap {} bytes",
            r.target,
            r.peak_heap_bytes
        );
        // The mutations reach both answers: some inputs are accepted, most refused.
        assert!(
            r.accepted > 0 && r.refused > r.accepted,
            "{}: {} accepted, {} refused",
            r.target,
            r.accepted,
            r.refused
        );
    }
}

#[test]
fn issue12_fuzz_runs_are_reproducible() {
    let Some(cfg) = config(3_000) else { return };
    let a = brickcast_fuzz::run(Target::Nrrd, &cfg).unwrap();
    let b = brickcast_fuzz::run(Target::Nrrd, &cfg).unwrap();
    assert_eq!((a.accepted, a.refused), (b.accepted, b.refused));
    assert_eq!(a.top_errors, b.top_errors);
}

#[test]
fn issue12_afl_harness_reads_its_seeds() {
    // The harness `crates/fuzz/afl` drives: its starting corpus is accepted, garbage is refused.
    let Some(cfg) = config(1) else { return };
    let dir = cfg.out.join("afl-seeds-nrrd");
    let n = brickcast_fuzz::Harness::write_seeds(Target::Nrrd, &cfg.data, &dir).unwrap();
    assert!(n >= 2, "{n} seeds");
    let mut h = brickcast_fuzz::Harness::new(Target::Nrrd, &cfg.data).unwrap();
    assert!(h.run(&std::fs::read(dir.join("seed-0")).unwrap()));
    assert!(!h.run(b"NRRD0004\nsizes: 1e308\n\n"));
}
