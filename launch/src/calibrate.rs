//! `twip calibrate sensors`: the IMU's neutral voltages and noise, measured on the robot held
//! still and upright, written into a parameter file.

use std::io::IsTerminal;
use std::path::Path;
use twip_components::plan::SensorDriverKind;
use twip_components::sensor::calibration::{
    CHANNELS, CalibrationSample, calibrate, with_sensor_values,
};
use twip_components::sensor::iio::IioImuCounterEncoders;
use twip_interfaces::{FLAG_FAULT, SensorReading};
use twip_rt::clock::PeriodicSchedule;

pub fn sensors(
    file: &Path,
    seconds: f64,
    out: &Path,
    force: bool,
    launch: Option<u32>,
) -> Result<(), String> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!(
            "--seconds must be a positive number, got {seconds}"
        ));
    }
    if out.exists() && !force {
        return Err(format!(
            "{} exists; name another --out, or --force to replace it",
            out.display()
        ));
    }
    let mut plan =
        twip_components::plan::Plan::resolve(file, &Default::default(), "twipcalibrate_")?;
    let shown = file.display();
    if plan.uses_run_dir() {
        plan.run_dir = Some(live_run_dir(file, launch)?);
    } else if launch.is_some() {
        return Err(format!(
            "--launch: {shown} names its devices directly (no \"$RUN_DIR\"): they are read where they are"
        ));
    }
    let cfg = &plan.launch.sensor;
    let (Some(mut imu), Some(mut enc)) = (cfg.iio.clone(), cfg.encoders.clone()) else {
        return Err(format!(
            "{shown}: calibrating needs the real sensor's wiring: [sensor.iio] and [sensor.encoders] (see launch/hardware.toml)"
        ));
    };
    if cfg.driver_kind() != SensorDriverKind::Iio {
        return Err(format!(
            "{shown}: [sensor] driver must be \"iio\" to calibrate the robot's sensors"
        ));
    }
    imu.iio_root = plan.resolve_path(&imu.iio_root);
    enc.counter_root = plan.resolve_path(&enc.counter_root);
    // The parameter file the run uses, which the calibrated one replaces.
    let (base_text, base_name) = match &plan.launch.run.params {
        Some(p) => {
            let path = plan.resolve_path(p);
            let text =
                std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            (text, path.display().to_string())
        }
        None => (
            twip_model::params::THESIS_PARAMS_TOML.to_string(),
            "the built-in launch/params/thesis.toml".to_string(),
        ),
    };
    let mut devices = IioImuCounterEncoders::open(&imu, &enc).map_err(|e| e.to_string())?;

    let rate = plan.launch.run.rate_hz;
    let n = (seconds * rate).round() as usize;
    eprintln!(
        "calibrate: hold the robot upright and still; reading {n} samples over {seconds} s at {rate} Hz"
    );
    let (samples, read_errors) = read_still(&mut devices, &plan, n, seconds)?;
    let window = ((0.1 * rate).round() as usize).max(2);
    let step = plan.params.sensors.adc_resolution_v;
    let c = calibrate(&samples, rate, window, step).map_err(|e| e.to_string())?;

    println!(
        "calibrated from {:.1} s still of {:.1} s ({} of {} windows; left out: {} faulty, {} wheel turning, {} moving)\n",
        c.still_s,
        c.windows as f64 * window as f64 / rate,
        c.still_windows,
        c.windows,
        c.rejected.0,
        c.rejected.1,
        c.rejected.2
    );
    print_channels(&c, &plan, &imu);
    let note = format!(
        "twip calibrate sensors: {:.1} s still, {}",
        c.still_s,
        file.display()
    );
    let text = with_sensor_values(
        &base_text,
        &[
            ("accel_x_neutral_v", c.mean_v[0]),
            ("accel_y_at_rest_v", c.mean_v[1]),
            ("gyro_neutral_v", c.mean_v[2]),
            ("gyro_noise_v", c.noise_v[2]),
            ("accel_noise_v", 0.5 * (c.noise_v[0] + c.noise_v[1])),
        ],
        &note,
    )
    .map_err(|e| format!("{base_name}: {e}"))?;
    // What is written must load as it is.
    twip_model::params::Params::from_toml_str(&text, &out.display().to_string())
        .map_err(|e| format!("the calibrated parameters do not load: {e}"))?;
    std::fs::write(out, text).map_err(|e| format!("{}: {e}", out.display()))?;
    println!(
        "\nwrote {} ({base_name} with these values); name it in the launch file's `[run] params` (relative to the launch file)",
        out.display()
    );
    if read_errors > 0 {
        eprintln!("calibrate: {read_errors} readings failed (left out as faulty)");
    }
    Ok(())
}

/// Reads `n` samples at the launch's rate, with progress; a launch whose devices these are
/// that ends meanwhile is an error (its files stay, frozen).
fn read_still(
    devices: &mut IioImuCounterEncoders,
    plan: &twip_components::plan::Plan,
    n: usize,
    seconds: f64,
) -> Result<(Vec<CalibrationSample>, u64), String> {
    let rate = plan.launch.run.rate_hz;
    let tty = std::io::stderr().is_terminal();
    let mut samples = Vec::with_capacity(n);
    let mut schedule = PeriodicSchedule::start(plan.period_ns());
    let mut read_errors = 0u64;
    let every = rate.round().max(1.0) as usize;
    for k in 0..n {
        schedule.sleep();
        let mut r = SensorReading::default();
        if let Err(e) = devices.read(&mut r) {
            if read_errors == 0 {
                eprintln!("calibrate: {e}");
            }
            read_errors += 1;
        }
        samples.push(CalibrationSample {
            volts: [r.accel_x_v, r.accel_y_v, r.gyro_v],
            counts: r.encoder_counts,
            faulty: r.header.flags & FLAG_FAULT != 0,
        });
        schedule.advance();
        if (k + 1) % every == 0 {
            twip_launcher::summary::status_line(
                tty,
                &format!("calibrate: {:.0} of {seconds} s", (k + 1) as f64 / rate),
            );
            // The emulated devices go with their launch: what is read after it ended is
            // the last values, frozen.
            if let Some(dir) = plan.run_dir.as_ref().filter(|d| !d.exists()) {
                return Err(format!(
                    "the launch whose devices these are ended after {:.0} s of the {seconds} s ({} is gone): calibrate while it runs (a longer duration_s, or a shorter --seconds)",
                    (k + 1) as f64 / rate,
                    dir.display()
                ));
            }
        }
    }
    if tty {
        eprintln!();
    }
    Ok((samples, read_errors))
}

/// The table of each channel's mean and noise against the parameter file's value, and a
/// warning for a channel far from it.
fn print_channels(
    c: &twip_components::sensor::calibration::Calibration,
    plan: &twip_components::plan::Plan,
    imu: &twip_components::sensor::iio::IioImuConfig,
) {
    let s = &plan.params.sensors;
    let was = [s.accel_x_neutral_v, s.accel_y_at_rest_v, s.gyro_neutral_v];
    println!("| channel | mean V | noise mV | parameter | was |");
    println!("|---|---|---|---|---|");
    let names = ["accel_x_neutral_v", "accel_y_at_rest_v", "gyro_neutral_v"];
    for k in 0..3 {
        println!(
            "| {} | {:.4} | {:.2} | {} | {:.4} |",
            CHANNELS[k],
            c.mean_v[k],
            c.noise_v[k] * 1e3,
            names[k],
            was[k]
        );
    }
    // A channel far from the file's value is more likely a wiring slip (two inputs swapped,
    // the wrong ADC) than a sensor that far off its datasheet.
    let channels = [imu.accel_x_channel, imu.accel_y_channel, imu.gyro_channel];
    for k in 0..3 {
        if (c.mean_v[k] - was[k]).abs() > 0.25 {
            eprintln!(
                "calibrate: warning: the {} (input {}) rests at {:.3} V, {:+.3} V from the parameter file's {}: is input {} the {}?",
                CHANNELS[k],
                channels[k],
                c.mean_v[k],
                c.mean_v[k] - was[k],
                was[k],
                channels[k],
                CHANNELS[k]
            );
        }
    }
}

/// The run directory of the running launch of `file` whose devices a "$RUN_DIR" launch file
/// names (`pid`: the one asked for), or why there is none.
fn live_run_dir(file: &Path, pid: Option<u32>) -> Result<std::path::PathBuf, String> {
    let shown = file.display();
    let path = std::fs::canonicalize(file).map_err(|e| format!("{shown}: {e}"))?;
    let of_file: Vec<u32> = twip_launcher::stale::live_launches()
        .into_iter()
        .filter(|l| l.launch_path.as_deref() == Some(path.as_path()))
        .map(|l| l.pid)
        .collect();
    let chosen = match (pid, of_file.as_slice()) {
        (Some(p), found) if found.contains(&p) => p,
        (Some(p), _) => {
            return Err(format!(
                "--launch {p}: no launch of {shown} runs with that PID (`twip ps` lists the launches)"
            ));
        }
        (None, [one]) => *one,
        (None, []) => {
            return Err(format!(
                "{shown} names its devices under \"$RUN_DIR\", a launch's own run directory: they exist only while a launch of it runs. Start `twip launch {shown}` (in another terminal) and calibrate while it runs"
            ));
        }
        (None, many) => {
            return Err(format!(
                "{} launches of {shown} run (PIDs {}): name one with --launch PID",
                many.len(),
                many.iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    };
    Ok(twip_launcher::stale::run_dir_for(chosen))
}
