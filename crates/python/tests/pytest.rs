//! The Python package's tests: builds the wheel (maturin, through `pip install`) into a virtualenv and runs
//! the pytest suite in `tests/python` on the real scans, against the command line built from the same tree.
//!
//! The virtualenv is `target/python-test-venv`, made on the first run from `tests/requirements.txt` (PyPI)
//! and reused while that file is unchanged. The package and the command line are built into their own
//! target folder (`target/python-build`): the `cargo test` that runs this holds the lock on `target/`.
//! Without `python3` (or offline, before the virtualenv exists) the test skips with the reason; in CI it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `cmd`; `Err` with its output when it fails to start or exits non-zero.
fn run(cmd: &mut Command) -> Result<(), String> {
    let what = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| format!("{what}: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    Err(format!(
        "{what}: {}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    ))
}

/// `python -m pip install`, quietly.
fn pip_install(python: &Path) -> Command {
    let mut c = Command::new(python);
    c.args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
    ]);
    c
}

/// The test virtualenv's interpreter, made (or brought up to date with the requirements) now.
fn venv(root: &Path) -> Result<PathBuf, String> {
    let venv = root.join("target/python-test-venv");
    let python = venv.join("bin/python");
    let reqs = root.join("crates/python/tests/requirements.txt");
    let wanted = std::fs::read_to_string(&reqs).map_err(|e| format!("{}: {e}", reqs.display()))?;
    let stamp = venv.join("requirements.installed");
    if python.is_file() && std::fs::read_to_string(&stamp).ok().as_deref() == Some(&wanted) {
        return Ok(python);
    }
    run(Command::new("python3")
        .args(["-m", "venv", "--clear"])
        .arg(&venv))?;
    run(pip_install(&python).arg("-r").arg(&reqs))?;
    std::fs::write(&stamp, wanted).map_err(|e| format!("{}: {e}", stamp.display()))?;
    Ok(python)
}

#[test]
fn issue15_python_package_passes_its_pytest_suite_on_real_scans() {
    let Some(data) = brickcast_testing::data_dir() else {
        return;
    };
    let root = repo().canonicalize().expect("repository root");
    let python = match venv(&root) {
        Ok(p) => p,
        Err(e) => {
            return brickcast_testing::skip(&format!(
                "no Python test environment ({e}); the Python package's tests skipped"
            ))
        }
    };
    let bin = python.parent().expect("venv bin").to_path_buf();
    let path = std::env::join_paths(std::iter::once(bin.clone()).chain(std::env::split_paths(
        &std::env::var_os("PATH").unwrap_or_default(),
    )))
    .expect("PATH");
    let target = root.join("target/python-build");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    // The package, as a user installs it (`pip install ./crates/python`), built by maturin in release mode.
    run(pip_install(&python)
        .args(["--no-deps", "--no-build-isolation", "--force-reinstall"])
        .arg(root.join("crates/python"))
        .env("PATH", &path)
        .env("CARGO_TARGET_DIR", &target))
    .unwrap_or_else(|e| panic!("building the Python package: {e}"));
    // The command line whose PNGs the package must reproduce.
    run(Command::new(&cargo)
        .args(["build", "--release", "--quiet", "-p", "brickcast"])
        .current_dir(&root)
        .env("CARGO_TARGET_DIR", &target))
    .unwrap_or_else(|e| panic!("building the command line: {e}"));
    let status = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs"])
        .arg(root.join("crates/python/tests/python"))
        .current_dir(&root)
        .env("PATH", &path)
        .env("BRICKCAST_DATA", &data)
        .env("BRICKCAST_CLI", target.join("release/brickcast"))
        .status()
        .expect("pytest starts");
    assert!(status.success(), "pytest failed: {status}");
}
