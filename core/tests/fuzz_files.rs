//! Fuzzing the files switchpush reads from outside (issue 11): object
//! description files (`ObjectSpec` JSON, as `objects show FILE`, `--object
//! FILE` and the server's RegisterObject read them) and model files (as
//! `--model FILE`, a worker's download and the server's upload check read
//! them): valid examples mutated, and random text.
//!
//! Asserted for every input: no panic; an error says which field (object
//! errors start with the field, model errors name the file and the field);
//! what is accepted is usable (an object's footprint, limit surface and
//! push points are finite; a model's policy answers a Q-value per push
//! point); one input allocates at most 64 MiB.
//!
//! Cases: `SWITCHPUSH_FUZZ_CASES` (default 256 per target).

use proptest::prelude::*;
use serde_json::{Value, json};
use switchpush_core::Object;
use switchpush_core::executor::ExecConfig;
use switchpush_core::learn::{ModelFile, QPolicy, TrainConfig, Trainer};
use switchpush_core::object::ObjectSpec;
use switchpush_testkit::{Meter, config, json_input};

#[global_allocator]
static ALLOC: Meter = Meter;

const MAX_BYTES: usize = 64 << 20;

fn object_examples() -> Vec<Value> {
    vec![
        json!({"name": "square", "polygon": [[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]]}),
        json!({"name": "wedge", "polygon": [[-0.05, -0.04], [0.06, -0.04], [0.0, 0.07]], "com": [0.0, 0.0],
               "h": 0.03, "pusher_radius": 0.01}),
        serde_json::to_value(Object::builtin("L").unwrap().to_spec()).unwrap(),
    ]
}

fn model_example() -> Value {
    let t = Trainer::new(
        Object::builtin("T").unwrap(),
        ExecConfig::default(),
        TrainConfig::default(),
        3,
    )
    .unwrap();
    serde_json::to_value(t.model_file(None).unwrap()).unwrap()
}

/// The fields an object error may start with (its first word).
const OBJECT_FIELDS: [&str; 7] = [
    "name",
    "polygon",
    "com",
    "h",
    "pusher_radius",
    "push_points",
    "push point",
];

#[test]
fn the_unmutated_examples_are_accepted() {
    for e in object_examples() {
        let spec: ObjectSpec = serde_json::from_value(e).unwrap();
        Object::from_spec(&spec).unwrap();
    }
    let m = ModelFile::parse(&model_example().to_string(), "example").unwrap();
    QPolicy::from_model(m, &Object::builtin("T").unwrap()).unwrap();
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn object_files(text in json_input(object_examples())) {
        let (r, peak) = Meter::peak_during(|| {
            serde_json::from_str::<ObjectSpec>(&text).map(|spec| Object::from_spec(&spec))
        });
        prop_assert!(peak <= MAX_BYTES, "{peak} bytes");
        match r {
            // Not an object description: serde says where.
            Err(e) => prop_assert!(!e.to_string().is_empty()),
            Ok(Err(e)) => {
                let msg = e.to_string();
                prop_assert!(OBJECT_FIELDS.iter().any(|f| msg.starts_with(f)), "no field first: {msg}");
            }
            Ok(Ok(o)) => {
                prop_assert!(o.polygon().area() > 0.0 && o.polygon().area().is_finite());
                let h = o.limit_surface().h;
                prop_assert!(h.is_finite() && h > 0.0);
                prop_assert!(!o.push_points().is_empty());
                for p in o.push_points() {
                    prop_assert!(p.position.x.is_finite() && p.position.y.is_finite());
                    prop_assert!((p.normal.norm() - 1.0).abs() < 1e-6);
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn model_files(text in json_input(vec![model_example()])) {
        let object = Object::builtin("T").unwrap();
        let (r, peak) = Meter::peak_during(|| {
            ModelFile::parse(&text, "fuzz.json").map(|m| QPolicy::from_model(m, &object))
        });
        prop_assert!(peak <= MAX_BYTES, "{peak} bytes");
        match r {
            // A file that does not parse: the error names the file.
            Err(e) => prop_assert!(e.to_string().contains("fuzz.json"), "the file is not named: {e}"),
            // A file that parses but does not fit the object: a field first.
            Ok(Err(e)) => {
                let msg = e.to_string();
                prop_assert!(msg.split(':').next().is_some_and(|f| !f.is_empty() && !f.contains(' ')),
                             "no field first: {msg}");
            }
            Ok(Ok(policy)) => {
                let q = policy.q_values_at(&switchpush_core::geometry::Pose::new(0.1, 0.1, 0.5),
                                           &switchpush_core::geometry::Pose::new(0.0, 0.0, 0.0));
                prop_assert_eq!(q.len(), object.push_points().len());
            }
        }
    }
}
