//! Shaded isosurfaces: each ray's first sample at or above the iso value, refined between it and the sample
//! before, lit with the gradient there. Shared by the reference renderer and the ray caster, which call
//! [`Kernel::iso_pixel`] on the same samples in the same order.
//!
//! Which samples are tested is the classification's business: the opacity is a step at the iso value
//! ([`iso_tf`]), so every transparent brick, octree node and CIC cell holds values below it only, and a ray's
//! first sample that reaches the value is its first visible one. The sample before it (skipped or not) lies
//! below the value, which is what the refinement needs.

use crate::kernel::{cell_of, trilerp, trilerp4, weights_of, Grad, Kernel, RaySetup, FIX_SHIFT};
use crate::tf::{self, TransferFunction, Units};
use brickcast_volume::Volume;

/// Per-frame constants of an isosurface.
#[derive(Clone, Debug)]
pub(crate) struct IsoSurface {
    /// The iso value, data units.
    iso: f64,
    /// Stored value → data value: `stored · slope + intercept`.
    slope: f64,
    intercept: f64,
    /// The surface's colour: the transfer function's at the iso value.
    rgb: [f32; 3],
}

/// The transfer function whose opacity makes the samples at or above `iso` (data units) visible: a step
/// from 0 to 1 ending at the value (a TF's first point holds to its left, so the step starts a hair below:
/// the value itself is opaque), colours from `tf`.
pub(crate) fn iso_tf(iso: f64, tf: &TransferFunction) -> TransferFunction {
    let below = iso - (iso.abs() * 1e-9).max(1e-9);
    TransferFunction {
        name: format!("isosurface {iso}"),
        units: Units::Data,
        opacity: vec![[below, 0.0], [iso, 1.0]],
        color: vec![[iso, 1.0, 1.0, 1.0]],
        shading: tf.shading,
        gradient_opacity: Vec::new(),
    }
}

impl IsoSurface {
    /// The surface at `iso` (data units) of `volume`, coloured by `tf`.
    pub fn new(iso: f64, tf: &TransferFunction, volume: &Volume) -> Self {
        let enc = volume.encoding();
        let x = tf::x_of_value(tf.units, volume.value_range(), iso);
        Self {
            iso,
            slope: enc.slope,
            intercept: enc.intercept,
            rgb: tf.rgb(x).map(|c| c as f32),
        }
    }

    fn data(&self, stored: f32) -> f64 {
        stored as f64 * self.slope + self.intercept
    }
}

impl Kernel<'_> {
    /// The value at a fixed-point position inside the volume (as a sample there would see it), with its
    /// cell and weights; `None` outside the sampled box.
    fn value_at_fix(&self, p: [i64; 3]) -> Option<([i32; 3], [f32; 3], f32)> {
        let inside = (0..3).all(|i| p[i] >= 0 && p[i] <= ((self.dims[i] - 1) as i64) << FIX_SHIFT);
        if !inside {
            return None;
        }
        let (c, f) = (cell_of(p), weights_of(p));
        let v = self.corners(c).map(|x| x as f32);
        Some((c, f, trilerp(&v, f)))
    }

    /// The pixel of ray `r` if its sample in cell `c` at weights `f`, of value `v` (stored units, as
    /// classification returned it), reaches the surface; `None` when it lies below (the ray goes on).
    ///
    /// The hit is refined on the segment from the sample before (one step back, `d_fix`) to this one, by
    /// linear interpolation of their values; it is shaded with the gradient interpolated there. A ray that
    /// starts at or above the value (at the volume's face or a cut) hits at its first sample.
    pub fn iso_pixel(
        &self,
        s: &IsoSurface,
        r: &RaySetup,
        c: [i32; 3],
        f: [f32; 3],
        v: f32,
    ) -> Option<[f32; 4]> {
        let dv = s.data(v);
        if dv < s.iso {
            return None;
        }
        // This sample's fixed-point position, from its cell and weights (the weights keep 24 of the 32
        // fraction bits: both renderers start from the same ones).
        let p: [i64; 3] = std::array::from_fn(|i| {
            ((c[i] as i64) << FIX_SHIFT) + (((f[i] as f64) * (1u64 << FIX_SHIFT) as f64) as i64)
        });
        let back: [i64; 3] = std::array::from_fn(|i| p[i] - r.d_fix[i]);
        let t = match self.value_at_fix(back) {
            Some((_, _, vb)) if s.data(vb) < s.iso => {
                let db = s.data(vb);
                ((s.iso - db) / (dv - db)).clamp(0.0, 1.0)
            }
            _ => 1.0,
        };
        // t = 1 is this sample itself.
        let hit: [i64; 3] =
            std::array::from_fn(|i| back[i] + (r.d_fix[i] as f64 * t).round() as i64);
        let (hc, hf, _) = self.value_at_fix(hit).or_else(|| self.value_at_fix(p))?;
        // A label surface takes the colour of the label around the hit (or, where the refined hit lies in a
        // cell without a shown corner, around this sample, which has one).
        let base = match self.labels {
            Some(l) => match l.surface_color(hc, hf) {
                Some(rgb) => rgb,
                None => l.surface_color(c, f).unwrap_or(s.rgb),
            },
            None => s.rgb,
        };
        let rgb = match &self.shade {
            Some(sp) => {
                let g8: [Grad; 8] = std::array::from_fn(|i| self.gradient(hc, i));
                self.shade_gradient(sp, base, trilerp4(&g8, hf)).0
            }
            None => base,
        };
        Some([rgb[0], rgb[1], rgb[2], 1.0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_step_opacity_shows_what_reaches_the_value() {
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let t = iso_tf(300.0, &tf);
        t.validate().unwrap();
        assert_eq!(t.alpha(299.99), 0.0);
        assert_eq!(t.alpha(300.0), 1.0);
        let t0 = iso_tf(0.0, &tf);
        assert!(t0.alpha(-1e-6) == 0.0 && t0.alpha(0.0) == 1.0);
        assert_eq!(t.alpha(3000.0), 1.0);
    }
}
