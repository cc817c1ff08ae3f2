//! The barrier's actor (A2C, REINFORCE, PPO): one message per params version — a rollout of
//! `pg.rollout_len` steps per env, or REINFORCE's `pg.episodes_per_update` whole episodes — then
//! it waits for the next version.

use ipc::names::InboxName;
use ipc::rollouts::{Layout, RolloutSender};
use rl::Algo;
use rl::actor::{PgActor, PolicyActor};
use rl::collect::{EpisodeCollector, collect_episodes, collect_rollout};
use rl::pacing::max_synchronous_records;

use super::message::RolloutMessage;
use super::shell::{Latest, Shell};
use super::{FamilyActor, Turns};
use crate::wire::WireAction;

/// A barrier actor (a softmax policy's, or a box env's Gaussian one) and its rollouts channel.
pub(super) struct BarrierFamily<'a, P: PgActor = PolicyActor> {
    config: &'a rl::Config,
    actor_idx: usize,
    actor: P,
    collector: EpisodeCollector<P::Action>,
    out: RolloutSender,
    /// The params version its next message must be acted on.
    next_version: u64,
}

impl<'a, P: PgActor> BarrierFamily<'a, P> {
    /// Opens the rollouts channel and the actor, at the shell's params.
    pub fn open(shell: &Shell<'a>) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let out = shell.rollout_sender(max_synchronous_records(config), InboxName::Learner)?;
        let latest = shell.params();
        let actor = P::in_life(config, shell.actor_idx(), latest.params, shell.life());
        Ok(Self {
            config,
            actor_idx: shell.actor_idx(),
            collector: EpisodeCollector::new(actor.n_envs()),
            actor,
            out,
            next_version: 0,
        })
    }
}

impl<P: PgActor> FamilyActor for BarrierFamily<'_, P>
where
    P::Action: WireAction,
{
    type Message = RolloutMessage<P::Action>;

    fn turns(&self) -> Turns {
        Turns::EachVersion {
            next: self.next_version,
        }
    }

    fn act(&mut self, seq: u64, latest: Latest, reuse: Option<Self::Message>) -> Self::Message {
        let config = self.config;
        self.actor.set_params(latest.params, latest.version);
        let mut finished = reuse.map(|m| m.finished).unwrap_or_default();
        finished.clear();
        let (transitions, layout) = if config.algo == Algo::Reinforce {
            let episodes = collect_episodes(
                &mut self.actor,
                &mut self.collector,
                config.pg.episodes_per_update,
                &mut finished,
            );
            (episodes.concat(), Layout::Episodes)
        } else {
            let rollout = collect_rollout(
                &mut self.actor,
                self.actor_idx,
                config.pg.rollout_len,
                &mut finished,
            );
            (rollout.transitions, Layout::TimeMajor)
        };
        self.next_version = self.actor.params_version() + 1;
        RolloutMessage {
            finished,
            transitions,
            seq,
            params_version: self.actor.params_version(),
            env_steps: self.actor.env_steps(),
            layout,
        }
    }

    fn out(&self) -> &RolloutSender {
        &self.out
    }
}
