#![no_main]
// sync_json: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("sync_json", data));
