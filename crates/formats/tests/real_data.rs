//! Issue #5: `info` facts of every dataset in ../shared/data match its README.txt, DICOM traps included.

use brickcast_formats::{load, no_progress, FormatError, LoadReport, ReadOptions};
use brickcast_testing::data_path;
use brickcast_volume::Volume;
use std::path::{Path, PathBuf};

mod common;
use common::TempDir;

fn open(rel: &str) -> Option<(Volume, LoadReport)> {
    let p = data_path(rel)?;
    Some(
        load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress)
            .unwrap_or_else(|e| panic!("{rel}: {e}")),
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn assert_geometry(v: &Volume, dims: [usize; 3], spacing: [f64; 3], range: (f64, f64)) {
    assert_eq!(v.dims(), dims);
    for i in 0..3 {
        assert!(
            close(v.spacing()[i], spacing[i], 1e-3),
            "spacing {:?} vs {spacing:?}",
            v.spacing()
        );
    }
    let (lo, hi) = v.value_range();
    assert!(
        close(lo, range.0, 0.01) && close(hi, range.1, 0.01),
        "value range {lo}..{hi} vs {range:?}"
    );
}

#[test]
fn lidc_chest_ct() {
    let Some((v, r)) = open("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    assert_geometry(
        &v,
        [512, 512, 275],
        [0.78125, 0.78125, 1.0],
        (-1000.0, 1979.0),
    );
    assert_eq!(
        (r.format.as_str(), r.files_read, r.files_skipped.len()),
        ("dicom", 275, 1)
    );
    assert_eq!(v.metadata.modality.as_deref(), Some("CT"));
    let m = v.world_from_voxel().m;
    // Plain axial, first slice at (-201.0, -59.0, -679.8): slices sorted by position, z ascending.
    assert!(
        close(m[0][3], -201.0, 1e-3) && close(m[1][3], -59.0, 1e-3) && close(m[2][3], -679.8, 1e-3)
    );
    assert!(close(m[2][2], 1.0, 1e-6));
}

#[test]
fn ge_tilted_ct_with_variable_spacing() {
    let Some((v, r)) = open("dcmqa-ct-tilt-dicom/In/GE") else {
        return;
    };
    assert_eq!(r.files_read, 28);
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("variable slice spacing") && n.contains("resampled")),
        "{:?}",
        r.notes
    );
    assert!(
        r.notes.iter().any(|n| n.contains("gantry tilt 18.5")),
        "{:?}",
        r.notes
    );
    assert_eq!(&v.dims()[..2], &[512, 512]);
    // Values already HU, signed: -1500 .. 2121 (resampling interpolates between slices, so the maximum can
    // only shrink).
    let (lo, hi) = v.value_range();
    assert_eq!(lo, -1500.0);
    assert!(hi <= 2121.0 && hi > 2000.0);
    // The tilt shears the slice axis: IOP 1\0\0\0\0.948\-0.317, slices stepping along z but also along y.
    let m = v.world_from_voxel().m;
    assert!(close(m[1][1], 0.4883 * 0.948, 1e-3) && close(m[2][1], -0.4883 * 0.317, 1e-3));
    assert!(
        m[1][2].abs() < 1e-6 && m[2][2] > 1.0,
        "slice step {:?}",
        [m[0][2], m[1][2], m[2][2]]
    );
    // --no-resample turns variable spacing into an error that names it.
    let p = data_path("dcmqa-ct-tilt-dicom/In/GE").unwrap();
    let e = load(
        p.to_str().unwrap(),
        &ReadOptions {
            resample: false,
            ..Default::default()
        },
        &no_progress,
    )
    .unwrap_err();
    assert!(e.to_string().contains("variable slice spacing"), "{e}");
}

#[test]
fn oblique_sagittal_mr() {
    let Some((v, r)) = open("sag-anon-mr-dicom") else {
        return;
    };
    assert_geometry(&v, [256, 256, 192], [0.859375, 0.859375, 0.9], (0.0, 713.0));
    assert_eq!(r.files_read, 192);
    // world_from_voxel columns: IOP row direction × column spacing, IOP column direction × row spacing, and
    // the slice step, which for this series is along the normal (row × column) at 0.9 mm.
    let iop = [0.0538, 0.9650, 0.2566, 0.0181, 0.2560, -0.9665];
    let m = v.world_from_voxel().m;
    for i in 0..3 {
        assert!(close(m[i][0], iop[i] * 0.859375, 2e-3), "column 0: {:?}", m);
        assert!(
            close(m[i][1], iop[3 + i] * 0.859375, 2e-3),
            "column 1: {:?}",
            m
        );
    }
    let n = [
        iop[1] * iop[5] - iop[2] * iop[4],
        iop[2] * iop[3] - iop[0] * iop[5],
        iop[0] * iop[4] - iop[1] * iop[3],
    ];
    let step = [m[0][2], m[1][2], m[2][2]];
    let along = step.iter().zip(n).map(|(a, b)| a * b).sum::<f64>();
    assert!(
        close(along.abs(), 0.9, 2e-3),
        "slice step {step:?} along the normal {along}"
    );
}

#[test]
fn nifti_int32_ct_and_int16_cta() {
    if let Some((v, r)) = open("totalseg-ct-nifti/example_ct.nii.gz") {
        assert_geometry(&v, [122, 101, 112], [3.0, 3.0, 3.0], (-1207.0, 3382.0));
        assert_eq!(r.dtype, "i32");
        // RAS affine turned LPS: x and y flip sign.
        assert!(v.world_from_voxel().m[0][0] < 0.0 && v.world_from_voxel().m[1][1] < 0.0);
    }
    if let Some((v, r)) = open("totalseg-ct-nifti/ct_cropped.nii.gz") {
        assert_geometry(&v, [120, 126, 164], [1.5, 1.5, 1.5], (-1078.0, 3343.0));
        assert_eq!(r.dtype, "i16");
    }
}

#[test]
fn nifti_uint8_with_scl_slope() {
    let Some((v, r)) = open("prism-avm-cta-nifti/AVM.nii.gz") else {
        return;
    };
    assert_geometry(&v, [337, 319, 154], [0.5469, 0.5469, 1.0], (0.0, 563.2));
    assert!(close(r.rescale[0], 2.2086, 1e-4));
    assert_eq!(r.dtype, "u8");
}

#[test]
fn nifti_mni_template() {
    let Some((v, _)) =
        open("nilearn-mni152-t1-nifti/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")
    else {
        return;
    };
    assert_geometry(&v, [197, 233, 189], [1.0, 1.0, 1.0], (0.0, 255.0));
}

#[test]
fn nrrd_gzip_anisotropic_mr() {
    let Some((v, r)) = open("pyradiomics-brain-mr-nrrd/brain1_image.nrrd") else {
        return;
    };
    assert_geometry(&v, [256, 256, 25], [0.78125, 0.78125, 6.5], (0.0, 3057.0));
    assert_eq!(r.format, "nrrd");
    // space directions (0.78,0,0) (0,-0.78,0) (0,0,6.5) in LPS.
    assert!(v.world_from_voxel().m[1][1] < 0.0);
}

#[test]
fn nrrd_detached_slice_list() {
    let Some((v, r)) = open("vtk-headsq-raw/quarter.nhdr") else {
        return;
    };
    assert_geometry(&v, [64, 64, 93], [3.2, 3.2, 1.5], (0.0, 3926.0));
    assert_eq!(r.files_read, 93);
}

#[test]
fn metaimage_zlib_with_direction_matrix() {
    let Some((v, r)) = open("vtkjs-lidc2-ct-mha/LIDC2.mha") else {
        return;
    };
    assert_geometry(&v, [256, 256, 133], [1.40625, 1.40625, 2.5], (0.0, 255.0));
    assert_eq!(r.format, "metaimage");
    let m = v.world_from_voxel().m;
    // TransformMatrix flips y and z.
    assert!(m[1][1] < 0.0 && m[2][2] < 0.0);
    assert!(close(m[1][3], 360.0, 1e-6));
}

/// The LIDC slice files in slice order (by ImagePositionPatient z, read here independently of the loader).
fn lidc_files() -> Option<Vec<PathBuf>> {
    Some(common::lidc_sorted()?.into_iter().map(|x| x.1).collect())
}

fn load_dir(d: &Path, opts: &ReadOptions) -> Result<(Volume, LoadReport), FormatError> {
    load(d.to_str().unwrap(), opts, &no_progress)
}

#[test]
fn assembled_folders_shuffled_missing_duplicate_foreign_and_two_series() {
    let Some(files) = lidc_files() else { return };
    let Some(mr) = data_path("sag-anon-mr-dicom") else {
        return;
    };
    let first40 = &files[100..140];
    // Shuffled names (reverse order, names that sort against the slice order) plus a README and garbage.
    let t = TempDir::new("shuffle");
    for (i, f) in first40.iter().enumerate() {
        std::fs::copy(f, t.0.join(format!("img{:03}", 40 - i))).unwrap();
    }
    std::fs::write(t.0.join("README.txt"), "not dicom").unwrap();
    std::fs::write(t.0.join("zero.dcm"), b"").unwrap();
    let (v, r) = load_dir(&t.0, &ReadOptions::default()).unwrap();
    assert_eq!(v.dims(), [512, 512, 40]);
    assert_eq!(r.files_skipped.len(), 2);
    assert!(
        close(v.world_from_voxel().m[2][3], -579.8, 1e-3),
        "sorted by position, not by name: {:?}",
        v.world_from_voxel()
    );
    // A missing slice: detected, reported and resampled.
    std::fs::remove_file(t.0.join("img020")).unwrap();
    let (v, r) = load_dir(&t.0, &ReadOptions::default()).unwrap();
    assert!(
        r.notes.iter().any(|n| n.contains("missing slice")),
        "{:?}",
        r.notes
    );
    assert_eq!(v.dims()[2], 40);
    assert!(load_dir(
        &t.0,
        &ReadOptions {
            resample: false,
            ..Default::default()
        }
    )
    .unwrap_err()
    .to_string()
    .contains("missing slice"));
    // A duplicated slice: detected and dropped.
    std::fs::copy(&first40[5], t.0.join("dup")).unwrap();
    std::fs::copy(&first40[19], t.0.join("img020")).unwrap();
    let (v, r) = load_dir(&t.0, &ReadOptions::default()).unwrap();
    assert_eq!(v.dims()[2], 40);
    assert!(
        r.notes.iter().any(|n| n.contains("duplicate")),
        "{:?}",
        r.notes
    );
    // Two series in one folder: the larger is taken, the other listed and selectable.
    let mut mrs: Vec<PathBuf> = std::fs::read_dir(&mr)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "dcm"))
        .collect();
    // Named by instance number, which follows the slice order in this series.
    mrs.sort();
    mrs.truncate(30);
    for (i, f) in mrs.iter().enumerate() {
        std::fs::copy(f, t.0.join(format!("mr{i}"))).unwrap();
    }
    let (v, r) = load_dir(&t.0, &ReadOptions::default()).unwrap();
    assert_eq!(r.series.len(), 2);
    assert_eq!(v.dims(), [512, 512, 40]);
    let (v, _) = load_dir(
        &t.0,
        &ReadOptions {
            series: Some(1),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(v.dims(), [256, 256, 30]);
    assert!(load_dir(
        &t.0,
        &ReadOptions {
            series: Some(5),
            ..Default::default()
        }
    )
    .is_err());
}

#[test]
fn folder_without_slices_is_an_error() {
    let t = TempDir::new("empty");
    std::fs::write(t.0.join("a.txt"), "hello").unwrap();
    let e = load_dir(&t.0, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, FormatError::NoVolume { .. }), "{e}");
    assert!(
        e.to_string().contains("a.txt"),
        "the error names the file: {e}"
    );
}

#[test]
fn phantom_orientation_is_known() {
    let (v, r) = load("demo:64x64x64", &ReadOptions::default(), &no_progress).unwrap();
    assert_eq!(r.format, "phantom");
    let m = v.world_from_voxel();
    // Voxel x → patient left, y → posterior, z → superior (LPS), centred on the origin.
    assert!(m.m[0][0] > 0.0 && m.m[1][1] > 0.0 && m.m[2][2] > 0.0);
    let c = m.transform_point([31.5, 31.5, 31.5]);
    assert!(c.iter().all(|x| x.abs() < 1e-9));
    // The face (nose) is anterior (low y), the vertex superior (high z).
    let b = v.bricks();
    let hu = |x, y, z| v.encoding().to_value(b.voxel([x, y, z]) as f64);
    assert!(hu(32, 2, 31) > -500.0, "nose at the front");
    assert!(hu(32, 61, 31) < -900.0, "air at the back");
    assert!(hu(32, 32, 56) > 500.0, "skull at the top");
}

#[test]
fn raw_volume_matches_the_nrrd_it_came_from() {
    // The headsq slices concatenated are a headerless raw volume: 64x64x93, 16-bit little endian.
    let Some(dir) = data_path("vtk-headsq-raw") else {
        return;
    };
    let t = TempDir::new("raw");
    let mut raw = Vec::new();
    for i in 1..=93 {
        raw.extend(std::fs::read(dir.join(format!("quarter.{i}"))).unwrap());
    }
    let p = t.0.join("head.raw");
    std::fs::write(&p, &raw).unwrap();
    let spec = brickcast_formats::RawSpec {
        dims: [64, 64, 93],
        sample: brickcast_formats::SampleType::U16,
        big_endian: false,
    };
    let opts = ReadOptions {
        raw: Some(spec.clone()),
        spacing: Some([3.2, 3.2, 1.5]),
        ..Default::default()
    };
    let (v, r) = load(p.to_str().unwrap(), &opts, &no_progress).unwrap();
    let (n, _) = open("vtk-headsq-raw/quarter.nhdr").unwrap();
    assert_eq!(
        (r.format.as_str(), v.dims(), v.spacing()),
        ("raw", [64, 64, 93], [3.2, 3.2, 1.5])
    );
    for &(x, y, z) in &[(0, 0, 0), (31, 40, 50), (63, 63, 92)] {
        let value = |vol: &Volume| {
            vol.encoding()
                .to_value(vol.bricks().voxel([x, y, z]) as f64)
        };
        assert_eq!(value(&v), value(&n));
    }
    // Wrong dims for the file size: an error naming the option.
    let bad = ReadOptions {
        raw: Some(brickcast_formats::RawSpec {
            dims: [64, 64, 94],
            ..spec
        }),
        ..Default::default()
    };
    let e = load(p.to_str().unwrap(), &bad, &no_progress)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--raw-dims") && e.contains("head.raw"), "{e}");
}

#[test]
fn issue12_four_slices_one_truncated_keeps_the_other_three() {
    let Some(d) = data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let t = TempDir::new("truncated4");
    for i in 1..=4 {
        std::fs::copy(
            d.join(format!("00000{i}.dcm")),
            t.0.join(format!("{i}.dcm")),
        )
        .unwrap();
    }
    // The first file loses its last kilobyte of pixel data: it is skipped, the other three remain. Their
    // positions are 4 and 93 mm apart (97 mm in all): the grid's spacing is the median gap, 48.5 mm (the mean
    // of the two middle gaps), which gives three slices over the 97 mm; the upper gap alone (93 mm) gave two.
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(t.0.join("1.dcm"))
        .unwrap();
    let len = f.metadata().unwrap().len();
    f.set_len(len - 1000).unwrap();
    drop(f);
    let (v, r) = load_dir(&t.0, &ReadOptions::default()).unwrap();
    assert_eq!(r.files_skipped.len(), 1, "{:?}", r.files_skipped);
    assert!(r.files_skipped[0].0.ends_with("1.dcm"));
    assert_eq!(v.dims()[2], 3);
    assert!(close(v.spacing()[2], 48.5, 1e-6), "{:?}", v.spacing());
    let note = r
        .notes
        .iter()
        .find(|n| n.contains("resampled"))
        .expect("a note on the resampling");
    assert!(
        note.contains("48.500 mm") && note.contains("3 slices 48.500 mm apart"),
        "{note}"
    );
}

#[test]
fn issue12_single_file_of_no_known_format_is_refused_by_its_own_reason() {
    let Some(d) = data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let t = TempDir::new("unknown-single");
    std::fs::copy(d.join("000001.dcm"), t.0.join("000001.dcm")).unwrap();
    std::fs::write(t.0.join("notes.txt"), "not a scan").unwrap();
    let e = load(
        t.0.join("notes.txt").to_str().unwrap(),
        &ReadOptions::default(),
        &no_progress,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("notes.txt") && e.contains("no known extension") && !e.contains("000001"),
        "{e}"
    );
}

/// Loads `values` as a raw little-endian f32 volume of `dims`.
fn raw_f32(tag: &str, dims: [usize; 3], values: &[f32]) -> (Volume, LoadReport) {
    let t = TempDir::new(tag);
    let p = t.0.join("v.raw");
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&p, bytes).unwrap();
    let opts = ReadOptions {
        raw: Some(brickcast_formats::RawSpec {
            dims,
            sample: brickcast_formats::SampleType::F32,
            big_endian: false,
        }),
        ..Default::default()
    };
    load(p.to_str().unwrap(), &opts, &no_progress).unwrap()
}

#[test]
fn issue12_non_finite_voxels_are_counted_and_keep_the_range_finite() {
    // 8x8x8 values 1..=510 (a ramp), three NaN, two +inf, one -inf.
    let mut v: Vec<f32> = (0..512).map(|i| 1.0 + (i as f32) * 509.0 / 511.0).collect();
    for i in [3, 100, 200] {
        v[i] = f32::NAN;
    }
    v[7] = f32::INFINITY;
    v[300] = f32::INFINITY;
    v[400] = f32::NEG_INFINITY;
    let (vol, r) = raw_f32("nonfinite", [8, 8, 8], &v);
    let (lo, hi) = vol.value_range();
    // The finite ramp's range (values are quantized to 16 bits over it).
    assert!(close(lo, 1.0, 0.01) && close(hi, 510.0, 0.01), "{lo}..{hi}");
    let w = r.warnings.join("\n");
    assert!(
        w.contains("6 of 512 voxels are not finite (3 NaN, 2 +inf, 1 -inf)"),
        "{w}"
    );
    // The rule: NaN and -inf at the minimum, +inf at the maximum.
    let at = |i: usize| {
        let c = [i % 8, (i / 8) % 8, i / 64];
        vol.encoding().to_value(vol.bricks().voxel(c) as f64)
    };
    assert!(close(at(3), lo, 1e-9) && close(at(400), lo, 1e-9));
    assert!(close(at(7), hi, 1e-9));
    // All NaN: blank, and said so.
    let (vol, r) = raw_f32("allnan", [4, 4, 4], &[f32::NAN; 64]);
    assert_eq!(vol.value_range(), (0.0, 0.0));
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("no voxel has a value")),
        "{:?}",
        r.warnings
    );
    // A single finite value and +inf: the range stays that value (+inf is stored at its top, not 65535 above).
    let mut v = [5.0f32; 64];
    v[9] = f32::INFINITY;
    let (vol, r) = raw_f32("flatinf", [4, 4, 4], &v);
    assert_eq!(vol.value_range(), (5.0, 5.0));
    assert!(
        r.warnings.iter().any(|w| w.contains("1 +inf")),
        "{:?}",
        r.warnings
    );
}

#[test]
fn issue12_missing_orientation_is_a_warning() {
    let Some((_, r)) = open("vtk-headsq-raw/quarter.nhdr") else {
        return;
    };
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("no `space directions`") && w.contains("identity assumed")),
        "{:?}",
        r.warnings
    );
    // A file with its orientation has no such warning.
    let (_, r) = open("lidc-chest-ct-dicom/dicom").unwrap();
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
}

#[test]
fn issue12_detached_data_in_another_folder() {
    let t = TempDir::new("detached");
    std::fs::create_dir_all(t.0.join("hdr")).unwrap();
    std::fs::create_dir_all(t.0.join("raw")).unwrap();
    let voxels: Vec<u8> = (0..4 * 4 * 4u16).flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(t.0.join("raw/x.raw"), &voxels).unwrap();
    std::fs::write(
        t.0.join("hdr/x.nhdr"),
        "NRRD0004\ndimension: 3\nsizes: 4 4 4\ntype: ushort\nencoding: raw\nendian: little\n\
         space directions: (1,0,0) (0,1,0) (0,0,1)\ndata file: ../raw/x.raw\n",
    )
    .unwrap();
    std::fs::write(
        t.0.join("hdr/x.mhd"),
        "NDims = 3\nDimSize = 4 4 4\nElementType = MET_USHORT\nTransformMatrix = 1 0 0 0 1 0 0 0 1\n\
         ElementDataFile = ../raw/x.raw\n",
    )
    .unwrap();
    for h in ["hdr/x.nhdr", "hdr/x.mhd"] {
        let p = t.0.join(h);
        // The command line reads what the user's header points to.
        let (v, _) = load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress)
            .unwrap_or_else(|e| panic!("{h}: {e}"));
        assert_eq!(v.bricks().voxel([3, 2, 1]), 3 + 2 * 4 + 16);
        // The viewer confines data files to its root.
        let confined = ReadOptions {
            data_root: Some(t.0.join("hdr")),
            ..Default::default()
        };
        let e = load(p.to_str().unwrap(), &confined, &no_progress)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("../raw/x.raw") && e.contains("outside"),
            "{h}: {e}"
        );
        let root = ReadOptions {
            data_root: Some(t.0.clone()),
            ..Default::default()
        };
        assert!(load(p.to_str().unwrap(), &root, &no_progress).is_ok());
    }
}
