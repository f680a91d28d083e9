//! The orthographic camera, in patient space, and the voxel-space ray frame it induces.
//!
//! Patient space is DICOM's LPS (x to the patient's left, y posterior, z superior), in mm. The default view is
//! anterior (the camera in front of the patient looking posteriorly), head up, so the patient's left is on the
//! right of the image (radiological convention for a frontal view). Azimuth turns the camera about the
//! superior axis (90° = view from the patient's left), elevation raises it (looking down), roll turns the
//! image about the view direction. All angles in degrees.

use brickcast_accel::projection::Projection;
use brickcast_volume::{Mat3, Volume};

/// Zoom as the paper's zoom factor: pixels per voxel (of the smallest spacing), or fit the volume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Zoom {
    /// The whole volume in view, whatever the angle.
    Fit,
    /// Pixels per voxel.
    Factor(f64),
}

/// An orthographic camera about the volume's centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Rotation about the superior axis, in degrees.
    pub azimuth: f64,
    /// Rotation towards looking down, in degrees.
    pub elevation: f64,
    /// Rotation about the view direction, in degrees.
    pub roll: f64,
    /// Zoom.
    pub zoom: Zoom,
    /// Pan of the image, in pixels (x right, y down).
    pub pan: [f64; 2],
}

impl Camera {
    /// The anterior view, head up, volume fitted.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            azimuth: 0.0,
            elevation: 0.0,
            roll: 0.0,
            zoom: Zoom::Fit,
            pan: [0.0; 2],
        }
    }
    /// Returns the camera turned to `azimuth` degrees.
    pub fn with_azimuth(mut self, azimuth: f64) -> Self {
        self.azimuth = azimuth;
        self
    }
    /// Returns the camera raised to `elevation` degrees.
    pub fn with_elevation(mut self, elevation: f64) -> Self {
        self.elevation = elevation;
        self
    }
    /// Returns the camera with another zoom.
    pub fn with_zoom(mut self, zoom: Zoom) -> Self {
        self.zoom = zoom;
        self
    }

    /// View direction, screen right and screen up in patient space (unit vectors).
    pub fn basis(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (az, el, ro) = (
            self.azimuth.to_radians(),
            self.elevation.to_radians(),
            self.roll.to_radians(),
        );
        let up0 = [0.0, 0.0, 1.0];
        let d0 = [-az.sin(), az.cos(), 0.0];
        // Elevation tilts the view direction down and the up vector back.
        let d1 = add(scale(d0, el.cos()), scale(up0, -el.sin()));
        let up1 = add(scale(d0, el.sin()), scale(up0, el.cos()));
        let r1 = cross(d1, up1);
        // Roll turns right and up about the view direction.
        let right = add(scale(r1, ro.cos()), scale(up1, ro.sin()));
        let up = add(scale(up1, ro.cos()), scale(r1, -ro.sin()));
        (d1, right, up)
    }
}

pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Everything the ray loop needs about the view, in voxel space.
///
/// # Invariants
/// - The ray of pixel `(px, py)` starts at `origin + px·du + py·dv` and runs along `dir`, a unit vector in voxel
///   space, so ray parameters are in voxels.
/// - `projection` maps a voxel-space point to `(px, py, t)`: the pixel whose ray passes through it and the
///   ray parameter there.
#[derive(Clone, Debug)]
pub struct RayFrame {
    /// Ray origin of pixel (0, 0), voxel coordinates.
    pub origin: [f64; 3],
    /// Origin step per pixel to the right.
    pub du: [f64; 3],
    /// Origin step per pixel down.
    pub dv: [f64; 3],
    /// Unit ray direction in voxel space.
    pub dir: [f64; 3],
    /// Voxel space to screen.
    pub projection: Projection,
    /// Maps voxel-index gradients to patient-space gradients (`L⁻ᵀ`).
    pub normal_from_gradient: Mat3,
    /// Unit direction towards the headlight (towards the viewer), patient space.
    pub light: [f64; 3],
    /// Size of a pixel in mm.
    pub pixel_mm: f64,
    /// The zoom factor in effect (pixels per voxel of the smallest spacing).
    pub zoom: f64,
    /// Image size.
    pub width: usize,
    /// Image height.
    pub height: usize,
}

impl RayFrame {
    /// The frame of `camera` looking at `volume`.
    pub fn new(camera: &Camera, volume: &Volume) -> Self {
        assert!(
            camera.width > 0 && camera.height > 0,
            "image must have pixels"
        );
        let wfv = volume.world_from_voxel();
        let vfw = wfv
            .inverse()
            .expect("Volume guarantees an invertible world_from_voxel");
        let dims = volume.dims();
        let (d, right, up) = camera.basis();
        let centre_v = dims.map(|n| (n as f64 - 1.0) * 0.5);
        let centre = wfv.transform_point(centre_v);
        let min_spacing = volume
            .spacing()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        // Corners of the sampled box [0, n-1]^3 in patient space.
        let corners: Vec<[f64; 3]> = (0..8)
            .map(|c| {
                wfv.transform_point([0, 1, 2].map(|i| {
                    if (c >> i) & 1 == 1 {
                        (dims[i] as f64 - 1.0).max(0.0)
                    } else {
                        0.0
                    }
                }))
            })
            .collect();
        let (mut ext_r, mut ext_u, mut radius) = (0.0f64, 0.0f64, 0.0f64);
        for c in &corners {
            let q = add(*c, scale(centre, -1.0));
            ext_r = ext_r.max(dot(q, right).abs());
            ext_u = ext_u.max(dot(q, up).abs());
            radius = radius.max(norm(q));
        }
        let pixel_mm = match camera.zoom {
            Zoom::Factor(z) => {
                assert!(z > 0.0 && z.is_finite(), "zoom must be positive");
                min_spacing / z
            }
            // 2% margin so the silhouette does not touch the border.
            Zoom::Fit => {
                (2.0 * ext_r / camera.width as f64)
                    .max(2.0 * ext_u / camera.height as f64)
                    .max(1e-9)
                    * 1.02
            }
        };
        let (w, h) = (camera.width as f64, camera.height as f64);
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
            .expect("camera basis is independent");
        let c = m.mul_vec(origin);
        let projection = Projection {
            m: m.m,
            c: [-c[0], -c[1], -c[2]],
        };
        let normal_from_gradient = wfv.linear().inverse().expect("invertible").transpose();
        Self {
            origin,
            du,
            dv,
            dir,
            projection,
            normal_from_gradient,
            light: scale(d, -1.0),
            pixel_mm,
            zoom: min_spacing / pixel_mm,
            width: camera.width,
            height: camera.height,
        }
    }

    /// Ray origin of pixel `(px, py)`, voxel coordinates.
    #[inline]
    pub fn ray_origin(&self, px: usize, py: usize) -> [f64; 3] {
        add(
            self.origin,
            add(scale(self.du, px as f64), scale(self.dv, py as f64)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_view_is_anterior_head_up() {
        let (d, right, up) = Camera::new(10, 10).basis();
        assert_eq!(d.map(|v| v.round()), [0.0, 1.0, 0.0]); // looking posteriorly
        assert_eq!(right.map(|v| v.round()), [1.0, 0.0, 0.0]); // patient's left on the right
        assert_eq!(up.map(|v| v.round()), [0.0, 0.0, 1.0]); // head up
        let (d, _, _) = Camera::new(10, 10).with_azimuth(90.0).basis();
        assert_eq!(d.map(|v| v.round()), [-1.0, 0.0, 0.0]); // from the patient's left
        let (d, _, up) = Camera::new(10, 10).with_elevation(90.0).basis();
        assert_eq!(d.map(|v| v.round()), [0.0, 0.0, -1.0]); // from above
        assert_eq!(up.map(|v| v.round()), [0.0, 1.0, 0.0]);
    }
}
