//! Looking at a running launch, in the idiom of `ros2 node list` / `iox2 service list`:
//! `twip ps` (launches and their components, from the launcher), `twip topics` (services,
//! types, ports, rates), `twip echo TOPIC` (decoded samples in physical units), `twip hz TOPIC`
//! (rate and period jitter), and `twip swap` (the client of the launcher's control service).
//! What they read comes from `twip_launcher::introspect`; this module prints it.

use serde_json::Value;
use std::time::{Duration, Instant};
use twip_components::plan::SwapConfig;
use twip_interfaces::source_name;
use twip_launcher::control::{self, Request};
use twip_launcher::introspect::{self, Periods, TapEnd, pick_launch, secs};
use twip_launcher::stale;
use twip_rt::clock::monotonic_ns;

// ---- twip swap ----

pub struct SwapArgs {
    pub role: String,
    pub implementation: Option<String>,
    pub law: Option<String>,
    pub set: Vec<String>,
    pub warmup_s: f64,
    pub launch: Option<u32>,
    pub json: bool,
}

/// Exit codes: 0 swapped, 1 refused by the launcher, 2 bad arguments or no launch.
pub fn swap(a: &SwapArgs) -> Result<bool, String> {
    let spec = SwapConfig::from_args(
        &a.role,
        a.implementation.as_deref(),
        a.law.as_deref(),
        &a.set,
        a.warmup_s,
    )?;
    let launch = pick_launch(a.launch)?;
    let started = Instant::now();
    let r = control::ask(
        &launch.prefix,
        &Request::Swap(spec),
        Duration::from_secs(60),
    )?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "ok": r.ok, "error": r.error, "swap": r.body,
                "round_trip_ms": started.elapsed().as_secs_f64() * 1e3,
            }))
            .expect("values serialise")
        );
    } else if r.ok {
        let b = &r.body;
        println!(
            "swapped {}: {} → {} at cycle {} (ready after {:.0} ms{})",
            a.role,
            b["from"].as_str().unwrap_or("?"),
            b["to"].as_str().unwrap_or("?"),
            b["switch_cycle"],
            b["ready_ms"].as_f64().unwrap_or(f64::NAN),
            match b["switch_ms"].as_f64() {
                Some(ms) => format!(", switched {ms:.0} ms after the request"),
                None => ", the lockstep loop held meanwhile".into(),
            }
        );
    } else {
        eprintln!(
            "twip swap: refused, nothing changed: {}",
            r.error.as_deref().unwrap_or("no reason given")
        );
    }
    Ok(r.ok)
}

// ---- twip ps ----

pub fn ps(launch: Option<u32>, json: bool) -> Result<(), String> {
    let launches = match launch {
        Some(_) => vec![pick_launch(launch)?],
        None => stale::live_launches(),
    };
    let mut all = vec![];
    let mut unanswered = 0;
    for l in &launches {
        let body = match control::ask(&l.prefix, &Request::Ps, Duration::from_secs(5)) {
            Ok(r) if r.ok => r.body,
            Ok(r) => {
                unanswered += 1;
                serde_json::json!({ "pid": l.pid, "launch_file": l.launch_file, "error": r.error })
            }
            Err(e) => {
                unanswered += 1;
                serde_json::json!({ "pid": l.pid, "launch_file": l.launch_file, "error": e })
            }
        };
        all.push(body);
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&all).expect("values serialise")
        );
        return answered(unanswered);
    }
    if all.is_empty() {
        println!("no twip launch is running");
        return Ok(());
    }
    for b in &all {
        println!(
            "launch {}  {}  {} clock at {} Hz  up {:.1} s  simulated {:.2} s",
            b["pid"],
            b["launch_file"].as_str().unwrap_or("?"),
            b["clock"].as_str().unwrap_or("?"),
            b["rate_hz"],
            b["uptime_s"].as_f64().unwrap_or(0.0),
            b["sim_time_s"].as_f64().unwrap_or(0.0),
        );
        if let Some(e) = b["error"].as_str() {
            println!("  (its launcher did not answer: {e})");
            continue;
        }
        println!(
            "  {:<14} {:<24} {:>8} {:<9} {:<8} {:>9} {:>8} {:>8}  NOTES",
            "SOURCE", "IMPLEMENTATION", "PID", "STATE", "ACTIVE", "RATE Hz", "MISSED", "RESTARTS",
        );
        for c in b["components"].as_array().into_iter().flatten() {
            let active = c["active"].as_bool().unwrap_or(false);
            let mut notes = vec![];
            if let Some(i) = c["intruder"].as_str() {
                notes.push(format!(
                    "ignoring {} ({} samples)",
                    i, c["intruder_samples"]
                ));
            }
            if c["managed"] == false {
                notes.push("INTRUDER: not started by the launcher, its outputs are ignored".into());
            }
            println!(
                "  {:<14} {:<24} {:>8} {:<9} {:<8} {:>9} {:>8} {:>8}  {}",
                c["source"].as_str().unwrap_or("?"),
                c["implementation"].as_str().unwrap_or("?"),
                c["pid"].to_string(),
                c["state"].as_str().unwrap_or("?"),
                if active { "active" } else { "standby" },
                c["rate_hz"]
                    .as_f64()
                    .map(|r| format!("{r:.1}"))
                    .unwrap_or_else(|| "-".into()),
                c["missed_deadlines"]
                    .as_u64()
                    .map(|v| v.to_string())
                    .unwrap_or("-".into()),
                c["restarts"],
                notes.join("; ")
            );
        }
        if let Some(s) = b["swap_in_progress"].as_object() {
            println!(
                "  swap of the {} in progress: {}",
                s["role"].as_str().unwrap_or("?"),
                s["phase"].as_str().unwrap_or("?")
            );
        }
    }
    answered(unanswered)
}

fn answered(unanswered: usize) -> Result<(), String> {
    match unanswered {
        0 => Ok(()),
        n => Err(format!("{n} launcher(s) did not answer")),
    }
}

// ---- twip echo, hz, topics ----

/// A field's value with five decimals, or in exponent form where five decimals would show
/// nothing (a variance of 1e-7 rad²) or too much.
fn number(f: f64) -> String {
    if f == 0.0 || (1e-3..1e6).contains(&f.abs()) {
        format!("{f:+.5}")
    } else {
        format!("{f:+.4e}")
    }
}

fn human(v: &Value) -> String {
    let mut parts = vec![];
    let h = &v["header"];
    parts.push(format!(
        "cycle {} from {}",
        h["cycle"],
        source_name(h["source"].as_u64().unwrap_or(0) as u32)
    ));
    if let Some(obj) = v.as_object() {
        for (k, x) in obj {
            if k == "header" || k.starts_with('_') {
                continue;
            }
            let shown = match x {
                Value::Number(n) if n.is_f64() => number(n.as_f64().unwrap_or(0.0)),
                Value::Array(a) => format!(
                    "[{}]",
                    a.iter()
                        .map(|e| match e.as_f64() {
                            Some(f) if e.is_f64() => number(f),
                            _ => e.to_string(),
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                Value::Null => "NaN".into(),
                other => other.to_string(),
            };
            parts.push(format!("{k} {shown}"));
        }
    }
    parts.join("  ")
}

pub fn echo(
    topic: &str,
    launch: Option<u32>,
    count: Option<u64>,
    json: bool,
) -> Result<(), String> {
    let l = pick_launch(launch)?;
    let mut n = 0u64;
    let ended = introspect::tap_decoded(
        &l,
        topic,
        64,
        &mut || Duration::from_secs(1),
        &mut |batch| {
            for (_, v) in batch {
                if json {
                    println!("{v}");
                } else {
                    println!("{}", human(v));
                }
                n += 1;
                if count.is_some_and(|c| n >= c) {
                    return false;
                }
            }
            true
        },
    )?;
    if ended == TapEnd::LaunchEnded {
        eprintln!("the launch {} has ended", l.pid);
    }
    Ok(())
}

/// One report of `twip hz`: per source, rate and period percentiles over the window.
fn print_periods(
    topic: &str,
    window: Duration,
    per_source: &mut std::collections::BTreeMap<u32, Periods>,
    json: bool,
) {
    let rows = introspect::period_report(topic, per_source);
    if rows.is_empty() && !json {
        println!(
            "{topic}: no samples in the last {:.1} s",
            window.as_secs_f64()
        );
    }
    for r in &rows {
        if json {
            println!("{r}");
        } else {
            let p = &r["period_ms"];
            println!(
                "{} from {}: {:.1} Hz over {} samples; period mean {:.3} ms sd {:.3} ms, min {:.3} p50 {:.3} p99 {:.3} max {:.3} ms",
                topic,
                r["source"].as_str().unwrap_or("?"),
                r["rate_hz"].as_f64().unwrap_or(0.0),
                r["samples"],
                p["mean"].as_f64().unwrap_or(0.0),
                p["sd"].as_f64().unwrap_or(0.0),
                p["min"].as_f64().unwrap_or(0.0),
                p["p50"].as_f64().unwrap_or(0.0),
                p["p99"].as_f64().unwrap_or(0.0),
                p["max"].as_f64().unwrap_or(0.0),
            );
        }
    }
}

pub fn hz(
    topic: &str,
    launch: Option<u32>,
    window_s: f64,
    reports: Option<u64>,
    json: bool,
) -> Result<(), String> {
    if !(window_s.is_finite() && window_s > 0.0) {
        return Err(format!("--window must be > 0 s, got {window_s}"));
    }
    let l = pick_launch(launch)?;
    let window = secs(window_s);
    let mut per_source: std::collections::BTreeMap<u32, Periods> = Default::default();
    let window_end = std::cell::Cell::new(monotonic_ns() + window.as_nanos() as u64);
    let mut printed = 0u64;
    let mut left = || Duration::from_nanos(window_end.get().saturating_sub(monotonic_ns()));
    let ended = introspect::tap_decoded(&l, topic, 256, &mut left, &mut |batch| {
        for (h, _) in batch {
            per_source.entry(h.source).or_default().add(h.stamp_ns);
        }
        if monotonic_ns() < window_end.get() {
            return true;
        }
        window_end.set(monotonic_ns() + window.as_nanos() as u64);
        print_periods(topic, window, &mut per_source, json);
        printed += 1;
        reports.is_none_or(|r| printed < r)
    })?;
    if ended == TapEnd::LaunchEnded {
        eprintln!("the launch {} has ended", l.pid);
    }
    Ok(())
}

pub fn topics_cmd(launch: Option<u32>, window_s: f64, json: bool) -> Result<(), String> {
    let l = pick_launch(launch)?;
    let (rows, window_s) = introspect::topic_table(&l, window_s)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).expect("values serialise")
        );
        return Ok(());
    }
    println!("launch {}  {}", l.pid, l.launch_file);
    println!(
        "  {:<22} {:<22} {:>6} {:>5} {:>5} {:>9}  FROM → TO",
        "TOPIC", "TYPE", "BYTES", "PUBS", "SUBS", "RATE Hz"
    );
    for row in &rows {
        println!(
            "  {:<22} {:<22} {:>6} {:>5} {:>5} {:>9.1}  {}",
            row["topic"].as_str().unwrap_or("?"),
            row["type"].as_str().unwrap_or("?"),
            row["bytes"].to_string(),
            row["publishers"].to_string(),
            row["subscribers"].to_string(),
            row["rate_hz"].as_f64().unwrap_or(0.0),
            row["about"].as_str().unwrap_or("")
        );
    }
    println!(
        "  (rates over {window_s:.1} s, every publisher counted; port counts before this tool subscribed)"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::number;

    #[test]
    fn small_and_large_values_keep_their_digits() {
        assert_eq!(number(0.0), "+0.00000");
        assert_eq!(number(-0.01386), "-0.01386");
        assert_eq!(number(2.3e-6), "+2.3000e-6");
        assert_eq!(number(4.5e7), "+4.5000e7");
    }
}
