//! Derivative-first gradient filters, evaluated at grid points (then trilinearly interpolated at samples).
//! All three are exact for a linear field away from the volume border.

use brickcast_volume::BrickAccess;

/// Gradient estimation scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientFilter {
    /// `(f(x+1) − f(x−1)) / 2` per axis: 6 neighbours.
    Central,
    /// 3D Sobel: derivative `[-1, 0, 1]` ⊗ smoothing `[1, 2, 1]`², normalized by 32.
    Sobel,
    /// Neumann et al.'s 4D linear regression over the 3³ neighbourhood with weights `1/|d|`.
    Neumann,
}

impl GradientFilter {
    /// Parses `central`, `sobel` or `neumann`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "central" => Self::Central,
            "sobel" => Self::Sobel,
            "neumann" => Self::Neumann,
            _ => return None,
        })
    }
}

/// 1/√2 and 1/√3: Neumann weights of edge and corner neighbours (`1/|d|`).
const INV_SQRT2: f32 = std::f32::consts::FRAC_1_SQRT_2;
const INV_SQRT3: f32 = 0.577_350_26;
/// Σ w·d_x² over the 18 neighbours with d_x ≠ 0 for w = 1/|d|: 2·1 + 8/√2 + 8/√3.
const NEUMANN_NORM: f32 = 2.0 + 8.0 * INV_SQRT2 + 8.0 * INV_SQRT3;

/// Strides of the bricked storage inside one brick (x fastest): the offsets of a voxel's neighbours.
const SY: usize = 32;
const SZ: usize = 32 * 32;

/// Whether grid point `(x, y, z)` has its whole 3³ neighbourhood inside one brick and inside the volume, so
/// that neighbours lie at the constant strides `±1, ±32, ±1024` from it (the addressing would give the same
/// indices: it only differs where it clamps or crosses a brick face).
#[inline(always)]
fn interior(dims: [i32; 3], x: i32, y: i32, z: i32) -> bool {
    let inner = |c: i32, n: i32| ((c & 31) - 1) as u32 <= 29 && c + 1 < n;
    inner(x, dims[0]) && inner(y, dims[1]) && inner(z, dims[2])
}

/// [`gradient_at`] for a volume of `dims` voxels: the same values, read at constant strides where the
/// neighbourhood lies inside one brick (most grid points), through the addressing elsewhere.
#[inline(always)]
pub fn gradient_at_dims(
    bricks: &BrickAccess,
    dims: [i32; 3],
    filter: GradientFilter,
    x: i32,
    y: i32,
    z: i32,
) -> [f32; 3] {
    if !interior(dims, x, y, z) {
        return gradient_at(bricks, filter, x, y, z);
    }
    let data = bricks.storage();
    let c = bricks.index(x, y, z);
    if filter == GradientFilter::Central {
        let w = &data[c - SZ..=c + SZ];
        let f = |o: usize| w[o] as f32;
        return [
            (f(SZ + 1) - f(SZ - 1)) * 0.5,
            (f(SZ + SY) - f(SZ - SY)) * 0.5,
            (f(2 * SZ) - f(0)) * 0.5,
        ];
    }
    // One bounds check for the whole neighbourhood, then constant offsets.
    let w = &data[c - SZ - SY - 1..=c + SZ + SY + 1];
    let mut n = [[[0f32; 3]; 3]; 3];
    for (k, plane) in n.iter_mut().enumerate() {
        for (j, row) in plane.iter_mut().enumerate() {
            for (i, v) in row.iter_mut().enumerate() {
                *v = w[k * SZ + j * SY + i] as f32;
            }
        }
    }
    combine27(&n, filter)
}

/// The gradient (in stored units per voxel, voxel-index axes) at grid point `(x, y, z)`, each coordinate in
/// `0 ..= n` (the addressing clamps the stencil to the volume).
#[inline]
pub fn gradient_at(
    bricks: &BrickAccess,
    filter: GradientFilter,
    x: i32,
    y: i32,
    z: i32,
) -> [f32; 3] {
    let data = bricks.storage();
    let addr = bricks.addressing();
    if filter == GradientFilter::Central {
        let f = |dx: i32, dy: i32, dz: i32| data[bricks.index(x + dx, y + dy, z + dz)] as f32;
        return [
            (f(1, 0, 0) - f(-1, 0, 0)) * 0.5,
            (f(0, 1, 0) - f(0, -1, 0)) * 0.5,
            (f(0, 0, 1) - f(0, 0, -1)) * 0.5,
        ];
    }
    let ax = [
        addr.x[x as usize],
        addr.x[x as usize + 1],
        addr.x[x as usize + 2],
    ];
    let ay = [
        addr.y[y as usize],
        addr.y[y as usize + 1],
        addr.y[y as usize + 2],
    ];
    let az = [
        addr.z[z as usize],
        addr.z[z as usize + 1],
        addr.z[z as usize + 2],
    ];
    // n[dz][dy][dx], offsets −1, 0, +1.
    let mut n = [[[0f32; 3]; 3]; 3];
    for (k, zz) in az.iter().enumerate() {
        for (j, yy) in ay.iter().enumerate() {
            let row = zz + yy;
            for (i, xx) in ax.iter().enumerate() {
                n[k][j][i] = data[row + xx] as f32;
            }
        }
    }
    combine27(&n, filter)
}

/// Sobel or Neumann from the 3³ neighbourhood `n[dz][dy][dx]` (offsets −1, 0, +1).
#[inline(always)]
fn combine27(n: &[[[f32; 3]; 3]; 3], filter: GradientFilter) -> [f32; 3] {
    // Central differences along each axis over the 3×3 cross-section: d[a][b] at the other two offsets a, b.
    let mut dx = [[0f32; 3]; 3];
    let mut dy = [[0f32; 3]; 3];
    let mut dz = [[0f32; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            dx[a][b] = n[a][b][2] - n[a][b][0];
            dy[a][b] = n[a][2][b] - n[a][0][b];
            dz[a][b] = n[2][a][b] - n[0][a][b];
        }
    }
    // Weights by how many of the two other offsets are non-zero: centre line, edge lines, corner lines.
    let combine = |d: &[[f32; 3]; 3], w: [f32; 3], norm: f32| {
        let edges = d[0][1] + d[2][1] + d[1][0] + d[1][2];
        let corners = d[0][0] + d[0][2] + d[2][0] + d[2][2];
        (w[0] * d[1][1] + w[1] * edges + w[2] * corners) / norm
    };
    let (w, norm) = line_weights(filter);
    [
        combine(&dx, w, norm),
        combine(&dy, w, norm),
        combine(&dz, w, norm),
    ]
}

/// The weights of [`combine27`]'s centre, edge and corner lines and its normalization (every backend's
/// `combine27` takes them from here).
#[inline(always)]
pub(crate) fn line_weights(filter: GradientFilter) -> ([f32; 3], f32) {
    match filter {
        // Sobel: smoothing [1, 2, 1] on both other axes, derivative [−1, 0, 1]: 4·c + 2·e + 1·k over 2·16.
        GradientFilter::Sobel => ([4.0, 2.0, 1.0], 32.0),
        _ => ([1.0, INV_SQRT2, INV_SQRT3], NEUMANN_NORM),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickcast_testing::volume_from_fn;

    #[test]
    fn strided_gradients_equal_addressed_ones() {
        // Odd sizes: partial bricks, where the addressing clamps inside a brick's padding.
        let dims = [45usize, 37, 66];
        let v = volume_from_fn(dims, |x, y, z| {
            (x * 37.0 + y * y * 1.3 + z * x * 0.7 + (y * 0.9).sin() * 200.0) % 4000.0
        });
        let bricks = BrickAccess::new(v.bricks());
        let d = dims.map(|n| n as i32);
        for f in [
            GradientFilter::Central,
            GradientFilter::Sobel,
            GradientFilter::Neumann,
        ] {
            for z in 0..=d[2] {
                for y in 0..=d[1] {
                    for x in 0..=d[0] {
                        let a = gradient_at(&bricks, f, x, y, z);
                        let b = gradient_at_dims(&bricks, d, f, x, y, z);
                        assert_eq!(
                            a.map(f32::to_bits),
                            b.map(f32::to_bits),
                            "{f:?} {x} {y} {z}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn filters_are_exact_on_linear_fields() {
        let (a, b, c) = (3.0, -2.0, 5.0);
        let v = volume_from_fn([40, 40, 40], |x, y, z| 500.0 + a * x + b * y + c * z);
        let bricks = BrickAccess::new(v.bricks());
        for f in [
            GradientFilter::Central,
            GradientFilter::Sobel,
            GradientFilter::Neumann,
        ] {
            // Interior points, including ones whose stencil crosses the brick face at 32.
            for &(x, y, z) in &[(5, 7, 9), (31, 32, 33), (32, 31, 1), (20, 20, 38)] {
                let g = gradient_at(&bricks, f, x, y, z);
                for (got, want) in g.iter().zip([a, b, c]) {
                    assert!(
                        (*got as f64 - want).abs() < 1e-3,
                        "{f:?} at {x},{y},{z}: {g:?}"
                    );
                }
            }
        }
    }
}
