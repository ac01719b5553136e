//! Every parser of user input (run logs, launch files, effects files, parameter files, the
//! plan and `--set` arguments) against thousands of malformed inputs: mutations of the files
//! the project ships, made by a seeded generator, so a failure repeats. The checks are the
//! cargo-fuzz targets' (`fuzz/src/checks.rs`): no panic, a refusal names the file, what is
//! accepted is consistent. `cargo +nightly fuzz run TARGET` searches much further (docs/development.md,
//! "Fuzzing").

mod common;

#[path = "../fuzz/src/checks.rs"]
mod checks;

use common::*;
use std::path::Path;
use twip_model::rng::Rng;

/// Pieces of syntax that parsers trip over.
const TOKENS: &[&str] = &[
    "=",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "\"",
    "'''",
    ",",
    "\n",
    "#",
    ".",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e400",
    "0",
    "-0",
    "1.5",
    "-7",
    "true",
    "[run]",
    "[plant]",
    "[[plant.disturbance]]",
    "at_s = ",
    "t,voltage",
    "\u{fffd}",
    "\r\n",
    "\t",
    " ",
    "99999999999999999999",
    "0x10",
    "rate_hz = 0",
    "duration_s = -1",
];

/// One parser's checks on one input.
type Check = fn(&str);

fn mutate(seed: &str, rng: &mut Rng) -> String {
    let mut s: Vec<char> = seed.chars().collect();
    let pick = |rng: &mut Rng, n: usize| (rng.uniform() * n as f64) as usize % n.max(1);
    for _ in 0..1 + pick(rng, 4) {
        let at = pick(rng, s.len() + 1);
        match pick(rng, 6) {
            // Replace one character by a printable one.
            0 if !s.is_empty() => {
                let i = at.min(s.len() - 1);
                s[i] = (b' ' + pick(rng, 95) as u8) as char;
            }
            // Delete a stretch.
            1 => {
                let end = (at + pick(rng, 40)).min(s.len());
                s.drain(at.min(end)..end);
            }
            // Insert a token.
            2 | 3 => {
                let t = TOKENS[pick(rng, TOKENS.len())];
                s.splice(at..at, t.chars());
            }
            // Duplicate a stretch (a repeated key or table).
            4 => {
                let end = (at + pick(rng, 80)).min(s.len());
                let copy: Vec<char> = s[at.min(end)..end].to_vec();
                s.splice(end..end, copy);
            }
            // Truncate.
            _ => s.truncate(at),
        }
    }
    s.into_iter().collect()
}

fn seeds() -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![];
    for dir in ["launch", "launch/effects", "launch/params"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "toml") {
                files.push((
                    e.path().display().to_string(),
                    std::fs::read_to_string(e.path()).unwrap(),
                ));
            }
        }
    }
    // A run log of a short simulation and the resolved plan of the desktop launch.
    let dir = scratch("parsers");
    let log = dir.join("run.csv");
    let out = twip()
        .args([
            "simulate",
            "launch/identification.toml",
            "--duration",
            "0.2",
            "--out",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    files.push(("run.csv".into(), std::fs::read_to_string(&log).unwrap()));
    let out = twip()
        .args(["check", "launch/desktop.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let plan = String::from_utf8(out.stdout).unwrap();
    files.push(("plan.json".into(), plan.clone()));
    files.push((
        "set".into(),
        "lqr.max_state=[1,1,0.1,0.5]\nlaw=pid\ntorque_limit_nm=2.0\n".into(),
    ));
    files
}

#[test]
fn parsers_survive_thousands_of_malformed_inputs() {
    let all: [(&str, Check); 5] = [
        ("run_log", checks::run_log),
        ("launch_file", checks::launch_file),
        ("effects_file", checks::effects_file),
        ("params_file", checks::params_file),
        ("plan_json", checks::plan_json),
    ];
    let seeds = seeds();
    assert!(seeds.len() >= 10, "{}", seeds.len());
    let mut rng = Rng::new(2026);
    let mut cases = 0;
    // The unmutated seeds are what they are: each parses with its own reader.
    for (name, seed) in &seeds {
        let ok = if name.ends_with("run.csv") {
            twip_model::runlog::RunLog::parse(seed, 1).is_ok()
        } else if name.ends_with("plan.json") {
            serde_json::from_str::<twip_components::plan::Plan>(seed).is_ok()
        } else if name == "set" {
            seed.lines()
                .all(|l| twip_components::plan::parse_set(l).is_ok())
        } else if name.contains("/effects/") {
            twip_model::effects::Effects::from_toml_str(seed, name).is_ok()
        } else if name.contains("/params/") {
            twip_model::Params::from_toml_str(seed, name).is_ok()
        } else {
            twip_components::plan::LaunchFile::parse(seed, name).is_ok()
        };
        assert!(ok, "{name} does not parse as what it is");
    }
    // Inputs no file has: empty, a byte-order mark, NUL, deep nesting.
    let deep = format!("a = {}{}", "[".repeat(5000), "]".repeat(5000));
    for odd in [
        "",
        "\n",
        "\u{feff}",
        "\0",
        "[",
        "[[",
        "=",
        "t\n1\n",
        ",,,,\n,,,,",
        &deep,
    ] {
        for (target, check) in &all {
            let r = std::panic::catch_unwind(|| check(odd));
            assert!(r.is_ok(), "{target} panicked on {odd:?}");
        }
    }
    for (name, seed) in &seeds {
        for _ in 0..600 {
            let input = mutate(seed, &mut rng);
            for (target, check) in &all {
                let r = std::panic::catch_unwind(|| check(&input));
                assert!(
                    r.is_ok(),
                    "{target} panicked on a mutation of {name}:\n---\n{input}\n---"
                );
                cases += 1;
            }
        }
    }
    assert!(cases > 30_000, "{cases}");
}
