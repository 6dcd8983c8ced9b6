#![no_main]
//! Fuzz target: hugin (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = bel_host::pgm::hugin::parse(&text, "f.net");
    let _ = bel_host::pgm::clg::hugin::parse(&text, "f.net");
});
