//! # switchpush-testkit
//!
//! What the fuzz tests of every crate share (issue 11, "Fuzzing and soak"):
//!
//! - [`json_input`]: JSON documents for a parser that takes JSON: valid
//!   examples mutated (a value replaced by any JSON value, a key dropped or
//!   added, an array grown) and, sometimes, bytes that are not JSON at all.
//! - [`bytes_input`]: bytes for a binary decoder: valid encodings mutated
//!   (bytes flipped, cut, spliced, repeated) or random bytes.
//! - [`Meter`]: a global allocator that counts bytes, so a test asserts that
//!   one input never makes the code under test allocate past a bound.
//! - [`cases`]: the number of cases per target, `SWITCHPUSH_FUZZ_CASES` or
//!   a default small enough for CI.
//!
//! A test binary installs the meter with `#[global_allocator] static A:
//! Meter = Meter;` and measures a call with [`Meter::peak_during`].
//!
//! And what the tests that run against PostgreSQL share: [`postgres`]
//! makes each of them a fresh database on the server
//! `SWITCHPUSH_TEST_POSTGRES_URL` names (`scripts/with-postgres`).

pub mod postgres;

use proptest::prelude::*;
use serde_json::{Map, Value, json};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Cases per fuzz target: `SWITCHPUSH_FUZZ_CASES` when set (the longer run
/// of BENCHMARKS.md), else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("SWITCHPUSH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(default)
}

/// A proptest configuration of [`cases`] cases, deterministic for a seed
/// (`SWITCHPUSH_FUZZ_SEED`, default 1, so a CI failure reproduces), no
/// failure files written.
pub fn config(default_cases: u32) -> ProptestConfig {
    let seed = std::env::var("SWITCHPUSH_FUZZ_SEED")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(1);
    ProptestConfig {
        cases: cases(default_cases),
        failure_persistence: None,
        rng_algorithm: proptest::test_runner::RngAlgorithm::ChaCha,
        rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
        ..ProptestConfig::default()
    }
}

/// Numbers that break parsers and validators: signs, zero, huge, tiny,
/// integers past 2^53 and u32, fractions where integers belong.
fn nasty_number() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!(0)),
        Just(json!(-1)),
        Just(json!(1)),
        Just(json!(-0.0)),
        Just(json!(1e308)),
        Just(json!(-1e308)),
        Just(json!(1e-308)),
        Just(json!(4294967295u64)),
        Just(json!(4294967296u64)),
        Just(json!(18446744073709551615u64)),
        Just(json!(-9223372036854775808i64)),
        Just(json!(0.5)),
        Just(json!(1000000000)),
        any::<i64>().prop_map(|v| json!(v)),
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| json!(v)),
        (-1.0f64..1.0).prop_map(|v| json!(v)),
    ]
}

/// Strings that break parsers: empty, long, control characters, non-ASCII,
/// names of enum values, numbers as strings.
fn nasty_string() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!("")),
        Just(json!(" ")),
        Just(json!("NaN")),
        Just(json!("inf")),
        Just(json!("-1")),
        Just(json!("T")),
        Just(json!("production")),
        Just(json!("TASK_KIND_TRAIN")),
        Just(json!("greedy")),
        Just(json!("fixed:99")),
        Just(json!("\u{0}\u{7f}\n")),
        Just(json!("é∆😀")),
        (1usize..5000).prop_map(|n| json!("x".repeat(n))),
        "[a-zA-Z0-9_:.,-]{0,40}".prop_map(|s| json!(s)),
    ]
}

/// Any JSON value, nested a little.
pub fn any_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        nasty_number(),
        nasty_string(),
    ];
    leaf.prop_recursive(3, 24, 6, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            proptest::collection::vec(("[a-z_]{1,12}", inner), 0..6)
                .prop_map(|kv| Value::Object(kv.into_iter().collect::<Map<_, _>>())),
        ]
    })
}

/// One edit of a JSON document, applied at the `pick`-th node (in a
/// depth-first walk, modulo the node count).
#[derive(Debug, Clone)]
pub enum Edit {
    /// The node becomes this value.
    Replace(Value),
    /// An object node loses one key (the `n`-th).
    DropKey(usize),
    /// An object node gains a key.
    AddKey(String, Value),
    /// An array node repeats its first element `n` times more.
    Grow(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => any_json().prop_map(Edit::Replace),
        2 => any::<usize>().prop_map(Edit::DropKey),
        1 => ("[a-z_]{1,16}", any_json()).prop_map(|(k, v)| Edit::AddKey(k, v)),
        1 => (1usize..2000).prop_map(Edit::Grow),
    ]
}

fn count(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count).sum(),
        Value::Object(m) => m.values().map(count).sum(),
        _ => 0,
    }
}

/// Applies `e` at the node numbered `target` (depth-first, the root 0);
/// returns whether it was applied.
fn apply_at(v: &mut Value, target: &mut usize, e: &Edit) -> bool {
    if *target == 0 {
        match (e, &mut *v) {
            (Edit::Replace(x), _) => *v = x.clone(),
            (Edit::DropKey(n), Value::Object(m)) if !m.is_empty() => {
                let key = m.keys().nth(n % m.len()).cloned().unwrap_or_default();
                m.remove(&key);
            }
            (Edit::AddKey(k, x), Value::Object(m)) => {
                m.insert(k.clone(), x.clone());
            }
            (Edit::Grow(n), Value::Array(a)) if !a.is_empty() => {
                let first = a[0].clone();
                a.extend(std::iter::repeat_n(first, *n));
            }
            // An edit that does not fit the node replaces it by null.
            _ => *v = Value::Null,
        }
        return true;
    }
    *target -= 1;
    match v {
        Value::Array(a) => a.iter_mut().any(|x| apply_at(x, target, e)),
        Value::Object(m) => m.values_mut().any(|x| apply_at(x, target, e)),
        _ => false,
    }
}

/// `doc` with the edits applied, each at a node picked by its number.
pub fn mutate(doc: &Value, edits: &[(usize, Edit)]) -> Value {
    let mut d = doc.clone();
    for (pick, e) in edits {
        let mut target = pick % count(&d);
        apply_at(&mut d, &mut target, e);
    }
    d
}

/// Text for a JSON parser: mostly one of `examples` with 1 to 4 edits
/// ([`mutate`]), sometimes any JSON value, sometimes an example cut short
/// or bytes that are not JSON.
pub fn json_input(examples: Vec<Value>) -> impl Strategy<Value = String> {
    assert!(!examples.is_empty(), "json_input needs an example");
    let n = examples.len();
    let ex = examples.clone();
    let mutated = (0..n, proptest::collection::vec((any::<usize>(), edit()), 1..5))
        .prop_map(move |(i, edits)| mutate(&ex[i], &edits).to_string());
    let ex = examples;
    let cut = (0..n, any::<prop::sample::Index>()).prop_map(move |(i, at)| {
        let s = ex[i].to_string();
        let mut end = at.index(s.len().max(1));
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        s[..end].to_string()
    });
    prop_oneof![
        8 => mutated,
        2 => any_json().prop_map(|v| v.to_string()),
        1 => cut,
        1 => proptest::collection::vec(any::<u8>(), 0..200).prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
}

/// Bytes for a binary decoder: mostly one of `examples` with bytes flipped,
/// cut, duplicated or spliced; sometimes random bytes.
pub fn bytes_input(examples: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    assert!(!examples.is_empty(), "bytes_input needs an example");
    let n = examples.len();
    let ex = examples;
    let mutated = (
        0..n,
        proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..4), 1..6),
    )
        .prop_map(move |(i, ops)| {
            let mut b = ex[i].clone();
            for (at, byte, op) in ops {
                if b.is_empty() {
                    b.push(byte);
                    continue;
                }
                let k = at.index(b.len());
                match op {
                    0 => b[k] = byte,
                    1 => b.truncate(k),
                    2 => {
                        let tail = b[k..].to_vec();
                        b.extend(tail);
                    }
                    _ => b.insert(k, byte),
                }
            }
            b
        });
    prop_oneof![
        4 => mutated,
        1 => proptest::collection::vec(any::<u8>(), 0..300),
    ]
}

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// One measurement at a time: the counts are process-wide.
static MEASURING: Mutex<()> = Mutex::new(());

/// A global allocator over the system's that counts the bytes in use and
/// their peak.
pub struct Meter;

// SAFETY: every call is forwarded unchanged to `System`; the counters are
// atomics and never affect the allocation.
unsafe impl GlobalAlloc for Meter {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `System.alloc`, with the caller's layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as `System.realloc`, with the caller's arguments.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                let now = CURRENT.fetch_add(new_size - layout.size(), Ordering::Relaxed) + new_size - layout.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

impl Meter {
    /// Runs `f` and returns its value with the most bytes that were in use
    /// at once during it, beyond those in use when it started (with the
    /// [`Meter`] installed; 0 without). Measurements run one at a time.
    pub fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
        let _one = MEASURING.lock().unwrap_or_else(|e| e.into_inner());
        let base = CURRENT.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let v = f();
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
        (v, peak)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutate_replaces_the_picked_node() {
        let doc = json!({"a": 1, "b": [2, 3]});
        // Nodes: 0 root, 1 a, 2 b, 3 b[0], 4 b[1] (keys in sorted order).
        let d = mutate(&doc, &[(3, Edit::Replace(json!("x")))]);
        assert_eq!(d, json!({"a": 1, "b": ["x", 3]}));
        let d = mutate(&doc, &[(0, Edit::DropKey(0))]);
        assert_eq!(d, json!({"b": [2, 3]}));
        let d = mutate(&doc, &[(2, Edit::Grow(2))]);
        assert_eq!(d, json!({"a": 1, "b": [2, 3, 2, 2]}));
        // A pick past the end wraps around.
        let d = mutate(&doc, &[(6, Edit::Replace(json!(null)))]);
        assert_eq!(d, json!({"a": null, "b": [2, 3]}));
    }
}
