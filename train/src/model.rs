//! The TCN embedding network (paper section III) and its configurable variants.
//!
//! Default ("paper"): six padded convolutions with (32, 32, 64, 64, 128, 128) channels, a 10x10
//! kernel on the first and 3x3 on the rest, ReLU after each, 2x2 max-pool after layers 2-5, a
//! spatial softmax turning each channel into its expected (x, y) feature point, a 32-wide fully
//! connected layer, and an L2-normalized 32-d output.
//!
//! Variant "paper-gn" ([`ModelConfig::paper_group_norm`]): the same network with a group
//! normalization (Wu & He 2018) between each convolution and its ReLU. It is batch-independent
//! (each image is normalized over its own channel groups), so it trains and embeds alike and
//! keeps training deterministic; it is not the paper's network and never replaces it.

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::nn::Initializer;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// One convolution layer of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvLayer {
    /// Output channels.
    pub channels: usize,
    /// Square kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// 2x2 max-pool after this layer.
    pub pool: bool,
}

/// The architecture of a TCN variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Preset name (or "custom").
    pub name: String,
    /// Convolutions, in order (input: 3 channels).
    pub convs: Vec<ConvLayer>,
    /// Width of the fully connected output layer = embedding size.
    pub embedding: usize,
    /// Spatial softmax temperature: it multiplies the features before the softmax (Levine et
    /// al.'s spatial softmax). Freshly initialized convolutions give activations of order 0.1,
    /// for which a unit temperature makes the softmax nearly uniform and every image embeds
    /// alike. Fixed here (Levine et al. learn it); a learned temperature made no difference to the
    /// collapse described in the notes of issue #4.
    pub softmax_temperature: f32,
    /// Whether the fully connected layer has a bias.
    pub fc_bias: bool,
    /// How convolution weights are initialized (the paper does not say).
    pub conv_init: ConvInit,
    /// What turns the last feature maps into the fully connected layer's input.
    #[serde(default)]
    pub pooling: Pooling,
    /// Group normalization between each convolution and its ReLU, with this many channel
    /// groups per layer (each layer's channels must be a multiple of it); absent: none, the
    /// paper's network. Normalized per image, so the same in training and inference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group_norm: Option<usize>,
}

/// The layer between the last convolution and the fully connected layer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Pooling {
    /// The paper's spatial softmax: each channel's expected (x, y) position, `2 * channels`
    /// wide. It says *where* a feature is, once per channel.
    #[default]
    SpatialSoftmax,
    /// Global average pooling: each channel's mean activation, `channels` wide. It says *how
    /// much* of a feature there is: a channel that fires on objects averages to a multiple of
    /// their number (the inductive bias of density-map counting networks).
    Average,
}

/// Initialization of the convolution weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum ConvInit {
    /// He et al. (2015) for ReLU: normal with std sqrt(2 / fan_in), zero biases. Activations keep
    /// their scale through the six layers, so the spatial softmax starts from distinct feature
    /// points; on counting data this start collapsed faster (see issue #4's note).
    He,
    /// PyTorch's and burn's default (Kaiming uniform with a = sqrt(5), i.e. std sqrt(1/(3 fan_in)),
    /// biases alike), the default: the same start as the PyTorch reference. Activations shrink
    /// ~3x per layer, so the untrained network embeds every image almost alike (spread ~1e-4).
    Torch,
}

/// The named architectures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ModelPreset {
    /// The paper's network ([`ModelConfig::paper`]).
    Paper,
    /// A small network for tests and quick runs ([`ModelConfig::small`]).
    Small,
    /// The paper's network with a stride-2 first layer ([`ModelConfig::fast`]).
    Fast,
    /// The paper's network with group normalization after each convolution
    /// ([`ModelConfig::paper_group_norm`]).
    PaperGn,
}

impl std::str::FromStr for ModelPreset {
    type Err = String;

    /// A preset by its kebab-case name (as configs and `--model` spell it).
    fn from_str(name: &str) -> Result<Self, String> {
        [Self::Paper, Self::Small, Self::Fast, Self::PaperGn]
            .into_iter()
            .find(|p| p.config().name == name)
            .ok_or_else(|| format!("unknown model preset {name:?}: paper, small, fast or paper-gn"))
    }
}

impl ModelPreset {
    /// The preset's architecture.
    pub fn config(self) -> ModelConfig {
        match self {
            Self::Paper => ModelConfig::paper(),
            Self::Small => ModelConfig::small(),
            Self::Fast => ModelConfig::fast(),
            Self::PaperGn => ModelConfig::paper_group_norm(),
        }
    }
}

impl ModelConfig {
    /// The paper's network.
    pub fn paper() -> Self {
        let layer = |channels, kernel, pool| ConvLayer {
            channels,
            kernel,
            stride: 1,
            pool,
        };
        Self {
            name: "paper".into(),
            convs: vec![
                layer(32, 10, false),
                layer(32, 3, true),
                layer(64, 3, true),
                layer(64, 3, true),
                layer(128, 3, true),
                layer(128, 3, false),
            ],
            embedding: 32,
            softmax_temperature: 1.0,
            fc_bias: true,
            conv_init: ConvInit::Torch,
            pooling: Pooling::SpatialSoftmax,
            group_norm: None,
        }
    }

    /// Channel groups of [`ModelConfig::paper_group_norm`]: 4, 8 and 16 channels per group on
    /// the 32-, 64- and 128-channel layers (Wu & He's default of 32 groups would normalize the
    /// first layers channel by channel, i.e. instance normalization).
    pub const PAPER_GN_GROUPS: usize = 8;

    /// The paper's network with a group normalization ([`Self::PAPER_GN_GROUPS`] groups)
    /// between each convolution and its ReLU: "paper-gn".
    pub fn paper_group_norm() -> Self {
        let mut c = Self::paper();
        c.name = "paper-gn".into();
        c.group_norm = Some(Self::PAPER_GN_GROUPS);
        c
    }

    /// Checks what the architecture alone decides: layers with channels, kernels and strides,
    /// and a group normalization whose groups divide every layer's channels.
    pub fn validate(&self) -> Result<(), String> {
        if self.convs.is_empty() {
            return Err("model.convs: the network needs at least one convolution".into());
        }
        if let Some((i, _)) = self
            .convs
            .iter()
            .enumerate()
            .find(|(_, l)| l.channels == 0 || l.kernel == 0 || l.stride == 0)
        {
            return Err(format!(
                "model.convs[{i}]: channels, kernel and stride must be positive"
            ));
        }
        if self.embedding == 0 {
            return Err("model.embedding must be positive".into());
        }
        if let Some(groups) = self.group_norm {
            if groups == 0 {
                return Err("model.group_norm = 0: needs at least one group".into());
            }
            if let Some((i, l)) = self
                .convs
                .iter()
                .enumerate()
                .find(|(_, l)| l.channels % groups != 0)
            {
                return Err(format!(
                    "model.group_norm = {groups}: does not divide the {} channels of model.convs[{i}]",
                    l.channels
                ));
            }
        }
        Ok(())
    }

    /// A quarter-width variant that pools only after layers 2 and 4, for small images
    /// (down to 16x16), quick experiments and tests.
    pub fn small() -> Self {
        let mut c = Self::paper();
        c.name = "small".into();
        for (i, layer) in c.convs.iter_mut().enumerate() {
            layer.channels /= 4;
            layer.pool = i == 1 || i == 3;
        }
        c
    }

    /// Side of the feature maps the spatial softmax sees for `input`-pixel images.
    pub fn feature_size(&self, input: usize) -> usize {
        self.convs.iter().fold(input, |s, l| {
            let s = s.div_ceil(l.stride);
            if l.pool { s / 2 } else { s }
        })
    }

    /// Checks that the network can embed `width`x`height` images: the spatial softmax needs
    /// feature maps of at least 2x2.
    pub fn check_input(&self, width: usize, height: usize) -> Result<(), String> {
        let (w, h) = (self.feature_size(width), self.feature_size(height));
        if w < 2 || h < 2 {
            return Err(format!(
                "the {:?} network reduces {width}x{height} images to {w}x{h} feature maps; the spatial softmax needs at least 2x2: use larger images or --model small",
                self.name
            ));
        }
        Ok(())
    }

    /// A variant that subsamples early (stride-2 first layer) instead of pooling after layer 2:
    /// about half the paper network's multiply-adds at 96 px (122 M against 253 M per image),
    /// and at 128 px about 0.86 of the paper network's at 96 px.
    pub fn fast() -> Self {
        let mut c = Self::paper();
        c.name = "fast".into();
        c.convs[0].stride = 2;
        c.convs[1].pool = false;
        c
    }

    /// Builds the network on `device`.
    pub fn init(&self, device: &Device) -> Tcn {
        let mut convs = Vec::new();
        let mut norms = Vec::new();
        let mut c_in = 3;
        for layer in &self.convs {
            let mut config =
                Conv2dConfig::new([c_in, layer.channels], [layer.kernel, layer.kernel])
                    .with_stride([layer.stride, layer.stride])
                    .with_padding(PaddingConfig2d::Same);
            if self.conv_init == ConvInit::He {
                config = config.with_initializer(Initializer::KaimingNormal {
                    gain: std::f64::consts::SQRT_2,
                    fan_out_only: false,
                });
            }
            let mut conv = config.init(device);
            if self.conv_init == ConvInit::He {
                conv.bias = Some(Param::from_tensor(Tensor::zeros([layer.channels], device)));
            }
            convs.push(conv);
            if let Some(groups) = self.group_norm {
                norms.push(GroupNormConfig::new(groups, layer.channels).init(device));
            }
            c_in = layer.channels;
        }
        let tcn = Tcn {
            convs,
            norms,
            pool: MaxPool2dConfig::new([2, 2]).init(),
            fc: LinearConfig::new(
                match self.pooling {
                    Pooling::SpatialSoftmax => 2 * c_in,
                    Pooling::Average => c_in,
                },
                self.embedding,
            )
            .with_bias(self.fc_bias)
            .init(device),
            temperature: self.softmax_temperature,
            pool_after: self.convs.iter().map(|l| l.pool).collect(),
            pooling: self.pooling,
        };
        tcn.with_sequential_ids()
    }
}

impl Tcn {
    /// Renumbers the parameters 1, 2, ... in module order. burn draws each parameter's id at
    /// random in every process, and both checkpoint files record the ids (`model.bpk` beside
    /// each tensor, `optimizer.bpk` in every state's name, whose order it is written in):
    /// numbered, two identical trainings write byte-identical checkpoints.
    /// [`ModelConfig::init`] numbers every new network; a warm start renumbers the weights it
    /// loads (a resume keeps the ids its optimizer state is keyed by).
    #[must_use]
    pub fn with_sequential_ids(self) -> Self {
        struct Renumber(u64);
        impl Renumber {
            fn next(&mut self) -> ParamId {
                self.0 += 1;
                ParamId::from(self.0)
            }
        }
        impl ModuleMapper for Renumber {
            fn map_float<const D: usize>(&mut self, mut p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                p.id = self.next();
                p
            }
            fn map_int<const D: usize>(
                &mut self,
                mut p: Param<Tensor<D, burn::tensor::Int>>,
            ) -> Param<Tensor<D, burn::tensor::Int>> {
                p.id = self.next();
                p
            }
            fn map_bool<const D: usize>(
                &mut self,
                mut p: Param<Tensor<D, burn::tensor::Bool>>,
            ) -> Param<Tensor<D, burn::tensor::Bool>> {
                p.id = self.next();
                p
            }
        }
        self.map(&mut Renumber(0))
    }
}

/// The network.
#[derive(Module, Debug)]
pub struct Tcn {
    convs: Vec<Conv2d>,
    /// One per convolution with a group normalization, else empty (no parameters: the records
    /// of networks without one are unchanged).
    norms: Vec<GroupNorm>,
    pool: MaxPool2d,
    fc: Linear,
    #[module(skip)]
    temperature: f32,
    #[module(skip)]
    pool_after: Vec<bool>,
    #[module(skip)]
    pooling: Pooling,
}

/// Spatial softmax: each channel becomes the expected (x, y) position of its activation,
/// coordinates in [-1, 1] (pixel centres).
///
/// `[batch, channels, height, width]` -> `[batch, 2 * channels]` laid out as
/// `(x_0 .. x_{C-1}, y_0 .. y_{C-1})`.
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn spatial_softmax(features: Tensor<4>) -> Tensor<2> {
    let [b, c, h, w] = features.dims();
    let device = features.device();
    let coords = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|i| {
                if n == 1 {
                    0.0
                } else {
                    -1.0 + 2.0 * i as f32 / (n - 1) as f32
                }
            })
            .collect()
    };
    let (xs, ys) = (coords(w), coords(h));
    let mut grid_x = Vec::with_capacity(h * w);
    let mut grid_y = Vec::with_capacity(h * w);
    for y in &ys {
        for x in &xs {
            grid_x.push(*x);
            grid_y.push(*y);
        }
    }
    let grid_x = Tensor::<3>::from_data(TensorData::new(grid_x, [1, 1, h * w]), &device);
    let grid_y = Tensor::<3>::from_data(TensorData::new(grid_y, [1, 1, h * w]), &device);
    let p = softmax(features.reshape([b, c, h * w]), 2); // [b, c, h*w]
    let ex = (p.clone() * grid_x).sum_dim(2).reshape([b, c]);
    let ey = (p * grid_y).sum_dim(2).reshape([b, c]);
    Tensor::cat(vec![ex, ey], 1)
}

/// Row-wise L2 normalization of `[batch, dim]`.
pub fn l2_normalize(x: Tensor<2>) -> Tensor<2> {
    let norm = (x.clone() * x.clone()).sum_dim(1).sqrt().clamp_min(1e-12);
    x / norm
}

impl Tcn {
    /// `[batch, 3, height, width]` images in [0, 1] -> `[batch, embedding]` unit vectors:
    /// [`Tcn::read_out`] of [`Tcn::trunk`].
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        self.read_out(self.trunk(images))
    }

    /// The convolutions: `[batch, 3, height, width]` images -> `[batch, channels, h, w]` final
    /// feature maps (after the last ReLU; `h` = [`ModelConfig::feature_size`] of `height`).
    pub fn trunk(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = images;
        for (i, (conv, &pool)) in self.convs.iter().zip(&self.pool_after).enumerate() {
            if let Some(norm) = self.norms.get(i) {
                // convolution -> group norm -> (max-pool) -> ReLU; the ReLU fused into the
                // pool where there is one, else into the norm.
                let y = crate::kernels::conv::apply(conv, x);
                x = if pool {
                    let y = crate::kernels::norm::apply(norm, y, false);
                    crate::kernels::pool::apply_fused(&self.pool, y, true)
                } else {
                    crate::kernels::norm::apply(norm, y, true)
                };
                continue;
            }
            // burn's convolution where ours does not apply (see `conv`).
            // max-pool and ReLU commute (both monotone): pooling first gives ReLU a quarter
            // of the elements, and the pool kernel applies it in the same pass; without a pool
            // the convolution's output pass applies it.
            x = if pool {
                let y = crate::kernels::conv::apply(conv, x);
                crate::kernels::pool::apply_fused(&self.pool, y, true)
            } else {
                crate::kernels::conv::apply_relu(conv, x)
            };
        }
        x
    }

    /// The read-out: `[batch, channels, h, w]` feature maps ([`Tcn::trunk`]) -> pooling ->
    /// fully connected -> `[batch, embedding]` unit vectors.
    pub fn read_out(&self, maps: Tensor<4>) -> Tensor<2> {
        let mut x = maps;
        let pooled = match self.pooling {
            // [batch, channels, h, w] -> [batch, 2 * channels] feature points
            Pooling::SpatialSoftmax => {
                if self.temperature != 1.0 {
                    x = x.mul_scalar(self.temperature);
                }
                spatial_softmax(x)
            }
            // [batch, channels, h, w] -> [batch, channels] mean activations
            Pooling::Average => {
                let [b, c, h, w] = x.dims();
                x.reshape([b, c, h * w]).mean_dim(2).reshape([b, c])
            }
        };
        // -> [batch, embedding] unit vectors
        l2_normalize(self.fc.forward(pooled))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_parsed_by_its_config_name() {
        for preset in [
            ModelPreset::Paper,
            ModelPreset::Small,
            ModelPreset::Fast,
            ModelPreset::PaperGn,
        ] {
            assert_eq!(preset.config().name.parse::<ModelPreset>(), Ok(preset));
        }
        let err = "paper_gn".parse::<ModelPreset>().unwrap_err();
        assert!(
            err.contains("\"paper_gn\"") && err.contains("paper-gn"),
            "{err}"
        );
    }

    #[test]
    fn spatial_softmax_of_a_hand_computed_example() {
        let device = Device::flex();
        // Channel 0: [[0, 0], [0, ln 3]] -> p = [1/6, 1/6, 1/6, 1/2] over (x, y) = (-1,-1),
        // (1,-1), (-1,1), (1,1) -> E[x] = E[y] = 1/3. Channel 1: uniform -> (0, 0).
        let v = vec![0.0, 0.0, 0.0, 3f32.ln(), 5.0, 5.0, 5.0, 5.0];
        let x = Tensor::<4>::from_data(TensorData::new(v, [1, 2, 2, 2]), &device);
        let out = spatial_softmax(x).into_data().try_to_vec::<f32>().unwrap();
        let expected = [1.0 / 3.0, 0.0, 1.0 / 3.0, 0.0];
        for (o, e) in out.iter().zip(expected) {
            assert!((o - e).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn the_paper_network_has_the_paper_shape() {
        let device = Device::flex();
        let config = ModelConfig::paper();
        let channels: Vec<usize> = config.convs.iter().map(|c| c.channels).collect();
        assert_eq!(channels, [32, 32, 64, 64, 128, 128]);
        let kernels: Vec<usize> = config.convs.iter().map(|c| c.kernel).collect();
        assert_eq!(kernels, [10, 3, 3, 3, 3, 3]);
        let pools: Vec<bool> = config.convs.iter().map(|c| c.pool).collect();
        assert_eq!(pools, [false, true, true, true, true, false]);
        assert_eq!(config.feature_size(64), 4);
        assert!(
            config.check_input(24, 24).is_err(),
            "24 px collapses to 1x1"
        );
        assert_eq!(ModelConfig::small().feature_size(24), 6);
        let model = ModelConfig::small().init(&device);
        let x = Tensor::<4>::zeros([2, 3, 32, 32], &device);
        let e = model.forward(x);
        assert_eq!(e.dims(), [2, 32]);
        let norms = (e.clone() * e)
            .sum_dim(1)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(norms.iter().all(|n| (n - 1.0).abs() < 1e-4), "{norms:?}");
    }

    #[test]
    fn the_group_normalized_variant_is_the_paper_network_plus_one_norm_per_layer() {
        let device = Device::flex();
        let gn = ModelPreset::PaperGn.config();
        assert_eq!(gn.name, "paper-gn");
        assert_eq!(gn.convs, ModelConfig::paper().convs);
        assert_eq!(gn.group_norm, Some(ModelConfig::PAPER_GN_GROUPS));
        assert_eq!(gn.validate(), Ok(()));
        // Parameters: the paper's plus a scale and a shift per channel.
        let extra: usize = gn.convs.iter().map(|l| 2 * l.channels).sum();
        assert_eq!(
            gn.init(&device).num_params(),
            ModelConfig::paper().init(&device).num_params() + extra
        );
        // The paper's network serializes as before (no `group_norm` key), so its configs and
        // checkpoints are unchanged; the variant's round-trips.
        let paper = serde_json::to_string(&ModelConfig::paper()).unwrap();
        assert!(!paper.contains("group_norm"), "{paper}");
        let back: ModelConfig = serde_json::from_str(&serde_json::to_string(&gn).unwrap()).unwrap();
        assert_eq!(back, gn);
    }

    #[test]
    fn a_group_norm_that_does_not_divide_a_layer_is_refused_by_name() {
        let mut c = ModelConfig::paper();
        c.group_norm = Some(3);
        let e = c.validate().unwrap_err();
        assert!(
            e.contains("model.group_norm = 3") && e.contains("model.convs[0]"),
            "{e}"
        );
        c.group_norm = Some(0);
        assert!(c.validate().unwrap_err().contains("at least one group"));
        let mut c = ModelConfig::paper();
        c.convs[2].stride = 0;
        assert!(c.validate().unwrap_err().contains("model.convs[2]"));
    }

    /// Group normalization is per image: an image embeds the same alone and in a batch (what
    /// batch normalization would not do), so training, validation and inference agree.
    #[test]
    fn the_group_normalized_network_embeds_each_image_independently_of_its_batch() {
        let device = Device::flex();
        let mut c = ModelConfig::small();
        c.group_norm = Some(2);
        let model = c.init(&device);
        let shape = [3, 3, 24, 24];
        let v: Vec<f32> = gradcheck::lcg(shape.iter().product(), 7)
            .into_iter()
            .map(|x| x + 0.5)
            .collect();
        let batch = Tensor::<4>::from_data(TensorData::new(v.clone(), shape), &device);
        let all = model
            .forward(batch)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let n = 3 * 24 * 24;
        let one = Tensor::<4>::from_data(
            TensorData::new(v[n..2 * n].to_vec(), [1, 3, 24, 24]),
            &device,
        );
        let alone = model.forward(one).into_data().try_to_vec::<f32>().unwrap();
        for (a, b) in alone.iter().zip(&all[32..64]) {
            assert!((a - b).abs() < 1e-5, "{alone:?} vs {:?}", &all[32..64]);
        }
    }
}

/// Regression for issue #4: when training collapsed, the gradients were suspected; autodiff
/// agrees with central differences for every operation of the network.
#[cfg(test)]
mod gradcheck {
    use super::*;

    /// Deterministic values in [-0.5, 0.5).
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub(super) fn lcg(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect()
    }

    /// Compares d(sum(f(x) * r))/dx from autodiff with central differences at a few inputs.
    fn check(name: &str, shape: [usize; 4], f: impl Fn(Tensor<4>) -> Tensor<2>) {
        let ad = Device::flex().autodiff();
        let n: usize = shape.iter().product();
        let xv = lcg(n, 1);
        let x = Tensor::<4>::from_data(TensorData::new(xv.clone(), shape), &ad).require_grad();
        let out = f(x.clone());
        let [b, d] = out.dims();
        let r = Tensor::<2>::from_data(TensorData::new(lcg(b * d, 2), [b, d]), &ad);
        let loss = (out * r.clone()).sum();
        let grads = loss.backward();
        let g = x
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let eval = |v: Vec<f32>| -> f64 {
            let x = Tensor::<4>::from_data(TensorData::new(v, shape), &ad);
            f64::from((f(x) * r.clone()).sum().into_scalar::<f32>())
        };
        let eps = 1e-2f32;
        let mut worst = 0.0f64;
        for i in (0..n).step_by((n / 23).max(1)) {
            let (mut p, mut m) = (xv.clone(), xv.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (eval(p) - eval(m)) / (2.0 * f64::from(eps));
            let err = (fd - f64::from(g[i])).abs() / (fd.abs() + f64::from(g[i]).abs() + 1e-3);
            worst = worst.max(err);
        }
        assert!(worst < 0.05, "{name}: worst relative error {worst}");
    }

    /// `[b, c, h, w]` -> `[b, c * h * w]`.
    fn flat(y: Tensor<4>) -> Tensor<2> {
        let [b, c, h, w] = y.dims();
        y.reshape([b, c * h * w])
    }

    /// The operations the network runs (`Tcn::forward`): our convolution and pooling kernels in
    /// burn's autodiff graph (each asserted to take the fast path, so that burn's own `Conv2d`
    /// is not what is checked), the spatial softmax, the L2 normalization, and the whole network
    /// (whose fused ReLUs are checked there; alone, burn's random init puts outputs near the
    /// kink often enough for central differences to straddle it).
    #[test]
    fn gradients_match_finite_differences() {
        let ad = Device::flex().autodiff();
        let probe = |shape: [usize; 4]| Tensor::<4>::zeros(shape, &ad);
        let conv10 = Conv2dConfig::new([2, 3], [10, 10])
            .with_padding(PaddingConfig2d::Same)
            .init(&ad);
        assert!(crate::kernels::conv::try_fast(&conv10, probe([1, 2, 12, 12])).is_some());
        check("conv10", [1, 2, 12, 12], |x| {
            flat(crate::kernels::conv::apply(&conv10, x))
        });
        let conv3 = Conv2dConfig::new([2, 3], [3, 3])
            .with_padding(PaddingConfig2d::Same)
            .init(&ad);
        assert!(crate::kernels::conv::try_fast(&conv3, probe([1, 2, 8, 8])).is_some());
        check("conv3", [1, 2, 8, 8], |x| {
            flat(crate::kernels::conv::apply(&conv3, x))
        });
        let pool = MaxPool2dConfig::new([2, 2]).init();
        assert!(crate::kernels::pool::try_fast_fused(probe([1, 2, 8, 8]), false).is_some());
        check("maxpool", [1, 2, 8, 8], |x| {
            flat(crate::kernels::pool::apply_fused(&pool, x, false))
        });
        check("spatial_softmax", [2, 3, 5, 5], |x| {
            spatial_softmax(x.mul_scalar(3.0))
        });
        check("l2", [2, 1, 2, 4], |x| l2_normalize(x.reshape([2, 8])));
        let model = ModelConfig::small().init(&ad);
        check("tcn", [2, 3, 16, 16], |x| model.forward(x));
    }

    /// The group-normalized network through our kernels against the same network through
    /// burn's own operations (convolution, group norm, ReLU, max-pool): outputs and input
    /// gradients. (Central differences are no instrument here: normalizing the small deep
    /// layers' few activations amplifies a finite step's nonlinearity.)
    #[test]
    fn the_group_normalized_network_matches_burns_own_operations() {
        let ad = Device::flex().autodiff();
        let mut c = ModelConfig::small();
        c.group_norm = Some(2);
        let model = c.init(&ad);
        let reference = |x: Tensor<4>| {
            let mut x = x;
            for ((conv, norm), &pool) in model.convs.iter().zip(&model.norms).zip(&model.pool_after)
            {
                x = burn::tensor::activation::relu(norm.forward(conv.forward(x)));
                if pool {
                    x = model.pool.forward(x);
                }
            }
            let pooled = spatial_softmax(x);
            l2_normalize(model.fc.forward(pooled))
        };
        let shape = [2, 3, 16, 16];
        let xv = lcg(shape.iter().product(), 3);
        let r = Tensor::<2>::from_data(TensorData::new(lcg(64, 4), [2, 32]), &ad);
        let run = |f: &dyn Fn(Tensor<4>) -> Tensor<2>| {
            let x = Tensor::<4>::from_data(TensorData::new(xv.clone(), shape), &ad).require_grad();
            let out = f(x.clone());
            let grads = (out.clone() * r.clone()).sum().backward();
            let values = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap();
            (
                out.into_data().try_to_vec::<f32>().unwrap(),
                values(x.grad(&grads).unwrap()),
            )
        };
        let (out, grad) = run(&|x| model.forward(x));
        let (out_ref, grad_ref) = run(&reference);
        let close = |a: &[f32], b: &[f32], what: &str| {
            let scale = b.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-4 * scale.max(1e-3),
                    "{what}: {x} vs {y} (scale {scale})"
                );
            }
        };
        close(&out, &out_ref, "embedding");
        close(&grad, &grad_ref, "input gradient");
    }
}

#[cfg(test)]
mod wgradcheck {
    use super::gradcheck::lcg;
    use super::*;
    use burn::module::Param;

    fn check_conv(k: usize, cin: usize, cout: usize, hw: usize, batch: usize) {
        let ad = Device::flex().autodiff();
        let mut conv = Conv2dConfig::new([cin, cout], [k, k])
            .with_padding(PaddingConfig2d::Same)
            .init(&ad);
        let wshape = [cout, cin, k, k];
        let wn: usize = wshape.iter().product();
        let wv = lcg(wn, 5);
        let shape = [batch, cin, hw, hw];
        let x = Tensor::<4>::from_data(TensorData::new(lcg(shape.iter().product(), 1), shape), &ad);
        let r = Tensor::<4>::from_data(
            TensorData::new(lcg(batch * cout * hw * hw, 2), [batch, cout, hw, hw]),
            &ad,
        );
        let set = |conv: &mut Conv2d, v: Vec<f32>| {
            conv.weight = Param::from_tensor(
                Tensor::<4>::from_data(TensorData::new(v, wshape), &ad).require_grad(),
            );
        };
        set(&mut conv, wv.clone());
        // Our kernel's weight gradient (the fast path, asserted), not burn's `Conv2d`.
        assert!(crate::kernels::conv::try_fast(&conv, x.clone()).is_some());
        let loss = (crate::kernels::conv::apply(&conv, x.clone()) * r.clone()).sum();
        let grads = loss.backward();
        let values = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap();
        let g = values(conv.weight.val().grad(&grads).unwrap().flatten(0, 3));
        let bias_g = values(conv.bias.as_ref().unwrap().val().grad(&grads).unwrap());
        let r_sum: Vec<f32> = {
            let rv = r.clone().into_data().try_to_vec::<f32>().unwrap();
            (0..cout)
                .map(|c| {
                    (0..batch)
                        .map(|b| {
                            rv[(b * cout + c) * hw * hw..(b * cout + c + 1) * hw * hw]
                                .iter()
                                .sum::<f32>()
                        })
                        .sum()
                })
                .collect()
        };
        for (g, e) in bias_g.iter().zip(&r_sum) {
            assert!(
                (g - e).abs() < 1e-3 * (1.0 + e.abs()),
                "bias {bias_g:?} vs {r_sum:?}"
            );
        }
        let mut worst = 0.0f64;
        for i in (0..wn).step_by((wn / 17).max(1)) {
            let eval = |v: Vec<f32>| {
                let mut c2 = conv.clone();
                set(&mut c2, v);
                f64::from(
                    (crate::kernels::conv::apply(&c2, x.clone()) * r.clone())
                        .sum()
                        .into_scalar::<f32>(),
                )
            };
            let (mut p, mut m) = (wv.clone(), wv.clone());
            p[i] += 1e-2;
            m[i] -= 1e-2;
            let fd = (eval(p) - eval(m)) / 2e-2;
            let err = (fd - f64::from(g[i])).abs() / (fd.abs() + f64::from(g[i]).abs() + 1e-3);
            worst = worst.max(err);
        }
        assert!(worst < 0.05, "conv k{k}: worst {worst}");
    }

    #[test]
    fn conv_weight_gradients() {
        check_conv(3, 4, 5, 8, 3);
        check_conv(10, 3, 4, 12, 2);
    }
}
