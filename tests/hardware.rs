//! The real drivers in the loop: the motor output on fake PWM channels, the sensor on fake
//! IIO devices, the robot the plant emulates, a robot without a simulator, calibration.

mod common;

use common::*;
use std::path::Path;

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
