//! What an actor sends: a message and the episodes that ended in it, kept until the next message
//! so that it can be sent again when its answer is late.

use ipc::gradients::{GradientHeader, GradientSender};
use ipc::rollouts::{Layout, RolloutHeader, RolloutSender};
use rl::{EpisodeStats, Transition};

use super::ActorReport;
use super::shell::Shell;
use crate::wire::{self, WireAction};

/// A message an actor sent, kept until the next so that it can be sent again.
pub(super) trait Message {
    /// The sender it goes out on.
    type Out;
    /// Its number.
    fn seq(&self) -> u64;
    /// Sends the episodes that ended in it, then the message.
    fn send(&self, shell: &Shell, out: &Self::Out, report: &mut ActorReport) -> anyhow::Result<()>;
}

/// A rollout: its episodes, records and numbers.
#[derive(Debug)]
pub(super) struct RolloutMessage<A = u8> {
    /// The episodes that ended in it.
    pub finished: Vec<EpisodeStats>,
    /// Its records.
    pub transitions: Vec<Transition<A>>,
    /// Its number.
    pub seq: u64,
    /// The params version it was acted on.
    pub params_version: u64,
    /// The actor's env steps when it was made.
    pub env_steps: u64,
    pub layout: Layout,
}

impl<A: WireAction> Message for RolloutMessage<A> {
    type Out = RolloutSender;

    fn seq(&self) -> u64 {
        self.seq
    }

    fn send(
        &self,
        shell: &Shell,
        out: &RolloutSender,
        report: &mut ActorReport,
    ) -> anyhow::Result<()> {
        let ctx = shell.ctx();
        shell.send_episodes(&self.finished, self.seq, self.env_steps)?;
        let header = RolloutHeader {
            config_hash: ctx.expect.config_hash,
            params_version: self.params_version,
            seq: self.seq,
            incarnation: shell.incarnation(),
            actor_idx: shell.actor_idx() as u32,
            n_envs: ctx.config.envs_per_actor as u32,
            n_records: 0,
            layout: self.layout as u32,
        };
        let transitions = &self.transitions;
        let shape = out.shape();
        let reached = out.send(header, transitions.len(), |i, words| {
            wire::write_record(shape, &transitions[i], words)
        })?;
        count_delivery(report, reached, shell.actor_idx(), "rollout");
        report.env_steps = self.env_steps;
        Ok(())
    }
}

/// An A3C gradient: its episodes, header and values.
pub(super) struct GradientMessage {
    pub finished: Vec<EpisodeStats>,
    pub header: GradientHeader,
    pub grads: Vec<f32>,
    /// The actor's env steps when it was made.
    pub env_steps: u64,
}

impl Message for GradientMessage {
    type Out = GradientSender;

    fn seq(&self) -> u64 {
        self.header.seq
    }

    fn send(
        &self,
        shell: &Shell,
        out: &GradientSender,
        report: &mut ActorReport,
    ) -> anyhow::Result<()> {
        shell.send_episodes(&self.finished, self.header.seq, self.env_steps)?;
        let reached = out.send_slice(self.header, &self.grads)?;
        count_delivery(report, reached, shell.actor_idx(), "gradient");
        report.env_steps = self.env_steps;
        Ok(())
    }
}

/// Counts sends that reached nobody (warning on the first).
fn count_delivery(report: &mut ActorReport, reached: usize, actor_idx: usize, what: &str) {
    report.sent += 1;
    if reached == 0 {
        report.undelivered += 1;
        if report.undelivered == 1 {
            tracing::warn!(
                actor = actor_idx,
                "a {what} reached no reader (its buffer was full or it is gone)"
            );
        }
    }
}
