//! The sparse UNet of the paper (described in the trav-net README).

use std::sync::Arc;

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::BatchNorm;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::layers::{
    DeviceKernelMap, InverseConv3d, StridedConv3d, SubmConv3d, batch_norm, concat_skip,
};
use crate::sparse::{CoordSet, KernelMap, STRIDED_KERNEL_VOLUME, SUBM_KERNEL_VOLUME};

/// The checks of [`TravNetConfig::validate`], each field named under the prefix literals (none
/// on its own, `"net."` inside an [`OnlineConfig`](crate::OnlineConfig)): a macro, so that
/// every dotted name is a `&'static str` literal. Returns the first error from the enclosing
/// function.
macro_rules! check_net_config {
    ($config:expr $(, $prefix:literal)*) => {{
        use $crate::error::check;
        let c: &$crate::unet::TravNetConfig = $config;
        check(c.in_features > 0, concat!($($prefix,)* "in_features"), c.in_features, "must be > 0")?;
        check(c.base_width > 0, concat!($($prefix,)* "base_width"), c.base_width, "must be > 0")?;
        check(c.levels > 0, concat!($($prefix,)* "levels"), c.levels, "must be > 0")?;
        check(
            c.convs_per_level > 0,
            concat!($($prefix,)* "convs_per_level"),
            c.convs_per_level,
            "must be > 0",
        )?;
        check(
            c.bn_epsilon.is_finite() && c.bn_epsilon > 0.0,
            concat!($($prefix,)* "bn_epsilon"),
            c.bn_epsilon,
            "must be finite and > 0",
        )?;
        check(
            (0.0..=1.0).contains(&c.bn_momentum),
            concat!($($prefix,)* "bn_momentum"),
            c.bn_momentum,
            "must be in [0, 1]",
        )?;
    }};
}
pub(crate) use check_net_config;

/// Hyper-parameters of [`TravUNet`]. `Default` is the paper's online configuration
/// (base width C = 8, the `ohm` feature set of 12 features); [`TravNetConfig::offline`] gives
/// the paper's offline width C = 16.
#[derive(Config, Debug, PartialEq)]
pub struct TravNetConfig {
    /// Input features per voxel.
    #[config(default = 12)]
    pub in_features: usize,
    /// Base width C: the encoder levels have C, 2C, 4C, 8C channels.
    #[config(default = 8)]
    pub base_width: usize,
    /// Number of levels (strides `[1, 2, 2, 2]` for 4 levels).
    #[config(default = 4)]
    pub levels: usize,
    /// Submanifold 3×3×3 convolutions (each + BatchNorm + ReLU) inside every level.
    #[config(default = 2)]
    pub convs_per_level: usize,
    /// BatchNorm epsilon.
    #[config(default = 1e-5)]
    pub bn_epsilon: f64,
    /// BatchNorm running-statistics momentum.
    #[config(default = 0.1)]
    pub bn_momentum: f64,
    /// Seed of the weight initialisation.
    #[config(default = 0)]
    pub seed: u64,
    /// Use the fast CPU convolution (custom autodiff op) on f32 `flex` tensors.
    #[config(default = true)]
    pub fast_cpu_conv: bool,
}

impl Default for TravNetConfig {
    fn default() -> Self {
        Self::new()
    }
}

impl TravNetConfig {
    /// The offline configuration of the paper: base width 16.
    pub fn offline(in_features: usize) -> Self {
        Self::new()
            .with_in_features(in_features)
            .with_base_width(16)
    }

    /// Channels of level `l`: `C·2^l`.
    pub fn width(&self, level: usize) -> usize {
        self.base_width << level
    }

    /// Voxels of the coarsest level's cells along each axis, `2^(levels − 1)`: the network is
    /// translation-equivariant for shifts by multiples of it (the strided convolutions group
    /// voxels by `floor(coord / 2)` at every level), so inputs cut out of a larger map keep
    /// their predictions only when their coordinate offset is such a multiple.
    pub fn coarsest_stride(&self) -> i32 {
        1i32 << self.levels.saturating_sub(1).min(30)
    }

    /// The receptive radius in voxels (Chebyshev distance): a voxel's output depends on the
    /// features and presence of input voxels at most this far away, along every axis, and on
    /// nothing farther. Computed exactly for the worst alignment of the voxel to the coarse
    /// cells, by following the deepest path back from the output (decoder convolutions and
    /// inverse convolutions up, then strided and encoder convolutions down to the stem), each
    /// 3×3×3 submanifold convolution reaching one cell of its level and each 2×2×2 stride-2
    /// convolution the voxels of its cell. For the default network (4 levels, 2 convolutions
    /// a level) it is 52 voxels, 5.2 m at 0.1 m.
    ///
    /// A prediction cut into tiles equals the prediction of the whole map voxel for voxel when
    /// each tile carries this many voxels of context around the voxels it keeps (and the tiles'
    /// offsets are multiples of [`coarsest_stride`](Self::coarsest_stride)).
    ///
    /// # Examples
    /// ```
    /// let config = trav_net::TravNetConfig::new();
    /// assert_eq!(config.receptive_radius(), 52);
    /// // One level: the stem and two convolutions.
    /// assert_eq!(config.clone().with_levels(1).receptive_radius(), 1 + 2);
    /// ```
    pub fn receptive_radius(&self) -> i32 {
        let levels = self.levels.clamp(1, 30);
        let c = i64::try_from(self.convs_per_level).unwrap_or(i64::MAX / 4);
        let mut worst = 0i64;
        // Every alignment of the output voxel within a coarsest cell.
        for p in 0..(1i64 << (levels - 1)) {
            // The interval of cells the output depends on, at the current level.
            let (mut lo, mut hi) = (p, p);
            // Decoder: level 0's convolutions, then up from each level to the bottom.
            for _ in 0..levels - 1 {
                lo -= c;
                hi += c;
                lo = lo.div_euclid(2);
                hi = hi.div_euclid(2);
            }
            // The bottom level's (encoder) convolutions.
            lo -= c;
            hi += c;
            // Encoder: down to level 0 (a coarse cell reads the two fine cells it covers),
            // each level's convolutions.
            for _ in 0..levels - 1 {
                lo *= 2;
                hi = 2 * hi + 1;
                lo -= c;
                hi += c;
            }
            // The stem's 3×3×3 convolution (enc0's convolutions were counted with level 0).
            worst = worst.max(p - (lo - 1)).max(hi + 1 - p);
        }
        i32::try_from(worst).unwrap_or(i32::MAX)
    }

    /// A lower bound on the number of weights of this network (its convolution and head
    /// weights, the decoder's concatenated inputs counted once), or `None` if it exceeds
    /// `limit` (checked arithmetic, no allocation: a loader refuses an absurd stored
    /// configuration with it before [`try_init`](Self::try_init) allocates the weights).
    pub(crate) fn weight_count_up_to(&self, limit: usize) -> Option<usize> {
        let width = |l: usize| {
            u32::try_from(l)
                .ok()
                .and_then(|l| 1usize.checked_shl(l))
                .and_then(|f| f.checked_mul(self.base_width))
        };
        let conv = |k: usize, cin: usize, cout: usize| k.checked_mul(cin)?.checked_mul(cout);
        let mut total = 0usize;
        let mut add = |n: Option<usize>| -> Option<()> {
            total = total.checked_add(n?).filter(|&t| t <= limit)?;
            Some(())
        };
        let c0 = width(0)?;
        add(conv(SUBM_KERNEL_VOLUME, self.in_features, c0))?;
        add(conv(SUBM_KERNEL_VOLUME, c0, c0)?.checked_mul(self.convs_per_level))?;
        for l in 1..self.levels {
            let (cin, cout) = (width(l - 1)?, width(l)?);
            add(conv(STRIDED_KERNEL_VOLUME, cin, cout))?;
            add(conv(SUBM_KERNEL_VOLUME, cout, cout)?.checked_mul(self.convs_per_level))?;
            add(conv(STRIDED_KERNEL_VOLUME, cout, cin))?;
            add(conv(SUBM_KERNEL_VOLUME, cin, cin)?.checked_mul(self.convs_per_level))?;
        }
        add(Some(c0))?;
        Some(total)
    }

    /// Checks the ranges of the fields.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`](crate::TravNetError::InvalidConfig) naming the first bad field (in declaration order) and
    /// its value: a zero feature count, width, level count or conv count, a non-positive
    /// `bn_epsilon`, a `bn_momentum` outside `[0, 1]`.
    ///
    /// # Examples
    /// ```
    /// use trav_net::{TravNetConfig, TravNetError};
    /// let err = TravNetConfig::new().with_levels(0).validate().unwrap_err();
    /// assert!(matches!(&err, TravNetError::InvalidConfig { field: "levels", value, .. } if value == "0"));
    /// assert_eq!(err.to_string(), "invalid trav-net config `levels` = 0: must be > 0");
    /// ```
    pub fn validate(&self) -> crate::error::Result<()> {
        check_net_config!(self);
        Ok(())
    }

    /// Builds the network on `device` with weights drawn from `seed`.
    ///
    /// # Errors
    /// See [`TravNetConfig::validate`].
    pub fn try_init(&self, device: &Device) -> crate::error::Result<TravUNet> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let bn = |c: usize| batch_norm(c, self.bn_epsilon, self.bn_momentum, device);
        let block = |cin: usize, cout: usize, rng: &mut ChaCha8Rng| -> Vec<ConvBnRelu> {
            (0..self.convs_per_level)
                .map(|i| ConvBnRelu {
                    conv: SubmConv3d::init(if i == 0 { cin } else { cout }, cout, rng, device),
                    bn: bn(cout),
                })
                .collect()
        };
        let c0 = self.width(0);
        let stem = ConvBnRelu {
            conv: SubmConv3d::init(self.in_features, c0, &mut rng, device),
            bn: bn(c0),
        };
        let enc0 = block(c0, c0, &mut rng);
        let mut down = Vec::new();
        for l in 1..self.levels {
            let (cin, cout) = (self.width(l - 1), self.width(l));
            let conv = StridedConv3d::init(cin, cout, &mut rng, device);
            down.push(DownBlock {
                conv,
                bn: bn(cout),
                convs: block(cout, cout, &mut rng),
            });
        }
        let mut up = Vec::new();
        for l in 0..self.levels.saturating_sub(1) {
            let (cin, cout) = (self.width(l + 1), self.width(l));
            let conv = InverseConv3d::init(cin, cout, &mut rng, device);
            up.push(UpBlock {
                conv,
                bn: bn(cout),
                convs: block(2 * cout, cout, &mut rng),
            });
        }
        let bound = (1.0 / c0 as f64).sqrt() as f32;
        let w: Vec<f32> = (0..c0).map(|_| rng.random_range(-bound..bound)).collect();
        let head_weight = Tensor::from_data(TensorData::new(w, [c0, 1]), device);
        let head_bias = Tensor::from_data(TensorData::new(vec![0.0f32], [1]), device);
        Ok(TravUNet {
            stem,
            enc0,
            down,
            up,
            head_weight: Param::from_tensor(head_weight),
            head_bias: Param::from_tensor(head_bias),
        })
    }

    /// Builds the network on `device`.
    ///
    /// # Panics
    /// When the configuration is invalid; use [`TravNetConfig::try_init`] to get an error.
    pub fn init(&self, device: &Device) -> TravUNet {
        match self.try_init(device) {
            Ok(net) => net,
            Err(e) => panic!("{e}"),
        }
    }
}

/// Submanifold conv + BatchNorm + ReLU.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    /// The convolution.
    pub conv: SubmConv3d,
    /// The normalisation.
    pub bn: BatchNorm,
}

impl ConvBnRelu {
    /// # Shapes
    /// `[N, C_in]` → `[N, C_out]`
    pub fn forward(&self, x: Tensor<2>, map: &DeviceKernelMap) -> Tensor<2> {
        relu(self.bn.forward(self.conv.forward(x, map)))
    }
}

/// Encoder level below the first: strided conv + BN + ReLU, then submanifold convs.
#[derive(Module, Debug)]
pub struct DownBlock {
    /// Downsampling convolution.
    pub conv: StridedConv3d,
    /// Its normalisation.
    pub bn: BatchNorm,
    /// Convolutions of the level.
    pub convs: Vec<ConvBnRelu>,
}

/// Decoder level: inverse conv + BN + ReLU, skip concatenation, then submanifold convs.
#[derive(Module, Debug)]
pub struct UpBlock {
    /// Upsampling (inverse) convolution.
    pub conv: InverseConv3d,
    /// Its normalisation.
    pub bn: BatchNorm,
    /// Convolutions of the level (the first takes the concatenated skip).
    pub convs: Vec<ConvBnRelu>,
}

/// The sparse 3D UNet: per-voxel logit of p(TR).
#[derive(Module, Debug)]
pub struct TravUNet {
    /// Input convolution: features → C.
    pub stem: ConvBnRelu,
    /// Convolutions of level 0.
    pub enc0: Vec<ConvBnRelu>,
    /// Encoder levels 1..L.
    pub down: Vec<DownBlock>,
    /// Decoder levels, `up[l]` goes from level `l+1` to level `l`.
    pub up: Vec<UpBlock>,
    /// Logit head weight `[C, 1]`.
    pub head_weight: Param<Tensor<2>>,
    /// Logit head bias `[1]`.
    pub head_bias: Param<Tensor<1>>,
}

/// The coordinate hierarchy and device kernel maps of one forward pass.
#[derive(Debug, Clone)]
pub struct SparseLevels {
    /// Coordinate sets, finest first.
    pub sets: Vec<Arc<CoordSet>>,
    /// Submanifold map per level.
    pub subm: Vec<DeviceKernelMap>,
    /// Stride-2 map from level `l` to `l+1`.
    pub down: Vec<DeviceKernelMap>,
}

impl SparseLevels {
    /// Builds (or reuses the cached) maps of `levels` levels of `coords` on `device`, with
    /// the fast CPU path of the submanifold convolutions on or off.
    pub fn with_fast_cpu(
        coords: &Arc<CoordSet>,
        levels: usize,
        device: &Device,
        fast_cpu: bool,
    ) -> Self {
        let mut s = Self::new(coords, levels, device);
        for m in &mut s.subm {
            m.fast_cpu = fast_cpu;
        }
        s
    }

    /// Builds (or reuses the cached) maps of `levels` levels of `coords` on `device`
    /// (generic path only).
    pub fn new(coords: &Arc<CoordSet>, levels: usize, device: &Device) -> Self {
        let (sets, downs): (Vec<Arc<CoordSet>>, Vec<Arc<KernelMap>>) = coords.hierarchy(levels);
        let subm = sets
            .iter()
            .map(|s| DeviceKernelMap::new(s.subm_map(), device))
            .collect();
        let down = downs
            .into_iter()
            .map(|m| DeviceKernelMap::new(m, device))
            .collect();
        Self { sets, subm, down }
    }
}

impl TravUNet {
    /// Number of levels of the network.
    pub fn levels(&self) -> usize {
        self.down.len() + 1
    }

    /// Per-voxel logits.
    ///
    /// # Shapes
    /// - `features`: `[N, in_features]`, rows matching `levels.sets[0]`
    /// - output: `[N, 1]`
    pub fn forward(&self, features: Tensor<2>, levels: &SparseLevels) -> Tensor<2> {
        let mut x = self.stem.forward(features, &levels.subm[0]);
        for c in &self.enc0 {
            x = c.forward(x, &levels.subm[0]);
        }
        let mut skips = vec![x.clone()];
        for (l, d) in self.down.iter().enumerate() {
            x = relu(d.bn.forward(d.conv.forward(x, &levels.down[l])));
            for c in &d.convs {
                x = c.forward(x, &levels.subm[l + 1]);
            }
            skips.push(x.clone());
        }
        for (l, u) in self.up.iter().enumerate().rev() {
            x = relu(u.bn.forward(u.conv.forward(x, &levels.down[l])));
            x = concat_skip(x, skips[l].clone());
            for c in &u.convs {
                x = c.forward(x, &levels.subm[l]);
            }
        }
        x.matmul(self.head_weight.val()) + self.head_bias.val().unsqueeze::<2>()
    }
}
