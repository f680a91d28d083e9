//! AFL++ entry point: `BRICKCAST_FUZZ_TARGET=dicom cargo afl fuzz -i IN -o OUT target/release/brickcast-fuzz-afl`
//! (see docs/reliability.md). With `--seeds DIR` it writes the target's starting corpus instead.
#![deny(unsafe_code)]

use brickcast_fuzz::{Harness, Target};
use std::path::PathBuf;

fn target() -> Target {
    let name = std::env::var("BRICKCAST_FUZZ_TARGET").unwrap_or_else(|_| "dicom".into());
    Target::ALL
        .into_iter()
        .find(|t| t.name() == name)
        .unwrap_or_else(|| panic!("BRICKCAST_FUZZ_TARGET={name}: not a target"))
}

fn main() {
    let data =
        PathBuf::from(std::env::var("BRICKCAST_DATA").unwrap_or_else(|_| "../shared/data".into()));
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 3 && args[1] == "--seeds" {
        let n = Harness::write_seeds(target(), &data, std::path::Path::new(&args[2]))
            .expect("seeds written");
        println!("{n} seeds in {}", args[2]);
        return;
    }
    let mut h = Harness::new(target(), &data).expect("the harness sets up");
    afl::fuzz!(|input: &[u8]| {
        h.run(input);
    });
}
