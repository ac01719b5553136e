//! The robot's devices, emulated by the plant simulator (`[plant] emulate_devices = true`):
//! the real drivers run in the loop against a tree of ordinary files that stands in for
//! sysfs, so a launch with the robot's drivers and wiring is tested end to end on a desktop.
//!
//! Each cycle, before it publishes its state, the plant writes what the robot's devices
//! would read (the IMU's three ADC inputs as raw values, the two encoder counts) into the
//! files the real sensor (driver `iio`) reads; once the motor output has answered the cycle,
//! it reads the voltage from the files the real motor output (driver `pwm_sysfs`) wrote:
//! enable, duty cycle over period, polarity, the direction line, times the bridge's supply.
//! The motor sample only tells the plant that the cycle's command is out.
//!
//! Lockstep only: there, the plant writes the sensor's files before the sensor is woken and
//! reads the bridges' after they were written, so no read sees half a write. The plant
//! makes the files' layout at start ([`create_tree`], before any driver opens them) and
//! refuses a root under `/sys` or `/dev`.

use crate::motor::hbridge::{AttributeFile, HBridgeConfig};
use crate::plan::Plan;
use crate::sensor::iio::{Attribute, CounterEncodersConfig, IioImuConfig};
use crate::sensor::{SensorAcquisition, SimulatedImuEncoder};
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use twip_interfaces::{PlantState, SensorReading};

/// The emulated devices' wiring: the sensor's and the motor output's sections, their paths
/// resolved.
#[derive(Debug, Clone)]
pub struct EmulatedWiring {
    pub imu: IioImuConfig,
    pub encoders: CounterEncodersConfig,
    pub hbridge: HBridgeConfig,
}

impl EmulatedWiring {
    /// The wiring of `plan`'s real sensor and motor output, or what is missing.
    pub fn of(plan: &Plan) -> Result<Self> {
        let missing = |what: &str| {
            Error::Config(format!(
                "plant.emulate_devices: the emulated devices are the real drivers' ({what} is missing)"
            ))
        };
        let mut imu = plan
            .launch
            .sensor
            .iio
            .clone()
            .ok_or_else(|| missing("[sensor.iio]"))?;
        let mut encoders = plan
            .launch
            .sensor
            .encoders
            .clone()
            .ok_or_else(|| missing("[sensor.encoders]"))?;
        let mut hbridge = plan
            .launch
            .motor
            .hbridge
            .clone()
            .ok_or_else(|| missing("[motor.hbridge]"))?;
        imu.iio_root = plan.resolve_path(&imu.iio_root);
        encoders.counter_root = plan.resolve_path(&encoders.counter_root);
        hbridge.resolve_paths(|p| plan.resolve_path(p));
        let w = EmulatedWiring {
            imu,
            encoders,
            hbridge,
        };
        w.check_roots()?;
        if let Some(a) = &w.hbridge.supply_adc
            && a.iio_root == w.imu.iio_root
            && a.device == w.imu.device
            && [
                w.imu.accel_x_channel,
                w.imu.accel_y_channel,
                w.imu.gyro_channel,
            ]
            .contains(&a.channel)
        {
            return Err(Error::Config(format!(
                "motor.hbridge.supply_adc.channel = {} is one of the IMU's inputs on iio:device{}",
                a.channel, a.device
            )));
        }
        Ok(w)
    }

    fn adc_dir(&self) -> PathBuf {
        self.imu
            .iio_root
            .join(format!("iio:device{}", self.imu.device))
    }

    fn count_file(&self, k: usize) -> PathBuf {
        let e = &self.encoders.encoders[k];
        self.encoders
            .counter_root
            .join(format!("counter{}/count{}/count", e.counter, e.count))
    }

    fn pwm_dir(&self, k: usize) -> PathBuf {
        let m = &self.hbridge.motors[k];
        self.hbridge
            .pwm_root
            .join(format!("pwmchip{}/pwm{}", m.pwm_chip, m.pwm_channel))
    }

    fn direction_file(&self, k: usize) -> Result<&Path> {
        self.hbridge.motors[k]
            .direction_value_file
            .as_deref()
            .ok_or_else(|| {
                Error::Config(format!(
                    "plant.emulate_devices: motor.hbridge.motors[{k}] has its direction on a GPIO character device, which a file cannot stand in for: give it a direction_value_file to emulate it"
                ))
            })
    }

    /// Every path the emulation writes is outside the kernel's trees: it must never touch a
    /// real device. Each path is resolved as the kernel would (its existing part canonical,
    /// symlinks and `..` followed), so neither `/tmp/../sys` nor a symlink planted at a
    /// scratch path leads into /sys, /dev or /proc.
    fn check_roots(&self) -> Result<()> {
        let mut paths = vec![
            ("sensor.iio.iio_root", self.imu.iio_root.clone()),
            (
                "sensor.encoders.counter_root",
                self.encoders.counter_root.clone(),
            ),
            ("motor.hbridge.pwm_root", self.hbridge.pwm_root.clone()),
        ];
        if let Some(a) = &self.hbridge.supply_adc {
            paths.push(("motor.hbridge.supply_adc.iio_root", a.iio_root.clone()));
        }
        for k in 0..2 {
            paths.push((
                if k == 0 {
                    "motor.hbridge.motors[0].direction_value_file"
                } else {
                    "motor.hbridge.motors[1].direction_value_file"
                },
                self.direction_file(k)?.to_path_buf(),
            ));
        }
        for (field, p) in paths {
            let resolved = resolve_as_the_kernel_would(&p).map_err(|why| {
                Error::Config(format!(
                    "plant.emulate_devices: {field} = {}: {why}",
                    p.display()
                ))
            })?;
            if ["/sys", "/dev", "/proc"]
                .iter()
                .any(|k| resolved.starts_with(k))
            {
                return Err(Error::Config(format!(
                    "plant.emulate_devices: {field} = {} is in a kernel device tree ({}); the emulation writes its files, so point the drivers' roots at a scratch directory",
                    p.display(),
                    resolved.display()
                )));
            }
        }
        Ok(())
    }
}

/// `p` with its longest existing prefix canonicalised (symlinks, `.` and `..` resolved) and
/// the rest appended; a `..` in the part that does not exist yet is refused (it cannot be
/// resolved before it exists).
fn resolve_as_the_kernel_would(p: &Path) -> std::result::Result<PathBuf, String> {
    let absolute = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map_err(|e| format!("no current directory: {e}"))?
            .join(p)
    };
    let mut existing = absolute.as_path();
    let mut rest = vec![];
    while std::fs::symlink_metadata(existing).is_err() {
        let Some(parent) = existing.parent() else {
            break;
        };
        rest.push(existing.file_name().map(|n| n.to_os_string()));
        existing = parent;
    }
    let mut out = std::fs::canonicalize(existing)
        .map_err(|e| format!("cannot resolve {}: {e}", existing.display()))?;
    for part in rest.into_iter().rev() {
        match part {
            Some(name) => out.push(name),
            None => return Err("a `..` in a part of the path that does not exist yet".into()),
        }
    }
    Ok(out)
}

/// The emulated ADC's step (its `in_voltage_scale`), mV: the sensor model's ADC resolution.
fn adc_scale_mv(plan: &Plan) -> f64 {
    let r = plan.params.sensors.adc_resolution_v;
    if r > 0.0 { r * 1e3 } else { 5e3 / 65_536.0 }
}

/// Makes the emulated tree: the ADC (its three raw inputs, a shared scale), the counters at
/// 0, the PWM channels exported and disabled, the direction value files at 0. Called by the
/// launcher before any driver opens a device.
pub fn create_tree(plan: &Plan) -> Result<()> {
    let w = EmulatedWiring::of(plan)?;
    let put = |path: &Path, text: &str| -> Result<()> {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
        }
        std::fs::write(path, text).map_err(|e| Error::io(path, e))
    };
    let adc = w.adc_dir();
    put(&adc.join("name"), "twip-emulated-adc\n")?;
    put(
        &adc.join("in_voltage_scale"),
        &format!("{}\n", adc_scale_mv(plan)),
    )?;
    for ch in [
        w.imu.accel_x_channel,
        w.imu.accel_y_channel,
        w.imu.gyro_channel,
    ] {
        put(&adc.join(format!("in_voltage{ch}_raw")), "0\n")?;
    }
    if let Some(a) = &w.hbridge.supply_adc {
        // The nominal supply, steady: the emulated bridges put out supply_v × duty.
        let dir = a.iio_root.join(format!("iio:device{}", a.device));
        let scale = adc_scale_mv(plan);
        // The emulated ADCs all have the sensor model's step (a stale tree's is replaced).
        put(&dir.join("in_voltage_scale"), &format!("{scale}\n"))?;
        let raw = (w.hbridge.supply_v / a.divider / (scale * 1e-3)).round() as i64;
        put(
            &dir.join(format!("in_voltage{}_raw", a.channel)),
            &format!("{raw}\n"),
        )?;
    }
    // The counts of the initial state, so that the sensor's start and the plant's first
    // state agree (a start 20 counts away would read as a jump).
    let x0 = plan.launch.plant.initial_state;
    let counts = twip_model::sensors::encoder_counts(&plan.params.sensors, x0[0] - x0[2]);
    for k in 0..2 {
        put(
            &w.count_file(k),
            &format!("{}\n", w.encoders.encoders[k].sign as i64 * counts),
        )?;
        let pwm = w.pwm_dir(k);
        for (f, v) in [
            ("period", "0"),
            ("duty_cycle", "0"),
            ("enable", "0"),
            ("polarity", "normal"),
        ] {
            put(&pwm.join(f), v)?;
        }
        put(w.direction_file(k)?, "0")?;
    }
    Ok(())
}

/// One emulated H-bridge: the files the motor output writes, read back.
#[derive(Debug)]
struct EmulatedBridge {
    enable: Attribute,
    period: Attribute,
    duty: Attribute,
    polarity: Attribute,
    direction: Attribute,
    sign: f64,
    deadband_v: f64,
}

impl EmulatedBridge {
    /// The voltage across the motor, in the plant's sense: the bridge's output (supply ×
    /// duty / period, its sign the direction line's) as the wiring says the motor is mounted,
    /// less the dead band the wiring says it swallows.
    fn voltage(&self, supply_v: f64) -> Result<f64> {
        if self.enable.read_i64()? == 0 {
            return Ok(0.0);
        }
        let period = self.period.read_i64()?;
        let duty = self.duty.read_i64()?;
        if period <= 0 || !(0..=period).contains(&duty) {
            return Err(Error::Device {
                device: "emulated PWM".into(),
                message: format!("enabled with duty {duty} ns of period {period} ns"),
            });
        }
        let mut word = [0u8; 16];
        let mut fraction = duty as f64 / period as f64;
        if self.polarity.read_word(&mut word)? == b"inversed" {
            fraction = 1.0 - fraction;
        }
        let forward = self.direction.read_i64()? != 0;
        let bridge = supply_v * fraction * if forward { 1.0 } else { -1.0 };
        let v = self.sign * bridge;
        Ok(v.signum() * (v.abs() - self.deadband_v).max(0.0))
    }
}

/// The devices, written and read once per cycle by the plant.
#[derive(Debug)]
pub struct EmulatedDevices {
    sensors: SimulatedImuEncoder,
    reading: SensorReading,
    adc: [AttributeFile; 3],
    /// The ADC's step, V, and the range of its raw values.
    scale_v: f64,
    raw_range: (i64, i64),
    counts: [AttributeFile; 2],
    count_sign: [i64; 2],
    bridges: [EmulatedBridge; 2],
    supply_v: f64,
    /// The cycle whose readings `reading` holds.
    written_cycle: Option<u64>,
    pub write_errors: u64,
    pub read_errors: u64,
}

impl EmulatedDevices {
    /// Opens the tree [`create_tree`] made.
    pub fn open(plan: &Plan) -> Result<Self> {
        let w = EmulatedWiring::of(plan)?;
        let adc = w.adc_dir();
        let raw = |ch: u32| AttributeFile::open(adc.join(format!("in_voltage{ch}_raw")));
        let bridge = |k: usize| -> Result<EmulatedBridge> {
            let dir = w.pwm_dir(k);
            let a = |f: &str| Attribute::open(dir.join(f), f);
            Ok(EmulatedBridge {
                enable: a("enable")?,
                period: a("period")?,
                duty: a("duty_cycle")?,
                polarity: a("polarity")?,
                direction: Attribute::open(w.direction_file(k)?.to_path_buf(), "direction")?,
                sign: w.hbridge.motors[k].sign,
                deadband_v: w.hbridge.motors[k].deadband_v,
            })
        };
        Ok(EmulatedDevices {
            sensors: SimulatedImuEncoder::from_plan(plan),
            reading: SensorReading::default(),
            adc: [
                raw(w.imu.accel_x_channel)?,
                raw(w.imu.accel_y_channel)?,
                raw(w.imu.gyro_channel)?,
            ],
            scale_v: adc_scale_mv(plan) * 1e-3,
            raw_range: (w.imu.raw_min, w.imu.raw_max),
            counts: [
                AttributeFile::open(w.count_file(0))?,
                AttributeFile::open(w.count_file(1))?,
            ],
            count_sign: w.encoders.encoders.clone().map(|e| e.sign as i64),
            bridges: [bridge(0)?, bridge(1)?],
            supply_v: w.hbridge.supply_v,
            written_cycle: None,
            write_errors: 0,
            read_errors: 0,
        })
    }

    fn write(&mut self, truth: &PlantState) -> Result<()> {
        // A state published again (for a restarted component) reads as it did: no new noise.
        if self.written_cycle != Some(truth.header.cycle) {
            self.sensors.acquire(truth, &mut self.reading);
            self.written_cycle = Some(truth.header.cycle);
        }
        let r = &self.reading;
        for (file, v) in self.adc.iter().zip([r.accel_x_v, r.accel_y_v, r.gyro_v]) {
            // An input beyond the ADC's range reads at its rail, as a real one does.
            let raw = (v / self.scale_v).round() as i64;
            file.store_i64(raw.clamp(self.raw_range.0, self.raw_range.1))?;
        }
        for k in 0..2 {
            self.counts[k].store_i64(self.count_sign[k] * r.encoder_counts[k])?;
        }
        Ok(())
    }

    /// Writes what the sensors read in `truth`; a failed write is logged once and counted.
    pub fn write_sensors(&mut self, truth: &PlantState) {
        if let Err(e) = self.write(truth) {
            if self.write_errors == 0 {
                tracing::error!("plant: emulating the sensors: {e}");
            }
            self.write_errors += 1;
        }
    }

    /// The voltages the bridges put out; 0 V for a bridge whose files cannot be read (logged
    /// once, counted).
    pub fn motor_voltages(&mut self) -> [f64; 2] {
        let mut v = [0.0; 2];
        for (k, b) in self.bridges.iter().enumerate() {
            match b.voltage(self.supply_v) {
                Ok(x) => v[k] = x,
                Err(e) => {
                    if self.read_errors == 0 {
                        tracing::error!("plant: reading the emulated H-bridge {k}: {e}");
                    }
                    self.read_errors += 1;
                }
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::MotorDriver;
    use crate::motor::hbridge::HBridgeMotorDriver;
    use crate::plan::LaunchFile;
    use crate::sensor::iio::IioImuCounterEncoders;
    use twip_model::params::Params;

    const WIRING: &str = "[run]\nclock = \"lockstep\"\n[plant]\nemulate_devices = true\n\
        [sensor]\nimplementation = \"real\"\n[sensor.iio]\niio_root = \"iio\"\ndevice = 1\n\
        accel_x_channel = 4\naccel_y_channel = 5\ngyro_channel = 6\n[sensor.encoders]\n\
        counter_root = \"counter\"\nmax_counts_per_period = 20\n[[sensor.encoders.encoders]]\n\
        counter = 0\ncount = 0\n[[sensor.encoders.encoders]]\ncounter = 0\ncount = 1\nsign = -1\n\
        [motor]\nimplementation = \"real\"\ndriver = \"pwm_sysfs\"\n[motor.hbridge]\n\
        pwm_root = \"pwm\"\nsupply_v = 12.0\nvoltage_limit_v = 12.0\nslew_v_per_s = 1e6\n\
        [[motor.hbridge.motors]]\npwm_chip = 0\npwm_channel = 0\n\
        direction_value_file = \"gpio/20\"\ndeadband_v = 0.5\n[[motor.hbridge.motors]]\n\
        pwm_chip = 0\npwm_channel = 1\nsign = -1.0\ndirection_value_file = \"gpio/21\"\n";

    /// A plan of `text` whose relative paths are in a scratch directory (kept with it).
    fn plan(name: &str, text: &str) -> (Plan, crate::testing::ScratchDir) {
        let base = crate::testing::ScratchDir::new("emu", name);
        let plan = Plan {
            launch_file: "emu.toml".into(),
            base_dir: base.to_path_buf(),
            prefix: "t".into(),
            launch: LaunchFile::parse(text, "emu.toml").unwrap(),
            params: Params::thesis(),
            effects: Default::default(),
            run_dir: None,
        };
        (plan, base)
    }

    /// The real drivers on the emulated tree: the sensor reads back the state the plant wrote
    /// (to the ADC's step), and the plant reads back the voltage the motor output wrote, with
    /// the wiring's signs and dead band undone.
    #[test]
    fn the_real_drivers_read_what_the_plant_writes_and_write_what_it_reads() {
        let (p, _dir) = plan("loop", WIRING);
        create_tree(&p).unwrap();
        let mut dev = EmulatedDevices::open(&p).unwrap();
        let w = EmulatedWiring::of(&p).unwrap();
        let mut sensor = IioImuCounterEncoders::open(&w.imu, &w.encoders).unwrap();
        let mut motors = HBridgeMotorDriver::open(w.hbridge.clone(), 1e-3).unwrap();

        let truth = PlantState {
            // 0.08 rad of the wheel on the body: 12 counts, 16 from the start's −4: within one
            // period's largest step.
            theta1_rad: 0.13,
            theta2_rad: 0.05,
            theta2_rate_rad_s: -0.2,
            ..Default::default()
        };
        let mut model = SimulatedImuEncoder::from_plan(&p);
        let mut expected = SensorReading::default();
        model.acquire(&truth, &mut expected);
        dev.write_sensors(&truth);
        let mut got = SensorReading::default();
        sensor.read(&mut got).unwrap();
        assert_eq!(got.header.flags, 0);
        let step = adc_scale_mv(&p) * 1e-3;
        for (a, b) in [
            (got.accel_x_v, expected.accel_x_v),
            (got.accel_y_v, expected.accel_y_v),
            (got.gyro_v, expected.gyro_v),
        ] {
            assert!((a - b).abs() <= 0.51 * step, "{a} V read, {b} V written");
        }
        // The encoders count from start, as a robot's do: from the initial state's angle
        // (the launch file's default, 0.02 rad of tilt: −4 counts).
        let x0 = p.launch.plant.initial_state;
        let start = twip_model::sensors::encoder_counts(&p.params.sensors, x0[0] - x0[2]);
        assert_eq!(start, -4);
        assert_eq!(
            got.encoder_counts,
            expected.encoder_counts.map(|c| c - start)
        );
        assert_ne!(got.encoder_counts[0], 0, "the wheel turned");

        // Nothing commanded: disabled, 0 V.
        assert_eq!(dev.motor_voltages(), [0.0, 0.0]);
        motors.apply([3.0, -2.0]).unwrap();
        let v = dev.motor_voltages();
        // The left motor's 0.5 V dead band is added by the driver and swallowed by the motor.
        assert!(
            (v[0] - 3.0).abs() < 1e-3 && (v[1] + 2.0).abs() < 1e-3,
            "{v:?}"
        );
        motors.apply([-1.0, 4.0]).unwrap();
        let v = dev.motor_voltages();
        assert!(
            (v[0] + 1.0).abs() < 1e-3 && (v[1] - 4.0).abs() < 1e-3,
            "{v:?}"
        );
        drop(motors);
        assert_eq!(dev.motor_voltages(), [0.0, 0.0], "the drop guard disables");
        assert_eq!((dev.read_errors, dev.write_errors), (0, 0));
    }

    #[test]
    fn an_input_beyond_the_adc_reads_at_its_rail_and_is_flagged() {
        let (p, _dir) = plan("rail", WIRING);
        create_tree(&p).unwrap();
        let mut dev = EmulatedDevices::open(&p).unwrap();
        let w = EmulatedWiring::of(&p).unwrap();
        let mut sensor = IioImuCounterEncoders::open(&w.imu, &w.encoders).unwrap();
        // A spin far beyond the gyro's range drives its output past the ADC's.
        let truth = PlantState {
            theta2_rate_rad_s: -1e6,
            ..Default::default()
        };
        dev.write_sensors(&truth);
        let mut got = SensorReading::default();
        sensor.read(&mut got).unwrap();
        assert_ne!(got.header.flags & twip_interfaces::FLAG_FAULT, 0);
        assert!(sensor.out_of_range >= 1);
    }

    /// Not named, not through `..`, not through a symlink planted at a scratch path.
    #[test]
    fn a_kernel_tree_is_never_emulated() {
        let (p, _dir) = plan("sys", &WIRING.replace("\"pwm\"", "\"/sys/class/pwm\""));
        let e = create_tree(&p).unwrap_err().to_string();
        assert!(
            e.contains("motor.hbridge.pwm_root = /sys/class/pwm") && e.contains("scratch"),
            "{e}"
        );
        let (p, _dir) = plan(
            "dots",
            &WIRING.replace("\"pwm\"", "\"/tmp/../sys/class/pwm\""),
        );
        let e = create_tree(&p).unwrap_err().to_string();
        assert!(e.contains("kernel device tree (/sys/class/pwm)"), "{e}");
        let (p, _dir) = plan("link", WIRING);
        std::os::unix::fs::symlink("/proc/self", p.base_dir.join("counter")).unwrap();
        let e = create_tree(&p).unwrap_err().to_string();
        assert!(
            e.contains("sensor.encoders.counter_root") && e.contains("(/proc/"),
            "{e}"
        );
        // A `..` past what exists cannot be resolved: refused.
        let (p, _dir) = plan("dotdot", &WIRING.replace("\"pwm\"", "\"new/../../pwm\""));
        let e = create_tree(&p).unwrap_err().to_string();
        assert!(e.contains("does not exist yet"), "{e}");
    }

    #[test]
    fn an_inversed_polarity_gives_the_complement_of_the_duty() {
        let (p, _dir) = plan("pol", WIRING);
        create_tree(&p).unwrap();
        let dev = EmulatedDevices::open(&p).unwrap();
        let w = EmulatedWiring::of(&p).unwrap();
        let ch = w.pwm_dir(1);
        for (f, v) in [
            ("period", "1000"),
            ("duty_cycle", "250"),
            ("enable", "1"),
            ("polarity", "inversed"),
        ] {
            std::fs::write(ch.join(f), v).unwrap();
        }
        std::fs::write(w.direction_file(1).unwrap(), "1").unwrap();
        // 75 % of 12 V forward on the bridge; the motor is mounted the other way round.
        assert!((dev.bridges[1].voltage(12.0).unwrap() + 9.0).abs() < 1e-12);
        std::fs::write(ch.join("duty_cycle"), "2000").unwrap();
        assert!(
            dev.bridges[1].voltage(12.0).is_err(),
            "a duty over the period"
        );
    }
}
