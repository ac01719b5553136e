use crate::plan::{ExcitationConfig, ExcitationKind};

/// A small identification signal added to the control command: a PRBS (random ±amplitude,
/// switching at most every `bit_s`) or a linear chirp. A function of time only, so the same
/// seed and time give the same value in every process.
#[derive(Debug, Clone)]
pub struct Excitation {
    cfg: ExcitationConfig,
    seed: u64,
}

impl Excitation {
    pub fn new(cfg: &ExcitationConfig, seed: u64) -> Self {
        Excitation {
            cfg: cfg.clone(),
            seed,
        }
    }

    /// Torque to add at time t, N·m.
    pub fn at(&self, t: f64) -> f64 {
        let c = &self.cfg;
        let s = t - c.start_s;
        if s < 0.0 {
            return 0.0;
        }
        match c.kind {
            ExcitationKind::Prbs => {
                let bit = (s / c.bit_s).floor() as u64;
                // SplitMix64 of (seed, bit): one independent random bit per interval.
                let mut z = self.seed ^ bit.wrapping_mul(0x9E37_79B9_7F4A_7C15);
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^= z >> 31;
                if z & 1 == 0 {
                    c.amplitude_nm
                } else {
                    -c.amplitude_nm
                }
            }
            ExcitationKind::Chirp => {
                let sw = c.sweep_s;
                let tt = s % sw;
                let phase = 2.0
                    * core::f64::consts::PI
                    * (c.f0_hz * tt + (c.f1_hz - c.f0_hz) * tt * tt / (2.0 * sw));
                c.amplitude_nm * phase.sin()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prbs_is_binary_seeded_and_balanced() {
        let cfg = ExcitationConfig {
            kind: ExcitationKind::Prbs,
            amplitude_nm: 0.1,
            ..Default::default()
        };
        let a = Excitation::new(&cfg, 1);
        let b = Excitation::new(&cfg, 1);
        let vals: Vec<f64> = (0..10_000).map(|k| a.at(k as f64 * 1e-3)).collect();
        assert!(vals.iter().all(|v| v.abs() == 0.1));
        assert_eq!(vals[1234], b.at(1.234));
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        assert!(mean.abs() < 0.02, "mean {mean}");
        // Constant within a bit.
        assert_eq!(a.at(0.0201), a.at(0.0399));
    }
}
