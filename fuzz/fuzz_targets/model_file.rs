//! A model file: text → ModelFile → the policy for T. Never panics; an
//! accepted model answers one Q-value per push point; an error names the
//! file.
#![no_main]
use libfuzzer_sys::fuzz_target;
use switchpush_core::Object;
use switchpush_core::geometry::Pose;
use switchpush_core::learn::{ModelFile, QPolicy};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let object = Object::builtin("T").expect("T");
    match ModelFile::parse(text, "fuzz.json").map(|m| QPolicy::from_model(m, &object)) {
        Ok(Ok(p)) => assert_eq!(
            p.q_values_at(&Pose::new(0.1, 0.1, 0.5), &Pose::new(0.0, 0.0, 0.0)).len(),
            object.push_points().len()
        ),
        Ok(Err(e)) => assert!(!e.to_string().is_empty()),
        Err(e) => assert!(e.to_string().contains("fuzz.json"), "{e}"),
    }
});
