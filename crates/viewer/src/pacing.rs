//! The image size of frames while the user interacts: the largest that renders within the time aimed at,
//! predicted from how long recent interactive frames of each size took.
//!
//! Render time grows with the pixel count, but less than in proportion (pre-rendering, per-brick work and
//! the rays' setup do not shrink with the image), so a model `t ∝ pixels` fitted to one size never tries a
//! larger one that would fit. Here the exponent is fitted to the two nearest sizes measured.
//!
//! # Invariants
//! - [`Pacing::choose`] depends only on the recorded times: the same history gives the same size.
//! - Every prediction uses an exponent in `MIN_EXPONENT ..= 1` of the pixel ratio: at most proportional
//!   to the pixels, at least their square root (edge-linear).

/// Sizes remembered.
const SLOTS: usize = 8;
/// A recorded time counts for this many interactive frames after it was measured (about half a second of
/// dragging): then a size measured slow, perhaps while caches were cold, is tried again.
const FRESH_FRAMES: u64 = 12;
/// Smallest exponent of the pixel ratio a prediction uses (time proportional to the image edge).
const MIN_EXPONENT: f64 = 0.5;

#[derive(Clone, Copy, Debug)]
struct Entry {
    pixels: f64,
    /// Seconds (a moving average over the frames of this size).
    seconds: f64,
    /// The frame count when last measured.
    at: u64,
}

/// Recent interactive render times by image size.
#[derive(Debug, Default)]
pub(crate) struct Pacing {
    entries: Vec<Entry>,
    frames: u64,
}

impl Pacing {
    /// Forgets every time (the scan, the step or the instruction set changed).
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Records that an interactive frame of `pixels` took `seconds` to render.
    pub fn record(&mut self, pixels: f64, seconds: f64) {
        self.frames += 1;
        let at = self.frames;
        if let Some(e) = self.entries.iter_mut().find(|e| e.pixels == pixels) {
            // Half the last frame: the view changes as the user drags, and with it the cost.
            e.seconds = 0.5 * (e.seconds + seconds);
            e.at = at;
            return;
        }
        if self.entries.len() == SLOTS {
            let oldest = (0..SLOTS).min_by_key(|&i| self.entries[i].at).unwrap_or(0);
            self.entries.swap_remove(oldest);
        }
        self.entries.push(Entry {
            pixels,
            seconds,
            at,
        });
    }

    /// The predicted render time of a frame of `pixels`, or `None` with nothing measured recently.
    pub fn predict(&self, pixels: f64) -> Option<f64> {
        let fresh = |e: &&Entry| self.frames - e.at < FRESH_FRAMES;
        let below = self
            .entries
            .iter()
            .filter(fresh)
            .filter(|e| e.pixels <= pixels)
            .max_by(|a, b| a.pixels.total_cmp(&b.pixels));
        let above = self
            .entries
            .iter()
            .filter(fresh)
            .filter(|e| e.pixels > pixels)
            .min_by(|a, b| a.pixels.total_cmp(&b.pixels));
        let exponent = |a: &Entry, b: &Entry| {
            ((b.seconds / a.seconds).ln() / (b.pixels / a.pixels).ln()).clamp(MIN_EXPONENT, 1.0)
        };
        match (below, above) {
            (Some(a), _) if a.pixels == pixels => Some(a.seconds),
            // Between two sizes: the power law through both.
            (Some(a), Some(b)) => Some(a.seconds * (pixels / a.pixels).powf(exponent(a, b))),
            (Some(a), None) => {
                // Above every size measured: the exponent of the two largest, else proportional.
                let next = self
                    .entries
                    .iter()
                    .filter(fresh)
                    .filter(|e| e.pixels < a.pixels)
                    .max_by(|x, y| x.pixels.total_cmp(&y.pixels));
                let k = next.map_or(1.0, |n| exponent(n, a));
                Some(a.seconds * (pixels / a.pixels).powf(k))
            }
            (None, Some(b)) => Some(b.seconds * (pixels / b.pixels)),
            (None, None) => None,
        }
    }

    /// The largest of `sizes` (pixel counts, ascending) predicted to render within `target` seconds: its index;
    /// `None` when nothing was measured recently.
    ///
    /// It goes at most one size above the largest measured: extrapolated far, the fitted exponent says little.
    pub fn choose(&self, sizes: &[f64], target: f64) -> Option<usize> {
        self.predict(sizes[0])?;
        let largest = self
            .entries
            .iter()
            .filter(|e| self.frames - e.at < FRESH_FRAMES)
            .map(|e| e.pixels)
            .fold(0.0, f64::max);
        let reach = sizes.iter().take_while(|&&p| p <= largest).count();
        Some(
            (0..sizes.len().min(reach + 1))
                .rev()
                .find(|&i| self.predict(sizes[i]).is_some_and(|t| t <= target))
                .unwrap_or(0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EDGE: f64 = 512.0;

    /// Sixteenths of a 512² view from a quarter: 128², 160², 192², 224², 256², …
    fn sizes() -> Vec<f64> {
        (4..=16).map(|e| (EDGE * e as f64 / 16.0).powi(2)).collect()
    }

    #[test]
    fn nothing_measured_chooses_nothing() {
        assert_eq!(Pacing::default().choose(&sizes(), 0.04), None);
    }

    #[test]
    fn one_size_predicts_proportionally_to_pixels() {
        let mut p = Pacing::default();
        p.record(192.0 * 192.0, 0.028);
        let t = p.predict(256.0 * 256.0).unwrap();
        assert!((t - 0.028 * (256.0f64 / 192.0).powi(2)).abs() < 1e-12);
        // 38.1 ms predicted for 224², 49.8 ms for 256²: 224² is tried.
        assert_eq!(p.choose(&sizes(), 0.040), Some(3));
    }

    #[test]
    fn issue11_climbs_when_time_grows_slower_than_pixels() {
        // Measured on the chest CT: 192² in 28 ms, 224² in 31 ms; 256² is predicted within 40 ms and tried.
        let mut p = Pacing::default();
        p.record(192.0 * 192.0, 0.028);
        p.record(224.0 * 224.0, 0.031);
        let t = p.predict(256.0 * 256.0).unwrap();
        assert!(t < 0.040 && t > 0.031, "{t}");
        assert_eq!(p.choose(&sizes(), 0.040), Some(4));
        // Once 256² is measured slower than the target, the choice steps back to 224².
        p.record(256.0 * 256.0, 0.050);
        p.record(256.0 * 256.0, 0.050);
        assert_eq!(p.choose(&sizes(), 0.040), Some(3));
    }

    #[test]
    fn exponents_stay_between_edge_and_pixel_proportional() {
        let mut p = Pacing::default();
        // A noisy pair suggesting time falls as the image grows: clamped to edge-proportional.
        p.record(100.0, 0.02);
        p.record(400.0, 0.01);
        assert!((p.predict(1600.0).unwrap() - 0.02).abs() < 1e-12);
        // Between two sizes, within both.
        let mut q = Pacing::default();
        q.record(100.0, 0.01);
        q.record(400.0, 0.03);
        let t = q.predict(200.0).unwrap();
        assert!(t > 0.01 && t < 0.03);
    }

    #[test]
    fn old_times_are_forgotten() {
        let mut p = Pacing::default();
        p.record(100.0, 1.0);
        for _ in 0..FRESH_FRAMES {
            p.record(400.0, 0.01);
        }
        // Only the fresh size counts: 100 px predicted from 400 px (proportionally, from above).
        assert!((p.predict(100.0).unwrap() - 0.0025).abs() < 1e-12);
        p.clear();
        assert_eq!(p.predict(100.0), None);
    }
}
