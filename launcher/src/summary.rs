//! The live status line and the end-of-run summary.

use serde::{Deserialize, Serialize};
use std::io::IsTerminal;
use std::process::ExitStatus;
use std::time::{Duration, Instant};
use twip_components::plan::{Clock, Plan};
use twip_components::runtime::FinalReport;
use twip_interfaces::{ComponentStatus, Role};
use twip_rt::latency::LatencySummary;

mod drive;

/// One live status line on stderr: rewritten in place on a terminal, a line each otherwise.
pub fn status_line(tty: bool, line: &str) {
    use std::io::Write as _;
    let mut err = std::io::stderr().lock();
    if tty {
        let _ = write!(err, "\r\x1b[2K{line}");
    } else {
        let _ = writeln!(err, "{line}");
    }
    let _ = err.flush();
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "reason", rename_all = "snake_case")]
pub enum Outcome {
    /// The plant reached the run's duration.
    Completed,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    Failed(String),
}

pub fn fmt_ns(ns: u64) -> String {
    if ns >= 1_000_000 {
        format!("{:.2} ms", ns as f64 / 1e6)
    } else {
        format!("{} µs", (ns as f64 / 1e3).round())
    }
}

/// Latest status per role, rendered as one line (≈10 Hz on a terminal, every 2 s otherwise).
pub struct LiveStatus {
    /// By role number (1 up to the graph's size).
    latest: [Option<ComponentStatus>; twip_interfaces::graph::GRAPH.len() + 1],
    enabled: bool,
    tty: bool,
    last_render: Option<Instant>,
    rate_hz: f64,
    prev_plant: Option<(u64, u64)>,
    printed: bool,
    /// The control rate: a sensor's cycles over it are the robot's time.
    period_hz: f64,
}

impl LiveStatus {
    pub fn new(plan: &Plan, enabled: bool) -> Self {
        LiveStatus {
            period_hz: plan.launch.run.rate_hz,
            latest: [None; twip_interfaces::graph::GRAPH.len() + 1],
            enabled,
            tty: std::io::stderr().is_terminal(),
            last_render: None,
            rate_hz: f64::NAN,
            prev_plant: None,
            printed: false,
        }
    }

    pub fn update(&mut self, role: Role, s: &ComponentStatus, stamp_ns: u64) {
        if role == Role::Plant {
            if let Some((t0, c0)) = self.prev_plant
                && stamp_ns > t0
                && s.cycles >= c0
            {
                let rate = (s.cycles - c0) as f64 / ((stamp_ns - t0) as f64 * 1e-9);
                if stamp_ns - t0 > 200_000_000 || self.rate_hz.is_nan() {
                    self.rate_hz = rate;
                    self.prev_plant = Some((stamp_ns, s.cycles));
                }
            } else {
                self.prev_plant = Some((stamp_ns, s.cycles));
            }
        }
        self.latest[role as usize] = Some(*s);
    }

    fn line(&self) -> String {
        let get = |r: Role| self.latest[r as usize];
        let mut parts = vec![];
        if let Some(p) = get(Role::Plant) {
            parts.push(format!("t {:7.2} s", p.sim_time_s));
            parts.push(format!("tilt {:+.4} rad", p.tilt_rad));
        } else if let Some(sensor) = get(Role::Sensor) {
            // On the robot: its own cycles, and the tilt as estimated.
            parts.push(format!("t {:7.2} s", sensor.cycles as f64 / self.period_hz));
            if let Some(e) = get(Role::Estimator).filter(|e| e.tilt_rad.is_finite()) {
                parts.push(format!("tilt {:+.4} rad (estimated)", e.tilt_rad));
            }
        }
        if let Some(c) = get(Role::Controller).filter(|c| c.torque_nm.is_finite()) {
            parts.push(format!("torque {:+.3} N·m", c.torque_nm));
        }
        // Driving: how fast it goes, and what it is told (nothing: it stands).
        if let Some(sp) = get(Role::Setpoint) {
            if let Some(p) = get(Role::Plant).filter(|p| p.speed_m_s.is_finite()) {
                parts.push(format!(
                    "speed {:+.3} m/s yaw rate {:+.2} rad/s",
                    p.speed_m_s, p.yaw_rate_rad_s
                ));
            }
            parts.push(if sp.speed_m_s.is_finite() {
                format!(
                    "asked {:+.3} m/s yaw rate {:+.2} rad/s",
                    sp.speed_m_s, sp.yaw_rate_rad_s
                )
            } else {
                "asked nothing (stands)".into()
            });
        }
        if self.rate_hz.is_finite() {
            parts.push(format!("loop {:.0} Hz", self.rate_hz));
        }
        if let Some(m) = get(Role::Motor)
            && m.latency_p50_ns > 0
        {
            parts.push(format!(
                "sensor→motor p50 {} p99 {}",
                fmt_ns(m.latency_p50_ns),
                fmt_ns(m.latency_p99_ns)
            ));
        }
        let missed: u64 = self
            .latest
            .iter()
            .flatten()
            .map(|s| s.missed_deadlines)
            .sum();
        parts.push(format!("missed {missed}"));
        parts.join(" | ")
    }

    pub fn render(&mut self) {
        if !self.enabled || self.latest.iter().all(|s| s.is_none()) {
            return;
        }
        let every = if self.tty {
            Duration::from_millis(100)
        } else {
            Duration::from_secs(2)
        };
        if self.last_render.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        self.last_render = Some(Instant::now());
        status_line(self.tty, &self.line());
        self.printed = true;
    }

    /// Ends the live line so the summary starts on a fresh line.
    pub fn finish_line(&mut self) {
        if self.printed && self.tty {
            eprintln!();
        }
    }
}

/// One swap the launch did or refused.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapRecord {
    pub role: String,
    /// `controller#0 real (lqr)`.
    pub from: String,
    pub to: String,
    /// The launch file's `at_s`, for a scheduled swap.
    pub scheduled_at_s: Option<f64>,
    /// Simulated time when it was asked for (scheduled: when the launcher began it).
    pub requested_at_s: f64,
    /// The first cycle of the new instance.
    pub switch_cycle: Option<u64>,
    /// Request → the new instance ready, ms (wall clock).
    pub ready_ms: Option<f64>,
    /// Request → the switch cycle, ms (realtime; in lockstep `ready_ms` is how long the loop
    /// stood still at the gate, and simulated time has no wall-clock switch moment).
    pub switch_ms: Option<f64>,
    /// |τ(k) − τ(k−1)| the motor output acted on at the switch cycle k, N·m.
    pub torque_step_nm: Option<f64>,
    /// The largest |Δτ| over the 20 cycles from k, N·m.
    pub max_torque_step_after_nm: Option<f64>,
    /// Whether the switch cycle's command reached the plant late (realtime).
    pub switch_cycle_late: Option<bool>,
    /// Why it was refused (nothing was changed).
    pub refused: Option<String>,
}

/// A component the launcher restarted.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartRecord {
    pub role: String,
    pub dead: String,
    /// How the dead one exited.
    pub exit: String,
    pub new: String,
    /// Simulated time the death was noticed, s.
    pub at_s: f64,
    /// From noticing the death to the new instance being active, ms.
    pub downtime_ms: f64,
    /// Last command → 0 V at the motors when it died, control periods (the motor output's
    /// watchdog record; none when commands did not stop, as for a sensor the estimator
    /// bridged).
    #[serde(default)]
    pub zero_volts_after_periods: Option<f64>,
}

/// A source nobody made active whose samples consumers ignored.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntruderSummary {
    pub source: String,
    pub samples: u64,
    pub seen_by: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentSummary {
    pub role: String,
    pub instance: u32,
    pub source: String,
    pub implementation: String,
    /// Exit status, e.g. "exit status: 0".
    pub exit: String,
    /// Whether its final report arrived (the figures below are zero without it).
    pub reported: bool,
    pub cycles: u64,
    pub missed_deadlines: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    /// Latency of this component's outputs since the sensor reading.
    pub latency: LatencySummary,
    /// Cycles at which it became the active source (after a swap or restart).
    pub activations: Vec<u64>,
    /// Heap allocations after its first 1000 cycles, and the cycles they were counted over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_allocations: Option<twip_rt::allocations::SteadyAllocations>,
    /// Its `[ROLE.rt]` settings and what of them was in effect.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt: Option<twip_components::runtime::RtInEffect>,
    /// CPU time of its process, s (from its final report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// Where its cycle goes: wake-up, work, publish (a stage's; from its final report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_breakdown: Option<twip_components::runtime::CycleBreakdown>,
    /// An estimator's sensor faults and consistency (from its final report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<twip_components::estimator::EstimatorFigures>,
}

/// The end-of-run summary (also written as JSON with `--summary-json`). A figure whose source
/// report is missing (a component killed) is null, and `missing` says why.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    pub launch_file: String,
    pub outcome: Outcome,
    /// What the robot did, beside how the run ended: when it fell (|θ2| past the fall
    /// cut-off: the plant's truth in simulation, the first fall cut-off among the commands
    /// the motor output took on the robot), s.
    #[serde(default)]
    pub fell_at_s: Option<f64>,
    /// When the loop went safe (the estimator's sensor faults: every estimate since faulty,
    /// 0 N·m, 0 V), s, and on which channels.
    #[serde(default)]
    pub went_safe_at_s: Option<f64>,
    #[serde(default)]
    pub went_safe_channels: Vec<String>,
    /// When the heading loop's sign check fired (the robot turned far against the torque
    /// difference pushing it back: left and right crossed), s; it stopped turning and driving
    /// and kept balancing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_ran_away_at_s: Option<f64>,
    /// The launcher's exit code for this run (see [`Summary::exit_code`]).
    #[serde(default)]
    pub exit_code: u8,
    pub clock: String,
    pub rate_hz: f64,
    /// The robot itself ran, no simulator (`[plant] implementation = "real"`): the cycles are
    /// the sensor's, and no trajectory figures exist.
    #[serde(default)]
    pub on_robot: bool,
    /// The real sensor's encoders that never counted while the H-bridges were driven (a
    /// wiring fault, a disabled or wrong counter, a wheel that cannot turn).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub silent_encoders: Vec<String>,
    pub cycles: Option<u64>,
    pub sim_time_s: Option<f64>,
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: Option<f64>,
    pub max_abs_tilt_rad: Option<f64>,
    pub rms_tilt_rad: Option<f64>,
    pub max_abs_tilt_after_push_rad: Option<f64>,
    pub settle_time_s: Option<f64>,
    /// Largest commanded |τ| the loop acted on (the motor output's record of the active
    /// controller's commands; a standby instance's warm-up is not in it), N·m.
    pub max_abs_torque_nm: Option<f64>,
    pub max_abs_motor_torque_nm: Option<f64>,
    pub missed_deadlines: u64,
    pub late_commands: Option<u64>,
    pub overruns: Option<u64>,
    pub seq_gaps: u64,
    pub faults: u64,
    pub watchdog_trips: Option<u64>,
    /// How long the motors stayed driven after the last command before the watchdog's 0 V, in
    /// control periods (the motor output's own record, one per outage): p50 and max.
    pub watchdog_periods_p50: Option<f64>,
    pub watchdog_periods_max: Option<f64>,
    /// Trips whose 0 V came later than `watchdog_periods` after the last command (the motor
    /// output itself was held up, as by the hypervisor on a loaded VM).
    pub watchdog_trips_late: Option<u64>,
    /// The motor output's driver and what it did (duty writes of the H-bridges).
    #[serde(default)]
    pub motor_driver: Option<twip_components::motor::MotorDriverFigures>,
    /// Fall cut-offs among the commands the loop acted on.
    pub disarm_events: Option<u64>,
    /// Sensor reading → motor voltage published.
    pub latency_sensor_to_motor: Option<LatencySummary>,
    /// |Δτ| per cycle the motor output acted on, outside swaps and restarts, N·m: p50, p99,
    /// max (what a swap's torque step compares with).
    pub torque_steps_nm: Option<[f64; 3]>,
    pub trajectory_digest: Option<String>,
    /// Where the simulated robot ended, m from its start (the wheels' rolling distance).
    #[serde(default)]
    pub final_position_m: Option<f64>,
    /// Driving (a launch with a set-point): the controllers' dead-man stops and speeds.
    #[serde(default)]
    pub drive: Option<twip_components::controller::DriveFigures>,
    /// Driving: how well the robot followed its reference, and where it went.
    #[serde(default)]
    pub tracking: Option<drive::DriveTracking>,
    /// The controllers' pick-up check: pick-ups and the margin of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick_up: Option<twip_components::controller::PickUpFigures>,
    /// A plant that turns: its path over the ground (top view).
    #[serde(default)]
    pub path: Option<twip_components::plant::TurningReport>,
    /// The scripted set-point's plan over the same time, as given (unshaped), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_path_m: Option<Vec<[f64; 2]>>,
    /// The set-point's figures, every instance summed (commands published; for the relay of
    /// `twip teleop`, commands received from outside and link losses).
    #[serde(default)]
    pub setpoint: Option<twip_components::setpoint::SetpointFigures>,
    /// Recovery from every push that has ended.
    pub pushes: Vec<twip_components::plant::PushRecovery>,
    /// Samples of sources nobody made active (a component started by hand), ignored.
    pub intruders: Vec<IntruderSummary>,
    pub swaps: Vec<SwapRecord>,
    pub restarts: Vec<RestartRecord>,
    /// Figures that could not be reported, and why.
    pub missing: Vec<String>,
    pub components: Vec<ComponentSummary>,
}

impl Summary {
    /// One line: each stage's p50 wake-up (the hop into it), work and publish, and the
    /// biggest share named (None without breakdowns).
    pub fn cycle_breakdown_line(&self) -> Option<String> {
        let mut parts = vec![];
        let mut biggest: Option<(u64, String)> = None;
        for role in ["sensor", "estimator", "controller", "motor"] {
            let Some((c, b)) = self
                .components
                .iter()
                .filter_map(|c| Some((c, c.cycle_breakdown?)))
                .filter(|(c, _)| c.role == role)
                .max_by_key(|(_, b)| b.work.count)
            else {
                continue;
            };
            parts.push(format!(
                "{} {} / {} / {}",
                c.role,
                fmt_ns(b.wake.p50_ns),
                fmt_ns(b.work.p50_ns),
                fmt_ns(b.publish.p50_ns)
            ));
            for (what, v) in [
                ("wake-up into", b.wake.p50_ns),
                ("work of", b.work.p50_ns),
                ("publish of", b.publish.p50_ns),
            ] {
                if biggest.as_ref().is_none_or(|(m, _)| v > *m) {
                    biggest = Some((v, format!("{what} the {}", c.role)));
                }
            }
        }
        let (_, name) = biggest?;
        Some(format!(
            "  cycle     p50 wake-up / work / publish: {}; the biggest: {name}",
            parts.join(", ")
        ))
    }

    pub fn build(
        plan: &Plan,
        outcome: Outcome,
        wall: Duration,
        finals: &[(Role, u32, FinalReport)],
        instances: &[(Role, u32, String, Option<ExitStatus>)],
        mut swaps: Vec<SwapRecord>,
        restarts: Vec<RestartRecord>,
    ) -> Summary {
        let of_role = |r: Role| finals.iter().filter(move |f| f.0 == r).map(|f| &f.2);
        let exit_of = |r: Role, i: u32| {
            instances
                .iter()
                .find(|x| x.0 == r && x.1 == i)
                .and_then(|x| x.3)
                .map(|e| e.to_string())
                .unwrap_or_else(|| "not started".into())
        };
        let mut outcome = outcome;
        let (components, mut missing) = component_summaries(plan, finals, instances);
        // A run that ended normally but lost a built-in component's report failed: its
        // figures would be silently missing.
        if matches!(outcome, Outcome::Completed | Outcome::Interrupted)
            && let Some(m) = missing.first()
            && instances
                .iter()
                .all(|i| i.3.is_some_and(|e| e.success()) || i.3.is_none())
        {
            outcome = Outcome::Failed(m.to_string());
        }
        let plant_report = of_role(Role::Plant)
            .find_map(|f| f.figures_as::<twip_components::plant::PlantFigures>())
            .map(|f| f.plant);
        if plan.has_role(Role::Plant) && plant_report.is_none() {
            missing.push(format!(
                "trajectory figures: the plant's report is missing ({})",
                exit_of(Role::Plant, 0)
            ));
        }
        let motor = of_role(Role::Motor).next();
        let motor_figures: Option<twip_components::motor::MotorFigures> =
            motor.and_then(|m| m.figures_as());
        let mf = motor_figures.as_ref();
        if motor.is_none() {
            missing.push(format!(
                "latency, watchdog trips and source changes: the motor output's report is missing ({})",
                exit_of(Role::Motor, 0)
            ));
        }
        // The loop's torque figures are what the motor output acted on: the active
        // controller's commands only (a swap's or restart's standby instance warms up on the
        // live inputs, and its commands reach nobody).
        let max_torque = mf.map(|m| m.max_abs_torque_taken_nm);
        let disarm_events = mf.map(|m| m.fall_cutoffs);
        let intruders = merge_intruders(finals);
        annotate_swaps(
            &mut swaps,
            plan,
            motor_figures.as_ref(),
            plant_report.as_ref(),
        );
        let mut restarts = restarts;
        annotate_restarts(&mut restarts, plan, motor_figures.as_ref());
        let sum = |f: fn(&FinalReport) -> u64| finals.iter().map(|(_, _, r)| f(r)).sum::<u64>();
        let wall_s = wall.as_secs_f64();
        let p = plant_report.as_ref();
        let period = plan.period_s();
        // Fallen: the plant's truth where a simulator closes the loop, else (on the robot, or
        // a real sensor beside a simulator nobody controls) the first fall cut-off the motor
        // output acted on.
        let sensor = &plan.launch.sensor;
        let plant_in_loop = sensor.implementation != twip_components::plan::Implementation::Real
            || sensor.executable.is_some()
            || plan.launch.plant.emulate_devices;
        let fell_at_s = match p.filter(|_| plant_in_loop) {
            Some(p) => p.fell_at_s,
            None => motor_figures
                .as_ref()
                .and_then(|m| m.first_fall_cutoff_cycle)
                .map(|k| k as f64 * period),
        };
        let (went_safe_at_s, went_safe_channels) = went_safe(finals, period);
        let (drive, tracking, path, planned_path_m) =
            drive::figures(plan, p, of_role(Role::Controller));
        let ran_away = drive.as_ref().and_then(|d| d.heading_runaway_at_s);
        let exit_code = exit_code_of(&outcome, fell_at_s, went_safe_at_s, ran_away);
        Summary {
            launch_file: plan.launch_file.clone(),
            outcome,
            fell_at_s,
            went_safe_at_s,
            went_safe_channels,
            heading_ran_away_at_s: ran_away,
            exit_code,
            clock: plan.clock().name().into(),
            rate_hz: plan.launch.run.rate_hz,
            on_robot: !plan.has_role(Role::Plant),
            silent_encoders: silent_encoders(mf, of_role(Role::Sensor)),
            cycles: p
                .map(|p| p.steps)
                .or_else(|| of_role(Role::Sensor).map(|r| r.cycles).max()),
            sim_time_s: p.map(|p| p.sim_time_s),
            wall_time_s: wall_s,
            real_time_factor: p.filter(|_| wall_s > 0.0).map(|p| p.sim_time_s / wall_s),
            max_abs_tilt_rad: p.map(|p| p.max_abs_tilt_rad),
            rms_tilt_rad: p.map(|p| p.rms_tilt_rad),
            max_abs_tilt_after_push_rad: p.and_then(|p| p.max_abs_tilt_after_push_rad),
            settle_time_s: p.and_then(|p| p.settle_time_s),
            max_abs_torque_nm: max_torque,
            max_abs_motor_torque_nm: p.map(|p| p.max_abs_motor_torque_nm),
            missed_deadlines: sum(|r| r.missed_deadlines),
            late_commands: p.map(|p| p.late_commands),
            overruns: p.map(|p| p.overruns),
            seq_gaps: sum(|r| r.seq_gaps),
            faults: sum(|r| r.faults),
            watchdog_trips: mf.map(|m| m.watchdog_trips),
            watchdog_periods_p50: mf.and_then(|m| m.watchdog_periods).map(|w| w.p50),
            watchdog_periods_max: mf.and_then(|m| m.watchdog_periods).map(|w| w.max),
            watchdog_trips_late: mf.map(|m| m.watchdog_periods.map(|w| w.late).unwrap_or(0)),
            motor_driver: mf.map(|m| m.motor_driver.clone()),
            disarm_events,
            pick_up: drive::pick_up_figures(of_role(Role::Controller)),
            latency_sensor_to_motor: motor.map(|f| f.latency),
            torque_steps_nm: mf.map(|m| m.torque_steps_nm),
            trajectory_digest: p.map(|p| p.trajectory_digest.clone()),
            final_position_m: p.map(|p| p.final_position_m),
            drive,
            tracking,
            path,
            planned_path_m,
            setpoint: drive::setpoint_figures(of_role(Role::Setpoint)),
            pushes: p.map(|p| p.pushes.clone()).unwrap_or_default(),
            intruders,
            swaps,
            restarts,
            missing,
            components,
        }
    }

    /// Per estimator instance: its consistency, its sensor faults, and whether it went safe.
    pub fn estimator_lines(&self) -> Vec<String> {
        let period = 1.0 / self.rate_hz;
        self.components
            .iter()
            .filter_map(|c| c.estimator.as_ref().map(|e| (c, e)))
            .map(|(c, e)| {
                let mut parts = vec![];
                if let (Some(nis), Some(within)) = (e.nis_per_measurement, e.nis_within_95) {
                    parts.push(format!(
                        "NIS per measurement {nis:.2} (≈ 1 if consistent), {:.0} % within its χ² 95 % bound",
                        100.0 * within
                    ));
                }
                if e.faulty_readings.is_empty() {
                    parts.push("no sensor faults".into());
                } else {
                    parts.push(format!(
                        "faulty readings: {}",
                        e.faulty_readings
                            .iter()
                            .map(|(ch, n)| format!("{ch} {n}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                }
                if let Some(k) = e.went_safe_at_cycle {
                    parts.push(format!(
                        "WENT SAFE at {:.3} s ({} failing): every estimate since is faulty, 0 N·m, 0 V",
                        k as f64 * period,
                        e.went_safe_channels.join(", ")
                    ));
                }
                format!("  estimator {} {}: {}", c.source, e.kind, parts.join("; "))
            })
            .collect()
    }

    /// The run ended well: it completed or was stopped, the robot stayed up and the loop
    /// never went safe.
    pub fn ok(&self) -> bool {
        self.exit_code == 0
    }

    /// How the run ended, for its first line, its first word the exit code's: `completed`,
    /// `stopped`, `FAILED: why` (and what the robot did before it), or what happened to the
    /// robot in order (`FELL at 3.052 s …, then WENT SAFE at …, then run completed`).
    pub fn outcome_words(&self) -> String {
        let end = match &self.outcome {
            Outcome::Completed => "completed".to_string(),
            Outcome::Interrupted => "stopped".to_string(),
            Outcome::Failed(why) => format!("FAILED: {why}"),
        };
        // What happened to the robot, in the order it happened.
        let mut events: Vec<(f64, String)> = vec![];
        if let Some(t) = self.fell_at_s {
            events.push((t, format!("FELL at {t:.3} s (|θ2| past the fall cut-off)")));
        }
        if let Some(t) = self.went_safe_at_s {
            events.push((
                t,
                format!(
                    "WENT SAFE at {t:.3} s ({} failing: every estimate since faulty, 0 V)",
                    self.went_safe_channels.join(", ")
                ),
            ));
        }
        if let Some(t) = self.heading_ran_away_at_s {
            events.push((
                t,
                format!(
                    "HEADING RAN AWAY at {t:.3} s (left and right crossed, or a wheel blocked: it stopped turning and driving, and balanced on)"
                ),
            ));
        }
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        let words: Vec<String> = events.into_iter().map(|(_, w)| w).collect();
        let how = match (&self.outcome, words.is_empty()) {
            (_, true) => end,
            // The first word names the exit code: a failure outranks what the robot did.
            (Outcome::Failed(_), false) => format!("{end}; before it: {}", words.join(", then ")),
            _ => format!("{}, then run {end}", words.join(", then ")),
        };
        format!("{how} (exit {})", self.exit_code)
    }

    pub fn print(&self) {
        let how = self.outcome_words();
        let na = || "n/a".to_string();
        if self.on_robot {
            let cycles = self.cycles.unwrap_or(0);
            println!(
                "twip: {how}: {:.2} s on the robot ({cycles} cycles at {} Hz), {:.2} s wall",
                cycles as f64 / self.rate_hz,
                self.rate_hz,
                self.wall_time_s,
            );
        } else {
            println!(
                "twip: {how}: {} simulated in {:.2} s wall ({}), {} clock at {} Hz",
                self.sim_time_s
                    .map(|t| format!("{t:.3} s"))
                    .unwrap_or_else(na),
                self.wall_time_s,
                self.real_time_factor
                    .map(|f| format!("{f:.1}× real time"))
                    .unwrap_or_else(na),
                self.clock,
                self.rate_hz
            );
        }
        if let (Some(max), Some(rms)) = (self.max_abs_tilt_rad, self.rms_tilt_rad) {
            println!("  tilt      max |θ2| {max:.4} rad   RMS {rms:.4} rad");
        }
        for p in &self.pushes {
            let settle = match p.settle_time_s {
                Some(s) => format!("settled in {s:.2} s"),
                None => "did not settle".into(),
            };
            println!(
                "  push      at {:.2} s: max |θ2| {:.4} rad, {settle}",
                p.at_s, p.max_abs_tilt_rad
            );
        }
        self.print_drive();
        let opt = |v: Option<f64>, d: usize| v.map(|v| format!("{v:.d$}")).unwrap_or_else(na);
        println!(
            "  torque    max |τ| commanded {} N·m   at the wheels {} N·m   fall cut-offs {}",
            opt(self.max_abs_torque_nm, 3),
            opt(self.max_abs_motor_torque_nm, 3),
            self.disarm_events.map(|d| d.to_string()).unwrap_or_else(na)
        );
        if let Some(p) = self.pick_up.filter(|p| p.events > 0) {
            let first = p
                .first_at_s
                .map(|t| format!(", first at {t:.2} s"))
                .unwrap_or_default();
            println!(
                "  picked up {} time(s){first}: the wheels spun free under a still, upright body; 0 V until the wheels were still and the body upright for {} s (still held then, it races them again and is found again)",
                p.events,
                twip_components::controller::PICKUP_REARM_S
            );
        }
        let optu = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_else(na);
        println!(
            "  cycles    {}   missed deadlines {}   late commands {}   overruns {}   seq gaps {}   faults {}   watchdog trips {}",
            optu(self.cycles),
            self.missed_deadlines,
            optu(self.late_commands),
            optu(self.overruns),
            self.seq_gaps,
            self.faults,
            optu(self.watchdog_trips)
        );
        for e in &self.silent_encoders {
            println!(
                "  WARNING   encoder {e} never counted while the motors were driven: is it wired (A/B), its counter's function quadrature, the wheel free to turn?"
            );
        }
        self.print_motors();
        self.print_rt_and_heap();
        self.print_latency();
        self.print_swaps();
        self.print_events();
    }

    /// The real motor driver's writes and the supply it measured.
    fn print_motors(&self) {
        if let Some(d) = self.motor_driver.as_ref().filter(|d| d.driver != "mock") {
            println!(
                "  motors    driver {}{}: {} duty writes, largest duty {} ns, {} driver errors",
                d.driver,
                if d.dry_run {
                    " (dry run: nothing written)"
                } else {
                    ""
                },
                d.duty_writes,
                d.max_duty_ns,
                d.errors
            );
            if let Some((lo, hi)) = d.supply_v {
                println!(
                    "  supply    measured {lo:.2}–{hi:.2} V   readings not trusted {}",
                    d.supply_faults
                );
            } else if d.supply_faults > 0 {
                println!(
                    "  supply    no trusted reading ({} tried): the duties used supply_v",
                    d.supply_faults
                );
            }
        }
    }

    /// Each instance's real-time settings and steady-state allocations.
    fn print_rt_and_heap(&self) {
        let rt: Vec<String> = self
            .components
            .iter()
            .filter_map(|c| Some(format!("{} {}", c.source, c.rt?.describe())))
            .collect();
        if !rt.is_empty() {
            println!("  rt        {}", rt.join("; "));
        }
        let heap: Vec<String> = self
            .components
            .iter()
            .filter_map(|c| {
                let a = c.steady_allocations.filter(|a| a.cycles > 0)?;
                Some(format!(
                    "{} {:.2}",
                    c.source,
                    a.allocations as f64 / a.cycles as f64
                ))
            })
            .collect();
        if !heap.is_empty() {
            println!(
                "  heap      allocations per cycle after the first 1000: {}",
                heap.join(", ")
            );
        }
    }

    /// Sensor-to-motor latency, per stage and where a cycle's time goes; the estimators.
    fn print_latency(&self) {
        if let Some(l) = &self.latency_sensor_to_motor {
            println!(
                "  latency   sensor→motor p50 {}  p99 {}  p99.9 {}  max {}  (n = {})",
                fmt_ns(l.p50_ns),
                fmt_ns(l.p99_ns),
                fmt_ns(l.p999_ns),
                fmt_ns(l.max_ns),
                l.count
            );
        }
        // Pipeline order: sensor → estimator → controller → motor (per role the instance that
        // ran longest).
        let mut stages: Vec<String> = vec![];
        for role in ["sensor", "estimator", "controller", "motor"] {
            if let Some(c) = self
                .components
                .iter()
                .filter(|c| c.role == role && c.latency.count > 0)
                .max_by_key(|c| c.latency.count)
            {
                stages.push(format!("{} {}", c.role, fmt_ns(c.latency.p50_ns)));
            }
        }
        if !stages.is_empty() {
            println!("  p50 since the reading, per stage: {}", stages.join(" → "));
        }
        if let Some(line) = self.cycle_breakdown_line() {
            println!("{line}");
        }
        for line in self.estimator_lines() {
            println!("{line}");
        }
    }

    /// Each swap: refused, or when it switched and the torque step it made.
    fn print_swaps(&self) {
        let na = || "n/a".to_string();
        let opt = |v: Option<f64>, d: usize| v.map(|v| format!("{v:.d$}")).unwrap_or_else(na);
        let optu = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_else(na);
        for sw in &self.swaps {
            match &sw.refused {
                Some(why) => println!("  swap      {} REFUSED: {why}", sw.role),
                None => println!(
                    "  swap      {} → {} at cycle {}: ready {} ms, {}{}{}",
                    sw.from,
                    sw.to,
                    optu(sw.switch_cycle),
                    opt(sw.ready_ms, 0),
                    match sw.switch_ms {
                        Some(ms) => format!("switched {ms:.0} ms after the request"),
                        None => "the loop held meanwhile".into(),
                    },
                    // Measured where the motor output watches the swapped role's output;
                    // a set-point's step is the controller's shaped reference, not a torque.
                    match (sw.torque_step_nm, sw.max_torque_step_after_nm) {
                        (None, None) => String::new(),
                        (step, max) => format!(
                            ", torque step {} N·m (max {} over 20 cycles)",
                            opt(step, 4),
                            opt(max, 4)
                        ),
                    },
                    match sw.switch_cycle_late {
                        Some(true) => ", switch cycle LATE",
                        Some(false) => ", switch cycle on time",
                        None => "",
                    }
                ),
            }
        }
    }

    /// Watchdog, steps, restarts, intruders, exits, what is missing, the digest.
    fn print_events(&self) {
        if let Some(late) = self.watchdog_trips_late.filter(|n| *n > 0) {
            println!(
                "  watchdog  {late} of its trips put 0 V later than the watchdog's periods after the last command (max {:.2} periods): the motor output was held up",
                self.watchdog_periods_max.unwrap_or(f64::NAN)
            );
        }
        if !self.swaps.is_empty()
            && let Some([p50, p99, max]) = self.torque_steps_nm
        {
            println!(
                "  steps     |Δτ| per cycle otherwise: p50 {p50:.4}  p99 {p99:.4}  max {max:.4} N·m"
            );
        }
        for r in &self.restarts {
            println!(
                "  restart   {} ({}) → {} at {:.2} s, {:.0} ms without it{}",
                r.dead,
                r.exit,
                r.new,
                r.at_s,
                r.downtime_ms,
                r.zero_volts_after_periods
                    .map(|p| format!(", 0 V {p:.2} periods after its last command"))
                    .unwrap_or_default()
            );
        }
        for i in &self.intruders {
            println!(
                "  INTRUDER  {}: {} samples ignored by {} (nobody made it active: started by hand?)",
                i.source,
                i.samples,
                i.seen_by.join(", ")
            );
        }
        for c in &self.components {
            if c.exit != "exit status: 0" {
                println!("  {} ended with {}", c.source, c.exit);
            }
        }
        for m in &self.missing {
            println!("  missing   {m}");
        }
        if let Some(d) = self.trajectory_digest.as_ref().filter(|d| !d.is_empty()) {
            println!("  trajectory digest {d}");
        }
    }
}

/// Each restart's outage: the long one nearest the death (its cycle is the launcher's
/// estimate, from 10 Hz status samples).
fn annotate_restarts(
    restarts: &mut [RestartRecord],
    plan: &Plan,
    motor_figures: Option<&twip_components::motor::MotorFigures>,
) {
    if let Some(m) = motor_figures {
        let period = plan.period_s();
        for r in restarts.iter_mut() {
            // The outage the death caused: the long one nearest the death (its cycle is
            // the launcher's estimate, from 10 Hz status samples).
            let k = (r.at_s / period).round() as i64;
            r.zero_volts_after_periods = m
                .long_outages
                .iter()
                .min_by_key(|o| (o.last_cycle as i64 - k).abs())
                .filter(|o| (o.last_cycle as i64 - k).abs() <= (1.0 / period) as i64)
                .map(|o| o.zero_volts_after_periods);
        }
    }
}

/// Exit codes of `twip launch` (the README's table "Exit codes"): 0 the run completed or was
/// stopped with the robot up, the loop never safe and the heading loop never run away; 1 it
/// failed (a component died beyond its supervision, a report or the motor output was lost);
/// 3 the robot fell; 4 the loop went safe (sensor faults: 0 V from then on); 5 the heading
/// loop ran away (left and right crossed: no more turning or driving). A failure outranks the
/// others; of the rest, the first names the code (a fall saturates the gyro, and the loop then
/// goes safe; a loop gone safe puts 0 V on the motors, and the robot then falls). 2 is bad
/// input: nothing started.
pub fn exit_code_of(
    outcome: &Outcome,
    fell_at_s: Option<f64>,
    went_safe_at_s: Option<f64>,
    heading_ran_away_at_s: Option<f64>,
) -> u8 {
    if let Outcome::Failed(_) = outcome {
        return EXIT_FAILED;
    }
    // The first of what happened to the robot names the code; a fall at the same instant
    // as another wins (it is listed first).
    [
        (fell_at_s, EXIT_FELL),
        (went_safe_at_s, EXIT_WENT_SAFE),
        (heading_ran_away_at_s, EXIT_HEADING_RAN_AWAY),
    ]
    .into_iter()
    .filter_map(|(t, code)| t.map(|t| (t, code)))
    .min_by(|a, b| a.0.total_cmp(&b.0))
    .map_or(0, |(_, code)| code)
}

pub const EXIT_FAILED: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;
pub const EXIT_FELL: u8 = 3;
pub const EXIT_WENT_SAFE: u8 = 4;
pub const EXIT_HEADING_RAN_AWAY: u8 = 5;

/// Finds the service name of a topic id in the registry.
struct TopicName<'a>(u32, &'a mut Option<&'static str>);

impl twip_interfaces::TopicVisitor for TopicName<'_> {
    fn visit<T: twip_interfaces::WireSample>(&mut self, t: twip_interfaces::Topic<T>) {
        if t.id == self.0 {
            *self.1 = Some(t.name);
        }
    }
}

/// One summary per instance, and the built-in instances whose final report is missing.
fn component_summaries(
    plan: &Plan,
    finals: &[(Role, u32, FinalReport)],
    instances: &[(Role, u32, String, Option<ExitStatus>)],
) -> (Vec<ComponentSummary>, Vec<String>) {
    let mut missing = vec![];
    let mut components = vec![];
    for &(role, instance, ref describe, exit) in instances {
        let report = finals
            .iter()
            .find(|f| f.0 == role && f.1 == instance)
            .map(|f| &f.2);
        let exit_s = exit
            .map(|e| e.to_string())
            .unwrap_or_else(|| "not started".into());
        if report.is_none() && exit.is_some() && plan.section(role).executable().is_none() {
            missing.push(format!(
                "{}: no final report ({exit_s})",
                twip_interfaces::source_name(role.source_id(instance))
            ));
        }
        let f = report.cloned().unwrap_or_default();
        let estimator = f
            .figures_as::<twip_components::estimator::EstimatorReport>()
            .map(|e| e.estimator);
        components.push(ComponentSummary {
            role: role.name().into(),
            instance,
            source: twip_interfaces::source_name(role.source_id(instance)),
            implementation: describe.clone(),
            exit: exit_s,
            reported: report.is_some(),
            cycles: f.cycles,
            missed_deadlines: f.missed_deadlines,
            seq_gaps: f.seq_gaps,
            faults: f.faults,
            latency: f.latency,
            activations: f.activations,
            steady_allocations: f.steady_allocations,
            rt: f.rt,
            cpu_s: f.cpu_s,
            cycle_breakdown: f.cycle_breakdown,
            estimator,
        });
    }
    (components, missing)
}

/// Every consumer's intruders, one entry per intruding source with who saw it.
fn merge_intruders(finals: &[(Role, u32, FinalReport)]) -> Vec<IntruderSummary> {
    let mut intruders: Vec<IntruderSummary> = vec![];
    for (role, instance, f) in finals {
        for i in &f.intruders {
            let by = twip_interfaces::source_name(role.source_id(*instance));
            match intruders.iter_mut().find(|x| x.source == i.source) {
                Some(x) => {
                    x.samples += i.samples;
                    x.seen_by.push(by);
                }
                None => intruders.push(IntruderSummary {
                    source: i.source.clone(),
                    samples: i.samples,
                    seen_by: vec![by],
                }),
            }
        }
    }
    intruders
}

/// What the motor output and the plant saw at each switch.
fn annotate_swaps(
    swaps: &mut [SwapRecord],
    plan: &Plan,
    motor_figures: Option<&twip_components::motor::MotorFigures>,
    plant_report: Option<&twip_components::plant::PlantReport>,
) {
    for sw in swaps.iter_mut() {
        let Some(k) = sw.switch_cycle else { continue };
        let topic = Role::from_name(&sw.role)
            .map(|r| twip_interfaces::graph::output(r).id)
            .and_then(|id| {
                let mut name = None;
                twip_interfaces::for_each_topic(&mut TopicName(id, &mut name));
                name
            });
        if let Some(c) = motor_figures.and_then(|m| {
            m.switch_steps
                .iter()
                .find(|c| Some(c.topic.as_str()) == topic && c.cycle == k)
        }) {
            sw.torque_step_nm = c.step_nm;
            sw.max_torque_step_after_nm = Some(c.max_step_nm);
        }
        if let Some(p) = plant_report
            && plan.clock() == Clock::Realtime
        {
            sw.switch_cycle_late = Some(p.late_cycles.contains(&k));
        }
    }
}

/// When an estimator went safe, and on which channels: an instance whose safe state reached
/// the loop, i.e. while it was the active one (from the start for instance 0, else from its
/// activation, until another instance took over). A swap's standby that went safe in its
/// warm-up and was never switched to drove nothing.
fn went_safe(finals: &[(Role, u32, FinalReport)], period: f64) -> (Option<f64>, Vec<String>) {
    let estimators: Vec<(u32, &FinalReport)> = finals
        .iter()
        .filter(|f| f.0 == Role::Estimator)
        .map(|f| (f.1, &f.2))
        .collect();
    let active_from = |instance: u32, r: &FinalReport| -> Option<u64> {
        if instance == 0 {
            Some(0)
        } else {
            r.activations.first().copied()
        }
    };
    let safe = estimators
        .iter()
        .filter_map(|&(instance, r)| {
            let e = r
                .figures_as::<twip_components::estimator::EstimatorReport>()?
                .estimator;
            let from = active_from(instance, r)?;
            let until = estimators
                .iter()
                .filter_map(|&(i, o)| active_from(i, o).filter(|&k| k > from))
                .min()
                .unwrap_or(u64::MAX);
            let k = e.went_safe_at_cycle?.max(from);
            (k < until).then(|| (k, e.went_safe_channels.clone()))
        })
        .min_by_key(|(k, _)| *k);
    match safe {
        Some((k, ch)) => (Some(k as f64 * period), ch),
        None => (None, vec![]),
    }
}

/// Encoders that never counted while a real driver drove the motors (none with the mock or a
/// dry run: nothing turned).
fn silent_encoders<'a>(
    motor: Option<&twip_components::motor::MotorFigures>,
    sensors: impl Iterator<Item = &'a FinalReport>,
) -> Vec<String> {
    match motor.map(|m| &m.motor_driver) {
        Some(d) if d.driver != "mock" && !d.dry_run && d.max_duty_ns > 0 => sensors
            .filter_map(|r| r.figures_as::<twip_components::sensor::SensorFigures>())
            .flat_map(|s| s.encoders)
            .filter(|(_, counted)| !counted)
            .map(|(name, _)| name)
            .collect(),
        _ => vec![],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_of_what_happened_to_the_robot_names_the_exit_code() {
        let done = Outcome::Completed;
        assert_eq!(exit_code_of(&done, None, None, None), 0);
        assert_eq!(
            exit_code_of(&done, Some(2.0), Some(1.0), None),
            EXIT_WENT_SAFE
        );
        assert_eq!(exit_code_of(&done, Some(1.0), Some(1.0), None), EXIT_FELL);
        assert_eq!(
            exit_code_of(&done, Some(3.0), None, Some(1.5)),
            EXIT_HEADING_RAN_AWAY
        );
        assert_eq!(exit_code_of(&done, Some(1.0), None, Some(1.5)), EXIT_FELL);
        let failed = Outcome::Failed("the motor output died".into());
        assert_eq!(
            exit_code_of(&failed, Some(1.0), None, Some(0.5)),
            EXIT_FAILED
        );
    }
}
