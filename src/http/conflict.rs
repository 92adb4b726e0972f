//! The 409 of a changed document: which top-level fields differ from the stored one, beside
//! the digests, and how to correct a flight (issue 12).

use serde_json::Value;

use super::AppState;
use super::error::ApiError;

/// The top-level fields whose values differ between two JSON objects (present in one only, or
/// unequal), sorted; `None` where either is not a JSON object.
pub fn top_level_differences(stored: &[u8], posted: &[u8]) -> Option<Vec<String>> {
    let (Ok(Value::Object(a)), Ok(Value::Object(b))) = (
        serde_json::from_slice::<Value>(stored),
        serde_json::from_slice::<Value>(posted),
    ) else {
        return None;
    };
    let mut fields: Vec<String> = a
        .keys()
        .chain(b.keys())
        .filter(|k| a.get(*k) != b.get(*k))
        .cloned()
        .collect();
    fields.sort();
    fields.dedup();
    Some(fields)
}

/// The conflict error for `flight_id` posted again with other content.
pub async fn changed_document(
    state: &AppState,
    installation: &str,
    flight_id: &str,
    posted: &[u8],
    existing_sha256: &str,
    posted_sha256: &str,
) -> ApiError {
    let stored = state
        .store
        .flight_document(installation, flight_id)
        .await
        .ok()
        .flatten();
    let fields = stored
        .as_deref()
        .and_then(|stored| top_level_differences(stored, posted))
        .filter(|f| !f.is_empty())
        .map_or_else(
            // Byte-level differences only (formatting, key order).
            || "no field's value (only the formatting)".to_string(),
            |f| f.join(", "),
        );
    ApiError::Conflict(format!(
        "flight {flight_id:?} exists with other content: {fields} differ (sha256 \
         {existing_sha256}, this one {posted_sha256}). To correct a flight, post the corrected \
         document under a new flight_id with \"supersedes\": \"{flight_id}\" (this one is \
         withdrawn in the same step, kept for audit)."
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_changed_added_and_removed_fields() {
        let a = br#"{"day": "2001-02-18", "camera": {"id": "x"}, "exposures": [1], "extra": 1}"#;
        let b = br#"{"exposures": [1], "camera": {"id": "y"}, "day": "2001-02-19", "new": true}"#;
        assert_eq!(
            top_level_differences(a, b).unwrap(),
            ["camera", "day", "extra", "new"]
        );
        // Same content, other formatting: nothing differs.
        assert_eq!(
            top_level_differences(br#"{"a":1,"b":2}"#, b"{ \"b\": 2, \"a\": 1 }").unwrap(),
            Vec::<String>::new()
        );
        assert!(top_level_differences(b"[1]", b"{}").is_none());
    }
}
