use super::*;

/// A drive log written independently of the diagnosis's model: RK4 with 10 substeps per
/// sample, friction smooth (Fv·v + Fc·tanh(v / 1 mm/s)) instead of a stick-slip, a PD
/// position loop on a trapezoidal set-point plus a dither, and an encoder quantised at
/// 1 µm.
fn drive_log(fv: f64, fc: f64, offset: f64, mass_actual: f64, seconds: f64) -> DriveLog {
    let (gain, dt, sub) = (20.0, 1e-3, 10);
    let mut rng = twip_model::rng::Rng::new(7);
    let (mut q, mut v) = (0.0f64, 0.0f64);
    let mut log = DriveLog {
        delimiter: ',',
        ..Default::default()
    };
    let mut dither = 0.0;
    for k in 0..(seconds / dt) as usize {
        let t = k as f64 * dt;
        // Set-point: 0 → 0.2 m and back every 4 s, ramps of 1 s.
        let phase = t % 4.0;
        let r = 0.2 * (phase.min(1.0) - (phase - 2.0).clamp(0.0, 1.0));
        if k % 50 == 0 {
            dither = 0.5 * rng.gaussian();
        }
        let qm = (q / 1e-6).round() * 1e-6;
        let u = (60.0 * (r - qm) - 8.0 * v + dither).clamp(-10.0, 10.0);
        let acc = |v: f64| (gain * u - fv * v - fc * (v / 1e-3).tanh() - offset) / mass_actual;
        let h = dt / sub as f64;
        for _ in 0..sub {
            let (k1v, k1q) = (acc(v), v);
            let (k2v, k2q) = (acc(v + 0.5 * h * k1v), v + 0.5 * h * k1v);
            let (k3v, k3q) = (acc(v + 0.5 * h * k2v), v + 0.5 * h * k2v);
            let (k4v, k4q) = (acc(v + h * k3v), v + h * k3v);
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
        }
        log.t.push(t);
        log.voltage.push(u);
        log.position.push(qm);
    }
    log
}

fn params() -> DriveParams {
    DriveParams {
        motion: Motion::Linear,
        inertia: 50.0,
        gain: 20.0,
        saturation_v: Some(10.0),
    }
}

fn value(r: &DriveReport, name: &str) -> f64 {
    r.effects
        .iter()
        .find(|e| e.name == name)
        .map(|e| e.value)
        .unwrap_or(f64::NAN)
}

#[test]
fn friction_and_an_offset_of_an_independently_simulated_drive_are_named_and_sized() {
    let log = drive_log(150.0, 15.0, 2.0, 50.0, 16.0);
    let r = diagnose_drive(&log, &params(), &DriveOptions::default(), &mut |_, _, _| {}).unwrap();
    let mut got = r.accepted.clone();
    got.sort();
    assert_eq!(
        got,
        ["coulomb_friction", "force_offset", "viscous_friction"],
        "{}",
        drive_markdown(&r)
    );
    for (name, truth, tol) in [
        ("viscous_friction", 150.0, 0.05),
        ("coulomb_friction", 15.0, 0.05),
        ("force_offset", 2.0, 0.1),
    ] {
        let v = value(&r, name);
        assert!((v / truth - 1.0).abs() < tol, "{name}: {v} vs {truth}");
    }
    assert!(r.parameter_file.is_empty(), "{:?}", r.parameter_file);
    assert!(
        r.rms_after < 0.2 * r.rms_nominal,
        "{} vs {}",
        r.rms_after,
        r.rms_nominal
    );
    // Identified on one half, the effects predict the other.
    assert_eq!(r.halves.len(), 2);
    for h in &r.halves {
        assert!(h.rms_with_effects < 0.3 * h.rms_nominal, "{h:?}");
    }
}

#[test]
fn a_loggers_jittered_stamps_and_lost_rows_are_read_on_the_grid_and_find_the_same_drive() {
    // Stamps ±0.3 of a period off their sample and 2 % of the rows lost (runs of one or
    // two): the clean log's effects, sized within 2 % of its values, and the report says
    // how the time base was read. Without the grid, every jittered step was "not even".
    let clean = drive_log(150.0, 15.0, 2.0, 50.0, 16.0);
    let mut rng = twip_model::rng::Rng::new(11);
    let mut log = DriveLog {
        delimiter: ',',
        ..Default::default()
    };
    let mut k = 0;
    while k < clean.t.len() {
        // A run of one or two rows lost, the next one kept.
        if k > 100 && rng.uniform() < 0.015 {
            k += 1 + (rng.uniform() * 2.0) as usize;
        }
        if k >= clean.t.len() {
            break;
        }
        log.t.push(clean.t[k] + (rng.uniform() - 0.5) * 0.6e-3);
        log.voltage.push(clean.voltage[k]);
        log.position.push(clean.position[k]);
        k += 1;
    }
    let lost = clean.t.len() - log.t.len();
    assert!(lost > 300, "{lost}");
    let run = |log: &DriveLog| {
        diagnose_drive(log, &params(), &DriveOptions::default(), &mut |_, _, _| {}).unwrap()
    };
    let (a, b) = (run(&clean), run(&log));
    assert_eq!(a.accepted, b.accepted, "{}", drive_markdown(&b));
    for name in ["viscous_friction", "coulomb_friction", "force_offset"] {
        let (va, vb) = (value(&a, name), value(&b, name));
        assert!((vb / va - 1.0).abs() < 0.02, "{name}: {vb} vs {va}");
    }
    let base = b.time_base.clone().expect("a time base read on the grid");
    assert_eq!(base.filled_rows, lost);
    // Uniform within ±0.3 ms: 0.173 ms RMS.
    assert!(
        (base.jitter_rms_s / 0.173e-3 - 1.0).abs() < 0.1 && base.jitter_max_s < 0.4e-3,
        "{base:?}"
    );
    assert!(a.time_base.is_none());
    let text = drive_markdown(&b);
    assert!(
        text.contains("jitter") && text.contains("missing"),
        "{text}"
    );
}

#[test]
fn a_drive_without_losses_accepts_nothing_and_a_heavier_one_is_a_parameter_file_error() {
    let none = drive_log(0.0, 0.0, 0.0, 50.0, 16.0);
    let r = diagnose_drive(
        &none,
        &params(),
        &DriveOptions::default(),
        &mut |_, _, _| {},
    )
    .unwrap();
    assert!(
        r.accepted.is_empty() && r.parameter_file.is_empty(),
        "{}",
        drive_markdown(&r)
    );
    let heavy = drive_log(0.0, 0.0, 0.0, 57.5, 16.0);
    let r = diagnose_drive(
        &heavy,
        &params(),
        &DriveOptions::default(),
        &mut |_, _, _| {},
    )
    .unwrap();
    assert!(r.accepted.is_empty(), "{}", drive_markdown(&r));
    let (key, file, log_value, _) = &r.parameter_file[0];
    assert_eq!(key, "drive.inertia");
    assert_eq!(*file, 50.0);
    assert!((log_value / 57.5 - 1.0).abs() < 0.03, "{log_value}");
}

/// The breakaway from rest is timed within the step: a force ramping through it moves
/// the axis by an amount that changes smoothly with the breakaway force, not in steps
/// of one sample's force (which left the fit and the interval no slope to use).
#[test]
fn an_axis_breaks_away_when_a_ramping_force_crosses_its_breakaway() {
    let travel = |breakaway: f64| {
        let axis = Axis {
            m: 10.0,
            fv: 0.0,
            fc: 10.0,
            breakaway,
            stribeck: 0.0,
        };
        let (mut v, mut q, mut f_prev) = (0.0, 0.0, 0.0);
        for k in 1..=30 {
            let f = k as f64; // 1 N per 1 ms sample
            let (w, dq) = axis.step(v, f_prev, f, 1e-3);
            v = w;
            q += dq;
            f_prev = f;
        }
        q
    };
    // Below the last sample's force: it has moved; more breakaway, less travel.
    let (a, b, c) = (travel(15.0), travel(15.01), travel(15.02));
    assert!(a > 0.0);
    assert!(a > b && b > c, "{a} {b} {c}");
    // Smooth: equal steps of the breakaway, nearly equal changes of the travel.
    assert!(((a - b) / (b - c) - 1.0).abs() < 0.05, "{a} {b} {c}");
    // Never moves while the force stays within it.
    assert_eq!(travel(31.0), 0.0);
}

/// A Stribeck velocity keeps the friction near the breakaway at low speed: the axis
/// gains speed more slowly just after breaking away than with a step to Coulomb.
#[test]
fn a_stribeck_velocity_slows_the_start_after_breakaway() {
    let speed = |stribeck: f64| {
        let axis = Axis {
            m: 1.0,
            fv: 0.0,
            fc: 1.0,
            breakaway: 2.0,
            stribeck,
        };
        let mut v = 0.0;
        for _ in 0..10 {
            v = axis.step(v, 2.5, 2.5, 1e-3).0;
        }
        v
    };
    // A step: (2.5 − 1) N on 1 kg for 10 ms.
    assert!((speed(0.0) - 0.015).abs() < 1e-9, "{}", speed(0.0));
    assert!(speed(0.01) < 0.6 * speed(0.0), "{}", speed(0.01));
    // A tiny one is a step but for the first sample (which starts at the breakaway).
    assert!(speed(1e-6) > 0.9 * speed(0.0), "{}", speed(1e-6));
}

#[test]
fn a_short_or_still_log_is_refused_with_why() {
    let short = drive_log(10.0, 1.0, 0.0, 50.0, 8.0);
    let e = diagnose_drive(
        &short,
        &params(),
        &DriveOptions::default(),
        &mut |_, _, _| {},
    )
    .unwrap_err();
    assert!(matches!(e, crate::DiagnoseError::TooShort(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("at least 12 s"), "{e}");
    let mut still = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
    still.position.iter_mut().for_each(|q| *q = 0.1);
    let e = diagnose_drive(
        &still,
        &params(),
        &DriveOptions::default(),
        &mut |_, _, _| {},
    )
    .unwrap_err();
    assert!(
        matches!(e, crate::DiagnoseError::NothingToIdentify(_)),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(e.contains("hardly moves"), "{e}");
    // A gap in time longer than the rows filled in names its lines; a slow log is refused
    // with the rate it needs.
    let mut gap = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
    let rows = 5000..5000 + crate::usable::MAX_FILLED_RUN + 1;
    gap.t.drain(rows.clone());
    gap.voltage.drain(rows.clone());
    gap.position.drain(rows);
    let e =
        diagnose_drive(&gap, &params(), &DriveOptions::default(), &mut |_, _, _| {}).unwrap_err();
    assert!(matches!(e, crate::DiagnoseError::TimeBase(_)), "{e:?}");
    let e = e.to_string();
    assert!(
        e.contains("not even") && e.contains("line 5001 to line 5002"),
        "{e}"
    );
    let full = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
    let slow = DriveLog {
        t: full.t.iter().step_by(5).copied().collect(),
        voltage: full.voltage.iter().step_by(5).copied().collect(),
        position: full.position.iter().step_by(5).copied().collect(),
        ..Default::default()
    };
    let e = diagnose_drive(
        &slow,
        &params(),
        &DriveOptions::default(),
        &mut |_, _, _| {},
    )
    .unwrap_err();
    assert!(matches!(e, crate::DiagnoseError::TooSlow(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("500 Hz or more"), "{e}");
}
