//! One component process: spawning it as an instance of a role, its final report from its
//! stdout, its exit as an event (a pidfd the WaitSet can wait on), stopping it.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, ExitStatus, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use twip_components::plan::Plan;
use twip_components::runtime::{FINAL_PREFIX, FinalReport};
use twip_interfaces::Role;
use twip_rt::waiter::PidFd;

/// A final report with the instance it came from.
pub type Final = (Role, u32, FinalReport);

pub struct Proc {
    pub child: Child,
    pub pidfd: Option<PidFd>,
    reader: Option<JoinHandle<()>>,
    pub exit: Option<ExitStatus>,
}

/// How long a component may take to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(3);

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn poll_exit(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
            self.pidfd = None;
        }
        self.exit
    }

    /// SIGTERM to the whole process group (the child leads it), so a wrapper script's own
    /// children stop too.
    pub fn signal(&self, sig: i32) {
        if self.exit.is_some() {
            return;
        }
        // SAFETY: kill(2) on the group of a child we spawned and have not reaped yet.
        unsafe { libc::kill(-(self.child.id() as i32), sig) };
    }

    /// Stops the process: SIGTERM, then SIGKILL after [`STOP_TIMEOUT`]. Blocks on its pidfd.
    pub fn terminate(&mut self, what: &str) {
        if self.poll_exit().is_some() {
            return;
        }
        self.signal(libc::SIGTERM);
        let until = Instant::now() + STOP_TIMEOUT;
        while self.poll_exit().is_none() {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                tracing::warn!(
                    "{what} did not stop within {STOP_TIMEOUT:?} of SIGTERM: killing it"
                );
                self.signal(libc::SIGKILL);
                self.exit = self.child.wait().ok();
                self.pidfd = None;
                break;
            }
            wait_readable(self.pidfd.as_ref(), left.min(Duration::from_millis(100)));
        }
    }

    /// Waits for the stdout reader (after the process ended, it ends too).
    pub fn join_reader(&mut self) {
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}

/// Waits for a process's pidfd (sleeps without one).
fn wait_readable(fd: Option<&PidFd>, timeout: Duration) {
    match fd {
        Some(fd) => {
            fd.wait_exited(timeout);
        }
        None => std::thread::sleep(timeout),
    }
}

/// Starts instance `instance` of `role` with the plan in `plan_path`.
pub fn spawn(
    plan: &Plan,
    plan_path: &Path,
    component_exe: &Path,
    role: Role,
    instance: u32,
    finals: mpsc::Sender<Final>,
) -> Result<Proc, String> {
    let section = plan.section(role);
    let mut cmd = match section.executable() {
        Some(exe) => {
            let mut c = std::process::Command::new(plan.resolve_path(exe));
            c.args(section.args());
            c
        }
        None => {
            let mut c = std::process::Command::new(component_exe);
            c.arg("component")
                .arg(role.name())
                .arg("--plan")
                .arg(plan_path)
                .arg("--instance")
                .arg(instance.to_string());
            c
        }
    };
    cmd.env("TWIP_PLAN", plan_path)
        .env("TWIP_ROLE", role.name())
        .env("TWIP_INSTANCE", instance.to_string())
        .env("TWIP_SOURCE", role.source_id(instance).to_string())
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
    let pidfd = PidFd::open(child.id());
    let stdout = child.stdout.take().expect("stdout is piped");
    let tag = if instance == 0 {
        role.name().to_string()
    } else {
        format!("{}#{instance}", role.name())
    };
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            match line.strip_prefix(FINAL_PREFIX) {
                Some(json) => match serde_json::from_str::<FinalReport>(json) {
                    Ok(r) => {
                        let _ = finals.send((role, instance, r));
                    }
                    Err(e) => tracing::warn!("{tag}: unreadable final report: {e}"),
                },
                None => eprintln!("[{tag}] {line}"),
            }
        }
    });
    Ok(Proc {
        child,
        pidfd,
        reader: Some(reader),
        exit: None,
    })
}
