//! Issue #14: gradient-magnitude opacity and the fade of shading where gradients are too weak to give a
//! normal. Every acceleration gives the reference image with them, on the phantom and on the chest CT; the
//! gradient opacity clears homogeneous regions and keeps boundaries; the fade removes the speckle that noise
//! gives a flat region.

mod common;

use brickcast_accel::ClassifyMode;
use brickcast_render::tf::Units;
use brickcast_render::{Camera, Projection, RenderRequest, Renderer, TfSpec, TransferFunction};
use brickcast_volume::Volume;
use common::{assert_accelerated_match, phantom, scan, EVERY_CACHE};

fn with_gradient(tf: &str, points: &[[f64; 2]], min_gradient: f32) -> TfSpec {
    let mut t = TransferFunction::preset(tf).unwrap();
    t.gradient_opacity = points.to_vec();
    t.shading.min_gradient = min_gradient;
    t.validate().unwrap();
    t.into()
}

fn check_volume(name: &str, vol: &Volume) {
    let r = Renderer::new(vol);
    // (tf, shading, classification, camera)
    let cases = [
        (
            with_gradient("ct-soft-tissue", &[[0.0, 0.0], [100.0, 1.0]], 30.0),
            true,
            ClassifyMode::Post,
            Camera::default().with_azimuth(30.0),
        ),
        (
            with_gradient("ct-bone", &[[20.0, 0.2], [60.0, 1.0], [400.0, 0.5]], 0.0),
            true,
            ClassifyMode::Pre,
            Camera::default().with_azimuth(120.0).with_elevation(25.0),
        ),
        (
            with_gradient("ct-soft-tissue", &[[0.0, 0.0], [80.0, 1.0]], 0.0),
            false,
            ClassifyMode::Post,
            Camera::default().with_azimuth(300.0),
        ),
        (
            with_gradient("ct-soft-tissue", &[], 50.0),
            true,
            ClassifyMode::Post,
            Camera {
                projection: Projection::Perspective,
                ..Camera::default().with_azimuth(200.0).with_elevation(-20.0)
            },
        ),
    ];
    let mut combos = 0;
    for (ci, (tf, shading, classification, camera)) in cases.iter().enumerate() {
        let base = RenderRequest {
            tf: tf.clone(),
            shading: *shading,
            classification: *classification,
            camera: *camera,
            ..Default::default()
        }
        .with_size(80, 80);
        let reference = common::reference(&r, &base);
        let plain = r
            .render(&RenderRequest {
                reference: true,
                tf: TfSpec::Preset(if ci == 1 { "ct-bone" } else { "ct-soft-tissue" }.into()),
                ..base.clone()
            })
            .unwrap();
        assert!(
            !reference.image.bit_identical(&plain.image),
            "{name} case {ci}: the gradient settings change nothing"
        );
        combos += assert_accelerated_match(
            &r,
            &base,
            &reference.image,
            &EVERY_CACHE,
            &format!("{name} case {ci}"),
        );
    }
    eprintln!("{name}: {combos} accelerated renders with gradient opacity, all identical to the reference");
}

#[test]
fn issue14_phantom_gradient_opacity_matches_reference() {
    check_volume("phantom", &phantom(120));
}

#[test]
fn issue14_lidc_gradient_opacity_matches_reference() {
    if let Some(vol) = scan("lidc-chest-ct-dicom/dicom") {
        check_volume("lidc", &vol);
    }
}

/// A red slab (value 500, opaque over its 30 voxels) in front of a white plate (2000), seen face on: a
/// gradient opacity that is zero for flat regions clears the slab's inside, and the plate shows through.
#[test]
fn issue14_gradient_opacity_clears_homogeneous_regions() {
    let vol = brickcast_testing::volume_from_fn([64, 64, 64], |_, y, _| {
        if (10.0..40.0).contains(&y) {
            500.0
        } else if (48.0..56.0).contains(&y) {
            2000.0
        } else {
            0.0
        }
    });
    let tf = |gradient_opacity: Vec<[f64; 2]>| {
        TfSpec::from(TransferFunction {
            name: "slab".into(),
            units: Units::Data,
            opacity: vec![[100.0, 0.0], [400.0, 0.15], [1500.0, 0.15], [1800.0, 1.0]],
            color: vec![
                [400.0, 1.0, 0.1, 0.1],
                [1500.0, 1.0, 0.1, 0.1],
                [1800.0, 1.0, 1.0, 1.0],
            ],
            shading: Default::default(),
            gradient_opacity,
        })
    };
    let r = Renderer::new(&vol);
    let centre = |tf: TfSpec| {
        let f = r
            .render(
                &RenderRequest {
                    tf,
                    shading: false,
                    ..Default::default()
                }
                .with_size(32, 32),
            )
            .unwrap();
        f.image.pixels[16 * 32 + 16]
    };
    let plain = centre(tf(vec![]));
    let cleared = centre(tf(vec![[0.0, 0.0], [50.0, 1.0]]));
    // The default view looks along +y: the slab first. Without gradient opacity it hides the plate (red).
    assert!(plain[3] > 0.95 && plain[1] < 0.2, "{plain:?}");
    // With it, the slab keeps only its two faces, and the plate's white dominates.
    assert!(
        cleared[3] > 0.9 && cleared[1] > 3.0 * plain[1],
        "{cleared:?} vs {plain:?}"
    );
}

/// A flat face with noise of a few data units: its gradients point anywhere, so shaded it speckles; with
/// `min_gradient` above the noise's gradients it is uniformly unshaded.
#[test]
fn issue14_min_gradient_removes_the_speckle_of_noise() {
    let noise = |x: f64, y: f64, z: f64| {
        let h = (x as u64 * 73_856_093) ^ (y as u64 * 19_349_663) ^ (z as u64 * 83_492_791);
        (h.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as f64 / (1u64 << 24) as f64 - 0.5
    };
    let vol = brickcast_testing::volume_from_fn([64, 64, 64], move |x, y, z| {
        if y >= 20.0 {
            1000.0 + 6.0 * noise(x, y, z)
        } else {
            0.0
        }
    });
    let r = Renderer::new(&vol);
    let spread = |min_gradient: f32| {
        let mut tf = TransferFunction {
            name: "flat".into(),
            units: Units::Data,
            opacity: vec![[500.0, 0.0], [900.0, 0.3]],
            color: vec![[0.0, 0.8, 0.8, 0.8]],
            shading: Default::default(),
            gradient_opacity: vec![],
        };
        tf.shading.min_gradient = min_gradient;
        let f = r
            .render(
                &RenderRequest {
                    tf: tf.into(),
                    ..Default::default()
                }
                .with_size(48, 48),
            )
            .unwrap();
        // The face's middle: luminance spread over 16 × 16 pixels.
        let lum: Vec<f32> = (16..32)
            .flat_map(|y| (16..32).map(move |x| (x, y)))
            .map(|(x, y)| f.image.pixels[y * 48 + x][1])
            .collect();
        let mean = lum.iter().sum::<f32>() / lum.len() as f32;
        (lum.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / lum.len() as f32).sqrt()
    };
    let (speckled, faded) = (spread(0.0), spread(40.0));
    assert!(
        speckled > 0.01,
        "the noise gives no speckle to remove ({speckled})"
    );
    assert!(faded < 0.3 * speckled, "{faded} vs {speckled}");
}
