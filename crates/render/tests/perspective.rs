//! Issue #14: the perspective camera. Every acceleration gives the reference image through it — orbiting the
//! volume, and with the eye inside it (the fly-through of the trachea of `lidc-chest-ct-dicom`) — and rays
//! start at the eye, not at the volume's box.

mod common;

use brickcast_render::{
    BlendMode, Camera, GradientCache, Projection, RenderRequest, Renderer, Window, Zoom,
};
use brickcast_volume::Volume;
use common::{assert_accelerated_match, phantom, scan};

/// Inside the trachea of `lidc-chest-ct-dicom`, a few centimetres below the top of the scan, looking down
/// it (patient coordinates, mm; found from its air: docs/perspective-lidc-trachea.png).
pub const TRACHEA_EYE: [f64; 3] = [-13.5, 122.0, -417.8];

fn perspective(azimuth: f64, elevation: f64) -> Camera {
    Camera {
        projection: Projection::Perspective,
        ..Camera::default()
    }
    .with_azimuth(azimuth)
    .with_elevation(elevation)
}

fn check_volume(name: &str, vol: &Volume, inside: [f64; 3]) {
    let r = Renderer::new(vol);
    let views = [
        ("orbit", perspective(30.0, 20.0)),
        (
            "orbit close",
            Camera {
                zoom: Zoom::Factor(1.6),
                fov: 50.0,
                ..perspective(200.0, -30.0)
            },
        ),
        (
            "inside",
            Camera {
                eye: Some(inside),
                fov: 90.0,
                ..perspective(9.5, 52.0)
            },
        ),
        (
            "inside, backwards",
            Camera {
                eye: Some(inside),
                fov: 70.0,
                ..perspective(150.0, -40.0)
            },
        ),
    ];
    let mut combos = 0;
    for (view, cam) in &views {
        for (tf, mode) in [
            ("ct-bone", BlendMode::Composite),
            ("ct-soft-tissue", BlendMode::Composite),
            ("ct-bone", BlendMode::Maximum),
            ("ct-bone", BlendMode::Isosurface),
        ] {
            let base = RenderRequest {
                tf: tf.into(),
                mode,
                window: (mode == BlendMode::Maximum).then_some(Window {
                    level: 500.0,
                    width: 2000.0,
                }),
                iso: (mode == BlendMode::Isosurface).then_some(-500.0),
                camera: *cam,
                ..Default::default()
            }
            .with_size(80, 72);
            let reference = common::reference(&r, &base);
            assert!(
                reference.image.pixels.iter().any(|p| p[3] > 0.1),
                "{name} {view} {tf} {mode:?}: the reference shows nothing"
            );
            combos += assert_accelerated_match(
                &r,
                &base,
                &reference.image,
                &[
                    (GradientCache::Brick, 2),
                    (GradientCache::Cell, 1),
                    (GradientCache::None, 1),
                ],
                &format!("{name} {view} {tf} {mode:?}"),
            );
        }
    }
    eprintln!("{name}: {combos} accelerated perspective renders, all identical to the reference");
}

#[test]
fn issue14_phantom_perspective_matches_reference() {
    let vol = phantom(120);
    // Off every brick face, in the phantom's soft tissue.
    let inside = vol.world_from_voxel().transform_point([61.0, 50.0, 70.0]);
    check_volume("phantom", &vol, inside);
}

#[test]
fn issue14_lidc_perspective_matches_reference() {
    if let Some(vol) = scan("lidc-chest-ct-dicom/dicom") {
        check_volume("lidc", &vol, TRACHEA_EYE);
    }
}

/// An eye on a brick face (voxel 64 on x: the camera moves it off by a hundredth of a voxel) and on a
/// brick corner: the brick order from the eye still holds for every ray.
#[test]
fn issue14_eye_on_brick_faces_matches_reference() {
    let vol = phantom(100);
    let r = Renderer::new(&vol);
    for voxel in [[64.0, 40.3, 50.2], [32.0, 64.0, 32.0]] {
        let eye = vol.world_from_voxel().transform_point(voxel);
        for (az, el) in [(90.0, 0.0), (270.0, 10.0), (20.0, 60.0)] {
            let base = RenderRequest {
                tf: "ct-soft-tissue".into(),
                camera: Camera {
                    eye: Some(eye),
                    fov: 100.0,
                    ..perspective(az, el)
                },
                ..Default::default()
            }
            .with_size(64, 64);
            let reference = common::reference(&r, &base);
            for threads in [1, 2] {
                let f = r
                    .render(&RenderRequest {
                        threads: Some(threads),
                        ..base.clone()
                    })
                    .unwrap();
                assert!(
                    f.image.bit_identical(&reference.image),
                    "eye at voxel {voxel:?}, view {az} {el}, {threads} threads: max 8-bit difference {}",
                    f.image.max_diff_u8(&reference.image)
                );
            }
        }
    }
}

/// Rays start at the eye: with the eye between a plate above it and nothing below, looking down, the frame
/// is empty (a ray started at the volume's box would meet the plate first); from above the volume the plate
/// fills the view, and a lower plate brought in shows through the eye's frame.
#[test]
fn issue14_rays_start_at_the_eye() {
    let plates = |lower: bool| {
        brickcast_testing::volume_from_fn([64, 64, 64], move |_, _, z| {
            if (48.0..52.0).contains(&z) || (lower && (8.0..12.0).contains(&z)) {
                2000.0
            } else {
                -1000.0
            }
        })
    };
    let look_down = |vol: &Volume, eye: Option<[f64; 3]>| {
        let r = Renderer::new(vol);
        let f = r
            .render(
                &RenderRequest {
                    camera: Camera {
                        eye,
                        fov: 60.0,
                        ..perspective(0.0, 90.0)
                    },
                    ..Default::default()
                }
                .with_size(48, 48),
            )
            .unwrap();
        f.image.pixels.iter().filter(|p| p[3] > 0.5).count()
    };
    let upper = plates(false);
    let at = |z: f64| upper.world_from_voxel().transform_point([31.5, 31.5, z]);
    // The volume's axes: z up in patient space too (looking down is looking along −z).
    assert!(at(40.0)[2] > at(20.0)[2]);
    assert_eq!(
        look_down(&upper, Some(at(30.0))),
        0,
        "the plate behind the eye shows"
    );
    assert_eq!(
        look_down(&upper, Some(at(80.0))),
        48 * 48,
        "the plate below an eye above is not seen"
    );
    assert_eq!(
        look_down(&plates(true), Some(at(30.0))),
        48 * 48,
        "the plate ahead is not seen"
    );
}
