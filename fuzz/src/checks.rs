//! What every parser of user input must hold for any input whatsoever: it never panics; a
//! refusal is an error that names the file (or says what is wrong); a run log it accepts is
//! consistent. The cargo-fuzz targets (`fuzz/fuzz_targets/`) and the stable test
//! `tests/parsers.rs` run these same checks.

use twip_components::plan::{LaunchFile, Plan, parse_set};
use twip_model::Params;
use twip_model::effects::Effects;
use twip_model::runlog::{self, RunLog};

const FILE: &str = "fuzz-input.toml";

/// The run-log reader: accepted rows are finite and strictly increasing in time, and a log
/// written from them reads back the same.
pub fn run_log(text: &str) {
    match RunLog::parse(text, 1) {
        Ok(log) => {
            assert!(!log.rows.is_empty());
            for w in log.rows.windows(2) {
                assert!(
                    w[1].t > w[0].t,
                    "time must increase: {} then {}",
                    w[0].t,
                    w[1].t
                );
            }
            let mut again = String::from(runlog::header());
            for r in &log.rows {
                let cells = [r.t, r.voltage, r.tilt, r.tilt_rate, r.encoder_angle];
                assert!(cells.iter().all(|v| v.is_finite()), "{r:?}");
                assert!(r.torque_cmd.is_none_or(f64::is_finite), "{r:?}");
                runlog::write_row(&mut again, r);
            }
            let back = RunLog::parse(&again, 1).expect("a written log reads back");
            assert_eq!(back.rows.len(), log.rows.len());
            let bits = |r: &runlog::LogRow| {
                (
                    [r.t, r.voltage, r.tilt, r.tilt_rate, r.encoder_angle].map(f64::to_bits),
                    r.torque_cmd.map(f64::to_bits),
                )
            };
            for (a, b) in back.rows.iter().zip(&log.rows) {
                assert_eq!(bits(a), bits(b), "{a:?} read back from {b:?}");
            }
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

/// The launch-file reader: a refusal names the file on every line of it.
pub fn launch_file(text: &str) {
    if let Err(e) = LaunchFile::parse(text, FILE) {
        let msg = e.to_string();
        assert!(msg.lines().all(|l| l.contains(FILE)), "{msg}");
    }
}

/// The effects-file reader: a refusal names the file.
pub fn effects_file(text: &str) {
    if let Err(e) = Effects::from_toml_str(text, FILE) {
        assert!(e.to_string().contains(FILE), "{e}");
    }
}

/// The parameter-file reader: a refusal names the file.
pub fn params_file(text: &str) {
    if let Err(e) = Params::from_toml_str(text, FILE) {
        assert!(e.to_string().contains(FILE), "{e}");
    }
}

/// The plan a launcher hands its components (JSON), and a swap's `--set KEY=VALUE`.
pub fn plan_json(text: &str) {
    let _ = serde_json::from_str::<Plan>(text);
    for line in text.lines().take(8) {
        if let Err(e) = parse_set(line) {
            assert!(!e.is_empty());
        }
    }
}
