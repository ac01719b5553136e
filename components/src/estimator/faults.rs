//! Which sensor channels of a reading can be believed. A disconnected or failing sensor shows
//! as a NaN (a driver that could not read), a voltage stuck at a supply rail (an open or
//! shorted line), a reading no part could produce (outside its supply, an encoder jumping
//! further than a wheel can turn since its last believed count), or a value frozen over many samples (a hung
//! ADC: a live analog sensor's noise moves its last bits every sample).

use twip_interfaces::{
    SENSOR_ACCEL_X, SENSOR_ACCEL_Y, SENSOR_ENCODER_LEFT, SENSOR_ENCODER_RIGHT, SENSOR_GYRO,
    SensorReading,
};

/// Limits of the checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultLimits {
    /// The sensors' supply, V: an analog output lies within [0, supply].
    pub supply_v: f64,
    /// A voltage within this of a rail counts as stuck at the rail, V.
    pub rail_margin_v: f64,
    /// The most encoder counts a wheel can turn (relative to the body) in one period.
    pub max_counts_per_period: i64,
    /// Identical analog samples in a row that count as frozen (0: no frozen check, for a
    /// noiseless simulated sensor, whose readings at rest legitimately repeat).
    pub frozen_after: u32,
}

/// The channels' last values and how long each has repeated.
#[derive(Debug, Clone)]
pub struct SensorFaultDetector {
    limits: FaultLimits,
    analog_last: [f64; 3],
    analog_repeats: [u32; 3],
    /// The last count believed, per encoder (the reference of the jump check), and the
    /// readings since it (the wheel may have turned that many periods' worth meanwhile).
    encoder_last: [Option<i64>; 2],
    encoder_since: [u64; 2],
}

impl SensorFaultDetector {
    pub fn new(limits: FaultLimits) -> Self {
        SensorFaultDetector {
            limits,
            analog_last: [f64::NAN; 3],
            analog_repeats: [0; 3],
            encoder_last: [None; 2],
            encoder_since: [1; 2],
        }
    }

    /// The `SENSOR_*` bits of the channels of `r` that cannot be believed.
    pub fn check(&mut self, r: &SensorReading) -> u32 {
        let l = self.limits;
        let mut faulty = 0;
        let analog = [
            (r.accel_x_v, SENSOR_ACCEL_X),
            (r.accel_y_v, SENSOR_ACCEL_Y),
            (r.gyro_v, SENSOR_GYRO),
        ];
        for (i, (v, bit)) in analog.into_iter().enumerate() {
            if v == self.analog_last[i] {
                self.analog_repeats[i] = self.analog_repeats[i].saturating_add(1);
            } else {
                self.analog_repeats[i] = 1;
                self.analog_last[i] = v;
            }
            let bad = !v.is_finite()
                || v <= l.rail_margin_v
                || v >= l.supply_v - l.rail_margin_v
                || (l.frozen_after > 0 && self.analog_repeats[i] >= l.frozen_after);
            if bad {
                faulty |= bit;
            }
        }
        for (i, bit) in [SENSOR_ENCODER_LEFT, SENSOR_ENCODER_RIGHT]
            .into_iter()
            .enumerate()
        {
            let c = r.encoder_counts[i];
            let reach = (l.max_counts_per_period as u64).saturating_mul(self.encoder_since[i]);
            match self.encoder_last[i] {
                Some(last) if c.abs_diff(last) > reach => {
                    faulty |= bit;
                    self.encoder_since[i] = self.encoder_since[i].saturating_add(1);
                }
                _ => {
                    self.encoder_last[i] = Some(c);
                    self.encoder_since[i] = 1;
                }
            }
        }
        faulty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> FaultLimits {
        FaultLimits {
            supply_v: 5.0,
            rail_margin_v: 0.01,
            max_counts_per_period: 8,
            frozen_after: 5,
        }
    }

    fn reading(k: u32) -> SensorReading {
        // Values that move every sample, as noise makes them.
        let wiggle = 1e-3 * (k % 7) as f64;
        SensorReading {
            accel_x_v: 2.5 + wiggle,
            accel_y_v: 3.5 - wiggle,
            gyro_v: 2.5 + 2.0 * wiggle,
            encoder_counts: [k as i64 / 3, k as i64 / 3],
            ..Default::default()
        }
    }

    #[test]
    fn healthy_readings_pass() {
        let mut d = SensorFaultDetector::new(limits());
        for k in 0..100 {
            assert_eq!(d.check(&reading(k)), 0, "cycle {k}");
        }
    }

    #[test]
    fn each_kind_of_fault_is_flagged_on_its_channel() {
        type Fault = fn(&mut SensorReading);
        let cases: [(Fault, u32); 6] = [
            (|r| r.gyro_v = f64::NAN, SENSOR_GYRO),
            (|r| r.accel_x_v = 0.0, SENSOR_ACCEL_X),
            (|r| r.accel_y_v = 5.0, SENSOR_ACCEL_Y),
            (|r| r.gyro_v = 7.5, SENSOR_GYRO),
            (|r| r.encoder_counts[1] += 1000, SENSOR_ENCODER_RIGHT),
            (|r| r.encoder_counts[0] = i64::MIN, SENSOR_ENCODER_LEFT),
        ];
        for (i, (fault, bit)) in cases.iter().enumerate() {
            let mut d = SensorFaultDetector::new(limits());
            for k in 0..10 {
                d.check(&reading(k));
            }
            let mut r = reading(10);
            fault(&mut r);
            assert_eq!(d.check(&r), *bit, "case {i}");
            // The next healthy reading passes again.
            assert_eq!(d.check(&reading(11)), 0, "case {i} after");
        }
    }

    /// A glitch of a few readings on a turning wheel ends: the wheel may have turned further
    /// meanwhile, and the check allows for it.
    #[test]
    fn an_encoder_glitch_ends_on_a_turning_wheel() {
        let mut d = SensorFaultDetector::new(limits());
        let mut r = reading(0);
        let mut flagged = vec![];
        for k in 0..30i64 {
            // 6 counts a period (the limit is 8); a garbage count from 10 to 19.
            r.encoder_counts = [6 * k, 6 * k];
            if (10..20).contains(&k) {
                r.encoder_counts[0] = 1_000_000;
            }
            r.gyro_v = 2.5 + 1e-3 * (k % 3) as f64;
            flagged.push(d.check(&r) & SENSOR_ENCODER_LEFT != 0);
        }
        assert!(flagged[..10].iter().all(|f| !f), "{flagged:?}");
        assert!(flagged[10..20].iter().all(|f| *f), "{flagged:?}");
        assert!(flagged[20..].iter().all(|f| !f), "{flagged:?}");
    }

    #[test]
    fn a_frozen_analog_channel_is_flagged_after_its_count() {
        let mut d = SensorFaultDetector::new(limits());
        let mut flagged = vec![];
        for k in 0..10 {
            let mut r = reading(k);
            r.gyro_v = 2.4;
            flagged.push(d.check(&r));
        }
        assert_eq!(flagged[..4], [0; 4]);
        assert!(
            flagged[4..].iter().all(|f| *f == SENSOR_GYRO),
            "{flagged:?}"
        );
        let mut off = SensorFaultDetector::new(FaultLimits {
            frozen_after: 0,
            ..limits()
        });
        assert!((0..10).all(|k| off.check(&SensorReading {
            gyro_v: 2.4,
            ..reading(k)
        }) == 0));
    }
}
