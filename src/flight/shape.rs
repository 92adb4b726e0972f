//! Objects only: serde's derived structs also accept a JSON array of their fields in order
//! (the "sequence form"), so `[…]` would pass for the document or its `camera`. A streaming
//! walk over the bytes, before the typed parse, refuses an array where flight-v1.md has an
//! object, naming the pointer. It allocates nothing but keys.

use std::cell::RefCell;
use std::fmt;

use serde::de::{DeserializeSeed, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};

use super::error::FlightError;

/// Keys of the document whose value is an object (or null where optional).
const OBJECTS: [&str; 3] = ["camera", "frame", "adjustment"];
/// Keys of the document whose value is a list of objects.
const LISTS_OF_OBJECTS: [&str; 3] = ["exposures", "ground_points", "observations"];

/// Refuses a document that is not an object, or has an array where an object belongs.
/// Bytes that are not JSON pass: the typed parse reports them with their position.
pub fn objects_only(bytes: &[u8]) -> Result<(), FlightError> {
    let found = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let _ = Expect {
        parent: "",
        index: None,
        what: Shape::Document,
        found: &found,
    }
    .deserialize(&mut de);
    match found.into_inner() {
        Some((pointer, message)) => Err(FlightError::Malformed { pointer, message }),
        None => Ok(()),
    }
}

#[derive(Clone, Copy)]
enum Shape {
    Document,
    Object,
    ListOfObjects,
}

struct Expect<'a> {
    /// The pointer of the value, or of its list where `index` is set (an element's pointer is
    /// only written out for a refusal: a mission block has 400k of them).
    parent: &'a str,
    index: Option<usize>,
    what: Shape,
    found: &'a RefCell<Option<(String, String)>>,
}

impl Expect<'_> {
    fn refuse<E: serde::de::Error>(&self, got: &str) -> E {
        let expected = match self.what {
            Shape::Document | Shape::Object => "a JSON object",
            Shape::ListOfObjects => "an array of JSON objects",
        };
        let pointer = match self.index {
            Some(i) => format!("{}/{i}", self.parent),
            None => self.parent.to_string(),
        };
        *self.found.borrow_mut() = Some((pointer, format!("must be {expected}, not {got}")));
        E::custom("shape")
    }
}

impl<'de> DeserializeSeed<'de> for Expect<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Expect<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a flight document")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        match self.what {
            Shape::ListOfObjects => Err(self.refuse("an object")),
            Shape::Object => {
                while map.next_entry::<IgnoredAny, IgnoredAny>()?.is_some() {}
                Ok(())
            }
            Shape::Document => {
                while let Some(key) = map.next_key::<String>()? {
                    let what = if OBJECTS.contains(&key.as_str()) {
                        Shape::Object
                    } else if LISTS_OF_OBJECTS.contains(&key.as_str()) {
                        Shape::ListOfObjects
                    } else {
                        map.next_value::<IgnoredAny>()?;
                        continue;
                    };
                    let pointer = format!("/{key}");
                    map.next_value_seed(Expect {
                        parent: &pointer,
                        index: None,
                        what,
                        found: self.found,
                    })?;
                }
                Ok(())
            }
        }
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        match self.what {
            Shape::Document | Shape::Object => Err(self.refuse("an array")),
            Shape::ListOfObjects => {
                let mut index = 0usize;
                while seq
                    .next_element_seed(Expect {
                        parent: self.parent,
                        index: Some(index),
                        what: Shape::Object,
                        found: self.found,
                    })?
                    .is_some()
                {
                    index += 1;
                }
                Ok(())
            }
        }
    }

    // Scalars: wrong for the document itself; elsewhere the typed parse names the type error.
    fn visit_unit<E: serde::de::Error>(self) -> Result<(), E> {
        self.scalar("null")
    }
    fn visit_bool<E: serde::de::Error>(self, _: bool) -> Result<(), E> {
        self.scalar("a boolean")
    }
    fn visit_i64<E: serde::de::Error>(self, _: i64) -> Result<(), E> {
        self.scalar("a number")
    }
    fn visit_u64<E: serde::de::Error>(self, _: u64) -> Result<(), E> {
        self.scalar("a number")
    }
    fn visit_f64<E: serde::de::Error>(self, _: f64) -> Result<(), E> {
        self.scalar("a number")
    }
    fn visit_str<E: serde::de::Error>(self, _: &str) -> Result<(), E> {
        self.scalar("a string")
    }
}

impl Expect<'_> {
    fn scalar<E: serde::de::Error>(&self, got: &str) -> Result<(), E> {
        match self.what {
            Shape::Document => Err(self.refuse(got)),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pointer(bytes: &str) -> Option<String> {
        objects_only(bytes.as_bytes())
            .err()
            .map(|e| e.pointer().to_string())
    }

    #[test]
    fn arrays_in_place_of_objects_are_refused_with_their_pointer() {
        assert_eq!(pointer(r#"["dgcal.flight/1", "x"]"#).as_deref(), Some(""));
        assert_eq!(pointer("42").as_deref(), Some(""));
        assert_eq!(
            pointer(r#"{"camera": ["c", 153.0, [0, 0], [230, 230]]}"#).as_deref(),
            Some("/camera")
        );
        assert_eq!(
            pointer(r#"{"adjustment": []}"#).as_deref(),
            Some("/adjustment")
        );
        assert_eq!(
            pointer(r#"{"exposures": [{"id": "a"}, ["b", "s", 0]]}"#).as_deref(),
            Some("/exposures/1")
        );
        assert_eq!(
            pointer(r#"{"observations": {"a": 1}}"#).as_deref(),
            Some("/observations")
        );
        let e = objects_only(br#"{"camera": []}"#).unwrap_err();
        assert!(
            e.message().contains("must be a JSON object, not an array"),
            "{e}"
        );
    }

    #[test]
    fn objects_nulls_other_values_and_broken_json_pass_to_the_typed_parse() {
        for ok in [
            r#"{"camera": {"id": "c", "format_mm": [1, 2]}, "frame": null, "exposures": [{"p": [1, 2, 3]}]}"#,
            r#"{"day": [1, 2], "ground_points": []}"#,
            r#"{"camera": "#,
            "",
        ] {
            assert_eq!(pointer(ok), None, "{ok}");
        }
    }
}
