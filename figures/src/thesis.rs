//! SVG figures of `twip reproduce`, numbered as in the thesis.

use plotters::prelude::*;
use std::path::Path;
use twip_design::thesis::{Series, StateFeedbackMap, pulse_responses, state_feedback_map};
use twip_model::Params;
use twip_model::poly::Poly;
use twip_model::tf::{TransferFunction, log_space, thesis};

type Res = Result<(), String>;

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

/// Root locus of 1 + k·L(s) = 0 for k from 1e-4 to 1e7, with L's poles (×) and zeros (○).
fn root_locus(path: &Path, title: &str, l: &TransferFunction, window: (f64, f64, f64, f64)) -> Res {
    let root = SVGBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let (x0, x1, y0, y1) = window;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc("real axis σ (1/s)")
        .y_desc("imaginary axis ω (rad/s)")
        .draw()
        .map_err(err(path))?;
    let inside = |z: &nalgebra::Complex<f64>| z.re >= x0 && z.re <= x1 && z.im >= y0 && z.im <= y1;
    let mut pts = vec![];
    for k in log_space(1e-4, 1e7, 3000) {
        for z in l.closed_loop_characteristic(k).roots() {
            if inside(&z) {
                pts.push((z.re, z.im));
            }
        }
    }
    chart
        .draw_series(pts.iter().map(|&p| Circle::new(p, 1, BLUE.filled())))
        .map_err(err(path))?
        .label("closed-loop poles as the gain k rises")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BLUE.filled()));
    let poles: Vec<(f64, f64)> = l
        .poles()
        .iter()
        .filter(|z| inside(z))
        .map(|z| (z.re, z.im))
        .collect();
    chart
        .draw_series(poles.iter().map(|&p| Cross::new(p, 7, RED.stroke_width(2))))
        .map_err(err(path))?
        .label("open-loop poles")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    let zeros: Vec<(f64, f64)> = l
        .zeros()
        .iter()
        .filter(|z| inside(z))
        .map(|z| (z.re, z.im))
        .collect();
    chart
        .draw_series(
            zeros
                .iter()
                .map(|&p| Circle::new(p, 6, BLACK.stroke_width(2))),
        )
        .map_err(err(path))?
        .label("open-loop zeros")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))
}

/// Bode magnitude (dB) and phase (°) of several loops.
fn bode(path: &Path, title: &str, loops: &[(&str, TransferFunction)]) -> Res {
    let root = SVGBackend::new(path, (800, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(err(path))?;
    let (top, bottom) = root.split_vertically(330);
    let omegas = log_space(1e-3, 1e4, 800);
    let data: Vec<Vec<(f64, f64, f64)>> = loops.iter().map(|(_, l)| l.bode(&omegas)).collect();
    let colors = [BLUE, RED, GREEN, MAGENTA];
    let (mut mmin, mut mmax, mut pmin, mut pmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for d in &data {
        for &(_, m, p) in d {
            let db = 20.0 * m.log10();
            mmin = mmin.min(db);
            mmax = mmax.max(db);
            pmin = pmin.min(p);
            pmax = pmax.max(p);
        }
    }
    let mut mag = ChartBuilder::on(&top)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d((1e-3..1e4).log_scale(), (mmin - 5.0)..(mmax + 5.0))
        .map_err(err(path))?;
    mag.configure_mesh()
        .x_desc("ω (rad/s)")
        .y_desc("magnitude (dB)")
        .draw()
        .map_err(err(path))?;
    for (i, ((name, _), d)) in loops.iter().zip(&data).enumerate() {
        let c = colors[i % colors.len()];
        mag.draw_series(LineSeries::new(
            d.iter().map(|&(w, m, _)| (w, 20.0 * m.log10())),
            c.stroke_width(2),
        ))
        .map_err(err(path))?
        .label(*name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    mag.draw_series(LineSeries::new([(1e-3, 0.0), (1e4, 0.0)], BLACK.mix(0.4)))
        .map_err(err(path))?;
    mag.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err(path))?;
    let mut ph = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((1e-3..1e4).log_scale(), (pmin - 10.0)..(pmax + 10.0))
        .map_err(err(path))?;
    ph.configure_mesh()
        .x_desc("ω (rad/s)")
        .y_desc("phase (°)")
        .draw()
        .map_err(err(path))?;
    for (i, d) in data.iter().enumerate() {
        let c = colors[i % colors.len()];
        ph.draw_series(LineSeries::new(
            d.iter().map(|&(w, _, p)| (w, p)),
            c.stroke_width(2),
        ))
        .map_err(err(path))?;
    }
    root.present().map_err(err(path))
}

/// A pulse response on the linear model (left) beside the nonlinear robot (right).
fn pulse_pair(
    path: &Path,
    title: &str,
    ylabel: &str,
    pick: fn(&Series) -> &[f64],
    lin: &Series,
    nl: &Series,
) -> Res {
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(err(path))?;
    let (left, right) = root.split_horizontally(550);
    for (area, s, name, color) in [
        (&left, lin, "linear model (as the thesis)", BLUE),
        (&right, nl, "nonlinear robot with back-EMF, 1 kHz", RED),
    ] {
        let ys = pick(s);
        let (lo, hi) = ys
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let pad = ((hi - lo) * 0.1).max(1e-9);
        let t1 = s.t.last().copied().unwrap_or(1.0);
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(75)
            .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))
            .map_err(err(path))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(ylabel)
            .draw()
            .map_err(err(path))?;
        chart
            .draw_series(LineSeries::new(
                s.t.iter().copied().zip(ys.iter().copied()),
                color.stroke_width(2),
            ))
            .map_err(err(path))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err(path))?;
    }
    root.present().map_err(err(path))
}

/// Figure 5-1: the singularities of the system with state feedback.
fn pole_zero_map(path: &Path, m: &StateFeedbackMap) -> Res {
    let root = SVGBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let all = m
        .open_loop_poles
        .iter()
        .chain(&m.zeros)
        .chain(&m.placed)
        .chain(&m.thesis_gains);
    let (lo, hi, im) = all.fold((0.0f64, 0.0f64, 1.0f64), |(lo, hi, im), z| {
        (lo.min(z.re), hi.max(z.re), im.max(z.im.abs()))
    });
    let (x0, x1) = (lo - 0.1 * (hi - lo + 1.0), hi + 0.1 * (hi - lo + 1.0));
    let y = 1.2 * im;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 5-1: pole-zero map of the system with state feedback",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, -y..y)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc("real axis σ (1/s)")
        .y_desc("imaginary axis ω (rad/s)")
        .draw()
        .map_err(err(path))?;
    let pts = |v: &[nalgebra::Complex<f64>]| v.iter().map(|z| (z.re, z.im)).collect::<Vec<_>>();
    chart
        .draw_series(
            pts(&m.open_loop_poles)
                .into_iter()
                .map(|p| Cross::new(p, 7, RED.stroke_width(2))),
        )
        .map_err(err(path))?
        .label("open-loop poles of θ2/τ (lossy plant)")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    chart
        .draw_series(
            pts(&m.zeros)
                .into_iter()
                .map(|p| Circle::new(p, 6, BLACK.stroke_width(2))),
        )
        .map_err(err(path))?
        .label("zero (state feedback does not move it)")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.stroke_width(2)));
    chart
        .draw_series(
            pts(&m.placed)
                .into_iter()
                .map(|p| Circle::new(p, 5, BLUE.filled())),
        )
        .map_err(err(path))?
        .label("closed loop, the §5.2 design: −100, −10, −5.02 (1 kHz)")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, BLUE.filled()));
    chart
        .draw_series(
            pts(&m.thesis_gains)
                .into_iter()
                .map(|p| TriangleMarker::new(p, 7, MAGENTA.filled())),
        )
        .map_err(err(path))?
        .label("closed loop with the thesis's printed K = [2, 8338, 10 108]")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, MAGENTA.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))
}

/// Figure 6-1: the motor's torque-speed line. The thesis's idealised curve (§6.2: 2.4 N·m at
/// stall at 12 V, 100 rpm), Table A.2's (4.9 N·m, 10.47 rad/s, slope Km²), and the line the
/// simulator drives, from Kt, Ke and R at the supply voltage: the three do not agree (docs/control-laws.md,
/// "Where we read the thesis differently").
fn torque_speed(path: &Path, p: &Params) -> Res {
    let m = &p.motor;
    let rpm100 = 100.0 * 2.0 * std::f64::consts::PI / 60.0;
    let stall_model = m.torque_constant_nm_a / m.resistance_ohm * m.supply_voltage_v;
    let ke = if m.back_emf_constant_vs > 0.0 {
        m.back_emf_constant_vs
    } else {
        m.torque_constant_nm_a
    };
    let no_load_model = m.supply_voltage_v / ke;
    let lines = [
        (
            "thesis §6.2, idealised: 2.4 N·m at stall, 100 rpm".to_string(),
            2.4,
            rpm100,
            BLUE,
        ),
        (
            format!("Table A.2: τmax 4.9 N·m, ωmax {rpm100:.2} rad/s (slope Km² = 0.468)"),
            4.9,
            rpm100,
            RED,
        ),
        (
            format!(
                "simulated motor at {} V: Kt/R·V = {stall_model:.2} N·m, V/Ke = {no_load_model:.2} rad/s",
                m.supply_voltage_v
            ),
            stall_model,
            no_load_model,
            GREEN,
        ),
    ];
    let root = SVGBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let wmax = lines.iter().map(|l| l.2).fold(0.0, f64::max) * 1.1;
    let tmax = lines.iter().map(|l| l.1).fold(0.0, f64::max) * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 6-1: torque-speed line of one RH-11D motor",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..wmax, 0.0..tmax)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc("speed ω (rad/s)")
        .y_desc("torque τ (N·m)")
        .draw()
        .map_err(err(path))?;
    for (name, stall, no_load, color) in lines {
        chart
            .draw_series(LineSeries::new(
                [(0.0, stall), (no_load, 0.0)],
                color.stroke_width(2),
            ))
            .map_err(err(path))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))
}

/// Writes every figure into `dir`; returns the files written.
pub fn write_all(p: &Params, dt: f64, dir: &Path) -> Result<Vec<String>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files = vec![];
    let mut file = |name: &str| {
        files.push(name.to_string());
        dir.join(name)
    };
    let neg = |g: TransferFunction| TransferFunction::raw(g.num.scale(-1.0), g.den);
    let lossless = neg(thesis::lossless(p));
    let lossy = neg(thesis::lossy(p));
    // PD with its zero where `reproduce` puts it (Kp/Kd = 7.17).
    let pd = TransferFunction::raw(Poly::desc(&[1.0, 7.17]), Poly::constant(1.0));
    let integ = TransferFunction::raw(Poly::constant(1.0), Poly::desc(&[1.0, 0.0]));
    let ll = TransferFunction::raw(
        Poly::desc(&[0.062, 1.0]).mul(&Poly::desc(&[370.0, 1.0])),
        Poly::desc(&[0.02, 1.0, 0.0]),
    );
    let pid = TransferFunction::raw(Poly::desc(&[1.0, 16.0, 128.0]), Poly::desc(&[1.0, 0.0]));
    root_locus(
        &file("fig2-2_root_locus_plant.svg"),
        "Fig. 2-2: root locus of the lossless plant −θ2/τ",
        &lossless,
        (-12.0, 12.0, -10.0, 10.0),
    )?;
    root_locus(
        &file("fig2-3_root_locus_pd.svg"),
        "Fig. 2-3: lossless plant with PD control (zero at −7.17)",
        &pd.series(&lossless),
        (-40.0, 10.0, -20.0, 20.0),
    )?;
    root_locus(
        &file("fig3-2_root_locus_lossy.svg"),
        "Fig. 3-2: root locus of the lossy plant (bearing loss b)",
        &lossy,
        (-12.0, 12.0, -10.0, 10.0),
    )?;
    root_locus(
        &file("fig4-3_root_locus_integrator.svg"),
        "Fig. 4-3: lossy plant with an integrator",
        &integ.series(&lossy),
        (-12.0, 12.0, -15.0, 15.0),
    )?;
    root_locus(
        &file("fig4-4_root_locus_lead_lag.svg"),
        "Fig. 4-4: lead-lag compensated system",
        &ll.series(&lossy),
        (-80.0, 20.0, -60.0, 60.0),
    )?;
    root_locus(
        &file("fig4-7_root_locus_pid.svg"),
        "Fig. 4-7: PID compensated system (zeros −8 ± 8j)",
        &pid.series(&lossy),
        (-40.0, 10.0, -30.0, 30.0),
    )?;
    bode(
        &file("fig4-1_bode_lossy.svg"),
        "Fig. 4-1: frequency response of the lossy plant −θ2/τ",
        &[("−θ2/τ (lossy)", lossy.clone())],
    )?;
    bode(
        &file("fig4-2_bode_lossy_pd.svg"),
        "Fig. 4-2: lossy plant with a PD controller",
        &[
            ("−θ2/τ (lossy)", lossy.clone()),
            (
                "PD·(−θ2/τ), PD = 3.06 (s + 7.17)",
                pd.scale_num(3.062).series(&lossy),
            ),
        ],
    )?;
    pole_zero_map(
        &file("fig5-1_pole_zero_state_feedback.svg"),
        &state_feedback_map(p, dt).map_err(|e| e.to_string())?,
    )?;
    torque_speed(&file("fig6-1_torque_speed.svg"), p)?;
    let responses = pulse_responses(p, dt).map_err(|e| e.to_string())?;
    let tilt: fn(&Series) -> &[f64] = |s| &s.tilt;
    let torque: fn(&Series) -> &[f64] = |s| &s.torque;
    for (name, r) in &responses {
        let (fr, fe, what) = match *name {
            "lead_lag" => ("fig4-5", "fig4-6", "lead-lag"),
            "pid" => ("fig4-8", "fig4-9", "PID"),
            _ => ("fig5-2", "fig5-3", "state feedback (pole placement)"),
        };
        pulse_pair(
            &file(&format!("{fr}_pulse_{name}.svg")),
            &format!(
                "Fig. {}: {what}, response to the pulse (1 N·m on the body, 0.4 s)",
                &fr[3..]
            ),
            "tilt θ2 (rad)",
            tilt,
            &r.linear,
            &r.nonlinear,
        )?;
        pulse_pair(
            &file(&format!("{fe}_effort_{name}.svg")),
            &format!("Fig. {}: {what}, control effort", &fe[3..]),
            "torque τ (N·m)",
            torque,
            &r.linear,
            &r.nonlinear,
        )?;
    }
    Ok(files)
}

trait ScaleNum {
    fn scale_num(&self, k: f64) -> TransferFunction;
}

impl ScaleNum for TransferFunction {
    fn scale_num(&self, k: f64) -> TransferFunction {
        TransferFunction::raw(self.num.scale(k), self.den.clone())
    }
}
