//! The Victoria Park data set (ACFR): odometry at 40 Hz, tree detections per laser scan and
//! GPS, read from the CSVs under `data/victoria-park/` into one time-ordered stream.

use std::path::Path;

use bel_kernels::slam_model::{Ackermann, Motion};
use glam::DVec2;

use super::data::{Dataset, Event, Observation, Setup};
use crate::runtime::{BelError, Result, invalid};

/// Vehicle geometry. L, H and b are from the data set's `info.txt`; a = 3.78 m is the laser's
/// forward offset used with the published SLAM results (Guivant & Nebot 2001) and most
/// implementations, while `info.txt` says 0.95 m: `bel slam --laser-a` picks, and the closing
/// figures of the project compare both.
pub const VEHICLE: Ackermann<f64> = Ackermann { l: 2.83, h: 0.76, a: 3.78, b: 0.5 };

/// Noise the filters assume on this data set: per-step encoder speed (m/s) and steering (rad),
/// range (m) and bearing (rad). Chosen by a sweep of `bel slam` over the full run (RMS against
/// GPS of FastSLAM 2.0 with one particle over four seeds, and of EKF-SLAM); the detector's
/// ranges are to tree centres.
pub const CONTROL_NOISE: [f64; 2] = [0.8, 0.05];
pub const MEASUREMENT_NOISE: [f64; 2] = [0.5, 0.02];
/// FastSLAM's likelihood power on this data ([`Setup::likelihood_power`]): one scan in ten
/// counts as an independent look. Over filter seeds 1-8 (`bel slam --backend cpu`, RMS
/// against GPS) FastSLAM 2.0 with 100 particles averaged 2.64 m untempered, worse than with
/// one particle (1.92 m), and 1.73 m with this power; 0.05 gave 1.71 m, 0.3 2.6 m (seeds 1-4).
pub const LIKELIHOOD_POWER: f64 = 0.1;
/// The detector caps ranges at 75 m; the SICK sweep covers 180 degrees.
pub const MAX_RANGE: f64 = 75.0;

/// Start: the first GPS fix, heading 36 degrees (the common choice, so maps overlay GPS).
pub const START_POSE: [f64; 3] = [-67.6493, -41.7142, 36.0 * std::f64::consts::PI / 180.0];

/// Rows of a headed CSV as numbers (RFC 4180 through the `csv` crate: quoted fields, a byte
/// order mark, blank lines); errors name the file and line.
fn rows(text: &str, file: &str, header: &str, columns: usize) -> Result<Vec<Vec<f64>>> {
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(true).from_reader(text.as_bytes());
    let found = reader.headers().map_err(|e| invalid(format!("{file}:1: {e}")))?.iter().collect::<Vec<_>>().join(",");
    if found != header {
        return Err(invalid(format!("{file}:1: expected header {header:?}, found {found:?}")));
    }
    reader
        .records()
        .map(|record| {
            let record = record.map_err(|e| invalid(format!("{file}: {e}")))?;
            let line = record.position().map_or(0, csv::Position::line);
            let v: std::result::Result<Vec<f64>, _> = record.iter().map(str::parse::<f64>).collect();
            match v {
                Ok(v) if v.len() == columns && v.iter().all(|x| x.is_finite()) => Ok(v),
                _ => Err(invalid(format!(
                    "{file}:{line}: expected {columns} numbers, got {:?}",
                    record.iter().collect::<Vec<_>>().join(",")
                ))),
            }
        })
        .collect()
}

/// The four CSVs of the layout, as text: `odometry.csv`, `laser_scans.csv`,
/// `tree_detections.csv` and `gps.csv`.
pub struct Files<'a> {
    pub odometry: &'a str,
    pub laser_scans: &'a str,
    pub tree_detections: &'a str,
    pub gps: &'a str,
}

/// Loads `odometry.csv`, `laser_scans.csv`, `tree_detections.csv` and `gps.csv` from `dir`.
pub fn load(dir: &Path) -> Result<Dataset> {
    load_with(dir, VEHICLE)
}

/// [`load`] with other vehicle geometry (e.g. the `info.txt` laser offset a = 0.95 m). The data
/// set is named `victoria-park` when the directory is, else after the directory.
pub fn load_with(dir: &Path, vehicle: Ackermann<f64>) -> Result<Dataset> {
    let read = |name: &str| crate::pgm::io::source::read_text(&dir.join(name));
    let texts = [read("odometry.csv")?, read("laser_scans.csv")?, read("tree_detections.csv")?, read("gps.csv")?];
    let files = Files { odometry: &texts[0], laser_scans: &texts[1], tree_detections: &texts[2], gps: &texts[3] };
    let name = match dir.file_name().and_then(|n| n.to_str()) {
        Some("victoria-park") => "victoria-park".to_string(),
        _ => dir.display().to_string(),
    };
    parse(&files, &name, vehicle)
}

/// The stream of the four files' texts; `name` names the data set and, with each file's name,
/// the errors.
pub fn parse(files: &Files, name: &str, vehicle: Ackermann<f64>) -> Result<Dataset> {
    let dir = Path::new(name);
    let file = |f: &str| dir.join(f).display().to_string();
    let odo = rows(files.odometry, &file("odometry.csv"), "time_ms,speed_mps,steering_rad", 3)?;
    let scans = rows(files.laser_scans, &file("laser_scans.csv"), "scan,time_ms,n_trees", 3)?;
    let trees =
        rows(files.tree_detections, &file("tree_detections.csv"), "scan,time_ms,range_m,bearing_rad,diameter_m", 5)?;
    let gps = rows(files.gps, &file("gps.csv"), "time_ms,x_m,y_m", 3)?;
    if odo.len() < 2 || scans.is_empty() {
        return Err(invalid(format!("{name}: no odometry or no scans")));
    }
    let mut events = Vec::with_capacity(odo.len() + scans.len() + gps.len());
    for w in odo.windows(2) {
        let dt = (w[1][0] - w[0][0]) / 1000.0;
        if dt.is_nan() || dt <= 0.0 {
            return Err(invalid(format!("odometry times not increasing at {} ms", w[1][0])));
        }
        events.push(Event::Odometry { t: w[0][0] / 1000.0, u: [w[0][1], w[0][2]], dt });
    }
    let mut per_scan: Vec<Vec<Observation>> = vec![Vec::new(); scans.len()];
    for t in &trees {
        let s = t[0] as usize;
        let slot =
            per_scan.get_mut(s).ok_or_else(|| invalid(format!("tree detection names scan {s} of {}", scans.len())))?;
        slot.push(Observation { range: t[2], bearing: t[3] - std::f64::consts::FRAC_PI_2 });
    }
    for (s, obs) in scans.iter().zip(per_scan) {
        if obs.len() != s[2] as usize {
            return Err(BelError::InvalidInput(format!(
                "scan {} lists {} trees but has {} detections",
                s[0],
                s[2],
                obs.len()
            )));
        }
        events.push(Event::Scan { t: s[1] / 1000.0, obs });
    }
    events.extend(gps.iter().map(|g| Event::Gps { t: g[0] / 1000.0, xy: DVec2::new(g[1], g[2]) }));
    // Stable: at equal times odometry comes before the scan, as in the log.
    events.sort_by(|a, b| a.time().total_cmp(&b.time()));
    Ok(Dataset {
        name: name.to_string(),
        setup: Setup {
            motion: Motion::Ackermann(vehicle),
            control_noise: CONTROL_NOISE,
            measurement_noise: MEASUREMENT_NOISE,
            max_range: MAX_RANGE,
            field_of_view: std::f64::consts::PI,
            start_pose: START_POSE,
            likelihood_power: LIKELIHOOD_POWER,
        },
        events,
        robots: Vec::new(),
        truth: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_data_set_is_named_after_its_directory_and_errors_name_the_file() {
        let files = Files {
            odometry: "time_ms,speed_mps,steering_rad\n0,1,0\n25,1,0\n",
            laser_scans: "scan,time_ms,n_trees\n0,10,1\n",
            tree_detections: "scan,time_ms,range_m,bearing_rad,diameter_m\n0,10,5,1.5,0.3\n",
            gps: "time_ms,x_m,y_m\n0,0,0\n",
        };
        let ds = parse(&files, "my-park", VEHICLE).unwrap();
        assert_eq!(ds.name, "my-park");
        assert_eq!(ds.scans(), 1);
        let bad = Files { gps: "time_ms,x_m,y_m\n0,zero,0\n", ..files };
        let err = parse(&bad, "my-park", VEHICLE).unwrap_err().to_string();
        assert!(err.contains("my-park/gps.csv:2: expected 3 numbers"), "{err}");
        // A byte order mark, a quoted header and CRLF line ends read as the plain file does.
        let spreadsheet = Files { gps: "\u{feff}\"time_ms\",\"x_m\",\"y_m\"\r\n0,0,0\r\n", ..files };
        assert_eq!(parse(&spreadsheet, "my-park", VEHICLE).unwrap().scans(), 1);
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/victoria-park");
        assert_eq!(load(&dir).unwrap().name, "victoria-park");
    }
}
