//! Front-to-back brick orders for the eight octants of an orthographic view direction, generated on the fly
//! (no memory): z, then y, then x, each axis walked in the direction the rays travel.

/// Linear brick indices (x fastest) in a front-to-back visibility order for rays travelling along `dir`.
///
/// # Invariants
/// For every brick `A` and every brick `B` that a ray along `dir` can reach after leaving `A`, `A` comes first:
/// a ray's path visits bricks with coordinates monotone in each axis, and this order is lexicographic in the
/// axis-flipped coordinates.
pub fn front_to_back(counts: [usize; 3], dir: [f64; 3]) -> impl Iterator<Item = usize> {
    let [nx, ny, nz] = counts;
    let flip = dir.map(|d| d < 0.0);
    let walk = move |i: usize, n: usize, f: bool| if f { n - 1 - i } else { i };
    (0..nz).flat_map(move |zi| {
        (0..ny).flat_map(move |yi| {
            (0..nx).map(move |xi| {
                let (x, y, z) = (
                    walk(xi, nx, flip[0]),
                    walk(yi, ny, flip[1]),
                    walk(zi, nz, flip[2]),
                );
                (z * ny + y) * nx + x
            })
        })
    })
}

/// Linear brick indices (x fastest) in a front-to-back visibility order for rays that all start at one point,
/// the eye of a perspective view, which lies in brick `eye` (coordinates in bricks; each may be `-1` or the
/// count on its axis when the eye lies outside the volume on that side).
///
/// Bricks are sorted by their distance from the eye's brick in brick steps, `Σ |c_i − eye_i|`, ties by index.
///
/// # Invariants
/// For every ray from a point inside brick `eye` and every brick `B` it reaches after brick `A`, `A` comes
/// first: along such a ray each brick coordinate moves monotonically away from the eye's (it starts there and
/// changes in one direction only), so every brick the ray enters is at least one step farther than the last.
pub fn from_point(counts: [usize; 3], eye: [i64; 3]) -> Vec<usize> {
    let [nx, ny, nz] = counts;
    let mut keyed: Vec<(u64, usize)> = (0..nx * ny * nz)
        .map(|b| {
            let c = [b % nx, (b / nx) % ny, b / (nx * ny)];
            let d: u64 = (0..3).map(|i| (c[i] as i64 - eye[i]).unsigned_abs()).sum();
            (d, b)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, b)| b).collect()
}

/// Which of the eight octants `dir` falls in (bit `i` set when axis `i` is negative).
pub fn octant(dir: [f64; 3]) -> usize {
    (dir[0] < 0.0) as usize | ((dir[1] < 0.0) as usize) << 1 | ((dir[2] < 0.0) as usize) << 2
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rays from points inside, beside and outside a grid of bricks, in many directions: the bricks each ray
    /// passes through (walked in small steps) come in the order's order.
    #[test]
    fn point_orders_are_visibility_orders() {
        let counts = [5usize, 4, 3];
        let edge = 32.0;
        let eyes = [
            [70.3, 50.1, 40.7],
            [1.2, 127.5, 95.0],
            [-40.0, 60.0, 200.0],
            [300.0, -10.0, 30.0],
            [159.9, 0.5, 64.1],
        ];
        for eye in eyes {
            let cell = eye.map(|v: f64| (v / edge).floor() as i64);
            let cell = [0, 1, 2].map(|i| cell[i].clamp(-1, counts[i] as i64));
            let order = from_point(counts, cell);
            let mut rank = vec![usize::MAX; 60];
            for (r, &b) in order.iter().enumerate() {
                assert_eq!(rank[b], usize::MAX, "brick listed twice");
                rank[b] = r;
            }
            assert!(rank.iter().all(|&r| r != usize::MAX), "a brick is missing");
            for i in 0..400 {
                // Directions spread over the sphere (a Fibonacci lattice).
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / 400.0;
                let phi = i as f64 * 2.399_963;
                let r = (1.0 - z * z).sqrt();
                let dir = [r * phi.cos(), r * phi.sin(), z];
                let mut last: Option<usize> = None;
                for s in 0..4000 {
                    let t = s as f64 * 0.25;
                    let p = [0, 1, 2].map(|a| eye[a] + dir[a] * t);
                    let c = p.map(|v| (v / edge).floor() as i64);
                    if (0..3).any(|a| c[a] < 0 || c[a] >= counts[a] as i64) {
                        continue;
                    }
                    let b =
                        ((c[2] as usize * counts[1]) + c[1] as usize) * counts[0] + c[0] as usize;
                    if let Some(l) = last {
                        assert!(
                            rank[l] <= rank[b],
                            "eye {eye:?} dir {dir:?}: brick {b} before {l}"
                        );
                    }
                    last = Some(b);
                }
            }
        }
    }

    #[test]
    fn octant_orders_are_visibility_orders() {
        let counts = [4, 3, 5];
        for oct in 0..8 {
            let dir = [0, 1, 2].map(|i| {
                if oct >> i & 1 == 1 {
                    -0.3 - i as f64 * 0.1
                } else {
                    0.2 + i as f64 * 0.1
                }
            });
            assert_eq!(octant(dir), oct);
            let order: Vec<usize> = front_to_back(counts, dir).collect();
            let mut rank = vec![usize::MAX; 60];
            for (r, &b) in order.iter().enumerate() {
                assert_eq!(rank[b], usize::MAX, "brick listed twice");
                rank[b] = r;
            }
            // Every forward neighbour (one step along the ray's direction in any axis) comes later, so by
            // induction every brick a ray can reach later does.
            for z in 0..5i64 {
                for y in 0..3i64 {
                    for x in 0..4i64 {
                        let b = ((z * 3 + y) * 4 + x) as usize;
                        for axis in 0..3 {
                            let mut q = [x, y, z];
                            q[axis] += if dir[axis] < 0.0 { -1 } else { 1 };
                            if q.iter().zip([4, 3, 5]).all(|(&c, n)| (0..n).contains(&c)) {
                                let nb = ((q[2] * 3 + q[1]) * 4 + q[0]) as usize;
                                assert!(rank[b] < rank[nb]);
                            }
                        }
                    }
                }
            }
        }
    }
}
