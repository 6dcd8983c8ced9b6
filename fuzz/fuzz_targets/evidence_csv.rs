#![no_main]
//! Fuzz target: evidence_csv (see fuzz/README.md): `bel infer --evidence-file` cases against
//! the vocabulary of a CLG network with softmax and nonlinear nodes (crop.json).

use libfuzzer_sys::fuzz_target;

use bel_host::pgm::io::cases::{CaseReader, Vocabulary};

fuzz_target!(|data: &[u8]| {
    thread_local! {
        static CROP: Vocabulary = Vocabulary::of_augmented(
            &bel_host::pgm::io::json::parse_augmented(
                include_str!("../../data/bayesian-networks/clg/crop.json"),
                "crop.json",
            )
            .unwrap(),
        );
    }
    CROP.with(|names| {
        if let Ok(reader) = CaseReader::new(data, "f.csv", names) {
            for case in reader {
                let _ = case;
            }
        }
    });
});
