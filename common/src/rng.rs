//! Seeded random streams whose values are stable across releases.
//!
//! The bits come from ChaCha8 (a fixed algorithm); the conversions to floats and bounded integers
//! are written here rather than borrowed from `rand`'s distributions, whose value stability is
//! not promised across major versions. A scenario generated today is the same scenario next year.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

/// What a stream is used for; part of the seed so that streams never overlap.
#[derive(Clone, Copy, Debug)]
pub enum Stream {
    /// Scenario generation.
    Scenario,
    /// A robot's own decisions (Feas-Rnd draws, policy sampling), by robot id.
    Robot(u32),
    /// Which tasks a generated scenario releases online, and when (SPEC 7.2, `--online`).
    Online,
}

/// A deterministic random stream.
#[derive(Clone, Debug)]
pub struct StableRng(ChaCha8Rng);

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl StableRng {
    /// The stream for `purpose` under the run's `seed`.
    pub fn new(seed: u64, purpose: Stream) -> Self {
        let tag = match purpose {
            Stream::Scenario => 0x5343_454e_0000_0000_u64,
            Stream::Robot(k) => 0x524f_424f_0000_0000_u64 | u64::from(k),
            Stream::Online => 0x4f4e_4c4e_0000_0000_u64,
        };
        let mut state = seed ^ tag.rotate_left(17);
        let mut bytes = [0u8; 32];
        for chunk in bytes.chunks_exact_mut(8) {
            chunk.copy_from_slice(&splitmix64(&mut state).to_le_bytes());
        }
        Self(ChaCha8Rng::from_seed(bytes))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1), with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in [0, n), without modulo bias (rejection sampling). `n` must be > 0.
    pub fn below(&mut self, n: u64) -> u64 {
        debug_assert!(n > 0);
        let zone = u64::MAX - (u64::MAX % n);
        loop {
            let v = self.next_u64();
            if v < zone {
                return v % n;
            }
        }
    }
}

/// splitmix64: a tiny fixed stream for test and benchmark instances (matching graphs), where
/// a fixed stream matters and quality does not. Never used for scenarios or decisions.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in 0..n (modulo bias accepted), n > 0.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pins the stream: if this changes, every seeded scenario in the wild changes with it.
    #[test]
    fn stream_is_pinned() {
        let mut r = StableRng::new(7, Stream::Scenario);
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        let mut again = StableRng::new(7, Stream::Scenario);
        let twice: Vec<u64> = (0..3).map(|_| again.next_u64()).collect();
        assert_eq!(got, twice);
        let mut other = StableRng::new(7, Stream::Robot(0));
        assert_ne!(got[0], other.next_u64());
        // Recorded when the stream was introduced; it must never drift.
        assert_eq!(
            got,
            [
                10_171_428_013_416_424_862,
                14_978_260_264_030_252_059,
                14_319_773_265_844_192_491
            ],
            "StableRng stream changed: seeded scenarios would change"
        );
    }

    #[test]
    fn below_is_in_range_and_covers() {
        let mut r = StableRng::new(1, Stream::Robot(3));
        let mut seen = [false; 7];
        for _ in 0..1000 {
            let v = r.below(7) as usize;
            seen[v] = true;
        }
        assert!(seen.iter().all(|&s| s));
        for _ in 0..1000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
        }
    }
}
