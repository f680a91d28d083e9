//! Shared test helpers: where the real scans are, and analytic volumes.
#![deny(unsafe_code)]

use brickcast_volume::{BrickedVolumeBuilder, Mat4, ValueEncoding, Volume};
use std::path::PathBuf;

/// The shared data folder (`../shared/data` from the repository root), or `None` with a printed reason.
///
/// # Panics
/// In CI (`CI` set), when the folder is missing: tests on real data must run there.
pub fn data_dir() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if root.join("INDEX.md").is_file() {
        return Some(root.canonicalize().unwrap_or(root));
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "CI is set but {} is missing: real-data tests must run in CI",
            root.display()
        );
    }
    skipped(&format!(
        "{} not found; real-data test skipped",
        root.display()
    ));
    None
}

/// Reports a skipped test (or a skipped part of one) where people read the test output: written straight to
/// the process's stderr, past libtest's capture (which hides `eprintln!` of passing tests), as
/// `test NAME ... SKIP: reason` followed by `ok`.
///
/// # Panics
/// In CI (`CI` set): nothing may be skipped there (`.ci/run` installs everything the tests need).
pub fn skip(reason: &str) {
    if std::env::var_os("CI").is_some() {
        panic!("CI is set but this test would be skipped: {reason}");
    }
    skipped(reason);
}

/// Reports a part of a test that this machine cannot run (an instruction set the CPU lacks), past the
/// capture as [`skip`] does, without failing in CI: the hardware, not the set-up, decides it.
pub fn skipped(reason: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("SKIP: {reason}\n").as_bytes());
}

/// A path under the shared data folder, or `None` (skip) outside CI.
pub fn data_path(rel: &str) -> Option<PathBuf> {
    data_dir().map(|d| d.join(rel))
}

/// A volume whose stored value at voxel `(x, y, z)` is `f(x, y, z)` (rounded, clamped to u16).
pub fn volume_from_fn(dims: [usize; 3], f: impl Fn(f64, f64, f64) -> f64 + Sync) -> Volume {
    volume_from_fn_encoded(dims, ValueEncoding::identity(), f)
}

/// [`volume_from_fn`] with stored values `f` read through `encoding` (data = stored · slope + intercept).
pub fn volume_from_fn_encoded(
    dims: [usize; 3],
    encoding: ValueEncoding,
    f: impl Fn(f64, f64, f64) -> f64 + Sync,
) -> Volume {
    let mut b = BrickedVolumeBuilder::new(dims, u64::MAX).expect("test dims");
    b.fill_slices::<(), _>(|w| {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                w.values[y * dims[0] + x] = f(x as f64, y as f64, w.z as f64)
                    .round()
                    .clamp(0.0, 65535.0) as u16;
            }
        }
        Ok(())
    })
    .expect("infallible");
    Volume::new(b.finish(), [1.0; 3], Mat4::identity(), encoding).expect("valid test volume")
}

/// A reproducible uniform random source for tests: xorshift64 from `seed` (non-zero), values in `[0, 1)`.
pub fn uniform_rng(seed: u64) -> impl FnMut() -> f64 {
    assert!(seed != 0, "xorshift needs a non-zero seed");
    let mut s = seed;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}
