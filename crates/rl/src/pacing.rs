//! Pacing: how far an actor may run ahead of the learner, when the learner has consumed an actor's
//! message (its *ack*), when the DQN family's target network is copied, and when new params go out.
//!
//! The distributed learner and actors agree on these rules without a clock: everything is counted
//! in messages, inserts and learner steps. In lock-step (no slack) the counts reproduce the
//! round-robin order of [`crate::local`] exactly; otherwise an actor may be a few messages ahead.
//!
//! - [`needed_ack`]: the acks actor `k` must see before it sends its message number `sent`;
//! - [`replay_slack_rollouts`], [`ASYNC_SLACK_ROUNDS`]: how many messages ahead each family may be;
//! - [`ReplayAcks`]: which rollouts of a replay server the learner has consumed, from the server's
//!   counters and the rate limiter (a rollout is consumed once every learner step its inserts
//!   allow is done);
//! - [`TargetCopies`]: the learner steps at which the target network is copied (once per round
//!   that ended episodes, when the steps its data allows are done, as `rl::local` copies);
//! - [`Publication`]: when the learner publishes params (every few steps while it catches up,
//!   whenever it is caught up, and in lock-step whenever the ack moves);
//! - [`Arrivals`]: which of an actor's messages reached the receiver — a copy of one it has is
//!   dropped, and the numbers skipped (messages lost on their way) count as consumed, so no
//!   actor waits for an ack that cannot come.

use std::collections::VecDeque;

use crate::config::{Algo, Config, Family};
use crate::replay::RateLimiter;
use crate::transition::Rollout;

/// Rounds of messages (gradients, or trajectories) an A3C or IMPALA actor may be ahead of the
/// learner when not in lock-step: what bounds the policy lag of the asynchronous families.
pub const ASYNC_SLACK_ROUNDS: u64 = 2;

/// Env steps a replay actor (the DQN family, SAC, TD3) may be ahead of the learner's consumption when not in
/// lock-step: enough to keep the pipeline actor → replay server → learner full, few enough that
/// the data stays fresh (a policy lag of a few dozen learner steps).
pub const REPLAY_SLACK_STEPS: u64 = 64;

/// Learner steps between two params publications while the learner catches up.
pub const PUBLISH_EVERY: u64 = 8;

/// How the learner paces an actor: the number of messages (rollouts or gradients) it must have
/// consumed before actor `actor_idx` of `n_actors` may send its message number `sent` (0-based).
/// In lock-step that is exactly its turn in the round-robin order of `rl::local`; otherwise the
/// actor may be `slack_rounds` rounds ahead.
pub fn needed_ack(sent: u64, actor_idx: usize, n_actors: usize, slack_rounds: u64) -> u64 {
    let turn = sent * n_actors as u64 + actor_idx as u64;
    turn.saturating_sub(slack_rounds * n_actors as u64)
}

/// Rollouts a replay actor (the DQN family, SAC, TD3) may be ahead of the learner's acks (0 in
/// lock-step). With n-step transitions each env holds up to `n_step - 1` of them back, which the
/// learner's acks (counted in `rollout_len × envs_per_actor` transitions a rollout) cannot see
/// yet: as many rollouts more.
pub fn replay_slack_rollouts(config: &Config, lockstep: bool) -> u64 {
    if lockstep {
        return 0;
    }
    let r = config.replay();
    let records = (r.rollout_len * config.envs_per_actor).max(1) as u64;
    let held_back = ((r.n_step - 1) * config.envs_per_actor) as u64;
    (REPLAY_SLACK_STEPS / records).max(2) + held_back.div_ceil(records)
}

/// The slack of an A3C or IMPALA actor, in rounds of messages (0 in lock-step).
pub fn async_slack_rounds(lockstep: bool) -> u64 {
    if lockstep { 0 } else { ASYNC_SLACK_ROUNDS }
}

/// Rollouts that a dead replay server may have taken with it unconsumed: every actor's slack and
/// the rollout it was sending. The learner counts them as consumed, so no actor waits for an ack
/// that cannot come.
pub fn rollouts_lost_with_a_server(n_actors: usize, slack_rollouts: u64) -> u64 {
    n_actors as u64 * (slack_rollouts + 1)
}

/// The largest rollout a replay actor sends: one transition per env step, plus, with n-step
/// transitions, the `n_step - 1` an env held back and lets go when its episode ends.
pub fn replay_rollout_records(config: &Config) -> usize {
    let r = config.replay();
    (r.rollout_len + r.n_step - 1) * config.envs_per_actor
}

/// The longest message a barrier actor sends, in records: REINFORCE's episodes of a round (the
/// episodes it needs, and one more per env that was under way), else a rollout of every env
/// (whole episodes when `pg.rollout_len` is 0).
pub fn max_synchronous_records(config: &Config) -> usize {
    let longest = config.env.max_episode_steps() as usize;
    match config.algo {
        Algo::Reinforce => (config.pg.episodes_per_update + config.envs_per_actor) * longest,
        _ if config.pg.rollout_len == 0 => longest * config.envs_per_actor,
        _ => config.pg.rollout_len * config.envs_per_actor,
    }
}

/// The most records a rollout of the run's actors holds, by family (A3C's actors send
/// gradients, no rollouts: 1).
pub fn max_rollout_records(config: &Config) -> usize {
    match config.algo.family() {
        Family::Replay => replay_rollout_records(config),
        Family::Barrier => max_synchronous_records(config),
        Family::Gradients => 1,
        Family::Trajectories => config.pg.rollout_len * config.envs_per_actor,
    }
}

/// Which rollouts of one replay server the learner has consumed.
///
/// A rollout is consumed once every learner step its inserts allow is done. Caught up with every
/// insert, every rollout is consumed (exact also for n-step rollouts, whose sizes vary);
/// otherwise rollouts are counted at their nominal size, `records_per_rollout`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayAcks {
    limiter: RateLimiter,
    records_per_rollout: u64,
    consumed: u64,
}

impl ReplayAcks {
    /// For a server fed with rollouts of `records_per_rollout` transitions, under `limiter`.
    pub fn new(limiter: RateLimiter, records_per_rollout: u64) -> Self {
        Self {
            limiter,
            records_per_rollout,
            consumed: 0,
        }
    }

    /// The rollouts consumed once the learner has taken `steps_done` steps from this server, which
    /// has inserted `inserted` transitions in `rollouts` rollouts. Never goes back.
    pub fn update(&mut self, inserted: u64, rollouts: u64, steps_done: u64) -> u64 {
        let allowed = |records| self.limiter.allowed_learner_steps(records);
        if allowed(inserted) <= steps_done {
            self.consumed = self.consumed.max(rollouts);
        }
        while self.consumed < rollouts
            && allowed((self.consumed + 1) * self.records_per_rollout) <= steps_done
        {
            self.consumed += 1;
        }
        self.consumed
    }

    /// Rollouts consumed so far.
    pub fn consumed(&self) -> u64 {
        self.consumed
    }

    /// A new server: its counters start at zero.
    pub fn new_server(&mut self) {
        self.consumed = 0;
    }
}

/// The learner steps at which the DQN family copies its target network: one copy for every
/// round that ended episodes, once the learner steps its data allows are done.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TargetCopies {
    /// Learner steps at which a copy is due, in order.
    at: VecDeque<u64>,
    /// The server's count of rollouts that ended an episode, when last seen.
    episode_ends_seen: u64,
}

impl TargetCopies {
    /// No copy scheduled.
    pub fn new() -> Self {
        Self::default()
    }

    /// The replay server has now inserted `episode_end_rollouts` rollouts that ended an episode;
    /// if that is more than before, one copy is due when the learner reaches `allowed_steps`
    /// (the steps the data up to them allows).
    pub fn on_counters(&mut self, episode_end_rollouts: u64, allowed_steps: u64) {
        if episode_end_rollouts > self.episode_ends_seen {
            self.episode_ends_seen = episode_end_rollouts;
            self.at.push_back(allowed_steps);
        }
    }

    /// A round that ended episodes, seen directly (the local trainer): one copy due at
    /// `allowed_steps`.
    pub fn on_round_with_episode_ends(&mut self, allowed_steps: u64) {
        self.at.push_back(allowed_steps);
    }

    /// How many copies are due now that the learner has taken `learner_steps` steps (each is
    /// taken off the schedule).
    pub fn due(&mut self, learner_steps: u64) -> usize {
        let mut due = 0;
        while self.at.front().is_some_and(|&s| learner_steps >= s) {
            self.at.pop_front();
            due += 1;
        }
        due
    }

    /// A new replay server counts its rollouts from zero; the copies already due stay due.
    pub fn new_server(&mut self) {
        self.episode_ends_seen = 0;
    }
}

/// When the DQN-family learner publishes params: every [`PUBLISH_EVERY`] learner steps while it
/// catches up (and only if the ack moved, since no actor waits for anything else), whenever it has
/// caught up with the data (the server answered "limited"), and in lock-step whenever the ack
/// moves (an actor waits for exactly that). Fewer publications mean fewer wake-ups of actors that
/// would each step once and wait again.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Publication {
    version: u64,
    acked: u64,
}

impl Publication {
    /// Nothing published yet (counted as version 0, ack 0).
    pub fn new() -> Self {
        Self::default()
    }

    /// True when params at `version` with ack `acked` should go out; `caught_up` when the last
    /// answer had no batch.
    pub fn due(&self, version: u64, acked: u64, caught_up: bool, lockstep: bool) -> bool {
        let ack_moved = acked != self.acked;
        (ack_moved && (lockstep || caught_up))
            || (version >= self.version + PUBLISH_EVERY && (ack_moved || caught_up))
            || (caught_up && version != self.version)
    }

    /// Params at `version` with ack `acked` went out.
    pub fn published(&mut self, version: u64, acked: u64) {
        (self.version, self.acked) = (version, acked);
    }
}

/// What a receiver makes of an actor's message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// A message it did not have; `skipped` of the process's numbers before it never came.
    New {
        /// Messages of this actor process lost on their way.
        skipped: u64,
    },
    /// A copy of a message it has (an actor sends its last message again when the ack it waits
    /// for does not come): dropped.
    Copy,
}

/// The messages each actor process has delivered to one receiver (the learner, or the replay
/// server), by their numbers.
///
/// An actor process numbers its messages one after another from where it starts (a new process
/// starts from the acks, so its first number is not known in advance); they arrive in order (one
/// iceoryx2 sender, or one Zenoh publisher, per actor), or not at all: a bridge that died with
/// them, or a reader whose buffer was full. So a number below the next one expected is a copy,
/// and a gap is that many messages lost. An actor that waits for an ack sends its last message
/// again after a while ([`Arrival::Copy`] if it had arrived): with the gaps credited, every loss
/// is made up for — in lock-step, where only the last message can be in flight, by the copy
/// itself, so the order of `rl::local` holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Arrivals {
    /// Per actor: the process and the number of the last message taken.
    last: Vec<Option<(u64, u64)>>,
    skipped: u64,
    copies: u64,
}

impl Arrivals {
    /// Nothing received from `n_actors` actors yet.
    pub fn new(n_actors: usize) -> Self {
        Self {
            last: vec![None; n_actors],
            skipped: 0,
            copies: 0,
        }
    }

    /// Message `seq` of actor `actor`'s process `incarnation` arrived (`actor` is in range: the
    /// channel's check has seen to it).
    pub fn take(&mut self, actor: usize, incarnation: u64, seq: u64) -> Arrival {
        let skipped = match self.last[actor] {
            Some((process, last)) if process == incarnation => {
                if seq <= last {
                    self.copies += 1;
                    return Arrival::Copy;
                }
                seq - last - 1
            }
            // The first message of a process (a new one numbers from where the acks are).
            _ => 0,
        };
        self.skipped += skipped;
        self.last[actor] = Some((incarnation, seq));
        Arrival::New { skipped }
    }

    /// Messages lost on their way so far (numbers skipped).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Copies dropped so far.
    pub fn copies(&self) -> u64 {
        self.copies
    }
}

/// The policy lag of a batch of trajectories (IMPALA's): learner steps between the params each trajectory was acted
/// on and the params the step is taken at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyLag {
    /// Mean over the batch's trajectories.
    pub mean: f64,
    /// The largest.
    pub max: u64,
}

impl PolicyLag {
    /// The lag of `batch` for a learner step at params version `version`.
    pub fn of(batch: &[Rollout], version: u64) -> Self {
        let lags = batch
            .iter()
            .map(|r| version.saturating_sub(r.params_version));
        Self {
            mean: lags.clone().sum::<u64>() as f64 / batch.len().max(1) as f64,
            max: lags.max().unwrap_or(0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrivals_drop_copies_and_count_gaps_per_actor_process() {
        let mut a = Arrivals::new(2);
        let new = |skipped| Arrival::New { skipped };
        // Actor 0's process 7 starts at 3 (its acks were there); actor 1's process 9 at 0.
        assert_eq!(a.take(0, 7, 3), new(0));
        assert_eq!(a.take(1, 9, 0), new(0));
        assert_eq!(a.take(0, 7, 4), new(0));
        // Message 4 again (its ack stalled): a copy.
        assert_eq!(a.take(0, 7, 4), Arrival::Copy);
        assert_eq!(a.take(0, 7, 2), Arrival::Copy, "an older one too");
        // Actor 1's messages 1 and 2 were lost.
        assert_eq!(a.take(1, 9, 3), new(2));
        assert_eq!((a.skipped(), a.copies()), (2, 2));
        // Actor 0 restarted: its new process numbers from the acks again, lower than before.
        assert_eq!(a.take(0, 8, 1), new(0));
        assert_eq!(a.take(0, 8, 2), new(0));
        assert_eq!(a.take(0, 8, 4), new(1));
        assert_eq!(a.take(1, 9, 4), new(0));
        assert_eq!((a.skipped(), a.copies()), (3, 2));
    }

    #[test]
    fn lockstep_turns_are_round_robin() {
        // (sent, actor, actors, slack) -> acks needed.
        let table = [
            // Two actors: actor 0 sends at acks 0, 2, 4...; actor 1 at 1, 3, 5...
            ((0, 0, 2, 0), 0),
            ((0, 1, 2, 0), 1),
            ((3, 1, 2, 0), 7),
            // Two rounds of slack: four messages of two actors.
            ((3, 1, 2, 2), 3),
            ((1, 0, 2, 2), 0),
            ((2, 0, 2, 2), 0),
            // One actor, no slack: every message waits for the one before.
            ((5, 0, 1, 0), 5),
        ];
        for ((sent, actor, n, slack), want) in table {
            assert_eq!(
                needed_ack(sent, actor, n, slack),
                want,
                "{sent} {actor} {n} {slack}"
            );
        }
    }

    #[test]
    fn slack_follows_the_rollout_size_and_the_held_back_transitions() {
        let mut config = crate::presets::preset(Algo::Ddqn, crate::Preset::Tuned, 32);
        // (rollout_len, envs, n_step) -> slack rollouts, largest rollout.
        let table = [
            ((1, 1, 1), (64, 1)),
            ((8, 1, 1), (8, 8)),
            ((64, 1, 1), (2, 64)),
            ((256, 1, 1), (2, 256)),
            ((1, 1, 3), (66, 3)),
            ((4, 16, 3), (2 + 1, 96)),
        ];
        for ((rollout_len, envs, n_step), (slack, largest)) in table {
            config.dqn.rollout_len = rollout_len;
            config.envs_per_actor = envs;
            config.dqn.n_step = n_step;
            assert_eq!(
                replay_slack_rollouts(&config, false),
                slack,
                "{rollout_len} {envs} {n_step}"
            );
            assert_eq!(replay_slack_rollouts(&config, true), 0);
            assert_eq!(replay_rollout_records(&config), largest);
        }
        assert_eq!(async_slack_rounds(false), ASYNC_SLACK_ROUNDS);
        assert_eq!(async_slack_rounds(true), 0);
        assert_eq!(rollouts_lost_with_a_server(2, 64), 130);
    }

    fn limiter(min_size: u64, samples_per_insert: f64, batch_size: u64) -> RateLimiter {
        RateLimiter {
            min_size,
            samples_per_insert,
            batch_size,
        }
    }

    #[test]
    fn a_rollout_is_acked_once_the_steps_its_inserts_allow_are_done() {
        // One learner step per insert from the 4th insert on; rollouts of 2 transitions.
        // (inserted, rollouts, steps done) -> consumed, in sequence on one ledger.
        let mut acks = ReplayAcks::new(limiter(4, 1.0, 1), 2);
        let table = [
            ((2, 1, 0), 1), // below min size: nothing to learn, consumed
            ((4, 2, 0), 1), // 4 inserts allow 1 step, none done
            ((4, 2, 1), 2), // caught up
            ((8, 4, 2), 2), // 8 inserts allow 5; rollout 3 (6 inserts) needs 3 steps
            ((8, 4, 3), 3),
            ((8, 4, 4), 3), // rollout 4 (8 inserts) needs 5
            ((8, 4, 5), 4),
            ((7, 3, 5), 4), // never goes back
        ];
        for ((inserted, rollouts, steps), want) in table {
            assert_eq!(
                acks.update(inserted, rollouts, steps),
                want,
                "{inserted} {rollouts} {steps}"
            );
        }
        acks.new_server();
        assert_eq!(acks.consumed(), 0);
        // Rollouts of another size than nominal (n-step): exact once caught up.
        let mut acks = ReplayAcks::new(limiter(1, 1.0, 1), 4);
        assert_eq!(acks.update(5, 3, 4), 1, "nominal sizes: 8 inserts for two");
        assert_eq!(acks.update(5, 3, 5), 3, "caught up: all three");
    }

    #[test]
    fn target_copies_are_due_when_the_learner_reaches_them() {
        let mut copies = TargetCopies::new();
        assert_eq!(copies.due(100), 0);
        copies.on_counters(1, 10);
        copies.on_counters(1, 12); // no new episode end: no copy
        copies.on_counters(3, 20); // two more in one answer: one copy
        assert_eq!(copies.due(9), 0);
        assert_eq!(copies.due(10), 1);
        assert_eq!(copies.due(19), 0);
        assert_eq!(copies.due(25), 1);
        copies.on_counters(4, 30);
        copies.new_server();
        copies.on_counters(1, 31); // the new server counts from zero
        assert_eq!(copies.due(40), 2, "the old server's copy stays due");
        copies.on_round_with_episode_ends(40);
        copies.on_round_with_episode_ends(40);
        assert_eq!(copies.due(40), 2);
    }

    #[test]
    fn params_go_out_when_an_actor_can_use_them() {
        // (published (version, acked), now (version, acked, caught_up, lockstep)) -> due
        let table = [
            // Learning from batches, ack unchanged: only every PUBLISH_EVERY steps, if the ack moved.
            (((0, 0), (3, 0, false, false)), false),
            (((0, 0), (8, 0, false, false)), false),
            (((0, 0), (8, 1, false, false)), true),
            (((0, 0), (7, 1, false, false)), false),
            // Lock-step: whenever the ack moves.
            (((0, 0), (1, 1, false, true)), true),
            (((0, 0), (1, 0, false, true)), false),
            // Caught up: whenever anything changed.
            (((4, 1), (5, 1, true, false)), true),
            (((4, 1), (4, 2, true, false)), true),
            (((4, 1), (4, 1, true, false)), false),
        ];
        for (((pv, pa), (v, a, caught_up, lockstep)), want) in table {
            let mut p = Publication::new();
            p.published(pv, pa);
            assert_eq!(
                p.due(v, a, caught_up, lockstep),
                want,
                "{pv} {pa} {v} {a} {caught_up} {lockstep}"
            );
        }
    }
}
