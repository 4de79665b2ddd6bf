use std::time::Duration;

use trav_net::{
    Ensemble, ModelSelection, OnlineConfig, OnlineLearner, OnlineSample, Sample, StandardScaler,
    Strategy, TrainConfig, TrainableWeights, TravModel, TravNetConfig, TravNetError,
    default_cpu_device, train_offline,
};

use crate::common::synthetic_sample;

fn names() -> Vec<String> {
    vec!["indicator".into(), "noise".into()]
}

fn config(strategy: &str, k: usize) -> OnlineConfig {
    OnlineConfig {
        n_adapt: 3,
        cycle_period_s: 5.0,
        min_samples: 4,
        strategy: strategy.parse().unwrap(),
        ensemble_size: k,
        net: TravNetConfig::new()
            .with_in_features(2)
            .with_base_width(4)
            .with_convs_per_level(1),
        train: TrainConfig {
            lr: 1e-2,
            batch_size: 4,
            ..TrainConfig::default()
        },
        lr_warmup_steps: 0,
        refit_base_scaler: false,
        base_anchor: 0.0,
        base_distill: 0.0,
        base_trainable: TrainableWeights::All,
        selection: ModelSelection::Latest,
        selection_margin: 0.0,
        replay_capacity: 0,
        replay_budget_mb: 0.0,
    }
}

fn submission(ids: std::ops::Range<u64>, changed: bool) -> Vec<OnlineSample> {
    ids.map(|id| OnlineSample {
        id,
        sample: synthetic_sample(id, 6),
        changed,
    })
    .collect()
}

#[test]
fn strategies_parse_and_print() {
    for s in ["bm0-ca0", "bm0-ca1", "bm1-ca0", "bm1-ca1"] {
        assert_eq!(s.parse::<Strategy>().unwrap().to_string(), s);
    }
    let err = "bm2-ca0".parse::<Strategy>().unwrap_err();
    assert!(
        matches!(&err, TravNetError::InvalidConfig { field: "strategy", value, .. } if value == "\"bm2-ca0\""),
        "{err:?}"
    );
    // A base-model strategy without a base model.
    let err = OnlineLearner::spawn(config("bm1-ca0", 1), names(), None, &default_cpu_device())
        .unwrap_err();
    assert!(
        matches!(&err, TravNetError::InvalidConfig { field: "strategy", value, .. } if value == "\"bm1-ca0\""),
        "{err:?}"
    );
}

#[test]
fn learner_runs_cycles_merges_and_publishes_an_ensemble() {
    let device = default_cpu_device();
    let learner = OnlineLearner::spawn(config("bm0-ca1", 2), names(), None, &device).unwrap();
    let est = learner.estimator();
    assert!(est.latest().is_none());
    // Below min_samples: no cycle yet; the next submission is merged with it.
    learner.submit(submission(0..2, false)).unwrap();
    learner.submit(submission(2..6, false)).unwrap();
    assert!(learner.wait_for_cycles(1, Duration::from_secs(60)));
    let r = learner.poll();
    assert_eq!(r[0].samples, 6);
    assert_eq!(r[0].new_or_changed, 6);
    assert!(r[0].error.is_none(), "{:?}", r[0].error);
    let s = synthetic_sample(50, 6);
    let p = est.predict(&s.coords, &s.features).unwrap();
    assert_eq!(p.mean.len(), s.len());
    assert!(p.mean.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(p.variance.iter().all(|v| *v >= 0.0) && p.variance.iter().any(|v| *v > 0.0));
    // Re-submitting unchanged ids adds nothing new; one changed id and one new id are fresh.
    let mut next = submission(0..3, false);
    next[1].changed = true;
    next.extend(submission(6..7, false));
    learner.submit(next).unwrap();
    assert!(learner.wait_for_cycles(2, Duration::from_secs(60)));
    let r = learner.poll();
    let last = r.last().unwrap();
    assert_eq!((last.samples, last.new_or_changed), (7, 2));
    // Without a warm-up, a continuing cycle fine-tunes (the paper's schedule).
    assert_eq!(last.lr, TrainConfig::default().fine_tune_lr);
    // Bad input is rejected at submit time.
    let mut bad = submission(9..10, true);
    bad[0].sample.features[0] = f32::NAN;
    assert!(matches!(
        learner.submit(bad),
        Err(TravNetError::NonFinite { .. })
    ));
    learner.shutdown().unwrap();
}

/// A bounded replay set: every cycle trains on what it keeps plus the new arrivals, keeps at
/// most its capacity, and reports the bytes of what it trained on.
#[test]
fn a_full_replay_set_stays_at_its_capacity_and_trains_on_every_arrival() {
    let device = default_cpu_device();
    let cfg = OnlineConfig {
        replay_capacity: 8,
        ..config("bm0-ca1", 1)
    };
    let learner = OnlineLearner::spawn(cfg, names(), None, &device).unwrap();
    let bytes_of = |n: usize| n * synthetic_sample(0, 6).heap_bytes();
    let mut kept = 0;
    for c in 0..4u64 {
        learner.submit(submission(6 * c..6 * c + 6, false)).unwrap();
        assert!(learner.wait_for_cycles(c as usize + 1, Duration::from_secs(60)));
        let r = learner.poll();
        let last = r.last().unwrap();
        assert!(last.error.is_none(), "{:?}", last.error);
        // Trained on: the kept samples and the six arrivals (some may have displaced kept
        // ones, which stay for this cycle).
        assert_eq!(last.new_or_changed, 6);
        assert_eq!(last.samples, kept + 6, "cycle {c}");
        assert_eq!(last.replay_bytes, bytes_of(last.samples));
        kept = last.replay_kept;
        assert_eq!(kept, (6 * (c as usize + 1)).min(8));
    }
    learner.shutdown().unwrap();
}

/// A byte budget below the capacity: the learner keeps what fits (five cubes), still trains
/// on every arrival.
#[test]
fn a_replay_budget_in_bytes_keeps_what_fits() {
    let device = default_cpu_device();
    let bytes = synthetic_sample(0, 6).heap_bytes();
    let cfg = OnlineConfig {
        replay_capacity: 8,
        replay_budget_mb: (5 * bytes) as f64 / 1e6,
        ..config("bm0-ca1", 1)
    };
    let learner = OnlineLearner::spawn(cfg, names(), None, &device).unwrap();
    let mut kept = 0;
    for c in 0..3u64 {
        learner.submit(submission(6 * c..6 * c + 6, false)).unwrap();
        assert!(learner.wait_for_cycles(c as usize + 1, Duration::from_secs(60)));
        let r = learner.poll();
        let last = r.last().unwrap();
        assert!(last.error.is_none(), "{:?}", last.error);
        assert_eq!(last.samples, kept + 6, "cycle {c}");
        kept = last.replay_kept;
        assert_eq!(kept, 5, "cycle {c}");
    }
    learner.shutdown().unwrap();
}

#[test]
fn base_model_is_published_before_the_first_cycle() {
    let device = default_cpu_device();
    let cfg = config("bm1-ca0", 1);
    let base = TravModel::untrained(cfg.net.clone(), names(), &device).unwrap();
    let wrong = vec!["a".to_string(), "b".to_string()];
    assert!(matches!(
        OnlineLearner::spawn(cfg.clone(), wrong, Some(base.clone()), &device),
        Err(TravNetError::FeatureSetMismatch { .. })
    ));
    let learner = OnlineLearner::spawn(cfg, names(), Some(base), &device).unwrap();
    assert!(learner.latest().is_some());
    learner.submit(submission(0..4, false)).unwrap();
    assert!(learner.wait_for_cycles(1, Duration::from_secs(60)));
    assert!(learner.poll()[0].error.is_none());
}

#[test]
fn a_random_model_keeps_the_full_rate_until_its_warm_up_steps_are_done() {
    let device = default_cpu_device();
    // 6 samples in batches of 4: 2 steps per epoch, at most 3 epochs per cycle.
    let run = |warmup: usize| -> Vec<f64> {
        let cfg = OnlineConfig {
            lr_warmup_steps: warmup,
            ..config("bm0-ca1", 1)
        };
        let learner = OnlineLearner::spawn(cfg, names(), None, &device).unwrap();
        let mut lrs = Vec::new();
        for c in 0..3 {
            learner.submit(submission(0..6, c > 0)).unwrap();
            assert!(learner.wait_for_cycles(c + 1, Duration::from_secs(60)));
            lrs.extend(learner.poll().iter().map(|r| r.lr));
        }
        learner.shutdown().unwrap();
        lrs
    };
    let (lr, ft) = (1e-2, TrainConfig::default().fine_tune_lr);
    // A warm-up longer than the run: every cycle at the full rate.
    assert_eq!(run(1000), vec![lr, lr, lr]);
    // No warm-up: the first cycle (a new model) at the full rate, then fine-tuning.
    assert_eq!(run(0), vec![lr, ft, ft]);
    // One step of warm-up: done within the first cycle, so the second fine-tunes.
    assert_eq!(run(1), vec![lr, ft, ft]);
}

#[test]
fn a_base_model_keeps_or_refits_its_scaler_as_configured() {
    let device = default_cpu_device();
    let cfg = config("bm1-ca1", 1);
    // A base whose scaler is far from the data's.
    let mut base = TravModel::untrained(cfg.net.clone(), names(), &device).unwrap();
    base.scaler = StandardScaler {
        mean: vec![5.0, -3.0],
        std: vec![2.0, 0.5],
    };
    let data = submission(0..4, false);
    let expected = StandardScaler::fit(data.iter().map(|s| &s.sample), 2).unwrap();
    assert_ne!(expected, base.scaler);
    for refit in [false, true] {
        let cfg = OnlineConfig {
            refit_base_scaler: refit,
            ..cfg.clone()
        };
        let learner = OnlineLearner::spawn(cfg, names(), Some(base.clone()), &device).unwrap();
        learner.submit(data.clone()).unwrap();
        assert!(learner.wait_for_cycles(1, Duration::from_secs(60)));
        assert!(learner.poll()[0].error.is_none());
        let published = learner.latest().unwrap();
        let scaler = &published.members[0].scaler;
        if refit {
            assert_eq!(scaler, &expected);
        } else {
            assert_eq!(scaler, &base.scaler);
        }
        learner.shutdown().unwrap();
    }
}

/// `sample` with every label inverted (TR ↔ NTR).
fn inverted(mut s: OnlineSample) -> OnlineSample {
    for y in &mut s.sample.labels {
        *y = 1.0 - *y;
    }
    s
}

/// The class-balanced log-loss written out from its definition, voxel by voxel.
fn balanced_log_loss(model: &Ensemble, samples: &[&Sample]) -> f64 {
    let (mut sum, mut n) = ([0.0f64; 2], [0usize; 2]);
    for s in samples {
        let p = model.predict(&s.coords, &s.features).unwrap().mean;
        for i in 0..s.len() {
            if s.mask[i] {
                let p = f64::from(p[i]).clamp(1e-6, 1.0 - 1e-6);
                let c = usize::from(s.labels[i] >= 0.5);
                sum[c] -= if c == 1 { p.ln() } else { (1.0 - p).ln() };
                n[c] += 1;
            }
        }
    }
    assert!(n[0] > 0 && n[1] > 0);
    0.5 * (sum[0] / n[0] as f64 + sum[1] / n[1] as f64)
}

fn same_predictions(a: &Ensemble, b: &Ensemble, s: &Sample) -> bool {
    a.predict(&s.coords, &s.features).unwrap() == b.predict(&s.coords, &s.features).unwrap()
}

/// Prequential selection: a cycle's model is published only when it is no worse than the
/// published one on samples neither has trained on. A base model that knows the labels stays
/// published while the learner trains on inverted labels and the new samples are correct;
/// when the new samples are inverted too, the adapted model wins and replaces it.
#[test]
fn a_held_back_model_is_published_only_when_it_is_no_worse_on_unseen_samples() {
    let device = default_cpu_device();
    let mut cfg = config("bm1-ca1", 1);
    cfg.selection = ModelSelection::Prequential;
    cfg.train.fine_tune_lr = 1e-2;
    let train: Vec<Sample> = (100..108).map(|i| synthetic_sample(i, 6)).collect();
    let offline = TrainConfig {
        epochs: 30,
        patience: 30,
        ..cfg.train.clone()
    };
    let (base, _) = train_offline(&train, names(), &cfg.net, &offline, &device).unwrap();
    let base_only = Ensemble {
        members: vec![base.clone()],
    };
    let probe = synthetic_sample(999, 6);
    let learner = OnlineLearner::spawn(cfg, names(), Some(base), &device).unwrap();

    // Cycle 0 trains on inverted labels; its model is held back, the base stays published.
    let wrong: Vec<OnlineSample> = submission(0..6, false).into_iter().map(inverted).collect();
    learner.submit(wrong).unwrap();
    assert!(learner.wait_for_cycles(1, Duration::from_secs(60)));
    let r = learner.poll();
    assert!(r[0].error.is_none() && r[0].check.is_none(), "{:?}", r[0]);
    assert!(same_predictions(
        &learner.latest().unwrap(),
        &base_only,
        &probe
    ));

    // Cycle 1 starts with new, correctly labelled samples: the held-back model is worse on
    // them than the base and is not published.
    let right = submission(6..10, false);
    let right_refs: Vec<&Sample> = right.iter().map(|s| &s.sample).collect();
    let base_loss = balanced_log_loss(&base_only, &right_refs);
    learner.submit(right.clone()).unwrap();
    assert!(learner.wait_for_cycles(2, Duration::from_secs(60)));
    let r = learner.poll();
    let check = r[0].check.clone().expect("a held-back model was checked");
    assert_eq!((check.candidate_cycle, check.samples), (0, 4));
    let labelled = |class: f32| -> usize {
        right_refs
            .iter()
            .map(|s| {
                s.labels
                    .iter()
                    .zip(&s.mask)
                    .filter(|(y, m)| **m && **y == class)
                    .count()
            })
            .sum()
    };
    assert_eq!((check.tr, check.ntr), (labelled(1.0), labelled(0.0)));
    assert!(
        (check.published_loss - base_loss).abs() < 1e-5,
        "{check:?} vs {base_loss}"
    );
    assert!(check.candidate_loss > check.published_loss, "{check:?}");
    assert!(!check.accepted);
    assert!(same_predictions(
        &learner.latest().unwrap(),
        &base_only,
        &probe
    ));

    // Cycle 2 starts with new inverted samples: the adapted model now beats the base there.
    let wrong: Vec<OnlineSample> = submission(10..14, false)
        .into_iter()
        .map(inverted)
        .collect();
    learner.submit(wrong).unwrap();
    assert!(learner.wait_for_cycles(3, Duration::from_secs(60)));
    let check = learner.poll()[0].check.clone().expect("checked");
    assert_eq!(check.candidate_cycle, 1);
    assert!(
        check.accepted && check.candidate_loss <= check.published_loss,
        "{check:?}"
    );
    assert!(!same_predictions(
        &learner.latest().unwrap(),
        &base_only,
        &probe
    ));
    learner.shutdown().unwrap();
}

#[test]
fn a_negative_selection_margin_is_refused() {
    let config = OnlineConfig {
        selection_margin: -0.1,
        ..OnlineConfig::default()
    };
    assert!(matches!(
        config.validate(),
        Err(TravNetError::InvalidConfig {
            field: "selection_margin",
            ..
        })
    ));
}

mod anchor {
    use burn::tensor::Tensor;
    use trav_net::{
        OnlineConfig, Sample, StandardScaler, TrainConfig, Trainer, TravNetConfig, TravNetError,
        TravUNet, default_cpu_device,
    };

    use crate::common::synthetic_sample;

    fn flat<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_into_vec::<f32>().unwrap()
    }

    /// The convolution and head weights of a network (no batch-norm statistics, which
    /// training moves whatever the loss).
    fn conv_weights(net: &TravUNet) -> Vec<f32> {
        let mut w = flat(net.stem.conv.weight.val());
        for c in &net.enc0 {
            w.extend(flat(c.conv.weight.val()));
        }
        for d in &net.down {
            w.extend(flat(d.conv.weight.val()));
            for c in &d.convs {
                w.extend(flat(c.conv.weight.val()));
            }
        }
        for u in &net.up {
            w.extend(flat(u.conv.weight.val()));
            for c in &u.convs {
                w.extend(flat(c.conv.weight.val()));
            }
        }
        w.extend(flat(net.head_weight.val()));
        w
    }

    fn weights_of(t: &Trainer) -> Vec<f32> {
        let m = t
            .model(vec!["indicator".into(), "noise".into()], 0, "")
            .unwrap();
        conv_weights(&m.net)
    }

    fn trainer(seed: u64) -> (Trainer, Vec<Sample>) {
        let device = default_cpu_device();
        let net = TravNetConfig::new()
            .with_in_features(2)
            .with_base_width(4)
            .with_convs_per_level(1)
            .with_seed(seed);
        let samples: Vec<Sample> = (0..6).map(|i| synthetic_sample(i, 10)).collect();
        let scaler = StandardScaler::fit(samples.iter(), 2).unwrap();
        let train = TrainConfig {
            batch_size: 3,
            seed: 1,
            ..TrainConfig::default()
        };
        let t = Trainer::new(net.try_init(&device).unwrap(), net, scaler, train, &device).unwrap();
        (t, samples)
    }

    fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum()
    }

    /// L2-SP against its definition: anchored at the current weights the penalty is zero, so
    /// the first step's loss is the plain one; a strong anchor keeps the weights far closer to
    /// the anchor than plain training does over the same steps; weight 0 is plain training.
    #[test]
    fn an_anchor_keeps_fine_tuning_near_the_base_weights() {
        let (mut plain, samples) = trainer(3);
        let (mut zero, _) = trainer(3);
        let (mut strong, _) = trainer(3);
        zero.anchor(0.0).unwrap();
        strong.anchor(1e4).unwrap();
        let base = weights_of(&plain);
        assert_eq!(base, weights_of(&strong));
        let refs: Vec<&Sample> = samples.iter().collect();
        let lr = 1e-2;
        for step in 0..30 {
            let batch = &refs[(step % 2) * 3..(step % 2) * 3 + 3];
            let a = plain.step(batch, lr).unwrap().unwrap();
            let b = zero.step(batch, lr).unwrap().unwrap();
            let c = strong.step(batch, lr).unwrap().unwrap();
            assert_eq!(a, b, "anchor 0 is plain training (step {step})");
            if step == 0 {
                // w = w0: the penalty and its gradient are zero before the first update.
                assert!((a - c).abs() < 1e-6, "first step: {a} vs {c}");
            }
        }
        let moved_plain = squared_distance(&weights_of(&plain), &base);
        let moved_strong = squared_distance(&weights_of(&strong), &base);
        assert!(moved_plain > 0.0);
        assert!(
            moved_strong < 0.1 * moved_plain,
            "anchored {moved_strong} vs plain {moved_plain}"
        );
    }

    /// Mean |p − q| over the unlabelled voxels of `samples`, `p` and `q` the two models' p(TR).
    fn unlabelled_gap(
        p: &trav_net::TravModel,
        q: &trav_net::TravModel,
        samples: &[&Sample],
    ) -> f64 {
        let (pp, qq) = (
            p.predict_samples(samples).unwrap(),
            q.predict_samples(samples).unwrap(),
        );
        let (mut sum, mut n) = (0.0, 0usize);
        for (s, (ps, qs)) in samples.iter().zip(pp.iter().zip(&qq)) {
            for (i, m) in s.mask.iter().enumerate() {
                if !m {
                    sum += f64::from((ps[i] - qs[i]).abs());
                    n += 1;
                }
            }
        }
        assert!(n > 50, "{n} unlabelled voxels");
        sum / n as f64
    }

    /// Distillation into the unlabelled voxels: weight 0 (or no teacher) is plain training
    /// step for step; the reported loss is the data term (equal to plain training's before the
    /// first update); a strong weight keeps the unlabelled voxels' p(TR) near the teacher's
    /// while plain training moves them with the labels.
    #[test]
    fn distillation_keeps_the_teachers_judgement_where_there_are_no_labels() {
        let names = || vec!["indicator".to_string(), "noise".to_string()];
        let (mut plain, samples) = trainer(3);
        let (mut zero, _) = trainer(3);
        let (mut distilled, _) = trainer(3);
        let teacher = plain.model(names(), 0, "").unwrap();
        zero.distill_from(Some(teacher.clone()), 0.0).unwrap();
        distilled.distill_from(Some(teacher.clone()), 20.0).unwrap();
        let refs: Vec<&Sample> = samples.iter().collect();
        for step in 0..30 {
            let batch = &refs[(step % 2) * 3..(step % 2) * 3 + 3];
            let a = plain.step(batch, 1e-2).unwrap().unwrap();
            let b = zero.step(batch, 1e-2).unwrap().unwrap();
            let c = distilled.step(batch, 1e-2).unwrap().unwrap();
            assert_eq!(a, b, "weight 0 is plain training (step {step})");
            if step == 0 {
                assert_eq!(a, c, "the reported loss is the data term");
            }
        }
        let gap_plain = unlabelled_gap(&plain.model(names(), 0, "").unwrap(), &teacher, &refs);
        let gap = unlabelled_gap(&distilled.model(names(), 0, "").unwrap(), &teacher, &refs);
        assert!(
            gap_plain > 0.05,
            "plain training moved the unlabelled voxels: {gap_plain}"
        );
        assert!(
            gap < 0.5 * gap_plain,
            "distilled {gap} vs plain {gap_plain}"
        );
        // A teacher of another width is refused; a negative weight too.
        let wide = TravNetConfig::new().with_in_features(3).with_base_width(4);
        let other = trav_net::TravModel::untrained(
            wide,
            vec!["a".into(), "b".into(), "c".into()],
            &default_cpu_device(),
        )
        .unwrap();
        assert!(matches!(
            distilled.distill_from(Some(other), 1.0),
            Err(TravNetError::FeatureWidth {
                expected: 2,
                actual: 3
            })
        ));
        assert!(matches!(
            distilled.distill_from(Some(teacher), -1.0),
            Err(TravNetError::InvalidConfig {
                field: "distill_weight",
                ..
            })
        ));
    }

    /// The masked loss with soft targets (what distillation trains on) against the
    /// cross-entropy written out: `−w · mean(q ln σ(z) + (1 − q) ln(1 − σ(z)))`.
    #[test]
    fn the_masked_loss_with_soft_targets_is_the_cross_entropy() {
        let z = [-3.0f32, -0.5, 0.0, 0.7, 2.5, 8.0];
        let q = [0.1f32, 0.9, 0.5, 0.3, 1.0, 0.05];
        let mask = [true, true, false, true, true, true];
        let logits = Tensor::<2>::from_data(
            burn::tensor::TensorData::new(z.to_vec(), [6, 1]),
            &default_cpu_device(),
        );
        // Equal class weights: the soft target's class does not matter.
        let loss = trav_net::masked_bce_loss(logits, &q, &mask, 0.7, 0.7).unwrap();
        let got = f64::from(flat(loss)[0]);
        let sigmoid = |z: f64| 1.0 / (1.0 + (-z).exp());
        let (mut sum, mut n) = (0.0, 0.0);
        for i in (0..6).filter(|&i| mask[i]) {
            let (p, q) = (sigmoid(f64::from(z[i])), f64::from(q[i]));
            sum -= q * p.ln() + (1.0 - q) * (1.0 - p).ln();
            n += 1.0;
        }
        let want = 0.7 * sum / n;
        assert!((got - want).abs() < 1e-5 * want, "{got} vs {want}");
    }

    /// Encoder, decoder and head weights of a trainer's network.
    fn parts(t: &Trainer) -> [Vec<f32>; 3] {
        let m = t
            .model(vec!["indicator".into(), "noise".into()], 0, "")
            .unwrap();
        let net = &m.net;
        let mut encoder = flat(net.stem.conv.weight.val());
        for c in &net.enc0 {
            encoder.extend(flat(c.conv.weight.val()));
        }
        for d in &net.down {
            encoder.extend(flat(d.conv.weight.val()));
            for c in &d.convs {
                encoder.extend(flat(c.conv.weight.val()));
            }
        }
        let mut decoder = Vec::new();
        for u in &net.up {
            decoder.extend(flat(u.conv.weight.val()));
            for c in &u.convs {
                decoder.extend(flat(c.conv.weight.val()));
            }
        }
        let mut head = flat(net.head_weight.val());
        head.extend(flat(net.head_bias.val()));
        [encoder, decoder, head]
    }

    /// `train_only` moves exactly the chosen part: the other weights keep their values
    /// bit for bit over several steps, the chosen ones change.
    #[test]
    fn only_the_chosen_part_of_the_network_trains() {
        use trav_net::TrainableWeights::{All, Decoder, Head};
        for (part, moves) in [
            (All, [true, true, true]),
            (Decoder, [false, true, true]),
            (Head, [false, false, true]),
        ] {
            let (mut t, samples) = trainer(3);
            t.train_only(part).unwrap();
            let before = parts(&t);
            let refs: Vec<&Sample> = samples.iter().collect();
            for step in 0..6 {
                let batch = &refs[(step % 2) * 3..(step % 2) * 3 + 3];
                assert!(t.step(batch, 1e-2).unwrap().is_some());
            }
            let after = parts(&t);
            for (i, name) in ["encoder", "decoder", "head"].iter().enumerate() {
                assert_eq!(before[i] != after[i], moves[i], "{part:?}: {name}");
            }
        }
    }

    #[test]
    fn a_negative_anchor_is_refused() {
        let (mut t, _) = trainer(3);
        assert!(matches!(
            t.anchor(-1.0),
            Err(TravNetError::InvalidConfig {
                field: "anchor_weight",
                ..
            })
        ));
        let config = OnlineConfig {
            base_anchor: f32::NAN,
            ..OnlineConfig::default()
        };
        assert!(matches!(
            config.validate(),
            Err(TravNetError::InvalidConfig {
                field: "base_anchor",
                ..
            })
        ));
        let config = OnlineConfig {
            base_distill: -0.5,
            ..OnlineConfig::default()
        };
        assert!(matches!(
            config.validate(),
            Err(TravNetError::InvalidConfig {
                field: "base_distill",
                ..
            })
        ));
    }
}
