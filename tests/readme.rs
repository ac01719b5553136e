//! Every indented command of the README and of the docs (`docs/`, in the order of its
//! `SUMMARY.md`) runs as written, against the `twip` binary, in one scratch folder (with
//! `launch/` and `tests/` linked in), and succeeds. A command that runs until Ctrl-C gets a
//! SIGINT after a while and must then exit 0. The live-launch commands (`twip ps`, `swap`,
//! `topics`, `echo`, `hz`) run against the README's own `twip launch`.
//!
//! The scratch folder is also this test's TMPDIR: a launch's run directory, by which `twip ps`
//! and `twip swap` find launches, lives there, so the commands see only this test's launch
//! although other tests launch at the same time.

mod common;

use common::*;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Lines that are not commands to run, and why.
const NOT_RUN: &[(&str, &str)] = &[
    (
        "cargo nextest run --workspace",
        "the test command itself: .ci/run runs it",
    ),
    (
        "twip teleop",
        "reads keys from a terminal; tests/drive.rs drives it through a pseudo-terminal",
    ),
    (
        "cargo install cargo-fuzz",
        "installs a tool; the fuzz targets need a nightly toolchain, which CI does not have",
    ),
    (
        "cargo +nightly fuzz run launch_file --fuzz-dir fuzz -- -max_total_time=60",
        "nightly only; tests/parsers.rs runs the same checks on the stable toolchain",
    ),
];

/// The README, then every chapter of `docs/` in the order of its `SUMMARY.md`.
fn documents() -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let summary = std::fs::read_to_string(root.join("docs/SUMMARY.md")).unwrap();
    let mut docs = vec!["README.md".to_string()];
    for line in summary.lines() {
        if let Some(link) = line.split("](").nth(1).and_then(|l| l.split(')').next())
            && !link.starts_with("..")
        {
            docs.push(format!("docs/{link}"));
        }
    }
    // Every chapter is in the book: none is left out of this test.
    for e in std::fs::read_dir(root.join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") && name != "SUMMARY.md" {
            assert!(
                docs.contains(&format!("docs/{name}")),
                "docs/{name} is not in docs/SUMMARY.md"
            );
        }
    }
    docs
}

/// (where: file and line, the line, twip's arguments) of every indented command.
fn readme_commands() -> Vec<(String, String, Vec<String>)> {
    let mut out = vec![];
    for doc in documents() {
        let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(&doc))
            .unwrap_or_else(|e| panic!("{doc}: {e}"));
        for (i, line) in text.lines().enumerate() {
            let Some(cmd) = line.strip_prefix("    ") else {
                continue;
            };
            let at = format!("{doc} line {}", i + 1);
            // A trailing comment starts after two spaces.
            let cmd = cmd.split("  #").next().unwrap().trim();
            if NOT_RUN.iter().any(|(c, _)| *c == cmd) {
                continue;
            }
            let args = if let Some(rest) = cmd.strip_prefix("cargo run --release -- ") {
                rest
            } else if cmd == "cargo run --release --" {
                ""
            } else if let Some(rest) = cmd.strip_prefix("twip ") {
                rest
            } else if cmd.starts_with("cargo ") {
                panic!("{at}: `{cmd}` is neither run by this test nor listed in NOT_RUN");
            } else {
                continue;
            };
            assert!(
                !args.contains('"') && !args.contains('\''),
                "{at}: quoting is not supported here"
            );
            out.push((
                at,
                cmd.to_string(),
                args.split_whitespace().map(str::to_string).collect(),
            ));
        }
    }
    out
}

/// A synopsis shows optional parts in brackets: `[--seed N]`.
fn is_synopsis(args: &[String]) -> bool {
    args.iter().any(|a| a.starts_with("[-"))
}

fn command(dir: &Path, args: &[String]) -> Command {
    let mut c = twip();
    c.current_dir(dir).env("TMPDIR", dir).args(args);
    c
}

fn interrupt_after(mut child: Child, after: Duration) -> Output {
    std::thread::sleep(after);
    assert!(
        child.try_wait().unwrap().is_none(),
        "it should still run before Ctrl-C"
    );
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    child.wait_with_output().unwrap()
}

/// Runs a command that ends by itself, failing (not hanging) if it has not after `limit`.
fn run_bounded(dir: &Path, args: &[String], limit: Duration) -> Output {
    let child = spawn(dir, args);
    let pid = child.id();
    // Collect the output on another thread (a full pipe would stall the command).
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: a signal to our own child.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            panic!("`twip {}` still runs after {limit:?}", args.join(" "));
        }
    }
}

/// Ctrl-C to a command that runs until it, once it has printed its first line of output
/// (then it is running and has installed its signal handling; a fixed sleep would race a
/// slow start on a loaded machine).
fn interrupt_after_first_line(dir: &Path, args: &[String]) -> Output {
    use std::io::{BufRead, BufReader};
    let mut child = spawn(dir, args);
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut lines = vec![];
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(());
            lines.push(line);
        }
        lines
    });
    let first = rx.recv_timeout(Duration::from_secs(120));
    assert!(
        first.is_ok(),
        "`twip {}` printed nothing in 120 s",
        args.join(" ")
    );
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let mut out = child.wait_with_output().unwrap();
    out.stdout = (reader.join().unwrap().join("\n") + "\n").into_bytes();
    out
}

fn spawn(dir: &Path, args: &[String]) -> Child {
    command(dir, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// A launch that runs until Ctrl-C, stopped (SIGKILL, its components follow it) if the test
/// fails before it sends the Ctrl-C: a failed test must not leave a robot running.
struct Background(Option<Child>);

impl Background {
    fn take(mut self) -> Child {
        self.0.take().expect("still running")
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Ctrl-C to a running launch: it stops its components and exits 0 with its summary.
fn stop(launch: Background) {
    let out = interrupt_after(launch.take(), Duration::from_millis(500));
    assert!(out.status.success(), "the README's launch: {}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("twip: stopped"),
        "{}",
        text(&out)
    );
}

/// Whether `twip launch ARGS` runs until Ctrl-C: no `--duration`, and a launch file (the
/// desktop's by default) whose `[run]` has no `duration_s`.
fn runs_until_ctrl_c(args: &[String]) -> bool {
    if args.iter().any(|a| a == "--duration") {
        return false;
    }
    let file = args
        .get(1)
        .filter(|a| !a.starts_with('-'))
        .map_or("launch/desktop.toml", String::as_str);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join(file)).unwrap_or_default();
    let v: toml::Table = toml::from_str(&text).unwrap_or_default();
    v.get("run").and_then(|r| r.get("duration_s")).is_none()
}

/// Waits until `twip ps` (in this TMPDIR) shows every role of the desktop launch running.
fn wait_running(dir: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        let out = command(dir, &["ps".into(), "--json".into()])
            .output()
            .unwrap();
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
            let running = v[0]["components"].as_array().map_or(0, |c| {
                c.iter()
                    .filter(|c| c["state"] == "running" && c["active"] == true)
                    .count()
            });
            if running >= 5 {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("the README's `twip launch` did not start");
}

#[test]
fn every_readme_command_runs_as_written() {
    let dir = scratch("readme");
    // The launch files, and the test data the README diagnoses (the EMPS log).
    for linked in ["launch", "tests"] {
        std::os::unix::fs::symlink(
            Path::new(env!("CARGO_MANIFEST_DIR")).join(linked),
            dir.join(linked),
        )
        .unwrap();
    }
    let commands = readme_commands();
    assert!(commands.len() >= 15, "{commands:?}");
    let live = ["ps", "swap", "topics", "echo", "hz"];
    let mut launch: Option<Background> = None;
    let mut desktop: Option<Vec<String>> = None;
    let mut ran = 0;
    for (line, cmd, args) in &commands {
        if is_synopsis(args) {
            continue;
        }
        let first = args.first().map(String::as_str).unwrap_or("");
        let until_ctrl_c = (first == "launch" && runs_until_ctrl_c(args)) || first == "hz";
        if !live.contains(&first)
            && let Some(l) = launch.take()
        {
            stop(l);
        }
        if first == "launch" && until_ctrl_c {
            launch = Some(Background(Some(spawn(&dir, args))));
            wait_running(&dir);
            // The live commands of the docs run against the README's first launch.
            desktop.get_or_insert_with(|| args.clone());
            ran += 1;
            continue;
        }
        if live.contains(&first) && launch.is_none() {
            // "While the robot balances": the README's first command, running again.
            let Some(desktop) = &desktop else {
                panic!("{line}: `{cmd}` needs a running launch, and none came before");
            };
            launch = Some(Background(Some(spawn(&dir, desktop))));
            wait_running(&dir);
        }
        let out = if until_ctrl_c {
            interrupt_after_first_line(&dir, args)
        } else {
            run_bounded(&dir, args, Duration::from_secs(600))
        };
        assert!(out.status.success(), "{line}: `{cmd}`: {}", text(&out));
        ran += 1;
    }
    if let Some(l) = launch.take() {
        stop(l);
    }
    assert!(ran >= 15, "{ran}");
    // What the commands promise to write.
    for f in ["run.json", "run.csv", "report.json", "figures"] {
        assert!(dir.join(f).exists(), "{f} was not written");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["accepted"][0], "back_emf",
        "the walkthrough's log has back-EMF: {:#}",
        report["accepted"]
    );
}

/// The effects blocks of docs/diagnosis.md are `launch/effects/every_effect.toml` and
/// `parameter_file_off.toml` (after their two comment lines), so the documentation and the
/// shipped examples cannot drift apart.
#[test]
fn readme_effects_block_is_the_shipped_example() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("docs/diagnosis.md")).unwrap();
    for example in ["every_effect.toml", "parameter_file_off.toml"] {
        let file = std::fs::read_to_string(root.join("launch/effects").join(example)).unwrap();
        let body: String = file.lines().skip(2).map(|l| format!("{l}\n")).collect();
        assert!(
            doc.contains(&format!("```toml\n{body}```")),
            "an effects block of docs/diagnosis.md differs from launch/effects/{example}"
        );
    }
    for entry in std::fs::read_dir(root.join("launch/effects")).unwrap() {
        let path = entry.unwrap().path();
        twip_model::effects::Effects::load(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}
