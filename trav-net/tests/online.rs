use std::time::Duration;

use trav_net::{
    OnlineConfig, OnlineLearner, OnlineSample, StandardScaler, Strategy, TrainConfig, TravModel,
    TravNetConfig, TravNetError, default_cpu_device,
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
    }
}
