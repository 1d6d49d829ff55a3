//! The reproducibility rule: every random stream of phasebench takes its seed from a master
//! seed and a stream id through [`derive_seed`] (SplitMix64), never from the clock.
//!
//! For a fixed master seed, [`derive_seed`] is a bijection of the stream id, so streams with
//! different ids never share a seed. The stream ids are split into namespaces:
//!
//! | stream ids | used by |
//! |---|---|
//! | `0 .. 2^63` | episode `id` of a generated dataset (datagen, the fixture: [`episode_seed`]); epoch `e` of a training run |
//! | `2^63 .. 2^64 - 1` | trials of the closed-loop benchmarks ([`benchmark_seed`]): worlds, appearances, reference episodes that `phasebench datagen` never generates |
//! | `2^64 - 1` | a training run's fixed validation triplets ([`VALIDATION_STREAM`]) |

/// SplitMix64 of `master` and `stream`: an independent 64-bit seed per stream.
pub fn derive_seed(master: u64, stream: u64) -> u64 {
    let mut z = master ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// First stream id of the benchmark namespace; episode ids stay below it.
pub const BENCHMARK_STREAM_BASE: u64 = 1 << 63;

/// The stream of a training run's fixed validation triplets.
pub const VALIDATION_STREAM: u64 = u64::MAX;

/// The seed of episode `id` of a dataset generated with master seed `master`.
///
/// # Panics
/// If `id` reaches into the benchmark namespace (`id >= 2^63`).
pub fn episode_seed(master: u64, id: u64) -> u64 {
    assert!(
        id < BENCHMARK_STREAM_BASE,
        "episode id {id} is in the benchmark seed namespace"
    );
    derive_seed(master, id)
}

/// The seed of trial `trial` of a benchmark suite with master seed `master`: disjoint from
/// every episode seed under the same master.
///
/// # Panics
/// If `trial` is `2^63 - 1` or more.
pub fn benchmark_seed(master: u64, trial: u64) -> u64 {
    assert!(
        trial < BENCHMARK_STREAM_BASE - 1,
        "benchmark trial {trial} out of range"
    );
    derive_seed(master, BENCHMARK_STREAM_BASE | trial)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values_do_not_change() {
        // Every committed fixture and every dataset's seeds depend on these.
        assert_eq!(derive_seed(0, 0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(episode_seed(7, 3), derive_seed(7, 3));
    }

    #[test]
    fn namespaces_do_not_overlap() {
        let episodes: std::collections::BTreeSet<u64> =
            (0..1000).map(|id| episode_seed(42, id)).collect();
        assert_eq!(episodes.len(), 1000);
        for trial in 0..1000 {
            assert!(!episodes.contains(&benchmark_seed(42, trial)));
        }
        assert_ne!(benchmark_seed(42, 0), derive_seed(42, VALIDATION_STREAM));
    }

    #[test]
    #[should_panic(expected = "benchmark seed namespace")]
    fn episode_ids_stay_out_of_the_benchmark_namespace() {
        episode_seed(0, BENCHMARK_STREAM_BASE);
    }
}
