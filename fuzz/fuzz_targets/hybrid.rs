#![no_main]
//! Fuzz target: hybrid (see fuzz/README.md): bel's hybrid DBN JSON (then unrolled two slices and
//! filtered exactly over two empty slices) when the input starts with `{`, else the hybrid
//! observations CSV against the manoeuvring target.

use bel_host::dbn::hybrid::{HistoryFilter, HybridSlice, HybridTracker};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.first() == Some(&b'{') {
        let text = String::from_utf8_lossy(data);
        if let Ok(net) = bel_host::dbn::json::parse_hybrid(&text, "f.json") {
            let _ = net.unroll(2);
            if let Ok(mut f) = HistoryFilter::new(&net, 64) {
                let empty = HybridSlice {
                    discrete: vec![None; net.discrete.variables.len()],
                    continuous: vec![None; net.continuous.len()],
                };
                let _ = f.step(&empty).and_then(|_| f.step(&empty));
            }
        }
    } else {
        thread_local! { static NET: bel_host::dbn::hybrid::HybridDbn = bel_host::dbn::builders::manoeuvring_target(); }
        NET.with(|net| {
            let _ = bel_host::dbn::hybrid::sequences::parse(net, data, "f.csv");
        });
    }
});
