//! Data sets by name, as `bel slam --dataset` and the Python module take them.

use std::path::Path;

use super::data::Dataset;
use super::sim::{SimConfig, simulate};
use super::{victoria, worlds};
use crate::runtime::{Result, invalid};

/// `sim:SEED` (the default simulated field), `robots:R:SEED` (the default field mapped by R
/// robots together, from evenly spaced starts on its circuit), `world:DIFFICULTY:SEED` (a world of
/// [`worlds::world`], difficulty in [0, 1]), `victoria-park` (the folder `victoria_park`) or
/// any other folder in the Victoria Park CSV layout; `laser_a` overrides the Ute's laser
/// offset for the Victoria Park layout.
pub fn open(spec: &str, laser_a: Option<f64>, victoria_park: &Path) -> Result<Dataset> {
    if let Some(seed) = spec.strip_prefix("sim:") {
        let seed = seed.parse().map_err(|_| invalid(format!("sim:<seed> needs an integer seed, got {seed:?}")))?;
        return simulate(&SimConfig { seed, ..SimConfig::default() });
    }
    if let Some(rest) = spec.strip_prefix("robots:") {
        let usage = || {
            invalid(format!("robots:<number of robots, 1 to {}>:<seed> expected, got {spec:?}", super::sim::MAX_ROBOTS))
        };
        let (r, seed) = rest.split_once(':').ok_or_else(usage)?;
        let robots = r.parse().map_err(|_| usage())?;
        let seed = seed.parse().map_err(|_| usage())?;
        if !(1..=super::sim::MAX_ROBOTS).contains(&robots) {
            return Err(usage());
        }
        let mut ds = simulate(&SimConfig { seed, robots, ..SimConfig::default() })?;
        ds.name = format!("robots:{robots}:{seed}");
        return Ok(ds);
    }
    if let Some(rest) = spec.strip_prefix("world:") {
        let usage = || invalid(format!("world:<difficulty in [0, 1]>:<seed> expected, got {spec:?}"));
        let (d, seed) = rest.split_once(':').ok_or_else(usage)?;
        let d: f64 = d.parse().map_err(|_| usage())?;
        if !(0.0..=1.0).contains(&d) {
            return Err(usage());
        }
        let seed = seed.parse().map_err(|_| usage())?;
        let mut ds = simulate(&worlds::world(d, seed).sim)?;
        ds.name = format!("world:{d}:{seed}");
        return Ok(ds);
    }
    let mut vehicle = victoria::VEHICLE;
    if let Some(a) = laser_a {
        vehicle.a = a;
    }
    let dir = if spec == "victoria-park" { victoria_park } else { Path::new(spec) };
    victoria::load_with(dir, vehicle)
}
