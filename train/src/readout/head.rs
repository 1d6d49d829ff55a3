//! Read-out heads: what turns a trunk's final feature maps `[batch, channels, h, w]` into a
//! `[batch, embedding]` unit vector, trained apart from the trunk.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::model::{l2_normalize, spatial_softmax};

/// The read-outs the study compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum HeadKind {
    /// The paper's: spatial softmax (each channel's expected (x, y)), then one fully connected
    /// layer. `2 * channels` wide before it. Says *where* each feature is.
    SpatialSoftmax,
    /// The spatial softmax beside each channel's summed activation over the map (its mass),
    /// then one fully connected layer: `3 * channels` wide. Says where and *how much*.
    SoftmaxMass,
    /// The whole map flattened, then a hidden layer of [`HeadConfig::hidden`] units with a
    /// ReLU, then the output layer: `channels * h * w` wide. Sees every cell.
    FlatMlp,
    /// A per-cell density: a 1x1 convolution to [`HeadConfig::hidden`] non-negative densities
    /// at every cell, summed over the map (the density-map counting networks' read-out), then
    /// one fully connected layer. Counts, and forgets where.
    Density,
}

impl HeadKind {
    /// Every head, in the study's order.
    pub const ALL: [Self; 4] = [
        Self::SpatialSoftmax,
        Self::SoftmaxMass,
        Self::FlatMlp,
        Self::Density,
    ];

    /// Its kebab-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SpatialSoftmax => "spatial-softmax",
            Self::SoftmaxMass => "softmax-mass",
            Self::FlatMlp => "flat-mlp",
            Self::Density => "density",
        }
    }
}

/// A head's shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeadConfig {
    /// Which read-out.
    pub kind: HeadKind,
    /// The maps' `[channels, h, w]`.
    pub maps: [usize; 3],
    /// Output width (the embedding).
    pub embedding: usize,
    /// Hidden units of `flat-mlp`, densities of `density`.
    pub hidden: usize,
    /// The spatial softmax's temperature (the trunk's run's).
    pub softmax_temperature: f32,
}

impl HeadConfig {
    /// Builds the head on `device` (parameters drawn from the device's generator, so
    /// `device.seed` first makes it reproducible).
    pub fn init(&self, device: &Device) -> Head {
        let [c, h, w] = self.maps;
        let (hidden, fc_in) = match self.kind {
            HeadKind::SpatialSoftmax => (None, 2 * c),
            HeadKind::SoftmaxMass => (None, 3 * c),
            HeadKind::FlatMlp => (
                Some(LinearConfig::new(c * h * w, self.hidden).init(device)),
                self.hidden,
            ),
            HeadKind::Density => (
                Some(LinearConfig::new(c, self.hidden).init(device)),
                self.hidden,
            ),
        };
        Head {
            hidden,
            fc: LinearConfig::new(fc_in, self.embedding).init(device),
            kind: self.kind,
            temperature: self.softmax_temperature,
        }
    }
}

/// A read-out head.
#[derive(Module, Debug)]
pub struct Head {
    /// `flat-mlp`'s hidden layer, `density`'s 1x1 convolution (a linear map over channels).
    hidden: Option<Linear>,
    fc: Linear,
    #[module(skip)]
    kind: HeadKind,
    #[module(skip)]
    temperature: f32,
}

impl Head {
    /// `[batch, channels, h, w]` maps -> `[batch, embedding]` unit vectors.
    pub fn forward(&self, maps: Tensor<4>) -> Tensor<2> {
        let [b, c, h, w] = maps.dims();
        let softmax = |m: Tensor<4>| {
            let m = if self.temperature == 1.0 {
                m
            } else {
                m.mul_scalar(self.temperature)
            };
            spatial_softmax(m) // [b, 2c]
        };
        let features = match (self.kind, &self.hidden) {
            (HeadKind::SpatialSoftmax, _) => softmax(maps),
            (HeadKind::SoftmaxMass, _) => {
                let mass = maps
                    .clone()
                    .reshape([b, c, h * w])
                    .sum_dim(2)
                    .reshape([b, c]);
                Tensor::cat(vec![softmax(maps), mass], 1) // [b, 3c]
            }
            (HeadKind::FlatMlp, Some(hidden)) => {
                relu(hidden.forward(maps.reshape([b, c * h * w]))) // [b, hidden]
            }
            (HeadKind::Density, Some(hidden)) => {
                // [b, c, hw] -> [b, hw, c] -> densities [b, hw, k] -> summed [b, k]
                let cells = maps.reshape([b, c, h * w]).swap_dims(1, 2);
                let density = relu(hidden.forward(cells));
                let k = density.dims()[2];
                density.sum_dim(1).reshape([b, k])
            }
            (HeadKind::FlatMlp | HeadKind::Density, None) => {
                unreachable!("HeadConfig::init gives these heads their hidden layer")
            }
        };
        l2_normalize(self.fc.forward(features))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn every_head_gives_unit_vectors_of_the_embedding_width() {
        let device = Device::flex();
        device.seed(3);
        let values: Vec<f32> = (0u8..2 * 4 * 3 * 3)
            .map(|i| f32::from(i % 7) / 7.0)
            .collect();
        for kind in HeadKind::ALL {
            let head = HeadConfig {
                kind,
                maps: [4, 3, 3],
                embedding: 5,
                hidden: 6,
                softmax_temperature: 1.0,
            }
            .init(&device);
            let maps =
                Tensor::<4>::from_data(TensorData::new(values.clone(), [2, 4, 3, 3]), &device);
            let e = head.forward(maps);
            assert_eq!(e.dims(), [2, 5], "{kind:?}");
            let e = e.into_data().try_to_vec::<f32>().unwrap();
            for row in e.chunks(5) {
                let norm: f32 = row.iter().map(|v| v * v).sum();
                assert!((norm - 1.0).abs() < 1e-4, "{kind:?}: {norm}");
            }
        }
    }

    #[test]
    fn the_density_head_ignores_where_a_feature_is_and_the_softmax_does_not() {
        // One channel firing at one cell, moved to another cell: the summed density is the same,
        // the spatial softmax's expected position is not.
        let device = Device::flex();
        device.seed(5);
        let at = |cell: usize| {
            let mut v = vec![0f32; 2 * 3 * 3];
            v[cell] = 4.0;
            Tensor::<4>::from_data(TensorData::new(v, [1, 2, 3, 3]), &device)
        };
        let run = |kind| {
            let head = HeadConfig {
                kind,
                maps: [2, 3, 3],
                embedding: 4,
                hidden: 3,
                softmax_temperature: 1.0,
            }
            .init(&device);
            let a = head.forward(at(0)).into_data().try_to_vec::<f32>().unwrap();
            let b = head.forward(at(8)).into_data().try_to_vec::<f32>().unwrap();
            a.iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max)
        };
        assert!(run(HeadKind::Density) < 1e-6);
        assert!(run(HeadKind::SpatialSoftmax) > 1e-3);
    }
}
