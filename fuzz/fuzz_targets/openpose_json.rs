#![no_main]
// openpose_json: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("openpose_json", data));
