//! Deserialising the API's JSON as its document says it is, and no other way. serde's
//! derive takes a struct from a JSON array of its fields as well as from an object, and a
//! unit variant from `{"name": null}` as well as from `"name"`; no client sends those, the
//! OpenAPI document does not allow them, and a server that took them would accept bodies
//! that its document says are invalid (schemathesis found `[]` taken as an anchor).
//!
//! [`object_only!`](crate::object_only) gives a struct whose derives carry
//! `#[serde(remote = "Self")]` its serde impls: the derived ones, with `Deserialize` asking
//! for a map. [`NamedVisitor`] takes a vocabulary's value from a string only.

use serde::de::value::MapAccessDeserializer;
use serde::de::{Deserializer, Error, MapAccess, Visitor};
use std::fmt;
use std::marker::PhantomData;

/// A type with a derived deserialiser (the inherent one of `#[serde(remote = "Self")]`).
pub trait Derived<'de>: Sized {
    /// The derived deserialiser.
    fn derived<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

/// Takes `T` from a JSON object only.
#[derive(Debug)]
pub struct ObjectOnly<T>(PhantomData<T>);

impl<T> Default for ObjectOnly<T> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<'de, T: Derived<'de>> Visitor<'de> for ObjectOnly<T> {
    type Value = T;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON object")
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
        T::derived(MapAccessDeserializer::new(map))
    }
}

/// Implements `Serialize` and `Deserialize` for structs whose derives carry
/// `#[serde(remote = "Self")]`: the derived forms, deserialised from a JSON object only.
#[macro_export]
macro_rules! object_only {
    ($($t:ty),+ $(,)?) => {$(
        impl ::serde::Serialize for $t {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                <$t>::serialize(self, s)
            }
        }

        impl<'de> $crate::de::Derived<'de> for $t {
            fn derived<D: ::serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                <$t>::deserialize(d)
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $t {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                d.deserialize_map($crate::de::ObjectOnly::<$t>::default())
            }
        }
    )+};
}

/// Takes a value of a vocabulary from its name, a string only.
#[derive(Debug)]
pub struct NamedVisitor<T: 'static> {
    /// Every value with its name.
    pub values: &'static [(T, &'static str)],
    /// The names, for the error.
    pub names: &'static [&'static str],
}

impl<T: Copy> Visitor<'_> for NamedVisitor<T> {
    type Value = T;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "one of the strings {}", self.names.join(", "))
    }

    fn visit_str<E: Error>(self, s: &str) -> Result<T, E> {
        self.values
            .iter()
            .find(|(_, name)| *name == s)
            .map(|(v, _)| *v)
            .ok_or_else(|| E::unknown_variant(s, self.names))
    }
}

#[cfg(test)]
mod tests {
    use crate::{Anchor, CloseSession, CreateSession, Gait, IngestClientMessage, StrideBatch};

    #[test]
    fn a_struct_is_an_object_never_an_array() {
        // serde's derive would take each of these, its fields in order
        let err = serde_json::from_str::<Anchor>("[]").unwrap_err();
        assert!(err.to_string().contains("a JSON object"), "{err}");
        assert!(serde_json::from_str::<CreateSession>(r#"["ana", 0, "true"]"#).is_err());
        assert!(serde_json::from_str::<CloseSession>(r#"["done"]"#).is_err());
        assert!(serde_json::from_str::<StrideBatch>("[[]]").is_err());
        let stride = r#"[1, 0, 1.0, 1.4, 2.1, 1.2, 0.0, -0.0, 0.1, "magnetometer", 0]"#;
        let err = serde_json::from_str::<StrideBatch>(&format!(r#"{{"strides": [{stride}]}}"#))
            .unwrap_err();
        assert!(err.to_string().contains("a JSON object"), "{err}");
        assert!(
            serde_json::from_str::<IngestClientMessage>(r#"["strides", []]"#).is_err(),
            "an internally tagged message from an array"
        );
        // and objects still are what they were, unknown fields refused
        let a: Anchor = serde_json::from_str(r#"{"floor": 2, "up_m": -0.0}"#).unwrap();
        assert_eq!(a.floor, 2);
        assert!(a.up_m.is_sign_negative());
        assert!(serde_json::from_str::<Anchor>(r#"{"flor": 2}"#).is_err());
        let m: IngestClientMessage =
            serde_json::from_str(r#"{"type": "strides", "strides": []}"#).unwrap();
        assert_eq!(m, IngestClientMessage::Strides { strides: vec![] });
    }

    #[test]
    fn a_name_is_a_string_never_an_object() {
        assert_eq!(
            serde_json::from_str::<Gait>(r#""walk""#).unwrap(),
            Gait::Walk
        );
        assert!(serde_json::from_str::<Gait>(r#"{"walk": null}"#).is_err());
        let err = serde_json::from_str::<Gait>(r#""Walk""#).unwrap_err();
        assert!(
            err.to_string()
                .contains("`walk`, `run`, `crawl`, `shuffle`, `stairs`"),
            "{err}"
        );
        assert!(serde_json::from_str::<CloseSession>(r#"{"reason": {"done": null}}"#).is_err());
        assert!(serde_json::from_str::<CloseSession>(r#"{"reason": "done"}"#).is_ok());
    }
}
