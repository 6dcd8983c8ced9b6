#![no_main]
//! Fuzz target: dsc (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = bel_host::pgm::io::dsc::parse(&text, "f.dsc");
});
