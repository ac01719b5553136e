//! What the drive diagnosis shows: the data of its plot and its Markdown report.

use super::*;

/// What the HTML report of a drive draws.
#[derive(Debug, Clone, Default)]
pub struct DrivePlotData {
    /// The nominal model's three worst held-out windows: (t, measured position, predicted by
    /// the nominal model, with the accepted effects), initial states corrected.
    pub windows: Vec<Vec<(f64, f64, f64, f64)>>,
    /// (window start t, the window's RMS position error) of every held-out window: nominal
    /// model, with the accepted effects.
    pub error_before: Vec<(f64, f64)>,
    pub error_after: Vec<(f64, f64)>,
    /// The losses against velocity, model-free: gain·command − inertia·acceleration from
    /// the local fits (an inverse-dynamics estimate, binned medians: what the drive's force
    /// went into), and the accepted effects' friction law (viscous, Coulomb, static, offset).
    pub losses_measured: Vec<(f64, f64)>,
    pub losses_model: Vec<(f64, f64)>,
}

impl DriveEffects {
    /// The accepted values of a report (the no-effect value elsewhere).
    pub fn accepted_in(r: &DriveReport) -> DriveEffects {
        let mut e = DriveEffects::default();
        for x in r.effects.iter().filter(|x| x.accepted) {
            if let Some(k) = DRIVE_EFFECTS.iter().find(|k| k.name() == x.name) {
                e.set(*k, x.value);
            }
            for (name, v, _) in &x.companions {
                if let Some(k) = DRIVE_PARAMETERS.iter().find(|k| k.name() == name) {
                    e.set(*k, *v);
                }
            }
        }
        e
    }
}

/// The figures of the HTML report of the diagnosis `r` of `log` (with the options it was
/// made with).
pub fn drive_plot_data(
    log: &DriveLog,
    p: &DriveParams,
    o: &DriveOptions,
    r: &DriveReport,
) -> Result<DrivePlotData, String> {
    let d = Data::new(log)?;
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let model = Model { d: &d, p, horizon };
    let sp = split(&d, o, horizon);
    let nominal = DriveEffects::default();
    let after = DriveEffects::accepted_in(r);
    let mut out = DrivePlotData::default();
    let mut worst: Vec<(f64, usize)> = vec![];
    for &i in sp.heldout_blocks.iter().flatten() {
        let t = i as f64 * d.dt;
        let b = model.window(&nominal, i, None);
        let a = model.window(&after, i, None);
        let rms = |w: WindowError| (w.projected / w.n.max(1) as f64).sqrt();
        out.error_before.push((t, rms(b)));
        out.error_after.push((t, rms(a)));
        worst.push((b.projected, i));
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    for &(_, i) in worst.iter().take(3) {
        let (mut rb, mut ra) = (vec![], vec![]);
        model.window(&nominal, i, Some(&mut rb));
        model.window(&after, i, Some(&mut ra));
        out.windows.push(
            (0..horizon)
                .map(|k| {
                    let meas = d.q[i + 1 + k];
                    ((i + 1 + k) as f64 * d.dt, meas, meas + rb[k], meas + ra[k])
                })
                .collect(),
        );
    }
    // Losses against velocity: binned medians over ±1.2 of the typical speed.
    let m = p.inertia * after.get(DriveEffect::Inertia);
    let v_max = 1.2 * d.v_typ.max(1e-12);
    const BINS: usize = 61;
    let mut bins: Vec<Vec<f64>> = vec![vec![]; BINS];
    for (k, x) in d.x0.iter().enumerate() {
        if !x[2].is_finite() || x[1].abs() > v_max {
            continue;
        }
        let u = match p.saturation_v {
            Some(s) => d.u[k].clamp(-s, s),
            None => d.u[k],
        };
        let b = (((x[1] + v_max) / (2.0 * v_max)) * (BINS - 1) as f64).round() as usize;
        bins[b.min(BINS - 1)].push(p.gain * u - m * x[2]);
    }
    for (b, vals) in bins.iter_mut().enumerate() {
        if vals.len() < 20 {
            continue;
        }
        vals.sort_by(f64::total_cmp);
        let v = -v_max + 2.0 * v_max * b as f64 / (BINS - 1) as f64;
        out.losses_measured.push((v, vals[vals.len() / 2]));
    }
    let fv = after.get(DriveEffect::ViscousFriction);
    let fc = after.get(DriveEffect::CoulombFriction);
    let fs = after.get(DriveEffect::StaticFriction);
    let vs = after.get(DriveEffect::StribeckVelocity);
    let off = after.get(DriveEffect::ForceOffset);
    for k in 0..=400 {
        let v = -v_max + 2.0 * v_max * k as f64 / 400.0;
        let drop = if vs > 0.0 {
            (-(v / vs).powi(2)).exp()
        } else {
            0.0
        };
        let dry = if v == 0.0 {
            0.0
        } else {
            v.signum() * (fc + fs * drop)
        };
        out.losses_model.push((v, fv * v + dry + off));
    }
    Ok(out)
}

/// The report as Markdown.
pub fn drive_markdown(r: &DriveReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# twip diagnose (drive)\n\n");
    let pos = &r.position_unit;
    let _ = writeln!(
        s,
        "{} rows at {:.1} ms ({} dropped); {:?} axis; horizon {:.0} ms; {}.\n",
        r.rows_used,
        r.dt_s * 1e3,
        r.rows_dropped,
        r.motion,
        r.horizon_s * 1e3,
        r.split
    );
    if let Some(b) = &r.time_base {
        let _ = writeln!(s, "**Time base**: {}.\n", b.describe(r.dt_s));
    }
    if !r.dropped.is_empty() {
        let _ = writeln!(s, "Dropped rows (first {}):\n", r.dropped.len());
        for d in &r.dropped {
            let _ = writeln!(s, "- {d}");
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "| held-out RMS position error ({pos}) | initial states corrected | raw k-step |\n|---|---|---|"
    );
    let _ = writeln!(
        s,
        "| nominal model | {:.4e} | {:.4e} |",
        r.rms_nominal, r.rms_nominal_raw
    );
    let _ = writeln!(
        s,
        "| with accepted effects | {:.4e} | {:.4e} |",
        r.rms_after, r.rms_after_raw
    );
    let _ = writeln!(
        s,
        "\nnoise floor (the local fits' residual: measurement noise and motion faster than ±{INIT_HALF_WIDTH} samples): {:.2e} {pos}\n",
        r.noise_floor
    );
    if !r.parameter_file.is_empty() {
        s.push_str("## Your parameter file is off\n\n| key | file | log | 95 % interval |\n|---|---|---|---|\n");
        let note = "_a log of motion tells only the inertia over the gain: an inertia off by ×s is also a gain off by ×1/s (check the amplifier and the motor constant before the CAD)_\n";
        for (k, f, l, ci) in &r.parameter_file {
            let _ = writeln!(s, "| `{k}` | {f} | {l:.5} | [{:.5}, {:.5}] |", ci[0], ci[1]);
        }
        s.push('\n');
        s.push_str(note);
        s.push('\n');
    }
    s.push_str("| rank | candidate | accepted | parameter | 95 % interval | held-out gain | significant |\n|---|---|---|---|---|---|---|\n");
    for e in &r.effects {
        let _ = writeln!(
            s,
            "| {} | {}{} | {} | {} = {:.5} {}{} | [{:.5}, {:.5}] | {:+.3e} | {} |",
            e.rank,
            e.name,
            if e.class == Class::ParameterFile {
                " (parameter file)"
            } else {
                ""
            },
            if e.accepted { "**yes**" } else { "no" },
            e.parameter,
            e.value,
            e.unit,
            e.companions
                .iter()
                .map(|(n, v, u)| format!(", {n} = {v:.5} {u}"))
                .collect::<String>(),
            e.ci95[0],
            e.ci95[1],
            e.heldout_gain,
            if e.significant {
                "yes"
            } else if e.at_bound {
                "no (at its bound)"
            } else {
                "no"
            }
        );
    }
    if !r.halves.is_empty() {
        s.push_str("\n| identified on | values | RMS on the other half: nominal | with them |\n|---|---|---|---|\n");
        for h in &r.halves {
            let _ = writeln!(
                s,
                "| {} | {} | {:.4e} | {:.4e} |",
                h.direction,
                h.values
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                h.rms_nominal,
                h.rms_with_effects
            );
        }
    }
    let _ = writeln!(s, "\n**Verdict**: {}\n", r.verdict);
    for n in &r.notes {
        let _ = writeln!(s, "_{n}_\n");
    }
    s
}
