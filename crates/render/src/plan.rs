//! Pre-rendering (paper §3, §5.3), per frame, from the camera and the classification alone: the bricks in
//! visibility order with the pixels each may cover, and the octree projection's first possibly-visible depth
//! per pixel. The ray loop ([`crate::cast`]) only follows the plan.

use crate::camera::CameraModel;
use crate::clip::Clipper;
use crate::request::Skip;
use brickcast_accel::projection::{Rect, ZBuffer};
use brickcast_accel::Classification;

/// A frame's plan.
///
/// # Invariants
/// `bricks` is a front-to-back visibility order of every brick that may hold visible data (every brick when
/// nothing is skipped) and is not culled by the crop box and clip planes, each with a rectangle holding every pixel whose ray may cross it; `zbuf`, when present,
/// holds per pixel a depth no later than the ray's first possibly-visible sample.
pub(crate) struct Plan {
    pub bricks: Vec<(u32, Rect)>,
    pub zbuf: Option<ZBuffer>,
}

/// Plans a frame of `camera` over bricks classified by `class` (a volume of `counts` bricks), on the current
/// thread pool. Bricks that `clip` removes are culled whatever the skipping (no ray samples them); with
/// skipping, so are bricks whose `labels` all hide.
pub(crate) fn plan(
    camera: &dyn CameraModel,
    class: &Classification,
    counts: [usize; 3],
    skip: Skip,
    clip: Option<&Clipper>,
    labels: Option<&crate::labels::LabelLook>,
) -> Plan {
    let skip_bricks = skip != Skip::None;
    let coords = |b: usize| {
        [
            b % counts[0],
            (b / counts[0]) % counts[1],
            b / (counts[0] * counts[1]),
        ]
    };
    let bricks: Vec<(u32, Rect)> = camera
        .brick_order(counts)
        .into_iter()
        .filter(|&b| !skip_bricks || class.brick_visible(b as usize))
        // Bricks whose labels all hide are as transparent (the march jumps them alike).
        .filter(|&b| !skip_bricks || labels.is_none_or(|l| !l.brick_hidden(b as usize)))
        .filter(|&b| clip.is_none_or(|c| !c.culls(coords(b as usize))))
        .filter_map(|b| {
            let r = camera.brick_pixels(b as usize, counts);
            (!r.is_empty()).then_some((b, r))
        })
        .collect();
    let zbuf = matches!(skip, Skip::Octree | Skip::All).then(|| {
        let ids: Vec<usize> = bricks.iter().map(|b| b.0 as usize).collect();
        camera.project_nodes(class, counts, &ids)
    });
    Plan { bricks, zbuf }
}
