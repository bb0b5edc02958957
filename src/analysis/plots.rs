//! The three panels of the paper's Fig. 5 as SVG: (a) Nichols plot of the open loop, (b) closed-loop Bode
//! magnitude, (c) closed-loop Bode phase, each with one curve per configuration (with and without the
//! filter). Files are written atomically (temporary file in the same folder, then rename).

use plotters::prelude::*;

/// One curve: a label and its points.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

fn range(curves: &[Curve], pick: impl Fn(&Curve) -> &Vec<f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for v in pick(c).iter().filter(|v| v.is_finite()) {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    (lo - pad * span, hi + pad * span)
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing the SVG: {e}")
}

/// A Nichols plot (open-loop gain in dB against phase in degrees) as SVG text; the critical point
/// (-180°, 0 dB) is marked.
///
/// # Errors
/// When plotters fails to lay out the chart.
pub fn nichols_svg(title: &str, curves: &[Curve]) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 540)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = range(curves, |c| &c.x, 0.03);
        let (y0, y1) = range(curves, |c| &c.y, 0.05);
        let (x0, x1) = (x0.min(-190.0), x1.max(-170.0));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("open-loop phase (deg)")
            .y_desc("open-loop gain (dB)")
            .draw()
            .map_err(err)?;
        for (i, c) in curves.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(
                    c.x.iter().zip(&c.y).map(|(x, y)| (*x, *y)),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(c.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                (-180.0, 0.0),
                6,
                BLACK.stroke_width(2),
            )))
            .map_err(err)?
            .label("critical point (-180°, 0 dB)")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A Bode panel (a quantity against frequency on a log axis, rad/s) as SVG text; every curve's `x` is
/// the frequency (rad/s, > 0).
///
/// # Errors
/// When plotters fails to lay out the chart.
pub fn bode_svg(title: &str, y_desc: &str, curves: &[Curve]) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = range(curves, |c| &c.x, 0.0);
        let (y0, y1) = range(curves, |c| &c.y, 0.05);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d((x0.max(1e-9)..x1).log_scale(), y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("frequency (rad/s)")
            .y_desc(y_desc)
            .draw()
            .map_err(err)?;
        for (i, c) in curves.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(
                    c.x.iter().zip(&c.y).map(|(x, y)| (*x, *y)),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(c.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}
