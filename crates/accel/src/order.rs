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

/// Which of the eight octants `dir` falls in (bit `i` set when axis `i` is negative).
pub fn octant(dir: [f64; 3]) -> usize {
    (dir[0] < 0.0) as usize | ((dir[1] < 0.0) as usize) << 1 | ((dir[2] < 0.0) as usize) << 2
}

#[cfg(test)]
mod tests {
    use super::*;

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
