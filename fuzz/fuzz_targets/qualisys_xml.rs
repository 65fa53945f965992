#![no_main]
// qualisys_xml: see troupe::fuzzing::TARGETS
libfuzzer_sys::fuzz_target!(|data: &[u8]| troupe::fuzzing::fuzz_one("qualisys_xml", data));
