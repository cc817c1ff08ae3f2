//! numpy's `SeedSequence` and `PCG64`, so that `reset(seed)` draws Gymnasium's initial state.
//!
//! Gymnasium seeds an env with `np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))`
//! and draws the initial state with `uniform(-0.05, 0.05, 4)`, i.e. `low + (high - low) * u` with
//! `u = (next_u64 >> 11) * 2^-53`. Reproducing that bit for bit needs exactly three pieces of numpy:
//!
//! - `SeedSequence(entropy).generate_state(4, uint64)` (numpy/random/bit_generator.pyx): the seed's
//!   32-bit words are hashed into a pool of four words, which is then expanded into the output words;
//! - `PCG64` seeded with `state = w0 << 64 | w1`, `inc = w2 << 64 | w3` through `pcg64_srandom_r`;
//! - PCG64's output: advance the 128-bit LCG, then the XSL-RR permutation of the new state.
//!
//! This module knows nothing about cart-poles; it is tested against the reset states recorded in
//! the Gymnasium reference file (see the crate's tests).

const POOL_SIZE: usize = 4;
const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;

/// numpy's `SeedSequence` for a plain non-negative integer seed (no spawn key).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedSequence {
    pool: [u32; POOL_SIZE],
}

fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
    let mut value = value ^ *hash_const;
    *hash_const = hash_const.wrapping_mul(MULT_A);
    value = value.wrapping_mul(*hash_const);
    value ^ (value >> XSHIFT)
}

fn mix(x: u32, y: u32) -> u32 {
    let result = MIX_MULT_L
        .wrapping_mul(x)
        .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    result ^ (result >> XSHIFT)
}

impl SeedSequence {
    /// `SeedSequence(seed)`: the seed is split into little-endian 32-bit words (`0` gives `[0]`).
    pub fn new(seed: u64) -> Self {
        let words: Vec<u32> = if seed >> 32 == 0 {
            vec![seed as u32]
        } else {
            vec![seed as u32, (seed >> 32) as u32]
        };
        let mut pool = [0u32; POOL_SIZE];
        let mut hash_const = INIT_A;
        for (i, slot) in pool.iter_mut().enumerate() {
            *slot = hashmix(words.get(i).copied().unwrap_or(0), &mut hash_const);
        }
        for i_src in 0..POOL_SIZE {
            for i_dst in 0..POOL_SIZE {
                if i_src != i_dst {
                    let hashed = hashmix(pool[i_src], &mut hash_const);
                    pool[i_dst] = mix(pool[i_dst], hashed);
                }
            }
        }
        // Entropy words beyond the pool size are mixed in afterwards; a u64 has at most two.
        Self { pool }
    }

    /// `generate_state(n_words, dtype=uint64)`: pairs of 32-bit words read as little-endian u64.
    pub fn generate_state_u64(&self, n_words: usize) -> Vec<u64> {
        let mut hash_const = INIT_B;
        let words: Vec<u32> = (0..2 * n_words)
            .map(|i| {
                let mut value = self.pool[i % POOL_SIZE] ^ hash_const;
                hash_const = hash_const.wrapping_mul(MULT_B);
                value = value.wrapping_mul(hash_const);
                value ^ (value >> XSHIFT)
            })
            .collect();
        words
            .chunks_exact(2)
            .map(|pair| u64::from(pair[0]) | (u64::from(pair[1]) << 32))
            .collect()
    }
}

const PCG_MULTIPLIER: u128 = 0x2360_ed05_1fc6_5da4_4385_df64_9fcc_f645;

/// numpy's `PCG64` bit generator (PCG XSL-RR 128/64), seeded the way numpy seeds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pcg64 {
    state: u128,
    inc: u128,
}

impl Pcg64 {
    /// `np.random.PCG64(np.random.SeedSequence(seed))`.
    pub fn from_seed(seed: u64) -> Self {
        let words = SeedSequence::new(seed).generate_state_u64(4);
        let initstate = (u128::from(words[0]) << 64) | u128::from(words[1]);
        let initseq = (u128::from(words[2]) << 64) | u128::from(words[3]);
        let mut rng = Self {
            state: 0,
            inc: (initseq << 1) | 1,
        };
        rng.advance();
        rng.state = rng.state.wrapping_add(initstate);
        rng.advance();
        rng
    }

    fn advance(&mut self) {
        self.state = self
            .state
            .wrapping_mul(PCG_MULTIPLIER)
            .wrapping_add(self.inc);
    }

    /// The next 64 random bits (numpy's `next_uint64`).
    pub fn next_u64(&mut self) -> u64 {
        self.advance();
        let folded = ((self.state >> 64) as u64) ^ (self.state as u64);
        folded.rotate_right((self.state >> 122) as u32)
    }

    /// A double in [0, 1) with 53 random bits (numpy's `next_double`, `Generator.random()`).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// `Generator.uniform(low, high)` for one value: `low + (high - low) * next_double()`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.next_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Golden values from numpy 2.4 (pip install numpy), generated by:
    //   import numpy as np
    //   for s in [0, 1, 42, 2**32 + 5]:
    //       ss = np.random.SeedSequence(s)
    //       print(s, list(map(int, ss.pool)), list(map(int, ss.generate_state(4, np.uint64))))
    //   g = np.random.Generator(np.random.PCG64(np.random.SeedSequence(42)))
    //   print([int(x) for x in g.bit_generator.random_raw(3)])
    const GOLDEN: [(u64, [u32; 4], [u64; 4]); 4] = [
        (
            0,
            [4265667335, 1328953910, 1320288413, 3365567143],
            [
                15793235383387715774,
                12390638538380655177,
                2361836109651742017,
                3188717715514472916,
            ],
        ),
        (
            1,
            [2704793989, 232979121, 2500767352, 1423772289],
            [
                7434755675892716031,
                10007452063617845036,
                5266248848659119178,
                15045448681910192573,
            ],
        ),
        (
            42,
            [1662858758, 128880814, 1875164712, 753753205],
            [
                11465652750463011511,
                15382171918060459190,
                9018504550953525431,
                3703499796004394495,
            ],
        ),
        (
            4294967301,
            [1943228144, 3666975122, 1548130432, 663351627],
            [
                17996766564426832300,
                12826844651305701079,
                10630945381835142969,
                6839746111962626529,
            ],
        ),
    ];

    #[test]
    fn seed_sequence_pool_and_state_match_numpy() {
        for (seed, pool, state) in GOLDEN {
            let seq = SeedSequence::new(seed);
            assert_eq!(seq.pool, pool, "pool of seed {seed}");
            assert_eq!(seq.generate_state_u64(4), state, "state of seed {seed}");
        }
    }

    #[test]
    fn pcg64_raw_output_matches_numpy() {
        let mut rng = Pcg64::from_seed(42);
        let raw: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
        assert_eq!(
            raw,
            [
                14276969152011380360,
                8095878257575067585,
                15838336090824644132
            ]
        );
    }

    #[test]
    fn next_f64_is_in_unit_interval() {
        let mut rng = Pcg64::from_seed(42);
        for _ in 0..10_000 {
            let u = rng.next_f64();
            assert!((0.0..1.0).contains(&u));
        }
    }
}
