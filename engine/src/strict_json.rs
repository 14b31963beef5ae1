//! JSON text to a `serde_json::Value`, refusing an object that names a key twice.
//!
//! `serde_json` keeps the last of two equal keys, so a graph file with a node id written
//! twice (a copied node not renamed) would lose the first node without a word. Here a
//! duplicate is a syntax error at its line and column, like any other.

use std::fmt;

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

/// Parses `text` as `serde_json::from_str` does, but a repeated key in any object is an
/// error ("duplicate key 'id'"), with the position of the repeat.
pub fn from_str(text: &str) -> Result<Value, serde_json::Error> {
    serde_json::from_str::<Strict>(text).map(|s| s.0)
}

struct Strict(Value);

impl<'de> Deserialize<'de> for Strict {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor).map(Strict)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        // JSON text has no NaN or infinity, so every parsed float is a number.
        Ok(Number::from_f64(v).map_or(Value::Null, Value::Number))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        while let Some(Strict(v)) = seq.next_element()? {
            out.push(v);
        }
        Ok(Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if out.contains_key(&key) {
                return Err(de::Error::custom(format!("duplicate key '{key}'")));
            }
            let Strict(v) = map.next_value()?;
            out.insert(key, v);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_serde_json_parses() {
        let text = r#"{"b": [1, -2, 3.5, 1e300, true, null, "s"], "a": {"x": {}, "y": []}, "u": 18446744073709551615}"#;
        let ours = from_str(text).unwrap();
        assert_eq!(ours, serde_json::from_str::<Value>(text).unwrap());
        // File order is kept (preserve_order), as serde_json keeps it.
        assert_eq!(ours.as_object().unwrap().keys().collect::<Vec<_>>(), ["b", "a", "u"]);
    }

    #[test]
    fn a_repeated_key_is_an_error_at_its_place_at_any_depth() {
        let e = from_str("{\n \"nodes\": {\n  \"a\": {},\n  \"a\": {}\n }\n}").unwrap_err();
        assert!(e.to_string().starts_with("duplicate key 'a'"), "{e}");
        assert_eq!(e.line(), 4);
        let e = from_str(r#"[{"p": {"x": 1, "x": 2}}]"#).unwrap_err();
        assert!(e.to_string().starts_with("duplicate key 'x'"), "{e}");
        // Equal keys in different objects are fine.
        assert!(from_str(r#"{"a": {"x": 1}, "b": {"x": 1}}"#).is_ok());
    }

    #[test]
    fn syntax_errors_are_serde_jsons() {
        let e = from_str("{\"a\": 1,}").unwrap_err();
        assert!(e.to_string().contains("trailing comma"), "{e}");
        assert_eq!((e.line(), e.column()), (1, 9));
    }
}
