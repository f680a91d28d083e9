//! The `brickcast` binary as a user runs it: exit codes, refused values, output formats, closed pipes and
//! the inputs of issue #12.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn brickcast() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brickcast"))
}

fn run(args: &[&str]) -> Output {
    brickcast().args(args).output().expect("brickcast runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh folder under the target's temporary folder.
fn tmp(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Asserts a clean refusal: the exit code, no panic, and an error line that says `needle`.
fn refused(o: &Output, code: i32, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {e}");
    assert!(!e.contains("panicked"), "a panic: {e}");
    assert!(e.contains(needle), "`{needle}` not in: {e}");
}

#[test]
fn issue12_non_finite_and_out_of_range_numbers_are_usage_errors() {
    let out = tmp("numbers").join("x.png");
    let out = out.to_str().unwrap();
    for (flag, value, needle) in [
        ("--azimuth", "nan", "`azimuth` = NaN"),
        ("--azimuth", "inf", "`azimuth` = inf"),
        ("--elevation", "-inf", "`elevation`"),
        ("--roll", "NaN", "`roll`"),
        ("--azimuths", "10,nan", "`azimuth` = NaN"),
        ("--step", "-1", "`step` = -1"),
        ("--step", "nan", "`step`"),
        ("--ert", "inf", "`ert`"),
        ("--zoom", "nan", "zoom"),
        ("--size", "0x64", "width"),
    ] {
        let o = run(&["render", "demo:32x32x32", "-o", out, flag, value]);
        refused(&o, 2, needle);
    }
    // Negative numbers parse as values wherever a number is expected.
    let o = run(&[
        "render",
        "demo:32x32x32",
        "-o",
        out,
        "--size",
        "32x32",
        "--elevation",
        "-30",
        "--azimuth",
        "-45",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn issue12_exit_codes_follow_the_readme() {
    // 2: the argument parser's usage errors.
    refused(&run(&["render", "demo", "--bogus"]), 2, "--bogus");
    // 3: the input could not be read.
    let o = run(&["info", "/nonexistent/scan.nii"]);
    refused(&o, 3, "/nonexistent/scan.nii");
    // 2 as well: a value the command refuses.
    refused(
        &run(&["bench", "demo:32x32x32", "--frames", "0"]),
        2,
        "--frames 0",
    );
    // The top-level help names every command.
    let o = run(&["--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    let first = help.lines().next().unwrap();
    for c in ["render", "info", "bench", "convert", "tf", "view"] {
        assert!(first.contains(c), "`{c}` not in the summary `{first}`");
    }
}

#[test]
fn issue12_output_extension_names_the_format() {
    let d = tmp("formats");
    let args = |o: &Path| {
        run(&[
            "render",
            "demo:32x32x32",
            "--size",
            "32x32",
            "-o",
            o.to_str().unwrap(),
        ])
    };
    for (name, magic) in [
        ("a.png", &b"\x89PNG"[..]),
        ("b.jpg", &b"\xff\xd8\xff"[..]),
        ("c.JPEG", &b"\xff\xd8\xff"[..]),
    ] {
        let p = d.join(name);
        let o = args(&p);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        assert!(
            std::fs::read(&p).unwrap().starts_with(magic),
            "{name} is not what its extension says"
        );
    }
    for name in ["t2", "d.tif"] {
        let p = d.join(name);
        refused(&args(&p), 2, name);
        assert!(!p.exists(), "{name} was written");
    }
}

#[test]
fn issue12_closed_stdout_ends_quietly() {
    for args in [
        &["info", "demo:32x32x32"][..],
        &["info", "demo:32x32x32", "--json"],
        &["tf", "ct-bone"],
    ] {
        let mut child = brickcast()
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the first line is written, as `head -0` would.
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let e = stderr(&o);
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert_eq!(o.status.code(), Some(0), "{args:?}: {e}");
    }
}

#[test]
fn issue12_dicom_file_by_bare_name() {
    let Some(dir) = brickcast_testing::data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let o = brickcast()
        .args(["info", "000001.dcm", "--json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["dims"], serde_json::json!([512, 512, 275]));
}
