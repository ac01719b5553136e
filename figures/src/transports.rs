//! The transport bench's figure (`twip bench --transport --svg`): end-to-end latency
//! distributions of twip's pipeline and of each bare chain, and one hop over the payload sweep.

use plotters::prelude::*;
use std::path::Path;
use twip_bench::transports::TransportFigures;
use twip_bench::{ChainResult, Transport};

/// A chain's name in a legend: its transport, and the spin budget of a busy-poll.
pub fn chain_name(r: &ChainResult) -> String {
    match r.spec.transport {
        Transport::Iox2Poll => format!("iox2-poll (spin {} µs)", r.spec.spin_us),
        t => t.name().to_string(),
    }
}

fn color(t: Transport) -> RGBColor {
    match t {
        Transport::Iox2Event => RGBColor(31, 119, 180),
        Transport::Iox2Poll => RGBColor(44, 160, 44),
        Transport::Unix => RGBColor(255, 127, 14),
        Transport::Udp => RGBColor(214, 39, 40),
    }
}

/// An axis label of a latency in µs: "50 µs", "1 ms".
fn fmt_us(us: f64) -> String {
    if us >= 1000.0 {
        format!("{} ms", us / 1000.0)
    } else {
        format!("{us} µs")
    }
}

/// An axis label of a size at a power of ten: "100 B", "10 kB", "1 MB".
fn fmt_decimal_bytes(b: f64) -> String {
    if b >= 1e6 {
        format!("{} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{} kB", b / 1e3)
    } else {
        format!("{b} B")
    }
}

/// A named, coloured line of (latency µs, quantile nines).
type Curve = (String, RGBColor, Vec<(f64, f64)>);

/// "Nines" of a quantile: 0 at the median's 0.0, 1 at p90, 2 at p99, 3 at p99.9.
fn nines(q: f64) -> f64 {
    (-(1.0 - q).max(1e-5).log10()).max(0.0)
}

pub fn draw(path: &Path, f: &TransportFigures) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (left, right) = root.split_horizontally(620);

    draw_latency(&left, path, f)?;
    draw_sweep(&right, path, f)?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// The drawing area of one panel.
type Panel<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// Left: end-to-end latency distributions, log latency against the quantile's nines.
fn draw_latency(left: &Panel, path: &Path, f: &TransportFigures) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let mut lo = f64::MAX;
    let mut hi: f64 = 1.0;
    let mut curves: Vec<Curve> = vec![];
    for c in &f.chains {
        let pts: Vec<(f64, f64)> = c
            .end_to_end
            .curve
            .iter()
            .map(|&(q, ns)| ((ns.max(100) as f64) / 1e3, nines(q).min(4.0)))
            .collect();
        curves.push((
            crate::transports::chain_name(c),
            color(c.spec.transport),
            pts,
        ));
    }
    if let Some(p) = &f.twip_pipeline {
        let l = &p.end_to_end;
        let pts = [
            (l.p50_ns, 0.5),
            (l.p90_ns, 0.9),
            (l.p99_ns, 0.99),
            (l.p999_ns, 0.999),
            (l.max_ns, 1.0),
        ]
        .iter()
        .map(|&(ns, q)| ((ns.max(100) as f64) / 1e3, nines(q).min(4.0)))
        .collect();
        curves.push(("twip pipeline".into(), BLACK, pts));
    }
    for (_, _, pts) in &curves {
        for &(x, _) in pts {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    if lo == f64::MAX {
        lo = 1.0;
    }
    let mut chart = ChartBuilder::on(left)
        .caption(
            "sensor wake-up → motor: latency distribution",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((lo * 0.8..hi * 1.25).log_scale(), 0.0..4.2)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("latency (log)")
        .y_desc("quantile")
        .x_label_formatter(&|x: &f64| fmt_us(*x))
        .y_label_formatter(&|y: &f64| match y.round() as i64 {
            0 => "min".into(),
            1 => "p90".into(),
            2 => "p99".into(),
            3 => "p99.9".into(),
            4 => "max".into(),
            _ => String::new(),
        })
        .y_labels(5)
        .draw()
        .map_err(|x| e(&x))?;
    for (name, col, pts) in &curves {
        let col = *col;
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;

    Ok(())
}

/// Right: the payload sweep, p50 against size, log-log.
fn draw_sweep(right: &Panel, path: &Path, f: &TransportFigures) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let points: Vec<(Transport, f64, f64)> = f
        .sweep
        .iter()
        .filter_map(|p| {
            let r = p.result.as_ref()?;
            let h = r.hops.first()?;
            Some((
                p.transport,
                p.payload_bytes as f64,
                (h.summary.p50_ns.max(100) as f64) / 1e3,
            ))
        })
        .collect();
    if !points.is_empty() {
        let (x0, x1) = points
            .iter()
            .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let (y0, y1) = points
            .iter()
            .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.2), b.max(p.2)));
        let mut chart = ChartBuilder::on(right)
            .caption("payload sweep: one hop, p50", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(
                (x0 * 0.7..x1 * 1.4).log_scale(),
                (y0 * 0.7..y1 * 1.4).log_scale(),
            )
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("payload (bytes, log)")
            .y_desc("p50 (log)")
            .x_label_formatter(&|x: &f64| fmt_decimal_bytes(*x))
            .y_label_formatter(&|y: &f64| fmt_us(*y))
            .draw()
            .map_err(|x| e(&x))?;
        let mut transports: Vec<Transport> = vec![];
        for p in &points {
            if !transports.contains(&p.0) {
                transports.push(p.0);
            }
        }
        for t in transports {
            let col = color(t);
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.0 == t)
                .map(|p| (p.1, p.2))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(t.name())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
                .map_err(|x| e(&x))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quantile_scale_puts_p99_at_two() {
        assert!((nines(0.99) - 2.0).abs() < 1e-9);
        assert_eq!(nines(0.0), 0.0);
        assert!((nines(1.0) - 5.0).abs() < 1e-9);
    }
}
