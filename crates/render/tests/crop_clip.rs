//! Issue #14: crop boxes and clip planes. Every acceleration gives the reference image with them, on the
//! phantom and on the chest CT; the crop removes what it should (the scanner table of `lidc-chest-ct-dicom`)
//! and nothing else; a crop in millimetres equals the same box in voxels.

mod common;

use brickcast_render::{
    BlendMode, Camera, ClipPlane, Crop, CropSpace, GradientCache, RenderRequest, Renderer, Window,
    Zoom,
};
use brickcast_volume::Volume;
use common::{assert_accelerated_match, phantom, scan};

fn lidc() -> Option<Volume> {
    scan("lidc-chest-ct-dicom/dicom")
}

/// A box in voxels.
fn vox(min: [f64; 3], max: [f64; 3]) -> Option<Crop> {
    Some(Crop {
        space: CropSpace::Voxel,
        min,
        max,
    })
}

/// Pixels whose 8-bit opacity is not zero.
fn lit(img: &brickcast_render::Image) -> Vec<bool> {
    img.pixels.iter().map(|p| p[3] >= 0.5 / 255.0).collect()
}

fn check_volume(name: &str, vol: &Volume) {
    let d = vol.dims().map(|v| v as f64);
    let w = *vol.world_from_voxel();
    let centre = w.transform_point([d[0] / 2.0, d[1] / 2.0, d[2] / 2.0]);
    let r = Renderer::new(vol);
    // A box off the centre, a plane through the centre (oblique), both, and six planes at once.
    let cuts: Vec<(&str, Option<Crop>, Vec<ClipPlane>)> = vec![
        (
            "box",
            vox(
                [0.1 * d[0], 0.25 * d[1], -5.0],
                [0.8 * d[0], 0.9 * d[1], 0.6 * d[2]],
            ),
            vec![],
        ),
        (
            "oblique plane",
            None,
            vec![ClipPlane {
                normal: [0.3, -1.0, 0.2],
                d: 0.3 * centre[0] - centre[1] + 0.2 * centre[2],
            }],
        ),
        (
            "box and plane",
            vox([5.0, 5.0, 5.0], [d[0] - 9.0, d[1] - 9.0, d[2] - 9.0]),
            vec![ClipPlane {
                normal: [-1.0, 0.0, 0.5],
                d: -centre[0] + 0.5 * centre[2],
            }],
        ),
        (
            "six planes",
            None,
            (0..6)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::PI / 3.0;
                    let n = [a.cos(), a.sin(), 0.3];
                    ClipPlane {
                        normal: n,
                        d: n[0] * centre[0] + n[1] * centre[1] + n[2] * centre[2] - 0.3 * d[0],
                    }
                })
                .collect(),
        ),
    ];
    let views = [
        Camera::default().with_azimuth(20.0),
        Camera::default()
            .with_azimuth(250.0)
            .with_elevation(-35.0)
            .with_zoom(Zoom::Factor(1.5)),
    ];
    let mut combos = 0;
    for (cut, crop, clip) in &cuts {
        for (vi, cam) in views.iter().enumerate() {
            for (tf, mode) in [
                ("ct-bone", BlendMode::Composite),
                ("ct-soft-tissue", BlendMode::Composite),
                ("ct-bone", BlendMode::Maximum),
            ] {
                let base = RenderRequest {
                    tf: tf.into(),
                    mode,
                    window: (mode != BlendMode::Composite).then_some(Window {
                        level: 500.0,
                        width: 2000.0,
                    }),
                    crop: *crop,
                    clip: clip.clone(),
                    camera: *cam,
                    ..Default::default()
                }
                .with_size(88, 88);
                let reference = common::reference(&r, &base);
                let whole = r
                    .render(&RenderRequest {
                        crop: None,
                        clip: vec![],
                        reference: true,
                        ..base.clone()
                    })
                    .unwrap();
                let (cut_lit, whole_lit) = (lit(&reference.image), lit(&whole.image));
                // (Samples taken may grow: a cut through tissue lets rays go deeper before they are opaque.)
                assert!(
                    !reference.image.bit_identical(&whole.image) && cut_lit.iter().any(|&l| l),
                    "{name} {cut} view {vi} {tf} {mode:?}: the cut removes nothing, or everything"
                );
                // Cutting removes; where it seems to add, it is the moved sampling lattice (rays start at the
                // cut) meeting the faint edge of a structure that the uncut one passed by: a few 8-bit steps.
                let added = (0..cut_lit.len())
                    .filter(|&i| !whole_lit[i])
                    .map(|i| reference.image.pixels[i][3])
                    .fold(0.0f32, f32::max);
                assert!(
                    added < 0.02,
                    "{name} {cut} view {vi}: opacity {added} where the uncut frame shows nothing"
                );
                combos += assert_accelerated_match(
                    &r,
                    &base,
                    &reference.image,
                    &[(GradientCache::Brick, 2), (GradientCache::None, 1)],
                    &format!("{name} {cut} view {vi} {tf} {mode:?}"),
                );
            }
        }
    }
    eprintln!("{name}: {combos} accelerated renders with crop boxes and clip planes, all identical to the reference");
}

#[test]
fn issue14_phantom_crop_and_clip_match_reference() {
    check_volume("phantom", &phantom(136));
}

#[test]
fn issue14_lidc_crop_and_clip_match_reference() {
    if let Some(vol) = lidc() {
        check_volume("lidc", &vol);
    }
}

/// The chest CT from the front with the scanner table cropped away: the table lies behind the patient, at
/// voxel rows y ≥ 413 (`docs/crop-clip-lidc.png`); the pixels where the uncropped frame shows the table
/// through the gaps of the ribcage are empty, the skeleton stays, and the same box in millimetres gives the
/// same frame.
#[test]
fn issue14_lidc_crop_removes_the_table() {
    let Some(vol) = lidc() else {
        return;
    };
    let r = Renderer::new(&vol);
    let d = vol.dims().map(|v| v as f64 - 1.0);
    let frame = |crop: Option<Crop>| {
        r.render(
            &RenderRequest {
                crop,
                ..Default::default()
            }
            .with_size(128, 128),
        )
        .unwrap()
        .image
    };
    let whole = frame(None);
    let table = frame(vox([0.0, 416.0, 0.0], d));
    let body = frame(vox([0.0, 0.0, 0.0], [d[0], 412.0, d[2]]));
    let (whole, body) = (lit(&whole), &body);
    // The table's pixels: where the table alone shows something and the whole frame does too.
    let table_px: Vec<usize> = (0..whole.len())
        .filter(|&i| table.pixels[i][3] > 0.1 && whole[i])
        .collect();
    assert!(
        table_px.len() > 2000,
        "the table covers {} pixels",
        table_px.len()
    );
    let emptied = table_px
        .iter()
        .filter(|&&i| body.pixels[i][3] == 0.0)
        .count();
    // Where no bone lies in front of it (the gaps of the ribcage, below it, beside it), the table is gone.
    assert!(
        emptied as f64 > 0.2 * table_px.len() as f64,
        "only {emptied} of the table's {} pixels emptied",
        table_px.len()
    );
    let body_lit = lit(body);
    let kept = body_lit.iter().filter(|&&l| l).count();
    let all = whole.iter().filter(|&&l| l).count();
    assert!(
        kept as f64 > 0.5 * all as f64,
        "{kept} of {all} pixels kept"
    );
    assert!(body_lit.iter().zip(&whole).all(|(b, w)| !b || *w));

    // The same box in patient coordinates (mm) gives the same frame (within a rounding of the plane).
    let w = *vol.world_from_voxel();
    let (a, b) = (
        w.transform_point([0.0, 0.0, 0.0]),
        w.transform_point([d[0], 412.0, d[2]]),
    );
    let mm = frame(Some(Crop {
        space: CropSpace::Patient,
        min: std::array::from_fn(|i| a[i].min(b[i])),
        max: std::array::from_fn(|i| a[i].max(b[i])),
    }));
    assert!(
        mm.max_diff_u8(body) <= 1,
        "mm crop differs by {}",
        mm.max_diff_u8(body)
    );
}
