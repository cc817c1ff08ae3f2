//! The barrier learner of A2C, REINFORCE and PPO: one message per actor at the current params
//! version, one update (PPO: one round of passes) on their union in actor order, then the next
//! version. The round's episodes are logged in actor order after the update, exactly as
//! `rl::local` logs them.
//!
//! An actor whose process has been gone for [`ABSENT_GRACE`] is left out of the rounds until it
//! sends again (its replacement is taken back at the next round).

use std::time::{Duration, Instant};

use ipc::names::Role;
use ipc::rollouts::{Layout, RolloutReceiver};
use rl::pg::{self, Episode, PgWorkspace, PolicyAction};
use rl::record::{LearnerRecord, PG_LOG_EVERY};
use rl::seeds::{self, Stream};
use rl::{Algo, Rollout};

use super::checkpointing::LearnerState;
use super::driver::{EpisodeRelease, FamilyLearner, Taken, Turn};
use super::pg_state::PgState;
use super::shell::Shell;
use crate::role::{POLL, RunContext, RunId};
use crate::wire::{self, WireAction};

/// The barrier's learner: its rollouts channel, the round being gathered, and the update; its
/// actions `A` (a softmax policy's, or a box env's Gaussian one's).
pub(super) struct BarrierLearner<'a, A: PolicyAction = u8> {
    ctx: &'a RunContext,
    state: PgState,
    pw: PgWorkspace<A>,
    grads: Vec<f32>,
    /// The learner's own stream (REINFORCE's and PPO's shuffles).
    rng: rand_pcg::Pcg64Mcg,
    rollouts_in: RolloutReceiver,
    /// This round's message of each actor, and its number.
    round: Vec<Option<Rollout<A>>>,
    seqs: Vec<u64>,
    /// Rollouts of another version, or second copies, dropped since the last round.
    stale: u64,
    barrier: Barrier,
}

impl<'a, A: PolicyAction + WireAction> BarrierLearner<'a, A> {
    /// Opens the rollouts channel and the learner, resumed from the shell's checkpoint if it has
    /// one.
    pub fn open(shell: &mut Shell<'a, '_>) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let n_actors = config.actors;
        let rollouts_in = shell.rollout_receiver()?;
        let (state, saved_rng) = PgState::open(shell);
        Ok(Self {
            ctx,
            grads: vec![0.0f32; state.params.len()],
            state,
            pw: PgWorkspace::new(config),
            rng: saved_rng.unwrap_or_else(|| seeds::rng(config.seed, Stream::Learner, 0)),
            rollouts_in,
            round: vec![None; n_actors],
            seqs: vec![0; n_actors],
            stale: 0,
            barrier: Barrier::new(n_actors),
        })
    }

    /// The update on the round's rollouts, in actor order.
    fn update(&mut self, rollouts: &[Rollout<A>]) -> pg::PgStats {
        let config = &self.ctx.config;
        let state = &mut self.state;
        if config.algo == Algo::Reinforce {
            let episodes: Vec<Episode<A>> = rollouts.iter().flat_map(split_episodes).collect();
            pg::reinforce_update(
                config,
                &mut self.pw,
                &mut state.params,
                &mut state.adam,
                &episodes,
                &mut self.rng,
                &mut self.grads,
            )
        } else {
            let refs: Vec<&Rollout<A>> = rollouts.iter().collect();
            pg::rollout_update(
                config,
                &mut self.pw,
                pg::Trained {
                    params: &mut state.params,
                    adam: &mut state.adam,
                },
                &refs,
                &mut self.rng,
                &mut self.grads,
            )
        }
    }
}

impl<A: PolicyAction + WireAction> FamilyLearner for BarrierLearner<'_, A> {
    const RELEASE: EpisodeRelease = EpisodeRelease::WithTheirMessage;

    fn turn(&mut self, turn: &mut Turn) -> anyhow::Result<()> {
        let version = self.state.version;
        let Self {
            round,
            seqs,
            stale,
            barrier,
            ..
        } = self;
        let drained = self.rollouts_in.drain(|h, records, layout| {
            let actor = h.actor_idx as usize;
            // A message proves its actor alive: the barrier waits for it again.
            barrier.absent_since[actor] = None;
            if h.params_version != version || round[actor].is_some() {
                *stale += 1;
                return;
            }
            seqs[actor] = h.seq;
            round[actor] = Some(Rollout {
                actor_idx: actor,
                params_version: h.params_version,
                n_envs: if layout == Layout::Episodes {
                    1
                } else {
                    h.n_envs as usize
                },
                transitions: records.iter().map(wire::from_record).collect(),
            });
        })?;
        turn.heard = drained > 0;
        if !self.barrier.complete(&self.round) {
            turn.wait = true;
            return Ok(());
        }
        let rollouts: Vec<Rollout<A>> = self.round.iter_mut().filter_map(Option::take).collect();
        self.state.env_steps += rollouts
            .iter()
            .map(|r| r.transitions.len() as u64)
            .sum::<u64>();
        let stats = self.update(&rollouts);
        let state = &mut self.state;
        state.version += 1;
        turn.publish = Some(state.version - state.base_steps);
        if state.version.is_multiple_of(PG_LOG_EVERY) {
            turn.records.push(LearnerRecord {
                learner_steps: state.version,
                env_steps: state.env_steps,
                loss: stats.policy_loss,
                value_loss: stats.value_loss,
                entropy: stats.entropy,
                ..LearnerRecord::default()
            });
        }
        turn.taken.extend(rollouts.iter().map(|r| Taken {
            actor: r.actor_idx,
            seq: self.seqs[r.actor_idx],
            env_steps: state.env_steps,
        }));
        self.barrier.next_round();
        if self.stale > 0 {
            tracing::warn!(
                stale = self.stale,
                "dropped rollouts of another params version, or second copies of this round's (an actor sends again when its next params are late)"
            );
            self.stale = 0;
        }
        Ok(())
    }

    fn after_wait(&mut self, woken: bool) -> anyhow::Result<()> {
        if !woken {
            self.barrier.look_for_dead(&self.ctx.run, &self.round)?;
        }
        Ok(())
    }

    fn rejected(&self) -> u64 {
        self.rollouts_in.rejected().total()
    }

    fn state(&self) -> LearnerState<'_> {
        self.state.checkpoint(Some(&self.rng), self.rejected())
    }
}

/// How long the barrier waits for a dead actor (to be restarted) before it goes on without it.
const ABSENT_GRACE: Duration = Duration::from_secs(2);

/// The A2C / REINFORCE barrier: a round is complete when every actor's message is in, except
/// actors whose process has been gone for [`ABSENT_GRACE`] — the run goes on with the live ones
/// and takes a returning actor back at the next round.
struct Barrier {
    round_start: Instant,
    absent_since: Vec<Option<Instant>>,
}

impl Barrier {
    fn new(n_actors: usize) -> Self {
        Self {
            round_start: Instant::now(),
            absent_since: vec![None; n_actors],
        }
    }

    fn excluded(&self, actor: usize) -> bool {
        self.absent_since[actor].is_some_and(|t| t.elapsed() > ABSENT_GRACE)
    }

    fn complete<A>(&self, round: &[Option<Rollout<A>>]) -> bool {
        round.iter().any(Option::is_some)
            && round
                .iter()
                .enumerate()
                .all(|(a, r)| r.is_some() || self.excluded(a))
    }

    fn next_round(&mut self) {
        self.round_start = Instant::now();
    }

    /// After a quiet wait: which missing actors have no live process.
    fn look_for_dead<A>(
        &mut self,
        run: &RunId,
        round: &[Option<Rollout<A>>],
    ) -> anyhow::Result<()> {
        if self.round_start.elapsed() < POLL * 5 {
            return Ok(());
        }
        let nodes = ipc::cleanup::nodes(run)?;
        for (a, r) in round.iter().enumerate() {
            let live = nodes
                .iter()
                .any(|n| n.alive && n.role() == Some(Role::Actor(a)));
            if live {
                self.absent_since[a] = None;
            } else if r.is_none() && self.absent_since[a].is_none() {
                tracing::warn!(
                    actor = a,
                    "actor is not alive; the barrier goes on without it after {:.0} s",
                    ABSENT_GRACE.as_secs_f64()
                );
                self.absent_since[a] = Some(Instant::now());
            }
        }
        Ok(())
    }
}

/// Cuts a rollout of whole episodes (REINFORCE) into its episodes.
fn split_episodes<A: Copy>(rollout: &Rollout<A>) -> Vec<Episode<A>> {
    let mut out = Vec::new();
    let mut current = Vec::new();
    for t in &rollout.transitions {
        current.push(*t);
        if t.episode_end {
            out.push(std::mem::take(&mut current));
        }
    }
    out
}
