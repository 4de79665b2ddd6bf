//! Masked weighted BCE, Adam training with early stopping, offline training and k-fold CV.

use std::time::{Instant, SystemTime, UNIX_EPOCH};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId, list_param_ids};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{
    AugmentConfig, Batch, CovarianceColumns, Sample, StandardScaler, augment, shuffle,
};
use crate::error::{Result, TravNetError};
use crate::layers::RowIndexing;
use crate::metrics::{Scores, kfold_indices};
use crate::model::{ModelMetadata, TravModel};
use crate::unet::{SparseLevels, TravNetConfig, TravUNet};

/// Training hyper-parameters (the paper's values; docs/ARCHITECTURE.md, "Defaults").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Adam learning rate of offline training and of the first (or restarted) online cycle.
    pub lr: f64,
    /// Learning rate of fine-tune cycles (continuing from earlier weights).
    pub fine_tune_lr: f64,
    /// Weight decay (L2 penalty added to the gradient, as PyTorch's Adam does).
    pub weight_decay: f32,
    /// Cubes per mini-batch.
    pub batch_size: usize,
    /// Voxels per mini-batch, at most (not in the paper; `0`: no bound): a batch takes cubes
    /// in order while it holds fewer than `batch_size` of them and the next one keeps it
    /// within this many voxels (a batch always takes at least one cube). A training step's
    /// memory (the activations kept for the backward pass) grows with its voxels, and a cube
    /// of ground driven over for an hour holds several times the voxels of a fresh one.
    #[serde(default)]
    pub max_batch_voxels: usize,
    /// Maximum epochs of offline training.
    pub epochs: usize,
    /// Early stop when the epoch's training loss has not improved for this many epochs.
    pub patience: usize,
    /// Class weight of NTR voxels (label 0).
    pub weight_ntr: f32,
    /// Class weight of TR voxels (label 1).
    pub weight_tr: f32,
    /// Lower bound of the NTR class's share of the loss, in `[0, 1)` (not in the paper; `0`:
    /// off, the fixed weights). When the labelled voxels of the training set, weighted by
    /// `weight_ntr` and `weight_tr`, give NTR a smaller share than this, [`Trainer::fit`]
    /// raises the NTR weight until they give exactly this share (see
    /// [`TrainConfig::class_weights`]). A robot that bumps rarely collects a hundred TR labels
    /// per NTR one; with fixed weights the loss is then minimised by calling everything TR.
    #[serde(default)]
    pub min_ntr_share: f32,
    /// Augmentation.
    pub augment: AugmentConfig,
    /// Seed of shuffling and augmentation.
    pub seed: u64,
    /// Decision threshold on p(TR) for metrics.
    pub threshold: f32,
    /// Exponential moving average of the weights (Polyak averaging; not in the paper): with a
    /// decay `d` in `(0, 1)` the trainer keeps `ema ← k·ema + (1 − k)·w` after every optimiser
    /// step, `k = min(d, (1 + n) / (10 + n))` after `n` steps (so early steps are not tied to
    /// the initial weights), and [`Trainer::model`] publishes the averaged weights (batch-norm
    /// running statistics included). Training itself continues from the raw weights. `0`:
    /// off, the raw weights are published.
    #[serde(default)]
    pub ema_decay: f64,
    /// Stochastic weight averaging (Izmailov et al. 2018; not in the paper): with `Some(s)`
    /// the published weights are the plain mean of the raw weights after every optimiser step
    /// from step `s + 1` on (before that, the raw weights). Unlike [`Self::ema_decay`], whose
    /// horizon is about `n / 9` steps after `n` steps, the mean spans the whole phase, e.g. all
    /// fine-tune cycles after an online warm-up of `s` steps. Exclusive with `ema_decay`.
    #[serde(default)]
    pub swa_start_steps: Option<usize>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 5e-4,
            fine_tune_lr: 1e-4,
            weight_decay: 9e-4,
            batch_size: 64,
            max_batch_voxels: 0,
            epochs: 150,
            patience: 2,
            weight_ntr: 2.0,
            weight_tr: 0.5,
            min_ntr_share: 0.0,
            augment: AugmentConfig::default(),
            seed: 0,
            threshold: 0.5,
            ema_decay: 0.0,
            swa_start_steps: None,
        }
    }
}

impl TrainConfig {
    /// Checks value ranges: positive finite learning rates and batch size, non-negative finite
    /// weight decay and class weights (not both 0), `min_ntr_share` and `ema_decay` in `[0, 1)`,
    /// `threshold` in `[0, 1]`, the [`AugmentConfig`] ranges, and not both `ema_decay` and
    /// `swa_start_steps`.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] naming the first bad field (in declaration order; a
    /// dotted path for `augment`'s fields, e.g. `augment.rotate_p`) and its value.
    ///
    /// # Examples
    /// ```
    /// use trav_net::{TrainConfig, TravNetError};
    /// let config = TrainConfig { lr: -1e-3, ..TrainConfig::default() };
    /// let err = config.validate().unwrap_err();
    /// assert!(matches!(&err, TravNetError::InvalidConfig { field: "lr", value, .. } if value == "-0.001"));
    /// assert_eq!(err.to_string(), "invalid trav-net config `lr` = -0.001: must be finite and > 0");
    /// ```
    pub fn validate(&self) -> Result<()> {
        check_train_config!(self);
        Ok(())
    }
}

/// Splits `order` into consecutive mini-batches of at most `batch_size` items whose sizes
/// (`voxels(item)`) sum to at most `max_voxels` (`0`: no bound); an item larger than the bound
/// is a batch of its own ([`TrainConfig::max_batch_voxels`]).
pub(crate) fn bounded_batches(
    order: &[usize],
    voxels: impl Fn(usize) -> usize,
    batch_size: usize,
    max_voxels: usize,
) -> Vec<&[usize]> {
    let mut batches = Vec::new();
    let (mut start, mut held) = (0, 0usize);
    for (i, &item) in order.iter().enumerate() {
        let n = voxels(item);
        let full = i - start >= batch_size.max(1)
            || (max_voxels > 0 && i > start && held.saturating_add(n) > max_voxels);
        if full {
            batches.push(&order[start..i]);
            (start, held) = (i, 0);
        }
        held = held.saturating_add(n);
    }
    if start < order.len() {
        batches.push(&order[start..]);
    }
    batches
}

/// A loss term's weight must be finite and ≥ 0 (`field` names it in the error).
pub(crate) fn check_loss_weight(field: &'static str, weight: f32) -> Result<()> {
    crate::error::check(
        weight.is_finite() && weight >= 0.0,
        field,
        weight,
        "must be finite and >= 0",
    )
}

/// The checks of [`TrainConfig::validate`], each field named under the prefix literals (none on
/// its own, `"train."` inside an [`OnlineConfig`](crate::OnlineConfig)): a macro, so that every
/// dotted name is a `&'static str` literal. Returns the first error from the enclosing function.
macro_rules! check_train_config {
    ($config:expr $(, $prefix:literal)*) => {{
        use $crate::error::check;
        let c: &$crate::train::TrainConfig = $config;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        check(positive(c.lr), concat!($($prefix,)* "lr"), c.lr, "must be finite and > 0")?;
        check(
            positive(c.fine_tune_lr),
            concat!($($prefix,)* "fine_tune_lr"),
            c.fine_tune_lr,
            "must be finite and > 0",
        )?;
        check(
            non_negative(c.weight_decay),
            concat!($($prefix,)* "weight_decay"),
            c.weight_decay,
            "must be finite and >= 0",
        )?;
        check(c.batch_size > 0, concat!($($prefix,)* "batch_size"), c.batch_size, "must be > 0")?;
        check(
            non_negative(c.weight_ntr),
            concat!($($prefix,)* "weight_ntr"),
            c.weight_ntr,
            "must be finite and >= 0",
        )?;
        check(
            non_negative(c.weight_tr),
            concat!($($prefix,)* "weight_tr"),
            c.weight_tr,
            "must be finite and >= 0",
        )?;
        check(
            c.weight_ntr + c.weight_tr > 0.0,
            concat!($($prefix,)* "weight_tr"),
            c.weight_tr,
            format!("must be > 0 when weight_ntr is {}", c.weight_ntr),
        )?;
        check(
            (0.0..1.0).contains(&c.min_ntr_share),
            concat!($($prefix,)* "min_ntr_share"),
            c.min_ntr_share,
            "must be in [0, 1)",
        )?;
        $crate::data::check_augment_config!(&c.augment $(, $prefix)*, "augment.");
        check(
            (0.0..=1.0).contains(&c.threshold),
            concat!($($prefix,)* "threshold"),
            c.threshold,
            "must be in [0, 1]",
        )?;
        check(
            (0.0..1.0).contains(&c.ema_decay),
            concat!($($prefix,)* "ema_decay"),
            c.ema_decay,
            "must be in [0, 1)",
        )?;
        check(
            !(c.ema_decay > 0.0 && c.swa_start_steps.is_some()),
            concat!($($prefix,)* "swa_start_steps"),
            c.swa_start_steps,
            format!("is exclusive with ema_decay ({}): set one of them off", c.ema_decay),
        )?;
    }};
}
pub(crate) use check_train_config;

impl TrainConfig {
    /// The class weights `(ntr, tr)` for a training set of `n_ntr` NTR and `n_tr` TR labelled
    /// voxels: `(weight_ntr, weight_tr)`, with the NTR weight raised to
    /// `s / (1 − s) · weight_tr · n_tr / n_ntr` where that is larger (`s` =
    /// [`min_ntr_share`](Self::min_ntr_share)), so NTR holds at least the share `s` of the
    /// summed weights.
    ///
    /// # Examples
    /// ```
    /// use trav_net::TrainConfig;
    /// let c = TrainConfig { min_ntr_share: 0.2, ..TrainConfig::default() };
    /// // 100 NTR, 10 000 TR: 2·100 = 200 against 0.5·10 000 = 5000 is a share of 3.8 %.
    /// let (ntr, tr) = c.class_weights(100, 10_000);
    /// assert_eq!(tr, 0.5);
    /// let share = ntr * 100.0 / (ntr * 100.0 + tr * 10_000.0);
    /// assert!((share - 0.2).abs() < 1e-6);
    /// // Balanced enough already: the fixed weights.
    /// assert_eq!(c.class_weights(5_000, 10_000), (2.0, 0.5));
    /// ```
    pub fn class_weights(&self, n_ntr: usize, n_tr: usize) -> (f32, f32) {
        let s = f64::from(self.min_ntr_share);
        if s <= 0.0 || n_ntr == 0 || n_tr == 0 {
            return (self.weight_ntr, self.weight_tr);
        }
        let needed = s / (1.0 - s) * f64::from(self.weight_tr) * n_tr as f64 / n_ntr as f64;
        (self.weight_ntr.max(needed as f32), self.weight_tr)
    }
}

/// Masked, class-weighted binary cross-entropy on logits:
/// `Σ_labelled w_i·(max(z,0) − z·y + ln(1 + e^{−|z|})) / n_labelled`,
/// `w = weight_tr` for TR (y = 1) and `weight_ntr` for NTR (y = 0).
/// Returns `None` when no voxel is labelled.
///
/// # Shapes
/// - `logits`: `[N, 1]`
/// - `labels`, `mask`: `N`
/// - output: `[1]`
pub fn masked_bce_loss(
    logits: Tensor<2>,
    labels: &[f32],
    mask: &[bool],
    weight_ntr: f32,
    weight_tr: f32,
) -> Option<Tensor<1>> {
    let device = logits.device();
    let rows: Vec<i64> = mask
        .iter()
        .enumerate()
        .filter(|(_, m)| **m)
        .map(|(i, _)| i as i64)
        .collect();
    if rows.is_empty() {
        return None;
    }
    let m = rows.len();
    let y: Vec<f32> = rows.iter().map(|&i| labels[i as usize]).collect();
    let w: Vec<f32> = y
        .iter()
        .map(|&y| if y >= 0.5 { weight_tr } else { weight_ntr })
        .collect();
    let dtype = logits.dtype();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
    // The labelled logits, gathered in the form that suits the device (`RowIndexing`: on a GPU
    // the backward of `select` is a serial scatter).
    let z = RowIndexing::for_device(&device)
        .select_rows(logits, idx)
        .reshape([m]);
    let y = Tensor::<1>::from_data(TensorData::new(y, [m]), (&device, dtype));
    let w = Tensor::<1>::from_data(TensorData::new(w, [m]), (&device, dtype));
    let loss = z.clone().clamp_min(0.0) - z.clone() * y + z.abs().neg().exp().log1p();
    Some((loss * w).sum().div_scalar(m as f64))
}

/// Outcome of one [`Trainer::fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Mean training loss of each epoch.
    pub epoch_losses: Vec<f64>,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Whether early stopping ended training.
    pub early_stopped: bool,
    /// Whether the time budget ended training.
    pub timed_out: bool,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// One completed epoch of [`Trainer::fit_with_progress`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochProgress {
    /// Epochs completed in this fit, from 1.
    pub epoch: usize,
    /// The fit's epoch limit.
    pub max_epochs: usize,
    /// The epoch's mean training loss.
    pub loss: f64,
    /// Optimiser steps taken in this fit so far.
    pub steps: usize,
}

/// Which of a network's weights a [`Trainer`] updates ([`Trainer::train_only`]).
///
/// Batch normalisation keeps updating its running statistics in every part, so a frozen
/// encoder still re-centres its features on the new data (as adaptive batch normalisation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainableWeights {
    /// Every weight.
    #[default]
    All,
    /// The decoder (the up blocks) and the logit head; the encoder (stem, level 0 and the
    /// down blocks) keeps its weights.
    Decoder,
    /// The logit head only: a linear classifier on the frozen network's last features.
    Head,
}

/// A network under training, with its Adam state.
pub struct Trainer {
    net: Option<TravUNet>,
    /// The weight average (`ema_decay > 0` or `swa_start_steps`), on the plain device.
    ema: Option<TravUNet>,
    optim: ModuleOptimizer,
    net_config: TravNetConfig,
    config: TrainConfig,
    scaler: StandardScaler,
    device: Device,
    rng: ChaCha8Rng,
    epochs_done: usize,
    steps_done: usize,
    last_loss: f64,
    /// `(ntr, tr)` loss weights: the config's, rebalanced by every [`Trainer::fit`].
    class_weights: (f32, f32),
    /// L2-SP: the penalty weight and the anchored trainable weights ([`Trainer::anchor`]).
    anchor: Option<(f32, Vec<Tensor<1>>)>,
    /// Distillation: the weight and the teacher whose p(TR) the unlabelled voxels are trained
    /// towards ([`Trainer::distill_from`]).
    teacher: Option<(f32, TravModel)>,
    /// The parameters the optimiser updates (`None`: all; [`Trainer::train_only`]).
    trainable: Option<Vec<ParamId>>,
    /// The covariance feature columns augmentation turns with the cube
    /// ([`Trainer::turn_covariance`]).
    covariance: Option<CovarianceColumns>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("net_config", &self.net_config)
            .field("config", &self.config)
            .field("epochs_done", &self.epochs_done)
            .field("steps_done", &self.steps_done)
            .finish_non_exhaustive()
    }
}

impl Trainer {
    /// A trainer of `net` on the autodiff version of `device`.
    ///
    /// # Errors
    /// Invalid configs; a scaler of the wrong width.
    pub fn new(
        net: TravUNet,
        net_config: TravNetConfig,
        scaler: StandardScaler,
        config: TrainConfig,
        device: &Device,
    ) -> Result<Self> {
        net_config.validate()?;
        config.validate()?;
        if scaler.n_features() != net_config.in_features {
            return Err(TravNetError::FeatureWidth {
                expected: net_config.in_features,
                actual: scaler.n_features(),
            });
        }
        let device = device.clone().autodiff();
        let net = net.to_device(&device).train();
        let optim = adam(&config);
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let class_weights = (config.weight_ntr, config.weight_tr);
        Ok(Self {
            class_weights,
            anchor: None,
            teacher: None,
            trainable: None,
            covariance: None,
            net: Some(net),
            ema: None,
            optim,
            net_config,
            config,
            scaler,
            device,
            rng,
            epochs_done: 0,
            steps_done: 0,
            last_loss: f64::NAN,
        })
    }

    /// Which feature columns hold the covariance square root ([`CovarianceColumns::find`] of
    /// the feature names): with [`AugmentConfig::turn_covariance`], augmentation's rotations
    /// and mirrors then turn each voxel's covariance with its coordinates, so an augmented
    /// cube's shape features agree with its geometry. `None` (the default of
    /// [`Trainer::new`], which does not know the names) copies every feature unchanged.
    pub fn turn_covariance(&mut self, columns: Option<CovarianceColumns>) {
        self.covariance = columns;
    }

    /// The scaler used on the inputs.
    pub fn scaler(&self) -> &StandardScaler {
        &self.scaler
    }

    /// Training configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The `(ntr, tr)` loss weights of the next steps: the config's until the first
    /// [`fit`](Self::fit), then [`TrainConfig::class_weights`] of the last fit's samples.
    pub fn class_weights(&self) -> (f32, f32) {
        self.class_weights
    }

    /// Forgets the Adam moments (a fresh optimiser).
    pub fn reset_optimizer(&mut self) {
        self.optim = adam(&self.config);
    }

    /// Anchors the network to its current weights (L2-SP, Li, Grandvalet and Davoine 2018;
    /// not in the paper): every later step adds `weight / 2 · Σ (w − w₀)²` over the trainable
    /// weights `w` and their values `w₀` now to the loss, so fine-tuning a base model on a few
    /// labels of a new world stays near what the base learned instead of drifting wherever
    /// those labels pull. `0` removes the anchor. The reported losses stay the data term.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] for a negative or non-finite `weight`;
    /// [`TravNetError::LearnerStopped`] after a failed step lost the network.
    pub fn anchor(&mut self, weight: f32) -> Result<()> {
        check_loss_weight("anchor_weight", weight)?;
        let Some(net) = self.net.as_ref() else {
            return Err(TravNetError::LearnerStopped {
                reason: "trainer lost its network after a failed step".into(),
            });
        };
        self.anchor = (weight > 0.0).then(|| {
            let mut c = Trainable(Vec::new());
            net.visit(&mut c);
            (weight, c.0)
        });
        Ok(())
    }

    /// Distils `teacher` into the unlabelled voxels (Learning without Forgetting, Li and Hoiem
    /// 2016, on the voxels the labels do not reach; not in the paper): every later step adds
    /// `weight · mean BCE(p, q)` over the batch's unlabelled voxels to the loss, `p` this
    /// network's p(TR) and `q` the teacher's on the same (augmented) cube, computed by the
    /// teacher with its own scaler, in evaluation mode. A base model fine-tuned on a robot's
    /// labels, which lie along its path, then keeps the base's judgement of everything the
    /// robot did not touch instead of extrapolating those labels to it. `None` or a `weight` of
    /// `0` removes the teacher. The reported losses stay the data term.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] for a negative or non-finite `weight`;
    /// [`TravNetError::FeatureWidth`] when the teacher reads another number of features.
    pub fn distill_from(&mut self, teacher: Option<TravModel>, weight: f32) -> Result<()> {
        check_loss_weight("distill_weight", weight)?;
        if let Some(t) = &teacher
            && t.config.in_features != self.net_config.in_features
        {
            return Err(TravNetError::FeatureWidth {
                expected: self.net_config.in_features,
                actual: t.config.in_features,
            });
        }
        self.teacher = teacher.filter(|_| weight > 0.0).map(|t| (weight, t));
        Ok(())
    }

    /// Restricts the optimiser to `part` of the network from now on (the other weights keep
    /// their values; their gradients are computed and dropped). [`TrainableWeights::All`]
    /// lifts the restriction.
    ///
    /// # Errors
    /// [`TravNetError::LearnerStopped`] after a failed step lost the network.
    pub fn train_only(&mut self, part: TrainableWeights) -> Result<()> {
        let Some(net) = self.net.as_ref() else {
            return Err(TravNetError::LearnerStopped {
                reason: "trainer lost its network after a failed step".into(),
            });
        };
        self.trainable = match part {
            TrainableWeights::All => None,
            TrainableWeights::Decoder => {
                let mut ids = list_param_ids(&net.up);
                ids.extend([net.head_weight.id, net.head_bias.id]);
                Some(ids)
            }
            TrainableWeights::Head => Some(vec![net.head_weight.id, net.head_bias.id]),
        };
        Ok(())
    }

    /// The L2-SP term `weight / 2 · Σ (w − w₀)²` of `net` (in the autodiff graph), or `None`
    /// without an anchor.
    fn anchor_penalty(&self, net: &TravUNet) -> Result<Option<Tensor<1>>> {
        let Some((weight, anchor)) = &self.anchor else {
            return Ok(None);
        };
        let mut d = Deviation {
            anchor: anchor.iter(),
            sum: None,
            matched: 0,
        };
        net.visit(&mut d);
        if d.matched != anchor.len() {
            return Err(TravNetError::Length {
                what: "L2-SP anchor tensors",
                expected: anchor.len(),
                actual: d.matched,
            });
        }
        Ok(d.sum.map(|s| s.mul_scalar(0.5 * f64::from(*weight))))
    }

    /// One optimiser step on the (augmented) mini-batch `samples`; returns its loss, or `None`
    /// when the batch has no labelled voxel.
    ///
    /// # Errors
    /// Sample validation errors.
    pub fn step(&mut self, samples: &[&Sample], lr: f64) -> Result<Option<f64>> {
        let augmented: Vec<Sample> = samples
            .iter()
            .map(|s| {
                augment(
                    s,
                    &self.config.augment,
                    self.covariance.as_ref(),
                    &mut self.rng,
                )
            })
            .collect();
        let batch = Batch::new(augmented.iter(), &self.scaler)?;
        let Some(net) = self.net.take() else {
            return Err(TravNetError::LearnerStopped {
                reason: "trainer lost its network after a failed step".into(),
            });
        };
        let n = batch.coords.len();
        let levels = SparseLevels::with_fast_cpu(
            &batch.coords,
            net.levels(),
            &self.device,
            self.net_config.fast_cpu_conv,
        );
        let x = Tensor::<2>::from_data(
            TensorData::new(batch.features, [n, batch.n_features]),
            &self.device,
        );
        // The teacher's p(TR) of every voxel, in batch order (the samples stacked in turn).
        let soft = match &self.teacher {
            Some((weight, teacher)) => {
                let refs: Vec<&Sample> = augmented.iter().collect();
                let q: Vec<f32> = match teacher.predict_samples(&refs) {
                    Ok(q) => q.into_iter().flatten().collect(),
                    Err(e) => {
                        self.net = Some(net);
                        return Err(e);
                    }
                };
                Some((*weight, q))
            }
            None => None,
        };
        let logits = net.forward(x, &levels);
        let distill = soft.and_then(|(weight, q)| {
            let unlabelled: Vec<bool> = batch.mask.iter().map(|m| !m).collect();
            masked_bce_loss(logits.clone(), &q, &unlabelled, weight, weight)
        });
        let Some(loss) = masked_bce_loss(
            logits,
            &batch.labels,
            &batch.mask,
            self.class_weights.0,
            self.class_weights.1,
        ) else {
            self.net = Some(net);
            return Ok(None);
        };
        let value = loss
            .clone()
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| TravNetError::Tensor {
                reason: format!("{e:?}"),
            })?
            .first()
            .copied()
            .map(f64::from)
            .unwrap_or(f64::NAN);
        let loss = match distill {
            Some(d) => loss + d,
            None => loss,
        };
        let loss = match self.anchor_penalty(&net) {
            Ok(Some(penalty)) => loss + penalty,
            Ok(None) => loss,
            Err(e) => {
                self.net = Some(net);
                return Err(e);
            }
        };
        let mut g = loss.backward();
        let grads = match &self.trainable {
            None => GradientsParams::from_module(&mut g, &net),
            Some(ids) => GradientsParams::from_params(&mut g, &net, ids),
        };
        let net = self.optim.step(lr, net, grads);
        let averaged = self.averaged(&net);
        self.net = Some(net);
        self.steps_done += 1;
        self.ema = averaged?;
        Ok(Some(value))
    }

    /// The weight average after a step to `net` (the first: `net`'s weights); `None` when
    /// nothing is averaged (off, or before the SWA start: the raw weights are published). It
    /// lives on the plain (non-autodiff) device: `valid()` gives plain tensors and batch-norm
    /// running statistics that are synced and the copy's own (burn's `clone` shares them, and
    /// training forwards and `map` update them in place). On error the average is dropped (the
    /// next step starts a new one).
    fn averaged(&mut self, net: &TravUNet) -> Result<Option<TravUNet>> {
        // `net` holds the weights after step `n + 1`.
        let n = self.steps_done;
        let keep = match self.config.swa_start_steps {
            // The mean of the `c` weights after steps `s + 1 ..= n + 1`: the previous mean
            // (of c − 1) keeps (c − 1) / c.
            Some(s) if n < s => return Ok(None),
            Some(s) => {
                let c = (n + 1 - s) as f64;
                (c - 1.0) / c
            }
            None if self.config.ema_decay > 0.0 => {
                let n = n as f64;
                self.config.ema_decay.min((1.0 + n) / (10.0 + n))
            }
            None => return Ok(None),
        };
        let current = net.valid();
        let Some(ema) = self.ema.take().filter(|_| keep > 0.0) else {
            return Ok(Some(current));
        };
        let mut blend = Blend::towards(&current, keep);
        let ema = ema.map(&mut blend);
        let left = blend.other.len();
        if blend.mismatched > 0 || left > 0 {
            return Err(TravNetError::WeightAverage {
                unmatched: blend.mismatched + left,
            });
        }
        Ok(Some(ema))
    }

    /// Optimiser steps this trainer has taken over its lifetime (every `fit` and `step`).
    pub fn steps_done(&self) -> usize {
        self.steps_done
    }

    /// Trains up to `max_epochs` epochs with early stopping (patience from the config) or until
    /// `deadline`. Each epoch visits the `priority` samples first (shuffled), then the others
    /// (shuffled), in mini-batches of `batch_size`. The class weights of the loss come from
    /// the labels of `samples` ([`TrainConfig::class_weights`]).
    ///
    /// # Errors
    /// [`TravNetError::Empty`] without samples; sample validation errors.
    pub fn fit(
        &mut self,
        samples: &[&Sample],
        priority: &[bool],
        max_epochs: usize,
        lr: f64,
        deadline: Option<Instant>,
    ) -> Result<FitReport> {
        self.fit_with_progress(samples, priority, max_epochs, lr, deadline, &mut |_| {})
    }

    /// [`fit`](Self::fit), calling `on_epoch` after every completed epoch (for a progress
    /// display: the epoch's number from 1 and its mean loss).
    ///
    /// # Errors
    /// As [`fit`](Self::fit).
    pub fn fit_with_progress(
        &mut self,
        samples: &[&Sample],
        priority: &[bool],
        max_epochs: usize,
        lr: f64,
        deadline: Option<Instant>,
        on_epoch: &mut dyn FnMut(EpochProgress),
    ) -> Result<FitReport> {
        if samples.is_empty() {
            return Err(TravNetError::Empty {
                what: "training samples",
            });
        }
        let start = Instant::now();
        let mut report = FitReport {
            epoch_losses: Vec::new(),
            steps: 0,
            early_stopped: false,
            timed_out: false,
            seconds: 0.0,
        };
        let (mut n_ntr, mut n_tr) = (0, 0);
        for s in samples {
            for (l, m) in s.labels.iter().zip(&s.mask) {
                match (*m, *l >= 0.5) {
                    (true, true) => n_tr += 1,
                    (true, false) => n_ntr += 1,
                    (false, _) => {}
                }
            }
        }
        self.class_weights = self.config.class_weights(n_ntr, n_tr);
        let mut best = f64::INFINITY;
        let mut bad = 0;
        'epochs: for _ in 0..max_epochs {
            let mut first: Vec<usize> = (0..samples.len())
                .filter(|&i| priority.get(i) == Some(&true))
                .collect();
            let mut rest: Vec<usize> = (0..samples.len())
                .filter(|&i| priority.get(i) != Some(&true))
                .collect();
            shuffle(&mut first, &mut self.rng);
            shuffle(&mut rest, &mut self.rng);
            first.extend(rest);
            let (mut sum, mut count) = (0.0, 0usize);
            for chunk in bounded_batches(
                &first,
                |i| samples[i].len(),
                self.config.batch_size,
                self.config.max_batch_voxels,
            ) {
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    report.timed_out = true;
                    if count > 0 {
                        report.epoch_losses.push(sum / count as f64);
                    }
                    break 'epochs;
                }
                let batch: Vec<&Sample> = chunk.iter().map(|&i| samples[i]).collect();
                if let Some(l) = self.step(&batch, lr)? {
                    sum += l;
                    count += 1;
                    report.steps += 1;
                }
            }
            if count == 0 {
                break;
            }
            let loss = sum / count as f64;
            report.epoch_losses.push(loss);
            self.epochs_done += 1;
            self.last_loss = loss;
            on_epoch(EpochProgress {
                epoch: report.epoch_losses.len(),
                max_epochs,
                loss,
                steps: report.steps,
            });
            if loss < best {
                best = loss;
                bad = 0;
            } else {
                bad += 1;
                if bad >= self.config.patience {
                    report.early_stopped = true;
                    break;
                }
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        Ok(report)
    }

    /// An evaluation-mode snapshot of the current weights as a [`TravModel`]: the weight
    /// average when [`TrainConfig::ema_decay`] or [`TrainConfig::swa_start_steps`] is on and a
    /// step has been taken.
    ///
    /// # Errors
    /// Names of the wrong count.
    pub fn model(
        &self,
        feature_names: Vec<String>,
        train_samples: usize,
        note: &str,
    ) -> Result<TravModel> {
        let Some(net) = self.ema.as_ref().or(self.net.as_ref()) else {
            return Err(TravNetError::LearnerStopped {
                reason: "trainer lost its network after a failed step".into(),
            });
        };
        let metadata = ModelMetadata {
            epochs: self.epochs_done,
            train_loss: self.last_loss.is_finite().then_some(self.last_loss),
            train_samples,
            created_unix_s: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
            note: note.to_string(),
        };
        // `TravModel::new` takes the evaluation (`valid`) copy: synced batch-norm statistics of
        // its own.
        TravModel::new(
            net.clone(),
            self.net_config.clone(),
            self.scaler.clone(),
            feature_names,
            metadata,
            &self.device,
        )
    }
}

/// Float tensors of a module (parameters and batch-norm running statistics) in visit order,
/// flattened and detached.
struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().detach();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// The trainable float tensors of a module (those requiring gradients: batch-norm running
/// statistics are not), in visit order, flattened, copied out of the autodiff graph.
struct Trainable(Vec<Tensor<1>>);

impl ModuleVisitor for Trainable {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        if t.is_require_grad() {
            // A copy of the values sharing no autodiff state with the parameter.
            let n = t.shape().num_elements();
            let copy = Tensor::<D>::from_data(t.to_data(), &t.device());
            self.0.push(copy.reshape([n]));
        }
    }
}

/// `Σ (w − a)²` over a module's trainable tensors `w` against [`Trainable`]'s anchors `a` in
/// the same order, in the autodiff graph; `matched` counts the pairs of equal size.
struct Deviation<'a> {
    anchor: std::slice::Iter<'a, Tensor<1>>,
    sum: Option<Tensor<1>>,
    matched: usize,
}

impl ModuleVisitor for Deviation<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        if !t.is_require_grad() {
            return;
        }
        let n = t.shape().num_elements();
        let Some(a) = self.anchor.next().filter(|a| a.shape().num_elements() == n) else {
            return;
        };
        self.matched += 1;
        let d = (t.reshape([n]) - a.clone()).powi_scalar(2).sum();
        self.sum = Some(match self.sum.take() {
            Some(s) => s + d,
            None => d,
        });
    }
}

/// Maps every float tensor `e` of a module to `keep·e + (1 − keep)·w`, `w` the tensor at the
/// same visit position of another module of the same structure, detached. (Positions, not
/// parameter ids, so the modules need not share ids.) Tensors without a counterpart of the
/// same size are counted in `mismatched`.
struct Blend {
    other: std::vec::IntoIter<Tensor<1>>,
    keep: f64,
    mismatched: usize,
}

impl Blend {
    /// One moving-average step towards `net`'s weights.
    fn towards(net: &TravUNet, keep: f64) -> Self {
        let mut c = Collect(Vec::new());
        net.visit(&mut c);
        Self {
            other: c.0.into_iter(),
            keep,
            mismatched: 0,
        }
    }
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let keep = self.keep;
        let size = param.val().shape().num_elements();
        let other = self
            .other
            .next()
            .filter(|w| w.shape().num_elements() == size);
        if other.is_none() {
            self.mismatched += 1;
        }
        param.map(|e| {
            let e = e.detach();
            match other {
                Some(w) => {
                    let dims: [usize; D] = e.dims();
                    e.mul_scalar(keep)
                        .add(w.reshape(dims).mul_scalar(1.0 - keep))
                }
                None => e,
            }
        })
    }
}

fn adam(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_weight_decay(Some(WeightDecayConfig::new(config.weight_decay)))
        .init()
}

/// Trains a model offline: fits the scaler on `samples`, initialises the network from
/// `net_config` and trains up to `config.epochs` epochs with early stopping.
///
/// # Errors
/// Empty or invalid samples; a feature-name count different from `net_config.in_features`.
pub fn train_offline(
    samples: &[Sample],
    feature_names: Vec<String>,
    net_config: &TravNetConfig,
    config: &TrainConfig,
    device: &Device,
) -> Result<(TravModel, FitReport)> {
    if feature_names.len() != net_config.in_features {
        return Err(TravNetError::FeatureWidth {
            expected: net_config.in_features,
            actual: feature_names.len(),
        });
    }
    let scaler = StandardScaler::fit(samples, net_config.in_features)?;
    let net = net_config.try_init(device)?;
    let mut trainer = Trainer::new(net, net_config.clone(), scaler, config.clone(), device)?;
    trainer.turn_covariance(CovarianceColumns::find(&feature_names));
    let refs: Vec<&Sample> = samples.iter().collect();
    let report = trainer.fit(&refs, &[], config.epochs, config.lr, None)?;
    let model = trainer.model(feature_names, samples.len(), "offline")?;
    Ok((model, report))
}

/// Result of one fold of [`cross_validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoldReport {
    /// Fold index.
    pub fold: usize,
    /// Scores on the held-out samples.
    pub scores: Scores,
    /// Training report.
    pub fit: FitReport,
}

/// k-fold cross-validation over samples (folds of whole samples, seeded by `config.seed`).
///
/// # Errors
/// `k < 2` or `k > samples.len()`; training errors.
pub fn cross_validate(
    samples: &[Sample],
    k: usize,
    feature_names: &[String],
    net_config: &TravNetConfig,
    config: &TrainConfig,
    device: &Device,
) -> Result<Vec<FoldReport>> {
    let folds = kfold_indices(samples.len(), k, config.seed)?;
    let mut out = Vec::with_capacity(k);
    for (fold, (train, test)) in folds.into_iter().enumerate() {
        let train_set: Vec<Sample> = train.iter().map(|&i| samples[i].clone()).collect();
        let (model, fit) = train_offline(
            &train_set,
            feature_names.to_vec(),
            net_config,
            config,
            device,
        )?;
        let test_set: Vec<&Sample> = test.iter().map(|&i| &samples[i]).collect();
        let scores = model.evaluate(&test_set, config.threshold)?;
        out.push(FoldReport { fold, scores, fit });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::bounded_batches;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The batches against their definition: in order, none over `batch_size` items or (with
    /// more than one item) over `max_voxels`, and each one as long as the bounds allow (the
    /// next item would break one of them).
    #[test]
    fn voxel_bounded_batches_are_the_longest_that_fit() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            let n = rng.random_range(0..40);
            let sizes: Vec<usize> = (0..n).map(|_| rng.random_range(0..3000)).collect();
            let order: Vec<usize> = (0..n).rev().collect();
            let batch_size = rng.random_range(1..10);
            let max_voxels = if rng.random_bool(0.2) {
                0
            } else {
                rng.random_range(1..8000)
            };
            let batches = bounded_batches(&order, |i| sizes[i], batch_size, max_voxels);
            let joined: Vec<usize> = batches.iter().flat_map(|b| b.iter().copied()).collect();
            assert_eq!(joined, order);
            for (k, b) in batches.iter().enumerate() {
                assert!(!b.is_empty() && b.len() <= batch_size);
                let sum: usize = b.iter().map(|&i| sizes[i]).sum();
                assert!(max_voxels == 0 || b.len() == 1 || sum <= max_voxels);
                if let Some(next) = batches.get(k + 1) {
                    let grown = sum + sizes[next[0]];
                    assert!(
                        b.len() == batch_size || (max_voxels > 0 && grown > max_voxels),
                        "batch {k} could take the next item: {b:?} {sizes:?}"
                    );
                }
            }
        }
        // Without a voxel bound: plain chunks.
        let order: Vec<usize> = (0..10).collect();
        let plain: Vec<Vec<usize>> = order.chunks(4).map(<[usize]>::to_vec).collect();
        let bounded: Vec<Vec<usize>> = bounded_batches(&order, |_| 1_000_000, 4, 0)
            .into_iter()
            .map(<[usize]>::to_vec)
            .collect();
        assert_eq!(bounded, plain);
    }
}
