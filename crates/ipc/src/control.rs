//! The control channel: readiness and stop, between every role of a run.
//!
//! Publish-subscribe of one `u64` value with a [`ControlHeader`]. Every role may publish and read;
//! each publisher keeps its last message as history, so a role that starts later still learns
//! that the replay server is ready or that the run has stopped (the publisher hands history over
//! on its next send or `update_connections`, which idle roles call). Overflow drops the oldest: a
//! control message never blocks anyone.

use iceoryx2::prelude::*;

use crate::names::{self, InboxName, RunId};
use crate::port::{PortError, Qos, Receiver, Rejection, Sender};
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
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

fn kind(v: u32) -> Option<ControlKind> {
    match v {
        1 => Some(ControlKind::Ready),
        2 => Some(ControlKind::Stop),
        _ => None,
    }
}

fn role(v: u32) -> Option<ControlRole> {
    match v {
        1 => Some(ControlRole::Learner),
        2 => Some(ControlRole::ReplayServer),
        3 => Some(ControlRole::Actor),
        4 => Some(ControlRole::Launcher),
        _ => None,
    }
}

/// Checks a received control message.
pub fn validate(h: &ControlHeader, values: &[u64], config_hash: u64) -> Result<(), Rejection> {
    if h.config_hash != config_hash {
        return Err(Rejection::ConfigHash);
    }
    if values.len() != 1 {
        return Err(Rejection::Size);
    }
    if kind(h.kind).is_none() || role(h.role).is_none() {
        return Err(Rejection::Field);
    }
    Ok(())
}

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

/// One role's end of the control channel: it publishes and reads.
#[derive(Debug)]
pub struct Control {
    sender: Sender<u64, ControlHeader>,
    receiver: Receiver<u64, ControlHeader>,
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
        let name = names::control(run)?;
        let qos = qos(n_actors);
        let wakers = [
            InboxName::Learner,
            InboxName::ReplayServer,
            InboxName::Actors,
        ]
        .into_iter()
        .map(|inbox| Waker::new(node, run, inbox, n_actors))
        .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            sender: Sender::new(node, &name, &qos, 1, None, "control")?,
            receiver: Receiver::new(
                node,
                &name,
                &qos,
                Box::new(move |h, v| validate(h, v, config_hash)),
                "control",
            )?,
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
        self.receiver.drain(|h, v| {
            if let (Some(kind), Some(role)) = (kind(h.kind), role(h.role)) {
                out.push(ControlMsg {
                    kind,
                    role,
                    index: h.index,
                    value: v[0],
                });
            }
        })?;
        Ok(out)
    }

    /// Hands this role's last message to roles that joined since, and connects to new senders.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.sender.update_connections()?;
        self.receiver.update_connections()
    }

    /// Messages dropped so far.
    pub fn rejected(&self) -> &crate::port::RejectCounts {
        self.receiver.rejected()
    }
}
