#![no_main]
//! Fuzz target: expression (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let parents = ["X".to_string(), "Y".to_string()];
    if let Ok(e) = bel_host::pgm::Expr::parse(&text, &parents) {
        let _ = e.eval(&[0.5, -1.5]);
    }
});
