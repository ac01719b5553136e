//! Sensor calibration with the robot held still and upright (`twip calibrate sensors`): the
//! IMU's neutral voltages and noise from N seconds of readings, the moments it moved left
//! out. Pure: samples in, figures out.
//!
//! The readings are cut into windows (100 ms by default). A window is still when no sample
//! in it is flagged faulty, no encoder count changed (a wheel turned), each channel's
//! spread is within 3× the typical window's (the median window's standard deviation: the
//! noise), and each channel's mean is within 6 standard errors (plus two ADC steps) of the
//! typical window's mean (the median of the means): a tilt or a turn moves the mean long
//! before it shows in the spread. The figures come from the still windows only; too few of
//! them (under half, or under a second) is an error that says how much moved.

use crate::{Error, Result};

/// One reading: accelerometer x, y and gyro, V; the two encoder counts; flagged faulty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSample {
    pub volts: [f64; 3],
    pub counts: [i64; 2],
    pub faulty: bool,
}

/// The channels, in [`CalibrationSample::volts`]' order.
pub const CHANNELS: [&str; 3] = ["accelerometer x", "accelerometer y", "gyro"];

/// What the still windows say.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Mean voltage per channel over the still windows, V.
    pub mean_v: [f64; 3],
    /// Noise per channel: the within-window standard deviation, pooled over the still
    /// windows, V.
    pub noise_v: [f64; 3],
    pub windows: usize,
    pub still_windows: usize,
    /// Seconds of still data the figures come from.
    pub still_s: f64,
    /// Windows left out, by the first reason found: (faulty, a wheel turned, moved).
    pub rejected: (usize, usize, usize),
}

#[derive(Debug, Clone, Copy)]
struct WindowStats {
    mean: [f64; 3],
    std: [f64; 3],
    faulty: bool,
    wheel_turned: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Calibrates from `samples` taken at `rate_hz`, in windows of `window` samples;
/// `adc_step_v` is the ADC's resolution (a channel that never changes has that much spread).
pub fn calibrate(
    samples: &[CalibrationSample],
    rate_hz: f64,
    window: usize,
    adc_step_v: f64,
) -> Result<Calibration> {
    let window = window.max(2);
    let stats: Vec<WindowStats> = samples
        .chunks_exact(window)
        .enumerate()
        .map(|(i, w)| {
            // The counts a window starts from: the last of the window before (a step at the
            // boundary is a wheel that turned too).
            let before = if i == 0 {
                w[0].counts
            } else {
                samples[i * window - 1].counts
            };
            let mut mean = [0.0; 3];
            let mut std = [0.0; 3];
            for c in 0..3 {
                mean[c] = w.iter().map(|s| s.volts[c]).sum::<f64>() / w.len() as f64;
                let var = w
                    .iter()
                    .map(|s| (s.volts[c] - mean[c]).powi(2))
                    .sum::<f64>()
                    / (w.len() - 1) as f64;
                std[c] = var.sqrt();
            }
            WindowStats {
                mean,
                std,
                faulty: w.iter().any(|s| s.faulty),
                wheel_turned: w.iter().any(|s| s.counts != before),
            }
        })
        .collect();
    let window_s = window as f64 / rate_hz;
    check_not_frozen(samples, adc_step_v)?;
    if stats.len() < 4 {
        return Err(Error::Config(format!(
            "calibration: {} readings make {} windows of {window_s:.2} s; it needs at least 4 (a longer --seconds)",
            samples.len(),
            stats.len()
        )));
    }
    let clean: Vec<&WindowStats> = stats
        .iter()
        .filter(|w| !w.faulty && !w.wheel_turned)
        .collect();
    let mut rejected = (
        stats.iter().filter(|w| w.faulty).count(),
        stats.iter().filter(|w| !w.faulty && w.wheel_turned).count(),
        0,
    );
    let mut still: Vec<&WindowStats> = vec![];
    if !clean.is_empty() {
        let typical_std: [f64; 3] =
            std::array::from_fn(|c| median(clean.iter().map(|w| w.std[c]).collect()));
        let typical_mean: [f64; 3] =
            std::array::from_fn(|c| median(clean.iter().map(|w| w.mean[c]).collect()));
        let sqrt_n = (window as f64).sqrt();
        for w in &clean {
            let quiet = (0..3).all(|c| {
                let spread_ok = w.std[c] <= 3.0 * typical_std[c] + adc_step_v;
                let mean_ok = (w.mean[c] - typical_mean[c]).abs()
                    <= 6.0 * typical_std[c] / sqrt_n + 2.0 * adc_step_v;
                spread_ok && mean_ok
            });
            if quiet {
                still.push(w);
            } else {
                rejected.2 += 1;
            }
        }
    }
    let still_s = still.len() as f64 * window_s;
    if still.len() * 2 < stats.len() || still_s < 1.0 {
        return Err(Error::Config(format!(
            "calibration: the robot was still for only {still_s:.1} s of {:.1} s ({} of {} windows of {window_s:.2} s; left out: {} with a faulty reading, {} with a wheel turning, {} moving): hold it upright and still, wheels off the ground or braked, and run it again",
            stats.len() as f64 * window_s,
            still.len(),
            stats.len(),
            rejected.0,
            rejected.1,
            rejected.2
        )));
    }
    let mean_v: [f64; 3] =
        std::array::from_fn(|c| still.iter().map(|w| w.mean[c]).sum::<f64>() / still.len() as f64);
    let noise_v: [f64; 3] = std::array::from_fn(|c| {
        (still.iter().map(|w| w.std[c].powi(2)).sum::<f64>() / still.len() as f64).sqrt()
    });
    Ok(Calibration {
        mean_v,
        noise_v,
        windows: stats.len(),
        still_windows: still.len(),
        still_s,
        rejected,
    })
}

/// A channel that changed in under this share of consecutive readings is frozen: a live
/// sensor's noise moves its last bits nearly every sample (the thesis's IMU by tens of ADC
/// steps), a disconnected input, a stuck ADC or a file nobody writes does not move at all. A
/// live sensor whose noise is a fraction of the ADC's step changes less often (σ of 0.15 steps:
/// a few % of readings), so the bound is well below that.
pub const FROZEN_BELOW: f64 = 0.001;

/// Refuses readings with a frozen channel, naming it: its noise would be calibrated as 0,
/// and the estimator would then trust it without bound.
fn check_not_frozen(samples: &[CalibrationSample], adc_step_v: f64) -> Result<()> {
    let good: Vec<&CalibrationSample> = samples.iter().filter(|s| !s.faulty).collect();
    if good.len() < 2 {
        return Ok(());
    }
    let pairs = (good.len() - 1) as f64;
    let frozen: Vec<String> = (0..3)
        .filter_map(|c| {
            let changes = good
                .windows(2)
                .filter(|w| w[0].volts[c] != w[1].volts[c])
                .count();
            (changes as f64 / pairs < FROZEN_BELOW).then(|| {
                format!(
                    "the {} (changed in {changes} of {} readings, at {:.4} V)",
                    CHANNELS[c],
                    good.len(),
                    good[0].volts[c]
                )
            })
        })
        .collect();
    if frozen.is_empty() {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "calibration: frozen: {}: a live sensor's noise moves nearly every reading (a channel whose noise is far below the ADC's step, here {:.6} V, moves rarely; under 0.1 % of readings is no live sensor). A disconnected input, a stuck ADC or device files nobody writes (the emulated robot's exist only while its launch runs) read like this; its noise would be calibrated as 0",
            frozen.join("; "),
            adc_step_v
        )))
    }
}

/// `text` (a parameter file) with the `[sensors]` values `values` (key, value) put in place
/// of the file's own, every other line (comments too) as it was. A key the table does not
/// have is an error naming it.
pub fn with_sensor_values(text: &str, values: &[(&str, f64)], note: &str) -> Result<String> {
    let mut out = String::with_capacity(text.len() + 256);
    let mut table = String::new();
    let mut done = vec![false; values.len()];
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            table = trimmed
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
        }
        let key = trimmed.split('=').next().unwrap_or("").trim();
        match values.iter().position(|(k, _)| *k == key) {
            Some(i) if table == "sensors" && trimmed.contains('=') && !trimmed.starts_with('#') => {
                out.push_str(&format!("{key} = {:.6}    # {note}\n", values[i].1));
                done[i] = true;
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    if let Some(i) = done.iter().position(|d| !d) {
        return Err(Error::Config(format!(
            "the parameter file has no `{}` in its [sensors] table to calibrate",
            values[i].0
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::rng::Rng;

    const STEP: f64 = 0.000305;

    /// 10 s at 1 kHz of a still robot (the thesis's neutral voltages, its noise, quantised),
    /// with `motion` (from, to) s where someone tilted it and turned it back.
    fn readings(seed: u64, motion: Option<(f64, f64)>) -> Vec<CalibrationSample> {
        let mut rng = Rng::new(seed);
        let q = |v: f64| (v / STEP).round() * STEP;
        (0..10_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let (mut tilt, mut rate) = (0.0, 0.0);
                if let Some((a, b)) = motion
                    && t >= a
                    && t < b
                {
                    // 0.1 rad out and back, as a hand would.
                    let phase = (t - a) / (b - a) * std::f64::consts::TAU;
                    tilt = 0.05 * (1.0 - phase.cos());
                    rate = 0.05 * phase.sin() * std::f64::consts::TAU / (b - a);
                }
                CalibrationSample {
                    volts: [
                        q(2.5 + 0.312 * tilt.sin() + 0.002 * rng.gaussian()),
                        q(3.5 - 0.312 * (1.0 - tilt.cos()) + 0.002 * rng.gaussian()),
                        q(2.5 - 0.859437 * rate + 0.005 * rng.gaussian()),
                    ],
                    counts: [0, 0],
                    faulty: false,
                }
            })
            .collect()
    }

    /// A channel that never moves (files nobody writes, a stuck ADC) is refused by name: it
    /// used to be written into the parameter file as a noise of 0.000000.
    #[test]
    fn a_frozen_channel_is_refused_by_name() {
        let mut r = readings(1, None);
        for s in &mut r {
            s.volts[2] = 2.5;
        }
        let e = calibrate(&r, 1000.0, 100, STEP).unwrap_err().to_string();
        assert!(
            e.contains("frozen") && e.contains("the gyro (changed in 0 of 10000 readings"),
            "{e}"
        );
        assert!(!e.contains("accelerometer"), "{e}");
        // A few changes (a bit flipping once in a while) are still frozen; a quiet live
        // channel that moves in 2 % of its readings is not.
        for s in r.iter_mut().step_by(2500) {
            s.volts[2] = 2.5 + STEP;
        }
        assert!(calibrate(&r, 1000.0, 100, STEP).is_err());
        for s in r.iter_mut().step_by(100) {
            s.volts[2] = 2.5 + STEP;
        }
        let e = calibrate(&r, 1000.0, 100, STEP);
        assert!(
            e.as_ref()
                .err()
                .is_none_or(|e| !e.to_string().contains("frozen")),
            "{e:?}"
        );
        assert!(calibrate(&readings(1, None), 1000.0, 100, STEP).is_ok());
    }

    #[test]
    fn a_still_robot_gives_its_neutral_voltages_and_noise() {
        for seed in 1..=5 {
            let c = calibrate(&readings(seed, None), 1000.0, 100, STEP).unwrap();
            for (got, want) in c.mean_v.iter().zip([2.5, 3.5, 2.5]) {
                assert!((got - want).abs() < 2e-4, "seed {seed}: {c:?}");
            }
            for (got, want) in c.noise_v.iter().zip([0.002, 0.002, 0.005]) {
                assert!((got / want - 1.0).abs() < 0.05, "seed {seed}: {c:?}");
            }
            // Noise alone leaves almost every window in.
            assert!(c.still_windows >= 95, "seed {seed}: {c:?}");
        }
    }

    /// A tilt and back over 2 s moves the means: those windows are left out, and the
    /// figures are the still robot's. Taking every window would put the accelerometer's y
    /// neutral off by the tilt's average.
    #[test]
    fn the_moments_it_moved_are_left_out() {
        for seed in 1..=5 {
            let samples = readings(seed, Some((4.0, 6.0)));
            let c = calibrate(&samples, 1000.0, 100, STEP).unwrap();
            assert!(
                c.rejected.2 >= 15 && c.rejected.2 <= 21,
                "seed {seed}: {c:?}"
            );
            for (got, want) in c.mean_v.iter().zip([2.5, 3.5, 2.5]) {
                assert!((got - want).abs() < 3e-4, "seed {seed}: {c:?}");
            }
            let all_x = samples.iter().map(|s| s.volts[0]).sum::<f64>() / samples.len() as f64;
            assert!(
                (all_x - 2.5).abs() > 2e-3,
                "the motion biases a plain mean: {all_x}"
            );
        }
    }

    #[test]
    fn a_robot_that_never_stood_still_is_refused_with_how_much_moved() {
        let mut samples = readings(1, Some((0.5, 9.5)));
        for (k, s) in samples.iter_mut().enumerate() {
            s.counts = [k as i64 / 700, 0];
        }
        let e = calibrate(&samples, 1000.0, 100, STEP)
            .unwrap_err()
            .to_string();
        // A count step every 0.7 s turns the wheel in 14 of the 100 windows.
        assert!(
            e.contains("still for only") && e.contains(", 14 with a wheel turning"),
            "{e}"
        );
        // A step exactly at a window's boundary is a turn too.
        let mut samples = readings(3, None);
        for (k, s) in samples.iter_mut().enumerate() {
            s.counts = [k as i64 / 100, 0];
        }
        let e = calibrate(&samples, 1000.0, 100, STEP)
            .unwrap_err()
            .to_string();
        assert!(e.contains(", 99 with a wheel turning"), "{e}");
        // Faulty readings are left out too.
        let mut samples = readings(2, None);
        for s in samples.iter_mut().skip(1000).step_by(150) {
            s.faulty = true;
        }
        let e = calibrate(&samples, 1000.0, 100, STEP)
            .unwrap_err()
            .to_string();
        // Every 150th sample from 1 s on: 60 faulty samples in 60 of the 90 windows after it.
        assert!(e.contains("left out: 60 with a faulty reading"), "{e}");
    }

    #[test]
    fn the_values_go_in_place_and_every_other_line_stays() {
        let text = twip_model::params::THESIS_PARAMS_TOML;
        let out = with_sensor_values(
            text,
            &[("gyro_neutral_v", 2.4871), ("accel_noise_v", 0.0031)],
            "calibrated",
        )
        .unwrap();
        let p = twip_model::params::Params::from_toml_str(&out, "out.toml").unwrap();
        assert_eq!(p.sensors.gyro_neutral_v, 2.4871);
        assert_eq!(p.sensors.accel_noise_v, 0.0031);
        assert_eq!(p.sensors.accel_y_at_rest_v, 3.5);
        assert_eq!(out.lines().count(), text.lines().count());
        assert!(out.contains("# Table A.3 and §6.3."));
        let e = with_sensor_values(text, &[("gyro_zero", 1.0)], "x").unwrap_err();
        assert!(e.to_string().contains("`gyro_zero`"), "{e}");
    }
}
