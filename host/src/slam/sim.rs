//! Simulated planar range-bearing SLAM: a unicycle driving a closed circuit through a field of
//! point landmarks, with noisy odometry, a noisy sensor that misses and hallucinates, and GPS;
//! or several robots driving the circuit from evenly spaced starts and mapping it together.
//!
//! Why a simulator next to Victoria Park: it has ground truth (poses, the map, which landmark
//! each detection came from), so filters can be scored exactly, and it scales to maps far larger
//! than any recorded data set for benchmarks. All randomness is bel's Philox addressed by
//! (seed, stream, counter), so a seed gives the same data set on every platform, and each draw
//! depends only on what it is for: changing the detection probability does not reshuffle the
//! odometry noise, nor the noise of the detections that remain.
//!
//! Timing follows the stream's own convention (odometry before a scan at the same time): the
//! scan and the GPS fix stamped `t` see the pose after the odometry step stamped `t`, so a filter
//! replaying the events and the recorded truth agree on which pose each scan belongs to. Scans and
//! fixes fall on the odometry clock (their periods are rounded to whole odometry steps).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, SQRT_2, TAU};

use bel_kernels::philox::{box_muller, counter_words, draw, key, uniform_from_bits};
use bel_kernels::slam_model::{Motion, motion_step, range_bearing, wrap};
use glam::DVec2;

use super::data::{Dataset, Event, Observation, Setup, Truth};
use crate::runtime::{Result, invalid};

/// The circuit's side as a fraction of the field's: landmarks lie on both sides of the track
/// and the outer ones are still within range of it.
const LOOP_FRACTION: f64 = 0.7;
/// Corner radius as a fraction of the field, so corners are sweeping turns at any scale.
const CORNER_FRACTION: f64 = 0.1;
/// Corners are at least this many times the tightest turn, so the controller never saturates
/// on them and the vehicle stays on the track.
const TURN_MARGIN: f64 = 2.0;
/// Pure-pursuit lookahead as a fraction of the corner radius: longer cuts corners, shorter
/// oscillates.
const LOOKAHEAD_FRACTION: f64 = 0.4;
/// Largest turn rate the controller commands (rad/s), as a real vehicle's steering limit.
const OMEGA_MAX: f64 = 0.6;
/// The sensor's blind zone (m): real range finders have one, and close landmarks make the
/// bearing Jacobian explode.
const MIN_RANGE: f64 = 1.0;
/// Landmarks are at least this far apart (m), well above the default range-bearing noise, so
/// data association is well posed.
const MIN_SPACING: f64 = 2.0;
const PLACEMENT_ATTEMPTS: usize = 1000;
const GPS_PERIOD: f64 = 1.0;
const GPS_NOISE: f64 = 0.5;
/// Poisson means above this are sampled as sums of smaller ones, so the product method's
/// threshold exp(-mean) never underflows.
const POISSON_CHUNK: f64 = 30.0;
/// Cells per side of the landmark grid at most, bounding its memory for tiny sensor ranges.
const GRID_MAX_SIDE: f64 = 256.0;

const STREAM_LANDMARKS: u32 = 0;
const STREAM_CONTROL: u32 = 1;
const STREAM_DETECTIONS: u32 = 2;
const STREAM_CLUTTER: u32 = 3;
const STREAM_GPS: u32 = 4;

/// Everything that defines a simulated data set; the seed makes it reproducible.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub seed: u64,
    /// Number of true landmarks.
    pub landmarks: usize,
    /// Side of the square landmark field (m), centred on the origin.
    pub area: f64,
    /// Length of the run in sensor sweeps.
    pub scans: usize,
    /// Forward speed (m/s).
    pub speed: f64,
    /// Odometry period (s); also the simulation's clock.
    pub odometry_dt: f64,
    /// Sensor sweep period (s).
    pub scan_period: f64,
    /// Standard deviations of the reported v (m/s) and omega (rad/s) per odometry step.
    pub control_noise: [f64; 2],
    /// Standard deviations of range (m) and bearing (rad).
    pub measurement_noise: [f64; 2],
    pub max_range: f64,
    /// Field of view (rad), centred on the heading.
    pub field_of_view: f64,
    pub detection_probability: f64,
    /// Mean number of false detections per scan (Poisson), uniform over the field of view and
    /// the sensor's range.
    pub clutter_rate: f64,
    /// Robots driving the circuit at once (at most [`MAX_ROBOTS`]), from starts spaced evenly
    /// along it and known exactly; each makes `scans` scans. Several robots have no GPS.
    pub robots: usize,
}

/// The most scans a robot makes: the detection noise's counter holds the robot above 26 bits
/// of scan number and 32 of landmark.
pub const MAX_SCANS: usize = (1 << 26) - 1;

/// The most robots a simulation drives (the thin junction tree filter's limit).
pub const MAX_ROBOTS: usize = super::tjtf::MAX_ROBOTS;

impl Default for SimConfig {
    /// A problem of Victoria Park's scale: about five landmarks in view per scan and 1.7 laps of
    /// the circuit, so the run closes its loop.
    fn default() -> SimConfig {
        SimConfig {
            seed: 0,
            landmarks: 150,
            area: 200.0,
            scans: 1500,
            speed: 3.0,
            odometry_dt: 0.025,
            scan_period: 0.2,
            control_noise: [0.1, 0.02],
            measurement_noise: [0.3, 0.01],
            max_range: 30.0,
            field_of_view: std::f64::consts::PI,
            detection_probability: 0.9,
            clutter_rate: 0.5,
            robots: 1,
        }
    }
}

impl SimConfig {
    /// The default problem with `n` landmarks at the default density: the field's side, and the
    /// run's length with it, scale as sqrt(n), so the run still covers the same laps of its
    /// (larger) circuit. What gets mapped is the band within sensor range of the circuit, which
    /// grows as sqrt(n) too; set `scans` for shorter or longer runs.
    pub fn with_landmarks(n: usize) -> SimConfig {
        SimConfig::with_landmarks_at(n, 1.0)
    }

    /// [`SimConfig::with_landmarks`] at `density` times the default landmarks per square
    /// metre: a smaller field for the same `n`, and a run as much shorter, so a denser world
    /// maps more landmarks for its length (at 10, about 10,000 for a 4 km circuit).
    pub fn with_landmarks_at(n: usize, density: f64) -> SimConfig {
        let d = SimConfig::default();
        let scale = (n.max(1) as f64 / (d.landmarks as f64 * density)).sqrt();
        SimConfig { landmarks: n, area: d.area * scale, scans: ((d.scans as f64 * scale).round() as usize).max(1), ..d }
    }
}

/// The simulated data set of `cfg`: velocity-model odometry every `odometry_dt`, a scan every
/// `scan_period`, a GPS fix (0.5 m noise) every second with one robot, and the truth.
/// The truth records which landmark each detection came from, so filters and the sensor can
/// be scored against it. With several robots each odometry step is one record per robot, each
/// after an [`Event::Robot`] naming it; robot 0's noise is that of the one-robot run, so
/// adding robots does not change what the first one sees.
pub fn simulate(cfg: &SimConfig) -> Result<Dataset> {
    validate(cfg)?;
    let k = key(cfg.seed);
    let mut grid = Grid::new(cfg.area, cfg.max_range);
    let landmarks = place_landmarks(cfg, k, &mut grid)?;
    let geometry = Circuit::new(cfg);
    let (mut drivers, starts): (Vec<PurePursuit>, Vec<[f64; 3]>) =
        (0..cfg.robots).map(|r| PurePursuit::new(&geometry, cfg.speed, r as f64 / cfg.robots as f64)).unzip();
    let several = cfg.robots > 1;

    let dt = cfg.odometry_dt;
    let tick = |period: f64, i: usize| (i as f64 * period / dt).round() as u64;
    let last = tick(cfg.scan_period, cfg.scans - 1);
    let fixes = if several { 0 } else { (last as f64 * dt / GPS_PERIOD) as usize + 1 };
    let records = (last as usize + 1) * cfg.robots * (1 + usize::from(several)) + cfg.scans * cfg.robots + fixes;
    let mut events = Vec::with_capacity(records);
    let mut poses = Vec::with_capacity(cfg.scans * cfg.robots);
    let mut sources = Vec::with_capacity(cfg.scans * cfg.robots);
    let (mut scans, mut fix) = (vec![0; cfg.robots], 0);
    let mut pose = starts.clone();
    for step in 0..=last {
        let t = step as f64 * dt;
        for (r, driver) in drivers.iter_mut().enumerate() {
            if several {
                events.push(Event::Robot { t, robot: r });
            }
            let u = driver.control(pose[r]);
            let mut rng = Rng::new(k, STREAM_CONTROL, (r as u64) << 48 | step);
            let reported = [u[0] + cfg.control_noise[0] * rng.normal(), u[1] + cfg.control_noise[1] * rng.normal()];
            events.push(Event::Odometry { t, u: reported, dt });
            pose[r] = motion_step(&Motion::Velocity, pose[r], u, dt).0;
            while scans[r] < cfg.scans && tick(cfg.scan_period, scans[r]) <= step {
                let (obs, from): (Vec<_>, Vec<_>) =
                    sense(cfg, k, [r, scans[r]], pose[r], &landmarks, &grid).into_iter().unzip();
                events.push(Event::Scan { t, obs });
                poses.push((t, pose[r]));
                sources.push(from);
                scans[r] += 1;
            }
        }
        while !several && tick(GPS_PERIOD, fix) <= step {
            let mut rng = Rng::new(k, STREAM_GPS, fix as u64);
            let noise = DVec2::new(rng.normal(), rng.normal()) * GPS_NOISE;
            events.push(Event::Gps { t, xy: DVec2::new(pose[0][0], pose[0][1]) + noise });
            fix += 1;
        }
    }
    let data = Dataset {
        name: format!("sim:{}", cfg.seed),
        setup: Setup {
            motion: Motion::Velocity,
            control_noise: cfg.control_noise,
            measurement_noise: cfg.measurement_noise,
            max_range: cfg.max_range,
            field_of_view: cfg.field_of_view,
            start_pose: starts[0],
            likelihood_power: 1.0,
        },
        events,
        truth: Some(Truth { poses, landmarks, sources }),
        robots: starts[1..].to_vec(),
    };
    Ok(data)
}

fn validate(cfg: &SimConfig) -> Result<()> {
    let mut noise = cfg.control_noise.iter().chain(&cfg.measurement_noise);
    if !noise.all(|s| s.is_finite() && *s >= 0.0) {
        return Err(invalid(format!(
            "sim: noise standard deviations must be finite and non-negative, got control {:?} \
             and measurement {:?}",
            cfg.control_noise, cfg.measurement_noise
        )));
    }
    for (name, v) in [
        ("area", cfg.area),
        ("speed", cfg.speed),
        ("odometry_dt", cfg.odometry_dt),
        ("scan_period", cfg.scan_period),
        ("max_range", cfg.max_range),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(invalid(format!("sim: {name} must be positive and finite, got {v}")));
        }
    }
    if !(cfg.field_of_view > 0.0 && cfg.field_of_view <= TAU) {
        return Err(invalid(format!("sim: field_of_view must be in (0, 2 pi], got {}", cfg.field_of_view)));
    }
    if !(0.0..=1.0).contains(&cfg.detection_probability) {
        return Err(invalid(format!(
            "sim: detection_probability must be in [0, 1], got {}",
            cfg.detection_probability
        )));
    }
    if !(cfg.clutter_rate.is_finite() && cfg.clutter_rate >= 0.0) {
        return Err(invalid(format!("sim: clutter_rate must be finite and non-negative, got {}", cfg.clutter_rate)));
    }
    if cfg.scans == 0 || cfg.scans > MAX_SCANS {
        return Err(invalid(format!("sim: scans must be 1 to {MAX_SCANS}, got {}", cfg.scans)));
    }
    if !(1..=MAX_ROBOTS).contains(&cfg.robots) {
        return Err(invalid(format!("sim: robots must be 1 to {MAX_ROBOTS}, got {}", cfg.robots)));
    }
    if cfg.scan_period < cfg.odometry_dt {
        return Err(invalid(format!(
            "sim: scan_period {} is shorter than odometry_dt {}, the simulation's clock",
            cfg.scan_period, cfg.odometry_dt
        )));
    }
    if cfg.max_range <= MIN_RANGE {
        return Err(invalid(format!(
            "sim: max_range {} must exceed the sensor's {MIN_RANGE} m minimum range",
            cfg.max_range
        )));
    }
    if cfg.landmarks > u32::MAX as usize {
        return Err(invalid(format!("sim: {} landmarks, at most 2^32 - 1", cfg.landmarks)));
    }
    let turn = TURN_MARGIN * cfg.speed / OMEGA_MAX;
    if turn > LOOP_FRACTION * cfg.area / 2.0 {
        return Err(invalid(format!(
            "sim: at {} m/s the vehicle needs {turn} m corners, which do not fit a circuit in a \
             {} m field",
            cfg.speed, cfg.area
        )));
    }
    Ok(())
}

/// Uniform in the field by rejection, so that no two landmarks are closer than [`MIN_SPACING`].
fn place_landmarks(cfg: &SimConfig, k: [u32; 2], grid: &mut Grid) -> Result<Vec<DVec2>> {
    let mut rng = Rng::new(k, STREAM_LANDMARKS, 0);
    let mut out: Vec<DVec2> = Vec::with_capacity(cfg.landmarks);
    for i in 0..cfg.landmarks {
        let p = (0..PLACEMENT_ATTEMPTS)
            .map(|_| DVec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5) * cfg.area)
            .find(|p| {
                grid.near(*p, MIN_SPACING).all(|j| out[j as usize].distance_squared(*p) >= MIN_SPACING * MIN_SPACING)
            })
            .ok_or_else(|| {
                invalid(format!(
                    "sim: no room for landmark {i} of {} at least {MIN_SPACING} m from the others \
                     in a {} m field",
                    cfg.landmarks, cfg.area
                ))
            })?;
        grid.insert(i as u32, p);
        out.push(p);
    }
    Ok(out)
}

/// One sweep from `pose`, robot `scan[0]`'s sweep number `scan[1]`, in bearing order as a
/// scanning sensor reports it (which also hides where clutter was added). Its noise is
/// addressed by (robot, sweep), so a robot sees the same whatever other robots drive.
fn sense(
    cfg: &SimConfig,
    k: [u32; 2],
    [robot, scan]: [usize; 2],
    pose: [f64; 3],
    landmarks: &[DVec2],
    grid: &Grid,
) -> Vec<(Observation, Option<u32>)> {
    let mut seen = Vec::new();
    for j in grid.near(DVec2::new(pose[0], pose[1]), cfg.max_range) {
        let Some(([range, bearing], _, _)) = range_bearing(pose, landmarks[j as usize].to_array()) else {
            continue;
        };
        if !(MIN_RANGE..=cfg.max_range).contains(&range) || bearing.abs() > cfg.field_of_view / 2.0 {
            continue;
        }
        let mut rng = Rng::new(k, STREAM_DETECTIONS, (robot as u64) << 58 | (scan as u64) << 32 | u64::from(j));
        if rng.uniform() >= cfg.detection_probability {
            continue;
        }
        let range = range + cfg.measurement_noise[0] * rng.normal();
        let bearing = wrap(bearing + cfg.measurement_noise[1] * rng.normal());
        // A non-positive range is no reading at all.
        if range > 0.0 {
            seen.push((Observation { range, bearing }, Some(j)));
        }
    }
    let mut rng = Rng::new(k, STREAM_CLUTTER, (robot as u64) << 48 | scan as u64);
    for _ in 0..rng.poisson(cfg.clutter_rate) {
        let range = MIN_RANGE + (cfg.max_range - MIN_RANGE) * rng.uniform();
        let bearing = (rng.uniform() - 0.5) * cfg.field_of_view;
        seen.push((Observation { range, bearing }, None));
    }
    seen.sort_by(|a, b| a.0.bearing.total_cmp(&b.0.bearing));
    seen
}

/// The track: a rounded square, driven counter-clockwise from the middle of its bottom side,
/// so every landmark near it is seen again on the next lap.
struct Circuit {
    half: f64,
    radius: f64,
}

impl Circuit {
    fn new(cfg: &SimConfig) -> Circuit {
        let half = LOOP_FRACTION * cfg.area / 2.0;
        let radius = (CORNER_FRACTION * cfg.area).max(TURN_MARGIN * cfg.speed / OMEGA_MAX).min(half);
        Circuit { half, radius }
    }

    /// Points along the track at most `step` apart, in driving order.
    fn waypoints(&self, step: f64) -> Vec<DVec2> {
        let (h, r) = (self.half, self.radius);
        let start = DVec2::new(0.0, -h);
        let mut path = Vec::new();
        let mut from = start;
        for corner in 0..4 {
            let a0 = (corner as f64 - 1.0) * FRAC_PI_2;
            let centre = DVec2::from_angle(a0 + FRAC_PI_4) * ((h - r) * SQRT_2);
            straight(&mut path, from, centre + r * DVec2::from_angle(a0), step);
            let n = (r * FRAC_PI_2 / step).ceil().max(1.0) as usize;
            path.extend((0..n).map(|i| centre + r * DVec2::from_angle(a0 + FRAC_PI_2 * i as f64 / n as f64)));
            from = centre + r * DVec2::from_angle(a0 + FRAC_PI_2);
        }
        straight(&mut path, from, start, step);
        path
    }
}

/// Points from `a` (included) to `b` (excluded) at most `step` apart.
fn straight(path: &mut Vec<DVec2>, a: DVec2, b: DVec2, step: f64) {
    let n = (a.distance(b) / step).ceil().max(1.0) as usize;
    path.extend((0..n).map(|i| a.lerp(b, i as f64 / n as f64)));
}

/// Pure pursuit: steer along the arc through the first waypoint a lookahead away. Chosen for
/// being stable at any speed the corners allow and exact on circular arcs.
struct PurePursuit {
    path: Vec<DVec2>,
    next: usize,
    lookahead: f64,
    speed: f64,
}

impl PurePursuit {
    /// The controller for a robot that starts `fraction` of the way round the track (0: the
    /// middle of the bottom side), and its start pose: on the track, heading along it.
    fn new(track: &Circuit, speed: f64, fraction: f64) -> (PurePursuit, [f64; 3]) {
        let lookahead = LOOKAHEAD_FRACTION * track.radius;
        let path = track.waypoints(lookahead / 4.0);
        let next = ((fraction * path.len() as f64) as usize).min(path.len() - 1);
        let (at, ahead) = (path[next], path[(next + 1) % path.len()]);
        let heading = (ahead - at).y.atan2((ahead - at).x);
        (PurePursuit { path, next, lookahead, speed }, [at.x, at.y, heading])
    }

    /// The true controls [v, omega] from `pose`.
    fn control(&mut self, pose: [f64; 3]) -> [f64; 2] {
        let at = DVec2::new(pose[0], pose[1]);
        for _ in 0..self.path.len() {
            if self.path[self.next].distance(at) >= self.lookahead {
                break;
            }
            self.next = (self.next + 1) % self.path.len();
        }
        let to = self.path[self.next] - at;
        let alpha = wrap(to.y.atan2(to.x) - pose[2]);
        let omega = 2.0 * self.speed * alpha.sin() / to.length();
        [self.speed, omega.clamp(-OMEGA_MAX, OMEGA_MAX)]
    }
}

/// Landmarks bucketed in square cells, so sensing and spacing checks look at a few cells rather
/// than the whole map (benchmarks go to tens of thousands of landmarks and scans).
struct Grid {
    origin: f64,
    cell: f64,
    side: usize,
    cells: Vec<Vec<u32>>,
}

impl Grid {
    fn new(area: f64, cell: f64) -> Grid {
        let cell = cell.max(area / GRID_MAX_SIDE);
        let side = ((area / cell).ceil() as usize).max(1);
        Grid { origin: -area / 2.0, cell, side, cells: vec![Vec::new(); side * side] }
    }

    fn coord(&self, v: f64) -> usize {
        (((v - self.origin) / self.cell).floor().max(0.0) as usize).min(self.side - 1)
    }

    fn insert(&mut self, i: u32, p: DVec2) {
        let c = self.coord(p.y) * self.side + self.coord(p.x);
        self.cells[c].push(i);
    }

    /// The landmarks in the cells that overlap the square of half-side `r` around `p`: a
    /// superset of those within `r`.
    fn near(&self, p: DVec2, r: f64) -> impl Iterator<Item = u32> + '_ {
        let (x0, x1) = (self.coord(p.x - r), self.coord(p.x + r));
        let (y0, y1) = (self.coord(p.y - r), self.coord(p.y + r));
        (y0..=y1).flat_map(move |y| (x0..=x1).flat_map(move |x| self.cells[y * self.side + x].iter().copied()))
    }
}

/// Draws from one Philox sequence (seed, stream, counter), four words per block.
struct Rng {
    key: [u32; 2],
    stream: u32,
    counter: [u32; 2],
    index: u32,
    buf: [u32; 4],
    used: usize,
    spare: Option<f64>,
}

impl Rng {
    fn new(key: [u32; 2], stream: u32, counter: u64) -> Rng {
        Rng { key, stream, counter: counter_words(counter), index: 0, buf: [0; 4], used: 4, spare: None }
    }

    fn word(&mut self) -> u32 {
        if self.used == 4 {
            self.buf = draw(self.key, self.stream, self.counter, self.index);
            self.index = self.index.wrapping_add(1);
            self.used = 0;
        }
        self.used += 1;
        self.buf[self.used - 1]
    }

    /// Uniform on (0, 1).
    fn uniform(&mut self) -> f64 {
        f64::from(uniform_from_bits(self.word()))
    }

    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let [a, b] = box_muller(self.word(), self.word());
        self.spare = Some(f64::from(b));
        f64::from(a)
    }

    /// Poisson by the product method, in chunks of at most [`POISSON_CHUNK`].
    fn poisson(&mut self, mean: f64) -> u32 {
        let (mut left, mut k) = (mean, 0);
        while left > 0.0 {
            let chunk = left.min(POISSON_CHUNK);
            left -= chunk;
            let floor = (-chunk).exp();
            let mut p = self.uniform();
            while p > floor {
                k += 1;
                p *= self.uniform();
            }
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn std_dev(xs: &[f64]) -> f64 {
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
    }

    fn scans(data: &Dataset) -> Vec<&[Observation]> {
        data.events
            .iter()
            .filter_map(|e| match e {
                Event::Scan { obs, .. } => Some(obs.as_slice()),
                _ => None,
            })
            .collect()
    }

    /// How many landmarks the sensor could see at each scan.
    fn visible(cfg: &SimConfig, truth: &Truth) -> usize {
        truth
            .poses
            .iter()
            .map(|(_, pose)| {
                truth
                    .landmarks
                    .iter()
                    .filter_map(|m| range_bearing(*pose, m.to_array()))
                    .filter(|(z, _, _)| {
                        (MIN_RANGE..=cfg.max_range).contains(&z[0]) && z[1].abs() <= cfg.field_of_view / 2.0
                    })
                    .count()
            })
            .sum()
    }

    #[test]
    fn a_seed_fixes_the_data_set() {
        let cfg = SimConfig { scans: 300, ..SimConfig::default() };
        let (a, b) = (simulate(&cfg).unwrap(), simulate(&cfg).unwrap());
        assert_eq!(a.events, b.events);
        assert_eq!(a.truth, b.truth);
        assert_eq!(a.name, "sim:0");
        let c = simulate(&SimConfig { seed: 1, ..cfg.clone() }).unwrap();
        assert_ne!(a.events, c.events);
        assert_ne!(a.truth.as_ref().unwrap().landmarks, c.truth.as_ref().unwrap().landmarks);
    }

    #[test]
    fn stream_is_ordered_and_complete() {
        let cfg = SimConfig::default();
        let data = simulate(&cfg).unwrap();
        assert!(data.events.windows(2).all(|w| w[0].time() <= w[1].time()));
        assert_eq!(data.scans(), cfg.scans);
        let truth = data.truth.as_ref().unwrap();
        assert_eq!(truth.poses.len(), cfg.scans);
        assert_eq!(truth.landmarks.len(), cfg.landmarks);
        let scan_times: Vec<f64> =
            data.events.iter().filter(|e| matches!(e, Event::Scan { .. })).map(Event::time).collect();
        assert!(scan_times.iter().zip(&truth.poses).all(|(t, (tp, _))| t == tp));
        assert!((scan_times[cfg.scans - 1] - (cfg.scans - 1) as f64 * cfg.scan_period).abs() < 1e-9);
        let gps = data.events.iter().filter(|e| matches!(e, Event::Gps { .. })).count();
        assert_eq!(gps, ((cfg.scans - 1) as f64 * cfg.scan_period).floor() as usize + 1);
        // At equal times odometry comes first.
        for w in data.events.windows(2) {
            if let (Event::Scan { t, .. }, Event::Odometry { t: t2, .. }) = (&w[0], &w[1]) {
                assert!(t2 > t);
            }
        }
        // Landmarks inside the field and at least MIN_SPACING apart.
        let half = cfg.area / 2.0;
        assert!(truth.landmarks.iter().all(|m| m.x.abs() <= half && m.y.abs() <= half));
        for (i, a) in truth.landmarks.iter().enumerate() {
            assert!(truth.landmarks[i + 1..].iter().all(|b| a.distance(*b) >= MIN_SPACING));
        }
    }

    #[test]
    fn measurement_noise_has_the_configured_spread() {
        let cfg = SimConfig { clutter_rate: 0.0, detection_probability: 1.0, ..SimConfig::default() };
        let data = simulate(&cfg).unwrap();
        let truth = data.truth.as_ref().unwrap();
        let (mut dr, mut db) = (Vec::new(), Vec::new());
        for ((obs, from), (_, pose)) in scans(&data).iter().zip(&truth.sources).zip(&truth.poses) {
            for (o, j) in obs.iter().zip(from) {
                let m = truth.landmarks[j.expect("no clutter") as usize];
                let (z, _, _) = range_bearing(*pose, m.to_array()).unwrap();
                dr.push(o.range - z[0]);
                db.push(wrap(o.bearing - z[1]));
            }
        }
        assert!(dr.len() > 5000, "only {} detections", dr.len());
        for (residuals, want) in [(&dr, cfg.measurement_noise[0]), (&db, cfg.measurement_noise[1])] {
            let s = std_dev(residuals);
            assert!((s / want - 1.0).abs() < 0.1, "std {s}, configured {want}");
        }
        // Every visible landmark was detected exactly once per scan.
        assert_eq!(dr.len(), visible(&cfg, truth));
    }

    #[test]
    fn detections_follow_the_detection_probability() {
        let cfg = SimConfig { clutter_rate: 0.0, detection_probability: 0.5, ..SimConfig::default() };
        let data = simulate(&cfg).unwrap();
        let seen: usize = scans(&data).iter().map(|o| o.len()).sum();
        let fraction = seen as f64 / visible(&cfg, data.truth.as_ref().unwrap()) as f64;
        assert!((0.45..0.55).contains(&fraction), "detected fraction {fraction}");
    }

    #[test]
    fn clutter_follows_its_rate_and_stays_in_the_sensor_footprint() {
        let cfg = SimConfig { clutter_rate: 3.0, detection_probability: 0.0, ..SimConfig::default() };
        let data = simulate(&cfg).unwrap();
        assert!(data.truth.as_ref().unwrap().sources.iter().flatten().all(Option::is_none));
        let all: Vec<Observation> = scans(&data).into_iter().flatten().copied().collect();
        let mean = all.len() as f64 / cfg.scans as f64;
        assert!((mean / 3.0 - 1.0).abs() < 0.1, "mean clutter {mean}");
        assert!(
            all.iter().all(|o| {
                (MIN_RANGE..=cfg.max_range).contains(&o.range) && o.bearing.abs() <= cfg.field_of_view / 2.0
            })
        );
        let r: Vec<f64> = all.iter().map(|o| o.range).collect();
        let mid = (MIN_RANGE + cfg.max_range) / 2.0;
        assert!((r.iter().sum::<f64>() / r.len() as f64 - mid).abs() < 1.0);
        // Large rates go through the chunked sampler.
        let busy = simulate(&SimConfig { clutter_rate: 70.0, scans: 200, ..cfg }).unwrap();
        let mean = scans(&busy).iter().map(|o| o.len()).sum::<usize>() as f64 / 200.0;
        assert!((mean / 70.0 - 1.0).abs() < 0.05, "mean clutter {mean}");
    }

    /// Dead reckoning of the reported odometry from the start pose, sampled at the scans.
    fn dead_reckoning(data: &Dataset) -> Vec<[f64; 3]> {
        let mut pose = data.setup.start_pose;
        let mut out = Vec::new();
        for e in &data.events {
            match e {
                Event::Odometry { u, dt, .. } => pose = motion_step(&data.setup.motion, pose, *u, *dt).0,
                Event::Scan { .. } => out.push(pose),
                Event::Gps { .. } | Event::Robot { .. } => {}
            }
        }
        out
    }

    #[test]
    fn odometry_drifts_while_the_truth_drives_a_loop() {
        let exact = simulate(&SimConfig { control_noise: [0.0; 2], ..SimConfig::default() }).unwrap();
        let truth = exact.truth.as_ref().unwrap();
        for (dr, (_, p)) in dead_reckoning(&exact).iter().zip(&truth.poses) {
            assert!((0..3).all(|i| (dr[i] - p[i]).abs() < 1e-9), "{dr:?} vs {p:?}");
        }

        let cfg = SimConfig::default();
        let data = simulate(&cfg).unwrap();
        let truth = data.truth.as_ref().unwrap();
        let dr = dead_reckoning(&data);
        let err = |i: usize| DVec2::new(dr[i][0] - truth.poses[i].1[0], dr[i][1] - truth.poses[i].1[1]).length();
        assert!(err(cfg.scans - 1) > 1.0, "dead reckoning still within {} m", err(cfg.scans - 1));

        let half = cfg.area / 2.0;
        assert!(truth.poses.iter().all(|(_, p)| p[0].abs() < half && p[1].abs() < half));
        // Back at the start after one lap of the circuit.
        let track = Circuit::new(&cfg).waypoints(0.1);
        let lap = track.iter().zip(track.iter().cycle().skip(1)).map(|(a, b)| a.distance(*b)).sum::<f64>() / cfg.speed;
        let start = DVec2::new(data.setup.start_pose[0], data.setup.start_pose[1]);
        let (t, d) = truth
            .poses
            .iter()
            .filter(|(t, _)| *t > lap / 2.0 && *t < 1.5 * lap)
            .map(|(t, p)| (*t, DVec2::new(p[0], p[1]).distance(start)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(d < 2.0, "closest return to the start {d} m");
        assert!((t / lap - 1.0).abs() < 0.1, "lap took {t} s, the circuit {lap} s");
    }

    #[test]
    fn scaled_problems_keep_the_density() {
        let d = SimConfig::default();
        let big = SimConfig::with_landmarks(10_000);
        assert_eq!(big.landmarks, 10_000);
        let density = |c: &SimConfig| c.landmarks as f64 / (c.area * c.area);
        assert!((density(&big) / density(&d) - 1.0).abs() < 1e-12);
        assert!((big.area / d.area - (10_000.0f64 / 150.0).sqrt()).abs() < 1e-9);
        let dense = SimConfig::with_landmarks_at(10_000, 10.0);
        assert!((density(&dense) / density(&d) - 10.0).abs() < 1e-9);
        assert!(
            (dense.scans as f64 / big.scans as f64 - 10f64.sqrt().recip()).abs() < 1e-3,
            "the run shortens with the field"
        );
        let data = simulate(&big).unwrap();
        let mut m = data.truth.unwrap().landmarks;
        assert_eq!(m.len(), 10_000);
        m.sort_by(|a, b| a.x.total_cmp(&b.x));
        for (i, a) in m.iter().enumerate() {
            let mut close = m[i + 1..].iter().take_while(|b| b.x - a.x < MIN_SPACING);
            assert!(close.all(|b| a.distance(*b) >= MIN_SPACING));
        }
    }

    #[test]
    fn empty_maps_are_fine_and_crowded_ones_are_errors() {
        let data = simulate(&SimConfig { landmarks: 0, scans: 50, ..SimConfig::default() }).unwrap();
        assert!(data.truth.unwrap().landmarks.is_empty());
        let crowded = SimConfig { landmarks: 1000, area: 50.0, ..SimConfig::default() };
        assert!(simulate(&crowded).is_err());
    }

    /// Robot `r`'s records of a multi-robot stream, without the robot switches.
    fn robot_records(data: &Dataset, robot: usize) -> Vec<Event> {
        let mut current = 0;
        data.events
            .iter()
            .filter(|e| {
                if let Event::Robot { robot: r, .. } = e {
                    current = *r;
                }
                current == robot && !matches!(e, Event::Robot { .. })
            })
            .cloned()
            .collect()
    }

    #[test]
    fn robots_start_spread_round_the_circuit_and_the_first_sees_what_it_saw_alone() {
        let alone = simulate(&SimConfig { seed: 4, scans: 300, ..SimConfig::default() }).unwrap();
        let cfg = SimConfig { seed: 4, scans: 300, robots: 3, ..SimConfig::default() };
        let three = simulate(&cfg).unwrap();
        three.validate().unwrap();
        assert_eq!(three.robot_count(), 3);
        assert_eq!(three.setup.start_pose, alone.setup.start_pose);
        let without_gps: Vec<Event> =
            alone.events.iter().filter(|e| !matches!(e, Event::Gps { .. })).cloned().collect();
        assert_eq!(robot_records(&three, 0), without_gps, "robot 0's odometry and scans are the lone robot's");
        assert!(!three.events.iter().any(|e| matches!(e, Event::Gps { .. })), "several robots have no GPS");
        // Each starts on the track, a third of the way round from the one before, and each makes
        // its own scans of its own noise.
        let truth = three.truth.as_ref().unwrap();
        assert_eq!(truth.poses.len(), 3 * 300);
        let track = Circuit::new(&cfg);
        let starts: Vec<[f64; 3]> = std::iter::once(three.setup.start_pose).chain(three.robots.clone()).collect();
        for s in &starts {
            let (x, y) = (s[0].abs(), s[1].abs());
            assert!(
                x.max(y) <= track.half + 1e-9 && x.max(y) >= track.half - track.radius,
                "start {s:?} off the track"
            );
        }
        let perimeter = 4.0 * (2.0 * (track.half - track.radius)) + TAU * track.radius;
        for w in starts.windows(2) {
            let gap = DVec2::new(w[0][0] - w[1][0], w[0][1] - w[1][1]).length();
            assert!(gap > 0.2 * perimeter, "starts {:?} and {:?} are {gap} m apart", w[0], w[1]);
        }
        let scans = |r| robot_records(&three, r).into_iter().filter(|e| matches!(e, Event::Scan { .. })).count();
        assert_eq!([scans(0), scans(1), scans(2)], [300, 300, 300]);
        assert_ne!(robot_records(&three, 1), robot_records(&three, 2));
        // The truth of each scan is its robot's pose: robot 1's first scan sees from its start.
        let first_of_1 = truth.poses[1].1;
        assert!(DVec2::new(first_of_1[0] - starts[1][0], first_of_1[1] - starts[1][1]).length() < 1.0);
    }

    #[test]
    fn invalid_configs_are_errors() {
        let d = SimConfig::default;
        let bad = [
            SimConfig { control_noise: [-0.1, 0.02], ..d() },
            SimConfig { measurement_noise: [0.3, f64::NAN], ..d() },
            SimConfig { detection_probability: 1.5, ..d() },
            SimConfig { detection_probability: -0.1, ..d() },
            SimConfig { clutter_rate: -1.0, ..d() },
            SimConfig { clutter_rate: f64::INFINITY, ..d() },
            SimConfig { area: 0.0, ..d() },
            SimConfig { speed: -3.0, ..d() },
            SimConfig { odometry_dt: 0.0, ..d() },
            SimConfig { scan_period: f64::NAN, ..d() },
            SimConfig { scan_period: 0.01, ..d() },
            SimConfig { max_range: 0.0, ..d() },
            SimConfig { max_range: 0.5, ..d() },
            SimConfig { field_of_view: 0.0, ..d() },
            SimConfig { field_of_view: 7.0, ..d() },
            SimConfig { scans: 0, ..d() },
            SimConfig { scans: MAX_SCANS + 1, ..d() },
            SimConfig { speed: 100.0, ..d() },
            SimConfig { robots: 0, ..d() },
            SimConfig { robots: MAX_ROBOTS + 1, ..d() },
        ];
        for cfg in bad {
            let Err(err) = simulate(&cfg) else {
                panic!("{cfg:?} accepted");
            };
            assert!(err.to_string().starts_with("invalid input: sim: "), "{err}");
        }
        assert!(simulate(&SimConfig { field_of_view: TAU, scans: 10, ..d() }).is_ok());
    }
}
