#![no_main]
//! Fuzz target: victoria (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    // The four files of the layout, separated by form feeds.
    let mut parts = text.split('\u{c}');
    let mut next = || parts.next().unwrap_or("");
    let files = bel_host::slam::victoria::Files { odometry: next(), laser_scans: next(), tree_detections: next(), gps: next() };
    if let Ok(ds) = bel_host::slam::victoria::parse(&files, "f", bel_host::slam::victoria::VEHICLE) {
        let _ = ds.validate();
    }
});
