//! The perspective camera: rays from one eye, which may lie inside the volume (a fly-through), the brick
//! order from the eye's brick, and node footprints from projected corners.

use super::{
    add, box_corners, brick_lo, dot, min_spacing, norm, scale, sub, with_slack, Camera,
    CameraModel, Zoom,
};
use crate::request::{RequestError, MAX_EYE};
use brickcast_accel::projection::{
    self, Footprint, Rect, ZBuffer, EPS_DEPTH, EPS_PIXELS, NODE_EDGES,
};
use brickcast_accel::{order, Classification};
use brickcast_volume::{Mat3, Volume, BRICK};

/// Margin by which every box is grown before it is projected, voxels, plus [`MARGIN_PER_VOXEL`] of the eye's
/// largest coordinate: far above the distance between a ray as computed here (f64) and its samples (an f32
/// origin and direction, fixed-point positions: at most about `6e-8` of the largest coordinate), so a sample
/// in a box lies on a pixel of its footprint.
const BOX_MARGIN: f64 = 1e-2;
/// How close to a brick face the eye may lie before it is moved off it, voxels, plus [`MARGIN_PER_VOXEL`] of
/// its largest coordinate (see [`Perspective::new`]).
const FACE_MARGIN: f64 = 1e-2;
/// Growth of both margins with the eye's distance from the voxel origin, voxels per voxel.
const MARGIN_PER_VOXEL: f64 = 1e-6;

/// Rays from one eye in voxel space.
///
/// # Invariants
/// - The ray of pixel `(px, py)` starts at `eye_voxel` and runs along the unit vector of
///   `a + px·du + py·dv`, so ray parameters are voxels from the eye.
/// - `screen` maps `q − eye_voxel` to `(λ·px, λ·py, λ)`: a point lies on pixel `(px, py)`'s ray when `λ > 0`.
/// - `eye_voxel` lies at least `FACE_MARGIN` from every brick face, so that a ray's first sample (from its f32
///   origin) lies in the eye's brick row on each axis, which [`order::from_point`] needs.
#[derive(Clone, Debug)]
pub struct Perspective {
    /// The eye, voxel coordinates (off the brick faces).
    eye_voxel: [f64; 3],
    /// [`BOX_MARGIN`] for this eye, voxels.
    margin: f64,
    /// The longest `a + px·du + py·dv` of the image's pixels (at a corner: the length is convex).
    ray_max: f64,
    eye_world: [f64; 3],
    a: [f64; 3],
    du: [f64; 3],
    dv: [f64; 3],
    screen: Mat3,
    light: [f64; 3],
    zoom: f64,
    width: usize,
    height: usize,
}

impl Perspective {
    /// `camera` (a perspective one) looking at `volume`, for an image of `width × height` pixels (both at
    /// least 1).
    ///
    /// Without an eye the camera orbits the volume's centre: at the distance where the volume's bounding
    /// sphere fills the narrower field of view (zoom `fit`), or where a pixel at the centre covers `1/zoom`
    /// voxels. The pan shifts the principal point, in pixels.
    pub fn new(
        camera: &Camera,
        volume: &Volume,
        width: usize,
        height: usize,
    ) -> Result<Self, RequestError> {
        let degenerate = || RequestError::OutOfRange {
            field: "camera",
            value: format!("{camera:?}"),
            expected: "a view whose rays are not degenerate in the volume".into(),
        };
        let wfv = volume.world_from_voxel();
        let vfw = wfv.inverse().ok_or_else(degenerate)?;
        let (d, right, up) = camera.basis();
        let corners = box_corners(volume);
        let centre = scale(corners.iter().fold([0.0; 3], |s, &c| add(s, c)), 1.0 / 8.0);
        let radius = corners
            .iter()
            .map(|&c| norm(sub(c, centre)))
            .fold(0.0f64, f64::max);
        let min_spacing = min_spacing(volume);
        let (w, h) = (width as f64, height as f64);
        let tan_v = (camera.fov * 0.5).to_radians().tan();
        // Size of a pixel on the plane one mm in front of the eye, mm.
        let s = 2.0 * tan_v / h;
        let eye_world = match camera.eye {
            Some(e) => e,
            None => {
                let dist = match camera.zoom {
                    Zoom::Fit => {
                        // The narrower half-angle of the view, with the orthographic camera's 2% margin.
                        let half = (camera.fov * 0.5).to_radians().min((tan_v * w / h).atan());
                        radius.max(min_spacing) / half.sin() * 1.02
                    }
                    Zoom::Factor(z) => (min_spacing / z) / s,
                };
                // (An eye farther than an explicit one may be would leave f32 ray parameters too coarse.)
                if dist.is_nan() || dist > MAX_EYE {
                    return Err(RequestError::OutOfRange {
                        field: "zoom",
                        value: format!("{:?}", camera.zoom),
                        expected: format!(
                            "a zoom that puts the perspective eye at most {MAX_EYE} mm from the volume (it would stand {dist:.0} mm away)"
                        ),
                    });
                }
                add(centre, scale(d, -dist))
            }
        };
        let lin = vfw.linear();
        let a = lin.mul_vec(add(
            add(d, scale(right, (0.5 - w * 0.5 + camera.pan[0]) * s)),
            scale(up, -(0.5 - h * 0.5 + camera.pan[1]) * s),
        ));
        let du = lin.mul_vec(scale(right, s));
        let dv = lin.mul_vec(scale(up, -s));
        let mut eye = vfw.transform_point(eye_world);
        let far = eye.iter().fold(0.0f64, |m, v| m.max(v.abs())) * MARGIN_PER_VOXEL;
        let face_margin = FACE_MARGIN + far;
        // Off the brick faces (at most twice the margin, far below a pixel's worth of view), so that no
        // rounding puts a ray's first sample in the brick behind the eye's.
        for v in &mut eye {
            let face = (*v / BRICK as f64).round() * BRICK as f64;
            if (*v - face).abs() < face_margin {
                *v = face + if *v >= face { 2.0 } else { -2.0 } * face_margin;
            }
        }
        let screen = Mat3::from_cols([du, dv, a])
            .inverse()
            .ok_or_else(degenerate)?;
        if !(eye
            .iter()
            .chain(&a)
            .chain(&du)
            .chain(&dv)
            .all(|v| v.is_finite()))
        {
            return Err(degenerate());
        }
        // The zoom in effect at the volume's centre (or one voxel ahead when the centre is behind the eye).
        let ahead = dot(sub(centre, eye_world), d).max(min_spacing);
        let ray_max = [
            (0.0, 0.0),
            (w - 1.0, 0.0),
            (0.0, h - 1.0),
            (w - 1.0, h - 1.0),
        ]
        .iter()
        .map(|&(x, y)| norm(add(a, add(scale(du, x), scale(dv, y)))))
        .fold(0.0f64, f64::max);
        Ok(Self {
            eye_voxel: eye,
            ray_max,
            margin: BOX_MARGIN + far,
            eye_world,
            a,
            du,
            dv,
            screen,
            light: scale(d, -1.0),
            zoom: min_spacing / (ahead * s),
            width,
            height,
        })
    }

    fn full(&self) -> Rect {
        Rect {
            x0: 0,
            y0: 0,
            x1: self.width as i32 - 1,
            y1: self.height as i32 - 1,
        }
    }
}

/// The rectangle without pixels.
const EMPTY: Rect = Rect {
    x0: 0,
    y0: 0,
    x1: -1,
    y1: -1,
};

impl Footprint for Perspective {
    /// The bounding rectangle of the projected vertices of the box (grown by the margin, `BOX_MARGIN`),
    /// cut where rays could first meet it, and its distance from the eye; the whole image when the eye is in
    /// it, none when no ray reaches it.
    fn place(&self, level: usize, lo: [f64; 3], width: usize, height: usize) -> (Rect, f32) {
        self.reach(level, lo, width, height)
            .unwrap_or((EMPTY, f32::INFINITY))
    }
}

impl Perspective {
    /// [`Footprint::place`], `None` when no ray reaches the box (wholly behind the cut).
    fn reach(
        &self,
        level: usize,
        lo: [f64; 3],
        width: usize,
        height: usize,
    ) -> Option<(Rect, f32)> {
        let edge = NODE_EDGES[level];
        let lo = lo.map(|v| v - self.margin);
        let hi = lo.map(|v| v + edge + 2.0 * self.margin);
        // Rays are unit vectors from the eye: none enters the box before its nearest point.
        let near: [f64; 3] = std::array::from_fn(|i| self.eye_voxel[i].clamp(lo[i], hi[i]));
        let dist = norm(sub(near, self.eye_voxel));
        let depth = (dist - EPS_DEPTH) as f32;
        if dist == 0.0 {
            // The eye is in the box: every ray starts in it.
            return Some((self.full(), depth));
        }
        // A ray's point at `λ` lies at most `λ·ray_max` from the eye, so the points of the box that any ray
        // meets have `λ ≥ dist / ray_max`: the box cut there projects to a bounded footprint, even when it
        // reaches around the eye's plane.
        let cut = dist / self.ray_max * (1.0 - 1e-9);
        let q: [[f64; 3]; 8] = std::array::from_fn(|c| {
            let p: [f64; 3] =
                std::array::from_fn(|i| if (c >> i) & 1 == 1 { hi[i] } else { lo[i] });
            self.screen.mul_vec(sub(p, self.eye_voxel))
        });
        let (mut u, mut v) = (
            [f64::INFINITY, f64::NEG_INFINITY],
            [f64::INFINITY, f64::NEG_INFINITY],
        );
        let mut vertex = |x: f64, y: f64, l: f64| {
            u = [u[0].min(x / l), u[1].max(x / l)];
            v = [v[0].min(y / l), v[1].max(y / l)];
        };
        // The vertices of the cut box: its corners beyond the cut, and where its edges cross the cut.
        for (c, a) in q.iter().enumerate() {
            if a[2] >= cut {
                vertex(a[0], a[1], a[2]);
            }
            for i in 0..3 {
                if c >> i & 1 == 1 {
                    continue;
                }
                let b = &q[c | 1 << i];
                if (a[2] >= cut) != (b[2] >= cut) {
                    let t = (cut - a[2]) / (b[2] - a[2]);
                    vertex(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, cut);
                }
            }
        }
        if u[0] > u[1] {
            // Wholly before the cut (behind the eye, or beside it out of view): no ray reaches it.
            return None;
        }
        let r = Rect {
            x0: ((u[0] - EPS_PIXELS).ceil().max(0.0)) as i32,
            x1: ((u[1] + EPS_PIXELS).floor().min(width as f64 - 1.0)) as i32,
            y0: ((v[0] - EPS_PIXELS).ceil().max(0.0)) as i32,
            y1: ((v[1] + EPS_PIXELS).floor().min(height as f64 - 1.0)) as i32,
        };
        Some((r, depth))
    }
}

impl CameraModel for Perspective {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    #[inline]
    fn ray(&self, px: usize, py: usize) -> ([f64; 3], [f64; 3]) {
        let d = add(
            self.a,
            add(scale(self.du, px as f64), scale(self.dv, py as f64)),
        );
        (self.eye_voxel, scale(d, 1.0 / norm(d)))
    }

    fn brick_order(&self, counts: [usize; 3]) -> Vec<u32> {
        // The rays diverge from the eye: order by brick steps from the eye's brick.
        let cell: [i64; 3] = std::array::from_fn(|i| {
            ((self.eye_voxel[i] / BRICK as f64).floor() as i64).clamp(-1, counts[i] as i64)
        });
        order::from_point(counts, cell)
            .into_iter()
            .map(|b| b as u32)
            .collect()
    }

    fn brick_pixels(&self, b: usize, counts: [usize; 3]) -> Rect {
        match self.reach(3, brick_lo(b, counts), self.width, self.height) {
            Some((r, _)) => with_slack(r, self.width, self.height),
            // No ray reaches it: no slack brings it back (the bricks behind the eye leave the plan).
            None => EMPTY,
        }
    }

    fn project_nodes(
        &self,
        class: &Classification,
        counts: [usize; 3],
        bricks: &[usize],
    ) -> ZBuffer {
        projection::project_parallel(class, counts, bricks, self, self.width, self.height).0
    }

    fn light(&self) -> [f64; 3] {
        self.light
    }

    fn zoom(&self) -> f64 {
        self.zoom
    }

    fn eye(&self) -> Option<[f64; 3]> {
        Some(self.eye_world)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Projection;

    fn volume() -> Volume {
        brickcast_testing::volume_from_fn([100, 80, 70], |x, _, _| x)
    }

    fn camera(eye: Option<[f64; 3]>) -> Camera {
        Camera {
            projection: Projection::Perspective,
            azimuth: 25.0,
            elevation: 15.0,
            eye,
            ..Camera::default()
        }
    }

    /// Every sample of every ray that lies in a box lies on a pixel of the box's footprint, no nearer than
    /// its depth; from outside and from inside the volume.
    #[test]
    fn footprints_hold_the_rays_that_cross_them() {
        let v = volume();
        let inside = v.world_from_voxel().transform_point([40.0, 30.0, 20.0]);
        let outside_boxes = [
            (2, [44.0, 36.0, 20.0]),
            (1, [8.0, 16.0, 40.0]),
            (0, [32.0, 32.0, 16.0]),
        ];
        // Ahead of the eye (it looks along about (−0.42, 0.87, −0.26)) and the box around it.
        // Beside and behind the eye too, reaching around its plane (`(0, [40.0, 8.0, 8.0])`, …).
        let inside_boxes = [
            (2, [32.0, 36.0, 16.0]),
            (1, [24.0, 48.0, 8.0]),
            (0, [16.0, 56.0, 0.0]),
            (0, [32.0, 16.0, 16.0]),
            // Reaching around the eye's plane, beside the eye and just above it.
            (1, [38.5, 30.5, 14.0]),
            (2, [39.0, 31.5, 18.0]),
        ];
        // Behind the eye: its footprint is empty.
        let cam = Perspective::new(&camera(Some(inside)), &v, 64, 48).unwrap();
        assert!(cam.place(0, [48.0, 16.0, 16.0], 64, 48).0.is_empty());
        // A brick wholly behind the eye leaves the plan (no slack brings it back): brick (1, 2, 0) of the
        // volume's 4 × 3 × 3 spans x 32..64, y 64..80, z 0..32, ahead of an eye at (40, 30, 20) looking
        // along +y, behind it looking along −y.
        let forward = Camera {
            projection: Projection::Perspective,
            eye: Some(inside),
            ..Camera::default()
        };
        let ahead = Perspective::new(&forward, &v, 64, 48).unwrap();
        let back = Camera {
            azimuth: 180.0,
            ..forward
        };
        let behind = Perspective::new(&back, &v, 64, 48).unwrap();
        let b = 1 + 4 * 2;
        assert!(
            !ahead.brick_pixels(b, [4, 3, 3]).is_empty(),
            "the brick ahead"
        );
        assert!(
            behind.brick_pixels(b, [4, 3, 3]).is_empty(),
            "the brick behind"
        );
        for (eye, boxes) in [
            (None, &outside_boxes[..]),
            (Some(inside), &inside_boxes[..]),
        ] {
            let cam = Perspective::new(&camera(eye), &v, 64, 48).unwrap();
            for &(level, lo) in boxes {
                let (r, depth) = cam.place(level, lo, 64, 48);
                let edge = NODE_EDGES[level];
                let mut hits = 0;
                for py in 0..48 {
                    for px in 0..64 {
                        let (o, d) = cam.ray(px, py);
                        for s in 0..6000 {
                            let t = s as f64 * 0.1;
                            let p = add(o, scale(d, t));
                            if (0..3).all(|i| p[i] >= lo[i] && p[i] <= lo[i] + edge) {
                                assert!(
                                    r.contains(px as i32, py as i32),
                                    "{eye:?} {level} ({px},{py})"
                                );
                                assert!(
                                    t >= depth as f64,
                                    "{eye:?} {level}: t {t} < depth {depth}"
                                );
                                hits += 1;
                            }
                        }
                    }
                }
                assert!(
                    hits > 0,
                    "no ray crosses the box: the test tests nothing ({eye:?} {level} {r:?})"
                );
            }
        }
    }

    #[test]
    fn rays_start_at_the_eye_and_fit_zooms_out() {
        let v = volume();
        let eye = [10.0, -20.0, 30.0];
        let cam = Perspective::new(&camera(Some(eye)), &v, 32, 32).unwrap();
        let (o, d) = cam.ray(16, 16);
        let o_world = v.world_from_voxel().transform_point(o);
        assert!(norm(sub(o_world, eye)) < 0.1, "{o_world:?}");
        assert!((norm(d) - 1.0).abs() < 1e-12);
        assert_eq!(CameraModel::eye(&cam), Some(eye));
        // Orbiting: the eye lies outside the volume's bounding sphere.
        let orbit = Perspective::new(&camera(None), &v, 32, 32).unwrap();
        let (o, _) = orbit.ray(0, 0);
        assert!((0..3).any(|i| o[i] < 0.0 || o[i] > [99.0, 79.0, 69.0][i]));
    }
}
