//! Runtime swaps, arbitration and supervision, through the real binary: scheduled swaps in
//! lockstep, an intruding controller, refused swaps, kills under `restart`, a killed
//! launcher, and the introspection commands.

mod common;

use common::*;
use std::path::Path;
use std::time::Duration;

const SWAPS: &str = "[run]\nclock = \"lockstep\"\nduration_s = 10.0\n\
[[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n\
[[swap]]\nat_s = 2.0\nrole = \"controller\"\nlaw = \"pole_placement\"\n\
[[swap]]\nat_s = 4.0\nrole = \"estimator\"\nimplementation = \"mock\"\n\
[[swap]]\nat_s = 6.0\nrole = \"controller\"\nlaw = \"lqr\"\n\
[[swap]]\nat_s = 8.0\nrole = \"estimator\"\nimplementation = \"real\"\n";

#[test]
fn scheduled_swaps_keep_the_robot_upright_add_no_torque_step_and_repeat_bit_for_bit() {
    let dir = scratch("swaps");
    let file = dir.join("swaps.toml");
    std::fs::write(&file, SWAPS).unwrap();
    let run = |tag: &str| {
        let log = dir.join(format!("{tag}.csv"));
        let (out, s) = launch(&file, &["--record", log.to_str().unwrap()], &dir, tag);
        assert!(out.status.success(), "{}", text(&out));
        (s, std::fs::read_to_string(log).unwrap())
    };
    let (a, log_a) = run("a");
    assert_eq!(a.outcome, Outcome::Completed, "{a:#?}");
    assert_eq!(a.cycles, Some(10_000));
    // Upright throughout.
    assert!(a.max_abs_tilt_rad.unwrap() < 0.1, "{a:#?}");
    // Every cycle had its command: no watchdog, no late command, a row per cycle.
    assert_eq!(a.watchdog_trips, Some(0), "{a:#?}");
    assert_eq!(a.late_commands, Some(0));
    assert_eq!(log_a.lines().count(), 10_001);
    assert!(a.intruders.is_empty(), "{a:#?}");
    // The four swaps happened at their cycles, each to the instance named.
    let swaps = &a.swaps;
    assert_eq!(swaps.len(), 4, "{a:#?}");
    let expect = [
        (2000, "controller#1 real (pole_placement)"),
        (4000, "estimator#1 mock"),
        (6000, "controller#2 real (lqr)"),
        (8000, "estimator#2 real (full_state_kalman)"),
    ];
    let (_, _, normal_max) = {
        let [p50, p99, max] = a.torque_steps_nm.expect("the motor output reported");
        (p50, p99, max)
    };
    for (sw, (cycle, to)) in swaps.iter().zip(expect) {
        assert!(sw.refused.is_none(), "{sw:#?}");
        assert_eq!(sw.switch_cycle, Some(cycle), "{sw:#?}");
        assert_eq!(sw.to, to);
        // The bound: at the switch cycle the command continues the previous one (bumpless
        // transfer, to rounding), and over the 20 cycles after it no step is larger than the
        // largest the loop takes by itself outside swaps. A swap then adds no transient the
        // motors and gears do not already see in normal running; without bumpless transfer
        // the kalman → mock swap alone stepped 0.53 N·m at the switch.
        let step = sw.torque_step_nm.unwrap();
        assert!(step < 1e-9, "torque step {step} N·m at {sw:#?}");
        let after = sw.max_torque_step_after_nm.unwrap();
        assert!(after <= normal_max, "{after} > {normal_max} after {sw:#?}");
    }
    // The command log agrees: the torque column has no step at the switch rows.
    let torque: Vec<f64> = log_a
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(5).unwrap().parse().unwrap())
        .collect();
    for (cycle, _) in expect {
        let cycle = cycle as usize;
        let d = (torque[cycle] - torque[cycle - 1]).abs();
        assert!(d < 1e-9, "logged step {d} at cycle {cycle}");
    }
    // The summary's largest torque is the largest the loop acted on, the logged one: the
    // standby instances' warm-ups (each swap's new controller computes on the live inputs
    // for 0.1 s before the switch) reach no motor and are not in it.
    let logged_max = torque.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    assert_eq!(a.max_abs_torque_nm, Some(logged_max), "{a:#?}");
    // Same launch file, same everything.
    let (b, log_b) = run("b");
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    assert_eq!(log_a, log_b, "the recorded logs differ");
    // A swap is not a no-op: without the swaps the trajectory differs.
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, SWAPS.split("[[swap]]").next().unwrap()).unwrap();
    let (_, p) = launch(&plain, &[], &dir, "plain");
    assert_ne!(p.trajectory_digest, a.trajectory_digest);
}

/// A plan for a hand-started controller that would push hard if anyone listened.
fn intruder_plan(launcher: u32, dir: &Path) -> std::path::PathBuf {
    let plan = std::env::temp_dir().join(format!("twip-{launcher}/plan.json"));
    let mut p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plan).unwrap()).unwrap();
    p["launch"]["controller"]["implementation"] = "mock".into();
    p["launch"]["controller"]["script"]["kind"] = "step".into();
    p["launch"]["controller"]["script"]["amplitude_nm"] = 2.0.into();
    let path = dir.join("intruder-plan.json");
    std::fs::write(&path, p.to_string()).unwrap();
    path
}

#[test]
fn a_hand_started_controller_is_ignored_and_named() {
    let dir = scratch("intruder");
    let file = dir.join("long.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 30.0\n\
         [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.5\n",
    )
    .unwrap();
    let (_, plain) = launch(&file, &[], &dir, "plain");
    let run = Running::start(&file, &[], &dir, "intruded");
    run.wait_running(5);
    // As `component --help` shows it: a second controller against the running launch.
    let mut intruder = twip()
        .args(["component", "controller", "--plan"])
        .arg(intruder_plan(run.pid(), &dir))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut seen = false;
    for _ in 0..200 {
        let Some(ps) = run.ps() else { break };
        let motor = ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["role"] == "motor")
            .cloned()
            .unwrap();
        // `twip ps` names it, on the motor output and as an instance of its own (from its
        // first status sample on).
        let listed = ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["managed"] == false && c["role"] == "controller");
        if motor["intruder_samples"].as_u64().unwrap_or(0) > 0 && listed {
            assert!(
                motor["intruder"]
                    .as_str()
                    .unwrap()
                    .starts_with("controller#")
            );
            seen = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (out, s) = run.finish();
    let _ = intruder.kill();
    let _ = intruder.wait();
    assert!(out.status.success(), "{}", text(&out));
    assert!(seen, "the motor output never reported the intruder");
    // It drove nothing: the trajectory is the one without it.
    assert_eq!(s.trajectory_digest, plain.trajectory_digest, "{s:#?}");
    let intruders = &s.intruders;
    assert_eq!(intruders.len(), 1, "{s:#?}");
    let i = &intruders[0];
    assert!(i.source.starts_with("controller#"));
    assert!(i.samples > 0);
    let by: Vec<&str> = i.seen_by.iter().map(String::as_str).collect();
    assert!(by.contains(&"motor#0"), "{by:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("INTRUDER"));
}

#[test]
fn refused_swaps_change_nothing() {
    let dir = scratch("refused");
    let never = dir.join("never_ready.sh");
    std::fs::write(&never, "#!/bin/sh\nexec sleep 30\n").unwrap();
    let quits = dir.join("quits.sh");
    std::fs::write(&quits, "#!/bin/sh\necho bad controller >&2\nexit 3\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    for s in [&never, &quits] {
        std::fs::set_permissions(s, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let file = dir.join("long.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 60.0\n\
         [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.5\n",
    )
    .unwrap();
    let (_, plain) = launch(&file, &[], &dir, "plain");
    let run = Running::start(&file, &[], &dir, "refused");
    run.wait_running(5);
    let pid = run.pid();
    let refused: [(&[&str], i32, &str); 7] = [
        (&["swap", "motor"], 1, "safety end"),
        (&["swap", "plant"], 1, "cannot be swapped"),
        (&["swap", "wheel"], 2, "unknown role"),
        (&["swap", "controller", "--law", "fuzzy"], 2, "unknown law"),
        (
            &["swap", "controller", "--set", "lqr.max_torq=2"],
            1,
            "max_torque_nm",
        ),
        (
            &[
                "swap",
                "controller",
                "--impl",
                never.to_str().unwrap(),
                "--set",
                "supervision.ready_timeout_s=0.5",
            ],
            1,
            "did not report ready",
        ),
        (
            &["swap", "controller", "--impl", quits.to_str().unwrap()],
            1,
            "exited during start-up",
        ),
    ];
    for (args, code, why) in refused {
        let out = twip_on(pid, args);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {}", text(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(why), "{args:?}: {err}");
    }
    // Still the instances it started with.
    let ps = run.ps().expect("still running");
    let sources: Vec<&str> = ps["components"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["active"] == true)
        .map(|c| c["source"].as_str().unwrap())
        .collect();
    assert!(sources.contains(&"controller#0"), "{ps:#}");
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.trajectory_digest, plain.trajectory_digest, "{s:#?}");
    let recorded = &s.swaps;
    assert!(recorded.iter().all(|sw| sw.refused.is_some()), "{s:#?}");
    assert!(s.intruders.is_empty(), "{s:#?}");
}

#[test]
fn killed_components_restart_drive_zero_volts_and_the_robot_balances_again() {
    let dir = scratch("restart");
    let file = dir.join("restart.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"realtime\"\nduration_s = 60.0\n\
         [sensor.supervision]\non_failure = \"restart\"\n\
         [estimator.supervision]\non_failure = \"restart\"\n\
         [controller.supervision]\non_failure = \"restart\"\nmax_restarts = 25\n",
    )
    .unwrap();
    let run = Running::start(&file, &[], &dir, "kills");
    run.wait_running(5);
    // Each role in turn, then the controller again and again: 22 kills and relaunches.
    let mut victims = vec!["controller", "estimator", "sensor"];
    victims.extend(std::iter::repeat_n("controller", 19));
    for (n, role) in victims.iter().enumerate() {
        let pid = run.active_pid(role);
        kill9(pid);
        // Until a new instance of the role is active and publishing.
        let back = run.wait_until(|ps| Running::replaced(ps, role, pid, 20));
        assert!(
            back.is_some(),
            "kill {n} ({role}): no new instance took over"
        );
    }
    // Let the last one balance a while, then stop the launch as a user would.
    std::thread::sleep(Duration::from_millis(500));
    let ps = run.ps().unwrap();
    // SAFETY: SIGINT to the launcher of this test.
    unsafe { libc::kill(run.pid() as i32, libc::SIGINT) };
    let launcher = run.pid();
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Interrupted, "{s:#?}");
    let restarts = &s.restarts;
    assert_eq!(restarts.len(), victims.len(), "{s:#?}");
    // Every kill cut the motors to 0 V by the watchdog (the motor output's own record).
    // How fast is a figure for the benchmark and the notes (2.8 periods here): a test on a
    // loaded 2-core machine checks that it happened, and after the killed role's last
    // command rather than never.
    for r in restarts {
        assert!(r.new != r.dead);
        if r.role != "sensor" {
            let p = r
                .zero_volts_after_periods
                .unwrap_or_else(|| panic!("no 0 V after {r:#?}"));
            assert!(p > 2.0, "{r:#?}");
        }
    }
    // The robot balanced again after each (upright at the end, and never fell).
    assert_eq!(s.disarm_events, Some(0), "{s:#?}");
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    // 22 dead instances, none left in iceoryx2: a dead node's ports were removed before its
    // replacement started (or the 9th controller could not have opened its publisher).
    let nodes = std::fs::read_dir("/tmp/iceoryx2/nodes")
        .map(|d| {
            d.flatten()
                .filter(|e| {
                    e.file_name()
                        .to_string_lossy()
                        .starts_with(&format!("twip{launcher}_"))
                })
                .count()
        })
        .unwrap_or(0);
    assert_eq!(nodes, 0, "iceoryx2 node files of the launch remain");
    assert!(leftovers(launcher).is_empty(), "{:?}", leftovers(launcher));
    let _ = ps;
}

#[test]
fn a_killed_launcher_leaves_no_children_and_nothing_behind() {
    let dir = scratch("launcher_kill");
    for n in 0..5 {
        let run = Running::start(
            Path::new("launch/desktop.toml"),
            &[],
            &dir,
            &format!("k{n}"),
        );
        let ps = run.wait_running(5);
        let pids: Vec<u32> = ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["pid"].as_u64().unwrap() as u32)
            .collect();
        let launcher = run.pid();
        kill9(launcher);
        let mut child = run.child;
        let _ = child.wait();
        // Every component stops (SIGTERM from its parent's death), the motors at 0 V first
        // thing, and the last one out removes the launch's leftovers.
        let mut gone = false;
        for _ in 0..300 {
            let alive = pids
                .iter()
                .filter(|p| Path::new(&format!("/proc/{p}")).exists())
                .filter(|p| {
                    std::fs::read_to_string(format!("/proc/{p}/stat"))
                        .map(|s| !s.contains(") Z "))
                        .unwrap_or(false)
                })
                .count();
            if alive == 0 && leftovers(launcher).is_empty() {
                gone = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(
            gone,
            "after killing launcher {launcher}: leftovers {:?}",
            leftovers(launcher)
        );
    }
    // And the next launch starts cleanly.
    let short = dir.join("short.toml");
    std::fs::write(&short, "[run]\nclock = \"lockstep\"\nduration_s = 0.5\n").unwrap();
    let (out, s) = launch(&short, &[], &dir, "next");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.cycles, Some(500));
}

#[test]
fn a_swap_by_hand_and_the_introspection_commands_on_a_realtime_launch() {
    let dir = scratch("introspect");
    let run = Running::start(
        Path::new("launch/desktop.toml"),
        &["--duration", "30"],
        &dir,
        "rt",
    );
    let ps = run.wait_running(5);
    let pid = run.pid();
    let comps = ps["components"].as_array().unwrap();
    assert_eq!(comps.len(), 5, "{ps:#}");
    for role in ["motor", "controller", "estimator", "sensor", "plant"] {
        let c = comps.iter().find(|c| c["role"] == role).unwrap();
        assert_eq!(c["instance"], 0);
        assert_eq!(c["active"], true);
        assert!(c["pid"].as_u64().unwrap() > 0);
    }
    assert_eq!(ps["clock"], "realtime");

    // topics: every topic of the registry, with its type and ports.
    let out = twip_on(pid, &["topics", "--json", "--window", "0.3"]);
    assert!(out.status.success(), "{}", text(&out));
    let topics: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = topics
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "twip/control/torque")
        .unwrap();
    assert_eq!(t["type"], "twip::TorqueCommand");
    assert_eq!(t["bytes"], 72);
    assert!(t["publishers"].as_u64().unwrap() >= 1);
    assert!(t["rate_hz"].as_f64().unwrap() > 0.0, "{t:#}");

    // echo: decoded samples with their source and cycle.
    let out = twip_on(pid, &["echo", "twip/estimator/state", "-n", "3", "--json"]);
    assert!(out.status.success(), "{}", text(&out));
    let samples: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(samples.len(), 3);
    assert!(samples[1]["header"]["cycle"].as_u64() > samples[0]["header"]["cycle"].as_u64());
    assert_eq!(samples[0]["header"]["source"], 3, "estimator#0");
    assert!(samples[0]["x"].as_array().unwrap().len() == 4);

    // hz: the plant's rate and jitter from its stamps.
    let out = twip_on(
        pid,
        &[
            "hz",
            "twip/plant/state",
            "--window",
            "0.5",
            "--reports",
            "1",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let hz: serde_json::Value = serde_json::from_slice(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .next()
            .unwrap()
            .as_bytes(),
    )
    .unwrap();
    assert_eq!(hz["source"], "plant#0");
    assert!(hz["samples"].as_u64().unwrap() > 10, "{hz:#}");
    assert!(hz["period_ms"]["p50"].as_f64().unwrap() > 0.0);

    // A swap by hand, while it runs.
    let out = twip_on(
        pid,
        &["swap", "controller", "--law", "pole_placement", "--json"],
    );
    assert!(out.status.success(), "{}", text(&out));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["ok"], true, "{r:#}");
    let switch = r["swap"]["switch_cycle"].as_u64().unwrap();
    assert_eq!(r["swap"]["to"], "controller#1 real (pole_placement)");
    // The old instance is gone, the new one is active.
    let mut switched = false;
    for _ in 0..200 {
        let ps = run.ps().unwrap();
        let c: Vec<&serde_json::Value> = ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["role"] == "controller")
            .collect();
        if c.len() == 1 && c[0]["instance"] == 1 && c[0]["active"] == true {
            switched = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(switched);
    // SAFETY: SIGINT to the launcher of this test.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    let sw = &s.swaps[0];
    assert_eq!(sw.switch_cycle, Some(switch));
    // (The torque step at a realtime switch is a figure, not an assertion: when the previous
    // cycle's command was late there is nothing to continue, and the step is the two laws'
    // difference; the lockstep test holds the bound.)
    assert!(sw.refused.is_none(), "{sw:#?}");
    let c1 = s
        .components
        .iter()
        .find(|c| c.source == "controller#1")
        .unwrap();
    assert_eq!(c1.activations.first(), Some(&switch), "{c1:#?}");
    // Nothing to ask once it is over.
    let out = twip_on(pid, &["ps"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no running twip launch"));
}

#[test]
fn a_hung_component_is_killed_and_restarted() {
    // SIGSTOP: the process lives, its pidfd says nothing, only its silence tells.
    let dir = scratch("hung");
    let file = dir.join("hung.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"realtime\"\nduration_s = 60.0\n\
         [controller.supervision]\non_failure = \"restart\"\n",
    )
    .unwrap();
    let run = Running::start(&file, &[], &dir, "hung");
    run.wait_running(5);
    let pid = run.active_pid("controller");
    // SAFETY: kill(2) on a process of this test's launch.
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    let replaced = run
        .wait_until(|ps| Running::replaced(ps, "controller", pid, 0))
        .is_some();
    // SAFETY: SIGINT to the launcher of this test.
    unsafe { libc::kill(run.pid() as i32, libc::SIGINT) };
    let (out, s) = run.finish();
    assert!(
        replaced,
        "the hung controller was not replaced: {}",
        text(&out)
    );
    let r = &s.restarts[0];
    assert_eq!(r.dead, "controller#0", "{s:#?}");
    assert!(r.exit.contains("SIGKILL"), "{r:#?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("hung"));
}

#[test]
fn lockstep_recovers_from_a_killed_controller_and_estimator() {
    // Time stands still while a component is gone; the restarted one gets the state of the
    // cycle the loop stopped at, published again, and the run completes.
    let dir = scratch("lockstep_restart");
    let file = dir.join("ls.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 60.0\n\
         [controller.supervision]\non_failure = \"restart\"\n\
         [estimator.supervision]\non_failure = \"restart\"\n",
    )
    .unwrap();
    let run = Running::start_logged(&file, &[], &dir, "ls");
    run.wait_running(5);
    for role in ["controller", "estimator"] {
        let pid = run.active_pid(role);
        kill9(pid);
        let back = run.wait_until(|ps| Running::replaced(ps, role, pid, 0));
        assert!(back.is_some(), "no new {role}");
    }
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.cycles, Some(60_000));
    assert_eq!(s.restarts.len(), 2);
    assert!(s.max_abs_tilt_rad.unwrap() < 0.1, "{s:#?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("publishing the state of cycle"),
        "{}",
        text(&out)
    );
}

#[test]
fn a_death_during_a_swap_and_a_second_instance_zero_are_handled() {
    let dir = scratch("swap_deaths");
    let run = Running::start(
        Path::new("launch/desktop.toml"),
        &["--duration", "60"],
        &dir,
        "deaths",
    );
    run.wait_running(5);
    let pid = run.pid();
    let swap = |warmup: &str| {
        twip()
            .args([
                "swap",
                "controller",
                "--law",
                "pole_placement",
                "--warmup",
                warmup,
                "--launch",
            ])
            .arg(pid.to_string())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let wait_for =
        |what: &dyn Fn(&serde_json::Value) -> bool| run.wait_until(what).expect("timed out");
    let controllers = |ps: &serde_json::Value| -> Vec<serde_json::Value> {
        ps["components"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["role"] == "controller" && c["managed"] == true)
            .cloned()
            .collect()
    };
    // 1. The replacement dies while it warms up: the swap is refused, the old one drives on.
    let client = swap("3");
    let ps = wait_for(&|ps| controllers(ps).len() == 2);
    let new = controllers(&ps)
        .into_iter()
        .find(|c| c["instance"] == 1)
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    kill9(new["pid"].as_u64().unwrap() as u32);
    let out = client.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("before the switch"));
    let ps = run.ps().unwrap();
    let c = controllers(&ps);
    assert_eq!(c.len(), 1, "{ps:#}");
    assert_eq!(c[0]["source"], "controller#0");
    // 2. The one being replaced dies while its replacement warms up: the replacement takes
    // over at once (the swap completes), the motors are driven on.
    let client = swap("3");
    let ps = wait_for(&|ps| controllers(ps).len() == 2);
    let old = controllers(&ps)
        .into_iter()
        .find(|c| c["instance"] == 0)
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    kill9(old["pid"].as_u64().unwrap() as u32);
    let out = client.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    // 3. A second process claiming the active identity is refused.
    let plan = std::env::temp_dir().join(format!("twip-{pid}/plan.json"));
    let active = controllers(&run.ps().unwrap())[0]["instance"].to_string();
    let out = twip()
        .args(["component", "controller", "--plan"])
        .arg(&plan)
        .args(["--instance", &active])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("already runs in this launch"),
        "{}",
        text(&out)
    );
    // SAFETY: SIGINT to the launcher of this test.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    // Nobody was an intruder, and the robot never fell.
    assert!(s.intruders.is_empty(), "{s:#?}");
    assert_eq!(s.disarm_events, Some(0), "{s:#?}");
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    let swaps = &s.swaps;
    assert!(swaps[0].refused.is_some(), "{s:#?}");
    assert!(swaps[1].refused.is_none(), "{s:#?}");
}

#[test]
fn a_swap_to_a_stateful_law_repeats_bit_for_bit() {
    // A PID's integrator and derivative filter carry the warm-up's history into the switch:
    // the lockstep loop waits for the standby during its warm-up, so that it sees every input.
    let dir = scratch("pid_swap");
    let file = dir.join("pid.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 3.0\n\
         [[swap]]\nat_s = 1.0\nrole = \"controller\"\nlaw = \"pid\"\nwarmup_s = 0.3\n\
         [[swap]]\nat_s = 2.0\nrole = \"controller\"\nlaw = \"lqr\"\n",
    )
    .unwrap();
    let (_, a) = launch(&file, &[], &dir, "a");
    let (_, b) = launch(&file, &[], &dir, "b");
    assert_eq!(a.outcome, Outcome::Completed, "{a:#?}");
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    assert_eq!(a.seq_gaps, 0, "{a:#?}");
    assert_eq!(a.swaps.len(), 2, "{a:#?}");
    assert!(a.max_abs_tilt_rad.unwrap() < 0.1, "{a:#?}");
}

#[test]
fn a_component_stopped_and_continued_carries_on() {
    // Stopping and continuing a component (kill -STOP/-CONT, a debugger attaching) ends its
    // blocked wait with EINTR: no stop request, so it must go on waiting (each one used to
    // exit, and the run with it). The launcher still ends the run on one (see its wait).
    let dir = scratch("stop_cont");
    let file = dir.join("sc.toml");
    std::fs::write(&file, "[run]\nclock = \"lockstep\"\nduration_s = 40.0\n").unwrap();
    let run = Running::start(&file, &[], &dir, "sc");
    run.wait_running(5);
    let pids: Vec<u32> = ["sensor", "estimator", "controller", "motor", "plant"]
        .iter()
        .map(|r| run.active_pid(r))
        .collect();
    for pid in pids {
        // SAFETY: kill(2) on a process of this test's launch.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        std::thread::sleep(std::time::Duration::from_millis(50));
        // SAFETY: as above.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.cycles, Some(40_000));
    assert!(s.restarts.is_empty(), "{:#?}", s.restarts);
}
