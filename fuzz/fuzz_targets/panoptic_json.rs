#![no_main]
// panoptic_json: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("panoptic_json", data));
