use trav_net::{
    AugmentConfig, Sample, TrainConfig, TravModel, TravNetConfig, TravNetError, cross_validate,
    default_cpu_device, kfold_indices, train_offline,
};

use crate::common::synthetic_sample;

fn names() -> Vec<String> {
    vec!["indicator".into(), "noise".into()]
}

fn small_net() -> TravNetConfig {
    TravNetConfig::new()
        .with_in_features(2)
        .with_base_width(4)
        .with_convs_per_level(1)
        .with_seed(7)
}

fn fast_train() -> TrainConfig {
    TrainConfig {
        lr: 1e-2,
        batch_size: 4,
        epochs: 25,
        patience: 3,
        augment: AugmentConfig::default(),
        seed: 3,
        ..TrainConfig::default()
    }
}

#[test]
fn unet_learns_a_separable_task() {
    let device = default_cpu_device();
    let train: Vec<Sample> = (0..12).map(|i| synthetic_sample(i, 12)).collect();
    let test: Vec<Sample> = (100..104).map(|i| synthetic_sample(i, 12)).collect();
    let t0 = std::time::Instant::now();
    let (model, report) =
        train_offline(&train, names(), &small_net(), &fast_train(), &device).unwrap();
    let first = report.epoch_losses[0];
    let last = *report.epoch_losses.last().unwrap();
    assert!(last < 0.5 * first, "loss falls: {:?}", report.epoch_losses);
    let refs: Vec<&Sample> = test.iter().collect();
    let scores = model.evaluate(&refs, 0.5).unwrap();
    assert!(
        scores.mcc > 0.9,
        "mcc {} ({:?}), took {:?}",
        scores.mcc,
        scores.confusion,
        t0.elapsed()
    );
    assert!(scores.f1 > 0.9);
}

#[test]
fn checkpoint_round_trip_is_bit_exact_and_checks_features() {
    let device = default_cpu_device();
    let train: Vec<Sample> = (0..4).map(|i| synthetic_sample(i, 8)).collect();
    let cfg = TrainConfig {
        epochs: 2,
        ..fast_train()
    };
    let (model, _) = train_offline(&train, names(), &small_net(), &cfg, &device).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model");
    model.save(&path).unwrap();
    model.save(&path).unwrap(); // replacing an existing checkpoint works
    let loaded = TravModel::load_for_features(&path, &device, &names()).unwrap();
    assert_eq!(loaded.config, model.config);
    assert_eq!(loaded.scaler, model.scaler);
    assert_eq!(loaded.metadata, model.metadata);
    let s = &train[0];
    let a = model.predict(&s.coords, &s.features).unwrap();
    let b = loaded.predict(&s.coords, &s.features).unwrap();
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
        "bit-exact predictions"
    );
    // The same checkpoint from its files' bytes (an embedded model) predicts the same bits.
    let manifest = std::fs::read(path.join("checkpoint.json")).unwrap();
    let weights = std::fs::read(path.join("weights.bpk")).unwrap();
    let embedded = TravModel::from_bytes(&manifest, weights.clone(), "embedded", &device).unwrap();
    assert_eq!(embedded.config, model.config);
    assert_eq!(embedded.scaler, model.scaler);
    let c = embedded.predict(&s.coords, &s.features).unwrap();
    assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    let mut flipped = weights.clone();
    let at = flipped.len() / 3;
    flipped[at] ^= 0x01;
    match TravModel::from_bytes(&manifest, flipped, "embedded", &device) {
        Err(TravNetError::Checkpoint { path, .. }) => {
            assert_eq!(path, std::path::Path::new("embedded/weights.bpk"))
        }
        other => panic!("a flipped weight byte: {:?}", other.map(|_| ())),
    }
    match TravModel::from_bytes(
        &manifest[..manifest.len() / 2],
        weights,
        "embedded",
        &device,
    ) {
        Err(TravNetError::Checkpoint { path, .. }) => {
            assert_eq!(path, std::path::Path::new("embedded/checkpoint.json"))
        }
        other => panic!("half a manifest: {:?}", other.map(|_| ())),
    }

    let other = vec!["indicator".to_string(), "other".to_string()];
    assert!(matches!(
        TravModel::load_for_features(&path, &device, &other),
        Err(TravNetError::FeatureSetMismatch { .. })
    ));

    // Corrupt weights: flipped bytes and truncation are errors, not panics.
    let w = path.join("weights.bpk");
    let mut bytes = std::fs::read(&w).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&w, &bytes).unwrap();
    assert!(matches!(
        TravModel::load(&path, &device),
        Err(TravNetError::Checkpoint { .. })
    ));
    std::fs::write(&w, &bytes[..10]).unwrap();
    assert!(matches!(
        TravModel::load(&path, &device),
        Err(TravNetError::Checkpoint { .. })
    ));
    std::fs::write(path.join("checkpoint.json"), b"{ not json").unwrap();
    assert!(matches!(
        TravModel::load(&path, &device),
        Err(TravNetError::Checkpoint { .. })
    ));
    assert!(matches!(
        TravModel::load(dir.path().join("missing"), &device),
        Err(TravNetError::Checkpoint { .. })
    ));
}

#[test]
fn untrained_model_round_trips() {
    let device = default_cpu_device();
    let model = TravModel::untrained(small_net(), names(), &device).unwrap();
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path().join("m")).unwrap();
    let loaded = TravModel::load(dir.path().join("m"), &device).unwrap();
    assert_eq!(loaded.metadata.train_loss, None);
    let s = synthetic_sample(2, 5);
    assert_eq!(
        model.predict(&s.coords, &s.features).unwrap(),
        loaded.predict(&s.coords, &s.features).unwrap()
    );
}

#[test]
fn bad_inputs_are_errors() {
    let device = default_cpu_device();
    let model = TravModel::untrained(small_net(), names(), &device).unwrap();
    let s = synthetic_sample(1, 6);
    // Width mismatch.
    assert!(matches!(
        model.predict(&s.coords, &s.features[..s.features.len() - 1]),
        Err(TravNetError::FeatureWidth { .. })
    ));
    // Empty map and empty batch.
    assert!(matches!(
        model.predict(&[], &[]),
        Err(TravNetError::Empty { .. })
    ));
    assert!(matches!(
        model.predict_samples(&[]),
        Err(TravNetError::Empty { .. })
    ));
    assert!(matches!(
        train_offline(&[], names(), &small_net(), &fast_train(), &device),
        Err(TravNetError::Empty { .. })
    ));
    // NaN features.
    let mut bad = s.clone();
    bad.features[3] = f32::NAN;
    assert!(matches!(
        model.predict(&bad.coords, &bad.features),
        Err(TravNetError::NonFinite {
            voxel: 1,
            feature: 1
        })
    ));
    assert!(matches!(
        train_offline(&[bad], names(), &small_net(), &fast_train(), &device),
        Err(TravNetError::NonFinite { .. })
    ));
    // Duplicate voxel.
    let mut dup = s.clone();
    dup.coords[1] = dup.coords[0];
    assert!(matches!(
        model.predict(&dup.coords, &dup.features),
        Err(TravNetError::DuplicateCoord { .. })
    ));
    // Sample width mismatch.
    let mut wide = s;
    wide.n_features = 3;
    assert!(matches!(
        train_offline(&[wide], names(), &small_net(), &fast_train(), &device),
        Err(TravNetError::FeatureWidth { .. })
    ));
    // Feature names of the wrong count.
    assert!(TravModel::untrained(small_net(), vec!["a".into()], &device).is_err());
}

/// Checks one `kfold_indices(n, k, seed)` split against the definition of a k-fold split.
fn check_kfold(n: usize, k: usize, seed: u64) {
    let folds = kfold_indices(n, k, seed).unwrap();
    assert_eq!(
        folds.len(),
        k,
        "n {n}, k {k}: one (train, held-out) pair per fold"
    );
    // Every index is held out exactly once: the held-out parts are pairwise disjoint and
    // their union is exactly 0..n.
    let mut held_out_count = vec![0usize; n];
    for (_, test) in &folds {
        for &i in test {
            assert!(i < n, "n {n}, k {k}: index {i} out of range");
            held_out_count[i] += 1;
        }
    }
    assert!(
        held_out_count.iter().all(|&c| c == 1),
        "n {n}, k {k}, seed {seed}: held-out counts {held_out_count:?}"
    );
    // Balanced: every held-out part has floor(n / k) or ceil(n / k) items, so sizes differ by
    // at most one (the sum is n by the count above).
    let (small, large) = (n / k, n.div_ceil(k));
    for (f, (_, test)) in folds.iter().enumerate() {
        assert!(
            test.len() == small || test.len() == large,
            "n {n}, k {k}: fold {f} holds out {} (expected {small} or {large})",
            test.len()
        );
    }
    // Each fold's training part is exactly the complement of its held-out part.
    for (f, (train, test)) in folds.iter().enumerate() {
        let mut in_test = vec![false; n];
        for &i in test {
            in_test[i] = true;
        }
        let mut want: Vec<usize> = (0..n).filter(|&i| !in_test[i]).collect();
        let mut got = train.clone();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want, "n {n}, k {k}: fold {f} trains on the complement");
    }
    // Seeded: the same seed gives the same split.
    assert_eq!(kfold_indices(n, k, seed).unwrap(), folds);
}

#[test]
fn kfold_held_out_parts_partition_the_data_and_train_on_the_rest() {
    for (n, k, seed) in [
        (6, 3, 3),
        (7, 3, 0),
        (23, 10, 1),
        (10, 4, 5),
        (9, 9, 2),
        (100, 7, 11),
        (2, 2, 0),
    ] {
        check_kfold(n, k, seed);
    }
    // The shuffle depends on the seed (100 items: equal splits are vanishingly unlikely).
    assert_ne!(
        kfold_indices(100, 4, 1).unwrap(),
        kfold_indices(100, 4, 2).unwrap()
    );
    // Impossible splits are errors.
    for (n, k) in [(5, 1), (5, 0), (3, 4), (0, 2)] {
        let err = kfold_indices(n, k, 0).unwrap_err();
        assert!(
            matches!(&err, TravNetError::InvalidConfig { field: "k", value, .. } if *value == k.to_string()),
            "n {n}, k {k}: {err:?}"
        );
    }
}

#[test]
fn cross_validation_scores_every_sample_once_on_its_held_out_fold() {
    let device = default_cpu_device();
    // Cubes of different sizes, so each sample has its own number of labelled voxels.
    let samples: Vec<Sample> = (0..7).map(|i| synthetic_sample(i, 4 + i as i32)).collect();
    let labelled: Vec<u64> = samples.iter().map(|s| s.labelled() as u64).collect();
    let cfg = TrainConfig {
        epochs: 1,
        ..fast_train()
    };
    let folds = cross_validate(&samples, 3, &names(), &small_net(), &cfg, &device).unwrap();
    assert_eq!(folds.len(), 3);
    assert_eq!(
        folds.iter().map(|f| f.fold).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
    // The held-out parts partition the samples: the folds score every labelled voxel once.
    let scored: u64 = folds.iter().map(|f| f.scores.n).sum();
    assert_eq!(scored, labelled.iter().sum::<u64>());
    // Each fold scores exactly the samples the seeded split holds out.
    let split = kfold_indices(samples.len(), 3, cfg.seed).unwrap();
    for (f, (_, test)) in folds.iter().zip(&split) {
        let want: u64 = test.iter().map(|&i| labelled[i]).sum();
        assert_eq!(f.scores.n, want, "fold {}", f.fold);
        assert_eq!(f.scores.confusion.total(), want, "fold {}", f.fold);
    }
    assert!(matches!(
        cross_validate(&samples, 8, &names(), &small_net(), &cfg, &device),
        Err(TravNetError::InvalidConfig { field: "k", .. })
    ));
}

/// Every float tensor of a module (parameters and batch-norm running statistics), in visit
/// order, as f64.
fn weights(net: &trav_net::TravUNet) -> Vec<Vec<f64>> {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::Tensor;
    struct V(Vec<Vec<f64>>);
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let v: Vec<f32> = p.val().into_data().convert::<f32>().try_into_vec().unwrap();
            self.0.push(v.into_iter().map(f64::from).collect());
        }
    }
    let mut v = V(Vec::new());
    net.visit(&mut v);
    v.0
}

/// A trainer of the small net (same initial weights and seeds every call) on `refs`' scaler.
fn twin_trainer(refs: &[&Sample], cfg: TrainConfig) -> trav_net::Trainer {
    let device = default_cpu_device();
    let net_cfg = small_net();
    let scaler = trav_net::StandardScaler::fit(refs.iter().copied(), 2).unwrap();
    trav_net::Trainer::new(
        net_cfg.try_init(&device).unwrap(),
        net_cfg,
        scaler,
        cfg,
        &device,
    )
    .unwrap()
}

#[test]
fn ema_model_is_the_moving_average_of_the_raw_weights() {
    let data: Vec<Sample> = (0..6).map(|i| synthetic_sample(i, 8)).collect();
    let refs: Vec<&Sample> = data.iter().collect();
    let decay = 0.8;
    let trainer = |ema_decay: f64| {
        let cfg = TrainConfig {
            ema_decay,
            ..fast_train()
        };
        twin_trainer(&refs, cfg)
    };
    // Same seeds and data: the raw trainer follows the averaging trainer's raw weights.
    let (mut raw, mut avg) = (trainer(0.0), trainer(decay));
    let mut expected: Option<Vec<Vec<f64>>> = None;
    for n in 0..6 {
        let batch = &refs[(n % 3) * 2..(n % 3) * 2 + 2];
        raw.step(batch, 1e-2).unwrap();
        avg.step(batch, 1e-2).unwrap();
        let w = weights(&raw.model(names(), 6, "").unwrap().net);
        let keep = decay.min((1.0 + n as f64) / (10.0 + n as f64));
        expected = Some(match expected {
            None => w.clone(),
            Some(e) => e
                .iter()
                .zip(&w)
                .map(|(a, b)| {
                    a.iter()
                        .zip(b)
                        .map(|(x, y)| keep * x + (1.0 - keep) * y)
                        .collect()
                })
                .collect(),
        });
        let got = weights(&avg.model(names(), 6, "").unwrap().net);
        let want = expected.as_ref().unwrap();
        assert_eq!(got.len(), want.len());
        let mut moved = false;
        for (ti, (g, e)) in got.iter().zip(want).enumerate() {
            for (a, b) in g.iter().zip(e) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "step {n}, tensor {ti} of {} (len {}): {a} vs {b}",
                    got.len(),
                    g.len()
                );
            }
        }
        for (g, r) in got.iter().zip(&w) {
            moved |= g.iter().zip(r).any(|(a, b)| (a - b).abs() > 1e-6);
        }
        // After the first step the average differs from the raw weights.
        assert_eq!(moved, n > 0, "step {n}");
    }
}

#[test]
fn swa_model_is_the_mean_of_the_raw_weights_after_the_start_step() {
    let data: Vec<Sample> = (0..6).map(|i| synthetic_sample(i, 8)).collect();
    let refs: Vec<&Sample> = data.iter().collect();
    let start = 2;
    let trainer = |swa_start_steps: Option<usize>| {
        let cfg = TrainConfig {
            swa_start_steps,
            ..fast_train()
        };
        twin_trainer(&refs, cfg)
    };
    let (mut raw, mut avg) = (trainer(None), trainer(Some(start)));
    // The raw weights after each step, kept to average them directly (not by a recurrence).
    let mut history: Vec<Vec<Vec<f64>>> = Vec::new();
    for step in 1..=7 {
        let batch = &refs[(step % 3) * 2..(step % 3) * 2 + 2];
        raw.step(batch, 1e-2).unwrap();
        avg.step(batch, 1e-2).unwrap();
        history.push(weights(&raw.model(names(), 6, "").unwrap().net));
        // Steps start+1 ..= step, or only the current one before the start.
        let from = if step <= start { step } else { start + 1 };
        let span = &history[from - 1..step];
        let want: Vec<Vec<f64>> = (0..span[0].len())
            .map(|t| {
                (0..span[0][t].len())
                    .map(|i| span.iter().map(|w| w[t][i]).sum::<f64>() / span.len() as f64)
                    .collect()
            })
            .collect();
        let got = weights(&avg.model(names(), 6, "").unwrap().net);
        assert_eq!(got.len(), want.len());
        let mut moved = false;
        for (ti, ((g, e), r)) in got.iter().zip(&want).zip(&history[step - 1]).enumerate() {
            for (a, b) in g.iter().zip(e) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "step {step}, tensor {ti}: {a} vs {b}"
                );
            }
            moved |= g.iter().zip(r).any(|(a, b)| (a - b).abs() > 1e-6);
        }
        // The raw weights until the second averaged step.
        assert_eq!(moved, step > start + 1, "step {step}");
    }
}

#[test]
fn ema_and_swa_together_are_rejected() {
    let cfg = TrainConfig {
        ema_decay: 0.9,
        swa_start_steps: Some(3),
        ..TrainConfig::default()
    };
    assert!(cfg.validate().is_err());
    let swa = TrainConfig {
        swa_start_steps: Some(3),
        ..TrainConfig::default()
    };
    assert!(swa.validate().is_ok());
}

#[test]
fn fit_rebalances_the_class_weights_of_a_rare_ntr_class() {
    // Unlabel all but a few NTR voxels: NTR's share of the weighted loss falls below the
    // bound, so `fit` raises the NTR weight to give it exactly that share.
    let mut data: Vec<Sample> = (0..4).map(|i| synthetic_sample(i, 8)).collect();
    let (mut kept, mut n_ntr, mut n_tr) = (0, 0usize, 0usize);
    for s in &mut data {
        for (l, m) in s.labels.iter().zip(s.mask.iter_mut()) {
            if *m && *l < 0.5 {
                kept += 1;
                *m = kept % 20 == 0;
            }
            if *m {
                if *l < 0.5 { n_ntr += 1 } else { n_tr += 1 }
            }
        }
    }
    assert!(n_ntr > 0 && n_tr > 10 * n_ntr, "{n_ntr} NTR, {n_tr} TR");
    let refs: Vec<&Sample> = data.iter().collect();
    let share = 0.3f32;
    let cfg = TrainConfig {
        min_ntr_share: share,
        epochs: 1,
        ..fast_train()
    };
    let mut t = twin_trainer(&refs, cfg.clone());
    assert_eq!(t.class_weights(), (cfg.weight_ntr, cfg.weight_tr));
    t.fit(&refs, &[], 1, cfg.lr, None).unwrap();
    let (w_ntr, w_tr) = t.class_weights();
    assert_eq!(w_tr, cfg.weight_tr);
    let got =
        w_ntr as f64 * n_ntr as f64 / (w_ntr as f64 * n_ntr as f64 + w_tr as f64 * n_tr as f64);
    assert!((got - share as f64).abs() < 1e-5, "NTR share {got}");
    // Without the bound the fixed weights stay.
    let plain = TrainConfig {
        epochs: 1,
        ..fast_train()
    };
    let mut t = twin_trainer(&refs, plain.clone());
    t.fit(&refs, &[], 1, plain.lr, None).unwrap();
    assert_eq!(t.class_weights(), (plain.weight_ntr, plain.weight_tr));
}

#[test]
fn fit_with_progress_reports_every_epoch_as_the_report_records_it() {
    let train: Vec<Sample> = (0..8).map(|i| synthetic_sample(i, 12)).collect();
    let refs: Vec<&Sample> = train.iter().collect();
    let cfg = TrainConfig {
        epochs: 6,
        patience: 100,
        ..fast_train()
    };
    let mut trainer = twin_trainer(&refs, cfg.clone());
    let mut seen = Vec::new();
    let report = trainer
        .fit_with_progress(&refs, &[], 6, cfg.lr, None, &mut |p| seen.push(p))
        .unwrap();
    assert_eq!(seen.len(), report.epoch_losses.len());
    assert_eq!(seen.len(), 6);
    for (i, (p, loss)) in seen.iter().zip(&report.epoch_losses).enumerate() {
        assert_eq!(p.epoch, i + 1);
        assert_eq!(p.max_epochs, 6);
        assert_eq!(p.loss, *loss);
    }
    assert_eq!(seen.last().unwrap().steps, report.steps);
    // Two batches of 4 per epoch.
    assert_eq!(report.steps, 12);
}

/// `TravNetConfig::receptive_radius` against the network itself: on a line of voxels, the
/// outputs that change when one voxel's features change lie within the radius, and over every
/// alignment of that voxel to the coarse cells the farthest change is exactly the radius.
#[test]
fn the_receptive_radius_is_where_a_change_stops_reaching() {
    let device = default_cpu_device();
    for (levels, convs, axis) in [(4, 2, 0), (3, 1, 1), (2, 2, 2)] {
        let config = TravNetConfig::new()
            .with_in_features(2)
            .with_base_width(4)
            .with_levels(levels)
            .with_convs_per_level(convs)
            .with_seed(11);
        let radius = config.receptive_radius();
        let model = TravModel::untrained(config, names(), &device).unwrap();
        let n = 4 * radius + 16;
        let coords: Vec<[i32; 3]> = (0..n)
            .map(|i| {
                let mut c = [3, -2, 5];
                c[axis] += i;
                c
            })
            .collect();
        let features: Vec<f32> = (0..n)
            .flat_map(|i| {
                [
                    ((i * 7) % 5) as f32 * 0.3 - 0.6,
                    ((i * 3) % 4) as f32 * 0.25,
                ]
            })
            .collect();
        let before = model.predict(&coords, &features).unwrap();
        let mut farthest = 0;
        let stride = 1 << (levels - 1);
        for p0 in 2 * radius..2 * radius + stride {
            let mut changed = features.clone();
            // Large enough that the change survives every layer in f32 where it reaches.
            changed[2 * p0 as usize] = 1e12;
            changed[2 * p0 as usize + 1] = -1e12;
            let after = model.predict(&coords, &changed).unwrap();
            for (i, (a, b)) in before.iter().zip(&after).enumerate() {
                if a != b {
                    let d = (i as i32 - p0).abs();
                    assert!(
                        d <= radius,
                        "levels {levels}: voxel {i} changed at distance {d} > radius {radius}"
                    );
                    farthest = farthest.max(d);
                }
            }
        }
        assert_eq!(farthest, radius, "levels {levels}, convs {convs}");
    }
}
