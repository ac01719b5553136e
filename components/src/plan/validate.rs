//! Validation: every problem of a launch file at once, each with its field and line.

use super::*;

/// The longest run a launch file may ask for, s (a year): anything longer is a slip (ms for s),
/// and a run until Ctrl-C has no duration at all.
pub const MAX_DURATION_S: f64 = 365.0 * 86_400.0;

/// One thing wrong with a launch file: where (table keys, and for an array of tables the
/// entry's index: `["plant", "disturbance", "1", "torque_nm"]`) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub path: Vec<String>,
    pub message: String,
}

impl Problem {
    pub fn at(path: Vec<&str>, message: String) -> Problem {
        Problem {
            path: path.into_iter().map(String::from).collect(),
            message,
        }
    }

    /// `plant.disturbance[1].torque_nm`.
    pub fn field(&self) -> String {
        let mut out = String::new();
        for seg in &self.path {
            if seg.parse::<usize>().is_ok() {
                out.push_str(&format!("[{seg}]"));
            } else {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(seg);
            }
        }
        out
    }

    /// Every problem on a line of its own: `FILE, line N, field `F`: why` (the line found in
    /// `text` when it is given).
    pub fn report(problems: &[Problem], file: &str, text: Option<&str>) -> String {
        problems
            .iter()
            .map(|p| {
                let line = text.and_then(|t| twip_model::toml_line_of(t, &p.path));
                match line {
                    Some(l) => format!("{file}, line {l}, field `{}`: {}", p.field(), p.message),
                    None => format!("{file}, field `{}`: {}", p.field(), p.message),
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl LaunchFile {
    /// The desktop sensor's bias, drift and injected faults.
    fn check_sensor_model(&self, bad: &mut Vec<Problem>) {
        let c = &self.sensor;
        let simulated = c.driver_kind() == super::roles::SensorDriverKind::Mock;
        for (f, v, ok) in [
            (
                "gyro_bias_rad_s",
                c.gyro_bias_rad_s,
                c.gyro_bias_rad_s.is_finite(),
            ),
            (
                "gyro_bias_walk_rad_s_sqrt_s",
                c.gyro_bias_walk_rad_s_sqrt_s,
                c.gyro_bias_walk_rad_s_sqrt_s.is_finite() && c.gyro_bias_walk_rad_s_sqrt_s >= 0.0,
            ),
        ] {
            if !ok {
                bad.push(Problem::at(
                    vec!["sensor", f],
                    format!("must be finite (the walk ≥ 0), got {v}"),
                ));
            } else if v != 0.0 && !simulated {
                bad.push(Problem::at(
                    vec!["sensor", f],
                    "the desktop sensor's: a real gyro has the bias it has".into(),
                ));
            }
        }
        for (i, f) in c.fault.iter().enumerate() {
            let idx = i.to_string();
            let at = |field| vec!["sensor", "fault", &idx, field];
            if !simulated {
                bad.push(Problem::at(
                    at("kind"),
                    "faults are injected by the desktop sensor (driver \"mock\"); unplug a real one by hand".into(),
                ));
            }
            if !(f.at_s.is_finite() && f.at_s >= 0.0) {
                bad.push(Problem::at(
                    at("at_s"),
                    format!("must be ≥ 0 s, got {}", f.at_s),
                ));
            }
            if let Some(d) = f.duration_s
                && !(d.is_finite() && d > 0.0)
            {
                bad.push(Problem::at(
                    at("duration_s"),
                    format!("must be > 0 s (omit it for a fault to the end), got {d}"),
                ));
            }
            use super::roles::SensorFaultKind as K;
            if f.channel.is_encoder() && f.kind != K::OutOfRange {
                bad.push(Problem::at(
                    at("kind"),
                    format!(
                        "an encoder's counts are integers that can only jump: kind = \"out_of_range\" (a frozen encoder looks like a wheel standing still, and no encoder reads NaN or a rail); got {:?}",
                        f.kind
                    ),
                ));
            }
        }
    }

    fn check_estimator(&self, bad: &mut Vec<Problem>) {
        let e = &self.estimator;
        let f = &e.faults;
        if f.frozen_after == 1 {
            bad.push(Problem::at(
                vec!["estimator", "faults", "frozen_after"],
                "0 (no check) or at least 2: every sample equals itself".into(),
            ));
        }
        if f.go_safe_after > 100_000 {
            bad.push(Problem::at(
                vec!["estimator", "faults", "go_safe_after"],
                format!(
                    "at most 100000 readings (100 s at 1 kHz; a failing sensor must end in 0 V), got {}",
                    f.go_safe_after
                ),
            ));
        }
        let mut positive = vec![
            ("process_noise_torque_nm", e.process_noise_torque_nm),
            ("accel_tilt_std_rad", e.accel_tilt_std_rad.unwrap_or(1.0)),
        ];
        for (f, v) in positive.drain(..) {
            if !(v.is_finite() && v > 0.0) {
                bad.push(Problem::at(
                    vec!["estimator", f],
                    format!("must be > 0, got {v}"),
                ));
            }
        }
        let g = &e.gyro_filter;
        if g.order > super::super::estimator::butterworth::MAX_ORDER {
            bad.push(Problem::at(
                vec!["estimator", "gyro_filter", "order"],
                format!(
                    "0 (no filter) to {}, got {}",
                    super::super::estimator::butterworth::MAX_ORDER,
                    g.order
                ),
            ));
        }
        // At or above half the loop rate a low-pass has nothing to pass through: the filter is
        // left out (`ButterworthLowPass::new`), so a launch at a low rate keeps the defaults.
        for (path, v) in [
            (vec!["estimator", "gyro_filter", "cutoff_hz"], g.cutoff_hz),
            (
                vec!["estimator", "gyro_filter", "wheel_speed_cutoff_hz"],
                g.wheel_speed_cutoff_hz,
            ),
            (
                vec!["estimator", "complementary", "cutoff_hz"],
                e.complementary.cutoff_hz,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bad.push(Problem::at(path, format!("must be > 0 Hz, got {v}")));
            }
        }
        for (path, v, strict) in [
            (
                vec!["estimator", "tilt_bias", "accel_tilt_std_rad"],
                e.tilt_bias.accel_tilt_std_rad,
                true,
            ),
            (
                vec!["estimator", "tilt_bias", "trust_band_g"],
                e.tilt_bias.trust_band_g,
                true,
            ),
            (
                vec!["estimator", "gyro_bias", "initial_std_rad_s"],
                e.gyro_bias.initial_std_rad_s,
                true,
            ),
            (
                vec!["estimator", "gyro_bias", "walk_rad_s_sqrt_s"],
                e.gyro_bias.walk_rad_s_sqrt_s,
                false,
            ),
            (
                vec!["estimator", "faults", "rail_margin_v"],
                e.faults.rail_margin_v,
                false,
            ),
            (
                vec!["estimator", "faults", "max_wheel_speed_rad_s"],
                e.faults.max_wheel_speed_rad_s,
                true,
            ),
        ] {
            if !(v.is_finite() && (v > 0.0 || (!strict && v == 0.0))) {
                let bound = if strict { "> 0" } else { "≥ 0" };
                bad.push(Problem::at(path, format!("must be {bound}, got {v}")));
            }
        }
    }

    /// The sensor's driver and its wiring.
    fn check_sensor_driver(&self, bad: &mut Vec<Problem>) {
        use super::roles::SensorDriverKind;
        let c = &self.sensor;
        if c.executable.is_some() {
            return;
        }
        match (c.implementation, c.driver_kind()) {
            (Implementation::Mock, SensorDriverKind::Mock) => {}
            (Implementation::Real, SensorDriverKind::Iio) => {
                if c.iio.is_none() || c.encoders.is_none() {
                    bad.push(Problem::at(
                        vec!["sensor", if c.iio.is_none() { "iio" } else { "encoders" }],
                        "driver \"iio\" needs the sensors' wiring: a [sensor.iio] table (device, accel_x_channel, accel_y_channel, gyro_channel) and a [sensor.encoders] table (max_counts_per_period and two [[sensor.encoders.encoders]] with counter and count)".into(),
                    ));
                }
                if self.run.clock != Clock::Realtime && !self.plant.emulate_devices {
                    bad.push(Problem::at(
                        vec!["run", "clock"],
                        "the real sensor keeps its own time: it runs with clock = \"realtime\" (the lockstep clock is the plant simulator's), or in lockstep on devices the plant emulates ([plant] emulate_devices = true)".into(),
                    ));
                }
                // Its cycles are its own: a second instance would count from 0 while the
                // launcher's switch cycle is the plant's.
                if self.swap.iter().any(|w| w.role == twip_interfaces::Role::Sensor) {
                    bad.push(Problem::at(
                        vec!["swap"],
                        "the real sensor cannot be swapped yet (a periodic source's cycles are its own, a swap's switch cycle the plant's)".into(),
                    ));
                }
                if c.supervision.on_failure == super::FailurePolicy::Restart {
                    bad.push(Problem::at(
                        vec!["sensor", "supervision", "on_failure"],
                        "the real sensor cannot be restarted yet (a periodic source's cycles are its own): \"stop_all\" or \"ignore\"".into(),
                    ));
                }
            }
            (i, d) => bad.push(Problem::at(
                vec!["sensor", "driver"],
                format!(
                    "\"{}\" does not go with implementation = \"{}\": the mock reads the simulator (driver \"mock\"), the real sensor the robot's devices (driver \"iio\")",
                    match d {
                        SensorDriverKind::Mock => "mock",
                        SensorDriverKind::Iio => "iio",
                    },
                    i.name()
                ),
            )),
        }
    }

    /// `[plant] implementation = "real"`: the robot itself is the plant, no simulator runs.
    fn check_robot(&self, bad: &mut Vec<Problem>) {
        let p = &self.plant;
        if p.implementation != Implementation::Real || p.executable.is_some() {
            return;
        }
        let mut no = |path: Vec<&str>, why: &str| {
            bad.push(Problem::at(
                path,
                format!(
                    "on the robot ([plant] implementation = \"real\": no simulator runs), {why}"
                ),
            ))
        };
        if self.run.clock != Clock::Realtime {
            no(
                vec!["run", "clock"],
                "the clock is \"realtime\" (lockstep is the plant simulator's clock)",
            );
        }
        if self.sensor.implementation != Implementation::Real && self.sensor.executable.is_none() {
            no(
                vec!["sensor", "implementation"],
                "the sensor is the real one (implementation = \"real\", driver = \"iio\"): the mock reads the simulator's state",
            );
        }
        if p.emulate_devices {
            no(
                vec!["plant", "emulate_devices"],
                "the devices are real: only the simulator emulates them",
            );
        }
        if !p.disturbance.is_empty() {
            no(
                vec!["plant", "disturbance"],
                "pushes are the simulator's: push the robot by hand",
            );
        }
        if !p.pick_up.is_empty() {
            no(
                vec!["plant", "pick_up"],
                "a pick-up is the simulator's: pick the robot up by hand",
            );
        }
        if p.wheels_up {
            no(
                vec!["plant", "wheels_up"],
                "a robot on a stand is a robot on a stand: the setting is the simulator's (launch/robot_wheels_up.toml lays the robot on its back)",
            );
        }
    }

    /// The plant's emulation of the robot's devices: for the real drivers, in lockstep.
    fn check_device_emulation(&self, bad: &mut Vec<Problem>) {
        use super::roles::{MotorDriverKind, SensorDriverKind};
        if !self.plant.emulate_devices {
            return;
        }
        let mut no = |path: Vec<&str>, why: &str| {
            bad.push(Problem::at(
                path,
                format!("with [plant] emulate_devices = true, {why}"),
            ))
        };
        if self.plant.executable.is_some() {
            no(
                vec!["plant", "executable"],
                "the plant is the built-in simulator (it writes and reads the emulated files)",
            );
        }
        if self.run.clock != Clock::Lockstep {
            no(
                vec!["run", "clock"],
                "the clock is \"lockstep\" (the plant writes the sensor's files before the sensor reads them, and reads the bridges' after they are written; on its own clock a read could see half a write)",
            );
        }
        let s = &self.sensor;
        if s.executable.is_some()
            || s.implementation != Implementation::Real
            || s.driver_kind() != SensorDriverKind::Iio
        {
            no(
                vec!["sensor", "driver"],
                "the sensor is the real one (implementation = \"real\", driver = \"iio\"): the emulated devices are its",
            );
        }
        let m = &self.motor;
        if m.executable.is_some()
            || m.implementation != Implementation::Real
            || m.driver_kind() != MotorDriverKind::PwmSysfs
        {
            no(
                vec!["motor", "driver"],
                "the motor output is the real one (implementation = \"real\", driver = \"pwm_sysfs\"): the emulated bridges are its",
            );
        }
        if let Some(h) = &m.hbridge {
            if h.dry_run {
                no(
                    vec!["motor", "hbridge", "dry_run"],
                    "the bridges are written (a dry run writes no duty: the emulated motors would never turn)",
                );
            }
            for (k, motor) in h.motors.iter().enumerate() {
                if motor.direction_value_file.is_none() {
                    let k = k.to_string();
                    no(
                        vec!["motor", "hbridge", "motors", &k],
                        "each motor's direction is a `direction_value_file` (a file stands in for a GPIO value file, not for the GPIO character device)",
                    );
                }
            }
        }
    }

    /// The motor output's driver and its wiring.
    fn check_motor_driver(&self, bad: &mut Vec<Problem>) {
        use super::roles::MotorDriverKind;
        let m = &self.motor;
        if m.executable.is_some() {
            return;
        }
        let name = |k: MotorDriverKind| match k {
            MotorDriverKind::Mock => "mock",
            MotorDriverKind::PwmSysfs => "pwm_sysfs",
        };
        match (m.implementation, m.driver_kind()) {
            (Implementation::Mock, MotorDriverKind::Mock) => {}
            (Implementation::Mock, MotorDriverKind::PwmSysfs)
            | (Implementation::Real, MotorDriverKind::Mock) => bad.push(Problem::at(
                vec!["motor", "driver"],
                format!(
                    "\"{}\" does not go with implementation = \"{}\": the mock drives the simulator (driver \"mock\"), the real output the robot's H-bridges (driver \"pwm_sysfs\")",
                    name(m.driver_kind()),
                    m.implementation.name()
                ),
            )),
            (Implementation::Real, MotorDriverKind::PwmSysfs) => match &m.hbridge {
                None => bad.push(Problem::at(
                    vec!["motor", "hbridge"],
                    "driver \"pwm_sysfs\" needs the H-bridges' wiring: a [motor.hbridge] table with supply_v, voltage_limit_v, slew_v_per_s and two [[motor.hbridge.motors]] (pwm_chip, pwm_channel, and direction_chip + direction_line or direction_value_file); docs/robot.md, \"The motor output on a robot\", has one".into(),
                )),
                Some(h) => {
                    if let Some((field, why)) = h.problem() {
                        let mut path = vec!["motor", "hbridge"];
                        path.extend(field.split('.'));
                        bad.push(Problem::at(path, why));
                    }
                }
            },
        }
    }

    /// Parses and validates launch-file text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<LaunchFile> {
        let lf: LaunchFile = toml::from_str(text)
            .map_err(|e| Error::Model(twip_model::toml_error(file, text, &e)))?;
        lf.validate()
            .map_err(|problems| Error::Config(Problem::report(&problems, file, Some(text))))?;
        Ok(lf)
    }

    /// Physically impossible or unsupported settings, as (field path, reason).
    pub fn validate(&self) -> std::result::Result<(), Vec<Problem>> {
        let mut bad = vec![];
        self.check_run(&mut bad);
        self.check_motor_driver(&mut bad);
        self.check_sensor_driver(&mut bad);
        self.check_device_emulation(&mut bad);
        if self.recorder.implementation != Implementation::Real {
            bad.push(Problem::at(
                vec!["recorder", "implementation"],
                "the recorder exists only as \"real\"".into(),
            ));
        }
        self.check_robot(&mut bad);
        self.check_rt(&mut bad);
        if self.sensor.noise_scale < 0.0 || !self.sensor.noise_scale.is_finite() {
            bad.push(Problem::at(
                vec!["sensor", "noise_scale"],
                "must be ≥ 0".into(),
            ));
        }
        self.check_sensor_model(&mut bad);
        self.check_estimator(&mut bad);
        self.check_controller(&mut bad);
        if self.motor.watchdog_periods == 0 {
            bad.push(Problem::at(
                vec!["motor", "watchdog_periods"],
                "must be at least 1".into(),
            ));
        }
        self.check_plant(&mut bad);
        self.check_pick_ups(&mut bad);
        bad.extend(self.setpoint.problems());
        self.check_supervision(&mut bad);
        self.check_swaps(&mut bad);
        if bad.is_empty() { Ok(()) } else { Err(bad) }
    }

    /// The run section: rate and duration.
    fn check_run(&self, bad: &mut Vec<Problem>) {
        let r = &self.run;
        let rate_ok = r.rate_hz.is_finite() && r.rate_hz > 0.0 && r.rate_hz <= 100_000.0;
        if !rate_ok {
            bad.push(Problem::at(
                vec!["run", "rate_hz"],
                format!("must be in (0, 100000] Hz, got {}", r.rate_hz),
            ));
        }
        if let Some(d) = r.duration_s
            && !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S)
        {
            bad.push(Problem::at(
                vec!["run", "duration_s"],
                if d.is_finite() && d > MAX_DURATION_S {
                    format!(
                        "{d} s is more than a year ({MAX_DURATION_S} s): omit duration_s to run until Ctrl-C"
                    )
                } else {
                    format!("must be a positive number of seconds, got {d}")
                },
            ));
        }
    }

    /// Every role's real-time settings.
    fn check_rt(&self, bad: &mut Vec<Problem>) {
        for role in twip_interfaces::graph::start_order() {
            let (section, rt) = (role.name(), self.section(role).rt());
            if let Some(p) = rt.priority
                && !(1..=99).contains(&p)
            {
                bad.push(Problem::at(
                    vec![section, "rt", "priority"],
                    format!("SCHED_FIFO priorities are 1–99, got {p}"),
                ));
            }
            // A rate that is itself wrong is reported once, above; the period needs a good one.
            let period_us = 1e6 / self.run.rate_hz;
            let rate_ok = period_us.is_finite() && period_us > 0.0;
            if rt.spin_us > super::run::MAX_SPIN_US || (rate_ok && rt.spin_us as f64 > period_us) {
                bad.push(Problem::at(
                    vec![section, "rt", "spin_us"],
                    format!(
                        "at most {} µs and at most a period ({period_us:.0} µs at {} Hz), got {}",
                        super::run::MAX_SPIN_US,
                        self.run.rate_hz,
                        rt.spin_us
                    ),
                ));
            }
        }
    }

    /// The controller: safety envelope, law limits, excitation.
    fn check_controller(&self, bad: &mut Vec<Problem>) {
        let c = &self.controller;
        for (f, v) in [
            ("torque_limit_nm", c.torque_limit_nm),
            ("fall_cutoff_rad", c.fall_cutoff_rad),
            ("rearm_below_rad", c.rearm_below_rad),
            ("takeover_s", c.takeover_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bad.push(Problem::at(
                    vec!["controller", f],
                    format!("must be > 0, got {v}"),
                ));
            }
        }
        if c.rearm_below_rad >= c.fall_cutoff_rad {
            bad.push(Problem::at(
                vec!["controller", "rearm_below_rad"],
                format!(
                    "must be below fall_cutoff_rad ({}) for the hysteresis to work, got {}",
                    c.fall_cutoff_rad, c.rearm_below_rad
                ),
            ));
        }
        if c.lqr.max_state.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            bad.push(Problem::at(
                vec!["controller", "lqr", "max_state"],
                "every entry must be > 0 (Bryson's rule divides by it)".into(),
            ));
        }
        if !(c.lqr.max_torque_nm.is_finite() && c.lqr.max_torque_nm > 0.0) {
            bad.push(Problem::at(
                vec!["controller", "lqr", "max_torque_nm"],
                "must be > 0".into(),
            ));
        }
        if c.implementation == Implementation::Mock
            && c.script.kind == ScriptKind::Csv
            && c.script.file.is_none()
        {
            bad.push(Problem::at(
                vec!["controller", "script", "file"],
                "kind = \"csv\" needs file = \"PATH\" (header t,torque_nm)".into(),
            ));
        }
        if let Some(x) = &c.excitation {
            for (f, v) in [
                ("amplitude_nm", x.amplitude_nm),
                ("bit_s", x.bit_s),
                ("sweep_s", x.sweep_s),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    bad.push(Problem::at(
                        vec!["controller", "excitation", f],
                        format!("must be > 0, got {v}"),
                    ));
                }
            }
        }
    }

    /// The plant simulator: initial state, substeps, pushes.
    fn check_plant(&self, bad: &mut Vec<Problem>) {
        let p = &self.plant;
        if p.motor_scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            bad.push(Problem::at(
                vec!["plant", "motor_scale"],
                format!(
                    "each motor's scale must be a number > 0, got {:?}",
                    p.motor_scale
                ),
            ));
        } else if p.motor_scale != [1.0, 1.0] && !self.setpoint.asked() {
            bad.push(Problem::at(
                vec!["plant", "motor_scale"],
                "unequal motors are the turning plant's, which runs with a [setpoint]".into(),
            ));
        }
        if p.crossed_motors && !self.setpoint.asked() {
            bad.push(Problem::at(
                vec!["plant", "crossed_motors"],
                "crossed motors are the turning plant's, which runs with a [setpoint] (balancing \
                 alone drives both motors alike)"
                    .into(),
            ));
        }
        if p.wheels_up && self.setpoint.asked() {
            bad.push(Problem::at(
                vec!["plant", "wheels_up"],
                "a robot on a stand goes nowhere: leave out [setpoint] (or wheels_up) to drive"
                    .into(),
            ));
        }
        if p.initial_state.iter().any(|v| !v.is_finite()) {
            bad.push(Problem::at(
                vec!["plant", "initial_state"],
                "must be finite".into(),
            ));
        }
        if p.substeps == 0 {
            bad.push(Problem::at(
                vec!["plant", "substeps"],
                "must be at least 1".into(),
            ));
        }
        for (i, d) in p.disturbance.iter().enumerate() {
            let idx = i.to_string();
            for (f, v, ok) in [
                ("at_s", d.at_s, d.at_s.is_finite() && d.at_s >= 0.0),
                (
                    "duration_s",
                    d.duration_s,
                    d.duration_s.is_finite() && d.duration_s > 0.0,
                ),
                ("torque_nm", d.torque_nm, d.torque_nm.is_finite()),
            ] {
                if !ok {
                    bad.push(Problem::at(
                        vec!["plant", "disturbance", &idx, f],
                        format!(
                            "push {} of [[plant.disturbance]] needs at_s ≥ 0, duration_s > 0 and a finite torque_nm; {f} is {v}",
                            i + 1
                        ),
                    ));
                }
            }
        }
    }

    /// The simulator's pick-ups: where they are and what they may be combined with.
    fn check_pick_ups(&self, bad: &mut Vec<Problem>) {
        let p = &self.plant;
        for (i, u) in p.pick_up.iter().enumerate() {
            let idx = i.to_string();
            for (f, v, ok) in [
                ("at_s", u.at_s, u.at_s.is_finite() && u.at_s >= 0.0),
                (
                    "duration_s",
                    u.duration_s,
                    u.duration_s.is_finite() && u.duration_s > 0.0,
                ),
            ] {
                if !ok {
                    bad.push(Problem::at(
                        vec!["plant", "pick_up", &idx, f],
                        format!(
                            "pick-up {} of [[plant.pick_up]] needs at_s ≥ 0 and duration_s > 0; {f} is {v}",
                            i + 1
                        ),
                    ));
                }
            }
        }
        if !p.pick_up.is_empty() && p.wheels_up {
            bad.push(Problem::at(
                vec!["plant", "pick_up"],
                "a robot on a stand has its wheels off the ground already (wheels_up)".into(),
            ));
        }
    }

    /// Every role's supervision, against what the graph allows it.
    fn check_supervision(&self, bad: &mut Vec<Problem>) {
        for role in twip_interfaces::graph::start_order() {
            let sup = self.section(role).supervision();
            let field = |f: &'static str| vec![role.name(), "supervision", f];
            if !(sup.backoff_s.is_finite() && (0.0..=MAX_WAIT_S).contains(&sup.backoff_s)) {
                bad.push(Problem::at(
                    field("backoff_s"),
                    format!("must be 0…{MAX_WAIT_S} s, got {}", sup.backoff_s),
                ));
            }
            if !(sup.ready_timeout_s.is_finite()
                && sup.ready_timeout_s > 0.0
                && sup.ready_timeout_s <= MAX_WAIT_S)
            {
                bad.push(Problem::at(
                    field("ready_timeout_s"),
                    format!(
                        "must be in (0, {MAX_WAIT_S}] s, got {}",
                        sup.ready_timeout_s
                    ),
                ));
            }
            let node = twip_interfaces::graph::node(role);
            let allowed: Vec<FailurePolicy> = [
                FailurePolicy::StopAll,
                FailurePolicy::Restart,
                FailurePolicy::Ignore,
            ]
            .into_iter()
            .filter(|p| match p {
                FailurePolicy::StopAll => true,
                FailurePolicy::Restart => node.not_restartable.is_none(),
                FailurePolicy::Ignore => node.may_be_ignored,
            })
            .collect();
            if !allowed.contains(&sup.on_failure) {
                let names: Vec<&str> = allowed.iter().map(|p| p.name()).collect();
                let why = node.not_restartable.unwrap_or("it may not be ignored");
                bad.push(Problem::at(
                    field("on_failure"),
                    format!(
                        "`{}` is not allowed for the {} ({why}); allowed: {}",
                        sup.on_failure.name(),
                        role.name(),
                        names.join(", ")
                    ),
                ));
            }
        }
    }

    /// The scheduled swaps: roles the graph lets swap, in time order, inside the run.
    fn check_swaps(&self, bad: &mut Vec<Problem>) {
        let r = &self.run;
        let rate_ok = r.rate_hz.is_finite() && r.rate_hz > 0.0 && r.rate_hz <= 100_000.0;
        let mut previous_switch: Option<u64> = None;
        for (i, sw) in self.swap.iter().enumerate() {
            let idx = i.to_string();
            if let Some(refusal) = not_swappable(sw.role) {
                bad.push(Problem::at(vec!["swap", &idx, "role"], refusal));
            }
            if sw.law.is_some() && sw.role != Role::Controller {
                bad.push(Problem::at(
                    vec!["swap", &idx, "law"],
                    "only a controller has a law".into(),
                ));
            }
            if !(sw.warmup_s.is_finite() && sw.warmup_s > 0.0 && sw.warmup_s <= MAX_WAIT_S) {
                bad.push(Problem::at(
                    vec!["swap", &idx, "warmup_s"],
                    format!("must be in (0, {MAX_WAIT_S}] s, got {}", sw.warmup_s),
                ));
            }
            if !(sw.at_s.is_finite() && sw.at_s >= 0.0) {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!("must be ≥ 0 s, got {}", sw.at_s),
                ));
            }
            // Timing needs a valid rate, switch time and warm-up (each refused above if not).
            let timing_ok = rate_ok
                && sw.at_s.is_finite()
                && sw.at_s >= 0.0
                && sw.warmup_s.is_finite()
                && sw.warmup_s > 0.0
                && sw.warmup_s <= MAX_WAIT_S;
            let k = (sw.at_s * r.rate_hz).round() as u64;
            let w = ((sw.warmup_s * r.rate_hz).round() as u64).max(1);
            if timing_ok && k < w + 1 {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!(
                        "a swap at {} s leaves no room for its {} s warm-up after the start; \
                         the earliest is {} s",
                        sw.at_s,
                        sw.warmup_s,
                        (w + 1) as f64 / r.rate_hz
                    ),
                ));
            } else if timing_ok
                && let Some(p) = previous_switch
                && k - w <= p
            {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!(
                        "swaps must be in time order, each warm-up ({} s) starting after the \
                         previous switch: the swap at {} s overlaps the one before it",
                        sw.warmup_s, sw.at_s
                    ),
                ));
            }
            if let Some(d) = r.duration_s
                && sw.at_s >= d
            {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!("{} s is not before the end of the run ({d} s)", sw.at_s),
                ));
            }
            previous_switch = Some(k);
        }
    }
}
