//! The estimator bench's figure: every estimator's tilt error over time.

use twip_selfcheck::estimators::TrialTrace;

/// The tilt error over time of every estimator: rows without and with a gyro bias, columns
/// the two generators (seed 1).
pub fn write_svg(path: &std::path::Path, traces: &[TrialTrace]) -> Result<(), String> {
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| format!("{}: {x}", path.display());
    let root = SVGBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root
        .titled(
            "Tilt estimate − truth (mrad), seed 1: every estimator on the same readings (`measured` tilts as the raw accelerometer)",
            ("sans-serif", 22),
        )
        .map_err(|x| e(&x))?;
    let colors = [
        RGBColor(150, 150, 150),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(214, 39, 40),
    ];
    const LIMIT_MRAD: f64 = 40.0;
    for (area, t) in root.split_evenly((2, 2)).iter().zip(traces) {
        let t1 = t.tilt_errors.first().map_or(1, |v| v.len()) as f64 * t.dt;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{}, gyro bias {} rad/s",
                    if t.generator == "simulator" {
                        "the simulator"
                    } else {
                        "the independent generator"
                    },
                    t.gyro_bias_rad_s
                ),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t1, -LIMIT_MRAD..LIMIT_MRAD)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("tilt error (mrad, clipped at ±40)")
            .draw()
            .map_err(|x| e(&x))?;
        for (i, (name, err)) in t.names.iter().zip(&t.tilt_errors).enumerate() {
            // The thesis's path measures the tilt with the raw accelerometer: the same line.
            if name == "measured" {
                continue;
            }
            let color = colors[i % colors.len()];
            // Every 4th cycle: the figure stays light, a push (≥ 50 ms) stays visible.
            let points = err
                .iter()
                .enumerate()
                .step_by(4)
                .map(|(k, v)| (k as f64 * t.dt, (v * 1e3).clamp(-LIMIT_MRAD, LIMIT_MRAD)));
            let style = if i == 0 {
                color.mix(0.35).stroke_width(1)
            } else {
                color.stroke_width(2)
            };
            chart
                .draw_series(LineSeries::new(points, style))
                .map_err(|x| e(&x))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
}
