//! Object maps of walls and doors (`bel_host::objectmap`): the E-step and beam-pass kernels
//! are the same on the GPU as on their CPU twins and equal what they stand for; on the seeded office the map
//! finds walls and the doors that moved, and the appearance feature finds doors that never
//! moved; the bundled CARMEN log maps; bad input is refused; `bel map` writes its files.

mod common;

use bel::Engine;
use bel_host::objectmap::score::score;
use bel_host::objectmap::sim::{OfficeParams, simulate};
use bel_host::objectmap::{MapParams, build, carmen};
use bel_kernels::segment_assign::NONE;
use common::cli::{bel, ok, p, scratch};

fn data(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data").join(rel)
}

/// Seeded points and segments in a 20 m square: the twin's responsibility is the f64 mixture's,
/// and the GPU's assignments equal the twin's (windows too).
#[test]
fn the_e_step_is_the_mixture_and_the_same_on_the_gpu() {
    let u = common::uniforms(3, 4 * 5000 + 4 * 300);
    let points: Vec<[f32; 4]> =
        u[..20_000].chunks(4).map(|c| [20.0 * c[0] - 10.0, 20.0 * c[1] - 10.0, 0.0, 0.0]).collect();
    let segments: Vec<[f32; 4]> = u[20_000..]
        .chunks(4)
        .map(|c| {
            let (x, y) = (20.0 * c[0] - 10.0, 20.0 * c[1] - 10.0);
            let a = 6.3 * c[2];
            let l = 0.3 + 2.0 * c[3];
            [x, y, x + l * a.cos(), y + l * a.sin()]
        })
        .collect();
    let (sigma, log_clutter) = (0.05f32, -4.5f32);
    let cpu = Engine::cpu().segment_assign(&points, &segments, sigma, log_clutter).unwrap();
    let mut assigned = 0;
    for (i, (p, a)) in points.iter().zip(&cpu).enumerate().step_by(7) {
        let lls: Vec<f64> = segments
            .iter()
            .map(|s| {
                -f64::from(bel_kernels::segment_assign::segment_dist_sq([p[0], p[1]], *s))
                    / (2.0 * f64::from(sigma).powi(2))
            })
            .collect();
        let total = lls.iter().map(|l| l.exp()).sum::<f64>() + f64::from(log_clutter).exp();
        let (best, best_ll) = lls
            .iter()
            .enumerate()
            .fold((NONE, f64::from(log_clutter)), |m, (s, &l)| if l > m.1 { (s as u32, l) } else { m });
        assert_eq!(a.segment, best, "point {i}");
        if best != NONE {
            assigned += 1;
            let r = best_ll.exp() / total;
            assert!((f64::from(a.resp) - r).abs() < 1e-5, "point {i}: {} vs {r}", a.resp);
        }
    }
    assert!(assigned > 20, "only {assigned} points near a segment: the test does not test");
    for (engine, what) in [(common::gpu(), "default"), (common::gpu_constrained(), "windows")] {
        let gpu = engine.segment_assign(&points, &segments, sigma, log_clutter).unwrap();
        let same = cpu.iter().zip(&gpu).filter(|(c, g)| c.segment == g.segment).count();
        assert!(same + 2 >= cpu.len(), "{what}: {same} of {} assignments agree", cpu.len());
        for (c, g) in cpu.iter().zip(&gpu).filter(|(c, g)| c.segment == g.segment) {
            assert!(
                (c.resp - g.resp).abs() <= 1e-5 && (c.dist_sq - g.dist_sq).abs() <= 1e-5 * c.dist_sq.max(1e-3),
                "{what}: {c:?} vs {g:?}"
            );
        }
    }
    assert!(Engine::cpu().segment_assign(&points, &segments, 0.0, -4.5).is_err());
    let mut bad = points.clone();
    bad[5][0] = f32::NAN;
    assert!(Engine::cpu().segment_assign(&bad, &segments, sigma, log_clutter).is_err());
}

/// Seeded beams and segments in a 20 m square: the twin's counts equal a direct f64 count of
/// the beams seeing through each bin (up to crossings within rounding of an edge), and the GPU's
/// equal the twin's, in windows too.
#[test]
fn the_beam_pass_counts_beams_through_segments_and_is_the_same_on_the_gpu() {
    use bel_kernels::beam_pass::{Beam, PassSegment};
    let u = common::uniforms(9, 4 * 20_000 + 4 * 200);
    let visits = 3;
    let beams: Vec<Beam> = u[..80_000]
        .chunks(4)
        .enumerate()
        .map(|(i, c)| {
            let a = std::f32::consts::TAU * c[2];
            Beam {
                origin: [20.0 * c[0] - 10.0, 20.0 * c[1] - 10.0],
                dir: [a.cos(), a.sin()],
                range: 12.0 * c[3],
                visit: (i % visits) as u32,
                pad0: 0,
                pad1: 0,
            }
        })
        .collect();
    let mut offset = 0;
    let segments: Vec<PassSegment> = u[80_000..]
        .chunks(4)
        .map(|c| {
            let (x, y, a, l) = (20.0 * c[0] - 10.0, 20.0 * c[1] - 10.0, std::f32::consts::TAU * c[2], 0.3 + 3.0 * c[3]);
            let bins = (l / 0.05).ceil() as u32;
            let s = PassSegment { a: [x, y], b: [x + l * a.cos(), y + l * a.sin()], offset, bins, pad0: 0, pad1: 0 };
            offset += visits as u32 * bins;
            s
        })
        .collect();
    let margin = 0.1;
    let cpu = Engine::cpu().beam_passes(&beams, &segments, visits, offset as usize, margin).unwrap();
    // f64 reference: a beam sees through a segment when it crosses it and ends past it.
    let (mut expected, mut close) = (0u64, 0u64);
    for b in &beams {
        for s in &segments {
            let (o, d) = (
                glam::DVec2::new(b.origin[0].into(), b.origin[1].into()),
                glam::DVec2::new(b.dir[0].into(), b.dir[1].into()),
            );
            let (a, e) =
                (glam::DVec2::new(s.a[0].into(), s.a[1].into()), glam::DVec2::new(s.b[0].into(), s.b[1].into()));
            if let Some((t, u)) = bel_host::objectmap::ray_segment(o, d, a, e) {
                let sees = t > 0.0 && t + f64::from(margin) < f64::from(b.range) && (0.0..1.0).contains(&u);
                expected += u64::from(sees);
                close += u64::from(
                    (t + f64::from(margin) - f64::from(b.range)).abs() < 1e-4
                        || u.abs() < 1e-5
                        || (u - 1.0).abs() < 1e-5,
                );
            }
        }
    }
    let total: u64 = cpu.iter().map(|&c| u64::from(c)).sum();
    assert!(expected > 1000, "only {expected} crossings: the test does not test");
    assert!(total.abs_diff(expected) <= close, "twin {total} vs f64 {expected} ({close} near an edge)");
    // 128 KiB bindings: the 640 KB of beams run in windows, the 88 KB of counts fit; the
    // constrained engine's 64 KiB cannot hold the counts and says so.
    let windows = common::gpu_with(bel::GpuOptions { max_binding_bytes: Some(1 << 17), ..bel::GpuOptions::default() });
    let too_small =
        common::gpu_constrained().beam_passes(&beams, &segments, visits, offset as usize, margin).unwrap_err();
    assert!(too_small.to_string().contains("beam-pass counts"), "{too_small}");
    for (engine, what) in [(common::gpu(), "default"), (&windows, "windows")] {
        let gpu = engine.beam_passes(&beams, &segments, visits, offset as usize, margin).unwrap();
        let differ = cpu.iter().zip(&gpu).filter(|(c, g)| c != g).count();
        assert!(differ * 1000 <= cpu.len(), "{what}: {differ} of {} counts differ", cpu.len());
    }
    assert!(Engine::cpu().beam_passes(&beams, &segments, visits, offset as usize - 1, margin).is_err());
    assert!(Engine::cpu().beam_passes(&beams, &segments, 2, offset as usize, margin).is_err());
}

/// On seeded offices: walls found and right, the doors that moved found by their motion, and
/// the doors that never moved found through their colour and width, not without the colour.
#[test]
fn the_office_map_finds_walls_and_doors() {
    let engine = Engine::cpu();
    let (mut moved, mut never_with, mut never_without, mut walls_p, mut walls_r, mut doors_p) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let seeds = [1u64, 2, 3];
    for &seed in &seeds {
        let office = simulate(seed, &OfficeParams::default()).unwrap();
        let with = score(&build(&engine, &office.observations, &MapParams::default()).unwrap(), &office);
        let without = score(
            &build(&engine, &office.observations, &MapParams { appearance: false, ..MapParams::default() }).unwrap(),
            &office,
        );
        eprintln!("seed {seed}: with {with:?}\n        without {without:?}");
        moved += with.door_recall_moved;
        never_with += with.door_recall_never_moved;
        never_without += without.door_recall_never_moved;
        // The class's orientation: a door found by its looks swings to the side the doors seen
        // open taught (away from where the robot saw them, into the room).
        assert!(
            with.swing_accuracy_never_moved >= 0.5,
            "seed {seed}: swing side right for {}",
            with.swing_accuracy_never_moved
        );
        walls_p += with.wall_precision;
        walls_r += with.wall_recall;
        doors_p += with.door_precision;
    }
    let n = seeds.len() as f64;
    let (moved, never_with, never_without) = (moved / n, never_with / n, never_without / n);
    eprintln!(
        "means: moved {moved} never-moved {never_with} (without colour {never_without}) walls {} / {} doors {}",
        walls_p / n,
        walls_r / n,
        doors_p / n
    );
    assert!(walls_p / n >= 0.9 && walls_r / n >= 0.8, "walls: precision {} recall {}", walls_p / n, walls_r / n);
    assert!(moved >= 0.8, "moved doors: recall {moved}");
    assert!(
        never_with >= 0.6 && never_with > never_without + 0.3,
        "never-moved doors: {never_with} with colour, {never_without} without"
    );
    assert!(doors_p / n >= 0.75, "door precision {}", doors_p / n);
}

/// A whole map on the GPU (both kernels there) is the CPU's: the same segments and doors.
#[test]
fn a_map_on_the_gpu_is_the_cpu_map() {
    let office = simulate(1, &OfficeParams::default()).unwrap();
    let cpu = build(&Engine::cpu(), &office.observations, &MapParams::default()).unwrap();
    let gpu = build(common::gpu(), &office.observations, &MapParams::default()).unwrap();
    assert_eq!(cpu.segments.len(), gpu.segments.len());
    assert_eq!(cpu.doors.len(), gpu.doors.len());
    for (c, g) in cpu.segments.iter().zip(&gpu.segments) {
        assert_eq!(c.class, g.class);
        assert!((c.a - g.a).length() < 1e-3 && (c.b - g.b).length() < 1e-3, "{c:?} vs {g:?}");
    }
    for (c, g) in cpu.doors.iter().zip(&gpu.doors) {
        assert!((c.hinge - g.hinge).length() < 1e-3 && (c.width - g.width).abs() < 1e-3 && c.moved == g.moved);
    }
}

#[test]
fn the_simulator_is_seeded_and_checks_its_parameters() {
    let a = simulate(5, &OfficeParams::default()).unwrap();
    let b = simulate(5, &OfficeParams::default()).unwrap();
    // Debug text, since the colour of a beam without a return is NaN (never equal to itself).
    assert_eq!(format!("{:?}", a.observations), format!("{:?}", b.observations));
    assert_ne!(
        format!("{:?}", simulate(6, &OfficeParams::default()).unwrap().observations),
        format!("{:?}", a.observations)
    );
    assert_eq!(a.doors.len(), 8);
    assert!(a.doors.iter().any(|d| d.moved) && a.doors.iter().any(|d| !d.moved));
    assert!(simulate(5, &OfficeParams { visits: 0, ..OfficeParams::default() }).is_err());
    assert!(simulate(5, &OfficeParams { never_moved: 1.5, ..OfficeParams::default() }).is_err());
}

/// The bundled Intel log: a map whose points lie close to their segments, far fewer segments
/// than occupied grid cells.
#[test]
fn the_intel_log_maps() {
    let mut obs = carmen::read(&data("carmen/intel-corrected.log.gz"), 0).unwrap();
    assert_eq!(obs.scans.len(), 910);
    assert_eq!(obs.beams, 180);
    obs.scans.truncate(150);
    let map = build(&Engine::cpu(), &obs, &MapParams::default()).unwrap();
    assert!(map.segments.len() > 30, "{} segments", map.segments.len());
    assert!(map.rms < 0.05 && map.explained > 0.5, "rms {} explained {}", map.rms, map.explained);
    assert!(map.doors.is_empty(), "one visit shows no motion, and no colour: no doors");
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    let office = simulate(1, &OfficeParams { visits: 1, ..OfficeParams::default() }).unwrap();
    let err =
        build(&Engine::cpu(), &office.observations, &MapParams { sigma: -1.0, ..MapParams::default() }).unwrap_err();
    assert!(err.to_string().contains("sigma"), "{err}");
    let empty = bel_host::objectmap::Observations::new(Vec::new(), 181, 0.01, 8.0).unwrap();
    assert!(build(&Engine::cpu(), &empty, &MapParams::default()).unwrap_err().to_string().contains("too few"));
    assert!(bel_host::objectmap::Observations::new(Vec::new(), 181, 0.0, 8.0).is_err());
    let dir = scratch("objectmap", "bad");
    let f = dir.join("bad.log");
    std::fs::write(&f, "FLASER 2 1.0 nan 0 0 0\n").unwrap();
    assert!(carmen::read(&f, 0).unwrap_err().to_string().contains("line 1"));
    assert!(carmen::read(&dir.join("missing.log"), 0).is_err());
}

#[test]
fn the_cli_writes_segments_doors_metrics_and_a_picture() {
    let out = scratch("objectmap", "sim");
    ok(&bel(&["map", "sim:2", "--backend", "cpu", "--out", p(&out)]));
    for f in ["segments.csv", "doors.csv", "metrics.json", "map.png", "map.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for k in ["door_recall_moved", "door_recall_never_moved", "wall_precision", "wall_recall", "hinge_error"] {
        assert!(m.get(k).is_some() && m["without_appearance"].get(k).is_some(), "{k} missing: {m}");
    }
    let csv = std::fs::read_to_string(out.join("segments.csv")).unwrap();
    assert!(csv.starts_with("x1,y1,x2,y2,class,probability\n") && csv.contains(",door,") && csv.contains(",wall,"));
    let out = scratch("objectmap", "intel");
    let log = data("carmen/intel-corrected.log.gz");
    ok(&bel(&["map", p(&log), "--scans", "60", "--backend", "cpu", "--out", p(&out)]));
    assert!(out.join("map.png").is_file());
    let bad = bel(&["map", "sim:x", "--out", p(&out)]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("seed"));
}
