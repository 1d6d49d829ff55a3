//! The embedders built into phasebench: the ground-truth [`Oracle`], the [`Pixels`] baseline
//! and a [`Tcn`] (trained, or `random-init`).

use super::api::{EmbedError, Embedder, Observation};

/// The ground-truth count as a 1-D embedding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Oracle;

impl Embedder for Oracle {
    fn dim(&self) -> usize {
        1
    }

    fn embed(&self, _: &[&[u8]], _: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        Err(EmbedError::NeedsGroundTruth)
    }

    #[expect(
        clippy::cast_precision_loss,
        reason = "counts of at most a few hundred"
    )]
    fn embed_observations(
        &self,
        observations: &[Observation<'_>],
        _: [u32; 2],
    ) -> Result<Vec<f32>, EmbedError> {
        Ok(observations.iter().map(|o| o.count as f32).collect())
    }
}

/// The image box-filtered to `side`x`side` (each output pixel the mean of the input pixels
/// whose centres fall in its cell), flattened `[side, side, 3]` and L2-normalized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pixels {
    /// Output side.
    pub side: u32,
}

impl Embedder for Pixels {
    fn dim(&self) -> usize {
        (self.side * self.side * 3) as usize
    }

    fn embed(&self, images: &[&[u8]], [h, w]: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        let s = self.side as usize;
        let (h, w) = (h as usize, w as usize);
        let mut out = Vec::with_capacity(images.len() * self.dim());
        for img in images {
            let mut sums = vec![0f64; s * s * 3];
            let mut counts = vec![0u32; s * s];
            for y in 0..h {
                let cy = (y * s) / h;
                for x in 0..w {
                    let cell = cy * s + (x * s) / w;
                    counts[cell] += 1;
                    for c in 0..3 {
                        sums[cell * 3 + c] += f64::from(img[(y * w + x) * 3 + c]) / 255.0;
                    }
                }
            }
            let v: Vec<f64> = sums
                .iter()
                .enumerate()
                .map(|(i, &sum)| sum / f64::from(counts[i / 3].max(1)))
                .collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
            #[expect(clippy::cast_possible_truncation, reason = "unit-vector components")]
            out.extend(v.iter().map(|x| (x / norm) as f32));
        }
        Ok(out)
    }
}

/// A TCN (trained, or `random-init`) through `phasebench-train`'s inference.
pub struct Tcn(pub(crate) phasebench_train::inference::Embedder);

impl Embedder for Tcn {
    fn dim(&self) -> usize {
        self.0.dim()
    }

    fn embed(&self, images: &[&[u8]], size: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        Ok(self.0.embed_images(images, size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embedder::EmbedderSpec;

    #[test]
    fn pixels_box_filter_by_hand() {
        // A 2x4 image to 2x2: each cell averages a 1x2 block.
        #[rustfmt::skip]
        let img: Vec<u8> = vec![
            255, 0, 0,   255, 0, 0,   0, 0, 0,   0, 0, 255,
            0, 255, 0,   0, 255, 0,   0, 0, 0,   0, 0, 0,
        ];
        let e = Pixels { side: 2 }.embed(&[&img], [2, 4]).unwrap();
        assert_eq!(e.len(), 12);
        // Cells: (1, 0, 0), (0, 0, 0.5), (0, 1, 0), (0, 0, 0); norm sqrt(2.25) = 1.5.
        let expected =
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0].map(|v| v / 1.5);
        for (a, b) in e.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{e:?}");
        }
        // A black image stays a zero vector (no NaN).
        assert!(
            Pixels { side: 2 }
                .embed(&[&[0u8; 24]], [2, 4])
                .unwrap()
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn the_oracle_reads_counts_and_refuses_bare_images() {
        let img = [0u8; 12];
        let obs = [
            Observation {
                image: &img,
                count: 7,
            },
            Observation {
                image: &img,
                count: 0,
            },
        ];
        assert_eq!(Oracle.embed_observations(&obs, [2, 2]).unwrap(), [7.0, 0.0]);
        assert!(matches!(
            Oracle.embed(&[&img], [2, 2]),
            Err(EmbedError::NeedsGroundTruth)
        ));
        assert!(EmbedderSpec::Oracle.uses_ground_truth());
        assert!(!EmbedderSpec::Pixels { side: 16 }.uses_ground_truth());
    }
}
