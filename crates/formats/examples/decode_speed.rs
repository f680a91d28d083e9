//! Decoding speed of compressed DICOM (issue #13): loads the JPEG Lossless, JPEG-LS and RLE copies of 64 LIDC
//! slices and the same 64 uncompressed files, interleaved over several rounds, and prints the median load time,
//! the decoded megabytes per second and the ratio to the uncompressed load; the JPEG 2000 series
//! `totalseg-ct-dicom-seg` is timed too (it has no uncompressed copy).
//!
//! `cargo run --release -p brickcast-formats --example decode_speed -- [DATA_DIR] [ROUNDS]`
//! (DATA_DIR defaults to `../shared/data`, ROUNDS to 7). The page cache is warm: every folder is loaded once
//! before timing.

use brickcast_formats::{load, no_progress, ReadOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let data = PathBuf::from(args.get(1).map_or("../shared/data", |s| s.as_str()));
    let rounds: usize = args.get(2).map_or(Ok(7), |s| s.parse())?;
    let comp = data.join("lidc-chest-ct-compressed-dicom");
    // The uncompressed originals of the 64 compressed slices (file names kept), copied to a temporary folder.
    let plain = std::env::temp_dir().join(format!("brickcast-decode-speed-{}", std::process::id()));
    std::fs::create_dir_all(&plain)?;
    for e in std::fs::read_dir(comp.join("rle"))? {
        let name = e?.file_name();
        std::fs::copy(
            data.join("lidc-chest-ct-dicom/dicom").join(&name),
            plain.join(&name),
        )?;
    }
    let cases: Vec<(&str, PathBuf)> = vec![
        ("uncompressed", plain.clone()),
        ("jpeg-lossless", comp.join("jpeg-lossless")),
        ("jpeg-ls-lossless", comp.join("jpeg-ls-lossless")),
        ("rle", comp.join("rle")),
        (
            "jpeg2000 (totalseg)",
            data.join("totalseg-ct-dicom-seg/dicom"),
        ),
    ];
    let time = |p: &Path| -> Result<(f64, u64, String), Box<dyn std::error::Error>> {
        let t = Instant::now();
        let (v, r) = load(
            p.to_str().ok_or("path")?,
            &ReadOptions::default(),
            &no_progress,
        )?;
        let s = t.elapsed().as_secs_f64();
        let ts = r.transfer_syntax.map(|t| t.name).unwrap_or_default();
        Ok((s, v.voxel_bytes(), ts))
    };
    for (_, p) in &cases {
        time(p)?;
    }
    let mut times = vec![Vec::new(); cases.len()];
    let mut info = vec![(0u64, String::new()); cases.len()];
    for _ in 0..rounds {
        for (i, (_, p)) in cases.iter().enumerate() {
            let (s, bytes, ts) = time(p)?;
            times[i].push(s);
            info[i] = (bytes, ts);
        }
    }
    let _ = std::fs::remove_dir_all(&plain);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let base = median(&mut times[0].clone());
    println!(
        "{:<22} {:>9} {:>11} {:>8}  transfer syntax",
        "series", "median s", "decoded MB/s", "vs plain"
    );
    for (i, (name, _)) in cases.iter().enumerate() {
        let m = median(&mut times[i]);
        let (bytes, ts) = &info[i];
        println!(
            "{name:<22} {m:>9.4} {:>11.1} {:>7.2}x  {ts}",
            *bytes as f64 / 1e6 / m,
            m / base
        );
    }
    println!(
        "({rounds} rounds, {} threads)",
        rayon::current_num_threads()
    );
    Ok(())
}
