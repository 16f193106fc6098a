//! Checks on recordings shared by the end-to-end tests (included with `#[path]`).

use std::collections::HashMap;

/// Checks every message of the recording `bytes` against the JSON schema its channel
/// declares, and returns the topics seen. cfbridge's own schemas are strict (every field
/// required, no others), so a field added to a message and not to its schema fails here.
pub fn assert_messages_match_their_schemas(bytes: &[u8]) -> Vec<String> {
    let mut validators = HashMap::new();
    for m in mcap::MessageStream::new(bytes).expect("an MCAP file") {
        let m = m.expect("a readable message");
        let v = validators
            .entry(m.channel.topic.clone())
            .or_insert_with(|| {
                let schema = m.channel.schema.as_ref().expect("a schema");
                assert_eq!(schema.encoding, "jsonschema", "{}", m.channel.topic);
                let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
                jsonschema::validator_for(&s).expect("a valid JSON schema")
            });
        let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if let Err(e) = v.validate(&msg) {
            panic!(
                "{} does not match its schema: {e}\n{}",
                m.channel.topic,
                String::from_utf8_lossy(&m.data)
            );
        }
    }
    let mut topics: Vec<String> = validators.into_keys().collect();
    topics.sort();
    topics
}
