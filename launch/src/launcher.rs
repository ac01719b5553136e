//! Spawns, supervises and stops the component processes of one launch.

use crate::stale;
use crate::summary::{LiveStatus, Outcome, Summary};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode, ExitStatus, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use twip_components::plan::{Clock, LaunchFile, Plan};
use twip_components::runtime::{
    BoardWriter, FINAL_PREFIX, FinalReport, iceoryx_config, open_event, open_pubsub,
};
use twip_interfaces::{ActiveSource, ComponentStatus, Role, WireSample, topics};
use twip_model::Params;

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

/// How long a component may take to open its ports and report ready.
const READY_TIMEOUT: Duration = Duration::from_secs(15);
/// How long a component may take to stop after SIGTERM before it is killed.
const STOP_TIMEOUT: Duration = Duration::from_secs(3);

/// Reads, validates and resolves a launch file into a plan; nothing is started.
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
    let plan = Plan {
        launch_file: shown.clone(),
        base_dir,
        prefix: prefix.to_string(),
        launch,
        params,
        effects: Default::default(),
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
    Ok(plan)
}

struct Component {
    role: Role,
    child: Child,
    reader: Option<JoinHandle<()>>,
    exit: Option<ExitStatus>,
}

impl Component {
    fn poll_exit(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
        self.exit
    }

    fn terminate(&mut self) {
        if self.poll_exit().is_some() {
            return;
        }
        // The whole process group (the child leads it), so a wrapper script's own children
        // stop too. SAFETY: kill(2) on a child we spawned and have not reaped yet.
        let group = -(self.child.id() as i32);
        unsafe { libc::kill(group, libc::SIGTERM) };
        let until = Instant::now() + STOP_TIMEOUT;
        while Instant::now() < until {
            if self.poll_exit().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        tracing::warn!(
            "{} did not stop within {:?} of SIGTERM: killing it",
            self.role.name(),
            STOP_TIMEOUT
        );
        // SAFETY: as above.
        unsafe { libc::kill(group, libc::SIGKILL) };
        self.exit = self.child.wait().ok();
    }
}

fn spawn(
    plan: &Plan,
    plan_path: &Path,
    role: Role,
    finals: mpsc::Sender<(Role, FinalReport)>,
) -> Result<Component, String> {
    let section = plan.section(role);
    let mut cmd = match section.executable() {
        Some(exe) => {
            let mut c = std::process::Command::new(plan.resolve_path(exe));
            c.args(section.args());
            c
        }
        None => {
            let exe =
                std::env::current_exe().map_err(|e| format!("finding the twip binary: {e}"))?;
            let mut c = std::process::Command::new(exe);
            c.arg("component")
                .arg(role.name())
                .arg("--plan")
                .arg(plan_path)
                .arg("--instance")
                .arg("0");
            c
        }
    };
    cmd.env("TWIP_PLAN", plan_path)
        .env("TWIP_INSTANCE", "0")
        .env("TWIP_SOURCE", role.source_id(0).to_string())
        .env("TWIP_ROLE", role.name())
        .env("TWIP_PREFIX", &plan.prefix)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        // Own process group: Ctrl-C reaches only the launcher, which stops the components in
        // order (motor output first) instead of all at once.
        .process_group(0);
    // SAFETY: prctl and getppid are async-signal-safe. PR_SET_PDEATHSIG asks the kernel to
    // send SIGTERM to the child if the launcher dies, so no component outlives it; if the
    // launcher died before that request took effect, the child's parent has already changed
    // and it exits at once.
    let launcher = std::process::id() as libc::pid_t;
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            if libc::getppid() != launcher {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("starting {}: {e}", role.name()))?;
    let stdout = child.stdout.take().expect("stdout is piped");
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            match line.strip_prefix(FINAL_PREFIX) {
                Some(json) => match serde_json::from_str::<FinalReport>(json) {
                    Ok(r) => {
                        let _ = finals.send((role, r));
                    }
                    Err(e) => tracing::warn!("{}: unreadable final report: {e}", role.name()),
                },
                None => eprintln!("[{}] {line}", role.name()),
            }
        }
    });
    Ok(Component {
        role,
        child,
        reader: Some(reader),
        exit: None,
    })
}

/// A temporary directory of this launch, removed on drop.
struct RunDir(PathBuf);

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn ipc_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> String {
    move |e| format!("{what}: {e:?}")
}

struct Monitor {
    _node: Node<ipc::Service>,
    status: iceoryx2::port::subscriber::Subscriber<ipc::Service, ComponentStatus, ()>,
    status_listener: Listener<ipc::Service>,
    lifecycle: Listener<ipc::Service>,
    waitset: WaitSet<ipc::Service>,
    _board: BoardWriter<ipc::Service>,
}

impl Monitor {
    fn new(prefix: &str) -> Result<Monitor, String> {
        let cfg = iceoryx_config(prefix).map_err(|e| e.to_string())?;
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
            .create()
            .map_err(ipc_err("creating the status subscriber"))?;
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(ipc_err("creating the launcher's waitset"))?;
        let board = BoardWriter::create(
            &node,
            |id| {
                let role = Role::START_ORDER
                    .into_iter()
                    .find(|r| twip_interfaces::output_topic_id(*r) == Some(id))
                    .expect("every arbitrated topic has a publishing role");
                ActiveSource::only(role.source_id(0))
            },
            u64::MAX,
        )
        .map_err(|e| e.to_string())?;
        Ok(Monitor {
            _board: board,
            _node: node,
            status,
            status_listener,
            lifecycle,
            waitset,
        })
    }

    /// Sleeps up to `timeout` or until a status sample, a lifecycle event or a signal arrives.
    /// Returns false on SIGINT/SIGTERM.
    fn wait(&self, timeout: Duration) -> bool {
        let g1 = self.waitset.attach_notification(&self.status_listener);
        let g2 = self.waitset.attach_notification(&self.lifecycle);
        let r = self
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
        drop((g1, g2));
        !matches!(
            r,
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt)
        )
    }

    fn ready_sources(&self, ready: &mut Vec<u32>) {
        let _ = self
            .lifecycle
            .try_wait(|a| ready.push(a.id.as_value() as u32));
    }

    fn drain_status(&self, live: &mut LiveStatus) {
        let _ = self.status_listener.try_wait(|_| {});
        while let Ok(Some(s)) = self.status.receive() {
            let s: ComponentStatus = *s;
            if let Some(role) = Role::from_u32(s.role) {
                live.update(role, &s, s.header().stamp_ns);
            }
        }
    }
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
    let run_dir = RunDir(std::env::temp_dir().join(format!("twip-{pid}")));
    std::fs::create_dir_all(&run_dir.0).map_err(|e| format!("{}: {e}", run_dir.0.display()))?;
    let plan_path = run_dir.0.join("plan.json");
    plan.write(&plan_path).map_err(|e| e.to_string())?;
    tracing::debug!("plan: {}", plan_path.display());

    let monitor = Monitor::new(&prefix)?;
    let (tx, rx) = mpsc::channel();
    let mut components: Vec<Component> = vec![];
    let mut live = LiveStatus::new(&plan, !opts.quiet);
    let started = Instant::now();

    let outcome = start_all(&plan, &plan_path, &monitor, &mut live, &tx, &mut components)
        .and_then(|()| supervise(&plan, &monitor, &mut components, &mut live));
    let run_wall = started.elapsed();
    live.finish_line();

    // Stop in order: motor output first, so the motors are at 0 V before anything else goes.
    for role in Role::STOP_ORDER {
        if let Some(c) = components.iter_mut().find(|c| c.role == role) {
            c.terminate();
        }
    }
    drop(tx);
    for c in &mut components {
        if let Some(h) = c.reader.take() {
            let _ = h.join();
        }
    }
    let finals: Vec<(Role, FinalReport)> = rx.try_iter().collect();
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => Outcome::Failed(e),
    };
    let exits: Vec<(Role, Option<ExitStatus>)> =
        components.iter().map(|c| (c.role, c.exit)).collect();
    drop(monitor);
    if components.iter_mut().all(|c| c.poll_exit().is_some()) {
        stale::remove_prefix(&prefix);
    }
    let summary = Summary::build(&plan, outcome, run_wall, &finals, &exits);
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
    Ok(if summary.ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn start_all(
    plan: &Plan,
    plan_path: &Path,
    monitor: &Monitor,
    live: &mut LiveStatus,
    tx: &mpsc::Sender<(Role, FinalReport)>,
    components: &mut Vec<Component>,
) -> Result<(), String> {
    let mut ready = vec![];
    for role in Role::START_ORDER {
        if !plan.has_role(role) {
            continue;
        }
        components.push(spawn(plan, plan_path, role, tx.clone())?);
        let since = Instant::now();
        loop {
            monitor.ready_sources(&mut ready);
            if ready.contains(&role.source_id(0)) {
                break;
            }
            let c = components.last_mut().expect("just pushed");
            if let Some(status) = c.poll_exit() {
                return Err(format!(
                    "{} exited during start-up ({status}); see its messages above",
                    role.name()
                ));
            }
            if since.elapsed() > READY_TIMEOUT {
                return Err(format!(
                    "{} did not report ready within {READY_TIMEOUT:?} (an external executable \
                     must notify `{}` with EventId {} once its ports are open)",
                    role.name(),
                    topics::LIFECYCLE_EVENT,
                    role as u32
                ));
            }
            if !monitor.wait(Duration::from_millis(20)) {
                return Err("interrupted during start-up".into());
            }
            // A status sample wakes the wait too; taking it keeps the next wait blocking.
            monitor.drain_status(live);
        }
    }
    Ok(())
}

fn supervise(
    plan: &Plan,
    monitor: &Monitor,
    components: &mut [Component],
    live: &mut LiveStatus,
) -> Result<Outcome, String> {
    loop {
        let running = monitor.wait(Duration::from_millis(100));
        monitor.drain_status(live);
        live.render();
        if !running {
            return Ok(Outcome::Interrupted);
        }
        for c in components.iter_mut() {
            if let Some(status) = c.poll_exit() {
                // The plant ends the run when its duration is up; anything else is a crash.
                if c.role == Role::Plant && status.success() && plan.launch.run.duration_s.is_some()
                {
                    return Ok(Outcome::Completed);
                }
                return Err(format!(
                    "{} exited unexpectedly ({status}); stopping the others",
                    c.role.name()
                ));
            }
        }
    }
}
