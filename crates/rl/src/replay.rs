//! The replay table (uniform or proportional prioritized) and its rate limiter.
//!
//! A ring of `capacity` transitions; the oldest is overwritten first. Uniform sampling draws slots
//! with replacement. Prioritized sampling (Schaul et al. 2016, proportional variant) keeps
//! `p_i = (|δ_i| + ε)^α` in a sum tree and draws one slot per stratum: the total priority is cut
//! into `batch` equal segments and one point is drawn uniformly in each. With β > 0 each sample
//! carries the importance weight `w_i = (N P(i))^(-β) / max_j w_j` (max over the batch). New
//! transitions get the largest priority seen so far, so each is sampled at least once soon.
//!
//! A sample's key records the slot and the insertion count that wrote it: a priority update for a
//! slot that has been overwritten since (a late update from a lagging learner) is ignored.

use rand::{Rng, RngExt};

use crate::transition::{BatchedAction, Transition};

/// Where a sampled transition came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleKey {
    /// Slot in the ring.
    pub slot: u32,
    /// Insertion count (0-based) of the transition in that slot when it was sampled.
    pub insertion: u64,
}

/// A sampled batch in struct-of-arrays form, ready for the networks.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledBatch<A: BatchedAction = u8> {
    /// Keys for priority updates.
    pub keys: Vec<SampleKey>,
    /// Observations, `4 × n`, one per column.
    pub obs: Vec<f32>,
    /// Actions: a discrete one's index each, or a box one's components one after another.
    pub actions: Vec<A::Elem>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Discounts (0 after termination).
    pub discounts: Vec<f32>,
    /// Next observations, `4 × n`.
    pub next_obs: Vec<f32>,
    /// Importance weights (all 1 without prioritization or with β = 0).
    pub weights: Vec<f32>,
}

impl<A: BatchedAction> Default for SampledBatch<A> {
    fn default() -> Self {
        Self {
            keys: Vec::new(),
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            discounts: Vec::new(),
            next_obs: Vec::new(),
            weights: Vec::new(),
        }
    }
}

impl<A: BatchedAction> SampledBatch<A> {
    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Empties the batch (keeping its capacity).
    pub fn clear(&mut self) {
        self.keys.clear();
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.discounts.clear();
        self.next_obs.clear();
        self.weights.clear();
    }

    /// Appends one transition with its key and weight.
    pub fn push(&mut self, key: SampleKey, t: &Transition<A>, weight: f32) {
        self.keys.push(key);
        self.obs.extend_from_slice(&t.obs);
        t.action.push_into(&mut self.actions);
        self.rewards.push(t.reward);
        self.discounts.push(t.discount);
        self.next_obs.extend_from_slice(&t.next_obs);
        self.weights.push(weight);
    }
}

/// Prioritization settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prioritization {
    /// Exponent α.
    pub alpha: f64,
    /// Added to |δ| so no transition gets priority 0.
    pub eps: f64,
}

/// A binary tree of sums over `capacity` leaves (rounded up to a power of two).
#[derive(Debug, Clone)]
struct SumTree {
    leaves: usize,
    nodes: Vec<f64>,
}

impl SumTree {
    fn new(capacity: usize) -> Self {
        let leaves = capacity.next_power_of_two();
        Self {
            leaves,
            nodes: vec![0.0; 2 * leaves],
        }
    }

    fn total(&self) -> f64 {
        self.nodes[1]
    }

    fn get(&self, slot: usize) -> f64 {
        self.nodes[self.leaves + slot]
    }

    fn set(&mut self, slot: usize, value: f64) {
        let mut i = self.leaves + slot;
        self.nodes[i] = value;
        while i > 1 {
            i /= 2;
            self.nodes[i] = self.nodes[2 * i] + self.nodes[2 * i + 1];
        }
    }

    /// The leaf whose prefix-sum interval contains `point`; never a zero-priority leaf while the
    /// total is positive (rounding at the right edge steers left).
    fn find(&self, mut point: f64) -> usize {
        let mut i = 1;
        while i < self.leaves {
            let left = self.nodes[2 * i];
            let right = self.nodes[2 * i + 1];
            if point < left || right <= 0.0 {
                i *= 2;
            } else {
                point -= left;
                i = 2 * i + 1;
            }
        }
        i - self.leaves
    }
}

/// The replay table.
#[derive(Debug, Clone)]
pub struct ReplayTable<A: BatchedAction = u8> {
    capacity: usize,
    items: Vec<Transition<A>>,
    insertion_of_slot: Vec<u64>,
    inserted: u64,
    prioritized: Option<(Prioritization, SumTree)>,
    max_priority: f64,
}

impl<A: BatchedAction> ReplayTable<A> {
    /// An empty table of `capacity` transitions, uniform or prioritized.
    pub fn new(capacity: usize, prioritization: Option<Prioritization>) -> Self {
        assert!(capacity > 0 && capacity <= u32::MAX as usize, "capacity");
        Self {
            capacity,
            items: Vec::with_capacity(capacity),
            insertion_of_slot: Vec::with_capacity(capacity),
            inserted: 0,
            prioritized: prioritization.map(|p| (p, SumTree::new(capacity))),
            max_priority: 1.0,
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Transitions inserted since creation.
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Adds a transition, overwriting the oldest when full.
    pub fn insert(&mut self, t: Transition<A>) {
        let slot = (self.inserted % self.capacity as u64) as usize;
        if slot == self.items.len() {
            self.items.push(t);
            self.insertion_of_slot.push(self.inserted);
        } else {
            self.items[slot] = t;
            self.insertion_of_slot[slot] = self.inserted;
        }
        if let Some((_, tree)) = &mut self.prioritized {
            tree.set(slot, self.max_priority);
        }
        self.inserted += 1;
    }

    /// Draws `batch_size` transitions into `out` (with replacement); `beta` is the IS exponent
    /// (ignored without prioritization). The table must not be empty.
    pub fn sample(
        &self,
        batch_size: usize,
        beta: f64,
        rng: &mut impl Rng,
        out: &mut SampledBatch<A>,
    ) {
        assert!(!self.items.is_empty(), "sampling an empty table");
        out.clear();
        match &self.prioritized {
            None => {
                for _ in 0..batch_size {
                    let slot = rng.random_range(0..self.items.len());
                    out.push(self.key(slot), &self.items[slot], 1.0);
                }
            }
            Some((_, tree)) => {
                let total = tree.total();
                let segment = total / batch_size as f64;
                let n = self.items.len() as f64;
                for i in 0..batch_size {
                    let point = (i as f64 + rng.random::<f64>()) * segment;
                    let slot = tree.find(point.min(total)).min(self.items.len() - 1);
                    let probability = tree.get(slot) / total;
                    let weight = if beta > 0.0 {
                        (n * probability).powf(-beta) as f32
                    } else {
                        1.0
                    };
                    out.push(self.key(slot), &self.items[slot], weight);
                }
                if beta > 0.0 {
                    let max = out.weights.iter().copied().fold(0.0f32, f32::max);
                    if max > 0.0 && max.is_finite() {
                        for w in &mut out.weights {
                            *w /= max;
                        }
                    }
                }
            }
        }
    }

    fn key(&self, slot: usize) -> SampleKey {
        SampleKey {
            slot: slot as u32,
            insertion: self.insertion_of_slot[slot],
        }
    }

    /// Sets the priorities of sampled transitions from their TD errors; keys of overwritten
    /// slots, out-of-range keys and non-finite errors are skipped. Returns how many were applied.
    pub fn update_priorities(&mut self, keys: &[SampleKey], td_errors: &[f32]) -> usize {
        let Some((prio, tree)) = &mut self.prioritized else {
            return 0;
        };
        let mut applied = 0;
        for (key, &td) in keys.iter().zip(td_errors) {
            let slot = key.slot as usize;
            if slot >= self.items.len()
                || self.insertion_of_slot[slot] != key.insertion
                || !td.is_finite()
            {
                continue;
            }
            let priority = (f64::from(td.abs()) + prio.eps).powf(prio.alpha);
            tree.set(slot, priority);
            self.max_priority = self.max_priority.max(priority);
            applied += 1;
        }
        applied
    }

    /// The priority of `slot` (for tests and diagnostics); `None` without prioritization.
    pub fn priority(&self, slot: usize) -> Option<f64> {
        self.prioritized.as_ref().map(|(_, tree)| tree.get(slot))
    }
}

/// Reverb-style rate limiter: learner steps wait until the table holds `min_size` transitions,
/// then are allowed at `samples_per_insert / batch_size` per inserted transition. With
/// `samples_per_insert == batch_size` that is one learner step per env step, the first one on the
/// insert that reaches `min_size`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimiter {
    /// Inserts before the first learner step.
    pub min_size: u64,
    /// Transitions sampled per transition inserted.
    pub samples_per_insert: f64,
    /// Transitions per learner step.
    pub batch_size: u64,
}

impl RateLimiter {
    /// Learner steps allowed in total after `inserted` inserts.
    pub fn allowed_learner_steps(&self, inserted: u64) -> u64 {
        if inserted < self.min_size {
            return 0;
        }
        let inserts = (inserted - self.min_size + 1) as f64;
        // A tiny epsilon keeps exact ratios (e.g. 64/64) from losing a step to rounding.
        (inserts * self.samples_per_insert / self.batch_size as f64 + 1e-9).floor() as u64
    }
}

/// What a replay run's table, rate limiter and actors share (ARCHITECTURE §3's replay family):
/// the DQN family's from `dqn.*`, SAC's and TD3's from their own section
/// ([`crate::Config::replay`]). The local trainer, the replay server, the learner's feed and the
/// actors' pacing all read it here, so the two kinds of run cannot disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySettings {
    /// Transitions the table holds.
    pub capacity: usize,
    /// Transitions per learner step.
    pub batch_size: usize,
    /// Learner steps allowed per insert.
    pub limiter: RateLimiter,
    /// Proportional prioritization (DQN+PER), with PER's β schedule.
    pub prioritization: Option<Prioritization>,
    /// PER's β at the first learner step, and the learner steps it takes to reach 1.
    pub per_beta: (f64, u64),
    /// Env steps per env in a rollout an actor sends.
    pub rollout_len: usize,
    /// Steps of the return a transition carries: an env holds `n_step − 1` back.
    pub n_step: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn transition(tag: f32) -> Transition {
        Transition {
            obs: [tag, 0.0, 0.0, 0.0].into(),
            action: 1,
            log_prob: 0.0,
            reward: tag,
            discount: 1.0,
            next_obs: [tag + 1.0, 0.0, 0.0, 0.0].into(),
            episode_end: false,
        }
    }

    #[test]
    fn ring_overwrites_oldest_first() {
        let mut table = ReplayTable::new(3, None);
        for i in 0..5 {
            table.insert(transition(i as f32));
        }
        assert_eq!(table.len(), 3);
        let mut rng = Pcg64Mcg::seed_from_u64(0);
        let mut batch = SampledBatch::default();
        table.sample(200, 0.0, &mut rng, &mut batch);
        let mut seen: Vec<f32> = batch.rewards.clone();
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert_eq!(seen, [2.0, 3.0, 4.0]);
    }

    #[test]
    fn prioritized_sampling_follows_priorities() {
        // Priorities 1, 3 (after α = 1, ε ≈ 0): slot 1 should be drawn about 3/4 of the time.
        let prio = Prioritization {
            alpha: 1.0,
            eps: 1e-9,
        };
        let mut table = ReplayTable::new(2, Some(prio));
        table.insert(transition(0.0));
        table.insert(transition(1.0));
        let keys = [
            SampleKey {
                slot: 0,
                insertion: 0,
            },
            SampleKey {
                slot: 1,
                insertion: 1,
            },
        ];
        assert_eq!(table.update_priorities(&keys, &[1.0, -3.0]), 2);
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let mut batch = SampledBatch::default();
        let mut ones = 0;
        let rounds = 2000;
        for _ in 0..rounds {
            table.sample(4, 1.0, &mut rng, &mut batch);
            ones += batch.rewards.iter().filter(|&&r| r == 1.0).count();
            // IS weights with β = 1: w ∝ 1/p, normalised by the batch max.
            for (r, w) in batch.rewards.iter().zip(&batch.weights) {
                let expected = if *r == 1.0 { 1.0 / 3.0 } else { 1.0 };
                if batch.rewards.contains(&0.0) {
                    assert!((w - expected).abs() < 1e-5, "{w} vs {expected}");
                }
            }
        }
        let share = ones as f64 / (4 * rounds) as f64;
        assert!((share - 0.75).abs() < 0.03, "share {share}");
    }

    #[test]
    fn stale_priority_updates_are_ignored() {
        let prio = Prioritization {
            alpha: 0.6,
            eps: 0.01,
        };
        let mut table = ReplayTable::new(1, Some(prio));
        table.insert(transition(0.0));
        let old = SampleKey {
            slot: 0,
            insertion: 0,
        };
        table.insert(transition(1.0));
        assert_eq!(table.update_priorities(&[old], &[5.0]), 0);
        assert_eq!(
            table.update_priorities(
                &[SampleKey {
                    slot: 9,
                    insertion: 1
                }],
                &[5.0]
            ),
            0
        );
        let fresh = SampleKey {
            slot: 0,
            insertion: 1,
        };
        assert_eq!(table.update_priorities(&[fresh], &[f32::NAN]), 0);
        assert_eq!(table.update_priorities(&[fresh], &[2.0]), 1);
        let expected = (2.0f64 + 0.01).powf(0.6);
        assert!((table.priority(0).expect("prioritized") - expected).abs() < 1e-12);
    }

    #[test]
    fn sum_tree_finds_the_interval_of_a_point() {
        let mut tree = SumTree::new(5);
        for (slot, p) in [1.0, 0.0, 2.0, 0.5, 0.0].iter().enumerate() {
            tree.set(slot, *p);
        }
        assert_eq!(tree.total(), 3.5);
        assert_eq!(tree.find(0.0), 0);
        assert_eq!(tree.find(0.99), 0);
        assert_eq!(tree.find(1.0), 2);
        assert_eq!(tree.find(2.99), 2);
        assert_eq!(tree.find(3.2), 3);
        // Rounding past the total never lands on an empty leaf.
        assert_eq!(tree.find(3.5), 3);
        assert_eq!(tree.find(1e9), 3);
    }

    #[test]
    fn rate_limiter_starts_at_min_size() {
        let one_per_insert = RateLimiter {
            min_size: 1000,
            samples_per_insert: 64.0,
            batch_size: 64,
        };
        assert_eq!(one_per_insert.allowed_learner_steps(999), 0);
        assert_eq!(one_per_insert.allowed_learner_steps(1000), 1);
        assert_eq!(one_per_insert.allowed_learner_steps(1010), 11);
        let every_fourth = RateLimiter {
            min_size: 10,
            samples_per_insert: 16.0,
            batch_size: 64,
        };
        assert_eq!(every_fourth.allowed_learner_steps(12), 0);
        assert_eq!(every_fourth.allowed_learner_steps(13), 1);
        let two_per_insert = RateLimiter {
            min_size: 65,
            samples_per_insert: 64.0,
            batch_size: 32,
        };
        assert_eq!(two_per_insert.allowed_learner_steps(65), 2);
    }
}
