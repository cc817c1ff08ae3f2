//! One run seed, many independent RNG streams.
//!
//! Every random choice of a run draws from a stream derived from the run's `--seed`, a stream tag
//! and an index (the actor index, say): `derive_seed` hashes the three with SplitMix64, so streams
//! never overlap in practice and adding an actor does not shift any other actor's randomness.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Network initialisation.
    Init = 1,
    /// Environment seeds (numpy-compatible CartPole resets).
    Env = 2,
    /// An actor's exploration and action sampling.
    Actor = 3,
    /// Replay sampling.
    Replay = 4,
    /// The learner's own choices (shuffling batches).
    Learner = 5,
    /// Evaluation episodes.
    Eval = 6,
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// The seed of stream `stream`, index `index`, of the run seeded with `run_seed`.
pub fn derive_seed(run_seed: u64, stream: Stream, index: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(run_seed) ^ stream as u64) ^ index)
}

/// An RNG for stream `stream`, index `index`.
pub fn rng(run_seed: u64, stream: Stream, index: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(derive_seed(run_seed, stream, index))
}

/// The CartPole seed of the first env of the actor with stream index `stream` (the actor index
/// in a new run, see `actor::Life::stream_index`); env `j` of its batch gets this plus `j`.
/// Kept below 2^32 so that it is also a valid `env.reset(seed=...)` for numpy-based tools.
pub fn env_seed(run_seed: u64, stream: u64) -> u64 {
    derive_seed(run_seed, Stream::Env, stream) & 0xffff_ffff
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_and_indices_give_different_seeds() {
        let a = derive_seed(0, Stream::Actor, 0);
        assert_ne!(a, derive_seed(0, Stream::Actor, 1));
        assert_ne!(a, derive_seed(0, Stream::Replay, 0));
        assert_ne!(a, derive_seed(1, Stream::Actor, 0));
        assert_eq!(a, derive_seed(0, Stream::Actor, 0));
    }
}
