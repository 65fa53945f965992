#![no_main]
// edit_log: see troupe::fuzzing::TARGETS. The review it replays into is a small synth scene run
// through the pipeline: made before fuzzing starts, or the first input would count as a hang.
libfuzzer_sys::fuzz_target!(
    init: {
        troupe::fuzzing::seeds::review_fixture().expect("the review fixture");
    },
    |data: &[u8]| troupe::fuzzing::fuzz_one("edit_log", data)
);
