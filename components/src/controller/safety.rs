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

    /// |θ2| under which a fallen robot re-arms, rad.
    pub fn rearm_below_rad(&self) -> f64 {
        self.rearm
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

/// Wheels this far off their reference speed, as a share of the speed at which the motors'
/// back-EMF eats the whole torque limit (where wheels in the air end up), with the body
/// still, mean the robot is held off the ground.
pub const PICKUP_SPEED_SHARE: f64 = 0.5;
/// The body still: its rate under this, rad/s.
pub const PICKUP_BODY_STILL_RAD_S: f64 = 0.25;
/// And about upright: |θ2| under this, rad.
pub const PICKUP_UPRIGHT_RAD: f64 = 0.05;
/// For this long, s.
pub const PICKUP_HOLD_S: f64 = 0.25;
/// Set down: re-armed once upright (the fall cut-off's re-arm band) with the wheels still for
/// this long, s.
pub const PICKUP_REARM_S: f64 = 1.0;
/// Wheels still: relative to the body, under this, rad/s.
pub const PICKUP_STILL_RAD_S: f64 = 0.3;

/// The pick-up check: wheels spinning free while the body is still. On the ground a balancing
/// law keeps the wheels near their reference speed, and any speed error it has leans the body
/// (that is how it corrects it); held off the ground the body stays where the hand holds it,
/// the law's wheel-speed feedback races the wheels, and they run until the motors' back-EMF
/// eats the torque limit (limit / c, c the pair's damping: 2.7 rad/s on the thesis's robot).
/// A speed error past [`PICKUP_SPEED_SHARE`] of that with the body still for
/// [`PICKUP_HOLD_S`] is a pick-up. A robot whose wheels spin on ice with the body upright
/// looks the same, and is as well stopped. Pure.
#[derive(Debug, Clone)]
pub struct PickUpWatch {
    /// The speed error that counts, rad/s.
    threshold_rad_s: f64,
    dt: f64,
    /// How long the wheels have been spinning free, s.
    spinning_s: f64,
    held: bool,
    still_s: f64,
    /// Pick-ups seen.
    pub events: u64,
    /// The largest speed error with the body still while not held, rad/s: how close the run
    /// came to a pick-up (it fires at [`PickUpWatch::threshold_rad_s`]).
    pub peak_error_rad_s: f64,
}

impl PickUpWatch {
    /// For `params`'s robot within `torque_limit_nm`, at the control period `dt`.
    pub fn new(params: &twip_model::params::Params, torque_limit_nm: f64, dt: f64) -> Self {
        // The pair's losses between wheel and body, as the drive's feedforward has them. A
        // robot the feedforward refuses (no weight: validation refuses it first) gets no
        // damping, so a threshold no wheel reaches: no pick-up check rather than a false one.
        let damping = super::Feedforward::new(params).map_or(0.0, |f| f.damping);
        PickUpWatch {
            threshold_rad_s: PICKUP_SPEED_SHARE * torque_limit_nm / damping.max(1e-9),
            dt,
            spinning_s: 0.0,
            held: false,
            still_s: 0.0,
            events: 0,
            peak_error_rad_s: 0.0,
        }
    }

    /// The speed error that counts, rad/s.
    pub fn threshold_rad_s(&self) -> f64 {
        self.threshold_rad_s
    }

    pub fn held(&self) -> bool {
        self.held
    }

    /// One cycle on a usable estimate `x`, with the wheels' reference speed (0 balancing in
    /// place), rad/s; returns (held, newly set down: the law starts again).
    pub fn update(
        &mut self,
        x: &[f64; 4],
        reference_rad_s: f64,
        rearm_below_rad: f64,
    ) -> (bool, bool) {
        if !self.held {
            // Still and about upright: a robot chasing its fall races its wheels too, leaning.
            let body_still =
                x[3].abs() < PICKUP_BODY_STILL_RAD_S && x[2].abs() < PICKUP_UPRIGHT_RAD;
            let error = if body_still {
                (x[1] - reference_rad_s).abs()
            } else {
                0.0
            };
            self.peak_error_rad_s = self.peak_error_rad_s.max(error);
            self.spinning_s = if error > self.threshold_rad_s {
                self.spinning_s + self.dt
            } else {
                0.0
            };
            if self.spinning_s >= PICKUP_HOLD_S {
                self.held = true;
                self.events += 1;
                self.still_s = 0.0;
                self.spinning_s = 0.0;
            }
            return (self.held, false);
        }
        let still = (x[1] - x[3]).abs() < PICKUP_STILL_RAD_S && x[2].abs() < rearm_below_rad;
        self.still_s = if still { self.still_s + self.dt } else { 0.0 };
        if self.still_s >= PICKUP_REARM_S {
            self.held = false;
            return (false, true);
        }
        (true, false)
    }

    /// A fault or a fall: the spinning and the stillness counts start again.
    pub fn forget(&mut self) {
        self.spinning_s = 0.0;
        self.still_s = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The thesis's robot: the wheels race at a standstill with the body held still and
    /// upright (fires after the hold time, not before); a body that moves, or leans, or wheels
    /// at their reference speed (driving) never count; set down, it re-arms after a second
    /// upright with the wheels still, and a fault starts the count again.
    #[test]
    fn wheels_spinning_free_under_a_still_body_are_a_pick_up() {
        let p = twip_model::params::Params::thesis();
        let dt = 0.001;
        let mut w = PickUpWatch::new(&p, 2.5, dt);
        let fast = w.threshold_rad_s() * 1.2;
        // 2.5 N·m against the pair's 0.937 N·m·s/rad: half of it.
        assert!(
            (w.threshold_rad_s() - 0.5 * 2.5 / 0.937).abs() < 0.01,
            "{}",
            w.threshold_rad_s()
        );
        let run = |w: &mut PickUpWatch, x: [f64; 4], reference: f64, n: usize| {
            (0..n)
                .map(|_| w.update(&x, reference, 0.05))
                .last()
                .unwrap()
        };
        assert_eq!(
            run(&mut w, [0.0, fast, 0.1, 0.0], 0.0, 1000),
            (false, false),
            "leaning"
        );
        assert_eq!(
            run(&mut w, [0.0, fast, 0.0, 0.5], 0.0, 1000),
            (false, false),
            "body moving"
        );
        assert_eq!(
            run(&mut w, [0.0, fast, 0.0, 0.0], fast, 1000),
            (false, false),
            "driving"
        );
        assert_eq!(
            run(&mut w, [0.0, fast, 0.0, 0.0], 0.0, 240),
            (false, false),
            "not yet"
        );
        w.forget();
        assert_eq!(
            run(&mut w, [0.0, fast, 0.0, 0.0], 0.0, 240),
            (false, false),
            "counted again"
        );
        assert_eq!(
            run(&mut w, [0.0, fast, 0.0, 0.0], 0.0, 20),
            (true, false),
            "held"
        );
        assert_eq!(w.events, 1);
        assert!(w.peak_error_rad_s >= fast);
        // Held while the wheels coast down; set down still and upright for a second.
        assert_eq!(run(&mut w, [0.0, 1.0, 0.0, 0.0], 0.0, 2000), (true, false));
        assert_eq!(run(&mut w, [0.0, 0.0, 0.0, 0.0], 0.0, 999), (true, false));
        assert_eq!(w.update(&[0.0; 4], 0.0, 0.05), (false, true));
        assert_eq!(w.events, 1);
    }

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
