//! The benchmark's own params channel: the run's params channel (its quality of service, its
//! payload, its per-message check) with a header that carries the publication's send time, so the
//! latency benchmark needs no field of the run's params header to mean something else.

use bytemuck::{Pod, Zeroable};
use ipc::channel::{Channel, Qos, Rejection, ZeroCopySend, all_finite};
use ipc::params::ParamsChannel;

/// What travels with every benchmark publication.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::bench::TimedParamsHeader")]
pub struct TimedParamsHeader {
    /// The benchmark run's config hash.
    pub config_hash: u64,
    /// The publication's number.
    pub version: u64,
    /// When it was sent: nanoseconds of CLOCK_REALTIME, common to every process of the machine.
    pub sent_ns: u64,
    /// Number of f32 that follow.
    pub n_params: u64,
}

/// What a reader of timed params accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedParamsLimits {
    /// The benchmark run's config hash.
    pub config_hash: u64,
    /// Params per publication.
    pub n_params: usize,
}

/// Params with their send time, beside (not instead of) the run's params channel.
#[derive(Debug)]
pub struct TimedParamsChannel;

impl Channel for TimedParamsChannel {
    const NAME: &'static str = "timed params";
    const SERVICE: &'static str = "bench/timed-params";
    type Header = TimedParamsHeader;
    type Record = f32;
    type Limits = TimedParamsLimits;
    type Decoded = ();

    fn qos(n_actors: usize) -> Qos {
        ParamsChannel::qos(n_actors)
    }

    /// What the run's params check does: the hash, the length, every value finite.
    fn validate(
        h: &TimedParamsHeader,
        params: &[f32],
        lim: &TimedParamsLimits,
    ) -> Result<(), Rejection> {
        if h.config_hash != lim.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if h.n_params != lim.n_params as u64 || params.len() != lim.n_params {
            return Err(Rejection::Size);
        }
        if !all_finite(params) {
            return Err(Rejection::NonFinite);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timed_params_are_checked_as_params_are() {
        let lim = TimedParamsLimits {
            config_hash: 3,
            n_params: 2,
        };
        let good = TimedParamsHeader {
            config_hash: 3,
            version: 1,
            sent_ns: 5,
            n_params: 2,
        };
        let check = |h: &TimedParamsHeader, p: &[f32]| TimedParamsChannel::validate(h, p, &lim);
        assert_eq!(check(&good, &[0.0, 1.0]), Ok(()));
        let other = TimedParamsHeader {
            config_hash: 4,
            ..good
        };
        assert_eq!(check(&other, &[0.0, 1.0]), Err(Rejection::ConfigHash));
        assert_eq!(check(&good, &[0.0]), Err(Rejection::Size));
        assert_eq!(check(&good, &[0.0, f32::NAN]), Err(Rejection::NonFinite));
    }
}
