//! The barrier loop of A2C, REINFORCE and PPO: one message per actor at the current params
//! version, one update (PPO: one round of passes) on their union in actor order, then the next
//! version. The round's episodes are
//! logged in actor order after the update, exactly as `rl::local` logs them.
//!
//! An actor whose process has been gone for [`ABSENT_GRACE`] is left out of the rounds until it
//! sends again (its replacement is taken back at the next round).

use std::time::{Duration, Instant};

use ipc::names::Role;
use ipc::rollouts::{Layout, RolloutReceiver};
use rl::pg::{self, Episode, PgWorkspace};
use rl::record::{LearnerRecord, PG_LOG_EVERY};
use rl::seeds::{self, Stream};
use rl::{Algo, Rollout};

use super::Trained;
use super::checkpointing::{LearnerState, restored_adam};
use super::hub::Hub;
use crate::role::POLL;
use crate::wire;

pub(super) fn train(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let n_actors = config.actors;
    let mut rollouts_in = RolloutReceiver::new(
        &hub.node,
        &ctx.run,
        ctx.rollout_limits(ctx.rollout_records()),
    )?;
    let mut params = rl::init::initial_params(config);
    let mut adam = rl::init::make_adam(config);
    let mut pw = PgWorkspace::new(config);
    let mut grads = vec![0.0f32; params.len()];
    let mut rng = seeds::rng(config.seed, Stream::Learner, 0);
    if let Some(cp) = hub.resumed.take() {
        params.copy_from_slice(&cp.params);
        adam = restored_adam(config, &cp);
        if let Some(saved) = cp.rng {
            rng = saved;
        }
    }
    let base_steps = hub.base.learner_steps;
    let mut version = base_steps;
    let mut env_steps = hub.base.env_steps;
    let mut round: Vec<Option<Rollout>> = vec![None; n_actors];
    let mut seqs = vec![0u64; n_actors];
    let mut stale = 0u64;
    let mut barrier = Barrier::new(n_actors);
    hub.offer_checkpoint(&state(&params, &adam, &rng, (version, env_steps, 0)));
    hub.publish(&params, version, 0, env_steps)?;
    loop {
        // Rollouts first: an actor sends a rollout's episodes before the rollout, so once a
        // rollout is here its episodes are too.
        let obs_dim = ctx.config.env.obs_dim();
        let taken = rollouts_in.drain(|h, records, layout| {
            let actor = h.actor_idx as usize;
            // A message proves its actor alive: the barrier waits for it again.
            barrier.absent_since[actor] = None;
            if h.params_version != version || round[actor].is_some() {
                stale += 1;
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
                transitions: records
                    .iter()
                    .map(|r| wire::from_record(r, obs_dim))
                    .collect(),
            });
        })?;
        if taken > 0 {
            hub.heard_from_actors();
        }
        hub.receive_episodes()?;
        if barrier.complete(&round) {
            let rollouts: Vec<Rollout> = round.iter_mut().filter_map(Option::take).collect();
            env_steps += rollouts
                .iter()
                .map(|r| r.transitions.len() as u64)
                .sum::<u64>();
            let stats = if config.algo == Algo::Reinforce {
                let episodes: Vec<Episode> = rollouts.iter().flat_map(split_episodes).collect();
                pg::reinforce_update(
                    config,
                    &mut pw,
                    &mut params,
                    &mut adam,
                    &episodes,
                    &mut rng,
                    &mut grads,
                )
            } else {
                let refs: Vec<&Rollout> = rollouts.iter().collect();
                pg::rollout_update(
                    config,
                    &mut pw,
                    (&mut params, &mut adam),
                    &refs,
                    &mut rng,
                    &mut grads,
                )
            };
            version += 1;
            hub.publish(&params, version, version - base_steps, env_steps)?;
            let rejected = rollouts_in.rejected().total();
            hub.checkpoint_if_due(version, || {
                state(&params, &adam, &rng, (version, env_steps, rejected))
            });
            if version.is_multiple_of(PG_LOG_EVERY) {
                let rejected = hub.rejected() + rollouts_in.rejected().total();
                hub.learner_record(
                    &LearnerRecord {
                        learner_steps: version,
                        env_steps,
                        episodes: hub.log.episodes(),
                        loss: stats.policy_loss,
                        value_loss: stats.value_loss,
                        entropy: stats.entropy,
                        ..LearnerRecord::default()
                    },
                    rejected,
                );
            }
            for r in &rollouts {
                hub.log_actor_upto(r.actor_idx, seqs[r.actor_idx], env_steps);
            }
            barrier.next_round();
            if stale > 0 {
                tracing::warn!(
                    stale,
                    "dropped rollouts of another params version, or second copies of this round's (an actor sends again when its next params are late)"
                );
                stale = 0;
            }
            if hub.done()? {
                break;
            }
            continue;
        }
        if hub.done()? {
            break;
        }
        if !hub.wait()? {
            barrier.look_for_dead(hub, &round)?;
        }
    }
    let rejected = rollouts_in.rejected().total();
    let end = state(&params, &adam, &rng, (version, env_steps, rejected));
    Ok(Trained::at(hub, &end))
}

/// The barrier learner's state at (learner steps, env steps, messages rejected).
fn state<'s>(
    params: &'s [f32],
    adam: &'s nn::Adam,
    rng: &'s rand_pcg::Pcg64Mcg,
    counts: (u64, u64, u64),
) -> LearnerState<'s> {
    LearnerState::policy_gradient(params, adam, Some(rng), counts)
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

    fn complete(&self, round: &[Option<Rollout>]) -> bool {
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
    fn look_for_dead(&mut self, hub: &Hub, round: &[Option<Rollout>]) -> anyhow::Result<()> {
        if self.round_start.elapsed() < POLL * 5 {
            return Ok(());
        }
        let nodes = ipc::cleanup::nodes(&hub.ctx.run)?;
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
fn split_episodes(rollout: &Rollout) -> Vec<Episode> {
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
