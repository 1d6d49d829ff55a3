//! Time-indexed sequences: episodes with no phase labels (a LeRobot dataset), each frame
//! keyed by its frame index, of any length.
//!
//! The paper's rule carried over to them ([`TimeSampling`]): an episode of `T` frames is
//! `phases` equal stretches of normalized time (phase `b` holds frames `t` with
//! `floor(t * phases / T) = b`), and one phase's length, `g = ceil(T / phases)` frames, is the
//! time a negative lies from its anchor at least. So with the `random` sampler a negative is
//! any frame of the anchor's sequence with `|t' - t| >= g`, as a native dataset's negative is
//! any other phase; `adjacent` keeps it within the next phase's length (`g <= |t' - t| < 2g`),
//! and a window of `k` phases (curriculum, mixed) within `g <= |t' - t| < (k + 1) g`.
//! Positives: the same frame index in another camera of the episode (the multi-view TCN:
//! LeRobot cameras record one timestamp per row); with one camera, a frame within
//! `positive_window` phases' length of the anchor (at least one frame, never the anchor).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How anchors, positives and negatives are drawn from time-indexed sequences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSampling {
    /// Phases (stretches of normalized time) per episode; a negative lies at least one phase's
    /// length from its anchor. Episodes need at least this many frames.
    pub phases: u16,
    /// Single-camera positives: within this many phases' length of the anchor.
    pub positive_window: f64,
}

impl Default for TimeSampling {
    /// 16 phases (the native datasets' count), positives within a quarter phase.
    fn default() -> Self {
        Self {
            phases: 16,
            positive_window: 0.25,
        }
    }
}

impl TimeSampling {
    /// Refuses values no draw can use.
    pub fn check(&self) -> Result<(), String> {
        if self.phases < 2 {
            return Err(format!(
                "time phases = {}: at least 2 (a negative must lie a phase away)",
                self.phases
            ));
        }
        if !(self.positive_window.is_finite() && self.positive_window > 0.0) {
            return Err(format!(
                "positive_window = {}: must be positive",
                self.positive_window
            ));
        }
        Ok(())
    }

    /// One phase's length in frames for an episode of `len` frames: `ceil(len / phases)`.
    pub fn phase_len(&self, len: usize) -> usize {
        len.div_ceil(usize::from(self.phases)).max(1)
    }

    /// The phase of frame `t` of `len`.
    #[expect(clippy::cast_possible_truncation, reason = "below phases, a u16")]
    pub fn phase_of(&self, t: usize, len: usize) -> u16 {
        ((t * usize::from(self.phases)) / len.max(1)).min(usize::from(self.phases) - 1) as u16
    }

    /// The middle frame of phase `b` of an episode of `len` frames.
    pub fn phase_center(&self, b: u16, len: usize) -> usize {
        let r = self.phase_frames(b, len);
        ((r.start + r.end) / 2).min(len.saturating_sub(1))
    }

    /// The frames of phase `b` of an episode of `len` frames, `ceil(b len / phases) ..
    /// ceil((b + 1) len / phases)` (never empty when `len >= phases`).
    pub fn phase_frames(&self, b: u16, len: usize) -> std::ops::Range<usize> {
        let p = usize::from(self.phases);
        let b = usize::from(b);
        (b * len).div_ceil(p)..((b + 1) * len).div_ceil(p)
    }

    /// A negative for anchor frame `t` of `len`, `window` phases wide (1: `adjacent`;
    /// `phases - 1`: any frame a phase away or more): uniform over the frames `t'` with
    /// `g <= |t' - t| < (window + 1) g`; `None` if there is none.
    pub fn negative(
        &self,
        rng: &mut ChaCha8Rng,
        t: usize,
        len: usize,
        window: u16,
    ) -> Option<usize> {
        let g = self.phase_len(len);
        let far = (usize::from(window.max(1)) + 1) * g - 1;
        // Left: t - far ..= t - g; right: t + g ..= t + far, both clipped to 0..len.
        let left = if t >= g {
            let lo = t.saturating_sub(far);
            (lo, t - g + 1)
        } else {
            (0, 0)
        };
        let right = {
            let lo = t + g;
            let hi = (t + far + 1).min(len);
            (lo, hi.max(lo))
        };
        let (nl, nr) = (left.1 - left.0, right.1 - right.0);
        if nl + nr == 0 {
            return None;
        }
        let i = rng.random_range(0..nl + nr);
        Some(if i < nl { left.0 + i } else { right.0 + i - nl })
    }

    /// A single-camera positive for anchor frame `t` of `len`: within
    /// `max(1, round(positive_window * g))` frames, never `t` itself.
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss,
        reason = "a window of frames, far below 2^52"
    )]
    pub fn window_positive(&self, rng: &mut ChaCha8Rng, t: usize, len: usize) -> Option<usize> {
        let w = ((self.positive_window * self.phase_len(len) as f64).round() as usize).max(1);
        let (lo, hi) = (t.saturating_sub(w), (t + w + 1).min(len));
        let n = hi - lo - 1; // without t
        if n == 0 {
            return None;
        }
        let q = lo + rng.random_range(0..n);
        Some(if q >= t { q + 1 } else { q })
    }

    /// Frame `t` of `len` at the same normalized time in an episode of `other` frames.
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss,
        reason = "frame indices far below 2^52"
    )]
    pub fn same_time(t: usize, len: usize, other: usize) -> usize {
        if len <= 1 || other <= 1 {
            return 0;
        }
        ((t as f64 / (len - 1) as f64) * (other - 1) as f64).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn negatives_lie_a_phase_away_within_their_window_and_reach_its_edges() {
        let s = TimeSampling::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let len = 100; // g = 7 frames
        assert_eq!(s.phase_len(len), 7);
        for window in [1u16, 3, 15] {
            let far = (usize::from(window) + 1) * 7 - 1;
            for t in [0usize, 5, 50, 99] {
                let mut seen = std::collections::BTreeSet::new();
                for _ in 0..2000 {
                    let q = s.negative(&mut rng, t, len, window).unwrap();
                    let d = q.abs_diff(t);
                    assert!((7..=far).contains(&d) && q < len, "{t} {q} {window}");
                    seen.insert(q);
                }
                // Every frame of the window is drawn.
                let expected = (0..len)
                    .filter(|&q| (7..=far).contains(&q.abs_diff(t)))
                    .count();
                assert_eq!(seen.len(), expected, "t {t} window {window}");
            }
        }
        // Too short for any negative: none.
        assert_eq!(
            TimeSampling { phases: 2, ..s }.negative(&mut rng, 1, 3, 1),
            None
        );
    }

    #[test]
    fn positives_stay_in_their_window_and_phases_tile_the_episode() {
        let s = TimeSampling::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..500 {
            let q = s.window_positive(&mut rng, 10, 200).unwrap(); // g 13, w 3
            assert!(q != 10 && q.abs_diff(10) <= 3, "{q}");
        }
        assert!(s.window_positive(&mut rng, 0, 1).is_none());
        for len in [16usize, 17, 100, 333] {
            let mut covered = 0;
            for b in 0..s.phases {
                let r = s.phase_frames(b, len);
                assert_eq!(r.start, covered, "len {len} phase {b}");
                covered = r.end;
                assert!(r.contains(&s.phase_center(b, len)));
                assert!(r.clone().all(|t| s.phase_of(t, len) == b));
            }
            assert_eq!(covered, len);
        }
        assert_eq!(TimeSampling::same_time(0, 10, 50), 0);
        assert_eq!(TimeSampling::same_time(9, 10, 50), 49);
        assert_eq!(TimeSampling::same_time(5, 11, 21), 10);
    }
}
