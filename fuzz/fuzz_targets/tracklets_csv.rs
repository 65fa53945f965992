#![no_main]
// tracklets_csv: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("tracklets_csv", data));
