//! A driving run's top view: the path the set-point planned against the one the robot drove.

/// What the top view shows: paths over the ground, m (x along the starting heading, y to its
/// left), and the title's figures.
pub struct TopView<'a> {
    pub title: &'a str,
    /// The set-point's plan as given (unshaped); empty when it is not known (the keyboard).
    pub planned: &'a [[f64; 2]],
    pub driven: &'a [[f64; 2]],
}

/// Writes the top view as SVG, equal scales on both axes (a circle looks round).
pub fn write_svg(path: &std::path::Path, v: &TopView) -> Result<(), String> {
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| format!("{}: {x}", path.display());
    let all = v.planned.iter().chain(v.driven);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in all {
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite()) {
        return Err(format!("{}: no path to draw", path.display()));
    }
    const MARGIN: u32 = 20;
    const X_LABELS: u32 = 40;
    const Y_LABELS: u32 = 60;
    let root = SVGBackend::new(path, (900, 960)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let area = root
        .titled(v.title, ("sans-serif", 20))
        .map_err(|x| e(&x))?;
    // Metres per pixel the same both ways (a circle looks round): the plot's pixels
    // decide the window's aspect, the paths (10 % margin, at least 10 cm) its size.
    let (w, h) = area.dim_in_pixel();
    let plot_w = f64::from(w.saturating_sub(2 * MARGIN + Y_LABELS).max(1));
    let plot_h = f64::from(h.saturating_sub(2 * MARGIN + X_LABELS).max(1));
    let need = [
        (hi[0] - lo[0]).max(0.1) * 1.1,
        (hi[1] - lo[1]).max(0.1) * 1.1,
    ];
    let per_px = (need[0] / plot_w).max(need[1] / plot_h);
    let span = [per_px * plot_w, per_px * plot_h];
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let x = (centre[0] - 0.5 * span[0])..(centre[0] + 0.5 * span[0]);
    let y = (centre[1] - 0.5 * span[1])..(centre[1] + 0.5 * span[1]);
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x, y)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("x (m, along the starting heading)")
        .y_desc("y (m, to its left)")
        .draw()
        .map_err(|x| e(&x))?;
    let planned = RGBColor(150, 150, 150);
    let driven = RGBColor(31, 119, 180);
    if !v.planned.is_empty() {
        chart
            .draw_series(LineSeries::new(
                v.planned.iter().map(|p| (p[0], p[1])),
                planned.stroke_width(4),
            ))
            .map_err(|x| e(&x))?
            .label("planned (the set-point's commands as given)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], planned.stroke_width(4))
            });
    }
    chart
        .draw_series(LineSeries::new(
            v.driven.iter().map(|p| (p[0], p[1])),
            driven.stroke_width(2),
        ))
        .map_err(|x| e(&x))?
        .label("driven (the plant's axle midpoint)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], driven.stroke_width(2)));
    let marks = [
        (v.driven.first(), "start", RGBColor(44, 160, 44)),
        (v.driven.last(), "end", RGBColor(214, 39, 40)),
    ];
    for (p, name, color) in marks {
        if let Some(p) = p {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (p[0], p[1]),
                    6,
                    color.filled(),
                )))
                .map_err(|x| e(&x))?
                .label(name)
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}
