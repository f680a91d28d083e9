//! Issue #13: compressed and multi-frame DICOM decode to exactly the values of their uncompressed originals;
//! bad codestreams and unsupported transfer syntaxes are clear errors.

use brickcast_formats::{load, no_progress, LoadReport, ReadOptions};
use brickcast_testing::data_path;
use brickcast_volume::Volume;
use std::path::{Path, PathBuf};

mod common;
use common::{lidc_sorted, TempDir};

fn open_path(p: &Path) -> (Volume, LoadReport) {
    load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress)
        .unwrap_or_else(|e| panic!("{}: {}", p.display(), e.chain()))
}

fn open(rel: &str) -> Option<(Volume, LoadReport)> {
    Some(open_path(&data_path(rel)?))
}

/// Every stored value of `v` (x fastest).
fn voxels(v: &Volume) -> Vec<u16> {
    let [nx, ny, nz] = v.dims();
    let b = v.bricks();
    let mut out = Vec::with_capacity(nx * ny * nz);
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                out.push(b.voxel([x, y, z]));
            }
        }
    }
    out
}

#[test]
fn issue13_lidc_compressed_copies_equal_the_uncompressed_series() {
    let Some((full, _)) = open("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let [nx, ny, nz] = full.dims();
    let fb = full.bricks();
    for (dir, uid) in [
        ("jpeg-lossless", "1.2.840.10008.1.2.4.70"),
        ("jpeg-ls-lossless", "1.2.840.10008.1.2.4.80"),
        ("rle", "1.2.840.10008.1.2.5"),
    ] {
        let (v, r) = open(&format!("lidc-chest-ct-compressed-dicom/{dir}")).unwrap();
        assert_eq!(v.dims(), [nx, ny, 64], "{dir}");
        assert_eq!(r.files_read, 64, "{dir}");
        assert_eq!(r.transfer_syntax.as_ref().unwrap().uid, uid, "{dir}");
        for i in 0..3 {
            assert!((v.spacing()[i] - full.spacing()[i]).abs() < 1e-9, "{dir}");
        }
        assert_eq!(v.encoding(), full.encoding(), "{dir}");
        // The 64 slices lie 1 mm apart from z = −579.8 mm: slice 100 of the full series (from −679.8 mm).
        let (m, fm) = (v.world_from_voxel().m, full.world_from_voxel().m);
        let z0 = ((m[2][3] - fm[2][3]) / fm[2][2]).round() as usize;
        assert_eq!(z0, 100, "{dir}");
        assert!(z0 + 64 <= nz);
        for i in 0..3 {
            assert!(
                (m[i][3] - (fm[i][3] + fm[i][2] * z0 as f64)).abs() < 1e-6,
                "{dir}"
            );
        }
        let b = v.bricks();
        let mut differ = 0usize;
        for z in 0..64 {
            for y in 0..ny {
                for x in 0..nx {
                    differ += (b.voxel([x, y, z]) != fb.voxel([x, y, z0 + z])) as usize;
                }
            }
        }
        assert_eq!(
            differ, 0,
            "{dir}: {differ} voxels differ from the uncompressed series"
        );
    }
}

#[test]
fn issue13_compressed_mr_small_decodes_to_mr_small() {
    let Some((plain, _)) = open("pydicom-codec-samples/MR_small.dcm") else {
        return;
    };
    let want = voxels(&plain);
    for (f, uid) in [
        ("MR_small_RLE.dcm", "1.2.840.10008.1.2.5"),
        ("MR_small_jp2klossless.dcm", "1.2.840.10008.1.2.4.90"),
        ("MR_small_jpeg_ls_lossless.dcm", "1.2.840.10008.1.2.4.80"),
        ("MR_small_bigendian.dcm", "1.2.840.10008.1.2.2"),
        ("MR_small_implicit.dcm", "1.2.840.10008.1.2"),
    ] {
        let (v, r) = open(&format!("pydicom-codec-samples/{f}")).unwrap();
        // The named file is the one read, though its folder holds the others at the same position.
        assert_eq!(r.transfer_syntax.as_ref().unwrap().uid, uid, "{f}");
        assert_eq!(v.dims(), [64, 64, 1], "{f}");
        assert_eq!(v.encoding(), plain.encoding(), "{f}");
        assert!(voxels(&v) == want, "{f}: values differ from MR_small.dcm");
    }
}

#[test]
fn issue13_lossy_jpeg2000_ct_loads() {
    let Some((v, r)) = open("pydicom-codec-samples/693_J2KI.dcm") else {
        return;
    };
    assert_eq!(v.dims(), [512, 512, 1]);
    assert_eq!(r.transfer_syntax.unwrap().uid, "1.2.840.10008.1.2.4.91");
    // pydicom with OpenJPEG gives stored values −2971..2836 (signed, BitsStored 14), intercept −1024.
    assert_eq!(v.value_range(), (-3995.0, 1812.0));
}

#[test]
fn issue13_rt_dose_is_one_volume_in_one_file() {
    let Some((dose, r)) = open("pydicom-codec-samples/rtdose.dcm") else {
        return;
    };
    let (rle, r2) = open("pydicom-codec-samples/rtdose_rle.dcm").unwrap();
    assert_eq!(r2.transfer_syntax.unwrap().uid, "1.2.840.10008.1.2.5");
    assert_eq!(r.transfer_syntax.unwrap().uid, "1.2.840.10008.1.2");
    for v in [&dose, &rle] {
        assert_eq!(v.dims(), [10, 10, 15]);
        assert_eq!(v.spacing(), [10.0, 10.0, 5.0]);
        // Stored 795000..1254000 (pydicom), × DoseGridScaling 1e-6: Gy.
        let (lo, hi) = v.value_range();
        assert!(
            (lo - 0.795).abs() < 1e-9 && (hi - 1.254).abs() < 1e-9,
            "{lo}..{hi}"
        );
        let m = v.world_from_voxel().m;
        assert!((m[2][3] + 761.87).abs() < 1e-6 && (m[2][2] - 5.0).abs() < 1e-9);
    }
    assert_eq!(r.files_read, 1);
    assert!(voxels(&dose) == voxels(&rle));
    assert_eq!(dose.encoding(), rle.encoding());
}

#[test]
fn issue13_jpeg2000_siemens_series_loads() {
    let Some((v, r)) = open("totalseg-ct-dicom-seg/dicom") else {
        return;
    };
    assert_eq!(v.dims(), [512, 512, 20]);
    let s = v.spacing();
    assert!(
        (s[0] - 0.977).abs() < 1e-3 && (s[1] - 0.977).abs() < 1e-3 && (s[2] - 2.0).abs() < 1e-6,
        "{s:?}"
    );
    assert_eq!(v.value_range(), (-1024.0, 1839.0));
    assert_eq!(r.transfer_syntax.unwrap().uid, "1.2.840.10008.1.2.4.90");
    assert_eq!(r.files_read, 20);
}

/// Replaces the transfer syntax UID in a file's meta group by another of the same length.
fn with_syntax(src: &Path, from: &str, to: &str, dst: &Path) {
    assert_eq!(from.len(), to.len());
    let mut b = std::fs::read(src).unwrap();
    let at = b
        .windows(from.len())
        .position(|w| w == from.as_bytes())
        .expect("the UID in the meta group");
    b[at..at + to.len()].copy_from_slice(to.as_bytes());
    std::fs::write(dst, b).unwrap();
}

#[test]
fn issue13_unsupported_syntaxes_are_named() {
    let Some(src) = data_path("pydicom-codec-samples/MR_small_jp2klossless.dcm") else {
        return;
    };
    let t = TempDir::new("issue13-syntax");
    for (uid, name) in [
        (
            "1.2.840.10008.1.2.4.92",
            "JPEG 2000 Part 2 Multi-component Image Compression (Lossless Only)",
        ),
        ("1.2.840.10008.1.2.4.99", "unknown transfer syntax"),
    ] {
        let p = t.0.join("x.dcm");
        with_syntax(&src, "1.2.840.10008.1.2.4.90", uid, &p);
        let e = load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("transfer syntax {uid} ({name}) is not supported")),
            "{e}"
        );
    }
}

/// A little xorshift for mutations.
fn rng(mut s: u64) -> impl FnMut() -> u64 {
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    }
}

#[test]
fn issue13_corrupt_codestreams_are_errors_naming_the_file_and_frame() {
    let mut files = vec![];
    for f in [
        "pydicom-codec-samples/MR_small_RLE.dcm",
        "pydicom-codec-samples/MR_small_jp2klossless.dcm",
        "pydicom-codec-samples/MR_small_jpeg_ls_lossless.dcm",
        "pydicom-codec-samples/rtdose_rle.dcm",
        "lidc-chest-ct-compressed-dicom/jpeg-lossless/000002.dcm",
    ] {
        let Some(p) = data_path(f) else {
            return;
        };
        files.push(p);
    }
    let t = TempDir::new("issue13-corrupt");
    let mut next = rng(0x5eed_1313);
    for src in &files {
        let data = std::fs::read(src).unwrap();
        // The fragments begin after the PixelData header (7FE0,0010) OB with undefined length.
        let px = data
            .windows(12)
            .rposition(|w| w[..4] == [0xe0, 0x7f, 0x10, 0x00] && w[8..] == [0xff; 4])
            .expect("encapsulated PixelData")
            + 12;
        let p = t.0.join("c.dcm");
        // Truncated in the middle of the last fragment: the pre-scan finds no delimiter.
        std::fs::write(&p, &data[..(px + data.len()) / 2]).unwrap();
        let e = load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress).unwrap_err();
        assert!(
            e.chain().contains("encapsulated pixel data"),
            "{}",
            e.chain()
        );
        // Bytes of the codestream overwritten: an error naming the file and the frame, or (the codec cannot
        // always tell) a volume; never a panic.
        let mut refused = 0;
        for _ in 0..40 {
            let mut bad = data.clone();
            let start = px + 24;
            for _ in 0..1 + next() % 8 {
                let i = start + (next() as usize) % (bad.len() - start - 8);
                bad[i] = next() as u8;
            }
            std::fs::write(&p, &bad).unwrap();
            if let Err(e) = load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress) {
                let c = e.chain();
                assert!(c.contains("c.dcm"), "{c}");
                refused += 1;
                if c.contains("(7FE0,0010)") {
                    assert!(c.contains("frame "), "{c}");
                }
            }
        }
        eprintln!(
            "{}: {refused} of 40 corrupted codestreams refused",
            src.display()
        );
    }
}

/// Writes an Enhanced CT file holding LIDC slices `files` twice, as stacks "1" and "2" (the second with the
/// values inverted), the frames stored in shuffled order, geometry in per-frame and shared functional groups.
fn write_enhanced_ct(files: &[(f64, PathBuf)], out: &Path) {
    use dicom_core::value::DataSetSequence;
    use dicom_core::{DataElement, PrimitiveValue, VR};
    use dicom_dictionary_std::tags;
    use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
    let ds = |tag, v: &str| DataElement::new(tag, VR::DS, PrimitiveValue::from(v));
    let seq = |tag, items: Vec<InMemDicomObject>| {
        DataElement::new(tag, VR::SQ, DataSetSequence::from(items))
    };
    let item = |els: Vec<DataElement<InMemDicomObject>>| InMemDicomObject::from_element_iter(els);
    let first = dicom_object::open_file(&files[0].1).unwrap();
    let get = |tag| first.element(tag).unwrap().to_str().unwrap().to_string();
    let (ipp0, iop, ps) = (
        get(tags::IMAGE_POSITION_PATIENT),
        get(tags::IMAGE_ORIENTATION_PATIENT),
        get(tags::PIXEL_SPACING),
    );
    let xy: Vec<&str> = ipp0.split('\\').collect();
    let mut order: Vec<(usize, usize)> = (0..2)
        .flat_map(|s| (0..files.len()).map(move |i| (s, i)))
        .collect();
    // Shuffled: the reader sorts by position, never by frame order.
    order.sort_by_key(|&(s, i)| (i * 7 + s * 3) % 5);
    let mut pixels: Vec<u16> = Vec::new();
    let mut per_frame = Vec::new();
    for &(stack, i) in &order {
        let o = dicom_object::open_file(&files[i].1).unwrap();
        let b = o.element(tags::PIXEL_DATA).unwrap().to_bytes().unwrap();
        pixels.extend(b.chunks_exact(2).map(|c| {
            let v = u16::from_le_bytes([c[0], c[1]]);
            if stack == 0 {
                v
            } else {
                4095 - v.min(4095)
            }
        }));
        per_frame.push(item(vec![
            seq(
                tags::PLANE_POSITION_SEQUENCE,
                vec![item(vec![ds(
                    tags::IMAGE_POSITION_PATIENT,
                    &format!("{}\\{}\\{}", xy[0], xy[1], files[i].0),
                )])],
            ),
            seq(
                tags::FRAME_CONTENT_SEQUENCE,
                vec![item(vec![DataElement::new(
                    tags::STACK_ID,
                    VR::SH,
                    PrimitiveValue::from(if stack == 0 { "1" } else { "2" }),
                )])],
            ),
        ]));
    }
    let shared = item(vec![
        seq(
            tags::PLANE_ORIENTATION_SEQUENCE,
            vec![item(vec![ds(tags::IMAGE_ORIENTATION_PATIENT, &iop)])],
        ),
        seq(
            tags::PIXEL_MEASURES_SEQUENCE,
            vec![item(vec![ds(tags::PIXEL_SPACING, &ps)])],
        ),
        seq(
            tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
            vec![item(vec![
                ds(tags::RESCALE_INTERCEPT, "-1000"),
                ds(tags::RESCALE_SLOPE, "1"),
            ])],
        ),
    ]);
    let us = |tag, v: u16| DataElement::new(tag, VR::US, PrimitiveValue::from(v));
    let ui = |tag, v: &str| DataElement::new(tag, VR::UI, PrimitiveValue::from(v));
    let obj = InMemDicomObject::from_element_iter([
        ui(tags::SOP_CLASS_UID, "1.2.840.10008.5.1.4.1.1.2.1"),
        ui(tags::SOP_INSTANCE_UID, "2.25.1313"),
        DataElement::new(tags::MODALITY, VR::CS, PrimitiveValue::from("CT")),
        ui(tags::SERIES_INSTANCE_UID, "2.25.1313.1"),
        DataElement::new(
            tags::NUMBER_OF_FRAMES,
            VR::IS,
            PrimitiveValue::from((2 * files.len()).to_string()),
        ),
        seq(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE, vec![shared]),
        seq(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE, per_frame),
        us(tags::SAMPLES_PER_PIXEL, 1),
        DataElement::new(
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            PrimitiveValue::from("MONOCHROME2"),
        ),
        us(tags::ROWS, 512),
        us(tags::COLUMNS, 512),
        us(tags::BITS_ALLOCATED, 16),
        us(tags::BITS_STORED, 16),
        us(tags::HIGH_BIT, 15),
        us(tags::PIXEL_REPRESENTATION, 0),
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(pixels.into())),
    ]);
    let file = obj
        .with_meta(
            FileMetaTableBuilder::new()
                .transfer_syntax("1.2.840.10008.1.2.1")
                .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.2.1")
                .media_storage_sop_instance_uid("2.25.1313"),
        )
        .unwrap();
    file.write_to_file(out).unwrap();
}

#[test]
fn issue13_enhanced_ct_frames_and_stacks_become_volumes() {
    let Some(sorted) = lidc_sorted() else {
        return;
    };
    let (full, _) = open("lidc-chest-ct-dicom/dicom").unwrap();
    let t = TempDir::new("issue13-enhanced");
    let p = t.0.join("enhanced.dcm");
    write_enhanced_ct(&sorted[100..108], &p);
    let opts = |series| ReadOptions {
        series,
        ..Default::default()
    };
    let (v, r) = load(p.to_str().unwrap(), &opts(None), &no_progress).unwrap();
    // Two stacks at the same positions: two volumes, never one with duplicates dropped.
    assert_eq!(r.series.len(), 2, "{:?}", r.series);
    assert!(r.series.iter().all(|s| s.slices == 8));
    assert!(
        r.notes.iter().all(|n| !n.contains("duplicate")),
        "{:?}",
        r.notes
    );
    let (v2, r2) = load(p.to_str().unwrap(), &opts(Some(1)), &no_progress).unwrap();
    assert_eq!(r2.chosen_series, Some(1));
    let (a, b) = if r.series[0].description.contains("stack 1") {
        (v, v2)
    } else {
        (v2, v)
    };
    assert_eq!(a.dims(), [512, 512, 8]);
    assert_eq!(a.encoding(), full.encoding());
    let (m, fm) = (a.world_from_voxel().m, full.world_from_voxel().m);
    for i in 0..3 {
        for j in 0..4 {
            assert!(
                (m[i][j] - fm[i][j] - if j == 3 { fm[i][2] * 100.0 } else { 0.0 }).abs() < 1e-6
            );
        }
    }
    let (ab, bb, fb) = (a.bricks(), b.bricks(), full.bricks());
    for z in 0..8 {
        for y in (0..512).step_by(3) {
            for x in 0..512 {
                let want = fb.voxel([x, y, 100 + z]);
                assert_eq!(ab.voxel([x, y, z]), want);
                assert_eq!(bb.voxel([x, y, z]), 4095 - want.min(4095));
            }
        }
    }
}
