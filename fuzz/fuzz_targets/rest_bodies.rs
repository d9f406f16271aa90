//! Every REST request body, parsed as the server parses it and run through
//! its service layer on a real SQLite store: the first byte picks the body
//! (RegisterObject, SubmitTask, PlanRequest, SetAlias). Never panics; an
//! error is the client's (never INTERNAL) and names a field.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;
use switchpush_server::api::Api;
use switchpush_server::rest::parse_body;
use switchpush_server::types::*;
use switchpush_server::{ApiError, Store, StoreOptions};

struct Fx {
    rt: tokio::runtime::Runtime,
    api: Api,
    _dir: tempfile::TempDir,
}

fn fx() -> &'static Fx {
    static F: OnceLock<Fx> = OnceLock::new();
    F.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let store = rt
            .block_on(Store::open(&dir.path().join("fuzz.db"), StoreOptions::default()))
            .unwrap();
        Fx { rt, api: Api::new(store, 30), _dir: dir }
    })
}

fn check<T>(r: Result<T, ApiError>) {
    if let Err(e) = r {
        assert!(e.code != tonic::Code::Internal && e.code != tonic::Code::Unknown, "{:?} {}", e.code, e.message);
        assert!(!e.field.is_empty(), "{}", e.message);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, body)) = data.split_first() else { return };
    let f = fx();
    match pick % 4 {
        0 => match parse_body::<RegisterObject>(body) {
            Ok(r) => check(f.rt.block_on(f.api.register_object(&r))),
            Err(e) => check(Err::<(), _>(e)),
        },
        1 => match parse_body::<SubmitTask>(body) {
            Ok(r) => check(f.rt.block_on(f.api.submit_task(&r))),
            Err(e) => check(Err::<(), _>(e)),
        },
        2 => match parse_body::<PlanRequest>(body) {
            Ok(r) => check(f.rt.block_on(f.api.plan(&r))),
            Err(e) => check(Err::<(), _>(e)),
        },
        _ => match parse_body::<SetAlias>(body) {
            Ok(r) => check(f.rt.block_on(f.api.set_alias("0", &r.alias))),
            Err(e) => check(Err::<(), _>(e)),
        },
    }
});
