//! A real launch as a benchmark's measurement: the figures are those a user gets.

use std::path::Path;
use std::process::{Command, Stdio};
use twip_launcher::Summary;

/// Runs `exe launch FILE --quiet --summary-json JSON EXTRA…` (a real launch, with its own
/// iceoryx2 prefix) and reads its summary; a Ctrl-C of the bench is passed on to it (it then
/// reports what it measured).
pub fn run_launch(exe: &Path, file: &Path, extra: &[&str], json: &Path) -> Result<Summary, String> {
    let mut child = Command::new(exe)
        .arg("launch")
        .arg(file)
        .args(["--quiet", "--summary-json"])
        .arg(json)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("starting twip launch: {e}"))?;
    // Its output is read on threads: a full pipe must not stall it while we poll.
    let read = |pipe: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = vec![];
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut buf);
            }
            buf
        })
    };
    let stdout = read(child.stdout.take().map(|p| Box::new(p) as _));
    let stderr = read(child.stderr.take().map(|p| Box::new(p) as _));
    let mut forwarded = false;
    let status = loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if twip_rt::signals::termination_requested() && !forwarded {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
            forwarded = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let out = std::process::Output {
        status,
        stdout: stdout.join().unwrap_or_default(),
        stderr: stderr.join().unwrap_or_default(),
    };
    if !out.status.success() && twip_rt::signals::termination_requested() {
        return Err(format!(
            "interrupted while {} was starting: nothing measured",
            file.display()
        ));
    }
    if !out.status.success() {
        return Err(format!(
            "twip launch {} failed:\n{}{}",
            file.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let text = std::fs::read_to_string(json).map_err(|e| format!("{}: {e}", json.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json.display()))
}
