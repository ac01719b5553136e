//! The full five-process pipeline over iceoryx2, as `twip launch` runs it.

mod common;

use common::*;
use std::path::Path;

#[test]
fn lockstep_balances_through_a_push_and_repeats_bit_for_bit() {
    let dir = scratch("lockstep");
    let file = Path::new("launch/lockstep.toml");
    let (out, a) = launch(file, &[], &dir, "a");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(a.outcome, Outcome::Completed, "{a:#?}");
    assert_eq!(a.cycles, Some(10_000), "10 s at 1 kHz");
    assert!(a.sim_time_s.unwrap() >= 10.0 - 1e-9);

    // Stays upright and settles within 3 s after the push.
    assert!(a.max_abs_tilt_rad.unwrap() < 0.2, "{a:#?}");
    let push = &a.pushes[0];
    assert_eq!(push.at_s, 3.0);
    assert!(push.max_abs_tilt_rad < 0.2, "{a:#?}");
    let settle = push.settle_time_s.expect("it settled");
    assert!(settle < 3.0, "settled {settle} s after the push");
    // The push really moved it (not a no-op run): the controller worked for it.
    assert!(a.max_abs_torque_nm.unwrap() > 0.5, "{a:#?}");
    assert_eq!(a.seq_gaps, 0, "lockstep must not lose a sample");
    assert_eq!(a.faults, 0);
    // Every component counted its heap allocations over the 9 000 cycles after its warm-up:
    // one a cycle, the Arc iceoryx2 0.10 allocates in every Publisher::loan (its output), plus
    // the status sample's every 100 ms; nothing of twip's own (the wait is a ppoll: the WaitSet
    // allocated twice a wake). See docs/benchmarks.md.
    for c in &a.components {
        let alloc = c.steady_allocations.unwrap_or_else(|| panic!("{c:#?}"));
        assert!(alloc.cycles >= 8_990, "{c:#?}");
        assert!(
            alloc.allocations <= alloc.cycles + alloc.cycles / 50,
            "more than the loan's allocation a cycle: {c:#?}"
        );
    }
    // Every stage's cycle is broken down (wake-up, work, publish) over every output it
    // published, the same outputs its latency counts.
    for c in a.components.iter().filter(|c| c.role != "plant") {
        let b = c
            .cycle_breakdown
            .unwrap_or_else(|| panic!("no breakdown: {c:#?}"));
        assert_eq!(b.work.count, c.latency.count, "{c:#?}");
        assert_eq!(b.wake.count, b.work.count, "{c:#?}");
        assert_eq!(b.publish.count, b.work.count, "{c:#?}");
        assert!(b.wake.p50_ns > 0 && b.publish.p50_ns > 0, "{c:#?}");
    }
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("; the biggest: "),
        "{}",
        text(&out)
    );

    // Same launch file, same seed: identical trajectory and numbers.
    let (out, b) = launch(file, &[], &dir, "b");
    assert!(out.status.success(), "{}", text(&out));
    assert!(a.trajectory_digest.is_some());
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    assert_eq!(a.max_abs_tilt_rad, b.max_abs_tilt_rad);
    assert_eq!(a.rms_tilt_rad, b.rms_tilt_rad);
    assert_eq!(a.max_abs_torque_nm, b.max_abs_torque_nm);
    assert_eq!(a.max_abs_motor_torque_nm, b.max_abs_motor_torque_nm);
    assert_eq!(a.cycles, b.cycles);
    assert_eq!(a.settle_time_s, b.settle_time_s);
}

#[test]
fn realtime_runs_at_the_control_rate_and_reports_latency() {
    let dir = scratch("realtime");
    let (out, s) = launch(
        Path::new("launch/desktop.toml"),
        &["--duration", "2"],
        &dir,
        "rt",
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.clock, "realtime");
    assert_eq!(s.cycles, Some(2000));
    // Wall time follows simulated time (paced, not free-running); the bound is loose on
    // purpose: this is a behaviour check, the timing figures belong to the benchmark.
    assert!(s.wall_time_s > 1.9, "{s:#?}");
    let lat = s.latency_sensor_to_motor.expect("the motor reported");
    assert!(lat.count > 0, "{s:#?}");
    let p50 = lat.p50_ns;
    let p99 = lat.p99_ns;
    assert!(p50 > 0 && p99 >= p50, "{lat:#?}");
    // Every component produced its final report and exited cleanly.
    for c in &s.components {
        assert_eq!(c.exit, "exit status: 0", "{c:#?}");
    }
    let out = String::from_utf8_lossy(&out.stdout);
    assert!(out.contains("sensor→motor p50"), "{out}");
}

#[test]
fn mock_estimator_and_scripted_controller_run_the_same_pipeline() {
    // Truth passthrough + a scripted zero torque: nothing balances the robot, so it falls and
    // the fall cutoff must disarm; the run itself must still complete cleanly.
    let dir = scratch("mocks");
    let file = dir.join("mocks.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 3.0\n\
         [estimator]\nimplementation = \"mock\"\n\
         [controller]\nimplementation = \"mock\"\n[controller.script]\nkind = \"step\"\namplitude_nm = 0.3\nstart_s = 0.5\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.05, 0.0]\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "m");
    // The run completed, and it says the robot fell: exit 3.
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert!(s.max_abs_tilt_rad.unwrap() > 0.6, "it must fall: {s:#?}");
    assert!(s.fell_at_s.is_some(), "{s:#?}");
    assert!(s.disarm_events.unwrap() >= 1, "{s:#?}");
    // The step was commanded, then cut to zero when the robot fell.
    assert!((s.max_abs_torque_nm.unwrap() - 0.3).abs() < 1e-12, "{s:#?}");
}

#[test]
fn leftover_shared_memory_of_a_dead_launch_is_removed() {
    // A resource named like the leftovers of a launcher that died: PID above Linux's
    // maximum, so it can never be alive.
    let fake = Path::new("/dev/shm/twip4194399_leftover_from_a_crash");
    std::fs::write(fake, b"x").unwrap();
    let dir = scratch("stale");
    let file = dir.join("short.toml");
    std::fs::write(&file, "[run]\nclock = \"lockstep\"\nduration_s = 0.2\n").unwrap();
    let (out, s) = launch(&file, &[], &dir, "s");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.cycles, Some(200));
    assert!(!fake.exists(), "the dead launch's file must be gone");
}

#[test]
fn a_crashed_component_stops_the_run_is_named_and_the_others_stop_cleanly() {
    let dir = scratch("crash");
    let file = dir.join("long.toml");
    std::fs::write(&file, "[run]\nclock = \"realtime\"\nduration_s = 60.0\n").unwrap();
    let json = dir.join("crash.json");
    let child = twip()
        .arg("launch")
        .arg(&file)
        .arg("--quiet")
        .arg("--summary-json")
        .arg(&json)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Find the controller process among the launcher's children once the loop runs.
    let launcher = child.id();
    let mut controller = None;
    for _ in 0..400 {
        std::thread::sleep(std::time::Duration::from_millis(25));
        let kids = std::fs::read_to_string(format!("/proc/{launcher}/task/{launcher}/children"))
            .unwrap_or_default();
        let pids: Vec<u32> = kids
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect();
        let is = |pid: &u32, role: &str| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| {
                    let args: Vec<String> = c
                        .split(|b| *b == 0)
                        .map(|a| String::from_utf8_lossy(a).into_owned())
                        .collect();
                    args.iter().any(|a| a == role)
                })
                .unwrap_or(false)
        };
        // The plant starts last: once it exists, everything is running.
        if pids.iter().any(|p| is(p, "plant")) {
            controller = pids.into_iter().find(|p| is(p, "controller"));
            break;
        }
    }
    let controller = controller.expect("the pipeline did not start");
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on a process of this test's launch.
    unsafe { libc::kill(controller as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "{}", text(&out));
    let s: Summary = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let Outcome::Failed(reason) = &s.outcome else {
        panic!("{s:#?}")
    };
    assert!(reason.contains("controller"), "{reason}");
    // The motor output (stopped first) exited cleanly through its 0 V shutdown path and
    // reported.
    let motor = s.components.iter().find(|c| c.role == "motor").unwrap();
    assert_eq!(motor.exit, "exit status: 0", "{motor:#?}");
    assert!(motor.reported && motor.cycles > 0);
    // What the killed one would have reported is said to be missing, not printed as zeros;
    // the figures that do not depend on it are there (the largest torque the motor output
    // acted on is the motor's own record).
    assert!(
        s.missing
            .iter()
            .any(|m| m.contains("controller#0") && m.contains("SIGKILL")),
        "{:?}",
        s.missing
    );
    assert!(s.max_abs_torque_nm.is_some(), "{s:#?}");
    assert!(s.cycles.unwrap() > 0, "the plant's report is there");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("missing   controller#0"), "{stdout}");
}

#[test]
fn a_role_can_be_an_external_executable() {
    // A program of the user's own that speaks the same services: here a shell script that
    // runs the built-in control law, started by the launcher with TWIP_PLAN in its env.
    let dir = scratch("external");
    let script = dir.join("my_controller.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho \"external controller for $TWIP_ROLE in $TWIP_PREFIX\" >&2\nexec '{}' component controller --plan \"$TWIP_PLAN\"\n",
            env!("CARGO_BIN_EXE_twip")
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let file = dir.join("ext.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 1.0\n[controller]\nexecutable = \"my_controller.sh\"\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "ext");
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("external controller for controller in twip")
    );
    assert_eq!(s.cycles, Some(1000));
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    let missing = dir.join("missing.toml");
    std::fs::write(
        &missing,
        "[run]\nclock = \"lockstep\"\n[controller]\nexecutable = \"nope.sh\"\n",
    )
    .unwrap();
    let out = twip().arg("launch").arg(&missing).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("nope.sh"),
        "{}",
        text(&out)
    );
}

#[test]
fn the_recorded_pipeline_and_the_headless_simulation_write_the_same_log() {
    // `twip launch --record` (five processes + recorder over shared memory) and
    // `twip simulate` (the same roles in one process) must agree to the last digit: the
    // headless simulation is the pipeline, not a model of it.
    let dir = scratch("record");
    let file = dir.join("short.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 2.0\n\
         [controller.excitation]\nkind = \"prbs\"\namplitude_nm = 0.1\n\
         [[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n",
    )
    .unwrap();
    let rec = dir.join("recorded.csv");
    let (out, s) = launch(&file, &["--record", rec.to_str().unwrap()], &dir, "rec");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.cycles, Some(2000));
    let sim = dir.join("simulated.csv");
    let out = twip()
        .args(["simulate"])
        .arg(&file)
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let a = std::fs::read_to_string(&rec).unwrap();
    let b = std::fs::read_to_string(&sim).unwrap();
    assert_eq!(a.lines().count(), 2001, "header + one row per cycle");
    assert_eq!(a, b, "recorded and simulated logs differ");
    let log = twip_model::runlog::RunLog::parse(&a, 100).unwrap();
    assert!(log.dropped.is_empty());
    // The excitation is in the commands.
    assert!(log.rows.iter().any(|r| r.torque_cmd.unwrap() != 0.0));
}

#[test]
fn effects_change_the_simulated_robot() {
    let dir = scratch("effects");
    let fx = dir.join("fx.toml");
    std::fs::write(
        &fx,
        "[input_delay]\ndelay = 0.01\n[backlash]\nwidth = 0.03\n",
    )
    .unwrap();
    let run = |extra: &[&str], name: &str| {
        let out_file = dir.join(name);
        let out = twip()
            .args([
                "simulate",
                "launch/lockstep.toml",
                "--duration",
                "4",
                "--out",
            ])
            .arg(&out_file)
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        std::fs::read_to_string(out_file).unwrap()
    };
    let nominal = run(&[], "nominal.csv");
    let with = run(&["--effects", fx.to_str().unwrap()], "with.csv");
    assert_ne!(nominal, with);
    // A bad effects file is refused naming file, line and field.
    std::fs::write(&fx, "[input_delay]\ndelay = -1\n").unwrap();
    let out = twip()
        .args(["simulate", "launch/lockstep.toml", "--effects"])
        .arg(&fx)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 2") && err.contains("input_delay.delay"),
        "{err}"
    );
}

/// `twip bench --seconds S --runs N --json JSON` started with its scratch files in `dir`,
/// its output piped.
fn spawn_bench(dir: &Path, json: &Path, seconds: &str, runs: &str) -> std::process::Child {
    twip()
        .args(["bench", "--seconds", seconds, "--runs", runs, "--json"])
        .arg(json)
        .env("TMPDIR", dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Ctrl-C during `twip bench` stops the whole bench, not only the launch going on, and the
/// report says what was cut and gives the seconds that ran, not the nominal ones.
#[test]
fn an_interrupted_bench_stops_and_says_what_was_cut() {
    let dir = scratch("bench_stop");
    let json = dir.join("bench.json");
    let child = spawn_bench(&dir, &json, "60", "3");
    // Once the realtime launch's plant is stepping (as `twip ps` sees it), Ctrl-C the
    // bench alone.
    let mut stepping = false;
    for _ in 0..600 {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let ps = twip()
            .args(["ps", "--json"])
            .env("TMPDIR", &*dir)
            .output()
            .unwrap();
        let launches: serde_json::Value =
            serde_json::from_slice(&ps.stdout).unwrap_or(serde_json::Value::Null);
        stepping = launches.as_array().is_some_and(|l| {
            l.iter().any(|launch| {
                launch["components"].as_array().is_some_and(|c| {
                    c.iter()
                        .any(|c| c["role"] == "plant" && c["cycles"].as_u64() > Some(100))
                })
            })
        });
        if stepping {
            break;
        }
    }
    assert!(stepping, "the bench's realtime launch never stepped");
    // SAFETY: kill(2) on this test's child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("INTERRUPTED: the realtime run stopped at")
            && stdout.contains("3 of 3 lockstep runs not run")
            && stdout.contains("lockstep: no run completed"),
        "{}",
        text(&out)
    );
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let ran = figures["realtime_seconds"].as_f64().unwrap();
    assert!(ran > 0.0 && ran < 60.0, "{figures}");
    assert_eq!(figures["lockstep_runs"], 0);
    assert_eq!(figures["interrupted"].as_array().unwrap().len(), 2);
    // The machine's own probe ran alone before the run (5 s at 1 kHz: a wake-up per
    // deadline at most), and the one beside it stopped with the run, not after 60 s.
    let alone = &figures["probe_alone"];
    let n = alone["wakeup"]["count"].as_u64().unwrap();
    assert!(
        (1..=5000).contains(&n) && alone["period_ns"] == 1_000_000,
        "{figures}"
    );
    let beside = figures["probe_beside"]["seconds"].as_f64().unwrap();
    assert!(beside > 0.0 && beside < 60.0, "{figures}");
}

/// Ctrl-C while `twip bench` measures the machine alone (before any launch): the probe's
/// figures are reported, the runs are named as not run, and the exit is clean.
#[test]
fn a_bench_stopped_during_its_machine_probe_reports_the_probe() {
    use std::io::BufRead;
    let dir = scratch("bench_probe_stop");
    let json = dir.join("bench.json");
    let mut child = spawn_bench(&dir, &json, "20", "2");
    // The bench says when its probe starts (on stderr): Ctrl-C then, not at a guessed time.
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while stderr.read_line(&mut line).unwrap() > 0 && !line.contains("probe:") {
        line.clear();
    }
    assert!(line.contains("probe:"), "no probe line: {line}");
    // SAFETY: kill(2) on this test's child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("INTERRUPTED: stopped during the machine's probe")
            && stdout.contains("the realtime run and 2 lockstep runs not run")
            && stdout.contains("realtime: not run")
            && stdout.contains("beside: not run"),
        "{stdout}"
    );
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        figures["probe_alone"]["seconds"].as_f64().unwrap() < 5.0,
        "{figures}"
    );
    assert_eq!(figures["lockstep_runs"], 0);
}

/// `[ROLE.rt]`: what is permitted is applied and recorded, what is not is a warning naming the
/// role and the setting, and the run goes on; neither changes a lockstep run's numbers.
#[test]
fn real_time_settings_are_applied_or_named_and_change_no_lockstep_number() {
    let dir = scratch("rt");
    let base = "[run]\nclock = \"lockstep\"\nduration_s = 2.0\n";
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, base).unwrap();
    let rt = dir.join("rt.toml");
    std::fs::write(
        &rt,
        format!(
            "{base}[controller.rt]\npriority = 10\nlock_memory = true\ncpu = 0\n[sensor.rt]\ncpu = 4096\n"
        ),
    )
    .unwrap();
    // Whether this machine lets a process have SCHED_FIFO (root or CAP_SYS_NICE): tried on a
    // thread of this test, which then ends.
    let fifo_permitted = std::thread::spawn(|| {
        let param = libc::sched_param { sched_priority: 10 };
        // SAFETY: sched_setscheduler on this (short-lived) thread.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
    })
    .join()
    .unwrap();
    let (out, s) = launch(&rt, &[], &dir, "rt");
    assert!(out.status.success(), "{}", text(&out));
    let of = |role: &str| {
        s.components
            .iter()
            .find(|c| c.role == role)
            .and_then(|c| c.rt)
            .unwrap_or_else(|| panic!("no rt record for the {role}: {s:#?}"))
    };
    let c = of("controller");
    assert_eq!(c.priority, Some(10));
    assert_eq!(c.priority_in_effect, fifo_permitted, "{c:?}");
    assert!(c.pinned, "{c:?}");
    let sensor = of("sensor");
    assert!(!sensor.pinned && sensor.cpu == Some(4096), "{sensor:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sensor#0: rt.cpu = 4096"), "{err}");
    assert!(
        s.components
            .iter()
            .filter(|c| c.role != "controller" && c.role != "sensor")
            .all(|c| c.rt.is_none())
    );
    let (_, p) = launch(&plain, &[], &dir, "plain");
    assert_eq!(s.trajectory_digest, p.trajectory_digest);
}

/// `twip bench --transport all`: every transport carries every sample it took, and says so.
/// The sink's count of missing `seq` numbers must equal the source's sent minus the sink's
/// received (two independent counts), no sample may arrive corrupt or out of order, and the
/// sweep says where UDP cannot go instead of leaving a gap. (Latencies are reported, never
/// asserted.)
#[test]
fn the_transport_bench_accounts_for_every_sample() {
    let dir = scratch("bench_transport");
    let json = dir.join("t.json");
    let svg = dir.join("t.svg");
    let out = twip()
        .args([
            "bench",
            "--transport",
            "all",
            "--seconds",
            "0.5",
            "--payloads",
            "64,128K",
            "--spin-us",
            "50",
            "--json",
        ])
        .arg(&json)
        .arg("--svg")
        .arg(&svg)
        .env("TMPDIR", &*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = out.id();
    let out = out.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(f["interrupted"].as_array().unwrap().is_empty(), "{f:#}");
    assert!(f["twip_pipeline"]["end_to_end"]["count"].as_u64() > Some(100));
    let chains = f["chains"].as_array().unwrap();
    let names: Vec<&str> = chains
        .iter()
        .map(|c| c["spec"]["transport"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["iox2-event", "iox2-poll", "unix", "udp"]);
    let check = |c: &serde_json::Value, samples: u64, hops: usize| {
        let stages = c["stages"].as_array().unwrap();
        assert_eq!(stages.len(), hops + 1, "{c:#}");
        let (sent, received) = (c["sent"].as_u64().unwrap(), c["received"].as_u64().unwrap());
        let sink = stages.last().unwrap();
        assert_eq!(
            stages[0]["sent"].as_u64().unwrap() + stages[0]["send_drops"].as_u64().unwrap(),
            samples,
            "the source sends one sample per period: {c:#}"
        );
        assert_eq!(
            sink["gaps"].as_u64().unwrap() + received,
            samples,
            "missing seq and received add up: {c:#}"
        );
        assert_eq!(c["lost"].as_u64().unwrap(), sent - received, "{c:#}");
        for s in stages {
            assert_eq!(s["corrupt"], 0, "{c:#}");
            assert_eq!(s["out_of_order"], 0, "{c:#}");
        }
        // Every received sample is in the latencies (no warm-up here), once per hop.
        assert_eq!(c["end_to_end"]["summary"]["count"].as_u64(), Some(received));
        let hop_counts: Vec<u64> = c["hops"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["summary"]["count"].as_u64().unwrap())
            .collect();
        assert_eq!(hop_counts, vec![received; hops], "{c:#}");
        assert!(c["cpu_cores"].as_f64().unwrap() > 0.0);
    };
    for c in chains {
        check(c, 500, 3);
    }
    let sweep = f["sweep"].as_array().unwrap();
    // 64 B and 128 KiB over iox2-event, unix, udp (busy-poll is left out of the sweep).
    assert_eq!(sweep.len(), 6, "{f:#}");
    for p in sweep {
        let big_udp = p["transport"] == "udp" && p["payload_bytes"] == 128 << 10;
        if big_udp {
            assert!(
                p["not_possible"].as_str().unwrap().contains("65507"),
                "{p:#}"
            );
            assert!(p.get("result").is_none());
        } else {
            check(&p["result"], 50, 1);
        }
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("too large"), "{stdout}");
    // Every chain removed its iceoryx2 prefix (`twip<bench PID>_…`).
    let left = leftovers(pid);
    assert!(left.is_empty(), "{left:?}");
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.contains("<svg") && picture.contains("iox2-event"));
}

/// The bench-hop processes of a transport bench whose run directory is under `dir`.
fn bench_hops_under(dir: &Path) -> Vec<u32> {
    let needle = dir.to_str().unwrap();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let cmd = String::from_utf8_lossy(&cmd);
            (cmd.contains("bench-hop") && cmd.contains(needle)).then_some(pid)
        })
        .collect()
}

/// Ctrl-C during a transport chain stops it and everything after it: the chain's stages end
/// and report what they carried, nothing of the run is left behind, and the report says
/// what was cut.
#[test]
fn an_interrupted_transport_bench_stops_its_chain_and_says_so() {
    let dir = scratch("bench_transport_stop");
    let json = dir.join("t.json");
    let child = twip()
        .args([
            "bench",
            "--transport",
            "unix,udp",
            "--chains-only",
            "--seconds",
            "60",
            "--payloads",
            "64",
            "--json",
        ])
        .arg(&json)
        .env("TMPDIR", &*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the first chain's four stages run, a moment for samples to flow, then Ctrl-C the
    // bench alone.
    let mut running = false;
    for _ in 0..300 {
        std::thread::sleep(std::time::Duration::from_millis(50));
        if bench_hops_under(&dir).len() == 4 {
            running = true;
            break;
        }
    }
    assert!(running, "the unix chain never started");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let pid = child.id();
    // SAFETY: kill(2) on this test's child.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(bench_hops_under(&dir).is_empty(), "stages left running");
    let left = leftovers(pid);
    assert!(left.is_empty(), "{left:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("INTERRUPTED"), "{}", text(&out));
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cut: Vec<&str> = f["interrupted"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert!(cut.contains(&"the unix chain"), "{cut:?}");
    assert!(cut.iter().any(|c| c.contains("1 of 2 chains")), "{cut:?}");
    assert!(cut.iter().any(|c| c.contains("sweep")), "{cut:?}");
    let chains = f["chains"].as_array().unwrap();
    assert_eq!(chains.len(), 1, "{f:#}");
    let c = &chains[0];
    let (sent, received) = (c["sent"].as_u64().unwrap(), c["received"].as_u64().unwrap());
    assert!(sent > 0 && sent < 60_000, "{c:#}");
    assert!(received <= sent, "{c:#}");
    assert_eq!(c["lost"].as_u64().unwrap(), sent - received, "{c:#}");
    assert!(f["sweep"].as_array().unwrap().is_empty());
    // The run directory (the Unix sockets) is gone.
    let left: Vec<_> = std::fs::read_dir(&*dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| n.to_string_lossy().starts_with("twip-bench-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
