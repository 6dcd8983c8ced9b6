#![no_main]
//! Fuzz target: uai (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(net) = bel_host::pgm::io::uai::parse_model(&text, "f.uai") {
        let _ = net.junction_tree();
    }
    let _ = bel_host::pgm::io::uai::parse_evidence(&text, "f.evid");
});
