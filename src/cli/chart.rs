//! Line charts for the figures (`bel track`'s KL over time, the enumeration figure): one or
//! more panels side by side (two to a row from four panels on), each with labelled curves, drawn once as SVG with plotters and
//! rendered to PNG from that SVG (`plot::svg_to_png`), so the two files never disagree.

use std::path::Path;

use plotters::prelude::*;

use super::plot::svg_to_png;
use super::{CliError, CliResult, io_error};

const PANEL_WIDTH: u32 = 1200;
const HEIGHT: u32 = 700;
/// Tableau's ten colours, the figures' curves and the articulated parts alike; the first six
/// in the order the curves have always used.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];
/// The curves cycle through the first six.
const CURVE_COLOURS: usize = 6;

/// One panel: axis names, whether x is drawn on a log scale (positive x only), and curves as
/// a label with `(x, y)` points. Non-finite points are left out rather than drawn to the frame.
pub struct Panel {
    /// The panel's own title (empty: none), for figures of several panels.
    pub caption: String,
    pub x_desc: String,
    pub y_desc: String,
    pub log_x: bool,
    /// y on a log scale; values below 1e-16 (an exact 0 included) are drawn at 1e-16.
    pub log_y: bool,
    /// The legend in the lower right corner instead of the upper right, for rising curves.
    pub legend_low: bool,
    pub curves: Vec<(String, Vec<(f64, f64)>)>,
}

impl Panel {
    /// A curve of one value per step (x = 0, 1, ...).
    pub fn series(values: &[f64]) -> Vec<(f64, f64)> {
        values.iter().enumerate().map(|(t, &v)| (t as f64, v)).collect()
    }
}

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing a figure: {e}"))
}

/// Writes `panels` side by side under `title` as SVG and PNG, creating the folders.
pub fn write_chart(svg: &Path, png: &Path, title: &str, panels: &[Panel]) -> CliResult<()> {
    let (rows, cols) = grid(panels.len());
    let (width, height) = (PANEL_WIDTH * cols as u32, HEIGHT * rows as u32);
    let text = render(title, panels, (width, height))?;
    for out in [svg, png] {
        if let Some(dir) = out.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(io_error(dir))?;
        }
    }
    std::fs::write(svg, &text).map_err(io_error(svg))?;
    std::fs::write(png, svg_to_png(&text, width, height)?).map_err(io_error(png))
}

/// Rows and columns for `n` panels: side by side up to three, two to a row from four on, so
/// that a figure stays readable at a page's width.
fn grid(n: usize) -> (usize, usize) {
    let cols = if n <= 3 { n.max(1) } else { 2 };
    (n.max(1).div_ceil(cols), cols)
}

/// `bel track`'s figure: one curve of KL divergences per approximation, over time slices.
pub fn write_kl_plot(svg: &Path, png: &Path, title: &str, curves: &[(String, Vec<f64>)]) -> CliResult<()> {
    let curves: Vec<(String, Vec<(f64, f64)>)> = curves.iter().map(|(l, v)| (l.clone(), Panel::series(v))).collect();
    write_kl_curves(svg, png, title, &curves)
}

/// [`write_kl_plot`] of curves given as `(slice, KL)` points.
pub fn write_kl_curves(svg: &Path, png: &Path, title: &str, curves: &[(String, Vec<(f64, f64)>)]) -> CliResult<()> {
    let panel = Panel {
        caption: String::new(),
        x_desc: "time slice".into(),
        y_desc: "KL(exact || approximation) (nats)".into(),
        log_x: false,
        log_y: false,
        legend_low: false,
        curves: curves.to_vec(),
    };
    write_chart(svg, png, title, &[panel])
}

fn render(title: &str, panels: &[Panel], size: (u32, u32)) -> CliResult<String> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let area = root.titled(title, ("sans-serif", 26)).map_err(draw_error)?;
        for (panel, area) in panels.iter().zip(area.split_evenly(grid(panels.len()))) {
            draw_panel(panel, &area)?;
        }
        root.present().map_err(draw_error)?;
    }
    Ok(text)
}

fn draw_panel(panel: &Panel, area: &DrawingArea<SVGBackend, plotters::coord::Shift>) -> CliResult<()> {
    let x_of = |x: f64| if panel.log_x { x.log10() } else { x };
    let y_of = |y: f64| if panel.log_y { y.max(1e-16).log10() } else { y };
    let points = |c: &[(f64, f64)]| -> Vec<(f64, f64)> {
        c.iter()
            .filter(|(x, y)| y.is_finite() && x.is_finite() && (!panel.log_x || *x > 0.0))
            .map(|&(x, y)| (x_of(x), y_of(y)))
            .collect()
    };
    let all: Vec<(f64, f64)> = panel.curves.iter().flat_map(|(_, c)| points(c)).collect();
    let (x0, x1) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
    let (bottom, top) = if panel.log_y {
        let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        if lo < hi { (lo.floor(), hi.ceil()) } else { (-16.0, 0.0) }
    } else {
        // Headroom above the data for an upper legend (a row is about 5% of the plot's
        // height), so that the legend does not cover the curves at their top.
        let room = if panel.legend_low { 1.05 } else { (1.08 + 0.05 * panel.curves.len() as f64).min(1.6) };
        let top = all.iter().map(|p| p.1).fold(0.0, f64::max);
        (0.0, if top > 0.0 { top * room } else { 1e-3 })
    };
    let mut builder = ChartBuilder::on(area);
    if !panel.caption.is_empty() {
        builder.caption(panel.caption.as_str(), ("sans-serif", 22));
    }
    let mut chart = builder
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(90)
        .build_cartesian_2d(x0..x1, bottom..top)
        .map_err(draw_error)?;
    let log_x = panel.log_x;
    let span = x1 - x0;
    let x_label = move |x: &f64| {
        if !log_x {
            if span < 5.0 { format!("{x:.2}") } else { format!("{x:.0}") }
        } else if *x >= 0.0 {
            format!("{:.0}", 10f64.powf(*x))
        } else {
            format!("{:.0e}", 10f64.powf(*x))
        }
    };
    let y_label = |y: &f64| format!("{:.0e}", 10f64.powf(*y));
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(panel.x_desc.as_str())
        .x_label_formatter(&x_label)
        .y_desc(panel.y_desc.as_str())
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 20))
        .light_line_style(BLACK.mix(0.05))
        .bold_line_style(BLACK.mix(0.15));
    if panel.log_y {
        mesh.y_label_formatter(&y_label);
    }
    mesh.draw().map_err(draw_error)?;
    for (i, (label, curve)) in panel.curves.iter().enumerate() {
        let color = PALETTE[i % CURVE_COLOURS];
        chart
            .draw_series(LineSeries::new(points(curve), color.stroke_width(2)))
            .map_err(draw_error)?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(if panel.legend_low { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight })
        .label_font(("sans-serif", 18))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
        .map_err(draw_error)?;
    Ok(())
}
