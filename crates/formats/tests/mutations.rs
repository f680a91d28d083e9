//! Issue #5: every reader survives thousands of deterministic mutations of the real files (truncations, byte
//! flips, header-field edits): an error or a volume, never a panic, and never an allocation beyond a bound.

use brickcast_formats::{load, no_progress, ReadOptions};
use brickcast_testing::data_path;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Counts live and peak heap bytes.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts sizes.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        // SAFETY: `p` came from `alloc` with this layout.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocation limit given to the readers, bytes.
const LIMIT: u64 = 512 << 20;
/// No load may raise the heap by more than this over what was live before it, bytes.
const PEAK_BOUND: usize = 1 << 30;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Mutations of `data`: truncations, byte flips (in the first `head` bytes and anywhere), and, for text
/// headers, numeric field edits.
fn mutations(data: &[u8], head: usize, n: usize, seed: u64, text_header: bool) -> Vec<Vec<u8>> {
    let mut rng = Rng(seed);
    let mut out = Vec::with_capacity(n);
    let head = head.min(data.len());
    let evil = [
        "0",
        "-1",
        "-7",
        "4294967296",
        "18446744073709551615",
        "99999999999",
        "nan",
        "inf",
        "1e308",
        "",
        "x",
        "65536 65536 65536",
    ];
    for i in 0..n {
        let mut d = data.to_vec();
        match i % 4 {
            0 => d.truncate(rng.below(data.len())),
            1 => {
                for _ in 0..1 + rng.below(4) {
                    let p = rng.below(head);
                    d[p] ^= 1 << rng.below(8);
                }
            }
            2 => {
                let p = rng.below(d.len());
                d[p] = rng.next() as u8;
            }
            _ if text_header => {
                // Replace one run of digits in the header with an evil value.
                let starts: Vec<usize> = (0..head)
                    .filter(|&k| d[k].is_ascii_digit() && (k == 0 || !d[k - 1].is_ascii_digit()))
                    .collect();
                if let Some(&s) = starts.get(rng.below(starts.len())) {
                    let mut e = s;
                    while e < head && (d[e].is_ascii_digit() || d[e] == b'.') {
                        e += 1;
                    }
                    let v = evil[rng.below(evil.len())].as_bytes();
                    d.splice(s..e, v.iter().copied());
                }
            }
            _ => {
                // Binary header: overwrite an aligned 2- or 4-byte field with an extreme value.
                let p = rng.below(head.saturating_sub(4)) & !1;
                let v: [u8; 4] = match rng.below(4) {
                    0 => [0xff; 4],
                    1 => [0; 4],
                    2 => 0x7fff_ffffu32.to_le_bytes(),
                    _ => 0x8000_0000u32.to_le_bytes(),
                };
                let w = if rng.below(2) == 0 { 2 } else { 4 };
                d[p..p + w].copy_from_slice(&v[..w]);
            }
        }
        out.push(d);
    }
    out
}

/// Runs the reader on every mutation written to `target`; returns (volumes, errors).
/// Serializes the tests: the allocation counters are process-wide.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Every test holds this for its whole run, so no other test allocates while one measures.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn run(label: &str, target: &Path, input: &Path, muts: Vec<Vec<u8>>) -> (usize, usize) {
    let opts = ReadOptions {
        limit_bytes: LIMIT,
        ..Default::default()
    };
    let (mut ok, mut err) = (0, 0);
    for (i, m) in muts.into_iter().enumerate() {
        std::fs::write(target, &m).unwrap();
        let before = LIVE.load(Ordering::Relaxed);
        PEAK.store(before, Ordering::Relaxed);
        let r = std::panic::catch_unwind(|| {
            load(input.to_str().unwrap(), &opts, &no_progress).map(|_| ())
        });
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(before);
        match r {
            Ok(Ok(())) => ok += 1,
            Ok(Err(e)) => {
                let msg = e.to_string();
                assert!(!msg.is_empty());
                err += 1;
            }
            Err(_) => panic!(
                "{label}: mutation {i} panicked; saved as {}",
                keep(label, i, &m)
            ),
        }
        assert!(
            peak <= PEAK_BOUND,
            "{label}: mutation {i} allocated {peak} bytes; saved as {}",
            keep(label, i, &m)
        );
    }
    eprintln!("{label}: {ok} loaded, {err} clean errors");
    (ok, err)
}

/// Saves a failing mutation for the regression corpus.
fn keep(label: &str, i: usize, m: &[u8]) -> String {
    let p = std::env::temp_dir().join(format!("brickcast-crasher-{label}-{i}"));
    std::fs::write(&p, m).unwrap();
    p.display().to_string()
}

fn tmp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("brickcast-mut-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

#[test]
fn dicom_slice_mutations() {
    let _guard = serial();
    let Some(dir) = data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let Some(mr) = data_path("sag-anon-mr-dicom") else {
        return;
    };
    let d = tmp("dicom");
    for (src, n, seed) in [
        (dir.join("000100.dcm"), 400, 1),
        (
            mr.join(
                std::fs::read_dir(&mr)
                    .unwrap()
                    .map(|e| e.unwrap().file_name())
                    .find(|n| n.to_string_lossy().ends_with(".dcm"))
                    .unwrap(),
            ),
            400,
            2,
        ),
    ] {
        let data = std::fs::read(&src).unwrap();
        let target = d.join("slice.dcm");
        let (_, err) = run("dicom", &target, &d, mutations(&data, 2048, n, seed, false));
        assert!(err > 0);
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn nifti_mutations() {
    let _guard = serial();
    let Some(src) = data_path("totalseg-ct-nifti/example_ct.nii.gz") else {
        return;
    };
    let gz = std::fs::read(&src).unwrap();
    let mut raw = Vec::new();
    std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&gz[..]), &mut raw).unwrap();
    let d = tmp("nifti");
    run(
        "nifti",
        &d.join("m.nii"),
        &d.join("m.nii"),
        mutations(&raw, 352, 500, 3, false),
    );
    run(
        "nifti.gz",
        &d.join("m.nii.gz"),
        &d.join("m.nii.gz"),
        mutations(&gz, 64, 200, 4, false),
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn nrrd_mutations() {
    let _guard = serial();
    let Some(src) = data_path("pyradiomics-brain-mr-nrrd/brain1_image.nrrd") else {
        return;
    };
    let data = std::fs::read(&src).unwrap();
    let head = data.windows(2).position(|w| w == b"\n\n").unwrap_or(400) + 2;
    let d = tmp("nrrd");
    run(
        "nrrd",
        &d.join("m.nrrd"),
        &d.join("m.nrrd"),
        mutations(&data, head, 400, 5, true),
    );
    // A detached header with its %d file list, beside copies of the slices.
    let hs = data_path("vtk-headsq-raw").unwrap();
    for i in 1..=93 {
        std::fs::copy(
            hs.join(format!("quarter.{i}")),
            d.join(format!("quarter.{i}")),
        )
        .unwrap();
    }
    let nhdr = std::fs::read(hs.join("quarter.nhdr")).unwrap();
    run(
        "nhdr",
        &d.join("m.nhdr"),
        &d.join("m.nhdr"),
        mutations(&nhdr, nhdr.len(), 300, 6, true),
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn metaimage_mutations() {
    let _guard = serial();
    let Some(src) = data_path("vtkjs-lidc2-ct-mha/LIDC2.mha") else {
        return;
    };
    let data = std::fs::read(&src).unwrap();
    let head = data
        .windows(20)
        .position(|w| w == b"ElementDataFile = LO")
        .map(|p| p + 26)
        .unwrap_or(500);
    let d = tmp("mha");
    run(
        "mha",
        &d.join("m.mha"),
        &d.join("m.mha"),
        mutations(&data, head, 400, 7, true),
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn regression_absurd_headers_are_clean_errors() {
    let _guard = serial();
    // Hand-made crashers of the kind the mutations find: each must be an error naming the field.
    let d = tmp("abs");
    let cases: [(&str, &[u8], &str); 4] = [
        ("a.nrrd", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 100000 100000 100000\nencoding: raw\n\n", "dims"),
        ("b.mha", b"NDims = 3\nDimSize = 4294967295 4294967295 4294967295\nElementType = MET_SHORT\nElementDataFile = LOCAL\n", "dims"),
        ("c.nrrd", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 2 2 2\nspacings: 1 nan 1\nencoding: raw\n\n\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0", "spacings"),
        ("d.nhdr", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: ../../etc/passwd\n", "data file"),
    ];
    for (name, body, field) in cases {
        let p = d.join(name);
        std::fs::write(&p, body).unwrap();
        let e = load(
            p.to_str().unwrap(),
            &ReadOptions {
                limit_bytes: LIMIT,
                // As the viewer reads: data files confined to its root (the CLI follows `..`).
                data_root: Some(d.clone()),
                ..Default::default()
            },
            &no_progress,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(field) && e.contains(name), "{name}: {e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn regression_dicom_crashers_found_by_mutation() {
    let _guard = serial();
    // Two mutations once made dicom-rs allocate over a gigabyte: a VR byte flipped to an unknown VR, and an
    // SH element turned into SL with a length (10) that is no multiple of 4. Both are now clean errors.
    let Some(dir) = data_path("sag-anon-mr-dicom") else {
        return;
    };
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "dcm"))
        .collect();
    names.sort();
    let data = std::fs::read(&names[0]).unwrap();
    // (0008,0050) AccessionNumber, "SH": find its VR bytes.
    let at = data
        .windows(6)
        .position(|w| w == [0x08, 0x00, 0x50, 0x00, b'S', b'H'])
        .expect("AccessionNumber")
        + 4;
    let d = tmp("crashers");
    let target = d.join("slice.dcm");
    let mut unknown = data.clone();
    unknown[at] = b']';
    let mut misaligned = data.clone();
    misaligned[at + 1] = b'L';
    let (ok, err) = run("dicom-crashers", &target, &d, vec![unknown, misaligned]);
    assert_eq!((ok, err), (0, 2));
    let _ = std::fs::remove_dir_all(&d);
}

/// Loads `bad` as `name` in a fresh folder: it must be refused, raising the heap by under 16 MiB (the crashers
/// below are files of a few KB that once made dicom-rs reserve 0.5 to 4 GiB); returns the error.
fn refused_within_16_mib(tag: &str, name: &str, bad: &[u8]) -> String {
    let d = tmp(tag);
    let f = d.join(name);
    std::fs::write(&f, bad).unwrap();
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let r = load(f.to_str().unwrap(), &ReadOptions::default(), &no_progress);
    let peak = PEAK.load(Ordering::Relaxed).saturating_sub(before);
    let _ = std::fs::remove_dir_all(&d);
    let e = r
        .err()
        .unwrap_or_else(|| panic!("{tag}: accepted"))
        .to_string();
    assert!(
        peak < 16 << 20,
        "{tag}: {peak} bytes for a {}-byte file ({e})",
        bad.len()
    );
    e
}

#[test]
fn issue12_fuzz_crasher_implicit_vr_sequence_item_length() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom`: rtdose.dcm is implicit VR, where no VR says which elements
    // are sequences, so the pre-scan skipped them whole; the length of an element in a sequence item,
    // (300C,0006), set to 0xFF000002 made dicom-rs allocate 4 GiB. The pre-scan now takes sequences from the
    // dictionary, as dicom-rs does.
    let Some(p) = data_path("pydicom-codec-samples/rtdose.dcm") else {
        return;
    };
    let data = std::fs::read(&p).unwrap();
    // (300C,0006) with its 4-byte length 2 ("1 "), in an item.
    let at = data
        .windows(8)
        .position(|w| w == [0x0c, 0x30, 0x06, 0x00, 0x02, 0x00, 0x00, 0x00])
        .expect("(300C,0006) with length 2")
        + 4;
    let mut bad = data.clone();
    bad[at + 3] = 0xff;
    refused_within_16_mib("fuzz-crasher", "dose.dcm", &bad);
}

#[test]
fn issue12_fuzz_crasher_length_at_the_end_of_a_truncated_file() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom`: MR_small_implicit.dcm cut 3 bytes after the length of
    // (0008,0014), whose high byte became 0xFE. The pre-scan wanted 12 header bytes (an explicit long VR's),
    // found 11, asked for the rest of the file, got the same bytes and let the file through; dicom-rs
    // allocated 4 GiB. Implicit headers need 8 bytes, and a whole file cannot need more.
    let Some(p) = data_path("pydicom-codec-samples/MR_small_implicit.dcm") else {
        return;
    };
    let data = std::fs::read(&p).unwrap();
    let at = data
        .windows(4)
        .position(|w| w == [0x08, 0x00, 0x14, 0x00])
        .expect("(0008,0014)")
        + 4;
    let mut bad = data[..at + 7].to_vec();
    bad[at + 3] = 0xfe;
    refused_within_16_mib("fuzz-crasher-end", "mr.dcm", &bad);
}

#[test]
fn issue12_fuzz_crasher_command_element_in_the_data_set() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom --workers 1` (its heaviest input): six bytes of rtdose.dcm
    // changed, turning the tag (0020,0052) into (0000,0000); dicom-rs then reserved about 3 GiB (untouched, so
    // the resident memory stayed small). Command elements never belong in a file's data set: refused.
    let Some(p) = data_path("pydicom-codec-samples/rtdose.dcm") else {
        return;
    };
    let mut bad = std::fs::read(&p).unwrap();
    for (at, was, now) in [
        (869, 0x20, 0x01),
        (870, 0x20, 0x00),
        (872, 0x52, 0x00),
        (2821, 0x24, 0x01),
        (2822, 0x12, 0x00),
        (2824, 0xe8, 0x00),
    ] {
        assert_eq!(bad[at], was, "rtdose.dcm byte {at}");
        bad[at] = now;
    }
    refused_within_16_mib("fuzz-crasher-command", "dose.dcm", &bad);
}

#[test]
fn issue12_fuzz_crasher_long_group_length() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom --seed 4` (its heaviest input): three bytes of rtdose.dcm
    // turned the tag (0020,0052) into (00FF,0000), a group length 50 bytes long; dicom-rs reserved 3.6 GiB by
    // its contents. A group length is one UL: any other length is refused.
    let Some(p) = data_path("pydicom-codec-samples/rtdose.dcm") else {
        return;
    };
    let mut bad = std::fs::read(&p).unwrap();
    for (at, was, now) in [(869, 0x20, 0xff), (870, 0x20, 0xff), (872, 0x52, 0x00)] {
        assert_eq!(bad[at], was, "rtdose.dcm byte {at}");
        bad[at] = now;
    }
    refused_within_16_mib("fuzz-crasher-group-length", "dose.dcm", &bad);
}

#[test]
fn issue12_fuzz_crasher_implicit_vr_misaligned_length() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom --seed 5` (its heaviest input): in implicit-VR rtdose.dcm the
    // tag (0008,0070) became (0008,0001), a UL by the dictionary, with the 22 bytes of a manufacturer's name;
    // dicom-rs read whole UL values, lost its place and reserved 540 MB by what it read next. The pre-scan now
    // takes implicit VRs from the dictionary and checks their lengths' units as it does for explicit VRs.
    let Some(p) = data_path("pydicom-codec-samples/rtdose.dcm") else {
        return;
    };
    let mut bad = std::fs::read(&p).unwrap();
    assert_eq!(&bad[470..474], &[0x08, 0x00, 0x70, 0x00]);
    bad[472] = 0x01;
    bad[2120] = 0;
    bad[2121] = 0;
    let k = bad
        .windows(13)
        .rposition(|w| {
            w == [
                0x60, 0x8a, 0x10, 0x00, 0x78, 0x86, 0x10, 0x00, 0x08, 0x6f, 0x10, 0x00, 0x38,
            ]
        })
        .expect("the end of the dose grid");
    bad.splice(k + 5..k + 5, [0x72, 0x1c, 0xd8, 0xc9, 0x82, 0x89]);
    let e = refused_within_16_mib("fuzz-crasher-implicit-unit", "dose.dcm", &bad);
    assert!(e.contains("(0008,0001)"), "{e}");
}

#[test]
fn issue12_fuzz_crasher_delimiter_at_the_top_level() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom --seed 6 --workers 1` (its heaviest input): 693_J2KI.dcm with an
    // element and an item delimiter (FFFE,E00D) inserted before its encapsulated pixel data. The pre-scan took
    // the delimiter for the end of the data set; dicom-rs read on and reserved 3.7 GiB. Items and delimiters
    // outside any sequence are now refused.
    let Some(p) = data_path("pydicom-codec-samples/693_J2KI.dcm") else {
        return;
    };
    let mut bad = std::fs::read(&p).unwrap();
    let px = bad
        .windows(6)
        .position(|w| w == [0xe0, 0x7f, 0x10, 0x00, b'O', b'W'])
        .expect("PixelData");
    let mut insert = vec![0x08, 0x00, 0x04, 0x01, b'L', b'O', 0x12, 0x00];
    insert.extend(b"Lossy Compression ");
    insert.extend([0xfe, 0xff, 0x0d, 0xe0]);
    bad.splice(px..px, insert);
    let e = refused_within_16_mib("fuzz-crasher-delimiter", "j2k.dcm", &bad);
    assert!(e.contains("(FFFE,E00D)"), "{e}");
}

#[test]
fn issue12_fuzz_crasher_element_after_the_pixel_data() {
    let _guard = serial();
    // Found by `brickcast-fuzz --target dicom` (its heaviest input): MR_small.dcm with (0008,0021) and
    // (0008,0022) renumbered out of order, and 8 bytes inserted after the pixel data. dicom-rs then read on past
    // the pixel data into an element of unknown VR and reserved 4 GiB. The pre-scan stopped at the pixel data;
    // it now checks the elements after it too.
    let Some(p) = data_path("pydicom-codec-samples/MR_small.dcm") else {
        return;
    };
    let data = std::fs::read(&p).unwrap();
    let mut bad = data.clone();
    for (tag, now) in [
        ([0x08, 0x00, 0x21, 0x00], [0x08, 0x00, 0x21, 0xff]),
        ([0x08, 0x00, 0x22, 0x00], [0x08, 0x00, 0x32, 0x00]),
    ] {
        let at = bad
            .windows(4)
            .position(|w| w == tag)
            .expect("a tag of MR_small.dcm");
        bad[at..at + 4].copy_from_slice(&now);
    }
    // The pixel data, (7FE0,0010) OW, 8192 bytes, ends where the trailing padding element starts.
    let px = bad
        .windows(6)
        .position(|w| w == [0xe0, 0x7f, 0x10, 0x00, b'O', b'W'])
        .expect("PixelData");
    let end = px + 12 + 0x2000;
    bad.splice(end..end, [0xa9, 0x05, 0x59, 0x05, 0x69, 0x04, 0x5e, 0x03]);
    refused_within_16_mib("fuzz-crasher-trailer", "mr.dcm", &bad);
}

#[test]
fn issue12_second_pixel_data_after_the_pixel_data_is_checked_too() {
    let _guard = serial();
    // Found in review: the walk after the pixel data stopped at a second PixelData, so an element after it
    // could declare any length. MR_small.dcm with a 0-length (7FE0,0010) and an OB of 2 GiB appended.
    let Some(p) = data_path("pydicom-codec-samples/MR_small.dcm") else {
        return;
    };
    let mut bad = std::fs::read(&p).unwrap();
    bad.extend([0xe0, 0x7f, 0x10, 0x00, b'O', b'W', 0, 0, 0, 0, 0, 0]);
    bad.extend([
        0x09, 0x00, 0x00, 0x10, b'O', b'B', 0, 0, 0xff, 0xff, 0xff, 0x7f,
    ]);
    let e = refused_within_16_mib("second-pixel-data", "mr.dcm", &bad);
    assert!(e.contains("(0009,1000)"), "{e}");
}

#[test]
fn issue5_peak_memory_while_loading_stays_under_1_3x() {
    // Streaming readers: the heap never holds much more than the bricked volume itself.
    let _guard = serial();
    for rel in [
        "lidc-chest-ct-dicom/dicom",
        "totalseg-ct-nifti/ct_cropped.nii.gz",
        "totalseg-ct-nifti/example_ct.nii.gz",
    ] {
        let Some(p) = data_path(rel) else { return };
        let before = LIVE.load(Ordering::Relaxed);
        PEAK.store(before, Ordering::Relaxed);
        let (v, _) = load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress).unwrap();
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(before);
        let ratio = peak as f64 / v.storage_bytes() as f64;
        eprintln!("{rel}: peak heap {peak} bytes = {ratio:.3}x the bricked volume");
        assert!(
            ratio < 1.3,
            "{rel}: loading peaked at {ratio:.3}x the volume"
        );
    }
}
