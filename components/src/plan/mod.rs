//! Launch files: the typed configuration of a run, per role, and its validation.
//!
//! A launch file is TOML. Every table and field is known (`deny_unknown_fields`): a misspelt
//! role or field is an error naming the file, the line and the allowed values, and nothing
//! starts. [`Plan::resolve`] turns a launch file into a [`Plan`] (parameters loaded, CLI
//! overrides applied, per-launch iceoryx2 prefix chosen, the law designed, the scheduled swaps
//! tried), the one checked way to make one; the launcher hands the plan to every component
//! process as a JSON file.
//!
//! By concern: [`run`] (the run, clocks, supervision, how a role is provided), [`roles`]
//! (sensor, estimator, motor, plant, recorder), [`controller`] (the laws and their settings),
//! [`swap`] (swaps and `--set`), [`validate`] (every problem of a file, with its line),
//! [`resolve`] (a file to a plan).

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use twip_interfaces::{Role, graph};
use twip_model::Params;

/// Implements [`RoleSection`] for a role's section (each has the same four fields).
macro_rules! role_section {
    ($t:ty $(, asked: $asked:expr)?) => {
        impl RoleSection for $t {
            fn implementation(&self) -> Implementation {
                self.implementation
            }
            fn executable(&self) -> Option<&Path> {
                self.executable.as_deref()
            }
            fn args(&self) -> &[String] {
                &self.args
            }
            fn supervision(&self) -> &SupervisionConfig {
                &self.supervision
            }
            fn rt(&self) -> &RtConfig {
                &self.rt
            }
            $(fn asked(&self) -> bool {
                #[allow(clippy::redundant_closure_call)]
                ($asked)(self)
            })?
        }
    };
}

pub mod controller;
pub mod resolve;
pub mod roles;
pub mod run;
pub mod swap;
pub mod validate;

pub use controller::*;
pub use resolve::*;
pub use roles::*;
pub use run::*;
pub use swap::*;
pub use validate::*;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub run: RunConfig,
    #[serde(default)]
    pub sensor: SensorConfig,
    #[serde(default)]
    pub estimator: EstimatorConfig,
    #[serde(default)]
    pub controller: ControllerConfig,
    #[serde(default)]
    pub motor: MotorConfig,
    #[serde(default)]
    pub plant: PlantConfig,
    #[serde(default)]
    pub recorder: RecorderConfig,
    /// Where the robot is told to go (none by default: it balances in place).
    #[serde(default)]
    pub setpoint: SetpointConfig,
    /// Swaps at fixed simulated times (`[[swap]]`), in time order.
    #[serde(default)]
    pub swap: Vec<SwapConfig>,
}

impl LaunchFile {
    /// The section of `role` (`[sensor]`, `[controller]`, …).
    pub fn section(&self, role: Role) -> &dyn RoleSection {
        match role {
            Role::Sensor => &self.sensor,
            Role::Estimator => &self.estimator,
            Role::Controller => &self.controller,
            Role::Motor => &self.motor,
            Role::Plant => &self.plant,
            Role::Recorder => &self.recorder,
            Role::Setpoint => &self.setpoint,
        }
    }

    /// The section of `role` as a TOML table (what a swap's `--set` edits).
    pub fn section_table(&self, role: Role) -> toml::Table {
        match role {
            Role::Sensor => section_table(&self.sensor),
            Role::Estimator => section_table(&self.estimator),
            Role::Controller => section_table(&self.controller),
            Role::Motor => section_table(&self.motor),
            Role::Plant => section_table(&self.plant),
            Role::Recorder => section_table(&self.recorder),
            Role::Setpoint => section_table(&self.setpoint),
        }
    }

    /// Replaces the section of `role` by a table (a swap's new instance); the error names
    /// the section and the field.
    pub fn set_section(&mut self, role: Role, t: toml::Table) -> std::result::Result<(), String> {
        match role {
            Role::Sensor => self.sensor = from_table(role, t)?,
            Role::Estimator => self.estimator = from_table(role, t)?,
            Role::Controller => self.controller = from_table(role, t)?,
            Role::Motor => self.motor = from_table(role, t)?,
            Role::Plant => self.plant = from_table(role, t)?,
            Role::Recorder => self.recorder = from_table(role, t)?,
            Role::Setpoint => self.setpoint = from_table(role, t)?,
        }
        Ok(())
    }
}

/// A fully resolved run, as every component process receives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The launch file this plan came from (for messages).
    pub launch_file: String,
    /// Directory relative paths in the launch file are resolved against.
    pub base_dir: PathBuf,
    /// iceoryx2 resource prefix of this launch: no other launch sees its services.
    pub prefix: String,
    pub launch: LaunchFile,
    pub params: Params,
    /// Unmodelled effects the plant and sensor simulate (`--effects FILE`; none by default).
    #[serde(default)]
    pub effects: twip_model::effects::Effects,
    /// The launch's own run directory (removed when it ends): what a path starting with
    /// [`RUN_DIR`] in the launch file means. None outside a launch (`twip check`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<PathBuf>,
}

/// A launch-file path that starts with this names a place in the launch's own run directory
/// (`"$RUN_DIR/devices/iio"`), which no other launch shares and which is removed with it: the
/// emulated robot's device tree lives there.
pub const RUN_DIR: &str = "$RUN_DIR";

impl Plan {
    pub fn period_s(&self) -> f64 {
        1.0 / self.launch.run.rate_hz
    }
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.launch.run.rate_hz).round() as u64
    }
    pub fn clock(&self) -> Clock {
        self.launch.run.clock
    }

    pub fn section(&self, role: Role) -> &dyn RoleSection {
        self.launch.section(role)
    }

    /// Whether the launch runs this role (the recorder only when it has a file).
    /// Whether the run has a process of `role`: a recorder only with a file to write, a
    /// plant simulator only off the robot (`[plant] implementation = "real"` is the robot
    /// itself).
    pub fn has_role(&self, role: Role) -> bool {
        let section = self.section(role);
        match graph::node(role).presence {
            graph::Presence::Always => true,
            graph::Presence::Simulation => {
                section.implementation() != Implementation::Real || section.executable().is_some()
            }
            graph::Presence::WhenAsked => section.asked(),
        }
    }

    /// A launch-file path as the components use it: [`RUN_DIR`] at its start is the
    /// launch's run directory, another relative path is relative to the launch file.
    pub fn resolve_path(&self, p: &Path) -> PathBuf {
        if let Ok(rest) = p.strip_prefix(RUN_DIR)
            && let Some(dir) = &self.run_dir
        {
            dir.join(rest)
        } else if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// Whether a role's device paths name the run directory ([`RUN_DIR`]): such a launch's
    /// devices exist only while it runs.
    pub fn uses_run_dir(&self) -> bool {
        let under = |p: &Path| p.starts_with(RUN_DIR);
        let s = &self.launch.sensor;
        let m = &self.launch.motor;
        s.iio.as_ref().is_some_and(|i| under(&i.iio_root))
            || s.encoders.as_ref().is_some_and(|e| under(&e.counter_root))
            || m.hbridge.as_ref().is_some_and(|h| {
                under(&h.pwm_root)
                    || h.supply_adc.as_ref().is_some_and(|a| under(&a.iio_root))
                    || h.motors.iter().any(|m| {
                        m.direction_value_file.as_deref().is_some_and(under)
                            || m.direction_chip.as_deref().is_some_and(under)
                    })
            })
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).expect("a plan always serialises");
        std::fs::write(path, json).map_err(|e| Error::io(path, e))
    }

    pub fn read(path: &Path) -> Result<Plan> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::Config(format!("{}: {e}", path.display())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "[run]\nclock = \"lockstep\"\n";

    #[test]
    fn minimal_launch_file_gets_desktop_defaults() {
        let lf = LaunchFile::parse(MINIMAL, "x.toml").unwrap();
        assert_eq!(lf.run.rate_hz, 1000.0);
        assert_eq!(lf.sensor.implementation, Implementation::Mock);
        assert_eq!(lf.estimator.implementation, Implementation::Real);
        assert_eq!(lf.motor.watchdog_periods, 3);
    }

    /// `launch/desktop.toml` says its values are the defaults, the pushes its own: so they are
    /// (it once set an accelerometer noise 3× the default, and the default launch's filter
    /// then looked inconsistent).
    #[test]
    fn the_desktop_launch_file_sets_only_defaults_besides_its_pushes() {
        let text = include_str!("../../../launch/desktop.toml");
        let mut desktop = LaunchFile::parse(text, "desktop.toml").unwrap();
        let defaults = LaunchFile::parse("[run]\nclock = \"realtime\"\n", "x.toml").unwrap();
        assert_eq!(desktop.plant.disturbance.len(), 2);
        desktop.plant.disturbance.clear();
        assert_eq!(desktop, defaults);
    }

    /// `launch/reference.toml` is the documentation of every field: loading it gives exactly
    /// the defaults, and every field of the defaults is written in it (commented out where it
    /// has no value by default), in its table.
    #[test]
    fn reference_launch_file_shows_every_field_with_its_default() {
        let text = include_str!("../../../launch/reference.toml");
        let reference = LaunchFile::parse(text, "reference.toml").unwrap();
        let defaults = LaunchFile::parse("[run]\nclock = \"realtime\"\n", "x.toml").unwrap();
        assert_eq!(reference, defaults);
        // (table, key) of every `key =` line, commented or not, and every `[[table]]` header.
        let mut table = String::new();
        let mut written = std::collections::BTreeSet::new();
        // The same, uncommented only: a field with a default value must be set to it.
        let mut set = std::collections::BTreeSet::new();
        for line in text.lines() {
            let l = line.trim_start_matches('#').trim();
            if let Some(h) = l.strip_prefix("[[").and_then(|h| h.split_once("]]")) {
                written.insert(h.0.to_string());
                if !line.starts_with('#') {
                    table = h.0.to_string();
                }
            } else if let Some(h) = l.strip_prefix('[').and_then(|h| h.split_once(']'))
                && !line.starts_with('#')
            {
                table = h.0.to_string();
            } else if let Some((key, _)) = l.split_once('=')
                && key
                    .trim()
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                written.insert(format!("{table}.{}", key.trim()));
                if !line.starts_with('#') {
                    set.insert(format!("{table}.{}", key.trim()));
                }
            }
        }
        fn paths(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
            match v {
                serde_json::Value::Object(m) => {
                    for (k, x) in m {
                        let p = if at.is_empty() {
                            k.clone()
                        } else {
                            format!("{at}.{k}")
                        };
                        paths(x, p, out);
                    }
                }
                _ => out.push(at),
            }
        }
        let mut all = vec![];
        paths(
            &serde_json::to_value(&defaults).unwrap(),
            String::new(),
            &mut all,
        );
        let missing: Vec<&String> = all.iter().filter(|p| !written.contains(*p)).collect();
        assert!(
            missing.is_empty(),
            "not in launch/reference.toml: {missing:?}"
        );
        assert!(all.len() > 90, "{}", all.len());
        // Only a field without a value by default (none, or an empty list of tables) may be
        // shown commented out; every other one is set, to its default.
        let value = serde_json::to_value(&defaults).unwrap();
        let at = |p: &str| p.split('.').fold(&value, |v, k| &v[k]);
        let commented: Vec<&String> = all
            .iter()
            .filter(|p| {
                let v = at(p);
                let optional = v.is_null() || v.as_array().is_some_and(|a| a.is_empty());
                !optional && !set.contains(*p)
            })
            .collect();
        assert!(
            commented.is_empty(),
            "commented out in launch/reference.toml but they have defaults: {commented:?}"
        );
    }

    /// The estimator's and the desktop sensor's settings: each bad value named, with its line.
    #[test]
    fn estimator_and_sensor_fault_settings_are_checked() {
        let text = format!(
            "{MINIMAL}[sensor]\ngyro_bias_walk_rad_s_sqrt_s = -1.0\n\
             [[sensor.fault]]\nchannel = \"encoder_left\"\nkind = \"nan\"\nat_s = 1.0\n\
             [[sensor.fault]]\nchannel = \"gyro\"\nkind = \"frozen\"\nat_s = -1.0\nduration_s = 0.0\n\
             [estimator]\nkind = \"complementary\"\n[estimator.gyro_filter]\norder = 9\n\
             [estimator.faults]\nfrozen_after = 1\ngo_safe_after = 200000\n"
        );
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        for field in [
            "sensor.gyro_bias_walk_rad_s_sqrt_s",
            "sensor.fault[0].kind",
            "sensor.fault[1].at_s",
            "sensor.fault[1].duration_s",
            "estimator.gyro_filter.order",
            "estimator.faults.frozen_after",
            "estimator.faults.go_safe_after",
        ] {
            assert!(msg.contains(&format!("field `{field}`")), "{field}: {msg}");
        }
        assert_eq!(msg.lines().count(), 7, "{msg}");
        // A fault injected into the real sensor is refused: faults are the mock's.
        let real = format!(
            "{MINIMAL}[sensor]\nimplementation = \"real\"\n\
             [[sensor.fault]]\nchannel = \"gyro\"\nkind = \"nan\"\nat_s = 1.0\n"
        );
        let msg = LaunchFile::parse(&real, "x.toml").unwrap_err().to_string();
        assert!(msg.contains("injected by the desktop sensor"), "{msg}");
    }

    #[test]
    fn unknown_role_names_file_line_and_allowed_values() {
        let text = format!("{MINIMAL}\n[sensr]\nimplementation = \"mock\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(msg.contains("x.toml, line 4"), "{msg}");
        assert!(msg.contains("sensr") && msg.contains("estimator"), "{msg}");
    }

    #[test]
    fn unknown_implementation_lists_the_allowed_ones() {
        let text = format!("{MINIMAL}[controller]\nimplementation = \"fancy\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 4") && msg.contains("`real`") && msg.contains("`mock`"),
            "{msg}"
        );
    }

    #[test]
    fn real_sensor_is_a_clear_error_not_a_fallback() {
        // Without its wiring: what is missing, never the mock instead.
        let text = format!("{MINIMAL}[sensor]\nimplementation = \"real\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("sensor.iio") && msg.contains("[sensor.iio]"),
            "{msg}"
        );
        // A driver that does not go with the implementation names its line.
        let text = format!("{MINIMAL}[sensor]\nimplementation = \"mock\"\ndriver = \"iio\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 5") && msg.contains("sensor.driver"),
            "{msg}"
        );
    }

    fn plan_of(text: &str) -> Plan {
        Plan {
            launch_file: "x.toml".into(),
            base_dir: ".".into(),
            prefix: "twiptest_".into(),
            launch: LaunchFile::parse(text, "x.toml").unwrap(),
            params: Params::thesis(),
            effects: Default::default(),
            run_dir: None,
        }
    }

    fn swap(role: Role) -> SwapConfig {
        SwapConfig {
            at_s: 0.0,
            role,
            implementation: None,
            law: None,
            executable: None,
            args: vec![],
            set: toml::Table::new(),
            warmup_s: 0.1,
        }
    }

    #[test]
    fn a_swap_changes_only_what_it_names_and_refuses_what_cannot_be() {
        let plan = plan_of(MINIMAL);
        let mut sw = swap(Role::Controller);
        sw.law = Some(LawKind::PolePlacement);
        sw.set = parse_set("torque_limit_nm=2.0").unwrap();
        merge_table(
            &mut sw.set,
            &parse_set("pole_placement.poles=[[-50.0, 0.0], [-10.0, 0.0], [-5.021, 0.0]]").unwrap(),
        );
        let p = plan.with_swap(&sw).unwrap();
        assert_eq!(p.launch.controller.law, LawKind::PolePlacement);
        assert_eq!(p.launch.controller.torque_limit_nm, 2.0);
        assert_eq!(p.launch.controller.pole_placement.poles[0], [-50.0, 0.0]);
        assert_eq!(
            p.launch.estimator, plan.launch.estimator,
            "other roles untouched"
        );
        assert_eq!(p.describe_role(Role::Controller), "real (pole_placement)");
        // An unknown key names itself and the allowed ones.
        let mut bad = swap(Role::Controller);
        bad.set = parse_set("lqr.max_torq=2").unwrap();
        let e = plan.with_swap(&bad).unwrap_err();
        assert!(e.contains("max_torq") && e.contains("max_torque_nm"), "{e}");
        // A value the launch file would refuse is refused the same way.
        let mut bad = swap(Role::Controller);
        bad.set = parse_set("torque_limit_nm=-1").unwrap();
        let e = plan.with_swap(&bad).unwrap_err();
        assert!(e.contains("controller.torque_limit_nm"), "{e}");
        // A law that cannot be designed.
        let mut bad = swap(Role::Controller);
        bad.law = Some(LawKind::PolePlacement);
        bad.set = parse_set("pole_placement.poles=[[1.0, 0.0]]").unwrap();
        assert!(plan.with_swap(&bad).unwrap_err().contains("pole_placement"));
        // Roles that are not swapped while running.
        for r in [Role::Motor, Role::Plant, Role::Recorder] {
            let e = plan.with_swap(&swap(r)).unwrap_err();
            assert!(e.contains("cannot be swapped"), "{e}");
        }
        let mut bad = swap(Role::Estimator);
        bad.law = Some(LawKind::Pid);
        assert!(plan.with_swap(&bad).unwrap_err().contains("no law"));
        // A bare word is a string.
        assert_eq!(parse_set("law=pid").unwrap()["law"].as_str(), Some("pid"));
        assert!(parse_set("nokey").is_err());
    }

    /// Every problem of a file is reported at once, each on its line; a push's problem names
    /// that push (its index and line), not the last one, and no Rust struct.
    #[test]
    fn validation_reports_every_problem_with_its_own_line() {
        let text = format!(
            "{MINIMAL}rate_hz = -1.0\n[controller]\ntorque_limit_nm = 0.0\n\
             [[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n\
             [[plant.disturbance]]\nat_s = 2.0\nduration_s = -0.1\ntorque_nm = 1.0\n\
             [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.0\n"
        );
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        let lines: Vec<&str> = msg.lines().collect();
        assert_eq!(lines.len(), 3, "{msg}");
        assert!(
            lines[0].starts_with("x.toml, line 3, field `run.rate_hz`"),
            "{msg}"
        );
        assert!(
            lines[1].starts_with("x.toml, line 5, field `controller.torque_limit_nm`"),
            "{msg}"
        );
        assert!(
            lines[2].starts_with("x.toml, line 12, field `plant.disturbance[1].duration_s`")
                && lines[2].contains("push 2")
                && !lines[2].contains("Disturbance {"),
            "{msg}"
        );
        // Checks after a failed one must not trip over its value (no overflow, no inf s).
        for (at, warmup) in [("1.0", "1e17"), ("1.0", "-1.0"), ("1e300", "0.1")] {
            let text = format!(
                "{MINIMAL}duration_s = 5.0\n[[swap]]\nat_s = {at}\nrole = \"controller\"\nwarmup_s = {warmup}\n"
            );
            let bad = format!("at_s {at}, warmup_s {warmup}");
            let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
            assert!(
                msg.contains("swap[0]") && !msg.contains("inf"),
                "{bad}: {msg}"
            );
        }
    }

    #[test]
    fn scheduled_swaps_are_checked_for_order_and_room() {
        let ok = format!(
            "{MINIMAL}duration_s = 5.0\n[[swap]]\nat_s = 1.0\nrole = \"controller\"\nlaw = \"pole_placement\"\n[[swap]]\nat_s = 2.0\nrole = \"estimator\"\nimplementation = \"mock\"\n"
        );
        let lf = LaunchFile::parse(&ok, "x.toml").unwrap();
        assert_eq!(lf.swap.len(), 2);
        let early = format!("{MINIMAL}[[swap]]\nat_s = 0.05\nrole = \"controller\"\n");
        let msg = LaunchFile::parse(&early, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("swap[0].at_s") && msg.contains("warm-up"),
            "{msg}"
        );
        let out_of_order = format!(
            "{MINIMAL}[[swap]]\nat_s = 2.0\nrole = \"controller\"\n[[swap]]\nat_s = 1.0\nrole = \"controller\"\n"
        );
        let msg = LaunchFile::parse(&out_of_order, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("time order"), "{msg}");
        let motor = format!("{MINIMAL}[[swap]]\nat_s = 1.0\nrole = \"motor\"\n");
        let msg = LaunchFile::parse(&motor, "x.toml").unwrap_err().to_string();
        assert!(msg.contains("safety end"), "{msg}");
        let restart_motor = format!("{MINIMAL}[motor.supervision]\non_failure = \"restart\"\n");
        let msg = LaunchFile::parse(&restart_motor, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("motor.supervision.on_failure") && msg.contains("stop_all"),
            "{msg}"
        );
    }

    #[test]
    fn zero_rate_names_the_parameter() {
        let text = "[run]\nclock = \"realtime\"\nrate_hz = 0\n";
        let msg = LaunchFile::parse(text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 3") && msg.contains("run.rate_hz"),
            "{msg}"
        );
    }
}
