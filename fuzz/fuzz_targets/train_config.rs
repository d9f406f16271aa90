//! A training task's config_json, as the server checks it at submit and
//! the worker again: never panics; an error starts with the field.
#![no_main]
use libfuzzer_sys::fuzz_target;
use switchpush_core::learn::TrainConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Err(e) = TrainConfig::from_task_json(text, "train.config_json") {
        assert!(e.starts_with("train.config_json"), "{e}");
    }
});
