//! A small seeded pseudo-random generator, written here so the simulator needs no external
//! crate and its streams never change under a dependency upgrade (recordings must be
//! reproducible from `config_json` alone).
//!
//! xoshiro256** (Blackman & Vigna 2018, <https://prng.di.unimi.it/>) seeded through
//! SplitMix64 (the kit's [`dyad_kit::rng::SplitMix64`]), as its authors recommend; normals
//! by Marsaglia's polar method.

use dyad_kit::rng::SplitMix64;

/// Independent named streams derived from one seed, so that, e.g., the participant's noise
/// and the task's target placement do not shift each other when one of them draws more.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Target placement and ball kicks (the task engine).
    Task = 1,
    /// The simulated participant's motor and timing noise.
    Participant = 2,
    /// A person's traits (open-loop ceiling, delays, strength...), drawn once per person.
    Person = 3,
    /// Calibration procedures (try-to-try variation).
    Calibration = 4,
    /// The object-hit task's ball schedule.
    Schedule = 5,
}

/// xoshiro256** generator with a cached second Box-Muller normal.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

impl Rng {
    /// A generator for `stream` of `seed`. Every (seed, stream) pair gives its own sequence.
    pub fn new(seed: u64, stream: Stream) -> Self {
        // Mix the stream id through SplitMix64 before combining, so that streams of nearby
        // seeds do not share shifted copies of one SplitMix64 sequence.
        let mut sm = SplitMix64::new(seed ^ SplitMix64::new(stream as u64).next_u64());
        let mut s = [0u64; 4];
        for word in &mut s {
            *word = sm.next_u64();
        }
        if s == [0; 4] {
            // The all-zero state is the one fixed point of xoshiro; never reachable from
            // SplitMix64 in practice, but cheap to rule out.
            s[0] = 1;
        }
        Rng {
            s,
            spare_normal: None,
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// +1 or -1 with equal probability.
    pub fn sign(&mut self) -> f64 {
        if self.next_u64() >> 63 == 0 {
            1.0
        } else {
            -1.0
        }
    }

    /// Standard normal (mean 0, variance 1) by Marsaglia's polar method (Box-Muller without
    /// the trigonometry, which dominated a trial's cost); both values of a pair are used.
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let k = (-2.0 * s.ln() / s).sqrt();
                self.spare_normal = Some(v * k);
                return u * k;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_other_seed_or_stream_differs() {
        let mut a = Rng::new(7, Stream::Task);
        let mut b = Rng::new(7, Stream::Task);
        let mut c = Rng::new(8, Stream::Task);
        let mut d = Rng::new(7, Stream::Participant);
        let xa: Vec<u64> = (0..16).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..16).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..16).map(|_| c.next_u64()).collect();
        let xd: Vec<u64> = (0..16).map(|_| d.next_u64()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        assert_ne!(xa, xd);
    }

    #[test]
    fn normal_has_unit_moments_and_uniform_stays_in_range() {
        let mut r = Rng::new(42, Stream::Participant);
        let n = 200_000;
        let (mut sum, mut sum2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            sum += z;
            sum2 += z * z;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "variance {var}");
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
        }
    }
}
