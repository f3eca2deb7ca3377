#![no_main]
//! cargo-fuzz target `mesh_off`: see `hestia_fuzz::TARGETS`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(
    init: hestia_fuzz::init(),
    |data: &[u8]| {
        let run = hestia_fuzz::target("mesh_off").expect("a target").run;
        run(data);
    }
);
