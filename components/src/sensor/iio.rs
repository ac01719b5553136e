//! The real sensor acquisition's device readers: the thesis's analog IMU (accelerometer x/y
//! and gyro as voltages) through an IIO ADC (`/sys/bus/iio/devices/iio:deviceN/
//! in_voltageK_raw`, `_scale`, `_offset`; Documentation/ABI/testing/sysfs-bus-iio: "units
//! after application of scale and offset are millivolts"), and the wheel encoders through the
//! Linux counter subsystem (`/sys/bus/counter/devices/counterN/countM/count`,
//! Documentation/ABI/testing/sysfs-bus-counter).
//!
//! A bad reading is flagged, never passed on as a number: a raw value outside the ADC's range
//! (a disconnected input reads at a rail), an unparsable file, a counter that jumps further in
//! one period than the wheels can turn. The last good value stays in the sample and the
//! sample carries `FLAG_FAULT`: the estimator believes none of its channels, predicts
//! without them, and goes safe if that lasts (`[estimator.faults] go_safe_after`).
//!
//! Every root is configurable, so tests point the readers at a fake tree. The sensor role
//! runs them as a periodic source (`runtime::run_source`): on a robot the sensor starts each
//! cycle.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use twip_interfaces::{FLAG_FAULT, SensorReading};

/// A device attribute kept open and read with one `pread` at offset 0 per sample (sysfs
/// makes a fresh value for every read from the start).
#[derive(Debug)]
pub(crate) struct Attribute {
    file: std::fs::File,
    path: PathBuf,
}

impl Attribute {
    pub(crate) fn open(path: PathBuf, what: &str) -> Result<Self> {
        let file = std::fs::File::open(&path).map_err(|e| Error::Device {
            device: path.display().to_string(),
            message: if e.kind() == std::io::ErrorKind::PermissionDenied {
                format!("permission denied reading the {what}: run as root, or a udev rule giving this user's group read access")
            } else {
                format!("cannot open the {what}: {e}")
            },
        })?;
        Ok(Attribute { file, path })
    }

    /// What the attribute holds, up to `buf`'s length, surrounding whitespace cut.
    pub(crate) fn read_word<'b>(&self, buf: &'b mut [u8]) -> Result<&'b [u8]> {
        use std::os::unix::fs::FileExt;
        let n = self.file.read_at(buf, 0).map_err(|e| Error::Device {
            device: self.path.display().to_string(),
            message: format!("cannot read: {e}"),
        })?;
        Ok(buf[..n].trim_ascii())
    }

    /// The integer the attribute holds (no allocation).
    pub(crate) fn read_i64(&self) -> Result<i64> {
        let mut buf = [0u8; 32];
        let word = self.read_word(&mut buf)?;
        parse_i64(word).ok_or_else(|| Error::Device {
            device: self.path.display().to_string(),
            message: format!("not an integer: {:?}", String::from_utf8_lossy(word)),
        })
    }
}

/// An optionally signed decimal integer, surrounding whitespace allowed.
fn parse_i64(b: &[u8]) -> Option<i64> {
    let s = b.trim_ascii();
    let (neg, digits) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    if digits.is_empty() {
        return None;
    }
    let mut v: i64 = 0;
    for &c in digits {
        if !c.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add((c - b'0') as i64)?;
    }
    Some(if neg { -v } else { v })
}

/// A decimal number (an IIO scale such as `0.0625` or an offset), read once at start.
fn read_f64(path: &Path, what: &str) -> Result<f64> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Device {
        device: path.display().to_string(),
        message: format!("cannot read the {what}: {e}"),
    })?;
    text.trim().parse::<f64>().map_err(|_| Error::Device {
        device: path.display().to_string(),
        message: format!("the {what} is not a number: {:?}", text.trim()),
    })
}

/// The IMU's wiring: which ADC inputs are which (the thesis's AI0/AI1/AI2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IioImuConfig {
    /// Where the IIO devices are (default `/sys/bus/iio/devices`).
    #[serde(default = "default_iio_root")]
    pub iio_root: PathBuf,
    /// The ADC: `iio:device{device}`.
    pub device: u32,
    /// Its input channels (`in_voltage{K}_raw`).
    pub accel_x_channel: u32,
    pub accel_y_channel: u32,
    pub gyro_channel: u32,
    /// The raw values the ADC can give: a value at or beyond either end is a fault (an
    /// input stuck at a rail: a disconnected sensor, a short). Default 0 … 65535 (16 bits,
    /// unipolar), so 1 … 65534 are readings.
    #[serde(default)]
    pub raw_min: i64,
    #[serde(default = "default_raw_max")]
    pub raw_max: i64,
}

pub(crate) fn default_iio_root() -> PathBuf {
    PathBuf::from("/sys/bus/iio/devices")
}
pub(crate) fn default_raw_max() -> i64 {
    65_535
}

/// One ADC input: raw × scale (+ offset), in volts.
#[derive(Debug)]
pub struct AdcInput {
    raw: Attribute,
    scale_mv: f64,
    offset: f64,
    range: (i64, i64),
}

impl AdcInput {
    /// Opens input `channel` of `device_dir`: its raw file, and its scale (the channel's own
    /// `in_voltageK_scale`, else the device's shared `in_voltage_scale`) and offset (0 if the
    /// driver has none).
    pub fn open(device_dir: &Path, channel: u32, range: (i64, i64)) -> Result<Self> {
        let raw = Attribute::open(
            device_dir.join(format!("in_voltage{channel}_raw")),
            &format!("ADC input {channel}"),
        )?;
        let own = device_dir.join(format!("in_voltage{channel}_scale"));
        let shared = device_dir.join("in_voltage_scale");
        let scale_path = if own.exists() {
            own
        } else if shared.exists() {
            shared
        } else {
            return Err(Error::Device {
                device: device_dir.display().to_string(),
                message: format!(
                    "no scale for input {channel} (neither in_voltage{channel}_scale nor in_voltage_scale): without it a raw value has no unit"
                ),
            });
        };
        let scale_mv = read_f64(&scale_path, "scale")?;
        if !(scale_mv.is_finite() && scale_mv != 0.0) {
            return Err(Error::Device {
                device: scale_path.display().to_string(),
                message: format!("a scale of {scale_mv} makes every reading {scale_mv} V"),
            });
        }
        let own = device_dir.join(format!("in_voltage{channel}_offset"));
        let shared = device_dir.join("in_voltage_offset");
        let offset = if own.exists() {
            read_f64(&own, "offset")?
        } else if shared.exists() {
            read_f64(&shared, "offset")?
        } else {
            0.0
        };
        Ok(AdcInput {
            raw,
            scale_mv,
            offset,
            range,
        })
    }

    /// The input's voltage, or `None` for a raw value at a rail (or beyond).
    pub fn read_v(&self) -> Result<Option<f64>> {
        let raw = self.raw.read_i64()?;
        if raw <= self.range.0 || raw >= self.range.1 {
            return Ok(None);
        }
        Ok(Some((raw as f64 + self.offset) * self.scale_mv * 1e-3))
    }
}

/// One wheel encoder's wiring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterEncoderConfig {
    /// `counter{counter}/count{count}`.
    pub counter: u32,
    pub count: u32,
    /// +1, or −1 for an encoder that counts down when the wheel turns forward.
    #[serde(default = "plus_one")]
    pub sign: f64,
}

fn plus_one() -> f64 {
    1.0
}

/// The encoders' wiring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterEncodersConfig {
    /// Where the counters are (default `/sys/bus/counter/devices`).
    #[serde(default = "default_counter_root")]
    pub counter_root: PathBuf,
    /// Left, right.
    pub encoders: [CounterEncoderConfig; 2],
    /// The most counts a wheel can turn in one control period: a larger step is a fault
    /// (electrical noise, a counter reset). At 1000 lines ×4 and 1 kHz, 20 counts a period is
    /// 5 rev/s of the wheel relative to the body.
    pub max_counts_per_period: i64,
}

fn default_counter_root() -> PathBuf {
    PathBuf::from("/sys/bus/counter/devices")
}

/// One encoder count, checked for jumps.
#[derive(Debug)]
pub struct CounterEncoder {
    count: Attribute,
    sign: i64,
    /// The raw count the wheel angle is relative to (the start's, moved by every jump so
    /// the angle goes on from where it was), and the last raw count read.
    zero: i64,
    last: i64,
    /// `counterN/countM`, and whether the count ever changed.
    pub name: String,
    pub counted: bool,
}

impl CounterEncoder {
    pub fn open(root: &Path, c: &CounterEncoderConfig) -> Result<Self> {
        let dir = root.join(format!("counter{}", c.counter));
        if !dir.is_dir() {
            return Err(Error::Device {
                device: dir.display().to_string(),
                message: format!(
                    "no such counter device (is the quadrature decoder's kernel driver loaded? `ls {}` lists the counters)",
                    root.display()
                ),
            });
        }
        if c.sign != 1.0 && c.sign != -1.0 {
            return Err(Error::Config(format!(
                "sensor.encoders: the sign of counter{}/count{} must be 1 or -1, is {}",
                c.counter, c.count, c.sign
            )));
        }
        let count = Attribute::open(
            dir.join(format!("count{}/count", c.count)),
            &format!("count {}", c.count),
        )?;
        // A count whose `enable` reads 0 holds still whatever the wheel does.
        let enable = dir.join(format!("count{}/enable", c.count));
        if enable.exists() && Attribute::open(enable.clone(), "enable")?.read_i64()? == 0 {
            return Err(Error::Device {
                device: enable.display().to_string(),
                message: format!(
                    "the count is disabled, so it would not count: `echo 1 > {}` (as root, or a udev rule)",
                    enable.display()
                ),
            });
        }
        let zero = count.read_i64()?;
        Ok(CounterEncoder {
            count,
            sign: c.sign as i64,
            zero,
            last: zero,
            name: format!("counter{}/count{}", c.counter, c.count),
            counted: false,
        })
    }

    /// Counts since start (signed), or `None` for a step over `max_step` from the last read:
    /// that sample keeps the last good angle, and the jump is taken out of the angle from
    /// then on (a counter reset or wrap, a burst of noise: one faulty sample, not a frozen
    /// wheel for the rest of the run).
    pub fn read(&mut self, max_step: i64) -> Result<Option<i64>> {
        let c = self.count.read_i64()?;
        let step = c - self.last;
        self.last = c;
        self.counted |= step != 0;
        if step.abs() > max_step {
            self.zero += step;
            return Ok(None);
        }
        Ok(Some(self.last()))
    }

    /// The angle in counts since start, jumps taken out.
    pub fn last(&self) -> i64 {
        self.sign * (self.last - self.zero)
    }
}

/// The robot's sensors: the IMU's three ADC inputs and the two wheel encoders.
#[derive(Debug)]
pub struct IioImuCounterEncoders {
    accel_x: AdcInput,
    accel_y: AdcInput,
    gyro: AdcInput,
    encoders: [CounterEncoder; 2],
    max_step: i64,
    /// The last good voltages (kept in a faulty sample).
    last_v: [f64; 3],
    /// Samples flagged faulty, by cause.
    pub out_of_range: u64,
    pub jumps: u64,
    pub read_errors: u64,
}

impl IioImuCounterEncoders {
    /// Opens every input, checking each is there, readable and scaled.
    pub fn open(imu: &IioImuConfig, enc: &CounterEncodersConfig) -> Result<Self> {
        let dir = imu.iio_root.join(format!("iio:device{}", imu.device));
        if !dir.is_dir() {
            return Err(Error::Device {
                device: dir.display().to_string(),
                message: format!(
                    "no such IIO device (is the ADC's kernel driver loaded? `ls {}` lists the devices, `cat …/name` says which is which)",
                    imu.iio_root.display()
                ),
            });
        }
        if enc.max_counts_per_period <= 0 {
            return Err(Error::Config(format!(
                "max_counts_per_period must be positive, is {}",
                enc.max_counts_per_period
            )));
        }
        if imu.raw_min + 1 >= imu.raw_max {
            return Err(Error::Config(format!(
                "sensor.iio: raw_min ({}) must be below raw_max ({}) with readings between them",
                imu.raw_min, imu.raw_max
            )));
        }
        let range = (imu.raw_min, imu.raw_max);
        Ok(IioImuCounterEncoders {
            accel_x: AdcInput::open(&dir, imu.accel_x_channel, range)?,
            accel_y: AdcInput::open(&dir, imu.accel_y_channel, range)?,
            gyro: AdcInput::open(&dir, imu.gyro_channel, range)?,
            encoders: [
                CounterEncoder::open(&enc.counter_root, &enc.encoders[0])?,
                CounterEncoder::open(&enc.counter_root, &enc.encoders[1])?,
            ],
            max_step: enc.max_counts_per_period,
            last_v: [0.0; 3],
            out_of_range: 0,
            jumps: 0,
            read_errors: 0,
        })
    }

    /// Each encoder's counter and whether it ever counted.
    pub fn encoders_counted(&self) -> Vec<(String, bool)> {
        self.encoders
            .iter()
            .map(|e| (e.name.clone(), e.counted))
            .collect()
    }

    /// One sample: every input read; a bad one keeps its last good value and flags the
    /// sample faulty. A device that cannot be read at all is an error (and a faulty sample).
    pub fn read(&mut self, out: &mut SensorReading) -> Result<()> {
        let mut faulty = false;
        let mut first_error = None;
        for (k, input) in [&self.accel_x, &self.accel_y, &self.gyro]
            .into_iter()
            .enumerate()
        {
            match input.read_v() {
                Ok(Some(v)) => self.last_v[k] = v,
                Ok(None) => {
                    self.out_of_range += 1;
                    faulty = true;
                }
                Err(e) => {
                    self.read_errors += 1;
                    faulty = true;
                    first_error.get_or_insert(e);
                }
            }
        }
        for (k, e) in self.encoders.iter_mut().enumerate() {
            match e.read(self.max_step) {
                Ok(Some(c)) => out.encoder_counts[k] = c,
                Ok(None) => {
                    self.jumps += 1;
                    faulty = true;
                    out.encoder_counts[k] = e.last();
                }
                Err(err) => {
                    self.read_errors += 1;
                    faulty = true;
                    out.encoder_counts[k] = e.last();
                    first_error.get_or_insert(err);
                }
            }
        }
        out.accel_x_v = self.last_v[0];
        out.accel_y_v = self.last_v[1];
        out.gyro_v = self.last_v[2];
        if faulty {
            out.header.flags |= FLAG_FAULT;
        }
        first_error.map_or(Ok(()), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fake tree: an ADC with inputs 0–2 (a shared scale, an offset on input 1) and two
    /// counters.
    fn fake_tree(name: &str) -> crate::testing::ScratchDir {
        let root = crate::testing::ScratchDir::new("iio", name);
        let adc = root.join("iio/iio:device0");
        std::fs::create_dir_all(&adc).unwrap();
        for (k, raw) in [(0, "32768"), (1, "40000"), (2, "16384")] {
            std::fs::write(adc.join(format!("in_voltage{k}_raw")), format!("{raw}\n")).unwrap();
        }
        // 5 V over 16 bits, in mV.
        std::fs::write(adc.join("in_voltage_scale"), "0.0762939453125\n").unwrap();
        std::fs::write(adc.join("in_voltage1_offset"), "-100\n").unwrap();
        for c in 0..2 {
            let d = root.join(format!("counter/counter{c}/count0"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("count"), "1000\n").unwrap();
        }
        root
    }

    fn configs(root: &Path) -> (IioImuConfig, CounterEncodersConfig) {
        (
            IioImuConfig {
                iio_root: root.join("iio"),
                device: 0,
                accel_x_channel: 0,
                accel_y_channel: 1,
                gyro_channel: 2,
                raw_min: 0,
                raw_max: 65_535,
            },
            CounterEncodersConfig {
                counter_root: root.join("counter"),
                encoders: [
                    CounterEncoderConfig {
                        counter: 0,
                        count: 0,
                        sign: 1.0,
                    },
                    CounterEncoderConfig {
                        counter: 1,
                        count: 0,
                        sign: -1.0,
                    },
                ],
                max_counts_per_period: 20,
            },
        )
    }

    #[test]
    fn readings_are_scaled_to_volts_and_encoders_count_from_start() {
        let root = fake_tree("scaled");
        let (imu, enc) = configs(&root);
        let mut s = IioImuCounterEncoders::open(&imu, &enc).unwrap();
        std::fs::write(root.join("counter/counter0/count0/count"), "1012").unwrap();
        std::fs::write(root.join("counter/counter1/count0/count"), "1012").unwrap();
        let mut out = SensorReading::default();
        s.read(&mut out).unwrap();
        assert_eq!(out.header.flags & FLAG_FAULT, 0);
        assert!((out.accel_x_v - 2.5).abs() < 1e-12, "{}", out.accel_x_v);
        assert!((out.accel_y_v - (40000.0 - 100.0) * 0.0762939453125e-3).abs() < 1e-12);
        assert!((out.gyro_v - 1.25).abs() < 1e-12);
        // The right encoder counts the other way.
        assert_eq!(out.encoder_counts, [12, -12]);
    }

    #[test]
    fn a_rail_or_a_jump_is_flagged_and_the_last_good_value_kept() {
        let root = fake_tree("faults");
        let (imu, enc) = configs(&root);
        let mut s = IioImuCounterEncoders::open(&imu, &enc).unwrap();
        let mut out = SensorReading::default();
        s.read(&mut out).unwrap();
        // A disconnected input stuck at the 16-bit rail; a counter jumps by 500 in one period.
        std::fs::write(root.join("iio/iio:device0/in_voltage2_raw"), "65535").unwrap();
        std::fs::write(root.join("counter/counter0/count0/count"), "1500").unwrap();
        let mut bad = SensorReading::default();
        s.read(&mut bad).unwrap();
        assert_ne!(bad.header.flags & FLAG_FAULT, 0);
        assert!((bad.gyro_v - 1.25).abs() < 1e-12, "the last good value");
        assert_eq!(bad.encoder_counts[0], 0);
        assert!(bad.gyro_v.is_finite() && bad.accel_x_v.is_finite());
        assert_eq!((s.out_of_range, s.jumps), (1, 1));
        // After the jump the wheel counts on from where it was, and good samples are good.
        std::fs::write(root.join("iio/iio:device0/in_voltage2_raw"), "16384").unwrap();
        std::fs::write(root.join("counter/counter0/count0/count"), "1503").unwrap();
        let mut next = SensorReading::default();
        s.read(&mut next).unwrap();
        assert_eq!(next.header.flags & FLAG_FAULT, 0);
        assert_eq!(next.encoder_counts[0], 3);
        // Garbage in a file: an error naming it, and a faulty (finite) sample.
        std::fs::write(root.join("iio/iio:device0/in_voltage0_raw"), "x").unwrap();
        let mut out = SensorReading::default();
        let e = s.read(&mut out).unwrap_err().to_string();
        assert!(
            e.contains("in_voltage0_raw") && e.contains("not an integer"),
            "{e}"
        );
        assert_ne!(out.header.flags & FLAG_FAULT, 0);
        assert!(out.accel_x_v.is_finite());
    }

    #[test]
    fn missing_devices_and_scales_are_named_with_what_to_check() {
        let root = fake_tree("missing");
        let (mut imu, enc) = configs(&root);
        imu.device = 3;
        let e = IioImuCounterEncoders::open(&imu, &enc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("iio:device3") && e.contains("kernel driver"),
            "{e}"
        );
        let (imu, mut enc) = configs(&root);
        enc.encoders[1].counter = 7;
        let e = IioImuCounterEncoders::open(&imu, &enc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("counter7"), "{e}");
        std::fs::remove_file(root.join("iio/iio:device0/in_voltage_scale")).unwrap();
        let (imu, enc) = configs(&root);
        let e = IioImuCounterEncoders::open(&imu, &enc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no scale for input 0"), "{e}");
        std::fs::write(root.join("iio/iio:device0/in_voltage0_scale"), "0").unwrap();
        let e = IioImuCounterEncoders::open(&imu, &enc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("in_voltage0_scale") && e.contains("scale of 0"),
            "{e}"
        );
    }

    #[test]
    fn a_disabled_count_is_refused_with_how_to_enable_it() {
        let root = fake_tree("disabled");
        let (imu, enc) = configs(&root);
        let enable = root.join("counter/counter1/count0/enable");
        std::fs::write(&enable, "0\n").unwrap();
        let e = IioImuCounterEncoders::open(&imu, &enc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("disabled") && e.contains("echo 1 >"), "{e}");
        std::fs::write(&enable, "1\n").unwrap();
        let mut d = IioImuCounterEncoders::open(&imu, &enc).unwrap();
        let mut r = SensorReading::default();
        d.read(&mut r).unwrap();
        assert!(d.encoders_counted().iter().all(|(_, c)| !c));
        std::fs::write(root.join("counter/counter1/count0/count"), "1003\n").unwrap();
        d.read(&mut r).unwrap();
        assert_eq!(
            d.encoders_counted(),
            vec![
                ("counter0/count0".to_string(), false),
                ("counter1/count0".to_string(), true)
            ]
        );
    }

    #[test]
    fn integers_parse_without_allocation_and_reject_garbage() {
        assert_eq!(parse_i64(b"  -42\n"), Some(-42));
        assert_eq!(parse_i64(b"+7"), Some(7));
        assert_eq!(parse_i64(b""), None);
        assert_eq!(parse_i64(b"-"), None);
        assert_eq!(parse_i64(b"12a"), None);
        assert_eq!(parse_i64(b"99999999999999999999"), None);
    }
}
