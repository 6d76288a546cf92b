//! Fuzzing the WebSocket message parser: random text, random JSON and mutated valid
//! messages never panic it, and every refusal is one line a page can show.
//! Bounded case counts keep each property to a few seconds in CI.

use astrodog_server::protocol::parse;
use proptest::prelude::*;
use serde_json::{json, Value};

/// Messages a page sends.
const VALID: [&str; 10] = [
    r#"{"type":"start","scenario":"pitch","policy":"policy/pitch","initial_attitude_deg":[0,-90,0],"target_attitude_deg":[0,0,0],"speed":1.5,"paused":true}"#,
    r#"{"type":"start","scenario":"cat_righting"}"#,
    r#"{"type":"restart"}"#,
    r#"{"type":"pause"}"#,
    r#"{"type":"play"}"#,
    r#"{"type":"step","frames":10}"#,
    r#"{"type":"step"}"#,
    r#"{"type":"speed","value":0.25}"#,
    r#"{"type":"stop"}"#,
    r#"{"type":"ping"}"#,
];

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        any::<usize>().prop_map(Edit::Truncate),
        (
            any::<usize>(),
            prop_oneof![
                proptest::collection::vec(any::<u8>(), 1..8),
                prop::sample::select(vec![
                    b"\\n".to_vec(),
                    b"\n".to_vec(),
                    b"1e999".to_vec(),
                    b"-0".to_vec(),
                    b"null".to_vec(),
                    b"\"x\":1,".to_vec(),
                    b"{".to_vec(),
                    b"[".to_vec(),
                    b"\\u0000".to_vec(),
                    "\u{2028}é".as_bytes().to_vec(),
                ]),
            ]
        )
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..8).prop_map(|(i, n)| Edit::Delete(i, n)),
    ]
}

fn apply(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = b.len();
        match e {
            Edit::Flip(i, x) if n > 0 => b[i % n] ^= x | 1,
            Edit::Truncate(i) => b.truncate(i % (n + 1)),
            Edit::Insert(i, s) => {
                let at = i % (n + 1);
                b.splice(at..at, s.iter().copied());
            }
            Edit::Delete(i, k) if n > 0 => {
                let at = i % n;
                b.drain(at..(at + k).min(n));
            }
            _ => {}
        }
    }
    b
}

/// Random JSON, objects often typed as a message.
fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        any::<f64>().prop_map(|f| json!(f)),
        ".{0,12}".prop_map(Value::from),
    ];
    leaf.prop_recursive(3, 24, 6, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::from),
            proptest::collection::btree_map(
                prop_oneof![
                    Just("type".to_string()),
                    Just("scenario".to_string()),
                    Just("frames".to_string()),
                    Just("value".to_string()),
                    ".{0,6}",
                ],
                inner,
                0..6
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

fn message_type() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "start", "restart", "pause", "play", "step", "speed", "stop", "ping", "fly",
        ])
        .prop_map(String::from),
        ".{0,8}",
    ]
}

/// The parser's promise on any input.
fn check(text: &str) -> Result<(), TestCaseError> {
    if let Err(e) = parse(text) {
        prop_assert!(!e.message.is_empty());
        prop_assert!(
            !e.message.contains('\n') && !e.message.contains('\r'),
            "not one line: {:?}",
            e.message
        );
    }
    Ok(())
}

/// `n` cases a property, no regression files (the failing input is printed instead).
fn cases(n: u32) -> ProptestConfig {
    ProptestConfig {
        cases: n,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(cases(512))]

    #[test]
    fn random_text_never_panics_the_parser(text in ".{0,200}") {
        check(&text)?;
    }

    #[test]
    fn mutated_messages_never_panic_the_parser(
        which in 0..VALID.len(),
        edits in proptest::collection::vec(edit(), 1..6),
    ) {
        let bytes = apply(VALID[which].as_bytes().to_vec(), &edits);
        check(&String::from_utf8_lossy(&bytes))?;
    }

    #[test]
    fn random_json_messages_never_panic_the_parser(
        ty in message_type(),
        body in json_value(),
    ) {
        let mut v = body;
        if let Value::Object(m) = &mut v {
            m.insert("type".into(), Value::from(ty));
        }
        check(&v.to_string())?;
    }
}
