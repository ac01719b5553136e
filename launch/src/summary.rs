//! The live status line and the end-of-run summary.

use serde::Serialize;
use std::io::{IsTerminal, Write};
use std::process::ExitStatus;
use std::time::{Duration, Instant};
use twip_components::latency::LatencySummary;
use twip_components::plan::Plan;
use twip_components::runtime::FinalReport;
use twip_interfaces::{ComponentStatus, Role};

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    latest: [Option<ComponentStatus>; 7],
    enabled: bool,
    tty: bool,
    last_render: Option<Instant>,
    rate_hz: f64,
    prev_plant: Option<(u64, u64)>,
    printed: bool,
}

impl LiveStatus {
    pub fn new(_plan: &Plan, enabled: bool) -> Self {
        LiveStatus {
            latest: [None; 7],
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
        }
        if let Some(c) = get(Role::Controller) {
            parts.push(format!("torque {:+.3} N·m", c.torque_nm));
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
        let line = self.line();
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{line}");
        } else {
            let _ = writeln!(err, "{line}");
        }
        let _ = err.flush();
        self.printed = true;
    }

    /// Ends the live line so the summary starts on a fresh line.
    pub fn finish_line(&mut self) {
        if self.printed && self.tty {
            eprintln!();
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ComponentSummary {
    pub role: String,
    /// Exit status, e.g. "exit status: 0".
    pub exit: String,
    pub cycles: u64,
    pub missed_deadlines: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    /// Latency of this component's outputs since the sensor reading.
    pub latency: LatencySummary,
}

/// The end-of-run summary (also written as JSON with `--summary-json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub launch_file: String,
    pub outcome: Outcome,
    pub clock: String,
    pub rate_hz: f64,
    pub cycles: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
    pub max_abs_tilt_rad: f64,
    pub rms_tilt_rad: f64,
    pub max_abs_tilt_after_push_rad: Option<f64>,
    pub settle_time_s: Option<f64>,
    /// Largest commanded |τ|, N·m.
    pub max_abs_torque_nm: f64,
    pub max_abs_motor_torque_nm: f64,
    pub missed_deadlines: u64,
    pub late_commands: u64,
    pub overruns: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    pub watchdog_trips: u64,
    pub disarm_events: u64,
    /// Sensor reading → motor voltage published.
    pub latency_sensor_to_motor: LatencySummary,
    pub trajectory_digest: String,
    /// Recovery from every push that has ended.
    pub pushes: Vec<twip_components::runtime::PushRecovery>,
    pub components: Vec<ComponentSummary>,
}

impl Summary {
    pub fn build(
        plan: &Plan,
        outcome: Outcome,
        wall: Duration,
        finals: &[(Role, FinalReport)],
        exits: &[(Role, Option<ExitStatus>)],
    ) -> Summary {
        let get = |r: Role| finals.iter().find(|(role, _)| *role == r).map(|(_, f)| f);
        let plant = get(Role::Plant)
            .and_then(|f| f.plant.clone())
            .unwrap_or_default();
        let mut outcome = outcome;
        let mut components = vec![];
        for role in Role::START_ORDER {
            if !plan.has_role(role) {
                continue;
            }
            let exit = exits
                .iter()
                .find(|(r, _)| *r == role)
                .and_then(|(_, e)| *e)
                .map(|e| e.to_string())
                .unwrap_or_else(|| "not started".into());
            let f = get(role).cloned().unwrap_or_default();
            if matches!(outcome, Outcome::Completed | Outcome::Interrupted)
                && exit != "not started"
                && get(role).is_none()
                && plan.section(role).executable().is_none()
            {
                outcome = Outcome::Failed(format!(
                    "{} ended without its final report ({exit})",
                    role.name()
                ));
            }
            components.push(ComponentSummary {
                role: role.name().into(),
                exit,
                cycles: f.cycles,
                missed_deadlines: f.missed_deadlines,
                seq_gaps: f.seq_gaps,
                faults: f.faults,
                latency: f.latency,
            });
        }
        let sum = |f: fn(&FinalReport) -> u64| finals.iter().map(|(_, r)| f(r)).sum::<u64>();
        let wall_s = wall.as_secs_f64();
        Summary {
            launch_file: plan.launch_file.clone(),
            outcome,
            clock: plan.clock().name().into(),
            rate_hz: plan.launch.run.rate_hz,
            cycles: plant.steps,
            sim_time_s: plant.sim_time_s,
            wall_time_s: wall_s,
            real_time_factor: if wall_s > 0.0 {
                plant.sim_time_s / wall_s
            } else {
                0.0
            },
            max_abs_tilt_rad: plant.max_abs_tilt_rad,
            rms_tilt_rad: plant.rms_tilt_rad,
            max_abs_tilt_after_push_rad: plant.max_abs_tilt_after_push_rad,
            settle_time_s: plant.settle_time_s,
            max_abs_torque_nm: get(Role::Controller)
                .and_then(|f| f.max_abs_torque_nm)
                .unwrap_or(0.0),
            max_abs_motor_torque_nm: plant.max_abs_motor_torque_nm,
            missed_deadlines: sum(|r| r.missed_deadlines),
            late_commands: plant.late_commands,
            overruns: plant.overruns,
            seq_gaps: sum(|r| r.seq_gaps),
            faults: sum(|r| r.faults),
            watchdog_trips: get(Role::Motor).and_then(|f| f.watchdog_trips).unwrap_or(0),
            disarm_events: get(Role::Controller)
                .and_then(|f| f.disarm_events)
                .unwrap_or(0),
            latency_sensor_to_motor: get(Role::Motor).map(|f| f.latency).unwrap_or_default(),
            trajectory_digest: plant.trajectory_digest,
            pushes: plant.pushes,
            components,
        }
    }

    pub fn ok(&self) -> bool {
        !matches!(self.outcome, Outcome::Failed(_))
    }

    pub fn print(&self) {
        let how = match &self.outcome {
            Outcome::Completed => "completed".to_string(),
            Outcome::Interrupted => "stopped".to_string(),
            Outcome::Failed(why) => format!("FAILED: {why}"),
        };
        println!(
            "twip: {how}: {:.3} s simulated in {:.2} s wall ({:.1}× real time), {} clock at {} Hz",
            self.sim_time_s, self.wall_time_s, self.real_time_factor, self.clock, self.rate_hz
        );
        println!(
            "  tilt      max |θ2| {:.4} rad   RMS {:.4} rad",
            self.max_abs_tilt_rad, self.rms_tilt_rad
        );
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
        println!(
            "  torque    max |τ| commanded {:.3} N·m   at the wheels {:.3} N·m   fall cut-offs {}",
            self.max_abs_torque_nm, self.max_abs_motor_torque_nm, self.disarm_events
        );
        println!(
            "  cycles    {}   missed deadlines {}   late commands {}   overruns {}   seq gaps {}   faults {}   watchdog trips {}",
            self.cycles,
            self.missed_deadlines,
            self.late_commands,
            self.overruns,
            self.seq_gaps,
            self.faults,
            self.watchdog_trips
        );
        let l = &self.latency_sensor_to_motor;
        println!(
            "  latency   sensor→motor p50 {}  p99 {}  p99.9 {}  max {}  (n = {})",
            fmt_ns(l.p50_ns),
            fmt_ns(l.p99_ns),
            fmt_ns(l.p999_ns),
            fmt_ns(l.max_ns),
            l.count
        );
        // Pipeline order: sensor → estimator → controller → motor.
        let stages: Vec<String> = self
            .components
            .iter()
            .rev()
            .filter(|c| c.latency.count > 0)
            .map(|c| format!("{} {}", c.role, fmt_ns(c.latency.p50_ns)))
            .collect();
        if !stages.is_empty() {
            println!("  p50 since the reading, per stage: {}", stages.join(" → "));
        }
        for c in &self.components {
            if !c.exit.ends_with("exit status: 0") && c.exit != "exit status: 0" {
                println!("  {} ended with {}", c.role, c.exit);
            }
        }
        if !self.trajectory_digest.is_empty() {
            println!("  trajectory digest {}", self.trajectory_digest);
        }
    }
}
