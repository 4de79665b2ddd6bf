//! The online learner: training cycles in a background thread, hot-swapped weights.

use std::collections::BTreeSet;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::data::{CovarianceColumns, Sample, StandardScaler};
use crate::error::{Result, TravNetError};
use crate::model::{Ensemble, EnsemblePrediction, TravModel};
use crate::replay::Replay;
use crate::train::{TrainConfig, TrainableWeights, Trainer};
use crate::unet::TravNetConfig;

/// Where the weights of a cycle start from (the paper's BM).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitSource {
    /// Random initialisation (`bm0`).
    Random,
    /// A pre-trained base model (`bm1`).
    Base,
}

/// What a cycle does with the previous cycle's weights (the paper's CA).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CycleMode {
    /// Re-initialise every cycle (`ca0`).
    Restart,
    /// Continue from the previous cycle's weights and Adam state (`ca1`).
    Continue,
}

/// One of the four strategies BM × CA; parses and prints as `bm0-ca0` … `bm1-ca1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Strategy {
    /// Initial weights.
    pub init: InitSource,
    /// Restart or continue between cycles.
    pub mode: CycleMode,
}

impl Default for Strategy {
    /// `bm1-ca1`: fine-tune the base model, continuing across cycles.
    fn default() -> Self {
        Self {
            init: InitSource::Base,
            mode: CycleMode::Continue,
        }
    }
}

impl std::str::FromStr for Strategy {
    type Err = TravNetError;
    fn from_str(s: &str) -> Result<Self> {
        let init = match s.get(..3) {
            Some("bm0") => InitSource::Random,
            Some("bm1") => InitSource::Base,
            _ => None.ok_or_else(|| bad_strategy(s))?,
        };
        let mode = match s.get(3..) {
            Some("-ca0") => CycleMode::Restart,
            Some("-ca1") => CycleMode::Continue,
            _ => return Err(bad_strategy(s)),
        };
        Ok(Self { init, mode })
    }
}

fn bad_strategy(s: &str) -> TravNetError {
    TravNetError::invalid_config(
        "strategy",
        s,
        "unknown strategy (expected bm0-ca0, bm0-ca1, bm1-ca0 or bm1-ca1)",
    )
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bm = match self.init {
            InitSource::Random => 0,
            InitSource::Base => 1,
        };
        let ca = match self.mode {
            CycleMode::Restart => 0,
            CycleMode::Continue => 1,
        };
        write!(f, "bm{bm}-ca{ca}")
    }
}

/// Which of the cycles' models the learner publishes (not in the paper, which publishes every
/// cycle's model).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelSelection {
    /// Every cycle's model, as soon as its cycle ends (the paper).
    #[default]
    Latest,
    /// Prequential ("predict, then train") selection: a cycle's model is held back until the
    /// next cycle's new samples arrive, data neither it nor the published model has trained
    /// on, and replaces the published model only when its class-balanced log-loss on them is
    /// at most the published model's plus [`OnlineConfig::selection_margin`]. A cycle that
    /// made the model worse on ground it had not seen is not published; the trainer keeps
    /// training it, and its next cycle's model is checked again. The first model of a random
    /// start is published at once; a base model stays published until a model beats it.
    Prequential,
}

/// Online learning parameters. `Default` is the configuration the project measured best in
/// its online pipeline; [`OnlineConfig::paper`] gives the paper's values (docs/ARCHITECTURE.md, "Defaults").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OnlineConfig {
    /// Maximum epochs per cycle.
    pub n_adapt: usize,
    /// Time budget of one cycle, wall seconds (at most the cycle period δt).
    pub cycle_period_s: f64,
    /// Minimum number of samples before a cycle runs.
    pub min_samples: usize,
    /// BM × CA strategy.
    pub strategy: Strategy,
    /// Models trained side by side (K); their mean and variance are published.
    pub ensemble_size: usize,
    /// Network of randomly initialised models.
    pub net: TravNetConfig,
    /// Optimiser, loss and augmentation settings.
    pub train: TrainConfig,
    /// A randomly initialised model (`bm0-*`) trains at `train.lr` until it has taken this many
    /// optimiser steps, and only then do its continuing cycles switch to `train.fine_tune_lr`
    /// (decided per cycle). `0`: every continuing cycle fine-tunes (the paper's schedule). Base models
    /// always fine-tune.
    pub lr_warmup_steps: usize,
    /// A base model (`bm1-*`) starts from its own weights but with its input scaler refitted
    /// on the new world's samples of that cycle (not in the paper; `false`: the base's scaler,
    /// as the paper). Another lidar's intensity calibration, noise or mount shifts every
    /// feature's distribution; re-standardising the inputs on the robot's own data maps them
    /// back to the ranges the base network learned (the input-side analogue of adaptive batch
    /// normalisation, Li et al. 2016).
    #[serde(default)]
    pub refit_base_scaler: bool,
    /// L2-SP strength of a base model's fine-tuning (`bm1-*`; not in the paper; `0`: off, plain
    /// fine-tuning as the paper): every step adds `base_anchor / 2 · Σ (w − w_base)²` over the
    /// trainable weights to the loss ([`Trainer::anchor`]), so a handful of self-supervised
    /// labels in a new world adjust the base model instead of pulling it wherever they point.
    #[serde(default)]
    pub base_anchor: f32,
    /// Distillation strength of a base model's fine-tuning (`bm1-*`; not in the paper, whose
    /// value is `0`, off): every step adds `base_distill · mean BCE(p, q_base)` over the
    /// unlabelled voxels of the batch ([`Trainer::distill_from`]), so the voxels the robot's
    /// labels do not reach keep the base model's p(TR) while the labelled ones adapt. Default
    /// 1.0: from a base model, pooled over five held-out scenes, the default world's run
    /// ended at 0.742 against 0.683 and 0.715 without it (its deepest dip 0.58 against 0.41–0.52)
    /// and the untuned world's at 0.439 against 0.425; 3.0 gave 0.759 and 0.422
    /// (docs/measurements.md §14). The teacher's forward pass costs about 30 % of a cycle's
    /// steps.
    #[serde(default)]
    pub base_distill: f32,
    /// Which weights a base model's (`bm1-*`) fine-tuning updates (not in the paper, which
    /// fine-tunes all): [`TrainableWeights::Decoder`] or [`TrainableWeights::Head`] keep the
    /// base's encoder as the pre-trained representation and adapt only what sits on top, as
    /// vision-based online learners do with a frozen backbone.
    #[serde(default)]
    pub base_trainable: TrainableWeights,
    /// Which cycles' models are published ([`ModelSelection`]).
    #[serde(default)]
    pub selection: ModelSelection,
    /// [`ModelSelection::Prequential`]: how much higher (nats per labelled voxel, class-balanced)
    /// a candidate's log-loss on the new samples may be than the published model's and still
    /// replace it. `0`: never worse.
    #[serde(default)]
    pub selection_margin: f64,
    /// Samples kept for replay (not in the paper, which keeps every one; `0`: every one). A
    /// full set keeps a uniform random sample of every cube it was sent (reservoir sampling:
    /// the n-th new cube is kept with probability `replay_capacity / n`, in place of a stored
    /// cube drawn at random), so the learner's memory stays bounded on a mission of any length
    /// while old ground stays in the replay; every new or changed cube is trained on in the
    /// next cycle, kept or not. Default 256 cubes: the pipeline's cubes hold about 0.3 MB
    /// each, so about 80 MB; an 8-minute run sends about 150, a 20-minute one about 310.
    #[serde(default = "default_replay_capacity")]
    pub replay_capacity: usize,
    /// Heap bytes the kept replay cubes may hold, MB (10^6 bytes; not in the paper; `0`: no
    /// bound). A cube of ground driven over for an hour holds several times the voxels of a
    /// fresh one, so a capacity in cubes alone lets the replay set grow (66 MB after 20
    /// simulated minutes of the pipeline's default run, 311 MB after 240); over the budget,
    /// uniformly drawn cubes leave and the capacity shrinks to what fits, so the set stays a
    /// uniform sample of every cube sent. Default 64 MB (an 8-minute run keeps about 45 MB).
    #[serde(default = "default_replay_budget_mb")]
    pub replay_budget_mb: f64,
}

fn default_replay_budget_mb() -> f64 {
    64.0
}

fn default_replay_capacity() -> usize {
    256
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            n_adapt: 40,
            cycle_period_s: 35.0,
            min_samples: 10,
            strategy: Strategy::default(),
            ensemble_size: 1,
            net: TravNetConfig::default(),
            train: TrainConfig {
                batch_size: 16,
                max_batch_voxels: 100_000,
                ema_decay: 0.99,
                ..TrainConfig::default()
            },
            lr_warmup_steps: 100,
            refit_base_scaler: false,
            base_anchor: 0.0,
            base_distill: 1.0,
            base_trainable: TrainableWeights::All,
            selection: ModelSelection::Latest,
            selection_margin: 0.0,
            replay_capacity: default_replay_capacity(),
            replay_budget_mb: default_replay_budget_mb(),
        }
    }
}

impl OnlineConfig {
    /// The paper's values (docs/ARCHITECTURE.md, "Defaults"). They differ from `Default` in eight fields:
    /// - `cycle_period_s: 40.0`, the whole cycle period δt as the training budget (default 35
    ///   s: the step in flight may overrun the deadline by one step, so the cycle stays inside
    ///   δt = 40 s on 2 busy cores);
    /// - `train.batch_size: 64` (default 16: a time-budgeted cycle holds a few dozen cubes, so
    ///   smaller batches give it several optimiser steps per epoch);
    /// - `train.max_batch_voxels: 0`, no bound (default 100 000: a step's memory stays that of
    ///   a fresh map's batch as the cubes fill in on a long mission);
    /// - `train.ema_decay: 0.0`, the raw weights published (default 0.99: a moving average);
    /// - `lr_warmup_steps: 0`: a random model fine-tunes at `fine_tune_lr` from its second
    ///   cycle on (default 100 steps at `lr` first: at `lr` throughout the held-out MCC of the
    ///   pipeline's default run peaked near 0.6 and fell; without the warm-up a random start
    ///   learns too slowly at `fine_tune_lr`);
    /// - `replay_capacity: 0` and `replay_budget_mb: 0.0`: every cube kept (default 256 cubes
    ///   and 64 MB: a bounded uniform sample);
    /// - `base_distill: 0.0`: a base model's fine-tuning without distillation into the
    ///   unlabelled voxels (default 1.0).
    ///
    /// # Examples
    /// ```
    /// let paper = trav_net::OnlineConfig::paper();
    /// assert_eq!((paper.cycle_period_s, paper.train.batch_size), (40.0, 64));
    /// assert_eq!(trav_net::OnlineConfig::default().lr_warmup_steps, 100);
    /// ```
    pub fn paper() -> Self {
        Self {
            cycle_period_s: 40.0,
            train: TrainConfig::default(),
            lr_warmup_steps: 0,
            replay_capacity: 0,
            replay_budget_mb: 0.0,
            base_distill: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field: `n_adapt`, `cycle_period_s` and `ensemble_size` > 0, the ranges
    /// of [`TravNetConfig::validate`] and [`TrainConfig::validate`] for `net` and `train`, and
    /// `base_anchor`, `base_distill`, `selection_margin` and `replay_budget_mb` finite and ≥ 0.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] naming the first bad field (in declaration order; a
    /// dotted path for nested fields, e.g. `train.lr` or `net.base_width`) and its value.
    ///
    /// # Examples
    /// ```
    /// use trav_net::{OnlineConfig, TravNetError};
    /// let mut config = OnlineConfig::default();
    /// config.train.augment.shift_p = -0.5;
    /// let err = config.validate().unwrap_err();
    /// assert!(matches!(&err, TravNetError::InvalidConfig { field: "train.augment.shift_p", value, .. } if value == "-0.5"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        use crate::error::check;
        check(self.n_adapt > 0, "n_adapt", self.n_adapt, "must be > 0")?;
        check(
            self.cycle_period_s > 0.0,
            "cycle_period_s",
            self.cycle_period_s,
            "must be > 0",
        )?;
        check(
            self.ensemble_size > 0,
            "ensemble_size",
            self.ensemble_size,
            "must be > 0",
        )?;
        crate::unet::check_net_config!(&self.net, "net.");
        crate::train::check_train_config!(&self.train, "train.");
        crate::train::check_loss_weight("base_anchor", self.base_anchor)?;
        crate::train::check_loss_weight("base_distill", self.base_distill)?;
        check(
            self.selection_margin.is_finite() && self.selection_margin >= 0.0,
            "selection_margin",
            self.selection_margin,
            "must be finite and >= 0",
        )?;
        check(
            self.replay_budget_mb.is_finite() && self.replay_budget_mb >= 0.0,
            "replay_budget_mb",
            self.replay_budget_mb,
            "must be finite and >= 0 (0: no bound)",
        )?;
        Ok(())
    }
}

/// A training sample with its identity (e.g. the graph node id).
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineSample {
    /// Stable identity; a later submission with the same id replaces the sample.
    pub id: u64,
    /// The sample.
    pub sample: Sample,
    /// Whether its content changed since it was last submitted (new ids are always new).
    pub changed: bool,
}

/// What one training cycle did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleReport {
    /// Cycle number, from 0.
    pub cycle: usize,
    /// Samples trained on.
    pub samples: usize,
    /// New or changed samples, trained first.
    pub new_or_changed: usize,
    /// Submissions merged into this cycle (more than one after an overrun).
    pub merged_submissions: usize,
    /// Epochs run (of the first ensemble member).
    pub epochs: usize,
    /// Optimiser steps over all members.
    pub steps: usize,
    /// Learning rate of the cycle (first member): `lr` for a new or warming-up random model,
    /// else `fine_tune_lr`.
    pub lr: f64,
    /// Last epoch's mean loss (first member; `None` when no epoch finished).
    pub train_loss: Option<f64>,
    /// Wall time of the cycle, seconds.
    pub seconds: f64,
    /// Whether the time budget cut the cycle short.
    pub timed_out: bool,
    /// An error that made the cycle fail (the learner keeps running).
    pub error: Option<String>,
    /// [`ModelSelection::Prequential`]: the check of the previous cycle's model, made at the
    /// start of this cycle on its new samples (`None` with [`ModelSelection::Latest`], or when
    /// no model was waiting).
    #[serde(default)]
    pub check: Option<SelectionCheck>,
    /// The cycle whose model is published after this one (`None`: a base model or nothing
    /// yet). With [`ModelSelection::Latest`] it is this cycle unless the cycle failed.
    #[serde(default)]
    pub published_cycle: Option<usize>,
    /// Samples kept for replay after the cycle ([`OnlineConfig::replay_capacity`]).
    #[serde(default)]
    pub replay_kept: usize,
    /// Heap bytes of the samples the cycle trained on (kept and this cycle's arrivals).
    #[serde(default)]
    pub replay_bytes: usize,
}

/// A held-back model checked against the published one on samples neither has trained on
/// ([`ModelSelection::Prequential`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionCheck {
    /// The cycle that trained the candidate.
    pub candidate_cycle: usize,
    /// New samples it was checked on.
    pub samples: usize,
    /// Their labelled TR voxels.
    pub tr: usize,
    /// Their labelled NTR voxels.
    pub ntr: usize,
    /// The candidate's class-balanced log-loss on them (nats per voxel: the mean of the TR and
    /// the NTR voxels' mean log-loss, or the one present).
    pub candidate_loss: f64,
    /// The published model's, on the same voxels.
    pub published_loss: f64,
    /// Whether the candidate replaced the published model.
    pub accepted: bool,
}

type ModelCell = Arc<RwLock<Option<Arc<Ensemble>>>>;

/// A cheap, cloneable handle to the newest published models; never blocks on training.
#[derive(Debug, Clone)]
pub struct EstimatorHandle {
    cell: ModelCell,
}

impl EstimatorHandle {
    /// The newest published ensemble, if any.
    pub fn latest(&self) -> Option<Arc<Ensemble>> {
        match self.cell.read() {
            Ok(g) => g.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    /// Mean and variance of p(TR) with the newest weights.
    ///
    /// # Errors
    /// [`TravNetError::Empty`] before any model is published; prediction errors.
    pub fn predict(&self, coords: &[[i32; 3]], features: &[f32]) -> Result<EnsemblePrediction> {
        let Some(e) = self.latest() else {
            return Err(TravNetError::Empty {
                what: "published model",
            });
        };
        e.predict(coords, features)
    }

    fn publish(&self, e: Ensemble) {
        let e = Some(Arc::new(e));
        match self.cell.write() {
            Ok(mut g) => *g = e,
            Err(poisoned) => *poisoned.into_inner() = e,
        }
    }
}

enum Msg {
    Submit(Vec<OnlineSample>),
    Shutdown,
}

/// The online learner: a background thread that trains in cycles and publishes weights.
#[derive(Debug)]
pub struct OnlineLearner {
    tx: Sender<Msg>,
    estimator: EstimatorHandle,
    reports: Arc<Mutex<Vec<CycleReport>>>,
    completed: Arc<Mutex<usize>>,
    handle: Option<JoinHandle<()>>,
    n_features: usize,
}

impl OnlineLearner {
    /// Starts the learner thread. `base` is required for [`InitSource::Base`]; when given it is
    /// published at once, so the estimator works before the first cycle.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] for an invalid config ([`OnlineConfig::validate`]) or a
    /// missing base model (naming `strategy`);
    /// [`TravNetError::FeatureSetMismatch`] when `feature_names` differ from the base model's.
    pub fn spawn(
        config: OnlineConfig,
        feature_names: Vec<String>,
        base: Option<TravModel>,
        device: &Device,
    ) -> Result<Self> {
        config.validate()?;
        let n_features = match &base {
            Some(b) => {
                b.check_features(&feature_names)?;
                b.config.in_features
            }
            None if config.strategy.init == InitSource::Base => {
                return Err(TravNetError::invalid_config(
                    "strategy",
                    config.strategy.to_string(),
                    "needs a base model (none given)",
                ));
            }
            None => {
                if feature_names.len() != config.net.in_features {
                    return Err(TravNetError::FeatureWidth {
                        expected: config.net.in_features,
                        actual: feature_names.len(),
                    });
                }
                config.net.in_features
            }
        };
        let estimator = EstimatorHandle {
            cell: Arc::new(RwLock::new(None)),
        };
        if let Some(b) = &base {
            estimator.publish(Ensemble {
                members: vec![b.clone()],
            });
        }
        let (tx, rx) = mpsc::channel();
        let reports = Arc::new(Mutex::new(Vec::new()));
        let completed = Arc::new(Mutex::new(0));
        let worker = Worker {
            config,
            feature_names,
            base,
            device: device.clone(),
            estimator: estimator.clone(),
            reports: reports.clone(),
            completed: completed.clone(),
        };
        let handle = std::thread::Builder::new()
            .name("trav-net-learner".into())
            .spawn(move || worker.run(rx))
            .map_err(|e| TravNetError::LearnerStopped {
                reason: format!("cannot spawn thread: {e}"),
            })?;
        Ok(Self {
            tx,
            estimator,
            reports,
            completed,
            handle: Some(handle),
            n_features,
        })
    }

    /// Queues samples for the next cycle (never blocks). Samples are validated here.
    ///
    /// # Errors
    /// Sample validation errors; [`TravNetError::LearnerStopped`] when the thread is gone.
    pub fn submit(&self, samples: Vec<OnlineSample>) -> Result<()> {
        for s in &samples {
            s.sample.validate(self.n_features)?;
        }
        self.tx
            .send(Msg::Submit(samples))
            .map_err(|_| TravNetError::LearnerStopped {
                reason: "learner thread has exited".into(),
            })
    }

    /// Reports of the cycles finished since the last call.
    pub fn poll(&self) -> Vec<CycleReport> {
        match self.reports.lock() {
            Ok(mut g) => std::mem::take(&mut *g),
            Err(p) => std::mem::take(&mut *p.into_inner()),
        }
    }

    /// Number of cycles finished so far.
    pub fn cycles_completed(&self) -> usize {
        match self.completed.lock() {
            Ok(g) => *g,
            Err(p) => *p.into_inner(),
        }
    }

    /// Waits until at least `cycles` cycles have finished or `timeout` passes; returns whether
    /// they did.
    pub fn wait_for_cycles(&self, cycles: usize, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while self.cycles_completed() < cycles {
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// The newest published ensemble, if any.
    pub fn latest(&self) -> Option<Arc<Ensemble>> {
        self.estimator.latest()
    }

    /// A handle for inference threads.
    pub fn estimator(&self) -> EstimatorHandle {
        self.estimator.clone()
    }

    /// Stops the thread after its current cycle and waits for it.
    ///
    /// # Errors
    /// [`TravNetError::LearnerStopped`] when the thread panicked.
    pub fn shutdown(mut self) -> Result<()> {
        self.stop()
    }

    fn stop(&mut self) -> Result<()> {
        let _ = self.tx.send(Msg::Shutdown);
        match self.handle.take() {
            Some(h) => h.join().map_err(|_| TravNetError::LearnerStopped {
                reason: "learner thread panicked".into(),
            }),
            None => Ok(()),
        }
    }
}

impl Drop for OnlineLearner {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

struct Worker {
    config: OnlineConfig,
    feature_names: Vec<String>,
    base: Option<TravModel>,
    device: Device,
    estimator: EstimatorHandle,
    reports: Arc<Mutex<Vec<CycleReport>>>,
    completed: Arc<Mutex<usize>>,
}

impl Worker {
    fn run(self, rx: Receiver<Msg>) {
        let mut store = Replay::new(
            self.config.replay_capacity,
            (self.config.replay_budget_mb * 1e6) as usize,
            self.config.train.seed,
        );
        let mut fresh: BTreeSet<u64> = BTreeSet::new();
        // Ids first submitted since the last cycle: what a held-back model is checked on.
        let mut unseen: BTreeSet<u64> = BTreeSet::new();
        let mut pending: Option<(usize, Ensemble)> = None;
        let mut published: Option<usize> = None;
        let mut trainers: Vec<Trainer> = Vec::new();
        let mut merged = 0usize;
        let mut cycle = 0usize;
        loop {
            // Wait for data, then merge everything queued meanwhile (an overrun's backlog).
            let first = match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            let mut msgs = vec![first];
            msgs.extend(rx.try_iter());
            for m in msgs {
                match m {
                    Msg::Shutdown => return,
                    Msg::Submit(samples) => {
                        merged += 1;
                        for s in samples {
                            let inserted = store.insert(s.id, s.sample, s.changed);
                            if inserted.first_time {
                                unseen.insert(s.id);
                            }
                            if inserted.fresh {
                                fresh.insert(s.id);
                            }
                        }
                    }
                }
            }
            if store.len() < self.config.min_samples.max(1) {
                continue;
            }
            let check = self.check_pending(&mut pending, &mut published, &store, &unseen);
            unseen.clear();
            let mut report = self.cycle(cycle, &store, &fresh, &mut trainers, merged, &mut pending);
            if report.error.is_none() && pending.is_none() {
                published = Some(cycle);
            }
            report.published_cycle = published;
            match check {
                Ok(c) => report.check = c,
                Err(e) if report.error.is_none() => {
                    report.error = Some(format!("checking the held-back model: {e}"));
                }
                Err(_) => {}
            }
            report.replay_bytes = store.bytes();
            if report.error.is_none() {
                fresh.clear();
                store.end_cycle();
            }
            report.replay_kept = store.kept();
            merged = 0;
            cycle += 1;
            if let Ok(mut g) = self.reports.lock() {
                g.push(report);
            }
            if let Ok(mut c) = self.completed.lock() {
                *c += 1;
            }
        }
    }

    fn new_trainer(
        &self,
        member: usize,
        cycle: usize,
        samples: &[&Sample],
    ) -> Result<(Trainer, f64)> {
        let k = self.config.ensemble_size;
        let mut train = self.config.train.clone();
        train.seed = train.seed.wrapping_add((cycle * k + member) as u64);
        match (&self.base, self.config.strategy.init) {
            (Some(base), InitSource::Base) => {
                let scaler = if self.config.refit_base_scaler {
                    StandardScaler::fit(samples.iter().copied(), base.config.in_features)?
                } else {
                    base.scaler.clone()
                };
                let mut t = Trainer::new(
                    base.net.clone(),
                    base.config.clone(),
                    scaler,
                    train,
                    &self.device,
                )?;
                t.turn_covariance(CovarianceColumns::find(&self.feature_names));
                t.anchor(self.config.base_anchor)?;
                t.distill_from(Some(base.clone()), self.config.base_distill)?;
                t.train_only(self.config.base_trainable)?;
                Ok((t, self.config.train.fine_tune_lr))
            }
            _ => {
                let net_cfg = self.config.net.clone().with_seed(
                    self.config
                        .net
                        .seed
                        .wrapping_add((cycle * k + member) as u64),
                );
                let scaler = StandardScaler::fit(samples.iter().copied(), net_cfg.in_features)?;
                let net = net_cfg.try_init(&self.device)?;
                let mut t = Trainer::new(net, net_cfg, scaler, train, &self.device)?;
                t.turn_covariance(CovarianceColumns::find(&self.feature_names));
                Ok((t, self.config.train.lr))
            }
        }
    }

    /// [`ModelSelection::Prequential`]: publishes the held-back model when it is no worse than
    /// the published one on the samples first submitted since it was trained. Without such
    /// samples (or a labelled voxel among them) it stays held back, to be replaced by the next
    /// cycle's model.
    fn check_pending(
        &self,
        pending: &mut Option<(usize, Ensemble)>,
        published_cycle: &mut Option<usize>,
        store: &Replay,
        unseen: &BTreeSet<u64>,
    ) -> Result<Option<SelectionCheck>> {
        let samples: Vec<&Sample> = unseen
            .iter()
            .filter_map(|&id| store.get(id))
            .filter(|s| s.labelled() > 0)
            .collect();
        if samples.is_empty() {
            return Ok(None);
        }
        let Some((candidate_cycle, candidate)) = pending.take() else {
            return Ok(None);
        };
        let Some(published) = self.estimator.latest() else {
            self.estimator.publish(candidate);
            *published_cycle = Some(candidate_cycle);
            return Ok(None);
        };
        let (candidate_loss, tr, ntr) = balanced_log_loss(&candidate, &samples)?;
        let (published_loss, _, _) = balanced_log_loss(&published, &samples)?;
        let accepted = candidate_loss <= published_loss + self.config.selection_margin;
        if accepted {
            self.estimator.publish(candidate);
            *published_cycle = Some(candidate_cycle);
        }
        Ok(Some(SelectionCheck {
            candidate_cycle,
            samples: samples.len(),
            tr,
            ntr,
            candidate_loss,
            published_loss,
            accepted,
        }))
    }

    fn cycle(
        &self,
        cycle: usize,
        store: &Replay,
        fresh: &BTreeSet<u64>,
        trainers: &mut Vec<Trainer>,
        merged: usize,
        pending: &mut Option<(usize, Ensemble)>,
    ) -> CycleReport {
        let start = Instant::now();
        let held = store.samples();
        let samples: Vec<&Sample> = held.iter().map(|&(_, s)| s).collect();
        let priority: Vec<bool> = held.iter().map(|(id, _)| fresh.contains(id)).collect();
        let mut report = CycleReport {
            cycle,
            samples: samples.len(),
            new_or_changed: fresh.len(),
            merged_submissions: merged,
            epochs: 0,
            steps: 0,
            lr: f64::NAN,
            train_loss: None,
            seconds: 0.0,
            timed_out: false,
            error: None,
            check: None,
            published_cycle: None,
            replay_kept: 0,
            replay_bytes: 0,
        };
        let result = (|| -> Result<Ensemble> {
            let k = self.config.ensemble_size;
            let restart = self.config.strategy.mode == CycleMode::Restart || trainers.len() != k;
            let random = self.base.is_none() || self.config.strategy.init == InitSource::Random;
            let mut lrs: Vec<f64> = trainers
                .iter()
                .map(|t| {
                    if random && t.steps_done() < self.config.lr_warmup_steps {
                        self.config.train.lr
                    } else {
                        self.config.train.fine_tune_lr
                    }
                })
                .collect();
            lrs.resize(k, self.config.train.fine_tune_lr);
            if restart {
                trainers.clear();
                for (m, slot) in lrs.iter_mut().enumerate() {
                    let (t, lr) = self.new_trainer(m, cycle, &samples)?;
                    trainers.push(t);
                    *slot = lr;
                }
            }
            let budget = Duration::from_secs_f64(self.config.cycle_period_s);
            let mut members = Vec::with_capacity(k);
            for (m, t) in trainers.iter_mut().enumerate() {
                let deadline = start + budget.mul_f64((m + 1) as f64 / k as f64);
                let fit = t.fit(
                    &samples,
                    &priority,
                    self.config.n_adapt,
                    lrs[m],
                    Some(deadline),
                )?;
                if m == 0 {
                    report.lr = lrs[m];
                    report.epochs = fit.epoch_losses.len();
                    report.train_loss = fit.epoch_losses.last().copied();
                }
                report.steps += fit.steps;
                report.timed_out |= fit.timed_out;
                let note = format!("online {} cycle {cycle} member {m}", self.config.strategy);
                members.push(t.model(self.feature_names.clone(), samples.len(), &note)?);
            }
            Ok(Ensemble { members })
        })();
        match result {
            Ok(e) => match self.config.selection {
                ModelSelection::Prequential if self.estimator.latest().is_some() => {
                    *pending = Some((cycle, e));
                }
                _ => self.estimator.publish(e),
            },
            Err(e) => {
                trainers.clear();
                report.error = Some(e.to_string());
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        report
    }
}

/// Class-balanced log-loss of an ensemble's mean p(TR) on the labelled voxels of `samples`:
/// the mean of the TR voxels' mean `−ln p` and the NTR voxels' mean `−ln(1 − p)` (the one
/// present when a class is missing), with p clamped to `[1e-6, 1 − 1e-6]`. Returns the loss
/// and the TR and NTR counts.
fn balanced_log_loss(ensemble: &Ensemble, samples: &[&Sample]) -> Result<(f64, usize, usize)> {
    const EPS: f64 = 1e-6;
    let k = ensemble.members.len();
    if k == 0 {
        return Err(TravNetError::Empty { what: "ensemble" });
    }
    let (mut sum, mut n) = ([0.0f64; 2], [0usize; 2]);
    for chunk in samples.chunks(64) {
        let mut mean: Vec<Vec<f64>> = chunk.iter().map(|s| vec![0.0; s.len()]).collect();
        for m in &ensemble.members {
            for (acc, p) in mean.iter_mut().zip(m.predict_samples(chunk)?) {
                for (a, p) in acc.iter_mut().zip(p) {
                    *a += f64::from(p) / k as f64;
                }
            }
        }
        for (s, p) in chunk.iter().zip(&mean) {
            for ((&y, &m), &p) in s.labels.iter().zip(&s.mask).zip(p) {
                if !m {
                    continue;
                }
                let p = p.clamp(EPS, 1.0 - EPS);
                let class = usize::from(y >= 0.5);
                sum[class] -= if class == 1 { p.ln() } else { (1.0 - p).ln() };
                n[class] += 1;
            }
        }
    }
    let means: Vec<f64> = (0..2)
        .filter(|&c| n[c] > 0)
        .map(|c| sum[c] / n[c] as f64)
        .collect();
    let loss = means.iter().sum::<f64>() / means.len().max(1) as f64;
    Ok((loss, n[1], n[0]))
}
