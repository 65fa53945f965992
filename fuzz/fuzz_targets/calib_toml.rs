#![no_main]
// calib_toml: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("calib_toml", data));
