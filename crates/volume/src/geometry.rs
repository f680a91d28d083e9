//! Small fixed-size matrices for geometry (f64, row-major).

/// A 3×3 matrix, row-major.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mat3 {
    /// Rows.
    pub m: [[f64; 3]; 3],
}

impl Mat3 {
    /// The identity.
    pub fn identity() -> Self {
        Self::diag([1.0, 1.0, 1.0])
    }
    /// A diagonal matrix.
    pub fn diag(d: [f64; 3]) -> Self {
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            m[i][i] = d[i];
        }
        Self { m }
    }
    /// Builds a matrix from its three columns.
    pub fn from_cols(c: [[f64; 3]; 3]) -> Self {
        let mut m = [[0.0; 3]; 3];
        for (j, col) in c.iter().enumerate() {
            for i in 0..3 {
                m[i][j] = col[i];
            }
        }
        Self { m }
    }
    /// Column `j`.
    pub fn col(&self, j: usize) -> [f64; 3] {
        [self.m[0][j], self.m[1][j], self.m[2][j]]
    }
    /// `self · v`.
    pub fn mul_vec(&self, v: [f64; 3]) -> [f64; 3] {
        let m = &self.m;
        [
            m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
        ]
    }
    /// `self · o`.
    pub fn mul(&self, o: &Mat3) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.m[i][k] * o.m[k][j]).sum();
            }
        }
        Mat3 { m: r }
    }
    /// The transpose.
    pub fn transpose(&self) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = self.m[j][i];
            }
        }
        Mat3 { m: r }
    }
    /// The determinant.
    pub fn det(&self) -> f64 {
        let m = &self.m;
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }
    /// The inverse, or `None` when singular or not finite.
    pub fn inverse(&self) -> Option<Mat3> {
        let d = self.det();
        let scale = self.m.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
        if !d.is_finite() || scale == 0.0 || d.abs() <= 1e-12 * scale * scale * scale {
            return None;
        }
        let m = &self.m;
        let c = |r0: usize, c0: usize, r1: usize, c1: usize| {
            m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
        };
        let r = [
            [c(1, 1, 2, 2) / d, -c(0, 1, 2, 2) / d, c(0, 1, 1, 2) / d],
            [-c(1, 0, 2, 2) / d, c(0, 0, 2, 2) / d, -c(0, 0, 1, 2) / d],
            [c(1, 0, 2, 1) / d, -c(0, 0, 2, 1) / d, c(0, 0, 1, 1) / d],
        ];
        Some(Mat3 { m: r })
    }
}

/// An affine 4×4 matrix, row-major; the last row is `[0, 0, 0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mat4 {
    /// Rows.
    pub m: [[f64; 4]; 4],
}

impl Mat4 {
    /// The identity.
    pub fn identity() -> Self {
        Self::from_linear_translation(&Mat3::identity(), [0.0; 3])
    }
    /// `x ↦ linear · x + t`.
    pub fn from_linear_translation(linear: &Mat3, t: [f64; 3]) -> Self {
        let mut m = [[0.0; 4]; 4];
        for i in 0..3 {
            m[i][..3].copy_from_slice(&linear.m[i]);
            m[i][3] = t[i];
        }
        m[3][3] = 1.0;
        Self { m }
    }
    /// The 3×3 linear part.
    pub fn linear(&self) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            row.copy_from_slice(&self.m[i][..3]);
        }
        Mat3 { m: r }
    }
    /// The translation part.
    pub fn translation(&self) -> [f64; 3] {
        [self.m[0][3], self.m[1][3], self.m[2][3]]
    }
    /// Applies the map to a point.
    pub fn transform_point(&self, p: [f64; 3]) -> [f64; 3] {
        let l = self.linear().mul_vec(p);
        let t = self.translation();
        [l[0] + t[0], l[1] + t[1], l[2] + t[2]]
    }
    /// Applies the linear part to a vector.
    pub fn transform_vector(&self, v: [f64; 3]) -> [f64; 3] {
        self.linear().mul_vec(v)
    }
    /// The inverse affine map, or `None` when singular or not finite.
    pub fn inverse(&self) -> Option<Mat4> {
        if self.m.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let li = self.linear().inverse()?;
        let t = li.mul_vec(self.translation());
        Some(Mat4::from_linear_translation(&li, [-t[0], -t[1], -t[2]]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_round_trips() {
        let l = Mat3::from_cols([[0.5, 0.1, 0.0], [0.0, 0.7, 0.2], [0.3, 0.0, 2.0]]);
        let m = Mat4::from_linear_translation(&l, [1.0, -2.0, 3.0]);
        let inv = m.inverse().unwrap();
        let p = [3.0, 4.0, -5.0];
        let q = inv.transform_point(m.transform_point(p));
        for i in 0..3 {
            assert!((p[i] - q[i]).abs() < 1e-12);
        }
        assert!(Mat3::diag([1.0, 0.0, 1.0]).inverse().is_none());
    }
}
