//! Issue #11: the vector paths' reads near the storage's first and last voxels. A gather's index is clamped
//! into its slice, so a read of several voxels that would pass either end is shifted, not shortened: the
//! corner gradients of cells at the volume's first and last corners, and the brick cache's gathered grid
//! points in the last brick, once came out of shifted reads. Here a volume whose every voxel is visible, a
//! whole number of bricks on every axis, is looked at along its axes, so that rays pass through the corner
//! cells, and every accelerated path must give the reference image.

mod common;

use brickcast_render::{Camera, GradientFilter, RenderRequest, Renderer};
use common::{assert_accelerated_match, EVERY_CACHE};

#[test]
fn issue_11_corner_cells_of_the_storage_match_reference() {
    // 2 × 1 × 2 bricks; values in bone's range that change along every axis (nonzero gradients everywhere).
    let vol = brickcast_testing::volume_from_fn([64, 32, 64], |x, y, z| {
        700.0 + 9.0 * x + 13.0 * y + 0.2 * x * z + 60.0 * (0.4 * z).sin()
    });
    let r = Renderer::new(&vol);
    let mut combos = 0;
    for filter in [
        GradientFilter::Neumann,
        GradientFilter::Sobel,
        GradientFilter::Central,
    ] {
        // Along y from both sides, along x, and from above and below: each axis's first and last cells.
        for (azimuth, elevation) in [
            (0.0, 0.0),
            (180.0, 0.0),
            (90.0, 0.0),
            (0.0, 90.0),
            (0.0, -90.0),
        ] {
            let base = RenderRequest {
                tf: "ct-bone".into(),
                gradient: filter,
                camera: Camera::default()
                    .with_azimuth(azimuth)
                    .with_elevation(elevation),
                ..Default::default()
            }
            .with_size(128, 128);
            let reference = common::reference(&r, &base);
            assert!(
                reference.counters.samples_visible > 0,
                "an empty reference image"
            );
            combos += assert_accelerated_match(
                &r,
                &base,
                &reference.image,
                &EVERY_CACHE,
                &format!("{filter:?} azimuth {azimuth} elevation {elevation}"),
            );
        }
    }
    assert!(combos > 0);
}
