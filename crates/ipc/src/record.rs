//! The transition record: one env step on the wire, as many 32-bit words as the run's shape says.
//!
//! A record is `2 · obs_dim + 4 + action words` words, in this order:
//!
//! | words | what |
//! |---|---|
//! | `obs_dim` | the observation before the step (`f32`) |
//! | `obs_dim` | the observation after it (`f32`) |
//! | 1 | the reward (`f32`) |
//! | 1 | the log-probability of the action under the policy that chose it (`f32`; of an index, at most 0; of a box action, a density's, any finite value) |
//! | 1 | what multiplies γ in the target (`f32` in [0, 1]) |
//! | 1 | flags (`u32`: bit 0, the step ended an episode) |
//! | 1 or `dim` | the action: an index (`u32`) or a box action's components (`f32`) |
//!
//! The widths come from the run (its env's observation and action spaces, which its config
//! fixes and its config hash covers), so a record holds exactly the run's values — no padding —
//! and an env of any observation width fits. Every reader checks every record against the same
//! [`RecordShape`]; a record of another width is a message of the wrong size.

use crate::channel::Rejection;

/// Flag bit: the step ended an episode.
pub const FLAG_EPISODE_END: u32 = 1;

/// What a run's actions are on the wire.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionWords {
    /// One word: an index below `n`.
    Index {
        /// Actions in the space.
        n: u32,
    },
    /// One `f32` word per component, each finite and within its bounds (an infinite bound
    /// leaves that side open: a Gaussian policy's unclipped sample is bounded by nothing).
    Values {
        /// Each component's lowest value.
        low: Vec<f32>,
        /// Each component's highest value.
        high: Vec<f32>,
    },
}

impl ActionWords {
    /// Words an action takes.
    pub fn words(&self) -> usize {
        match self {
            ActionWords::Index { .. } => 1,
            ActionWords::Values { low, .. } => low.len(),
        }
    }
}

/// How a run lays out its records: the observation's width and the action's kind.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordShape {
    /// Values of an observation.
    pub obs_dim: u32,
    /// What an action is.
    pub action: ActionWords,
}

/// One action as written into a record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionValue<'a> {
    /// A discrete action's index.
    Index(u32),
    /// A box action's components.
    Values(&'a [f32]),
}

/// The values of one record, borrowed, for [`RecordShape::write`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fields<'a> {
    /// Observation before the step (`obs_dim` values).
    pub obs: &'a [f32],
    /// Observation after the step (`obs_dim` values).
    pub next_obs: &'a [f32],
    /// Reward.
    pub reward: f32,
    /// Log-probability of the action under the policy that chose it.
    pub log_prob: f32,
    /// Multiplies γ in the target.
    pub discount: f32,
    /// The step ended an episode.
    pub episode_end: bool,
    /// The action taken.
    pub action: ActionValue<'a>,
}

impl RecordShape {
    /// Words of one record.
    pub fn words(&self) -> usize {
        2 * self.obs_dim as usize + 4 + self.action.words()
    }

    /// Bytes of one record.
    pub fn bytes(&self) -> usize {
        4 * self.words()
    }

    fn dim(&self) -> usize {
        self.obs_dim as usize
    }

    /// Writes `f` into `out`, one record's words. Widths that are not the shape's are a bug of
    /// the caller (the values come from the run's own envs and policy).
    pub fn write(&self, f: &Fields<'_>, out: &mut [u32]) {
        let d = self.dim();
        assert_eq!(out.len(), self.words(), "a record's words");
        assert!(
            f.obs.len() == d && f.next_obs.len() == d,
            "observations of {d} values"
        );
        let (obs, rest) = out.split_at_mut(d);
        let (next_obs, rest) = rest.split_at_mut(d);
        for (w, v) in obs.iter_mut().zip(f.obs) {
            *w = v.to_bits();
        }
        for (w, v) in next_obs.iter_mut().zip(f.next_obs) {
            *w = v.to_bits();
        }
        rest[0] = f.reward.to_bits();
        rest[1] = f.log_prob.to_bits();
        rest[2] = f.discount.to_bits();
        rest[3] = if f.episode_end { FLAG_EPISODE_END } else { 0 };
        let action = &mut rest[4..];
        match (f.action, &self.action) {
            (ActionValue::Index(i), ActionWords::Index { .. }) => action[0] = i,
            (ActionValue::Values(v), ActionWords::Values { low, .. }) if v.len() == low.len() => {
                for (w, x) in action.iter_mut().zip(v) {
                    *w = x.to_bits();
                }
            }
            (a, kind) => panic!("an action {a:?} in a record of {kind:?}"),
        }
    }

    /// The records in `words`, which must be a whole number of them (a checked message is).
    pub fn records<'a>(&'a self, words: &'a [u32]) -> Records<'a> {
        Records { words, shape: self }
    }

    /// The exact check of one record: discount, log-probability, flags and action first, then
    /// finite values.
    pub(crate) fn check(&self, r: &[u32]) -> Result<(), Rejection> {
        let d = self.dim();
        let floats = &r[..2 * d + 2];
        let discount = f32::from_bits(r[2 * d + 2]);
        let log_prob = f32::from_bits(r[2 * d + 1]);
        let flags = r[2 * d + 3];
        let action = &r[2 * d + 4..];
        // A discrete action's probability is at most 1; a density may exceed it.
        let log_prob_ok = match self.action {
            ActionWords::Index { .. } => log_prob <= 0.0 || log_prob.is_nan(),
            ActionWords::Values { .. } => true,
        };
        let action_ok = match &self.action {
            ActionWords::Index { n } => action[0] < *n,
            ActionWords::Values { low, high } => {
                action
                    .iter()
                    .zip(low.iter().zip(high))
                    .all(|(&a, (lo, hi))| {
                        let a = f32::from_bits(a);
                        // A NaN is neither in nor out of bounds: the finite check names it.
                        a.is_nan() || (lo <= &a && &a <= hi)
                    })
            }
        };
        if !action_ok
            || !(0.0..=1.0).contains(&discount)
            || !log_prob_ok
            || flags & !FLAG_EPISODE_END != 0
        {
            return Err(Rejection::Field);
        }
        let action_finite = match self.action {
            ActionWords::Index { .. } => true,
            ActionWords::Values { .. } => action.iter().all(|&w| f32::from_bits(w).is_finite()),
        };
        if !(floats.iter().all(|&w| f32::from_bits(w).is_finite()) && action_finite) {
            return Err(Rejection::NonFinite);
        }
        Ok(())
    }

    /// Checks every record of `words` (a whole number of them, `stride` words apart, where the
    /// first `self.words()` of each are the record).
    pub(crate) fn check_all(&self, words: &[u32], stride: usize) -> Result<(), Rejection> {
        // The branch-free pass vouches for a good message in a fraction of the exact check's
        // time; a message it cannot vouch for is walked by the exact check, which names what is
        // wrong with the first bad record.
        if self.surely_valid(words, stride) {
            return Ok(());
        }
        words
            .chunks_exact(stride)
            .try_for_each(|r| self.check(&r[..self.words()]))
    }

    /// True only when [`RecordShape::check`] would pass every record; false when it might not
    /// (and for a discount of -0.0, which it passes). No branches and no early exit over each
    /// record's words, so the compiler vectorizes the inner loops:
    /// - a float word (observations, reward, log-probability, box action) with all exponent
    ///   bits set is infinite or NaN;
    /// - a discrete action's log-probability word is at most 0 when it is +0 or has its sign bit
    ///   set (1 less than it, as an unsigned word, is then at least 2^31 - 1);
    /// - the bits of non-negative floats order as the floats do, so the largest discount word is
    ///   at most 1.0's bits exactly when every discount is in [+0, 1] (a sign bit makes a word
    ///   larger);
    /// - the largest index word is below the action count;
    /// - the flags words, OR-ed, hold no bit but the episode end's;
    /// - a box action's component is within its finite bounds (compared as floats, which a NaN
    ///   fails).
    fn surely_valid(&self, words: &[u32], stride: usize) -> bool {
        const EXPONENT: u32 = 0x7f80_0000;
        let d = self.dim();
        let mut non_finite = 0u32;
        let mut positive_log_prob = 0u32;
        let mut largest_discount = 0u32;
        let mut flags = 0u32;
        let mut largest_index = 0u32;
        let mut out_of_bounds = 0u32;
        for r in words.chunks_exact(stride) {
            for &w in &r[..2 * d + 2] {
                non_finite |= u32::from(w & EXPONENT == EXPONENT);
            }
            largest_discount = largest_discount.max(r[2 * d + 2]);
            flags |= r[2 * d + 3];
            match &self.action {
                ActionWords::Index { .. } => {
                    positive_log_prob |= u32::from(r[2 * d + 1].wrapping_sub(1) < 0x7fff_ffff);
                    largest_index = largest_index.max(r[2 * d + 4]);
                }
                ActionWords::Values { low, high } => {
                    for ((&w, lo), hi) in r[2 * d + 4..].iter().zip(low).zip(high) {
                        let a = f32::from_bits(w);
                        non_finite |= u32::from(w & EXPONENT == EXPONENT);
                        out_of_bounds |= u32::from(!(*lo <= a && a <= *hi));
                    }
                }
            }
        }
        let index_ok = match self.action {
            ActionWords::Index { n } => largest_index < n,
            ActionWords::Values { .. } => true,
        };
        non_finite == 0
            && positive_log_prob == 0
            && largest_discount <= 1.0f32.to_bits()
            && flags & !FLAG_EPISODE_END == 0
            && index_ok
            && out_of_bounds == 0
    }
}

/// The records of a checked message, each a [`Record`].
#[derive(Debug, Clone, Copy)]
pub struct Records<'a> {
    words: &'a [u32],
    shape: &'a RecordShape,
}

impl<'a> Records<'a> {
    /// Records in the message.
    pub fn len(&self) -> usize {
        self.words.len() / self.shape.words()
    }

    /// No records.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// Record `i`.
    pub fn get(&self, i: usize) -> Record<'a> {
        let n = self.shape.words();
        Record {
            words: &self.words[i * n..(i + 1) * n],
            obs_dim: self.shape.dim(),
        }
    }

    /// The records, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Record<'a>> + 'a {
        let obs_dim = self.shape.dim();
        self.words
            .chunks_exact(self.shape.words())
            .map(move |words| Record { words, obs_dim })
    }

    /// The last record, if any.
    pub fn last(&self) -> Option<Record<'a>> {
        self.len().checked_sub(1).map(|i| self.get(i))
    }
}

/// One record, read in place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record<'a> {
    words: &'a [u32],
    obs_dim: usize,
}

impl<'a> Record<'a> {
    /// The record's words as they travel.
    pub fn words(&self) -> &'a [u32] {
        self.words
    }

    /// Observation before the step.
    pub fn obs(&self) -> &'a [f32] {
        bytemuck::cast_slice(&self.words[..self.obs_dim])
    }

    /// Observation after the step.
    pub fn next_obs(&self) -> &'a [f32] {
        bytemuck::cast_slice(&self.words[self.obs_dim..2 * self.obs_dim])
    }

    fn float(&self, i: usize) -> f32 {
        f32::from_bits(self.words[2 * self.obs_dim + i])
    }

    /// Reward.
    pub fn reward(&self) -> f32 {
        self.float(0)
    }

    /// Log-probability of the action under the policy that chose it.
    pub fn log_prob(&self) -> f32 {
        self.float(1)
    }

    /// Multiplies γ in the target.
    pub fn discount(&self) -> f32 {
        self.float(2)
    }

    /// The flags word.
    pub fn flags(&self) -> u32 {
        self.words[2 * self.obs_dim + 3]
    }

    /// The step ended an episode.
    pub fn episode_end(&self) -> bool {
        self.flags() & FLAG_EPISODE_END != 0
    }

    /// A discrete action's index (the first action word).
    pub fn action_index(&self) -> u32 {
        self.words[2 * self.obs_dim + 4]
    }

    /// A box action's components.
    pub fn action_values(&self) -> &'a [f32] {
        bytemuck::cast_slice(&self.words[2 * self.obs_dim + 4..])
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// CartPole's shape: four observation values, two actions.
    pub(crate) fn discrete_shape() -> RecordShape {
        RecordShape {
            obs_dim: 4,
            action: ActionWords::Index { n: 2 },
        }
    }

    /// Pendulum's shape with SAC's bounds: three observation values, one torque in [-2, 2].
    pub(crate) fn box_shape() -> RecordShape {
        RecordShape {
            obs_dim: 3,
            action: ActionWords::Values {
                low: vec![-2.0],
                high: vec![2.0],
            },
        }
    }

    /// A good record of `shape` whose first observation value is `i`.
    pub(crate) fn record(shape: &RecordShape, i: usize) -> Vec<u32> {
        let d = shape.obs_dim as usize;
        let obs: Vec<f32> = (0..d).map(|k| i as f32 + k as f32 * 0.25).collect();
        let next_obs: Vec<f32> = obs.iter().map(|v| v + 1.0).collect();
        let values = [0.5f32; 8];
        let action = match &shape.action {
            ActionWords::Index { .. } => ActionValue::Index((i % 2) as u32),
            ActionWords::Values { low, .. } => ActionValue::Values(&values[..low.len()]),
        };
        let mut out = vec![0; shape.words()];
        shape.write(
            &Fields {
                obs: &obs,
                next_obs: &next_obs,
                reward: 1.0,
                log_prob: -0.5,
                discount: 1.0,
                episode_end: false,
                action,
            },
            &mut out,
        );
        out
    }

    #[test]
    fn a_written_record_reads_back_word_for_word() {
        let shape = box_shape();
        assert_eq!(shape.words(), 2 * 3 + 4 + 1);
        let mut words = vec![0; shape.words()];
        shape.write(
            &Fields {
                obs: &[0.1, -0.2, 0.3],
                next_obs: &[1.0, 2.0, 3.0],
                reward: -4.5,
                log_prob: -1.25,
                discount: 0.0,
                episode_end: true,
                action: ActionValue::Values(&[-1.5]),
            },
            &mut words,
        );
        let r = shape.records(&words).get(0);
        assert_eq!(r.obs(), [0.1, -0.2, 0.3]);
        assert_eq!(r.next_obs(), [1.0, 2.0, 3.0]);
        assert_eq!((r.reward(), r.log_prob(), r.discount()), (-4.5, -1.25, 0.0));
        assert!(r.episode_end());
        assert_eq!(r.action_values(), [-1.5]);
        assert_eq!(shape.check(&words), Ok(()));
        // An observation of 300 values (a Python env's) is as good a record.
        let wide = RecordShape {
            obs_dim: 300,
            action: ActionWords::Index { n: 5 },
        };
        let rec = record(&wide, 7);
        assert_eq!(rec.len(), 604 + 1);
        let r = wide.records(&rec).get(0);
        assert_eq!((r.obs()[299], r.action_index()), (7.0 + 299.0 * 0.25, 1));
        assert_eq!(wide.check_all(&rec, wide.words()), Ok(()));
    }

    /// Values at and around every boundary the checks draw.
    fn edge_values() -> Vec<f32> {
        vec![
            0.0,
            -0.0,
            0.5,
            1.0,
            1.000_000_1,
            -1e-45,
            -0.1,
            2.0,
            2.000_000_2,
            -2.0,
            -2.000_000_2,
            -3.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ]
    }

    /// Every word of a record of `shape` set to each edge value (as a float, and for the flags
    /// and index words as integers too).
    fn edge_records(shape: &RecordShape) -> Vec<Vec<u32>> {
        let mut out = Vec::new();
        for w in 0..shape.words() {
            for v in edge_values() {
                let mut r = record(shape, 1);
                r[w] = v.to_bits();
                out.push(r);
            }
            for v in [0, 1, 2, 3, 0x7f80_0000, 0x8000_0000, u32::MAX] {
                let mut r = record(shape, 1);
                r[w] = v;
                out.push(r);
            }
        }
        out
    }

    #[test]
    fn the_fast_check_vouches_only_for_what_the_exact_check_passes() {
        let open = RecordShape {
            obs_dim: 2,
            action: ActionWords::Values {
                low: vec![f32::NEG_INFINITY; 2],
                high: vec![f32::INFINITY; 2],
            },
        };
        for shape in [discrete_shape(), box_shape(), open] {
            let n = shape.words();
            for r in edge_records(&shape) {
                let exact = shape.check(&r);
                let fast = shape.surely_valid(&r, n);
                assert!(!fast || exact.is_ok(), "{shape:?} {r:?}");
                // It vouches for every good record but one with a discount of -0.0.
                let negative_zero = r[2 * shape.obs_dim as usize + 2] == (-0.0f32).to_bits();
                assert_eq!(fast, exact.is_ok() && !negative_zero, "{shape:?} {r:?}");
                // Among many, one bad record anywhere is seen, and the whole check agrees with
                // the exact one either way.
                for at in [0, 100, 255] {
                    let mut many: Vec<u32> = (0..256).flat_map(|_| record(&shape, 1)).collect();
                    many[at * n..(at + 1) * n].copy_from_slice(&r);
                    assert_eq!(shape.surely_valid(&many, n), fast, "{r:?} at {at}");
                    assert_eq!(shape.check_all(&many, n), exact, "{r:?} at {at}");
                }
            }
        }
    }

    #[test]
    fn each_field_is_refused_for_its_reason() {
        let shape = discrete_shape();
        let reward = 8;
        let cases: [(usize, u32, Rejection); 9] = [
            (0, f32::NAN.to_bits(), Rejection::NonFinite),
            (7, f32::INFINITY.to_bits(), Rejection::NonFinite),
            (reward, f32::NAN.to_bits(), Rejection::NonFinite),
            // A log-probability above 0 is no probability.
            (reward + 1, 0.5f32.to_bits(), Rejection::Field),
            (reward + 1, f32::MIN_POSITIVE.to_bits(), Rejection::Field),
            (reward + 2, 1.5f32.to_bits(), Rejection::Field),
            (reward + 2, (-0.1f32).to_bits(), Rejection::Field),
            (reward + 3, 2, Rejection::Field),
            (reward + 4, 2, Rejection::Field),
        ];
        for (word, value, why) in cases {
            let mut r = record(&shape, 0);
            r[word] = value;
            assert_eq!(shape.check_all(&r, r.len()), Err(why), "word {word}");
        }
        // An n-step transition's discount is γ^(m-1): anything in [0, 1].
        let mut n_step = record(&shape, 0);
        n_step[reward + 2] = 0.5f32.to_bits();
        assert_eq!(shape.check(&n_step), Ok(()));
        // A box action's log-probability is a density's: above 0 where σ is small.
        let shape = box_shape();
        let mut dense = record(&shape, 0);
        dense[2 * 3 + 1] = 2.5f32.to_bits();
        assert_eq!(shape.check_all(&dense, dense.len()), Ok(()));
        // A torque outside Pendulum's bounds, or not finite.
        for (torque, why) in [
            (2.5f32, Rejection::Field),
            (-2.1, Rejection::Field),
            (f32::NAN, Rejection::NonFinite),
        ] {
            let mut r = record(&shape, 0);
            *r.last_mut().expect("words") = torque.to_bits();
            assert_eq!(shape.check_all(&r, r.len()), Err(why), "{torque}");
        }
    }
}
