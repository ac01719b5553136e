//! The real motor output: per motor an H-bridge, its speed from a PWM channel through the
//! kernel's sysfs PWM interface (`/sys/class/pwm/pwmchipN/pwmM/{period,duty_cycle,enable,
//! polarity}`, Documentation/ABI/testing/sysfs-class-pwm) and its direction from a GPIO line
//! through the GPIO character device (`/dev/gpiochipN`, with `gpiocdev`; Linux only), or the
//! legacy sysfs GPIO value file (`/sys/class/gpio/gpioN/value`) where a board still uses it.
//!
//! Safety is the driver's own, whatever the stage above it does:
//! - the PWM outputs start disabled at 0 duty and are enabled only by the first valid
//!   (finite, non-zero-length) command;
//! - every voltage is limited (`voltage_limit_v`) and slew-limited (`slew_v_per_s`), so a
//!   wild command reaches the bridge as a ramp;
//! - a non-finite voltage is never written: 0 duty, outputs disabled, an error;
//! - dropping the driver (a normal stop, an error return, a panic unwinding through it)
//!   writes 0 duty and disables the outputs;
//! - dry run computes and records every duty and direction without writing any file.
//!
//! Every device path is configurable (`pwm_root`), so tests point the driver at a fake tree.

use super::MotorDriver;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One motor's wiring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HBridgeMotor {
    /// The PWM chip (`pwmchipN`) and channel (`pwmM`) of its speed input.
    pub pwm_chip: u32,
    pub pwm_channel: u32,
    /// Its direction input: a GPIO chip's character device and line offset, or a legacy sysfs
    /// GPIO value file (one of the two).
    #[serde(default)]
    pub direction_chip: Option<PathBuf>,
    #[serde(default)]
    pub direction_line: Option<u32>,
    #[serde(default)]
    pub direction_value_file: Option<PathBuf>,
    /// +1, or −1 for a motor mounted the other way round (positive voltage turns it back).
    #[serde(default = "plus_one")]
    pub sign: f64,
    /// Volts the bridge and the motor swallow before the wheel turns: added to every
    /// non-zero command (dead-band compensation), V.
    #[serde(default)]
    pub deadband_v: f64,
}

fn plus_one() -> f64 {
    1.0
}

/// The H-bridge output's settings (a launch file's `[motor.hbridge]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HBridgeConfig {
    /// Where the PWM chips are (default `/sys/class/pwm`).
    #[serde(default = "default_pwm_root")]
    pub pwm_root: PathBuf,
    /// PWM period, ns (default 50 000: 20 kHz, above hearing).
    #[serde(default = "default_period_ns")]
    pub period_ns: u64,
    /// The bridge's supply, V: a voltage is this × the duty.
    pub supply_v: f64,
    /// The largest |voltage| written, V (at most the supply).
    pub voltage_limit_v: f64,
    /// The fastest change of the voltage, V/s (per control period: this × the period).
    pub slew_v_per_s: f64,
    /// Compute and record duties, write nothing.
    #[serde(default)]
    pub dry_run: bool,
    /// The supply read from an ADC channel instead of taken as `supply_v` (a battery sags
    /// as it empties and under load); `supply_v` stays the nominal value and the bounds.
    #[serde(default)]
    pub supply_adc: Option<SupplyAdcConfig>,
    /// Left, right.
    pub motors: [HBridgeMotor; 2],
}

/// The bridge's supply measured through an IIO ADC input behind a divider.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyAdcConfig {
    /// Where the IIO devices are (default `/sys/bus/iio/devices`).
    #[serde(default = "crate::sensor::iio::default_iio_root")]
    pub iio_root: PathBuf,
    /// `iio:device{device}`, input `in_voltage{channel}_raw`.
    pub device: u32,
    pub channel: u32,
    /// Supply volts per volt at the ADC input (a 10 kΩ / 1 kΩ divider: 11).
    pub divider: f64,
    /// Read every this many commands (default 100: every 0.1 s at 1 kHz).
    #[serde(default = "default_every")]
    pub every_commands: u32,
    /// The ADC's raw range: a value at either end is a rail, not a reading.
    #[serde(default)]
    pub raw_min: i64,
    #[serde(default = "crate::sensor::iio::default_raw_max")]
    pub raw_max: i64,
}

fn default_every() -> u32 {
    100
}

/// A measured supply is believed within this factor of the nominal `supply_v`: a reading of a
/// fifth of it is far likelier a loose divider than a battery that low, and would turn every
/// command into full duty.
pub const SUPPLY_TRUST: (f64, f64) = (0.5, 1.5);

/// The supply, read every few commands.
#[derive(Debug)]
struct SupplyMonitor {
    input: crate::sensor::iio::AdcInput,
    divider: f64,
    every: u32,
    countdown: u32,
    nominal_v: f64,
    /// The supply the duties are computed with, V.
    now_v: f64,
    /// The lowest and highest trusted reading, V (none yet: `None`).
    range_v: Option<(f64, f64)>,
    faults: u64,
}

impl SupplyMonitor {
    fn open(c: &SupplyAdcConfig, nominal_v: f64) -> Result<Self> {
        let dir = c.iio_root.join(format!("iio:device{}", c.device));
        if c.raw_min + 1 >= c.raw_max {
            return Err(Error::Config(format!(
                "motor.hbridge.supply_adc: raw_min ({}) must be below raw_max ({}) with readings between them",
                c.raw_min, c.raw_max
            )));
        }
        let input = crate::sensor::iio::AdcInput::open(&dir, c.channel, (c.raw_min, c.raw_max))
            .map_err(|e| Error::Config(format!("motor.hbridge.supply_adc: {e}")))?;
        let mut m = SupplyMonitor {
            input,
            divider: c.divider,
            every: c.every_commands.max(1),
            countdown: 0,
            nominal_v,
            now_v: nominal_v,
            range_v: None,
            faults: 0,
        };
        m.read();
        Ok(m)
    }

    /// Reads the supply: a rail, an unreadable input or a value outside [`SUPPLY_TRUST`] of
    /// the nominal keeps the last trusted value and counts a fault.
    fn read(&mut self) {
        match self.input.read_v() {
            Ok(Some(v))
                if (SUPPLY_TRUST.0 * self.nominal_v..=SUPPLY_TRUST.1 * self.nominal_v)
                    .contains(&(v * self.divider)) =>
            {
                let now = v * self.divider;
                self.now_v = now;
                self.range_v = Some(match self.range_v {
                    Some((lo, hi)) => (lo.min(now), hi.max(now)),
                    None => (now, now),
                });
            }
            _ => self.faults += 1,
        }
    }

    /// Once per command: reads the supply every `every` commands.
    fn tick(&mut self) -> f64 {
        if self.countdown == 0 {
            self.read();
            self.countdown = self.every;
        }
        self.countdown -= 1;
        self.now_v
    }
}

fn default_pwm_root() -> PathBuf {
    PathBuf::from("/sys/class/pwm")
}
fn default_period_ns() -> u64 {
    50_000
}

impl HBridgeConfig {
    /// Checks the values (not the devices: [`HBridgeMotorDriver::open`] does).
    pub fn validate(&self) -> Result<()> {
        self.problem().map_or(Ok(()), |(field, why)| {
            Err(Error::Config(format!("motor.hbridge.{field}: {why}")))
        })
    }

    /// Its device paths resolved by `resolve` (a launch file's relative paths are relative
    /// to the file).
    pub fn resolve_paths(&mut self, resolve: impl Fn(&Path) -> PathBuf) {
        self.pwm_root = resolve(&self.pwm_root);
        if let Some(a) = self.supply_adc.as_mut() {
            a.iio_root = resolve(&a.iio_root);
        }
        for m in &mut self.motors {
            if let Some(c) = m.direction_chip.as_mut() {
                *c = resolve(c);
            }
            if let Some(f) = m.direction_value_file.as_mut() {
                *f = resolve(f);
            }
        }
    }

    /// The first bad value: (its field under `[motor.hbridge]`, why).
    pub fn problem(&self) -> Option<(String, String)> {
        let bad = |field: &str, why: String| Some((field.to_string(), why));
        if !(self.supply_v.is_finite() && self.supply_v > 0.0) {
            return bad(
                "supply_v",
                format!("must be positive, is {}", self.supply_v),
            );
        }
        if !(self.voltage_limit_v > 0.0 && self.voltage_limit_v <= self.supply_v) {
            return bad(
                "voltage_limit_v",
                format!(
                    "must be within (0, supply_v = {}], is {}",
                    self.supply_v, self.voltage_limit_v
                ),
            );
        }
        if !(self.slew_v_per_s.is_finite() && self.slew_v_per_s > 0.0) {
            return bad(
                "slew_v_per_s",
                format!("must be positive, is {}", self.slew_v_per_s),
            );
        }
        if let Some(a) = &self.supply_adc
            && !(a.divider.is_finite() && a.divider > 0.0)
        {
            return bad(
                "supply_adc.divider",
                format!("must be positive (supply V per ADC V), is {}", a.divider),
            );
        }
        if self.period_ns < 1_000 {
            return bad(
                "period_ns",
                format!(
                    "{} ns is above 1 MHz; H-bridges switch at 1–50 kHz",
                    self.period_ns
                ),
            );
        }
        for (k, m) in self.motors.iter().enumerate() {
            let cdev = m.direction_chip.is_some() || m.direction_line.is_some();
            if cdev == m.direction_value_file.is_some()
                || m.direction_chip.is_some() != m.direction_line.is_some()
            {
                return bad(
                    &format!("motors[{k}]"),
                    "its direction input is either `direction_chip` and `direction_line` (the GPIO character device) or `direction_value_file` (legacy sysfs GPIO), one of the two".into(),
                );
            }
            if m.sign != 1.0 && m.sign != -1.0 {
                return bad(
                    &format!("motors[{k}].sign"),
                    format!("must be 1 or -1, is {}", m.sign),
                );
            }
            if !(m.deadband_v >= 0.0 && m.deadband_v < self.voltage_limit_v) {
                return bad(
                    &format!("motors[{k}].deadband_v"),
                    format!("must be within [0, voltage_limit_v), is {}", m.deadband_v),
                );
            }
        }
        None
    }
}

/// Writes 0 duty and disabled to every PWM channel of `cfg` (its paths resolved), from
/// outside the motor process: what the launcher does once that process is gone, however it
/// went (a SIGKILL or the OOM killer runs no drop guard). Returns what could not be written.
pub fn force_off(cfg: &HBridgeConfig) -> Vec<String> {
    let mut failed = vec![];
    if cfg.dry_run {
        return failed;
    }
    for m in &cfg.motors {
        let dir = cfg
            .pwm_root
            .join(format!("pwmchip{}/pwm{}", m.pwm_chip, m.pwm_channel));
        if !dir.is_dir() {
            continue;
        }
        for (file, value) in [("duty_cycle", "0"), ("enable", "0")] {
            let path = dir.join(file);
            if let Err(e) = std::fs::write(&path, value) {
                failed.push(format!("{}: {e}", path.display()));
            }
        }
    }
    failed
}

/// A direction input: high for forward.
pub trait DirectionLine {
    fn set_forward(&mut self, forward: bool) -> Result<()>;
}

/// A direction line of the GPIO character device.
#[cfg(target_os = "linux")]
pub struct CdevDirectionLine {
    request: gpiocdev::Request,
    offset: u32,
    device: String,
}

#[cfg(target_os = "linux")]
impl CdevDirectionLine {
    /// Requests line `offset` of `chip` as an output, low (reverse) at first.
    pub fn open(chip: &Path, offset: u32) -> Result<Self> {
        let device = format!("{} line {offset}", chip.display());
        let request = gpiocdev::Request::builder()
            .on_chip(chip)
            .with_consumer("twip motor direction")
            .with_line(offset)
            .as_output(gpiocdev::line::Value::Inactive)
            .request()
            .map_err(|e| Error::Device {
                device: device.clone(),
                message: format!(
                    "cannot request it as an output: {e} (does the chip exist, is the line used by another program (gpioinfo), may this user open {} (a udev rule for the gpio group)?)",
                    chip.display()
                ),
            })?;
        Ok(CdevDirectionLine {
            request,
            offset,
            device,
        })
    }
}

#[cfg(target_os = "linux")]
impl DirectionLine for CdevDirectionLine {
    fn set_forward(&mut self, forward: bool) -> Result<()> {
        let v = if forward {
            gpiocdev::line::Value::Active
        } else {
            gpiocdev::line::Value::Inactive
        };
        self.request
            .set_value(self.offset, v)
            .map_err(|e| Error::Device {
                device: self.device.clone(),
                message: format!("cannot set it: {e}"),
            })
    }
}

/// A legacy sysfs GPIO value file (`/sys/class/gpio/gpioN/value`, the line exported and set
/// as an output beforehand): "1" forward, "0" reverse.
pub struct SysfsValueLine {
    value: AttributeFile,
}

impl SysfsValueLine {
    /// Checks the file is there and writes "0" (reverse) to it.
    pub fn open(path: &Path) -> Result<Self> {
        if !path.exists() {
            return Err(Error::Device {
                device: path.display().to_string(),
                message: "no such GPIO value file (export the line: `echo N > /sys/class/gpio/export`, then `echo out > /sys/class/gpio/gpioN/direction`)".into(),
            });
        }
        let mut l = SysfsValueLine {
            value: AttributeFile::open(path.to_path_buf())?,
        };
        l.set_forward(false)?;
        Ok(l)
    }
}

impl DirectionLine for SysfsValueLine {
    fn set_forward(&mut self, forward: bool) -> Result<()> {
        self.value.store(if forward { b"1" } else { b"0" })
    }
}

/// The direction line a wiring names.
pub enum AnyDirectionLine {
    #[cfg(target_os = "linux")]
    Cdev(CdevDirectionLine),
    Sysfs(SysfsValueLine),
}

impl AnyDirectionLine {
    /// Opens what `m` names (its chip and line, or its value file).
    pub fn open(m: &HBridgeMotor) -> Result<Self> {
        if let Some(file) = &m.direction_value_file {
            return Ok(AnyDirectionLine::Sysfs(SysfsValueLine::open(file)?));
        }
        match (&m.direction_chip, m.direction_line) {
            #[cfg(target_os = "linux")]
            (Some(chip), Some(line)) => Ok(AnyDirectionLine::Cdev(CdevDirectionLine::open(
                chip, line,
            )?)),
            (Some(chip), _) => Err(Error::Device {
                device: chip.display().to_string(),
                message: "the GPIO character device needs Linux (and a direction_line)".into(),
            }),
            _ => Err(Error::Config(
                "an H-bridge motor needs its direction input (direction_chip and direction_line, or direction_value_file)".into(),
            )),
        }
    }
}

impl DirectionLine for AnyDirectionLine {
    fn set_forward(&mut self, forward: bool) -> Result<()> {
        match self {
            #[cfg(target_os = "linux")]
            AnyDirectionLine::Cdev(l) => l.set_forward(forward),
            AnyDirectionLine::Sysfs(l) => l.set_forward(forward),
        }
    }
}

/// A device attribute file kept open: each store is one `pwrite` at offset 0 (sysfs takes
/// every write as a whole new value), where `std::fs::write` was an open, a write and a
/// close per store (measured: the motor stage's p50 since the reading went from 70–80 µs
/// with the mock driver to 260–280 µs with two PWM channels written that way, on tmpfs).
///
/// Outside sysfs (the plant's emulated devices, a test's fake tree of ordinary files) a store
/// writes the value padded with spaces to a fixed [`PADDED_LEN`] bytes and a newline, in one
/// `pwrite` and without truncating: the file's length never changes, so a reader that keeps
/// it open (a driver, `twip calibrate`) never sees it empty or cut short between a
/// truncation and a write (`not an integer: ""`), and every reader trims the padding as it
/// trims sysfs's newline.
#[derive(Debug)]
pub(crate) struct AttributeFile {
    file: std::fs::File,
    path: PathBuf,
    sysfs: bool,
    /// Outside sysfs: the file has been cut to its padded length once.
    sized: std::cell::Cell<bool>,
}

/// The fixed length of a value stored outside sysfs, the newline included.
pub(crate) const PADDED_LEN: usize = 24;

/// `statfs` magic of sysfs.
const SYSFS_MAGIC: i64 = 0x6265_6572;

fn device_error(path: &Path, what: &str, e: &std::io::Error) -> Error {
    Error::Device {
        device: path.display().to_string(),
        message: if e.kind() == std::io::ErrorKind::PermissionDenied {
            format!(
                "permission denied {what}: run as root, or give this user's group write access (a udev rule on the pwm or gpio subsystem)"
            )
        } else {
            format!("cannot {what}: {e}")
        },
    }
}

impl AttributeFile {
    pub(crate) fn open(path: PathBuf) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|e| device_error(&path, "open it for writing", &e))?;
        Ok(AttributeFile {
            sysfs: is_sysfs(&file),
            file,
            path,
            sized: std::cell::Cell::new(false),
        })
    }

    pub(crate) fn store(&self, value: &[u8]) -> Result<()> {
        use std::os::unix::fs::FileExt;
        if self.sysfs {
            return self
                .file
                .write_all_at(value, 0)
                .map_err(|e| device_error(&self.path, "write it", &e));
        }
        let mut padded = [b' '; PADDED_LEN];
        let n = value.len().min(PADDED_LEN - 1);
        padded[..n].copy_from_slice(&value[..n]);
        padded[PADDED_LEN - 1] = b'\n';
        self.file
            .write_all_at(&padded, 0)
            .map_err(|e| device_error(&self.path, "write it", &e))?;
        if !self.sized.get() {
            // What a longer first content left beyond the padded value goes, once: the
            // first bytes already hold the whole new value.
            self.file
                .set_len(PADDED_LEN as u64)
                .map_err(|e| device_error(&self.path, "truncate it", &e))?;
            self.sized.set(true);
        }
        Ok(())
    }

    /// Stores a number, formatted on the stack (no allocation in the control cycle).
    fn store_u64(&self, v: u64) -> Result<()> {
        self.store_i64(v as i64)
    }

    /// Stores a signed number, formatted on the stack.
    pub(crate) fn store_i64(&self, v: i64) -> Result<()> {
        let mut buf = [0u8; 21];
        let mut at = buf.len();
        let mut m = v.unsigned_abs();
        loop {
            at -= 1;
            buf[at] = b'0' + (m % 10) as u8;
            m /= 10;
            if m == 0 {
                break;
            }
        }
        if v < 0 {
            at -= 1;
            buf[at] = b'-';
        }
        self.store(&buf[at..])
    }
}

/// Is `file` on sysfs? (Only Linux has it.)
#[cfg(not(target_os = "linux"))]
fn is_sysfs(_file: &std::fs::File) -> bool {
    false
}

/// Is `file` on sysfs?
#[cfg(target_os = "linux")]
fn is_sysfs(file: &std::fs::File) -> bool {
    use std::os::fd::AsRawFd;
    // SAFETY: `statfs` is plain data; all-zero is a valid value for it.
    let mut st: libc::statfs = unsafe { std::mem::zeroed() };
    // SAFETY: fstatfs on a descriptor this `File` keeps open, into a struct it fills.
    let ok = unsafe { libc::fstatfs(file.as_raw_fd(), &mut st) } == 0;
    ok && st.f_type as i64 == SYSFS_MAGIC
}

/// One PWM channel of the sysfs interface. Writes an attribute only when its value changes.
#[derive(Debug)]
pub struct PwmChannel {
    duty: AttributeFile,
    enable: AttributeFile,
    duty_ns: Option<u64>,
    enabled: Option<bool>,
}

impl PwmChannel {
    /// Opens channel `channel` of `root/pwmchip{chip}`: checks the chip and the exported
    /// channel, then writes 0 duty, disabled, normal polarity and the period.
    pub fn open(root: &Path, chip: u32, channel: u32, period_ns: u64) -> Result<Self> {
        let chip_dir = root.join(format!("pwmchip{chip}"));
        if !chip_dir.is_dir() {
            return Err(Error::Device {
                device: chip_dir.display().to_string(),
                message: format!(
                    "no such PWM chip (is the PWM controller's kernel driver loaded, or its device-tree overlay applied? `ls {}` lists the chips)",
                    root.display()
                ),
            });
        }
        let dir = chip_dir.join(format!("pwm{channel}"));
        if !dir.is_dir() {
            let npwm = std::fs::read_to_string(chip_dir.join("npwm"))
                .ok()
                .and_then(|s| s.trim().parse::<u32>().ok());
            let message = match npwm {
                Some(n) if channel >= n => {
                    format!(
                        "pwmchip{chip} has {n} channels (0 … {})",
                        n.saturating_sub(1)
                    )
                }
                _ => format!(
                    "channel {channel} is not exported: `echo {channel} > {}` (as root, or a udev rule that exports it and gives the group write access)",
                    chip_dir.join("export").display()
                ),
            };
            return Err(Error::Device {
                device: dir.display().to_string(),
                message,
            });
        }
        let mut c = PwmChannel {
            duty: AttributeFile::open(dir.join("duty_cycle"))?,
            enable: AttributeFile::open(dir.join("enable"))?,
            duty_ns: None,
            enabled: None,
        };
        // The kernel refuses any state with a period of 0 (a freshly exported channel's):
        // then the period first. Otherwise off first, duty 0 (within any period), the
        // polarity (only while disabled), the period.
        let period = AttributeFile::open(dir.join("period"))?;
        let current = std::fs::read_to_string(dir.join("period"))
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok())
            .unwrap_or(0);
        if current == 0 {
            period.store_u64(period_ns)?;
        }
        c.set_enabled(false)?;
        c.set_duty_ns(0)?;
        AttributeFile::open(dir.join("polarity"))?.store(b"normal")?;
        if current != 0 {
            period.store_u64(period_ns)?;
        }
        Ok(c)
    }

    pub fn set_duty_ns(&mut self, duty_ns: u64) -> Result<()> {
        if self.duty_ns != Some(duty_ns) {
            self.duty.store_u64(duty_ns)?;
            self.duty_ns = Some(duty_ns);
        }
        Ok(())
    }

    pub fn set_enabled(&mut self, on: bool) -> Result<()> {
        if self.enabled != Some(on) {
            self.enable.store(if on { b"1" } else { b"0" })?;
            self.enabled = Some(on);
        }
        Ok(())
    }
}

/// What one motor's bridge was last told (dry run or not): duty in ns, direction, enabled.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BridgeOutput {
    pub duty_ns: u64,
    pub forward: bool,
    pub enabled: bool,
    /// The voltage after the limits and the slew, before dead-band compensation and sign.
    pub voltage_v: f64,
}

struct Bridge<L: DirectionLine> {
    pwm: Option<PwmChannel>,
    direction: Option<L>,
    wiring: HBridgeMotor,
    out: BridgeOutput,
}

/// Two H-bridges, each a PWM channel and a direction line `L`.
pub struct HBridgeMotorDriver<L: DirectionLine = AnyDirectionLine> {
    cfg: HBridgeConfig,
    bridges: [Bridge<L>; 2],
    /// Largest voltage change per control period, V.
    max_step_v: f64,
    period_s: f64,
    last_apply: Option<std::time::Instant>,
    /// The measured supply, when `supply_adc` names one.
    supply: Option<SupplyMonitor>,
    /// Lockstep: time is the loop's, one period per command, whatever the wall clock did
    /// (the slew must not depend on how loaded the machine is, or no run repeats).
    per_command_slew: bool,
    /// Duty values written (or computed, in a dry run), and the largest, ns.
    pub duty_writes: u64,
    pub max_duty_ns: u64,
}

impl HBridgeMotorDriver<AnyDirectionLine> {
    /// Opens both bridges' PWM channels and direction lines (none in a dry run), outputs
    /// disabled at 0 duty. `period_s` is the control period (for the slew limit).
    pub fn open(cfg: HBridgeConfig, period_s: f64) -> Result<Self> {
        Self::build(cfg, period_s, |cfg| {
            if cfg.dry_run {
                return Ok([None, None]);
            }
            Ok([
                Some(AnyDirectionLine::open(&cfg.motors[0])?),
                Some(AnyDirectionLine::open(&cfg.motors[1])?),
            ])
        })
    }
}

impl<L: DirectionLine> HBridgeMotorDriver<L> {
    /// The same with direction lines of the caller's (tests: a fake).
    pub fn with_lines(cfg: HBridgeConfig, period_s: f64, lines: [Option<L>; 2]) -> Result<Self> {
        Self::build(cfg, period_s, |_| Ok(lines))
    }

    /// Opens the PWM channels first (the chip and channel are what a wiring most often gets
    /// wrong), then the direction lines `lines` opens.
    fn build(
        cfg: HBridgeConfig,
        period_s: f64,
        lines: impl FnOnce(&HBridgeConfig) -> Result<[Option<L>; 2]>,
    ) -> Result<Self> {
        cfg.validate()?;
        let pwm = |m: &HBridgeMotor| -> Result<Option<PwmChannel>> {
            if cfg.dry_run {
                return Ok(None);
            }
            Ok(Some(PwmChannel::open(
                &cfg.pwm_root,
                m.pwm_chip,
                m.pwm_channel,
                cfg.period_ns,
            )?))
        };
        let pwms = [pwm(&cfg.motors[0])?, pwm(&cfg.motors[1])?];
        let lines = lines(&cfg)?;
        let [p0, p1] = pwms;
        let [l0, l1] = lines;
        let bridge = |k: usize, pwm: Option<PwmChannel>, line: Option<L>| Bridge {
            pwm,
            direction: line,
            wiring: cfg.motors[k].clone(),
            out: BridgeOutput::default(),
        };
        let bridges = [bridge(0, p0, l0), bridge(1, p1, l1)];
        Ok(HBridgeMotorDriver {
            max_step_v: cfg.slew_v_per_s * period_s,
            period_s,
            last_apply: None,
            supply: match &cfg.supply_adc {
                Some(a) => Some(SupplyMonitor::open(a, cfg.supply_v)?),
                None => None,
            },
            per_command_slew: false,
            cfg,
            bridges,
            duty_writes: 0,
            max_duty_ns: 0,
        })
    }

    /// Slews one period's step per command (the lockstep clock's time), not per wall-clock
    /// time elapsed.
    pub fn with_per_command_slew(mut self) -> Self {
        self.per_command_slew = true;
        self
    }

    /// Computing only, writing nothing?
    pub fn dry_run(&self) -> bool {
        self.cfg.dry_run
    }

    /// The measured supply over the run (lowest, highest trusted reading, V; none if no
    /// reading was trusted) and the readings not trusted; `None` without `supply_adc`.
    pub fn supply_figures(&self) -> Option<(Option<(f64, f64)>, u64)> {
        self.supply.as_ref().map(|m| (m.range_v, m.faults))
    }

    /// What each bridge was last told.
    pub fn outputs(&self) -> [BridgeOutput; 2] {
        [self.bridges[0].out, self.bridges[1].out]
    }

    /// Voltage → (duty ns, forward) for motor `k`: limited, slewed from the last, dead-band
    /// compensated, signed.
    fn duty(&self, k: usize, v: f64, max_step_v: f64, supply_v: f64) -> (f64, u64, bool) {
        let limit = self.cfg.voltage_limit_v;
        let last = self.bridges[k].out.voltage_v;
        let v = v
            .clamp(-limit, limit)
            .clamp(last - max_step_v, last + max_step_v);
        let w = &self.bridges[k].wiring;
        let driven = if v == 0.0 {
            0.0
        } else {
            (v.abs() + w.deadband_v).min(limit) * v.signum()
        } * w.sign;
        let duty = (driven.abs() / supply_v * self.cfg.period_ns as f64).round() as u64;
        (v, duty.min(self.cfg.period_ns), driven >= 0.0)
    }

    fn write(&mut self, k: usize, duty_ns: u64, forward: bool, enable: bool) -> Result<()> {
        let b = &mut self.bridges[k];
        // A reversal: duty 0 first, then the direction, then the new duty, so the old duty
        // never drives the wrong way round, not even for the write between them.
        if b.out.forward != forward {
            if let Some(p) = b.pwm.as_mut() {
                p.set_duty_ns(0)?;
            }
            if let Some(d) = b.direction.as_mut() {
                d.set_forward(forward)?;
            }
        }
        b.out.forward = forward;
        if let Some(p) = b.pwm.as_mut() {
            p.set_duty_ns(duty_ns)?;
            p.set_enabled(enable)?;
        }
        b.out.duty_ns = duty_ns;
        b.out.enabled = enable;
        Ok(())
    }
}

impl<L: DirectionLine> MotorDriver for HBridgeMotorDriver<L> {
    fn apply(&mut self, voltage_v: [f64; 2]) -> Result<()> {
        self.apply_at(voltage_v, std::time::Instant::now())
    }

    fn disable(&mut self) -> Result<()> {
        self.disable_all()
    }
}

impl<L: DirectionLine> HBridgeMotorDriver<L> {
    /// [`MotorDriver::apply`] at the time `now` (tests give their own).
    pub fn apply_at(&mut self, voltage_v: [f64; 2], now: std::time::Instant) -> Result<()> {
        if voltage_v.iter().any(|v| !v.is_finite()) {
            if let Err(e) = self.disable_all() {
                tracing::error!("H-bridge output: disabling after a non-finite voltage: {e}");
            }
            return Err(Error::Device {
                device: "H-bridge output".into(),
                message: format!("refused a non-finite voltage {voltage_v:?}: outputs disabled"),
            });
        }
        // The slew over the time since the last command, at most a period's worth: commands
        // queued behind a stall and applied back to back move the voltage by one step, not
        // by one step each.
        let max_step_v = match self.last_apply {
            Some(_) if self.per_command_slew => self.max_step_v,
            Some(t) => {
                self.max_step_v * (now.duration_since(t).as_secs_f64() / self.period_s).min(1.0)
            }
            None => self.max_step_v,
        };
        self.last_apply = Some(now);
        let supply_v = match self.supply.as_mut() {
            Some(m) => m.tick(),
            None => self.cfg.supply_v,
        };
        for (k, &v) in voltage_v.iter().enumerate() {
            let (limited, duty, forward) = self.duty(k, v, max_step_v, supply_v);
            self.write(k, duty, forward, true)?;
            self.duty_writes += 1;
            self.max_duty_ns = self.max_duty_ns.max(duty);
            self.bridges[k].out.voltage_v = limited;
        }
        Ok(())
    }

    fn disable_all(&mut self) -> Result<()> {
        let mut first = None;
        for k in 0..2 {
            let forward = self.bridges[k].out.forward;
            if let Err(e) = self.write(k, 0, forward, false) {
                first.get_or_insert(e);
            }
            self.bridges[k].out.voltage_v = 0.0;
        }
        first.map_or(Ok(()), Err)
    }
}

impl<L: DirectionLine> Drop for HBridgeMotorDriver<L> {
    /// 0 duty and disabled however the driver goes away (a stop, an error, a panic).
    fn drop(&mut self) {
        if let Err(e) = self.disable() {
            tracing::error!("H-bridge output: disabling on exit failed: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;
    use std::rc::Rc;

    /// A fake sysfs PWM tree: `pwmchip0` with 2 channels, both exported.
    fn fake_tree(name: &str) -> crate::testing::ScratchDir {
        let root = crate::testing::ScratchDir::new("pwm", name);
        for ch in 0..2 {
            let d = root.join(format!("pwmchip0/pwm{ch}"));
            std::fs::create_dir_all(&d).unwrap();
            for f in ["period", "duty_cycle", "enable", "polarity"] {
                std::fs::write(d.join(f), "").unwrap();
            }
        }
        std::fs::write(root.join("pwmchip0/npwm"), "2\n").unwrap();
        root
    }

    /// What a PWM attribute holds, its padding cut (as the kernel's parser and every reader
    /// of the emulated tree cut it).
    fn read(root: &Path, ch: u32, f: &str) -> String {
        std::fs::read_to_string(root.join(format!("pwmchip0/pwm{ch}/{f}")))
            .unwrap()
            .trim_end()
            .to_string()
    }

    /// A direction line that records what it was set to.
    #[derive(Clone, Default)]
    struct FakeLine(Rc<RefCell<Vec<bool>>>);
    impl DirectionLine for FakeLine {
        fn set_forward(&mut self, forward: bool) -> Result<()> {
            self.0.borrow_mut().push(forward);
            Ok(())
        }
    }

    fn config(root: &Path) -> HBridgeConfig {
        let motor = |ch: u32, sign: f64| HBridgeMotor {
            pwm_chip: 0,
            pwm_channel: ch,
            direction_chip: None,
            direction_line: None,
            direction_value_file: Some(format!("/nonexistent/gpio{ch}/value").into()),
            sign,
            deadband_v: 0.5,
        };
        HBridgeConfig {
            pwm_root: root.to_path_buf(),
            period_ns: 50_000,
            supply_v: 12.0,
            voltage_limit_v: 10.0,
            slew_v_per_s: 4000.0,
            dry_run: false,
            supply_adc: None,
            motors: [motor(0, 1.0), motor(1, -1.0)],
        }
    }

    #[test]
    fn outputs_start_disabled_and_follow_the_commands_with_sign_deadband_limit_and_slew() {
        let root = fake_tree("follow");
        let (l0, l1) = (FakeLine::default(), FakeLine::default());
        let mut d = HBridgeMotorDriver::with_lines(
            config(&root),
            1e-3,
            [Some(l0.clone()), Some(l1.clone())],
        )
        .unwrap();
        // Opened: disabled, 0 duty, the period written.
        for ch in 0..2 {
            assert_eq!(read(&root, ch, "enable"), "0");
            assert_eq!(read(&root, ch, "duty_cycle"), "0");
            assert_eq!(read(&root, ch, "period"), "50000");
            assert_eq!(read(&root, ch, "polarity"), "normal");
        }
        // 3 V: within the slew (4 V per 1 ms period); + 0.5 V dead band = 3.5/12 of 50 µs.
        let t0 = std::time::Instant::now();
        let ms = |k: u64| t0 + std::time::Duration::from_millis(k);
        d.apply_at([3.0, 3.0], ms(0)).unwrap();
        assert_eq!(read(&root, 0, "duty_cycle"), "14583");
        assert_eq!(read(&root, 0, "enable"), "1");
        // The right motor is mounted the other way: the same duty, reversed.
        assert_eq!(read(&root, 1, "duty_cycle"), "14583");
        // The lines were requested low (reverse): the left one set forward, the right left.
        assert_eq!(*l0.0.borrow(), vec![true]);
        assert_eq!(*l1.0.borrow(), Vec::<bool>::new());
        // 12 V asked: slewed to 7 V this period, then limited at 10 V (+ dead band capped).
        d.apply_at([12.0, 12.0], ms(1)).unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 7.0);
        d.apply_at([12.0, 12.0], ms(2)).unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 10.0);
        assert_eq!(read(&root, 0, "duty_cycle"), "41667");
        // Commands queued behind a stall, applied 0.1 ms apart: a tenth of a step each.
        d.apply_at([0.0, 0.0], ms(3)).unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 6.0);
        let soon = ms(3) + std::time::Duration::from_micros(100);
        d.apply_at([0.0, 0.0], soon).unwrap();
        assert!(
            (d.outputs()[0].voltage_v - 5.6).abs() < 1e-9,
            "{:?}",
            d.outputs()
        );
        assert_eq!(read(&root, 0, "duty_cycle"), "25417");
        // A NaN is never written: 0 duty, disabled, an error naming the output.
        let e = d.apply([f64::NAN, 0.0]).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
        assert_eq!(read(&root, 0, "duty_cycle"), "0");
        assert_eq!(read(&root, 0, "enable"), "0");
    }

    /// In lockstep the loop's time is one period per command, however long the wall clock
    /// took between them: the same run slews the same way on a loaded machine.
    #[test]
    fn in_lockstep_every_command_slews_one_period_whatever_the_wall_clock() {
        let root = fake_tree("lockstep_slew");
        let mut d = HBridgeMotorDriver::<FakeLine>::with_lines(config(&root), 1e-3, [None, None])
            .unwrap()
            .with_per_command_slew();
        let t0 = std::time::Instant::now();
        d.apply_at([12.0, 12.0], t0).unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 4.0);
        // Back to back (the same instant), then after a 50 ms stall: one step each.
        d.apply_at([12.0, 12.0], t0).unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 8.0);
        d.apply_at([0.0, 0.0], t0 + std::time::Duration::from_millis(50))
            .unwrap();
        assert_eq!(d.outputs()[0].voltage_v, 4.0);
    }

    /// A measured supply sets the duty (a sagging battery gets a longer duty for the same
    /// voltage); a rail, or a reading outside half to 1.5× the nominal (a loose divider would
    /// otherwise make every command full duty), keeps the last trusted value.
    #[test]
    fn a_measured_supply_sets_the_duty_and_an_implausible_one_is_not_trusted() {
        let root = fake_tree("supply");
        let adc = root.join("iio/iio:device2");
        std::fs::create_dir_all(&adc).unwrap();
        std::fs::write(adc.join("in_voltage_scale"), "1\n").unwrap();
        let raw = adc.join("in_voltage3_raw");
        // 1 mV per step behind an 11:1 divider: 1000 steps is 11 V.
        std::fs::write(&raw, "1000\n").unwrap();
        let mut cfg = config(&root);
        cfg.slew_v_per_s = 1e6;
        cfg.supply_adc = Some(SupplyAdcConfig {
            iio_root: root.join("iio"),
            device: 2,
            channel: 3,
            divider: 11.0,
            every_commands: 1,
            raw_min: 0,
            raw_max: 65_535,
        });
        let mut d = HBridgeMotorDriver::<FakeLine>::with_lines(cfg, 1e-3, [None, None]).unwrap();
        // 5 V + 0.5 V dead band of 11 V measured: half the period.
        d.apply([5.0, 0.0]).unwrap();
        assert_eq!(read(&root, 0, "duty_cycle"), "25000");
        for bad in ["0", "500", "65535"] {
            // A rail, 5.5 V (under half the 12 V nominal), the other rail.
            std::fs::write(&raw, format!("{bad}\n")).unwrap();
            d.apply([5.0, 0.0]).unwrap();
            assert_eq!(read(&root, 0, "duty_cycle"), "25000", "raw {bad}");
        }
        std::fs::write(&raw, "1200\n").unwrap();
        d.apply([5.0, 0.0]).unwrap();
        // 5.5 V of 13.2 V.
        assert_eq!(read(&root, 0, "duty_cycle"), "20833");
        assert_eq!(d.supply_figures(), Some((Some((11.0, 13.2)), 3)));
    }

    #[test]
    fn dropping_the_driver_disables_the_outputs_even_in_a_panic() {
        let root = fake_tree("drop");
        let cfg = config(&root);
        let r = std::panic::catch_unwind(|| {
            let mut d =
                HBridgeMotorDriver::<FakeLine>::with_lines(cfg, 1e-3, [None, None]).unwrap();
            d.apply([2.0, 2.0]).unwrap();
            assert_eq!(read(&root, 0, "enable"), "1");
            panic!("a control-loop bug");
        });
        assert!(r.is_err());
        for ch in 0..2 {
            assert_eq!(read(&root, ch, "enable"), "0");
            assert_eq!(read(&root, ch, "duty_cycle"), "0");
        }
    }

    /// A direction line that records the duty its channel had when it was switched.
    struct DutyWatchingLine {
        duty_file: PathBuf,
        seen: Rc<RefCell<Vec<String>>>,
    }
    impl DirectionLine for DutyWatchingLine {
        fn set_forward(&mut self, _forward: bool) -> Result<()> {
            self.seen.borrow_mut().push(
                std::fs::read_to_string(&self.duty_file)
                    .unwrap()
                    .trim_end()
                    .to_string(),
            );
            Ok(())
        }
    }

    /// A reversal never runs the old duty the wrong way round: the duty is 0 when the
    /// direction line switches.
    #[test]
    fn a_reversal_switches_the_direction_at_zero_duty() {
        let root = fake_tree("reversal");
        let seen = Rc::new(RefCell::new(vec![]));
        let line = |ch: u32| DutyWatchingLine {
            duty_file: root.join(format!("pwmchip0/pwm{ch}/duty_cycle")),
            seen: seen.clone(),
        };
        let mut cfg = config(&root);
        cfg.slew_v_per_s = 1e6;
        let mut d =
            HBridgeMotorDriver::with_lines(cfg, 1e-3, [Some(line(0)), Some(line(1))]).unwrap();
        let t0 = std::time::Instant::now();
        d.apply_at([3.0, 3.0], t0).unwrap();
        d.apply_at([-3.0, -3.0], t0 + std::time::Duration::from_millis(1))
            .unwrap();
        // Left: forward at 3 V, then reverse; right (mounted reversed): the other way.
        let seen = seen.borrow();
        assert_eq!(seen.len(), 3, "{seen:?}");
        assert!(seen.iter().all(|d| d == "0"), "{seen:?}");
        assert_eq!(read(&root, 0, "duty_cycle"), "14583");
    }

    /// Every path of the motor stage to 0 V disables the bridges: a disarmed controller (a
    /// fall), the watchdog, a stop; a valid command enables them again.
    #[test]
    fn the_stages_zero_volt_paths_disable_the_bridges() {
        use crate::motor::{MotorStage, TorqueToVoltage};
        use twip_interfaces::{MotorVoltage, TorqueCommand};
        let root = fake_tree("stage");
        let d =
            HBridgeMotorDriver::<FakeLine>::with_lines(config(&root), 1e-3, [None, None]).unwrap();
        let p = twip_model::params::Params::thesis();
        let mut m = MotorStage::new(d, TorqueToVoltage::new(&p, 2.5), 3);
        let mut cmd = TorqueCommand {
            torque_nm: 0.5,
            armed: 1,
            ..Default::default()
        };
        let enabled = || read(&root, 0, "enable") == "1" && read(&root, 1, "enable") == "1";
        m.command(&cmd, &mut MotorVoltage::default());
        assert!(enabled());
        cmd.armed = 0;
        m.command(&cmd, &mut MotorVoltage::default());
        assert!(!enabled() && read(&root, 0, "duty_cycle") == "0");
        cmd.armed = 1;
        m.command(&cmd, &mut MotorVoltage::default());
        assert!(enabled());
        m.watchdog_expired(&mut MotorVoltage::default());
        assert!(!enabled() && read(&root, 1, "duty_cycle") == "0");
        m.command(&cmd, &mut MotorVoltage::default());
        assert!(enabled());
        m.stop(&mut MotorVoltage::default());
        assert_eq!(read(&root, 0, "enable"), "0");
        assert_eq!(read(&root, 1, "enable"), "0");
    }

    #[test]
    fn a_dry_run_computes_duties_and_writes_nothing() {
        let root = fake_tree("dry");
        let mut cfg = config(&root);
        cfg.dry_run = true;
        let mut d = HBridgeMotorDriver::<FakeLine>::with_lines(cfg, 1e-3, [None, None]).unwrap();
        d.apply([3.0, -3.0]).unwrap();
        assert_eq!(d.outputs()[0].duty_ns, 14583);
        assert!(d.outputs()[0].enabled && d.outputs()[0].forward);
        // −3 V on the reversed motor: forward.
        assert!(d.outputs()[1].forward);
        for ch in 0..2 {
            assert_eq!(read(&root, ch, "period"), "");
            assert_eq!(read(&root, ch, "duty_cycle"), "");
        }
    }

    #[test]
    fn a_missing_chip_or_unexported_channel_says_what_to_do() {
        let root = fake_tree("missing");
        let mut cfg = config(&root);
        cfg.motors[1].pwm_chip = 3;
        let e = HBridgeMotorDriver::<FakeLine>::with_lines(cfg, 1e-3, [None, None])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("pwmchip3") && e.contains("kernel driver"), "{e}");
        std::fs::remove_dir_all(root.join("pwmchip0/pwm1")).unwrap();
        let e = HBridgeMotorDriver::<FakeLine>::with_lines(config(&root), 1e-3, [None, None])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("not exported") && e.contains("echo 1 >"), "{e}");
        let mut cfg = config(&root);
        cfg.motors[1].pwm_channel = 5;
        let e = HBridgeMotorDriver::<FakeLine>::with_lines(cfg, 1e-3, [None, None])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("has 2 channels"), "{e}");
        // Bad values name their field.
        let mut cfg = config(&root);
        cfg.voltage_limit_v = 20.0;
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("motor.hbridge.voltage_limit_v"), "{e}");
    }
}
