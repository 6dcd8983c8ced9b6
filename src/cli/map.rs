//! `bel map`: an object map of walls and doors from 2-D laser scans (CARMEN logs, one visit
//! each, or the seeded office simulator), writing the segments, the doors, metrics and a
//! picture.

use std::path::PathBuf;
use std::time::Instant;

use bel_host::objectmap::score::score;
use bel_host::objectmap::sim::{OfficeParams, simulate};
use bel_host::objectmap::{Class, MapParams, ObjectMap, Observations, build, carmen};
use clap::Args;
use plotters::prelude::*;

use super::engine::EngineArgs;
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct MapArgs {
    /// CARMEN logs (`.log` or `.log.gz`, each one visit, poses taken as given), or `sim:SEED`
    /// for the office simulator with ground truth.
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<String>,
    /// Leave out the points' colour (the simulator's camera feature).
    #[arg(long)]
    pub no_appearance: bool,
    /// Range noise of the beam model (m): the floor of the estimated spread.
    #[arg(long, default_value_t = 0.02)]
    pub sigma: f64,
    /// EM iterations over point assignments.
    #[arg(long, default_value_t = 8)]
    pub iterations: usize,
    /// sim: only: visits of the office.
    #[arg(long, default_value_t = 4)]
    pub visits: usize,
    /// Use only the first N scans of each log (0: all).
    #[arg(long, default_value_t = 0)]
    pub scans: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Folder for segments.csv, doors.csv, metrics.json and map.png/map.svg.
    #[arg(long, default_value = "out/map")]
    pub out: PathBuf,
}

pub fn run(a: MapArgs) -> CliResult<()> {
    let engine = a.engine.engine()?;
    super::writable_dir(&a.out)?;
    let params = MapParams { appearance: !a.no_appearance, sigma: a.sigma, em_iterations: a.iterations };
    let sim = match a.inputs.as_slice() {
        [one] if one.starts_with("sim:") => {
            let seed: u64 =
                one[4..].parse().map_err(|_| CliError::Failed(format!("{one}: the seed is not a whole number")))?;
            Some(simulate(seed, &OfficeParams { visits: a.visits, ..OfficeParams::default() })?)
        }
        _ => None,
    };
    let obs = match &sim {
        Some(office) => office.observations.clone(),
        None => {
            let logs = a
                .inputs
                .iter()
                .enumerate()
                .map(|(v, p)| {
                    let mut o = carmen::read(std::path::Path::new(p), v)?;
                    if a.scans > 0 {
                        o.scans.truncate(a.scans);
                    }
                    Ok(o)
                })
                .collect::<bel::Result<Vec<_>>>()?;
            Observations::concat(logs)?
        }
    };
    let t = Instant::now();
    let map = build(&engine, &obs, &params)?;
    let seconds = t.elapsed().as_secs_f64();
    let write = |name: &str, text: String| {
        let p = a.out.join(name);
        std::fs::write(&p, text).map_err(io_error(&p))
    };
    let mut csv = String::from("x1,y1,x2,y2,class,probability\n");
    for s in &map.segments {
        let class = if s.class == Class::Wall { "wall" } else { "door" };
        csv.push_str(&format!("{:.4},{:.4},{:.4},{:.4},{class},{:.4}\n", s.a.x, s.a.y, s.b.x, s.b.y, s.probability));
    }
    write("segments.csv", csv)?;
    let visits = obs.visits();
    let mut csv = String::from("hinge_x,hinge_y,width,closed_x,closed_y,moved,probability,swing");
    for v in 0..visits {
        csv.push_str(&format!(",angle_visit{v}"));
    }
    csv.push('\n');
    for d in &map.doors {
        csv.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.4},{}",
            d.hinge.x,
            d.hinge.y,
            d.width,
            d.closed_dir.x,
            d.closed_dir.y,
            d.moved,
            d.probability,
            d.swing.map_or(String::new(), |s| format!("{s}"))
        ));
        for angle in &d.angles {
            csv.push_str(&angle.map_or(",".into(), |x| format!(",{x:.4}")));
        }
        csv.push('\n');
    }
    write("doors.csv", csv)?;
    let points = obs.points();
    let grid_cells = occupied_cells(&points, 0.05);
    let mut metrics = serde_json::json!({
        "seconds": seconds,
        "scans": obs.scans.len(),
        "seconds_per_scan": seconds / obs.scans.len().max(1) as f64,
        "visits": visits,
        "points": points.len(),
        "walls": map.segments.iter().filter(|s| s.class == Class::Wall).count(),
        "doors": map.doors.len(),
        "doors_moved": map.doors.iter().filter(|d| d.moved).count(),
        "point_to_segment_rms": map.rms,
        "explained": map.explained,
        "occupancy_cells_5cm": grid_cells,
        "compactness": grid_cells as f64 / map.segments.len().max(1) as f64,
        "em_iterations": map.em_iterations,
        "appearance": params.appearance && obs.has_colour(),
        "classes": map.classes,
        "backend": engine.describe(),
    });
    if let Some(office) = &sim {
        let with = score(&map, office);
        let without = score(&build(&engine, &obs, &MapParams { appearance: false, ..params.clone() })?, office);
        let to_json = |s| serde_json::to_value(s).unwrap_or_default();
        for (k, v) in to_json(&with).as_object().into_iter().flatten() {
            metrics[k] = v.clone();
        }
        metrics["without_appearance"] = to_json(&without);
        metrics["true_walls"] = office.walls.len().into();
        metrics["true_doors"] = office.doors.len().into();
        metrics["true_doors_moved"] = office.doors.iter().filter(|d| d.moved).count().into();
    }
    write("metrics.json", format!("{}\n", serde_json::to_string_pretty(&metrics).unwrap_or_default()))?;
    let svg = picture(&points, &map, &a.inputs.join(" "))?;
    let png = super::plot::svg_to_png(&svg, SIZE, SIZE)?;
    write("map.svg", svg)?;
    let pp = a.out.join("map.png");
    std::fs::write(&pp, png).map_err(io_error(&pp))?;
    say!(
        "{} walls and {} doors ({} moved) from {} scans in {seconds:.2} s; wrote segments.csv, doors.csv, metrics.json and map.png in {}",
        metrics["walls"],
        metrics["doors"],
        metrics["doors_moved"],
        obs.scans.len(),
        a.out.display()
    );
    Ok(())
}

/// Cells of a `cell`-metre grid holding at least one return: what an occupancy grid of the
/// same points would store, against the map's segment count.
fn occupied_cells(points: &[bel_host::objectmap::Point], cell: f64) -> usize {
    let mut cells: Vec<(i64, i64)> =
        points.iter().map(|p| ((p.p.x / cell).floor() as i64, (p.p.y / cell).floor() as i64)).collect();
    cells.sort_unstable();
    cells.dedup();
    cells.len()
}

const SIZE: u32 = 1200;

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing the map: {e}"))
}

/// The returns in grey underneath, walls in black, doors that moved in red with every visit's
/// state thin and the closed state thick, doors found by their looks alone in orange.
fn picture(points: &[bel_host::objectmap::Point], map: &ObjectMap, title: &str) -> CliResult<String> {
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in points {
        lo = (lo.0.min(p.p.x), lo.1.min(p.p.y));
        hi = (hi.0.max(p.p.x), hi.1.max(p.p.y));
    }
    let side = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-6) * 1.04;
    let c = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let (xr, yr) = ((c.0 - side / 2.0)..(c.0 + side / 2.0), (c.1 - side / 2.0)..(c.1 + side / 2.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE, SIZE)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let walls = map.segments.iter().filter(|s| s.class == Class::Wall).count();
        let moved = map.doors.iter().filter(|d| d.moved).count();
        let mut chart = ChartBuilder::on(&root)
            .margin(20)
            .caption(
                format!(
                    "{title}: {walls} walls, {moved} doors that moved (red), {} found by their looks (orange)",
                    map.doors.len() - moved
                ),
                ("sans-serif", 20),
            )
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(xr, yr)
            .map_err(draw_error)?;
        chart.configure_mesh().disable_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(draw_error)?;
        let step = (points.len() / 40_000).max(1);
        let grey = RGBColor(175, 175, 175);
        chart
            .draw_series(points.iter().step_by(step).map(|p| Circle::new((p.p.x, p.p.y), 1, grey.filled())))
            .map_err(draw_error)?;
        for s in map.segments.iter().filter(|s| s.class == Class::Wall) {
            chart
                .draw_series(LineSeries::new([(s.a.x, s.a.y), (s.b.x, s.b.y)], BLACK.stroke_width(2)))
                .map_err(draw_error)?;
        }
        let red = RGBColor(214, 39, 40);
        let orange = RGBColor(255, 127, 14);
        for d in &map.doors {
            let colour = if d.moved { red } else { orange };
            let (s, e) = (d.hinge, d.hinge + d.closed_dir * d.width);
            chart.draw_series(LineSeries::new([(s.x, s.y), (e.x, e.y)], colour.stroke_width(5))).map_err(draw_error)?;
            for angle in d.angles.iter().flatten().filter(|a| a.abs() > 0.05) {
                let (sn, cs) = angle.sin_cos();
                let dir = glam::DVec2::new(
                    cs * d.closed_dir.x - sn * d.closed_dir.y,
                    sn * d.closed_dir.x + cs * d.closed_dir.y,
                );
                let tip = d.hinge + dir * d.width;
                chart
                    .draw_series(LineSeries::new([(s.x, s.y), (tip.x, tip.y)], colour.mix(0.4).stroke_width(2)))
                    .map_err(draw_error)?;
            }
            chart.draw_series([Circle::new((s.x, s.y), 4, colour.filled())]).map_err(draw_error)?;
        }
        root.present().map_err(draw_error)?;
    }
    Ok(svg)
}
