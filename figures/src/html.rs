//! The self-contained HTML report of `twip diagnose --html`: the Markdown summary's tables and
//! inline SVG figures (no external file, script or font).

use plotters::prelude::*;
use twip_diagnosis::drive::{DrivePlotData, DriveReport};
use twip_diagnosis::{PlotData, Report};

type Res = Result<String, String>;
/// A named, coloured series of points.
type Points<'a> = (&'a str, RGBColor, &'a [(f64, f64)]);

fn e<E: std::fmt::Display>(x: E) -> String {
    x.to_string()
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
        return (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq)]
enum Style {
    Lines,
    Points,
}

/// Named, coloured series on one x–y chart, as lines or as points.
fn xy(title: &str, x: &str, y: &str, series: &[Points], style: Style) -> Res {
    let styled: Vec<(Points, Style)> = series.iter().map(|&s| (s, style)).collect();
    xy_styled(title, x, y, &styled)
}

/// [`xy`] with each series drawn its own way (points with a line through them).
fn xy_styled(title: &str, x: &str, y: &str, series: &[(Points, Style)]) -> Res {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (x0, x1) = range(series.iter().flat_map(|s| s.0.2.iter().map(|p| p.0)));
        let (y0, y1) = range(series.iter().flat_map(|s| s.0.2.iter().map(|p| p.1)));
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        c.configure_mesh().x_desc(x).y_desc(y).draw().map_err(e)?;
        for &((name, col, pts), style) in series {
            match style {
                Style::Lines => c
                    .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
                    .map_err(e)?
                    .label(name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    }),
                Style::Points => c
                    .draw_series(
                        pts.iter()
                            .map(|&p| Circle::new(p, 2, col.mix(0.6).filled())),
                    )
                    .map_err(e)?
                    .label(name)
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled())),
            };
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(svg)
}

/// Horizontal bars (label, value).
fn bars(title: &str, x: &str, items: &[(String, f64)]) -> Res {
    let mut svg = String::new();
    {
        let h = 60 + 26 * items.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (760, h)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (lo, hi) = range(items.iter().map(|i| i.1).chain([0.0]));
        let n = items.len().max(1);
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(150)
            .build_cartesian_2d(lo..hi, 0.0..n as f64)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc(x)
            .y_label_formatter(&|_| String::new())
            .disable_y_mesh()
            .draw()
            .map_err(e)?;
        // Category names beside their bars, in the left margin.
        let area = c.plotting_area().clone();
        let origin = area.get_base_pixel();
        let height = area.dim_in_pixel().1 as f64;
        for (k, (label, _)) in items.iter().enumerate() {
            let y = origin.1 + ((k as f64 + 0.5) / n as f64 * height) as i32 - 6;
            root.draw(&Text::new(
                label.clone(),
                (origin.0 - 145, y),
                ("sans-serif", 12),
            ))
            .map_err(e)?;
        }
        c.draw_series(items.iter().enumerate().map(|(k, (_, v))| {
            let row = (n - 1 - k) as f64;
            let col = if *v >= 0.0 { BLUE } else { RED };
            Rectangle::new([(0.0, row + 0.15), (*v, row + 0.85)], col.mix(0.7).filled())
        }))
        .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(svg)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The nominal model's worst windows, each a chart of the measured `quantity` against both
/// predictions: (t, measured, nominal, with the accepted effects) per sample.
fn worst_windows(windows: &[Vec<(f64, f64, f64, f64)>], quantity: &str, y: &str) -> Res {
    let mut html = String::from("<h2>Worst windows of the nominal model</h2>");
    for (k, w) in windows.iter().enumerate() {
        let meas: Vec<(f64, f64)> = w.iter().map(|x| (x.0, x.1)).collect();
        let before: Vec<(f64, f64)> = w.iter().map(|x| (x.0, x.2)).collect();
        let after: Vec<(f64, f64)> = w.iter().map(|x| (x.0, x.3)).collect();
        html.push_str(&xy(
            &format!("Window {}: measured vs predicted {quantity}", k + 1),
            "time (s)",
            y,
            &[
                ("measured", RGBColor(0, 0, 0), &meas),
                ("nominal model", RGBColor(200, 40, 40), &before),
                ("with accepted effects", RGBColor(30, 90, 200), &after),
            ],
            Style::Lines,
        )?);
    }
    Ok(html)
}

/// The rows the reader dropped, if any.
fn dropped_rows(dropped: &[String]) -> String {
    if dropped.is_empty() {
        return String::new();
    }
    let mut html = String::from("<h2>Dropped rows</h2><ul>");
    for d in dropped {
        html.push_str(&format!("<li>{}</li>", esc(d)));
    }
    html.push_str("</ul>");
    html
}

/// The page around a report's body.
fn page(body: &str) -> String {
    format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>twip diagnose</title><style>body{{font-family:sans-serif;max-width:800px;margin:auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #999;padding:3px 6px}}</style></head><body>{body}</body></html>\n"
    )
}

/// The HTML report of a drive's diagnosis: its tables, the worst windows, the error over
/// time and the losses against velocity.
pub fn drive_report(r: &DriveReport, p: &DrivePlotData, log_name: &str) -> Res {
    let blue = RGBColor(30, 90, 200);
    let red = RGBColor(200, 40, 40);
    let pos = esc(&r.position_unit);
    let units = r.motion.units();
    let mut body = String::new();
    body.push_str(&format!(
        "<h1>twip diagnose (drive) — {}</h1>",
        esc(log_name)
    ));
    body.push_str(&format!("<p><b>Verdict</b>: {}</p>", esc(&r.verdict)));
    body.push_str(&format!(
        "<p>{} rows at {:.1} ms ({} dropped); {:?} axis; horizon {:.0} ms; {}.</p>",
        r.rows_used,
        r.dt_s * 1e3,
        r.rows_dropped,
        r.motion,
        r.horizon_s * 1e3,
        esc(&r.split)
    ));
    body.push_str(&format!(
        "<table><tr><th>held-out RMS position error ({pos})</th><th>initial states corrected</th><th>raw k-step</th></tr><tr><td>nominal model</td><td>{:.4e}</td><td>{:.4e}</td></tr><tr><td>with accepted effects</td><td>{:.4e}</td><td>{:.4e}</td></tr></table><p>noise floor {:.2e} {pos}</p>",
        r.rms_nominal, r.rms_nominal_raw, r.rms_after, r.rms_after_raw, r.noise_floor
    ));
    if !r.parameter_file.is_empty() {
        body.push_str("<h2>Your parameter file is off</h2><p>A log of motion tells only the inertia over the gain: an inertia off by ×s is also a gain off by ×1/s.</p><table><tr><th>key</th><th>file</th><th>log</th><th>95 % interval</th></tr>");
        for (k, f, l, ci) in &r.parameter_file {
            body.push_str(&format!(
                "<tr><td><code>{}</code></td><td>{f}</td><td>{l:.5}</td><td>[{:.5}, {:.5}]</td></tr>",
                esc(k),
                ci[0],
                ci[1]
            ));
        }
        body.push_str("</table>");
    }
    body.push_str("<h2>Ranking</h2><table><tr><th>rank</th><th>candidate</th><th>accepted</th><th>parameter</th><th>95 % interval</th><th>held-out gain</th><th>significant</th></tr>");
    for x in &r.effects {
        body.push_str(&format!(
            "<tr><td>{}</td><td>{}{}</td><td>{}</td><td>{} = {:.5} {}{}</td><td>[{:.5}, {:.5}]</td><td>{:+.3e}</td><td>{}</td></tr>",
            x.rank,
            esc(&x.name),
            if x.class == twip_diagnosis::effects::Class::ParameterFile {
                " (parameter file)"
            } else {
                ""
            },
            if x.accepted { "<b>yes</b>" } else { "no" },
            esc(&x.parameter),
            x.value,
            esc(&x.unit),
            x.companions
                .iter()
                .map(|(n, v, u)| format!(", {} = {v:.5} {}", esc(n), esc(u)))
                .collect::<String>(),
            x.ci95[0],
            x.ci95[1],
            x.heldout_gain,
            if x.significant {
                "yes"
            } else if x.at_bound {
                "no (at its bound)"
            } else {
                "no"
            }
        ));
    }
    body.push_str("</table>");
    if !r.halves.is_empty() {
        body.push_str("<h2>One half predicts the other</h2><table><tr><th>identified on</th><th>values</th><th>RMS on the other half: nominal</th><th>with them</th></tr>");
        for h in &r.halves {
            body.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{:.4e}</td><td>{:.4e}</td></tr>",
                esc(&h.direction),
                esc(&h
                    .values
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")),
                h.rms_nominal,
                h.rms_with_effects
            ));
        }
        body.push_str("</table>");
    }
    body.push_str("<h2>Losses against velocity</h2><p>What the drive's force went into: gain·command − inertia·acceleration, from local fits of the encoder (an inverse-dynamics estimate, medians per speed bin; independent of the fit, which never differentiates), and the friction law of the accepted effects.</p>");
    body.push_str(&xy(
        "Losses against velocity",
        &format!("velocity ({})", units.velocity),
        &format!("force ({})", units.force),
        &[
            (
                "from the log (binned medians)",
                RGBColor(0, 0, 0),
                &p.losses_measured,
            ),
            ("accepted effects' friction", blue, &p.losses_model),
        ],
        Style::Points,
    )?);
    body.push_str("<h2>Held-out error over time</h2>");
    body.push_str(&xy(
        "RMS position error of each held-out window, initial state corrected",
        "window start (s)",
        &format!("RMS error ({pos})"),
        &[
            ("nominal model", red, &p.error_before),
            ("with accepted effects", blue, &p.error_after),
        ],
        Style::Points,
    )?);
    body.push_str(&worst_windows(
        &p.windows,
        "position",
        &format!("position ({pos})"),
    )?);
    body.push_str(&dropped_rows(&r.dropped));
    for n in &r.notes {
        body.push_str(&format!("<p><i>{}</i></p>", esc(n)));
    }
    Ok(page(&body))
}

pub fn report(r: &Report, p: &PlotData, log_name: &str) -> Res {
    let blue = RGBColor(30, 90, 200);
    let red = RGBColor(200, 40, 40);
    let green = RGBColor(20, 140, 60);
    let mut body = String::new();
    body.push_str(&format!("<h1>twip diagnose — {}</h1>", esc(log_name)));
    body.push_str(&format!(
        "<p><b>{}</b>: {}</p>",
        if r.unexplained {
            "Unexplained gap"
        } else {
            "Explained"
        },
        esc(&r.unexplained_reason)
    ));
    body.push_str("<table><tr><th>held-out NRMSE</th><th>tilt</th><th>tilt_rate</th><th>encoder_angle</th><th>total</th></tr>");
    for (name, g) in [
        ("nominal model", &r.gap_before),
        ("with accepted effects", &r.gap_after),
    ] {
        body.push_str(&format!(
            "<tr><td>{name}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td></tr>",
            g.tilt, g.tilt_rate, g.encoder_angle, g.total
        ));
    }
    body.push_str(&format!(
        "</table><p>{} · horizon {:.0} ms · noise floor {:.4}</p>",
        esc(&r.split),
        r.horizon_s * 1e3,
        r.noise_floor_total
    ));
    body.push_str(&result_tables(r));
    let ranking: Vec<(String, f64)> = r
        .effects
        .iter()
        .map(|x| (x.name.clone(), x.heldout_gain))
        .collect();
    body.push_str(&bars(
        "Held-out NRMSE removed by each candidate",
        "held-out gain (NRMSE)",
        &ranking,
    )?);
    body.push_str(&drift(r)?);
    body.push_str(&worst_windows(&p.windows, "tilt rate", "θ2' (rad/s)")?);
    body.push_str("<h2>Residual over time</h2>");
    body.push_str(&xy(
        "Tilt-rate prediction error halfway through the horizon",
        "time (s)",
        "residual (rad/s)",
        &[
            ("nominal model", red, &p.residual_before),
            ("with accepted effects", blue, &p.residual_after),
        ],
        Style::Lines,
    )?);
    body.push_str("<h2>Residual spectrum per band (nominal model)</h2>");
    let bands: Vec<(String, f64)> = r
        .bands
        .iter()
        .map(|b| {
            (
                format!("{:.1}–{:.1} Hz", b.band_hz[0], b.band_hz[1]),
                100.0 * b.power_share,
            )
        })
        .collect();
    body.push_str(&bars(
        "Share of the tilt-rate residual's power",
        "share of power (%)",
        &bands,
    )?);
    body.push_str("<h2>Residual vs wheel-relative speed</h2>");
    body.push_str(&xy(
        "Window NRMSE against |θ1' − θ2'| at the window start",
        "|θ1' − θ2'| (rad/s)",
        "window NRMSE",
        &[
            ("nominal model", red, &p.speed_before),
            ("with accepted effects", green, &p.speed_after),
        ],
        Style::Points,
    )?);
    body.push_str(&disturbances(r, p)?);
    body.push_str("<h2>Regimes</h2><ul>");
    for g in &r.regimes {
        body.push_str(&format!(
            "<li>{}: NRMSE {:.4} ({} windows)</li>",
            esc(&g.regime),
            g.nrmse_total,
            g.windows
        ));
    }
    body.push_str("</ul>");
    body.push_str(&dropped_rows(&r.dropped));
    for n in r.notes.iter().filter(|n| !n.is_empty()) {
        body.push_str(&format!("<p><i>{}</i></p>", esc(n)));
    }
    Ok(page(&body))
}

/// The parameter file's values that are off, the ranking of every candidate and the residual
/// tests, as tables.
fn result_tables(r: &Report) -> String {
    let mut body = String::new();
    // The file's values that are off first: what a user fixes before anything else.
    if !r.parameter_file.is_empty() {
        body.push_str("<h2>Your parameter file is off</h2><p>Not unmodelled effects: the model has these, at other values.</p><table><tr><th>key</th><th>in the file</th><th>the log says</th><th>95 % interval</th><th>change</th></tr>");
        for c in &r.parameter_file {
            body.push_str(&format!(
                "<tr><td><code>{}</code></td><td>{} {u}</td><td>{:.4} {u}</td><td>[{:.4}, {:.4}]</td><td>{:+.1} %</td></tr>",
                esc(&c.key),
                c.file_value,
                c.log_value,
                c.ci95[0],
                c.ci95[1],
                100.0 * (c.log_value / c.file_value - 1.0),
                u = esc(&c.unit)
            ));
        }
        body.push_str("</table>");
    }
    body.push_str("<h2>Ranking</h2><table><tr><th>rank</th><th>effect</th><th>accepted</th><th>parameter</th><th>95 % interval</th><th>held-out gain</th></tr>");
    for x in &r.effects {
        let (k, v, unit, ci) = x.main();
        let shape = x.shape_text();
        body.push_str(&format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{k} = {v:.5} {}{}</td><td>[{:.5}, {:.5}]</td><td>{:+.4}{}</td></tr>",
            x.rank,
            if x.class == twip_diagnosis::effects::Class::ParameterFile {
                format!("{} (parameter file)", x.name)
            } else {
                x.name.clone()
            },
            if x.accepted {
                "<b>yes</b>"
            } else if r.stand_ins.contains(&x.name) {
                "no (stand-in)"
            } else {
                "no"
            },
            esc(unit),
            if shape.is_empty() {
                String::new()
            } else {
                format!(" ({})", esc(&shape))
            },
            ci[0],
            ci[1],
            x.heldout_gain,
            if x.at_bound { " (at its bound)" } else { "" }
        ));
    }
    body.push_str("</table>");
    body.push_str("<h2>Is what remains noise?</h2><p>Tilt-rate residual halfway through the horizon, initial state corrected, one per window; 99 % tests.</p><table><tr><th>model</th><th>samples</th><th>Ljung–Box (lags 1–10)</th><th>white</th><th>input cross-correlation n·Σr² (lags 0–10)</th><th>independent of the input</th></tr>");
    for (name, t) in [
        ("nominal", &r.residuals_nominal),
        ("with accepted effects", &r.residuals),
    ] {
        body.push_str(&format!(
            "<tr><td>{name}</td><td>{}</td><td>{:.1} (99 %: {:.1})</td><td>{}</td><td>{:.1} (99 %: {:.1})</td><td>{}</td></tr>",
            t.samples,
            t.ljung_box,
            t.ljung_box_99,
            if t.white { "yes" } else { "<b>no</b>" },
            t.input_statistic,
            t.input_statistic_99,
            if t.independent_of_input { "yes" } else { "<b>no</b>" },
        ));
    }
    body.push_str("</table>");
    body
}

/// Each drifting effect's values per identification block against time, with its trend.
fn drift(r: &Report) -> Res {
    let mut body = String::new();
    for d in &r.drift {
        body.push_str(&format!(
            "<h2>{}: <code>{}.{}</code> over the run</h2><p>{}{}</p>",
            if d.accepted {
                "Drift"
            } else {
                "A trend, not accepted"
            },
            esc(&d.name),
            esc(&d.parameter),
            esc(&d.describe().replace('`', "")),
            if d.accepted {
                String::new()
            } else {
                format!(": {}", esc(&d.why_not))
            }
        ));
        let line: Vec<(f64, f64)> = (0..=20)
            .map(|k| {
                let t = d.span_s[0] + (d.span_s[1] - d.span_s[0]) * k as f64 / 20.0;
                (t, d.value_at(t))
            })
            .collect();
        body.push_str(&xy_styled(
            &format!(
                "{}.{}, fitted on each identification block alone",
                d.name, d.parameter
            ),
            "time (s)",
            &format!(
                "{} ({})",
                d.parameter,
                if d.unit.is_empty() { "1" } else { &d.unit }
            ),
            &[
                (
                    ("per block", RGBColor(30, 90, 200), &d.blocks),
                    Style::Points,
                ),
                (("trend", RGBColor(200, 40, 40), &line), Style::Lines),
            ],
        )?);
    }
    Ok(body)
}

/// The external generalised force with the disturbances found on it, and their list.
fn disturbances(r: &Report, p: &PlotData) -> Res {
    let red = RGBColor(200, 40, 40);
    let mut body = String::new();
    body.push_str("<h2>Disturbances</h2>");
    // Each disturbance as a pulse of its peak's height over its span, on a zero line.
    let found: Vec<(f64, f64)> = r
        .disturbances
        .iter()
        .flat_map(|d| {
            let end = d.start_s + d.duration_s;
            [
                (d.start_s, 0.0),
                (d.start_s, d.peak_torque_nm),
                (end, d.peak_torque_nm),
                (end, 0.0),
            ]
        })
        .collect();
    body.push_str(&xy(
        "External generalised force E (every wheel–body torque cancels in it): pushes stand out",
        "time (s)",
        "E (N·m)",
        &[
            ("E", RGBColor(90, 90, 90), &p.external_torque),
            ("disturbances found (span, peak)", red, &found),
        ],
        Style::Lines,
    )?);
    if r.disturbances.is_empty() {
        body.push_str("<p>None found.</p>");
    } else {
        body.push_str("<ul>");
        for d in &r.disturbances {
            body.push_str(&format!(
                "<li>{}</li>",
                esc(&d.summary(r.disturbances_left_out))
            ));
        }
        body.push_str("</ul>");
    }
    Ok(body)
}
