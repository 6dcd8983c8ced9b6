//! parry3d's closest point on a triangle mesh for `bel bench closest --peer`: reads the mesh
//! (OBJ `v`/`f` lines, as bel writes them) and the queries (little-endian f32 triples), runs
//! every query `reps` times after a warm-up, one thread, and prints the median seconds.

use std::time::Instant;

use parry3d::math::Point;
use parry3d::query::PointQuery;
use parry3d::shape::TriMesh;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (obj, raw, reps) = (&args[1], &args[2], args[3].parse::<usize>().unwrap_or(5));
    let text = std::fs::read_to_string(obj).expect("read the OBJ");
    let (mut vertices, mut faces) = (Vec::new(), Vec::new());
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it.take(3).map(|x| x.parse().expect("a coordinate")).collect();
                vertices.push(Point::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let c: Vec<u32> =
                    it.take(3).map(|x| x.split('/').next().unwrap().parse::<u32>().expect("an index") - 1).collect();
                faces.push([c[0], c[1], c[2]]);
            }
            _ => {}
        }
    }
    let mesh = TriMesh::new(vertices, faces).expect("a valid mesh");
    let bytes = std::fs::read(raw).expect("read the queries");
    let queries: Vec<Point<f32>> = bytes
        .chunks_exact(12)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            Point::new(f(0), f(4), f(8))
        })
        .collect();
    let run = || queries.iter().map(|q| mesh.project_local_point(q, false).point.x).sum::<f32>();
    let mut sink = run();
    let mut times = Vec::new();
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        sink += run();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!("seconds {}", times[times.len() / 2]);
    eprintln!("checksum {sink}");
}
