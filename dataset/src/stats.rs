//! `meta/stats.json`: per split episode and frame counts, per-phase counts and pixel statistics.
//!
//! Accumulated with integer sums, so stats do not depend on the order frames arrive in, and two
//! accumulators merge exactly (parallel validation, merging slices).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Statistics of one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitStats {
    /// Episodes in the split.
    pub episodes: u64,
    /// Frames (rows) in the split.
    pub frames: u64,
    /// Frames per phase, indexed by phase.
    pub frames_per_phase: Vec<u64>,
    /// Mean ground-truth count per phase, indexed by phase.
    pub mean_count_per_phase: Vec<f64>,
    /// Per-channel (R, G, B) pixel mean, pixels scaled to `[0, 1]`.
    pub pixel_mean: [f64; 3],
    /// Per-channel (R, G, B) pixel standard deviation, pixels scaled to `[0, 1]`.
    pub pixel_std: [f64; 3],
}

/// Contents of `meta/stats.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetStats {
    /// Split name -> statistics.
    pub splits: BTreeMap<String, SplitStats>,
}

/// Exact running sums for one split.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SplitAccumulator {
    episodes: std::collections::BTreeSet<u64>,
    frames_per_phase: Vec<u64>,
    count_sum_per_phase: Vec<u64>,
    pixels: u64,
    sum: [u64; 3],
    sum_sq: [u64; 3],
}

impl SplitAccumulator {
    /// Adds one frame: its episode, phase, ground-truth count and `[H, W, 3]` pixels.
    pub fn add_frame(&mut self, episode: u64, phase: u16, count: u32, rgb: &[u8]) {
        self.episodes.insert(episode);
        let p = usize::from(phase);
        if self.frames_per_phase.len() <= p {
            self.frames_per_phase.resize(p + 1, 0);
            self.count_sum_per_phase.resize(p + 1, 0);
        }
        self.frames_per_phase[p] += 1;
        self.count_sum_per_phase[p] += u64::from(count);
        let mut sum = [0u64; 3];
        let mut sum_sq = [0u64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = u64::from(px[c]);
                sum[c] += v;
                sum_sq[c] += v * v;
            }
        }
        for c in 0..3 {
            self.sum[c] += sum[c];
            self.sum_sq[c] += sum_sq[c];
        }
        self.pixels += (rgb.len() / 3) as u64;
    }

    /// Adds everything `other` saw.
    pub fn merge(&mut self, other: &Self) {
        self.episodes.extend(other.episodes.iter().copied());
        let n = self
            .frames_per_phase
            .len()
            .max(other.frames_per_phase.len());
        self.frames_per_phase.resize(n, 0);
        self.count_sum_per_phase.resize(n, 0);
        for (i, v) in other.frames_per_phase.iter().enumerate() {
            self.frames_per_phase[i] += v;
        }
        for (i, v) in other.count_sum_per_phase.iter().enumerate() {
            self.count_sum_per_phase[i] += v;
        }
        self.pixels += other.pixels;
        for c in 0..3 {
            self.sum[c] += other.sum[c];
            self.sum_sq[c] += other.sum_sq[c];
        }
    }

    /// The statistics, with `num_phases` entries in the per-phase lists.
    #[expect(clippy::cast_precision_loss, reason = "counts far below 2^52")]
    pub fn finish(&self, num_phases: u16) -> SplitStats {
        let phases = usize::from(num_phases);
        let mut frames_per_phase = self.frames_per_phase.clone();
        let mut count_sum = self.count_sum_per_phase.clone();
        frames_per_phase.resize(phases, 0);
        count_sum.resize(phases, 0);
        let mean_count_per_phase = frames_per_phase
            .iter()
            .zip(&count_sum)
            .map(|(&n, &s)| if n == 0 { 0.0 } else { s as f64 / n as f64 })
            .collect();
        let mut pixel_mean = [0.0; 3];
        let mut pixel_std = [0.0; 3];
        if self.pixels > 0 {
            let n = self.pixels as f64;
            for c in 0..3 {
                let mean = self.sum[c] as f64 / n;
                let var = (self.sum_sq[c] as f64 / n - mean * mean).max(0.0);
                pixel_mean[c] = round6(mean / 255.0);
                pixel_std[c] = round6(var.sqrt() / 255.0);
            }
        }
        SplitStats {
            episodes: self.episodes.len() as u64,
            frames: frames_per_phase.iter().sum(),
            frames_per_phase,
            mean_count_per_phase,
            pixel_mean,
            pixel_std,
        }
    }
}

/// Rounds to 6 decimals so that the JSON is short and stable.
fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_known_pixels() {
        let mut acc = SplitAccumulator::default();
        // Two 1x2 frames: channel R = 0 and 255 -> mean 0.5, std 0.5.
        acc.add_frame(7, 0, 15, &[0, 10, 20, 255, 10, 20]);
        acc.add_frame(7, 1, 14, &[0, 10, 20, 255, 10, 20]);
        let mut other = SplitAccumulator::default();
        other.add_frame(8, 1, 12, &[0, 10, 20, 255, 10, 20]);
        acc.merge(&other);
        let s = acc.finish(3);
        assert_eq!(s.episodes, 2);
        assert_eq!(s.frames, 3);
        assert_eq!(s.frames_per_phase, [1, 2, 0]);
        assert_eq!(s.mean_count_per_phase, [15.0, 13.0, 0.0]);
        assert_eq!(s.pixel_mean[0], 0.5);
        assert_eq!(s.pixel_std[0], 0.5);
        assert_eq!(s.pixel_mean[1], round6(10.0 / 255.0));
        assert_eq!(s.pixel_std[1], 0.0);
    }
}
