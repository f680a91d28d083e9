/// Maps stored `u16` values to data units: `value = stored * slope + intercept`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValueEncoding {
    /// Data units per stored unit.
    pub slope: f64,
    /// Data value of stored 0.
    pub intercept: f64,
}

impl ValueEncoding {
    /// `value = stored`.
    pub fn identity() -> Self {
        Self {
            slope: 1.0,
            intercept: 0.0,
        }
    }
    /// Stored to data units.
    pub fn to_value(&self, stored: f64) -> f64 {
        stored * self.slope + self.intercept
    }
    /// Data units to (fractional, unclamped) stored units.
    pub fn to_stored(&self, value: f64) -> f64 {
        (value - self.intercept) / self.slope
    }
}
