//! A3C's actor: the gradient of each of its own rollouts, computed at the params it acted with
//! (the latest before every rollout, as `rl::local`), to the learner; paced by the learner's acks
//! ([`rl::pacing::async_slack_rounds`] ahead, none in lock-step).

use ipc::gradients::{self, GradientHeader, GradientSender};
use rl::actor::PolicyActor;
use rl::collect::collect_rollout;
use rl::pacing::async_slack_rounds;
use rl::pg::{self, PgWorkspace};

use super::message::GradientMessage;
use super::shell::{Latest, Shell};
use super::{FamilyActor, Pacing, Turns};
use crate::role::RunContext;

/// An A3C actor and its gradients channel.
pub(super) struct A3cFamily<'a> {
    ctx: &'a RunContext,
    actor_idx: usize,
    incarnation: u64,
    actor: PolicyActor,
    pw: PgWorkspace,
    out: GradientSender,
    pacing: Pacing,
}

impl<'a> A3cFamily<'a> {
    /// Opens the gradients channel and the actor, at the shell's params.
    pub fn open(shell: &Shell<'a>) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let out = gradients::sender(shell.node(), &ctx.run, &ctx.expect, config.actors)?;
        let latest = shell.params();
        Ok(Self {
            ctx,
            actor_idx: shell.actor_idx(),
            incarnation: shell.incarnation(),
            actor: PolicyActor::in_life(config, shell.actor_idx(), latest.params, shell.life()),
            pw: PgWorkspace::new(config),
            out,
            pacing: Pacing {
                actor_idx: shell.actor_idx(),
                n_actors: config.actors,
                slack: async_slack_rounds(shell.lockstep()),
            },
        })
    }
}

impl FamilyActor for A3cFamily<'_> {
    type Message = GradientMessage;

    fn turns(&self) -> Turns {
        Turns::Paced(self.pacing)
    }

    fn act(&mut self, seq: u64, latest: Latest, reuse: Option<GradientMessage>) -> GradientMessage {
        let ctx = self.ctx;
        let config = &ctx.config;
        // As in rl::local: the latest params before every rollout.
        self.actor.set_params(latest.params, latest.version);
        let mut sent = reuse.unwrap_or_else(|| GradientMessage {
            finished: Vec::new(),
            header: GradientHeader::default(),
            grads: vec![0.0f32; ctx.expect.n_params],
            env_steps: 0,
        });
        sent.finished.clear();
        let rollout = collect_rollout(
            &mut self.actor,
            self.actor_idx,
            config.pg.rollout_len,
            &mut sent.finished,
        );
        let stats = pg::actor_critic_gradient(
            config,
            &mut self.pw,
            self.actor.params(),
            &[&rollout],
            &mut sent.grads,
        );
        sent.header = GradientHeader {
            config_hash: ctx.expect.config_hash,
            layout_hash: ctx.expect.layout_hash,
            params_version: rollout.params_version,
            seq,
            incarnation: self.incarnation,
            n_params: sent.grads.len() as u64,
            actor_idx: self.actor_idx as u32,
            n_transitions: rollout.transitions.len() as u32,
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            reserved: 0,
        };
        sent.env_steps = self.actor.env_steps();
        sent
    }

    fn out(&self) -> &GradientSender {
        &self.out
    }
}
