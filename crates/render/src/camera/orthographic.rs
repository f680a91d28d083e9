//! The orthographic camera: parallel rays, the octant brick orders and the paper's template projection.

use super::{
    add, box_corners, brick_lo, dot, min_spacing, norm, scale, with_slack, Camera, CameraModel,
    Zoom,
};
use crate::request::RequestError;
use brickcast_accel::projection::{self, Projection, Rect, Templates, ZBuffer};
use brickcast_accel::{order, Classification};
use brickcast_volume::{Mat3, Volume};

/// Parallel rays in voxel space.
///
/// # Invariants
/// - The ray of pixel `(px, py)` starts at `origin + px·du + py·dv` and runs along `dir`, a unit vector in voxel
///   space, so ray parameters are in voxels.
/// - `screen` maps a voxel-space point to `(px, py, t)`: the pixel whose ray passes through it and the ray
///   parameter there.
#[derive(Clone, Debug)]
pub struct Orthographic {
    origin: [f64; 3],
    du: [f64; 3],
    dv: [f64; 3],
    dir: [f64; 3],
    templates: Templates,
    light: [f64; 3],
    zoom: f64,
    width: usize,
    height: usize,
}

impl Orthographic {
    /// `camera` looking at `volume`, for an image of `width × height` pixels (both at least 1).
    pub fn new(
        camera: &Camera,
        volume: &Volume,
        width: usize,
        height: usize,
    ) -> Result<Self, RequestError> {
        let degenerate = || RequestError::OutOfRange {
            field: "camera",
            value: format!("{camera:?}"),
            expected: "a view whose pixel footprint in the volume is not degenerate".into(),
        };
        let wfv = volume.world_from_voxel();
        let vfw = wfv.inverse().ok_or_else(degenerate)?;
        let dims = volume.dims();
        let (d, right, up) = camera.basis();
        let centre = wfv.transform_point(dims.map(|n| (n as f64 - 1.0) * 0.5));
        let min_spacing = min_spacing(volume);
        // Extent of the sampled box [0, n-1]^3 about its centre, across and along the view.
        let (mut ext_r, mut ext_u, mut radius) = (0.0f64, 0.0f64, 0.0f64);
        for p in box_corners(volume) {
            let q = add(p, scale(centre, -1.0));
            ext_r = ext_r.max(dot(q, right).abs());
            ext_u = ext_u.max(dot(q, up).abs());
            radius = radius.max(norm(q));
        }
        let pixel_mm = match camera.zoom {
            Zoom::Factor(z) => min_spacing / z,
            // 2% margin so the silhouette does not touch the border.
            Zoom::Fit => {
                (2.0 * ext_r / width as f64)
                    .max(2.0 * ext_u / height as f64)
                    .max(1e-9)
                    * 1.02
            }
        };
        let (w, h) = (width as f64, height as f64);
        // Pixel centres on the plane through the centre, then moved back in front of the volume.
        let p00 = add(
            add(
                centre,
                scale(right, (0.5 - w * 0.5 + camera.pan[0]) * pixel_mm),
            ),
            scale(up, -(0.5 - h * 0.5 + camera.pan[1]) * pixel_mm),
        );
        let start = add(p00, scale(d, -(radius + 1.0)));
        let lin_inv = vfw.linear();
        let origin = vfw.transform_point(start);
        let du = lin_inv.mul_vec(scale(right, pixel_mm));
        let dv = lin_inv.mul_vec(scale(up, -pixel_mm));
        let dir_raw = lin_inv.mul_vec(d);
        let dir = scale(dir_raw, 1.0 / norm(dir_raw));
        let m = Mat3::from_cols([du, dv, dir])
            .inverse()
            .ok_or_else(degenerate)?;
        if !(origin
            .iter()
            .chain(&du)
            .chain(&dv)
            .chain(&dir)
            .all(|v| v.is_finite()))
        {
            return Err(degenerate());
        }
        let c = m.mul_vec(origin);
        let screen = Projection {
            m: m.m,
            c: [-c[0], -c[1], -c[2]],
        };
        Ok(Self {
            origin,
            du,
            dv,
            dir,
            templates: Templates::new(screen),
            light: scale(d, -1.0),
            zoom: min_spacing / pixel_mm,
            width,
            height,
        })
    }

    /// The rays' common direction, voxel space (unit).
    pub fn dir(&self) -> [f64; 3] {
        self.dir
    }
}

impl CameraModel for Orthographic {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    #[inline]
    fn ray(&self, px: usize, py: usize) -> ([f64; 3], [f64; 3]) {
        let o = add(
            self.origin,
            add(scale(self.du, px as f64), scale(self.dv, py as f64)),
        );
        (o, self.dir)
    }

    fn brick_order(&self, counts: [usize; 3]) -> Vec<u32> {
        // The octant's order: the rays are parallel.
        order::front_to_back(counts, self.dir)
            .map(|b| b as u32)
            .collect()
    }

    fn brick_pixels(&self, b: usize, counts: [usize; 3]) -> Rect {
        let (r, _) = projection::Footprint::place(
            &self.templates,
            3,
            brick_lo(b, counts),
            self.width,
            self.height,
        );
        with_slack(r, self.width, self.height)
    }

    fn project_nodes(
        &self,
        class: &Classification,
        counts: [usize; 3],
        bricks: &[usize],
    ) -> ZBuffer {
        projection::project_parallel(
            class,
            counts,
            bricks,
            &self.templates,
            self.width,
            self.height,
        )
        .0
    }

    fn light(&self) -> [f64; 3] {
        self.light
    }

    fn zoom(&self) -> f64 {
        self.zoom
    }
}
