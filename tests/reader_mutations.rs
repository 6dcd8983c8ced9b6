//! A short property-based run of every reader inside `cargo test`: each reader gets a few
//! hundred seeded mutations of real files (bytes flipped, inserted, deleted, duplicated,
//! truncated; digits replaced by huge, negative or non-finite numbers; nesting repeated) and
//! must answer each with a value or an error, never a panic. The inputs come from Philox, so a
//! failure names a seed that reproduces it.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use bel::kernels::philox;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn text(relative: &str) -> String {
    std::fs::read_to_string(root().join(relative)).unwrap()
}

/// A seeded stream of 32-bit words.
struct Words {
    key: [u32; 2],
    stream: u32,
    at: u64,
}

impl Words {
    fn new(seed: u64, stream: u32) -> Words {
        Words { key: philox::key(seed), stream, at: 0 }
    }

    fn below(&mut self, n: usize) -> usize {
        self.at += 1;
        (philox::draw(self.key, self.stream, philox::counter_words(self.at), 0)[0] as usize) % n.max(1)
    }
}

/// Tokens that readers treat specially, spliced in by the mutations.
const SPLICES: &[&str] = &[
    "1e308",
    "-1e308",
    "NaN",
    "inf",
    "-0",
    "99999999999999999999",
    "4294967296",
    "-1",
    "0",
    "\u{feff}",
    "\"",
    "{",
    "}",
    "(",
    ")",
    ",",
    ";",
    "\n",
    "\0",
    "é",
    "//",
    "/*",
    "<",
    ">",
    "[",
    "]",
    "|",
    "=",
];

/// One mutation of `base`, chosen and placed by `w`.
fn mutate(base: &[u8], w: &mut Words) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + w.below(4) {
        let at = w.below(b.len() + 1);
        match w.below(7) {
            0 if !b.is_empty() => {
                let i = at.min(b.len() - 1);
                b[i] ^= 1 << w.below(8);
            }
            1 => {
                let s = SPLICES[w.below(SPLICES.len())];
                b.splice(at..at, s.bytes());
            }
            2 => {
                let end = (at + 1 + w.below(64)).min(b.len());
                b.drain(at..end);
            }
            3 => {
                let end = (at + 1 + w.below(256)).min(b.len());
                let chunk = b[at..end].to_vec();
                for _ in 0..1 + w.below(8) {
                    b.splice(at..at, chunk.iter().copied());
                }
            }
            4 => b.truncate(at),
            5 => {
                // A number replaced by an extreme one.
                if let Some(d) = b[at..].iter().position(u8::is_ascii_digit) {
                    let s = SPLICES[w.below(9)];
                    let i = at + d;
                    let end = i + b[i..].iter().take_while(|c| c.is_ascii_digit() || **c == b'.').count();
                    b.splice(i..end, s.bytes());
                }
            }
            _ => {
                let s = SPLICES[9 + w.below(SPLICES.len() - 9)].repeat(1 + w.below(300));
                b.splice(at..at, s.bytes());
            }
        }
    }
    b
}

/// Runs `read` on `cases` mutations of each of `bases`, asserting it never panics.
fn survive(name: &str, bases: &[Vec<u8>], cases: usize, read: impl Fn(&[u8])) {
    for (i, base) in bases.iter().enumerate() {
        for case in 0..cases {
            let seed = (i * 100_000 + case) as u64;
            let input = mutate(base, &mut Words::new(seed, name.len() as u32));
            let outcome = catch_unwind(AssertUnwindSafe(|| read(&input)));
            assert!(outcome.is_ok(), "{name}: base {i}, seed {seed} panicked on {:?}", String::from_utf8_lossy(&input));
        }
    }
}

fn lossy(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn bytes(relatives: &[&str]) -> Vec<Vec<u8>> {
    relatives.iter().map(|r| text(r).into_bytes()).collect()
}

#[test]
fn bif_dsc_xmlbif_hugin_and_uai_readers_survive_mutations() {
    use bel::pgm::io::{bif, hugin, uai, xmlbif};
    survive("bif", &bytes(&["data/bayesian-networks/asia.bif", "data/bayesian-networks/child.bif"]), 300, |b| {
        let _ = bif::parse(&lossy(b), "m.bif");
    });
    survive("dsc", &bytes(&["data/bayesian-networks/dsc/survey.dsc"]), 300, |b| {
        let _ = bel::pgm::io::dsc::parse(&lossy(b), "m.dsc");
    });
    survive("xmlbif", &bytes(&["data/bayesian-networks/xmlbif/dog.bifxml"]), 300, |b| {
        let _ = xmlbif::parse(&lossy(b), "m.xml");
    });
    survive("hugin", &bytes(&["data/bayesian-networks/hugin-net/alarm.net"]), 150, |b| {
        let _ = hugin::parse(&lossy(b), "m.net");
    });
    survive("uai", &bytes(&["data/uai2014/Grids_11.uai", "data/uai2014/DBN_11.uai.evid"]), 150, |b| {
        let _ = uai::parse_model(&lossy(b), "m.uai");
        let _ = uai::parse_evidence(&lossy(b), "m.evid");
    });
}

#[test]
fn bel_json_formats_and_expressions_survive_mutations() {
    let clg = bytes(&[
        "data/bayesian-networks/clg/incinerator.json",
        "data/bayesian-networks/clg/range_bearing.json",
        "data/bayesian-networks/clg/crop.json",
    ]);
    survive("clg-json", &clg, 200, |b| {
        if let Ok(net) = bel::pgm::io::json::parse_augmented(&lossy(b), "m.json") {
            // What parses must also compile or be refused cleanly.
            let _ = bel::pgm::AugmentedJunctionTree::build(&net, &bel::quadrature::Rule::GaussHermite { n: 3 });
        }
    });
    let dbn = bel::dbn::json::write(&bel::dbn::builders::bat(1).unwrap(), None).unwrap();
    survive("dbn-json", &[dbn.into_bytes()], 1000, |b| {
        let _ = bel::dbn::json::parse(&lossy(b), "m.json");
    });
    let parents: Vec<String> = ["X", "Y"].iter().map(|s| s.to_string()).collect();
    let expressions = [b"sqrt((X - 3)^2 + Y^2) + atan2(Y, X) * exp(-X^2) / max(X, 1e-3)".to_vec()];
    survive("expression", &expressions, 2000, |b| {
        if let Ok(e) = bel::pgm::Expr::parse(&lossy(b), &parents) {
            let _ = e.eval(&[0.5, -1.5]);
        }
    });
}

#[test]
fn sequence_and_evidence_csv_and_mesh_readers_survive_mutations() {
    let dbn = bel::dbn::builders::bat(1).unwrap();
    let mut csv = String::new();
    let names: Vec<&str> = dbn.variables.iter().filter(|v| v.observed).map(|v| v.name.as_str()).collect();
    csv += &format!("sequence,{}\n", names.join(","));
    for t in 0..20 {
        csv += &format!("{},{}\n", t % 3, vec!["s0"; names.len()].join(","));
    }
    survive("sequences", &[csv.into_bytes()], 1500, |b| {
        let _ = bel::dbn::sequences::parse_sequences(&dbn, &lossy(b), "m.csv");
    });
    let crop = bel::pgm::io::json::parse_augmented(&text("data/bayesian-networks/clg/crop.json"), "crop.json").unwrap();
    let names = bel::pgm::io::cases::Vocabulary::of_augmented(&crop);
    let cases = b"Subsidize,Crop,Price,Buy\nyes,5.0,,\nno,,9.5,yes\n1,,,0\n\"no\",\"1e3\",,\n".to_vec();
    survive("evidence cases", &[cases], 1500, |b| {
        if let Ok(reader) = bel::pgm::io::cases::CaseReader::new(b, "m.csv", &names) {
            reader.for_each(drop);
        }
    });
    let ply = std::fs::read(root().join("data/registration/meshes/finger/finger0.ply")).unwrap();
    // The header and the first part of the body: the mutations then reach both.
    let ply = ply[..ply.len().min(6000)].to_vec();
    // Both binary byte orders too: a small mesh written whole, so mutations reach the body.
    let small =
        bel::geometry::off::parse("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n", "s.off").unwrap();
    let binary = [bel::geometry::ply::Encoding::BinaryLittleEndian, bel::geometry::ply::Encoding::BinaryBigEndian]
        .map(|e| bel::geometry::ply::to_bytes(&small, e));
    survive("ply", &[ply, binary[0].clone(), binary[1].clone()], 1000, |b| {
        let _ = bel::geometry::ply::parse(b, "m.ply");
    });
    let stl_ascii = b"solid t\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\nendsolid t\n".to_vec();
    survive("stl", &[bel::geometry::stl::to_bytes(&small), stl_ascii], 1500, |b| {
        let _ = bel::geometry::stl::parse(b, "m.stl");
    });
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1/1 2/2 4/4\n".to_vec();
    survive("obj", &[obj], 1500, |b| {
        let _ = bel::geometry::obj::parse(&lossy(b), "m.obj");
    });
    let off = b"OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n".to_vec();
    survive("off", &[off], 1500, |b| {
        let _ = bel::geometry::off::parse(&lossy(b), "m.off");
        let _ = bel::geometry::points::parse_csv::<2>(&lossy(b), "m.csv");
    });
}

#[test]
fn victoria_park_csv_readers_survive_mutations() {
    let dir = std::env::temp_dir().join(format!("bel-mutations-vp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = ["odometry.csv", "tree_detections.csv", "gps.csv", "laser_scans.csv"];
    // The first lines of each file, so a case reads in milliseconds.
    let heads: Vec<Vec<u8>> = files
        .iter()
        .map(|f| {
            let t = text(&format!("data/victoria-park/{f}"));
            t.lines().take(300).collect::<Vec<_>>().join("\n").into_bytes()
        })
        .collect();
    for (k, f) in files.iter().enumerate() {
        survive(&format!("victoria-{f}"), &heads[k..=k], 200, |b| {
            for (j, g) in files.iter().enumerate() {
                std::fs::write(dir.join(g), if j == k { b } else { &heads[j] }).unwrap();
            }
            if let Ok(ds) = bel::slam::victoria::load(&dir) {
                let _ = ds.validate();
            }
        });
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_hybrid_dbn_readers_survive_mutations() {
    let net = bel::dbn::builders::manoeuvring_target();
    let sequences = [b"Mode,Measured,Velocity\ncruise,0.5,\n,1.25,0.1\nbrake,,\n".to_vec()];
    survive("hybrid_sequences", &sequences, 300, |b| {
        let _ = bel::dbn::hybrid::sequences::parse(&net, b, "m.csv");
    });
    survive("hybrid_json", &bytes(&["data/bayesian-networks/dbn/two_tanks.json"]), 150, |b| {
        if let Ok(net) = bel::dbn::json::parse_hybrid(&lossy(b), "m.json") {
            let _ = net.unroll(2);
        }
    });
}
