//! Issue #14: shaded isosurfaces. Every acceleration gives the reference image, on the phantom and on the
//! chest CT, whole and cropped; and the surface lies where the value is reached (a sphere of known radius).

mod common;

use brickcast_render::{
    BlendMode, Camera, Crop, CropSpace, GradientCache, RenderRequest, Renderer, Zoom,
};
use brickcast_volume::Volume;
use common::{assert_accelerated_match, phantom, scan};

fn check_volume(name: &str, vol: &Volume, isos: &[f64]) {
    let r = Renderer::new(vol);
    let d = vol.dims().map(|v| v as f64);
    let views = [
        Camera::default().with_azimuth(15.0),
        Camera::default()
            .with_azimuth(130.0)
            .with_elevation(-25.0)
            .with_zoom(Zoom::Factor(1.4)),
    ];
    let crops = [
        None,
        Some(Crop {
            space: CropSpace::Voxel,
            min: [0.2 * d[0], 0.3 * d[1], 0.0],
            max: [d[0], 0.8 * d[1], 0.7 * d[2]],
        }),
    ];
    let mut combos = 0;
    for &iso in isos {
        for (vi, cam) in views.iter().enumerate() {
            for crop in crops {
                for shading in [true, false] {
                    let base = RenderRequest {
                        mode: BlendMode::Isosurface,
                        iso: Some(iso),
                        shading,
                        crop,
                        camera: *cam,
                        ..Default::default()
                    }
                    .with_size(88, 88);
                    let reference = common::reference(&r, &base);
                    let hits = reference
                        .image
                        .pixels
                        .iter()
                        .filter(|p| p[3] == 1.0)
                        .count();
                    assert!(hits > 200, "{name} iso {iso} view {vi}: {hits} pixels hit");
                    combos += assert_accelerated_match(
                        &r,
                        &base,
                        &reference.image,
                        &[(GradientCache::Brick, 2), (GradientCache::None, 1)],
                        &format!(
                            "{name} iso {iso} view {vi} crop {} shading {shading}",
                            crop.is_some()
                        ),
                    );
                }
            }
        }
    }
    eprintln!("{name}: {combos} accelerated isosurfaces, all identical to the reference");
}

#[test]
fn issue14_phantom_isosurfaces_match_reference() {
    check_volume("phantom", &phantom(136), &[300.0, 1000.0]);
}

#[test]
fn issue14_lidc_isosurfaces_match_reference() {
    if let Some(vol) = scan("lidc-chest-ct-dicom/dicom") {
        // Bone, and skin (soft tissue against air).
        check_volume("lidc", &vol, &[300.0, -400.0]);
    }
}

/// A ball of radius 20 voxels (value 1000 − 25·distance from the centre, so 500 at the radius): the iso-500
/// surface covers a disc of that radius in the image, and its shading is brightest in the middle (facing
/// the light) and falls off towards the rim.
#[test]
fn issue14_isosurface_of_a_ball_has_its_radius() {
    let c = 31.5;
    let ball = brickcast_testing::volume_from_fn([64, 64, 64], move |x, y, z| {
        let r = ((x - c).powi(2) + (y - c).powi(2) + (z - c).powi(2)).sqrt();
        (1000.0 - 25.0 * r).max(0.0)
    });
    let r = Renderer::new(&ball);
    let zoom = 4.0;
    let f = r
        .render(&RenderRequest {
            mode: BlendMode::Isosurface,
            iso: Some(500.0),
            camera: Camera::default().with_zoom(Zoom::Factor(zoom)),
            ..Default::default()
        })
        .unwrap();
    let hits = f.image.pixels.iter().filter(|p| p[3] == 1.0).count() as f64;
    let disc = std::f64::consts::PI * (20.0 * zoom).powi(2);
    assert!(
        (hits / disc - 1.0).abs() < 0.03,
        "{hits} pixels hit, a disc of radius 20 voxels is {disc:.0}"
    );
    let px = |x: usize, y: usize| f.image.pixels[y * 512 + x][0];
    let (centre, near_rim) = (px(256, 256), px(256 + 72, 256));
    assert!(
        centre > near_rim && near_rim > 0.0,
        "centre {centre}, near the rim {near_rim}"
    );
}
