//! The params channel: the learner publishes params, every actor reads the latest.
//!
//! Publish-subscribe of `[f32]` with a [`ParamsHeader`] as iceoryx2 user header. Watch semantics:
//! history 1 and a subscriber buffer of 1 with safe overflow, so a reader only ever sees the newest
//! params, and a late joiner gets the last ones once the publisher hands history over (it does on
//! each send and on [`ParamsPublisher::update_connections`], which an idle learner calls).
//! The learner writes straight into loaned shared memory; no extra copy.
//!
//! Every received sample is validated before use: config and layout hash, length, finite values.
//! A bad one is dropped and counted, never used.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts, Rejection, all_finite};
use crate::names::{self, InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};

/// What travels with every params message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::ParamsHeader")]
pub struct ParamsHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Hash of the network layout.
    pub layout_hash: u64,
    /// Learner steps at publication.
    pub params_version: u64,
    /// Number of f32 that follow.
    pub n_params: u64,
    /// Messages of the actors the learner had fully consumed at publication (what a lock-step
    /// actor waits for), counted since this learner started.
    pub acked: u64,
    /// Env steps of the whole run the learner had counted at publication.
    pub run_env_steps: u64,
    /// Times the run had been resumed when this learner started (0 for a new run).
    pub generation: u64,
    /// Bit `k`: the learner has had episodes from actor `k` in this generation (indices from 63
    /// on share bit 63).
    pub actors_seen: u64,
}

/// What a params message says besides the params: written by the learner, read by the actors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ParamsStamp {
    /// Learner steps of these params.
    pub params_version: u64,
    /// The learner's ack count (messages fully consumed since it started).
    pub acked: u64,
    /// Env steps of the whole run the learner had counted (a joining actor's ε clock starts
    /// there).
    pub run_env_steps: u64,
    /// Times the run had been resumed (a resumed run's actors draw fresh random streams).
    pub generation: u64,
    /// Bit `k`: actor `k` has reported episodes to this learner (a new process for index `k`
    /// then knows it replaces one; indices from 63 on share bit 63).
    pub actors_seen: u64,
}

/// The bit of actor `actor_idx` in [`ParamsStamp::actors_seen`].
pub fn actor_bit(actor_idx: usize) -> u64 {
    1 << actor_idx.min(63)
}

impl ParamsStamp {
    /// Version `params_version`, everything else zero.
    pub fn at(params_version: u64) -> Self {
        Self {
            params_version,
            ..Self::default()
        }
    }
}

/// What a channel end must agree on with its peers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expect {
    /// The run's config hash.
    pub config_hash: u64,
    /// The network's layout hash.
    pub layout_hash: u64,
    /// The network's param count.
    pub n_params: usize,
}

/// The params channel.
#[derive(Debug)]
pub struct ParamsChannel;

impl Channel for ParamsChannel {
    const NAME: &'static str = "params";
    const SERVICE: &'static str = "params";
    type Header = ParamsHeader;
    type Record = f32;
    type Limits = Expect;
    type Decoded = ();

    fn qos(n_actors: usize) -> Qos {
        Qos {
            // Two, so that a restarted learner (or an intruder, which is then rejected) can open
            // it.
            max_publishers: 2,
            max_subscribers: names::max_roles(n_actors),
            history: 1,
            buffer: 1,
            overwrite_oldest: true,
        }
    }

    /// Checks the run's hashes, the length and that every value is finite.
    fn validate(header: &ParamsHeader, payload: &[f32], expect: &Expect) -> Result<(), Rejection> {
        if header.config_hash != expect.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if header.layout_hash != expect.layout_hash {
            return Err(Rejection::LayoutHash);
        }
        if header.n_params != expect.n_params as u64 || payload.len() != expect.n_params {
            return Err(Rejection::Size);
        }
        if !all_finite(payload) {
            return Err(Rejection::NonFinite);
        }
        Ok(())
    }
}

/// The learner's end.
#[derive(Debug)]
pub struct ParamsPublisher {
    sender: Sender<ParamsChannel>,
    expect: Expect,
}

impl ParamsPublisher {
    /// Opens the params service of `run` (with `n_actors` actors) for publishing params of this
    /// shape.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        expect: Expect,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let sender = Sender::open(
            node,
            run,
            n_actors,
            expect.n_params,
            Some(InboxName::Actors),
        )?;
        Ok(Self { sender, expect })
    }

    /// Publishes `params` with `stamp`, written straight into shared memory, and wakes the
    /// actors. Returns the number of readers it reached.
    pub fn publish(&self, params: &[f32], stamp: ParamsStamp) -> Result<usize, PortError> {
        assert_eq!(
            params.len(),
            self.expect.n_params,
            "params of the announced shape"
        );
        let header = ParamsHeader {
            config_hash: self.expect.config_hash,
            layout_hash: self.expect.layout_hash,
            params_version: stamp.params_version,
            n_params: params.len() as u64,
            acked: stamp.acked,
            run_env_steps: stamp.run_env_steps,
            generation: stamp.generation,
            actors_seen: stamp.actors_seen,
        };
        self.sender.send_slice(header, params)
    }

    /// Hands the latest params to readers that joined since the last send.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.sender.update_connections()
    }
}

/// An actor's end.
#[derive(Debug)]
pub struct ParamsSubscriber {
    receiver: Receiver<ParamsChannel>,
}

impl ParamsSubscriber {
    /// Opens the params service of `run` (with `n_actors` actors) for reading params of this
    /// shape.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        expect: Expect,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let receiver = Receiver::open(node, run, n_actors, expect)?;
        Ok(Self { receiver })
    }

    /// Copies the newest valid params into `out`; `None` when nothing new (or nothing valid)
    /// arrived. Invalid messages are counted and dropped.
    pub fn latest(&mut self, out: &mut [f32]) -> Result<Option<ParamsStamp>, PortError> {
        let mut newest = None;
        self.receiver.drain(|h, payload, ()| {
            out.copy_from_slice(payload);
            newest = Some(ParamsStamp {
                params_version: h.params_version,
                acked: h.acked,
                run_env_steps: h.run_env_steps,
                generation: h.generation,
                actors_seen: h.actors_seen,
            });
        })?;
        Ok(newest)
    }

    /// Messages dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        self.receiver.rejected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::time::Duration;

    fn unique_run(tag: &str) -> RunId {
        RunId::new(&format!("t{}-{tag}", std::process::id())).expect("valid")
    }

    fn wait_for(
        sub: &mut ParamsSubscriber,
        pubr: &ParamsPublisher,
        out: &mut [f32],
    ) -> Option<u64> {
        // Lazy attach: the subscriber connects on its first receive; the publisher hands history
        // over on update_connections. Bounded, so a broken channel fails instead of hanging.
        for _ in 0..200 {
            if let Ok(Some(r)) = sub.latest(out) {
                return Some(r.params_version);
            }
            pubr.update_connections().expect("update");
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    #[test]
    fn latest_params_reach_a_late_reader_and_bad_ones_are_counted() {
        let run = unique_run("params");
        let _clean = crate::cleanup::CleanOnDrop(run.clone());
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 5,
        };
        let learner = names::node(&run, names::Role::Learner).expect("node");
        let actor = names::node(&run, names::Role::Actor(0)).expect("node");
        let publisher = ParamsPublisher::new(&learner, &run, expect, 2).expect("publisher");
        publisher
            .publish(&[1.0, 2.0, 3.0, 4.0, 5.0], ParamsStamp::at(7))
            .expect("send");
        // The reader joins after the publication: history hands it over.
        let mut subscriber = ParamsSubscriber::new(&actor, &run, expect, 2).expect("subscriber");
        let mut out = [0.0f32; 5];
        assert_eq!(wait_for(&mut subscriber, &publisher, &mut out), Some(7));
        assert_eq!(out, [1.0, 2.0, 3.0, 4.0, 5.0]);

        // Watch semantics: of two quick publications only the newest is seen.
        publisher
            .publish(&[0.0; 5], ParamsStamp::at(8))
            .expect("send");
        publisher
            .publish(&[9.0; 5], ParamsStamp::at(9))
            .expect("send");
        assert_eq!(
            subscriber
                .latest(&mut out)
                .expect("receive")
                .map(|r| r.params_version),
            Some(9)
        );
        assert_eq!(out, [9.0; 5]);

        // A publisher of another config under the same run id is rejected and counted, and so
        // are non-finite params; the last good params stay in place.
        drop(publisher);
        let intruder = ParamsPublisher::new(
            &learner,
            &run,
            Expect {
                config_hash: 99,
                ..expect
            },
            2,
        )
        .expect("publisher");
        intruder
            .publish(&[5.0; 5], ParamsStamp::at(10))
            .expect("send");
        assert_eq!(wait_for(&mut subscriber, &intruder, &mut out), None);
        assert_eq!(subscriber.rejected().get(Rejection::ConfigHash), 1);
        drop(intruder);
        let broken = ParamsPublisher::new(&learner, &run, expect, 2).expect("publisher");
        broken
            .publish(&[1.0, f32::NAN, 0.0, 0.0, 0.0], ParamsStamp::at(11))
            .expect("send");
        assert_eq!(wait_for(&mut subscriber, &broken, &mut out), None);
        assert_eq!(subscriber.rejected().get(Rejection::NonFinite), 1);
        assert_eq!(out, [9.0; 5]);
    }

    #[test]
    fn validation_names_each_problem() {
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 2,
        };
        let good = ParamsHeader {
            config_hash: 1,
            layout_hash: 2,
            params_version: 0,
            n_params: 2,
            acked: 0,
            run_env_steps: 0,
            generation: 0,
            actors_seen: 0,
        };
        assert_eq!(ParamsChannel::validate(&good, &[0.0, 1.0], &expect), Ok(()));
        assert_eq!(
            ParamsChannel::validate(
                &ParamsHeader {
                    config_hash: 3,
                    ..good
                },
                &[0.0, 1.0],
                &expect
            ),
            Err(Rejection::ConfigHash)
        );
        assert_eq!(
            ParamsChannel::validate(
                &ParamsHeader {
                    layout_hash: 3,
                    ..good
                },
                &[0.0, 1.0],
                &expect
            ),
            Err(Rejection::LayoutHash)
        );
        assert_eq!(
            ParamsChannel::validate(&good, &[0.0], &expect),
            Err(Rejection::Size)
        );
        assert_eq!(
            ParamsChannel::validate(&good, &[0.0, f32::NAN], &expect),
            Err(Rejection::NonFinite)
        );
    }

    #[test]
    fn two_runs_never_see_each_other() {
        let (a, b) = (unique_run("a"), unique_run("b"));
        let _clean = (
            crate::cleanup::CleanOnDrop(a.clone()),
            crate::cleanup::CleanOnDrop(b.clone()),
        );
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 3,
        };
        let node_a = names::node(&a, names::Role::Learner).expect("node");
        let node_b = names::node(&b, names::Role::Actor(0)).expect("node");
        let publisher = ParamsPublisher::new(&node_a, &a, expect, 2).expect("publisher");
        let mut subscriber = ParamsSubscriber::new(&node_b, &b, expect, 2).expect("subscriber");
        publisher
            .publish(&[1.0; 3], ParamsStamp::at(1))
            .expect("send");
        let mut out = [0.0; 3];
        assert_eq!(wait_for(&mut subscriber, &publisher, &mut out), None);
    }
}
