#![no_main]
//! Fuzz target: sequences (see fuzz/README.md).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    thread_local! { static BAT: bel_host::dbn::Dbn = bel_host::dbn::builders::bat(1).unwrap(); }
    BAT.with(|dbn| {
        let _ = bel_host::dbn::sequences::parse_sequences(dbn, &text, "f.csv");
    });
});
