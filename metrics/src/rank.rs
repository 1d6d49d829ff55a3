//! Rank statistics with ties, as the offline metrics use them: the mean, average ranks,
//! Spearman's ρ and Kendall's τ-b.

/// The mean of `v`, NaN when it is empty.
#[expect(clippy::cast_precision_loss, reason = "short lists")]
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Ranks `1..=n` of `x`, ties given the mean of the ranks they span.
#[expect(clippy::cast_precision_loss, reason = "ranks of short lists")]
pub fn average_ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut ranks = vec![0.0; x.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && x[order[end]] == x[order[start]] {
            end += 1;
        }
        // Positions start..end (0-based) share the mean of ranks start+1..=end.
        let rank = (start + end + 1) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

/// Pearson's correlation, `None` when either side is constant (or the lengths differ or are
/// below 2).
fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    let (mx, my) = (mean(x), mean(y));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// Spearman's ρ with ties (Pearson's correlation of the average ranks), `None` when a side is
/// constant.
pub fn spearman_rho(x: &[f64], y: &[f64]) -> Option<f64> {
    pearson(&average_ranks(x), &average_ranks(y))
}

/// Kendall's τ-b, which corrects for ties on either side: `(C − D) / sqrt((n0 − n1)(n0 − n2))`
/// with `n0 = n(n−1)/2` and `n1`, `n2` the pairs tied in `x`, in `y`. `None` when a side is
/// constant. O(n²): sequences here have tens of frames.
#[expect(clippy::cast_precision_loss, reason = "pair counts of short lists")]
pub fn kendall_tau_b(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    let (mut concordant, mut discordant, mut tied_x, mut tied_y) = (0i64, 0i64, 0i64, 0i64);
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
            match (dx == 0.0, dy == 0.0) {
                (true, true) => {
                    tied_x += 1;
                    tied_y += 1;
                }
                (true, false) => tied_x += 1,
                (false, true) => tied_y += 1,
                (false, false) if (dx > 0.0) == (dy > 0.0) => concordant += 1,
                (false, false) => discordant += 1,
            }
        }
    }
    let n0 = (x.len() * (x.len() - 1) / 2) as f64;
    let denominator = ((n0 - tied_x as f64) * (n0 - tied_y as f64)).sqrt();
    (denominator > 0.0).then(|| (concordant - discordant) as f64 / denominator)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_average_over_ties() {
        assert_eq!(
            average_ranks(&[10.0, 20.0, 10.0, 5.0]),
            [2.5, 4.0, 2.5, 1.0]
        );
        assert_eq!(average_ranks(&[1.0, 1.0, 1.0]), [2.0, 2.0, 2.0]);
    }

    #[test]
    fn correlations_by_hand() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(kendall_tau_b(&x, &[1.0, 2.0, 3.0, 4.0]), Some(1.0));
        assert_eq!(kendall_tau_b(&x, &[4.0, 3.0, 2.0, 1.0]), Some(-1.0));
        // Pairs of [1,2,3,4] vs [1,3,2,4]: 5 concordant, 1 discordant -> 4/6.
        let t = kendall_tau_b(&x, &[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!((t - 4.0 / 6.0).abs() < 1e-12, "{t}");
        // y = [1, 1, 2]: pairs (C, C, tie in y) -> 2 / sqrt(3 * 2).
        let t = kendall_tau_b(&[1.0, 2.0, 3.0], &[1.0, 1.0, 2.0]).unwrap();
        assert!((t - 2.0 / 6f64.sqrt()).abs() < 1e-12, "{t}");
        // Spearman of [1,2,3,4] vs [1,3,2,4]: 1 - 6 * 2 / (4 * 15) = 0.8.
        let r = spearman_rho(&x, &[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!((r - 0.8).abs() < 1e-12, "{r}");
        assert_eq!(kendall_tau_b(&x, &[2.0; 4]), None);
        assert_eq!(spearman_rho(&[2.0; 4], &x), None);
    }

    /// Kendall's τ-b and Spearman's ρ agree with SciPy's on random inputs, ties included
    /// (issue #11; the fixture's generator is `metrics/scripts/rank_correlation_fixture.py`).
    #[test]
    fn rank_correlations_match_scipy() {
        let text = include_str!("../tests/fixtures/rank_correlations.json");
        let fixture: serde_json::Value = serde_json::from_str(text).unwrap();
        let cases = fixture["cases"].as_array().unwrap();
        assert_eq!(cases.len(), 60);
        let floats = |v: &serde_json::Value| -> Vec<f64> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        for (i, case) in cases.iter().enumerate() {
            let (x, y) = (floats(&case["x"]), floats(&case["y"]));
            for (name, ours) in [
                ("kendall_tau_b", kendall_tau_b(&x, &y)),
                ("spearman_rho", spearman_rho(&x, &y)),
            ] {
                let theirs = case[name].as_f64();
                match (ours, theirs) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).abs() < 1e-9, "case {i} {name}: {a} vs {b}")
                    }
                    (a, b) => assert_eq!(a, b, "case {i} {name}"),
                }
            }
        }
    }
}
