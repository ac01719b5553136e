//! A small deterministic random number generator (xoshiro256++ seeded by SplitMix64, after
//! Blackman & Vigna) with Gaussian samples, so that seeded simulations repeat bit for bit on
//! every machine without depending on a crate's version of its algorithms.

#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        Rng {
            s: [next(), next(), next(), next()],
            spare: None,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller, both values used).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * core::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stream is pinned: a seeded simulation must give the same log on every machine and
    /// after every refactor. The values were computed by an independent implementation of
    /// SplitMix64 and xoshiro256++ (Python, from the algorithms' published descriptions);
    /// SplitMix64's first output for seed 0, 0xe220a8397b1dcdaf, is its published test value.
    #[test]
    fn the_stream_matches_known_answers() {
        let mut z = 0u64;
        let mut splitmix = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        assert_eq!(splitmix(), 0xe220_a839_7b1d_cdaf);
        for (seed, want) in [
            (
                0,
                [
                    0x5317_5d61_490b_23df,
                    0x61da_6f3d_c380_d507,
                    0x5c0f_df91_ec9a_7bfc,
                ],
            ),
            (
                1,
                [
                    0xcfc5_d07f_6f03_c29b,
                    0xbf42_4132_963f_e08d,
                    0x19a3_7d57_57aa_f520,
                ],
            ),
            (
                42,
                [
                    0xd076_4d4f_4476_689f,
                    0x519e_4174_576f_3791,
                    0xfbe0_7cfb_0c24_ed8c,
                ],
            ),
        ] {
            let mut r = Rng::new(seed);
            assert_eq!(
                [r.next_u64(), r.next_u64(), r.next_u64()],
                want,
                "seed {seed}"
            );
        }
        let mut r = Rng::new(1);
        assert_eq!(r.uniform(), 0.8116121588818848);
        assert_eq!(r.uniform(), 0.7471047161582187);
        // Box–Muller on the same two uniforms (u1 = 1 − the first): cos, then sin.
        let mut r = Rng::new(1);
        let (g0, g1) = (r.gaussian(), r.gaussian());
        assert!((g0 - -0.03323709594059198).abs() < 1e-15, "{g0}");
        assert!((g1 - -1.8268552784710965).abs() < 1e-15, "{g1}");
    }

    #[test]
    fn seeded_sequences_repeat_and_gaussian_has_unit_variance() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let mut c = Rng::new(8);
        assert_eq!(a.next_u64(), b.next_u64());
        assert_ne!(a.next_u64(), c.next_u64());
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|_| a.gaussian()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }
}
