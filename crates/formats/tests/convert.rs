//! Issue #3: `brickcast convert` writes what other tools read — and what brickcast reads back unchanged:
//! dims, spacing, geometry and every voxel's data value, for MetaImage and NRRD, on real scans.

use brickcast_formats::{load, no_progress, write, ReadOptions, WriteType};
use brickcast_testing::data_path;
use brickcast_volume::Volume;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("brickcast-convert-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn same(a: &Volume, b: &Volume) {
    assert_eq!(a.dims(), b.dims());
    for i in 0..3 {
        assert!((a.spacing()[i] - b.spacing()[i]).abs() < 1e-9);
    }
    let (ma, mb) = (a.world_from_voxel().m, b.world_from_voxel().m);
    for r in 0..3 {
        for c in 0..4 {
            assert!((ma[r][c] - mb[r][c]).abs() < 1e-6, "{ma:?} vs {mb:?}");
        }
    }
    let (ea, eb) = (a.encoding(), b.encoding());
    let d = a.dims();
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let va = ea.to_value(a.bricks().voxel([x, y, z]) as f64);
                let vb = eb.to_value(b.bricks().voxel([x, y, z]) as f64);
                assert_eq!(va, vb, "voxel {x},{y},{z}");
            }
        }
    }
}

fn round_trip(input: &str, tag: &str, want: Option<WriteType>) {
    let (v, _) = load(input, &ReadOptions::default(), &no_progress).unwrap();
    for ext in ["mha", "nrrd"] {
        let out = tmp(&format!("{tag}.{ext}"));
        let ty = write(&v, &out).unwrap();
        if let Some(w) = want {
            assert_eq!(ty, w);
        }
        let (back, report) = load(out.to_str().unwrap(), &ReadOptions::default(), &no_progress)
            .unwrap_or_else(|e| panic!("{}: {e}", out.display()));
        assert_eq!(
            report.format,
            if ext == "mha" { "metaimage" } else { "nrrd" }
        );
        same(&v, &back);
        std::fs::remove_file(&out).unwrap();
    }
}

#[test]
fn issue3_lidc_dicom_round_trips_through_mha_and_nrrd() {
    let Some(p) = data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    round_trip(p.to_str().unwrap(), "lidc", Some(WriteType::I16));
}

#[test]
fn issue3_oblique_mr_round_trips_with_its_direction() {
    let Some(p) = data_path("sag-anon-mr-dicom") else {
        return;
    };
    round_trip(p.to_str().unwrap(), "mr", None);
}

#[test]
fn issue3_scaled_uint8_nifti_round_trips_as_float() {
    // uint8 with scl_slope 2.2086: data values are not whole numbers, so float32 keeps them.
    let Some(f) = data_path("prism-avm-cta-nifti/AVM.nii.gz") else {
        return;
    };
    let (v, _) = load(f.to_str().unwrap(), &ReadOptions::default(), &no_progress).unwrap();
    let out = tmp("avm.nrrd");
    assert_eq!(write(&v, &out).unwrap(), WriteType::F32);
    let (back, _) = load(out.to_str().unwrap(), &ReadOptions::default(), &no_progress).unwrap();
    // Float data are re-quantized to 16 bits over their range: equal within one quantization step.
    assert_eq!(v.dims(), back.dims());
    let (lo, hi) = v.value_range();
    let tol = (hi - lo) / 65535.0 + 1e-3;
    let (ea, eb) = (v.encoding(), back.encoding());
    for (i, z) in (0..v.dims()[2]).step_by(7).enumerate() {
        let p = [i * 13 % v.dims()[0], i * 29 % v.dims()[1], z];
        let a = ea.to_value(v.bricks().voxel(p) as f64);
        let b = eb.to_value(back.bricks().voxel(p) as f64);
        assert!((a - b).abs() <= tol, "{p:?}: {a} vs {b}");
    }
    std::fs::remove_file(&out).unwrap();
}

#[test]
fn issue3_bad_output_names_are_errors() {
    let (v, _) = load("demo:8x8x8", &ReadOptions::default(), &no_progress).unwrap();
    let e = write(&v, &tmp("x.png")).unwrap_err().to_string();
    assert!(e.contains(".mha or .nrrd"), "{e}");
    assert!(write(&v, std::path::Path::new("/nonexistent/dir/x.mha")).is_err());
}
