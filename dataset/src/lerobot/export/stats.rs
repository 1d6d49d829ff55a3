//! `meta/stats.json`: exact per-feature moments, images per channel scaled to `[0, 1]`, as
//! LeRobot stores them.

use serde::Serialize;

/// Exact per-feature sums for `stats.json`.
#[derive(Default)]
pub(super) struct Moments {
    count: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
}

impl Moments {
    pub(super) fn add(&mut self, values: &[f64]) {
        if self.sum.is_empty() {
            self.min = vec![f64::INFINITY; values.len()];
            self.max = vec![f64::NEG_INFINITY; values.len()];
            self.sum = vec![0.0; values.len()];
            self.sum_sq = vec![0.0; values.len()];
        }
        self.count += 1;
        for (i, &v) in values.iter().enumerate() {
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
        }
    }

    /// Adds a channel-summed image: `sums`/`sums_sq` per channel over `pixels` pixels, its
    /// channel minima and maxima, all scaled to `[0, 1]`.
    pub(super) fn add_image(&mut self, rgb: &[u8]) {
        let mut lo = [255u8; 3];
        let mut hi = [0u8; 3];
        let mut sum = [0u64; 3];
        let mut sum_sq = [0u64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                lo[c] = lo[c].min(px[c]);
                hi[c] = hi[c].max(px[c]);
                sum[c] += u64::from(px[c]);
                sum_sq[c] += u64::from(px[c]) * u64::from(px[c]);
            }
        }
        if self.sum.is_empty() {
            self.min = vec![1.0; 3];
            self.max = vec![0.0; 3];
            self.sum = vec![0.0; 3];
            self.sum_sq = vec![0.0; 3];
        }
        #[expect(clippy::cast_precision_loss, reason = "pixel sums far below 2^52")]
        for c in 0..3 {
            self.min[c] = self.min[c].min(f64::from(lo[c]) / 255.0);
            self.max[c] = self.max[c].max(f64::from(hi[c]) / 255.0);
            self.sum[c] += sum[c] as f64 / 255.0;
            self.sum_sq[c] += sum_sq[c] as f64 / (255.0 * 255.0);
        }
        self.count += (rgb.len() / 3) as u64;
    }

    /// `{min, max, mean, std, count}`; an image's per-channel values nested `[3][1][1]` as
    /// LeRobot stores them, its count the number of images.
    #[expect(clippy::cast_precision_loss, reason = "counts far below 2^52")]
    pub(super) fn to_stats(&self, image: bool, images: u64) -> FeatureStats {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| {
            if image {
                Channels::Image(v.iter().map(|&x| [[x]]).collect())
            } else {
                Channels::Scalar(v.to_vec())
            }
        };
        FeatureStats {
            min: shape(&self.min),
            max: shape(&self.max),
            mean: shape(&mean),
            std: shape(&std),
            count: [if image { images } else { self.count }],
        }
    }
}

/// One feature's entry in `meta/stats.json`.
#[derive(Debug, Serialize)]
pub(super) struct FeatureStats {
    min: Channels,
    max: Channels,
    mean: Channels,
    std: Channels,
    count: [u64; 1],
}

/// Per-channel values: a camera's nested `[3][1][1]` (LeRobot broadcasts them over the
/// image), a scalar feature's flat.
#[derive(Debug, Serialize)]
#[serde(untagged)]
enum Channels {
    Image(Vec<[[f64; 1]; 1]>),
    Scalar(Vec<f64>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_moments_by_hand() {
        let mut m = Moments::default();
        for v in [1.0, 2.0, 3.0, 6.0] {
            m.add(&[v]);
        }
        let s = serde_json::to_value(m.to_stats(false, 0)).unwrap();
        assert_eq!(s["min"], serde_json::json!([1.0]));
        assert_eq!(s["max"], serde_json::json!([6.0]));
        assert_eq!(s["mean"], serde_json::json!([3.0]));
        // Population variance: (4 + 1 + 0 + 9) / 4 = 3.5.
        let std = s["std"][0].as_f64().unwrap();
        assert!((std - 3.5f64.sqrt()).abs() < 1e-12, "{std}");
        assert_eq!(s["count"], serde_json::json!([4]));
    }

    #[test]
    fn image_moments_are_per_channel_in_unit_range_nested_as_lerobot_nests_them() {
        let mut m = Moments::default();
        // Two pixels: (0, 255, 51) and (255, 255, 153).
        m.add_image(&[0, 255, 51, 255, 255, 153]);
        let s = serde_json::to_value(m.to_stats(true, 1)).unwrap();
        assert_eq!(s["min"], serde_json::json!([[[0.0]], [[1.0]], [[0.2]]]));
        assert_eq!(s["max"], serde_json::json!([[[1.0]], [[1.0]], [[0.6]]]));
        let mean = &s["mean"];
        assert!((mean[0][0][0].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert!((mean[2][0][0].as_f64().unwrap() - 0.4).abs() < 1e-12);
        assert!((s["std"][0][0][0].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(s["std"][1][0][0].as_f64().unwrap(), 0.0);
        // An image's count is the number of images, not of pixels.
        assert_eq!(s["count"], serde_json::json!([1]));
    }
}
