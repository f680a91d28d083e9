//! Issue #13: a compressed DICOM series renders the image of its uncompressed original, bit for bit, and the
//! JPEG 2000 series `totalseg-ct-dicom-seg` renders.

use brickcast_formats::{load, no_progress, ReadOptions};
use brickcast_render::{Camera, Image, RenderRequest, Renderer};
use brickcast_testing::data_path;
use brickcast_volume::Volume;
use std::path::{Path, PathBuf};

fn open(p: &Path) -> Volume {
    load(p.to_str().unwrap(), &ReadOptions::default(), &no_progress)
        .unwrap_or_else(|e| panic!("{}: {}", p.display(), e.chain()))
        .0
}

fn picture(v: &Volume, tf: &str) -> Image {
    let req = RenderRequest {
        tf: tf.into(),
        camera: Camera::default().with_azimuth(30.0).with_elevation(15.0),
        ..Default::default()
    }
    .with_size(160, 160);
    let f = Renderer::new(v).render(&req).expect("valid request");
    assert!(f.counters.samples_visible > 0, "an empty picture");
    f.image
}

#[test]
fn issue13_compressed_lidc_renders_the_uncompressed_image() {
    let (Some(comp), Some(orig)) = (
        data_path("lidc-chest-ct-compressed-dicom"),
        data_path("lidc-chest-ct-dicom/dicom"),
    ) else {
        return;
    };
    // The 64 uncompressed originals (the compressed copies kept their file names), in a temporary folder.
    let tmp: PathBuf =
        std::env::temp_dir().join(format!("brickcast-issue13-render-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    for e in std::fs::read_dir(comp.join("rle")).unwrap() {
        let name = e.unwrap().file_name();
        std::fs::copy(orig.join(&name), tmp.join(&name)).unwrap();
    }
    let plain = open(&tmp);
    let _ = std::fs::remove_dir_all(&tmp);
    assert_eq!(plain.dims(), [512, 512, 64]);
    for tf in ["ct-bone", "ct-soft-tissue"] {
        let want = picture(&plain, tf);
        for dir in ["jpeg-lossless", "jpeg-ls-lossless", "rle"] {
            let got = picture(&open(&comp.join(dir)), tf);
            assert!(
                got.bit_identical(&want),
                "{dir} {tf}: the picture differs from the uncompressed series'"
            );
        }
    }
}

#[test]
fn issue13_jpeg2000_series_renders() {
    let Some(p) = data_path("totalseg-ct-dicom-seg/dicom") else {
        return;
    };
    let img = picture(&open(&p), "ct-bone");
    let lit = img.pixels.iter().filter(|p| p[3] > 0.05).count();
    assert!(
        lit > img.pixels.len() / 20,
        "only {lit} pixels show the scan"
    );
}
