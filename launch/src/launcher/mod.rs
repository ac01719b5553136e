//! Spawns, supervises and stops the component processes of one launch, swaps them while the
//! loop runs, and answers `twip ps` and `twip swap`.
//!
//! The launcher is one event loop: it sleeps in a WaitSet on the status topic, the lifecycle
//! events (ready, the lockstep plant holding at its gate), the control requests and a pidfd
//! per child (readable when the child dies), with a timeout only for what it scheduled itself
//! (a restart's backoff, a start-up deadline). It never polls.
//!
//! It alone writes the arbitration board: which instance of each role the consumers act on.
//! - A **swap** is make before break: the new instance starts and warms up on the live inputs
//!   while the old one still drives; the board then names the new one from a cycle boundary in
//!   the future, so every consumer switches at the same cycle; the old one is stopped after it.
//!   In lockstep the plant holds at a gate while the new instance starts, so a scheduled swap
//!   happens at the same cycle with the same inputs on every run.
//! - A **restart** (policy `restart`) starts a new instance after the backoff once the old one
//!   died, removes the dead one's iceoryx2 resources, and makes the new one active at once.

mod child;
pub mod control;

use crate::stale;
use child::{Final, Proc};
use control::{ControlServer, Pending, Request, Response};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{ExitCode, ExitStatus};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use twip::summary::{LiveStatus, Outcome, RestartRecord, Summary, SwapRecord};
use twip_components::plan::{Clock, FailurePolicy, LaunchFile, Plan, SwapConfig};
use twip_components::runtime::{BoardWriter, open_event, open_pubsub};
use twip_interfaces::{
    ActiveSource, ComponentStatus, GATE_HOLD_EVENT, GATE_KEY, Role, WireSample, output_topic_id,
    source_name, split_source, topics,
};
use twip_model::Params;
use twip_rt::resources::iceoryx_config;

pub struct Options {
    pub duration: Option<f64>,
    /// Unmodelled effects for the plant and sensor simulators.
    pub effects: Option<PathBuf>,
    /// Record every cycle to this CSV run log.
    pub record: Option<PathBuf>,
    pub clock: Option<Clock>,
    pub summary_json: Option<PathBuf>,
    pub quiet: bool,
}

/// In realtime, the switch cycle of a swap is at least this far past the newest cycle the
/// launcher knows of when it writes the board, so that no consumer has passed it yet.
const SWITCH_MARGIN_S: f64 = 0.02;
/// A realtime scheduled swap starts its new instance this long before its warm-up begins.
const SCHEDULED_LEAD_S: f64 = 0.3;
/// A running built-in component publishes its status every 100 ms, waiting for input or not;
/// none for this long and it is hung: killed, and its policy applies.
const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the launcher asks iceoryx2 which of the launch's nodes are dead.
const LIVENESS_PERIOD: Duration = Duration::from_millis(500);

/// Reads, validates and resolves a launch file into a plan; nothing is started. Scheduled
/// swaps are applied one after the other here too, so a swap the launch file cannot do is
/// refused before anything starts.
pub fn resolve(
    file: &Path,
    duration: Option<f64>,
    clock: Option<Clock>,
    prefix: &str,
) -> Result<Plan, String> {
    let shown = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| {
        let hint = if file == Path::new("launch/desktop.toml") {
            " (the default launch file is relative to the repository root: run from there or name a file)"
        } else {
            ""
        };
        format!("{shown}: {e}{hint}")
    })?;
    let mut launch = LaunchFile::parse(&text, &shown).map_err(|e| e.to_string())?;
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!(
                "--duration must be a positive number of seconds, got {d}"
            ));
        }
        launch.run.duration_s = Some(d);
        launch.validate().map_err(|problems| {
            format!(
                "with --duration {d}: {}",
                twip_components::plan::Problem::report(&problems, &shown, None)
            )
        })?;
    }
    if let Some(c) = clock {
        launch.run.clock = c;
    }
    let base_dir = file
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."))
        .canonicalize()
        .map_err(|e| format!("{shown}: {e}"))?;
    let params = match &launch.run.params {
        Some(p) => Params::load(&base_dir.join(p)).map_err(|e| e.to_string())?,
        None => Params::thesis(),
    };
    let margin = launch.estimator.faults.rail_margin_v;
    if margin >= params.sensors.supply_v / 4.0 {
        return Err(format!(
            "{shown}: field `estimator.faults.rail_margin_v`: {margin} V would put every reading at a rail: it must be below a quarter of the sensors' supply ({} V, the parameter file's sensors.supply_v)",
            params.sensors.supply_v
        ));
    }
    let plan = Plan {
        launch_file: shown.clone(),
        base_dir,
        prefix: prefix.to_string(),
        launch,
        params,
        effects: Default::default(),
        run_dir: None,
    };
    for role in Role::START_ORDER {
        if !plan.has_role(role) {
            continue;
        }
        if let Some(exe) = plan.section(role).executable() {
            let path = plan.resolve_path(exe);
            if !path.is_file() {
                return Err(format!(
                    "{shown}: [{}] executable `{}` does not exist",
                    role.name(),
                    path.display()
                ));
            }
        }
    }
    twip_components::controller::preflight(&plan).map_err(|e| e.to_string())?;
    let mut current = plan.clone();
    for (i, sw) in plan.launch.swap.iter().enumerate() {
        current = current.with_swap(sw).map_err(|e| {
            format!(
                "{shown}: [[swap]] #{} ({} at {} s): {e}",
                i + 1,
                sw.role.name(),
                sw.at_s
            )
        })?;
    }
    Ok(plan)
}

/// A temporary directory of this launch (plans, launch info), removed on drop.
struct RunDir(PathBuf);

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn ipc_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> String {
    move |e| format!("{what}: {e:?}")
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Starting,
    Running,
    Stopping,
    Exited,
}

/// One component process of this launch.
struct Instance {
    role: Role,
    instance: u32,
    source: u32,
    describe: String,
    plan_path: PathBuf,
    proc: Proc,
    state: State,
    started: Instant,
    ready_at: Option<Instant>,
    /// The launcher stopped it (a swap's old instance, the end of the run).
    expected_exit: bool,
    stop_sent: Option<Instant>,
    status: Option<(ComponentStatus, Instant)>,
    rate_hz: f64,
    rate_ref: Option<(u64, u64)>,
    /// The board has named it the active source from a cycle the loop has passed (a swap's
    /// switch, a restart): active whatever its last status, which lags by up to 100 ms.
    switched: bool,
}

impl Instance {
    fn name(&self) -> String {
        source_name(self.source)
    }
}

/// What the launcher knows of one role.
struct Slot {
    /// The configuration new instances of this role start with (changed by swaps).
    plan: Plan,
    /// Index of the active instance.
    active: Option<usize>,
    next_instance: u32,
    restarts: u32,
    /// Restarted instances in a row that died before they became ready (a crash loop):
    /// each doubles the backoff.
    failed_starts: u32,
    restart_at: Option<Instant>,
    /// The instance a pending restart replaces: its source, when it died (wall and simulated
    /// time) and how.
    dead: Option<Dead>,
}

#[derive(Debug, Clone)]
struct Dead {
    source: u32,
    at: Instant,
    at_sim_s: f64,
    exit: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Purpose {
    Initial,
    Restart,
    Swap,
}

enum Phase {
    /// Lockstep: waiting for the plant to hold at the gate before the warm-up starts.
    WaitHold,
    /// The new instance is starting.
    Starting { new: usize },
    /// The board names the new instance from `switch_cycle` on; the loop has to pass it.
    Switching { new: usize, switch_cycle: u64 },
}

struct SwapJob {
    spec: SwapConfig,
    plan: Plan,
    old: usize,
    /// Index in the launch file's `[[swap]]` list, for a scheduled swap.
    scheduled: Option<usize>,
    /// The switch cycle a scheduled swap asks for.
    at_cycle: Option<u64>,
    warmup_cycles: u64,
    requested: Instant,
    requested_sim_s: f64,
    ready_after: Option<Duration>,
    switch_after: Option<Duration>,
    reply: Option<Pending>,
    phase: Phase,
}

/// The state of a running launch.
struct Launch {
    plan: Plan,
    run_dir: PathBuf,
    /// Owns every port below (kept for their lifetime).
    _node: Node<ipc::Service>,
    board: BoardWriter<ipc::Service>,
    status: Subscriber<ipc::Service, ComponentStatus, ()>,
    status_listener: Listener<ipc::Service>,
    lifecycle: Listener<ipc::Service>,
    control: ControlServer,
    waitset: WaitSet<ipc::Service>,
    instances: Vec<Instance>,
    slots: BTreeMap<Role, Slot>,
    pending_ready: Vec<(usize, Purpose, Instant)>,
    finals_tx: mpsc::Sender<Final>,
    live: LiveStatus,
    swap: Option<SwapJob>,
    swaps: Vec<SwapRecord>,
    restarts: Vec<RestartRecord>,
    next_scheduled: usize,
    /// Instances seen on the status topic that this launcher did not start (by hand).
    unmanaged: BTreeMap<u32, (ComponentStatus, Instant)>,
    plant_holding: bool,
    /// The run's duration is up: the plant ran to its end (or, on the robot, where no plant
    /// process runs, the launcher's clock did).
    duration_done: bool,
    /// On the robot: when the run's duration is up.
    robot_end: Option<Instant>,
    outcome: Option<Outcome>,
    started: Instant,
    next_liveness: Instant,
}

/// Runs a launch file to the end; the exit code says how it ended.
pub fn launch(file: &Path, opts: &Options) -> Result<ExitCode, String> {
    let removed = stale::clean_dead_launches();
    if removed > 0 {
        tracing::info!("removed the leftover resources of {removed} dead launch(es)");
    }
    let pid = std::process::id();
    let prefix = stale::prefix_for(pid);
    let mut plan = resolve(file, opts.duration, opts.clock, &prefix)?;
    if let Some(fx) = &opts.effects {
        plan.effects = twip_model::effects::Effects::load(fx).map_err(|e| e.to_string())?;
        plan.effects
            .check_against(&plan.params, &fx.display().to_string())?;
    }
    if let Some(rec) = &opts.record {
        let abs = std::env::current_dir()
            .map(|d| d.join(rec))
            .map_err(|e| e.to_string())?;
        plan.launch.recorder.file = Some(abs);
    }
    let run_dir = RunDir(stale::run_dir_for(pid));
    std::fs::create_dir_all(&run_dir.0).map_err(|e| format!("{}: {e}", run_dir.0.display()))?;
    plan.run_dir = Some(run_dir.0.clone());
    if plan.launch.plant.emulate_devices {
        // Before any driver opens a device: the files the drivers find at start.
        twip_components::plant::devices::create_tree(&plan).map_err(|e| e.to_string())?;
        tracing::info!(
            "the plant emulates the robot's devices: the real sensor and motor output run on its files"
        );
    } else if plan.launch.sensor.implementation == twip_components::plan::Implementation::Real
        && plan.launch.sensor.executable.is_none()
        && plan.has_role(Role::Plant)
    {
        // No plant writes the real sensor's devices yet: the simulator still runs (it keeps
        // the run's duration), but the loop reads the robot, not it.
        tracing::warn!(
            "the sensor is real: the plant simulator runs beside the loop, not in it; its tilt and torque figures describe a robot nobody controls (on the robot, [plant] implementation = \"real\" runs no simulator)"
        );
    }
    let plan_path = run_dir.0.join("plan.json");
    plan.write(&plan_path).map_err(|e| e.to_string())?;
    stale::write_launch_info(&run_dir.0, &plan)
        .map_err(|e| format!("{}: {e}", run_dir.0.display()))?;
    tracing::debug!("plan: {}", plan_path.display());

    let (tx, rx) = mpsc::channel();
    let mut l = Launch::new(plan, run_dir.0.clone(), tx, !opts.quiet)?;
    let outcome = l.start_all().map(|()| l.supervise());
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => Outcome::Failed(e),
    };
    let run_wall = l.started.elapsed();
    l.live.finish_line();
    l.stop_all();
    let plan = l.plan.clone();
    let instances: Vec<(Role, u32, String, Option<ExitStatus>)> = l
        .instances
        .iter()
        .map(|i| (i.role, i.instance, i.describe.clone(), i.proc.exit))
        .collect();
    let (swaps, restarts) = (
        std::mem::take(&mut l.swaps),
        std::mem::take(&mut l.restarts),
    );
    drop(l);
    let finals: Vec<Final> = rx.try_iter().collect();
    // With a hand-started component still running, its files stay: it removes them itself
    // when it sees the launcher gone.
    if instances.iter().all(|i| i.3.is_some()) && !twip_rt::resources::has_live_node(&prefix) {
        stale::remove_prefix(&prefix);
    }
    drop(run_dir);
    let summary = Summary::build(
        &plan, outcome, run_wall, &finals, &instances, swaps, restarts,
    );
    summary.print();
    if let Some(path) = &opts.summary_json {
        let json = serde_json::to_string_pretty(&summary).expect("summaries serialise");
        if let Err(e) = std::fs::write(path, json + "\n") {
            eprintln!(
                "twip launch: writing the summary to {}: {e}",
                path.display()
            );
            return Ok(ExitCode::FAILURE);
        }
    }
    Ok(ExitCode::from(summary.exit_code))
}

impl Launch {
    fn new(
        plan: Plan,
        run_dir: PathBuf,
        finals_tx: mpsc::Sender<Final>,
        live: bool,
    ) -> Result<Launch, String> {
        let cfg = iceoryx_config(&plan.prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .name(&NodeName::new("twip-launcher").map_err(ipc_err("node name"))?)
            .config(&cfg)
            .create::<ipc::Service>()
            .map_err(ipc_err("creating the launcher's iceoryx2 node"))?;
        let listener = |name: &'static str| -> Result<Listener<ipc::Service>, String> {
            open_event(&node, name)
                .map_err(|e| e.to_string())?
                .listener_builder()
                .create()
                .map_err(ipc_err("creating a listener"))
        };
        let status_listener = listener(topics::STATUS.name)?;
        let lifecycle = listener(topics::LIFECYCLE_EVENT)?;
        let status = open_pubsub(&node, topics::STATUS)
            .map_err(|e| e.to_string())?
            .subscriber_builder()
            .buffer_size(64)
            .create()
            .map_err(ipc_err("creating the status subscriber"))?;
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(ipc_err("creating the launcher's waitset"))?;
        // The first scheduled swap's warm-up start is where a lockstep plant first waits.
        let gate = match (plan.clock(), plan.launch.swap.first()) {
            (Clock::Lockstep, Some(sw)) => gate_before(&plan, sw),
            _ => u64::MAX,
        };
        let board = BoardWriter::create(
            &node,
            |id| {
                let role = Role::START_ORDER
                    .into_iter()
                    .find(|r| output_topic_id(*r) == Some(id))
                    .expect("every arbitrated topic has a publishing role");
                ActiveSource::only(role.source_id(0))
            },
            gate,
        )
        .map_err(|e| e.to_string())?;
        let control = ControlServer::new(&node)?;
        let slots = Role::START_ORDER
            .into_iter()
            .filter(|r| plan.has_role(*r))
            .map(|r| {
                (
                    r,
                    Slot {
                        plan: plan.clone(),
                        active: None,
                        next_instance: 0,
                        restarts: 0,
                        failed_starts: 0,
                        restart_at: None,
                        dead: None,
                    },
                )
            })
            .collect();
        let live = LiveStatus::new(&plan, live);
        Ok(Launch {
            plan,
            run_dir,
            _node: node,
            board,
            status,
            status_listener,
            lifecycle,
            control,
            waitset,
            instances: vec![],
            slots,
            pending_ready: vec![],
            finals_tx,
            live,
            swap: None,
            swaps: vec![],
            restarts: vec![],
            next_scheduled: 0,
            unmanaged: BTreeMap::new(),
            plant_holding: false,
            duration_done: false,
            robot_end: None,
            outcome: None,
            started: Instant::now(),
            next_liveness: Instant::now() + LIVENESS_PERIOD,
        })
    }

    fn period_s(&self) -> f64 {
        self.plan.period_s()
    }

    /// Spawns the next instance of a role with the slot's current plan (or `plan`).
    fn spawn(
        &mut self,
        role: Role,
        plan: Option<&Plan>,
        purpose: Purpose,
    ) -> Result<usize, String> {
        // A number a hand-started component took (`--instance N`) is skipped.
        let live = twip_rt::resources::live_node_names(&self.plan.prefix);
        let slot = self
            .slots
            .get_mut(&role)
            .expect("a slot per role of the launch");
        while live.contains(&twip_components::runtime::node_name(
            role,
            slot.next_instance,
        )) {
            slot.next_instance += 1;
        }
        let instance = slot.next_instance;
        if instance >= twip_interfaces::UNMANAGED_INSTANCE_BASE {
            return Err(format!(
                "{} has used all {} instance numbers of this launch",
                role.name(),
                twip_interfaces::UNMANAGED_INSTANCE_BASE
            ));
        }
        slot.next_instance += 1;
        let plan = plan.unwrap_or(&slot.plan).clone();
        let plan_path = if instance == 0 {
            self.run_dir.join("plan.json")
        } else {
            let p = self
                .run_dir
                .join(format!("plan-{}-{instance}.json", role.name()));
            plan.write(&p).map_err(|e| e.to_string())?;
            p
        };
        let proc = child::spawn(&plan, &plan_path, role, instance, self.finals_tx.clone())?;
        let timeout = secs(plan.section(role).supervision().ready_timeout_s);
        self.instances.push(Instance {
            role,
            instance,
            source: role.source_id(instance),
            describe: plan.describe_role(role),
            plan_path,
            proc,
            state: State::Starting,
            started: Instant::now(),
            ready_at: None,
            expected_exit: false,
            stop_sent: None,
            status: None,
            rate_hz: f64::NAN,
            rate_ref: None,
            switched: false,
        });
        let idx = self.instances.len() - 1;
        self.pending_ready
            .push((idx, purpose, Instant::now() + timeout));
        tracing::debug!(
            "started {} ({})",
            self.instances[idx].name(),
            self.instances[idx].describe
        );
        Ok(idx)
    }

    /// Start-up: every role in start order, each ready before the next starts.
    fn start_all(&mut self) -> Result<(), String> {
        for role in Role::START_ORDER {
            if !self.plan.has_role(role) {
                continue;
            }
            let idx = self.spawn(role, None, Purpose::Initial)?;
            loop {
                if !self.wait(self.timeout()) {
                    return Err("interrupted during start-up".into());
                }
                self.drain_status();
                self.drain_lifecycle();
                if self.instances[idx].state == State::Running {
                    break;
                }
                if let Some(status) = self.instances[idx].proc.poll_exit() {
                    return Err(format!(
                        "{} exited during start-up ({status}); see its messages above",
                        role.name()
                    ));
                }
                if self
                    .pending_ready
                    .iter()
                    .any(|p| p.0 == idx && Instant::now() > p.2)
                {
                    return Err(format!(
                        "{} did not report ready within {:.0} s (an external executable \
                         must notify `{}` with EventId {} (its TWIP_SOURCE) once its ports are open)",
                        role.name(),
                        self.plan.section(role).supervision().ready_timeout_s,
                        topics::LIFECYCLE_EVENT,
                        role.source_id(0)
                    ));
                }
            }
        }
        Ok(())
    }

    /// The main loop, until the run completes, fails or is interrupted.
    fn supervise(&mut self) -> Outcome {
        if !self.plan.has_role(Role::Plant)
            && let Some(d) = self.plan.launch.run.duration_s
        {
            // No plant ends the run: the robot runs for the duration from here, every
            // component ready.
            self.robot_end = Some(Instant::now() + Duration::from_secs_f64(d));
        }
        loop {
            if let Some(end) = self.robot_end
                && Instant::now() >= end
            {
                self.duration_done = true;
                self.outcome.get_or_insert(Outcome::Completed);
            }
            if let Some(o) = self.outcome.take() {
                return o;
            }
            let running = self.wait(self.timeout());
            self.drain_status();
            self.drain_lifecycle();
            if !running {
                return Outcome::Interrupted;
            }
            self.reap();
            self.serve_control();
            self.progress();
            self.live.render();
        }
    }

    /// When the loop must wake without an event: the earliest deadline it set itself.
    fn timeout(&self) -> Duration {
        let now = Instant::now();
        let mut at = now + Duration::from_millis(500);
        for p in &self.pending_ready {
            at = at.min(p.2);
        }
        for s in self.slots.values() {
            if let Some(t) = s.restart_at {
                at = at.min(t);
            }
        }
        for i in &self.instances {
            if let Some(t) = i.stop_sent {
                at = at.min(t + child::STOP_TIMEOUT);
            }
        }
        at = at.min(self.next_liveness);
        if let Some(end) = self.robot_end {
            at = at.min(end);
        }
        if self.swap.is_some() || self.next_scheduled < self.plan.launch.swap.len() {
            // Swap progress is read from status samples (10 Hz); this is only a backstop.
            at = at.min(now + Duration::from_millis(100));
        }
        at.saturating_duration_since(now)
    }

    /// Sleeps until a status sample, a lifecycle event, a control request, a child's death, a
    /// signal or the timeout. Returns false on SIGINT/SIGTERM.
    fn wait(&self, timeout: Duration) -> bool {
        let g1 = self.waitset.attach_notification(&self.status_listener);
        let g2 = self.waitset.attach_notification(&self.lifecycle);
        let g3 = self.waitset.attach_notification(&self.control.listener);
        let children: Vec<_> = self
            .instances
            .iter()
            .filter(|i| i.proc.exit.is_none())
            .filter_map(|i| i.proc.pidfd.as_ref())
            .map(|fd| self.waitset.attach_notification(fd))
            .collect();
        let r = self
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
        drop(children);
        drop((g1, g2, g3));
        // Interrupt (any EINTR) stops too: iceoryx2 records only the last signal and the
        // first wait to read it consumes it, so a SIGINT behind an EINTR can be taken by
        // another of the launcher's waits and lost (measured: a Ctrl-C ignored). The price:
        // Ctrl-Z then `fg` at the launcher ends the run.
        !matches!(
            r,
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt)
        )
    }

    fn find(&self, source: u32) -> Option<usize> {
        self.instances.iter().rposition(|i| i.source == source)
    }

    fn drain_status(&mut self) {
        let _ = self.status_listener.try_wait(|_| {});
        let now = Instant::now();
        while let Ok(Some(s)) = self.status.receive() {
            let s: ComponentStatus = *s;
            let Some(role) = Role::from_u32(s.role) else {
                continue;
            };
            let source = role.source_id(s.instance);
            // By source alone: no two live processes have one identity (a component refuses
            // to start as an instance that runs), and the process may be a wrapper's child.
            match self
                .find(source)
                .filter(|&i| self.instances[i].state != State::Exited)
            {
                Some(i) => {
                    let inst = &mut self.instances[i];
                    let stamp = s.header().stamp_ns;
                    match inst.rate_ref {
                        Some((t0, c0)) if stamp > t0 + 400_000_000 => {
                            inst.rate_hz =
                                s.cycles.saturating_sub(c0) as f64 / ((stamp - t0) as f64 * 1e-9);
                            inst.rate_ref = Some((stamp, s.cycles));
                        }
                        None => inst.rate_ref = Some((stamp, s.cycles)),
                        _ => {}
                    }
                    inst.status = Some((s, now));
                    if s.active == 1 {
                        self.live.update(role, &s, stamp);
                    }
                }
                None => {
                    self.unmanaged.insert(source, (s, now));
                }
            }
        }
    }

    fn drain_lifecycle(&mut self) {
        let mut ids = vec![];
        let _ = self.lifecycle.try_wait(|a| ids.push(a.id.as_value()));
        for id in ids {
            if id == GATE_HOLD_EVENT {
                self.plant_holding = true;
                continue;
            }
            let Some(idx) = self.find(id as u32) else {
                continue;
            };
            let Some(p) = self.pending_ready.iter().position(|p| p.0 == idx) else {
                continue;
            };
            let (_, purpose, _) = self.pending_ready.remove(p);
            let inst = &mut self.instances[idx];
            inst.state = State::Running;
            inst.ready_at = Some(Instant::now());
            let role = inst.role;
            match purpose {
                Purpose::Initial => {
                    self.slots.get_mut(&role).expect("slot").active = Some(idx);
                }
                Purpose::Restart => self.restarted(idx),
                Purpose::Swap => self.swap_ready(idx),
            }
        }
    }

    /// The cycle the loop is at, as far as the newest plant (else sensor) status tells.
    fn current_cycle(&self) -> u64 {
        let clock_role = if self.plan.has_role(Role::Plant) {
            Role::Plant
        } else {
            Role::Sensor
        };
        let Some(i) = self.slots.get(&clock_role).and_then(|s| s.active) else {
            return 0;
        };
        match self.instances[i].status {
            Some((s, at)) => {
                let ahead = match self.plan.clock() {
                    Clock::Realtime => at.elapsed().as_secs_f64() / self.period_s(),
                    Clock::Lockstep => 0.0,
                };
                s.last_cycle + ahead as u64
            }
            None => 0,
        }
    }

    fn sim_time_s(&self) -> f64 {
        self.current_cycle() as f64 * self.period_s()
    }

    // ---- deaths and restarts ----

    fn reap(&mut self) {
        for idx in 0..self.instances.len() {
            if self.instances[idx].state == State::Exited {
                continue;
            }
            let Some(status) = self.instances[idx].proc.poll_exit() else {
                continue;
            };
            self.instances[idx].state = State::Exited;
            if self.instances[idx].expected_exit {
                continue;
            }
            self.died(idx, status);
        }
    }

    /// The H-bridges off from here, once the motor output is gone (its own drop guard does
    /// not run when it is killed).
    fn motor_outputs_off(&self) {
        let m = &self.plan.launch.motor;
        if m.implementation != twip_components::plan::Implementation::Real || m.executable.is_some()
        {
            return;
        }
        if let Some(mut h) = m.hbridge.clone() {
            h.resolve_paths(|p| self.plan.resolve_path(p));
            for e in twip_components::motor::hbridge::force_off(&h) {
                tracing::error!("turning the H-bridges off after the motor output: {e}");
            }
        }
    }

    fn died(&mut self, idx: usize, status: ExitStatus) {
        let (role, name) = (self.instances[idx].role, self.instances[idx].name());
        if role == Role::Motor {
            self.motor_outputs_off();
        }
        // The plant ends the run when its duration is up.
        if role == Role::Plant && status.success() && self.plan.launch.run.duration_s.is_some() {
            self.duration_done = true;
            self.outcome.get_or_insert(Outcome::Completed);
            return;
        }
        if let Some(p) = self.pending_ready.iter().position(|p| p.0 == idx) {
            let (_, purpose, _) = self.pending_ready.remove(p);
            if purpose == Purpose::Swap {
                self.swap_failed(format!("{name} exited during start-up ({status})"));
                return;
            }
            if purpose == Purpose::Restart {
                self.slots.get_mut(&role).expect("slot").failed_starts += 1;
            }
        }
        match self.swap.as_ref().map(|j| (j.old, &j.phase)) {
            // The replacement died before the switch: the swap fails, the old one drives on.
            Some((_, Phase::Switching { new, .. })) if *new == idx => {
                self.swap_failed(format!("{name} exited before the switch ({status})"));
                return;
            }
            // The replaced one left at the switch (it retires itself), or died just before:
            // either way its replacement is warm and takes over at once.
            Some((old, Phase::Switching { new, .. })) if old == idx => {
                let new = *new;
                if !status.success() {
                    tracing::warn!(
                        "{name} exited ({status}) before the switch; {} takes over at once",
                        self.instances[new].name()
                    );
                    if let Some(topic) = output_topic_id(role) {
                        let src = (self.instances[old].source, self.instances[new].source);
                        self.board
                            .set(topic, ActiveSource::switching(src.0, src.1, 0));
                    }
                }
                self.instances[idx].expected_exit = true;
                self.swap_done();
                return;
            }
            // Nothing to replace any more.
            Some((old, _)) if old == idx => {
                self.swap_failed(format!(
                    "the instance to be replaced, {name}, exited ({status})"
                ));
            }
            _ => {}
        }
        let slot = self.slots.get(&role).expect("slot");
        if slot.active != Some(idx) && slot.dead.is_none() {
            // A standby or replaced instance: nothing depended on it.
            tracing::warn!("{name} (not active) exited ({status})");
            return;
        }
        let sup = *slot.plan.section(role).supervision();
        match sup.on_failure {
            FailurePolicy::StopAll => {
                let why = if role == Role::Motor {
                    format!(
                        "{name} (the motor output, the loop's safety end) exited unexpectedly ({status}); stopping the others"
                    )
                } else {
                    format!("{name} exited unexpectedly ({status}); stopping the others")
                };
                self.outcome.get_or_insert(Outcome::Failed(why));
            }
            FailurePolicy::Ignore => {
                tracing::warn!(
                    "{name} exited unexpectedly ({status}); on_failure = \"ignore\": carrying on without it"
                );
            }
            FailurePolicy::Restart => {
                let slot = self.slots.get_mut(&role).expect("slot");
                if slot.restarts >= sup.max_restarts {
                    self.outcome.get_or_insert(Outcome::Failed(format!(
                        "{name} exited unexpectedly ({status}) after {} restart(s): max_restarts = {} reached; stopping the others",
                        slot.restarts, sup.max_restarts
                    )));
                    return;
                }
                let backoff = sup.backoff_s * 2f64.powi(slot.failed_starts.min(6) as i32);
                tracing::warn!(
                    "{name} exited unexpectedly ({status}); restarting it in {:.0} ms ({} of {})",
                    backoff * 1e3,
                    slot.restarts + 1,
                    sup.max_restarts
                );
                // A restart that dies again still replaces the first one that died.
                let first = slot.dead.clone().unwrap_or(Dead {
                    source: self.instances[idx].source,
                    at: Instant::now(),
                    at_sim_s: f64::NAN,
                    exit: status.to_string(),
                });
                slot.dead = Some(first);
                slot.restart_at = Some(Instant::now() + secs(backoff));
                slot.restarts += 1;
                let sim = self.sim_time_s();
                if let Some(d) = self.slots.get_mut(&role).and_then(|s| s.dead.as_mut())
                    && d.at_sim_s.is_nan()
                {
                    d.at_sim_s = sim;
                }
            }
        }
    }

    fn restart_due(&mut self) {
        let now = Instant::now();
        let due: Vec<Role> = self
            .slots
            .iter()
            .filter(|(_, s)| s.restart_at.is_some_and(|t| t <= now))
            .map(|(r, _)| *r)
            .collect();
        for role in due {
            self.slots.get_mut(&role).expect("slot").restart_at = None;
            // The dead instance's ports still occupy its services until its resources go.
            stale::remove_dead_nodes(&self.plan.prefix);
            if let Some(d) = self.slots.get(&role).and_then(|s| s.dead.clone()) {
                self.announce(role, d.source);
            }
            if let Err(e) = self.spawn(role, None, Purpose::Restart) {
                self.outcome
                    .get_or_insert(Outcome::Failed(format!("restarting {}: {e}", role.name())));
            }
        }
    }

    /// A restarted instance is ready: it becomes the active source at once.
    fn restarted(&mut self, idx: usize) {
        let (role, source) = (self.instances[idx].role, self.instances[idx].source);
        let slot = self.slots.get_mut(&role).expect("slot");
        let d = slot.dead.take().unwrap_or(Dead {
            source,
            at: Instant::now(),
            at_sim_s: f64::NAN,
            exit: String::new(),
        });
        let dead = d.source;
        slot.active = Some(idx);
        slot.failed_starts = 0;
        self.instances[idx].switched = true;
        if let Some(topic) = output_topic_id(role) {
            self.board
                .set(topic, ActiveSource::switching(dead, source, 0));
        }
        self.resync();
        let rec = RestartRecord {
            role: role.name().into(),
            dead: source_name(dead),
            exit: d.exit,
            new: source_name(source),
            at_s: d.at_sim_s,
            downtime_ms: d.at.elapsed().as_secs_f64() * 1e3,
            zero_volts_after_periods: None,
        };
        tracing::info!(
            "{} replaces {} after {:.0} ms",
            rec.new,
            rec.dead,
            rec.downtime_ms
        );
        self.restarts.push(rec);
    }

    // ---- swaps ----

    /// A swap's plan against the role's current configuration; the reasons it cannot be done.
    fn check_swap(&self, sw: &SwapConfig) -> Result<(Plan, usize), String> {
        let slot = self
            .slots
            .get(&sw.role)
            .ok_or_else(|| format!("this launch has no {}", sw.role.name()))?;
        let plan = slot.plan.with_swap(sw)?;
        let old = slot
            .active
            .filter(|&i| self.instances[i].state == State::Running)
            .ok_or_else(|| {
                format!(
                    "{} has no running instance to replace (restarting or gone)",
                    sw.role.name()
                )
            })?;
        Ok((plan, old))
    }

    fn begin_swap(&mut self, spec: SwapConfig, scheduled: Option<usize>, reply: Option<Pending>) {
        let (plan, old) = match self.check_swap(&spec) {
            Ok(x) => x,
            Err(e) => {
                self.refuse_swap(&spec, scheduled, reply, e);
                return;
            }
        };
        let at_cycle = scheduled.map(|_| self.plan.cycle_at(spec.at_s));
        let job = SwapJob {
            warmup_cycles: self.plan.cycles_of(spec.warmup_s),
            spec,
            plan,
            old,
            scheduled,
            at_cycle,
            requested: Instant::now(),
            requested_sim_s: self.sim_time_s(),
            ready_after: None,
            switch_after: None,
            reply,
            phase: Phase::WaitHold,
        };
        self.swap = Some(job);
        match self.plan.clock() {
            Clock::Lockstep => {
                if scheduled.is_none() {
                    // Hold the plant at its next cycle.
                    self.set_gate(0);
                }
                if self.plant_holding {
                    self.swap_at_hold();
                }
            }
            Clock::Realtime => self.swap_spawn(),
        }
    }

    fn swap_spawn(&mut self) {
        let Some(job) = self.swap.as_ref() else {
            return;
        };
        let (role, plan) = (job.spec.role, job.plan.clone());
        let old_src = self.instances[job.old].source;
        if self.plan.clock() == Clock::Lockstep {
            // The loop stands still from here until the switch is set up.
            self.swap.as_mut().expect("job").requested = Instant::now();
        }
        // The new instance is a party of the topic from its first sample (superseded until
        // the switch, not an intruder).
        self.announce(role, old_src);
        match self.spawn(role, Some(&plan), Purpose::Swap) {
            Ok(new) => {
                self.swap.as_mut().expect("job").phase = Phase::Starting { new };
            }
            Err(e) => self.swap_failed(e),
        }
    }

    /// Lockstep: the plant holds; the new instance starts now, before the warm-up's first cycle.
    fn swap_at_hold(&mut self) {
        if matches!(self.swap.as_ref().map(|j| &j.phase), Some(Phase::WaitHold)) {
            self.swap_spawn();
        }
    }

    fn swap_ready(&mut self, new: usize) {
        let now_cycle = self.current_cycle();
        let margin = self.plan.cycles_of(SWITCH_MARGIN_S);
        let lockstep = self.plan.clock() == Clock::Lockstep;
        let Some(job) = self.swap.as_mut() else {
            return;
        };
        job.ready_after = Some(job.requested.elapsed());
        // Lockstep: the plant holds before publishing `now_cycle`, so the warm-up covers
        // exactly [now_cycle, switch). Realtime: the loop runs on; keep a margin.
        let earliest = if lockstep {
            now_cycle + job.warmup_cycles
        } else {
            now_cycle + job.warmup_cycles + margin
        };
        let switch_cycle = match job.at_cycle {
            Some(k) if k >= earliest || lockstep => k,
            _ => earliest,
        };
        let (old_src, new_src) = (self.instances[job.old].source, self.instances[new].source);
        job.phase = Phase::Switching { new, switch_cycle };
        if !lockstep {
            // The loop reaches the switch cycle this long after now.
            let ahead = switch_cycle.saturating_sub(now_cycle) as f64 * self.plan.period_s();
            job.switch_after = Some(job.requested.elapsed() + secs(ahead));
        }
        let role = job.spec.role;
        // The old instance stays the active one (its death is a death) until the loop
        // reaches the switch; then it retires by itself and the new one takes the slot.
        if let Some(topic) = output_topic_id(role) {
            self.board.set(
                topic,
                ActiveSource::switching(old_src, new_src, switch_cycle),
            );
        }
        if lockstep {
            self.reopen_gate();
        }
    }

    /// Names the role's next instance as the second party of its topic, switching never
    /// (until the launcher sets the cycle), next to `current`.
    fn announce(&mut self, role: Role, current: u32) {
        let next = role.source_id(self.slots.get(&role).map(|s| s.next_instance).unwrap_or(0));
        if let Some(topic) = output_topic_id(role) {
            self.board
                .set(topic, ActiveSource::switching(current, next, u64::MAX));
        }
    }

    /// Lockstep: the plant may run on to the next scheduled swap's gate (or to the end).
    fn reopen_gate(&mut self) {
        let next = self
            .plan
            .launch
            .swap
            .get(self.next_scheduled)
            .map(|sw| gate_before(&self.plan, sw));
        self.set_gate(next.unwrap_or(u64::MAX));
    }

    fn set_gate(&mut self, through: u64) {
        self.plant_holding = false;
        let gate = self.board.get(GATE_KEY);
        self.board.set(
            GATE_KEY,
            ActiveSource {
                switch_cycle: through,
                ..gate
            },
        );
    }

    /// Lockstep: asks the plant to publish its current state again (its `before` field is a
    /// counter): a restarted component has just become active and missed it.
    fn resync(&mut self) {
        if self.plan.clock() == Clock::Lockstep {
            let gate = self.board.get(GATE_KEY);
            self.board.set(
                GATE_KEY,
                ActiveSource {
                    before: gate.before.wrapping_add(1),
                    ..gate
                },
            );
        }
    }

    fn swap_progress(&mut self) {
        if self.plant_holding {
            // Holding means the loop passed every switch before this gate.
            if let Some(Phase::Switching { .. }) = self.swap.as_ref().map(|j| &j.phase) {
                self.swap_done();
            }
            self.swap_at_hold();
        }
        let now_cycle = self.current_cycle();
        match self.swap.as_ref().map(|j| &j.phase) {
            Some(Phase::Switching { switch_cycle, .. }) if now_cycle > *switch_cycle + 1 => {
                self.swap_done()
            }
            Some(Phase::Starting { new }) => {
                let new = *new;
                if let Some(p) = self.pending_ready.iter().position(|p| p.0 == new)
                    && Instant::now() > self.pending_ready[p].2
                {
                    self.pending_ready.remove(p);
                    self.swap_failed(format!(
                        "{} did not report ready within {:.0} s",
                        self.instances[new].name(),
                        self.swap
                            .as_ref()
                            .expect("job")
                            .plan
                            .section(self.instances[new].role)
                            .supervision()
                            .ready_timeout_s
                    ));
                }
            }
            _ => {}
        }
        if self.swap.is_none() && self.outcome.is_none() {
            self.scheduled_swaps();
        }
    }

    fn scheduled_swaps(&mut self) {
        let Some(sw) = self.plan.launch.swap.get(self.next_scheduled).cloned() else {
            return;
        };
        let start = match self.plan.clock() {
            // The plant holds at the gate; the job waits for it.
            Clock::Lockstep => true,
            Clock::Realtime => self.sim_time_s() >= sw.at_s - sw.warmup_s - SCHEDULED_LEAD_S,
        };
        if start {
            let i = self.next_scheduled;
            self.next_scheduled += 1;
            self.begin_swap(sw, Some(i), None);
        }
    }

    /// The switch cycle has passed: the old instance goes.
    fn swap_done(&mut self) {
        let Some(mut job) = self.swap.take() else {
            return;
        };
        let Phase::Switching { new, switch_cycle } = job.phase else {
            self.swap = Some(job);
            return;
        };
        let role = job.spec.role;
        let old = job.old;
        let slot = self.slots.get_mut(&role).expect("slot");
        slot.plan = job.plan.clone();
        slot.active = Some(new);
        self.instances[new].switched = true;
        // A built-in has retired already; an external program is stopped.
        self.stop_instance(old);
        let rec = SwapRecord {
            role: role.name().into(),
            from: format!(
                "{} {}",
                self.instances[old].name(),
                self.instances[old].describe
            ),
            to: format!(
                "{} {}",
                self.instances[new].name(),
                self.instances[new].describe
            ),
            scheduled_at_s: job.scheduled.map(|_| job.spec.at_s),
            requested_at_s: job.requested_sim_s,
            switch_cycle: Some(switch_cycle),
            ready_ms: job.ready_after.map(|d| d.as_secs_f64() * 1e3),
            switch_ms: job.switch_after.map(|d| d.as_secs_f64() * 1e3),
            ..Default::default()
        };
        tracing::info!(
            "swap {}: {} → {} at cycle {switch_cycle}",
            rec.role,
            rec.from,
            rec.to,
        );
        if let Some(reply) = job.reply.take() {
            self.control.respond(
                reply,
                &Response::ok(serde_json::to_value(&rec).expect("records serialise")),
            );
        }
        self.swaps.push(rec);
    }

    fn swap_failed(&mut self, why: String) {
        let Some(mut job) = self.swap.take() else {
            return;
        };
        if let Phase::Starting { new } | Phase::Switching { new, .. } = job.phase {
            self.stop_instance(new);
        }
        // The old instance alone again, as before the swap was asked for.
        if let Some(topic) = output_topic_id(job.spec.role) {
            self.board
                .set(topic, ActiveSource::only(self.instances[job.old].source));
        }
        if self.plan.clock() == Clock::Lockstep {
            // Let the plant go on as if nothing had been asked.
            self.reopen_gate();
        }
        let reply = job.reply.take();
        let (spec, scheduled) = (job.spec.clone(), job.scheduled);
        self.refuse_swap(&spec, scheduled, reply, why);
    }

    fn refuse_swap(
        &mut self,
        spec: &SwapConfig,
        scheduled: Option<usize>,
        reply: Option<Pending>,
        why: String,
    ) {
        if self.plan.clock() == Clock::Lockstep && scheduled.is_some() {
            // The plant waits at this swap's gate: let it go on to the next one.
            self.reopen_gate();
        }
        // The run goes on as it was; the summary lists the refusal.
        match scheduled {
            Some(i) => tracing::warn!(
                "[[swap]] #{} ({} at {} s) refused: {why}; the run goes on without it",
                i + 1,
                spec.role.name(),
                spec.at_s
            ),
            None => tracing::warn!("swap of the {} refused: {why}", spec.role.name()),
        }
        self.swaps.push(SwapRecord {
            role: spec.role.name().into(),
            requested_at_s: self.sim_time_s(),
            scheduled_at_s: scheduled.map(|_| spec.at_s),
            refused: Some(why.clone()),
            ..Default::default()
        });
        if let Some(reply) = reply {
            self.control.respond(reply, &Response::refused(why));
        }
    }

    // ---- control requests ----

    fn serve_control(&mut self) {
        while let Some((pending, req)) = self.control.receive() {
            match req {
                Err(e) => self.control.respond(pending, &Response::refused(e)),
                Ok(Request::Ps) => {
                    let body = self.ps();
                    self.control.respond(pending, &Response::ok(body));
                }
                Ok(Request::Swap(spec)) => {
                    if let Some(job) = &self.swap {
                        self.control.respond(
                            pending,
                            &Response::refused(format!(
                                "a swap of the {} is in progress; try again when it is done",
                                job.spec.role.name()
                            )),
                        );
                    } else if self.plan.clock() == Clock::Lockstep
                        && self.next_scheduled < self.plan.launch.swap.len()
                    {
                        self.control.respond(
                            pending,
                            &Response::refused(
                                "this lockstep launch schedules swaps ([[swap]]); a swap by hand \
                                 would make it unrepeatable: add it to the launch file instead",
                            ),
                        );
                    } else {
                        self.begin_swap(spec, None, Some(pending));
                    }
                }
            }
        }
    }

    /// `twip ps`: the launch and every instance.
    fn ps(&self) -> serde_json::Value {
        let comps: Vec<serde_json::Value> = self
            .instances
            .iter()
            .enumerate()
            .filter(|(_, i)| i.state != State::Exited)
            .map(|(idx, i)| {
                let slot = self.slots.get(&i.role);
                let s = i.status.map(|(s, _)| s);
                serde_json::json!({
                    "role": i.role.name(),
                    "instance": i.instance,
                    "source": i.name(),
                    "implementation": i.describe,
                    // The component's own PID (a wrapper script's child has another).
                    "pid": s.map(|s| s.pid).unwrap_or(i.proc.pid()),
                    "state": i.state,
                    "active": slot.and_then(|s| s.active) == Some(idx)
                        && (i.switched || s.is_none_or(|s| s.active == 1)),
                    "rate_hz": if i.rate_hz.is_finite() { Some(i.rate_hz) } else { None },
                    "cycles": s.map(|s| s.cycles),
                    "missed_deadlines": s.map(|s| s.missed_deadlines),
                    "restarts": slot.map(|s| s.restarts).unwrap_or(0),
                    "intruder_samples": s.map(|s| s.intruder_samples),
                    "intruder": s.filter(|s| s.intruder_source != 0).map(|s| source_name(s.intruder_source)),
                    "managed": true,
                    "plan": i.plan_path,
                    "up_s": i.started.elapsed().as_secs_f64(),
                })
            })
            .chain(self.unmanaged.iter().filter(|(_, (s, _))| pid_alive(s.pid)).map(|(src, (s, _))| {
                serde_json::json!({
                    "role": split_source(*src).map(|r| r.0.name()).unwrap_or("?"),
                    "instance": s.instance,
                    "source": source_name(*src),
                    "implementation": "started by hand",
                    "pid": s.pid,
                    "state": "running",
                    "active": false,
                    "rate_hz": null,
                    "cycles": s.cycles,
                    "missed_deadlines": s.missed_deadlines,
                    "restarts": 0,
                    "intruder_samples": s.intruder_samples,
                    "intruder": null,
                    "managed": false,
                })
            }))
            .collect();
        let swap = self.swap.as_ref().map(|j| {
            serde_json::json!({
                "role": j.spec.role.name(),
                "phase": match j.phase {
                    Phase::WaitHold => "waiting for the plant at the gate",
                    Phase::Starting { .. } => "starting the new instance",
                    Phase::Switching { .. } => "switching",
                },
            })
        });
        serde_json::json!({
            "pid": std::process::id(),
            "prefix": self.plan.prefix,
            "launch_file": self.plan.launch_file,
            "clock": self.plan.clock().name(),
            "rate_hz": self.plan.launch.run.rate_hz,
            "uptime_s": self.started.elapsed().as_secs_f64(),
            "sim_time_s": self.sim_time_s(),
            "components": comps,
            "swap_in_progress": swap,
            // The newest ten of each (a reply is one fixed-size message).
            "swaps_total": self.swaps.len(),
            "swaps": &self.swaps[self.swaps.len().saturating_sub(10)..],
            "restarts_total": self.restarts.len(),
            "restarts": &self.restarts[self.restarts.len().saturating_sub(10)..],
        })
    }

    // ---- stopping ----

    /// SIGTERM now; SIGKILL in `progress` if it has not gone after the stop timeout.
    fn stop_instance(&mut self, idx: usize) {
        let inst = &mut self.instances[idx];
        inst.expected_exit = true;
        if inst.state == State::Exited {
            return;
        }
        inst.state = State::Stopping;
        inst.stop_sent = Some(Instant::now());
        inst.proc.signal(libc::SIGTERM);
        self.pending_ready.retain(|p| p.0 != idx);
    }

    /// Liveness beyond process exit: a built-in whose status stopped (hung), or whose
    /// iceoryx2 node is dead while its process lives (the program behind a wrapper script
    /// died), is killed; its death then takes the usual way (the pidfd, the policy).
    fn liveness(&mut self) {
        if Instant::now() < self.next_liveness {
            return;
        }
        self.next_liveness = Instant::now() + LIVENESS_PERIOD;
        let dead = twip_rt::resources::dead_node_names(&self.plan.prefix);
        let holding = self.plant_holding;
        for i in self
            .instances
            .iter_mut()
            .filter(|i| i.state == State::Running)
        {
            let node = twip_components::runtime::node_name(i.role, i.instance);
            let hung = i.status.is_some_and(|(_, at)| at.elapsed() > HEARTBEAT_TIMEOUT)
                // A lockstep plant holding at the gate waits without a status.
                && !(holding && i.role == Role::Plant);
            let why = if dead.contains(&node) {
                "its iceoryx2 node is dead"
            } else if hung {
                "no status for 5 s: hung"
            } else {
                continue;
            };
            tracing::warn!("{}: {why}; killing it", i.name());
            i.proc.signal(libc::SIGKILL);
        }
    }

    fn progress(&mut self) {
        self.liveness();
        self.restart_due();
        self.swap_progress();
        for i in &mut self.instances {
            if i.state == State::Stopping
                && i.stop_sent
                    .is_some_and(|t| t.elapsed() > child::STOP_TIMEOUT)
            {
                tracing::warn!(
                    "{} did not stop within {:?} of SIGTERM: killing it",
                    i.name(),
                    child::STOP_TIMEOUT
                );
                i.proc.signal(libc::SIGKILL);
                i.stop_sent = None;
            }
        }
        for idx in 0..self.instances.len() {
            if self.instances[idx].state == State::Starting
                && let Some(p) = self.pending_ready.iter().position(|p| p.0 == idx)
                && self.pending_ready[p].1 == Purpose::Restart
                && Instant::now() > self.pending_ready[p].2
            {
                self.pending_ready.remove(p);
                let name = self.instances[idx].name();
                self.outcome.get_or_insert(Outcome::Failed(format!(
                    "the restarted {name} did not report ready in time; stopping the others"
                )));
            }
        }
    }

    /// Stops everything in order: every motor output first (0 V), the recorder last.
    fn stop_all(&mut self) {
        // A swap whose switch was set up has happened (or will have, in the loop's last
        // cycles): record it; one that was not is refused.
        let mut now = self.current_cycle();
        // The plant ran to the duration's cycle; on the robot the launcher's clock ended it,
        // so the sensor's own count says where the loop got to.
        if let Some(d) = self.plan.launch.run.duration_s
            && self.duration_done
            && self.plan.has_role(Role::Plant)
        {
            now = now.max(self.plan.cycle_at(d));
        }
        if let Some(Phase::Switching { switch_cycle, .. }) = self.swap.as_ref().map(|j| &j.phase)
            && now >= *switch_cycle
        {
            self.swap_done();
        }
        if let Some(job) = self.swap.take() {
            let (spec, scheduled, reply) = (job.spec.clone(), job.scheduled, job.reply);
            self.refuse_swap(
                &spec,
                scheduled,
                reply,
                "the launch ended before the swap was done".into(),
            );
        }
        for role in Role::STOP_ORDER {
            for i in self.instances.iter_mut().filter(|i| i.role == role) {
                i.expected_exit = true;
                let name = i.name();
                i.proc.terminate(&name);
                i.state = State::Exited;
            }
        }
        // However the motor output ended (its stop, or a SIGKILL after the stop timeout).
        self.motor_outputs_off();
        for i in &mut self.instances {
            i.proc.join_reader();
        }
    }
}

/// The gate a lockstep plant waits at before a scheduled swap: the cycle before its warm-up.
fn gate_before(plan: &Plan, sw: &SwapConfig) -> u64 {
    plan.cycle_at(sw.at_s)
        .saturating_sub(plan.cycles_of(sw.warmup_s))
        .saturating_sub(1)
}

fn pid_alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Seconds as a Duration, saturating (a value validated upstream never needs it, and a panic
/// in the launcher would leave a launch without its summary).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::from_secs(u32::MAX as u64))
}
