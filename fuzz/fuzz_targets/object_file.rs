//! An object description file: JSON → ObjectSpec → Object. Never panics;
//! an accepted object has a finite, positive footprint and h.
#![no_main]
use libfuzzer_sys::fuzz_target;
use switchpush_core::{Object, ObjectSpec};

fuzz_target!(|data: &[u8]| {
    let Ok(spec) = serde_json::from_slice::<ObjectSpec>(data) else { return };
    match Object::from_spec(&spec) {
        Ok(o) => {
            let area = o.polygon().area();
            assert!(area.is_finite() && area > 0.0);
            assert!(o.limit_surface().h.is_finite() && o.limit_surface().h > 0.0);
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
});
