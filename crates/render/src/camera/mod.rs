//! Cameras: the [`Camera`] a request describes (in patient space) and the [`CameraModel`] interface through
//! which the ray caster sees it (in voxel space).
//!
//! Patient space is DICOM's LPS (x to the patient's left, y posterior, z superior), in mm. The default view is
//! anterior (the camera in front of the patient looking posteriorly), head up, so the patient's left is on the
//! right of the image (radiological convention for a frontal view). Azimuth turns the camera about the
//! superior axis (90° = view from the patient's left), elevation raises it (looking down), roll turns the
//! image about the view direction. All angles in degrees.
//!
//! Ray generation, brick ordering and node projection ask a [`CameraModel`] for what they need, so that a new
//! projection is a new module implementing it: [`Orthographic`] (the paper's) and [`Perspective`].

mod orthographic;
mod perspective;

pub use orthographic::Orthographic;
pub use perspective::Perspective;

use crate::request::{RequestError, MAX_ANGLE, MAX_EYE, MAX_FOV, MAX_PAN, MAX_ZOOM, MIN_FOV};
use brickcast_accel::projection::{Rect, ZBuffer};
use brickcast_accel::Classification;
use brickcast_volume::{Volume, BRICK};
use serde::{Deserialize, Serialize};

/// How the camera projects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Parallel rays (the paper's; its octree projection uses translated templates).
    #[default]
    Orthographic,
    /// Rays from one eye (`fov`, `eye`), which may lie inside the volume: an endoscopic fly-through.
    Perspective,
}

/// Zoom as the paper's zoom factor: pixels per voxel (of the smallest spacing), or fit the volume.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Zoom {
    /// The whole volume in view, whatever the angle (JSON `"fit"`).
    #[default]
    Fit,
    /// Pixels per voxel (a JSON number).
    Factor(f64),
}

impl Serialize for Zoom {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Zoom::Fit => s.serialize_str("fit"),
            Zoom::Factor(z) => s.serialize_f64(*z),
        }
    }
}

impl<'de> Deserialize<'de> for Zoom {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Name(String),
            Factor(f64),
        }
        match Raw::deserialize(d)? {
            Raw::Name(s) if s == "fit" => Ok(Zoom::Fit),
            Raw::Name(s) => Err(serde::de::Error::custom(format!(
                "zoom `{s}` is neither \"fit\" nor a number"
            ))),
            Raw::Factor(z) => Ok(Zoom::Factor(z)),
        }
    }
}

impl std::str::FromStr for Zoom {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "fit" {
            return Ok(Zoom::Fit);
        }
        s.parse::<f64>()
            .map(Zoom::Factor)
            .map_err(|_| format!("`{s}` is neither `fit` nor a zoom factor"))
    }
}

/// A camera about the volume's centre, in patient space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Camera {
    /// How rays are cast.
    pub projection: Projection,
    /// Rotation about the superior axis, degrees.
    pub azimuth: f64,
    /// Rotation towards looking down, degrees.
    pub elevation: f64,
    /// Rotation about the view direction, degrees.
    pub roll: f64,
    /// Zoom.
    pub zoom: Zoom,
    /// Pan of the image, pixels (x right, y down).
    pub pan: [f64; 2],
    /// Vertical field of view of the perspective projection, degrees.
    pub fov: f64,
    /// The perspective projection's eye, patient coordinates (mm); `None` orbits the volume's centre at the
    /// distance the zoom gives. Anywhere, inside the volume too: rays start at the eye.
    pub eye: Option<[f64; 3]>,
}

/// The field of view a perspective camera has unless told, degrees (VTK's default view angle).
pub const DEFAULT_FOV: f64 = 30.0;

impl Default for Camera {
    fn default() -> Self {
        Self {
            projection: Projection::Orthographic,
            azimuth: 0.0,
            elevation: 0.0,
            roll: 0.0,
            zoom: Zoom::Fit,
            pan: [0.0; 2],
            fov: DEFAULT_FOV,
            eye: None,
        }
    }
}

impl Camera {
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

    /// Checks every field (part of [`crate::RenderRequest::validate`]).
    pub fn validate(&self) -> Result<(), RequestError> {
        let bad = |field: &'static str, v: f64, expected: &str| RequestError::OutOfRange {
            field,
            value: v.to_string(),
            expected: expected.into(),
        };
        for (field, a) in [
            ("azimuth", self.azimuth),
            ("elevation", self.elevation),
            ("roll", self.roll),
        ] {
            if !(a.is_finite() && a.abs() <= MAX_ANGLE) {
                return Err(bad(
                    field,
                    a,
                    &format!("a finite angle of at most {MAX_ANGLE}°"),
                ));
            }
        }
        if let Zoom::Factor(z) = self.zoom {
            if !(z.is_finite() && z > 0.0 && z <= MAX_ZOOM) {
                return Err(bad(
                    "zoom",
                    z,
                    &format!("\"fit\" or (0, {MAX_ZOOM}] pixels per voxel"),
                ));
            }
        }
        for p in self.pan {
            if !(p.is_finite() && p.abs() <= MAX_PAN) {
                return Err(bad("pan", p, &format!("finite, at most {MAX_PAN} pixels")));
            }
        }
        if !(self.fov.is_finite() && (MIN_FOV..=MAX_FOV).contains(&self.fov)) {
            return Err(bad(
                "fov",
                self.fov,
                &format!("[{MIN_FOV}, {MAX_FOV}] degrees"),
            ));
        }
        if let Some(eye) = self.eye {
            if self.projection != Projection::Perspective {
                return Err(RequestError::OutOfRange {
                    field: "eye",
                    value: format!("{eye:?}"),
                    expected: "no eye: only the perspective projection has one".into(),
                });
            }
            if let Some(&e) = eye.iter().find(|e| !(e.is_finite() && e.abs() <= MAX_EYE)) {
                return Err(bad("eye", e, &format!("finite, at most {MAX_EYE} mm")));
            }
        }
        Ok(())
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

    /// The camera's model for an image of `width × height` pixels of `volume`.
    pub fn model(
        &self,
        volume: &Volume,
        width: usize,
        height: usize,
    ) -> Result<Box<dyn CameraModel>, RequestError> {
        self.validate()?;
        match self.projection {
            Projection::Orthographic => {
                Ok(Box::new(Orthographic::new(self, volume, width, height)?))
            }
            Projection::Perspective => Ok(Box::new(Perspective::new(self, volume, width, height)?)),
        }
    }
}

/// What the ray caster asks of a camera, in voxel space.
///
/// # Invariants
/// - Every ray's direction is a unit vector in voxel space, so ray parameters are voxels.
/// - [`CameraModel::brick_order`] is a front-to-back visibility order: a brick comes before every brick that
///   a ray can reach after leaving it.
/// - Footprints ([`CameraModel::brick_pixels`], [`CameraModel::project_nodes`]) are conservative: they hold
///   every pixel whose ray may pass through the box, with a depth no later than where such a ray enters it.
pub trait CameraModel: Send + Sync {
    /// Image width and height, pixels.
    fn size(&self) -> (usize, usize);
    /// The ray of pixel `(px, py)`: origin and unit direction, voxel coordinates.
    fn ray(&self, px: usize, py: usize) -> ([f64; 3], [f64; 3]);
    /// Every brick of a volume of `counts` bricks, front to back.
    fn brick_order(&self, counts: [usize; 3]) -> Vec<u32>;
    /// The pixels whose rays may cross brick `b` (of a volume of `counts` bricks), clipped to the image.
    fn brick_pixels(&self, b: usize, counts: [usize; 3]) -> Rect;
    /// The first possibly-visible depth of every pixel: the visible octree nodes of `bricks`, projected.
    fn project_nodes(
        &self,
        class: &Classification,
        counts: [usize; 3],
        bricks: &[usize],
    ) -> ZBuffer;
    /// Unit direction towards the headlight (the viewer), patient space.
    fn light(&self) -> [f64; 3];
    /// The zoom factor in effect: pixels per voxel of the smallest spacing (at the volume's centre).
    fn zoom(&self) -> f64;
    /// Where the rays start, patient coordinates (mm), when they share one point.
    fn eye(&self) -> Option<[f64; 3]> {
        None
    }
}

/// The lowest corner of brick `b` of a volume of `counts` bricks, voxels.
pub(crate) fn brick_lo(b: usize, counts: [usize; 3]) -> [f64; 3] {
    let bc = [
        b % counts[0],
        (b / counts[0]) % counts[1],
        b / (counts[0] * counts[1]),
    ];
    bc.map(|c| (c * BRICK) as f64)
}

/// A brick's footprint `r` on an image of `width × height` with one pixel of slack: a ray is tested against a
/// brick it might touch, never missed.
pub(crate) fn with_slack(r: Rect, width: usize, height: usize) -> Rect {
    Rect {
        x0: (r.x0 - 1).max(0),
        y0: (r.y0 - 1).max(0),
        x1: (r.x1 + 1).min(width as i32 - 1),
        y1: (r.y1 + 1).min(height as i32 - 1),
    }
}

/// The smallest voxel spacing of `volume`, mm (what zoom factors count pixels per).
pub(crate) fn min_spacing(volume: &Volume) -> f64 {
    volume
        .spacing()
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

/// The eight corners of `volume`'s sampled box `[0, n−1]³`, patient coordinates (mm).
pub(crate) fn box_corners(volume: &Volume) -> [[f64; 3]; 8] {
    let (wfv, dims) = (volume.world_from_voxel(), volume.dims());
    std::array::from_fn(|c| {
        wfv.transform_point([0, 1, 2].map(|i| {
            if (c >> i) & 1 == 1 {
                (dims[i] as f64 - 1.0).max(0.0)
            } else {
                0.0
            }
        }))
    })
}

pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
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
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_view_is_anterior_head_up() {
        let (d, right, up) = Camera::default().basis();
        assert_eq!(d.map(|v| v.round()), [0.0, 1.0, 0.0]); // looking posteriorly
        assert_eq!(right.map(|v| v.round()), [1.0, 0.0, 0.0]); // patient's left on the right
        assert_eq!(up.map(|v| v.round()), [0.0, 0.0, 1.0]); // head up
        let (d, _, _) = Camera::default().with_azimuth(90.0).basis();
        assert_eq!(d.map(|v| v.round()), [-1.0, 0.0, 0.0]); // from the patient's left
        let (d, _, up) = Camera::default().with_elevation(90.0).basis();
        assert_eq!(d.map(|v| v.round()), [0.0, 0.0, -1.0]); // from above
        assert_eq!(up.map(|v| v.round()), [0.0, 1.0, 0.0]);
    }

    #[test]
    fn perspective_fields_are_checked() {
        let p = Camera {
            projection: Projection::Perspective,
            eye: Some([1.0, -2.0, 3.0]),
            ..Camera::default()
        };
        assert!(p.validate().is_ok());
        for bad in [
            Camera { fov: 0.5, ..p },
            Camera { fov: 170.0, ..p },
            Camera { fov: f64::NAN, ..p },
            Camera {
                eye: Some([0.0, f64::INFINITY, 0.0]),
                ..p
            },
            Camera {
                eye: Some([2e4, 0.0, 0.0]),
                ..p
            },
            // An eye only means something to the perspective projection.
            Camera {
                projection: Projection::Orthographic,
                ..p
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<Camera>(&json).unwrap(), p);
        let c: Camera =
            serde_json::from_str(r#"{"projection":"perspective","fov":60,"eye":[0,1,2]}"#).unwrap();
        assert_eq!((c.fov, c.eye), (60.0, Some([0.0, 1.0, 2.0])));
    }

    #[test]
    fn zoom_reads_fit_or_a_number() {
        assert_eq!(serde_json::from_str::<Zoom>(r#""fit""#).unwrap(), Zoom::Fit);
        assert_eq!(
            serde_json::from_str::<Zoom>("2.5").unwrap(),
            Zoom::Factor(2.5)
        );
        assert!(serde_json::from_str::<Zoom>(r#""big""#).is_err());
        assert_eq!("fit".parse::<Zoom>(), Ok(Zoom::Fit));
        assert_eq!("3".parse::<Zoom>(), Ok(Zoom::Factor(3.0)));
    }
}
