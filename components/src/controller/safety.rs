/// What the envelope did to a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyOutcome {
    pub torque_nm: f64,
    pub armed: bool,
    pub saturated: bool,
    /// The estimate was unusable (non-finite or flagged): zero torque.
    pub fault: bool,
}

/// Torque limit and fall cutoff around any control law. Beyond `cutoff` the robot has fallen:
/// zero torque and disarmed; it re-arms once |θ2| is back below `rearm` (hysteresis, so noise
/// at the threshold cannot chatter the motors on and off).
#[derive(Debug, Clone)]
pub struct SafetyEnvelope {
    limit: f64,
    cutoff: f64,
    rearm: f64,
    armed: bool,
    pub disarm_events: u64,
}

impl SafetyEnvelope {
    pub fn new(limit: f64, cutoff: f64, rearm: f64) -> Self {
        SafetyEnvelope {
            limit,
            cutoff,
            rearm,
            armed: true,
            disarm_events: 0,
        }
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The torque limit of the wheel pair, N·m.
    pub fn torque_limit_nm(&self) -> f64 {
        self.limit
    }

    /// Gates one command. `law` is only evaluated when the envelope is armed and the state is
    /// usable; returns (outcome, re-armed this cycle).
    pub fn apply(
        &mut self,
        x: &[f64; 4],
        faulty: bool,
        law: impl FnOnce() -> f64,
    ) -> (SafetyOutcome, bool) {
        let off = |armed, fault| SafetyOutcome {
            torque_nm: 0.0,
            armed,
            saturated: false,
            fault,
        };
        if faulty || x.iter().any(|v| !v.is_finite()) {
            return (off(self.armed, true), false);
        }
        let tilt = x[2].abs();
        let mut rearmed = false;
        if self.armed && tilt > self.cutoff {
            self.armed = false;
            self.disarm_events += 1;
        } else if !self.armed && tilt < self.rearm {
            self.armed = true;
            rearmed = true;
        }
        if !self.armed {
            return (off(false, false), false);
        }
        let raw = law();
        if !raw.is_finite() {
            return (off(true, true), rearmed);
        }
        let torque = raw.clamp(-self.limit, self.limit);
        (
            SafetyOutcome {
                torque_nm: torque,
                armed: true,
                saturated: torque != raw,
                fault: false,
            },
            rearmed,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Mostly ordinary values (tilts around the cutoff and the re-arm band, so the envelope
    /// arms, disarms and re-arms), sometimes anything, NaN or an infinity.
    fn any_value() -> impl Strategy<Value = f64> {
        prop_oneof![
            12 => -0.8..0.8f64,
            3 => -10.0..10.0f64,
            1 => any::<f64>(),
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
        ]
    }

    proptest! {
        // A fixed seed: the same cases on every run and machine (tests are deterministic).
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(2026),
            ..ProptestConfig::default()
        })]

        /// Whatever the law and the estimate say, over any sequence of cycles: the torque is
        /// finite and within the limit; a non-finite estimate or command gives exactly zero
        /// and is flagged; beyond the cutoff the envelope is disarmed and gives zero.
        #[test]
        fn the_torque_is_always_finite_and_within_the_limit(
            limit in 0.01..10.0f64,
            cycles in prop::collection::vec(
                (prop::array::uniform4(any_value()), any_value(), prop::bool::weighted(0.1)),
                1..50,
            ),
        ) {
            let mut env = SafetyEnvelope::new(limit, 0.6, 0.05);
            for (x, law, faulty) in cycles {
                let (o, _) = env.apply(&x, faulty, || law);
                prop_assert!(o.torque_nm.is_finite() && o.torque_nm.abs() <= limit, "{o:?}");
                let unusable = faulty || x.iter().any(|v| !v.is_finite());
                if unusable || (o.armed && !law.is_finite()) {
                    prop_assert_eq!(o.torque_nm, 0.0);
                    prop_assert!(o.fault);
                }
                if !unusable && x[2].abs() > 0.6 {
                    prop_assert!(!o.armed && o.torque_nm == 0.0, "{o:?}");
                }
            }
        }
    }

    fn at(tilt: f64) -> [f64; 4] {
        [0.0, 0.0, tilt, 0.0]
    }

    #[test]
    fn limits_and_cuts_off_with_hysteresis() {
        let mut e = SafetyEnvelope::new(2.5, 0.6, 0.05);
        assert_eq!(e.apply(&at(0.1), false, || 10.0).0.torque_nm, 2.5);
        assert!(e.apply(&at(0.1), false, || -10.0).0.saturated);
        // Fall: zero torque, disarmed, and it stays off between the thresholds.
        let (o, _) = e.apply(&at(0.7), false, || 1.0);
        assert_eq!((o.torque_nm, o.armed), (0.0, false));
        assert_eq!(e.apply(&at(0.3), false, || 1.0).0.torque_nm, 0.0);
        // Re-arms once upright again.
        let (o, rearmed) = e.apply(&at(0.01), false, || 1.0);
        assert!(rearmed && o.armed && o.torque_nm == 1.0);
        assert_eq!(e.disarm_events, 1);
    }

    #[test]
    fn nan_state_or_nan_law_gives_zero_torque() {
        let mut e = SafetyEnvelope::new(2.5, 0.6, 0.05);
        let o = e.apply(&[f64::NAN, 0.0, 0.0, 0.0], false, || 1.0).0;
        assert_eq!((o.torque_nm, o.fault), (0.0, true));
        let o = e.apply(&at(0.0), false, || f64::NAN).0;
        assert_eq!((o.torque_nm, o.fault), (0.0, true));
        let o = e.apply(&at(0.0), true, || 1.0).0;
        assert_eq!((o.torque_nm, o.fault), (0.0, true));
    }
}
