//! The full five-process pipeline over iceoryx2, as `twip launch` runs it.

mod common;

use common::*;
use std::path::Path;

#[test]
fn lockstep_balances_through_a_push_and_repeats_bit_for_bit() {
    let dir = scratch("lockstep");
    let file = Path::new("launch/lockstep.toml");
    let (out, a) = launch(file, &[], &dir, "a");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(a.outcome, Outcome::Completed, "{a:#?}");
    assert_eq!(a.cycles, Some(10_000), "10 s at 1 kHz");
    assert!(a.sim_time_s.unwrap() >= 10.0 - 1e-9);

    // Stays upright and settles within 3 s after the push.
    assert!(a.max_abs_tilt_rad.unwrap() < 0.2, "{a:#?}");
    let push = &a.pushes[0];
    assert_eq!(push.at_s, 3.0);
    assert!(push.max_abs_tilt_rad < 0.2, "{a:#?}");
    let settle = push.settle_time_s.expect("it settled");
    assert!(settle < 3.0, "settled {settle} s after the push");
    // The push really moved it (not a no-op run): the controller worked for it.
    assert!(a.max_abs_torque_nm.unwrap() > 0.5, "{a:#?}");
    assert_eq!(a.seq_gaps, 0, "lockstep must not lose a sample");
    assert_eq!(a.faults, 0);
    // Every component counted its heap allocations over the 9 000 cycles after its warm-up:
    // one a cycle, the Arc iceoryx2 0.10 allocates in every Publisher::loan (its output), plus
    // the status sample's every 100 ms; nothing of twip's own (the wait is a ppoll: the WaitSet
    // allocated twice a wake). See docs/benchmarks.md.
    for c in &a.components {
        let alloc = c.steady_allocations.unwrap_or_else(|| panic!("{c:#?}"));
        assert!(alloc.cycles >= 8_990, "{c:#?}");
        assert!(
            alloc.allocations <= alloc.cycles + alloc.cycles / 50,
            "more than the loan's allocation a cycle: {c:#?}"
        );
    }
    // Every stage's cycle is broken down (wake-up, work, publish) over every output it
    // published, the same outputs its latency counts.
    for c in a.components.iter().filter(|c| c.role != "plant") {
        let b = c
            .cycle_breakdown
            .unwrap_or_else(|| panic!("no breakdown: {c:#?}"));
        assert_eq!(b.work.count, c.latency.count, "{c:#?}");
        assert_eq!(b.wake.count, b.work.count, "{c:#?}");
        assert_eq!(b.publish.count, b.work.count, "{c:#?}");
        assert!(b.wake.p50_ns > 0 && b.publish.p50_ns > 0, "{c:#?}");
    }
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("; the biggest: "),
        "{}",
        text(&out)
    );

    // Same launch file, same seed: identical trajectory and numbers.
    let (out, b) = launch(file, &[], &dir, "b");
    assert!(out.status.success(), "{}", text(&out));
    assert!(a.trajectory_digest.is_some());
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    assert_eq!(a.max_abs_tilt_rad, b.max_abs_tilt_rad);
    assert_eq!(a.rms_tilt_rad, b.rms_tilt_rad);
    assert_eq!(a.max_abs_torque_nm, b.max_abs_torque_nm);
    assert_eq!(a.max_abs_motor_torque_nm, b.max_abs_motor_torque_nm);
    assert_eq!(a.cycles, b.cycles);
    assert_eq!(a.settle_time_s, b.settle_time_s);
}

#[test]
fn realtime_runs_at_the_control_rate_and_reports_latency() {
    let dir = scratch("realtime");
    let (out, s) = launch(
        Path::new("launch/desktop.toml"),
        &["--duration", "2"],
        &dir,
        "rt",
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.clock, "realtime");
    assert_eq!(s.cycles, Some(2000));
    // Wall time follows simulated time (paced, not free-running); the bound is loose on
    // purpose: this is a behaviour check, the timing figures belong to the benchmark.
    assert!(s.wall_time_s > 1.9, "{s:#?}");
    let lat = s.latency_sensor_to_motor.expect("the motor reported");
    assert!(lat.count > 0, "{s:#?}");
    let p50 = lat.p50_ns;
    let p99 = lat.p99_ns;
    assert!(p50 > 0 && p99 >= p50, "{lat:#?}");
    // Every component produced its final report and exited cleanly.
    for c in &s.components {
        assert_eq!(c.exit, "exit status: 0", "{c:#?}");
    }
    let out = String::from_utf8_lossy(&out.stdout);
    assert!(out.contains("sensor→motor p50"), "{out}");
}

#[test]
fn mock_estimator_and_scripted_controller_run_the_same_pipeline() {
    // Truth passthrough + a scripted zero torque: nothing balances the robot, so it falls and
    // the fall cutoff must disarm; the run itself must still complete cleanly.
    let dir = scratch("mocks");
    let file = dir.join("mocks.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 3.0\n\
         [estimator]\nimplementation = \"mock\"\n\
         [controller]\nimplementation = \"mock\"\n[controller.script]\nkind = \"step\"\namplitude_nm = 0.3\nstart_s = 0.5\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.05, 0.0]\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "m");
    // The run completed, and it says the robot fell: exit 3.
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert!(s.max_abs_tilt_rad.unwrap() > 0.6, "it must fall: {s:#?}");
    assert!(s.fell_at_s.is_some(), "{s:#?}");
    assert!(s.disarm_events.unwrap() >= 1, "{s:#?}");
    // The step was commanded, then cut to zero when the robot fell.
    assert!((s.max_abs_torque_nm.unwrap() - 0.3).abs() < 1e-12, "{s:#?}");
}

#[test]
fn leftover_shared_memory_of_a_dead_launch_is_removed() {
    // A resource named like the leftovers of a launcher that died: PID above Linux's
    // maximum, so it can never be alive.
    let fake = Path::new("/dev/shm/twip4194399_leftover_from_a_crash");
    std::fs::write(fake, b"x").unwrap();
    let dir = scratch("stale");
    let file = dir.join("short.toml");
    std::fs::write(&file, "[run]\nclock = \"lockstep\"\nduration_s = 0.2\n").unwrap();
    let (out, s) = launch(&file, &[], &dir, "s");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.cycles, Some(200));
    assert!(!fake.exists(), "the dead launch's file must be gone");
}

#[test]
fn a_crashed_component_stops_the_run_is_named_and_the_others_stop_cleanly() {
    let dir = scratch("crash");
    let file = dir.join("long.toml");
    std::fs::write(&file, "[run]\nclock = \"realtime\"\nduration_s = 60.0\n").unwrap();
    let json = dir.join("crash.json");
    let child = twip()
        .arg("launch")
        .arg(&file)
        .arg("--quiet")
        .arg("--summary-json")
        .arg(&json)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Find the controller process among the launcher's children once the loop runs.
    let launcher = child.id();
    let mut controller = None;
    for _ in 0..400 {
        std::thread::sleep(std::time::Duration::from_millis(25));
        let kids = std::fs::read_to_string(format!("/proc/{launcher}/task/{launcher}/children"))
            .unwrap_or_default();
        let pids: Vec<u32> = kids
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect();
        let is = |pid: &u32, role: &str| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| {
                    let args: Vec<String> = c
                        .split(|b| *b == 0)
                        .map(|a| String::from_utf8_lossy(a).into_owned())
                        .collect();
                    args.iter().any(|a| a == role)
                })
                .unwrap_or(false)
        };
        // The plant starts last: once it exists, everything is running.
        if pids.iter().any(|p| is(p, "plant")) {
            controller = pids.into_iter().find(|p| is(p, "controller"));
            break;
        }
    }
    let controller = controller.expect("the pipeline did not start");
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on a process of this test's launch.
    unsafe { libc::kill(controller as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "{}", text(&out));
    let s: Summary = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let Outcome::Failed(reason) = &s.outcome else {
        panic!("{s:#?}")
    };
    assert!(reason.contains("controller"), "{reason}");
    // The motor output (stopped first) exited cleanly through its 0 V shutdown path and
    // reported.
    let motor = s.components.iter().find(|c| c.role == "motor").unwrap();
    assert_eq!(motor.exit, "exit status: 0", "{motor:#?}");
    assert!(motor.reported && motor.cycles > 0);
    // What the killed one would have reported is said to be missing, not printed as zeros;
    // the figures that do not depend on it are there (the largest torque the motor output
    // acted on is the motor's own record).
    assert!(
        s.missing
            .iter()
            .any(|m| m.contains("controller#0") && m.contains("SIGKILL")),
        "{:?}",
        s.missing
    );
    assert!(s.max_abs_torque_nm.is_some(), "{s:#?}");
    assert!(s.cycles.unwrap() > 0, "the plant's report is there");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("missing   controller#0"), "{stdout}");
}

#[test]
fn a_role_can_be_an_external_executable() {
    // A program of the user's own that speaks the same services: here a shell script that
    // runs the built-in control law, started by the launcher with TWIP_PLAN in its env.
    let dir = scratch("external");
    let script = dir.join("my_controller.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho \"external controller for $TWIP_ROLE in $TWIP_PREFIX\" >&2\nexec '{}' component controller --plan \"$TWIP_PLAN\"\n",
            env!("CARGO_BIN_EXE_twip")
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let file = dir.join("ext.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 1.0\n[controller]\nexecutable = \"my_controller.sh\"\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "ext");
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("external controller for controller in twip")
    );
    assert_eq!(s.cycles, Some(1000));
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    let missing = dir.join("missing.toml");
    std::fs::write(
        &missing,
        "[run]\nclock = \"lockstep\"\n[controller]\nexecutable = \"nope.sh\"\n",
    )
    .unwrap();
    let out = twip().arg("launch").arg(&missing).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("nope.sh"),
        "{}",
        text(&out)
    );
}

#[test]
fn the_recorded_pipeline_and_the_headless_simulation_write_the_same_log() {
    // `twip launch --record` (five processes + recorder over shared memory) and
    // `twip simulate` (the same roles in one process) must agree to the last digit: the
    // headless simulation is the pipeline, not a model of it.
    let dir = scratch("record");
    let file = dir.join("short.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 2.0\n\
         [controller.excitation]\nkind = \"prbs\"\namplitude_nm = 0.1\n\
         [[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n",
    )
    .unwrap();
    let rec = dir.join("recorded.csv");
    let (out, s) = launch(&file, &["--record", rec.to_str().unwrap()], &dir, "rec");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.cycles, Some(2000));
    let sim = dir.join("simulated.csv");
    let out = twip()
        .args(["simulate"])
        .arg(&file)
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let a = std::fs::read_to_string(&rec).unwrap();
    let b = std::fs::read_to_string(&sim).unwrap();
    assert_eq!(a.lines().count(), 2001, "header + one row per cycle");
    assert_eq!(a, b, "recorded and simulated logs differ");
    let log = twip_model::runlog::RunLog::parse(&a, 100).unwrap();
    assert!(log.dropped.is_empty());
    // The excitation is in the commands.
    assert!(log.rows.iter().any(|r| r.torque_cmd.unwrap() != 0.0));
}

#[test]
fn effects_change_the_simulated_robot() {
    let dir = scratch("effects");
    let fx = dir.join("fx.toml");
    std::fs::write(
        &fx,
        "[input_delay]\ndelay = 0.01\n[backlash]\nwidth = 0.03\n",
    )
    .unwrap();
    let run = |extra: &[&str], name: &str| {
        let out_file = dir.join(name);
        let out = twip()
            .args([
                "simulate",
                "launch/lockstep.toml",
                "--duration",
                "4",
                "--out",
            ])
            .arg(&out_file)
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        std::fs::read_to_string(out_file).unwrap()
    };
    let nominal = run(&[], "nominal.csv");
    let with = run(&["--effects", fx.to_str().unwrap()], "with.csv");
    assert_ne!(nominal, with);
    // A bad effects file is refused naming file, line and field.
    std::fs::write(&fx, "[input_delay]\ndelay = -1\n").unwrap();
    let out = twip()
        .args(["simulate", "launch/lockstep.toml", "--effects"])
        .arg(&fx)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 2") && err.contains("input_delay.delay"),
        "{err}"
    );
}

/// A fake sysfs PWM tree (two channels) and GPIO value files in `dir`, and a lockstep launch
/// file of `duration_s` whose real motor output drives them: (launch file, PWM root).
fn fake_hbridge_launch(dir: &Path, duration_s: f64) -> (std::path::PathBuf, std::path::PathBuf) {
    let root = dir.join("pwm");
    for ch in 0..2 {
        let d = root.join(format!("pwmchip0/pwm{ch}"));
        std::fs::create_dir_all(&d).unwrap();
        for f in ["period", "duty_cycle", "enable", "polarity"] {
            std::fs::write(d.join(f), "").unwrap();
        }
        std::fs::write(dir.join(format!("gpio{ch}")), "").unwrap();
    }
    let launch_file = dir.join("hbridge.toml");
    let base = std::fs::read_to_string("launch/lockstep.toml").unwrap();
    std::fs::write(
        &launch_file,
        base.replace("duration_s = 10.0", &format!("duration_s = {duration_s:.1}"))
            + &format!(
                "\n[motor]\nimplementation = \"real\"\ndriver = \"pwm_sysfs\"\n\n[motor.hbridge]\npwm_root = \"{root}\"\nsupply_v = 12.0\nvoltage_limit_v = 12.0\nslew_v_per_s = 20000.0\n\n[[motor.hbridge.motors]]\npwm_chip = 0\npwm_channel = 0\ndirection_value_file = \"{g0}\"\n\n[[motor.hbridge.motors]]\npwm_chip = 0\npwm_channel = 1\nsign = -1.0\ndirection_value_file = \"{g1}\"\n",
                root = root.display(),
                g0 = dir.join("gpio0").display(),
                g1 = dir.join("gpio1").display(),
            ),
    )
    .unwrap();
    (launch_file, root)
}

/// The motor output killed outright (SIGKILL: no drop guard, no stop path) while it drives
/// the bridges: the launcher turns them off itself.
#[test]
fn a_killed_motor_output_leaves_the_bridges_off() {
    let dir = scratch("hbridge_kill");
    let (launch_file, root) = fake_hbridge_launch(&dir, 600.0);
    let child = twip()
        .arg("launch")
        .arg(&launch_file)
        .arg("-q")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let enable = root.join("pwmchip0/pwm0/enable");
    let launcher = child.id();
    let mut motor = None;
    for _ in 0..800 {
        std::thread::sleep(std::time::Duration::from_millis(25));
        let kids = std::fs::read_to_string(format!("/proc/{launcher}/task/{launcher}/children"))
            .unwrap_or_default();
        let is_motor = |pid: &u32| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| c.split(|b| *b == 0).any(|a| a == b"motor"))
                .unwrap_or(false)
        };
        let driving = std::fs::read_to_string(&enable).unwrap_or_default().trim() == "1";
        if driving {
            motor = kids
                .split_whitespace()
                .filter_map(|p| p.parse().ok())
                .find(is_motor);
            break;
        }
    }
    let motor = motor.expect("the motor output never enabled the bridges");
    // SAFETY: kill(2) on a process of this test's launch.
    unsafe { libc::kill(motor as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "{}", text(&out));
    for ch in 0..2 {
        let c = root.join(format!("pwmchip0/pwm{ch}"));
        assert_eq!(
            std::fs::read_to_string(c.join("enable")).unwrap().trim(),
            "0"
        );
        assert_eq!(
            std::fs::read_to_string(c.join("duty_cycle"))
                .unwrap()
                .trim(),
            "0"
        );
    }
}

/// The real motor output (driver `pwm_sysfs`) in the loop, on a fake sysfs tree: the
/// H-bridge driver writes every command's duty and direction to the fake PWM channels and
/// GPIO value files while the plant simulator closes the loop on the voltage it published;
/// the robot balances through the push, and the outputs end disabled at 0 duty.
#[test]
fn the_real_motor_output_drives_fake_pwm_channels_and_ends_disabled() {
    let dir = scratch("hbridge");
    let (launch_file, root) = fake_hbridge_launch(&dir, 5.0);
    let (out, s) = launch(&launch_file, &[], &dir, "hb");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    let d = s
        .motor_driver
        .as_ref()
        .expect("the motor reported its driver");
    assert_eq!(d.driver, "pwm_sysfs");
    assert_eq!(d.errors, 0);
    assert!(!d.dry_run);
    // Both motors, every command.
    assert!(d.duty_writes >= 2 * 4_990, "{d:#?}");
    assert!(d.max_duty_ns > 0 && d.max_duty_ns <= 50_000, "{d:#?}");
    // The files outside sysfs hold each value padded to a fixed length (see AttributeFile).
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).unwrap().trim().to_string();
    for ch in 0..2 {
        let c = root.join(format!("pwmchip0/pwm{ch}"));
        assert_eq!(read(c.join("period")), "50000");
        assert_eq!(read(c.join("polarity")), "normal");
        assert_eq!(read(c.join("enable")), "0", "disabled at the end");
        assert_eq!(read(c.join("duty_cycle")), "0");
    }
}

/// The real sensor (driver `iio`) on a fake sysfs tree: a periodic source of its own that
/// reads the fake ADC and counters every period and feeds the estimator, controller and motor
/// output (the plant simulator runs beside the loop, not in it: nothing writes the fake
/// devices from its state yet). Then a disconnected gyro (its input at a rail beyond the
/// ADC's range): every sample is flagged faulty, and the run still completes.
#[test]
fn the_real_sensor_reads_fake_devices_on_its_own_clock_and_flags_a_rail() {
    let dir = scratch("iio");
    let adc = dir.join("iio/iio:device0");
    std::fs::create_dir_all(&adc).unwrap();
    // An upright robot at rest, as the parameter file has it: accelerometer x and the gyro at
    // their neutral 2.5 V, y at its 1 g 3.5 V (raw = V over the 76.3 µV step).
    for (k, raw) in [(0, "32768"), (1, "45875"), (2, "32768")] {
        std::fs::write(adc.join(format!("in_voltage{k}_raw")), format!("{raw}\n")).unwrap();
    }
    std::fs::write(adc.join("in_voltage_scale"), "0.0762939453125\n").unwrap();
    for c in 0..2 {
        let d = dir.join(format!("counter/counter{c}/count0"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("count"), "0\n").unwrap();
    }
    let launch_file = dir.join("sensor.toml");
    std::fs::write(
        &launch_file,
        "[run]\nclock = \"realtime\"\nduration_s = 1.0\n\n[sensor]\nimplementation = \"real\"\n[sensor.iio]\niio_root = \"iio\"\ndevice = 0\naccel_x_channel = 0\naccel_y_channel = 1\ngyro_channel = 2\n[sensor.encoders]\ncounter_root = \"counter\"\nmax_counts_per_period = 20\n[[sensor.encoders.encoders]]\ncounter = 0\ncount = 0\n[[sensor.encoders.encoders]]\ncounter = 1\ncount = 0\nsign = -1\n\
         # The fake ADC's values never move: not a frozen sensor here.\n\
         [estimator.faults]\nfrozen_after = 0\n",
    )
    .unwrap();
    let (out, s) = launch(&launch_file, &[], &dir, "ok");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    let role = |s: &Summary, r: &str| {
        s.components
            .iter()
            .find(|c| c.role == r)
            .cloned()
            .unwrap_or_else(|| panic!("no {r}: {s:#?}"))
    };
    let sensor = role(&s, "sensor");
    assert!(sensor.reported && sensor.cycles > 0, "{sensor:#?}");
    assert_eq!(sensor.exit, "exit status: 0");
    // Downstream ran on its readings.
    assert!(role(&s, "estimator").cycles > 0);
    assert!(role(&s, "motor").cycles > 0);
    assert_eq!(s.faults, 0, "{s:#?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("beside the loop"),
        "{}",
        text(&out)
    );
    // A disconnected gyro reads beyond the ADC's range: flagged, never a number downstream.
    std::fs::write(adc.join("in_voltage2_raw"), "65535\n").unwrap();
    let (out, s) = launch(&launch_file, &[], &dir, "rail");
    // Every sample flagged: the loop goes safe (0 V from then on), and the run says so.
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    let sensor = role(&s, "sensor");
    assert!(sensor.faults > 0, "{sensor:#?}");
    assert_eq!(sensor.faults, sensor.cycles, "every sample flagged");
}

/// `launch/hardware_emulated.toml` with its devices in `dir` instead of the run directory
/// (which goes with the launch), so that a test can read them after it.
fn emulated_robot_launch(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string("launch/hardware_emulated.toml").unwrap();
    assert!(text.contains("\"$RUN_DIR/devices/"));
    let file = dir.join("emulated.toml");
    let devices = dir.join("devices");
    std::fs::write(
        &file,
        text.replace("$RUN_DIR/devices", &devices.display().to_string()),
    )
    .unwrap();
    file
}

/// The whole loop with the robot's drivers: the real sensor reads the ADC and counter files
/// the plant writes from its state, the real motor output writes the PWM and direction files
/// the plant takes its voltages from. It balances through the push as the mock loop does
/// (the same push, within the ADC's and the PWM's quantisation and the bridges' slew limit),
/// and repeats bit for bit.
#[test]
fn the_real_drivers_balance_the_robot_on_devices_the_plant_emulates() {
    let dir = scratch("emulated");
    let file = emulated_robot_launch(&dir);
    let (out, s) = launch(&file, &[], &dir, "a");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.faults, 0, "{s:#?}");
    let d = s.motor_driver.as_ref().expect("the motor's driver");
    assert_eq!(
        (d.driver.as_str(), d.errors, d.dry_run),
        ("pwm_sysfs", 0, false)
    );
    assert!(d.duty_writes >= 2 * 9_990, "{d:#?}");
    // Every cycle's voltage came from the files: a wrong sign or scale anywhere in the
    // emulation or a driver and the robot falls.
    assert!(s.max_abs_tilt_rad.unwrap() < 0.05, "{s:#?}");
    let (_, mock) = launch(Path::new("launch/lockstep.toml"), &[], &dir, "mock");
    let (push, mock_push) = (&s.pushes[0], &mock.pushes[0]);
    assert!(
        (push.max_abs_tilt_rad - mock_push.max_abs_tilt_rad).abs()
            < 0.1 * mock_push.max_abs_tilt_rad,
        "{push:?} with the real drivers, {mock_push:?} with the mocks"
    );
    assert!(push.settle_time_s.is_some(), "{push:?}");
    let pwm = dir.join("devices/pwm/pwmchip0");
    for ch in 0..2 {
        let read = |f: &str| {
            std::fs::read_to_string(pwm.join(format!("pwm{ch}/{f}")))
                .unwrap()
                .trim()
                .to_string()
        };
        assert_eq!(
            (read("enable"), read("duty_cycle")),
            ("0".into(), "0".into())
        );
    }
    let (out, again) = launch(&file, &[], &dir, "b");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.trajectory_digest, again.trajectory_digest);
    assert!(s.silent_encoders.is_empty(), "the emulated wheels turned");
    assert_ne!(
        s.trajectory_digest, mock.trajectory_digest,
        "the drivers were in the loop"
    );
}

/// Two launches of the shipped emulated robot at once (a user's two terminals, or a run
/// beside the test suite): each has its own device tree in its own run directory, so both
/// balance, neither sees a fault, both repeat the same trajectory, and neither leaves its tree
/// behind. With one fixed tree they shared files, both fell and both said "completed".
#[test]
fn two_emulated_robots_at_once_keep_their_own_devices() {
    let dir = scratch("emulated_twice");
    let file = Path::new("launch/hardware_emulated.toml");
    let (a, b) = (
        Running::start(file, &[], &dir, "a"),
        Running::start(file, &[], &dir, "b"),
    );
    let (pa, pb) = (a.pid(), b.pid());
    let ((out_a, sa), (out_b, sb)) = (a.finish(), b.finish());
    for (out, s) in [(&out_a, &sa), (&out_b, &sb)] {
        assert!(out.status.success(), "{}", text(out));
        assert_eq!(s.exit_code, 0, "{s:#?}");
        assert_eq!(s.faults, 0, "{s:#?}");
        assert!(
            s.fell_at_s.is_none() && s.max_abs_tilt_rad.unwrap() < 0.05,
            "{s:#?}"
        );
    }
    assert_eq!(sa.trajectory_digest, sb.trajectory_digest);
    for pid in [pa, pb] {
        assert_eq!(leftovers(pid), Vec::<String>::new(), "launch {pid}");
    }
}

/// A robot that falls is no success: the first line says when, the exit code is 3, and a
/// script can tell it from a good run (0), a failed one (1) and one that went safe (4).
#[test]
fn a_fallen_robot_exits_3_and_says_when_it_fell() {
    let dir = scratch("fallen");
    let base = std::fs::read_to_string("launch/lockstep.toml").unwrap();
    // A push no controller within 2.5 N·m recovers from.
    let file = dir.join("fall.toml");
    std::fs::write(
        &file,
        base.replace("torque_nm = 1.5", "torque_nm = 12.0")
            .replace("duration_s = 10.0", "duration_s = 5.0"),
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "fall");
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.exit_code, 3);
    let fell = s.fell_at_s.expect("it fell");
    assert!(fell > 3.0 && fell < 4.0, "{s:#?}");
    assert_eq!(s.disarm_events, Some(1), "{s:#?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with(&format!("twip: FELL at {fell:.3} s")) && stdout.contains("(exit 3)"),
        "{stdout}"
    );
}

/// The emulated robot is the robot's wiring: the same channels, counters, PWM channels,
/// signs, supply and limits as `launch/hardware.toml` (the roots, direction lines and dry
/// run aside): the desktop run exercises the channel, counter and PWM numbers, limits and
/// supply a user takes to the robot (not the signs: the emulation applies the same wiring, so
/// a wrong sign shows only on the robot, wheels up); and `launch/robot_wheels_up.toml` is
/// wired as the robot is.
#[test]
fn the_emulated_robot_has_the_robots_wiring() {
    use twip_components::plan::LaunchFile;
    let parse = |f: &str| LaunchFile::parse(&std::fs::read_to_string(f).unwrap(), f).unwrap();
    let (robot, emulated) = (
        parse("launch/hardware.toml"),
        parse("launch/hardware_emulated.toml"),
    );
    let (mut a, mut b) = (robot.sensor.clone(), emulated.sensor.clone());
    for s in [&mut a, &mut b] {
        s.iio.as_mut().unwrap().iio_root = "/".into();
        s.encoders.as_mut().unwrap().counter_root = "/".into();
    }
    assert_eq!(a, b);
    let (mut a, mut b) = (robot.motor.clone(), emulated.motor.clone());
    for m in [&mut a, &mut b] {
        let h = m.hbridge.as_mut().unwrap();
        h.pwm_root = "/".into();
        h.dry_run = false;
        for motor in &mut h.motors {
            (motor.direction_chip, motor.direction_line) = (None, None);
            motor.direction_value_file = None;
        }
    }
    assert_eq!(a, b);
    assert_eq!(robot.controller, emulated.controller);
    assert_eq!(robot.run.rate_hz, emulated.run.rate_hz);
    // The robot on its back has the same wiring too (its bridges written, not dry).
    let wheels_up = parse("launch/robot_wheels_up.toml");
    assert_eq!(robot.sensor, wheels_up.sensor);
    let mut m = wheels_up.motor.clone();
    m.hbridge.as_mut().unwrap().dry_run = true;
    assert_eq!(robot.motor, m);
    // The emulated robot held still for calibration: the emulated robot's devices and wiring.
    let still = parse("launch/hardware_emulated_still.toml");
    assert_eq!(still.sensor, emulated.sensor);
    assert_eq!(still.motor, emulated.motor);
    assert!(still.plant.wheels_up && still.plant.emulate_devices);
}

/// A fake robot in `dir/devices`: the IMU upright and still (the thesis's neutral voltages at
/// 0.305 mV per step), the counters at 0, two exported PWM channels and two GPIO value files.
fn fake_robot(dir: &Path) -> std::path::PathBuf {
    let root = dir.join("devices");
    let adc = root.join("iio/iio:device0");
    std::fs::create_dir_all(&adc).unwrap();
    for (k, raw) in [(0, 8197), (1, 11475), (2, 8197)] {
        std::fs::write(adc.join(format!("in_voltage{k}_raw")), format!("{raw}\n")).unwrap();
    }
    std::fs::write(adc.join("in_voltage_scale"), "0.305\n").unwrap();
    for c in 0..2 {
        let d = root.join(format!("counter/counter{c}/count0"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("count"), "0\n").unwrap();
    }
    for ch in 0..2 {
        let d = root.join(format!("pwm/pwmchip0/pwm{ch}"));
        std::fs::create_dir_all(&d).unwrap();
        for f in ["period", "duty_cycle", "enable", "polarity"] {
            std::fs::write(d.join(f), "").unwrap();
        }
        std::fs::write(root.join(format!("gpio{ch}")), "").unwrap();
    }
    root
}

/// The robot's launch file `shipped` pointed at the fake robot `root` (its direction lines
/// value files), for `duration_s`.
fn on_fake_robot(shipped: &str, root: &Path, dir: &Path, duration_s: f64) -> std::path::PathBuf {
    let r = root.display();
    let text = std::fs::read_to_string(shipped)
        .unwrap()
        .replace("/sys/bus/iio/devices", &format!("{r}/iio"))
        .replace("/sys/bus/counter/devices", &format!("{r}/counter"))
        .replace("/sys/class/pwm", &format!("{r}/pwm"))
        .replace("direction_line = 17", "")
        .replace("direction_line = 27", "")
        .replacen(
            "direction_chip = \"/dev/gpiochip0\"",
            &format!("direction_value_file = \"{r}/gpio0\""),
            1,
        )
        .replacen(
            "direction_chip = \"/dev/gpiochip0\"",
            &format!("direction_value_file = \"{r}/gpio1\""),
            1,
        );
    // hardware.toml runs until Ctrl-C, robot_wheels_up.toml for 20 s.
    let text = text
        .replace(
            "# duration_s = 30.0",
            &format!("duration_s = {duration_s} #"),
        )
        .replace("duration_s = 20.0", &format!("duration_s = {duration_s}"));
    // The fake ADC's values never move, as no live sensor's do: not a frozen sensor here.
    let text = format!("{text}\n[estimator.faults]\nfrozen_after = 0\n");
    let file = dir.join("robot.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// On the robot no simulator runs: `launch/hardware.toml` (on a fake tree, its first
/// power-up dry run) runs the sensor on its own clock for the run's duration and ends there;
/// the duties are computed, the bridges never written.
#[test]
fn the_robot_runs_without_a_simulator_for_its_duration() {
    let dir = scratch("robot");
    let root = fake_robot(&dir);
    let file = on_fake_robot("launch/hardware.toml", &root, &dir, 1.0);
    let (out, s) = launch(&file, &[], &dir, "robot");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert!(s.on_robot);
    assert!(s.components.iter().all(|c| c.role != "plant"), "{s:#?}");
    assert!(s.trajectory_digest.is_none());
    // The launcher ended it at the duration: a second of wall time, at most a second of the
    // sensor's periods (its clock never runs ahead; a loaded machine makes it miss some).
    let cycles = s.cycles.unwrap();
    assert!(cycles > 0 && cycles <= 1_050, "{s:#?}");
    assert!(s.wall_time_s >= 1.0, "{s:#?}");
    assert!(
        s.components.iter().all(|c| c.exit == "exit status: 0"),
        "{s:#?}"
    );
    let d = s.motor_driver.as_ref().unwrap();
    // The dry run computed the duties (the law ran on the readings) and wrote none.
    let motor = s.components.iter().find(|c| c.role == "motor").unwrap();
    assert!(d.dry_run && d.duty_writes > 0, "{d:#?}");
    assert!(d.duty_writes <= 2 * motor.cycles, "{d:#?} {motor:#?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("on the robot"), "{stdout}");
    for ch in 0..2 {
        let c = root.join(format!("pwm/pwmchip0/pwm{ch}"));
        assert_eq!(
            std::fs::read_to_string(c.join("duty_cycle"))
                .unwrap()
                .trim(),
            ""
        );
    }
}

/// `twip calibrate sensors` on a fake tree whose files nobody writes (the IMU's raw values
/// never move): every channel is named frozen and nothing is written (it used to write a
/// gyro noise of 0.000000 without a word).
#[test]
fn calibrating_a_device_tree_nobody_writes_is_refused_by_channel() {
    let dir = scratch("calibrate");
    let root = dir.join("devices");
    let adc = root.join("iio/iio:device0");
    std::fs::create_dir_all(&adc).unwrap();
    for (k, raw) in [(0, 8190), (1, 11490), (2, 8132)] {
        std::fs::write(adc.join(format!("in_voltage{k}_raw")), format!("{raw}\n")).unwrap();
    }
    std::fs::write(adc.join("in_voltage_scale"), "0.305\n").unwrap();
    for c in 0..2 {
        let d = root.join(format!("counter/counter{c}/count0"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("count"), "7\n").unwrap();
    }
    let r = root.display();
    let launch_file = dir.join("robot.toml");
    std::fs::write(
        &launch_file,
        std::fs::read_to_string("launch/hardware.toml")
            .unwrap()
            .replace("/sys/bus/iio/devices", &format!("{r}/iio"))
            .replace("/sys/bus/counter/devices", &format!("{r}/counter")),
    )
    .unwrap();
    let out_file = dir.join("my_robot.toml");
    let calibrate = || {
        twip()
            .args(["calibrate", "sensors"])
            .arg(&launch_file)
            .args(["--seconds", "1.2", "--out"])
            .arg(&out_file)
            .output()
            .unwrap()
    };
    // A fake ADC nobody writes never moves: frozen, refused by channel, nothing written.
    let out = calibrate();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    for ch in ["accelerometer x", "accelerometer y", "gyro"] {
        assert!(err.contains(&format!("the {ch} (changed in 0 of")), "{err}");
    }
    assert!(!out_file.exists());
}

/// The emulated robot held still (`launch/hardware_emulated_still.toml`, running): the
/// calibration reads its devices in the launch's own run directory and gives back the
/// sensor model's neutral voltages and noise, the parameter file's own values; the rest of
/// the file is kept, and a second run refuses to replace it. Without a running launch of the
/// file, it says to start one.
#[test]
fn calibrating_the_emulated_robot_gives_back_the_sensor_models_values() {
    let dir = scratch("calibrate_emulated");
    let file = Path::new("launch/hardware_emulated_still.toml");
    let out_file = dir.join("my_robot.toml");
    let calibrate = || {
        twip()
            .args(["calibrate", "sensors"])
            .arg(file)
            .args(["--seconds", "2", "--out"])
            .arg(&out_file)
            .env("TMPDIR", &*dir)
            .output()
            .unwrap()
    };
    let out = calibrate();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("Start `twip launch"),
        "{}",
        text(&out)
    );
    let mut launch = twip()
        .arg("launch")
        .arg(file)
        .arg("--quiet")
        .env("TMPDIR", &*dir)
        .spawn()
        .unwrap();
    // Its devices are there once the launch has made them, and hold the robot's readings once
    // the plant runs (until then the ADC reads its raw 0, a rail: faulty, and a slow start on
    // a loaded machine would leave too little still time).
    let adc = dir.join(format!(
        "twip-{}/devices/iio/iio:device0/in_voltage0_raw",
        launch.id()
    ));
    let written = (0..3000).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::read_to_string(&adc).is_ok_and(|v| v.trim() != "0" && !v.trim().is_empty())
    });
    assert!(written, "the plant never wrote {}", adc.display());
    let out = calibrate();
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(launch.id() as i32, libc::SIGINT) };
    launch.wait().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let written = std::fs::read_to_string(&out_file).unwrap();
    let p = twip_model::params::Params::from_toml_str(&written, "my_robot.toml").unwrap();
    let thesis = twip_model::params::Params::thesis();
    let (got, want) = (&p.sensors, &thesis.sensors);
    for (name, g, w) in [
        (
            "accel_x_neutral_v",
            got.accel_x_neutral_v,
            want.accel_x_neutral_v,
        ),
        (
            "accel_y_at_rest_v",
            got.accel_y_at_rest_v,
            want.accel_y_at_rest_v,
        ),
        ("gyro_neutral_v", got.gyro_neutral_v, want.gyro_neutral_v),
    ] {
        assert!((g - w).abs() < 1e-3, "{name}: {g} against {w}\n{written}");
    }
    for (name, g, w) in [
        ("gyro_noise_v", got.gyro_noise_v, want.gyro_noise_v),
        ("accel_noise_v", got.accel_noise_v, want.accel_noise_v),
    ] {
        assert!(
            (g / w - 1.0).abs() < 0.15,
            "{name}: {g} against {w}\n{written}"
        );
    }
    assert_eq!(p.body, thesis.body);
    assert!(written.contains("# Table A.3 and §6.3."), "{written}");
    assert!(written.contains("twip calibrate sensors"), "{written}");
    let again = calibrate();
    assert_eq!(again.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("--force"),
        "{}",
        text(&again)
    );
}

/// The robot on its back (`launch/robot_wheels_up.toml`, on a fake tree): no simulator, no
/// balancing law, the script's chirp reaches both bridges as duties (the right one reversed,
/// as it is mounted), and the recorder logs the voltage the diagnosis needs.
#[test]
fn the_wheels_up_robot_drives_the_bridges_with_the_chirp_and_logs_it() {
    let dir = scratch("wheels_up_robot");
    let root = fake_robot(&dir);
    let file = on_fake_robot("launch/robot_wheels_up.toml", &root, &dir, 1.5);
    let log = dir.join("wheels.csv");
    let log_arg = log.display().to_string();
    let (out, s) = launch(&file, &["--record", &log_arg], &dir, "w");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert!(s.on_robot);
    let d = s.motor_driver.as_ref().unwrap();
    assert!(!d.dry_run && d.errors == 0 && d.duty_writes > 0, "{d:#?}");
    // 2 N·m at 0.1 Hz rising: about 0.9 s in, 2·sin(2π·0.1·0.9) ≈ 1.0 N·m ≈ 1.6 V of 20 V.
    assert!(d.max_duty_ns > 2_000 && d.max_duty_ns < 12_000, "{d:#?}");
    assert_eq!(s.disarm_events, Some(0), "lying on its back is no fall");
    let csv = std::fs::read_to_string(&log).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "voltage").unwrap();
    let v: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert!(v.len() > 500, "{} rows", v.len());
    let max = v.iter().cloned().fold(0.0, f64::max);
    assert!(max > 1.0 && max < 3.2, "largest voltage {max}");
    for ch in 0..2 {
        let c = root.join(format!("pwm/pwmchip0/pwm{ch}"));
        assert_eq!(
            std::fs::read_to_string(c.join("enable")).unwrap().trim(),
            "0"
        );
    }
    // The fake counters never moved while the bridges were driven: named.
    assert_eq!(
        s.silent_encoders,
        vec!["counter0/count0".to_string(), "counter1/count0".to_string()]
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("encoder counter0/count0 never counted"),
        "{}",
        text(&out)
    );
    // The left motor forward, the right reversed (mounted mirrored).
    assert_eq!(
        std::fs::read_to_string(root.join("gpio0")).unwrap().trim(),
        "1"
    );
    assert_eq!(
        std::fs::read_to_string(root.join("gpio1")).unwrap().trim(),
        "0"
    );
}

/// Ctrl-C during `twip bench` stops the whole bench, not only the launch going on, and the
/// report says what was cut and gives the seconds that ran, not the nominal ones.
#[test]
fn an_interrupted_bench_stops_and_says_what_was_cut() {
    let dir = scratch("bench_stop");
    let json = dir.join("bench.json");
    let child = twip()
        .args(["bench", "--seconds", "60", "--runs", "3", "--json"])
        .arg(&json)
        .env("TMPDIR", &*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the realtime launch's plant is stepping (as `twip ps` sees it), Ctrl-C the
    // bench alone.
    let mut stepping = false;
    for _ in 0..600 {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let ps = twip()
            .args(["ps", "--json"])
            .env("TMPDIR", &*dir)
            .output()
            .unwrap();
        let launches: serde_json::Value =
            serde_json::from_slice(&ps.stdout).unwrap_or(serde_json::Value::Null);
        stepping = launches.as_array().is_some_and(|l| {
            l.iter().any(|launch| {
                launch["components"].as_array().is_some_and(|c| {
                    c.iter()
                        .any(|c| c["role"] == "plant" && c["cycles"].as_u64() > Some(100))
                })
            })
        });
        if stepping {
            break;
        }
    }
    assert!(stepping, "the bench's realtime launch never stepped");
    // SAFETY: kill(2) on this test's child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("INTERRUPTED: the realtime run stopped at")
            && stdout.contains("3 of 3 lockstep runs not run")
            && stdout.contains("lockstep: no run completed"),
        "{}",
        text(&out)
    );
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let ran = figures["realtime_seconds"].as_f64().unwrap();
    assert!(ran > 0.0 && ran < 60.0, "{figures}");
    assert_eq!(figures["lockstep_runs"], 0);
    assert_eq!(figures["interrupted"].as_array().unwrap().len(), 2);
}

/// `[ROLE.rt]`: what is permitted is applied and recorded, what is not is a warning naming the
/// role and the setting, and the run goes on; neither changes a lockstep run's numbers.
#[test]
fn real_time_settings_are_applied_or_named_and_change_no_lockstep_number() {
    let dir = scratch("rt");
    let base = "[run]\nclock = \"lockstep\"\nduration_s = 2.0\n";
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, base).unwrap();
    let rt = dir.join("rt.toml");
    std::fs::write(
        &rt,
        format!(
            "{base}[controller.rt]\npriority = 10\nlock_memory = true\ncpu = 0\n[sensor.rt]\ncpu = 4096\n"
        ),
    )
    .unwrap();
    // Whether this machine lets a process have SCHED_FIFO (root or CAP_SYS_NICE): tried on a
    // thread of this test, which then ends.
    let fifo_permitted = std::thread::spawn(|| {
        let param = libc::sched_param { sched_priority: 10 };
        // SAFETY: sched_setscheduler on this (short-lived) thread.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
    })
    .join()
    .unwrap();
    let (out, s) = launch(&rt, &[], &dir, "rt");
    assert!(out.status.success(), "{}", text(&out));
    let of = |role: &str| {
        s.components
            .iter()
            .find(|c| c.role == role)
            .and_then(|c| c.rt)
            .unwrap_or_else(|| panic!("no rt record for the {role}: {s:#?}"))
    };
    let c = of("controller");
    assert_eq!(c.priority, Some(10));
    assert_eq!(c.priority_in_effect, fifo_permitted, "{c:?}");
    assert!(c.pinned, "{c:?}");
    let sensor = of("sensor");
    assert!(!sensor.pinned && sensor.cpu == Some(4096), "{sensor:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sensor#0: rt.cpu = 4096"), "{err}");
    assert!(
        s.components
            .iter()
            .filter(|c| c.role != "controller" && c.role != "sensor")
            .all(|c| c.rt.is_none())
    );
    let (_, p) = launch(&plain, &[], &dir, "plain");
    assert_eq!(s.trajectory_digest, p.trajectory_digest);
}

/// `twip bench --transport all`: every transport carries every sample it took, and says so.
/// The sink's count of missing `seq` numbers must equal the source's sent minus the sink's
/// received (two independent counts), no sample may arrive corrupt or out of order, and the
/// sweep says where UDP cannot go instead of leaving a gap. (Latencies are reported, never
/// asserted.)
#[test]
fn the_transport_bench_accounts_for_every_sample() {
    let dir = scratch("bench_transport");
    let json = dir.join("t.json");
    let svg = dir.join("t.svg");
    let out = twip()
        .args([
            "bench",
            "--transport",
            "all",
            "--seconds",
            "0.5",
            "--payloads",
            "64,128K",
            "--spin-us",
            "50",
            "--json",
        ])
        .arg(&json)
        .arg("--svg")
        .arg(&svg)
        .env("TMPDIR", &*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = out.id();
    let out = out.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(f["interrupted"].as_array().unwrap().is_empty(), "{f:#}");
    assert!(f["twip_pipeline"]["end_to_end"]["count"].as_u64() > Some(100));
    let chains = f["chains"].as_array().unwrap();
    let names: Vec<&str> = chains
        .iter()
        .map(|c| c["spec"]["transport"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["iox2-event", "iox2-poll", "unix", "udp"]);
    let check = |c: &serde_json::Value, samples: u64, hops: usize| {
        let stages = c["stages"].as_array().unwrap();
        assert_eq!(stages.len(), hops + 1, "{c:#}");
        let (sent, received) = (c["sent"].as_u64().unwrap(), c["received"].as_u64().unwrap());
        let sink = stages.last().unwrap();
        assert_eq!(
            stages[0]["sent"].as_u64().unwrap() + stages[0]["send_drops"].as_u64().unwrap(),
            samples,
            "the source sends one sample per period: {c:#}"
        );
        assert_eq!(
            sink["gaps"].as_u64().unwrap() + received,
            samples,
            "missing seq and received add up: {c:#}"
        );
        assert_eq!(c["lost"].as_u64().unwrap(), sent - received, "{c:#}");
        for s in stages {
            assert_eq!(s["corrupt"], 0, "{c:#}");
            assert_eq!(s["out_of_order"], 0, "{c:#}");
        }
        // Every received sample is in the latencies (no warm-up here), once per hop.
        assert_eq!(c["end_to_end"]["summary"]["count"].as_u64(), Some(received));
        let hop_counts: Vec<u64> = c["hops"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["summary"]["count"].as_u64().unwrap())
            .collect();
        assert_eq!(hop_counts, vec![received; hops], "{c:#}");
        assert!(c["cpu_cores"].as_f64().unwrap() > 0.0);
    };
    for c in chains {
        check(c, 500, 3);
    }
    let sweep = f["sweep"].as_array().unwrap();
    // 64 B and 128 KiB over iox2-event, unix, udp (busy-poll is left out of the sweep).
    assert_eq!(sweep.len(), 6, "{f:#}");
    for p in sweep {
        let big_udp = p["transport"] == "udp" && p["payload_bytes"] == 128 << 10;
        if big_udp {
            assert!(
                p["not_possible"].as_str().unwrap().contains("65507"),
                "{p:#}"
            );
            assert!(p.get("result").is_none());
        } else {
            check(&p["result"], 50, 1);
        }
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("too large"), "{stdout}");
    // Every chain removed its iceoryx2 prefix (`twip<bench PID>_…`).
    let left = leftovers(pid);
    assert!(left.is_empty(), "{left:?}");
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.contains("<svg") && picture.contains("iox2-event"));
}

/// The bench-hop processes of a transport bench whose run directory is under `dir`.
fn bench_hops_under(dir: &Path) -> Vec<u32> {
    let needle = dir.to_str().unwrap();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let cmd = String::from_utf8_lossy(&cmd);
            (cmd.contains("bench-hop") && cmd.contains(needle)).then_some(pid)
        })
        .collect()
}

/// Ctrl-C during a transport chain stops it and everything after it: the chain's stages end
/// and report what they carried, nothing of the run is left behind, and the report says
/// what was cut.
#[test]
fn an_interrupted_transport_bench_stops_its_chain_and_says_so() {
    let dir = scratch("bench_transport_stop");
    let json = dir.join("t.json");
    let child = twip()
        .args([
            "bench",
            "--transport",
            "unix,udp",
            "--chains-only",
            "--seconds",
            "60",
            "--payloads",
            "64",
            "--json",
        ])
        .arg(&json)
        .env("TMPDIR", &*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the first chain's four stages run, a moment for samples to flow, then Ctrl-C the
    // bench alone.
    let mut running = false;
    for _ in 0..300 {
        std::thread::sleep(std::time::Duration::from_millis(50));
        if bench_hops_under(&dir).len() == 4 {
            running = true;
            break;
        }
    }
    assert!(running, "the unix chain never started");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let pid = child.id();
    // SAFETY: kill(2) on this test's child.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(bench_hops_under(&dir).is_empty(), "stages left running");
    let left = leftovers(pid);
    assert!(left.is_empty(), "{left:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("INTERRUPTED"), "{}", text(&out));
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cut: Vec<&str> = f["interrupted"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert!(cut.contains(&"the unix chain"), "{cut:?}");
    assert!(cut.iter().any(|c| c.contains("1 of 2 chains")), "{cut:?}");
    assert!(cut.iter().any(|c| c.contains("sweep")), "{cut:?}");
    let chains = f["chains"].as_array().unwrap();
    assert_eq!(chains.len(), 1, "{f:#}");
    let c = &chains[0];
    let (sent, received) = (c["sent"].as_u64().unwrap(), c["received"].as_u64().unwrap());
    assert!(sent > 0 && sent < 60_000, "{c:#}");
    assert!(received <= sent, "{c:#}");
    assert_eq!(c["lost"].as_u64().unwrap(), sent - received, "{c:#}");
    assert!(f["sweep"].as_array().unwrap().is_empty());
    // The run directory (the Unix sockets) is gone.
    let left: Vec<_> = std::fs::read_dir(&*dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| n.to_string_lossy().starts_with("twip-bench-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
