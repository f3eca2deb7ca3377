#![no_main]
//! cargo-fuzz target `mavlink`: see `hestia_fuzz::TARGETS`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(
    init: hestia_fuzz::init(),
    |data: &[u8]| {
        let run = hestia_fuzz::target("mavlink").expect("a target").run;
        run(data);
    }
);
