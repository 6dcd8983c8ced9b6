#![no_main]
//! Fuzz target: meshes (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = bel_geometry::ply::parse(data, "f.ply");
    let _ = bel_geometry::obj::parse(&text, "f.obj");
    let _ = bel_geometry::off::parse(&text, "f.off");
    let _ = bel_geometry::stl::parse(data, "f.stl");
    let _ = bel_geometry::points::parse_csv::<3>(&text, "f.csv");
});
