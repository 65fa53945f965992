#![no_main]
// skeletons_csv: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("skeletons_csv", data));
