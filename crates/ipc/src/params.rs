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

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::names::{self, RunId};

/// What travels with every params message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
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
}

/// Most actors a run can have reading params.
pub const MAX_READERS: usize = 260;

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

/// A failure of the iceoryx2 layer, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct PortError {
    /// The operation.
    pub what: &'static str,
    /// iceoryx2's error.
    pub detail: String,
}

fn port_err(what: &'static str) -> impl FnOnce(String) -> PortError {
    move |detail| PortError { what, detail }
}

/// Why a received params message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Another run's config.
    ConfigHash,
    /// Another network layout.
    LayoutHash,
    /// Length differs from the header or the network.
    Length,
    /// A NaN or infinity.
    NonFinite,
}

/// Checks a received header and payload against what this end expects.
pub fn validate(header: &ParamsHeader, payload: &[f32], expect: &Expect) -> Result<(), Rejection> {
    if header.config_hash != expect.config_hash {
        return Err(Rejection::ConfigHash);
    }
    if header.layout_hash != expect.layout_hash {
        return Err(Rejection::LayoutHash);
    }
    if header.n_params != expect.n_params as u64 || payload.len() != expect.n_params {
        return Err(Rejection::Length);
    }
    if !payload.iter().all(|v| v.is_finite()) {
        return Err(Rejection::NonFinite);
    }
    Ok(())
}

type ParamsService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [f32],
    ParamsHeader,
>;

fn open_service(node: &Node<ipc::Service>, run: &RunId) -> Result<ParamsService, PortError> {
    let name =
        names::params(run).map_err(|e| port_err("naming the params service")(e.to_string()))?;
    node.service_builder(&name)
        .publish_subscribe::<[f32]>()
        .user_header::<ParamsHeader>()
        .max_publishers(1)
        .max_subscribers(MAX_READERS)
        .max_nodes(MAX_READERS + 8)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| port_err("opening the params service")(format!("{e:?}")))
}

/// The learner's end.
#[derive(Debug)]
pub struct ParamsPublisher {
    publisher: Publisher<ipc::Service, [f32], ParamsHeader>,
    expect: Expect,
}

impl ParamsPublisher {
    /// Opens the run's params service for publishing params of this shape.
    pub fn new(node: &Node<ipc::Service>, run: &RunId, expect: Expect) -> Result<Self, PortError> {
        let service = open_service(node, run)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(expect.n_params)
            .create()
            .map_err(|e| port_err("creating the params publisher")(format!("{e:?}")))?;
        Ok(Self { publisher, expect })
    }

    /// Publishes `params` as version `params_version`, written straight into shared memory.
    /// Returns the number of readers it reached.
    pub fn publish(&self, params: &[f32], params_version: u64) -> Result<usize, PortError> {
        assert_eq!(
            params.len(),
            self.expect.n_params,
            "params of the announced shape"
        );
        let mut sample = self
            .publisher
            .loan_slice_uninit(params.len())
            .map_err(|e| port_err("loaning params memory")(format!("{e:?}")))?;
        *sample.user_header_mut() = ParamsHeader {
            config_hash: self.expect.config_hash,
            layout_hash: self.expect.layout_hash,
            params_version,
            n_params: params.len() as u64,
        };
        let sample = sample.write_from_slice(params);
        sample
            .send()
            .map_err(|e| port_err("sending params")(format!("{e:?}")))
    }

    /// Hands the latest params to readers that joined since the last send.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.publisher
            .update_connections()
            .map_err(|e| port_err("updating params connections")(format!("{e:?}")))
    }
}

/// An actor's end.
#[derive(Debug)]
pub struct ParamsSubscriber {
    subscriber: Subscriber<ipc::Service, [f32], ParamsHeader>,
    expect: Expect,
    rejected: [u64; 4],
}

impl ParamsSubscriber {
    /// Opens the run's params service for reading params of this shape.
    pub fn new(node: &Node<ipc::Service>, run: &RunId, expect: Expect) -> Result<Self, PortError> {
        let service = open_service(node, run)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| port_err("creating the params subscriber")(format!("{e:?}")))?;
        Ok(Self {
            subscriber,
            expect,
            rejected: [0; 4],
        })
    }

    /// Copies the newest valid params into `out` and returns their version; `None` when nothing
    /// new (or nothing valid) arrived. Invalid messages are counted and dropped.
    pub fn latest(&mut self, out: &mut [f32]) -> Result<Option<u64>, PortError> {
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| port_err("receiving params")(format!("{e:?}")))?
        {
            let header = *sample.user_header();
            match validate(&header, sample.payload(), &self.expect) {
                Ok(()) => {
                    out.copy_from_slice(sample.payload());
                    newest = Some(header.params_version);
                }
                Err(reason) => self.rejected[reason as usize] += 1,
            }
        }
        Ok(newest)
    }

    /// Messages dropped so far, by reason.
    pub fn rejected(&self, reason: Rejection) -> u64 {
        self.rejected[reason as usize]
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
            if let Ok(Some(v)) = sub.latest(out) {
                return Some(v);
            }
            pubr.update_connections().expect("update");
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    #[test]
    fn latest_params_reach_a_late_reader_and_bad_ones_are_counted() {
        let run = unique_run("params");
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 5,
        };
        let learner = names::node(&run, "learner").expect("node");
        let actor = names::node(&run, "actor-0").expect("node");
        let publisher = ParamsPublisher::new(&learner, &run, expect).expect("publisher");
        publisher
            .publish(&[1.0, 2.0, 3.0, 4.0, 5.0], 7)
            .expect("send");
        // The reader joins after the publication: history hands it over.
        let mut subscriber = ParamsSubscriber::new(&actor, &run, expect).expect("subscriber");
        let mut out = [0.0f32; 5];
        assert_eq!(wait_for(&mut subscriber, &publisher, &mut out), Some(7));
        assert_eq!(out, [1.0, 2.0, 3.0, 4.0, 5.0]);

        // Watch semantics: of two quick publications only the newest is seen.
        publisher.publish(&[0.0; 5], 8).expect("send");
        publisher.publish(&[9.0; 5], 9).expect("send");
        assert_eq!(subscriber.latest(&mut out).expect("receive"), Some(9));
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
        )
        .expect("publisher");
        intruder.publish(&[5.0; 5], 10).expect("send");
        assert_eq!(wait_for(&mut subscriber, &intruder, &mut out), None);
        assert_eq!(subscriber.rejected(Rejection::ConfigHash), 1);
        drop(intruder);
        let broken = ParamsPublisher::new(&learner, &run, expect).expect("publisher");
        broken
            .publish(&[1.0, f32::NAN, 0.0, 0.0, 0.0], 11)
            .expect("send");
        assert_eq!(wait_for(&mut subscriber, &broken, &mut out), None);
        assert_eq!(subscriber.rejected(Rejection::NonFinite), 1);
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
        };
        assert_eq!(validate(&good, &[0.0, 1.0], &expect), Ok(()));
        assert_eq!(
            validate(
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
            validate(
                &ParamsHeader {
                    layout_hash: 3,
                    ..good
                },
                &[0.0, 1.0],
                &expect
            ),
            Err(Rejection::LayoutHash)
        );
        assert_eq!(validate(&good, &[0.0], &expect), Err(Rejection::Length));
        assert_eq!(
            validate(&good, &[0.0, f32::NAN], &expect),
            Err(Rejection::NonFinite)
        );
    }

    #[test]
    fn two_runs_never_see_each_other() {
        let (a, b) = (unique_run("a"), unique_run("b"));
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 3,
        };
        let node_a = names::node(&a, "learner").expect("node");
        let node_b = names::node(&b, "actor-0").expect("node");
        let publisher = ParamsPublisher::new(&node_a, &a, expect).expect("publisher");
        let mut subscriber = ParamsSubscriber::new(&node_b, &b, expect).expect("subscriber");
        publisher.publish(&[1.0; 3], 1).expect("send");
        let mut out = [0.0; 3];
        assert_eq!(wait_for(&mut subscriber, &publisher, &mut out), None);
    }
}
