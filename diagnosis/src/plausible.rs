//! Whether a balancing log is in the units and at the rate the diagnosis reads, checked before
//! anything is fitted: a time column in milliseconds, angles in degrees or signals in
//! millivolts would otherwise pass silently into a fit (a 2.77 V "deadzone" accepted on a
//! millisecond log) or into "unexplained"; and a log too slow for the prediction windows is
//! refused with its rate named, not as "too short".
//!
//! A refusal names the column, what it holds, and the likely unit slip; a warning (the log is
//! diagnosed) names what looks odd but can be real.

use crate::prepared::init_half_width;
use crate::{DiagnoseError, Options};
use twip_model::Params;
use twip_model::runlog::RunLog;

/// The tilt of a balancing robot: its median |θ2| stays well below this, rad (29°). A log
/// whose median is beyond it holds degrees, or a robot lying down.
pub const MAX_MEDIAN_TILT_RAD: f64 = 0.5;

/// The tilt rate of a balancing robot: its median |θ2'| stays well below this, rad/s.
pub const MAX_MEDIAN_TILT_RATE_RAD_S: f64 = 3.0;

/// The fastest wheel a balancing robot's encoder shows, relative to the body, rad/s (about
/// 3 000 rpm): a faster one holds counts, not radians.
pub const MAX_WHEEL_SPEED_RAD_S: f64 = 300.0;

/// A balancing loop logs at least this often, Hz: a slower median time step is a time
/// column in other units (milliseconds), or not a control loop's log.
pub const MIN_PLAUSIBLE_RATE_HZ: f64 = 20.0;

/// A column noisier than the parameter file's sensor by more than this is in other units
/// (degrees are 57×).
pub const MAX_NOISE_RATIO: f64 = 20.0;

/// White measurement noise of a signal, 1σ, model-free: the median |second difference| over
/// 0.6745·√6 (a smooth signal adds only its second derivative·dt²).
fn noise_std(x: &[f64]) -> f64 {
    median(
        x.windows(3)
            .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
            .collect(),
    ) / (0.6745 * 6f64.sqrt())
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The median time step of `t`, s (NaN for fewer than two rows).
pub fn median_step(t: &[f64]) -> f64 {
    median(t.windows(2).map(|w| w[1] - w[0]).collect())
}

/// Refuses a time column whose median step is no control loop's (milliseconds read as
/// seconds, most often).
pub fn check_time_base(t: &[f64]) -> Result<(), DiagnoseError> {
    let dt = median_step(t);
    if !(dt.is_finite() && dt > 0.0) || 1.0 / dt >= MIN_PLAUSIBLE_RATE_HZ {
        return Ok(());
    }
    let span = t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0);
    let as_ms = if (0.1..=50.0).contains(&dt) {
        format!(
            " If `t` is in milliseconds, divide it by 1000: its {} rows would then be {:.1} s at {:.0} Hz",
            t.len(),
            span / 1000.0,
            1000.0 / dt
        )
    } else {
        String::new()
    };
    Err(DiagnoseError::TimeBase(format!(
        "column `t` steps by {dt} at the median ({:.3} rows per second): a balancing loop logs at {MIN_PLAUSIBLE_RATE_HZ:.0} Hz or more, and twip reads `t` in seconds.{as_ms}",
        1.0 / dt
    )))
}

/// The units of every column and the log's rate, before the diagnosis: `Err` with every
/// refusal (one line each), or the warnings to print beside the report.
pub fn check(log: &RunLog, params: &Params, o: &Options) -> Result<Vec<String>, DiagnoseError> {
    let t: Vec<f64> = log.rows.iter().map(|r| r.t).collect();
    check_time_base(&t)?;
    let mut refused = vec![];
    let mut warnings = vec![];
    let abs = |f: fn(&twip_model::runlog::LogRow) -> f64| -> Vec<f64> {
        log.rows.iter().map(|r| f(r).abs()).collect()
    };
    let tilt = median(abs(|r| r.tilt));
    if tilt > MAX_MEDIAN_TILT_RAD {
        refused.push(format!(
            "column `tilt`: its median |θ2| is {tilt:.3}, where a balancing robot stays within a few hundredths of a radian; in degrees? (twip reads radians: multiply by π/180 = 0.01745)"
        ));
    }
    let rate = median(abs(|r| r.tilt_rate));
    if rate > MAX_MEDIAN_TILT_RATE_RAD_S {
        refused.push(format!(
            "column `tilt_rate`: its median |θ2'| is {rate:.3}, where a balancing robot's is a fraction of a rad/s; in degrees per second, or the gyro's raw millivolts? (twip reads rad/s)"
        ));
    }
    // The measurement noise against the parameter file's sensors: angles in degrees read 57×
    // noisier than the sensor the file describes (a robot balancing within a degree has no
    // tilt large enough to show its unit otherwise).
    let sensors = &params.sensors;
    for (column, values, file_std, file_what, unit) in [
        (
            "tilt",
            log.rows.iter().map(|r| r.tilt).collect::<Vec<_>>(),
            sensors.accel_noise_v / sensors.accel_sensitivity_v_g,
            "sensors.accel_noise_v / accel_sensitivity_v_g",
            "rad",
        ),
        (
            "tilt_rate",
            log.rows.iter().map(|r| r.tilt_rate).collect(),
            sensors.gyro_noise_v / sensors.gyro_sensitivity_v_rad_s,
            "sensors.gyro_noise_v / gyro_sensitivity_v_rad_s",
            "rad/s",
        ),
    ] {
        let noise = noise_std(&values);
        if file_std > 0.0 && noise > MAX_NOISE_RATIO * file_std {
            refused.push(format!(
                "column `{column}`: its noise is {noise:.4} {unit}, {:.0}× the {file_std:.4} {unit} of the parameter file's sensor ({file_what}); in degrees (57×) or millivolts? If the sensor is really that noisy, put its noise in the parameter file (`twip calibrate sensors` measures it)",
                noise / file_std
            ));
        }
    }
    let dt = median_step(&t);
    let speeds: Vec<f64> = log
        .rows
        .windows(2)
        .filter(|w| w[1].t > w[0].t)
        .map(|w| ((w[1].encoder_angle - w[0].encoder_angle) / (w[1].t - w[0].t)).abs())
        .collect();
    let n = speeds.len();
    let fast = speeds
        .iter()
        .filter(|s| **s > MAX_WHEEL_SPEED_RAD_S)
        .count();
    // Counts are whole numbers; an angle in radians (counts × 2π / counts per turn) is not.
    let whole = log
        .rows
        .iter()
        .all(|r| r.encoder_angle == r.encoder_angle.round());
    let largest = log
        .rows
        .iter()
        .map(|r| r.encoder_angle.abs())
        .fold(0.0, f64::max);
    if whole && largest >= 10.0 {
        refused.push(format!(
            "column `encoder_angle`: every value is a whole number, up to {largest:.0}; encoder counts? (twip reads the wheel's angle relative to the body in radians: counts × 2π / counts per turn)"
        ));
    } else if n > 0 && fast * 100 > n {
        refused.push(format!(
            "column `encoder_angle`: it moves faster than {MAX_WHEEL_SPEED_RAD_S:.0} rad/s (about 3 000 rpm) in {fast} of {n} steps; encoder counts? (twip reads the wheel's angle relative to the body in radians: counts × 2π / counts per turn)"
        ));
    }
    // The voltage against the supply: the log's battery column where it has one, else the
    // parameter file's.
    let supply = params.motor.supply_voltage_v;
    let battery = median(
        log.rows
            .iter()
            .filter_map(|r| r.battery_voltage)
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect(),
    );
    let (limit, limit_what) = if battery.is_finite() {
        (
            battery,
            format!("the log's median battery_voltage, {battery:.2} V"),
        )
    } else {
        (
            supply,
            format!("the parameter file's supply, motor.supply_voltage_v = {supply} V"),
        )
    };
    let v_max = log.rows.iter().map(|r| r.voltage.abs()).fold(0.0, f64::max);
    // Units are off when the log commands far beyond the supply in more than a moment of it
    // (a saturated controller's few rows are clipped in the prediction, as the driver clips
    // them).
    let far = log
        .rows
        .iter()
        .filter(|r| r.voltage.abs() > 3.0 * limit)
        .count();
    if far * 100 > log.rows.len() {
        refused.push(format!(
            "column `voltage`: it reaches {v_max:.1}, beyond {limit_what}; in millivolts, or a PWM duty? (twip reads the volts across each motor)"
        ));
    } else if v_max > 1.05 * limit {
        warnings.push(format!(
            "column `voltage` reaches {v_max:.2} V, beyond {limit_what}: a motor cannot see more than its supply; is the parameter file's supply right?"
        ));
    }
    if !refused.is_empty() {
        return Err(DiagnoseError::Units(refused.join("\n")));
    }
    if let Some(why) = too_slow(log.rows.len(), dt, o) {
        return Err(why);
    }
    Ok(warnings)
}

/// The slowest log the balancing diagnosis reads, Hz: its 0.25 s horizon then holds 12 rows
/// and each window's initial-state fits ±8 (0.16 s); a real robot's loop logs at 50–100 Hz
/// (the Balboa 32U4 at 100 Hz, the REGBOT at 67 Hz).
pub const MIN_RATE_HZ: f64 = 50.0;

/// The fastest rate [`too_slow`] suggests, Hz.
pub const MAX_SEARCHED_RATE_HZ: f64 = 20_000.0;

/// The identification windows and held-out blocks a clean (contiguous, undisturbed) log of
/// `n` rows at step `dt` gives, as the split makes them.
pub fn clean_window_counts(n: usize, dt: f64, o: &Options) -> (usize, usize) {
    let horizon = ((o.horizon_s / dt).round() as usize).max(2);
    let half = init_half_width(dt);
    let block_len = ((o.block_s / dt).round() as usize).max(horizon + 2 * half + 1);
    let (mut id, mut held) = (0, 0);
    let mut from = 0;
    let mut b = 0;
    while from < n {
        let to = (from + block_len).min(n);
        let starts = (from..to)
            .step_by(o.stride(dt))
            .filter(|&i| i >= half && i + horizon < n && i + horizon <= to)
            .count();
        if b % 2 == 0 {
            id += starts;
        } else if starts > 0 {
            held += 1;
        }
        b += 1;
        from = to;
    }
    (id, held)
}

/// Whether a log of `n` rows at step `dt` is too slow or too short for the diagnosis even
/// without gaps or disturbances, and what would do: the rate a log this long needs, or how
/// long a log at this rate must be: [`DiagnoseError::TooShort`] when only a longer log would
/// do, else [`DiagnoseError::TooSlow`].
pub fn too_slow(n: usize, dt: f64, o: &Options) -> Option<DiagnoseError> {
    if !(dt.is_finite() && dt > 0.0) {
        return None;
    }
    let enough = |n: usize, dt: f64| {
        let (id, held) = clean_window_counts(n, dt, o);
        id >= 20 && held >= 3
    };
    let span_s = n as f64 * dt;
    let rate = 1.0 / dt;
    if rate < MIN_RATE_HZ * (1.0 - 1e-9) {
        return Some(DiagnoseError::TooSlow(format!(
            "at {rate:.1} Hz (a row every {:.1} ms) the log is too slow: the balancing diagnosis reads logs at {MIN_RATE_HZ:.0} Hz or more (its {:.2} s prediction horizon would hold {} rows). To diagnose it: log at {MIN_RATE_HZ:.0} Hz or more",
            dt * 1e3,
            o.horizon_s,
            (o.horizon_s / dt).round()
        )));
    }
    if enough(n, dt) {
        return None;
    }
    let (id, held) = clean_window_counts(n, dt, o);
    // The same span at a higher rate (none helps a span under the six blocks the split
    // needs; and no faster than a loop of [`MAX_SEARCHED_RATE_HZ`]), and the same rate for
    // longer.
    let rate_needed = if span_s < crate::split::min_log_s(o) {
        None
    } else {
        (1..=200)
            .map(|k| rate * 1.1f64.powi(k))
            .take_while(|r| *r <= MAX_SEARCHED_RATE_HZ)
            .find(|r| enough((span_s * r).round() as usize, 1.0 / r))
    };
    let length_needed = (1..=400)
        .map(|k| n + k * n.div_ceil(20).max(10))
        .find(|&m| enough(m, dt))
        .map(|m| m as f64 * dt);
    let horizon = ((o.horizon_s / dt).round() as usize).max(2);
    let half = init_half_width(dt);
    let window_s = (horizon + 2 * half) as f64 * dt;
    let mut what = vec![];
    if let Some(r) = rate_needed {
        what.push(format!("log at {:.0} Hz or more", r.ceil()));
    }
    if let Some(s) = length_needed {
        what.push(format!("log at least {:.0} s at {rate:.0} Hz", s.ceil()));
    }
    let short = if span_s < crate::split::min_log_s(o) {
        format!(
            "the log is too short to diagnose: {span_s:.1} s, where at least {:.0} s are needed (three identification and three held-out blocks of {} s); ",
            crate::split::min_log_s(o),
            o.block_s
        )
    } else {
        String::new()
    };
    let message = format!(
        "{short}at {rate:.1} Hz (a row every {:.1} ms) a prediction window takes {window_s:.2} s ({horizon} rows of the {:.2} s horizon plus 2 × {half} rows of initial-state fits), one starting every {} rows: the log's {span_s:.1} s make {id} identification windows and {held} held-out blocks, where at least 20 and 3 are needed. {}",
        dt * 1e3,
        o.horizon_s,
        o.stride(dt),
        if what.is_empty() {
            "The diagnosis of balancing logs needs a faster loop's log".to_string()
        } else {
            format!("To diagnose it: {}", what.join(", or "))
        }
    );
    // Too short when only a longer log would do; too slow when a faster one would, or
    // nothing short of a faster loop.
    let only_longer =
        rate_needed.is_none() && (length_needed.is_some() || span_s < crate::split::min_log_s(o));
    Some(if only_longer {
        DiagnoseError::TooShort(message)
    } else {
        DiagnoseError::TooSlow(message)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::runlog::LogRow;

    /// A plausible balancing log at `rate` Hz for `s` seconds: small tilts with the thesis's
    /// sensor noise, a wheel turning back and forth, a few volts.
    fn log(rate: f64, s: f64) -> RunLog {
        let n = (rate * s) as usize;
        let mut rng = twip_model::rng::Rng::new(7);
        RunLog {
            rows: (0..n)
                .map(|k| {
                    let t = k as f64 / rate;
                    LogRow {
                        t,
                        voltage: 2.0 * (3.0 * t).sin(),
                        tilt: 0.02 * (2.0 * t).sin() + 0.0064 * rng.gaussian(),
                        tilt_rate: 0.04 * (2.0 * t).cos() + 0.0058 * rng.gaussian(),
                        encoder_angle: 1.5 * (0.5 * t).sin(),
                        torque_cmd: None,
                        battery_voltage: None,
                    }
                })
                .collect(),
            ..Default::default()
        }
    }

    fn check_log(l: &RunLog) -> Result<Vec<String>, String> {
        check(l, &Params::thesis(), &Options::default()).map_err(String::from)
    }

    #[test]
    fn a_plausible_log_passes() {
        assert_eq!(check_log(&log(1000.0, 20.0)), Ok(vec![]));
    }

    /// A caller can tell the refusals apart by kind (convert a column, log faster, log
    /// longer), each with the message users see.
    #[test]
    fn each_refusal_has_its_kind() {
        let kind = |l: &RunLog| check(l, &Params::thesis(), &Options::default()).unwrap_err();
        let mut ms = log(1000.0, 20.0);
        for r in &mut ms.rows {
            r.t *= 1000.0;
        }
        assert!(matches!(kind(&ms), DiagnoseError::TimeBase(_)));
        let mut counts = log(1000.0, 20.0);
        for r in &mut counts.rows {
            r.encoder_angle = (r.encoder_angle * 1000.0 / std::f64::consts::TAU).round();
        }
        assert!(matches!(kind(&counts), DiagnoseError::Units(_)));
        assert!(matches!(kind(&log(40.0, 20.0)), DiagnoseError::TooSlow(_)));
        let short = kind(&log(1000.0, 5.0));
        assert!(matches!(short, DiagnoseError::TooShort(_)), "{short:?}");
        assert_eq!(String::from(short.clone()), short.to_string());
    }

    /// Time in milliseconds: refused as such, with what the log would be in seconds (it was
    /// read as 20 000 rows at 1 000 ms, and a deadzone accepted).
    #[test]
    fn a_time_column_in_milliseconds_is_refused_as_such() {
        let mut l = log(1000.0, 20.0);
        for r in &mut l.rows {
            r.t *= 1000.0;
        }
        let e = check_log(&l).unwrap_err();
        assert!(
            e.contains("column `t` steps by 1 at the median")
                && e.contains("milliseconds")
                && e.contains("20000 rows would then be 20.0 s at 1000 Hz"),
            "{e}"
        );
    }

    #[test]
    fn angles_in_degrees_and_millivolts_are_refused_by_column() {
        let mut l = log(1000.0, 20.0);
        for r in &mut l.rows {
            r.tilt = r.tilt.to_degrees() + 30.0;
            r.tilt_rate *= 1000.0;
            r.voltage *= 1000.0;
        }
        let e = check_log(&l).unwrap_err();
        for want in [
            "column `tilt`: its median |θ2| is 30",
            "degrees?",
            "column `tilt_rate`",
            "column `voltage`: it reaches 2000.0, beyond the parameter file's supply",
            "millivolts",
        ] {
            assert!(e.contains(want), "{want}: {e}");
        }
        // A battery column is the supply the voltage is held to.
        let mut l = log(1000.0, 20.0);
        for r in &mut l.rows {
            r.voltage *= 2.0;
            r.battery_voltage = Some(3.7);
        }
        let w = check_log(&l).unwrap();
        assert!(w[0].contains("battery_voltage, 3.70 V"), "{w:?}");
    }

    /// Both angles in degrees: the noise is 57× the sensor's (also where the robot balances
    /// within a degree and no value is large).
    #[test]
    fn angles_in_degrees_show_in_their_noise() {
        let mut l = log(1000.0, 20.0);
        for r in &mut l.rows {
            r.tilt = r.tilt.to_degrees();
            r.tilt_rate = r.tilt_rate.to_degrees();
        }
        let e = check_log(&l).unwrap_err();
        assert!(
            e.contains("column `tilt`: its noise is")
                && e.contains("column `tilt_rate`: its noise is"),
            "{e}"
        );
        assert!(
            e.contains("57×") && e.contains("twip calibrate sensors"),
            "{e}"
        );
    }

    #[test]
    fn encoder_counts_are_refused() {
        let mut l = log(1000.0, 20.0);
        for r in &mut l.rows {
            r.encoder_angle = (r.encoder_angle * 1000.0 / std::f64::consts::TAU).round();
        }
        let e = check_log(&l).unwrap_err();
        assert!(
            e.contains("column `encoder_angle`") && e.contains("counts"),
            "{e}"
        );
        // Counts of a fast encoder, not whole (averaged over two wheels): by their speed.
        for r in &mut l.rows {
            r.encoder_angle = r.encoder_angle * 40.0 + 0.5;
        }
        let e = check_log(&l).unwrap_err();
        assert!(e.contains("faster than 300 rad/s"), "{e}");
    }

    /// A log under 50 Hz is refused for its rate, with what would do; 50 and 100 Hz logs are
    /// read (windows, fits and blocks follow the log's rate).
    #[test]
    fn a_slow_log_is_refused_for_its_rate_with_what_would_do() {
        let e = check_log(&log(40.0, 20.0)).unwrap_err();
        assert!(
            e.contains("at 40.0 Hz (a row every 25.0 ms)") && e.contains("log at 50 Hz or more"),
            "{e}"
        );
        for rate in [50.0, 66.7, 100.0, 1000.0] {
            assert!(check_log(&log(rate, 20.0)).is_ok(), "{rate} Hz");
        }
        assert!(check_log(&log(1000.0, 6.5)).is_ok());
    }

    /// A log shorter than the split's six blocks is too short at any rate: said at once (the
    /// search for a rate that would do once walked 2·10¹¹ rows and hung).
    #[test]
    fn a_short_log_is_refused_at_once_as_too_short() {
        let started = std::time::Instant::now();
        let e = check_log(&log(1000.0, 5.0)).unwrap_err();
        assert!(
            e.starts_with("the log is too short to diagnose: 5.0 s"),
            "{e}"
        );
        assert!(!e.contains("Hz or more"), "{e}");
        assert!(e.contains("log at least"), "{e}");
        assert!(started.elapsed() < std::time::Duration::from_secs(5));
    }

    /// The documentation's rule (docs/diagnosis.md): from 50 Hz up, a clean log of 6 s or
    /// more is diagnosed, one of 5 s not, whatever its rate.
    #[test]
    fn the_documented_minimum_rates_hold() {
        let o = Options::default();
        for rate in [50.0, 66.7, 100.0, 200.0, 500.0, 1000.0, 2000.0] {
            for span in [6.0, 10.0, 60.0] {
                assert!(
                    too_slow((span * rate) as usize, 1.0 / rate, &o).is_none(),
                    "{span} s at {rate} Hz"
                );
            }
            assert!(
                matches!(
                    too_slow((5.0 * rate) as usize, 1.0 / rate, &o),
                    Some(DiagnoseError::TooShort(_))
                ),
                "5 s at {rate} Hz"
            );
        }
        assert!(matches!(
            too_slow(2000, 1.0 / 45.0, &o),
            Some(DiagnoseError::TooSlow(_))
        ));
    }
}
