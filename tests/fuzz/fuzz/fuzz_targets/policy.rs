#![no_main]
//! cargo-fuzz target `policy`: see `hestia_fuzz::TARGETS`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(
    init: {
        // tract can panic on a malformed model; the loader catches that (catch_unwind)
        // and refuses the model. libFuzzer's hook would abort on the caught panic, so
        // the default hook is put back: a panic that escapes still aborts the run.
        let _ = std::panic::take_hook();
    },
    |data: &[u8]| {
        let run = hestia_fuzz::target("policy").expect("a target").run;
        run(data);
    }
);
