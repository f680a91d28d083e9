//! Derivative-first gradient filters, evaluated at grid points (then trilinearly interpolated at samples).
//! All three are exact for a linear field away from the volume border.

use brickcast_volume::Addressing;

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

/// Weights of the 27-neighbourhood (index `(dz+1)·9 + (dy+1)·3 + (dx+1)`) for each gradient component.
struct Weights {
    x: [f32; 27],
    y: [f32; 27],
    z: [f32; 27],
}

const fn weights(neumann: bool) -> Weights {
    let mut w = Weights {
        x: [0.0; 27],
        y: [0.0; 27],
        z: [0.0; 27],
    };
    // Σ w·d_x² over the 18 neighbours with d_x ≠ 0 for w = 1/|d|: 2·1 + 8/√2 + 8/√3.
    let inv_sqrt2 = 0.707_106_781_186_547_5f64;
    let inv_sqrt3 = 0.577_350_269_189_625_8f64;
    let neumann_norm = 2.0 + 8.0 * inv_sqrt2 + 8.0 * inv_sqrt3;
    let mut i = 0;
    while i < 27 {
        let d = [
            (i % 3) as i32 - 1,
            ((i / 3) % 3) as i32 - 1,
            (i / 9) as i32 - 1,
        ];
        let nz = (d[0] != 0) as i32 + (d[1] != 0) as i32 + (d[2] != 0) as i32;
        let mut axis = 0;
        while axis < 3 {
            let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
            let v = if neumann {
                let wd = match nz {
                    1 => 1.0,
                    2 => inv_sqrt2,
                    3 => inv_sqrt3,
                    _ => 0.0,
                };
                wd * d[axis] as f64 / neumann_norm
            } else {
                let sa = if d[a] == 0 { 2.0 } else { 1.0 };
                let sb = if d[b] == 0 { 2.0 } else { 1.0 };
                sa * sb * d[axis] as f64 / 32.0
            };
            match axis {
                0 => w.x[i] = v as f32,
                1 => w.y[i] = v as f32,
                _ => w.z[i] = v as f32,
            }
            axis += 1;
        }
        i += 1;
    }
    w
}

static SOBEL: Weights = weights(false);
static NEUMANN: Weights = weights(true);

/// The gradient (in stored units per voxel, voxel-index axes) at grid point `(x, y, z)`, each coordinate in
/// `0 ..= n` (the addressing clamps the stencil to the volume).
#[inline]
pub fn gradient_at(
    data: &[u16],
    addr: &Addressing,
    filter: GradientFilter,
    x: i32,
    y: i32,
    z: i32,
) -> [f32; 3] {
    match filter {
        GradientFilter::Central => {
            let f = |dx: i32, dy: i32, dz: i32| data[addr.index(x + dx, y + dy, z + dz)] as f32;
            [
                (f(1, 0, 0) - f(-1, 0, 0)) * 0.5,
                (f(0, 1, 0) - f(0, -1, 0)) * 0.5,
                (f(0, 0, 1) - f(0, 0, -1)) * 0.5,
            ]
        }
        GradientFilter::Sobel | GradientFilter::Neumann => {
            let w = if filter == GradientFilter::Sobel {
                &SOBEL
            } else {
                &NEUMANN
            };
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
            let mut g = [0.0f32; 3];
            let mut i = 0;
            for zz in az {
                for yy in ay {
                    let row = zz + yy;
                    for xx in ax {
                        let v = data[(row + xx) as usize] as f32;
                        g[0] += w.x[i] * v;
                        g[1] += w.y[i] * v;
                        g[2] += w.z[i] * v;
                        i += 1;
                    }
                }
            }
            g
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickcast_testing::volume_from_fn;

    #[test]
    fn filters_are_exact_on_linear_fields() {
        let (a, b, c) = (3.0, -2.0, 5.0);
        let v = volume_from_fn([40, 40, 40], |x, y, z| 500.0 + a * x + b * y + c * z);
        let addr = Addressing::new(v.bricks());
        for f in [
            GradientFilter::Central,
            GradientFilter::Sobel,
            GradientFilter::Neumann,
        ] {
            // Interior points, including ones whose stencil crosses the brick face at 32.
            for &(x, y, z) in &[(5, 7, 9), (31, 32, 33), (32, 31, 1), (20, 20, 38)] {
                let g = gradient_at(v.bricks().data(), &addr, f, x, y, z);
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
