//! Map pictures of a SLAM run: trajectory, GPS, landmarks with their uncertainty, and the
//! simulator's truth where there is one.
//!
//! The picture is drawn once, as SVG, and the PNG is rendered from that SVG with resvg, so the
//! two never disagree and no system font or image library is needed at build time.

use std::ops::Range;
use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use resvg::{tiny_skia, usvg};

use super::{CliError, CliResult, io_error};

/// Side of the square picture in pixels, for the SVG and the PNG alike.
const SIZE: u32 = 1000;
const MARGIN: u32 = 20;
const X_LABEL_AREA: u32 = 60;
const Y_LABEL_AREA: u32 = 80;
/// Width of the legend strip right of the map, so that the legend never covers data.
const LEGEND_W: u32 = 300;
/// Empty space around the data, as a fraction of its extent, so markers at the edge stay whole.
const PAD: f64 = 0.05;
/// Vertices of a covariance ellipse: smooth enough at 1000 px without bloating the SVG.
const ELLIPSE_POINTS: usize = 36;
/// Families tried, in order, when the system has no font under the generic names usvg asks for.
const FALLBACK_FONTS: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"];

const PATH_COLOR: RGBColor = RGBColor(31, 119, 180);
const GPS_COLOR: RGBColor = RGBColor(60, 150, 80);
const LANDMARK_COLOR: RGBColor = RGBColor(214, 39, 40);

pub struct LandmarkDraw {
    pub xy: [f64; 2],
    /// Covariance of `xy` as xx, xy, yy (m^2).
    pub cov: [f64; 3],
}

pub struct MapPicture<'a> {
    pub title: &'a str,
    /// Estimated trajectories, one per robot.
    pub paths: &'a [Vec<[f64; 2]>],
    /// GPS fixes, already aligned into the map frame.
    pub gps: &'a [[f64; 2]],
    /// Simulator ground truth per robot, when the run was simulated (else empty).
    pub truth_paths: &'a [Vec<[f64; 2]>],
    pub landmarks: &'a [LandmarkDraw],
    /// Simulator truth for the landmarks.
    pub true_landmarks: &'a [[f64; 2]],
}

/// Writes the picture as SVG (for reading and zooming) and PNG (for places that only show
/// bitmaps). Parent directories are created, so a run can name a fresh output folder.
pub fn write_map(svg: &Path, png: &Path, pic: &MapPicture) -> CliResult<()> {
    let text = render_svg(pic)?;
    for out in [svg, png] {
        if let Some(dir) = out.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(io_error(dir))?;
        }
    }
    std::fs::write(svg, &text).map_err(io_error(svg))?;
    let bytes = svg_to_png(&text, SIZE + LEGEND_W, SIZE)?;
    std::fs::write(png, bytes).map_err(io_error(png))
}

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing the map: {e}"))
}

/// Points plotters can place: a NaN would otherwise become a stray line to a corner.
fn finite(points: &[[f64; 2]]) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
    points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()).map(|p| (p[0], p[1]))
}

fn render_svg(pic: &MapPicture) -> CliResult<String> {
    let ellipses: Vec<Vec<(f64, f64)>> = pic
        .landmarks
        .iter()
        .filter_map(|l| ellipse(l.xy, l.cov))
        .map(|e| e.into_iter().map(|p| (p[0], p[1])).collect())
        .collect();
    let landmark_xy: Vec<[f64; 2]> = pic.landmarks.iter().map(|l| l.xy).collect();
    let path_points = pic.paths.iter().flat_map(|p| finite(p));
    let truth_points = pic.truth_paths.iter().flat_map(|p| finite(p));

    // Ellipses count towards the extent: plotters clamps what falls outside onto the frame,
    // which would draw a wrong ellipse rather than a cut one.
    let extent = bounds(
        path_points
            .clone()
            .chain(finite(pic.gps))
            .chain(truth_points.clone())
            .chain(finite(&landmark_xy))
            .chain(finite(pic.true_landmarks))
            .chain(ellipses.iter().flatten().copied()),
    );

    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (SIZE + LEGEND_W, SIZE)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let titled = root.titled(pic.title, ("sans-serif", 28)).map_err(draw_error)?;
        let (area, legend_area) = titled.split_horizontally(SIZE);
        let (w, h) = area.dim_in_pixel();
        let plot_w = w.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(1);
        let plot_h = h.saturating_sub(2 * MARGIN + X_LABEL_AREA).max(1);
        let (x_range, y_range) = equal_scale_ranges(extent, plot_w, plot_h);

        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x_range, y_range)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 20))
            .light_line_style(BLACK.mix(0.05))
            .bold_line_style(BLACK.mix(0.15))
            .draw()
            .map_err(draw_error)?;

        // Drawn first so that the markers stay visible on top of the shading.
        chart
            .draw_series(ellipses.iter().map(|e| Polygon::new(e.clone(), LANDMARK_COLOR.mix(0.10).filled())))
            .map_err(draw_error)?;
        chart
            .draw_series(ellipses.iter().map(|e| {
                let mut ring = e.clone();
                ring.extend(e.first().copied());
                PathElement::new(ring, LANDMARK_COLOR.mix(0.6).stroke_width(1))
            }))
            .map_err(draw_error)?;

        // The legend's entries, drawn in the strip right of the map.
        let mut legend: Vec<(&str, Legend)> = Vec::new();
        let several = pic.paths.len() > 1;
        if truth_points.clone().next().is_some() {
            for truth in pic.truth_paths {
                chart
                    .draw_series(DashedLineSeries::new(finite(truth), 8, 6, BLACK.stroke_width(1)))
                    .map_err(draw_error)?;
            }
            legend.push((if several { "true trajectories" } else { "true trajectory" }, Legend::Dashed));
        }
        if finite(pic.gps).next().is_some() {
            chart
                .draw_series(finite(pic.gps).map(|p| Circle::new(p, 2, GPS_COLOR.mix(0.6).filled())))
                .map_err(draw_error)?;
            legend.push(("GPS", Legend::Dot));
        }
        if path_points.clone().next().is_some() {
            for path in pic.paths {
                chart.draw_series(LineSeries::new(finite(path), PATH_COLOR.stroke_width(2))).map_err(draw_error)?;
            }
            legend.push((
                if several { "estimated trajectories (one per robot)" } else { "estimated trajectory" },
                Legend::Line,
            ));
        }
        if finite(pic.true_landmarks).next().is_some() {
            chart
                .draw_series(finite(pic.true_landmarks).map(|p| Circle::new(p, 6, BLACK.stroke_width(1))))
                .map_err(draw_error)?;
            legend.push(("true landmarks", Legend::Ring));
        }
        if finite(&landmark_xy).next().is_some() {
            chart
                .draw_series(finite(&landmark_xy).map(|p| Cross::new(p, 5, LANDMARK_COLOR.stroke_width(2))))
                .map_err(draw_error)?;
            // Most landmarks' 2-sigma ellipses are under a pixel at a whole map's scale.
            legend.push(("estimated landmarks", Legend::Cross));
            legend.push(("their 2-sigma ellipses (shaded,", Legend::Ellipse));
            legend.push(("  most under a pixel here)", Legend::Blank));
        }
        draw_legend(&legend_area, &legend)?;
        root.present().map_err(draw_error)?;
    }
    Ok(text)
}

/// How a legend entry's sample is drawn.
#[derive(Clone, Copy)]
enum Legend {
    Dashed,
    Dot,
    Line,
    Ring,
    Cross,
    Ellipse,
    Blank,
}

/// The legend as a column of entries in its own strip, top aligned with the map's plot.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(&str, Legend)],
) -> CliResult<()>
where
    DB::ErrorType: 'static,
{
    let font = ("sans-serif", 16).into_font().color(&BLACK);
    for (i, (label, kind)) in entries.iter().enumerate() {
        let (x, y) = (10, MARGIN as i32 + 10 + 28 * i as i32);
        match kind {
            Legend::Dashed => area.draw(&DashedPathElement::new(vec![(x, y), (x + 24, y)], 5, 3, BLACK)),
            Legend::Dot => area.draw(&Circle::new((x + 12, y), 3, GPS_COLOR.filled())),
            Legend::Line => area.draw(&PathElement::new(vec![(x, y), (x + 24, y)], PATH_COLOR.stroke_width(2))),
            Legend::Ring => area.draw(&Circle::new((x + 12, y), 6, BLACK.stroke_width(1))),
            Legend::Cross => area.draw(&Cross::new((x + 12, y), 5, LANDMARK_COLOR.stroke_width(2))),
            Legend::Ellipse => area.draw(&Circle::new((x + 12, y), 7, LANDMARK_COLOR.mix(0.25).filled())),
            Legend::Blank => Ok(()),
        }
        .map_err(draw_error)?;
        area.draw(&Text::new(*label, (x + 34, y - 8), font.clone())).map_err(draw_error)?;
    }
    Ok(())
}

/// Bounding box as [x_min, x_max, y_min, y_max]; `None` when there is nothing to bound.
fn bounds(points: impl Iterator<Item = (f64, f64)>) -> Option<[f64; 4]> {
    points.fold(None, |acc, (x, y)| {
        Some(match acc {
            None => [x, x, y, y],
            Some([x0, x1, y0, y1]) => [x0.min(x), x1.max(x), y0.min(y), y1.max(y)],
        })
    })
}

/// Axis ranges with the same metres per pixel on both axes for a plotting area of
/// `plot_w` x `plot_h` pixels, so that distances and ellipse shapes on the map are true.
fn equal_scale_ranges(extent: Option<[f64; 4]>, plot_w: u32, plot_h: u32) -> (Range<f64>, Range<f64>) {
    let (w, h) = (f64::from(plot_w), f64::from(plot_h));
    let [x0, x1, y0, y1] = extent.unwrap_or([0.0, 0.0, 0.0, 0.0]);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut per_px = ((x1 - x0) / w).max((y1 - y0) / h) * (1.0 + 2.0 * PAD);
    // A single point (or none) has no extent: show a couple of metres around it.
    if !(per_px.is_finite() && per_px > 0.0) {
        per_px = 2.0 / w.min(h);
    }
    let (hx, hy) = (per_px * w / 2.0, per_px * h / 2.0);
    (cx - hx..cx + hx, cy - hy..cy + hy)
}

/// The 2-sigma ellipse of a 2x2 covariance as a ring of points (not closed), or `None` where
/// the covariance is not finite and positive definite: a landmark can still be drawn, its
/// uncertainty cannot.
fn ellipse(center: [f64; 2], cov: [f64; 3]) -> Option<Vec<[f64; 2]>> {
    let [a, b, c] = cov;
    let det = a * c - b * b;
    if !(center.iter().chain(&cov).all(|v| v.is_finite()) && a > 0.0 && det > 0.0) {
        return None;
    }
    let mean = (a + c) / 2.0;
    let major = mean + (((a - c) / 2.0).powi(2) + b * b).sqrt();
    // det / major rather than mean - root: no cancellation for thin ellipses.
    let minor = det / major;
    let theta = 0.5 * (2.0 * b).atan2(a - c);
    let (sin, cos) = theta.sin_cos();
    let (ru, rv) = (2.0 * major.sqrt(), 2.0 * minor.sqrt());
    Some(
        (0..ELLIPSE_POINTS)
            .map(|i| {
                let phi = std::f64::consts::TAU * i as f64 / ELLIPSE_POINTS as f64;
                let (u, v) = (ru * phi.cos(), rv * phi.sin());
                [center[0] + u * cos - v * sin, center[1] + u * sin + v * cos]
            })
            .collect(),
    )
}

/// Renders an SVG of `width` x `height` to PNG with the system's fonts, so that the SVG and
/// the PNG of a figure never disagree and no image library is needed at build time.
pub fn svg_to_png(svg: &str, width: u32, height: u32) -> CliResult<Vec<u8>> {
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_system_fonts();
    cover_generic_families(&mut fonts);
    rasterize(svg, fonts, width, height)
}

/// Takes the fonts as given, so that a machine without any can be tried: its PNG lacks the
/// text but is still written.
fn rasterize(svg: &str, fonts: usvg::fontdb::Database, width: u32, height: u32) -> CliResult<Vec<u8>> {
    let opt = usvg::Options { fontdb: std::sync::Arc::new(fonts), ..usvg::Options::default() };
    let tree =
        usvg::Tree::from_str(svg, &opt).map_err(|e| CliError::Failed(format!("rendering a figure to PNG: {e}")))?;
    let mut pixmap = tiny_skia::Pixmap::new(width, height)
        .ok_or_else(|| CliError::Failed("rendering a figure to PNG: no pixmap".into()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    let size = tree.size();
    let scale = tiny_skia::Transform::from_scale(width as f32 / size.width(), height as f32 / size.height());
    resvg::render(&tree, scale, &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| CliError::Failed(format!("encoding a figure as PNG: {e}")))
}

/// usvg resolves "sans-serif" to Arial and falls back to Times New Roman only; where neither
/// is installed (most Linux machines) every label would vanish, so point the generic
/// families at a font that is there. With no fonts at all the text is simply left out.
fn cover_generic_families(fonts: &mut usvg::fontdb::Database) {
    use usvg::fontdb::{Family, Query};
    let has = |fonts: &usvg::fontdb::Database, family: Family| {
        fonts.query(&Query { families: &[family], ..Query::default() }).is_some()
    };
    if has(fonts, Family::SansSerif) {
        return;
    }
    let name = FALLBACK_FONTS
        .iter()
        .find(|name| has(fonts, Family::Name(name)))
        .map(|name| name.to_string())
        .or_else(|| fonts.faces().find_map(|face| face.families.first().map(|(name, _)| name.clone())));
    if let Some(name) = name {
        fonts.set_sans_serif_family(name.clone());
        if !has(fonts, Family::Serif) {
            fonts.set_serif_family(name);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

    fn scratch(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("bel-plot-{}-{name}", std::process::id()))
    }

    fn check_outputs(svg: &Path, png: &Path, title: &str) {
        let text = std::fs::read_to_string(svg).unwrap();
        assert!(text.contains("<svg"));
        assert!(text.contains(title));
        let bytes = std::fs::read(png).unwrap();
        assert_eq!(bytes[..8], PNG_SIGNATURE);
        let decoded = tiny_skia::Pixmap::decode_png(&bytes).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (SIZE + LEGEND_W, SIZE));
    }

    #[test]
    fn writes_svg_and_png_into_new_folders() {
        let dir = scratch("full");
        let (svg, png) = (dir.join("a/map.svg"), dir.join("b/map.png"));
        let path = vec![[0.0, 0.0], [1.0, 0.5], [2.0, 1.5], [f64::NAN, 1.0], [3.0, 3.0]];
        let truth = vec![[0.0, 0.1], [1.1, 0.4], [2.1, 1.6], [3.1, 2.9]];
        let gps = [[0.1, -0.1], [2.2, 1.4]];
        let landmarks = [
            LandmarkDraw { xy: [1.0, 2.0], cov: [0.04, 0.01, 0.09] },
            LandmarkDraw { xy: [2.5, 0.0], cov: [1.0, 2.0, 1.0] },
        ];
        let title = "bel map test";
        let pic = MapPicture {
            title,
            paths: &[path],
            gps: &gps,
            truth_paths: &[truth],
            landmarks: &landmarks,
            true_landmarks: &[[1.05, 1.95], [2.4, 0.1]],
        };
        write_map(&svg, &png, &pic).unwrap();
        check_outputs(&svg, &png, title);
        let text = std::fs::read_to_string(&svg).unwrap();
        for label in ["x (m)", "y (m)", "estimated trajectory", "GPS", "true landmarks"] {
            assert!(text.contains(label), "{label} missing");
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn empty_picture_still_writes_files() {
        let dir = scratch("empty");
        let (svg, png) = (dir.join("map.svg"), dir.join("map.png"));
        let pic = MapPicture {
            title: "nothing yet",
            paths: &[],
            gps: &[],
            truth_paths: &[],
            landmarks: &[],
            true_landmarks: &[],
        };
        write_map(&svg, &png, &pic).unwrap();
        check_outputs(&svg, &png, "nothing yet");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn png_is_written_without_any_font() {
        let pic = MapPicture {
            title: "no fonts",
            paths: &[vec![[0.0, 0.0], [1.0, 1.0]]],
            gps: &[],
            truth_paths: &[],
            landmarks: &[],
            true_landmarks: &[],
        };
        let svg = render_svg(&pic).unwrap();
        let bytes = rasterize(&svg, usvg::fontdb::Database::new(), SIZE, SIZE).unwrap();
        let decoded = tiny_skia::Pixmap::decode_png(&bytes).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (SIZE, SIZE));
    }

    #[test]
    fn ellipse_of_diagonal_covariance_reaches_two_sigma() {
        let ring = ellipse([0.0, 0.0], [4.0, 0.0, 1.0]).unwrap();
        assert_eq!(ring.len(), ELLIPSE_POINTS);
        let max_x = ring.iter().map(|p| p[0].abs()).fold(0.0, f64::max);
        let max_y = ring.iter().map(|p| p[1].abs()).fold(0.0, f64::max);
        assert!((max_x - 4.0).abs() < 1e-9, "{max_x}");
        assert!((max_y - 2.0).abs() < 1e-9, "{max_y}");
    }

    #[test]
    fn rotated_ellipse_lies_at_mahalanobis_two() {
        let (a, b, c) = (2.0, 1.2, 1.0);
        let det = a * c - b * b;
        for p in ellipse([5.0, -3.0], [a, b, c]).unwrap() {
            let (x, y) = (p[0] - 5.0, p[1] + 3.0);
            let d2 = (c * x * x - 2.0 * b * x * y + a * y * y) / det;
            assert!((d2 - 4.0).abs() < 1e-9, "{d2}");
        }
    }

    #[test]
    fn degenerate_covariances_have_no_ellipse() {
        for cov in [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 2.0, 1.0],
            [-1.0, 0.0, -1.0],
            [f64::NAN, 0.0, 1.0],
            [f64::INFINITY, 0.0, 1.0],
        ] {
            assert!(ellipse([0.0, 0.0], cov).is_none(), "{cov:?}");
        }
        assert!(ellipse([f64::NAN, 0.0], [1.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn ranges_have_equal_scale_and_hold_the_data() {
        let (xr, yr) = equal_scale_ranges(Some([0.0, 100.0, -5.0, 5.0]), 800, 600);
        let (sx, sy) = ((xr.end - xr.start) / 800.0, (yr.end - yr.start) / 600.0);
        assert!((sx - sy).abs() < 1e-12);
        assert!(xr.start < 0.0 && xr.end > 100.0 && yr.start < -5.0 && yr.end > 5.0);
        let (xr, yr) = equal_scale_ranges(None, 500, 500);
        assert!(xr.end > xr.start && yr.end > yr.start);
    }
}
