//! The control channel: readiness and stop, between every role of a run.
//!
//! Publish-subscribe of one `u64` value with a [`ControlHeader`]. Every role may publish and read;
//! each publisher keeps its last message as history, so a role that starts later still learns
//! that the replay server is ready or that the run has stopped (the publisher hands history over
//! on its next send or `update_connections`, which idle roles call). Overflow drops the oldest: a
//! control message never blocks anyone.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts, Rejection};
use crate::names::{self, InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};
use crate::wake::Waker;

/// What a control message says.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlKind {
    /// The sender has opened all its ports (value: 0).
    Ready = 1,
    /// The run is over; every role finishes (value: the learner's final params version).
    Stop = 2,
}

/// Which role sent a control message.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlRole {
    /// The learner.
    Learner = 1,
    /// The replay server.
    ReplayServer = 2,
    /// An actor (its index in the header).
    Actor = 3,
    /// The launcher or a tool.
    Launcher = 4,
}

/// What travels with every control message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::ControlHeader")]
pub struct ControlHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// A [`ControlKind`].
    pub kind: u32,
    /// A [`ControlRole`].
    pub role: u32,
    /// The sender's index (actors).
    pub index: u32,
    /// Zero.
    pub reserved: u32,
}

/// A valid control message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlMsg {
    /// What it says.
    pub kind: ControlKind,
    /// Who said it.
    pub role: ControlRole,
    /// The sender's index.
    pub index: u32,
    /// The value.
    pub value: u64,
}

impl ControlKind {
    /// The kind a header's `kind` field names, if any.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            1 => Some(ControlKind::Ready),
            2 => Some(ControlKind::Stop),
            _ => None,
        }
    }
}

impl ControlRole {
    /// The role a header's `role` field names, if any.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            1 => Some(ControlRole::Learner),
            2 => Some(ControlRole::ReplayServer),
            3 => Some(ControlRole::Actor),
            4 => Some(ControlRole::Launcher),
            _ => None,
        }
    }
}

/// The control channel.
#[derive(Debug)]
pub struct ControlChannel;

impl Channel for ControlChannel {
    const NAME: &'static str = "control";
    const SERVICE: &'static str = "control";
    type Header = ControlHeader;
    type Record = u64;
    /// The run's config hash.
    type Limits = u64;
    type Decoded = (ControlKind, ControlRole);

    fn qos(n_actors: usize) -> Qos {
        let roles = names::max_roles(n_actors);
        Qos {
            max_publishers: roles,
            max_subscribers: roles,
            history: 1,
            buffer: 8,
            overwrite_oldest: true,
        }
    }

    /// Checks the run's hash and the size, and decodes the kind and the sender's role.
    fn validate(
        h: &ControlHeader,
        values: &[u64],
        config_hash: &u64,
    ) -> Result<(ControlKind, ControlRole), Rejection> {
        if h.config_hash != *config_hash {
            return Err(Rejection::ConfigHash);
        }
        if values.len() != 1 {
            return Err(Rejection::Size);
        }
        match (
            ControlKind::from_wire(h.kind),
            ControlRole::from_wire(h.role),
        ) {
            (Some(kind), Some(role)) => Ok((kind, role)),
            _ => Err(Rejection::Field),
        }
    }
}

/// One role's end of the control channel: it publishes and reads.
#[derive(Debug)]
pub struct Control {
    sender: Sender<ControlChannel>,
    receiver: Receiver<ControlChannel>,
    wakers: Vec<Waker>,
    config_hash: u64,
    role: ControlRole,
    index: u32,
}

impl Control {
    /// Opens the control service of `run` for role `role` (index `index`); what it sends wakes
    /// every inbox.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        config_hash: u64,
        n_actors: usize,
        role: ControlRole,
        index: u32,
    ) -> Result<Self, PortError> {
        let wakers = [
            InboxName::Learner,
            InboxName::ReplayServer,
            InboxName::Actors,
        ]
        .into_iter()
        .map(|inbox| Waker::new(node, run, inbox, n_actors))
        .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            sender: Sender::open(node, run, n_actors, 1, None)?,
            receiver: Receiver::open(node, run, n_actors, config_hash)?,
            wakers,
            config_hash,
            role,
            index,
        })
    }

    /// Publishes `kind` with `value` and wakes every role.
    pub fn send(&self, kind: ControlKind, value: u64) -> Result<(), PortError> {
        let header = ControlHeader {
            config_hash: self.config_hash,
            kind: kind as u32,
            role: self.role as u32,
            index: self.index,
            reserved: 0,
        };
        self.sender.send_slice(header, &[value])?;
        for w in &self.wakers {
            w.wake()?;
        }
        Ok(())
    }

    /// Every valid control message waiting, in arrival order (the role's own included).
    pub fn receive(&mut self) -> Result<Vec<ControlMsg>, PortError> {
        let mut out = Vec::new();
        self.receiver.drain(|h, v, (kind, role)| {
            out.push(ControlMsg {
                kind,
                role,
                index: h.index,
                value: v[0],
            });
        })?;
        Ok(out)
    }

    /// Hands this role's last message to roles that joined since, and connects to new senders.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.sender.update_connections()?;
        self.receiver.update_connections()
    }

    /// Messages dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        self.receiver.rejected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_each_problem_and_decode_the_kind_and_the_sender() {
        let good = ControlHeader {
            config_hash: 3,
            kind: ControlKind::Stop as u32,
            role: ControlRole::Actor as u32,
            index: 1,
            reserved: 0,
        };
        assert_eq!(
            ControlChannel::validate(&good, &[7], &3),
            Ok((ControlKind::Stop, ControlRole::Actor))
        );
        for (kind, want) in [(1, ControlKind::Ready), (2, ControlKind::Stop)] {
            assert_eq!(ControlKind::from_wire(kind), Some(want));
            assert_eq!(ControlKind::from_wire(want as u32), Some(want));
        }
        for role in [
            ControlRole::Learner,
            ControlRole::ReplayServer,
            ControlRole::Actor,
            ControlRole::Launcher,
        ] {
            assert_eq!(ControlRole::from_wire(role as u32), Some(role));
        }
        let cases: [(ControlHeader, &[u64], Rejection); 6] = [
            (
                ControlHeader {
                    config_hash: 4,
                    ..good
                },
                &[7],
                Rejection::ConfigHash,
            ),
            (good, &[], Rejection::Size),
            (good, &[7, 8], Rejection::Size),
            (ControlHeader { kind: 0, ..good }, &[7], Rejection::Field),
            (ControlHeader { kind: 3, ..good }, &[7], Rejection::Field),
            (ControlHeader { role: 5, ..good }, &[7], Rejection::Field),
        ];
        for (i, (h, values, why)) in cases.into_iter().enumerate() {
            assert_eq!(
                ControlChannel::validate(&h, values, &3),
                Err(why),
                "case {i}"
            );
        }
    }
}
