//! Helpers shared by the integration tests: run the real `twip` binary as a user would.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn twip() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_twip"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c.env_remove("RUST_LOG");
    c
}

/// A scratch directory unique to this test process and name, removed when the test passes
/// (kept after a failure, for a look at what the test wrote).
pub fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("twip-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for a look", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

pub fn text(o: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `twip launch FILE --quiet --summary-json DIR/TAG.json ARGS`, and that JSON's path.
fn launch_command(file: &Path, args: &[&str], dir: &Path, tag: &str) -> (Command, PathBuf) {
    let json = dir.join(format!("{tag}.json"));
    let mut c = twip();
    c.arg("launch")
        .arg(file)
        .arg("--quiet")
        .arg("--summary-json")
        .arg(&json)
        .args(args);
    (c, json)
}

#[allow(unused_imports)]
pub use twip_launcher::summary::{Outcome, Summary};

fn read_summary(json: &Path, out: &Output) -> Summary {
    std::fs::read_to_string(json)
        .map(|t| {
            serde_json::from_str(&t)
                .unwrap_or_else(|e| panic!("{}: not a summary: {e}\n{t}", json.display()))
        })
        .unwrap_or_else(|e| panic!("no summary ({e}):\n{}", text(out)))
}

/// Runs `twip launch FILE --summary-json ... ARGS` and returns (output, summary).
pub fn launch(file: &Path, args: &[&str], dir: &Path, tag: &str) -> (Output, Summary) {
    let (mut c, json) = launch_command(file, args, dir, tag);
    let out = c.output().unwrap();
    let summary = read_summary(&json, &out);
    (out, summary)
}

/// A launch running in the background, as a user starts one in another terminal.
pub struct Running {
    pub child: std::process::Child,
    pub json: PathBuf,
}

impl Running {
    pub fn start(file: &Path, args: &[&str], dir: &Path, tag: &str) -> Running {
        Running::spawn(launch_command(file, args, dir, tag))
    }

    /// The same with twip's INFO lines on stderr (`--quiet` hides them otherwise).
    pub fn start_logged(file: &Path, args: &[&str], dir: &Path, tag: &str) -> Running {
        let (mut c, json) = launch_command(file, args, dir, tag);
        c.env("RUST_LOG", "warn,twip=info");
        Running::spawn((c, json))
    }

    fn spawn((mut c, json): (Command, PathBuf)) -> Running {
        let child = c
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        Running { child, json }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// `twip ps --json` of this launch (None until its launcher answers).
    pub fn ps(&self) -> Option<serde_json::Value> {
        let out = twip()
            .args(["ps", "--json", "--launch", &self.pid().to_string()])
            .output()
            .unwrap();
        if !out.status.success() {
            return None;
        }
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
        let l = v.as_array()?.first()?.clone();
        l.get("components").is_some().then_some(l)
    }

    /// Waits until every role has a running, active instance; returns `twip ps`.
    pub fn wait_running(&self, roles: usize) -> serde_json::Value {
        for _ in 0..600 {
            if let Some(ps) = self.ps() {
                let active = ps["components"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|c| c["active"] == true && c["state"] == "running")
                    .count();
                if active >= roles {
                    return ps;
                }
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        panic!("the launch did not start");
    }

    /// Polls `twip ps` until `what` holds (at most ~10 s); returns that `ps`, or None.
    pub fn wait_until(
        &self,
        what: impl Fn(&serde_json::Value) -> bool,
    ) -> Option<serde_json::Value> {
        for _ in 0..1000 {
            if let Some(ps) = self.ps()
                && what(&ps)
            {
                return Some(ps);
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        None
    }

    /// Whether `ps` shows an active instance of `role` other than `pid` that has run `cycles`.
    pub fn replaced(ps: &serde_json::Value, role: &str, pid: u32, cycles: u64) -> bool {
        ps["components"].as_array().unwrap().iter().any(|c| {
            c["role"] == role
                && c["active"] == true
                && c["pid"].as_u64() != Some(pid as u64)
                && c["cycles"].as_u64().unwrap_or(0) >= cycles
        })
    }

    /// The PID of the active instance of a role.
    pub fn active_pid(&self, role: &str) -> u32 {
        let ps = self.ps().expect("the launcher answers");
        ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["role"] == role && c["active"] == true)
            .unwrap_or_else(|| panic!("no active {role}: {ps:#}"))["pid"]
            .as_u64()
            .unwrap() as u32
    }

    /// Waits for the launch to end; returns its output and summary.
    pub fn finish(self) -> (Output, Summary) {
        let out = self.child.wait_with_output().unwrap();
        let summary = read_summary(&self.json, &out);
        (out, summary)
    }
}

/// Runs `twip ARGS` against a launch and returns the output.
pub fn twip_on(launch: u32, args: &[&str]) -> Output {
    twip()
        .args(args)
        .arg("--launch")
        .arg(launch.to_string())
        .output()
        .unwrap()
}

/// SIGKILL, as a crash.
pub fn kill9(pid: u32) {
    // SAFETY: kill(2) on a process of this test's launch.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
}

/// Files of a launch prefix left in iceoryx2's directories and the run directory.
pub fn leftovers(launcher: u32) -> Vec<String> {
    let prefix = format!("twip{launcher}_");
    let mut found = vec![];
    for dir in ["/dev/shm", "/tmp/iceoryx2/nodes", "/tmp/iceoryx2/services"] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with(&prefix) {
                    found.push(format!("{dir}/{n}"));
                }
            }
        }
    }
    let run = std::env::temp_dir().join(format!("twip-{launcher}"));
    if run.exists() {
        found.push(run.display().to_string());
    }
    found
}

/// `twip diagnose LOG ARGS… --json DIR/STEM.json`, which must succeed: its report and its
/// Markdown.
pub fn diagnose_report(dir: &Path, log: &Path, args: &[&str]) -> (twip_diagnosis::Report, String) {
    let json = dir.join(format!(
        "{}.json",
        log.file_stem().unwrap().to_string_lossy()
    ));
    let out = twip()
        .arg("diagnose")
        .arg(log)
        .arg("--json")
        .arg(&json)
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let md = String::from_utf8_lossy(&out.stdout).into_owned();
    let text = std::fs::read_to_string(&json).unwrap();
    let report =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("not a report: {e}\n{text}"));
    (report, md)
}
