//! The online learner's replay set: the samples it trains on, bounded by a capacity.

use std::collections::{BTreeMap, BTreeSet};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::Sample;

/// Samples kept for replay, at most `capacity` of them (`0`: all) and at most `budget` heap
/// bytes (`0`: no bound), plus the arrivals of the current cycle that were not kept.
///
/// A full set keeps a uniform random sample of every arrival so far (reservoir sampling,
/// Vitter's algorithm R): the n-th arrival is kept with probability `capacity / n`, in place
/// of a stored sample drawn uniformly. An arrival is a sample with an id never stored before,
/// or a changed sample whose id is not stored (its earlier version was dropped). Every arrival
/// is trained on in the next cycle whether or not it is kept ([`Replay::end_cycle`] drops the
/// others afterwards), and a changed sample whose id is stored replaces it in place.
///
/// When the kept samples outgrow the byte budget, kept samples drawn uniformly leave (to the
/// current cycle's transient set) until they fit, and the capacity becomes the number left: a
/// uniform subsample of a uniform sample is uniform, so the set stays a uniform sample of
/// every arrival, only a smaller one. The capacity never grows back (it would then favour the
/// newest arrivals), so a budget meant for many samples should be many samples large: one
/// sample larger than the whole budget leaves a capacity of one.
pub(crate) struct Replay {
    capacity: usize,
    budget: usize,
    /// Heap bytes of the kept samples.
    kept_bytes: usize,
    kept: BTreeMap<u64, Sample>,
    /// Arrivals since the last cycle that are not (or no longer) kept.
    transient: BTreeMap<u64, Sample>,
    /// Ids of every sample ever submitted.
    ever: BTreeSet<u64>,
    arrivals: u64,
    rng: ChaCha8Rng,
}

/// What [`Replay::insert`] did with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Inserted {
    /// Its id was never submitted before.
    pub first_time: bool,
    /// It is new training data for the next cycle (a first submission or a change).
    pub fresh: bool,
}

impl Replay {
    pub(crate) fn new(capacity: usize, budget: usize, seed: u64) -> Self {
        Self {
            capacity,
            budget,
            kept_bytes: 0,
            kept: BTreeMap::new(),
            transient: BTreeMap::new(),
            ever: BTreeSet::new(),
            arrivals: 0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed7e_91a7_u64),
        }
    }

    /// Takes in one submitted sample.
    pub(crate) fn insert(&mut self, id: u64, sample: Sample, changed: bool) -> Inserted {
        let first_time = self.ever.insert(id);
        if !first_time && !changed {
            // Unchanged: the stored copy (or the decision to drop it) stands.
            return Inserted {
                first_time,
                fresh: false,
            };
        }
        if let Some(slot) = self.kept.get_mut(&id) {
            self.kept_bytes = self.kept_bytes - slot.heap_bytes() + sample.heap_bytes();
            *slot = sample;
            self.fit_budget();
        } else if let Some(slot) = self.transient.get_mut(&id) {
            *slot = sample;
        } else {
            self.arrive(id, sample);
        }
        Inserted {
            first_time,
            fresh: true,
        }
    }

    fn arrive(&mut self, id: u64, sample: Sample) {
        self.arrivals += 1;
        if self.capacity == 0 || self.kept.len() < self.capacity {
            self.keep(id, sample);
            return;
        }
        let j = self.rng.random_range(0..self.arrivals);
        if j >= self.capacity as u64 {
            self.transient.insert(id, sample);
            return;
        }
        let victim = self.rng.random_range(0..self.kept.len());
        let victim_id = *self.kept.keys().nth(victim).unwrap_or(&id);
        self.unkeep(victim_id);
        self.keep(id, sample);
    }

    fn keep(&mut self, id: u64, sample: Sample) {
        self.kept_bytes += sample.heap_bytes();
        self.kept.insert(id, sample);
        self.fit_budget();
    }

    /// Moves a kept sample to the transient set: trained on at least once, or an arrival of
    /// this cycle, it stays until the cycle ends.
    fn unkeep(&mut self, id: u64) {
        if let Some(old) = self.kept.remove(&id) {
            self.kept_bytes -= old.heap_bytes();
            self.transient.insert(id, old);
        }
    }

    /// Drops uniformly drawn kept samples until the kept bytes fit the budget (one sample is
    /// always kept); the capacity becomes the number left.
    fn fit_budget(&mut self) {
        if self.budget == 0 || self.kept_bytes <= self.budget {
            return;
        }
        while self.kept_bytes > self.budget && self.kept.len() > 1 {
            let victim = self.rng.random_range(0..self.kept.len());
            if let Some(&id) = self.kept.keys().nth(victim) {
                self.unkeep(id);
            }
        }
        self.capacity = self.kept.len();
    }

    /// A sample of the next cycle by id.
    pub(crate) fn get(&self, id: u64) -> Option<&Sample> {
        self.kept.get(&id).or_else(|| self.transient.get(&id))
    }

    /// Samples the next cycle trains on (kept and transient), with their ids, in id order.
    pub(crate) fn samples(&self) -> Vec<(u64, &Sample)> {
        let mut all: Vec<(u64, &Sample)> = self
            .kept
            .iter()
            .chain(&self.transient)
            .map(|(&id, s)| (id, s))
            .collect();
        all.sort_unstable_by_key(|&(id, _)| id);
        all
    }

    /// Number of samples the next cycle trains on.
    pub(crate) fn len(&self) -> usize {
        self.kept.len() + self.transient.len()
    }

    /// Number of samples kept across cycles.
    pub(crate) fn kept(&self) -> usize {
        self.kept.len()
    }

    /// Heap bytes of the kept samples.
    #[cfg(test)]
    pub(crate) fn kept_bytes(&self) -> usize {
        self.kept_bytes
    }

    /// Heap bytes of the samples held (kept and transient).
    pub(crate) fn bytes(&self) -> usize {
        self.kept
            .values()
            .chain(self.transient.values())
            .map(Sample::heap_bytes)
            .sum()
    }

    /// After a cycle trained on them: drops the arrivals that were not kept.
    pub(crate) fn end_cycle(&mut self) {
        self.transient.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(v: f32) -> Sample {
        Sample {
            coords: vec![[0, 0, 0]],
            features: vec![v],
            n_features: 1,
            labels: vec![1.0],
            mask: vec![true],
        }
    }

    #[test]
    fn an_unbounded_set_keeps_everything_and_replaces_changed_samples() {
        let mut r = Replay::new(0, 0, 1);
        for id in 0..50 {
            assert!(r.insert(id, sample(0.0), false).first_time);
        }
        let i = r.insert(7, sample(2.0), true);
        assert_eq!(
            i,
            Inserted {
                first_time: false,
                fresh: true
            }
        );
        assert!(!r.insert(8, sample(3.0), false).fresh);
        r.end_cycle();
        assert_eq!((r.len(), r.kept()), (50, 50));
        assert_eq!(r.get(7).map(|s| s.features[0]), Some(2.0));
        assert_eq!(r.get(8).map(|s| s.features[0]), Some(0.0));
    }

    #[test]
    fn a_full_set_trains_on_every_arrival_once_and_keeps_its_capacity() {
        let mut r = Replay::new(10, 0, 2);
        for id in 0..10 {
            r.insert(id, sample(0.0), false);
        }
        r.end_cycle();
        for id in 10..30 {
            r.insert(id, sample(0.0), false);
        }
        // All 20 arrivals are in the next cycle, plus the old samples they displaced.
        let ids: BTreeSet<u64> = r.samples().iter().map(|&(id, _)| id).collect();
        assert!((10..30).all(|id| ids.contains(&id)));
        assert_eq!(r.len(), 30);
        r.end_cycle();
        assert_eq!((r.len(), r.kept()), (10, 10));
    }

    /// After n arrivals (one a cycle) into the sets `make(trial)` gives, each arrival is kept
    /// with probability `capacity / n`, whatever its position in the stream.
    fn assert_uniform(make: impl Fn(u64) -> Replay, capacity: usize) {
        let (n, trials) = (100u64, 2000);
        let mut hits = vec![0u32; n as usize];
        for t in 0..trials {
            let mut r = make(t);
            for id in 0..n {
                r.insert(id, sample(0.0), false);
                r.end_cycle();
            }
            assert_eq!(r.kept(), capacity);
            for (id, _) in r.samples() {
                hits[id as usize] += 1;
            }
        }
        let p = capacity as f64 / n as f64;
        let expected = p * trials as f64;
        // Binomial(2000, 0.2): sd ≈ 17.9; 5 sd per id.
        let tol = 5.0 * (trials as f64 * p * (1.0 - p)).sqrt();
        for (id, &h) in hits.iter().enumerate() {
            assert!(
                (h as f64 - expected).abs() < tol,
                "id {id} kept {h} times of {trials}, expected {expected:.0} ± {tol:.0}"
            );
        }
        let first: u32 = hits[..50].iter().sum();
        let second: u32 = hits[50..].iter().sum();
        assert!((first as f64 - second as f64).abs() < 0.05 * (first + second) as f64);
    }

    /// Algorithm R: after n arrivals each one is kept with probability capacity / n.
    #[test]
    fn the_kept_set_is_a_uniform_sample_of_every_arrival() {
        assert_uniform(|t| Replay::new(20, 0, t), 20);
    }

    /// A byte budget of 20 samples on an unbounded set (then on one of capacity 40) is a
    /// capacity of 20, still uniform.
    #[test]
    fn a_byte_budget_keeps_a_smaller_uniform_sample() {
        let bytes = sample(0.0).heap_bytes();
        assert_uniform(|t| Replay::new(0, 20 * bytes, t), 20);
        assert_uniform(|t| Replay::new(40, 20 * bytes + bytes / 2, t), 20);
    }

    /// Samples of random sizes (each under a quarter of the budget): the kept bytes are the
    /// sum over the kept samples and stay within the budget; changed samples that grow count.
    #[test]
    fn the_kept_bytes_stay_within_the_budget() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let sized = |n: usize| Sample {
            coords: vec![[0, 0, 0]; n],
            features: vec![0.0; n],
            n_features: 1,
            labels: vec![1.0; n],
            mask: vec![true; n],
        };
        let budget = 50_000;
        let mut r = Replay::new(64, budget, 4);
        for step in 0..600u64 {
            let id = if step % 5 == 4 {
                rng.random_range(0..step)
            } else {
                step
            };
            r.insert(id, sized(rng.random_range(1..600)), true);
            let sum: usize = r.kept.values().map(Sample::heap_bytes).sum();
            assert_eq!(r.kept_bytes(), sum);
            assert!(
                r.kept_bytes() <= budget || r.kept() == 1,
                "{} bytes",
                r.kept_bytes()
            );
            assert!(r.kept() <= 64);
            if step % 7 == 6 {
                r.end_cycle();
            }
        }
        assert!(r.kept() > 1 && r.kept() < 64, "{}", r.kept());
    }

    #[test]
    fn a_changed_sample_that_was_dropped_arrives_again() {
        let mut r = Replay::new(1, 0, 3);
        r.insert(1, sample(0.0), false);
        r.end_cycle();
        r.insert(2, sample(0.0), false);
        r.end_cycle();
        let gone = if r.get(1).is_none() { 1 } else { 2 };
        assert!(!r.insert(gone, sample(5.0), false).fresh);
        assert!(r.get(gone).is_none());
        assert!(r.insert(gone, sample(5.0), true).fresh);
        assert_eq!(r.get(gone).map(|s| s.features[0]), Some(5.0));
    }
}
