//! Issue #14: the intensity projections (maximum, minimum, average). Every acceleration, in any combination,
//! on every instruction set and with 1 or 2 threads, gives the reference image bit for bit, on the phantom
//! and on the chest CT, with a grey window and through a transfer function's colours; and the reference
//! means what it says (the maximum, minimum and mean of the values along the ray).

mod common;

use brickcast_render::{
    BlendMode, Camera, GradientCache, RenderRequest, Renderer, Skip, Window, Zoom,
};
use brickcast_volume::Volume;
use common::{isas, phantom, scan};

const SIZE: u32 = 80;

const MODES: [BlendMode; 3] = [BlendMode::Maximum, BlendMode::Minimum, BlendMode::Average];

/// Renders every acceleration of every mode against the reference; `windows` are the data-unit windows to
/// try besides the transfer function's colours, each with the modes whose image it may leave flat (a
/// minimum of a scan in air is black; a maximum through a lung window white).
fn check_volume(name: &str, vol: &Volume, tf: &str, windows: &[(Window, &[BlendMode])]) {
    let r = Renderer::new(vol);
    let isas = isas();
    let views = [
        Camera::default(),
        Camera::default().with_azimuth(90.0).with_elevation(15.0),
        Camera::default()
            .with_azimuth(215.0)
            .with_elevation(-30.0)
            .with_zoom(Zoom::Factor(1.6)),
    ];
    let mut combos = 0;
    let mut dynamic = 0u64;
    for mode in MODES {
        let each =
            std::iter::once((None, &[][..])).chain(windows.iter().map(|(w, f)| (Some(*w), *f)));
        for (window, flat_ok) in each {
            for (vi, cam) in views.iter().enumerate() {
                let base = RenderRequest {
                    tf: tf.into(),
                    mode,
                    window,
                    camera: *cam,
                    ..Default::default()
                }
                .with_size(SIZE, SIZE);
                let reference = common::reference(&r, &base);
                // A picture, not a flat field.
                let levels: std::collections::BTreeSet<u8> =
                    reference.image.to_rgb8().chunks(3).map(|p| p[0]).collect();
                assert!(
                    levels.len() >= 8 || flat_ok.contains(&mode),
                    "{name} {mode:?} {window:?} view {vi}: the reference image has {} levels",
                    levels.len()
                );
                for &isa in &isas {
                    for skip in [Skip::None, Skip::Bricks, Skip::Octree, Skip::All] {
                        for gradient_cache in [GradientCache::None, GradientCache::Brick] {
                            for threads in [1, 2] {
                                let f = r
                                    .render(&RenderRequest {
                                        skip,
                                        gradient_cache,
                                        threads: Some(threads),
                                        isa,
                                        ..base.clone()
                                    })
                                    .unwrap();
                                assert!(
                                    f.image.bit_identical(&reference.image),
                                    "{name} {mode:?} {window:?} view {vi} {isa:?} {skip:?} {gradient_cache:?} {threads} threads: differs from the reference (max 8-bit difference {})",
                                    f.image.max_diff_u8(&reference.image)
                                );
                                // Skipping by value leaves out samples the reference counts, never more.
                                let (a, b) = (
                                    f.counters.samples_visible,
                                    reference.counters.samples_visible,
                                );
                                assert!(
                                    a <= b,
                                    "{name} {mode:?}: {a} samples counted, reference {b}"
                                );
                                if skip == Skip::None {
                                    assert_eq!(a, b, "{name} {mode:?}: nothing skipped");
                                } else {
                                    dynamic += b - a;
                                }
                                combos += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    eprintln!(
        "{name}: {combos} accelerated projections, all bit-identical to the reference ({dynamic} samples skipped by value)"
    );
    assert!(dynamic > 0, "{name}: skipping by value never skipped");
}

#[test]
fn issue14_phantom_projections_match_reference() {
    let vol = phantom(144);
    check_volume(
        "phantom",
        &vol,
        "ct-bone",
        &[(
            Window {
                level: 400.0,
                width: 1600.0,
            },
            &[BlendMode::Minimum],
        )],
    );
}

#[test]
fn issue14_lidc_projections_match_reference() {
    let Some(vol) = scan("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    // A bone window and a lung window (air to soft tissue: the minimum's white, the maximum's black).
    check_volume(
        "lidc",
        &vol,
        "ct-bone",
        &[
            (
                Window {
                    level: 500.0,
                    width: 3000.0,
                },
                &[BlendMode::Minimum],
            ),
            (
                Window {
                    level: -500.0,
                    width: 1000.0,
                },
                &[BlendMode::Minimum, BlendMode::Maximum],
            ),
        ],
    );
}

/// The reference's projections are what their names say: on a volume whose value changes across the image
/// but not along the rays, the three agree with each other and with the window's grey of the value; on one
/// with a bright plate behind a dim one, the maximum shows the bright, the minimum the dim and the average
/// lies between.
#[test]
fn issue14_projections_mean_maximum_minimum_and_mean() {
    // The default camera looks along the voxel y axis (anterior view of an identity-oriented volume).
    let ramp = brickcast_testing::volume_from_fn([64, 48, 40], |x, _, _| 1000.0 + 20.0 * x);
    let r = Renderer::new(&ramp);
    let w = Window {
        level: 1630.0,
        width: 1260.0,
    };
    let frame = |mode| {
        r.render(&RenderRequest {
            mode,
            window: Some(w),
            reference: true,
            ..Default::default()
        })
        .unwrap()
        .image
    };
    let [max, min, avg] = MODES.map(frame);
    assert!(max.max_diff_u8(&min) == 0 && max.max_diff_u8(&avg) <= 1);
    // Along a row the grey climbs with x, from near black to near white.
    let row = &max.pixels[256 * 512..257 * 512];
    let lit: Vec<f32> = row.iter().filter(|p| p[3] > 0.0).map(|p| p[0]).collect();
    assert!(lit.len() > 300, "{} pixels on the volume", lit.len());
    assert!(
        lit.windows(2).all(|g| g[1] >= g[0]),
        "the grey climbs with x"
    );
    assert!(lit[0] < 0.05 && *lit.last().unwrap() > 0.95, "{lit:?}");

    // Two plates across the view, at y 10..14 (value 1500) and y 30..34 (value 2500), in air (1000).
    let plates = brickcast_testing::volume_from_fn([48, 48, 48], |_, y, _| match y as u32 {
        10..=14 => 1500.0,
        30..=34 => 2500.0,
        _ => 1000.0,
    });
    let r = Renderer::new(&plates);
    let w = Window {
        level: 2000.0,
        width: 2000.0,
    };
    let centre = |mode| {
        let f = r
            .render(&RenderRequest {
                mode,
                window: Some(w),
                reference: true,
                ..Default::default()
            })
            .unwrap();
        f.image.pixels[256 * 512 + 256][0]
    };
    let (max, min, avg) = (
        centre(BlendMode::Maximum),
        centre(BlendMode::Minimum),
        centre(BlendMode::Average),
    );
    assert!((max - w.grey(2500.0) as f32).abs() < 1e-3, "maximum {max}");
    assert!((min - w.grey(1000.0) as f32).abs() < 1e-3, "minimum {min}");
    // Mean along y: 2 × 5 plate voxels in 48, the rest air (the samples are a voxel apart at most).
    let mean = (1000.0 * 38.0 + 1500.0 * 5.0 + 2500.0 * 5.0) / 48.0;
    assert!(
        (avg - w.grey(mean) as f32).abs() < 0.03,
        "average {avg}, expected about {}",
        w.grey(mean)
    );
}
