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

mod answers;
mod supervise;
mod swaps;

use crate::child::{Final, Proc};
use crate::control::{ControlServer, Pending, Request, Response};
use crate::stale;
use crate::summary::{LiveStatus, Outcome, RestartRecord, Summary, SwapRecord};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use twip_components::plan::{Clock, FailurePolicy, Overrides, Plan, SwapConfig};
use twip_components::runtime::{BoardWriter, open_event, open_pubsub};
use twip_interfaces::{
    ActiveSource, ComponentStatus, GATE_HOLD_EVENT, GATE_KEY, Role, WireSample, graph, source_name,
    split_source, topics,
};
use twip_rt::resources::iceoryx_config;

/// How to run a launch file: the command line's overrides and outputs.
#[derive(Debug, Clone, Default)]
pub struct Options {
    pub duration: Option<f64>,
    /// Unmodelled effects for the plant and sensor simulators.
    pub effects: Option<PathBuf>,
    /// Record every cycle to this CSV run log.
    pub record: Option<PathBuf>,
    pub clock: Option<Clock>,
    /// No live status line.
    pub quiet: bool,
    /// The program whose `component ROLE --plan FILE --instance N` runs a built-in role
    /// (the `twip` binary); None: this process's own executable.
    pub component_exe: Option<PathBuf>,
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
    /// What runs a built-in role (`twip component …`).
    component_exe: PathBuf,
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

/// Runs a launch file to its end (its duration, Ctrl-C, or a failure) and returns its
/// summary; an error is bad input, found before anything started.
pub fn launch(file: &Path, opts: &Options) -> Result<Summary, crate::LaunchError> {
    use crate::LaunchError;
    let removed = stale::clean_dead_launches();
    if removed > 0 {
        tracing::info!("removed the leftover resources of {removed} dead launch(es)");
    }
    let pid = std::process::id();
    let prefix = stale::prefix_for(pid);
    let overrides = Overrides {
        duration_s: opts.duration,
        clock: opts.clock,
    };
    let mut plan = Plan::resolve(file, &overrides, &prefix)?;
    if let Some(fx) = &opts.effects {
        plan.effects = twip_model::effects::Effects::load(fx)
            .map_err(|e| LaunchError::Effects(e.to_string()))?;
        plan.effects
            .check_against(&plan.params, &fx.display().to_string())
            .map_err(LaunchError::Effects)?;
    }
    if let Some(rec) = &opts.record {
        let abs = std::env::current_dir()
            .map(|d| d.join(rec))
            .map_err(|e| LaunchError::io(rec, e))?;
        plan.launch.recorder.file = Some(abs);
    }
    let run_dir = RunDir(stale::run_dir_for(pid));
    std::fs::create_dir_all(&run_dir.0).map_err(|e| LaunchError::io(&run_dir.0, e))?;
    plan.run_dir = Some(run_dir.0.clone());
    if plan.launch.plant.emulate_devices {
        // Before any driver opens a device: the files the drivers find at start.
        twip_components::plant::devices::create_tree(&plan)
            .map_err(|e| LaunchError::Devices(e.to_string()))?;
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
    plan.write(&plan_path)
        .map_err(|e| LaunchError::io(&plan_path, e))?;
    stale::write_launch_info(&run_dir.0, &plan).map_err(|e| LaunchError::io(&run_dir.0, e))?;
    tracing::debug!("plan: {}", plan_path.display());

    let (tx, rx) = mpsc::channel();
    let component_exe = match &opts.component_exe {
        Some(exe) => exe.clone(),
        None => std::env::current_exe()
            .map_err(|e| LaunchError::Executable(format!("finding the twip binary: {e}")))?,
    };
    let mut l = Launch::new(plan, run_dir.0.clone(), tx, component_exe, !opts.quiet)
        .map_err(LaunchError::Ipc)?;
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
    Ok(Summary::build(
        &plan, outcome, run_wall, &finals, &instances, swaps, restarts,
    ))
}

impl Launch {
    fn new(
        plan: Plan,
        run_dir: PathBuf,
        finals_tx: mpsc::Sender<Final>,
        component_exe: PathBuf,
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
                let role = graph::GRAPH
                    .iter()
                    .find(|n| graph::output(n.role).id == id)
                    .expect("every arbitrated topic has a publishing role")
                    .role;
                ActiveSource::only(role.source_id(0))
            },
            gate,
        )
        .map_err(|e| e.to_string())?;
        let control = ControlServer::new(&node)?;
        let slots = graph::start_order()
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
            component_exe,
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
        let proc = crate::child::spawn(
            &plan,
            &plan_path,
            &self.component_exe,
            role,
            instance,
            self.finals_tx.clone(),
        )?;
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
        for role in graph::start_order() {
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
                at = at.min(t + crate::child::STOP_TIMEOUT);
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
