//! Issue #11: a volume of more than 2^32 voxels renders through the brick-access type, on every instruction set
//! the CPU has, exactly as the reference renders it.
//!
//! The volume is 2048 × 2048 × 1056 voxels (4.43 Gi voxels, 8.9 GB of bricked storage), mostly empty: storage is
//! allocated zeroed and lazily, and only two balls are written, one near the start of the storage and one
//! straddling voxel offset 2^32 (brick layer 32 starts exactly there), so the test costs seconds and little
//! memory while every offset past 2^32 that the renderer computes is exercised.

use brickcast_render::{Camera, Isa, RenderRequest, Renderer, Zoom};
use brickcast_volume::{BrickedVolumeBuilder, Mat3, Mat4, ValueEncoding, Volume, BRICK};

const DIMS: [usize; 3] = [2048, 2048, 1056];

/// Stored value of a ball of bone (1200 HU in HU + 1024 storage) of `radius` voxels about `c`, smoothed over
/// two voxels, at voxel `p`; 0 (−1024 HU) outside.
fn ball(p: [f64; 3], c: [f64; 3], radius: f64) -> u16 {
    let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - radius;
    let cover = (0.5 - d / 2.0).clamp(0.0, 1.0);
    (2224.0 * cover).round() as u16
}

fn big_volume() -> Volume {
    let mut b = BrickedVolumeBuilder::new(DIMS, u64::MAX).expect("dimensions are valid");
    let balls = [
        ([1200.0, 1100.0, 200.0], 48.0),
        ([1024.0, 1024.0, 1000.0], 48.0),
    ];
    for (c, r) in balls {
        // The bricks the ball (and its smoothed edge) touches.
        let lo = c.map(|v| ((v - r - 2.0) as usize) / BRICK);
        let hi = c.map(|v| ((v + r + 2.0) as usize) / BRICK);
        for bz in lo[2]..=hi[2] {
            for by in lo[1]..=hi[1] {
                for bx in lo[0]..=hi[0] {
                    let brick = b.brick_mut([bx, by, bz]).expect("inside the volume");
                    for (i, v) in brick.iter_mut().enumerate() {
                        let p = [
                            (bx * BRICK + i % BRICK) as f64,
                            (by * BRICK + (i / BRICK) % BRICK) as f64,
                            (bz * BRICK + i / (BRICK * BRICK)) as f64,
                        ];
                        *v = (*v).max(ball(p, c, r));
                    }
                }
            }
        }
    }
    let spacing = [0.5, 0.5, 0.5];
    Volume::new(
        b.finish(),
        spacing,
        Mat4::from_linear_translation(&Mat3::diag(spacing), [0.0; 3]),
        ValueEncoding {
            slope: 1.0,
            intercept: -1024.0,
        },
    )
    .expect("a valid volume")
}

#[test]
fn issue11_volume_over_2_32_voxels_matches_reference() {
    let vol = big_volume();
    let voxels = vol.bricks().data().len() as u64;
    assert!(voxels > 1 << 32, "{voxels} voxels do not cross 2^32");
    let r = Renderer::new(&vol);
    // Looking down the z axis (both balls in view), a quarter pixel per voxel.
    let base = RenderRequest {
        tf: "ct-bone".into(),
        step: 1.0,
        camera: Camera::default()
            .with_elevation(90.0)
            .with_zoom(Zoom::Factor(0.25)),
        ..Default::default()
    }
    .with_size(128, 128);
    let reference = r
        .render(&RenderRequest {
            reference: true,
            ..base.clone()
        })
        .expect("valid request");
    assert!(
        reference.counters.samples_visible > 10_000,
        "the balls are not in view ({} visible samples)",
        reference.counters.samples_visible
    );
    for isa in Isa::CONCRETE {
        if !isa.available() {
            brickcast_testing::skipped(&format!(
                "{} path: this CPU lacks {}",
                isa.name(),
                isa.requirement()
            ));
            continue;
        }
        let f = r
            .render(&RenderRequest {
                isa,
                ..base.clone()
            })
            .expect("valid request");
        assert_eq!(f.isa, isa);
        assert!(
            f.counters.bricks_visited > 0,
            "{isa:?}: the frame took the reference path, not the brick passes"
        );
        assert_eq!(
            f.image,
            reference.image,
            "{isa:?}: differs from the reference (max 8-bit difference {})",
            f.image.max_diff_u8(&reference.image)
        );
    }
}
