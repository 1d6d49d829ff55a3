//! Stratified bootstrap intervals, as rliable computes them: each resample draws, within every
//! stratum (a suite's goal; the true phase of an offline 1-NN), as many values as it holds, with
//! replacement, from a ChaCha8 stream; the interval is the percentile interval of the
//! statistic over the resamples.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Estimate, Options};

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

/// One row's values on the units a bootstrap resamples, by `(stratum, unit)`: a query
/// episode's 1-NN accuracy (one stratum), a trial's success or |error| (stratum: its goal).
pub type Units = BTreeMap<(u64, u64), f64>;

/// `units`' values by stratum (the first part of a unit's key), strata in order, each in unit
/// order: what [`stratified_bootstrap`], [`pooled_mean`] and [`worst_stratum`] take.
pub fn strata_of(units: &Units) -> Vec<Vec<f64>> {
    let mut strata: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for (&(stratum, _), &v) in units {
        strata.entry(stratum).or_default().push(v);
    }
    strata.into_values().collect()
}

/// The paired difference `a - b` of two rows that hold the same units (`None` otherwise, or
/// when either has none or a value is not finite): the mean of the per-unit differences, every
/// unit weighing the same (so the difference of the two pooled means), with the percentile
/// interval of a bootstrap that resamples the units within their strata and keeps each unit's
/// two values together. Far narrower than the two rows' own intervals when the rows succeed
/// and fail on the same units.
pub fn paired_difference(a: &Units, b: &Units, options: Options, seed: u64) -> Option<Estimate> {
    if a.is_empty() || a.len() != b.len() || a.values().chain(b.values()).any(|v| !v.is_finite()) {
        return None;
    }
    let mut differences = Units::new();
    for (key, x) in a {
        differences.insert(*key, x - b.get(key)?);
    }
    let strata = strata_of(&differences);
    let (lo, hi) = stratified_bootstrap(&strata, &pooled_mean, options, seed);
    Some(Estimate {
        value: pooled_mean(&strata),
        ci_low: Some(lo),
        ci_high: Some(hi),
        at: None,
    })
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

    #[test]
    fn a_paired_difference_keeps_each_units_values_together() {
        let options = Options {
            resamples: 500,
            ..Options::default()
        };
        // Two rows 0.1 apart on every unit, whose units spread from 0 to 0.9: each row's own
        // interval is wide, the difference's is the point.
        let a: Units = (0..10u32)
            .map(|i| ((u64::from(i / 5), u64::from(i)), 0.1 * f64::from(i) + 0.1))
            .collect();
        let b: Units = (0..10u32)
            .map(|i| ((u64::from(i / 5), u64::from(i)), 0.1 * f64::from(i)))
            .collect();
        let d = paired_difference(&a, &b, options, 7).expect("same units");
        assert!((d.value - 0.1).abs() < 1e-12);
        assert!(
            (d.ci_low.unwrap() - 0.1).abs() < 1e-12 && (d.ci_high.unwrap() - 0.1).abs() < 1e-12
        );
        let (lo, hi) =
            stratified_bootstrap(&[a.values().copied().collect()], &pooled_mean, options, 7);
        assert!(hi - lo > 0.2, "a row's own interval: [{lo}, {hi}]");
        // A difference that changes sign from unit to unit gets an interval around zero.
        let c: Units = a
            .iter()
            .map(|(&k, &v)| (k, if k.1 % 2 == 0 { v - 0.2 } else { v }))
            .collect();
        let e = paired_difference(&c, &b, options, 7).expect("same units");
        assert!((e.value - 0.0).abs() < 1e-12);
        assert!(e.ci_low.unwrap() < 0.0 && e.ci_high.unwrap() > 0.0);
        // Rows on other units, or with an undefined value, are not paired.
        let mut other = b.clone();
        other.remove(&(1, 9));
        other.insert((1, 11), 0.5);
        assert_eq!(paired_difference(&a, &other, options, 7), None);
        assert_eq!(paired_difference(&a, &Units::new(), options, 7), None);
        let mut nan = b.clone();
        nan.insert((0, 0), f64::NAN);
        assert_eq!(paired_difference(&a, &nan, options, 7), None);
    }
}
