//! `twip bench --diagnosis`'s measurement: the wall time of the diagnosis on logs of the
//! built-in identification launch and of the independent generator, and what it identified.

use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct DiagnosisFigure {
    pub case: String,
    pub log_seconds: f64,
    pub runs: usize,
    /// Wall time of `diagnose` (the library call, log in memory), s: min, median, max.
    pub wall_s: [f64; 3],
    pub accepted: Vec<String>,
    /// (effect, parameter, identified value) of the accepted effects.
    pub identified: Vec<(String, String, f64)>,
}

/// `twip bench --diagnosis`: the time to diagnose logs of the built-in identification launch
/// (null, back-EMF at the real motors' size, back-EMF and an input delay together, a delay
/// with a lag and a sagging supply, a gear gap: the slowest candidate, whose observer runs
/// over the log for every trial value).
/// `on_case(name)` is called as a case starts, `done(figure)` when it is measured.
pub fn measure(
    seconds: f64,
    runs: usize,
    on_case: &mut dyn FnMut(&str),
    done: &mut dyn FnMut(&DiagnosisFigure),
) -> Result<Vec<DiagnosisFigure>, String> {
    use twip_model::effects::{self, Effects};
    let cases = [
        ("null", Effects::default()),
        (
            "back_emf 0.94",
            Effects {
                back_emf: Some(effects::Damping { damping: 0.94 }),
                ..Default::default()
            },
        ),
        (
            "back_emf 0.8 + input_delay 8 ms",
            Effects {
                back_emf: Some(effects::Damping { damping: 0.8 }),
                input_delay: Some(effects::InputDelay { delay: 0.008 }),
                ..Default::default()
            },
        ),
        (
            // Three effects, two of them a pair that masks each other, and a drift: the
            // most work a log makes (the pair check and the drift search both run).
            "input_delay 8 ms + actuator_lag 4 ms + voltage_gain 0.90 sagging 0.002/s",
            Effects {
                input_delay: Some(effects::InputDelay { delay: 0.008 }),
                actuator_lag: Some(effects::ActuatorLag {
                    time_constant: 0.004,
                }),
                voltage_gain: Some(effects::VoltageGain {
                    gain: 0.9,
                    drift_per_s: -0.002,
                }),
                ..Default::default()
            },
        ),
        (
            "backlash 0.03 rad",
            Effects {
                backlash: Some(effects::Backlash {
                    width: 0.03,
                    rotor_inertia_kgm2: twip_diagnosis::gear::BACKLASH_ROTOR_INERTIA,
                    contact_stiffness_nm_rad: 1500.0,
                    contact_damping_nms: 3.0,
                }),
                ..Default::default()
            },
        ),
    ];
    let params = twip_model::Params::thesis();
    let options = twip_diagnosis::Options::default();
    let mut figures = vec![];
    let mut logs = vec![];
    for (name, fx) in cases {
        logs.push((
            name.to_string(),
            twip_selfcheck::balancing::truth_log(seconds, fx)?,
        ));
    }
    // The independent generator: other excitation (set-point motion), pushes on the body.
    logs.push((
        "independent: back_emf 0.94, pushes".to_string(),
        twip_truthgen::generate(
            &params,
            &twip_truthgen::Truth {
                back_emf: 0.94,
                ..Default::default()
            },
            &twip_truthgen::Run {
                duration_s: seconds,
                seed: 1,
                pushes: true,
            },
        )
        .log,
    ));
    for (name, log) in logs {
        on_case(&name);
        let mut times = vec![];
        let mut report = None;
        for _ in 0..runs.max(1) {
            let t = std::time::Instant::now();
            let r = twip_diagnosis::diagnose(&log, &params, &options, &mut |_, _, _| {})?;
            times.push(t.elapsed().as_secs_f64());
            report = Some(r);
        }
        times.sort_by(f64::total_cmp);
        let r = report.expect("at least one run");
        let identified: Vec<(String, String, f64)> = r
            .effects
            .iter()
            .filter(|e| e.accepted)
            .flat_map(|e| {
                e.parameters
                    .iter()
                    .map(|(k, v)| (e.name.clone(), k.clone(), *v))
            })
            .collect();
        let wall = [times[0], times[times.len() / 2], times[times.len() - 1]];
        figures.push(DiagnosisFigure {
            case: name,
            log_seconds: seconds,
            runs: times.len(),
            wall_s: wall,
            accepted: r.accepted.clone(),
            identified,
        });
        done(figures.last().expect("just pushed"));
    }
    Ok(figures)
}
