//! Stratified bootstrap intervals, as rliable computes them: each resample draws, within every
//! stratum (a suite's goal; the true phase of an offline 1-NN), as many values as it holds, with
//! replacement, from a ChaCha8 stream; the interval is the percentile interval of the
//! statistic over the resamples.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Options;

/// A statistic of one stratified sample: `strata[h]` holds the values of stratum `h`.
pub type Statistic<'a> = dyn Fn(&[Vec<f64>]) -> f64 + 'a;

/// The mean of all values, every trial weighing the same.
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
pub fn pooled_mean(strata: &[Vec<f64>]) -> f64 {
    let n: usize = strata.iter().map(Vec::len).sum();
    strata.iter().flatten().sum::<f64>() / n.max(1) as f64
}

/// The largest stratum mean, and its stratum.
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
pub fn worst_stratum(strata: &[Vec<f64>]) -> (usize, f64) {
    strata
        .iter()
        .enumerate()
        .map(|(h, v)| (h, v.iter().sum::<f64>() / v.len().max(1) as f64))
        .fold(
            (0, f64::NEG_INFINITY),
            |best, x| if x.1 > best.1 { x } else { best },
        )
}

/// Percentile interval `(low, high)` of `statistic` at `options.confidence` under the
/// stratified bootstrap: `options.resamples` draws, each resampling every stratum to its own
/// size with replacement, from ChaCha8 seeded by `seed`.
pub fn stratified_bootstrap(
    strata: &[Vec<f64>],
    statistic: &Statistic<'_>,
    options: Options,
    seed: u64,
) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sample: Vec<Vec<f64>> = strata.iter().map(|v| vec![0.0; v.len()]).collect();
    let mut stats: Vec<f64> = (0..options.resamples)
        .map(|_| {
            for (src, dst) in strata.iter().zip(&mut sample) {
                for d in dst.iter_mut() {
                    *d = src[rng.random_range(0..src.len())];
                }
            }
            statistic(&sample)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let alpha = (1.0 - options.confidence) / 2.0;
    (quantile(&stats, alpha), quantile(&stats, 1.0 - alpha))
}

/// Linear-interpolated quantile of sorted values (numpy's default).
#[expect(clippy::cast_precision_loss, reason = "resample counts far below 2^52")]
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor(), pos.ceil());
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "0 <= pos < len"
    )]
    let (a, b) = (sorted[lo as usize], sorted[hi as usize]);
    a + (b - a) * (pos - lo)
}

/// The bootstrap seed of one interval, derived from the leaderboard's seed and what the
/// interval is of (table, row, metric), so that adding a row changes no other row's interval.
pub fn interval_seed(seed: u64, parts: &[&str]) -> u64 {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(seed.to_le_bytes());
    for p in parts {
        h.update(p.as_bytes());
        h.update([0]);
    }
    u64::from_le_bytes(h.finalize()[..8].try_into().expect("8 bytes"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
        assert_eq!(quantile(&v, 1.0), 4.0);
    }

    #[test]
    fn the_worst_stratum_is_the_largest_mean_and_the_first_on_a_tie() {
        let strata = vec![vec![1.0, 3.0], vec![4.0], vec![0.0, 8.0], vec![]];
        assert_eq!(worst_stratum(&strata), (1, 4.0));
        assert!((pooled_mean(&strata) - 16.0 / 5.0).abs() < 1e-12);
    }
}
