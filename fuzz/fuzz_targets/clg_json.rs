#![no_main]
//! Fuzz target: clg_json (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(net) = bel_host::pgm::io::json::parse_augmented(&text, "f.json") {
        let _ = bel_host::pgm::AugmentedJunctionTree::build(&net, &bel_host::quadrature::Rule::GaussHermite { n: 3 });
    }
});
