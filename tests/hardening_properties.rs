//! Property-based probing (proptest): random mutations of a valid flight document never make
//! validation panic, never make the ingest path answer 5xx, and every refusal of a JSON body
//! names a JSON pointer that exists in the document (or its parent, for a missing field).

mod service_support;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use serde_json::{Value, json};
use service_support::{TestServer, flight};

const INSTALLATION: &str = "hansa-rmk-top30";

/// Every pointer of `value` (its nodes), root first.
fn pointers(value: &Value, at: String, out: &mut Vec<String>) {
    out.push(at.clone());
    match value {
        Value::Object(map) => {
            for (k, v) in map {
                pointers(
                    v,
                    format!("{at}/{}", k.replace('~', "~0").replace('/', "~1")),
                    out,
                );
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                pointers(v, format!("{at}/{i}"), out);
            }
        }
        _ => {}
    }
}

/// Values a hostile or broken client sends.
fn nasty_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|n| json!(n)),
        any::<f64>()
            .prop_filter("JSON numbers are finite", |f| f.is_finite())
            .prop_map(|f| json!(f)),
        prop::sample::select(vec![
            1e300,
            -1e300,
            1e-300,
            0.0,
            -0.0,
            1e200,
            f64::MAX,
            f64::MIN_POSITIVE
        ])
        .prop_map(|f| json!(f)),
        prop::sample::select(vec![
            "",
            ".",
            "..",
            "-",
            "2026-1-5",
            "+12026-01-01",
            "0000-01-01",
            " 2016-06-22",
            "dgcal.flight/1",
            "gon",
            "deg",
            "rad",
            "control",
            "check",
            "estimate",
            "ebner12",
            "brown",
            "\u{0}",
            "a/b",
            "💥",
        ])
        .prop_map(|s| json!(s)),
        "[a-z0-9._-]{0,200}".prop_map(Value::String),
        Just(json!([])),
        Just(json!({})),
        Just(json!([1, 2, 3])),
        Just(json!([[1, 2], [3]])),
        Just(json!({"unknown": 1})),
    ]
}

#[derive(Debug, Clone)]
enum Mutation {
    Replace(usize, Value),
    Remove(usize),
    AddKey(usize, String, Value),
    Duplicate(usize),
    WrapInArray(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (any::<usize>(), nasty_value()).prop_map(|(i, v)| Mutation::Replace(i, v)),
        2 => any::<usize>().prop_map(Mutation::Remove),
        1 => (any::<usize>(), "[a-z_]{1,12}", nasty_value()).prop_map(|(i, k, v)| Mutation::AddKey(i, k, v)),
        1 => any::<usize>().prop_map(Mutation::Duplicate),
        1 => any::<usize>().prop_map(Mutation::WrapInArray),
    ]
}

fn apply(doc: &mut Value, m: &Mutation) {
    let mut all = Vec::new();
    pointers(doc, String::new(), &mut all);
    let pick = |i: usize| all[i % all.len()].clone();
    match m {
        Mutation::Replace(i, v) => {
            if let Some(node) = doc.pointer_mut(&pick(*i)) {
                *node = v.clone();
            }
        }
        Mutation::Remove(i) => {
            let p = pick(*i);
            if let Some((parent, key)) = p.rsplit_once('/')
                && let Some(node) = doc.pointer_mut(parent)
            {
                match node {
                    Value::Object(map) => {
                        map.remove(&key.replace("~1", "/").replace("~0", "~"));
                    }
                    Value::Array(items) => {
                        if let Ok(k) = key.parse::<usize>()
                            && k < items.len()
                        {
                            items.remove(k);
                        }
                    }
                    _ => {}
                }
            }
        }
        Mutation::AddKey(i, k, v) => {
            if let Some(Value::Object(map)) = doc.pointer_mut(&pick(*i)) {
                map.insert(k.clone(), v.clone());
            }
        }
        Mutation::Duplicate(i) => {
            let p = pick(*i);
            if let Some((parent, _)) = p.rsplit_once('/')
                && let Some(node) = doc.pointer(&p).cloned()
                && let Some(Value::Array(items)) = doc.pointer_mut(parent)
            {
                items.push(node);
            }
        }
        Mutation::WrapInArray(i) => {
            if let Some(node) = doc.pointer_mut(&pick(*i)) {
                *node = Value::Array(vec![node.take()]);
            }
        }
    }
}

/// Whether `pointer` names a node of `doc` or a field of one (a missing or unknown key).
fn resolves(doc: &Value, pointer: &str) -> bool {
    if doc.pointer(pointer).is_some() {
        return true;
    }
    pointer
        .rsplit_once('/')
        .is_some_and(|(parent, _)| doc.pointer(parent).is_some())
}

fn mutated() -> impl Strategy<Value = Value> {
    prop::collection::vec(mutation(), 1..4).prop_map(|ms| {
        let mut doc = flight(INSTALLATION, "f1", "2016-06-22");
        for m in &ms {
            apply(&mut doc, m);
        }
        doc
    })
}

#[test]
fn mutated_documents_never_panic_and_every_refusal_names_a_resolvable_pointer() {
    let defaults = dgcal::settings::Settings::defaults()
        .defaults
        .flight_defaults();
    let mut runner = TestRunner::new(Config {
        cases: 512,
        ..Config::default()
    });
    runner
        .run(&mutated(), |doc| {
            let bytes = serde_json::to_vec(&doc).unwrap();
            let outcome =
                std::panic::catch_unwind(|| dgcal::flight::parse_flight(&bytes, &defaults));
            let Ok(outcome) = outcome else {
                return Err(TestCaseError::fail(format!("validation panicked on {doc}")));
            };
            if let Err(e) = outcome {
                prop_assert!(
                    e.pointer().is_empty() || e.pointer().starts_with('/'),
                    "not a JSON pointer: {:?} ({e})",
                    e.pointer()
                );
                prop_assert!(
                    resolves(&doc, e.pointer()),
                    "{:?} not in the document ({e})",
                    e.pointer()
                );
                prop_assert!(!e.message().trim().is_empty());
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn mutated_posts_never_get_a_5xx_and_every_422_names_a_pointer() {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let server = runtime.block_on(TestServer::start(|s| s.start_workers = false));
    let mut runner = TestRunner::new(Config {
        cases: 96,
        ..Config::default()
    });
    let counter = std::sync::atomic::AtomicUsize::new(0);
    runner
        .run(&mutated(), |mut doc| {
            // A fresh flight id keeps accepted documents from conflicting with each other,
            // unless the mutation replaced it.
            let n = counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if doc.get("flight_id") == Some(&json!("f1")) {
                doc["flight_id"] = json!(format!("p{n}"));
            }
            let body = serde_json::to_vec(&doc).unwrap();
            let (status, problem) = runtime.block_on(server.post_raw(
                &format!("/v1/installations/{INSTALLATION}/flights"),
                body,
                None,
            ));
            prop_assert!(status < 500, "{status} for {doc}: {problem}");
            if status == 422 {
                let pointer = problem["pointer"].as_str();
                prop_assert!(pointer.is_some(), "422 without a pointer: {problem}");
                prop_assert!(resolves(&doc, pointer.unwrap_or("")), "{problem} for {doc}");
            } else {
                prop_assert!(
                    matches!(status, 200 | 202 | 403 | 409),
                    "{status}: {problem}"
                );
            }
            Ok(())
        })
        .unwrap();
    runtime.block_on(server.stop());
}
