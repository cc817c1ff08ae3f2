//! The replay channels: the learner samples batches from the replay server and sends priorities.
//!
//! - `replay/sample` is request–response: a [`SampleRequest`] (batch size, β, the learner's step
//!   and how many priority messages it has sent) is answered by `[u32]` words — each sampled
//!   transition's record ([`crate::record`]) followed by its key and weight ([`KEY_WORDS`]) — with
//!   a [`SampleResponseHeader`]. The server applies the rate limiter: when the learner may not step
//!   yet it answers [`SampleStatus::Limited`] with no records, and wakes the learner again when new
//!   rollouts arrive. Every answer carries the server's counters (inserted transitions, rollouts,
//!   rollouts that ended an episode), which is how the learner knows what it has consumed.
//! - `replay/priorities` is publish–subscribe: `[PriorityRecord]` with a [`PrioritiesHeader`]
//!   carrying a sequence number. A request names the priorities sent before it, and the server
//!   applies those first, so a batch is always drawn after the previous batch's priorities.
//!
//! Both ends validate what they receive; a bad request gets no answer (the learner's wait times
//! out and names the problem), a bad response or priority message is dropped and counted.

use bytemuck::{Pod, Zeroable};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts, Rejection};
use crate::names::{self, InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};
use crate::record::{Record, RecordShape};
use crate::wake::Waker;

/// The learner asks for one batch.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::SampleRequest")]
pub struct SampleRequest {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// The learner's steps so far (the rate limiter's count of samples taken).
    pub learner_steps: u64,
    /// Priority messages the learner sent before this request.
    pub priorities_sent: u64,
    /// Importance-sampling exponent β for this batch.
    pub beta: f64,
    /// Transitions per batch.
    pub batch_size: u32,
    /// Batches wanted at most (the server sends as many as the rate limiter allows, up to this).
    pub max_batches: u32,
    /// Times the run had been resumed when the asking learner started (a server serves one).
    pub generation: u64,
}

/// Most batches one answer carries.
pub const MAX_BATCHES_PER_ANSWER: u32 = 16;

/// Words that follow each sampled record: its table slot, its insertion count (the low word,
/// then the high one; with the slot, the item's key) and its importance weight (`f32`, 1 when
/// uniform).
pub const KEY_WORDS: usize = 4;

/// The key and weight of one sampled transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledKey {
    /// Table slot.
    pub slot: u32,
    /// Insertion count of the item.
    pub insertion: u64,
    /// Importance-sampling weight.
    pub weight: f32,
}

impl SampledKey {
    /// Writes the key's [`KEY_WORDS`] words.
    pub fn write(&self, out: &mut [u32]) {
        out[0] = self.slot;
        out[1] = self.insertion as u32;
        out[2] = (self.insertion >> 32) as u32;
        out[3] = self.weight.to_bits();
    }

    fn read(words: &[u32]) -> Self {
        SampledKey {
            slot: words[0],
            insertion: u64::from(words[1]) | (u64::from(words[2]) << 32),
            weight: f32::from_bits(words[3]),
        }
    }
}

/// The sampled transitions of a checked answer.
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    words: &'a [u32],
    shape: &'a RecordShape,
}

impl<'a> Samples<'a> {
    /// The samples in `words` (a checked answer's) of records of `shape`.
    pub fn new(words: &'a [u32], shape: &'a RecordShape) -> Self {
        Samples { words, shape }
    }

    fn stride(&self) -> usize {
        self.shape.words() + KEY_WORDS
    }

    /// Transitions in the answer.
    pub fn len(&self) -> usize {
        self.words.len() / self.stride()
    }

    /// No transitions.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The transitions `range` (of a batch), each with its key.
    pub fn iter(
        &self,
        range: core::ops::Range<usize>,
    ) -> impl ExactSizeIterator<Item = (Record<'a>, SampledKey)> + 'a {
        let (stride, n) = (self.stride(), self.shape.words());
        let shape = self.shape;
        self.words[range.start * stride..range.end * stride]
            .chunks_exact(stride)
            .map(move |w| {
                let record = shape.records(&w[..n]).get(0);
                (record, SampledKey::read(&w[n..]))
            })
    }
}

/// Whether an answer holds a batch.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleStatus {
    /// The records are the batch.
    Batch = 0,
    /// The rate limiter does not allow another learner step yet; no records.
    Limited = 1,
}

impl SampleStatus {
    /// The status a header's `status` field names, if any.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(SampleStatus::Batch),
            1 => Some(SampleStatus::Limited),
            _ => None,
        }
    }
}

/// What travels with every answer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::SampleResponseHeader")]
pub struct SampleResponseHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Transitions inserted so far.
    pub inserted: u64,
    /// Rollouts inserted so far.
    pub rollouts: u64,
    /// Rollouts inserted so far that ended at least one episode.
    pub episode_end_rollouts: u64,
    /// Params version of the newest rollout inserted.
    pub params_version: u64,
    /// Rollouts this server never got: numbers an actor process skipped (a message lost on its
    /// way, between two that arrived). The learner counts them as consumed.
    pub rollouts_skipped: u64,
    /// Which server answered (each replay-server process draws one when it starts; the counters
    /// above are its own).
    pub server_id: u64,
    /// A [`SampleStatus`].
    pub status: u32,
    /// Records that follow.
    pub n_records: u32,
    /// Batches they make (consecutive, equal size).
    pub n_batches: u32,
    /// Zero.
    pub reserved: u32,
}

/// A priority update for one sampled item.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::PriorityRecord")]
pub struct PriorityRecord {
    /// Insertion count of the item when it was sampled.
    pub insertion: u64,
    /// Table slot.
    pub slot: u32,
    /// |TD error| of the item.
    pub td_error: f32,
}

/// What travels with every priorities message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::PrioritiesHeader")]
pub struct PrioritiesHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// 1 for the learner's first message, then counting.
    pub seq: u64,
    /// Records that follow.
    pub n_records: u32,
    /// Zero.
    pub reserved: u32,
}

/// What both ends accept.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayLimits {
    /// The run's config hash.
    pub config_hash: u64,
    /// The replay table's capacity (slots are below).
    pub capacity: u32,
    /// Largest batch.
    pub max_batch: u32,
    /// The run's records.
    pub shape: RecordShape,
}

/// Checks a request.
pub fn validate_request(r: &SampleRequest, lim: &ReplayLimits) -> Result<(), Rejection> {
    if r.config_hash != lim.config_hash {
        return Err(Rejection::ConfigHash);
    }
    if r.batch_size == 0
        || r.batch_size > lim.max_batch
        || r.max_batches == 0
        || r.max_batches > MAX_BATCHES_PER_ANSWER
    {
        return Err(Rejection::Size);
    }
    if !(r.beta.is_finite() && (0.0..=1.0).contains(&r.beta)) {
        return Err(Rejection::Field);
    }
    Ok(())
}

/// Checks an answer, and decodes its status.
pub fn validate_response(
    h: &SampleResponseHeader,
    words: &[u32],
    lim: &ReplayLimits,
) -> Result<SampleStatus, Rejection> {
    if h.config_hash != lim.config_hash {
        return Err(Rejection::ConfigHash);
    }
    let Some(status) = SampleStatus::from_wire(h.status) else {
        return Err(Rejection::Field);
    };
    let record_words = lim.shape.words();
    let stride = record_words + KEY_WORDS;
    if !words.len().is_multiple_of(stride) {
        return Err(Rejection::Size);
    }
    let n = words.len() / stride;
    let batches_fit = match status {
        SampleStatus::Limited => n == 0 && h.n_batches == 0,
        SampleStatus::Batch => {
            (1..=MAX_BATCHES_PER_ANSWER).contains(&h.n_batches)
                && n > 0
                && n.is_multiple_of(h.n_batches as usize)
                && n / h.n_batches as usize <= lim.max_batch as usize
        }
    };
    if h.n_records as usize != n || !batches_fit || h.episode_end_rollouts > h.rollouts {
        return Err(Rejection::Size);
    }
    for w in words.chunks_exact(stride) {
        let key = SampledKey::read(&w[record_words..]);
        if key.slot >= lim.capacity {
            return Err(Rejection::Index);
        }
        if !key.weight.is_finite() {
            return Err(Rejection::NonFinite);
        }
        if key.weight < 0.0 {
            return Err(Rejection::Field);
        }
    }
    // The transitions pass the rollouts' own check: what the server hands back is what an actor
    // may send.
    lim.shape.check_all(words, stride)?;
    Ok(status)
}

/// The priorities channel.
#[derive(Debug)]
pub struct PrioritiesChannel;

impl Channel for PrioritiesChannel {
    const NAME: &'static str = "priorities";
    const SERVICE: &'static str = "replay/priorities";
    type Header = PrioritiesHeader;
    type Record = PriorityRecord;
    type Limits = ReplayLimits;
    type Decoded = ();

    fn qos(_n_actors: usize) -> Qos {
        Qos {
            max_publishers: 2,
            max_subscribers: 2,
            history: 0,
            buffer: 64,
            overwrite_oldest: false,
        }
    }

    /// Checks the run's hash, the count, and each record's slot and TD error.
    fn validate(
        h: &PrioritiesHeader,
        records: &[PriorityRecord],
        lim: &ReplayLimits,
    ) -> Result<(), Rejection> {
        if h.config_hash != lim.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if h.n_records as usize != records.len() || records.len() > lim.max_batch as usize {
            return Err(Rejection::Size);
        }
        for r in records {
            if r.slot >= lim.capacity {
                return Err(Rejection::Index);
            }
            if !r.td_error.is_finite() {
                return Err(Rejection::NonFinite);
            }
        }
        Ok(())
    }
}

type SampleFactory = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    SampleRequest,
    (),
    [u32],
    SampleResponseHeader,
>;

fn open_sample(node: &Node<ipc::Service>, run: &RunId) -> Result<SampleFactory, PortError> {
    let name = names::service(run, names::REPLAY_SAMPLE)?;
    node.service_builder(&name)
        .request_response::<SampleRequest, [u32]>()
        .response_user_header::<SampleResponseHeader>()
        // Two of each, so a restarted learner or server can open it while the dead one is
        // cleaned up.
        .max_clients(2)
        .max_servers(2)
        .max_nodes(12)
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .open_or_create()
        .map_err(|e| PortError::new(format!("opening service {}", name.as_str()), e))
}

type InFlightRequest =
    PendingResponse<ipc::Service, SampleRequest, (), [u32], SampleResponseHeader>;

/// The learner's end: asks for batches, sends priorities.
pub struct ReplayClient {
    client: Client<ipc::Service, SampleRequest, (), [u32], SampleResponseHeader>,
    pending: Option<InFlightRequest>,
    priorities: Sender<PrioritiesChannel>,
    priorities_sent: u64,
    generation: u64,
    waker: Waker,
    limits: ReplayLimits,
    shape: RecordShape,
    rejected: RejectCounts,
}

impl core::fmt::Debug for ReplayClient {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ReplayClient")
            .field("pending", &self.pending.is_some())
            .field("priorities_sent", &self.priorities_sent)
            .finish_non_exhaustive()
    }
}

impl ReplayClient {
    /// Opens the replay services of `run` as the learner.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        limits: ReplayLimits,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let client = open_sample(node, run)?
            .client_builder()
            .create()
            .map_err(|e| PortError::new("creating the replay client", e))?;
        let priorities = Sender::open(node, run, n_actors, limits.max_batch as usize, None)?;
        Ok(Self {
            shape: limits.shape.clone(),
            client,
            pending: None,
            priorities,
            priorities_sent: 0,
            generation: 0,
            waker: Waker::new(node, run, InboxName::ReplayServer, n_actors)?,
            limits,
            rejected: RejectCounts::default(),
        })
    }

    /// A resumed learner of generation `generation` that had taken `n` steps: priority updates
    /// are counted on from `n` (requests name the updates sent before them; the server learns
    /// the count from the first request), and requests carry the generation.
    pub fn continue_from(&mut self, n: u64, generation: u64) {
        self.priorities_sent = n;
        self.generation = generation;
    }

    /// True while a request awaits its answer.
    pub fn has_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// Asks for up to `max_batches` batches (one request at a time) and wakes the server.
    pub fn request(
        &mut self,
        learner_steps: u64,
        batch_size: u32,
        max_batches: u32,
        beta: f64,
    ) -> Result<(), PortError> {
        assert!(self.pending.is_none(), "one request at a time");
        let pending = self
            .client
            .send_copy(SampleRequest {
                config_hash: self.limits.config_hash,
                learner_steps,
                priorities_sent: self.priorities_sent,
                beta,
                batch_size,
                max_batches,
                generation: self.generation,
            })
            .map_err(|e| PortError::new("sending a sample request", e))?;
        self.pending = Some(pending);
        self.waker.wake()
    }

    /// Takes the answer to the pending request if it has come: `take(header, records, status)`
    /// is called for a valid one and true returned. A bad answer is dropped and counted, and the request
    /// stays pending until [`ReplayClient::abandon`].
    pub fn poll(
        &mut self,
        take: impl FnOnce(&SampleResponseHeader, Samples<'_>, SampleStatus),
    ) -> Result<bool, PortError> {
        let Some(pending) = &self.pending else {
            return Ok(false);
        };
        let Some(response) = pending
            .receive()
            .map_err(|e| PortError::new("receiving a sample answer", e))?
        else {
            return Ok(false);
        };
        match validate_response(response.user_header(), response.payload(), &self.limits) {
            Ok(status) => {
                let samples = Samples {
                    words: response.payload(),
                    shape: &self.shape,
                };
                take(response.user_header(), samples, status);
                drop(response);
                self.pending = None;
                Ok(true)
            }
            Err(reason) => {
                self.rejected.count(reason, "replay answer");
                Ok(false)
            }
        }
    }

    /// Gives up on the pending request (the server never answered).
    pub fn abandon(&mut self) {
        self.pending = None;
    }

    /// Sends the priorities of the last batch.
    pub fn send_priorities(&mut self, records: &[PriorityRecord]) -> Result<(), PortError> {
        self.priorities_sent += 1;
        let header = PrioritiesHeader {
            config_hash: self.limits.config_hash,
            seq: self.priorities_sent,
            n_records: records.len() as u32,
            reserved: 0,
        };
        self.priorities.send_slice(header, records)?;
        Ok(())
    }

    /// Answers dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        &self.rejected
    }
}

type Active = ActiveRequest<ipc::Service, SampleRequest, (), [u32], SampleResponseHeader>;

/// A valid request the server has yet to answer.
pub struct Request {
    active: Active,
}

impl core::fmt::Debug for Request {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Request")
            .field("request", self.active.payload())
            .finish_non_exhaustive()
    }
}

impl Request {
    /// What was asked.
    pub fn get(&self) -> &SampleRequest {
        self.active.payload()
    }
}

/// The replay server's end: answers requests, receives priorities.
pub struct ReplayServerPort {
    server: Server<ipc::Service, SampleRequest, (), [u32], SampleResponseHeader>,
    priorities: Receiver<PrioritiesChannel>,
    waker: Waker,
    limits: ReplayLimits,
    rejected: RejectCounts,
}

impl core::fmt::Debug for ReplayServerPort {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ReplayServerPort")
            .field("limits", &self.limits)
            .finish_non_exhaustive()
    }
}

impl ReplayServerPort {
    /// Opens the replay services of `run` as the server.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        limits: ReplayLimits,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let server = open_sample(node, run)?
            .server_builder()
            .initial_max_slice_len(
                (limits.max_batch * MAX_BATCHES_PER_ANSWER) as usize
                    * (limits.shape.words() + KEY_WORDS),
            )
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| PortError::new("creating the replay server port", e))?;
        let priorities = Receiver::open(node, run, n_actors, limits.clone())?;
        Ok(Self {
            server,
            priorities,
            waker: Waker::new(node, run, InboxName::Learner, n_actors)?,
            limits,
            rejected: RejectCounts::default(),
        })
    }

    /// The next valid request, if any (bad ones are dropped, counted and left unanswered).
    pub fn next_request(&mut self) -> Result<Option<Request>, PortError> {
        while let Some(active) = self
            .server
            .receive()
            .map_err(|e| PortError::new("receiving sample requests", e))?
        {
            match validate_request(active.payload(), &self.limits) {
                Ok(()) => {
                    return Ok(Some(Request { active }));
                }
                Err(reason) => self.rejected.count(reason, "sample request"),
            }
        }
        Ok(None)
    }

    /// Answers `request` with `header` and `n_records` sampled transitions, transition `i`'s
    /// record written in place by `fill(i, words)`, which returns its key; wakes the learner.
    pub fn answer(
        &self,
        request: Request,
        header: SampleResponseHeader,
        n_records: usize,
        mut fill: impl FnMut(usize, &mut [u32]) -> SampledKey,
    ) -> Result<(), PortError> {
        if !request.active.is_connected() {
            // The learner gave up on this request (it asks again): nobody to answer.
            return Ok(());
        }
        let record_words = self.limits.shape.words();
        let stride = record_words + KEY_WORDS;
        let mut response = request
            .active
            .loan_slice(n_records * stride)
            .map_err(|e| PortError::new("loaning answer memory", e))?;
        *response.user_header_mut() = SampleResponseHeader {
            config_hash: self.limits.config_hash,
            n_records: n_records as u32,
            ..header
        };
        for (i, w) in response.payload_mut().chunks_exact_mut(stride).enumerate() {
            let (record, key) = w.split_at_mut(record_words);
            fill(i, record).write(key);
        }
        response
            .send()
            .map_err(|e| PortError::new("sending a sample answer", e))?;
        self.waker.wake()
    }

    /// Hands every valid priorities message waiting to `take`, in order.
    pub fn drain_priorities(
        &mut self,
        mut take: impl FnMut(&PrioritiesHeader, &[PriorityRecord]),
    ) -> Result<(), PortError> {
        self.priorities.drain(|h, r, ()| take(h, r))?;
        Ok(())
    }

    /// Wakes the learner (new rollouts arrived).
    pub fn wake_learner(&self) -> Result<(), PortError> {
        self.waker.wake()
    }

    /// Requests and priorities dropped so far.
    pub fn rejected(&self) -> RejectCounts {
        let mut all = self.rejected;
        all.add(self.priorities.rejected());
        all
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::tests::{discrete_shape, record};

    /// A change that spoils a message, and the reason it must be refused for.
    type Spoil<T> = (fn(&mut T), Rejection);

    fn limits() -> ReplayLimits {
        ReplayLimits {
            config_hash: 7,
            capacity: 100,
            max_batch: 4,
            shape: discrete_shape(),
        }
    }

    fn request() -> SampleRequest {
        SampleRequest {
            config_hash: 7,
            learner_steps: 3,
            priorities_sent: 3,
            beta: 0.4,
            batch_size: 4,
            max_batches: MAX_BATCHES_PER_ANSWER,
            generation: 0,
        }
    }

    #[test]
    fn requests_out_of_shape_are_refused_with_their_reason() {
        assert_eq!(validate_request(&request(), &limits()), Ok(()));
        let cases: [Spoil<SampleRequest>; 8] = [
            (|r| r.config_hash = 8, Rejection::ConfigHash),
            (|r| r.batch_size = 0, Rejection::Size),
            (|r| r.batch_size = 5, Rejection::Size),
            (|r| r.max_batches = 0, Rejection::Size),
            (
                |r| r.max_batches = MAX_BATCHES_PER_ANSWER + 1,
                Rejection::Size,
            ),
            (|r| r.beta = -0.1, Rejection::Field),
            (|r| r.beta = 1.5, Rejection::Field),
            (|r| r.beta = f64::NAN, Rejection::Field),
        ];
        for (i, (spoil, why)) in cases.into_iter().enumerate() {
            let mut r = request();
            spoil(&mut r);
            assert_eq!(validate_request(&r, &limits()), Err(why), "case {i}");
        }
    }

    /// An answer of `n_batches` batches of `per_batch` sampled CartPole transitions.
    fn batch_answer(n_batches: u32, per_batch: usize) -> (SampleResponseHeader, Vec<u32>) {
        let n = n_batches as usize * per_batch;
        let key = SampledKey {
            slot: 99,
            insertion: (1 << 32) + 9,
            weight: 0.5,
        };
        let mut words = Vec::new();
        for i in 0..n {
            words.extend(record(&discrete_shape(), i));
            let mut k = [0; KEY_WORDS];
            key.write(&mut k);
            words.extend(k);
        }
        let header = SampleResponseHeader {
            config_hash: 7,
            inserted: 50,
            rollouts: 5,
            episode_end_rollouts: 5,
            params_version: 2,
            rollouts_skipped: 0,
            server_id: 1,
            status: SampleStatus::Batch as u32,
            n_records: n as u32,
            n_batches,
            reserved: 0,
        };
        (header, words)
    }

    #[test]
    fn answers_out_of_shape_are_refused_with_their_reason() {
        let (good, words) = batch_answer(2, 4);
        assert_eq!(
            validate_response(&good, &words, &limits()),
            Ok(SampleStatus::Batch)
        );
        let shape = discrete_shape();
        let samples = Samples {
            words: &words,
            shape: &shape,
        };
        let (third, key) = samples.iter(2..3).next().expect("a sample");
        assert_eq!(third.words(), record(&shape, 2));
        assert_eq!(
            (key.slot, key.insertion, key.weight),
            (99, (1 << 32) + 9, 0.5)
        );
        let limited = SampleResponseHeader {
            status: SampleStatus::Limited as u32,
            n_records: 0,
            n_batches: 0,
            ..good
        };
        assert_eq!(
            validate_response(&limited, &[], &limits()),
            Ok(SampleStatus::Limited)
        );
        // Header changes.
        let header_cases: [(SampleResponseHeader, Rejection); 6] = [
            (
                SampleResponseHeader {
                    config_hash: 8,
                    ..good
                },
                Rejection::ConfigHash,
            ),
            (SampleResponseHeader { status: 2, ..good }, Rejection::Field),
            (
                SampleResponseHeader {
                    n_records: 7,
                    ..good
                },
                Rejection::Size,
            ),
            (
                SampleResponseHeader {
                    n_batches: 3,
                    ..good
                },
                Rejection::Size,
            ),
            (
                SampleResponseHeader {
                    episode_end_rollouts: 6,
                    ..good
                },
                Rejection::Size,
            ),
            (
                SampleResponseHeader {
                    n_batches: 1,
                    ..good
                },
                Rejection::Size,
            ),
        ];
        for (i, (h, why)) in header_cases.into_iter().enumerate() {
            assert_eq!(
                validate_response(&h, &words, &limits()),
                Err(why),
                "header case {i}"
            );
        }
        // A "limited" answer carries nothing; a batch answer carries something; a sample cut
        // short is no sample.
        assert_eq!(
            validate_response(&limited, &words, &limits()),
            Err(Rejection::Size)
        );
        let empty = SampleResponseHeader {
            n_records: 0,
            ..good
        };
        assert_eq!(
            validate_response(&empty, &[], &limits()),
            Err(Rejection::Size)
        );
        assert_eq!(
            validate_response(&good, &words[..words.len() - 1], &limits()),
            Err(Rejection::Size)
        );
        // Changes at the last sample: its key, its weight, its transition.
        let at = words.len() - KEY_WORDS - shape.words();
        let key_at = words.len() - KEY_WORDS;
        let cases: [(usize, u32, Rejection); 7] = [
            (key_at, 100, Rejection::Index),
            (key_at + 3, f32::NAN.to_bits(), Rejection::NonFinite),
            (key_at + 3, (-1.0f32).to_bits(), Rejection::Field),
            (at + 3, f32::NAN.to_bits(), Rejection::NonFinite),
            (at + 8, f32::INFINITY.to_bits(), Rejection::NonFinite),
            (at + 10, 1.5f32.to_bits(), Rejection::Field),
            (at + 12, 2, Rejection::Field),
        ];
        for (i, (word, value, why)) in cases.into_iter().enumerate() {
            let mut bad = words.clone();
            bad[word] = value;
            assert_eq!(
                validate_response(&good, &bad, &limits()),
                Err(why),
                "case {i}"
            );
        }
    }

    #[test]
    fn priorities_out_of_shape_are_refused_with_their_reason() {
        let records = vec![
            PriorityRecord {
                insertion: 1,
                slot: 99,
                td_error: 0.5,
            };
            4
        ];
        let good = PrioritiesHeader {
            config_hash: 7,
            seq: 1,
            n_records: 4,
            reserved: 0,
        };
        assert_eq!(
            PrioritiesChannel::validate(&good, &records, &limits()),
            Ok(())
        );
        let other = PrioritiesHeader {
            config_hash: 8,
            ..good
        };
        assert_eq!(
            PrioritiesChannel::validate(&other, &records, &limits()),
            Err(Rejection::ConfigHash)
        );
        let miscounted = PrioritiesHeader {
            n_records: 3,
            ..good
        };
        assert_eq!(
            PrioritiesChannel::validate(&miscounted, &records, &limits()),
            Err(Rejection::Size)
        );
        let too_many = vec![records[0]; 5];
        let five = PrioritiesHeader {
            n_records: 5,
            ..good
        };
        assert_eq!(
            PrioritiesChannel::validate(&five, &too_many, &limits()),
            Err(Rejection::Size)
        );
        let mut bad = records.clone();
        bad[2].slot = 100;
        assert_eq!(
            PrioritiesChannel::validate(&good, &bad, &limits()),
            Err(Rejection::Index)
        );
        bad[2] = PriorityRecord {
            td_error: f32::NEG_INFINITY,
            ..records[2]
        };
        assert_eq!(
            PrioritiesChannel::validate(&good, &bad, &limits()),
            Err(Rejection::NonFinite)
        );
    }
}
